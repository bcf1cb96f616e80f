//! The per-tick math allocates nothing: a counting global allocator, armed only on the
//! measuring thread, around forward kinematics, the Jacobian and the manipulability, a
//! control tick, and the daemon core's whole tick.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;

use nalgebra::Isometry3;
use robcap::config::robot::load_robot;
use robcap::core::kinematics::{manipulability, translational_manipulability};

struct Counting;

thread_local! {
    // Both per thread: the test harness runs tests on parallel threads.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCATIONS.with(|n| n.get());
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, ALLOCATIONS.with(|n| n.get()) - before)
}

#[test]
fn kinematics_and_the_mocap_model_allocate_nothing() {
    let chain = load_robot(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/robots/kr500_r2830.toml"),
    )
    .unwrap();
    let mount = Isometry3::translation(0.0, 0.0, 0.15);
    let ((), n) = counted(|| {
        let mut acc = 0.0;
        for k in 0..1000 {
            let q = [0.001 * k as f64, -1.5, 1.5, 0.2, 0.4, -0.3];
            let frames = chain.link_frames(&q);
            let (x, j) = chain.jacobian(&q, &mount);
            acc += frames[6].translation.x
                + x.translation.y
                + manipulability(&j)
                + translational_manipulability(&j);
            acc += chain.normalised_limit_margin(&q) + chain.limit_margin(&q).1;
        }
        std::hint::black_box(acc);
    });
    assert_eq!(n, 0, "{n} allocations");
    let model = robcap::config::mocap::load_mocap(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/mocap/cx1.toml"),
    )
    .unwrap();
    let mut sim = robcap::sim::mocap::MocapSim::new(model, 4, 1);
    let ((), n) = counted(|| {
        for k in 0..1000 {
            let p = nalgebra::Vector3::new(0.001 * k as f64, 0.2, 3.0);
            std::hint::black_box(sim.observe(k as f64 * 0.01, k % 4, &p));
        }
    });
    assert_eq!(n, 0, "the Mocap simulator allocated {n} times");
    // the counter works: a Vec allocates
    let (_, n) = counted(|| std::hint::black_box(vec![1u8; 16]));
    assert!(n >= 1);
}

#[test]
fn a_control_tick_allocates_nothing() {
    use nalgebra::{Point3, Vector3};
    use robcap::control::{FollowConfig, MarkerSample, RobotState, SolverReport, TickInputs};
    let rig = robcap::config::rig::load_rig(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml"),
    )
    .unwrap();
    let mut ctl = rig.controller(FollowConfig::default());
    let centre = rig.start_centre();
    let (mut q, mut qd) = (rig.start_q, [0.0; 6]);
    let mut tick = |k: usize, q: &mut [f64; 6], qd: &mut [f64; 6]| {
        let t = k as f64 * 0.004;
        // a marker at rest (unconstrained optimum), then circling fast enough to make the
        // QP's bounds bite, then the operator's stop
        let p = if k < 800 {
            centre
        } else {
            centre + Vector3::new(0.0, 1.5 * (t * 2.0).sin(), 0.6 * (t * 3.0).cos())
        };
        let cam = rig.camera_pose(q);
        let m = [MarkerSample {
            exposure_s: t,
            position_c: (cam.inverse() * Point3::from(p)).coords,
            bar_pose: None,
        }];
        let markers: &[MarkerSample] = if k % 3 == 0 { &m } else { &[] };
        let r = ctl.step(&TickInputs {
            now: t,
            markers,
            robot: Some(RobotState {
                stamp_s: t,
                q: *q,
                qd: *qd,
            }),
            enable: k < 1800,
            held: None,
        });
        *q = r.setpoint.q;
        *qd = r.setpoint.qd;
        r.solver
    };
    // warm up: the first ticks initialise the track
    for k in 0..10 {
        tick(k, &mut q, &mut qd);
    }
    let (solvers, n) = counted(|| {
        let mut s = [0usize; 3];
        for k in 10..2500 {
            match tick(k, &mut q, &mut qd) {
                SolverReport::Unconstrained => s[0] += 1,
                SolverReport::Solved { .. } => s[1] += 1,
                _ => s[2] += 1,
            }
        }
        s
    });
    assert_eq!(n, 0, "{n} allocations in 2490 control ticks ({solvers:?})");
    assert!(
        solvers[0] > 0 && solvers[1] > 0 && solvers[2] > 0,
        "the ticks must cover the skipped, solved and stopped paths: {solvers:?}"
    );
}

