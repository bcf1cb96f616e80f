//! The simulated rig as separate processes over the services the real hardware uses:
//! `robcap sim-driver` (a robot that follows set-points with a servo lag within its limits
//! and publishes its joint state each cycle) and `robcap sim-mocap` (plays a recording as the
//! subject and publishes what the moving bar would see, given the robot state it reads).

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;
use nalgebra::Point3;
use serde::Serialize;

use super::messages::*;
use super::{
    clean_dead_nodes, latest, listener, node, notifier, publisher, subscriber, wait_for, IpcError,
    IpcResult, Role,
};
use crate::config::rig::Rig;
use crate::sim::closed_loop::truth_at;
use crate::sim::mocap::MocapSim;
use crate::sim::subject::Trajectory;

/// What the simulated driver measured of the daemon, from outside it: how its cycles were
/// answered, and how long an answer took.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DriverSummary {
    /// Cycles from the first answered one to the last.
    pub cycles: u64,
    /// Cycles answered by exactly one set-point carrying the cycle's joint-state stamp.
    pub answered_once: u64,
    /// Cycles that got no answer before the next began.
    pub unanswered: u64,
    /// Cycles answered twice or more.
    pub answered_more_than_once: u64,
    /// Set-points answering an older cycle (arrived after the next cycle began).
    pub late_answers: u64,
    /// From publishing the joint state to receiving its answer (µs).
    pub answer_latency_us: crate::core::stats::Percentiles,
    /// Cycles the driver itself started late (this machine did not run it in time).
    pub driver_overruns: u64,
}

/// Runs the simulated driver until SIGINT/SIGTERM, at the rig's robot cycle, the way an RSI
/// robot does: each cycle it publishes the measured joint state (and notifies), then waits
/// for the set-point answering it until the next cycle; the arm follows the answer with a
/// servo lag, within its joint limits.
pub fn run_driver(
    rig: &Rig,
    prefix: &str,
    servo_lag_s: f64,
    summary: Option<PathBuf>,
) -> IpcResult<DriverSummary> {
    let cycle_s = rig.cycle_s;
    let cycle_ns = (cycle_s * 1e9).round() as u64;
    // a closed terminal must not end the process that moves the arm
    super::ignore_hangup();
    clean_dead_nodes();
    let names = ServiceNames::new(prefix);
    let node = node("robcap-sim-driver")?;
    let Some((joint_pub, joint_ready, setpoint_sub, setpoint_ready)) = wait_for(&node, || {
        Ok((
            publisher::<JointState>(&node, &names.joint_state, 2, Role::Peer)?,
            notifier(&node, &names.joint_state, Role::Peer)?,
            subscriber::<SetPointMsg>(&node, &names.setpoint, 1, Role::Peer)?,
            listener(&node, &names.setpoint, Role::Peer)?,
        ))
    })?
    else {
        return Ok(empty_driver_summary());
    };
    let mut q = rig.start_q;
    let mut qd = [0.0; JOINTS];
    let mut target = q;
    let alpha = 1.0 - (-cycle_s / servo_lag_s.max(1e-6)).exp();
    let mut seq = 0u64;
    let mut last_sp = 0u64;
    let (mut cycles, mut once, mut none, mut more, mut late, mut overruns) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    // cycles without an answer since the last answered one: counted once an answer
    // follows, so that the daemon's start and exit are not counted against it
    let mut pending_none = 0u64;
    let mut latency_us: Vec<f64> = Vec::with_capacity(1 << 20);
    tracing::info!(
        prefix,
        cycle_ms = cycle_s * 1e3,
        servo_lag_ms = servo_lag_s * 1e3,
        "simulated driver ready at the start pose"
    );
    let woken = super::Wake::new(&node)?;
    let mut running = true;
    let mut cycle_start = monotonic_ns();
    while running {
        seq += 1;
        let stamp = monotonic_ns();
        // `last_sp` is the set-point the servo is moving to: told back as applied
        let _ = joint_pub.send_copy(JointState::new(seq, stamp, q, qd).applied(last_sp));
        let _ = joint_ready.notify();
        let next = cycle_start + cycle_ns;
        let mut answers = 0u64;
        loop {
            while let Ok(Some(sp)) = setpoint_sub.receive() {
                let sp = *sp;
                let finite = sp.positions_rad.iter().all(|v| v.is_finite());
                if sp.schema != SCHEMA_VERSION || sp.sequence <= last_sp || !finite {
                    continue;
                }
                last_sp = sp.sequence;
                target = sp.positions_rad;
                if sp.joint_stamp_ns == stamp {
                    answers += 1;
                    if answers == 1 && latency_us.len() < latency_us.capacity() {
                        latency_us.push(monotonic_ns().saturating_sub(stamp) as f64 * 1e-3);
                    }
                } else if sp.joint_stamp_ns != 0 {
                    late += 1;
                }
            }
            let now = monotonic_ns();
            if now >= next || !running {
                break;
            }
            running = woken.wait(&setpoint_ready, Duration::from_nanos(next - now))?;
        }
        match answers {
            0 => pending_none += 1,
            n => {
                cycles += pending_none + 1;
                none += pending_none;
                pending_none = 0;
                if n == 1 {
                    once += 1;
                } else {
                    more += 1;
                }
            }
        }
        cycle_start = next;
        let now = monotonic_ns();
        if now >= cycle_start + cycle_ns {
            // this process was not run in time: start the next cycle now, do not burst
            overruns += 1;
            cycle_start = now;
        }
        for i in 0..JOINTS {
            let l = &rig.chain.joints[i].limits;
            let next = (q[i] + (target[i] - q[i]) * alpha).clamp(l.min_rad, l.max_rad);
            qd[i] = (next - q[i]) / cycle_s;
            q[i] = next;
        }
    }
    let s = DriverSummary {
        cycles,
        answered_once: once,
        unanswered: none,
        answered_more_than_once: more,
        late_answers: late,
        answer_latency_us: crate::core::stats::percentiles(&mut latency_us),
        driver_overruns: overruns,
    };
    tracing::info!(
        cycles,
        answered_once = once,
        unanswered = none,
        answered_more_than_once = more,
        p99_us = s.answer_latency_us.p99,
        "simulated driver exits"
    );
    if let Some(path) = summary {
        super::write_json(&path, &s)?;
    }
    Ok(s)
}

