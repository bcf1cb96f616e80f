//! The follow controller: each tick, from the latest marker samples and robot state to a
//! jerk-limited joint set-point that keeps the marker centred in the nominal volume.
//!
//! Pure: time is an input (`now`), nothing is read from a clock or a file, nothing is logged,
//! and once built a tick allocates nothing. The real-time daemon and the offline replay call
//! the same [`Controller::step`].
//!
//! One tick: estimate (Kalman, outlier gate) → predict to when the set-point takes effect →
//! follow law (camera twist) → QP (joint velocities within velocity, acceleration and
//! braking-distance bounds, and a minimum separation) → Ruckig (jerk-limited set-point) →
//! supervisor (idle, following, holding, stopping, faulted).

pub mod estimator;
pub mod qp;
pub mod settings;
pub mod supervisor;

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Rotation3, UnitQuaternion, Vector3, Vector6};
use rsruckig::prelude::*;
use serde::Serialize;

use crate::core::kinematics::{Chain, Joints, N_JOINTS};
use crate::core::mocap::{Aim, Volume};
use estimator::{Estimator, EstimatorSettings, Update};
use qp::{QpPath, QpProblem, QpSolver};
pub use settings::{FollowConfig, FollowSettings, InvalidSetting};
use supervisor::{Action, Event, Mode};
pub use supervisor::{State, StopReason};

/// One marker sample from the mobile Mocap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerSample {
    /// When the frame was exposed (s, the controller's clock).
    pub exposure_s: f64,
    /// The marker in the camera frame C (m).
    pub position_c: Vector3<f64>,
    /// `T_F_C` at exposure from the fixed Mocap's O, A, B, if that source is used; otherwise
    /// the controller computes it from the joint history and the calibrated mount.
    pub bar_pose: Option<Isometry3<f64>>,
}

/// The robot's measured joint state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    pub stamp_s: f64,
    pub q: Joints,
    pub qd: Joints,
}

/// What one tick receives.
#[derive(Debug, Clone, Copy)]
pub struct TickInputs<'a> {
    pub now: f64,
    /// Samples that arrived since the last tick, oldest first.
    pub markers: &'a [MarkerSample],
    pub robot: Option<RobotState>,
    /// The operator's enable.
    pub enable: bool,
    /// Set when the driver says it did not pass this controller's latest set-points on to
    /// the robot (it held, the set-point late or refused): where the plan goes on from — the
    /// position of the last set-point it did pass on, where it holds the arm, at the velocity
    /// the arm has under the hold (`ipc::daemon::sans_io` fills it in). For this tick only.
    pub held: Option<SetPoint>,
}

/// The set-point to the robot driver.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SetPoint {
    pub q: Joints,
    pub qd: Joints,
    pub qdd: Joints,
}

/// How the tick's joint velocities came about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverReport {
    /// No QP this tick (not following).
    None,
    Unconstrained,
    Solved {
        iterations: u32,
    },
    /// The QP failed; the tick decelerated instead.
    Fallback,
}

/// Everything a tick did, for the runtime to log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    pub state: State,
    pub stop_reason: Option<StopReason>,
    /// The predicted marker in C minus the volume's centre (m), while a track exists.
    pub centring_error: Option<Vector3<f64>>,
    /// Which constraints shaped this tick's command.
    pub active_constraints: Constraints,
    pub solver: SolverReport,
    pub separation_m: Option<f64>,
    /// Marker samples rejected as outliers this tick.
    pub rejected: u32,
    pub setpoint: SetPoint,
}

bitflags::bitflags! {
    /// The constraints active in a tick: a joint at a bound of the QP, the separation row,
    /// and the braking check overriding the command.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
    pub struct Constraints: u8 {
        const A1 = 1 << 0;
        const A2 = 1 << 1;
        const A3 = 1 << 2;
        const A4 = 1 << 3;
        const A5 = 1 << 4;
        const A6 = 1 << 5;
        const SEPARATION = 1 << 6;
        const BRAKING = 1 << 7;
    }
}

impl Constraints {
    /// Joint `i` (0-based) at a bound.
    pub fn joint(self, i: usize) -> bool {
        i < N_JOINTS && self.bits() & (1 << i) != 0
    }
}

const HISTORY: usize = 64;

/// Below this speed on every joint (rad/s) the measured arm is taken as standing. Above the
/// noise of a velocity differenced from encoder positions at 4 ms, far below any motion the
/// follow law commands.
pub const STANDING_RAD_S: f64 = 0.01;

fn resting(sp: &SetPoint) -> bool {
    sp.qd.iter().all(|v| v.abs() < 1e-6) && sp.qdd.iter().all(|a| a.abs() < 1e-5)
}

