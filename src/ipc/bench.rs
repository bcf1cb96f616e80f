//! `robcap bench latency`: the real daemon (and, with `--driver rsi`, the RSI driver and a
//! simulated KR C4) as child processes against a timing peer in this process, which
//! publishes marker frames and joint states with exact send stamps, receives the
//! set-points and records every sample into HDR histograms; the daemon times its own stages
//! (its summary). The figures a lab compares across PCs, kernels and pinnings.
//!
//! What each figure is (all CLOCK_MONOTONIC, one host):
//! - `cycle_reply`: the peer's joint state published → the set-point answering it
//!   (`joint_stamp_ns`) received by the peer — the figure a robot's cycle deadline applies
//!   to (`--driver sim`; with `--driver rsi` the RSI reply is the robot's figure).
//! - `loop`: a marker frame published → the set-point of the tick that took it received.
//!   The peer publishes each frame just before the cycle's joint state (a Mocap in phase
//!   with the robot), so the Mocap's own latency and the phase wait are excluded. With
//!   `--driver rsi` the peer cannot choose the phase (the KR C4 clocks the loop): the figure
//!   then includes the wait for the next robot cycle and says so.
//! - `rsi_reply`: the RSI driver's packet received → reply sent (its own per-packet record).
//! - `jitter`: |interval between the daemon's tick starts − the cycle|.
//! - `stages`: the daemon's drain, estimator, kinematics, QP, Ruckig, braking check,
//!   publish and whole tick, each timed inside the daemon.
//!
//! A deadline miss is a cycle whose answer did not reach the peer before the next cycle
//! began (`--driver sim`), or a reply the simulated KR C4 judged late (`--driver rsi`).

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::prelude::{ipc, FileDescriptorBased};
use nalgebra::Point3;
use serde_json::{json, Value};

use super::messages::*;
use super::{
    clean_dead_nodes, listener, node, notifier, publisher, subscriber, wait_for, IpcError,
    IpcResult, Role,
};
use crate::config::rig::Rig;
use crate::core::stats::Latency;
use crate::sim::closed_loop::truth_at;
use crate::sim::subject::Trajectory;

/// How the daemon waits for the next joint state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wakeup {
    WaitSet,
    Poll,
}

/// Who answers the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Driver {
    /// The timing peer is the robot: joint states over shared memory.
    Sim,
    /// `rsi-driver` and `sim-rsi` over UDP; the peer sends only marker frames.
    Rsi,
}

#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The folder of rig.toml, follow.toml and rsi.toml.
    pub config: PathBuf,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub wakeup: Wakeup,
    pub clock: super::daemon::Clock,
    pub driver: Driver,
    /// CPU-burning threads beside the benchmark.
    pub load: usize,
    /// CPUs: the daemon on the first, the peer on the second, the RSI driver on the third.
    pub cpu: Vec<usize>,
    /// SCHED_FIFO priority for the daemon and the peer (and the RSI driver).
    pub fifo: Option<i32>,
    pub out: PathBuf,
}

/// What a run wrote.
pub struct BenchReport {
    pub json: Value,
    pub table: String,
    pub files: Vec<PathBuf>,
}

/// The peer's histograms and counts.
struct Measured {
    cycle_reply: Latency,
    loop_: Latency,
    /// How late the peer itself woke for its cycles (the host's scheduling, not robcap's).
    peer_wake: Latency,
    cycles: u64,
    deadline_misses: u64,
    /// Misses in a cycle the peer started more than a quarter cycle late, or right after
    /// one: the daemon ticks at most once per cycle on average, so a state sent early after
    /// a late one may be held back (docs/ipc.md) — a host that does not run the peer in
    /// time, as a real robot controller would.
    misses_after_peer_late: u64,
    late_answers: u64,
    frames: u64,
    elapsed_s: f64,
    interrupted: bool,
}

fn child_error(what: &str, e: impl std::fmt::Display) -> IpcError {
    IpcError::Wait {
        what: format!("cannot start {what}"),
        detail: e.to_string(),
    }
}

