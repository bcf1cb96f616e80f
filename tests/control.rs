//! The follow controller in closed loop on real recordings and synthetic subjects, and its
//! supervisor against bad and missing input.

use std::path::PathBuf;

use nalgebra::{Isometry3, Point3, Vector3};
use robcap::config::rig::{load_rig, Rig};
use robcap::control::{
    Controller, FollowConfig, MarkerSample, RobotState, State, StopReason, TickInputs,
};
use robcap::io::c3d::read_c3d;
use robcap::pipeline::replay::replay;
use robcap::sim::closed_loop::{run, LoopOptions};
use robcap::sim::subject::{from_recording, long_walk, run as running, Trajectory, UpAxis};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn rig() -> Rig {
    load_rig(&root().join("config/rig.toml")).unwrap()
}

/// The default placement: the first sample at the nominal volume's centre, bar at start.
fn placed(rig: &Rig, t: Trajectory) -> Trajectory {
    t.placed_first_at(&rig.start_centre()).unwrap()
}

fn recording(path: PathBuf, marker: &str) -> Trajectory {
    let (rec, _) = read_c3d(&path)
        .unwrap_or_else(|e| panic!("{e} (the shared recordings must sit beside the checkout)"));
    from_recording(&rec, &[marker], UpAxis::Z, &Isometry3::identity()).unwrap()
}

#[test]
fn shipped_follow_config_is_the_default() {
    assert_eq!(
        robcap::config::follow::load_follow(&root().join("config/follow.toml")).unwrap(),
        FollowConfig::default()
    );
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.toml");
    std::fs::write(&p, "velocity_scale = 1.2\n").unwrap();
    let e = robcap::config::follow::load_follow(&p)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("velocity_scale") && e.contains("beyond the robot's limits"),
        "{e}"
    );
    std::fs::write(&p, "gian = [1, 1, 1]\n").unwrap();
    assert!(robcap::config::follow::load_follow(&p)
        .unwrap_err()
        .to_string()
        .contains("gian"));
}