/// The set-point a tick plans from. A plan in motion (following, or a stop under way) goes
/// on from itself, so that the set-points stay jerk-limited. A plan at rest is not being
/// planned: outside following it is the measured arm once the arm stands (a restarted
/// driver, an arm moved while faulted: the set-point never drags it back), and following
/// starts from the measured position and velocity, never from an old plan.
fn anchored(sp: SetPoint, robot: Option<RobotState>, action: Action, was: State) -> SetPoint {
    let Some(r) = robot else {
        return sp;
    };
    if !resting(&sp) {
        return sp;
    }
    match action {
        Action::Follow if was != State::Following => SetPoint {
            q: r.q,
            qd: r.qd,
            qdd: [0.0; N_JOINTS],
        },
        Action::Decelerate if r.qd.iter().all(|v| v.abs() < STANDING_RAD_S) => SetPoint {
            q: r.q,
            qd: [0.0; N_JOINTS],
            qdd: [0.0; N_JOINTS],
        },
        _ => sp,
    }
}

/// The set-point a tick plans from when the driver held the arm at `held` instead of
/// passing the plan's latest ones on (its position, with the velocity the arm has under the
/// hold: the daemon's core fills it in). A plan in motion goes on from the part of itself
/// that reached the arm: planned on from its latest set-point it would run ahead of the held
/// arm by the cycles held, and its next set-point would move the arm further than a cycle
/// at the speed limit allows (a driver then holds again, and the gap only grows). Planned on
/// from `held`, the plan is late by the cycles held. At rest nothing was lost.
fn held_at(sp: SetPoint, held: Option<SetPoint>) -> SetPoint {
    match held {
        Some(h) if !resting(&sp) && finite(&h) => h,
        _ => sp,
    }
}

fn finite(sp: &SetPoint) -> bool {
    sp.q.iter()
        .chain(&sp.qd)
        .chain(&sp.qdd)
        .all(|v| v.is_finite())
}

/// The controller and every buffer it needs, allocated once.
/// The stages of a tick, in order, as [`Controller::step_probed`] reports their ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The robot state taken, the markers into the estimator, the prediction, supervision.
    Estimator = 0,
    /// The camera pose and Jacobian at the measured joints (forward kinematics).
    Kinematics,
    /// The follow law's QP (skipped unless following).
    Qp,
    /// Ruckig's jerk-limited step towards the QP's velocities.
    Ruckig,
    /// The check that a time-optimal stop from the step stays inside the joint limits (and
    /// the braking step if not).
    Braking,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Estimator,
        Stage::Kinematics,
        Stage::Qp,
        Stage::Ruckig,
        Stage::Braking,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Stage::Estimator => "estimator",
            Stage::Kinematics => "kinematics",
            Stage::Qp => "qp",
            Stage::Ruckig => "ruckig",
            Stage::Braking => "braking_check",
        }
    }
}

/// Told as each stage of a tick ends; `()` is told nothing. A probe must not allocate,
/// block or panic: it runs inside the tick.
pub trait Probe {
    fn mark(&mut self, stage: Stage);
}

impl Probe for () {
    #[inline(always)]
    fn mark(&mut self, _: Stage) {}
}

pub struct Controller {
    cfg: FollowConfig,
    cycle_s: f64,
    chain: Chain,
    t_e_c: Isometry3<f64>,
    t_f_b: Isometry3<f64>,
    centre: Vector3<f64>,
    nominal: Volume,
    /// The signs of x and y in C of the corner the marker is aimed at once it is beyond
    /// where the volume's axis is widest; changed only when the marker is a dead band past
    /// the other side, so the aim cannot flip on noise.
    aim_side: Vector3<f64>,
    /// The pose following began from (the measured arm when it last entered following from
    /// idle; the rig's start pose before): the posture term pulls towards it.
    posture: Joints,
    /// The camera's origin in F at `posture`: how far the bar has drawn back is measured
    /// from there.
    start_camera: Vector3<f64>,
    estimator: Estimator,
    qp: QpSolver,
    otg: Ruckig<N_JOINTS, IgnoreErrorHandler>,
    input: InputParameter<N_JOINTS>,
    output: OutputParameter<N_JOINTS>,
    /// The braking check: from each candidate set-point, the time-optimal stop.
    stop_otg: Ruckig<N_JOINTS, IgnoreErrorHandler>,
    stop_input: InputParameter<N_JOINTS>,
    stop_traj: Trajectory<N_JOINTS>,
    stop_end: DataArrayOrVec<f64, N_JOINTS>,
    mode: Mode,
    setpoint: Option<SetPoint>,
    history: [(f64, Joints); HISTORY],
    history_len: usize,
    history_head: usize,
}

