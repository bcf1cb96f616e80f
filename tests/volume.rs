//! The capture-volume analysis against cases with known answers.

use std::path::PathBuf;

use robcap::config::rig::{load_rig, Rig};
use robcap::pipeline::volume::{analyse, VolumeOptions};

fn rig() -> Rig {
    load_rig(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml")).unwrap()
}

fn quick() -> VolumeOptions {
    VolumeOptions {
        voxel_m: 0.25,
        batch: 2000,
        max_samples: 8000,
        ..VolumeOptions::default()
    }
}

#[test]
fn a_locked_robot_sweeps_only_its_fixed_volume() {
    let mut r = rig();
    // every joint held within ±0.01° of the start pose (A6 free: the level search needs it)
    for i in 0..5 {
        let q = r.start_q[i];
        r.chain.joints[i].limits.min_rad = q - 1e-4;
        r.chain.joints[i].limits.max_rad = q + 1e-4;
    }
    let res = analyse(&r, &quick(), |_| {});
    let rep = &res.report;
    assert!(rep.accepted_samples > 0);
    assert!(
        (rep.fixed_nominal_voxelised_m3 - 75.0).abs() < 4.0,
        "{}",
        rep.fixed_nominal_voxelised_m3
    );
    assert!(
        (rep.fixed_operational_voxelised_m3 - 105.0).abs() < 5.0,
        "{}",
        rep.fixed_operational_voxelised_m3
    );
    // the start pose is level, so the swept volume is the fixed one up to voxels and a 1e-4 rad wobble
    assert!(
        (rep.swept_nominal_m3 - rep.fixed_nominal_voxelised_m3).abs() < 5.0,
        "{} vs {}",
        rep.swept_nominal_m3,
        rep.fixed_nominal_voxelised_m3
    );
}

#[test]
fn the_swept_volume_grows_with_freedom_and_converges() {
    let r = rig();
    let narrow = analyse(
        &r,
        &VolumeOptions {
            heading_deg: Some(10.0),
            ..quick()
        },
        |_| {},
    );
    let wide = analyse(
        &r,
        &VolumeOptions {
            heading_deg: Some(60.0),
            ..quick()
        },
        |_| {},
    );
    let free = analyse(&r, &quick(), |_| {});
    let (a, b, c) = (
        narrow.report.swept_nominal_m3,
        wide.report.swept_nominal_m3,
        free.report.swept_nominal_m3,
    );
    assert!(75.0 < a && a < b && b < c, "{a} {b} {c}");
    assert!(free.report.swept_operational_m3 > c);
    // successive batches never shrink the union
    for w in free.report.convergence.windows(2) {
        assert!(w[1].nominal_m3 >= w[0].nominal_m3);
    }
    // same seed, same answer
    let again = analyse(&r, &quick(), |_| {});
    assert_eq!(again.report, free.report);
}