/// The daemon's whole tick as the shell runs it: decoded messages into the sans-IO core
/// (good, duplicate, bad), the tick, its status, the markers in F, the log records and the
/// notices — following, a lost marker, the operator's stop, a silent robot.
#[test]
fn a_daemon_tick_allocates_nothing() {
    use robcap::control::FollowConfig;
    use robcap::ipc::daemon::sans_io::{Clock, Daemon, Settings};
    use robcap::ipc::messages::*;
    let rig = robcap::config::rig::load_rig(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml"),
    )
    .unwrap();
    let mut d = Daemon::new(
        &rig,
        FollowConfig::default(),
        Settings {
            clock: Clock::Robot,
            enable: true,
            record_ticks: 5000,
        },
    );
    let c = rig.mocap.nominal.centre();
    let mut q = rig.start_q;
    // the stages timed as the daemon's shell does: a probe reading a clock into HDR
    // histograms, inside the counted ticks
    struct Timed {
        last: std::time::Instant,
        hist: [robcap::core::stats::Latency; 5],
    }
    impl robcap::control::Probe for Timed {
        fn mark(&mut self, stage: robcap::control::Stage) {
            let now = std::time::Instant::now();
            self.hist[stage as usize].record_ns((now - self.last).as_nanos() as u64);
            self.last = now;
        }
    }
    let mut probe = Timed {
        last: std::time::Instant::now(),
        hist: std::array::from_fn(|_| robcap::core::stats::Latency::new()),
    };
    let t0 = 1_000_000_000_000u64;
    let ms = 1_000_000u64;
    // the driver names the set-point it passed on: each one, but for a hold while following
    // (it goes on naming one) and across the silence (the daemon's timer ticks on, and the
    // state after it names the last set-point that answered one), and a new driver that
    // has passed none on
    let mut passed = 0u64;
    let mut tick = |k: u64, q: &mut [f64; 6]| -> u32 {
        let t = t0 + k * 4 * ms;
        let silent = (2000..2100).contains(&k);
        if k == 2300 {
            // a new driver: it has passed nothing on, and its arm stands
            passed = 0;
        }
        if !silent {
            let js = JointState::new(k, t, *q, [0.0; 6]).applied(passed);
            d.joint_state(&js, t);
            // a duplicate and a bad one: ignored, counted, told once
            d.joint_state(&JointState::new(k, t, *q, [0.0; 6]), t);
            d.joint_state(&JointState::new(k, t + 1, [f64::NAN; 6], [0.0; 6]), t);
        }
        // the marker: seen, then lost (holding), then back until the operator's stop
        if (k < 1000 || (1200..1600).contains(&k)) && k % 2 == 0 {
            let s = (k as f64 * 0.01).sin();
            let mut f = MarkerFrame::empty();
            f.exposure_ns = t - 2 * ms;
            f.count = 2;
            f.valid[0] = 1;
            f.positions_m[0] = [c.x + 0.8 * s, c.y + 0.3 * s, c.z];
            f.positions_m[1] = [f64::NAN; 3];
            d.marker_frame(&f, t);
        }
        if k == 1400 {
            d.command(&Command {
                schema: SCHEMA_VERSION,
                command: COMMAND_DISABLE,
                sequence: 1,
            });
        }
        let mut state = 0;
        if d.due(t) {
            probe.last = std::time::Instant::now();
            if let Some(sp) = d.tick_probed(t, &mut probe) {
                *q = sp.positions_rad;
                state = sp.state;
                if sp.joint_stamp_ns != 0 && !(800..808).contains(&k) {
                    passed = sp.sequence;
                }
            }
            for g in d.globals() {
                std::hint::black_box(d.marker_log(g));
            }
            std::hint::black_box(*d.tick_log());
            std::hint::black_box(d.finish(t + 50_000));
            std::hint::black_box(d.notices().len());
        }
        state
    };
    for k in 0..10 {
        tick(k, &mut q);
    }
    let (states, n) = counted(|| {
        let mut seen = [0usize; 5];
        for k in 10..2500 {
            seen[tick(k, &mut q) as usize] += 1;
        }
        seen
    });
    assert_eq!(n, 0, "{n} allocations in 2490 daemon ticks ({states:?})");
    let held = d.summary().driver_held_ticks;
    assert_eq!(
        held, 10,
        "the hold while following, the state after the silence and a new driver's first"
    );
    assert!(
        states[1] > 0 && states[2] > 0 && states[3] > 0,
        "the ticks must follow, hold and stop: {states:?}"
    );
    // every stage was timed on every tick that reached the controller's plan
    let counts: Vec<u64> = probe.hist.iter().map(|h| h.count()).collect();
    assert!(counts.iter().all(|&c| c >= 2000), "{counts:?}");
}

