//! `robcap daemon`: the follow controller as a real-time process. One tick per robot cycle,
//! woken by an iceoryx2 WaitSet interval (or busy-polling on a dedicated core); each tick
//! drains the marker, joint-state and command services, runs [`Controller::step`] and
//! publishes the set-point, a status and the markers in the global frame. SIGINT/SIGTERM
//! bring the arm to rest within its limits before the process exits.

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;
use nalgebra::{Point3, Vector3};
use serde::Serialize;

use super::messages::*;
use super::{clean_dead_nodes, iox, node, publisher, subscriber, IpcError, IpcResult};
use crate::config::rig::Rig;
use crate::control::{
    Controller, FollowConfig, MarkerSample, Report, RobotState, State, TickInputs,
};
use crate::core::stats::{percentiles, Percentiles};

#[derive(Debug, Clone)]
pub struct DaemonOptions {
    pub prefix: String,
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

fn state_code(s: State) -> u32 {
    StateCode::from(s).0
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
    pub duration_s: f64,
    pub states_s: std::collections::BTreeMap<String, f64>,
    /// While a track existed: the estimated marker inside the nominal volume.
    pub in_nominal_fraction: f64,
    pub centring_error_mm: Percentiles,
    pub tick_compute_us: Percentiles,
    /// From the marker's exposure to the publication of the set-point it fed (ms).
    pub end_to_end_latency_ms: Percentiles,
    /// Ticks that started more than one cycle late.
    pub late_ticks: u64,
    pub markers_received: u64,
    pub markers_rejected: u64,
    pub joint_states_received: u64,
    pub ignored_messages: u64,
    pub realtime_refusals: Vec<String>,
    pub log_records_written: u64,
    /// Records the writer could not keep up with (or could not write): reported, never waited for.
    pub log_records_dropped: u64,
    /// Why the session log stopped being written, if it did (a full disk).
    pub log_error: Option<String>,
}

/// Runs the daemon until SIGINT/SIGTERM, then stops the arm and returns the summary.
pub fn run(rig: &Rig, cfg: &FollowConfig, opts: &DaemonOptions) -> IpcResult<DaemonSummary> {
    let refusals = realtime(opts.cpu, opts.fifo_priority, opts.lock_memory);
    // in both wake-up modes: a closed terminal must not end the process driving the arm
    super::ignore_hangup();
    clean_dead_nodes();
    let names = ServiceNames::new(&opts.prefix);
    let node = node("robcap-daemon")?;
    // The set-point service admits one publisher: a second daemon fails here. Only a full
    // publisher slot means that; any other failure (a name too long, a permission) is
    // reported as what it is.
    let setpoint_pub = publisher::<SetPointMsg>(&node, &names.setpoint, 1).map_err(|e| {
        if e.to_string().contains("ExceedsMaxSupportedPublishers") {
            IpcError::SecondDaemon {
                service: names.setpoint.clone(),
                detail: e.to_string(),
            }
        } else {
            e
        }
    })?;
    let status_pub = publisher::<Status>(&node, &names.status, 1)?;
    let global_pub = publisher::<GlobalMarkers>(&node, &names.global_markers, 1)?;
    let marker_sub = subscriber::<MarkerFrame>(&node, &names.markers, 2)?;
    let joint_sub = subscriber::<JointState>(&node, &names.joint_state, 2)?;
    let command_sub = subscriber::<Command>(&node, &names.command, 4)?;
    tracing::info!(prefix = %opts.prefix, cycle_ms = rig.cycle_s * 1e3, robot = %rig.chain.name, mocap = %rig.mocap.name, busy_poll = opts.busy_poll, enabled = opts.enable, "daemon ready; services {}, {}, {}", names.markers, names.joint_state, names.setpoint);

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
    let centre = rig.mocap.nominal.centre();
    let mut ctl = rig.controller(cfg.clone());
    let t0 = monotonic_ns();
    let secs = |ns: u64| (ns as i128 - t0 as i128) as f64 * 1e-9;
    let cycle_ns = (rig.cycle_s * 1e9) as u64;
    // Preallocated records: an hour at 250 Hz; beyond that the figures stop accumulating.
    let cap = 1_000_000;
    let mut tick_us: Vec<f64> = Vec::with_capacity(cap);
    let mut age_ms: Vec<f64> = Vec::with_capacity(cap);
    let mut err_mm: Vec<f64> = Vec::with_capacity(cap);
    let mut states = [0u64; 5];
    let (mut tracked, mut inside) = (0u64, 0u64);
    let mut enable = opts.enable;
    let mut last_joint: Option<RobotState> = None;
    // The newest joint-state stamp and marker exposure seen (ns), and the last command.
    let (mut last_joint_stamp, mut last_marker_exposure, mut last_cmd_seq) = (0u64, 0u64, 0u64);
    let mut newest_exposure: Option<u64> = None;
    let (mut markers_rx, mut rejected, mut joints_rx, mut ignored, mut late) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut seq = 0u64;
    let mut last_state = State::Idle;
    let mut log_failure_reported = false;
    let mut next_deadline = monotonic_ns();
    let mut frames = [MarkerFrame::empty(); MAX_MARKERS];
    let mut batch = [MarkerSample {
        exposure_s: 0.0,
        position_c: Vector3::zeros(),
        bar_pose: None,
    }; MAX_MARKERS];

    let mut tick = |enable: bool, ctl: &mut Controller| -> Report {
        let start = monotonic_ns();
        if start > next_deadline + cycle_ns {
            late += 1;
        }
        next_deadline = start.max(next_deadline) + cycle_ns;
        // Joint state: the newest, in order.
        while let Ok(Some(s)) = joint_sub.receive() {
            let m = *s;
            // Ordered by time, not by sequence: a restarted driver starts its sequence
            // again, but its stamps move on; a duplicate or an older state is ignored.
            // A non-finite state is the driver's error: ignored and counted (audit M4); if
            // no good state follows, the stale-state stop brings the arm to rest.
            let finite = m
                .positions_rad
                .iter()
                .chain(&m.velocities_rad_s)
                .all(|v| v.is_finite());
            if m.schema != SCHEMA_VERSION || !finite || m.stamp_ns <= last_joint_stamp {
                ignored += 1;
                continue;
            }
            last_joint_stamp = m.stamp_ns;
            joints_rx += 1;
            last_joint = Some(RobotState {
                stamp_s: secs(m.stamp_ns),
                q: m.positions_rad,
                qd: m.velocities_rad_s,
            });
        }
        // Markers: every new frame, oldest first.
        let mut n = 0;
        let mut nf = 0;
        while let Ok(Some(s)) = marker_sub.receive() {
            let f = *s;
            // A frame is taken only whole and sane: a count a message cannot hold or a
            // non-finite position of a valid marker is the peer's error (audit M4).
            let sane = (f.count as usize) <= MAX_MARKERS
                && (0..(f.count as usize).min(MAX_MARKERS))
                    .all(|k| f.valid[k] != 1 || f.positions_m[k].iter().all(|v| v.is_finite()));
            if f.schema != SCHEMA_VERSION || !sane || f.exposure_ns <= last_marker_exposure {
                ignored += 1;
                continue;
            }
            last_marker_exposure = f.exposure_ns;
            markers_rx += 1;
            if f.count >= 1 && f.valid[0] == 1 && n < MAX_MARKERS {
                let p = f.positions_m[0];
                batch[n] = MarkerSample {
                    exposure_s: secs(f.exposure_ns),
                    position_c: Vector3::new(p[0], p[1], p[2]),
                    bar_pose: None,
                };
                n += 1;
                newest_exposure = Some(f.exposure_ns);
            }
            if nf < MAX_MARKERS {
                frames[nf] = f;
                nf += 1;
            }
        }
        let now_ns = monotonic_ns();
        let now = secs(now_ns);
        let r = ctl.step(&TickInputs {
            now,
            markers: &batch[..n],
            robot: last_joint,
            enable,
        });
        // The frames in F, each with the bar pose at its exposure (after the step, whose joint
        // history now covers this tick).
        for f in &frames[..nf] {
            let Some(cam) = ctl.bar_pose_at(secs(f.exposure_ns)) else {
                continue;
            };
            let mut g = GlobalMarkers {
                schema: SCHEMA_VERSION,
                count: f.count,
                sequence: f.sequence,
                exposure_ns: f.exposure_ns,
                positions_m: [[0.0; 3]; MAX_MARKERS],
                valid: f.valid,
            };
            for k in 0..(f.count as usize).min(MAX_MARKERS) {
                let q = cam * Point3::from(Vector3::from(f.positions_m[k]));
                g.positions_m[k] = [q.x, q.y, q.z];
            }
            let _ = global_pub.send_copy(g);
            if let Some(l) = &log {
                l.record(super::session::Record::Markers(
                    super::session::MarkersLog {
                        exposure_s: secs(f.exposure_ns),
                        count: f.count as usize,
                        positions_m: g.positions_m,
                        valid: g.valid,
                    },
                ));
            }
        }
        if let Some(l) = &log {
            if !log_failure_reported && l.failed() {
                log_failure_reported = true;
                tracing::error!(path = %l.path.display(), "the session log cannot be written (disk full?): recording stopped, the arm keeps being driven; the summary says how much was kept");
            }
            let mut markers = [(0.0, [0.0; 3]); MAX_MARKERS];
            for (m, b) in markers.iter_mut().zip(&batch[..n]) {
                *m = (
                    b.exposure_s,
                    [b.position_c.x, b.position_c.y, b.position_c.z],
                );
            }
            l.record(super::session::Record::Tick(super::session::TickLog {
                now_s: now,
                enable,
                robot: last_joint,
                n_markers: n,
                markers,
                setpoint: r.setpoint,
                state: state_code(r.state),
            }));
        }
        rejected += r.rejected as u64;
        seq += 1;
        let sp = r.setpoint;
        let _ = setpoint_pub.send_copy(SetPointMsg {
            schema: SCHEMA_VERSION,
            state: state_code(r.state),
            sequence: seq,
            stamp_ns: now_ns,
            positions_rad: sp.q,
            velocities_rad_s: sp.qd,
            accelerations_rad_s2: sp.qdd,
        });
        let done = monotonic_ns();
        let age = newest_exposure.map_or(0, |e| done.saturating_sub(e));
        let e = r.centring_error.unwrap_or_else(Vector3::zeros);
        let _ = status_pub.send_copy(Status {
            schema: SCHEMA_VERSION,
            state: state_code(r.state),
            sequence: seq,
            stamp_ns: done,
            centring_error_m: [e.x, e.y, e.z],
            centring_valid: r.centring_error.is_some() as u32,
            solver: SolverCode::from(r.solver).0,
            tick_ns: done - start,
            marker_age_ns: age,
            markers_received: markers_rx,
            markers_rejected: rejected,
        });
        states[state_code(r.state) as usize] += 1;
        if tick_us.len() < cap {
            tick_us.push((done - start) as f64 * 1e-3);
            if n > 0 && r.state == State::Following {
                age_ms.push(age as f64 * 1e-6);
            }
            if let Some(e) = r.centring_error {
                tracked += 1;
                inside += rig.mocap.nominal.contains(&(e + centre)) as u64;
                err_mm.push(e.norm() * 1e3);
            }
        }
        r
    };

    let on_report = |r: &Report, last_state: &mut State| {
        if r.state != *last_state {
            tracing::info!(from = last_state.name(), to = r.state.name(), reason = ?r.stop_reason, "state");
            *last_state = r.state;
        }
    };

    let mut commands = |enable: &mut bool| {
        while let Ok(Some(c)) = command_sub.receive() {
            if c.schema != SCHEMA_VERSION || c.sequence <= last_cmd_seq && last_cmd_seq != 0 {
                continue;
            }
            last_cmd_seq = c.sequence;
            match c.command {
                COMMAND_ENABLE => *enable = true,
                COMMAND_DISABLE => *enable = false,
                other => tracing::warn!(command = other, "unknown command ignored"),
            }
            tracing::info!(enable = *enable, "operator command");
        }
    };

    if opts.busy_poll {
        let mut deadline = monotonic_ns();
        loop {
            while monotonic_ns() < deadline {
                std::hint::spin_loop();
            }
            deadline += cycle_ns;
            commands(&mut enable);
            let r = tick(enable, &mut ctl);
            on_report(&r, &mut last_state);
            if node.wait(Duration::ZERO).is_err() {
                break;
            }
        }
    } else {
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(iox("cannot create the WaitSet"))?;
        let guard = waitset
            .attach_interval(Duration::from_nanos(cycle_ns))
            .map_err(iox(format!(
                "cannot attach the {} ms interval",
                rig.cycle_s * 1e3
            )))?;
        let result = super::run_waitset(&waitset, |id| {
            if id.has_event_from(&guard) {
                commands(&mut enable);
                let r = tick(enable, &mut ctl);
                on_report(&r, &mut last_state);
            }
            CallbackProgression::Continue
        });
        match result {
            Ok(r) => tracing::info!(?r, "shutting down"),
            Err(e) => tracing::error!("WaitSet failed: {e:?}; stopping the arm"),
        }
    }

    // Bring the arm to rest within its limits before leaving.
    let stop_deadline = monotonic_ns() + 30_000_000_000;
    loop {
        let r = tick(false, &mut ctl);
        on_report(&r, &mut last_state);
        let at_rest = r.setpoint.qd.iter().all(|v| v.abs() < 1e-6);
        if (matches!(r.state, State::Idle | State::Faulted) && at_rest)
            || monotonic_ns() > stop_deadline
        {
            break;
        }
        std::thread::sleep(Duration::from_nanos(cycle_ns));
    }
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
    let ticks: u64 = states.iter().sum();
    let summary = DaemonSummary {
        ticks,
        duration_s: ticks as f64 * rig.cycle_s,
        states_s: State::ALL
            .iter()
            .map(|s| {
                (
                    s.name().to_string(),
                    states[state_code(*s) as usize] as f64 * rig.cycle_s,
                )
            })
            .collect(),
        in_nominal_fraction: if tracked > 0 {
            inside as f64 / tracked as f64
        } else {
            0.0
        },
        centring_error_mm: percentiles(&mut err_mm),
        tick_compute_us: percentiles(&mut tick_us),
        end_to_end_latency_ms: percentiles(&mut age_ms),
        late_ticks: late,
        markers_received: markers_rx,
        markers_rejected: rejected,
        joint_states_received: joints_rx,
        ignored_messages: ignored,
        realtime_refusals: refusals,
        log_records_written: written,
        log_records_dropped: dropped,
        log_error,
    };
    if let Some(path) = &opts.summary {
        super::write_json(path, &summary)?;
    }
    Ok(summary)
}
