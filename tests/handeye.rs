//! Hand-eye calibration on simulated rigs with known truth, and the accuracy that robot
//! kinematics alone then give to global marker positions, against the OAB method.

use std::path::PathBuf;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use robcap::config::rig::{load_rig, Rig};
use robcap::core::handeye::HandEyeLimits;
use robcap::core::rng::Rng;
use robcap::io::handeye::{encode_samples, parse_samples};
use robcap::pipeline::handeye::{bar_pose, run};
use robcap::sim::handeye::HandEyeSim;

fn rig() -> Rig {
    load_rig(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml")).unwrap()
}

fn err_mm_deg(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm() * 1e3,
        a.rotation.angle_to(&b.rotation).to_degrees(),
    )
}

#[test]
fn exact_samples_give_the_exact_transforms() {
    let r = rig();
    let mut sim = HandEyeSim::around_rig(&r, 0.0, 3);
    sim.joint_noise_rad = 0.0;
    let rows = sim.samples(12, 4);
    let out = run(&r.chain, &rows, &HandEyeLimits::default()).unwrap();
    let (tm, rm) = err_mm_deg(&out.result.t_e_m, &sim.t_e_m);
    let (tb, rb) = err_mm_deg(&out.result.t_f_b, &sim.t_f_b);
    assert!(
        tm < 1e-6 && rm < 1e-7 && tb < 1e-6 && rb < 1e-7,
        "{tm} {rm} {tb} {rb}"
    );
    // the closed form alone is already exact on exact data
    assert!(
        out.result.closed_form_rms_m < 1e-8,
        "{}",
        out.result.closed_form_rms_m
    );
}

#[test]
fn noisy_samples_calibrate_to_within_their_noise() {
    let r = rig();
    let sim = HandEyeSim::around_rig(&r, 0.2e-3, 5);
    let rows = sim.samples(40, 6);
    let out = run(&r.chain, &rows, &HandEyeLimits::default()).unwrap();
    let (tm, rm) = err_mm_deg(&out.result.t_e_m, &sim.t_e_m);
    let (tb, rb) = err_mm_deg(&out.result.t_f_b, &sim.t_f_b);
    eprintln!("0.2 mm marker noise, 40 stops: mount {tm:.3} mm {rm:.4}°, base {tb:.3} mm {rb:.4}°, residual {:.3} mm RMS", out.result.rms_marker_m * 1e3);
    assert!(tm < 1.0 && rm < 0.1 && tb < 1.0 && rb < 0.05);
    assert!(
        out.result.rms_marker_m < out.result.closed_form_rms_m + 1e-12,
        "refinement must not worsen the fit"
    );
    // a 3D residual of 0.2 mm per coordinate has an RMS of 0.2·√3 mm
    let expected = 0.2e-3 * 3f64.sqrt();
    assert!(
        (out.result.rms_marker_m - expected).abs() < 0.2 * expected,
        "residual should be at the noise level: {}",
        out.result.rms_marker_m
    );
}

