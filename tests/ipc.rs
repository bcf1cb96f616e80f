//! The daemon, the simulated driver and the simulated Mocap as real processes over iceoryx2:
//! set-points within every limit, kill and restart of each peer, bad messages, a second
//! daemon refused. Each test uses its own service prefix, so parallel tests and leftovers
//! of a killed run cannot collide.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use robcap::config::rig::load_rig;
use robcap::ipc::messages::*;
use robcap::ipc::{node, publisher, subscriber, Role};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The tests here start real processes on a 2-core machine; they run one at a time so that
/// none starves another's robot driver past the daemon's 50 ms stale-state timeout.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

struct Procs {
    _serial: std::sync::MutexGuard<'static, ()>,
    prefix: String,
    dir: tempfile::TempDir,
    children: Vec<(String, Child)>,
}

impl Procs {
    fn new(test: &str) -> Self {
        Self {
            _serial: SERIAL.lock().unwrap_or_else(|e| e.into_inner()),
            prefix: format!("robcap-test-{}-{test}", std::process::id()),
            dir: tempfile::tempdir().unwrap(),
            children: Vec::new(),
        }
    }
    fn log(&self, name: &str) -> PathBuf {
        self.dir.path().join(format!("{name}.log"))
    }
    fn spawn(&mut self, name: &str, args: &[&str]) {
        let log = std::fs::File::create(self.log(name)).unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_robcap"));
        cmd.args(args)
            .args(["--services", &self.prefix])
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log);
        self.children.push((name.to_string(), cmd.spawn().unwrap()));
    }
    fn driver(&mut self) {
        self.spawn("driver", &["sim-driver", "--config", "config/rig.toml"]);
    }
    fn daemon(&mut self, enable: bool) {
        let summary = self.dir.path().join("daemon.json");
        let s = summary.to_str().unwrap().to_string();
        let log = self
            .dir
            .path()
            .join("session.log")
            .to_str()
            .unwrap()
            .to_string();
        let mut args = vec![
            "daemon",
            "--config",
            "config/rig.toml",
            "--follow",
            "config/follow.toml",
            "--summary",
            &s,
            "--log",
            &log,
        ];
        if enable {
            args.push("--enable");
        }
        self.spawn("daemon", &args);
    }
    fn mocap(&mut self) {
        self.spawn(
            "mocap",
            &[
                "sim-mocap",
                "--config",
                "config/rig.toml",
                "--trajectory",
                "data/Vicon.c3d",
                "--marker",
                "Daphnee:WRIST",
            ],
        );
    }
    fn child(&mut self, name: &str) -> &mut Child {
        &mut self
            .children
            .iter_mut()
            .rev()
            .find(|(n, _)| n == name)
            .unwrap()
            .1
    }
    fn signal(&mut self, name: &str, sig: i32) {
        let id = self.child(name).id();
        // SAFETY: signalling our own child.
        unsafe { libc::kill(id as i32, sig) };
    }
    fn wait(&mut self, name: &str, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.child(name).try_wait() {
                return s.code();
            }
            if Instant::now() > deadline {
                let _ = self.child(name).kill();
                panic!(
                    "{name} did not exit within {timeout:?}; its log:\n{}",
                    std::fs::read_to_string(self.log(name)).unwrap_or_default()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    fn logs(&self) -> String {
        ["driver", "daemon", "mocap", "daemon2"]
            .iter()
            .map(|n| {
                format!(
                    "--- {n}\n{}",
                    std::fs::read_to_string(self.log(n)).unwrap_or_default()
                )
            })
            .collect()
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in self.children.iter_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Receives set-points and statuses for `dur`, checking every set-point against the limits.
fn watch(prefix: &str, dur: Duration, mut on_status: impl FnMut(&Status)) -> usize {
    let rig = load_rig(&root().join("config/rig.toml")).unwrap();
    let names = ServiceNames::new(prefix);
    let n = node("robcap-test-watch").unwrap();
    let sp = subscriber::<SetPointMsg>(&n, &names.setpoint, 1, Role::Peer).unwrap();
    let st = subscriber::<Status>(&n, &names.status, 1, Role::Peer).unwrap();
    let deadline = Instant::now() + dur;
    let mut prev: Option<SetPointMsg> = None;
    let mut count = 0;
    while Instant::now() < deadline {
        while let Ok(Some(s)) = sp.receive() {
            let s = *s;
            count += 1;
            for i in 0..6 {
                let l = &rig.chain.joints[i].limits;
                assert!(
                    s.positions_rad[i] >= l.min_rad && s.positions_rad[i] <= l.max_rad,
                    "joint {i} beyond its limits: {s:?}"
                );
                assert!(
                    s.velocities_rad_s[i].abs() <= l.vel_rad_s * (1.0 + 1e-9),
                    "joint {i} too fast: {s:?}"
                );
                assert!(
                    s.accelerations_rad_s2[i].abs() <= l.acc_rad_s2 * (1.0 + 1e-9),
                    "joint {i} accelerates too hard: {s:?}"
                );
                if let Some(p) = prev.filter(|p| p.sequence + 1 == s.sequence) {
                    let jerk = (s.accelerations_rad_s2[i] - p.accelerations_rad_s2[i]) / 0.004;
                    assert!(
                        jerk.abs() <= l.jerk_rad_s3 * (1.0 + 1e-6),
                        "joint {i} jerk {jerk}"
                    );
                }
            }
            prev = Some(s);
        }
        while let Ok(Some(s)) = st.receive() {
            on_status(&s);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    count
}

fn read_summary(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn the_three_processes_follow_within_limits_and_a_second_daemon_is_refused() {
    let mut p = Procs::new("loop");
    p.driver();
    p.daemon(true);
    std::thread::sleep(Duration::from_millis(700));
    // a second daemon on the same services must refuse, clearly
    p.spawn(
        "daemon2",
        &["daemon", "--config", "config/rig.toml", "--enable"],
    );
    let code = p.wait("daemon2", Duration::from_secs(10));
    assert_ne!(code, Some(0));
    let log2 = std::fs::read_to_string(p.log("daemon2")).unwrap();
    assert!(log2.contains("another daemon already drives"), "{log2}");
    p.mocap();
    let mut following = 0;
    let n = watch(&p.prefix.clone(), Duration::from_secs(4), |s| {
        following += (s.state == 1) as usize
    });
    assert!(n > 500, "only {n} set-points in 4 s\n{}", p.logs());
    assert!(
        following > 400,
        "following in only {following} statuses\n{}",
        p.logs()
    );
    assert_eq!(
        p.wait("mocap", Duration::from_secs(10)),
        Some(0),
        "{}",
        p.logs()
    );
    p.signal("daemon", libc::SIGINT);
    assert_eq!(
        p.wait("daemon", Duration::from_secs(30)),
        Some(0),
        "{}",
        p.logs()
    );
    p.signal("driver", libc::SIGINT);
    assert_eq!(
        p.wait("driver", Duration::from_secs(10)),
        Some(0),
        "{}",
        p.logs()
    );
    let s = read_summary(&p.dir.path().join("daemon.json"));
    assert!(s["markers_received"].as_u64().unwrap() > 500, "{s}");
    assert!(s["states_s"]["following"].as_f64().unwrap() > 4.0, "{s}");
    assert_eq!(s["ignored_messages"], 0);
    assert_eq!(s["log_records_dropped"], 0, "{s}");
    // The session log replays through the controller bit for bit, and exports to C3D.
    let log = p.dir.path().join("session.log");
    let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args([
            "replay",
            "--log",
            log.to_str().unwrap(),
            "--config",
            "config/rig.toml",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && text.contains("identical bit for bit"),
        "{text}"
    );
    let ticks: u64 = text
        .split(": ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert_eq!(ticks, s["ticks"].as_u64().unwrap(), "{text}");
    let c3d = p.dir.path().join("global.c3d");
    let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args([
            "export",
            log.to_str().unwrap(),
            "--out",
            c3d.to_str().unwrap(),
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (rec, _) = robcap::io::c3d::read_c3d(&c3d).unwrap();
    assert!(rec.n_frames() > 500, "{} frames", rec.n_frames());
    assert_eq!(rec.rate_hz, 100.0);
    // the exported marker is the subject's wrist in F: near where the recording was placed
    let rig = load_rig(&root().join("config/rig.toml")).unwrap();
    let target = rig.start_centre();
    let first = (0..rec.n_frames())
        .find_map(|f| rec.position(f, 0))
        .unwrap();
    assert!((first - target).norm() < 0.05, "{first} vs {target}");
}

#[test]
fn killed_peers_stop_or_hold_the_arm_and_it_follows_again_when_they_return() {
    let mut p = Procs::new("restart");
    p.driver();
    p.daemon(true);
    std::thread::sleep(Duration::from_millis(700));
    p.mocap();
    let prefix = p.prefix.clone();
    let mut states = Vec::new();
    watch(&prefix, Duration::from_millis(1200), |s| {
        states.push(s.state)
    });
    assert_eq!(states.last(), Some(&1), "not following\n{}", p.logs());
    // the Mocap dies: the daemon holds
    p.signal("mocap", libc::SIGKILL);
    p.wait("mocap", Duration::from_secs(5));
    states.clear();
    watch(&prefix, Duration::from_millis(800), |s| {
        states.push(s.state)
    });
    assert_eq!(
        states.last(),
        Some(&2),
        "not holding after the Mocap died: {:?}\n{}",
        &states[states.len().saturating_sub(5)..],
        p.logs()
    );
    // it comes back: following again, without a jump (checked by `watch`)
    p.mocap();
    states.clear();
    watch(&prefix, Duration::from_millis(1200), |s| {
        states.push(s.state)
    });
    assert_eq!(
        states.last(),
        Some(&1),
        "not following after the Mocap returned\n{}",
        p.logs()
    );
    // the driver dies: stale robot state, the daemon stops with a fault
    p.signal("driver", libc::SIGKILL);
    p.wait("driver", Duration::from_secs(5));
    states.clear();
    watch(&prefix, Duration::from_millis(1500), |s| {
        states.push(s.state)
    });
    assert_eq!(
        states.last(),
        Some(&4),
        "not faulted after the driver died\n{}",
        p.logs()
    );
    // the driver comes back; the operator acknowledges (disable, enable); following again
    p.driver();
    std::thread::sleep(Duration::from_millis(500));
    for cmd in ["disable", "enable"] {
        let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
            .args(["command", cmd, "--services", &prefix])
            .current_dir(root())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::thread::sleep(Duration::from_millis(200));
    }
    states.clear();
    watch(&prefix, Duration::from_millis(1500), |s| {
        states.push(s.state)
    });
    assert_eq!(
        states.last(),
        Some(&1),
        "not following after the driver returned and re-enable: {:?}\n{}",
        &states[states.len().saturating_sub(5)..],
        p.logs()
    );
    p.signal("daemon", libc::SIGINT);
    assert_eq!(
        p.wait("daemon", Duration::from_secs(30)),
        Some(0),
        "{}",
        p.logs()
    );
}

#[test]
fn bad_messages_are_ignored_or_stop_the_arm_safely() {
    let mut p = Procs::new("bad");
    p.driver();
    p.daemon(true);
    std::thread::sleep(Duration::from_millis(700));
    p.mocap();
    let prefix = p.prefix.clone();
    let mut states = Vec::new();
    watch(&prefix, Duration::from_millis(1000), |s| {
        states.push(s.state)
    });
    assert_eq!(states.last(), Some(&1), "{}", p.logs());
    let names = ServiceNames::new(&prefix);
    let n = node("robcap-test-bad").unwrap();
    let jp = publisher::<JointState>(&n, &names.joint_state, 2, Role::Peer).unwrap();
    let mp = publisher::<MarkerFrame>(&n, &names.markers, 2, Role::Peer).unwrap();
    // wrong schema, and a replayed (old) frame: ignored, still following
    let mut wrong = JointState::new(u64::MAX / 2, monotonic_ns(), [0.0; 6], [0.0; 6]);
    wrong.schema = 99;
    jp.send_copy(wrong).unwrap();
    let mut old = MarkerFrame::empty();
    old.sequence = 1;
    old.exposure_ns = 1; // long before the daemon started
    old.count = 1;
    old.valid[0] = 1;
    old.positions_m[0] = [50.0, 0.0, 0.0];
    mp.send_copy(old).unwrap();
    states.clear();
    watch(&prefix, Duration::from_millis(500), |s| {
        states.push(s.state)
    });
    assert_eq!(
        states.last(),
        Some(&1),
        "a wrong-schema or stale message disturbed the loop\n{}",
        p.logs()
    );
    // a NaN marker, and a count no message holds: refused at the IPC edge and counted as
    // ignored (audit M4); the loop goes on following the real Mocap
    let mut nan = MarkerFrame::empty();
    nan.sequence = u64::MAX / 2;
    nan.exposure_ns = monotonic_ns();
    nan.count = 1;
    nan.valid[0] = 1;
    nan.positions_m[0] = [f64::NAN, 0.0, 4.0];
    mp.send_copy(nan).unwrap();
    let mut wide = MarkerFrame::empty();
    wide.exposure_ns = monotonic_ns() + 1;
    wide.count = 17;
    wide.valid[0] = 1;
    wide.positions_m[0] = [0.0, 0.0, 4.0];
    mp.send_copy(wide).unwrap();
    states.clear();
    watch(&prefix, Duration::from_millis(1000), |s| {
        states.push(s.state)
    });
    assert!(
        states.iter().all(|s| *s == 1),
        "a refused frame disturbed the loop: {states:?}\n{}",
        p.logs()
    );
    // a NaN joint state is refused at the IPC edge too (stamped ahead, so that were it
    // accepted, no state of the real driver would supersede it); the loop goes on
    jp.send_copy(JointState::new(
        u64::MAX / 2,
        monotonic_ns() + 1_000_000_000,
        [f64::NAN; 6],
        [0.0; 6],
    ))
    .unwrap();
    states.clear();
    watch(&prefix, Duration::from_millis(1500), |s| {
        states.push(s.state)
    });
    assert!(
        states.iter().all(|s| *s == 1),
        "a NaN joint state disturbed the loop: {states:?}\n{}",
        p.logs()
    );
    p.signal("daemon", libc::SIGINT);
    assert_eq!(
        p.wait("daemon", Duration::from_secs(30)),
        Some(0),
        "{}",
        p.logs()
    );
    let s = read_summary(&p.dir.path().join("daemon.json"));
    assert!(s["ignored_messages"].as_u64().unwrap() >= 5, "{s}");
}

#[test]
fn message_layouts_match_docs_ipc_md() {
    // docs/ipc.md states every payload's size; a layout change must update the document
    // (and SCHEMA_VERSION with the type names).
    let doc = std::fs::read_to_string(root().join("docs/ipc.md")).unwrap();
    for (name, size) in [
        (
            "robcap::MarkerFrame::v1",
            std::mem::size_of::<MarkerFrame>(),
        ),
        ("robcap::JointState::v1", std::mem::size_of::<JointState>()),
        ("robcap::SetPoint::v1", std::mem::size_of::<SetPointMsg>()),
        ("robcap::Status::v1", std::mem::size_of::<Status>()),
        (
            "robcap::Command::v1",
            std::mem::size_of::<robcap::ipc::messages::Command>(),
        ),
        (
            "robcap::GlobalMarkers::v1",
            std::mem::size_of::<GlobalMarkers>(),
        ),
    ] {
        let line = doc
            .lines()
            .find(|l| l.starts_with("### ") && l.contains(&format!("`{name}`")))
            .unwrap_or_else(|| panic!("docs/ipc.md does not name {name}"));
        assert!(
            line.contains(&format!("{size} bytes")),
            "docs/ipc.md: {name} is {size} bytes, the document says: {line}"
        );
    }
    assert!(doc.contains(&format!("SCHEMA_VERSION = {SCHEMA_VERSION}")));
}

/// docs/examples/python_driver.py (iceoryx2 0.10 from PyPI) drives the daemon: it receives
/// set-points and its joint states let the daemon follow.
#[test]
#[ignore = "needs python3 with iceoryx2 0.10 (.ci/run installs it)"]
fn the_python_example_drives_the_daemon() {
    let have = Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        have,
        "python3 with iceoryx2 0.10 is needed (`.ci/run` installs them)"
    );
    let mut p = Procs::new("python");
    p.daemon(true);
    std::thread::sleep(Duration::from_millis(500));
    p.mocap();
    let out = Command::new("python3")
        .arg(root().join("docs/examples/python_driver.py"))
        .args([&p.prefix, "3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{text}\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        p.logs()
    );
    let n: usize = text
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert!(n > 500, "the Python driver received {n} set-points: {text}");
    assert!(
        text.contains("last state following"),
        "{text}\n{}",
        p.logs()
    );
    p.signal("daemon", libc::SIGINT);
    p.wait("daemon", Duration::from_secs(30));
}

/// The README's main command: the three processes from launch/sim.toml on the bundled
/// recording, and the figures a user wants.
#[test]
fn the_demo_runs_the_launch_file_and_reports() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["demo", "--out", out.path().to_str().unwrap()])
        .current_dir(root())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for line in [
        "frames played by the Mocap        580",
        "marker inside the nominal volume",
        "end-to-end latency",
        "centring error (true)",
    ] {
        assert!(
            text.contains(line),
            "the demo's report lacks {line:?}:\n{text}"
        );
    }
    for name in ["[driver]", "[daemon]", "[mocap ]"] {
        assert!(text.contains(name), "no log lines prefixed {name}:\n{text}");
    }
    for f in [
        "daemon_summary.json",
        "mocap_summary.json",
        "mocap_truth.csv",
        "demo_marker_path.png",
    ] {
        assert!(out.path().join(f).exists(), "{f} missing");
    }
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.path().join("mocap_summary.json")).unwrap(),
    )
    .unwrap();
    assert!(m["in_nominal_fraction"].as_f64().unwrap() > 0.95, "{m}");
}

#[test]
fn sigterm_json_logs_and_realtime_options_are_reported() {
    let mut p = Procs::new("rt");
    p.driver();
    let log = std::fs::File::create(p.log("daemon")).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args([
            "--log-format",
            "json",
            "daemon",
            "--config",
            "config/rig.toml",
            "--enable",
            "--cpu",
            "0",
            "--fifo",
            "10",
            "--lock-memory",
            "--services",
            &p.prefix,
        ])
        .current_dir(root())
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    p.children.push(("daemon".into(), child));
    std::thread::sleep(Duration::from_millis(1200));
    p.signal("daemon", libc::SIGTERM);
    assert_eq!(
        p.wait("daemon", Duration::from_secs(30)),
        Some(0),
        "{}",
        p.logs()
    );
    let text = std::fs::read_to_string(p.log("daemon")).unwrap();
    let json: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert!(json.len() >= 3, "expected JSON log lines:\n{text}");
    let all = json.iter().map(|v| v.to_string()).collect::<String>();
    // each option either took effect or its refusal was reported with the OS's reason
    for (ok, refused) in [
        ("pinned to CPU", "pinning to CPU 0 refused"),
        ("running SCHED_FIFO", "SCHED_FIFO priority 10 refused"),
        ("memory locked", "locking memory refused"),
    ] {
        assert!(
            all.contains(ok) || all.contains(refused),
            "neither {ok:?} nor {refused:?} in:\n{text}"
        );
    }
    assert!(all.contains("arm at rest"), "{text}");
    p.signal("driver", libc::SIGINT);
    p.wait("driver", Duration::from_secs(10));
}
