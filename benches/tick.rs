//! One control tick (estimate + law + QP + smoothing + braking check), measured two ways:
//! criterion's statistics, and per-tick latencies over many ticks reported as
//! p50 / p99 / p99.9 / max (`cargo bench --bench tick`).

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, Criterion};
use robcap::control::qp::QpBackend;
use robcap::control::{SolverReport, TickInputs};

#[path = "common/closed_loop.rs"]
mod closed_loop;
use closed_loop::Loop;

fn criterion_ticks(c: &mut Criterion) {
    for (name, moving, backend) in [
        ("tick/at rest (QP skipped)", false, QpBackend::ActiveSet),
        ("tick/moving (active-set QP)", true, QpBackend::ActiveSet),
        ("tick/moving (clarabel QP)", true, QpBackend::Clarabel),
    ] {
        let mut l = Loop::new(moving, backend);
        c.bench_function(name, |b| b.iter(|| black_box(l.step_with(&mut ()).solver)));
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
                held: None,
            });
            ns.push(start.elapsed().as_nanos() as f64);
            l.advance(&r);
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
