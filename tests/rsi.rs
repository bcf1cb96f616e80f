//! The loop over KUKA RSI as real processes: `sim-rsi` (a simulated KR C4 on loopback),
//! `rsi-driver`, the daemon and the Mocap — the faults of a real cell, each a test: the
//! daemon killed, restarted and paused, the driver killed, hostile datagrams, a controller
//! that starts elsewhere. Each test has its own UDP port and service prefix.

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use robcap::ipc::messages::*;

/// One test at a time: they start four processes each on a 2-core machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

mod common;
use common::procs::Procs;

struct Cell {
    p: Procs,
    port: u16,
    rsi: PathBuf,
}

impl std::ops::Deref for Cell {
    type Target = Procs;
    fn deref(&self) -> &Procs {
        &self.p
    }
}

impl std::ops::DerefMut for Cell {
    fn deref_mut(&mut self) -> &mut Procs {
        &mut self.p
    }
}

impl Cell {
    fn new(test: &str, port_offset: u16) -> Self {
        Self::with_deadline(test, port_offset, 1.0)
    }
    /// A cell whose driver answers by `deadline_ms` after each packet at the latest.
    fn with_deadline(test: &str, port_offset: u16, deadline_ms: f64) -> Self {
        let p = Procs::new(
            &SERIAL,
            format!("robcap-rsitest-{}-{test}", std::process::id()),
            false,
        );
        let port = 40000 + (std::process::id() % 1000) as u16 * 10 + port_offset;
        let text = std::fs::read_to_string(root().join("config/rsi.toml")).unwrap();
        let rsi = p.dir.path().join("rsi.toml");
        let shipped = "reply_deadline_ms = 1.0";
        assert!(text.contains(shipped));
        std::fs::write(
            &rsi,
            text.replace("127.0.0.1:49152", &format!("127.0.0.1:{port}"))
                .replace(shipped, &format!("reply_deadline_ms = {deadline_ms}")),
        )
        .unwrap();
        Self { p, port, rsi }
    }
    fn driver(&mut self) {
        let (rsi, summary) = (
            self.rsi.to_str().unwrap().to_string(),
            self.path("driver.json"),
        );
        let p = self.prefix.clone();
        self.spawn(
            "driver",
            &[
                "rsi-driver",
                "--config",
                &rsi,
                "--services",
                &p,
                "--summary",
                &summary,
            ],
        );
    }
    fn controller(&mut self, extra: &[&str]) {
        let (rsi, summary) = (
            self.rsi.to_str().unwrap().to_string(),
            self.path("kr-c4.json"),
        );
        let mut args = vec!["sim-rsi", "--config", &rsi, "--summary", &summary];
        args.extend_from_slice(extra);
        self.spawn("kr-c4", &args);
    }
    fn daemon(&mut self, enable: bool) {
        self.daemon_polling(enable, true);
    }
    fn daemon_polling(&mut self, enable: bool, busy_poll: bool) {
        let p = self.prefix.clone();
        let mut args = vec!["daemon", "--services", &p];
        if busy_poll {
            args.push("--busy-poll");
        }
        if enable {
            args.push("--enable");
        }
        self.spawn("daemon", &args);
    }
    /// The daemon, busy-polling and enabled, with `follow` settings and its summary in
    /// `daemon.json`.
    fn daemon_following_with(&mut self, follow: &str) {
        let (p, summary) = (self.prefix.clone(), self.path("daemon.json"));
        let args = [
            "daemon",
            "--services",
            &p,
            "--busy-poll",
            "--enable",
            "--follow",
            follow,
            "--summary",
            &summary,
        ];
        self.spawn("daemon", &args);
    }
    fn mocap(&mut self) {
        let p = self.prefix.clone();
        self.spawn(
            "mocap",
            &[
                "sim-mocap",
                "--services",
                &p,
                "--trajectory",
                "data/Vicon.c3d",
                "--marker",
                "Daphnee:WRIST",
            ],
        );
    }
    /// The whole loop — driver, controller, daemon enabled, Mocap — until it follows.
    fn following(&mut self) {
        self.following_with(&[]);
    }
    /// [`Cell::following`], the simulated KR C4 given `controller` arguments.
    fn following_with(&mut self, controller: &[&str]) {
        self.driver();
        self.controller(controller);
        self.daemon(true);
        self.mocap();
        status(self, "following", |s| s.state == 1);
    }
    fn summary(&self, name: &str) -> serde_json::Value {
        self.json(name)
    }
    /// Stops the controller (RSI off), then the driver, and returns the controller's view.
    fn finish(&mut self) -> serde_json::Value {
        self.signal("kr-c4", libc::SIGINT);
        self.exits_with("kr-c4", 0, Duration::from_secs(10));
        self.signal("driver", libc::SIGINT);
        self.exits_with("driver", 0, Duration::from_secs(10));
        self.summary("kr-c4.json")
    }
}