#[test]
fn the_bundled_recording_is_followed_within_every_limit() {
    followed_within_every_limit(&[(root().join("data/Vicon.c3d"), "Daphnee:WRIST")]);
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn shared_recordings_are_followed_within_every_limit() {
    let shared = root().join("../shared/data/c3d");
    followed_within_every_limit(&[
        (shared.join("shd01.c3d"), "RWRA"),
        (shared.join("Gait.c3d"), "RWRI"),
        (shared.join("codamotion_gaitwands_19970212.c3d"), "R.Heel"),
        (shared.join("Eb015si.c3d"), "RFT1"),
    ]);
}

fn followed_within_every_limit(cases: &[(PathBuf, &str)]) {
    let r = rig();
    let cfg = FollowConfig::default();
    for (path, marker) in cases {
        let t = placed(&r, recording(path.clone(), marker));
        let (s, follow, _) = replay(&r, &cfg, &t, &LoopOptions::default());
        let f = &s.follow;
        eprintln!("{} {marker}: in nominal {:.3} (standing still {:.3}), centring error mean {:.0} mm (still {:.0}), speed {:.2} accel {:.2} jerk {:.2}", path.file_name().unwrap().to_string_lossy(), f.in_nominal_fraction, s.standing_still.in_nominal_fraction, f.centring_error_mm.mean, s.standing_still.centring_error_mm.mean, f.max_joint_speed_ratio, f.max_joint_accel_ratio, f.max_joint_jerk_ratio);
        assert_eq!(f.limit_violations, 0);
        assert!(
            f.max_joint_speed_ratio <= 1.0
                && f.max_joint_accel_ratio <= 1.0
                && f.max_joint_jerk_ratio <= 1.0
        );
        assert!(f.min_joint_limit_margin_deg > 0.0);
        assert!(f.min_separation_m >= 1.5 - 0.05, "{}", f.min_separation_m);
        assert!(f.in_nominal_fraction >= 0.99, "{}", f.in_nominal_fraction);
        // every one of these moves beyond the dead band: following centres better
        assert!(f.centring_error_mm.mean < s.standing_still.centring_error_mm.mean);
        // the arm ends at rest or coming to rest smoothly
        let last = follow.records.last().unwrap();
        assert!(
            matches!(last.state, State::Following | State::Holding),
            "{:?}",
            last.state
        );
    }
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn a_lost_marker_brings_the_arm_to_rest_smoothly() {
    // Gait.c3d: RWRI is valid in frames 133–326 of 487; after that it is lost for good.
    let r = rig();
    let t = recording(root().join("../shared/data/c3d/Gait.c3d"), "RWRI");
    let res = run(
        &r,
        &FollowConfig::default(),
        &placed(&r, t),
        &LoopOptions::default(),
    );
    let last = res.records.last().unwrap();
    assert_eq!(last.state, State::Holding);
    assert!(
        last.setpoint.qd.iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        last.setpoint.qd
    );
    assert!(res.records.iter().any(|x| x.state == State::Following));
}

#[test]
fn synthetic_walk_and_run_stay_within_limits() {
    let r = rig();
    for (name, t) in [
        ("walk", long_walk(250.0, 20.0, 3)),
        ("run", running(250.0, 10.0, 4)),
    ] {
        // across the robot's front, so that it can follow for a while
        let turned = Trajectory {
            rate_hz: t.rate_hz,
            positions: t
                .positions
                .iter()
                .map(|p| p.map(|p| Vector3::new(0.0, p.x * 0.2, p.z) + Vector3::new(p.y, 0.0, 0.0)))
                .collect(),
        };
        let (s, _, _) = replay(
            &r,
            &FollowConfig::default(),
            &placed(&r, turned),
            &LoopOptions::default(),
        );
        eprintln!(
            "{name}: in nominal {:.3} (still {:.3}), peak speed ratio {:.2}",
            s.follow.in_nominal_fraction,
            s.standing_still.in_nominal_fraction,
            s.follow.max_joint_speed_ratio
        );
        assert_eq!(s.follow.limit_violations, 0);
        assert!(s.follow.max_joint_speed_ratio <= 1.0 && s.follow.max_joint_jerk_ratio <= 1.0);
        assert!(s.follow.in_nominal_fraction >= s.standing_still.in_nominal_fraction);
    }
}

#[test]
fn the_same_replay_twice_is_bit_identical() {
    let r = rig();
    let t = placed(
        &r,
        recording(root().join("data/Vicon.c3d"), "Daphnee:WRIST"),
    );
    let a = run(&r, &FollowConfig::default(), &t, &LoopOptions::default());
    let b = run(&r, &FollowConfig::default(), &t, &LoopOptions::default());
    assert_eq!(a.records.len(), b.records.len());
    for (x, y) in a.records.iter().zip(&b.records) {
        assert_eq!(x, y);
    }
    assert_eq!(
        robcap::pipeline::replay::ticks_csv(&a).unwrap(),
        robcap::pipeline::replay::ticks_csv(&b).unwrap()
    );
}

/// A controller at the rig's start pose with a marker held at the volume's centre + offset.
struct Bench {
    ctl: Controller,
    rig: Rig,
    q: [f64; 6],
    qd: [f64; 6],
    t: f64,
}

impl Bench {
    fn new() -> Self {
        let rig = rig();
        let ctl = rig.controller(FollowConfig::default());
        Self {
            q: rig.start_q,
            ctl,
            rig,
            qd: [0.0; 6],
            t: 0.0,
        }
    }
    /// One tick with a perfect robot; `marker` in F (None: no sample), robot state optional.
    fn tick(
        &mut self,
        marker: Option<Vector3<f64>>,
        robot_fresh: bool,
        enable: bool,
        nan: bool,
    ) -> robcap::control::Report {
        let cam = self.rig.camera_pose(&self.q);
        let mut samples = Vec::new();
        if let Some(p) = marker {
            let mut pc = (cam.inverse() * Point3::from(p)).coords;
            if nan {
                pc.x = f64::NAN;
            }
            samples.push(MarkerSample {
                exposure_s: self.t,
                position_c: pc,
                bar_pose: None,
            });
        }
        let robot = RobotState {
            stamp_s: if robot_fresh { self.t } else { 0.0 },
            q: self.q,
            qd: self.qd,
        };
        let r = self.ctl.step(&TickInputs {
            now: self.t,
            markers: &samples,
            robot: Some(robot),
            enable,
            held: None,
        });
        self.qd = r.setpoint.qd;
        self.q = r.setpoint.q;
        self.t += 0.004;
        r
    }
}

fn within_limits(rig: &Rig, prev: &robcap::control::SetPoint, next: &robcap::control::SetPoint) {
    for i in 0..6 {
        let l = &rig.chain.joints[i].limits;
        assert!(next.qd[i].abs() <= l.vel_rad_s * (1.0 + 1e-9));
        assert!(next.qdd[i].abs() <= l.acc_rad_s2 * (1.0 + 1e-9));
        let jerk = ((next.qdd[i] - prev.qdd[i]) / 0.004).abs();
        assert!(
            jerk <= l.jerk_rad_s3 * (1.0 + 1e-6),
            "joint {i}: jerk {jerk} > {} (qdd {} → {}, qd {} → {})",
            l.jerk_rad_s3,
            prev.qdd[i],
            next.qdd[i],
            prev.qd[i],
            next.qd[i]
        );
    }
}

#[test]
fn supervisor_holds_resumes_and_stops_within_limits() {
    let mut b = Bench::new();
    let centre = b.rig.start_centre();
    let target = centre + Vector3::new(0.0, 1.0, 0.3); // to the bar's side and up
    let mut prev = b.tick(Some(target), true, true, false).setpoint;
    for _ in 0..100 {
        let r = b.tick(Some(target), true, true, false);
        assert_eq!(r.state, State::Following);
        within_limits(&b.rig, &prev, &r.setpoint);
        prev = r.setpoint;
    }
    assert!(
        prev.qd.iter().any(|v| v.abs() > 1e-3),
        "the arm should be moving"
    );
    // marker lost: hold, decelerating within limits to rest
    let mut states = Vec::new();
    for _ in 0..600 {
        let r = b.tick(None, true, true, false);
        within_limits(&b.rig, &prev, &r.setpoint);
        prev = r.setpoint;
        states.push(r.state);
    }
    assert!(
        states[..62].iter().all(|s| *s == State::Following),
        "the marker timeout is 0.25 s"
    );
    assert_eq!(*states.last().unwrap(), State::Holding);
    assert!(prev.qd.iter().all(|v| v.abs() < 1e-6));
    // marker back: resume without a jump
    let r = b.tick(Some(target), true, true, false);
    assert_eq!(r.state, State::Following);
    assert!(
        (0..6).all(|i| (r.setpoint.q[i] - prev.q[i]).abs() < 1e-4),
        "resumed with a jump"
    );
    within_limits(&b.rig, &prev, &r.setpoint);
    prev = r.setpoint;
    for _ in 0..100 {
        prev = b.tick(Some(target), true, true, false).setpoint;
    }
    // operator disable: stop within limits, then idle
    let mut last = b.tick(Some(target), true, false, false);
    assert_eq!(last.state, State::Stopping);
    within_limits(&b.rig, &prev, &last.setpoint);
    prev = last.setpoint;
    for _ in 0..1000 {
        last = b.tick(Some(target), true, false, false);
        within_limits(&b.rig, &prev, &last.setpoint);
        prev = last.setpoint;
    }
    assert_eq!(last.state, State::Idle);
    // re-enable: follows again
    let r = b.tick(Some(target), true, true, false);
    assert_eq!(r.state, State::Following);
}

#[test]
fn stale_robot_state_and_nan_input_stop_with_a_fault() {
    for kind in ["stale", "nan"] {
        let mut b = Bench::new();
        let centre = b.rig.start_centre();
        let target = centre + Vector3::new(0.0, -1.0, 0.0);
        let mut prev = b.tick(Some(target), true, true, false).setpoint;
        for _ in 0..150 {
            prev = b.tick(Some(target), true, true, false).setpoint;
        }
        let mut last = b.tick(Some(target), kind != "stale", true, kind == "nan");
        assert_eq!(last.state, State::Stopping, "{kind}");
        within_limits(&b.rig, &prev, &last.setpoint);
        prev = last.setpoint;
        let reason = if kind == "stale" {
            StopReason::StaleRobotState
        } else {
            StopReason::NonFiniteInput
        };
        assert_eq!(last.stop_reason, Some(reason));
        for _ in 0..1000 {
            last = b.tick(Some(target), kind != "stale", true, false);
            within_limits(&b.rig, &prev, &last.setpoint);
            prev = last.setpoint;
        }
        assert_eq!(last.state, State::Faulted, "{kind}");
        assert!(prev.qd.iter().all(|v| v.abs() < 1e-6));
        // acknowledged by disabling, then it can follow again
        assert_eq!(b.tick(Some(target), true, false, false).state, State::Idle);
        assert_eq!(
            b.tick(Some(target), true, true, false).state,
            State::Following
        );
    }
}

#[test]
fn a_marker_resting_at_the_centre_needs_no_solver() {
    // The orientation error of an exactly aligned bar once came out NaN (acos of 1 + ε):
    // every tick then fell back. At rest the unconstrained optimum must be taken.
    let mut b = Bench::new();
    let centre = b.rig.start_centre();
    for _ in 0..300 {
        let r = b.tick(Some(centre), true, true, false);
        assert_eq!(r.state, State::Following);
        assert!(!matches!(r.solver, robcap::control::SolverReport::Fallback));
    }
    let r = b.tick(Some(centre), true, true, false);
    assert_eq!(r.solver, robcap::control::SolverReport::Unconstrained);
    assert!(r.setpoint.qd.iter().all(|v| v.abs() < 1e-9));
}

/// An arm that starts following away from the rig's start pose (0.6, 0.25 and −0.25 rad on
/// A1–A3, the bar level), its subject standing at the volume's centre: the posture term
/// holds it where following began, so over 20 s no joint moves more than 0.5° (0.01°
/// measured). Pulled towards the rig's start pose instead, it drifted 8.9° on A3, 5.1° on
/// A2 and 3.8° on A5 until the marker reached the dead band's edges (44 mm high, 119 mm
/// deep). After a disable and an enable elsewhere, following begins from the new pose.
#[test]
fn following_holds_the_arm_near_where_it_began_not_the_rig_start_pose() {
    let mut b = Bench::new();
    let mut q0 = b.rig.start_q;
    q0[0] += 0.6;
    q0[1] += 0.25;
    q0[2] -= 0.25;
    for round in 0..2 {
        b.q = q0;
        b.qd = [0.0; 6];
        let centre = (b.rig.camera_pose(&q0) * Point3::from(b.rig.mocap.nominal.centre())).coords;
        for _ in 0..5000 {
            let r = b.tick(Some(centre), true, true, false);
            assert_eq!(r.state, State::Following, "round {round}");
        }
        for (i, (q, start)) in b.q.iter().zip(&q0).enumerate() {
            let drift = (q - start).to_degrees();
            assert!(
                drift.abs() < 0.5,
                "round {round}: A{} drifted {drift:.2}°",
                i + 1
            );
        }
        // disable until at rest, then start again elsewhere
        for _ in 0..500 {
            b.tick(Some(centre), true, false, false);
        }
        assert_eq!(b.tick(Some(centre), true, false, false).state, State::Idle);
        q0[0] -= 1.0;
        q0[1] -= 0.35;
        q0[2] += 0.35;
    }
}

/// The outside client's finding: after the driver was away for a second and came back with
/// the arm elsewhere (0.36 rad on A2), the set-points stayed on the old plan, and a driver
/// following them lurched at 8.5–9× A2's speed limit — even after disable and enable. Now a
/// plan at rest outside following is the measured arm, and following starts from it.
#[test]
fn a_restarted_driver_is_followed_from_where_the_arm_stands() {
    let mut b = Bench::new();
    let target = b.rig.start_centre() + Vector3::new(0.0, -1.0, 0.0);
    for _ in 0..150 {
        b.tick(Some(target), true, true, false);
    }
    // the driver dies: stale state, a stop within limits, faulted
    let mut prev = b.tick(Some(target), false, true, false).setpoint;
    let mut last = None;
    for _ in 0..1000 {
        let r = b.tick(Some(target), false, true, false);
        within_limits(&b.rig, &prev, &r.setpoint);
        prev = r.setpoint;
        last = Some(r);
    }
    assert_eq!(last.unwrap().state, State::Faulted);
    // it restarts with the arm 0.36 rad away on A2, standing
    let mut moved = b.q;
    moved[1] += 0.36;
    b.q = moved;
    b.qd = [0.0; 6];
    for (enable, state) in [(true, State::Faulted), (false, State::Idle)] {
        let r = b.tick(Some(target), true, enable, false);
        assert_eq!(r.state, state);
        assert_eq!(
            r.setpoint.q, moved,
            "{state:?}: the set-point is not the measured arm"
        );
        assert_eq!(r.setpoint.qd, [0.0; 6]);
    }
    // enable: following starts from the measured arm, within every limit of it
    let standing = robcap::control::SetPoint {
        q: b.q,
        qd: [0.0; 6],
        qdd: [0.0; 6],
    };
    let r = b.tick(Some(target), true, true, false);
    assert_eq!(r.state, State::Following);
    within_limits(&b.rig, &standing, &r.setpoint);
    for i in 0..6 {
        let vmax = b.rig.chain.joints[i].limits.vel_rad_s;
        assert!(
            (r.setpoint.q[i] - standing.q[i]).abs() <= vmax * 0.004,
            "joint {i} jumped {} rad in one cycle",
            r.setpoint.q[i] - standing.q[i]
        );
    }
}

/// Idle (never enabled), the set-point is wherever the standing arm is; while the arm still
/// moves after a stop, the plan's rest is kept (the arm converges to it, it is not yanked to
/// where it happens to be).
#[test]
fn idle_set_points_are_the_standing_arm() {
    let mut b = Bench::new();
    let target = b.rig.start_centre();
    b.tick(Some(target), true, false, false);
    for k in 1..=5 {
        let mut q = b.rig.start_q;
        q[0] += 0.05 * k as f64;
        b.q = q;
        b.qd = [0.0; 6];
        let r = b.tick(Some(target), true, false, false);
        assert_eq!(r.state, State::Idle);
        assert_eq!(r.setpoint.q, q);
    }
    let plan = b.q;
    let mut drifting = plan;
    drifting[0] += 0.01;
    b.q = drifting;
    b.qd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.2];
    let r = b.tick(Some(target), true, false, false);
    assert_eq!(r.setpoint.q, plan, "a moving arm was re-anchored");
}

/// Without enable, a stale robot state once made the status flap idle ↔ faulted every tick
/// (488 changes in 2 s); a stale or bad input while idle changes nothing now.
#[test]
fn a_stale_robot_state_while_idle_does_not_flap() {
    let mut b = Bench::new();
    let target = b.rig.start_centre();
    b.tick(Some(target), true, false, false);
    let mut changes = 0;
    let mut last = State::Idle;
    for k in 0..500 {
        let r = b.tick(Some(target), false, false, k % 7 == 0);
        changes += (r.state != last) as usize;
        last = r.state;
    }
    assert_eq!(changes, 0);
    assert_eq!(last, State::Idle);
}

/// An arm that stops following its set-points (an RSI driver holding after a late answer,
/// a stalled servo) while the plan moves on: the plan stops with a tracking-error fault
/// within the limits, and once at rest the set-point is the arm again — the plan never
/// runs away from the arm.
#[test]
fn an_arm_that_does_not_follow_stops_the_plan_with_a_fault() {
    let mut b = Bench::new();
    let target = b.rig.start_centre() + Vector3::new(0.0, -1.5, 0.0);
    let mut prev = b.tick(Some(target), true, true, false).setpoint;
    for _ in 0..100 {
        prev = b.tick(Some(target), true, true, false).setpoint;
    }
    assert!(
        prev.qd.iter().any(|v| v.abs() > 0.05),
        "the plan should be moving"
    );
    // the arm freezes where it is
    let frozen = b.q;
    let mut reason = None;
    let mut last = None;
    for _ in 0..2000 {
        b.q = frozen;
        b.qd = [0.0; 6];
        let r = b.tick(Some(target), true, true, false);
        within_limits(&b.rig, &prev, &r.setpoint);
        prev = r.setpoint;
        reason = reason.or(r.stop_reason);
        last = Some(r);
    }
    let last = last.unwrap();
    assert_eq!(reason, Some(StopReason::TrackingError));
    assert_eq!(last.state, State::Faulted);
    assert_eq!(last.setpoint.q, frozen, "at rest, the set-point is the arm");
}

#[test]
fn a_subject_outrunning_the_arm_is_kept_towards_the_far_corner() {
    // a sprint straight away from the bar at 1 m/s: the arm reaches its limit and the
    // subject must leave through the far face; turning the camera so that the marker sits
    // towards a far corner (the farthest point of the box from the camera) keeps it inside
    // past the 6.5 m at which it would leave on the axis
    let r = rig();
    let t = placed(&r, robcap::sim::subject::sprint(250.0, 12.0, 1.0, 1));
    let (s, follow, _) = replay(&r, &FollowConfig::default(), &t, &LoopOptions::default());
    assert_eq!(s.follow.limit_violations, 0);
    let last_inside = follow
        .records
        .iter()
        .rev()
        .find(|x| x.in_nominal)
        .and_then(|x| x.marker_c)
        .unwrap();
    eprintln!(
        "in nominal {:.3} (still {:.3}); last inside at {last_inside:?}, {:.2} m from the camera",
        s.follow.in_nominal_fraction,
        s.standing_still.in_nominal_fraction,
        last_inside.norm()
    );
    assert!(
        last_inside.norm() > 6.7,
        "left no farther than the far face's centre"
    );
    assert!(
        last_inside.x.abs() > 1.5 && last_inside.y.abs() > 0.5,
        "left away from the corner"
    );
    assert!(s.follow.in_nominal_fraction > s.standing_still.in_nominal_fraction + 0.1);
}

#[test]
fn the_bar_turns_after_a_corner_aim_faster_than_it_centres() {
    // Off the axis the aim moves towards the corner as fast as the subject leaves; chased at
    // the centring pace (scales 1: the law before the corner scales) the marker leaves
    // sooner. A walk and a 3 m/s sprint away that outrun the arm, neither the default
    // corpus's (other seeds): the defaults keep them inside longer, within every limit.
    let r = rig();
    let plain = {
        let mut s = FollowConfig::default().settings();
        s.corner_gain_scale = 1.0;
        s.corner_orientation_scale = 1.0;
        s.validate().unwrap()
    };
    let opts = LoopOptions {
        mocap_seed: 2,
        ..LoopOptions::default()
    };
    for (name, t) in [
        ("walk", long_walk(250.0, 12.0, 2)),
        (
            "sprint away at 3 m/s",
            robcap::sim::subject::sprint(250.0, 12.0, 3.0, 2),
        ),
    ] {
        let t = placed(&r, t);
        let (shipped, _, _) = replay(&r, &FollowConfig::default(), &t, &opts);
        let (before, _, _) = replay(&r, &plain, &t, &opts);
        let (a, b) = (
            shipped.follow.in_nominal_fraction,
            before.follow.in_nominal_fraction,
        );
        eprintln!("{name}: inside {a:.3} with the corner scales, {b:.3} without");
        assert_eq!(shipped.follow.limit_violations, 0, "{name}");
        // 12 s at 250 Hz: 0.01 is 30 ticks (0.12 s) more inside
        assert!(a > b + 0.01, "{name}: {a:.3} against {b:.3}");
    }
}

/// A sprint towards the bar (`replay --synthetic sprint-towards --speed V --seed S
/// --duration 12`), followed and standing still.
fn sprint_towards(
    r: &Rig,
    cfg: &FollowConfig,
    speed: f64,
    seed: u64,
) -> (
    robcap::pipeline::replay::Summary,
    robcap::sim::closed_loop::LoopResult,
) {
    let start = Vector3::from(robcap::cli::SyntheticArg::SprintTowards.start(r));
    sprint_towards_from(r, cfg, speed, seed, start)
}

/// The same sprint, its first sample at `start` (F).
fn sprint_towards_from(
    r: &Rig,
    cfg: &FollowConfig,
    speed: f64,
    seed: u64,
    start: Vector3<f64>,
) -> (
    robcap::pipeline::replay::Summary,
    robcap::sim::closed_loop::LoopResult,
) {
    let t = robcap::cli::SyntheticArg::SprintTowards
        .trajectory(r, 12.0, speed, seed)
        .placed_first_at(&start)
        .unwrap();
    let opts = LoopOptions {
        mocap_seed: seed,
        ..LoopOptions::default()
    };
    let (s, follow, _) = replay(r, cfg, &t, &opts);
    (s, follow)
}

/// 180 sprints towards the bar (1–2.5 m/s, seeds 1–30), each stopping nearer than the
/// centre's depth, where no pose meets the depth task: following never spends less time
/// inside than standing still. With the corner scales and a posture weight of 0.02, 9 of the
/// first 72 lost the marker (the arm folding back and aside until the bar looked away:
/// 34–39 % inside against 92 %); since `max_retreat_m` bounds the draw-back, 0.02 loses
/// none of the 180 either.
#[test]
fn no_sprint_towards_the_bar_is_lost_to_a_folding_arm() {
    let r = rig();
    let cfg = FollowConfig::default();
    let mut worst = f64::INFINITY;
    for speed in [1.0, 1.25, 1.5, 1.75, 2.0, 2.5] {
        for seed in 1..=30u64 {
            let (s, _) = sprint_towards(&r, &cfg, speed, seed);
            let (a, b) = (
                s.follow.in_nominal_fraction,
                s.standing_still.in_nominal_fraction,
            );
            assert_eq!(s.follow.limit_violations, 0, "{speed} m/s, seed {seed}");
            assert!(
                a >= b,
                "{speed} m/s, seed {seed}: inside {a:.3}, standing still {b:.3}"
            );
            worst = worst.min(a - b);
        }
    }
    eprintln!("smallest lead over standing still: {worst:.4}");
}

/// Fast sprints towards the bar (4–6 m/s, seeds 1–4), from the usual start 7 m out on the
/// bar's axis and from 7.5 m out, 1.2 m high: following never spends less time inside
/// than standing still, and the bar keeps the separation distance. The separation row
/// counts the subject's own approach, so at `separation_gain` 2 a subject running in at
/// 5 m/s asked the bar to back off from 4 m (1.5 + 5/2) faster than it can; the QP's slack
/// then swung the arm aside with A1 (29°) and the subject stopped nearer than the near
/// face, out of view, while the bar held: 9 of these 24 lost to standing still, 5 of them
/// with 7–10 % inside against 94–95 %. At 3 none does.
#[test]
fn a_subject_sprinting_at_the_bar_is_not_lost_out_of_view() {
    let r = rig();
    let cfg = FollowConfig::default();
    let axis = Vector3::from(robcap::cli::SyntheticArg::SprintTowards.start(&r));
    let (mut losses, mut cases) = (Vec::new(), 0);
    for start in [axis, Vector3::new(9.5, 0.0, 1.2)] {
        for speed in [4.0, 5.0, 6.0] {
            for seed in 1..=4u64 {
                let (s, _) = sprint_towards_from(&r, &cfg, speed, seed, start);
                cases += 1;
                let case = format!(
                    "{speed} m/s, seed {seed}, from ({:.2}, {:.2}, {:.2})",
                    start.x, start.y, start.z
                );
                assert_eq!(s.follow.limit_violations, 0, "{case}");
                assert!(
                    s.follow.min_separation_m >= cfg.settings().min_separation_m - 1e-3,
                    "{case}: {:.3} m",
                    s.follow.min_separation_m
                );
                let (a, b) = (
                    s.follow.in_nominal_fraction,
                    s.standing_still.in_nominal_fraction,
                );
                if a < b {
                    losses.push(format!("{case}: inside {a:.3}, standing still {b:.3}"));
                }
            }
        }
    }
    assert!(
        losses.is_empty(),
        "{} of {cases} lost:\n{}",
        losses.len(),
        losses.join("\n")
    );
}

/// Sprints towards the bar that stop 2 m from the camera, 2 m nearer than the centre's
/// depth: the bar draws back at most `max_retreat_m` (0.5 m) from where following began
/// (here the rig's start pose), so it keeps the arm near that pose instead of folding it
/// against its limits for depth no pose near it reaches. On each of 24 (1–2.5 m/s, seeds
/// 1–6): no joint spends more than 2 s within 3° of a position limit (0.92 s at most
/// measured), and following still keeps the marker inside at least as long as standing
/// still and centres it better. A1 turns less than 25° from its start (18.8° at most): a
/// subject coming closer is aimed at on the centre's line, not towards the far corner
/// (36.9° with the corner aim). With the bound lifted (10 m) A1 turns up to 68.3° and a
/// joint stays within 3° of its limit for up to 8.8 s; the test asserts more than 50° and
/// 5 s, so it shows what the bound changes.
#[test]
fn a_subject_stopping_near_the_bar_does_not_swing_the_arm_aside() {
    let r = rig();
    let start = r.start_q;
    let limits: Vec<(f64, f64)> = r
        .chain
        .joints
        .iter()
        .map(|j| (j.limits.min_rad, j.limits.max_rad))
        .collect();
    // (largest A1 turn from the start, longest time within 3° of a limit) over the cases,
    // and each case's A1 turn
    let sweep = |cfg: &FollowConfig, check: bool| {
        let (mut a1_max, mut near_max) = (0.0f64, 0.0f64);
        let mut turns = Vec::new();
        for speed in [1.0, 1.5, 2.0, 2.5] {
            for seed in 1..=6u64 {
                let (s, follow) = sprint_towards(&r, cfg, speed, seed);
                let a1 = follow
                    .records
                    .iter()
                    .map(|k| (k.q_actual[0] - start[0]).abs())
                    .fold(0.0, f64::max)
                    .to_degrees();
                let near_s = follow
                    .records
                    .iter()
                    .filter(|k| {
                        k.q_actual
                            .iter()
                            .zip(&limits)
                            .any(|(q, (lo, hi))| (q - lo).min(hi - q) < 3f64.to_radians())
                    })
                    .count() as f64
                    * follow.cycle_s;
                (a1_max, near_max) = (a1_max.max(a1), near_max.max(near_s));
                turns.push(a1);
                if check {
                    let case = format!("{speed} m/s, seed {seed}");
                    assert_eq!(s.follow.limit_violations, 0, "{case}");
                    assert!(a1 < 25.0, "{case}: A1 turned {a1:.1}°");
                    assert!(near_s < 2.0, "{case}: {near_s:.2} s within 3° of a limit");
                    assert!(
                        s.follow.in_nominal_fraction >= s.standing_still.in_nominal_fraction,
                        "{case}: inside {:.3}, standing still {:.3}",
                        s.follow.in_nominal_fraction,
                        s.standing_still.in_nominal_fraction
                    );
                    assert!(
                        s.follow.centring_error_mm.mean < s.standing_still.centring_error_mm.mean,
                        "{case}: centring {:.0} mm, standing still {:.0}",
                        s.follow.centring_error_mm.mean,
                        s.standing_still.centring_error_mm.mean
                    );
                }
            }
        }
        turns.sort_by(f64::total_cmp);
        let mid = turns.len() / 2;
        (a1_max, near_max, (turns[mid - 1] + turns[mid]) / 2.0)
    };
    let (a1, near, median) = sweep(&FollowConfig::default(), true);
    eprintln!(
        "bounded: A1 up to {a1:.1}° (median {median:.1}°), up to {near:.2} s within 3° of a limit"
    );
    let mut s = FollowConfig::default().settings();
    s.max_retreat_m = 10.0;
    let (a1, near, _) = sweep(&s.validate().unwrap(), false);
    eprintln!("unbounded: A1 up to {a1:.1}°, up to {near:.2} s within 3° of a limit");
    assert!(
        a1 > 50.0 && near > 5.0,
        "unbounded: A1 {a1:.1}°, {near:.2} s"
    );
}

/// The corpus of synthetic subjects, through the command a user runs: following keeps the
/// marker inside the nominal volume at least as long as a bar standing still, on every case,
/// and centres it better wherever the subject moves beyond the dead band — except the jump
/// (0.57 s of flight: a response lagging it is still moving when the subject lands; see the
/// README), where it is only checked to stay inside as long.
#[test]
fn following_never_loses_to_standing_still_on_the_synthetic_corpus() {
    let dir = tempfile::tempdir().unwrap();
    let mut cases: Vec<(String, Vec<String>)> = Vec::new();
    for kind in ["sprint-across", "sprint-towards", "sprint-away"] {
        for speed in ["1", "2.5", "4"] {
            cases.push((
                format!("{kind} {speed} m/s"),
                vec![
                    "--synthetic".into(),
                    kind.into(),
                    "--speed".into(),
                    speed.into(),
                ],
            ));
        }
    }
    for kind in ["walk", "run", "reaching", "jump"] {
        cases.push((kind.into(), vec!["--synthetic".into(), kind.into()]));
    }
    for (i, (name, args)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("c{i}"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_robcap"))
            .current_dir(root())
            .arg("replay")
            .args(args)
            .args(["--duration", "12", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let still = &s["standing_still"];
        let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
        let c = |v: &serde_json::Value| v["centring_error_mm"]["mean"].as_f64().unwrap();
        eprintln!(
            "{name:18} inside {:.3} (still {:.3}), centring {:.0} mm (still {:.0})",
            f(&s, "in_nominal_fraction"),
            f(still, "in_nominal_fraction"),
            c(&s),
            c(still)
        );
        assert_eq!(s["limit_violations"], 0, "{name}");
        // the subject is never closer than the separation kept (the sprint towards stops
        // 2 m from where the bar starts; following draws it back)
        assert!(
            f(&s, "min_separation_m") >= 1.5,
            "{name}: {}",
            s["min_separation_m"]
        );
        assert!(
            f(&s, "in_nominal_fraction") >= f(still, "in_nominal_fraction"),
            "{name}: inside less than standing still"
        );
        if name != "jump" {
            assert!(
                c(&s) < c(still),
                "{name}: centred worse than standing still"
            );
        }
    }
}
