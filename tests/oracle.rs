//! The oracle (`robcap replay --oracle`) on cases with a known answer, and its pieces
//! against independent truth: the B-spline's derivatives by finite differences, the
//! marker's joint Jacobian by finite differences, every limit on the sampled set-points.

use nalgebra::{Point3, Vector3};
use robcap::config::rig::{load_rig, Rig};
use robcap::control::FollowConfig;
use robcap::pipeline::oracle::{
    marker_in_c, motion_onset, plan, plan_receding, sample, Forecast, OracleOptions, Prediction,
    Spline, PREDICTION_WINDOW_S,
};
use robcap::pipeline::replay::{metrics, Metrics};
use robcap::sim::closed_loop::{run, LoopOptions};
use robcap::sim::subject::Trajectory;

mod common;
use common::robcap;

fn rig() -> Rig {
    load_rig(&std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml")).unwrap()
}

fn traj(rate: f64, secs: f64, f: impl Fn(f64) -> Vector3<f64>) -> Trajectory {
    Trajectory {
        rate_hz: rate,
        positions: (0..(rate * secs) as usize)
            .map(|k| Some(f(k as f64 / rate)))
            .collect(),
    }
}

/// The start centre and the horizontal direction from the robot's base through it.
fn centre_and_away(rig: &Rig) -> (Vector3<f64>, Vector3<f64>) {
    let c = rig.start_centre();
    let mut away = c - rig.t_f_b.translation.vector;
    away.z = 0.0;
    (c, away.normalize())
}

fn oracle(rig: &Rig, t: &Trajectory) -> (Metrics, Spline) {
    let cfg = FollowConfig::default();
    let (s, rep) = plan(rig, &cfg, t, None, &OracleOptions::default());
    eprintln!("{rep:?}");
    let r = sample(rig, t, &s, 1);
    (metrics(rig, t, &r), s)
}

/// A replay's `summary.json`.
fn summary(out: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn standing_still(rig: &Rig, t: &Trajectory) -> Metrics {
    let r = run(
        rig,
        &FollowConfig::default(),
        t,
        &LoopOptions {
            follow: false,
            ..LoopOptions::default()
        },
    );
    metrics(rig, t, &r)
}

#[test]
fn a_subject_standing_at_the_centre_keeps_the_bar_still() {
    let rig = rig();
    let c = rig.start_centre();
    let t = traj(100.0, 5.0, |_| c);
    let (m, s) = oracle(&rig, &t);
    assert_eq!(m.in_nominal_fraction, 1.0);
    assert!(m.centring_error_mm.max < 1.0, "{:?}", m.centring_error_mm);
    assert_eq!(m.limit_violations, 0);
    for p in &s.c {
        for i in 0..6 {
            assert!((p[i] - rig.start_q[i]).abs() < 1e-4, "{p:?}");
        }
    }
}

#[test]
fn a_path_on_a_circle_the_first_axis_can_follow_is_kept_centred() {
    // the nominal centre turned about A1's axis (the base's vertical through its origin):
    // turning A1 by the same angle keeps it exactly at the centre
    let rig = rig();
    let c_b = rig.t_f_b.inverse() * Point3::from(rig.start_centre());
    let t = traj(100.0, 12.0, |t| {
        let th = 0.4 * (0.5 * t).sin() * (1.0 - (-t).exp());
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), th);
        (rig.t_f_b * (r * c_b)).coords
    });
    let (m, _) = oracle(&rig, &t);
    let still = standing_still(&rig, &t);
    eprintln!(
        "circle: oracle {:.3} inside, {:.0} mm mean; standing still {:.3}, {:.0} mm",
        m.in_nominal_fraction,
        m.centring_error_mm.mean,
        still.in_nominal_fraction,
        still.centring_error_mm.mean
    );
    assert_eq!(m.in_nominal_fraction, 1.0);
    assert!(m.centring_error_mm.mean < 20.0, "{:?}", m.centring_error_mm);
    assert!(m.centring_error_mm.mean < 0.1 * still.centring_error_mm.mean);
    assert_eq!(m.limit_violations, 0);
}

