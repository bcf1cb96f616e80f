//! `robcap rsi-driver` and `robcap sim-rsi`: the KUKA RSI edge and its simulated KR C4.

use std::path::PathBuf;

use super::{CliError, CliResult};
use crate::io::rsi::AXES;

#[derive(clap::Args, Debug)]
pub struct DriverArgs {
    /// The RSI file: where the controller's packets come from and how they are answered.
    #[arg(long, default_value_os_t = crate::config::default_file("rsi.toml"))]
    pub config: PathBuf,
    /// Rig file (the robot's limits and the cycle the daemon plans for).
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub rig: PathBuf,
    /// Service-name prefix (processes that talk share it).
    #[arg(long, default_value = "robcap", value_parser = super::services_prefix)]
    pub services: String,
    /// Write, at exit, the packets, holds, late replies, refused datagrams and the reply
    /// time p50/p99/p99.9/max (JSON).
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct SimArgs {
    /// The RSI file of the driver to talk to (its address and correction mode).
    #[arg(long, default_value_os_t = crate::config::default_file("rsi.toml"))]
    pub config: PathBuf,
    /// Rig file (joint limits, start pose, cycle).
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub rig: PathBuf,
    /// The RSI cycle (ms): 4 (#IPO_FAST) or 12 (#IPO); default the rig's cycle_ms.
    #[arg(long, value_name = "MS", allow_negative_numbers = true)]
    pub cycle_ms: Option<f64>,
    /// Servo lag of the simulated axes (ms).
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub servo_lag_ms: f64,
    /// Late or missing replies in a row after which RSI stops the arm (the ETHERNET
    /// object's Timeout).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=10_000), allow_negative_numbers = true)]
    pub timeout: u64,
    /// Where the arm stands at start, A1…A6 in degrees (default: the rig's start pose).
    #[arg(
        long,
        value_name = "DEG",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub start_joints_deg: Option<Vec<f64>>,
    /// The address this controller sends from.
    #[arg(long, default_value = "127.0.0.1:0")]
    pub bind: std::net::SocketAddr,
    /// Write the controller's view at exit (JSON: late replies, largest AK step, limits).
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

pub fn driver(a: &DriverArgs) -> CliResult {
    let rig = crate::config::rig::load_rig(&a.rig)?;
    let cfg = crate::config::rsi::load_rsi(&a.config)?;
    if let Some(p) = &a.summary {
        super::check_out_file("--summary", p)?;
    }
    crate::ipc::rsi::run_driver(&rig, &cfg, &a.services, a.summary.clone())?;
    Ok(())
}

pub fn sim(a: &SimArgs) -> CliResult {
    let rig = crate::config::rig::load_rig(&a.rig)?;
    let cfg = crate::config::rsi::load_rsi(&a.config)?;
    if let Some(p) = &a.summary {
        super::check_out_file("--summary", p)?;
    }
    let cycle_ms = a.cycle_ms.unwrap_or(rig.cycle_s * 1e3);
    if cycle_ms != 4.0 && cycle_ms != 12.0 {
        return Err(CliError::flag(
            "--cycle-ms",
            cycle_ms,
            "RSI runs at 4 (#IPO_FAST) or 12 (#IPO) ms",
        ));
    }
    if !(a.servo_lag_ms.is_finite() && (0.0..=10_000.0).contains(&a.servo_lag_ms)) {
        return Err(CliError::flag(
            "--servo-lag-ms",
            a.servo_lag_ms,
            "must be in [0, 10000] ms",
        ));
    }
    let start_deg: [f64; AXES] = match &a.start_joints_deg {
        Some(deg) => super::sim::start_joints(&rig, deg)?.map(f64::to_degrees),
        None => rig.start_q.map(f64::to_degrees),
    };
    crate::ipc::rsi::run_sim_controller(
        &rig,
        &cfg,
        &crate::ipc::rsi::SimRsiOptions {
            driver: cfg.listen,
            bind: a.bind,
            cycle_s: cycle_ms * 1e-3,
            servo_lag_s: a.servo_lag_ms * 1e-3,
            timeout: a.timeout,
            start_deg,
            summary: a.summary.clone(),
        },
    )?;
    Ok(())
}
