//! `robcap tune`: the follow controller's tunables searched against recorded movements, by
//! the closed-loop replay the daemon's own controller runs, with CMA-ES (the `cmaes` crate,
//! seeded, both cores). Pure apart from the optimiser's threads: the caller loads the
//! recordings and writes the outputs.

use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::config::rig::Rig;
use crate::control::{FollowConfig, FollowSettings};
use crate::pipeline::replay::{metrics, Metrics};
use crate::sim::closed_loop::{run, LoopOptions, LoopResult};
use crate::sim::subject::Trajectory;

/// One tunable: its key in `config/follow.toml`, its search range, and whether it is
/// searched on a log scale.
pub struct Param {
    pub key: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
    get: fn(&FollowSettings) -> f64,
    set: fn(&mut FollowSettings, f64),
}

macro_rules! param {
    ($key:literal, $lo:expr, $hi:expr, $log:expr, $($field:tt)+) => {
        Param {
            key: $key,
            lo: $lo,
            hi: $hi,
            log: $log,
            get: |s| s.$($field)+,
            set: |s, v| s.$($field)+ = v,
        }
    };
}

/// Every tunable of the follow law, the estimator, the QP and the planning margins, with
/// the range searched (inside the range `validate` accepts). The supervisor's timeouts, the
/// separation distance and how far the bar draws back (`max_retreat_m`: more always centres
/// a near subject better, by swinging the arm aside) are safety settings, not tuned.
pub fn params() -> Vec<Param> {
    vec![
        param!("effect_latency_s", 0.0, 0.3, false, effect_latency_s),
        param!("gain.x", 0.1, 10.0, true, gain[0]),
        param!("gain.y", 0.1, 10.0, true, gain[1]),
        param!("gain.z", 0.1, 10.0, true, gain[2]),
        param!("dead_band_m.x", 0.0, 0.5, false, dead_band_m[0]),
        param!("dead_band_m.y", 0.0, 0.5, false, dead_band_m[1]),
        param!("dead_band_m.z", 0.0, 1.0, false, dead_band_m[2]),
        param!("max_cartesian_accel", 0.1, 10.0, true, max_cartesian_accel),
        param!("feed_forward", 0.0, 1.5, false, feed_forward),
        param!("orientation_gain", 0.1, 10.0, true, orientation_gain),
        param!("corner_gain_scale", 0.5, 8.0, true, corner_gain_scale),
        param!(
            "corner_orientation_scale",
            0.5,
            8.0,
            true,
            corner_orientation_scale
        ),
        param!("weight_orientation", 0.1, 100.0, true, weight_orientation),
        param!("damping", 0.001, 1.0, true, damping),
        param!("posture_weight", 0.0, 0.5, false, posture_weight),
        param!("posture_gain", 0.0, 3.0, false, posture_gain),
        param!("velocity_scale", 0.5, 1.0, false, velocity_scale),
        param!("acceleration_scale", 0.5, 1.0, false, acceleration_scale),
        param!(
            "acceleration_horizon_s",
            0.02,
            1.0,
            true,
            acceleration_horizon_s
        ),
        param!("limit_margin_rad", 0.01, 0.2, false, limit_margin_rad),
        param!("process_noise", 0.1, 200.0, true, process_noise),
        param!("measurement_noise_m", 1e-4, 1e-2, true, measurement_noise_m),
    ]
}

/// The weights of the score (lower is better), `config/tune.toml`'s `[score]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Weights {
    /// Per unit of time inside the nominal volume (a fraction; of the oracle's, when given).
    pub in_nominal: f64,
    /// Per metre of mean centring error.
    pub centring_mean_m: f64,
    /// Per metre of 95th-percentile centring error.
    pub centring_p95_m: f64,
    /// Per unit of time the marker is visible.
    pub visible: f64,
    /// Per unit of the peak joint speed, acceleration and jerk ratios above `aggressive_above`.
    pub aggressiveness: f64,
    pub aggressive_above: f64,
    /// Per unit of the fraction of ticks with a joint accelerating above 95 % of its limit.
    pub near_limits: f64,
    /// Per velocity reversal per second and joint (a reversal: the joint's speed changes
    /// sign while above 0.02 rad/s on both sides).
    pub oscillation: f64,
    /// Per unit of the fraction of time inside the nominal volume that following loses to
    /// the bar standing still on the same recording (the floor: following must
    /// never lose to standing still).
    pub behind_still_inside: f64,
    /// Per unit of the fraction by which following's mean centring error exceeds standing
    /// still's (relative, so that a few millimetres lost on a close recording count as much
    /// as metres on a subject far away).
    pub behind_still_centring: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self {
            in_nominal: 1.0,
            centring_mean_m: 0.3,
            centring_p95_m: 0.1,
            visible: 0.2,
            aggressiveness: 0.2,
            aggressive_above: 0.9,
            near_limits: 0.2,
            oscillation: 0.05,
            behind_still_inside: 10.0,
            behind_still_centring: 3.0,
        }
    }
}

