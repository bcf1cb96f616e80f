//! `robcap calibrate hand-eye`: the mount and the base from robot stops.

use std::path::PathBuf;

use super::{CliError, CliResult};

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Robot-world–hand-eye calibration (Z·A·X = B): the mount T_E_M and the base T_F_B
    /// from robot stops seen by the fixed Mocap. Samples: CSV with
    /// a1_deg..a6_deg,O_x,O_y,O_z,A_x,A_y,A_z,B_x,B_y,B_z (mm in F), one row per stop.
    HandEye {
        /// Samples CSV.
        #[arg(long)]
        samples: PathBuf,
        /// Rig file (for the robot model).
        #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
        config: PathBuf,
        /// Output TOML with [mount] and [base].
        #[arg(long)]
        out: PathBuf,
        /// Refuse sample sets whose flange rotations span less than this (degrees).
        #[arg(long, default_value_t = 15.0, allow_negative_numbers = true)]
        min_rotation_deg: f64,
    },
}

pub fn run(c: &Command) -> CliResult {
    let Command::HandEye {
        samples,
        config,
        out,
        min_rotation_deg,
    } = c;
    if !(min_rotation_deg.is_finite() && (0.0..=180.0).contains(min_rotation_deg)) {
        return Err(CliError::flag(
            "--min-rotation-deg",
            min_rotation_deg,
            "must be in [0, 180] degrees",
        ));
    }
    let rig = crate::config::rig::load_rig(config)?;
    let rows = crate::io::handeye::read_samples(samples)?;
    let limits = crate::core::handeye::HandEyeLimits {
        min_rotation_deg: *min_rotation_deg,
        ..Default::default()
    };
    let run = crate::pipeline::handeye::run(&rig.chain, &rows, &limits).map_err(|what| {
        CliError::HandEye {
            path: samples.clone(),
            what,
        }
    })?;
    for (i, why) in &run.skipped {
        tracing::warn!("{}: sample row {} skipped: {why}", samples.display(), i + 1);
    }
    let text = crate::pipeline::handeye::render(&run, &samples.display().to_string());
    crate::io::write_output(out, text.as_bytes())?;
    out!("{text}");
    outln!("wrote {}", out.display());
    Ok(())
}