/// A child process of the benchmark, its log in OUT/NAME.log; stopped like a launch's
/// (SIGINT in reverse start order, killed after a grace period).
fn spawn(name: &str, args: &[String], out: &Path) -> IpcResult<(String, Child)> {
    let exe = std::env::current_exe().map_err(|e| child_error(name, e))?;
    let log_path = out.join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path).map_err(|e| child_error(name, e))?;
    let mut cmd = Process::new(exe);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log);
    super::launch::stop_with_parent(&mut cmd);
    let child = cmd.spawn().map_err(|e| child_error(name, e))?;
    Ok((name.to_string(), child))
}

/// An error naming the first child that has exited, its status and the last line of its
/// log; `Ok` while all run.
fn exited_child(procs: &mut [(String, Child)], out: &Path) -> IpcResult<()> {
    let Some((name, status)) = super::launch::first_exited(procs) else {
        return Ok(());
    };
    let log = out.join(format!("{name}.log"));
    // its error's first line names the file at fault; else its last words
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    let last = text
        .lines()
        .find(|l| l.starts_with("robcap: error"))
        .or_else(|| text.lines().rev().find(|l| !l.trim().is_empty()))
        .unwrap_or("(empty)");
    Err(IpcError::Wait {
        what: format!("the {name}"),
        detail: format!(
            "exited ({status}) before the benchmark could start; its log {}: {last}",
            log.display()
        ),
    })
}

fn stop(procs: &mut [(String, Child)]) {
    super::launch::stop_all(procs, Duration::from_secs(20));
}

/// Sleeps until `t_ns` (CLOCK_MONOTONIC, absolute: no drift from the time spent awake).
fn sleep_until(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a valid timespec; an interruption (a signal) just returns early.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// The machine, as far as this process can read it.
pub fn machine() -> Value {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .ok()
            .map(|s| s.trim().to_string())
    };
    let version = read("/proc/sys/kernel/version").unwrap_or_default();
    let rt =
        read("/sys/kernel/realtime").is_some_and(|s| s == "1") || version.contains("PREEMPT_RT");
    let model = read("/proc/cpuinfo").and_then(|c| {
        c.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split(':').nth(1))
            .map(|s| s.trim().to_string())
    });
    json!({
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "cpu": model,
        "kernel": read("/proc/sys/kernel/osrelease"),
        "kernel_version": version,
        "governor": read("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
        "preempt_rt": rt,
    })
}

/// Burns a CPU until told to stop (the `--load` threads).
fn burn(stop: Arc<AtomicBool>) {
    let mut x = 1u64;
    while !stop.load(Ordering::Relaxed) {
        for _ in 0..10_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
}

/// A progress line: on a terminal rewritten in place twice a second, else a log line every
/// ten seconds.
struct Progress {
    tty: bool,
    next_ns: u64,
    start_ns: u64,
    total_s: f64,
}

impl Progress {
    fn tick(&mut self, now: u64, misses: u64, figure: &Latency) {
        if now < self.next_ns {
            return;
        }
        let t = (now - self.start_ns) as f64 * 1e-9;
        let p99 = figure.quantile_us(0.99);
        if self.tty {
            let done = (t / self.total_s).clamp(0.0, 1.0);
            let bar: String = (0..30)
                .map(|i| if (i as f64) < done * 30.0 { '#' } else { '.' })
                .collect();
            err!(
                "\r[{bar}] {t:5.0}/{:.0} s, {} left  samples {}  p99 {p99:7.1} µs  misses {}   ",
                self.total_s,
                fmt_s(self.total_s - t),
                figure.count(),
                misses
            );
            let _ = std::io::stderr().flush();
            self.next_ns = now + 500_000_000;
        } else {
            tracing::info!(
                elapsed_s = t.round(),
                of_s = self.total_s,
                samples = figure.count(),
                p99_us = p99,
                deadline_misses = misses,
                "bench latency running"
            );
            self.next_ns = now + 10_000_000_000;
        }
    }
    fn end(&self) {
        if self.tty {
            errln!();
        }
    }
}

fn fmt_s(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}", s / 60, s % 60)
}

