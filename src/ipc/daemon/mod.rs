//! `robcap daemon`: the follow controller as a real-time process. With the robot's clock
//! (the default) each joint state the driver publishes and notifies starts one tick: drain
//! the markers and commands, run [`Controller::step`](crate::control::Controller::step),
//! publish the set-point that answers the state, a status and the markers in the global
//! frame. The daemon's own timer only detects silence. SIGINT/SIGTERM bring the arm to rest
//! within its limits before the process exits.
//!
//! Every decision lives in the sans-IO core [`sans_io::Daemon`]; this shell moves messages
//! between iceoryx2 and the core, reads the clock, and logs the core's notices from a thread
//! of its own (the tick never blocks on stderr, which a pipe under `robcap launch` can fill).

pub mod sans_io;

use std::path::PathBuf;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, TrySendError};
use serde::Serialize;

use super::messages::*;
use super::{
    clean_dead_nodes, listener, node, notifier, publisher, subscriber, IpcError, IpcResult, Role,
};
use crate::config::rig::Rig;
use crate::control::FollowConfig;
use crate::control::{Probe, Stage};
use crate::core::stats::{Latency, LatencyFigures, Percentiles};
pub use sans_io::Clock;
use sans_io::{Daemon, Notice, Settings};

#[derive(Debug, Clone)]
pub struct DaemonOptions {
    pub prefix: String,
    /// What starts a tick: the robot's joint states (default) or the daemon's own timer.
    pub clock: Clock,
    pub busy_poll: bool,
    /// Enabled from the start (otherwise an enable command is awaited).
    pub enable: bool,
    pub cpu: Option<usize>,
    pub fifo_priority: Option<i32>,
    pub lock_memory: bool,
    /// Where to write the session summary at exit.
    pub summary: Option<PathBuf>,
    /// The session log (every tick's inputs and set-point, every marker frame in F).
    pub log: Option<PathBuf>,
    /// The rig file, recorded in the log's header.
    pub rig_path: PathBuf,
    /// Replace an existing session log (otherwise the daemon refuses to start).
    pub overwrite_log: bool,
}

/// Applies the Linux real-time options, each reporting clearly when the OS refuses.
pub fn realtime(cpu: Option<usize>, fifo: Option<i32>, lock: bool) -> Vec<String> {
    let mut refusals = Vec::new();
    if let Some(c) = cpu {
        // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes within it; pid 0 is this thread.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            refusals.push(format!(
                "pinning to CPU {c} refused: {}",
                std::io::Error::last_os_error()
            ));
        } else {
            tracing::info!(cpu = c, "pinned to CPU");
        }
    }
    if let Some(p) = fifo {
        let param = libc::sched_param { sched_priority: p };
        // SAFETY: plain syscall on this process with a valid parameter struct.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            refusals.push(format!("SCHED_FIFO priority {p} refused: {} (needs root or CAP_SYS_NICE, and an rtprio limit)", std::io::Error::last_os_error()));
        } else {
            tracing::info!(priority = p, "running SCHED_FIFO");
        }
    }
    if lock {
        // SAFETY: plain syscall.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            refusals.push(format!(
                "locking memory refused: {} (raise the memlock limit)",
                std::io::Error::last_os_error()
            ));
        } else {
            tracing::info!("memory locked");
        }
    }
    for r in &refusals {
        tracing::warn!("{r}");
    }
    refusals
}

