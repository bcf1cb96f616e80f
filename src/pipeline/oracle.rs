//! `robcap replay --oracle`: the best a bar on this arm could do on a recording, found by
//! an optimiser that knows the whole recording — the yardstick for the follow controller.
//!
//! Method: sequential convex programming over the control points of a uniform cubic
//! B-spline in joint space, each step a sparse QP solved by clarabel.
//! - Why a B-spline: its derivatives are B-splines whose control points are the control
//!   points' differences divided by the knot spacing (h, h², h³), and a B-spline lies in
//!   the convex hull of its control points. So linear bounds on the control points and
//!   their first, second and third differences keep the *continuous* trajectory inside the
//!   joint position, speed, acceleration and jerk limits — every 4 ms set-point sampled
//!   from it is within limits by construction, not by checking.
//! - Why SCP and a QP: the marker in the camera frame is a smooth function of the joints;
//!   linearised at the current trajectory (the camera's geometric Jacobian), "inside the
//!   nominal volume" is a few half-spaces and the centring error a quadratic. Time inside
//!   is maximised through an exact L1 penalty on how far each sample lies outside (which
//!   drives as many samples as possible to zero violation), then the squared centring
//!   error; a trust region keeps each linearisation honest, and a step is kept only if the
//!   true (nonlinear) objective improves.
//! - Why not dynamic programming over a pose grid: six joints make any grid fine enough
//!   for centimetre centring far too large, and jerk limits couple three grid steps.
//!
//! The optimiser is local: it starts from the bar standing still and from the controller's
//! own trajectory (when given) and keeps the better, so its result is never below either.
//! It is an upper bound in that sense — the best found, within every limit — not a proof of
//! global optimality.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

use crate::config::rig::Rig;
use crate::control::{FollowConfig, SetPoint, SolverReport, State};
use crate::core::kinematics::{Joints, N_JOINTS};
use crate::core::mocap::Volume;
use crate::sim::closed_loop::{truth_at, LoopResult, TickRecord};
use crate::sim::mocap::MocapSim;
use crate::sim::subject::Trajectory;

/// The optimiser's settings.
#[derive(Debug, Clone)]
pub struct OracleOptions {
    /// Knot spacing of the B-spline (s).
    pub knot_s: f64,
    /// Spacing of the samples the objective is taken at (s).
    pub sample_s: f64,
    /// SCP iterations at most.
    pub iterations: usize,
    /// Trust region on each control point (rad) at the start.
    pub trust_rad: f64,
    /// Weight of one metre outside the nominal volume, per sample, against one m² of
    /// squared centring error.
    pub outside_weight: f64,
    /// The fraction of the speed, acceleration and jerk limits the plan may use: just under
    /// 1, so that the interior-point solver's tolerance never shows as an excess.
    pub limit_fraction: f64,
    pub mocap_seed: u64,
    /// The plan may not move before this time (s): the causal oracle holds the bar until
    /// the subject's [`motion_onset`]. Rounded down to a knot, so the bar may start up to
    /// one knot spacing earlier — the bound stays an upper bound.
    pub hold_until_s: f64,
    /// Instead of knowing the whole recording: re-plan at every knot over this horizon (s)
    /// from the past alone ([`plan_receding`]).
    pub receding_horizon_s: Option<f64>,
    /// What the receding-horizon planner predicts the subject to do over its horizon.
    pub prediction: Prediction,
    /// Asked after every SCP step (and before every re-plan): `true` abandons the plan,
    /// which then comes back with [`OracleReport::interrupted`] set (Ctrl-C on a long one).
    pub stop: Option<fn() -> bool>,
}

/// The receding-horizon planner predicts the subject at its mean velocity over this last
/// stretch (s). With 0.6 s instead (most of a stride), at a 2 s horizon: the same time
/// inside on the run and the 4 m/s sprint away, less on the 2.5 m/s one (18.0 against
/// 18.4 %) and on the walk (27.5 against 31.4 %).
pub const PREDICTION_WINDOW_S: f64 = 0.2;

/// What the receding-horizon planner ([`plan_receding`]) assumes the subject does next.
/// The three split its gap to the oracle: `Truth` is told the true future over its horizon
/// (not causal: what the horizon alone costs), `Velocity` and `Acceleration` see only the
/// past (what a model of the subject costs on top).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// On at its mean velocity over the last [`PREDICTION_WINDOW_S`].
    Velocity,
    /// On at its acceleration over the last 2 × [`PREDICTION_WINDOW_S`] (the difference of
    /// the mean velocities of its two halves), until its speed reaches the estimator's
    /// `max_marker_speed` (or the speed it has, if faster), then at that speed.
    Acceleration,
    /// Where it really goes: the receding planner told the future over its horizon.
    Truth,
}

impl Prediction {
    pub fn describe(self) -> String {
        match self {
            Prediction::Velocity => format!(
                "the subject predicted at its velocity over the last {PREDICTION_WINDOW_S} s"
            ),
            Prediction::Acceleration => format!(
                "the subject predicted at its acceleration over the last {} s",
                2.0 * PREDICTION_WINDOW_S
            ),
            Prediction::Truth => "told the subject's true future over the horizon".into(),
        }
    }
}

/// The subject's state at `t` seen from its past: position, and velocity and acceleration
/// as `prediction` models them, extrapolated by [`Forecast::at`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forecast {
    pub t: f64,
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub a: Vector3<f64>,
    /// The speed the acceleration stops at (m/s).
    pub top_speed: f64,
}