fn status(cell: &Cell, what: &str, cond: impl FnMut(&Status) -> bool) -> Status {
    let s = ServiceNames::new(&cell.prefix).status;
    cell.wait_for(&s, 1, Duration::from_secs(20), what, cond)
}

fn driver_status(cell: &Cell, what: &str, cond: impl FnMut(&DriverStatus) -> bool) -> DriverStatus {
    let s = ServiceNames::new(&cell.prefix).driver_status;
    cell.wait_for(&s, 2, Duration::from_secs(20), what, cond)
}

/// Waits for `n` more replies carrying the daemon's set-point.
fn replies_with_setpoints(cell: &Cell, n: u32) {
    let mut seen = 0;
    driver_status(
        cell,
        &format!("{n} replies with the daemon's set-point"),
        move |d| {
            seen += (d.hold == 0) as u32;
            seen > n
        },
    );
}

/// Stops the Mocap and the daemon (which brings the arm to rest), then RSI and the driver,
/// and checks the controller's view.
fn end(cell: &mut Cell) {
    cell.signal("mocap", libc::SIGINT);
    cell.signal("daemon", libc::SIGINT);
    cell.exits_with("daemon", 0, Duration::from_secs(30));
    smooth(&cell.finish());
}

/// The controller saw no AK step beyond one cycle at the speed limit, between cycles
/// answered in time or across late ones, no joint limit reached, and never stopped. (How
/// many replies come late is this machine's timing, not behaviour: reported, measured by
/// `demo --rsi`, never asserted; what the driver sends after one is its behaviour.)
fn smooth(c: &serde_json::Value) {
    no_ak_jump(c);
    assert_eq!(c["position_limit_cycles"], 0, "{c}");
    assert!(c["stopped"].is_null(), "{c}");
}

/// No AK the controller took moved an axis further than one cycle at its speed limit from
/// the one before, between cycles answered in time or across late ones.
fn no_ak_jump(c: &serde_json::Value) {
    for k in [
        "largest_ak_step_of_limit",
        "largest_ak_step_after_late_of_limit",
    ] {
        assert!(c[k].as_f64().unwrap() <= 1.0 + 1e-6, "{k}: {c}");
    }
}

/// The README's demo over RSI: the whole recording followed, no AK jump, the joint limits
/// held, and the reply time reported.
#[test]
fn the_demo_over_rsi_follows_without_jumps() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let demo = common::Demo::run(&["--rsi"]);
    let text = &demo.stdout;
    assert!(text.contains("RSI reply time (with set-point)"), "{text}");
    smooth(&demo.json("sim_rsi_summary.json"));
    common::followed_for(&demo.json("daemon_summary.json"), 4.0);
    no_jump_answered(&demo.json("rsi_driver_summary.json"));
}

/// The driver never held a set-point for being a jump from the last AK sent: the daemon
/// plans on from the set-point each joint state names. Holds for a reply the controller may
/// have dropped come only after one: a reply sent late or one the controller's `Delay`
/// counted (how many there are is this machine's timing; CI once saw 4 late replies and a
/// doubt hold in the demo, counted as a jump before they were told apart).
fn no_jump_answered(r: &serde_json::Value) {
    assert_eq!(r["holds_jump"], 0, "{r}");
    let n = |k: &str| r[k].as_u64().unwrap_or_else(|| panic!("{k}: {r}"));
    assert!(
        n("holds_doubt") <= n("late_replies") + n("controller_delay_max"),
        "{r}"
    );
}