/// The RSI driver's cycle: a controller packet parsed (a reused quick-xml reader), its joint
/// state, the set-point checked and the reply written — nothing allocated per packet once
/// built (a malformed packet may allocate its error; a good one never does).
#[test]
fn an_rsi_cycle_allocates_nothing() {
    use robcap::io::rsi::write_rob;
    use robcap::ipc::messages::{SetPointMsg, SCHEMA_VERSION};
    use robcap::rsi::driver::RsiDriver;
    let cfg = robcap::config::rsi::load_rsi(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rsi.toml"),
    )
    .unwrap();
    let ctl = cfg.controller;
    let mut d = RsiDriver::new(cfg, 0.004, [1.0; 6], 5000);
    let mut packet = Vec::with_capacity(2048);
    let mut q = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
    let mut cycle = |k: u64, packet: &mut Vec<u8>, q: &mut [f64; 6]| -> usize {
        let t = 1_000_000 + k * 4_000_000;
        write_rob(packet, q, q, 0, 1000 + k * 4);
        let Some(js) = d.packet(packet, ctl, t) else {
            return 0;
        };
        let mut sp_q = js.positions_rad;
        sp_q[0] += 0.001 * ((k as f64) * 0.1).sin();
        let sp = SetPointMsg {
            schema: SCHEMA_VERSION,
            state: 1,
            sequence: k,
            stamp_ns: t,
            positions_rad: sp_q,
            velocities_rad_s: [0.0; 6],
            accelerations_rad_s2: [0.0; 6],
            joint_stamp_ns: if k % 10 == 0 { 0 } else { t }, // now and then: a hold
        };
        let n = d.reply(Some(&sp)).map_or(0, |r| r.len());
        d.sent(t + 100_000);
        q[0] = sp_q[0].to_degrees();
        d.events().count();
        n
    };
    for k in 0..10 {
        cycle(k, &mut packet, &mut q);
    }
    let (bytes, n) = counted(|| {
        (10..2000)
            .map(|k| cycle(k, &mut packet, &mut q))
            .sum::<usize>()
    });
    assert_eq!(n, 0, "{n} allocations in 1990 RSI cycles");
    assert!(bytes > 1990 * 60, "replies were written: {bytes} bytes");
    assert!(d.counts().holds > 100 && d.counts().replies >= 2000);
}

/// The CODA bridge's datagram → marker frame: decoded in place, the tick clock, the map
/// into the camera frame — nothing allocated per datagram.
#[test]
fn a_coda_datagram_allocates_nothing() {
    use robcap::io::coda::{encode_ext, ByteOrder, Header, MarkerOut};
    let cfg = robcap::config::coda::load_coda(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/coda.toml"),
    )
    .unwrap();
    let server = cfg.server;
    let mut bridge = robcap::coda::Bridge::new(cfg, 5000);
    let datagrams: Vec<Vec<u8>> = (0..2000u32)
        .map(|k| {
            let mut out = Vec::new();
            encode_ext(
                &mut out,
                ByteOrder::Big,
                Header {
                    device: 1,
                    packet: 2,
                    tick: 100 + k,
                    page: 0,
                },
                &[MarkerOut {
                    position_mm: (k % 7 != 0).then_some([100.0, -5.0, 3000.0 + k as f32]),
                    intensities: &[90, 90, 90],
                    residuals_um: &[],
                }],
                [0; 4],
            );
            out
        })
        .collect();
    let (frames, n) = counted(|| {
        let mut valid = 0;
        for (k, d) in datagrams.iter().enumerate() {
            let t = 1_000_000_000 + k as u64 * 10_000_000 + (k as u64 % 3) * 500_000;
            if let Some(f) = bridge.datagram(d, server, t) {
                valid += f.valid[0] as usize;
            }
            bridge.events().count();
        }
        valid
    });
    assert_eq!(n, 0, "{n} allocations in 2000 datagrams");
    assert!(frames > 1500 && frames < 2000, "{frames}");
}