impl Forecast {
    /// From the subject's recorded past up to `t` (`None` if it is not seen at `t`). A past
    /// shorter than the window gives what it can: no velocity at the first sample, no
    /// acceleration before a whole window.
    pub fn from_past(
        traj: &Trajectory,
        t: f64,
        prediction: Prediction,
        top_speed: f64,
    ) -> Option<Self> {
        let p = truth_at(traj, t)?;
        let w = PREDICTION_WINDOW_S;
        // the mean velocity over the `len` s that end at `to`
        let mean_v = |to: f64, len: f64| -> Option<Vector3<f64>> {
            (len > 0.0).then_some(())?;
            Some((truth_at(traj, to)? - truth_at(traj, to - len)?) / len)
        };
        let mut f = Forecast {
            t,
            p,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            top_speed,
        };
        f.v = mean_v(t, w.min(t)).unwrap_or_default();
        if prediction == Prediction::Acceleration && t >= 2.0 * w {
            if let (Some(v1), Some(v2)) = (mean_v(t - w, w), mean_v(t, w)) {
                // under constant acceleration a window's mean velocity is the velocity at
                // its middle
                f.a = (v2 - v1) / w;
                f.v = v2 + f.a * (0.5 * w);
            }
        }
        Some(f)
    }

    /// Where the subject is predicted at `t` (≥ `self.t`): accelerating until its speed
    /// reaches `top_speed` (or the speed it has, if faster), on at that velocity after. The
    /// model knows no standing: a subject slowing down is predicted to stop and come back.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        let dt = (t - self.t).max(0.0);
        let a2 = self.a.norm_squared();
        if a2 == 0.0 {
            return self.p + self.v * dt;
        }
        // the first time the speed |v + a·s| reaches the cap: a quadratic in s
        let cap = self.top_speed.max(self.v.norm());
        let (b, c) = (self.v.dot(&self.a), self.v.norm_squared() - cap * cap);
        let s_cap = (-b + (b * b - a2 * c).max(0.0).sqrt()) / a2;
        let s = dt.min(s_cap.max(0.0));
        let p = self.p + self.v * s + self.a * (0.5 * s * s);
        p + (self.v + self.a * s) * (dt - s)
    }
}

/// The most knot spans one plan may have: an hour at the default 0.2 s. The oracle's memory
/// grows by about 0.35 MB a knot and its time by about the knot count to the power 1.5 (a
/// 30 s walk: 64 MB and 7 s at 153 knots, 222 MB and 55 s at 603), so this is about 6 GB
/// and, extrapolated, hours of planning. Beyond it lie plans that fail on allocation (an hour in 0.02 s
/// knots: 180000 spans, some 60 GB) rather than with an error.
pub const MAX_SPANS: f64 = 18_000.0;

/// Why a plan of `duration_s` in knots of `knot_s` is refused (more than [`MAX_SPANS`]
/// spans), or `None` if it may be planned.
pub fn too_many_spans(duration_s: f64, knot_s: f64) -> Option<String> {
    let spans = duration_s / knot_s;
    (spans > MAX_SPANS).then(|| {
        format!(
            "{duration_s:.0} s in knots of {knot_s} s is {spans:.0} spans, more than the {MAX_SPANS:.0} one plan may have (about 6 GB); knots of at least {:.3} s would do",
            (duration_s / MAX_SPANS * 1e3).ceil() / 1e3
        )
    })
}

/// Samples of the objective per knot (the default 0.04 s in 0.2 s knots); `replay
/// --oracle-knot` keeps the ratio.
pub const SAMPLES_PER_KNOT: f64 = 5.0;

impl Default for OracleOptions {
    fn default() -> Self {
        Self {
            knot_s: 0.2,
            sample_s: 0.2 / SAMPLES_PER_KNOT,
            iterations: 25,
            trust_rad: 0.25,
            outside_weight: 50.0,
            limit_fraction: 0.995,
            mocap_seed: 1,
            hold_until_s: 0.0,
            receding_horizon_s: None,
            prediction: Prediction::Velocity,
            stop: None,
        }
    }
}

/// How the optimisation went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OracleReport {
    pub method: String,
    /// The spline's knot spacing and sample spacing (s), and how many of each.
    pub knot_s: f64,
    pub sample_s: f64,
    pub knots: usize,
    pub samples: usize,
    pub iterations: usize,
    /// The objective (outside penalty + squared centring error, per sample) at the start
    /// and at the end. For the receding-horizon planner, `iterations` and `unsolved_steps`
    /// are summed over its re-plans and these two are their means, each on its own
    /// predicted samples.
    pub objective_start: f64,
    pub objective_end: f64,
    /// Which start gave the result: "standing still" or "controller".
    pub started_from: String,
    /// QP steps clarabel did not solve (the step was not taken).
    pub unsolved_steps: usize,
    /// Until when the bar was held at its start (s; 0 unless causal).
    pub held_until_s: f64,
    /// The horizon re-planned at every knot (s), for the receding-horizon planner.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub receding_horizon_s: Option<f64>,
    /// What the receding-horizon planner predicted the subject to do.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prediction: Option<Prediction>,
    /// The plan was abandoned part-way (`OracleOptions::stop`): not the oracle.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
}

/// The first time the subject is more than `threshold_m` from where it was first seen (s
/// from the recording's start), or `None` if it never is: before it, nothing a controller
/// has seen tells it the subject moves.
pub fn motion_onset(traj: &Trajectory, threshold_m: f64) -> Option<f64> {
    let first = traj.first_present()?;
    traj.positions
        .iter()
        .position(|p| p.is_some_and(|p| (p - first).norm() > threshold_m))
        .map(|k| k as f64 / traj.rate_hz)
}