impl Weights {
    /// Every weight finite and in [0, 1e6] (a negative one would reward what it should
    /// penalise), `aggressive_above` in [0, 1] (a fraction of the limits); `path` is the file
    /// they came from, for the error.
    pub fn check(&self, path: &std::path::Path) -> Result<(), crate::config::ConfigError> {
        let weights = [
            ("in_nominal", self.in_nominal),
            ("centring_mean_m", self.centring_mean_m),
            ("centring_p95_m", self.centring_p95_m),
            ("visible", self.visible),
            ("aggressiveness", self.aggressiveness),
            ("near_limits", self.near_limits),
            ("oscillation", self.oscillation),
            ("behind_still_inside", self.behind_still_inside),
            ("behind_still_centring", self.behind_still_centring),
        ];
        for (key, v) in weights {
            if !(0.0..=1e6).contains(&v) {
                return Err(crate::config::ConfigError::invalid(
                    path,
                    "score",
                    key,
                    v,
                    "a weight must be finite and in [0, 1e6]",
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.aggressive_above) {
            return Err(crate::config::ConfigError::invalid(
                path,
                "score",
                "aggressive_above",
                self.aggressive_above,
                "a fraction of the limits, in [0, 1]",
            ));
        }
        Ok(())
    }
}

/// A recording to tune on: its name, the subject placed in F, and (optionally) the oracle's
/// in-nominal fraction on it.
pub struct Case {
    pub name: String,
    pub traj: Trajectory,
    pub oracle_in_nominal: Option<f64>,
    pub still: Metrics,
}

impl Case {
    /// A case of `traj` (placed in F), with the bar standing still measured for comparison.
    pub fn new(rig: &Rig, name: String, traj: Trajectory) -> Self {
        let still = LoopOptions {
            follow: false,
            ..LoopOptions::default()
        };
        let r = run(rig, &FollowConfig::default(), &traj, &still);
        Self {
            name,
            still: metrics(rig, &traj, &r),
            traj,
            oracle_in_nominal: None,
        }
    }
}

/// What one candidate scored on one case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseScore {
    pub name: String,
    pub score: f64,
    pub in_nominal_fraction: f64,
    pub in_nominal_of_oracle: Option<f64>,
    pub standing_still_in_nominal: f64,
    pub centring_error_mean_mm: f64,
    pub centring_error_p95_mm: f64,
    pub visible_fraction: f64,
    pub limit_violations: usize,
    pub oscillation_per_s: f64,
}

/// A candidate's score over a set of cases (the mean), or why it was rejected.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scored {
    pub score: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected: Option<String>,
    pub cases: Vec<CaseScore>,
}

/// A rejected candidate's score: worse than any accepted one.
pub const REJECTED: f64 = 1e6;

fn oscillation_per_s(r: &LoopResult) -> f64 {
    let mut reversals = 0usize;
    for w in r.records.windows(2) {
        for i in 0..6 {
            let (a, b) = (w[0].setpoint.qd[i], w[1].setpoint.qd[i]);
            if a * b < 0.0 && a.abs() > 0.02 && b.abs() > 0.02 {
                reversals += 1;
            }
        }
    }
    let secs = r.records.len() as f64 * r.cycle_s;
    reversals as f64 / secs.max(1e-9) / 6.0
}

/// Scores one candidate on every case (the closed loop of the daemon's controller).
pub fn score(
    rig: &Rig,
    cfg: &FollowConfig,
    cases: &[Case],
    w: &Weights,
    servo_lag_s: f64,
) -> Scored {
    let opts = LoopOptions {
        servo_lag_s,
        ..LoopOptions::default()
    };
    let mut out = Vec::with_capacity(cases.len());
    let mut rejected = None;
    for c in cases {
        let r = run(rig, cfg, &c.traj, &opts);
        let m = metrics(rig, &c.traj, &r);
        let near = r
            .records
            .iter()
            .filter(|x| {
                (0..6)
                    .any(|i| x.setpoint.qdd[i].abs() > 0.95 * rig.chain.joints[i].limits.acc_rad_s2)
            })
            .count() as f64
            / r.records.len().max(1) as f64;
        let osc = oscillation_per_s(&r);
        let rel = c
            .oracle_in_nominal
            .filter(|o| *o > 0.0)
            .map(|o| m.in_nominal_fraction / o);
        let inside = rel.unwrap_or(m.in_nominal_fraction);
        let aggr = [
            m.max_joint_speed_ratio,
            m.max_joint_accel_ratio,
            m.max_joint_jerk_ratio,
        ]
        .iter()
        .map(|v| (v - w.aggressive_above).max(0.0))
        .sum::<f64>();
        let s = -w.in_nominal * inside
            + w.centring_mean_m * m.centring_error_mm.mean * 1e-3
            + w.centring_p95_m * m.centring_error_mm.p95 * 1e-3
            - w.visible * m.visible_fraction
            + w.aggressiveness * aggr
            + w.near_limits * near
            + w.oscillation * osc
            + w.behind_still_inside
                * (c.still.in_nominal_fraction - m.in_nominal_fraction).max(0.0)
            + w.behind_still_centring
                * (m.centring_error_mm.mean / c.still.centring_error_mm.mean.max(1.0) - 1.0)
                    .max(0.0);
        if m.limit_violations > 0 && rejected.is_none() {
            rejected = Some(format!(
                "{}: {} ticks beyond a joint limit",
                c.name, m.limit_violations
            ));
        }
        out.push(CaseScore {
            name: c.name.clone(),
            score: s,
            in_nominal_fraction: m.in_nominal_fraction,
            in_nominal_of_oracle: rel,
            standing_still_in_nominal: c.still.in_nominal_fraction,
            centring_error_mean_mm: m.centring_error_mm.mean,
            centring_error_p95_mm: m.centring_error_mm.p95,
            visible_fraction: m.visible_fraction,
            limit_violations: m.limit_violations,
            oscillation_per_s: osc,
        });
    }
    let mean = out.iter().map(|c| c.score).sum::<f64>() / out.len().max(1) as f64;
    Scored {
        score: if rejected.is_some() { REJECTED } else { mean },
        rejected,
        cases: out,
    }
}

/// The settings at a point of the unit cube (each coordinate clamped to [0, 1]).
pub fn settings_at(base: &FollowSettings, ps: &[Param], x: &[f64]) -> FollowSettings {
    let mut s = base.clone();
    for (p, &u) in ps.iter().zip(x) {
        let u = u.clamp(0.0, 1.0);
        let v = if p.log {
            (p.lo.ln() + u * (p.hi.ln() - p.lo.ln())).exp()
        } else {
            p.lo + u * (p.hi - p.lo)
        };
        (p.set)(&mut s, v);
    }
    s
}

/// The point of the unit cube of `s` (values outside a range clamp to its end).
pub fn point_of(s: &FollowSettings, ps: &[Param]) -> Vec<f64> {
    ps.iter()
        .map(|p| {
            let v = (p.get)(s).clamp(p.lo, p.hi);
            if p.log {
                (v.max(p.lo).ln() - p.lo.ln()) / (p.hi.ln() - p.lo.ln())
            } else {
                (v - p.lo) / (p.hi - p.lo)
            }
        })
        .collect()
}

/// One evaluation of the search.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    pub index: usize,
    pub generation: usize,
    pub score: f64,
    pub rejected: Option<String>,
    pub x: Vec<f64>,
}

