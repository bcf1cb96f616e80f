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
use super::{clean_dead_nodes, latest, node, publisher, subscriber, IpcError, IpcResult};
use crate::config::rig::Rig;
use crate::sim::closed_loop::truth_at;
use crate::sim::mocap::MocapSim;
use crate::sim::subject::Trajectory;

/// Runs the simulated driver until SIGINT/SIGTERM, at the rig's robot cycle.
pub fn run_driver(rig: &Rig, prefix: &str, servo_lag_s: f64) -> IpcResult<()> {
    let cycle_s = rig.cycle_s;
    clean_dead_nodes();
    let names = ServiceNames::new(prefix);
    let node = node("robcap-sim-driver")?;
    let joint_pub = publisher::<JointState>(&node, &names.joint_state, 2)?;
    let setpoint_sub = subscriber::<SetPointMsg>(&node, &names.setpoint, 1)?;
    let mut q = rig.start_q;
    let mut qd = [0.0; JOINTS];
    let mut target = q;
    let alpha = 1.0 - (-cycle_s / servo_lag_s.max(1e-6)).exp();
    let mut seq = 0u64;
    let mut last_sp = 0u64;
    tracing::info!(
        prefix,
        cycle_ms = cycle_s * 1e3,
        servo_lag_ms = servo_lag_s * 1e3,
        "simulated driver ready at the start pose"
    );
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(super::iox("WaitSet"))?;
    let guard = waitset
        .attach_interval(Duration::from_secs_f64(cycle_s))
        .map_err(super::iox("WaitSet interval"))?;
    let r = super::run_waitset(&waitset, |id| {
        if id.has_event_from(&guard) {
            if let Some(sp) = latest(&setpoint_sub) {
                let finite = sp.positions_rad.iter().all(|v| v.is_finite());
                if sp.schema == SCHEMA_VERSION && sp.sequence > last_sp && finite {
                    last_sp = sp.sequence;
                    target = sp.positions_rad;
                }
            }
            for i in 0..JOINTS {
                let l = &rig.chain.joints[i].limits;
                let next = (q[i] + (target[i] - q[i]) * alpha).clamp(l.min_rad, l.max_rad);
                qd[i] = (next - q[i]) / cycle_s;
                q[i] = next;
            }
            seq += 1;
            let _ = joint_pub.send_copy(JointState::new(seq, monotonic_ns(), q, qd));
        }
        CallbackProgression::Continue
    });
    tracing::info!(?r, "simulated driver exits");
    Ok(())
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
}

/// Plays `traj` (already placed in F) and exits at its end.
pub fn run_mocap(
    rig: &Rig,
    traj: &Trajectory,
    prefix: &str,
    seed: u64,
    summary: Option<PathBuf>,
    truth_csv: Option<PathBuf>,
) -> IpcResult<MocapSummary> {
    clean_dead_nodes();
    let names = ServiceNames::new(prefix);
    let node = node("robcap-sim-mocap")?;
    let marker_pub = publisher::<MarkerFrame>(&node, &names.markers, 2)?;
    let joint_sub = subscriber::<JointState>(&node, &names.joint_state, 2)?;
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
        .map_err(super::iox("WaitSet"))?;
    let guard = waitset
        .attach_interval(Duration::from_secs_f64(period.min(0.004)))
        .map_err(super::iox("WaitSet interval"))?;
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
                let _ = marker_pub.send_copy(f);
            }
        }
        CallbackProgression::Continue
    });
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
