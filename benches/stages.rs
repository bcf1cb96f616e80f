//! Each stage of the live loop on its own, so that a regression shows in one place
//! (`cargo bench --bench stages`):
//! - the frame transform: a marker in C into F through the bar pose at the measured joints;
//! - the controller's stages, timed inside real ticks through the controller's probe
//!   (estimator, kinematics, QP, Ruckig, braking check), with the marker at rest (the QP
//!   skipped: its unconstrained optimum is within bounds) and circling fast (the QP's
//!   bounds active);
//! - the estimator update and prediction alone;
//! - an iceoryx2 round trip between two processes: a joint state published and notified,
//!   answered by a set-point from an echo process (this bench re-run as a child), as the
//!   daemon and a driver do.
//!
//! criterion's statistics, then p50 / p99 / p99.9 / max of each over many repetitions.
//! The whole tick is `benches/tick.rs`; the edges' per-message work `benches/edges.rs`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion};
use nalgebra::{Point3, Vector3};
use robcap::control::estimator::{Estimator, EstimatorSettings};
use robcap::control::qp::QpBackend;
use robcap::control::{FollowConfig, Probe, Stage};
use robcap::core::stats::Latency;
use robcap::ipc::messages::*;
use robcap::ipc::{listener, node, notifier, publisher, subscriber, Role, Wake};

#[path = "common/closed_loop.rs"]
mod closed_loop;
use closed_loop::rig;

/// Every stage's time in the ticks run since the last `take`.
struct StageTimes {
    last: Instant,
    ns: [u64; 5],
    hist: [Latency; 5],
}

impl Probe for StageTimes {
    fn mark(&mut self, stage: Stage) {
        let now = Instant::now();
        let d = (now - self.last).as_nanos() as u64;
        self.ns[stage as usize] += d;
        self.hist[stage as usize].record_ns(d);
        self.last = now;
    }
}

/// The shared closed loop with its stages timed.
struct Loop {
    l: closed_loop::Loop,
    probe: StageTimes,
}

impl Loop {
    fn new(moving: bool) -> Self {
        Self {
            l: closed_loop::Loop::new(moving, QpBackend::ActiveSet),
            probe: StageTimes {
                last: Instant::now(),
                ns: [0; 5],
                hist: std::array::from_fn(|_| Latency::new()),
            },
        }
    }
    fn tick(&mut self) {
        self.probe.last = Instant::now();
        self.l.step_with(&mut self.probe);
    }
}

fn controller_stages(c: &mut Criterion) {
    for (case, moving) in [("at rest", false), ("moving, QP bounds active", true)] {
        for stage in Stage::ALL {
            let mut l = Loop::new(moving);
            c.bench_function(&format!("stage/{} ({case})", stage.name()), |b| {
                b.iter_custom(|iters| {
                    let before = l.probe.ns[stage as usize];
                    for _ in 0..iters {
                        l.tick();
                    }
                    Duration::from_nanos(l.probe.ns[stage as usize] - before)
                })
            });
        }
    }
}

fn frame_and_estimator(c: &mut Criterion) {
    let rig = rig();
    let q = rig.start_q;
    let p_c = Vector3::new(0.1, -0.2, 3.0);
    c.bench_function("stage/frame transform (C → F at the joints)", |b| {
        b.iter(|| black_box(rig.camera_pose(black_box(&q)) * Point3::from(black_box(p_c))))
    });
    // the follow law's aim: on the axis (the fast path) and beyond the far face (the search)
    let nominal = rig.mocap.nominal;
    for (case, d) in [("on the axis", 4.0), ("beyond the far face", 6.8)] {
        c.bench_function(
            &format!("stage/aim, widest margin at a distance ({case})"),
            |b| {
                b.iter(|| {
                    black_box(
                        nominal
                            .widest_at(black_box(d), &Vector3::new(1.0, 1.0, 0.0))
                            .point,
                    )
                })
            },
        );
    }
    let cfg = FollowConfig::default();
    let mut est = Estimator::new(EstimatorSettings {
        process_noise: cfg.process_noise,
        measurement_noise_m: cfg.measurement_noise_m,
        gate_sigma: cfg.gate_sigma,
        gate_min_m: cfg.gate_min_m,
        max_rejections: cfg.max_rejections,
    });
    let mut k = 0u64;
    c.bench_function("stage/estimator update + predict", |b| {
        b.iter(|| {
            k += 1;
            let t = k as f64 * 0.01;
            let z = Vector3::new(t.sin(), 0.5 * t.cos(), 3.0);
            black_box(est.update(t, &z));
            black_box(est.predict(t + 0.004))
        })
    });
}