#[test]
fn a_subject_leaving_the_reachable_space_is_kept_as_long_as_the_arm_can() {
    // straight away from the robot at 1.5 m/s after a second: out of reach well before the end
    let rig = rig();
    let (c, away) = centre_and_away(&rig);
    let t = traj(100.0, 16.0, |t| c + away * 1.5 * (t - 1.0).max(0.0));
    let (m, _) = oracle(&rig, &t);
    let still = standing_still(&rig, &t);
    eprintln!(
        "leaving: oracle {:.3} inside, standing still {:.3}",
        m.in_nominal_fraction, still.in_nominal_fraction
    );
    assert!(m.in_nominal_fraction < 1.0, "the subject leaves the reach");
    assert!(m.in_nominal_fraction >= still.in_nominal_fraction);
    assert_eq!(m.limit_violations, 0);
    assert!(m.max_joint_speed_ratio <= 1.0 && m.max_joint_jerk_ratio <= 1.0);
}

#[test]
#[allow(clippy::needless_range_loop)]
fn the_splines_derivatives_agree_with_finite_differences() {
    let mut rng = robcap::core::rng::Rng::new(5);
    let c: Vec<[f64; 6]> = (0..12)
        .map(|_| std::array::from_fn(|_| rng.range(-1.0, 1.0)))
        .collect();
    let s = Spline { h: 0.2, c };
    let e = 1e-5;
    for k in 0..200 {
        let t = 0.01 + k as f64 * 0.0089;
        let (a, j) = s.at(t);
        let (p, _) = s.at(t + e);
        let (m, _) = s.at(t - e);
        for i in 0..6 {
            let v = (p.q[i] - m.q[i]) / (2.0 * e);
            let acc = (p.qd[i] - m.qd[i]) / (2.0 * e);
            assert!((v - a.qd[i]).abs() < 1e-5, "velocity at {t}");
            assert!((acc - a.qdd[i]).abs() < 1e-4, "acceleration at {t}");
            // jerk is constant within a span; away from a knot it is the acceleration's slope
            let near_knot = ((t / 0.2) - (t / 0.2).round()).abs() < 1e-3;
            if !near_knot {
                let jd = (p.qdd[i] - m.qdd[i]) / (2.0 * e);
                assert!((jd - j[i]).abs() < 1e-3, "jerk at {t}");
            }
        }
    }
}

#[test]
fn the_markers_joint_jacobian_agrees_with_finite_differences() {
    let rig = rig();
    let p_f = rig.start_centre() + Vector3::new(0.4, -0.3, 0.2);
    let mut q = rig.start_q;
    q[1] += 0.1;
    q[4] -= 0.2;
    let (p0, d) = marker_in_c(&rig, &q, &p_f);
    let direct = (rig.camera_pose(&q).inverse() * Point3::from(p_f)).coords;
    assert!((p0 - direct).norm() < 1e-9);
    let e = 1e-6;
    for i in 0..6 {
        let mut qp = q;
        qp[i] += e;
        let mut qm = q;
        qm[i] -= e;
        let fd = (marker_in_c(&rig, &qp, &p_f).0 - marker_in_c(&rig, &qm, &p_f).0) / (2.0 * e);
        assert!(
            (fd - d[i]).norm() < 1e-5 * fd.norm().max(1.0),
            "joint {i}: {fd} vs {}",
            d[i]
        );
    }
}

