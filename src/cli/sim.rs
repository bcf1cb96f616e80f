//! `robcap sim-driver` and `robcap sim-mocap`: the simulated robot and bar as processes.

use std::path::PathBuf;

use super::{CliResult, UpArg};
use crate::ipc::messages::JOINTS;

#[derive(clap::Args, Debug)]
pub struct DriverArgs {
    /// Rig file (its cycle_ms is the driver's cycle).
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub config: PathBuf,
    /// Service-name prefix (processes that talk share it).
    #[arg(long, default_value = "robcap", value_parser = super::services_prefix)]
    pub services: String,
    /// Servo lag (ms).
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub servo_lag_ms: f64,
    /// Where the simulated arm stands at start, A1…A6 in degrees (default: the rig file's
    /// start_joints_deg) — a driver restarted with the arm elsewhere.
    #[arg(
        long,
        value_name = "DEG",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub start_joints_deg: Option<Vec<f64>>,
    /// Write, at exit, how the daemon answered the driver's cycles (JSON: cycles answered
    /// once, none, twice; joint state → set-point latency p50/p99/p99.9/max).
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct MocapArgs {
    /// Rig file (the Mocap model, mount and base).
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub config: PathBuf,
    /// Service-name prefix (processes that talk share it).
    #[arg(long, default_value = "robcap", value_parser = super::services_prefix)]
    pub services: String,
    /// The subject's recording (C3D or CSV).
    #[arg(long)]
    pub trajectory: PathBuf,
    /// The marker to play; several (comma-separated) play their centroid.
    #[arg(long, value_delimiter = ',')]
    pub marker: Vec<String>,
    /// The recording's up axis.
    #[arg(long, value_enum, default_value = "z")]
    pub up: UpArg,
    /// Seed of the sensor simulation.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Write the truth-based summary here at the end.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Write the true marker in C, frame by frame, here (CSV).
    #[arg(long)]
    pub truth_csv: Option<PathBuf>,
}

pub fn driver(a: &DriverArgs) -> CliResult {
    let rig = crate::config::rig::load_rig(&a.config)?;
    if !(a.servo_lag_ms.is_finite() && (0.0..=10_000.0).contains(&a.servo_lag_ms)) {
        return Err(super::CliError::flag(
            "--servo-lag-ms",
            a.servo_lag_ms,
            "must be in [0, 10000] ms",
        ));
    }
    if let Some(p) = &a.summary {
        super::check_out_file("--summary", p)?;
    }
    let mut rig = rig;
    if let Some(deg) = &a.start_joints_deg {
        rig.start_q = start_joints(&rig, deg)?;
    }
    crate::ipc::sim::run_driver(&rig, &a.services, a.servo_lag_ms * 1e-3, a.summary.clone())?;
    Ok(())
}

pub fn mocap(a: &MocapArgs) -> CliResult {
    mocap_to(a, crate::ipc::sim::MocapOutput::Markers)
}

/// The simulated Mocap, its frames sent to `output`.
pub fn mocap_to(a: &MocapArgs, output: crate::ipc::sim::MocapOutput) -> CliResult {
    let rig = crate::config::rig::load_rig(&a.config)?;
    for (flag, p) in [("--summary", &a.summary), ("--truth-csv", &a.truth_csv)] {
        if let Some(p) = p {
            super::check_out_file(flag, p)?;
        }
    }
    let traj =
        crate::sim::subject::load_placed(&rig, &a.trajectory, &a.marker, a.up.into(), None, 0.0)?;
    let s = crate::ipc::sim::run_mocap(
        &rig,
        &traj,
        &a.services,
        a.seed,
        a.summary.clone(),
        a.truth_csv.clone(),
        output,
    )?;
    tracing::info!(
        frames = s.frames,
        in_nominal = s.in_nominal_fraction,
        "recording played"
    );
    Ok(())
}

/// `--start-joints-deg A1,…,A6`: six angles, each inside its joint's limits; in radians.
pub(super) fn start_joints(
    rig: &crate::config::rig::Rig,
    deg: &[f64],
) -> Result<[f64; JOINTS], super::CliError> {
    if deg.len() != JOINTS {
        return Err(super::CliError::flag(
            "--start-joints-deg",
            format!("{deg:?}"),
            "six angles, A1 to A6, comma-separated",
        ));
    }
    let mut q = [0.0; JOINTS];
    for (i, d) in deg.iter().enumerate() {
        let l = &rig.chain.joints[i].limits;
        let r = d.to_radians();
        if !(r.is_finite() && r >= l.min_rad && r <= l.max_rad) {
            return Err(super::CliError::flag(
                "--start-joints-deg",
                d,
                format!(
                    "A{} must lie within its limits, {:.1}° to {:.1}°",
                    i + 1,
                    l.min_rad.to_degrees(),
                    l.max_rad.to_degrees()
                ),
            ));
        }
        q[i] = r;
    }
    Ok(q)
}
