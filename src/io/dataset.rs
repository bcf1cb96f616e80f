//! The dataset folder: `dataset.toml` and pairs of recordings (mobile in M, fixed in F).
//!
//! ```toml
//! frame_markers = ["O", "A", "B"]     # labels in the fixed recordings
//! tracked = ["W1", "W2", "W3", "W4"]  # labels present in both recordings
//! [plate]                              # nominal local coordinates of O, A, B in mm
//! O = [0.0, 0.0, 0.0]
//! A = [100.0, 0.0, 0.0]
//! B = [0.0, 100.0, 0.0]
//! [[acquisition]]
//! name = "trial000"
//! mobile = "trial000_mobile.c3d"
//! fixed = "trial000_fixed.c3d"
//! truth = "trial000_truth.c3d"         # optional: simulated ground truth in F
//! ```

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::core::frames::PlateGeometry;
use crate::core::recording::{LabelError, Recording, Sample};
use crate::core::units::mm_to_m;
use crate::io::{read_recording, RecordingFileError};

pub const DATASET_FILE: &str = "dataset.toml";

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawDataset {
    pub frame_markers: Vec<String>,
    pub tracked: Vec<String>,
    pub plate: Option<RawPlate>,
    #[serde(default)]
    pub acquisition: Vec<RawAcquisition>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlate {
    #[serde(rename = "O")]
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub o: [f64; 3],
    #[serde(rename = "A")]
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub a: [f64; 3],
    #[serde(rename = "B")]
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub b: [f64; 3],
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawAcquisition {
    pub name: String,
    pub mobile: String,
    pub fixed: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<String>,
}

/// A validated dataset description.
#[derive(Debug, Clone)]
pub struct DatasetSpec {
    pub dir: PathBuf,
    pub frame_markers: [String; 3],
    pub tracked: Vec<String>,
    /// The nominal plate in M (metres), if the file gives one.
    pub nominal_plate: Option<PlateGeometry>,
    pub acquisitions: Vec<AcquisitionSpec>,
}

#[derive(Debug, Clone)]
pub struct AcquisitionSpec {
    pub name: String,
    pub mobile: PathBuf,
    pub fixed: PathBuf,
    pub truth: Option<PathBuf>,
}

#[cfg(test)]
mod names {
    /// Audit H1: names that would escape `--out` or collide are refused.
    #[test]
    fn h1_acquisition_names_are_plain_file_names() {
        for bad in [
            "",
            "..",
            "../../escaped",
            "/abs/path/x",
            "a/b",
            "a\\b",
            ".hidden",
            "x\ny",
        ] {
            assert!(super::check_name(bad).is_err(), "{bad:?}");
        }
        for good in ["trial000", "sub 1 – walk", "Ω-3"] {
            assert!(super::check_name(good).is_ok(), "{good:?}");
        }
    }
}

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DatasetError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
}

/// Reads and validates `DIR/dataset.toml`.
pub fn load_spec(dir: &Path) -> Result<DatasetSpec, DatasetError> {
    let path = dir.join(DATASET_FILE);
    let text = super::read_input_text(&path).map_err(|source| DatasetError::Io {
        path: path.clone(),
        source,
    })?;
    let raw: RawDataset = toml::from_str(&text).map_err(|e| DatasetError::Syntax {
        path: path.clone(),
        message: e.to_string(),
    })?;
    validate(dir, raw).map_err(|what| DatasetError::Invalid { path, what })
}

/// An acquisition's name becomes a file name under `--out` (`transformed/<name>.c3d`): it
/// must be one plain path component, so no output can land outside `--out` (audit H1).
fn check_name(name: &str) -> Result<(), String> {
    let why = if name.is_empty() {
        Some("is empty")
    } else if name == "." || name == ".." || name.starts_with('.') {
        Some("starts with a dot")
    } else if name.contains(['/', '\\']) {
        Some("contains a path separator")
    } else if name.chars().any(|c| c.is_control()) {
        Some("contains a control character")
    } else if name.len() > 200 {
        Some("is longer than 200 bytes")
    } else {
        None
    };
    match why {
        Some(why) => Err(format!(
            "acquisition name {name:?} {why}: a name must be a plain file name (it names the outputs under --out)"
        )),
        None => Ok(()),
    }
}

fn validate(dir: &Path, raw: RawDataset) -> Result<DatasetSpec, String> {
    let frame_markers: [String; 3] = raw.frame_markers.clone().try_into().map_err(|_| {
        format!(
            "frame_markers must name exactly three markers (O, A, B), got {}",
            raw.frame_markers.len()
        )
    })?;
    let mut all: Vec<&String> = frame_markers.iter().chain(&raw.tracked).collect();
    all.sort();
    if let Some(w) = all.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!(
            "marker {:?} is named twice in frame_markers/tracked",
            w[0]
        ));
    }
    if raw.tracked.is_empty() {
        return Err("tracked names no marker".into());
    }
    if raw.acquisition.is_empty() {
        return Err("no [[acquisition]] is listed".into());
    }
    for a in &raw.acquisition {
        check_name(&a.name)?;
    }
    let mut names: Vec<&str> = raw.acquisition.iter().map(|a| a.name.as_str()).collect();
    names.sort();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!("acquisition name {:?} is used twice", w[0]));
    }
    let nominal_plate = match &raw.plate {
        None => None,
        Some(p) => {
            for (k, c) in [("O", p.o), ("A", p.a), ("B", p.b)] {
                if !c.iter().all(|v| v.is_finite() && v.abs() <= 10_000.0) {
                    return Err(format!(
                        "[plate] {k} = {c:?}: each coordinate a finite length within ±10 000 mm"
                    ));
                }
            }
            let v = |c: [f64; 3]| Vector3::new(mm_to_m(c[0]), mm_to_m(c[1]), mm_to_m(c[2]));
            Some(
                PlateGeometry::from_points(&v(p.o), &v(p.a), &v(p.b))
                    .map_err(|e| format!("[plate]: {e}"))?,
            )
        }
    };
    let acquisitions = raw
        .acquisition
        .iter()
        .map(|a| AcquisitionSpec {
            name: a.name.clone(),
            mobile: dir.join(&a.mobile),
            fixed: dir.join(&a.fixed),
            truth: a.truth.as_ref().map(|t| dir.join(t)),
        })
        .collect();
    Ok(DatasetSpec {
        dir: dir.to_path_buf(),
        frame_markers,
        tracked: raw.tracked,
        nominal_plate,
        acquisitions,
    })
}

