//! `robcap daemon`: the real-time follow daemon.

use std::path::PathBuf;

use super::{CliError, CliResult};
use crate::ipc::daemon::DaemonOptions;

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ClockArg {
    Robot,
    Timer,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Rig file (robot, Mocap, mount, base, and the robot cycle the daemon ticks at).
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub config: PathBuf,
    /// Follow-controller settings (default: the built-in values of config/follow.toml).
    #[arg(long, value_name = "FILE")]
    pub follow: Option<PathBuf>,
    /// Service-name prefix: processes that talk share it (services are PREFIX/v2/…).
    #[arg(long, default_value = "robcap", value_parser = super::services_prefix)]
    pub services: String,
    /// Tick at this robot cycle instead of the rig file's cycle_ms (1–100 ms): for a driver
    /// on another cycle, and `robcap bench latency --rate`. The driver must use the same.
    #[arg(long, value_name = "MS", allow_negative_numbers = true)]
    pub cycle_ms: Option<f64>,
    /// Follow from the start instead of waiting for `robcap command enable`.
    #[arg(long)]
    pub enable: bool,
    /// What starts a tick: `robot` — each joint state the driver publishes (and notifies),
    /// answered by one set-point, with the daemon's timer only to detect silence; `timer` —
    /// the daemon's own cycle, unrelated to when the robot asks (docs/ipc.md).
    #[arg(long, value_enum, default_value = "robot")]
    pub clock: ClockArg,
    /// Busy-poll instead of sleeping until the next joint state (for a dedicated core).
    #[arg(long)]
    pub busy_poll: bool,
    /// Pin the daemon to this CPU.
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    pub cpu: Option<usize>,
    /// Run SCHED_FIFO at this priority (1–99).
    #[arg(long, value_name = "PRIO", allow_negative_numbers = true)]
    pub fifo: Option<i32>,
    /// Lock all memory (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// Write the session summary (JSON) here at exit.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Record the session (every tick's inputs and set-point, the markers in F) to this
    /// file, for `robcap replay --log` and `robcap export`.
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
    /// Replace an existing file at --log (by default the daemon refuses to start rather
    /// than destroy a previous session).
    #[arg(long, requires = "log")]
    pub overwrite_log: bool,
}

pub fn run(a: &Args) -> CliResult {
    let mut rig = crate::config::rig::load_rig(&a.config)?;
    if let Some(ms) = a.cycle_ms {
        if !(ms.is_finite() && (1.0..=100.0).contains(&ms)) {
            return Err(CliError::flag(
                "--cycle-ms",
                ms,
                "a robot cycle is 1 to 100 ms (as cycle_ms in the rig file)",
            ));
        }
        rig.cycle_s = ms * 1e-3;
    }
    if let Some(p) = &a.summary {
        super::check_out_file("--summary", p)?;
    }
    let cfg = crate::config::follow::load_follow_or_default(a.follow.as_deref())?;
    if let Some(c) = a.cpu {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        if c >= libc::CPU_SETSIZE as usize || c >= n {
            return Err(CliError::flag(
                "--cpu",
                c,
                format!("this machine has CPUs 0 to {}", n - 1),
            ));
        }
    }
    if let Some(p) = a.fifo {
        if !(1..=99).contains(&p) {
            return Err(CliError::flag(
                "--fifo",
                p,
                "SCHED_FIFO priorities are 1 to 99",
            ));
        }
    }
    tracing::info!(rig = %rig.path.display(), follow = ?a.follow, cycle_ms = rig.cycle_s * 1e3, "configuration loaded: {:?}", *cfg);
    let opts = DaemonOptions {
        prefix: a.services.clone(),
        clock: match a.clock {
            ClockArg::Robot => crate::ipc::daemon::Clock::Robot,
            ClockArg::Timer => crate::ipc::daemon::Clock::Timer,
        },
        busy_poll: a.busy_poll,
        enable: a.enable,
        cpu: a.cpu,
        fifo_priority: a.fifo,
        lock_memory: a.lock_memory,
        summary: a.summary.clone(),
        log: a.log.clone(),
        // absolute, so that `replay --log` finds it from any folder
        rig_path: std::fs::canonicalize(&a.config).unwrap_or_else(|_| a.config.clone()),
        overwrite_log: a.overwrite_log,
    };
    let s = crate::ipc::daemon::run(&rig, &cfg, &opts)?;
    tracing::info!(
        ticks = s.ticks,
        missed_cycles = s.missed_cycles,
        markers = s.markers_received,
        "session ended"
    );
    Ok(())
}