/// What the daemon writes at exit.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DaemonSummary {
    pub ticks: u64,
    /// From the first tick to the last (s).
    pub duration_s: f64,
    /// Ticks in each state, in robot cycles (s).
    pub states_s: std::collections::BTreeMap<String, f64>,
    /// While a track existed: the estimated marker inside the nominal volume.
    pub in_nominal_fraction: f64,
    pub centring_error_mm: Percentiles,
    pub tick_compute_us: Percentiles,
    /// From the marker's exposure to the publication of the set-point it fed (ms).
    pub end_to_end_latency_ms: Percentiles,
    /// From a joint state's stamp to the publication of the set-point answering it (µs):
    /// the driver's wait, transport included.
    pub joint_state_to_setpoint_us: Percentiles,
    /// Robot cycles not answered (superseded joint states; timer cycles skipped to
    /// re-synchronise).
    pub missed_cycles: u64,
    /// Ticks whose joint state said the driver held the arm at an earlier set-point, the
    /// latest not passed on (late, or refused): planned on from it while a plan was in
    /// motion (`applied_setpoint` in docs/ipc.md).
    pub driver_held_ticks: u64,
    pub markers_received: u64,
    pub markers_rejected: u64,
    /// Frames beyond the sixteen a tick takes (the oldest were dropped).
    pub marker_frames_dropped: u64,
    pub joint_states_received: u64,
    /// Joint states that came sooner than the robot cycle allows a tick (measurements only).
    pub joint_states_too_early: u64,
    pub ignored_joint_states: u64,
    pub ignored_marker_frames: u64,
    pub ignored_commands: u64,
    /// The longest gap between consecutive joint states (ms).
    pub robot_gap_max_ms: f64,
    /// Notices the log thread could not take (each counted, none waited for).
    pub notices_dropped: u64,
    pub realtime_refusals: Vec<String>,
    pub log_records_written: u64,
    /// Records the writer could not keep up with (or could not write): reported, never waited for.
    pub log_records_dropped: u64,
    /// Why the session log stopped being written, if it did (a full disk).
    pub log_error: Option<String>,
    /// Each stage of the ticks, timed in this process (HDR histograms, µs): `drain` (taking
    /// the inputs from shared memory), the controller's `estimator`, `kinematics`, `qp`,
    /// `ruckig`, `braking_check`, then `publish` (set-point, notification, markers in F,
    /// session record, status), and `tick` (all of them).
    pub stages_us: std::collections::BTreeMap<String, LatencyFigures>,
    /// Joint state's stamp → its set-point published, as recorded per sample (µs).
    pub cycle_reply_us: LatencyFigures,
    /// |interval between consecutive tick starts − the robot cycle| (µs): with the robot's
    /// clock this is the driver's jitter and the daemon's wake-up together.
    pub tick_jitter_us: LatencyFigures,
    /// The same distributions as (quantile, µs) points, for percentile plots.
    pub curves_us: std::collections::BTreeMap<String, Vec<[f64; 2]>>,
}

/// The names of the timed stages in the order a tick runs them (`stages_us`' keys): the
/// shell's drain, the controller's stages, the shell's publish, and the whole tick.
pub fn stage_names() -> impl Iterator<Item = &'static str> {
    std::iter::once("drain")
        .chain(Stage::ALL.map(Stage::name))
        .chain(["publish", "tick"])
}

/// The per-stage histograms of a run: filled in the loop without allocating.
struct Stages {
    drain: Latency,
    controller: [Latency; 5],
    publish: Latency,
    tick: Latency,
    cycle_reply: Latency,
    jitter: Latency,
    last_tick_start: Option<u64>,
}

/// The controller's probe: the time since the previous stage ended, read from this
/// process's clock (the controller reads none).
struct StageClock<'a> {
    last_ns: u64,
    hist: &'a mut [Latency; 5],
}

impl Probe for StageClock<'_> {
    #[inline]
    fn mark(&mut self, stage: Stage) {
        let now = monotonic_ns();
        self.hist[stage as usize].record_ns(now.saturating_sub(self.last_ns));
        self.last_ns = now;
    }
}

impl Stages {
    fn new() -> Self {
        Self {
            drain: Latency::new(),
            controller: std::array::from_fn(|_| Latency::new()),
            publish: Latency::new(),
            tick: Latency::new(),
            cycle_reply: Latency::new(),
            jitter: Latency::new(),
            last_tick_start: None,
        }
    }

    fn tick_started(&mut self, start_ns: u64, cycle_ns: u64) {
        if let Some(prev) = self.last_tick_start {
            self.jitter
                .record_ns(start_ns.saturating_sub(prev).abs_diff(cycle_ns));
        }
        self.last_tick_start = Some(start_ns);
    }

