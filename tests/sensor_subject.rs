//! The Mocap measurement model's statistics, and the subject trajectories (real and
//! synthetic).

use std::path::PathBuf;

use nalgebra::{Isometry3, Vector3};
use robcap::config::mocap::load_mocap;
use robcap::io::c3d::read_c3d;
use robcap::sim::mocap::{Miss, MocapSim};
use robcap::sim::subject::{from_recording, long_walk, place_first_at, reaching, run, UpAxis};

fn cx1() -> robcap::core::mocap::MocapModel {
    load_mocap(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/mocap/cx1.toml")).unwrap()
}

fn std_of(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[test]
fn noise_matches_the_model_and_grows_with_distance() {
    let mut model = cx1();
    model.dropout_probability = 0.0;
    model.occlusion.rate_hz = 0.0;
    for (d, lat_k, dep_k) in [(3.0, 1.0, 1.0), (6.0, 2.0, 4.0)] {
        let mut sim = MocapSim::new(model.clone(), 1, 42);
        let p = Vector3::new(0.0, 0.0, d);
        let (mut xs, mut zs) = (Vec::new(), Vec::new());
        for k in 0..20000 {
            let m = sim.measure(k as f64 * 0.01, 0, &p).unwrap();
            xs.push(m.x);
            zs.push(m.z - d);
        }
        let (sx, sz) = (std_of(&xs), std_of(&zs));
        assert!(
            (sx / (0.05e-3 * lat_k) - 1.0).abs() < 0.05,
            "lateral at {d} m: {sx}"
        );
        assert!(
            (sz / (0.3e-3 * dep_k) - 1.0).abs() < 0.05,
            "depth at {d} m: {sz}"
        );
    }
}

#[test]
fn visibility_dropouts_and_bursts() {
    let mut model = cx1();
    model.dropout_probability = 0.01;
    model.occlusion.rate_hz = 0.2;
    model.occlusion.mean_duration_s = 0.3;
    let mut sim = MocapSim::new(model.clone(), 1, 7);
    assert_eq!(
        sim.measure(0.0, 0, &Vector3::new(0.0, 0.0, 9.0)),
        Err(Miss::OutsideVolume)
    );
    assert_eq!(
        sim.measure(0.0, 0, &Vector3::new(2.6, 0.0, 4.0)),
        Err(Miss::OutsideVolume)
    );
    let n = 200_000;
    let (mut drop, mut occ, mut bursts, mut was_occ) = (0usize, 0usize, 0usize, false);
    for k in 0..n {
        match sim.measure(k as f64 * 0.01, 0, &Vector3::new(0.0, 0.5, 4.0)) {
            Err(Miss::Dropout) => drop += 1,
            Err(Miss::Occluded) => {
                occ += 1;
                if !was_occ {
                    bursts += 1;
                }
                was_occ = true;
                continue;
            }
            _ => {}
        }
        was_occ = false;
    }
    let seen = n - occ;
    assert!(
        (drop as f64 / seen as f64 - 0.01).abs() < 0.002,
        "dropouts {}",
        drop as f64 / seen as f64
    );
    let mean_burst = occ as f64 * 0.01 / bursts as f64;
    assert!((mean_burst - 0.3).abs() < 0.05, "mean burst {mean_burst} s");
    let rate = bursts as f64 / (seen as f64 * 0.01);
    assert!((rate - 0.2).abs() < 0.04, "burst rate {rate} Hz");
    // seeded: the same seed gives the same sequence
    let mut a = MocapSim::new(model.clone(), 2, 9);
    let mut b = MocapSim::new(model, 2, 9);
    for k in 0..1000 {
        let p = Vector3::new(0.1, 0.2, 3.0 + 0.001 * k as f64);
        assert_eq!(
            a.observe(k as f64 * 0.01, k % 2, &p),
            b.observe(k as f64 * 0.01, k % 2, &p)
        );
    }
    let o = a.observe(1.0, 0, &Vector3::new(0.0, 0.0, 4.0));
    assert!((o.arrival_s - o.exposure_s - 0.010).abs() < 1e-12);
}

#[test]
fn recordings_become_placed_trajectories_with_their_gaps() {
    let (vicon, _) =
        read_c3d(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/Vicon.c3d")).unwrap();
    let single = from_recording(
        &vicon,
        &["Daphnee:WRIST"],
        UpAxis::Z,
        &Isometry3::identity(),
    )
    .unwrap();
    assert_eq!(single.positions.len(), 580);
    assert!(single.positions.iter().all(Option::is_some));
    // a cluster with STYLu keeps STYLu's three gaps (29 frames)
    let cluster = from_recording(
        &vicon,
        &[
            "Daphnee:WRIST",
            "Daphnee:STYLr",
            "Daphnee:STYLu",
            "Daphnee:INDEX",
        ],
        UpAxis::Z,
        &Isometry3::identity(),
    )
    .unwrap();
    assert_eq!(cluster.positions.iter().filter(|p| p.is_none()).count(), 29);
    let target = Vector3::new(5.0, 1.0, 1.2);
    let place = place_first_at(&single.first_present().unwrap(), &target);
    let placed = from_recording(&vicon, &["Daphnee:WRIST"], UpAxis::Z, &place).unwrap();
    assert!((placed.first_present().unwrap() - target).norm() < 1e-12);
    assert!(
        (placed.peak_speed() - 1.46).abs() < 0.1,
        "{}",
        placed.peak_speed()
    );
    // y-up: the up turn maps the lab's y onto z
    let yup = from_recording(
        &vicon,
        &["Daphnee:WRIST"],
        UpAxis::Y,
        &Isometry3::identity(),
    )
    .unwrap();
    let (a, b) = (single.positions[0].unwrap(), yup.positions[0].unwrap());
    assert!((b.z - a.y).abs() < 1e-12 && (b.y + a.z).abs() < 1e-12);
    assert!(from_recording(&vicon, &["ELBOW"], UpAxis::Z, &Isometry3::identity()).is_err());
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn a_recording_keeps_its_gaps() {
    let gait = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d/Gait.c3d");
    let (g, _) = read_c3d(&gait).unwrap_or_else(|e| panic!("{e}"));
    let t = from_recording(&g, &["RWRI"], UpAxis::Z, &Isometry3::identity()).unwrap();
    assert_eq!(
        t.positions.iter().filter(|p| p.is_some()).count(),
        326 - 133 + 1
    );
}

#[test]
fn synthetic_movements_have_their_stated_size_and_are_seeded() {
    let walk = long_walk(100.0, 30.0, 1);
    assert!(walk.displacement_m() > 30.0, "{}", walk.displacement_m());
    assert!(walk.peak_speed() < 3.0, "{}", walk.peak_speed());
    let r = run(250.0, 15.0, 2);
    assert!(r.displacement_m() > 40.0, "{}", r.displacement_m());
    assert!(
        r.peak_speed() > 3.5 && r.peak_speed() < 8.0,
        "{}",
        r.peak_speed()
    );
    let reach = reaching(200.0, 20.0, 3);
    assert_eq!(reach.positions.len(), 4000);
    let shoulder = Vector3::new(0.0, 0.0, 1.4);
    assert!(reach
        .positions
        .iter()
        .flatten()
        .all(|p| (p - shoulder).norm() <= 0.7 + 1e-9));
    // minimum-jerk moves: the speed changes smoothly (no step between samples)
    let v: Vec<f64> = reach
        .positions
        .windows(2)
        .map(|w| (w[1].unwrap() - w[0].unwrap()).norm() * 200.0)
        .collect();
    let max_dv = v
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert!(max_dv < 0.1, "speed jumps by {max_dv} m/s between samples");
    assert_eq!(long_walk(100.0, 5.0, 9), long_walk(100.0, 5.0, 9));
    assert_ne!(long_walk(100.0, 5.0, 9), long_walk(100.0, 5.0, 10));
    // a sprint covers about its speed × (duration − 1 s of ramps)
    for v in [1.0, 2.5, 4.0] {
        let s = robcap::sim::subject::sprint(250.0, 10.0, v, 4);
        let d = s.displacement_m();
        assert!((d - v * 9.0).abs() < 0.1 * v * 9.0, "{v} m/s: {d} m");
    }
    // a sprint to a stop covers its run (analytic ramps, also when they meet: 12 m/s over
    // 5 m) and then stands: the last second's samples all equal
    for v in [1.0, 2.5, 4.0, 12.0] {
        let s = robcap::sim::subject::sprint_to_stop(250.0, 12.0, 5.0, v, 4);
        assert_eq!(s.positions.len(), 3000);
        let d = s.displacement_m();
        assert!((d - 5.0).abs() < 0.02, "{v} m/s: {d} m");
        let last = s.positions[2999];
        assert!(s.positions[2750..].iter().all(|p| *p == last), "{v} m/s");
        let peak = s.peak_speed();
        assert!(peak > 0.9 * v.min(5.0), "{v} m/s: peak {peak}");
    }
    // jumps: 0.4 m of flight plus the raised wrist, back on the ground between them
    let j = robcap::sim::subject::jumps(250.0, 6.0);
    let z: Vec<f64> = j.positions.iter().flatten().map(|p| p.z).collect();
    let top = z.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!((top - 1.0 - 0.4 - 0.3).abs() < 0.05, "{top}");
    assert!(z.iter().filter(|v| (**v - 1.0).abs() < 1e-9).count() > z.len() / 3);
}