/// A process stopped for 1 ms every 10 ms until this is dropped (also when a test fails
/// while it runs, so that no signal outlives the process and reaches another with its pid).
struct Pauses {
    on: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Pauses {
    fn of(pid: libc::pid_t) -> Self {
        let on = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
        let running = on.clone();
        let thread = std::thread::spawn(move || {
            while running.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(9));
                // SAFETY: signals to the test's own child, alive while `Pauses` is
                unsafe { libc::kill(pid, libc::SIGSTOP) };
                std::thread::sleep(Duration::from_millis(1));
                unsafe { libc::kill(pid, libc::SIGCONT) };
            }
        });
        Self {
            on,
            thread: Some(thread),
        }
    }
}

impl Drop for Pauses {
    fn drop(&mut self) {
        self.on.store(false, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Replies made late on purpose: the driver's deadline at its shortest (0.1 ms), a daemon
/// that sleeps between ticks instead of spinning, and stopped for 1 ms every 10 ms, so that
/// a share of the set-points come too late and the driver holds the arm on those cycles.
/// (Without the pauses a fast quiet host made as few as 4 of 600 late, and the case did not
/// happen.) Each joint state tells the daemon
/// which set-point the arm still follows, and the daemon plans on from it: no set-point
/// after a hold moves the arm further than a cycle at the speed limit (a jump, which the
/// driver would hold too), and the daemon never stops on tracking error.
#[test]
fn late_replies_are_held_without_jumps_or_a_tracking_stop() {
    let mut cell = Cell::with_deadline("late", 4, 0.1);
    cell.driver();
    cell.controller(&[]);
    cell.daemon_polling(true, false);
    cell.mocap();
    status(&cell, "following", |s| s.state == 1);
    let pauses = Pauses::of(cell.child("daemon").id() as libc::pid_t);
    let start = driver_status(&cell, "a reply while following", |_| true);
    let d = driver_status(&cell, "600 cycles of following", |d| {
        d.sequence > start.sequence + 600
    });
    drop(pauses);
    eprintln!(
        "held {} of {} cycles",
        d.holds - start.holds,
        d.sequence - start.sequence
    );
    let s = status(&cell, "the daemon's state", |_| true);
    // A host that stalls the driver past `robot_timeout_s` (50 ms) makes the daemon stop for
    // a stale robot state, as it must (see `common::followed_for`); never for tracking error.
    let stalled = s.stop_reason == 2 && s.robot_gap_max_ns > 50_000_000;
    if stalled {
        eprintln!(
            "this host stalled the driver {} ms: the daemon stopped for a stale robot state, as it must",
            s.robot_gap_max_ns / 1_000_000
        );
    } else {
        assert_eq!((s.state, s.stop_reason), (1, 0), "still following: {s:?}");
    }
    assert!(
        d.holds >= start.holds + 5,
        "the case must hold on late set-points while following: {} of {} cycles",
        d.holds - start.holds,
        d.sequence - start.sequence
    );
    end(&mut cell);
    no_jump_answered(&cell.summary("driver.json"));
}

/// The driver killed while following and started again, the KRL program still running: the
/// session's start angles, the reference of every absolute AK, died with the first driver.
/// The new one answers nothing and says why (exit 1); RSI holds the correction in effect
/// and its timeout stops the arm. (Before, it took the arm's axes as the start angles, and
/// its first hold, AK = 0, sent the arm back to where the session began: 105 cycles' travel
/// at the speed limit in one cycle.)
#[test]
fn a_driver_restarted_inside_a_running_session_answers_nothing_and_says_why() {
    let mut cell = Cell::new("rejoin", 5);
    // a timeout long enough for the restart
    cell.following_with(&["--timeout", "1000"]);
    replies_with_setpoints(&cell, 50);
    cell.signal("driver", libc::SIGKILL);
    cell.wait("driver", Duration::from_secs(5));
    cell.driver();
    cell.exits_with("driver", 1, Duration::from_secs(20));
    let log = std::fs::read_to_string(cell.path("driver.log")).unwrap();
    assert!(
        log.contains("was answered before this driver started"),
        "{log}"
    );
    assert_eq!(cell.wait("kr-c4", Duration::from_secs(20)), Some(1));
    let c = cell.summary("kr-c4.json");
    assert_eq!(c["stopped"], "timeout", "{c}");
    no_ak_jump(&c);
    cell.signal("mocap", libc::SIGINT);
    cell.signal("daemon", libc::SIGINT);
    cell.wait("daemon", Duration::from_secs(30));
}

/// The relative mode: a driver killed while following and started again rejoins the
/// running session (each AK is a step, no start angles needed). RSI held the arm where the
/// last reply left it; the daemon's plan ran on through the silence. The new driver has
/// passed none of the daemon's set-points on and says so (0), and the daemon plans on from
/// its standing arm: the new driver holds nothing as a jump (before, it held every set-point
/// of the plan run ahead as one: 381 to 387 cycles in three runs here), no AK jumps, and
/// the daemon follows on. (`sans_io`'s `a_driver_restarted_while_following_…` has the
/// stale-state stop under way instead.)
#[test]
fn a_relative_mode_driver_restarted_while_following_rejoins_without_a_jump() {
    let mut cell = Cell::new("relative", 0);
    let text = std::fs::read_to_string(&cell.rsi).unwrap();
    let absolute = "correction = \"absolute\"";
    assert!(text.contains(absolute));
    std::fs::write(
        &cell.rsi,
        text.replace(absolute, "correction = \"relative\""),
    )
    .unwrap();
    // robot timeouts (RSI's, the daemon's) long enough for the restart: the daemon follows
    // on through it, its plan in motion when the new driver comes. The arm with a servo lag
    // of 1 ms stands as soon as RSI holds it; with the default 30 ms it settles on for some
    // cycles after the new driver's first packet, and the new driver holds the set-points
    // planned on meanwhile as jumps (12 to 14 cycles in three runs here; 381 to 387 before the
    // daemon planned on from the new driver's arm).
    let follow = cell.path("follow.toml");
    std::fs::write(&follow, "robot_timeout_s = 1.0\n").unwrap();
    cell.driver();
    cell.controller(&["--timeout", "1000", "--servo-lag-ms", "1"]);
    cell.daemon_following_with(&follow);
    cell.mocap();
    status(&cell, "following", |s| s.state == 1);
    replies_with_setpoints(&cell, 150);
    cell.signal("driver", libc::SIGKILL);
    cell.wait("driver", Duration::from_secs(5));
    cell.driver();
    replies_with_setpoints(&cell, 200);
    let s = status(&cell, "a status", |_| true);
    end(&mut cell);
    let r = cell.summary("driver.json");
    no_jump_answered(&r);
    assert_eq!((s.state, s.stop_reason), (1, 0), "still following: {s:?}");
}

/// The daemon killed mid-run: the driver holds (no jump, the controller never stops);
/// restarted without --enable it sends the standing arm, and follows again only after the
/// operator's enable, from where the arm stands.
#[test]
fn a_killed_then_restarted_daemon_holds_then_resumes_after_enable() {
    let mut cell = Cell::new("restart", 1);
    cell.following();
    replies_with_setpoints(&cell, 50);
    cell.signal("daemon", libc::SIGKILL);
    cell.wait("daemon", Duration::from_secs(5));
    let held = driver_status(&cell, "a hold without set-point", |d| d.hold == 1);
    driver_status(&cell, "100 more held replies", |d| {
        d.holds > held.holds + 100
    });
    cell.daemon(false);
    let idle = status(&cell, "the restarted daemon idle", |s| {
        s.joint_stamp_ns != 0
    });
    assert_eq!(idle.state, 0, "it must not follow before enable: {idle:?}");
    driver_status(&cell, "the standing arm sent", |d| d.hold == 0);
    let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["command", "enable", "--services", &cell.prefix])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    status(&cell, "following after enable", |s| s.state == 1);
    end(&mut cell);
}

/// A 50 ms freeze of the daemon process: the driver holds through it, then the daemon's
/// set-points resume within one cycle at the speed limit of the last one sent.
#[test]
fn a_paused_daemon_is_held_through_and_resumes_smoothly() {
    let mut cell = Cell::new("pause", 2);
    cell.following();
    let before = driver_status(&cell, "a reply", |_| true);
    cell.signal("daemon", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(50)); // the freeze under test
    cell.signal("daemon", libc::SIGCONT);
    driver_status(&cell, "holds during the pause", |d| d.holds > before.holds);
    driver_status(&cell, "the daemon's set-points again", |d| d.hold == 0);
    status(&cell, "following after the pause", |s| s.state == 1);
    end(&mut cell);
}

/// A 0.3 s freeze of the driver process while following (75 cycles of RSI's 250 here):
/// the controller's packets queue up, and the daemon's plan runs on without joint states.
/// Woken, the driver answers the newest packet only (the others' replies would come after
/// their cycle and be dropped), and no AK moves an axis further than one cycle at its speed
/// limit from the last AK the controller took. (Before, it answered the queue one by one as
/// if each reply were taken: in one run of seven here the first AK the controller took after
/// the freeze carried 3.1 cycles' travel.)
#[test]
fn a_paused_driver_answers_the_newest_packet_and_never_jumps() {
    let mut cell = Cell::new("drvpause", 6);
    // a timeout well beyond the freeze: this test is about the AK, not RSI's patience
    cell.following_with(&["--timeout", "250"]);
    replies_with_setpoints(&cell, 50);
    cell.signal("driver", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300)); // the freeze under test
    cell.signal("driver", libc::SIGCONT);
    let after = driver_status(&cell, "replies after the freeze", |d| {
        d.controller_delay > 0
    });
    driver_status(&cell, "100 more replies", |d| {
        d.sequence > after.sequence + 100
    });
    end(&mut cell);
    let d = cell.summary("driver.json");
    assert!(d["unanswered"].as_u64().unwrap() > 0, "{d}");
}

/// The driver paused for a few cycles, shorter than the daemon's robot timeout, again and
/// again while following: the daemon's timer ticks on through each silence with set-points
/// that answer no state, and the driver's next state names the last one it passed on. The
/// daemon plans on from there, so it goes on following and no AK jumps. (Before, it planned
/// on from its timer's set-points: the driver held every later one as a jump and the daemon
/// stopped on the tracking error — `demo --rsi` on a noisy host, 4 runs in 4.)
#[test]
fn a_driver_paused_shorter_than_the_robot_timeout_is_followed_on() {
    let mut cell = Cell::new("drvshort", 7);
    // a robot timeout well beyond the pauses: this test is about what follows a silence,
    // not about a host that stretches one past the timeout
    let follow = cell.path("follow.toml");
    std::fs::write(&follow, "robot_timeout_s = 0.3\n").unwrap();
    cell.driver();
    cell.controller(&["--timeout", "250"]);
    cell.daemon_following_with(&follow);
    cell.mocap();
    status(&cell, "following", |s| s.state == 1);
    for _ in 0..6 {
        replies_with_setpoints(&cell, 25);
        cell.signal("driver", libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(30)); // the pause under test
        cell.signal("driver", libc::SIGCONT);
    }
    replies_with_setpoints(&cell, 25);
    let s = status(&cell, "a status", |_| true);
    assert_eq!(
        (s.state, s.stop_reason),
        (1, 0),
        "still following\n{}",
        cell.logs()
    );
    end(&mut cell);
    let d = cell.summary("daemon.json");
    assert!(d["driver_held_ticks"].as_u64().unwrap() > 0, "{d}");
}

/// A flood of foreign datagrams at the driver's port while following (in one run here 97 152
/// sent, 54 580 read, the rest dropped by the full socket buffer): each is
/// refused and counted, the daemon's set-points go on reaching the arm during the flood, and
/// no AK jumps. (The cap on the datagrams read behind one packet, `MAX_QUEUED`, is not what
/// this shows: on this 2-core host the driver read the socket empty often enough without it.)
#[test]
fn a_flood_of_foreign_datagrams_does_not_keep_the_driver_from_replying() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let mut cell = Cell::new("flood", 8);
    cell.following_with(&["--timeout", "250"]);
    replies_with_setpoints(&cell, 25);
    let stop = Arc::new(AtomicBool::new(false));
    let to = format!("127.0.0.1:{}", cell.port);
    let flood = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let foreign = UdpSocket::bind("127.0.0.2:0").unwrap();
            let packet = b"<Rob TYPE=\"KUKA\"><AIPos A1=\"0\" A2=\"-90\" A3=\"90\" A4=\"0\" A5=\"0\" A6=\"0\"/><IPOC>1</IPOC></Rob>";
            let end = std::time::Instant::now() + Duration::from_secs(4);
            foreign.connect(&to).unwrap();
            // 64 datagrams a system call (sendmmsg): faster than a reader taking them one
            // at a time, so the socket never runs dry while the flood lasts
            let mut iov = libc::iovec {
                iov_base: packet.as_ptr() as *mut libc::c_void,
                iov_len: packet.len(),
            };
            let mut msgs: Vec<libc::mmsghdr> = (0..64)
                .map(|_| {
                    let mut m: libc::mmsghdr = unsafe { std::mem::zeroed() };
                    m.msg_hdr.msg_iov = &mut iov;
                    m.msg_hdr.msg_iovlen = 1;
                    m
                })
                .collect();
            let fd = std::os::fd::AsRawFd::as_raw_fd(&foreign);
            let mut sent = 0u64;
            while !stop.load(Ordering::Relaxed) {
                if std::time::Instant::now() > end {
                    return (sent, false);
                }
                let n = unsafe { libc::sendmmsg(fd, msgs.as_mut_ptr(), 64, 0) };
                sent += n.max(0) as u64;
            }
            (sent, true)
        })
    };
    // the flood under test: 100 replies carrying the daemon's set-point while it lasts
    replies_with_setpoints(&cell, 100);
    stop.store(true, Ordering::Relaxed);
    let (sent, stopped) = flood.join().unwrap();
    assert!(
        stopped,
        "no 100 replies with the daemon's set-point in 4 s of flood ({sent} datagrams)\n{}",
        cell.logs()
    );
    end(&mut cell);
    let d = cell.summary("driver.json");
    assert!(d["foreign"].as_u64().unwrap() > 1000, "{sent} sent: {d}");
}