fn empty_driver_summary() -> DriverSummary {
    DriverSummary {
        cycles: 0,
        answered_once: 0,
        unanswered: 0,
        answered_more_than_once: 0,
        late_answers: 0,
        answer_latency_us: crate::core::stats::percentiles(&mut []),
        driver_overruns: 0,
    }
}

/// The subject's truth as the simulated Mocap saw it, written at the end of a recording.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MocapSummary {
    pub frames: usize,
    pub duration_s: f64,
    /// Frames where the true marker was inside the nominal volume of the bar (as it was).
    pub in_nominal_fraction: f64,
    pub in_operational_fraction: f64,
    pub visible_fraction: f64,
    pub centring_error_mm: crate::core::stats::Percentiles,
    /// Frames where the driver's joint state had not yet arrived (the bar assumed at start).
    pub frames_without_robot: usize,
    /// The first frame's exposure (ns, CLOCK_MONOTONIC); frame k (sequence k) was exposed
    /// at this + (k − 1) / rate: the truth a bridge's exposure estimates are checked against.
    pub first_exposure_ns: u64,
    /// Frames a sink dropped on purpose (`sim-coda --drop-every`).
    pub dropped_on_purpose: u64,
}

/// Where the simulated Mocap's frames go.
pub enum MocapOutput {
    /// robcap's marker service (`sim-mocap`).
    Markers,
    /// CODA RTnet datagrams over UDP, as a CX1 sends them (`sim-coda`).
    Coda(Box<super::coda::CodaSink>),
}

enum Sink {
    Markers(iceoryx2::port::publisher::Publisher<ipc::Service, MarkerFrame, ()>),
    Coda(Box<super::coda::CodaSink>),
}

