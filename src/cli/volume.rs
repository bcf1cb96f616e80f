//! `robcap volume`: the capture volume swept by the robot-carried bar.

use std::path::PathBuf;

use super::{CliError, CliResult};
use crate::pipeline::volume::{analyse, render, write_views, VolumeOptions};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Rig file (robot, Mocap, mount, base).
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub config: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Keep the bar's up axis within this many degrees of the vertical.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub level_deg: f64,
    /// Keep the bar facing the base's +x axis within this many degrees (default: any heading).
    #[arg(long, allow_negative_numbers = true)]
    pub heading_deg: Option<f64>,
    /// Voxel edge (m), 0.05 to 5.
    #[arg(long, default_value_t = 0.25, allow_negative_numbers = true)]
    pub voxel: f64,
    /// Samples per batch; batches go on until one adds less than --tolerance.
    #[arg(long, default_value_t = 4000, allow_negative_numbers = true)]
    pub batch: usize,
    /// Stop after this many samples even if not converged.
    #[arg(long, default_value_t = 64000, allow_negative_numbers = true)]
    pub max_samples: usize,
    /// Relative growth of a batch below which the volume counts as converged.
    #[arg(long, default_value_t = 0.005, allow_negative_numbers = true)]
    pub tolerance: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
}

pub fn run(a: &Args) -> CliResult {
    super::check_out_dir("--out", &a.out)?;
    let rig = crate::config::rig::load_rig(&a.config)?;
    // finer than 5 cm the grid of the arm's reach outgrows memory and time
    if !(a.voxel.is_finite() && (0.05..=5.0).contains(&a.voxel)) {
        return Err(CliError::flag("--voxel", a.voxel, "must be in [0.05, 5] m"));
    }
    if let Some(h) = a.heading_deg {
        if !(h.is_finite() && (0.0..=180.0).contains(&h)) {
            return Err(CliError::flag("--heading-deg", h, "an angle in [0, 180]"));
        }
    }
    if !(a.tolerance.is_finite() && a.tolerance > 0.0 && a.tolerance < 1.0) {
        return Err(CliError::flag(
            "--tolerance",
            a.tolerance,
            "a fraction in (0, 1)",
        ));
    }
    if a.batch > 1_000_000 || a.max_samples > 100_000_000 {
        return Err(CliError::flag(
            "--batch",
            a.batch,
            "at most 1000000 per batch and 100000000 in all (--max-samples)",
        ));
    }
    if !(0.0..=90.0).contains(&a.level_deg) {
        return Err(CliError::flag(
            "--level-deg",
            a.level_deg,
            "an angle between 0 and 90",
        ));
    }
    if a.batch < 2 {
        return Err(CliError::flag("--batch", a.batch, "must be at least 2"));
    }
    let opts = VolumeOptions {
        level_deg: a.level_deg,
        voxel_m: a.voxel,
        batch: a.batch,
        max_samples: a.max_samples.max(a.batch),
        tolerance: a.tolerance,
        seed: a.seed,
        heading_deg: a.heading_deg,
        ..VolumeOptions::default()
    };
    outln!("rig {}: {} with {} (nominal {:.0} m³, operational {:.0} m³); bar level within ±{}°, voxel {} m", rig.path.display(), rig.chain.name, rig.mocap.name, rig.mocap.nominal.volume_m3(), rig.mocap.operational.volume_m3(), opts.level_deg, opts.voxel_m);
    let res = analyse(&rig, &opts, |c| {
        errln!(
            "  {:>6} samples ({:>5} kept): nominal {:>7.1} m³, operational {:>7.1} m³",
            c.samples,
            c.accepted,
            c.nominal_m3,
            c.operational_m3
        )
    });
    let json = serde_json::to_string_pretty(&res.report)
        .map_err(|e| crate::io::OutputError::new(&a.out.join("volume.json"), e))?;
    let path = a.out.join("volume.json");
    crate::io::write_output(&path, json.as_bytes())?;
    let views = write_views(&res, &rig, &a.out)?;
    outln!("{}", render(&res.report));
    outln!(
        "wrote {} and {}",
        path.display(),
        views
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