/// The KRL program run anew under a running driver: the controller stops (RSI off) and a
/// new session starts, its clock (IPOC) on from where it was, with the arm back at the
/// start pose. The driver answers none of the new session's packets and exits 1 saying why:
/// the new session takes no AK. (Before, the driver went on from the first session: its
/// hold sent the first session's whole correction, an AK step of many cycles at the speed
/// limit from the new session's zero.)
#[test]
fn a_new_rsi_session_under_a_running_driver_is_not_answered() {
    let mut cell = Cell::new("newsession", 9);
    cell.following_with(&["--timeout", "250"]);
    // long enough for the arm to carry a correction of many cycles' travel
    replies_with_setpoints(&cell, 600);
    cell.signal("kr-c4", libc::SIGINT);
    cell.exits_with("kr-c4", 0, Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(200));
    cell.controller(&["--timeout", "50"]);
    cell.exits_with("driver", 1, Duration::from_secs(20));
    let log = std::fs::read_to_string(cell.path("driver.log")).unwrap();
    assert!(log.contains("RSI was switched off and on again"), "{log}");
    // (sim-rsi counts late replies only once a first reply came; a KR C4's timeout would
    // stop this session)
    std::thread::sleep(Duration::from_millis(200));
    cell.signal("kr-c4", libc::SIGINT);
    cell.exits_with("kr-c4", 0, Duration::from_secs(10));
    let c = cell.summary("kr-c4.json");
    assert_eq!(c["replies"], 0, "no AK taken in the new session: {c}");
    assert!(c["cycles"].as_u64().unwrap() > 25, "{c}");
    cell.signal("mocap", libc::SIGINT);
    cell.signal("daemon", libc::SIGINT);
    cell.wait("daemon", Duration::from_secs(30));
}