#[test]
fn degenerate_motion_sets_are_refused() {
    let r = rig();
    let mut sim = HandEyeSim::around_rig(&r, 0.1e-3, 7);
    sim.spread_deg = [3.0, 2.0, 2.0, 3.0, 3.0, 3.0];
    let e = run(&r.chain, &sim.samples(20, 8), &HandEyeLimits::default()).unwrap_err();
    assert!(e.contains("span only"), "{e}");
    // rotations about A1 only: mount and base cannot be separated
    sim.spread_deg = [60.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    sim.marker_noise_m = 0.0;
    sim.joint_noise_rad = 0.0;
    let e = run(&r.chain, &sim.samples(20, 9), &HandEyeLimits::default()).unwrap_err();
    assert!(e.contains("single axis"), "{e}");
    let e = run(&r.chain, &sim.samples(3, 9), &HandEyeLimits::default()).unwrap_err();
    assert!(e.contains("at least 6 samples"), "{e}");
}

/// A robot that is not exactly its model: every joint's fixed transform off by up to
/// `mm` and `deg` — the absolute-accuracy error of a real arm.
fn perturbed(r: &Rig, mm: f64, deg: f64, seed: u64) -> robcap::core::kinematics::Chain {
    let mut rng = Rng::new(seed);
    let mut c = r.chain.clone();
    for j in c.joints.iter_mut() {
        let d = Isometry3::from_parts(
            Translation3::new(
                rng.range(-mm, mm) * 1e-3,
                rng.range(-mm, mm) * 1e-3,
                rng.range(-mm, mm) * 1e-3,
            ),
            UnitQuaternion::from_euler_angles(
                rng.range(-deg, deg).to_radians(),
                rng.range(-deg, deg).to_radians(),
                rng.range(-deg, deg).to_radians(),
            ),
        );
        j.fixed *= d;
    }
    c
}

#[test]
fn robot_kinematics_alone_against_the_oab_method() {
    let r = rig();
    for (label, model_mm, model_deg) in [
        ("exact model", 0.0, 0.0),
        ("model off by 0.5 mm / 0.01° per joint", 0.5, 0.01),
    ] {
        let mut sim = HandEyeSim::around_rig(&r, 0.2e-3, 10);
        sim.true_chain = perturbed(&r, model_mm, model_deg, 11);
        let out = run(&r.chain, &sim.samples(40, 12), &HandEyeLimits::default()).unwrap();
        // Evaluation: new robot poses, a marker 2–4 m in front of the bar, seen in M.
        let mut rng = Rng::new(13);
        let (mut kin, mut oab, mut n) = (0.0, 0.0, 0.0);
        for _ in 0..500 {
            let q = sim.draw_q(&mut rng);
            let true_pose = sim.t_f_b * sim.true_chain.flange_pose(&q) * sim.t_e_m;
            let p_e = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(2.0, 4.0),
            );
            let p_m = sim.t_e_m.inverse() * Point3::from(p_e);
            let truth = true_pose * p_m;
            let reported: [f64; 6] =
                std::array::from_fn(|i| q[i] + rng.normal() * sim.joint_noise_rad);
            let by_kinematics =
                out.result.t_f_b * r.chain.flange_pose(&reported) * out.result.t_e_m * p_m;
            let markers = [sim.plate.o, sim.plate.a, sim.plate.b].map(|p| {
                (true_pose * Point3::from(p)).coords
                    + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sim.marker_noise_m
            });
            let by_oab = bar_pose(&out.plate, &markers).unwrap() * p_m;
            kin += (by_kinematics - truth).norm();
            oab += (by_oab - truth).norm();
            n += 1.0;
        }
        let (kin, oab) = (kin / n * 1e3, oab / n * 1e3);
        eprintln!("{label}: mean global error of a marker 2–4 m away — robot kinematics {kin:.2} mm, OAB (one frame, 0.2 mm noise) {oab:.2} mm");
        if model_mm == 0.0 {
            assert!(kin < 0.25 * oab, "{kin} vs {oab}");
        }
    }
}

#[test]
fn sample_files_round_trip_and_errors_name_the_line() {
    let r = rig();
    let rows = HandEyeSim::around_rig(&r, 0.1e-3, 14).samples(5, 15);
    let back = parse_samples(&encode_samples(&rows).unwrap()).unwrap();
    for ((q, m), (q2, m2)) in rows.iter().zip(&back) {
        for i in 0..6 {
            assert!((q[i] - q2[i]).abs() < 1e-7);
        }
        for k in 0..3 {
            assert!((m[k] - m2[k]).norm() < 1e-6);
        }
    }
    let text = encode_samples(&rows).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[2] = lines[2].replacen(',', ",x", 1);
    let e = parse_samples(&lines.join("\n")).unwrap_err();
    assert_eq!(e.0, 3, "{e:?}");
    assert!(e.1.contains("a2_deg"), "{e:?}");
    assert!(parse_samples("a,b\n").unwrap_err().1.contains("header"));
}
