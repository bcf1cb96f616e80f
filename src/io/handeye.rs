//! Hand-eye sample files (CSV) and the calibration output (TOML in the rig's pose format).
//!
//! One row per robot stop: the six joint angles in degrees as the controller reports them,
//! and the frame markers O, A, B as the fixed Mocap sees them, in mm in F:
//! `a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg,O_x,O_y,O_z,A_x,A_y,A_z,B_x,B_y,B_z`.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

use crate::core::kinematics::{Joints, N_JOINTS};
use crate::core::recording::not_a_coordinate;
use crate::core::units::{m_to_mm, mm_to_m};

pub const HEADER: [&str; 15] = [
    "a1_deg", "a2_deg", "a3_deg", "a4_deg", "a5_deg", "a6_deg", "O_x", "O_y", "O_z", "A_x", "A_y",
    "A_z", "B_x", "B_y", "B_z",
];

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SamplesError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}, line {line}: {what}")]
    Format {
        path: PathBuf,
        line: usize,
        what: String,
    },
}

/// One sample: joints (rad) and O, A, B (m, in F).
pub type RawSample = (Joints, [Vector3<f64>; 3]);

/// Parses a sample file (`#` starts a comment line); errors carry the 1-based line number.
pub fn parse_samples(text: &str) -> Result<Vec<RawSample>, (usize, String)> {
    let mut lines = super::csv::records(text, Some(b'#'));
    let (hl, header) = lines.next().ok_or((1, "empty file".to_string()))??;
    if header.iter().ne(HEADER) {
        return Err((hl, format!("header must be {}", HEADER.join(","))));
    }
    let mut out = Vec::new();
    for row in lines {
        let (line, cells) = row?;
        if let Some(open) = cells.iter().find(|c| c.contains('\n')) {
            return Err((line, super::csv::shown(open)));
        }
        if cells.len() != HEADER.len() {
            return Err((
                line,
                format!("{} cells, expected {}", cells.len(), HEADER.len()),
            ));
        }
        let mut v = [0.0f64; 15];
        for (k, (c, slot)) in cells.iter().zip(v.iter_mut()).enumerate() {
            *slot = c.parse().map_err(|_| {
                let c = super::csv::shown(c);
                (line, format!("{}: {c} is not a number", HEADER[k]))
            })?;
            if !slot.is_finite() {
                return Err((line, format!("{}: {c} is not finite", HEADER[k])));
            }
            if let Some(why) = not_a_coordinate(*slot).filter(|_| k >= N_JOINTS) {
                return Err((line, format!("{}: {c} {why}", HEADER[k])));
            }
        }
        let q: Joints = std::array::from_fn(|j| v[j].to_radians());
        let p = |o: usize| Vector3::new(mm_to_m(v[o]), mm_to_m(v[o + 1]), mm_to_m(v[o + 2]));
        out.push((q, [p(6), p(9), p(12)]));
    }
    Ok(out)
}

pub fn read_samples(path: &Path) -> Result<Vec<RawSample>, SamplesError> {
    let text = super::read_input_text(path).map_err(|source| SamplesError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_samples(&text).map_err(|(line, what)| SamplesError::Format {
        path: path.to_path_buf(),
        line,
        what,
    })
}

pub fn encode_samples(samples: &[RawSample]) -> Result<String, csv::Error> {
    let mut t = super::csv::Table::new(HEADER)?;
    for (q, p) in samples {
        let mut row: Vec<String> = q.iter().map(|v| format!("{:.6}", v.to_degrees())).collect();
        for v in p {
            row.extend([v.x, v.y, v.z].map(|c| format!("{:.4}", m_to_mm(c))));
        }
        t.row(&row)?;
    }
    debug_assert_eq!(N_JOINTS, 6);
    t.finish()
}