/// One acquisition's tracks, aligned frame by frame.
#[derive(Debug, Clone)]
pub struct Acquisition {
    pub name: String,
    pub rate_hz: f64,
    pub n_frames: usize,
    /// Per tracked marker: the mobile Mocap's samples in M.
    pub mobile: Vec<Vec<Option<Sample>>>,
    /// Per tracked marker: the fixed Mocap's positions in F.
    pub fixed: Vec<Vec<Option<Vector3<f64>>>>,
    /// O, A, B in F.
    pub plate: [Vec<Option<Vector3<f64>>>; 3],
    /// Per tracked marker: ground truth in F (simulated datasets only).
    pub truth: Option<Vec<Vec<Option<Vector3<f64>>>>>,
}

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum AcquisitionError {
    #[error(transparent)]
    File(#[from] RecordingFileError),
    #[error("{path}: {source}")]
    Label { path: PathBuf, source: LabelError },
    #[error("{mobile} and {fixed} {what}")]
    Mismatch {
        mobile: PathBuf,
        fixed: PathBuf,
        what: String,
    },
}

fn tracks(rec: &Recording, path: &Path, labels: &[String]) -> Result<Vec<usize>, AcquisitionError> {
    labels
        .iter()
        .map(|l| {
            rec.point_index(l)
                .map_err(|source| AcquisitionError::Label {
                    path: path.to_path_buf(),
                    source,
                })
        })
        .collect()
}

fn positions(rec: &Recording, point: usize) -> Vec<Option<Vector3<f64>>> {
    rec.track(point)
}

/// Reads one acquisition's files and checks that they agree.
pub fn load_acquisition(
    spec: &DatasetSpec,
    acq: &AcquisitionSpec,
) -> Result<Acquisition, AcquisitionError> {
    let mobile = read_recording(&acq.mobile)?;
    let fixed = read_recording(&acq.fixed)?;
    let mismatch = |what: String| AcquisitionError::Mismatch {
        mobile: acq.mobile.clone(),
        fixed: acq.fixed.clone(),
        what,
    };
    if (mobile.rate_hz - fixed.rate_hz).abs() > 1e-6 * fixed.rate_hz {
        return Err(mismatch(format!(
            "differ in rate ({} Hz vs {} Hz); the two systems must be synchronised",
            mobile.rate_hz, fixed.rate_hz
        )));
    }
    if mobile.n_frames() != fixed.n_frames() {
        return Err(mismatch(format!(
            "differ in frame count ({} vs {}); the two systems must be synchronised",
            mobile.n_frames(),
            fixed.n_frames()
        )));
    }
    let m_idx = tracks(&mobile, &acq.mobile, &spec.tracked)?;
    let f_idx = tracks(&fixed, &acq.fixed, &spec.tracked)?;
    let p_idx = tracks(&fixed, &acq.fixed, &spec.frame_markers)?;
    let truth = match &acq.truth {
        None => None,
        Some(path) => {
            let t = read_recording(path)?;
            if t.n_frames() != fixed.n_frames() {
                return Err(mismatch(format!(
                    "have {} frames but the truth file {} has {}",
                    fixed.n_frames(),
                    path.display(),
                    t.n_frames()
                )));
            }
            let idx = tracks(&t, path, &spec.tracked)?;
            Some(idx.iter().map(|&i| positions(&t, i)).collect())
        }
    };
    Ok(Acquisition {
        name: acq.name.clone(),
        rate_hz: fixed.rate_hz,
        n_frames: fixed.n_frames(),
        mobile: m_idx
            .iter()
            .map(|&i| {
                (0..mobile.n_frames())
                    .map(|f| mobile.sample(f, i))
                    .collect()
            })
            .collect(),
        fixed: f_idx.iter().map(|&i| positions(&fixed, i)).collect(),
        plate: [
            positions(&fixed, p_idx[0]),
            positions(&fixed, p_idx[1]),
            positions(&fixed, p_idx[2]),
        ],
        truth,
    })
}

/// Writes `dataset.toml` for a list of acquisitions.
pub fn write_spec(dir: &Path, raw: &RawDataset) -> Result<(), DatasetError> {
    let path = dir.join(DATASET_FILE);
    let text = toml::to_string_pretty(raw).map_err(|e| DatasetError::Invalid {
        path: path.clone(),
        what: e.to_string(),
    })?;
    crate::io::write_atomically(&path, text.as_bytes())
        .map_err(|source| DatasetError::Io { path, source })
}