/// The driver killed: the controller gets no replies and stops after its timeout, like a
/// KR C4 (an error exit, saying so).
#[test]
fn a_killed_driver_makes_the_controller_time_out_and_stop() {
    let mut cell = Cell::new("nodriver", 3);
    cell.driver();
    cell.controller(&["--timeout", "25"]);
    cell.daemon(false);
    driver_status(&cell, "RSI running", |d| d.sequence > 10);
    cell.signal("driver", libc::SIGKILL);
    cell.wait("driver", Duration::from_secs(5));
    let code = cell.wait("kr-c4", Duration::from_secs(5));
    assert_eq!(code, Some(1), "{}", cell.logs());
    let log = std::fs::read_to_string(cell.path("kr-c4.log")).unwrap();
    assert!(log.contains("RSI stopped the arm"), "{log}");
    let c = cell.summary("kr-c4.json");
    assert_eq!(c["stopped"], "timeout", "{c}");
    assert_eq!(c["largest_late_run"], 25, "{c}");
}

/// Datagrams from another address, truncated or non-numeric XML, an oversized datagram, an
/// IPOC going backwards: each refused and counted, none disturbs the controller's cycle.
#[test]
fn hostile_datagrams_are_refused_and_counted() {
    let mut cell = Cell::new("hostile", 4);
    cell.driver();
    cell.controller(&[]);
    cell.daemon(true);
    status(&cell, "the daemon answering", |s| s.joint_stamp_ns != 0);
    let to = format!("127.0.0.1:{}", cell.port);
    let foreign = UdpSocket::bind("127.0.0.2:0").unwrap();
    let local = UdpSocket::bind("127.0.0.1:0").unwrap();
    let good = "<Rob TYPE=\"KUKA\"><AIPos A1=\"0\" A2=\"-90\" A3=\"90\" A4=\"0\" A5=\"0\" A6=\"0\"/><IPOC>5</IPOC></Rob>";
    foreign.send_to(good.as_bytes(), &to).unwrap();
    for bad in [
        b"<Rob TYPE=\"KUKA\"><AIPos A1=\"0\" A2=".to_vec(),
        good.replace("A3=\"90\"", "A3=\"ninety\"").into_bytes(),
        vec![b'<'; 10_000],
        b"\x00\x01\x02".to_vec(),
        good.as_bytes().to_vec(), // IPOC 5: long behind the controller's
    ] {
        local.send_to(&bad, &to).unwrap();
    }
    driver_status(&cell, "every datagram counted", |d| {
        d.foreign >= 1 && d.malformed >= 4 && d.ipoc_backwards >= 1
    });
    cell.signal("daemon", libc::SIGINT);
    cell.exits_with("daemon", 0, Duration::from_secs(30));
    smooth(&cell.finish());
    let s = cell.summary("driver.json");
    assert_eq!(s["foreign"], 1, "{s}");
    let log = std::fs::read_to_string(cell.path("driver.log")).unwrap();
    for needle in [
        "not the configured controller",
        "malformed packet",
        "IPOC does not move on",
    ] {
        assert!(log.contains(needle), "{needle:?} not logged:\n{log}");
    }
}