/// The peer: publishes marker frames of the subject as the bar at the last set-point sees
/// them and (with `--driver sim`) the robot's joint state each cycle, and times the answers.
fn peer(
    rig: &Rig,
    traj: &Trajectory,
    prefix: &str,
    o: &BenchOptions,
    children_alive: &mut dyn FnMut() -> IpcResult<()>,
) -> IpcResult<Measured> {
    let names = ServiceNames::new(prefix);
    let node = node("robcap-bench-peer")?;
    let robot = o.driver == Driver::Sim;
    type Joint = (
        iceoryx2::port::publisher::Publisher<ipc::Service, JointState, ()>,
        iceoryx2::port::notifier::Notifier<ipc::Service>,
    );
    let opened = wait_for(&node, || {
        // a child that exited (a bad config, say) never creates its services
        children_alive()?;
        let joint: Option<Joint> = if robot {
            Some((
                publisher::<JointState>(&node, &names.joint_state, 2, Role::Peer)?,
                notifier(&node, &names.joint_state, Role::Peer)?,
            ))
        } else {
            None
        };
        Ok((
            joint,
            publisher::<MarkerFrame>(&node, &names.markers, 2, Role::Peer)?,
            subscriber::<SetPointMsg>(&node, &names.setpoint, 1, Role::Peer)?,
            listener(&node, &names.setpoint, Role::Peer)?,
        ))
    })?;
    let Some((joint, markers, setpoints, ready)) = opened else {
        return Err(IpcError::Wait {
            what: "the timing peer".into(),
            detail: "stopped before the daemon created its services".into(),
        });
    };
    // SAFETY: the listener owns this descriptor for as long as it lives (this function).
    let fd = unsafe { ready.file_descriptor().native_handle() };
    let cycle_ns = (1e9 / o.rate_hz).round() as u64;
    let frame_ns = (1e9 / rig.mocap.rate_hz).round() as u64;
    let mut m = Measured {
        cycle_reply: Latency::new(),
        loop_: Latency::new(),
        peer_wake: Latency::new(),
        cycles: 0,
        deadline_misses: 0,
        misses_after_peer_late: 0,
        late_answers: 0,
        frames: 0,
        elapsed_s: 0.0,
        interrupted: false,
    };
    let mut q = rig.start_q;
    let mut qd = [0.0; JOINTS];
    let mut target = q;
    // the arm follows its set-points with a short servo lag, within its limits
    let alpha = 1.0 - (-(cycle_ns as f64 * 1e-9) / 0.03f64).exp();
    let mut seq = 0u64;
    let mut last_sp = 0u64;
    let mut frame_seq = 0u64;
    let duration_ns = (o.duration_s * 1e9) as u64;
    // measuring starts with the first answered cycle (the daemon is up and ticking)
    let mut start_ns: Option<u64> = None;
    let t0 = monotonic_ns();
    let mut next_cycle = t0 + cycle_ns;
    let mut next_frame = t0;
    let mut progress = Progress {
        tty: std::io::stderr().is_terminal(),
        next_ns: 0,
        start_ns: t0,
        total_s: o.duration_s,
    };
    // frames published and not yet answered (rsi: the first set-point ticked after them)
    let mut frame_pub: Option<u64> = None;
    let mut cycle = 0u64;
    let mut was_late = false;
    loop {
        cycle += 1;
        // Ctrl-C: iceoryx2's node holds the termination request (checked every 64 cycles:
        // it is a system call)
        if super::termination_requested()
            || (cycle % 64 == 0
                && matches!(
                    node.wait(Duration::ZERO),
                    Err(iceoryx2::node::NodeWaitFailure::TerminationRequest)
                ))
        {
            m.interrupted = true;
            break;
        }
        let now = monotonic_ns();
        if let Some(s) = start_ns {
            if now >= s + duration_ns {
                break;
            }
        } else if cycle % 64 == 0 {
            children_alive()?;
        }
        if start_ns.is_none() && now > t0 + 30_000_000_000 {
            return Err(IpcError::Wait {
                what: "the timing peer".into(),
                detail: "no set-point answered a cycle within 30 s of the start (see daemon.log in the output folder)".into(),
            });
        }
        sleep_until(next_cycle);
        let cycle_start = monotonic_ns();
        let lateness = cycle_start.saturating_sub(next_cycle);
        let peer_late = lateness > cycle_ns / 4;
        if start_ns.is_some() {
            m.peer_wake.record_ns(lateness);
        }
        next_cycle += cycle_ns;
        if cycle_start >= next_cycle {
            // this process was not run for a whole cycle: start again from now
            next_cycle = cycle_start + cycle_ns;
        }
        // a marker frame when the Mocap's period is due, just before the joint state
        let mut frame_now = None;
        if cycle_start >= next_frame {
            next_frame += frame_ns;
            if next_frame <= cycle_start {
                next_frame = cycle_start + frame_ns;
            }
            let t = (cycle_start - t0) as f64 * 1e-9 % traj.duration_s().max(1e-3);
            let cam = rig.camera_pose(&q);
            let mut f = MarkerFrame::empty();
            frame_seq += 1;
            f.sequence = frame_seq;
            f.count = 1;
            if let Some(p) = truth_at(traj, t) {
                let p_c = cam.inverse() * Point3::from(p);
                f.positions_m[0] = [p_c.x, p_c.y, p_c.z];
                f.valid[0] = 1;
            }
            let stamp = monotonic_ns();
            f.exposure_ns = stamp;
            let _ = markers.send_copy(f);
            m.frames += 1;
            frame_now = Some(stamp);
            if !robot {
                frame_pub = Some(stamp);
            }
        }
        let stamp = monotonic_ns();
        if let Some((p, n)) = &joint {
            seq += 1;
            let _ = p.send_copy(JointState::new(seq, stamp, q, qd));
            let _ = n.notify();
        }
        // the answer, until the next cycle begins
        let mut answered = false;
        loop {
            while let Ok(Some(sp)) = setpoints.receive() {
                let sp = *sp;
                let got = monotonic_ns();
                if sp.schema != SCHEMA_VERSION
                    || sp.sequence <= last_sp
                    || !sp.positions_rad.iter().all(|v| v.is_finite())
                {
                    continue;
                }
                last_sp = sp.sequence;
                target = sp.positions_rad;
                let measuring = start_ns.is_some();
                if robot {
                    if sp.joint_stamp_ns == stamp && !answered {
                        answered = true;
                        if start_ns.is_none() {
                            start_ns = Some(got);
                            progress.start_ns = got;
                        } else {
                            m.cycle_reply.record_ns(got - stamp);
                            if let Some(f) = frame_now {
                                m.loop_.record_ns(got - f);
                            }
                        }
                    } else if sp.joint_stamp_ns != 0 && sp.joint_stamp_ns != stamp && measuring {
                        m.late_answers += 1;
                    }
                } else {
                    if start_ns.is_none() {
                        start_ns = Some(got);
                        progress.start_ns = got;
                    } else if let Some(f) = frame_pub.filter(|f| sp.stamp_ns >= *f) {
                        m.loop_.record_ns(got - f);
                        frame_pub = None;
                    }
                    answered = true;
                }
            }
            let now = monotonic_ns();
            if (robot && answered) || now >= next_cycle {
                break;
            }
            super::readable(fd, next_cycle - now);
            let _ = ready.try_wait(|_| {});
        }
        if start_ns.is_some() && robot {
            m.cycles += 1;
            if !answered {
                m.deadline_misses += 1;
                if peer_late || was_late {
                    m.misses_after_peer_late += 1;
                }
            }
        }
        was_late = peer_late;
        for i in 0..JOINTS {
            let l = &rig.chain.joints[i].limits;
            let next = (q[i] + (target[i] - q[i]) * alpha).clamp(l.min_rad, l.max_rad);
            qd[i] = (next - q[i]) * o.rate_hz;
            q[i] = next;
        }
        if start_ns.is_some() {
            let fig = if robot { &m.cycle_reply } else { &m.loop_ };
            progress.tick(monotonic_ns(), m.deadline_misses, fig);
        }
    }
    progress.end();
    m.elapsed_s = start_ns.map_or(0.0, |s| (monotonic_ns() - s) as f64 * 1e-9);
    Ok(m)
}

