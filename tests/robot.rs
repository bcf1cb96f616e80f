//! The robot model: the KR 500 file against its published poses, the Jacobian against finite
//! differences, the URDF path against the DH path, and clear errors for bad files.

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use robcap::config::robot::{chain_from_urdf, load_robot, to_urdf, RawJoint};
use robcap::core::kinematics::{manipulability, pose_difference, Chain, Joints, N_JOINTS};

fn kr500() -> Chain {
    load_robot(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/robots/kr500_r2830.toml"))
        .unwrap()
}

fn deg(q: [f64; 6]) -> Joints {
    q.map(f64::to_radians)
}

#[test]
fn kr500_matches_the_published_flange_positions() {
    let r = kr500();
    let zero = r.flange_pose(&[0.0; 6]).translation.vector;
    assert!(
        (zero - Vector3::new(3.115, 0.0, 0.990)).norm() < 1e-9,
        "{zero}"
    );
    let home = r
        .flange_pose(&deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]))
        .translation
        .vector;
    assert!(
        (home - Vector3::new(1.815, 0.0, 2.290)).norm() < 1e-9,
        "{home}"
    );
    // reach to the wrist centre (the A5 axis) in the zero pose: a1 + a2 + d4 = 2825 mm
    let wc = r.link_frames(&[0.0; 6])[4].translation.vector;
    assert!((wc.x - 2.825).abs() < 1e-9 && wc.y.abs() < 1e-9, "{wc}");
    assert!(r.within_limits(&deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])));
    assert!(!r.within_limits(&deg([0.0, 25.0, 90.0, 0.0, 0.0, 0.0])));
    let (j, m) = r.limit_margin(&deg([0.0, 15.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(j, 1);
    assert!((m - 5f64.to_radians()).abs() < 1e-12);
}

fn q_strategy() -> impl Strategy<Value = Joints> {
    let r = kr500();
    let ranges: Vec<_> = r
        .joints
        .iter()
        .map(|j| j.limits.min_rad..j.limits.max_rad)
        .collect();
    (
        ranges[0].clone(),
        ranges[1].clone(),
        ranges[2].clone(),
        ranges[3].clone(),
        ranges[4].clone(),
        ranges[5].clone(),
    )
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
}

fn mount() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.02, -0.05, 0.15),
        UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
    )
}

proptest! {
    // seeded: the same cases on every run
    #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
    #[test]
    fn jacobian_matches_finite_differences(q in q_strategy()) {
        let r = kr500();
        let (x, jac) = r.jacobian(&q, &mount());
        let h = 1e-6;
        for i in 0..N_JOINTS {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let xp = r.flange_pose(&qp) * mount();
            let xm = r.flange_pose(&qm) * mount();
            let fd = pose_difference(&xm, &xp) / (2.0 * h);
            let col = jac.column(i);
            prop_assert!((fd - col).norm() < 1e-6, "joint {i}: fd {fd} vs {col}");
        }
        prop_assert!((x.translation.vector - (r.flange_pose(&q) * mount()).translation.vector).norm() < 1e-12);
    }

    #[test]
    fn urdf_chain_equals_the_dh_chain(q in q_strategy()) {
        let r = kr500();
        let raw: Vec<RawJoint> = r.joints.iter().map(|j| RawJoint::with_limits(&j.name, &j.limits)).collect();
        let u = chain_from_urdf("kr500", &to_urdf(&r), None, None, &raw).unwrap();
        let a = r.flange_pose(&q);
        let b = u.flange_pose(&q);
        prop_assert!(pose_difference(&a, &b).norm() < 1e-8);
        for (ja, jb) in r.joints.iter().zip(&u.joints) {
            prop_assert!((ja.limits.max_rad - jb.limits.max_rad).abs() < 1e-9);
        }
    }
}

#[test]
fn manipulability_vanishes_at_the_wrist_singularity() {
    let r = kr500();
    let (_, j_sing) = r.jacobian(
        &deg([10.0, -80.0, 80.0, 30.0, 0.0, 20.0]),
        &Isometry3::identity(),
    );
    let (_, j_ok) = r.jacobian(
        &deg([10.0, -80.0, 80.0, 30.0, 40.0, 20.0]),
        &Isometry3::identity(),
    );
    assert!(
        manipulability(&j_sing) < 1e-9,
        "{}",
        manipulability(&j_sing)
    );
    assert!(manipulability(&j_ok) > 1e-3, "{}", manipulability(&j_ok));
}

#[test]
fn bad_robot_files_name_the_joint() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/robots/kr500_r2830.toml"),
    )
    .unwrap();
    let p = dir.path().join("r.toml");
    std::fs::write(&p, base.replacen("sign = 1\n", "sign = 2\n", 1)).unwrap();
    let e = load_robot(&p).unwrap_err().to_string();
    assert!(e.contains("[joint A2] sign = 2"), "{e}");
    std::fs::write(
        &p,
        base.replacen("vel_deg_s = 70.0", "vel_deg_s = -70.0", 1),
    )
    .unwrap();
    let e = load_robot(&p).unwrap_err().to_string();
    assert!(e.contains("[joint A3] limits.vel_deg_s = -70"), "{e}");
    std::fs::write(&p, base.replacen("max_deg = 20.0", "max_deg = -140.0", 1)).unwrap();
    let e = load_robot(&p).unwrap_err().to_string();
    assert!(
        e.contains("joint A2") && e.contains("not an interval"),
        "{e}"
    );
    let cut = base.rfind("[[joint]]").unwrap();
    std::fs::write(&p, &base[..cut]).unwrap();
    let e = load_robot(&p).unwrap_err().to_string();
    assert!(e.contains("joint = 5 entries"), "{e}");
}

#[test]
fn shipped_rig_loads_and_the_bar_looks_forward_level_at_home() {
    let rig = robcap::config::rig::load_rig(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml"),
    )
    .unwrap();
    let c = rig.camera_pose(&rig.start_q);
    let (x, y, z) = (
        c.rotation * Vector3::x(),
        c.rotation * Vector3::y(),
        c.rotation * Vector3::z(),
    );
    assert!((z - Vector3::x()).norm() < 1e-9, "depth axis {z}");
    assert!((y - Vector3::z()).norm() < 1e-9, "up axis {y}");
    assert!((x - Vector3::y()).norm() < 1e-9, "bar axis {x}");
    assert!(
        (c.translation.vector - Vector3::new(1.965, 0.0, 2.290)).norm() < 1e-9,
        "{}",
        c.translation.vector
    );
    assert_eq!(rig.mocap.nominal.volume_m3(), 75.0);
    assert_eq!(rig.mocap.operational.volume_m3(), 105.0);
    assert!(rig.mocap.nominal.contains(&Vector3::new(0.0, 0.0, 4.0)));
}