/// Where the hold ends: the last knot not after `hold_until_s`.
fn held(o: &OracleOptions) -> f64 {
    (pinned(o) - 3) as f64 * o.knot_s
}

/// How many leading control points are pinned to the start: three put the arm at rest at
/// t = 0; each more holds it one knot spacing longer (a span is constant when its four
/// control points are), so the hold ends at the last knot not after `hold_until_s`.
fn pinned(o: &OracleOptions) -> usize {
    3 + (o.hold_until_s.max(0.0) / o.knot_s + 1e-9).floor() as usize
}

/// The uniform cubic B-spline basis at fraction `u` of a knot span, and its derivatives
/// (per span, i.e. to be divided by h, h², h³).
fn basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4], [f64; 4]) {
    let u2 = u * u;
    let u3 = u2 * u;
    (
        [
            (1.0 - u).powi(3) / 6.0,
            (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
            (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
            u3 / 6.0,
        ],
        [
            -(1.0 - u).powi(2) / 2.0,
            (3.0 * u2 - 4.0 * u) / 2.0,
            (-3.0 * u2 + 2.0 * u + 1.0) / 2.0,
            u2 / 2.0,
        ],
        [1.0 - u, 3.0 * u - 2.0, -3.0 * u + 1.0, u],
        [-1.0, 3.0, -3.0, 1.0],
    )
}

/// A joint trajectory as B-spline control points.
#[derive(Debug, Clone)]
pub struct Spline {
    pub h: f64,
    pub c: Vec<Joints>,
}

impl Spline {
    /// Standing still at `q` for `duration` (s).
    pub fn still(q: Joints, duration: f64, h: f64) -> Self {
        let m = (duration / h).ceil() as usize + 3;
        Self { h, c: vec![q; m] }
    }

    /// The span and its fraction at time `t` (clamped to the spline).
    fn span(&self, t: f64) -> (usize, f64) {
        let spans = self.c.len() - 3;
        let x = (t / self.h).clamp(0.0, spans as f64);
        let k = (x.floor() as usize).min(spans - 1);
        (k, x - k as f64)
    }

    /// The set-point (position, velocity, acceleration) and jerk at `t`.
    pub fn at(&self, t: f64) -> (SetPoint, Joints) {
        let (k, u) = self.span(t);
        let (b0, b1, b2, b3) = basis(u);
        let h = self.h;
        let mut sp = SetPoint::default();
        let mut jerk = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            for r in 0..4 {
                let c = self.c[k + r][i];
                sp.q[i] += b0[r] * c;
                sp.qd[i] += b1[r] * c / h;
                sp.qdd[i] += b2[r] * c / (h * h);
                jerk[i] += b3[r] * c / (h * h * h);
            }
        }
        (sp, jerk)
    }

    /// The fit from a sampled trajectory (least squares would be better; the controller's
    /// set-points are smooth, so the control points at the knots are close enough for a
    /// start, and then projected inside the limits by the first QP).
    pub fn from_samples(samples: &[Joints], dt: f64, h: f64) -> Self {
        let duration = samples.len() as f64 * dt;
        let m = (duration / h).ceil() as usize + 3;
        let c = (0..m)
            .map(|j| {
                // control point j sits at the knot t = (j − 1)·h
                let t = (j as f64 - 1.0).max(0.0) * h;
                let k = ((t / dt).round() as usize).min(samples.len().saturating_sub(1));
                samples.get(k).copied().unwrap_or([0.0; N_JOINTS])
            })
            .collect();
        Self { h, c }
    }
}

/// The half-spaces `a·p ≤ b` (in C) whose intersection is the volume.
fn half_spaces(v: &Volume) -> Vec<(Vector3<f64>, f64)> {
    match *v {
        Volume::Box { center, size } => (0..3)
            .flat_map(|k| {
                let mut e = Vector3::zeros();
                e[k] = 1.0;
                [
                    (e, center[k] + 0.5 * size[k]),
                    (-e, -(center[k] - 0.5 * size[k])),
                ]
            })
            .collect(),
        Volume::Frustum {
            near,
            far,
            half_x_rad,
            half_y_rad,
        } => {
            let (tx, ty) = (half_x_rad.tan(), half_y_rad.tan());
            vec![
                (Vector3::new(0.0, 0.0, -1.0), -near),
                (Vector3::new(0.0, 0.0, 1.0), far),
                (Vector3::new(1.0, 0.0, -tx), 0.0),
                (Vector3::new(-1.0, 0.0, -tx), 0.0),
                (Vector3::new(0.0, 1.0, -ty), 0.0),
                (Vector3::new(0.0, -1.0, -ty), 0.0),
            ]
        }
    }
}

/// The marker in C at joints `q`, and its derivative with respect to the joints (3×6).
pub fn marker_in_c(rig: &Rig, q: &Joints, p_f: &Vector3<f64>) -> (Vector3<f64>, [Vector3<f64>; 6]) {
    let (x_b, jac) = rig.chain.jacobian(q, &rig.t_e_c);
    let cam = rig.t_f_b * x_b;
    let r_bf = rig.t_f_b.rotation.to_rotation_matrix().into_inner();
    let r: Matrix3<f64> = cam.rotation.to_rotation_matrix().into_inner();
    let o = cam.translation.vector;
    let d = p_f - o;
    let p_c = r.transpose() * d;
    // ṗ_C = Rᵀ(−v − ω × d) for the camera's linear and angular velocity v, ω (in F)
    let cols = std::array::from_fn(|i| {
        let v = r_bf * Vector3::new(jac[(0, i)], jac[(1, i)], jac[(2, i)]);
        let w = r_bf * Vector3::new(jac[(3, i)], jac[(4, i)], jac[(5, i)]);
        r.transpose() * (-v - w.cross(&d))
    });
    (p_c, cols)
}

/// How far outside the volume a sample lies beyond which it counts as lost: the penalty
/// grows only logarithmically past it, so that a subject out of reach does not pull the
/// plan away from the samples it can still keep inside (time inside is what counts).
const OUTSIDE_CAP_M: f64 = 0.5;
/// The squared centring error a sample can contribute at most (m²).
const CENTRING_CAP_M2: f64 = 4.0;

/// Σ over faces of the distance outside each (0 inside).
fn outside(faces: &[(Vector3<f64>, f64)], p_c: &Vector3<f64>) -> f64 {
    faces.iter().map(|(a, b)| (a.dot(p_c) - b).max(0.0)).sum()
}

/// The outside penalty: linear up to the cap, logarithmic beyond (its slope there is
/// cap/out, the weight the QP gives the sample).
fn saturate(out: f64) -> f64 {
    if out <= OUTSIDE_CAP_M {
        out
    } else {
        OUTSIDE_CAP_M * (1.0 + (out / OUTSIDE_CAP_M).ln())
    }
}

/// The objective of a trajectory at the samples (the nonlinear one the QP approximates).
fn objective(
    rig: &Rig,
    s: &Spline,
    samples: &[(f64, Vector3<f64>)],
    faces: &[(Vector3<f64>, f64)],
    w_out: f64,
) -> f64 {
    let centre = rig.mocap.nominal.centre();
    samples
        .iter()
        .map(|(t, p_f)| {
            let (sp, _) = s.at(*t);
            let cam = rig.camera_pose(&sp.q);
            let p_c = (cam.inverse() * Point3::from(*p_f)).coords;
            let out = outside(faces, &p_c);
            w_out * saturate(out) + (p_c - centre).norm_squared().min(CENTRING_CAP_M2)
        })
        .sum::<f64>()
        / samples.len().max(1) as f64
}

/// One SCP step: the QP linearised at `s`, with trust region `trust`; the new control
/// points, or `None` if clarabel did not solve it.
#[allow(clippy::too_many_arguments)]
fn step(
    rig: &Rig,
    cfg: &FollowConfig,
    s: &Spline,
    samples: &[(f64, Vector3<f64>)],
    faces: &[(Vector3<f64>, f64)],
    o: &OracleOptions,
    trust: f64,
    pins: &[Joints],
) -> Option<Vec<Joints>> {
    let m = s.c.len();
    let nq = m * N_JOINTS;
    let nf = faces.len();
    let ns = samples.len();
    // variables: control points (nq), then per sample nf outside slacks and 1 separation slack
    let n = nq + ns * (nf + 1);
    let centre = rig.mocap.nominal.centre();
    let var = |j: usize, i: usize| j * N_JOINTS + i;
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    let mut q = vec![0.0; n];
    let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut row = 0usize;
    let mut push_row = |entries: &[(usize, f64)],
                        rhs: f64,
                        ai: &mut Vec<usize>,
                        aj: &mut Vec<usize>,
                        av: &mut Vec<f64>,
                        b: &mut Vec<f64>| {
        for &(c, v) in entries {
            ai.push(row);
            aj.push(c);
            av.push(v);
        }
        b.push(rhs);
        row += 1;
    };
    let inv_n = 1.0 / ns.max(1) as f64;
    for (k, (t, p_f)) in samples.iter().enumerate() {
        let (span, u) = s.span(*t);
        let (b0, _, _, _) = basis(u);
        let (sp, _) = s.at(*t);
        let (p_c, d) = marker_in_c(rig, &sp.q, p_f);
        // the sample's weight: full near the volume, falling as cap/out beyond the cap (the
        // slope of the saturated penalty); the centring term by its square, and not at all
        // past the centring cap
        let out = outside(faces, &p_c);
        let omega = if out <= OUTSIDE_CAP_M {
            1.0
        } else {
            OUTSIDE_CAP_M / out
        };
        let w_centre = if (p_c - centre).norm_squared() < CENTRING_CAP_M2 {
            omega * omega
        } else {
            0.0
        };
        // p_C(x) ≈ p_c + Σ_r b_r · D · (c_{span+r} − c̄_{span+r}) = base + G·x
        let mut g: Vec<(usize, Vector3<f64>)> = Vec::with_capacity(4 * N_JOINTS);
        let mut base = p_c;
        for r in 0..4 {
            for i in 0..N_JOINTS {
                let col = d[i] * b0[r];
                g.push((var(span + r, i), col));
                base -= col * s.c[span + r][i];
            }
        }
        // squared centring error: ½·xᵀ(2GᵀG)x + 2(base − centre)ᵀG x, per sample (scaled)
        let e0 = base - centre;
        let wc = w_centre * inv_n;
        for (a, (ca, ga)) in g.iter().enumerate() {
            if wc == 0.0 {
                break;
            }
            q[*ca] += 2.0 * e0.dot(ga) * wc;
            for (cb, gb) in g.iter().skip(a) {
                let (r_, c_) = if ca <= cb { (*ca, *cb) } else { (*cb, *ca) };
                let v = 2.0 * ga.dot(gb) * wc;
                pi.push(r_);
                pj.push(c_);
                pv.push(v);
            }
        }
        // outside slacks: a·(base + Gx) − b ≤ s_f, s_f ≥ 0
        for (f, (a, bf)) in faces.iter().enumerate() {
            let sv = nq + k * (nf + 1) + f;
            q[sv] += o.outside_weight * omega * inv_n;
            let mut e: Vec<(usize, f64)> = g.iter().map(|(c, gv)| (*c, a.dot(gv))).collect();
            e.push((sv, -1.0));
            push_row(&e, bf - a.dot(&base), &mut ai, &mut aj, &mut av, &mut b);
            push_row(&[(sv, -1.0)], 0.0, &mut ai, &mut aj, &mut av, &mut b);
        }
        // separation: the marker stays min_separation_m in front of the camera along its
        // current direction (a half-space inside the ball's complement), softly
        let dist = p_c.norm();
        if dist > 1e-6 {
            let nrm = p_c / dist;
            let sv = nq + k * (nf + 1) + nf;
            q[sv] += 1e4 * inv_n;
            // −n·(base + Gx) ≤ −d_min + s
            let mut e: Vec<(usize, f64)> = g.iter().map(|(c, gv)| (*c, -nrm.dot(gv))).collect();
            e.push((sv, -1.0));
            push_row(
                &e,
                -cfg.min_separation_m + nrm.dot(&base),
                &mut ai,
                &mut aj,
                &mut av,
                &mut b,
            );
            push_row(&[(sv, -1.0)], 0.0, &mut ai, &mut aj, &mut av, &mut b);
        }
    }
    // a little smoothness, so that unobserved stretches do not wander: Σ|Δ²c|²·1e-4
    for j in 0..m.saturating_sub(2) {
        for i in 0..N_JOINTS {
            let idx = [var(j, i), var(j + 1, i), var(j + 2, i)];
            let w = [1.0, -2.0, 1.0];
            for a in 0..3 {
                for bb in a..3 {
                    pi.push(idx[a]);
                    pj.push(idx[bb]);
                    pv.push(2e-4 * w[a] * w[bb]);
                }
            }
        }
    }
    // the pinned control points: from rest, c0 = c1 = c2 = the start (held there until
    // the hold ends); in a receding horizon, the three that fix the state already planned
    for (j, pin) in pins.iter().enumerate().take(m) {
        for i in 0..N_JOINTS {
            push_row(
                &[(var(j, i), 1.0)],
                pin[i],
                &mut ai,
                &mut aj,
                &mut av,
                &mut b,
            );
            push_row(
                &[(var(j, i), -1.0)],
                -pin[i],
                &mut ai,
                &mut aj,
                &mut av,
                &mut b,
            );
        }
    }
    // limits on the control points and their differences; the trust region
    let h = s.h;
    for i in 0..N_JOINTS {
        let l = &rig.chain.joints[i].limits;
        let margin = 0.5 * cfg.limit_margin_rad;
        let [vmax, amax, jmax] = difference_bounds(rig, o, h, i);
        for j in 0..m {
            let x = var(j, i);
            let hi = (l.max_rad - margin).min(s.c[j][i] + trust);
            let lo = (l.min_rad + margin).max(s.c[j][i] - trust);
            push_row(&[(x, 1.0)], hi, &mut ai, &mut aj, &mut av, &mut b);
            push_row(&[(x, -1.0)], -lo, &mut ai, &mut aj, &mut av, &mut b);
            if j + 1 < m {
                let e = [(var(j + 1, i), 1.0), (x, -1.0)];
                push_row(&e, vmax, &mut ai, &mut aj, &mut av, &mut b);
                push_row(
                    &e.map(|(c, v)| (c, -v)),
                    vmax,
                    &mut ai,
                    &mut aj,
                    &mut av,
                    &mut b,
                );
            }
            if j + 2 < m {
                let e = [(var(j + 2, i), 1.0), (var(j + 1, i), -2.0), (x, 1.0)];
                push_row(&e, amax, &mut ai, &mut aj, &mut av, &mut b);
                push_row(
                    &e.map(|(c, v)| (c, -v)),
                    amax,
                    &mut ai,
                    &mut aj,
                    &mut av,
                    &mut b,
                );
            }
            if j + 3 < m {
                let e = [
                    (var(j + 3, i), 1.0),
                    (var(j + 2, i), -3.0),
                    (var(j + 1, i), 3.0),
                    (x, -1.0),
                ];
                push_row(&e, jmax, &mut ai, &mut aj, &mut av, &mut b);
                push_row(
                    &e.map(|(c, v)| (c, -v)),
                    jmax,
                    &mut ai,
                    &mut aj,
                    &mut av,
                    &mut b,
                );
            }
        }
    }
    // a tiny ridge keeps P positive definite on the control points
    for x in 0..nq {
        pi.push(x);
        pj.push(x);
        pv.push(1e-9);
    }
    let p = CscMatrix::new_from_triplets(n, n, pi, pj, pv);
    let a = CscMatrix::new_from_triplets(row, n, ai, aj, av);
    let cones = [SupportedConeT::NonnegativeConeT(row)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .ok()?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
    solver.solve();
    if !matches!(
        solver.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return None;
    }
    let x = &solver.solution.x;
    let c: Vec<Joints> = (0..m)
        .map(|j| std::array::from_fn(|i| x[var(j, i)]))
        .collect();
    c.iter().flatten().all(|v| v.is_finite()).then_some(c)
}

/// The bounds on joint `i`'s first, second and third control-point differences that keep
/// its speed, acceleration and jerk within `limit_fraction` of the limits (knot spacing h).
fn difference_bounds(rig: &Rig, o: &OracleOptions, h: f64, i: usize) -> [f64; 3] {
    let l = &rig.chain.joints[i].limits;
    let f = o.limit_fraction;
    [
        f * l.vel_rad_s * h,
        f * l.acc_rad_s2 * h * h,
        f * l.jerk_rad_s3 * h * h * h,
    ]
}

/// Whether control points already meet every bound the QP puts on them (positions within
/// half the limit margin; differences within [`difference_bounds`]).
fn within_bounds(rig: &Rig, cfg: &FollowConfig, o: &OracleOptions, s: &Spline) -> bool {
    let margin = 0.5 * cfg.limit_margin_rad;
    (0..N_JOINTS).all(|i| {
        let l = &rig.chain.joints[i].limits;
        let [v, a, j] = difference_bounds(rig, o, s.h, i);
        let x: Vec<f64> = s.c.iter().map(|p| p[i]).collect();
        x.iter()
            .all(|p| *p >= l.min_rad + margin && *p <= l.max_rad - margin)
            && x.windows(2).all(|w| (w[1] - w[0]).abs() <= v)
            && x.windows(3).all(|w| (w[2] - 2.0 * w[1] + w[0]).abs() <= a)
            && x.windows(4)
                .all(|w| (w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0]).abs() <= j)
    })
}

/// Clamps the control points onto the position bounds (the interior-point solution is
/// within its tolerance of them; the differences' bounds carry the `limit_fraction` margin,
/// far larger than that tolerance).
fn repair(rig: &Rig, cfg: &FollowConfig, c: &mut [Joints]) {
    for i in 0..N_JOINTS {
        let l = &rig.chain.joints[i].limits;
        let margin = 0.5 * cfg.limit_margin_rad;
        for p in c.iter_mut() {
            p[i] = p[i].clamp(l.min_rad + margin, l.max_rad - margin);
        }
    }
}

/// The oracle's trajectory sampled at the robot cycle, as a closed-loop result (the bar
/// exactly on its set-points: the best case), with the Mocap's visibility simulated.
pub fn sample(rig: &Rig, traj: &Trajectory, s: &Spline, mocap_seed: u64) -> LoopResult {
    let dt = rig.cycle_s;
    let n_ticks = (traj.duration_s() / dt).floor() as usize;
    let centre = rig.mocap.nominal.centre();
    let mut mocap = MocapSim::new(rig.mocap.clone(), 1, mocap_seed);
    let (mut exposures, mut seen) = (0usize, 0usize);
    let mocap_dt = 1.0 / rig.mocap.rate_hz;
    let mut next_exposure = 0.0;
    let records = (0..n_ticks)
        .map(|k| {
            let now = k as f64 * dt;
            let (sp, jerk) = s.at(now);
            while next_exposure <= now + 1e-12 {
                let cam = rig.camera_pose(&s.at(next_exposure).0.q);
                if let Some(p_f) = truth_at(traj, next_exposure) {
                    let p_c = (cam.inverse() * Point3::from(p_f)).coords;
                    exposures += 1;
                    seen += mocap.observe(next_exposure, 0, &p_c).position.is_some() as usize;
                }
                next_exposure += mocap_dt;
            }
            let cam = rig.camera_pose(&sp.q);
            let marker_c = truth_at(traj, now).map(|p| (cam.inverse() * Point3::from(p)).coords);
            TickRecord {
                t: now,
                state: State::Following,
                solver: SolverReport::None,
                marker_c,
                in_nominal: marker_c.is_some_and(|p| rig.mocap.nominal.contains(&p)),
                in_operational: marker_c.is_some_and(|p| rig.mocap.operational.contains(&p)),
                centring_error_m: marker_c.map(|p| (p - centre).norm()),
                separation_m: marker_c.map(|p| p.norm()),
                setpoint: sp,
                jerk,
                q_actual: sp.q,
            }
        })
        .collect();
    LoopResult {
        records,
        exposures,
        seen,
        cycle_s: dt,
    }
}

/// One SCP run: its result and how it went.
struct Run {
    spline: Spline,
    j0: f64,
    j: f64,
    iterations: usize,
    unsolved: usize,
    /// Left part-way at `OracleOptions::stop`.
    interrupted: bool,
}

/// Whether the caller asked the plan to stop (`OracleOptions::stop`).
fn asked_to_stop(o: &OracleOptions) -> bool {
    o.stop.is_some_and(|stop| stop())
}

/// Progress on a long plan, logged at most every [`Progress::EVERY_S`] of wall time (so a
/// short plan says nothing), with the time left extrapolated from the work done.
struct Progress {
    what: &'static str,
    start: std::time::Instant,
    last: std::time::Instant,
}

impl Progress {
    const EVERY_S: f64 = 5.0;

    fn new(what: &'static str) -> Self {
        let now = std::time::Instant::now();
        Progress {
            what,
            start: now,
            last: now,
        }
    }

    /// `done` of `total` units of work (SCP steps, or seconds of recording planned).
    fn report(&mut self, done: f64, total: f64, unit: &str) {
        if self.last.elapsed().as_secs_f64() < Self::EVERY_S || done <= 0.0 {
            return;
        }
        self.last = std::time::Instant::now();
        let elapsed = self.start.elapsed().as_secs_f64();
        let left = elapsed / done * (total - done).max(0.0);
        let tenth = |x: f64| (x * 10.0).round() / 10.0;
        tracing::info!(
            "{}: {} of {} {unit}, {elapsed:.0} s so far, about {left:.0} s left",
            self.what,
            tenth(done),
            tenth(total)
        );
    }
}

/// Sequential convex programming from `s` with the control points `pins` fixed; `None` if
/// no step made the start feasible. `feasible`: the start is inside the limits' constraints
/// already (else the first step, with a wide trust region, projects it). `progress` is
/// called after each step.
#[allow(clippy::too_many_arguments)]
fn optimise(
    rig: &Rig,
    cfg: &FollowConfig,
    mut s: Spline,
    samples: &[(f64, Vector3<f64>)],
    faces: &[(Vector3<f64>, f64)],
    o: &OracleOptions,
    pins: &[Joints],
    mut feasible: bool,
    mut progress: impl FnMut(),
) -> Option<Run> {
    let j0 = objective(rig, &s, samples, faces, o.outside_weight);
    let mut j = j0;
    let mut trust = o.trust_rad;
    let (mut its, mut unsolved, mut interrupted) = (0, 0, false);
    // the start must itself be inside the limits' constraints: a first step with a
    // wide trust region projects it (the controller's trajectory is within the limits
    // at the cycle but its knot samples need not be)
    for _ in 0..o.iterations {
        its += 1;
        let t = if feasible { trust } else { 10.0 };
        match step(rig, cfg, &s, samples, faces, o, t, pins) {
            Some(mut c) => {
                repair(rig, cfg, &mut c);
                let cand = Spline { h: s.h, c };
                let jc = objective(rig, &cand, samples, faces, o.outside_weight);
                if !feasible || jc < j {
                    let gain = j - jc;
                    s = cand;
                    j = jc;
                    feasible = true;
                    trust = (trust * 1.5).min(1.0);
                    if gain.abs() < 1e-6 * j.max(1e-9) {
                        break;
                    }
                } else {
                    trust *= 0.5;
                    if trust < 1e-4 {
                        break;
                    }
                }
            }
            None => {
                unsolved += 1;
                trust *= 0.5;
                if trust < 1e-4 {
                    break;
                }
            }
        }
        progress();
        if asked_to_stop(o) {
            interrupted = true;
            break;
        }
    }
    feasible.then_some(Run {
        spline: s,
        j0,
        j,
        iterations: its,
        unsolved,
        interrupted,
    })
}

/// Plans the oracle trajectory. `controller` is the controller's own set-points at the
/// robot cycle (a second start), if any.
pub fn plan(
    rig: &Rig,
    cfg: &FollowConfig,
    traj: &Trajectory,
    controller: Option<&[Joints]>,
    o: &OracleOptions,
) -> (Spline, OracleReport) {
    let faces = half_spaces(&rig.mocap.nominal);
    let duration = traj.duration_s();
    let n_samples = (duration / o.sample_s).floor() as usize;
    let samples: Vec<(f64, Vector3<f64>)> = (0..n_samples)
        .filter_map(|k| {
            let t = k as f64 * o.sample_s;
            truth_at(traj, t).map(|p| (t, p))
        })
        .collect();
    let still = Spline::still(rig.start_q, duration, o.knot_s);
    let mut starts = vec![("standing still", still)];
    if let Some(c) = controller {
        let mut s = Spline::from_samples(c, rig.cycle_s, o.knot_s);
        for p in s.c.iter_mut().take(pinned(o)) {
            *p = rig.start_q;
        }
        starts.push(("controller", s));
    }
    let pins = vec![rig.start_q; pinned(o)];
    let mut best: Option<(f64, Spline, OracleReport)> = None;
    let total = (starts.len() * o.iterations) as f64;
    // the starts are independent: each optimised on its own core, taken in their order
    let progress = std::sync::Mutex::new(Progress::new("oracle"));
    let steps = std::sync::atomic::AtomicUsize::new(0);
    let runs: Vec<(&str, Option<Run>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = starts
            .into_iter()
            .map(|(name, s)| {
                let (samples, faces, pins) = (&samples, &faces, &pins);
                let (progress, steps) = (&progress, &steps);
                let handle = scope.spawn(move || {
                    // standing still is inside every bound; the controller's knot samples
                    // need not be
                    let feasible = within_bounds(rig, cfg, o, &s);
                    optimise(rig, cfg, s, samples, faces, o, pins, feasible, || {
                        let done = steps.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        if let Ok(mut p) = progress.lock() {
                            p.report(done as f64, total, "SCP steps (fewer if it converges)");
                        }
                    })
                });
                (name, handle)
            })
            .collect();
        handles
            .into_iter()
            // a panic in a start's thread is the planner's, as it was on one thread
            .map(|(name, h)| {
                let run = h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
                (name, run)
            })
            .collect()
    });
    for (name, run) in runs {
        let Some(run) = run else {
            continue;
        };
        let interrupted = run.interrupted;
        let (s, j0, j, its, unsolved) = (run.spline, run.j0, run.j, run.iterations, run.unsolved);

        let rep = OracleReport {
            method: "sequential convex programming over uniform cubic B-spline control points in joint space (sparse QP per step, clarabel); limits by the convex-hull property; L1 penalty of leaving the nominal volume, then squared centring error; trust region".into(),
            knot_s: o.knot_s,
            sample_s: o.sample_s,
            knots: s.c.len(),
            samples: samples.len(),
            iterations: its,
            objective_start: j0,
            objective_end: j,
            started_from: name.into(),
            unsolved_steps: unsolved,
            held_until_s: held(o),
            receding_horizon_s: None,
            prediction: None,
            interrupted,
        };
        if interrupted {
            return (s, rep);
        }
        if best.as_ref().is_none_or(|b| j < b.0) {
            best = Some((j, s, rep));
        }
    }
    match best {
        Some((_, s, r)) => (s, r),
        None => {
            let s = Spline::still(rig.start_q, duration, o.knot_s);
            let j = objective(rig, &s, &samples, &faces, o.outside_weight);
            (
                s,
                OracleReport {
                    method: "standing still (no step could be solved)".into(),
                    knot_s: o.knot_s,
                    sample_s: o.sample_s,
                    knots: 0,
                    samples: samples.len(),
                    iterations: 0,
                    objective_start: j,
                    objective_end: j,
                    started_from: "standing still".into(),
                    unsolved_steps: 0,
                    held_until_s: held(o),
                    receding_horizon_s: None,
                    prediction: None,
                    // a start left before it was feasible ends here too
                    interrupted: asked_to_stop(o),
                },
            )
        }
    }
}