fn read_json(path: &Path) -> IpcResult<Value> {
    let bad = |what: String| IpcError::Input {
        path: path.to_path_buf(),
        what: format!("{what} (did the process fail? see its .log beside it)"),
    };
    let t = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    serde_json::from_str(&t).map_err(|e| bad(e.to_string()))
}

/// The old `Percentiles` keys (p50, p99, p999, max in µs) as the benchmark's figure.
fn figure_of_percentiles(v: &Value) -> Value {
    json!({
        "p50_us": v["p50"], "p99_us": v["p99"], "p999_us": v["p999"], "max_us": v["max"],
        "samples": v["count"],
    })
}

/// Runs the benchmark and writes OUT/latency.json, OUT/latency.txt and OUT/latency.png.
pub fn run(rig: &Rig, traj: &Trajectory, o: &BenchOptions) -> IpcResult<BenchReport> {
    super::handle_termination();
    super::ignore_hangup();
    clean_dead_nodes();
    let prefix = format!("robcap-bench-{}", std::process::id());
    let cfg = |f: &str| o.config.join(f).display().to_string();
    let out = |f: &str| o.out.join(f).display().to_string();
    for f in [
        "daemon_summary.json",
        "rsi_driver_summary.json",
        "sim_rsi_summary.json",
    ] {
        let _ = std::fs::remove_file(o.out.join(f));
    }
    let s = |v: &[&str]| v.iter().map(|a| a.to_string()).collect::<Vec<String>>();
    let mut daemon = s(&[
        "daemon",
        "--config",
        &cfg("rig.toml"),
        "--follow",
        &cfg("follow.toml"),
        "--services",
        &prefix,
        "--enable",
        "--summary",
        &out("daemon_summary.json"),
        "--cycle-ms",
        &format!("{}", 1e3 / o.rate_hz),
        "--clock",
        match o.clock {
            super::daemon::Clock::Robot => "robot",
            super::daemon::Clock::Timer => "timer",
        },
    ]);
    if o.wakeup == Wakeup::Poll {
        daemon.push("--busy-poll".into());
    }
    let rt = |args: &mut Vec<String>, cpu: Option<usize>| {
        if let Some(c) = cpu {
            args.extend(["--cpu".to_string(), c.to_string()]);
        }
        if let Some(p) = o.fifo {
            args.extend(["--fifo".to_string(), p.to_string()]);
        }
    };
    rt(&mut daemon, o.cpu.first().copied());
    let mut procs: Vec<(String, Child)> = Vec::new();
    let started = (|| -> IpcResult<()> {
        if o.driver == Driver::Rsi {
            let driver = s(&[
                "rsi-driver",
                "--config",
                &cfg("rsi.toml"),
                "--rig",
                &cfg("rig.toml"),
                "--services",
                &prefix,
                "--summary",
                &out("rsi_driver_summary.json"),
            ]);
            procs.push(spawn("rsi-driver", &driver, &o.out)?);
            let kr = s(&[
                "sim-rsi",
                "--config",
                &cfg("rsi.toml"),
                "--rig",
                &cfg("rig.toml"),
                "--summary",
                &out("sim_rsi_summary.json"),
            ]);
            procs.push(spawn("sim-rsi", &kr, &o.out)?);
        }
        procs.push(spawn("daemon", &daemon, &o.out)?);
        Ok(())
    })();
    if let Err(e) = started {
        stop(&mut procs);
        return Err(e);
    }
    let refusals = super::daemon::realtime(o.cpu.get(1).copied(), o.fifo, false);
    let halt = Arc::new(AtomicBool::new(false));
    let burners: Vec<_> = (0..o.load)
        .map(|_| {
            let h = halt.clone();
            std::thread::spawn(move || burn(h))
        })
        .collect();
    tracing::info!(rate_hz = o.rate_hz, duration_s = o.duration_s, load = o.load, driver = ?o.driver, wakeup = ?o.wakeup, "bench latency: daemon started, the timing peer waits for its first answer");
    let mut children_alive = || exited_child(&mut procs, &o.out);
    let measured = peer(rig, traj, &prefix, o, &mut children_alive);
    halt.store(true, Ordering::Relaxed);
    for b in burners {
        let _ = b.join();
    }
    stop(&mut procs);
    let m = measured?;
    if m.interrupted {
        tracing::warn!(
            elapsed_s = m.elapsed_s,
            "interrupted: writing what was measured"
        );
    }
    let d = read_json(&o.out.join("daemon_summary.json"))?;
    let (rsi_reply, deadline_misses, cycles, loop_phase) = match o.driver {
        Driver::Sim => (Value::Null, m.deadline_misses, m.cycles, false),
        Driver::Rsi => {
            let r = read_json(&o.out.join("rsi_driver_summary.json"))?;
            let c = read_json(&o.out.join("sim_rsi_summary.json"))?;
            (
                figure_of_percentiles(&r["answered_reply_time_us"]),
                c["late_replies"].as_u64().unwrap_or(0),
                c["cycles"].as_u64().unwrap_or(0),
                true,
            )
        }
    };
    let curve = |h: &Latency| json!(h.curve());
    let mut curves = d["curves_us"].clone();
    if let Some(c) = curves.as_object_mut() {
        c.insert("loop".into(), curve(&m.loop_));
        c.insert("peer_wake_late".into(), curve(&m.peer_wake));
        if o.driver == Driver::Sim {
            c.insert("cycle_reply".into(), curve(&m.cycle_reply));
        } else {
            // the daemon's own view when the RSI driver is the robot
            if let Some(v) = c.remove("cycle_reply") {
                c.insert("cycle_reply_daemon".into(), v);
            }
        }
    }
    let cycle_reply = match o.driver {
        Driver::Sim => json!(m.cycle_reply.figures()),
        Driver::Rsi => Value::Null,
    };
    let mut all_refusals: Vec<Value> = refusals.into_iter().map(Value::from).collect();
    if let Some(a) = d["realtime_refusals"].as_array() {
        all_refusals.extend(
            a.iter()
                .map(|r| json!(format!("daemon: {}", r.as_str().unwrap_or("")))),
        );
    }
    let json = json!({
        "rate_hz": o.rate_hz,
        "duration_s": m.elapsed_s,
        "requested_duration_s": o.duration_s,
        "interrupted": m.interrupted,
        "samples": cycles,
        "deadline_us": 1e6 / o.rate_hz,
        "deadline_misses": deadline_misses,
        "deadline_misses_after_peer_late": m.misses_after_peer_late,
        "peer_wake_late": m.peer_wake.figures(),
        "late_answers": m.late_answers,
        "marker_frames": m.frames,
        "wakeup": format!("{:?}", o.wakeup).to_lowercase(),
        "clock": format!("{:?}", o.clock).to_lowercase(),
        "driver": format!("{:?}", o.driver).to_lowercase(),
        "load_threads": o.load,
        "cpu": o.cpu,
        "fifo": o.fifo,
        "realtime_refusals": all_refusals,
        "machine": machine(),
        "stages": d["stages_us"],
        "loop": m.loop_.figures(),
        "loop_includes_phase_wait": loop_phase,
        "cycle_reply": cycle_reply,
        "cycle_reply_daemon": d["cycle_reply_us"],
        "rsi_reply": rsi_reply,
        "jitter": d["tick_jitter_us"],
        "daemon_missed_cycles": d["missed_cycles"],
        "curves_us": curves,
    });
    let table = render(&json);
    let files = vec![
        o.out.join("latency.json"),
        o.out.join("latency.txt"),
        o.out.join("latency.png"),
    ];
    super::write_json(&files[0], &json)?;
    super::write_output(&files[1], table.as_bytes())?;
    plot(&files[2], &json)?;
    Ok(BenchReport { json, table, files })
}