/// An evaluation as the objective logs it: the point, its score, why it was rejected.
type Logged = (Vec<f64>, f64, Option<String>);

/// How the search went.
pub struct Search {
    pub best: FollowSettings,
    pub best_score: f64,
    pub evaluations: Vec<Evaluation>,
    pub interrupted: bool,
}

/// Searches the tunables by CMA-ES from `base`, at most `budget` evaluations (each a replay
/// of every case); `progress(evaluations, best)` after each generation; `stop()` is asked
/// between generations (Ctrl-C: the best so far is kept).
#[allow(clippy::too_many_arguments)]
pub fn search(
    rig: &Rig,
    base: &FollowSettings,
    cases: &[Case],
    w: &Weights,
    servo_lag_s: f64,
    budget: usize,
    seed: u64,
    mut progress: impl FnMut(usize, f64),
    stop: impl Fn() -> bool,
) -> Search {
    let ps = params();
    let x0 = point_of(base, &ps);
    let log: Mutex<Vec<Logged>> = Mutex::new(Vec::new());
    let objective = |x: &cmaes::DVector<f64>| -> f64 {
        let xs: Vec<f64> = x.iter().copied().collect();
        let s = settings_at(base, &ps, &xs);
        let (score, why) = match s.validate() {
            Ok(cfg) => {
                let r = score(rig, &cfg, cases, w, servo_lag_s);
                (r.score, r.rejected)
            }
            Err(e) => (REJECTED, Some(e.to_string())),
        };
        // out of the unit cube: the clamped point's score, plus the distance (keeps the
        // search inside without a discontinuity)
        let outside: f64 = xs.iter().map(|u| (u - u.clamp(0.0, 1.0)).abs()).sum();
        if let Ok(mut l) = log.lock() {
            l.push((xs, score, why));
        }
        score + outside
    };
    let mut evaluations: Vec<Evaluation> = Vec::new();
    let mut best = (f64::INFINITY, x0.clone());
    let mut interrupted = false;
    let built = cmaes::CMAESOptions::new(x0.clone(), 0.15)
        .seed(seed)
        .max_function_evals(budget.max(2))
        .build(objective);
    let mut state = match built {
        Ok(s) => s,
        Err(_) => {
            return Search {
                best: base.clone(),
                best_score: f64::INFINITY,
                evaluations,
                interrupted,
            }
        }
    };
    let mut generation = 0;
    loop {
        if stop() {
            interrupted = true;
            break;
        }
        let done = state.next_parallel();
        generation += 1;
        // this generation's evaluations, in a deterministic order (the threads finish in
        // any order)
        let mut fresh: Vec<Logged> = log
            .lock()
            .map(|mut l| std::mem::take(&mut *l))
            .unwrap_or_default();
        fresh.sort_by(|a, b| {
            a.0.iter()
                .zip(&b.0)
                .map(|(x, y)| x.total_cmp(y))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        for (x, s, why) in fresh {
            if s < best.0 {
                best = (s, x.clone());
            }
            evaluations.push(Evaluation {
                index: evaluations.len(),
                generation,
                score: s,
                rejected: why,
                x,
            });
        }
        progress(evaluations.len(), best.0);
        if done.is_some() || evaluations.len() >= budget {
            break;
        }
    }
    Search {
        best: settings_at(base, &ps, &best.1),
        best_score: best.0,
        evaluations,
        interrupted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_weights_are_the_defaults() {
        #[derive(serde::Deserialize)]
        struct File {
            score: Weights,
        }
        let f: File = toml::from_str(include_str!("../../config/tune.toml")).unwrap();
        assert_eq!(f.score, Weights::default());
        assert!(f.score.check(std::path::Path::new("tune.toml")).is_ok());
    }

    #[test]
    fn the_unit_cube_maps_onto_the_ranges_and_back() {
        let ps = params();
        let base = FollowSettings::default();
        let x0 = point_of(&base, &ps);
        let back = settings_at(&base, &ps, &x0);
        for p in &ps {
            let (a, b) = ((p.get)(&base), (p.get)(&back));
            assert!(
                (a.clamp(p.lo, p.hi) - b).abs() < 1e-9 * a.abs().max(1.0),
                "{}",
                p.key
            );
        }
        let lo = settings_at(&base, &ps, &vec![0.0; ps.len()]);
        let hi = settings_at(&base, &ps, &vec![1.0; ps.len()]);
        for p in &ps {
            assert!(
                ((p.get)(&lo) - p.lo).abs() < 1e-12 * p.lo.abs().max(1.0),
                "{}",
                p.key
            );
            assert!(
                ((p.get)(&hi) - p.hi).abs() < 1e-9 * p.hi.abs().max(1.0),
                "{}",
                p.key
            );
        }
        // every corner of the searched box is a valid configuration
        assert!(lo.validate().is_ok() && hi.validate().is_ok());
    }
}