/// A predictive planner: at every knot (every `knot_s`) it re-plans the next `horizon_s` by
/// the same SCP as [`plan`], the subject predicted as `o.prediction` says (by default on at
/// its mean velocity over the last [`PREDICTION_WINDOW_S`]), and keeps the plan's first
/// span only. What a model-predictive controller with that prediction could do at best (it
/// is given the true positions up to now: no sensor noise, no latency). Causal unless told
/// the truth: the span from t to t + `knot_s` depends on the subject up to t alone. Limits hold by
/// construction: each span's control point is constrained with the three before it, which
/// fix the state the span starts from, and each re-plan keeps every limit over its horizon.
pub fn plan_receding(
    rig: &Rig,
    cfg: &FollowConfig,
    traj: &Trajectory,
    o: &OracleOptions,
    horizon_s: f64,
) -> (Spline, OracleReport) {
    let faces = half_spaces(&rig.mocap.nominal);
    let duration = traj.duration_s();
    let h = o.knot_s;
    let mut global = Spline::still(rig.start_q, duration, h);
    let spans = global.c.len() - 3;
    let n_local = (horizon_s / h).ceil().max(1.0) as usize + 3;
    let mut local = vec![rig.start_q; n_local];
    // the last forecast (kept through a gap in the recording)
    let mut forecast: Option<Forecast> = None;
    let (mut iterations, mut unsolved, mut j0_sum, mut j_sum) = (0, 0, 0.0, 0.0);
    let mut progress = Progress::new("receding-horizon planner");
    let mut interrupted = false;
    for span in 0..spans {
        if asked_to_stop(o) {
            interrupted = true;
            break;
        }
        progress.report(
            span as f64 * h,
            spans as f64 * h,
            "s of the recording planned",
        );
        let t0 = span as f64 * h;
        if let Some(f) = Forecast::from_past(traj, t0, o.prediction, cfg.max_marker_speed) {
            forecast = Some(f);
        }
        // the local spline starts at this span: its first three control points are fixed
        local[..3].copy_from_slice(&global.c[span..span + 3]);
        let taus = (0..)
            .map(|k| k as f64 * o.sample_s)
            .take_while(|tau| *tau < horizon_s && t0 + tau < duration);
        let samples: Vec<(f64, Vector3<f64>)> = match (o.prediction, forecast) {
            (Prediction::Truth, _) => taus
                .filter_map(|tau| Some((tau, truth_at(traj, t0 + tau)?)))
                .collect(),
            (_, Some(f)) => taus.map(|tau| (tau, f.at(t0 + tau))).collect(),
            (_, None) => Vec::new(),
        };
        if !samples.is_empty() {
            let s = Spline {
                h,
                c: local.clone(),
            };
            let pins = local[..3].to_vec();
            // the warm start is the last plan one knot on: projected first only if its
            // appended end breaks a bound (a projection is kept even where it is worse)
            let feasible = within_bounds(rig, cfg, o, &s);
            if let Some(run) = optimise(rig, cfg, s, &samples, &faces, o, &pins, feasible, || {}) {
                iterations += run.iterations;
                unsolved += run.unsolved;
                j0_sum += run.j0;
                j_sum += run.j;
                local = run.spline.c;
            }
        }
        global.c[span + 3] = local[3];
        // the warm start of the next span: this plan, one knot on
        local.rotate_left(1);
        let last = local[n_local - 2];
        local[n_local - 1] = last;
    }
    let samples = (duration / o.sample_s).floor() as usize;
    (
        global,
        OracleReport {
            method: format!("receding horizon: at every knot the SCP of the oracle over the next {horizon_s} s, {}; the first span kept", o.prediction.describe()),
            knot_s: o.knot_s,
            sample_s: o.sample_s,
            knots: spans + 3,
            samples,
            iterations,
            objective_start: j0_sum / spans.max(1) as f64,
            objective_end: j_sum / spans.max(1) as f64,
            started_from: "standing still".into(),
            unsolved_steps: unsolved,
            held_until_s: 0.0,
            receding_horizon_s: Some(horizon_s),
            prediction: Some(o.prediction),
            interrupted,
        },
    )
}