/// The predicted marker in F: position and velocity.
type Track = (Vector3<f64>, Vector3<f64>);

/// The camera and the task geometry of one tick.
struct TaskFrame {
    jac: Matrix6<f64>,
    r_fc: Matrix3<f64>,
    o_c: Vector3<f64>,
    /// The predicted marker in C, while a track exists.
    marker_c: Option<Vector3<f64>>,
    separation: Option<f64>,
}

fn joints_of(v: &Vector6<f64>) -> Joints {
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}

impl Controller {
    /// `nominal` is the nominal volume in C; `posture` the start pose (until following
    /// begins from wherever the arm stands); `cycle_s` the robot's interpolation cycle (one
    /// tick per cycle).
    pub fn new(
        cfg: FollowConfig,
        cycle_s: f64,
        chain: Chain,
        t_e_c: Isometry3<f64>,
        t_f_b: Isometry3<f64>,
        nominal: Volume,
        posture: Joints,
    ) -> Self {
        let estimator = Estimator::new(EstimatorSettings {
            process_noise: cfg.process_noise,
            measurement_noise_m: cfg.measurement_noise_m,
            gate_sigma: cfg.gate_sigma,
            gate_min_m: cfg.gate_min_m,
            max_rejections: cfg.max_rejections,
        });
        let mut input = InputParameter::new(None);
        input.control_interface = ControlInterface::Velocity;
        input.synchronization = Synchronization::None;
        for i in 0..N_JOINTS {
            let l = &chain.joints[i].limits;
            input.max_velocity[i] = l.vel_rad_s * cfg.velocity_scale;
            input.max_acceleration[i] = l.acc_rad_s2 * cfg.acceleration_scale;
            input.max_jerk[i] = l.jerk_rad_s3 * cfg.acceleration_scale;
        }
        let stop_input = input.clone();
        let mut ctl = Self {
            otg: Ruckig::new(None, cycle_s),
            output: OutputParameter::new(None),
            stop_otg: Ruckig::new(None, cycle_s),
            stop_input,
            stop_traj: Trajectory::new(None),
            stop_end: DataArrayOrVec::new(None, 0.0),
            input,
            estimator,
            qp: QpSolver::with_backend(cfg.qp_backend),
            cfg,
            cycle_s,
            chain,
            t_e_c,
            t_f_b,
            centre: nominal.centre(),
            nominal,
            aim_side: Vector3::new(1.0, 1.0, 0.0),
            posture,
            start_camera: Vector3::zeros(),
            mode: Mode::IDLE,
            setpoint: None,
            history: [(f64::NEG_INFINITY, [0.0; N_JOINTS]); HISTORY],
            history_len: 0,
            history_head: 0,
        };
        ctl.anchor_posture(posture);
        ctl
    }

    pub fn state(&self) -> State {
        self.mode.state
    }

    /// The set-point the next tick plans from; `None` until a robot state was accepted.
    pub fn setpoint(&self) -> Option<SetPoint> {
        self.setpoint
    }

    pub fn config(&self) -> &FollowConfig {
        &self.cfg
    }

    /// The robot cycle the controller plans for (s).
    pub fn cycle_s(&self) -> f64 {
        self.cycle_s
    }