/// The echo process: answers each joint state with a set-point carrying its stamp.
fn echo(prefix: &str) {
    let names = ServiceNames::new(prefix);
    let node = node("robcap-bench-echo").unwrap();
    let js = subscriber::<JointState>(&node, &names.joint_state, 2, Role::Daemon).unwrap();
    let js_ready = listener(&node, &names.joint_state, Role::Daemon).unwrap();
    let sp = publisher::<SetPointMsg>(&node, &names.setpoint, 1, Role::Daemon).unwrap();
    let sp_ready = notifier(&node, &names.setpoint, Role::Daemon).unwrap();
    let wake = Wake::new(&node).unwrap();
    let mut seq = 0;
    let mut last = Instant::now();
    // until five silent seconds (the bench is done) or a termination request
    while last.elapsed() < Duration::from_secs(5)
        && wake.wait(&js_ready, Duration::from_secs(1)).unwrap()
    {
        while let Ok(Some(s)) = js.receive() {
            last = Instant::now();
            seq += 1;
            let _ = sp.send_copy(SetPointMsg {
                schema: SCHEMA_VERSION,
                state: 0,
                sequence: seq,
                stamp_ns: monotonic_ns(),
                positions_rad: s.positions_rad,
                velocities_rad_s: [0.0; 6],
                accelerations_rad_s2: [0.0; 6],
                joint_stamp_ns: s.stamp_ns,
            });
            let _ = sp_ready.notify();
        }
    }
}

/// The bench's side of the round trip.
struct RoundTrip {
    _child: std::process::Child,
    node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    js: iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, JointState, ()>,
    js_ready: iceoryx2::port::notifier::Notifier<iceoryx2::prelude::ipc::Service>,
    sp: iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, SetPointMsg, ()>,
    sp_ready: iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
    k: u64,
}

impl RoundTrip {
    fn new() -> Self {
        let prefix = format!("robcap-bench-rt-{}", std::process::id());
        let child = std::process::Command::new(std::env::current_exe().unwrap())
            .env("ROBCAP_BENCH_ECHO", &prefix)
            .spawn()
            .unwrap();
        let names = ServiceNames::new(&prefix);
        let node = node("robcap-bench-rt").unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let ports = loop {
            let open = || -> robcap::ipc::IpcResult<_> {
                Ok((
                    publisher::<JointState>(&node, &names.joint_state, 2, Role::Peer)?,
                    notifier(&node, &names.joint_state, Role::Peer)?,
                    subscriber::<SetPointMsg>(&node, &names.setpoint, 1, Role::Peer)?,
                    listener(&node, &names.setpoint, Role::Peer)?,
                ))
            };
            match open() {
                Ok(p) => break p,
                Err(_) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) => panic!("the echo process did not come up: {e}"),
            }
        };
        let (js, js_ready, sp, sp_ready) = ports;
        Self {
            _child: child,
            node,
            js,
            js_ready,
            sp,
            sp_ready,
            k: 0,
        }
    }

    /// One joint state out, its set-point back; the round trip's time.
    fn once(&mut self, wake: &Wake) -> Duration {
        self.k += 1;
        let start = Instant::now();
        let stamp = monotonic_ns();
        let _ = self
            .js
            .send_copy(JointState::new(self.k, stamp, [0.0; 6], [0.0; 6]));
        let _ = self.js_ready.notify();
        loop {
            while let Ok(Some(s)) = self.sp.receive() {
                if s.joint_stamp_ns == stamp {
                    return start.elapsed();
                }
            }
            if start.elapsed() > Duration::from_secs(1) {
                panic!("the echo process did not answer within 1 s");
            }
            let _ = wake.wait(&self.sp_ready, Duration::from_millis(5));
        }
    }
}

fn round_trip(c: &mut Criterion) {
    let mut rt = RoundTrip::new();
    // SAFETY of the borrow: the wake-up borrows the node for the whole bench
    let node = std::mem::replace(&mut rt.node, node("robcap-bench-rt-wake").unwrap());
    let wake = Wake::new(&node).unwrap();
    for _ in 0..100 {
        rt.once(&wake);
    }
    c.bench_function(
        "ipc/round trip: joint state → echo process → set-point (notified both ways)",
        |b| {
            b.iter_custom(|iters| {
                // a robot cycle apart, as in the loop (back to back would keep both awake)
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    total += rt.once(&wake);
                }
                total
            })
        },
    );
    let mut h = Latency::new();
    for _ in 0..5000 {
        h.record_ns(rt.once(&wake).as_nanos() as u64);
        std::thread::sleep(Duration::from_micros(500));
    }
    print_figures("ipc round trip (500 µs apart)", &h);
}

fn print_figures(name: &str, h: &Latency) {
    let f = h.figures();
    println!(
        "{name:<46} {:>9.1} {:>9.1} {:>9.1} {:>9.1}  ({} samples)",
        f.p50_us, f.p99_us, f.p999_us, f.max_us, f.samples
    );
}

fn percentiles() {
    println!("\nper-sample latency (µs):");
    println!(
        "{:<46} {:>9} {:>9} {:>9} {:>9}",
        "stage", "p50", "p99", "p99.9", "max"
    );
    for (case, moving) in [("at rest", false), ("moving", true)] {
        let mut l = Loop::new(moving);
        for _ in 0..20_000 {
            l.tick();
        }
        for st in Stage::ALL {
            print_figures(
                &format!("{} ({case})", st.name()),
                &l.probe.hist[st as usize],
            );
        }
    }
}

criterion_group!(benches, frame_and_estimator, controller_stages, round_trip);

fn main() {
    if let Ok(prefix) = std::env::var("ROBCAP_BENCH_ECHO") {
        echo(&prefix);
        return;
    }
    percentiles();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
