//! `robcap bench latency`: the loop's latencies on this PC, stage by stage and across
//! processes, with their tails.

use std::path::PathBuf;

use super::{CliError, CliResult};
use crate::ipc::bench::{BenchOptions, Driver, Wakeup};

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Run the real daemon against a timing peer in this process (marker frames and joint
    /// states with exact send stamps; the set-points received) and record every sample in
    /// HDR histograms: the daemon's stages (drain, estimator, kinematics, QP, Ruckig,
    /// braking check, publish, whole tick), joint state → set-point received (`cycle_reply`,
    /// the figure a robot's cycle deadline applies to), marker frame published → set-point
    /// received (`loop`, the Mocap's own latency excluded), the RSI reply (`--driver rsi`)
    /// and the tick jitter; counts deadline misses against the robot cycle. Writes
    /// OUT/latency.json, OUT/latency.txt (the table printed) and OUT/latency.png (a
    /// percentile plot, log scale: the picture to compare across machines), and the
    /// processes' logs and summaries. Ctrl-C stops early and writes what was measured.
    Latency(LatencyArgs),
}

#[derive(clap::Args, Debug)]
pub struct LatencyArgs {
    /// The robot cycle rate (250 = KUKA RSI's 4 ms; 1000 for 1 ms). With --driver rsi it
    /// must be the rig file's cycle.
    #[arg(long, default_value_t = 250.0, allow_negative_numbers = true)]
    pub rate: f64,
    /// How long to measure (s), from the first answered cycle.
    #[arg(long, default_value_t = 60.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// How the daemon waits for a joint state: `waitset` sleeps until the driver's
    /// notification (ppoll on the iceoryx2 event's descriptor, the daemon's default);
    /// `poll` busy-polls (a core of its own, `daemon --busy-poll`).
    #[arg(long, value_enum, default_value = "waitset")]
    pub wakeup: WakeupArg,
    /// What starts a daemon tick (see `robcap daemon --clock`).
    #[arg(long, value_enum, default_value = "robot")]
    pub clock: super::daemon::ClockArg,
    /// `sim`: the timing peer is the robot (joint states over shared memory); `rsi`: a
    /// simulated KR C4 over UDP through `rsi-driver` (config/rsi.toml), the peer sends
    /// only marker frames.
    #[arg(long, value_enum, default_value = "sim")]
    pub driver: DriverArg,
    /// Run N CPU-burning threads beside the benchmark, to see what contention does.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub load: usize,
    /// Pin: the daemon to the first CPU, the timing peer to the second (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "LIST",
        allow_hyphen_values = true
    )]
    pub cpu: Vec<usize>,
    /// SCHED_FIFO at this priority (1–99) for the daemon and the peer (refusals are
    /// reported in the output, not hidden).
    #[arg(long, value_name = "PRIO", allow_negative_numbers = true)]
    pub fifo: Option<i32>,
    /// Folder of rig.toml, follow.toml and rsi.toml (default: ./config, else the crate's).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum WakeupArg {
    Waitset,
    Poll,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum DriverArg {
    Sim,
    Rsi,
}

pub fn run(c: &Command) -> CliResult {
    let Command::Latency(a) = c;
    if !(a.rate.is_finite() && (10.0..=1000.0).contains(&a.rate)) {
        return Err(CliError::flag(
            "--rate",
            a.rate,
            "a robot cycle rate of 10 to 1000 Hz",
        ));
    }
    if !(a.duration.is_finite() && a.duration >= 1.0 && a.duration <= 86_400.0) {
        return Err(CliError::flag(
            "--duration",
            a.duration,
            "1 s to 24 h of measurement",
        ));
    }
    if a.load > 64 {
        return Err(CliError::flag("--load", a.load, "at most 64 threads"));
    }
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    if let Some(c) = a.cpu.iter().find(|c| **c >= n) {
        return Err(CliError::flag(
            "--cpu",
            c,
            format!("this machine has CPUs 0 to {}", n - 1),
        ));
    }
    if a.cpu.len() > 2 {
        return Err(CliError::flag(
            "--cpu",
            format!("{:?}", a.cpu),
            "one CPU for the daemon and one for the timing peer",
        ));
    }
    if let Some(p) = a.fifo.filter(|p| !(1..=99).contains(p)) {
        return Err(CliError::flag(
            "--fifo",
            p,
            "SCHED_FIFO priorities are 1 to 99",
        ));
    }
    super::check_out_dir("--out", &a.out)?;
    let config = a
        .config
        .clone()
        .unwrap_or_else(crate::ipc::demo::config_dir);
    let rig = crate::config::rig::load_rig(&config.join("rig.toml"))?;
    let driver = match a.driver {
        DriverArg::Sim => Driver::Sim,
        DriverArg::Rsi => Driver::Rsi,
    };
    if driver == Driver::Rsi && (a.rate * rig.cycle_s - 1.0).abs() > 1e-6 {
        return Err(CliError::flag(
            "--rate",
            a.rate,
            format!(
                "with --driver rsi the KR C4 sets the cycle: {} Hz (cycle_ms = {} in {})",
                1.0 / rig.cycle_s,
                rig.cycle_s * 1e3,
                rig.path.display()
            ),
        ));
    }
    let recording = a.out.join("Vicon.c3d");
    crate::io::write_output(&recording, crate::io::BUNDLED_RECORDING)?;
    let traj = crate::sim::subject::load_placed(
        &rig,
        &recording,
        &["Daphnee:WRIST".to_string()],
        crate::sim::subject::UpAxis::Z,
        None,
        0.0,
    )?;
    let o = BenchOptions {
        config,
        rate_hz: a.rate,
        duration_s: a.duration,
        wakeup: match a.wakeup {
            WakeupArg::Waitset => Wakeup::WaitSet,
            WakeupArg::Poll => Wakeup::Poll,
        },
        clock: match a.clock {
            super::daemon::ClockArg::Robot => crate::ipc::daemon::Clock::Robot,
            super::daemon::ClockArg::Timer => crate::ipc::daemon::Clock::Timer,
        },
        driver,
        load: a.load,
        cpu: a.cpu.clone(),
        fifo: a.fifo,
        out: a.out.clone(),
    };
    let r = crate::ipc::bench::run(&rig, &traj, &o)?;
    outln!("{}", r.table);
    for f in &r.files {
        outln!("wrote {}", f.display());
    }
    Ok(())
}