/// The text table of a `latency.json`.
pub fn render(j: &Value) -> String {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let mut s = format!(
        "robcap bench latency: {} Hz, {:.0} s, driver {}, wake-up {}, clock {}, {} load threads\n",
        j["rate_hz"],
        f(&j["duration_s"]),
        j["driver"].as_str().unwrap_or("?"),
        j["wakeup"].as_str().unwrap_or("?"),
        j["clock"].as_str().unwrap_or("?"),
        j["load_threads"]
    );
    let m = &j["machine"];
    s += &format!(
        "machine: {} cores ({}), kernel {}, governor {}, PREEMPT_RT {}\n",
        m["cores"],
        m["cpu"].as_str().unwrap_or("?"),
        m["kernel"].as_str().unwrap_or("?"),
        m["governor"].as_str().unwrap_or("unreadable"),
        if m["preempt_rt"].as_bool() == Some(true) {
            "yes"
        } else {
            "no"
        }
    );
    s += &format!(
        "cycles {}, deadline {:.0} µs, deadline misses {} ({} in or right after a cycle the timing peer itself started over a quarter cycle late)\n\n",
        j["samples"], f(&j["deadline_us"]), j["deadline_misses"], j["deadline_misses_after_peer_late"]
    );
    s += &format!(
        "{:<26} {:>10} {:>10} {:>10} {:>10} {:>10}\n",
        "figure (µs)", "p50", "p99", "p99.9", "max", "samples"
    );
    let mut row = |name: &str, v: &Value| {
        if v.is_null() {
            return;
        }
        s += &format!(
            "{:<26} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10}\n",
            name,
            f(&v["p50_us"]),
            f(&v["p99_us"]),
            f(&v["p999_us"]),
            f(&v["max_us"]),
            v["samples"]
        );
    };
    let loop_name = if j["loop_includes_phase_wait"].as_bool() == Some(true) {
        "loop (incl. phase wait)"
    } else {
        "loop"
    };
    row("cycle_reply", &j["cycle_reply"]);
    row(loop_name, &j["loop"]);
    row("rsi_reply", &j["rsi_reply"]);
    row("cycle_reply (daemon)", &j["cycle_reply_daemon"]);
    row("jitter", &j["jitter"]);
    row("peer wake-up lateness", &j["peer_wake_late"]);
    for st in super::daemon::stage_names() {
        row(&format!("  stage {st}"), &j["stages"][st]);
    }
    if let Some(r) = j["realtime_refusals"].as_array().filter(|r| !r.is_empty()) {
        s += "\nreal-time options refused:\n";
        for x in r {
            s += &format!("  {}\n", x.as_str().unwrap_or(""));
        }
    }
    s
}