    fn into_summary(self, s: &mut DaemonSummary) {
        let hists = std::iter::once(&self.drain)
            .chain(&self.controller)
            .chain([&self.publish, &self.tick]);
        let mut all: Vec<(&str, &Latency)> = stage_names().zip(hists).collect();
        s.stages_us = all
            .iter()
            .map(|(n, h)| (n.to_string(), h.figures()))
            .collect();
        all.push(("cycle_reply", &self.cycle_reply));
        all.push(("jitter", &self.jitter));
        s.curves_us = all
            .iter()
            .map(|(n, h)| (n.to_string(), h.curve()))
            .collect();
        s.cycle_reply_us = self.cycle_reply.figures();
        s.tick_jitter_us = self.jitter.figures();
    }
}

/// What the loop has to say: the core's notices, and the shell's own few.
#[derive(Debug, Clone, Copy)]
enum Line {
    Core(Notice),
    /// The session log stopped being written.
    SessionLogFailed,
    Terminating,
}

/// Logs the loop's lines on a thread of its own: stderr may block (a full pipe), the tick
/// may not.
fn log_lines(rx: Receiver<Line>, robot_timeout_s: f64, log: Option<PathBuf>) {
    for line in rx {
        let n = match line {
            Line::Core(n) => n,
            Line::SessionLogFailed => {
                let path = log.as_deref().unwrap_or(std::path::Path::new("?"));
                tracing::error!(path = %path.display(), "the session log cannot be written (disk full?): recording stopped, the arm keeps being driven; the summary says how much was kept");
                continue;
            }
            Line::Terminating => {
                tracing::info!("termination requested: bringing the arm to rest");
                continue;
            }
        };
        match n {
            Notice::State {
                from,
                to,
                reason,
                robot_age_ns,
            } => match reason {
                Some(crate::control::StopReason::StaleRobotState) if to != from => {
                    tracing::warn!(from = from.name(), to = to.name(), robot_age_ms = robot_age_ns as f64 * 1e-6, robot_timeout_ms = robot_timeout_s * 1e3, "state: stale robot state (no joint state for {:.1} ms, the limit is robot_timeout_s = {robot_timeout_s} s in the follow config)", robot_age_ns as f64 * 1e-6)
                }
                _ => tracing::info!(from = from.name(), to = to.name(), reason = ?reason, "state"),
            },
            Notice::Ignored { input, why } => {
                let what = match why {
                    sans_io::Ignored::Schema(v) => format!("schema {v}, not {SCHEMA_VERSION}"),
                    sans_io::Ignored::NonFinite => "a non-finite value".into(),
                    sans_io::Ignored::Malformed => "malformed (a marker count over 16, or a valid flag neither 0 nor 1)".into(),
                    sans_io::Ignored::NotNewer => "not newer than the newest taken (a duplicate, a replay, reordered; for a command: a sequence not above the last)".into(),
                    sans_io::Ignored::Future { ahead_ns } => format!("stamped {:.3} s ahead of this host's CLOCK_MONOTONIC (is the peer on another clock?)", ahead_ns as f64 * 1e-9),
                    sans_io::Ignored::UnknownCommand(c) => format!("unknown command code {c}"),
                };
                tracing::warn!(input = input.name(), "ignored a {}: {what}; later ones for the same reason are only counted (Status, summary)", input.name())
            }
            Notice::Command { enable, sequence } => {
                tracing::info!(enable, sequence, "operator command")
            }
            Notice::Missed { total } => tracing::warn!(
                total,
                "robot cycles went unanswered (the daemon was late); it re-synchronised instead of catching up"
            ),
            Notice::FastJointStates { gap_ns } => tracing::warn!(
                gap_ms = gap_ns as f64 * 1e-6,
                "joint states arrive faster than the robot cycle (cycle_ms of the rig file): taken as measurements, but the daemon ticks no faster than once per cycle (a driver on another cycle, or two drivers on one --services prefix?)"
            ),
        }
    }
}