    /// `T_F_C` for joint angles `q`.
    pub fn camera_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.t_f_b * self.chain.flange_pose(q) * self.t_e_c
    }

    fn push_history(&mut self, t: f64, q: Joints) {
        if self.history_len > 0 {
            let last = (self.history_head + HISTORY - 1) % HISTORY;
            if t <= self.history[last].0 {
                return; // duplicate or out of order
            }
        }
        self.history[self.history_head] = (t, q);
        self.history_head = (self.history_head + 1) % HISTORY;
        self.history_len = (self.history_len + 1).min(HISTORY);
    }

    /// `T_F_C` at time `t` from the joint history the ticks have seen (interpolated, clamped
    /// to its ends): the bar pose at a marker's exposure. `None` before any robot state.
    pub fn bar_pose_at(&self, t: f64) -> Option<Isometry3<f64>> {
        self.joints_at(t).map(|q| self.camera_pose(&q))
    }

    /// Joint angles at time `t`, interpolated in the history (clamped to its ends).
    fn joints_at(&self, t: f64) -> Option<Joints> {
        if self.history_len == 0 {
            return None;
        }
        let at =
            |k: usize| self.history[(self.history_head + HISTORY - self.history_len + k) % HISTORY];
        let first = at(0);
        if t <= first.0 {
            return Some(first.1);
        }
        for k in 1..self.history_len {
            let (t1, q1) = at(k);
            if t <= t1 {
                let (t0, q0) = at(k - 1);
                let s = (t - t0) / (t1 - t0);
                return Some(std::array::from_fn(|i| q0[i] + s * (q1[i] - q0[i])));
            }
        }
        Some(at(self.history_len - 1).1)
    }

    /// Tells the supervisor; returns what the joints should do.
    fn supervise(&mut self, e: Event) -> Action {
        let (mode, action) = supervisor::next(self.mode, e);
        self.mode = mode;
        action
    }

    /// One control tick. Never allocates, never logs, never panics on input.
    pub fn step(&mut self, inp: &TickInputs) -> Report {
        self.step_probed(inp, &mut ())
    }

    /// [`Controller::step`], telling `probe` as each stage ends (the caller's clock, if it
    /// wants the stages timed: this module reads none).
    pub fn step_probed<P: Probe>(&mut self, inp: &TickInputs, probe: &mut P) -> Report {
        let now = inp.now;
        let robot = self.accept_robot(inp.robot, now);
        if !now.is_finite() {
            self.supervise(Event::Stop(StopReason::NonFiniteInput));
        }
        let Some(sp) = self.setpoint.map(|sp| held_at(sp, inp.held)) else {
            // Never saw the robot: nothing to command.
            return self.report(
                None,
                Constraints::empty(),
                SolverReport::None,
                None,
                0,
                SetPoint::default(),
            );
        };
        self.check_tracking(&sp, robot);
        let rejected = self.estimate(inp.markers);
        let (prediction, fresh) = self.predict(now);
        let was = self.mode.state;
        let action = self.supervise(Event::Inputs {
            enable: inp.enable,
            track: fresh && prediction.is_some(),
            robot: robot.is_some(),
        });
        let sp = anchored(sp, robot, action, was);
        if let (State::Idle, State::Following, Some(r)) = (was, self.mode.state, robot) {
            // Following begins where the operator left the arm, not at the rig's start pose:
            // a posture term pulling elsewhere drifts an arm watching a subject stand still
            // (8.9° on A3 in 20 s from a pose 0.6, 0.25 and -0.25 rad away on A1-A3) until
            // the dead band stops it.
            self.anchor_posture(r.q);
        }
        probe.mark(Stage::Estimator);
        let task = self.task_frame(robot.map_or(sp.q, |r| r.q), prediction);
        probe.mark(Stage::Kinematics);
        let (target, solver, mut active) = match (action, prediction) {
            (Action::Follow, Some((p, v))) => self.plan(&sp, &task, &p, &v),
            _ => ([0.0; N_JOINTS], SolverReport::None, Constraints::empty()),
        };
        probe.mark(Stage::Qp);
        let next = self.smooth_within_limits(&sp, &target, &mut active, probe);
        self.setpoint = Some(next);
        if resting(&next) {
            self.supervise(Event::AtRest);
        }
        self.report(
            task.marker_c.map(|m| m - self.centre),
            active,
            solver,
            task.separation,
            rejected,
            next,
        )
    }

    fn report(
        &self,
        centring_error: Option<Vector3<f64>>,
        active_constraints: Constraints,
        solver: SolverReport,
        separation_m: Option<f64>,
        rejected: u32,
        setpoint: SetPoint,
    ) -> Report {
        Report {
            state: self.mode.state,
            stop_reason: self.mode.stop_reason,
            centring_error,
            active_constraints,
            solver,
            separation_m,
            rejected,
            setpoint,
        }
    }

    /// The robot state if it is finite and fresh (a stale one stops a moving arm, a
    /// non-finite one always); it extends the joint history, and the first one becomes the
    /// set-point at rest, so the arm starts where it stands.
    fn accept_robot(&mut self, robot: Option<RobotState>, now: f64) -> Option<RobotState> {
        let robot = match robot {
            Some(r)
                if !(r.stamp_s.is_finite() && r.q.iter().chain(&r.qd).all(|v| v.is_finite())) =>
            {
                self.supervise(Event::Stop(StopReason::NonFiniteInput));
                None
            }
            Some(r) if now - r.stamp_s > self.cfg.robot_timeout_s => {
                if self.setpoint.is_some() {
                    self.supervise(Event::Stop(StopReason::StaleRobotState));
                }
                None
            }
            other => other,
        };
        if let Some(r) = robot {
            self.push_history(r.stamp_s, r.q);
            if self.setpoint.is_none() {
                self.setpoint = Some(SetPoint {
                    q: r.q,
                    qd: [0.0; N_JOINTS],
                    qdd: [0.0; N_JOINTS],
                });
            }
        }
        robot
    }

    /// While a plan is in motion, the measured arm must stay near it: one that does not
    /// follow its set-points (a driver holding, a stalled servo) stops the plan with a
    /// fault, and the set-point becomes the arm again once at rest.
    fn check_tracking(&mut self, sp: &SetPoint, robot: Option<RobotState>) {
        let Some(r) = robot else {
            return;
        };
        if !matches!(
            self.mode.state,
            State::Following | State::Holding | State::Stopping
        ) {
            return;
        }
        let far = (0..N_JOINTS).any(|i| (sp.q[i] - r.q[i]).abs() > self.cfg.max_tracking_error_rad);
        if far {
            self.supervise(Event::Stop(StopReason::TrackingError));
        }
    }

    /// Markers into the estimator, each at the bar pose of its exposure; returns how many
    /// were rejected as outliers. A non-finite sample stops the arm.
    fn estimate(&mut self, markers: &[MarkerSample]) -> u32 {
        let mut rejected = 0;
        for m in markers {
            if !(m.exposure_s.is_finite() && m.position_c.iter().all(|v| v.is_finite())) {
                self.supervise(Event::Stop(StopReason::NonFiniteInput));
                continue;
            }
            let pose = match m.bar_pose {
                Some(p) => p,
                None => match self.bar_pose_at(m.exposure_s) {
                    Some(p) => p,
                    None => continue,
                },
            };
            let p_f = pose * Point3::from(m.position_c);
            if self.estimator.update(m.exposure_s, &p_f.coords) == Update::Rejected {
                rejected += 1;
            }
        }
        rejected
    }

    /// The marker's position and velocity in F when this tick's set-point takes effect (if a
    /// track exists and its speed is plausible), and whether the track is fresh.
    fn predict(&self, now: f64) -> (Option<Track>, bool) {
        let fresh = self
            .estimator
            .last_measurement()
            .is_some_and(|t| now - t <= self.cfg.marker_timeout_s);
        let prediction = self
            .estimator
            .predict(now + self.cfg.effect_latency_s)
            .filter(|(_, v)| v.norm() <= self.cfg.max_marker_speed);
        (prediction, fresh)
    }

    /// The camera at the measured joints, its Jacobian, and where the prediction lies.
    fn task_frame(&self, q: Joints, prediction: Option<Track>) -> TaskFrame {
        let (x_b, jac) = self.chain.jacobian(&q, &self.t_e_c);
        let cam = self.t_f_b * x_b;
        let r_fc = cam.rotation.to_rotation_matrix().into_inner();
        let o_c = cam.translation.vector;
        let marker_c = prediction.map(|(p, _)| r_fc.transpose() * (p - o_c));
        TaskFrame {
            jac,
            r_fc,
            o_c,
            marker_c,
            separation: marker_c.map(|m| m.norm()),
        }
    }

    /// The follow QP's joint velocities (zero if it failed), how they came about, and the
    /// constraints that shaped them.
    fn plan(
        &mut self,
        sp: &SetPoint,
        t: &TaskFrame,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
    ) -> (Joints, SolverReport, Constraints) {
        // the task frame has the marker in C whenever there is a prediction to plan from
        let p_c = t
            .marker_c
            .unwrap_or_else(|| t.r_fc.transpose() * (p - t.o_c));
        for k in 0..2 {
            if p_c[k] * self.aim_side[k] < -self.cfg.dead_band_m[k] {
                self.aim_side[k] = -self.aim_side[k];
            }
        }
        let pb = self.problem(sp, t, &p_c, p, v);
        let sol = self.qp.solve(&pb);
        let active = Constraints::from_bits_retain(sol.active);
        match sol.path {
            QpPath::Unconstrained => (joints_of(&sol.qd), SolverReport::Unconstrained, active),
            QpPath::Solved { iterations } => (
                joints_of(&sol.qd),
                SolverReport::Solved { iterations },
                active,
            ),
            QpPath::Failed { .. } => ([0.0; N_JOINTS], SolverReport::Fallback, active),
        }
    }

    /// Jerk-limited smoothing of the target velocity (zero unless following), kept only if
    /// the bar could still stop inside the joint limits from where it leads; otherwise brake
    /// now. From rest within the limits this keeps every later set-point stoppable (the rest
    /// of a time-optimal stop is the time-optimal stop), so the position limits hold whatever
    /// the QP, the marker or the operator do. If Ruckig refuses, hold the position and stop
    /// with a fault.
    fn smooth_within_limits<P: Probe>(
        &mut self,
        sp: &SetPoint,
        target: &Joints,
        active: &mut Constraints,
        probe: &mut P,
    ) -> SetPoint {
        let mut next = self.smooth(sp, target);
        probe.mark(Stage::Ruckig);
        if let Some(n) = next {
            if target.iter().any(|v| *v != 0.0) && !self.stoppable(&n) {
                next = self.smooth(sp, &[0.0; N_JOINTS]);
                *active |= Constraints::BRAKING;
            }
        }
        probe.mark(Stage::Braking);
        match next {
            Some(n) => n,
            None => {
                self.supervise(Event::Stop(StopReason::TrajectoryError));
                SetPoint {
                    q: sp.q,
                    qd: [0.0; N_JOINTS],
                    qdd: [0.0; N_JOINTS],
                }
            }
        }
    }

    /// One Ruckig step from `sp` towards the joint velocities `target`.
    fn smooth(&mut self, sp: &SetPoint, target: &Joints) -> Option<SetPoint> {
        for i in 0..N_JOINTS {
            self.input.current_position[i] = sp.q[i];
            self.input.current_velocity[i] = sp.qd[i];
            self.input.current_acceleration[i] = sp.qdd[i];
            self.input.target_velocity[i] = target[i];
            self.input.target_acceleration[i] = 0.0;
        }
        match self.otg.update(&self.input, &mut self.output) {
            Ok(RuckigResult::Working) | Ok(RuckigResult::Finished) => {
                let o = &self.output;
                let n = SetPoint {
                    q: std::array::from_fn(|i| o.new_position[i]),
                    qd: std::array::from_fn(|i| o.new_velocity[i]),
                    qdd: std::array::from_fn(|i| o.new_acceleration[i]),
                };
                n.q.iter()
                    .chain(&n.qd)
                    .chain(&n.qdd)
                    .all(|v| v.is_finite())
                    .then_some(n)
            }
            _ => None,
        }
    }

    /// Whether the time-optimal stop from `sp` ends inside every joint's limits.
    fn stoppable(&mut self, sp: &SetPoint) -> bool {
        for i in 0..N_JOINTS {
            self.stop_input.current_position[i] = sp.q[i];
            self.stop_input.current_velocity[i] = sp.qd[i];
            self.stop_input.current_acceleration[i] = sp.qdd[i];
            self.stop_input.target_velocity[i] = 0.0;
            self.stop_input.target_acceleration[i] = 0.0;
        }
        if self
            .stop_otg
            .calculate(&self.stop_input, &mut self.stop_traj)
            .is_err()
        {
            return false;
        }
        // The stop's extremes: at its end, or where a velocity overshoots through zero;
        // sampling the profile at sixteen points and its end bounds both to within a
        // sixteenth of the stop.
        let t = self.stop_traj.get_duration();
        for k in 1..=16 {
            let tk = t * k as f64 / 16.0;
            self.stop_traj.at_time(
                tk,
                &mut Some(&mut self.stop_end),
                &mut None,
                &mut None,
                &mut None,
                &mut None,
            );
            let inside = (0..N_JOINTS).all(|i| {
                let l = &self.chain.joints[i].limits;
                // keep half the planning margin in reserve: a stop may not touch a limit
                let m = 0.5 * self.cfg.limit_margin_rad;
                let p = self.stop_end[i];
                p >= l.min_rad + m && p <= l.max_rad - m
            });
            if !inside {
                return false;
            }
        }
        true
    }

    /// The pose the posture term holds the arm near, and the camera's place there.
    fn anchor_posture(&mut self, q: Joints) {
        self.posture = q;
        self.start_camera = (self.t_f_b * self.chain.flange_pose(&q) * self.t_e_c)
            .translation
            .vector;
    }

    /// The share of a near subject's depth error the law answers: 1 while the camera is
    /// within half `max_retreat_m` (horizontally) of where it was when following began, or
    /// while drawing back along its depth axis brings it nearer to that place; fading to 0
    /// at `max_retreat_m`. Beyond, no pose near the start meets the depth: the task alone
    /// would swing the arm aside (A1 past 80° on sprints towards the bar that stop 2 m
    /// out) and fold it against its limits, for some decimetres of centring.
    fn retreat_share(&self, r_fc: &Matrix3<f64>, o_c: &Vector3<f64>) -> f64 {
        let b = self.cfg.max_retreat_m;
        let off = o_c - self.start_camera;
        let off = Vector3::new(off.x, off.y, 0.0);
        let away = off.norm();
        let back = -r_fc.column(2).into_owned();
        if away <= 0.5 * b || back.dot(&off) <= 0.0 {
            return 1.0;
        }
        (2.0 * (b - away) / b).clamp(0.0, 1.0)
    }

    /// Builds the tick's QP from the follow law.
    fn problem(
        &self,
        sp: &SetPoint,
        t: &TaskFrame,
        p_c: &Vector3<f64>,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
    ) -> QpProblem {
        let (jac, r_fc, o_c) = (&t.jac, &t.r_fc, &t.o_c);
        let camera_jac = jac;
        let c = &self.cfg;
        // Follow law in C: proportional on the dead-banded error, plus feed-forward. The
        // error is from the centre in depth; across, it is from where the marker keeps the
        // widest margin at its distance — the centre's line while that is widest, towards the
        // far corner beyond (a subject leaving faster than the arm can follow stays inside
        // longest there: the corner is the volume's farthest point from the camera).
        // Not while the subject comes closer: it is not outrunning the arm but coming in by
        // itself, and the corner only swings the arm aside and centres worse (on 24 sprints
        // towards the bar from 7 m out, A1 turned up to 37° with the corner aim, 19° with the
        // centre's line; the corpus' three sprints towards centre 3–6 % better).
        let coming_closer = (p - o_c).dot(v) < 0.0;
        let Aim {
            point: aim,
            off_axis,
        } = if coming_closer {
            self.nominal.on_centre_line(p_c.norm())
        } else {
            self.nominal.widest_at(p_c.norm(), &self.aim_side)
        };
        // Off the axis the aim moves with the subject's distance (towards the corner as it
        // leaves): chase it faster across, and turn faster, or the subject is out first.
        let (lateral_scale, orientation_scale) = if off_axis {
            (c.corner_gain_scale, c.corner_orientation_scale)
        } else {
            (1.0, 1.0)
        };
        let mut e = p_c - Vector3::new(aim.x, aim.y, self.centre.z);
        if e.z < 0.0 {
            e.z *= self.retreat_share(r_fc, o_c);
        }
        let db = |k: usize| e[k].signum() * (e[k].abs() - c.dead_band_m[k]).max(0.0);
        // In depth, inside the volume, the cap counts what the subject closes by itself: the
        // error changes at (1 − feed_forward)·v less the corrective speed, so a subject coming
        // back towards the centre's depth leaves less for the bar to do, and the error's whole
        // closing speed stays one the bar can brake from. Otherwise a bar that went out to
        // meet a subject coming closer overruns one who stops near it (on 180 sprints towards
        // the bar, one left through the near face: 93.3 % inside against standing still's
        // 95.3). Outside, getting the subject in sooner is worth running on to meet it.
        let closing = if self.nominal.margin(p_c) > 0.0 {
            let v_z = r_fc.column(2).dot(v); // the subject's velocity along the depth axis
            (-e.z.signum() * (1.0 - c.feed_forward) * v_z).max(0.0)
        } else {
            0.0
        };
        let shaped = |k: usize| {
            let d = db(k);
            let (scale, own) = if k < 2 {
                (lateral_scale, 0.0)
            } else {
                (1.0, closing)
            };
            let cap = ((2.0 * c.max_cartesian_accel * d.abs()).sqrt() - own).max(0.0);
            d.signum() * scale * (c.gain[k] * d.abs()).min(cap)
        };
        let v_c = Vector3::new(shaped(0), shaped(1), shaped(2));
        let v_des = v * c.feed_forward + r_fc * v_c;
        // Orientation: bar level, depth axis towards the subject (horizontally).
        let dir = p - o_c;
        let h = Vector3::new(dir.x, dir.y, 0.0);
        let w_des = if h.norm() > 0.3 {
            // the depth axis turned from the subject by the aim's bearing in C (x is to the
            // left of the depth axis, so a subject aimed left means the camera turns right)
            let bearing = aim.x.atan2(aim.z);
            let z = Rotation3::from_axis_angle(&Vector3::z_axis(), -bearing) * h.normalize();
            let y = Vector3::z();
            let x = y.cross(&z);
            let r_des = Matrix3::from_columns(&[x, y, z]);
            // via the quaternion (Shepperd's method, then atan2): robust where the angle
            // formula of a rotation matrix would take acos of 1 + rounding and give NaN
            let err = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                r_des * r_fc.transpose(),
            ))
            .scaled_axis();
            let yaw_ff =
                h.cross(&Vector3::new(v.x, v.y, 0.0)).z / h.norm_squared() * c.feed_forward;
            err * (c.orientation_gain * orientation_scale) + Vector3::new(0.0, 0.0, yaw_ff)
        } else {
            // too close overhead to define a heading: only keep level
            let y = r_fc.column(1).into_owned();
            y.cross(&Vector3::z()) * c.orientation_gain
        };
        // Task in the base frame (the Jacobian's).
        let r_bf = self
            .t_f_b
            .rotation
            .inverse()
            .to_rotation_matrix()
            .into_inner();
        let vb = r_bf * v_des;
        let wb = r_bf * w_des;
        let task = Vector6::new(vb.x, vb.y, vb.z, wb.x, wb.y, wb.z);
        let wdiag = Vector6::new(
            c.weight_translation,
            c.weight_translation,
            c.weight_translation,
            c.weight_orientation,
            c.weight_orientation,
            c.weight_orientation,
        );
        // The translation rows are those of the point rigidly attached to the camera where
        // the marker is (v + ω × d): what keeps the marker still in C, so a yaw of A1 counts
        // for the metres it sweeps at the subject's distance, not the centimetres the bar
        // itself moves.
        let d_b = r_bf * (p - o_c);
        let mut task_jac = *jac;
        for i in 0..N_JOINTS {
            let w = Vector3::new(jac[(3, i)], jac[(4, i)], jac[(5, i)]);
            let v = Vector3::new(jac[(0, i)], jac[(1, i)], jac[(2, i)]) + w.cross(&d_b);
            task_jac[(0, i)] = v.x;
            task_jac[(1, i)] = v.y;
            task_jac[(2, i)] = v.z;
        }
        let jac = &task_jac;
        let jw = jac.transpose() * Matrix6::from_diagonal(&wdiag);
        // Damping scaled by each joint's sluggishness: a joint that accelerates slowly (the
        // wrist) costs more, so yaw comes from A1 and height from A2/A3, and the wrist does
        // not wind up chasing the subject.
        let a_ref = self
            .chain
            .joints
            .iter()
            .map(|j| j.limits.acc_rad_s2)
            .fold(0.0, f64::max);
        let damp = Vector6::from_fn(|i, _| {
            c.damping * (a_ref / self.chain.joints[i].limits.acc_rad_s2).powi(2) + c.posture_weight
        });
        let hessian = jw * jac + Matrix6::from_diagonal(&damp);
        let posture = Vector6::from_fn(|i, _| c.posture_gain * (self.posture[i] - sp.q[i]));
        let linear = -(jw * task) - posture * c.posture_weight;
        // Bounds: velocity, acceleration from the current set-point velocity, and braking.
        let mut lower = Vector6::zeros();
        let mut upper = Vector6::zeros();
        for i in 0..N_JOINTS {
            let l = &self.chain.joints[i].limits;
            let vmax = l.vel_rad_s * c.velocity_scale;
            let a = l.acc_rad_s2 * c.acceleration_scale;
            let j = l.jerk_rad_s3 * c.acceleration_scale;
            let lo_a = sp.qd[i] - a * c.acceleration_horizon_s;
            let hi_a = sp.qd[i] + a * c.acceleration_horizon_s;
            // The fastest speed from which a jerk-limited stop still fits in distance d:
            // d = v²/(2a) + v·a/j (the deceleration ramp costs a/j seconds at speed v).
            let brake = |d: f64| {
                if d <= 0.0 {
                    0.0
                } else {
                    -a * a / j + (a.powi(4) / (j * j) + 2.0 * a * d).sqrt()
                }
            };
            let hi_p = brake(l.max_rad - c.limit_margin_rad - sp.q[i]);
            let lo_p = -brake(sp.q[i] - (l.min_rad + c.limit_margin_rad));
            let mut lo = (-vmax).max(lo_p).max(lo_a);
            let mut hi = vmax.min(hi_p).min(hi_a);
            if lo > hi {
                // The braking bound asks more than the acceleration allows: brake as hard
                // as allowed (the bound nearest the braking one).
                let v = if hi_p < lo_a { lo_a } else { hi_a };
                lo = v;
                hi = v;
            }
            lower[i] = lo;
            upper[i] = hi;
        }
        // Separation: the distance may close at most at separation_gain·(d − d_min).
        let d = dir.norm();
        let (sep_row, sep_rhs) = if d > 1e-6 {
            let n_f = -dir / d; // marker → camera
            let n_b = r_bf * n_f;
            let jv = camera_jac.fixed_view::<3, 6>(0, 0);
            let row = -(jv.transpose() * n_b);
            (
                row,
                c.separation_gain * (d - c.min_separation_m) - n_f.dot(v),
            )
        } else {
            (Vector6::zeros(), 1.0)
        };
        QpProblem {
            hessian,
            linear,
            lower,
            upper,
            sep_row,
            sep_rhs,
        }
    }
}