/// Plays `traj` (already placed in F) and exits at its end.
pub fn run_mocap(
    rig: &Rig,
    traj: &Trajectory,
    prefix: &str,
    seed: u64,
    summary: Option<PathBuf>,
    truth_csv: Option<PathBuf>,
    output: MocapOutput,
) -> IpcResult<MocapSummary> {
    super::ignore_hangup();
    clean_dead_nodes();
    let names = ServiceNames::new(prefix);
    let node = node("robcap-sim-mocap")?;
    let Some((mut sink, joint_sub)) = wait_for(&node, || {
        let sink = match &output {
            MocapOutput::Markers => Some(Sink::Markers(publisher::<MarkerFrame>(
                &node,
                &names.markers,
                2,
                Role::Peer,
            )?)),
            MocapOutput::Coda(_) => None,
        };
        Ok((
            sink,
            subscriber::<JointState>(&node, &names.joint_state, 2, Role::Peer)?,
        ))
    })?
    else {
        return Err(IpcError::Wait {
            what: "the simulated Mocap".into(),
            detail: "stopped before the daemon created its services".into(),
        });
    };
    if let MocapOutput::Coda(c) = output {
        sink = Some(Sink::Coda(c));
    }
    let mut mocap = MocapSim::new(rig.mocap.clone(), 1, seed);
    let period = 1.0 / rig.mocap.rate_hz;
    let t0 = monotonic_ns();
    let mut q = rig.start_q;
    let mut pending: VecDeque<(u64, MarkerFrame)> = VecDeque::new();
    let (mut frames, mut with_truth, mut inside, mut inside_op, mut seen, mut no_robot) =
        (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
    let mut robot_seen = false;
    let mut errs: Vec<f64> = Vec::new();
    let table = |e: csv::Error| {
        IpcError::from(crate::io::OutputError::new(
            &truth_csv.clone().unwrap_or_default(),
            e,
        ))
    };
    let mut rows = crate::io::csv::Table::new([
        "t_s",
        "marker_x_m",
        "marker_y_m",
        "marker_z_m",
        "in_nominal",
        "seen",
    ])
    .map_err(table)?;
    let mut row_error = None;
    let mut seq = 0u64;
    let centre = rig.mocap.nominal.centre();
    tracing::info!(
        prefix,
        rate_hz = rig.mocap.rate_hz,
        duration_s = traj.duration_s(),
        "simulated Mocap plays the subject"
    );
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(super::wait_error("cannot create the WaitSet"))?;
    let guard = waitset
        .attach_interval(Duration::from_secs_f64(period.min(0.004)))
        .map_err(super::wait_error("cannot attach the WaitSet interval"))?;
    let mut next_exposure = 0.0;
    let r = super::run_waitset(&waitset, |id| {
        if !id.has_event_from(&guard) {
            return CallbackProgression::Continue;
        }
        if let Some(js) = latest(&joint_sub) {
            if js.schema == SCHEMA_VERSION && js.positions_rad.iter().all(|v| v.is_finite()) {
                q = js.positions_rad;
                robot_seen = true;
            }
        }
        let now = monotonic_ns();
        let t = (now - t0) as f64 * 1e-9;
        if t > traj.duration_s() {
            return CallbackProgression::Stop;
        }
        while next_exposure <= t {
            frames += 1;
            no_robot += !robot_seen as usize;
            let cam = rig.camera_pose(&q);
            let exposure_ns = t0 + (next_exposure * 1e9) as u64;
            let mut f = MarkerFrame::empty();
            f.exposure_ns = exposure_ns;
            f.count = 1;
            if let Some(p_f) = truth_at(traj, next_exposure) {
                with_truth += 1;
                let p_c = (cam.inverse() * Point3::from(p_f)).coords;
                inside += rig.mocap.nominal.contains(&p_c) as usize;
                inside_op += rig.mocap.operational.contains(&p_c) as usize;
                errs.push((p_c - centre).norm() * 1e3);
                let obs = mocap.observe(next_exposure, 0, &p_c);
                if let Some(p) = obs.position {
                    seen += 1;
                    f.positions_m[0] = [p.x, p.y, p.z];
                    f.valid[0] = 1;
                }
                if let Err(e) = rows.row([
                    format!("{next_exposure:.4}"),
                    format!("{:.5}", p_c.x),
                    format!("{:.5}", p_c.y),
                    format!("{:.5}", p_c.z),
                    (rig.mocap.nominal.contains(&p_c) as u8).to_string(),
                    (obs.position.is_some() as u8).to_string(),
                ]) {
                    row_error.get_or_insert(e);
                }
            }
            seq += 1;
            f.sequence = seq;
            pending.push_back((exposure_ns + (rig.mocap.latency_s * 1e9) as u64, f));
            next_exposure += period;
        }
        while pending.front().is_some_and(|(arrival, _)| *arrival <= now) {
            if let Some((_, f)) = pending.pop_front() {
                match sink.as_mut() {
                    Some(Sink::Markers(p)) => {
                        let _ = p.send_copy(f);
                    }
                    Some(Sink::Coda(c)) => c.send(&f),
                    None => {}
                }
            }
        }
        CallbackProgression::Continue
    });
    // the frames still in flight (the Mocap's latency) are delivered, not lost
    while let Some((arrival, f)) = pending.pop_front() {
        let now = monotonic_ns();
        if arrival > now {
            std::thread::sleep(Duration::from_nanos(arrival - now));
        }
        match sink.as_mut() {
            Some(Sink::Markers(p)) => {
                let _ = p.send_copy(f);
            }
            Some(Sink::Coda(c)) => c.send(&f),
            None => {}
        }
    }
    tracing::info!(?r, frames, "simulated Mocap finished the recording");
    let n = with_truth.max(1) as f64;
    let s = MocapSummary {
        frames,
        duration_s: traj.duration_s(),
        in_nominal_fraction: inside as f64 / n,
        in_operational_fraction: inside_op as f64 / n,
        visible_fraction: seen as f64 / n,
        centring_error_mm: crate::core::stats::percentiles(&mut errs),
        frames_without_robot: no_robot,
        first_exposure_ns: t0,
        dropped_on_purpose: match &sink {
            Some(Sink::Coda(c)) => c.dropped,
            _ => 0,
        },
    };
    if let Some(path) = &truth_csv {
        if let Some(e) = row_error {
            return Err(table(e));
        }
        super::write_output(path, rows.finish().map_err(table)?.as_bytes())?;
    }
    if let Some(path) = summary {
        super::write_json(&path, &s)?;
    }
    Ok(s)
}