#[test]
fn replay_with_the_oracle_writes_its_figures_beside_following_and_standing_still() {
    let out = tempfile::tempdir().unwrap();
    let vicon = [
        "replay",
        "--trajectory",
        "data/Vicon.c3d",
        "--marker",
        "Daphnee:WRIST",
        "--out",
    ];
    let dir = |d: &tempfile::TempDir| d.path().to_str().unwrap().to_owned();
    let o = robcap(&[&vicon[..], &[dir(&out).as_str(), "--oracle"]].concat());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("as often as the oracle"), "{text}");
    let j = summary(out.path());
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(keys(&j["oracle"]), keys(&j["standing_still"]));
    assert_eq!(j["oracle"]["limit_violations"], 0);
    // the oracle centres the marker far better than the controller or the bar standing
    // still, knowing where the wrist goes
    let c = |v: &serde_json::Value| v["centring_error_mm"]["mean"].as_f64().unwrap();
    assert!(c(&j["oracle"]) < c(&j) && c(&j["oracle"]) < c(&j["standing_still"]));
    assert!(j["follow_of_oracle"].as_f64().is_some());
    assert!(j["oracle_report"]["method"]
        .as_str()
        .unwrap()
        .contains("B-spline"));
    // the oracle's trajectory in the controller's columns, a row per tick, and its
    // in-nominal column agrees with the summary's fraction
    let ticks = std::fs::read_to_string(out.path().join("ticks.csv")).unwrap();
    let oracle = std::fs::read_to_string(out.path().join("oracle_ticks.csv")).unwrap();
    assert_eq!(ticks.lines().next(), oracle.lines().next());
    assert_eq!(ticks.lines().count(), oracle.lines().count());
    let col = oracle
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "in_nominal")
        .unwrap();
    // the fraction is of the ticks where the recording has the marker
    let rows: Vec<&str> = oracle
        .lines()
        .skip(1)
        .filter(|r| r.split(',').nth(col).is_some_and(|c| !c.is_empty()))
        .collect();
    let inside = rows
        .iter()
        .filter(|r| r.split(',').nth(col) == Some("1"))
        .count();
    let fraction = j["oracle"]["in_nominal_fraction"].as_f64().unwrap();
    assert!(
        (inside as f64 / rows.len() as f64 - fraction).abs() < 1e-9,
        "{inside} of {} rows inside, the summary says {fraction}",
        rows.len()
    );
    // the plots draw the oracle beside following and standing still: the same replay
    // without it draws other images (the run itself is deterministic, so only the oracle's
    // series can differ)
    let plain = tempfile::tempdir().unwrap();
    let o = robcap(&[&vicon[..], &[dir(&plain).as_str()]].concat());
    assert!(o.status.success());
    assert_eq!(
        std::fs::read(plain.path().join("ticks.csv")).unwrap(),
        ticks.as_bytes()
    );
    for png in ["marker_path.png", "centring_error.png", "joints.png"] {
        let with = std::fs::read(out.path().join(png)).unwrap();
        let without = std::fs::read(plain.path().join(png)).unwrap();
        assert_ne!(with, without, "{png} does not show the oracle");
    }
}

