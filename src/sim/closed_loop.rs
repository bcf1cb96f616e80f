//! The closed loop on a simulated clock: a robot that follows set-points with a servo lag,
//! the mobile Mocap's measurements of a subject moving as recorded, and the very
//! [`Controller`] the daemon runs. As fast as the CPU allows, deterministic.

use std::collections::VecDeque;

use nalgebra::{Point3, Vector3};

use crate::config::rig::Rig;
use crate::control::{
    FollowConfig, MarkerSample, Report, RobotState, SetPoint, SolverReport, State, TickInputs,
};
use crate::core::kinematics::{Joints, N_JOINTS};
use crate::sim::mocap::MocapSim;
use crate::sim::subject::Trajectory;

#[derive(Debug, Clone, PartialEq)]
pub struct LoopOptions {
    /// The robot's first-order lag behind its set-point (s).
    pub servo_lag_s: f64,
    pub mocap_seed: u64,
    /// `false`: the bar stands still at the start pose (the fixed-Mocap case).
    pub follow: bool,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self {
            servo_lag_s: 0.03,
            mocap_seed: 1,
            follow: true,
        }
    }
}

/// One tick of the simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    pub t: f64,
    pub state: State,
    pub solver: SolverReport,
    /// The true marker in C (None during a gap of the recording).
    pub marker_c: Option<Vector3<f64>>,
    pub in_nominal: bool,
    pub in_operational: bool,
    /// True distance of the marker from the volume's centre (m).
    pub centring_error_m: Option<f64>,
    pub separation_m: Option<f64>,
    pub setpoint: SetPoint,
    /// Finite-difference jerk of the set-point over the last cycle.
    pub jerk: Joints,
    pub q_actual: Joints,
}

pub struct LoopResult {
    pub records: Vec<TickRecord>,
    /// Mocap exposures with a defined true marker, and how many of them were seen.
    pub exposures: usize,
    pub seen: usize,
    pub cycle_s: f64,
}

/// The true marker position at time `t`, linearly interpolated; `None` in a gap.
pub fn truth_at(traj: &Trajectory, t: f64) -> Option<Vector3<f64>> {
    let x = t * traj.rate_hz;
    if x.is_nan() || x < 0.0 {
        return None;
    }
    let i = x.floor() as usize;
    let a = (*traj.positions.get(i)?)?;
    match traj.positions.get(i + 1) {
        Some(Some(b)) => Some(a + (b - a) * (x - i as f64)),
        Some(None) => None,
        None => (x - i as f64 <= 1e-9).then_some(a),
    }
}

/// Runs the loop over the trajectory's duration.
pub fn run(rig: &Rig, cfg: &FollowConfig, traj: &Trajectory, opts: &LoopOptions) -> LoopResult {
    let dt = rig.cycle_s;
    let centre = rig.mocap.nominal.centre();
    let mut ctl = rig.controller(cfg.clone());
    let mut mocap = MocapSim::new(rig.mocap.clone(), 1, opts.mocap_seed);
    let n_ticks = (traj.duration_s() / dt).floor() as usize;
    let mut q_act = rig.start_q;
    let mut qd_act = [0.0; N_JOINTS];
    let alpha = 1.0 - (-dt / opts.servo_lag_s.max(1e-6)).exp();
    let mocap_dt = 1.0 / rig.mocap.rate_hz;
    let mut next_exposure = 0.0;
    let mut pending: VecDeque<(f64, MarkerSample)> = VecDeque::new();
    let mut delivered: Vec<MarkerSample> = Vec::with_capacity(16);
    let mut records = Vec::with_capacity(n_ticks);
    let (mut exposures, mut seen) = (0usize, 0usize);
    let mut last_qdd = [0.0; N_JOINTS];
    for k in 0..n_ticks {
        let now = k as f64 * dt;
        // Exposures up to now, seen from where the bar actually is.
        while next_exposure <= now + 1e-12 {
            let cam = rig.camera_pose(&q_act);
            if let Some(p_f) = truth_at(traj, next_exposure) {
                let p_c = cam.inverse() * Point3::from(p_f);
                let obs = mocap.observe(next_exposure, 0, &p_c.coords);
                exposures += 1;
                if let Some(p) = obs.position {
                    seen += 1;
                    pending.push_back((
                        obs.arrival_s,
                        MarkerSample {
                            exposure_s: obs.exposure_s,
                            position_c: p,
                            bar_pose: None,
                        },
                    ));
                }
            }
            next_exposure += mocap_dt;
        }
        delivered.clear();
        while pending
            .front()
            .is_some_and(|(arrival, _)| *arrival <= now + 1e-12)
        {
            if let Some((_, m)) = pending.pop_front() {
                delivered.push(m);
            }
        }
        let (report, setpoint) = if opts.follow {
            let r: Report = ctl.step(&TickInputs {
                now,
                markers: &delivered,
                robot: Some(RobotState {
                    stamp_s: now,
                    q: q_act,
                    qd: qd_act,
                }),
                enable: true,
                held: None,
            });
            (Some(r), r.setpoint)
        } else {
            (
                None,
                SetPoint {
                    q: rig.start_q,
                    qd: [0.0; N_JOINTS],
                    qdd: [0.0; N_JOINTS],
                },
            )
        };
        let cam = rig.camera_pose(&q_act);
        let marker_c = truth_at(traj, now).map(|p| (cam.inverse() * Point3::from(p)).coords);
        let jerk: Joints = std::array::from_fn(|i| {
            if k == 0 {
                0.0
            } else {
                (setpoint.qdd[i] - last_qdd[i]) / dt
            }
        });
        last_qdd = setpoint.qdd;
        records.push(TickRecord {
            t: now,
            state: report.map_or(State::Idle, |r| r.state),
            solver: report.map_or(SolverReport::None, |r| r.solver),
            marker_c,
            in_nominal: marker_c.is_some_and(|p| rig.mocap.nominal.contains(&p)),
            in_operational: marker_c.is_some_and(|p| rig.mocap.operational.contains(&p)),
            centring_error_m: marker_c.map(|p| (p - centre).norm()),
            separation_m: marker_c.map(|p| p.norm()),
            setpoint,
            jerk,
            q_actual: q_act,
        });
        // The robot follows its set-point with a lag, within its position limits.
        for i in 0..N_JOINTS {
            let l = &rig.chain.joints[i].limits;
            let q_new = (q_act[i] + (setpoint.q[i] - q_act[i]) * alpha).clamp(l.min_rad, l.max_rad);
            qd_act[i] = (q_new - q_act[i]) / dt;
            q_act[i] = q_new;
        }
    }
    LoopResult {
        records,
        exposures,
        seen,
        cycle_s: dt,
    }
}
