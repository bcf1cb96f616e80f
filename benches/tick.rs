//! One control tick (estimate + law + QP + smoothing + braking check), measured two ways:
//! criterion's statistics, and per-tick latencies over many ticks reported as
//! p50 / p99 / p99.9 / max (`cargo bench --bench tick`).

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, Criterion};
use nalgebra::{Point3, Vector3};
use robcap::config::rig::{load_rig, Rig};
use robcap::control::qp::QpBackend;
use robcap::control::{
    Controller, FollowSettings, MarkerSample, RobotState, SolverReport, TickInputs,
};

fn rig() -> Rig {
    load_rig(&std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml")).unwrap()
}

/// A closed loop with a perfect robot; `moving` makes the marker circle fast enough for the
/// QP's bounds to bite, otherwise it rests at the centre (the solver is skipped).
struct Loop {
    rig: Rig,
    ctl: Controller,
    centre: Vector3<f64>,
    q: [f64; 6],
    qd: [f64; 6],
    k: usize,
    moving: bool,
}

impl Loop {
    fn new(moving: bool, backend: QpBackend) -> Self {
        let rig = rig();
        let cfg = FollowSettings {
            qp_backend: backend,
            ..FollowSettings::default()
        }
        .validate()
        .expect("valid settings");
        let ctl = rig.controller(cfg);
        let centre = rig.start_centre();
        let mut l = Self {
            q: rig.start_q,
            rig,
            ctl,
            centre,
            qd: [0.0; 6],
            k: 0,
            moving,
        };
        for _ in 0..500 {
            l.tick();
        }
        l
    }
    fn inputs(&self) -> (f64, [MarkerSample; 1], RobotState) {
        let t = self.k as f64 * 0.004;
        let p = if self.moving {
            self.centre + Vector3::new(0.0, 1.5 * (t * 2.0).sin(), 0.6 * (t * 3.0).cos())
        } else {
            self.centre
        };
        let cam = self.rig.camera_pose(&self.q);
        let m = [MarkerSample {
            exposure_s: t,
            position_c: (cam.inverse() * Point3::from(p)).coords,
            bar_pose: None,
        }];
        (
            t,
            m,
            RobotState {
                stamp_s: t,
                q: self.q,
                qd: self.qd,
            },
        )
    }
    fn tick(&mut self) -> SolverReport {
        let (t, m, robot) = self.inputs();
        let r = self.ctl.step(&TickInputs {
            now: t,
            markers: &m,
            robot: Some(robot),
            enable: true,
        });
        self.q = r.setpoint.q;
        self.qd = r.setpoint.qd;
        self.k += 1;
        r.solver
    }
}

fn criterion_ticks(c: &mut Criterion) {
    for (name, moving, backend) in [
        ("tick/at rest (QP skipped)", false, QpBackend::ActiveSet),
        ("tick/moving (active-set QP)", true, QpBackend::ActiveSet),
        ("tick/moving (clarabel QP)", true, QpBackend::Clarabel),
    ] {
        let mut l = Loop::new(moving, backend);
        c.bench_function(name, |b| b.iter(|| black_box(l.tick())));
    }
}

fn percentiles() {
    println!("\nper-tick latency over 20 000 ticks (ns):");
    println!(
        "{:<34} {:>8} {:>8} {:>8} {:>8}   QP path",
        "case", "p50", "p99", "p99.9", "max"
    );
    for (name, moving, backend) in [
        ("at rest (QP skipped)", false, QpBackend::ActiveSet),
        ("moving, active-set QP", true, QpBackend::ActiveSet),
        ("moving, clarabel QP", true, QpBackend::Clarabel),
    ] {
        let mut l = Loop::new(moving, backend);
        let mut ns = Vec::with_capacity(20_000);
        let (mut skipped, mut solved) = (0, 0);
        for _ in 0..20_000 {
            let (t, m, robot) = l.inputs();
            let start = Instant::now();
            let r = l.ctl.step(&TickInputs {
                now: t,
                markers: &m,
                robot: Some(robot),
                enable: true,
            });
            ns.push(start.elapsed().as_nanos() as f64);
            l.q = r.setpoint.q;
            l.qd = r.setpoint.qd;
            l.k += 1;
            match r.solver {
                SolverReport::Unconstrained => skipped += 1,
                SolverReport::Solved { .. } => solved += 1,
                _ => {}
            }
        }
        let p = robcap::core::stats::percentiles(&mut ns);
        println!(
            "{name:<34} {:>8} {:>8} {:>8} {:>8}   {skipped} skipped, {solved} solved",
            p.p50, p.p99, p.p999, p.max
        );
    }
}

criterion_group!(benches, criterion_ticks);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    percentiles();
}