/// Runs the daemon until SIGINT/SIGTERM, then stops the arm and returns the summary.
pub fn run(rig: &Rig, cfg: &FollowConfig, opts: &DaemonOptions) -> IpcResult<DaemonSummary> {
    let refusals = realtime(opts.cpu, opts.fifo_priority, opts.lock_memory);
    // in both wake-up modes: a closed terminal must not end the process driving the arm
    super::ignore_hangup();
    clean_dead_nodes();
    let names = ServiceNames::new(&opts.prefix);
    let node = node("robcap-daemon")?;
    // The daemon creates every service (or adopts one with exactly its settings, left by a
    // peer still holding it); one with other settings is refused. The set-point service
    // admits one publisher: a second daemon fails here. Only a full publisher slot means
    // that; any other failure is reported as what it is.
    let setpoint_pub =
        publisher::<SetPointMsg>(&node, &names.setpoint, 1, Role::Daemon).map_err(|e| match e {
            IpcError::Port {
                service, detail, ..
            } if detail.contains("ExceedsMaxSupportedPublishers") => {
                IpcError::SecondDaemon { service, detail }
            }
            e => e,
        })?;
    let setpoint_ready = notifier(&node, &names.setpoint, Role::Daemon)?;
    let status_pub = publisher::<Status>(&node, &names.status, 1, Role::Daemon)?;
    let global_pub = publisher::<GlobalMarkers>(&node, &names.global_markers, 1, Role::Daemon)?;
    let marker_sub = subscriber::<MarkerFrame>(&node, &names.markers, 2, Role::Daemon)?;
    let joint_sub = subscriber::<JointState>(&node, &names.joint_state, 2, Role::Daemon)?;
    let joint_ready = listener(&node, &names.joint_state, Role::Daemon)?;
    let command_sub = subscriber::<Command>(&node, &names.command, 4, Role::Daemon)?;
    // not read here: created so that a robot driver (and monitors) find it, as every service
    let _driver_status =
        super::service::<DriverStatus>(&node, &names.driver_status, 2, Role::Daemon)?;
    tracing::info!(prefix = %opts.prefix, cycle_ms = rig.cycle_s * 1e3, clock = ?opts.clock, robot = %rig.chain.name, mocap = %rig.mocap.name, busy_poll = opts.busy_poll, enabled = opts.enable, "daemon ready; services {}, {}, {}", names.markers, names.joint_state, names.setpoint);

    let log = match &opts.log {
        Some(p) => {
            let header = super::session::Header {
                schema: SCHEMA_VERSION,
                follow: cfg.clone(),
                cycle_s: rig.cycle_s,
                rig: opts.rig_path.clone(),
                rate_hz: rig.mocap.rate_hz,
            };
            let l = super::session::SessionLog::create(p, &header, 1 << 16, opts.overwrite_log)?;
            tracing::info!(path = %p.display(), "recording the session");
            Some(l)
        }
        None => None,
    };
    let (line_tx, line_rx) = bounded::<Line>(256);
    let timeout = cfg.robot_timeout_s;
    let log_path = opts.log.clone();
    let logger = std::thread::Builder::new()
        .name("robcap-daemon-log".into())
        .spawn(move || log_lines(line_rx, timeout, log_path))
        .map_err(|e| IpcError::Wait {
            what: "cannot start the log thread".into(),
            detail: e.to_string(),
        })?;
    let mut notices_dropped = 0u64;
    let mut say = |line: Line| {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = line_tx.try_send(line) {
            notices_dropped += 1;
        }
    };
    // Preallocated figures: an hour at 250 Hz; beyond that they stop accumulating.
    let mut core = Daemon::new(
        rig,
        cfg.clone(),
        Settings {
            clock: opts.clock,
            enable: opts.enable,
            record_ticks: 1_000_000,
        },
    );
    let mut log_failure_reported = false;
    let stop_limit = Duration::from_secs(30);
    let mut stop_deadline: Option<u64> = None;
    let mut spins = 0u32;
    let woken = super::Wake::new(&node)?;

    let mut stages = Stages::new();
    let cycle_ns = (rig.cycle_s * 1e9).round() as u64;

    loop {
        let now = monotonic_ns();
        // joint state in → markers → commands → step → set-point out
        while let Ok(Some(s)) = joint_sub.receive() {
            core.joint_state(&s, now);
        }
        while let Ok(Some(s)) = marker_sub.receive() {
            core.marker_frame(&s, now);
        }
        while let Ok(Some(s)) = command_sub.receive() {
            core.command(&s);
        }
        if core.due(now) {
            let start = monotonic_ns();
            stages.drain.record_ns(start.saturating_sub(now));
            stages.tick_started(start, cycle_ns);
            let mut probe = StageClock {
                last_ns: start,
                hist: &mut stages.controller,
            };
            let answer = core.tick_probed(start, &mut probe);
            let computed = probe.last_ns;
            if let Some(sp) = answer {
                let _ = setpoint_pub.send_copy(sp);
                let _ = setpoint_ready.notify();
                if sp.joint_stamp_ns != 0 {
                    stages
                        .cycle_reply
                        .record_ns(monotonic_ns().saturating_sub(sp.joint_stamp_ns));
                }
            }
            for g in core.globals() {
                let _ = global_pub.send_copy(*g);
            }
            if let Some(l) = &log {
                for g in core.globals() {
                    l.record(super::session::Record::Markers(core.marker_log(g)));
                }
                l.record(super::session::Record::Tick(*core.tick_log()));
                if !log_failure_reported && l.failed() {
                    log_failure_reported = true;
                    say(Line::SessionLogFailed);
                }
            }
            let _ = status_pub.send_copy(core.finish(monotonic_ns()));
            let done = monotonic_ns();
            stages.publish.record_ns(done.saturating_sub(computed));
            stages.tick.record_ns(done.saturating_sub(now));
            for n in core.notices() {
                say(Line::Core(*n));
            }
            if stop_deadline.is_some() && core.at_rest() {
                break;
            }
        }
        let now = monotonic_ns();
        if stop_deadline.is_some_and(|d| now > d) {
            tracing::error!("the arm did not come to rest within {stop_limit:?}; exiting");
            break;
        }
        // A termination request (SIGINT, SIGTERM) starts the stop; any other interruption
        // (SIGCONT after a freeze) is not one (audit H2).
        let terminate = if opts.busy_poll {
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            spins % 1024 == 0
                && matches!(
                    node.wait(Duration::ZERO),
                    Err(iceoryx2::node::NodeWaitFailure::TerminationRequest)
                )
        } else {
            // until the driver's notification, the silence deadline (robot clock) or the
            // next cycle (timer clock)
            let wake = core.next_wake(now).saturating_sub(now);
            !woken.wait(&joint_ready, Duration::from_nanos(wake))?
        };
        if terminate && stop_deadline.is_none() {
            say(Line::Terminating);
            core.shut_down();
            stop_deadline = Some(now + stop_limit.as_nanos() as u64);
        }
    }
    drop(line_tx);
    let _ = logger.join();
    tracing::info!("arm at rest; daemon exits");

    let (written, dropped, log_error) = match log {
        Some(l) => {
            let path = l.path.clone();
            let end = l.finish();
            if end.dropped > 0 {
                tracing::warn!(
                    dropped = end.dropped,
                    "the session log fell behind or failed: {} records were dropped",
                    end.dropped
                );
            }
            match &end.error {
                Some(e) => tracing::error!("{e}"),
                None => {
                    tracing::info!(path = %path.display(), records = end.written, "session log closed")
                }
            }
            (end.written, end.dropped, end.error.map(|e| e.to_string()))
        }
        None => (0, 0, None),
    };
    let mut summary = core.summary();
    summary.notices_dropped += notices_dropped;
    summary.realtime_refusals = refusals;
    summary.log_records_written = written;
    summary.log_records_dropped = dropped;
    summary.log_error = log_error;
    stages.into_summary(&mut summary);
    if let Some(path) = &opts.summary {
        super::write_json(path, &summary)?;
    }
    Ok(summary)
}
