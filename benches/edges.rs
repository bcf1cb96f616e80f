//! The edges' per-message work, each on its own (`cargo bench --bench edges`): the RSI
//! driver's cycle (parse the controller's packet, the joint state, check the set-point,
//! write the reply), the CODA bridge's datagram (decode, tick clock, marker map), and the
//! daemon core's tick as its shell runs it (inputs, controller step, status) — criterion's
//! statistics, then p50 / p99 / p99.9 / max over many repetitions.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use criterion::{criterion_group, Criterion};
use robcap::control::FollowConfig;
use robcap::io::coda::{encode_ext, ByteOrder, Header, MarkerOut};
use robcap::io::rsi::write_rob;
use robcap::ipc::daemon::sans_io::{Clock, Daemon, Settings};
use robcap::ipc::messages::*;
use robcap::rsi::driver::RsiDriver;

fn path(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The RSI driver answering one packet with a set-point one small step on.
struct RsiCycle {
    d: RsiDriver,
    packet: Vec<u8>,
    ctl: std::net::IpAddr,
    k: u64,
}

impl RsiCycle {
    fn new() -> Self {
        let cfg = robcap::config::rsi::load_rsi(&path("config/rsi.toml")).unwrap();
        let ctl = cfg.controller;
        Self {
            d: RsiDriver::new(cfg, 0.004, [1.0; 6], 0),
            packet: Vec::with_capacity(2048),
            ctl,
            k: 0,
        }
    }
    fn run(&mut self) -> usize {
        self.k += 1;
        let t = 1_000_000 + self.k * 4_000_000;
        let q = [0.01 * (self.k % 10) as f64, -90.0, 90.0, 0.0, 0.0, 0.0];
        write_rob(&mut self.packet, &q, &q, 0, 1000 + self.k * 4);
        let Some(js) = self.d.packet(&self.packet, self.ctl, t) else {
            return 0;
        };
        let sp = SetPointMsg {
            schema: SCHEMA_VERSION,
            state: 1,
            sequence: self.k,
            stamp_ns: t,
            positions_rad: js.positions_rad,
            velocities_rad_s: [0.0; 6],
            accelerations_rad_s2: [0.0; 6],
            joint_stamp_ns: t,
        };
        let n = self.d.reply(Some(&sp)).map_or(0, |r| r.len());
        self.d.sent(t + 50_000);
        n
    }
}

/// The CODA bridge taking one 3DRESULT_EXT datagram of four markers.
struct CodaFrame {
    b: robcap::coda::Bridge,
    datagrams: Vec<Vec<u8>>,
    server: std::net::IpAddr,
    k: usize,
}

impl CodaFrame {
    fn new() -> Self {
        let cfg = robcap::config::coda::load_coda(&path("config/coda.toml")).unwrap();
        let server = cfg.server;
        let datagrams = (0..200_000u32)
            .map(|k| {
                let mut out = Vec::new();
                let m = MarkerOut {
                    position_mm: Some([100.0, -5.0, 3000.0 + k as f32 * 0.01]),
                    intensities: &[90, 90, 90],
                    residuals_um: &[],
                };
                encode_ext(
                    &mut out,
                    ByteOrder::Big,
                    Header {
                        device: 1,
                        packet: 2,
                        tick: 100 + k,
                        page: 0,
                    },
                    &[m, m, m, m],
                    [0; 4],
                );
                out
            })
            .collect();
        Self {
            b: robcap::coda::Bridge::new(cfg, 0),
            datagrams,
            server,
            k: 0,
        }
    }
    fn run(&mut self) -> u32 {
        let d = &self.datagrams[self.k % self.datagrams.len()];
        let t = 1_000_000_000 + self.k as u64 * 10_000_000;
        self.k += 1;
        self.b
            .datagram(d, self.server, t)
            .map_or(0, |f| f.valid[0] as u32)
    }
}

/// The daemon core: a joint state, a marker frame every other tick, the tick, its status.
struct CoreTick {
    d: Daemon,
    q: [f64; 6],
    c: nalgebra::Vector3<f64>,
    k: u64,
}

impl CoreTick {
    fn new() -> Self {
        let rig = robcap::config::rig::load_rig(&path("config/rig.toml")).unwrap();
        let d = Daemon::new(
            &rig,
            FollowConfig::default(),
            Settings {
                clock: Clock::Robot,
                enable: true,
                record_ticks: 0,
            },
        );
        Self {
            d,
            q: rig.start_q,
            c: rig.mocap.nominal.centre(),
            k: 0,
        }
    }
    fn run(&mut self) -> u64 {
        self.k += 1;
        let t = 1_000_000_000_000 + self.k * 4_000_000;
        self.d
            .joint_state(&JointState::new(self.k, t, self.q, [0.0; 6]), t);
        if self.k % 2 == 0 {
            let s = (self.k as f64 * 0.01).sin();
            let mut f = MarkerFrame::empty();
            f.exposure_ns = t - 2_000_000;
            f.count = 1;
            f.valid[0] = 1;
            f.positions_m[0] = [self.c.x + 0.8 * s, self.c.y, self.c.z];
            self.d.marker_frame(&f, t);
        }
        if let Some(sp) = self.d.tick(t) {
            self.q = sp.positions_rad;
        }
        self.d.finish(t + 50_000).sequence
    }
}

fn criterion_edges(c: &mut Criterion) {
    let mut r = RsiCycle::new();
    c.bench_function("rsi driver: packet → reply", |b| {
        b.iter(|| black_box(r.run()))
    });
    let mut f = CodaFrame::new();
    c.bench_function("coda bridge: datagram → frame", |b| {
        b.iter(|| black_box(f.run()))
    });
    let mut t = CoreTick::new();
    c.bench_function("daemon core: inputs → tick → status", |b| {
        b.iter(|| black_box(t.run()))
    });
}

fn percentiles() {
    println!("\nper-message time over 100 000 repetitions (ns):");
    println!(
        "{:<38} {:>8} {:>8} {:>8} {:>8}",
        "case", "p50", "p99", "p99.9", "max"
    );
    let row = |name: &str, mut f: Box<dyn FnMut() -> u64>| {
        let mut ns = Vec::with_capacity(100_000);
        for _ in 0..100_000 {
            let start = Instant::now();
            black_box(f());
            ns.push(start.elapsed().as_nanos() as f64);
        }
        let p = robcap::core::stats::percentiles(&mut ns);
        println!(
            "{name:<38} {:>8} {:>8} {:>8} {:>8}",
            p.p50, p.p99, p.p999, p.max
        );
    };
    let mut r = RsiCycle::new();
    row(
        "rsi driver: packet → reply",
        Box::new(move || r.run() as u64),
    );
    let mut f = CodaFrame::new();
    row(
        "coda bridge: datagram → frame",
        Box::new(move || f.run() as u64),
    );
    let mut t = CoreTick::new();
    row(
        "daemon core: inputs → tick → status",
        Box::new(move || t.run()),
    );
}

criterion_group!(benches, criterion_edges);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    percentiles();
}