#[test]
fn the_causal_oracle_holds_the_bar_until_the_subject_has_moved() {
    // standing for 1.1 s, then away at 1.5 m/s: it is 50 mm from its first place after
    // 1.1 + 0.05 / 1.5 s, at the first 100 Hz sample beyond
    let rig = rig();
    let (c, away) = centre_and_away(&rig);
    let t = traj(100.0, 6.0, |t| c + away * 1.5 * (t - 1.1).max(0.0));
    let onset = motion_onset(&t, 0.05).expect("it moves");
    let exact = 1.1 + 0.05 / 1.5;
    assert!(onset > exact && onset <= exact + 0.01 + 1e-9, "{onset}");
    assert_eq!(motion_onset(&traj(100.0, 2.0, |_| c), 0.05), None);
    let o = OracleOptions {
        hold_until_s: onset,
        ..OracleOptions::default()
    };
    let (s, rep) = plan(&rig, &FollowConfig::default(), &t, None, &o);
    // held to the last knot not after the onset (knots every 0.2 s)
    assert!(
        (rep.held_until_s - 1.0).abs() < 1e-12,
        "{}",
        rep.held_until_s
    );
    let r = sample(&rig, &t, &s, 1);
    let mut moved = false;
    for rec in &r.records {
        let d = (0..6)
            .map(|i| (rec.setpoint.q[i] - rig.start_q[i]).abs())
            .fold(0.0, f64::max);
        if rec.t <= rep.held_until_s {
            assert!(
                d < 1e-9,
                "moved {d} rad at {} s, before the hold ended",
                rec.t
            );
            assert!(rec.setpoint.qd.iter().all(|v| v.abs() < 1e-9));
        } else if d > 1e-3 {
            moved = true;
        }
    }
    assert!(moved, "the bar follows once the hold ends");
    let m = metrics(&rig, &t, &r);
    assert_eq!(m.limit_violations, 0);
    // the free oracle, on the same subject, moved before the onset
    let (s, rep) = plan(
        &rig,
        &FollowConfig::default(),
        &t,
        None,
        &OracleOptions::default(),
    );
    assert_eq!(rep.held_until_s, 0.0);
    let early = sample(&rig, &t, &s, 1)
        .records
        .iter()
        .filter(|r| r.t <= 1.0)
        .map(|r| {
            (0..6)
                .map(|i| (r.setpoint.q[i] - rig.start_q[i]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(early > 1e-3, "the free oracle anticipates: {early} rad");
}

#[test]
fn replay_refuses_a_causal_oracle_without_the_oracle() {
    let out = tempfile::tempdir().unwrap();
    let out = out.path().join("o");
    let o = robcap(&[
        "replay",
        "--synthetic",
        "walk",
        "--duration",
        "2",
        "--oracle-causal",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    // the refusal names --oracle as the missing flag (not just the usage's --oracle-causal)
    assert!(
        e.contains("required arguments were not provided")
            && e.lines().any(|l| l.trim() == "--oracle"),
        "{e}"
    );
}

/// Two subjects, the same until 1.1 s at the start centre: one stands on, the other
/// leaves at 1.5 m/s.
fn stays_and_leaves(rig: &Rig) -> (Trajectory, Trajectory) {
    let (c, away) = centre_and_away(rig);
    let stays = traj(100.0, 4.0, |_| c);
    let leaves = traj(100.0, 4.0, |t| c + away * 1.5 * (t - 1.1).max(0.0));
    (stays, leaves)
}

#[test]
fn the_receding_horizon_planner_sees_only_the_past() {
    // Two subjects, the same until 1.1 s: one stands on, the other leaves at 1.5 m/s. The
    // span from t to t + 0.2 s is planned at t, so every control point committed at t ≤ 1.0 s
    // (spans 0–5: control points 0–8) must be the same bit for bit.
    let rig = rig();
    let (stays, leaves) = stays_and_leaves(&rig);
    let cfg = FollowConfig::default();
    let o = OracleOptions::default();
    let (a, rep) = plan_receding(&rig, &cfg, &stays, &o, 2.0);
    let (b, _) = plan_receding(&rig, &cfg, &leaves, &o, 2.0);
    assert_eq!(rep.receding_horizon_s, Some(2.0));
    assert_eq!(a.c.len(), b.c.len());
    assert_eq!(a.c[..9], b.c[..9], "planned from the same past");
    // the subject standing at the centre: the bar stays where it is
    for p in &a.c {
        for i in 0..6 {
            assert!((p[i] - rig.start_q[i]).abs() < 1e-4, "{p:?}");
        }
    }
    // the one leaving is followed once it has been seen to leave, within every limit
    let moved = b.c[9..]
        .iter()
        .map(|p| {
            (0..6)
                .map(|i| (p[i] - rig.start_q[i]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(moved > 0.01, "it follows: {moved} rad");
    let m = metrics(&rig, &leaves, &sample(&rig, &leaves, &b, 1));
    let still = standing_still(&rig, &leaves);
    assert_eq!(m.limit_violations, 0);
    assert!(m.max_joint_speed_ratio <= 1.0 && m.max_joint_accel_ratio <= 1.0);
    assert!(m.max_joint_jerk_ratio <= 1.0);
    assert!(
        m.in_nominal_fraction >= still.in_nominal_fraction,
        "{} against standing still's {}",
        m.in_nominal_fraction,
        still.in_nominal_fraction
    );
}

/// The forecasts against a subject at constant acceleration (exact: a window's mean
/// velocity is then the velocity at its middle): the acceleration forecast is the path
/// itself until the speed cap, then a straight line at the cap; the velocity forecast is
/// the tangent at the window's middle, moved to now.
#[test]
fn forecasts_of_a_subject_at_constant_acceleration() {
    let (p0, v0, a) = (
        Vector3::new(0.5, -1.0, 1.0),
        Vector3::new(0.3, 0.0, 0.1),
        Vector3::new(1.5, -0.5, 0.2),
    );
    let truth = |t: f64| p0 + v0 * t + a * (0.5 * t * t);
    let speed = |t: f64| (v0 + a * t).norm();
    let t = traj(100.0, 4.0, truth);
    let now = 1.0;
    let w = PREDICTION_WINDOW_S;
    let f = Forecast::from_past(&t, now, Prediction::Acceleration, 10.0).unwrap();
    assert!((f.a - a).norm() < 1e-9, "{:?}", f.a);
    assert!((f.v - (v0 + a * now)).norm() < 1e-9, "{:?}", f.v);
    for tau in [0.0, 0.3, 1.0, 2.5] {
        assert!((f.at(now + tau) - truth(now + tau)).norm() < 1e-8, "{tau}");
    }
    // capped at 2.5 m/s: find when the true speed gets there by bisection
    let cap = 2.5;
    let capped = Forecast::from_past(&t, now, Prediction::Acceleration, cap).unwrap();
    let (mut lo, mut hi) = (now, 10.0);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if speed(mid) < cap {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let t_cap = lo;
    assert!(t_cap > now + 0.1 && t_cap < now + 2.0, "{t_cap}");
    for tau in [0.0, 0.5 * (t_cap - now), t_cap - now] {
        assert!(
            (capped.at(now + tau) - truth(now + tau)).norm() < 1e-8,
            "{tau}"
        );
    }
    for after in [0.1, 1.0, 3.0] {
        let expected = truth(t_cap) + (v0 + a * t_cap) * after;
        assert!(
            (capped.at(t_cap + after) - expected).norm() < 1e-6,
            "{after}"
        );
        // at the cap, by finite differences
        let d = 1e-4;
        let v = (capped.at(t_cap + after + d) - capped.at(t_cap + after - d)) / (2.0 * d);
        assert!((v.norm() - cap).abs() < 1e-6, "{after}: {}", v.norm());
    }
    // a subject already faster than the cap keeps its speed, never slowing to the cap
    let slow_cap = Forecast::from_past(&t, now, Prediction::Acceleration, 0.1).unwrap();
    assert!((slow_cap.at(now + 1.0) - (truth(now) + (v0 + a * now))).norm() < 1e-8);
    // the velocity forecast: the mean over the last window, no acceleration
    let fv = Forecast::from_past(&t, now, Prediction::Velocity, 10.0).unwrap();
    assert_eq!(fv.a, Vector3::zeros());
    assert!((fv.v - (v0 + a * (now - 0.5 * w))).norm() < 1e-9);
    assert!((fv.at(now + 1.0) - (truth(now) + fv.v)).norm() < 1e-12);
    // too short a past: no acceleration yet, and at the first sample no velocity
    let early = Forecast::from_past(&t, 1.5 * w, Prediction::Acceleration, 10.0).unwrap();
    assert_eq!(early.a, Vector3::zeros());
    let first = Forecast::from_past(&t, 0.0, Prediction::Acceleration, 10.0).unwrap();
    assert_eq!((first.v, first.a), (Vector3::zeros(), Vector3::zeros()));
    // not seen now: no forecast
    let mut gap = t.clone();
    gap.positions[100] = None;
    assert!(Forecast::from_past(&gap, now, Prediction::Acceleration, 10.0).is_none());
}

/// Told the truth, the receding planner is no longer causal: it moves for a departure it
/// has not seen yet, within every limit; a subject standing on still keeps the bar still.
#[test]
fn the_receding_planner_told_the_future_moves_before_the_subject() {
    let rig = rig();
    let (stays, leaves) = stays_and_leaves(&rig);
    let cfg = FollowConfig::default();
    let o = OracleOptions {
        prediction: Prediction::Truth,
        ..OracleOptions::default()
    };
    let (a, rep) = plan_receding(&rig, &cfg, &stays, &o, 2.0);
    let (b, _) = plan_receding(&rig, &cfg, &leaves, &o, 2.0);
    assert_eq!(rep.prediction, Some(Prediction::Truth));
    assert!(rep.method.contains("true future"), "{}", rep.method);
    for p in &a.c {
        for i in 0..6 {
            assert!((p[i] - rig.start_q[i]).abs() < 1e-4, "{p:?}");
        }
    }
    let early = b.c[..9]
        .iter()
        .zip(&a.c[..9])
        .map(|(p, q)| (0..6).map(|i| (p[i] - q[i]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(early > 1e-3, "it moves before 1.1 s: {early} rad");
    let m = metrics(&rig, &leaves, &sample(&rig, &leaves, &b, 1));
    assert_eq!(m.limit_violations, 0);
    assert!(m.max_joint_speed_ratio <= 1.0 && m.max_joint_accel_ratio <= 1.0);
    assert!(m.max_joint_jerk_ratio <= 1.0);
}

#[test]
fn replay_reports_the_receding_horizon_planner_and_checks_its_horizon() {
    let replay = |extra: &[&str], out: &tempfile::TempDir| {
        let head = [
            "replay",
            "--synthetic",
            "sprint-away",
            "--duration",
            "3",
            "--oracle",
        ];
        let tail = ["--out", out.path().to_str().unwrap()];
        robcap(&[&head[..], extra, &tail[..]].concat())
    };
    let out = tempfile::tempdir().unwrap();
    let o = replay(&["--oracle-receding", "1.5"], &out);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        text.contains("as often as the receding-horizon planner (1.5 s)"),
        "{text}"
    );
    let j = summary(out.path());
    assert_eq!(j["oracle_report"]["receding_horizon_s"], 1.5);
    assert_eq!(j["oracle_report"]["prediction"], "velocity");
    assert_eq!(j["oracle"]["limit_violations"], 0);
    let o = replay(
        &["--oracle-receding", "1.5", "--oracle-prediction", "truth"],
        &out,
    );
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}");
    assert!(
        text.contains("as often as the receding-horizon planner (1.5 s, told the future)"),
        "{text}"
    );
    let j = summary(out.path());
    assert_eq!(j["oracle_report"]["prediction"], "truth");
    // refused before anything runs: nothing written
    let fresh = tempfile::tempdir().unwrap();
    for bad in ["0.1", "NaN", "11"] {
        let o = replay(&["--oracle-receding", bad], &fresh);
        assert!(!o.status.success(), "{bad} accepted");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("--oracle-receding"), "{bad}: {e}");
        assert!(!fresh.path().join("summary.json").exists(), "{bad}");
    }
    let o = replay(&["--oracle-prediction", "truth"], &fresh);
    assert!(
        !o.status.success(),
        "a prediction without a receding planner"
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--oracle-receding"), "{e}");
    assert!(!fresh.path().join("summary.json").exists());
    let o = replay(&["--oracle-causal", "--oracle-receding", "2"], &fresh);
    assert!(!o.status.success(), "causal and receding together");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("cannot be used with"), "{e}");
}

/// `--oracle-knot` sets the plan's time grain: the causal oracle's hold ends at the last
/// 0.05 s knot not after the onset (not the last 0.2 s one), and the summary says which
/// knot and samples were used. A knot outside 0.02–1 s is refused before anything runs.
#[test]
fn replay_plans_the_oracle_on_a_finer_knot_and_checks_it() {
    let replay = |extra: &[&str], out: &std::path::Path| {
        let head = ["replay", "--synthetic", "sprint-away", "--duration", "1.5"];
        let tail = ["--out", out.to_str().unwrap()];
        robcap(&[&head[..], extra, &tail[..]].concat())
    };
    let out = tempfile::tempdir().unwrap();
    let o = replay(
        &["--oracle", "--oracle-causal", "--oracle-knot", "0.05"],
        out.path(),
    );
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // "causal: the subject first moves 50 mm from where it was first seen at T s"
    let onset: f64 = text
        .lines()
        .find_map(|l| {
            l.strip_prefix("causal: the subject first moves 50 mm from where it was first seen at ")
        })
        .and_then(|l| l.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no onset line: {text}"));
    let j = summary(out.path());
    let rep = &j["oracle_report"];
    assert_eq!(rep["knot_s"], 0.05);
    assert_eq!(rep["sample_s"], 0.01);
    // 1.5 s of 0.05 s spans, plus the cubic spline's three
    assert_eq!(rep["knots"], 33);
    assert_eq!(rep["samples"], 150);
    let held = rep["held_until_s"].as_f64().unwrap();
    let expect = (onset / 0.05 + 1e-9).floor() * 0.05;
    assert!((held - expect).abs() < 1e-9, "held {held}, onset {onset}");
    // a knot of 0.2 s would have held it to a whole 0.2 s: here it is finer
    assert!(
        held > (onset / 0.2).floor() * 0.2 + 1e-9,
        "held {held}, onset {onset}"
    );
    assert!(
        text.contains(&format!(
            "as often as the causal oracle (held until {} s)",
            (held * 1e3).round() / 1e3
        )),
        "{text}"
    );
    assert_eq!(j["oracle"]["limit_violations"], 0);
    let fresh = tempfile::tempdir().unwrap();
    for bad in ["0", "0.01", "NaN", "2"] {
        let o = replay(&["--oracle", "--oracle-knot", bad], fresh.path());
        assert!(!o.status.success(), "{bad} accepted");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("--oracle-knot"), "{bad}: {e}");
        assert!(!fresh.path().join("summary.json").exists(), "{bad}");
    }
    let o = replay(&["--oracle-knot", "0.05"], fresh.path());
    assert!(!o.status.success(), "a knot without the oracle");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.lines().any(|l| l.trim() == "--oracle"), "{e}");
}

/// A plan of more than `MAX_SPANS` knot spans (about 6 GB) would fail on allocation: it is
/// refused before anything runs, by replay and by tune, saying what grain would do.
#[test]
fn an_oracle_too_large_to_plan_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    // 400 s in 0.02 s knots: 20000 spans
    let o = robcap(&[
        "replay",
        "--synthetic",
        "walk",
        "--duration",
        "400",
        "--oracle",
        "--oracle-knot",
        "0.02",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--oracle-knot 0.02") && e.contains("20000 spans") && e.contains("0.023 s"),
        "{e}"
    );
    assert!(!out.exists());
    // a recording of 3700 s (10 Hz) is longer than one plan at tune's 0.2 s
    let csv = dir.path().join("long.csv");
    let mut text = String::from("frame,time,W_x,W_y,W_z\n");
    for f in 0..37_001 {
        let t = f as f64 * 0.1;
        text += &format!("{f},{t:.1},{:.1},0.0,1000.0\n", (t % 10.0) * 10.0);
    }
    std::fs::write(&csv, text).unwrap();
    let o = robcap(&[
        "tune",
        "--trajectories",
        csv.to_str().unwrap(),
        "--marker",
        "W",
        "--oracle",
        "--budget",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--oracle") && e.contains("long.csv") && e.contains("18500 spans"),
        "{e}"
    );
    assert!(!out.join("report.json").exists());
}

/// Ctrl-C while the oracle plans a long recording abandons the plan and loses nothing else:
/// following's and standing still's results are written, the summary's `oracle_report`
/// says `interrupted`, and there is no oracle figure or trajectory.
#[test]
fn ctrl_c_during_the_oracle_keeps_the_replay() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_robcap"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "replay",
            "--synthetic",
            "walk",
            "--duration",
            "60",
            "--oracle",
        ])
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut text = String::new();
    // a 60 s walk takes tens of seconds to plan: the signal comes while it does
    for line in lines.by_ref() {
        let line = line.unwrap();
        text += &line;
        text.push('\n');
        if line.starts_with("planning the oracle") {
            break;
        }
    }
    // SAFETY: kill(2) on our own child's pid
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    for line in lines {
        text += &line.unwrap();
        text.push('\n');
    }
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}: {text}");
    assert!(text.contains("oracle interrupted (Ctrl-C)"), "{text}");
    let j = summary(&out);
    assert_eq!(j["oracle_report"]["interrupted"], true, "{j}");
    assert!(j.get("oracle").is_none(), "{j}");
    assert!(j.get("follow_of_oracle").is_none(), "{j}");
    assert!(j["in_nominal_fraction"].as_f64().unwrap() > 0.0);
    assert!(out.join("ticks.csv").exists() && out.join("joints.png").exists());
    assert!(!out.join("oracle_ticks.csv").exists());
}

/// `OracleOptions::stop` is asked as the plans go: asked yes, both planners come back
/// marked interrupted after one step; never asked, not.
#[test]
fn a_stop_request_interrupts_both_planners() {
    let rig = rig();
    let (c, away) = centre_and_away(&rig);
    let t = traj(100.0, 4.0, |t| c + away * 1.5 * t);
    let cfg = FollowConfig::default();
    let stop = OracleOptions {
        stop: Some(|| true),
        ..OracleOptions::default()
    };
    let (_, rep) = plan(&rig, &cfg, &t, None, &stop);
    assert!(rep.interrupted && rep.iterations <= 1, "{rep:?}");
    let (_, rep) = plan_receding(&rig, &cfg, &t, &stop, 1.0);
    assert!(rep.interrupted && rep.iterations == 0, "{rep:?}");
    let (_, rep) = plan(&rig, &cfg, &t, None, &OracleOptions::default());
    assert!(!rep.interrupted && rep.iterations > 1, "{rep:?}");
}