/// The percentile plot: one curve per figure, latency (log) against the percentile on a
/// "nines" axis (50 %, 90 %, 99 %, 99.9 % …).
fn plot(path: &Path, j: &Value) -> IpcResult<()> {
    use plotters::prelude::*;
    crate::pipeline::plots::register_font();
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    if let Some(c) = j["curves_us"].as_object() {
        for (name, pts) in c {
            let v: Vec<(f64, f64)> = pts
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|p| {
                    let q = p[0].as_f64()?;
                    let us = p[1].as_f64()?;
                    Some((-(1.0 - q).max(1e-9).log10(), us.max(0.01)))
                })
                .collect();
            if !v.is_empty() {
                series.push((name.clone(), v));
            }
        }
    }
    let x_max = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .fold(3.0, f64::max)
        .ceil();
    let y_max = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .fold(10.0, f64::max)
        * 2.0;
    let y_min = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .fold(f64::INFINITY, f64::min)
        .clamp(0.01, 10.0)
        * 0.5;
    let title = format!(
        "robcap bench latency: {} Hz, driver {}, {} load threads",
        j["rate_hz"],
        j["driver"].as_str().unwrap_or("?"),
        j["load_threads"]
    );
    let draw = |tmp: &Path| -> Result<(), String> {
        let e = |e: &dyn std::fmt::Display| e.to_string();
        let root = BitMapBackend::new(tmp, (1100, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut ch = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(
                crate::pipeline::plots::axis_range(0.0, x_max),
                crate::pipeline::plots::axis_range(y_min, y_max).log_scale(),
            )
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc("percentile")
            .y_desc("µs (log)")
            .x_label_formatter(&|x| {
                let p = 100.0 * (1.0 - 10f64.powf(-x));
                format!("{p:.*} %", (x.round() as usize).saturating_sub(2))
            })
            .x_labels(x_max as usize + 1)
            .x_max_light_lines(1)
            .draw()
            .map_err(|x| e(&x))?;
        for (k, (name, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            ch.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
        Ok(())
    };
    crate::io::draw_atomically(path, draw)?;
    Ok(())
}
