//! `robcap simulate-dataset` and `robcap simulate-hand-eye`: synthetic inputs with known truth.

use std::path::{Path, PathBuf};

use super::{CliError, CliResult};
use crate::sim::dataset::{SimConfig, Subject};

#[derive(clap::Args, Debug)]
pub struct DatasetArgs {
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of acquisitions.
    #[arg(long, default_value_t = 12, allow_negative_numbers = true)]
    pub acquisitions: usize,
    /// Frames per acquisition (synthetic subject), 2 to 1 000 000; a --subject recording
    /// lasts as long as it does.
    #[arg(
        long,
        default_value_t = 1000,
        conflicts_with = "subject",
        allow_negative_numbers = true
    )]
    pub frames: usize,
    /// Random seed.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Use four markers of a real recording as the subject instead of a synthetic path.
    #[arg(long, value_name = "FILE.c3d")]
    pub subject: Option<PathBuf>,
    /// The four marker labels of --subject.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "Daphnee:WRIST,Daphnee:STYLr,Daphnee:STYLu,Daphnee:INDEX",
        requires = "subject"
    )]
    pub markers: Vec<String>,
    /// The plate's true angle AOB (degrees); dataset.toml says 90.
    #[arg(long, default_value_t = 90.3, allow_negative_numbers = true)]
    pub plate_angle: f64,
}

#[derive(clap::Args, Debug)]
pub struct HandEyeArgs {
    /// Rig file: its mount and base are the truth, slightly perturbed.
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub config: PathBuf,
    /// Output CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of robot stops.
    #[arg(long, default_value_t = 30, allow_negative_numbers = true)]
    pub samples: usize,
    /// Standard deviation of the fixed Mocap's marker coordinates (mm).
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    pub noise_mm: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
}

pub fn dataset(a: &DatasetArgs) -> CliResult {
    super::check_out_dir("--out", &a.out)?;
    if !(1..=10_000).contains(&a.acquisitions) {
        return Err(CliError::flag(
            "--acquisitions",
            a.acquisitions,
            "must be 1 to 10000",
        ));
    }
    if !(2..=1_000_000).contains(&a.frames) {
        return Err(CliError::flag("--frames", a.frames, "must be 2 to 1000000"));
    }
    if !(a.plate_angle.is_finite() && a.plate_angle > 10.0 && a.plate_angle < 170.0) {
        return Err(CliError::flag(
            "--plate-angle",
            a.plate_angle,
            "an angle in (10, 170)°",
        ));
    }
    let subject = match &a.subject {
        None => Subject::Synthetic {
            frames: a.frames,
            rate_hz: 100.0,
        },
        Some(path) => recording_subject(path, &a.markers)?,
    };
    let cfg = SimConfig {
        acquisitions: a.acquisitions,
        seed: a.seed,
        subject,
        plate_angle_deg: a.plate_angle,
        ..SimConfig::default()
    };
    let n = crate::sim::dataset::write_dataset(&a.out, &cfg)?;
    outln!("wrote {n} acquisitions to {}", a.out.display());
    Ok(())
}

/// Four markers of a recording as the simulated wrist cluster.
fn recording_subject(path: &Path, markers: &[String]) -> Result<Subject, CliError> {
    if markers.len() != 4 {
        return Err(CliError::flag(
            "--markers",
            markers.join(","),
            format!(
                "names {} markers; the simulated wrist cluster has four",
                markers.len()
            ),
        ));
    }
    let rec = crate::io::read_recording(path)?;
    let idx = markers
        .iter()
        .map(|m| rec.point_index(m))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| crate::sim::subject::SubjectError::Label {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(Subject::Recording {
        recording: rec,
        markers: idx,
    })
}

pub fn hand_eye(a: &HandEyeArgs) -> CliResult {
    if !(a.noise_mm.is_finite() && (0.0..=100.0).contains(&a.noise_mm)) {
        return Err(CliError::flag(
            "--noise-mm",
            a.noise_mm,
            "must be in [0, 100]",
        ));
    }
    if !(1..=100_000).contains(&a.samples) {
        return Err(CliError::flag(
            "--samples",
            a.samples,
            "must be 1 to 100000",
        ));
    }
    let rig = crate::config::rig::load_rig(&a.config)?;
    let sim = crate::sim::handeye::HandEyeSim::around_rig(
        &rig,
        crate::core::units::mm_to_m(a.noise_mm),
        a.seed,
    );
    let rows = sim.samples(a.samples, a.seed);
    let text = crate::io::handeye::encode_samples(&rows)
        .map_err(|e| crate::io::OutputError::new(&a.out, e))?;
    crate::io::write_output(&a.out, text.as_bytes())?;
    let m = crate::config::rig::RawPose::from_isometry(&sim.t_e_m);
    let b = crate::config::rig::RawPose::from_isometry(&sim.t_f_b);
    outln!("wrote {} samples to {}; the true mount is {:?} mm / {:?} deg, the true base {:?} mm / {:?} deg", a.samples, a.out.display(), m.translation_mm, m.rpy_deg, b.translation_mm, b.rpy_deg);
    Ok(())
}