/// A controller that starts away from the rig file's start pose: the first set-point is
/// where it stands, and nothing jumps.
#[test]
fn a_controller_starting_elsewhere_is_followed_from_where_it_stands() {
    let mut cell = Cell::new("elsewhere", 5);
    let start = [20.0, -80.0, 85.0, 5.0, 10.0, -5.0];
    let arg = start.map(|d: f64| d.to_string()).join(",");
    cell.driver();
    cell.controller(&["--start-joints-deg", &arg]);
    cell.daemon(true);
    cell.mocap();
    let names = ServiceNames::new(&cell.prefix);
    let first = cell.wait_for::<SetPointMsg>(
        &names.setpoint,
        1,
        Duration::from_secs(20),
        "a set-point",
        |_| true,
    );
    for (i, deg) in start.iter().enumerate() {
        let want = deg.to_radians();
        // the arm stands at `start`: the first set-point is within a cycle at the limit of it
        assert!(
            (first.positions_rad[i] - want).abs() < 0.01,
            "A{}: {} rad, the arm stands at {want}: {first:?}",
            i + 1,
            first.positions_rad[i]
        );
    }
    driver_status(&cell, "200 replies", |d| d.sequence > 200);
    cell.signal("mocap", libc::SIGINT);
    cell.signal("daemon", libc::SIGINT);
    cell.exits_with("daemon", 0, Duration::from_secs(30));
    smooth(&cell.finish());
    let d = cell.summary("driver.json");
    let s = d["start_deg"].as_array().unwrap();
    for i in 0..6 {
        assert!((s[i].as_f64().unwrap() - start[i]).abs() < 1e-5, "{d}");
    }
}
