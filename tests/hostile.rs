//! Regression tests for the hostile-input audit (`shared/reports/hostile-input-audit-2026-12.txt`):
//! each test names the audit's ID. Every case must end in a clear error or the right result:
//! no panic, no hang, no file outside `--out`, no partial file under a final name.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::robcap;

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A command that must fail cleanly: exit code 1 (not a panic's 101), a message containing
/// `needle`.
fn refused(args: &[&str], needle: &str) -> String {
    let o = robcap(args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {t}");
    assert!(!t.contains("panicked"), "{args:?}: {t}");
    assert!(t.contains(needle), "{args:?}: expected {needle:?} in: {t}");
    t
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Files under `dir` (recursively), relative.
fn tree(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

fn small_dataset(dir: &Path) -> PathBuf {
    let ds = dir.join("ds");
    let o = robcap(&["simulate-dataset", "--out", s(&ds), "--acquisitions", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    ds
}

#[test]
fn h1_acquisition_names_cannot_escape_out() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    let spec = std::fs::read_to_string(ds.join("dataset.toml")).unwrap();
    for bad in ["../../escaped", "/abs/escaped", "a/b", "", ".."] {
        assert!(spec.contains("name = \"trial001\""));
        let t = spec.replacen("name = \"trial001\"", &format!("name = {bad:?}"), 1);
        std::fs::write(ds.join("dataset.toml"), &t).unwrap();
        let out = dir.path().join("out");
        refused(
            &["evaluate", "--dataset", s(&ds), "--out", s(&out)],
            "acquisition name",
        );
        assert!(!dir.path().join("escaped.c3d").exists());
        assert!(!out.exists() || tree(&out).is_empty(), "{:?}", tree(&out));
    }
}

#[test]
fn m5_m7_outputs_never_follow_a_planted_link_and_leave_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let victim = dir.path().join("victim.txt");
    std::fs::write(&victim, "keep me").unwrap();
    // links at the final names and at the old temporary names
    for name in [
        "report.json.partial",
        "fig3_overlay.svg",
        "fig4_nc_sweep.svg.partial",
    ] {
        std::os::unix::fs::symlink(&victim, out.join(name)).unwrap();
    }
    let o = robcap(&["evaluate", "--dataset", s(&ds), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep me");
    // the final-name link was replaced by the real plot, not written through
    assert!(!out.join("fig3_overlay.svg").is_symlink());
    assert!(std::fs::read_to_string(out.join("fig3_overlay.svg"))
        .unwrap()
        .contains("<svg"));
    // no temporary file of ours is left
    let left: Vec<_> = tree(&out)
        .into_iter()
        .filter(|p| {
            p.to_string_lossy().contains(".partial")
                && !p.to_string_lossy().ends_with(".json.partial")
                && !p.to_string_lossy().ends_with(".svg.partial")
        })
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn m7_a_failed_write_leaves_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("sub").join("x.json");
    // the target is a folder: the rename fails after the temporary file was written
    std::fs::create_dir_all(&target).unwrap();
    std::fs::write(target.join("inside"), "").unwrap();
    assert!(robcap::io::write_atomically(&target, b"{}").is_err());
    let names: Vec<_> = std::fs::read_dir(dir.path().join("sub"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["x.json"], "{names:?}");
}

fn launch_file(dir: &Path, body: &str) -> PathBuf {
    let p = dir.join("l.toml");
    std::fs::write(&p, body).unwrap();
    p
}

#[test]
fn m13_ctrl_c_during_the_start_starts_nothing_more() {
    let dir = tempfile::tempdir().unwrap();
    let marker = dir.path().join("started");
    let f = launch_file(
        dir.path(),
        &format!(
            r#"
[[process]]
name = "p1"
program = "sleep"
args = ["30"]
delay_ms = 3000
[[process]]
name = "p2"
program = "touch"
args = ["{}"]
"#,
            marker.display()
        ),
    );
    let start = Instant::now();
    let mut c = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["launch", s(&f)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: signalling our own child
    unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGINT) };
    let status = c.wait().unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(3),
        "{:?}",
        start.elapsed()
    );
    assert!(!marker.exists(), "p2 was started after Ctrl-C");
    // p1 died of the SIGINT that stopped it: a clean stop
    assert_eq!(status.code(), Some(0));
}

#[test]
fn m13_the_exit_code_reflects_every_process() {
    let dir = tempfile::tempdir().unwrap();
    // b exits 0 at once; a fails (exit 3) while being stopped
    let f = launch_file(
        dir.path(),
        r#"
[[process]]
name = "a"
program = "sh"
args = ["-c", "trap 'exit 3' INT; sleep 30 & wait"]
delay_ms = 300
[[process]]
name = "b"
program = "true"
args = []
"#,
    );
    refused(&["launch", s(&f)], "a failed: exit code 3");
    // a missing program: the running ones are stopped, the message names it
    let f = launch_file(
        dir.path(),
        r#"
[[process]]
name = "a"
program = "sleep"
args = ["30"]
[[process]]
name = "ghost"
program = "/nonexistent/program"
args = []
"#,
    );
    let start = Instant::now();
    refused(
        &["launch", s(&f)],
        "process ghost: cannot start /nonexistent/program",
    );
    assert!(start.elapsed() < Duration::from_secs(10));
}

mod logs {
    use super::*;
    use robcap::control::{FollowConfig, RobotState, SetPoint};
    use robcap::ipc::messages::MAX_MARKERS;
    use robcap::ipc::session::{read, Header, MarkersLog, Record, SessionLog, TickLog};

    pub fn header() -> Header {
        Header {
            schema: robcap::ipc::messages::SCHEMA_VERSION,
            follow: FollowConfig::default(),
            cycle_s: 0.004,
            rig: "config/rig.toml".into(),
            rate_hz: 100.0,
        }
    }

    /// A tick as a daemon logs one: an arm moving slowly (real joint values, not zeros: a
    /// log of zeros looks the same shifted by a few bytes).
    pub fn tick(k: usize) -> Record {
        let q: [f64; 6] = std::array::from_fn(|i| 0.1 + 0.3 * i as f64 + 0.001 * k as f64);
        Record::Tick(TickLog {
            now_s: k as f64 * 0.004,
            enable: false,
            robot: Some(RobotState {
                stamp_s: k as f64 * 0.004,
                q,
                qd: [0.25; 6],
            }),
            n_markers: 0,
            markers: [(0.0, [0.0; 3]); MAX_MARKERS],
            setpoint: SetPoint {
                q,
                qd: [0.25; 6],
                qdd: [0.0; 6],
            },
            state: 0,
            held: None,
        })
    }

    fn markers(count: usize) -> Record {
        Record::Markers(MarkersLog {
            exposure_s: 0.0,
            count,
            positions_m: [[1.0, 2.0, 3.0]; MAX_MARKERS],
            valid: [1; MAX_MARKERS],
        })
    }

    /// A marker frame exposed at `exposure_s` seeing one marker at x = `x`.
    fn frame_at(exposure_s: f64, x: f64) -> Record {
        Record::Markers(MarkersLog {
            exposure_s,
            count: 1,
            positions_m: [[x, 0.0, 0.0]; MAX_MARKERS],
            valid: [1; MAX_MARKERS],
        })
    }

    /// A log laid out as a daemon writes one: `ticks` ticks at 250 Hz, and marker frames at
    /// 100 Hz (frame j seeing x = j), each after the first tick at or after its exposure.
    fn daemon_like(ticks: usize) -> Vec<Record> {
        let mut records = Vec::new();
        let mut j = 0;
        for k in 0..ticks {
            records.push(tick(k));
            while j * 10 <= k * 4 {
                records.push(frame_at(j as f64 * 0.01, j as f64));
                j += 1;
            }
        }
        records
    }

    /// The bytes a record takes in a log, from the sizes of logs with and without it.
    fn written_size(r: Record) -> usize {
        let dir = tempfile::tempdir().unwrap();
        let (one, none) = (dir.path().join("one.log"), dir.path().join("none.log"));
        write(&one, &[r]);
        write(&none, &[]);
        let len = |q: &Path| std::fs::metadata(q).unwrap().len() as usize;
        len(&one) - len(&none)
    }

    /// `records`, written as the log `v2`, in the first format (`ROBCAPLOG1`): the same
    /// header and records, without the 4-byte checksum after each.
    fn first_format(v2: &[u8], records: &[Record]) -> Vec<u8> {
        let (tick_size, frame_size) = (written_size(tick(0)), written_size(frame_at(0.0, 0.0)));
        let size = |r: &Record| match r {
            Record::Tick(_) => tick_size,
            Record::Markers(_) => frame_size,
        };
        let body = v2.len() - records.iter().map(size).sum::<usize>();
        assert!(v2.starts_with(b"ROBCAPLOG2\n"));
        let mut v1 = b"ROBCAPLOG1\n".to_vec();
        v1.extend_from_slice(&v2[11..body]);
        let mut at = body;
        for r in records {
            v1.extend_from_slice(&v2[at..at + size(r) - 4]);
            at += size(r);
        }
        v1
    }

    /// Logs of the first format (`ROBCAPLOG1`) carry no checksum after each record: still
    /// read, and exported, as they were.
    #[test]
    fn a_log_of_the_first_format_without_checksums_is_still_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        let records = daemon_like(500);
        write(&p, &records);
        let mut v1 = first_format(&std::fs::read(&p).unwrap(), &records);
        let at = v1.len();
        let old = dir.path().join("v1.log");
        std::fs::write(&old, &v1).unwrap();
        let f = read(&old).unwrap();
        assert_eq!((f.records, f.cut, f.damaged.len()), (records, None, 0));
        let r = robcap::ipc::session::to_recording(&old).unwrap();
        assert_eq!(r.n_frames(), 200);
        assert_eq!(r.position(199, 0).map(|p| p.x), Some(199.0));
        // and a block of zeros in it is skipped as in a log of the new format
        v1[at / 2..at / 2 + 2000].fill(0);
        std::fs::write(&old, &v1).unwrap();
        let f = read(&old).unwrap();
        assert_eq!((f.cut, f.damaged.len()), (None, 1));
    }

    fn write(path: &Path, records: &[Record]) {
        let l = SessionLog::create(path, &header(), 1024, false).unwrap();
        for r in records {
            l.record(*r);
        }
        let end = l.finish();
        assert!(end.error.is_none() && end.dropped == 0, "{end:?}");
    }

    /// Marker frames missing from a log (dropped by the daemon's writer when the disk fell
    /// behind, or a Mocap that paused) left no trace in the export: every frame after them
    /// moved earlier by as many frames. Each frame now keeps its exposure's place at the
    /// Mocap's rate, the missing ones empty; a repeated exposure is left out.
    #[test]
    fn exported_frames_keep_their_times_across_frames_missing_from_the_log() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        // 100 Hz with jitter: frames 0, 1, 2, then 5 (3 and 4 dropped), 5 again, then 6, and
        // one with a damaged time (a day on: filled up to it, 8.6 million empty frames)
        let frames = [
            (0.0, 0.0),
            (0.01, 1.0),
            (0.0205, 2.0),
            (0.05, 5.0),
            (0.05, 9.0),
            (86_400.0, 7.0),
            (0.0598, 6.0),
        ];
        let records: Vec<Record> = frames.iter().map(|&(e, x)| frame_at(e, x)).collect();
        write(&p, &records);
        let r = robcap::ipc::session::to_recording(&p).unwrap();
        let x: Vec<Option<f64>> = (0..r.n_frames())
            .map(|f| r.position(f, 0).map(|p| p.x))
            .collect();
        let want = [
            Some(0.0),
            Some(1.0),
            Some(2.0),
            None,
            None,
            Some(5.0),
            Some(6.0),
        ];
        assert_eq!(x, want);
    }

    /// A damaged exposure time that jumped ahead (one flipped bit: frame 100 of a real log
    /// read 1 s late) was placed at its time: the frames between were filled empty and the
    /// real frames up to that time, all earlier than it, were left out (100 of 580 lost). A
    /// frame that jumps ahead now waits for the next frame to go on from it; the damaged one
    /// alone is left out, its slot empty. The same for a damaged first frame.
    #[test]
    fn a_damaged_exposure_time_loses_only_its_own_frame() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        // 200 frames at 100 Hz, ticks from 0 to 2.5 s (so every damaged time below but the
        // last is within the log's ticks); frame 0 damaged to 1.5 s, 50 to 1.2 s, 120 to a
        // day on
        let damaged = |k: usize| match k {
            0 => Some(1.5),
            50 => Some(1.2),
            120 => Some(86_400.0),
            _ => None,
        };
        let mut records = vec![tick(0), tick(1)];
        records.extend((0..200).map(|k| frame_at(damaged(k).unwrap_or(k as f64 * 0.01), k as f64)));
        records.extend([tick(624), tick(625)]);
        write(&p, &records);
        let r = robcap::ipc::session::to_recording(&p).unwrap();
        let x: Vec<Option<f64>> = (0..r.n_frames())
            .map(|f| r.position(f, 0).map(|p| p.x))
            .collect();
        // the recording starts at frame 1, the first undamaged one
        let want: Vec<Option<f64>> = (1..200)
            .map(|k| damaged(k).is_none().then_some(k as f64))
            .collect();
        assert_eq!(x, want);
        // the first frame's time 0 with its top byte flipped (the fuzz below found it): far
        // in the past, it asked for 10 GiB of empty frames up to the next, and the export
        // aborted
        let past = f64::from_bits(0.0f64.to_bits() ^ (0xD5 << 56));
        assert!(past < -1e100);
        records[2] = frame_at(past, 0.0);
        std::fs::remove_file(&p).unwrap();
        write(&p, &records);
        let r = robcap::ipc::session::to_recording(&p).unwrap();
        assert_eq!(r.n_frames(), 199);
        assert_eq!(r.position(0, 0).map(|p| p.x), Some(1.0));
    }

    /// Mutation fuzzing of the session-log reader and export on a log laid out as a daemon
    /// writes one (ticks at 250 Hz, marker frames at 100 Hz between them), in either format:
    /// flipped bytes, blocks of zeros or of garbage, cuts, repeated and deleted blocks, one
    /// or two at a time, anywhere after the header. Neither may panic; every record before
    /// the first changed byte is read as written; with checksums, every record read is one
    /// written; the export never fills more frames than the log spans; and after one
    /// flipped byte or one block overwritten in place, every frame whose record the damage
    /// does not touch is exported, in order, at most a frame from its place.
    #[test]
    fn mutated_logs_lose_only_what_the_damage_covers() {
        use proptest::prelude::*;
        use proptest::test_runner::{Config, TestRunner};
        #[derive(Debug, Clone)]
        enum M {
            Flip(usize, u8),
            /// A flipped byte in a record's time: a frame's exposure, or a tick's clock.
            Time(bool, usize, usize, u8),
            Zero(usize, usize),
            Garbage(usize, Vec<u8>),
            Cut(usize),
            Repeat(usize, usize),
            Delete(usize, usize),
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        let records = daemon_like(300);
        write(&p, &records);
        let v2 = std::fs::read(&p).unwrap();
        // both formats: the bytes, the record section's start, and each record's byte span
        // (from the sizes of one-record logs); each frame's span, each tick's start
        let (tick_size, frame_size) = (written_size(tick(0)), written_size(frame_at(0.0, 0.0)));
        let layout = |whole: Vec<u8>, checksum: usize| {
            let sizes: Vec<usize> = records
                .iter()
                .map(|r| match r {
                    Record::Tick(_) => tick_size,
                    Record::Markers(_) => frame_size,
                } - (4 - checksum))
                .collect();
            let body = whole.len() - sizes.iter().sum::<usize>();
            let starts: Vec<usize> = sizes
                .iter()
                .scan(body, |at, n| {
                    *at += n;
                    Some(*at - n)
                })
                .collect();
            let frames = records
                .iter()
                .zip(&starts)
                .zip(&sizes)
                .filter(|((r, _), _)| matches!(r, Record::Markers(_)))
                .enumerate()
                .map(|(j, ((_, at), n))| (j, *at, *at + n))
                .collect::<Vec<_>>();
            let ticks: Vec<usize> = records
                .iter()
                .zip(&starts)
                .filter(|(r, _)| matches!(r, Record::Tick(_)))
                .map(|(_, at)| *at)
                .collect();
            (whole, body, starts, sizes, frames, ticks)
        };
        let formats = [layout(first_format(&v2, &records), 0), layout(v2, 4)];
        let n_body = formats[1].0.len() - formats[1].1;
        // each record by its kind and time (unique in this log)
        let key = |r: &Record| match r {
            Record::Tick(t) => (0u8, t.now_s.to_bits()),
            Record::Markers(m) => (1u8, m.exposure_s.to_bits()),
        };
        let index: std::collections::HashMap<(u8, u64), usize> = records
            .iter()
            .enumerate()
            .map(|(k, r)| (key(r), k))
            .collect();
        assert_eq!(index.len(), records.len());
        let m = prop_oneof![
            (0..n_body, 1..=255u8).prop_map(|(i, b)| M::Flip(i, b)),
            (any::<bool>(), 0..120usize, 0..8usize, 1..=255u8)
                .prop_map(|(f, j, i, v)| M::Time(f, j, i, v)),
            (0..n_body, 1..8192usize).prop_map(|(i, n)| M::Zero(i, n)),
            (0..n_body, proptest::collection::vec(any::<u8>(), 1..4096))
                .prop_map(|(i, g)| M::Garbage(i, g)),
            (0..n_body).prop_map(M::Cut),
            (0..n_body, 1..8192usize).prop_map(|(i, n)| M::Repeat(i, n)),
            (0..n_body, 1..8192usize).prop_map(|(i, n)| M::Delete(i, n)),
        ];
        let cases = std::env::var("ROBCAP_FUZZ_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(3000);
        let seed = std::env::var("ROBCAP_FUZZ_SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        let mut runner = TestRunner::new(Config {
            cases,
            failure_persistence: None,
            rng_seed: proptest::test_runner::RngSeed::Fixed(seed),
            ..Config::default()
        });
        runner
            .run(
                &(any::<bool>(), proptest::collection::vec(m, 1..=2)),
                |(checksummed, muts)| {
                    let (whole, body, starts, sizes, frames, ticks) =
                        &formats[checksummed as usize];
                    let (body, frames) = (*body, frames);
                    let mut b = whole.clone();
                    // the first changed byte, and for one change in place, the bytes it covers
                    let mut first = usize::MAX;
                    let mut in_place = None;
                    for m in &muts {
                        let len = b.len();
                        let at = |i: usize| body + i % (len - body).max(1);
                        let (from, to) = match m {
                            M::Flip(_, _) | M::Time(..) if len == body => continue,
                            M::Flip(i, v) => {
                                let i = at(*i);
                                b[i] ^= v;
                                (i, i + 1)
                            }
                            M::Time(is_frame, j, k, v) => {
                                // the time is the 8 bytes after the tag (wherever an earlier
                                // change left them)
                                let i = if *is_frame { frames[*j].1 } else { ticks[*j] } + 1 + k;
                                let i = i.min(len - 1);
                                b[i] ^= v;
                                (i, i + 1)
                            }
                            M::Zero(i, n) => {
                                let i = at(*i).min(len);
                                let e = (i + n).min(len);
                                b[i..e].fill(0);
                                (i, e)
                            }
                            M::Garbage(i, g) => {
                                let i = at(*i).min(len);
                                let e = (i + g.len()).min(len);
                                b[i..e].copy_from_slice(&g[..e - i]);
                                (i, e)
                            }
                            M::Cut(i) => {
                                let i = at(*i).min(len);
                                b.truncate(i);
                                (i, usize::MAX)
                            }
                            M::Repeat(i, n) => {
                                let i = at(*i).min(len);
                                let e = (i + n).min(len);
                                let copy = b[i..e].to_vec();
                                b.splice(e..e, copy);
                                (e, usize::MAX)
                            }
                            M::Delete(i, n) => {
                                let i = at(*i).min(len);
                                let e = (i + n).min(len);
                                b.drain(i..e);
                                (i, usize::MAX)
                            }
                        };
                        first = first.min(from);
                        in_place = (muts.len() == 1 && to != usize::MAX).then_some((from, to));
                    }
                    std::fs::write(&p, &b).unwrap();
                    let f = read(&p).map_err(|e| TestCaseError::fail(format!("{e}")))?;
                    let before = starts
                        .iter()
                        .zip(sizes.iter())
                        .take_while(|(a, n)| *a + *n <= first);
                    for (k, _) in before.enumerate() {
                        prop_assert_eq!(f.records.get(k), Some(&records[k]), "record {}", k);
                    }
                    // the checksums: every record read is one written, in the order written
                    // (but for a repeated block, read twice)
                    let repeated = muts.iter().any(|m| matches!(m, M::Repeat(..)));
                    let mut next = 0usize;
                    for r in f.records.iter().filter(|_| checksummed) {
                        let k = index.get(&key(r)).copied();
                        prop_assert!(
                            k.is_some_and(|k| records[k] == *r && (repeated || k >= next)),
                            "a record read that was not written there: {:?}",
                            key(r)
                        );
                        next = k.unwrap() + 1;
                    }
                    let r = match robcap::ipc::session::to_recording(&p) {
                        Ok(r) => r,
                        Err(e) => {
                            prop_assert!(format!("{e}").contains("no marker frame"), "{e}");
                            return Ok(());
                        }
                    };
                    // the log's ticks span 1.2 s: 120 frames, and up to 1 s before its first
                    // tick and 0.1 s after its last (100 and 10)
                    prop_assert!(
                        r.n_frames() <= frames.len() + 111,
                        "{} frames",
                        r.n_frames()
                    );
                    let Some((from, to)) = in_place else {
                        return Ok(());
                    };
                    let x: Vec<Option<f64>> = (0..r.n_frames())
                        .map(|f| r.position(f, 0).map(|p| p.x))
                        .collect();
                    // where each untouched frame is exported: all a whole number of frames from
                    // where they were (the same number: one less if the first frames are lost),
                    // give or take one after the damage
                    let untouched = frames.iter().filter(|(_, a, e)| *e <= from || *a >= to);
                    let mut shift = None::<i64>;
                    let mut next = 0usize;
                    for (j, _, _) in untouched {
                        let found = x[next..].iter().position(|v| *v == Some(*j as f64));
                        let Some(k) = found.map(|k| k + next) else {
                            return Err(TestCaseError::fail(format!(
                                "frame {j} (untouched) is not exported after index {next}"
                            )));
                        };
                        let shift = *shift.get_or_insert(k as i64 - *j as i64);
                        prop_assert!(
                            (k as i64 - *j as i64 - shift).abs() <= 1,
                            "frame {} exported at {} (the first untouched frames {} from theirs)",
                            j,
                            k,
                            shift
                        );
                        next = k + 1;
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn h5_a_log_cut_inside_a_record_is_read_to_its_last_whole_record() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        let records: Vec<Record> = (0..50).map(tick).chain([markers(2)]).collect();
        write(&p, &records);
        let full = std::fs::read(&p).unwrap();
        let whole = read(&p).unwrap();
        assert_eq!(whole.records.len(), 51);
        assert!(whole.cut.is_none());
        for cut in [1usize, 7, 100] {
            std::fs::write(&p, &full[..full.len() - cut]).unwrap();
            let f = read(&p).unwrap();
            assert_eq!(f.records.len(), 50, "cut {cut}");
            assert!(f
                .cut
                .as_ref()
                .is_some_and(|(n, _)| *n > 0 && *n < full.len()));
            // export keeps what is whole
            let out = dir.path().join("x.csv");
            let o = robcap(&["export", s(&p), "--out", s(&out)]);
            // the only marker frame was cut: a clear refusal naming why, after the warning
            assert_eq!(o.status.code(), Some(1), "{}", text(&o));
            assert!(
                text(&o).contains("no marker frame") && text(&o).contains("were not read"),
                "{}",
                text(&o)
            );
        }
        // a bad tag in the middle: that record is damage, skipped and reported; the records
        // before it and after it are read
        let one = dir.path().join("one.log");
        write(&one, &[tick(0)]);
        let two = dir.path().join("two.log");
        write(&two, &[tick(0), tick(1)]);
        let size = std::fs::metadata(&two).unwrap().len() - std::fs::metadata(&one).unwrap().len();
        let body = std::fs::metadata(&one).unwrap().len() - size;
        let mut bad = full.clone();
        bad[(body + 20 * size) as usize] = 0xEE;
        std::fs::write(&p, &bad).unwrap();
        let f = read(&p).unwrap();
        assert_eq!((f.records.len(), &f.cut), (50, &None));
        let at = (body + 20 * size) as usize;
        let damaged = robcap::ipc::session::Damaged {
            at,
            bytes: size as usize,
            records_before: 20,
        };
        assert_eq!(f.damaged, [damaged]);
        assert_eq!(f.records[20], tick(21));
        // zeros from there to the end (a file never written to its end): cut there, as before
        bad[at..].fill(0);
        std::fs::write(&p, &bad).unwrap();
        let f = read(&p).unwrap();
        assert_eq!((f.records.len(), f.damaged.len()), (20, 0));
        assert!(
            f.cut.as_ref().unwrap().1.contains("record 21"),
            "{:?}",
            f.cut
        );
    }

    /// A damaged block inside a log (a bad sector: 4 KiB of zeros) cut off everything after
    /// it: two thirds of a real session were lost to 4 KiB. The damage is now skipped up to
    /// the next run of whole records whose times go on, and reported; export keeps the frames
    /// after it at their times, and replay reproduces the ticks before it (the controller's
    /// state across it is lost).
    #[test]
    fn a_damaged_block_inside_a_log_loses_only_what_it_covers() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        let frame = |k: usize| frame_at(k as f64 * 0.01, k as f64);
        // and two last ticks after every frame, as a daemon's log ends
        let end = |now_s: f64| {
            let mut end = tick(0);
            if let Record::Tick(t) = &mut end {
                t.now_s = now_s;
            }
            end
        };
        let records: Vec<Record> = (0..400)
            .flat_map(|k| [tick(k), frame(k)])
            .chain([end(4.0), end(4.004)])
            .collect();
        write(&p, &records);
        let whole = std::fs::read(&p).unwrap();
        let mut bad = whole.clone();
        let from = whole.len() / 3;
        bad[from..from + 4096].fill(0);
        std::fs::write(&p, &bad).unwrap();
        let f = read(&p).unwrap();
        assert_eq!((f.cut.as_ref(), f.damaged.len()), (None, 1), "{:?}", f.cut);
        let d = f.damaged[0];
        let lost = records.len() - f.records.len();
        // what the damage covers, and at most the two records it cuts into
        // (the record the zeros begin in may be read, with zeros for values: the records
        // carry no checksum)
        assert!(
            d.at <= from + 1000 && d.at + d.bytes >= from + 4096,
            "{d:?}"
        );
        assert!((1..=4096 / 500 + 2).contains(&lost), "{lost} records lost");
        // every record before the one the zeros begin in, and the last one, as written
        let before = d.records_before - 1;
        assert!(
            f.records[..before] == records[..before],
            "records before the damage"
        );
        assert!(f.records.last() == records.last(), "the last record");
        // export: every frame after the damage at its time, the lost ones empty
        let out = dir.path().join("x.csv");
        let o = robcap(&["export", s(&p), "--out", s(&out)]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(text(&o).contains("damaged bytes at byte"), "{}", text(&o));
        let r = robcap::io::csv::read_csv(&out).unwrap();
        assert_eq!(r.n_frames(), 400);
        let empty = (0..400).filter(|&k| r.position(k, 0).is_none()).count();
        assert!((1..=4).contains(&empty), "{empty} empty frames");
        let x = |k: usize| r.position(k, 0).unwrap().x;
        assert!(
            (x(399) / x(1) - 399.0).abs() < 1e-6,
            "the last frame at its time"
        );
    }

    /// Two logs joined (`cat a.log b.log`): the first is read whole, and the warning says
    /// where the second begins, so that it can be split off and read too.
    #[test]
    fn two_joined_logs_say_where_the_second_begins() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.log"), dir.path().join("b.log"));
        write(&a, &[tick(0), tick(1), markers(1)]);
        write(&b, &[tick(5), markers(1)]);
        let (first, second) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let joined = dir.path().join("ab.log");
        std::fs::write(&joined, [first.clone(), second.clone()].concat()).unwrap();
        let f = read(&joined).unwrap();
        assert_eq!(f.records.len(), 3);
        let (rest, why) = f.cut.unwrap();
        assert_eq!(rest, second.len());
        let at = format!("tail -c +{}", first.len() + 1);
        assert!(
            why.contains("another session log") && why.contains(&at),
            "{why}"
        );
        // and what it names is the second log
        let split = dir.path().join("b2.log");
        std::fs::write(&split, &std::fs::read(&joined).unwrap()[first.len()..]).unwrap();
        assert_eq!(read(&split).unwrap().records.len(), 2);
    }

    /// A marker record counting more markers than a message holds: export panicked. The
    /// daemon refuses such frames, so a log holds one only by damage: skipped and reported
    /// as such, and the records after it are read.
    #[test]
    fn m4_marker_counts_beyond_a_message_do_not_panic_export() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        write(
            &p,
            &[tick(0), markers(17), markers(usize::MAX >> 1), markers(3)],
        );
        let out = dir.path().join("x.csv");
        let o = robcap(&["export", s(&p), "--out", s(&out)]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(text(&o).contains("damaged"), "{}", text(&o));
        let csv = std::fs::read_to_string(&out).unwrap();
        let header = csv.lines().next().unwrap();
        assert!(
            header.contains("M2_x") && !header.contains("M3_x"),
            "{header}"
        );
    }

    #[test]
    fn m15_the_header_is_checked_and_an_empty_log_is_not_a_success() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        write(&p, &[]);
        refused(&["replay", "--log", s(&p)], "no tick");
        let good = std::fs::read_to_string(&p).unwrap();
        for (from, to, needle) in [
            ("\"schema\":2", "\"schema\":999", "schema 999"),
            ("\"rate_hz\":100.0", "\"rate_hz\":0.0", "rate_hz = 0"),
            ("\"rate_hz\":100.0", "\"rate_hz\":-100.0", "rate_hz = -100"),
            ("\"cycle_s\":0.004", "\"cycle_s\":1e-9", "cycle_s"),
            (
                "\"velocity_scale\":0.95",
                "\"velocity_scale\":7.0",
                "velocity_scale",
            ),
        ] {
            assert!(good.contains(from), "{from} not in {good}");
            std::fs::write(&p, good.replacen(from, to, 1)).unwrap();
            refused(
                &["export", s(&p), "--out", s(&dir.path().join("y.csv"))],
                needle,
            );
        }
        std::fs::write(&p, "").unwrap();
        refused(
            &["export", s(&p), "--out", s(&dir.path().join("y.csv"))],
            "empty",
        );
    }

    #[test]
    fn m6_an_existing_log_is_not_overwritten_unless_asked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        std::fs::write(&p, "a previous session").unwrap();
        let e = SessionLog::create(&p, &header(), 16, false).err().unwrap();
        assert!(e.to_string().contains("--overwrite-log"), "{e}");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "a previous session");
        // a planted link is replaced, never written through (M5c)
        let victim = dir.path().join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let link = dir.path().join("link.log");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        assert!(SessionLog::create(&link, &header(), 16, false).is_err());
        let l = SessionLog::create(&link, &header(), 16, true).unwrap();
        l.finish();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
        assert!(!link.is_symlink());
    }

    #[test]
    fn h4_the_log_reaches_the_disk_while_the_session_runs() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.log");
        let l = SessionLog::create(&p, &header(), 1024, false).unwrap();
        // the header is on disk at once
        assert!(read(&p).is_ok());
        for k in 0..10 {
            l.record(tick(k));
        }
        std::thread::sleep(Duration::from_millis(800));
        // without finishing (as if killed now), the records are on disk
        assert_eq!(read(&p).unwrap().records.len(), 10);
        l.finish();
    }
}

fn wait_exit(c: &mut std::process::Child, limit: Duration) -> Option<i32> {
    let until = Instant::now() + limit;
    while Instant::now() < until {
        if let Some(s) = c.try_wait().unwrap() {
            return s.code();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = c.kill();
    None
}

fn signal(c: &std::process::Child, sig: libc::c_int) {
    // SAFETY: signalling our own child
    unsafe { libc::kill(c.id() as libc::pid_t, sig) };
}

#[test]
fn h2_a_freeze_is_not_a_stop_and_sighup_is_not_fatal() {
    let prefix = format!("robcap-h2-{}", std::process::id());
    for args in [
        vec!["sim-driver", "--services", &prefix],
        vec!["daemon", "--services", &prefix],
        vec!["daemon", "--services", &prefix, "--busy-poll"],
    ] {
        let mut c = Command::new(env!("CARGO_BIN_EXE_robcap"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(700));
        for pause_ms in [50, 200, 600] {
            signal(&c, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(pause_ms));
            signal(&c, libc::SIGCONT);
            std::thread::sleep(Duration::from_millis(300));
            assert!(
                c.try_wait().unwrap().is_none(),
                "{args:?} exited after a {pause_ms} ms freeze"
            );
        }
        signal(&c, libc::SIGHUP);
        std::thread::sleep(Duration::from_millis(300));
        assert!(c.try_wait().unwrap().is_none(), "{args:?} died of SIGHUP");
        signal(&c, libc::SIGINT);
        assert_eq!(
            wait_exit(&mut c, Duration::from_secs(20)),
            Some(0),
            "{args:?}"
        );
    }
}

/// Waits (up to 20 s) until the daemon on `prefix` publishes a status.
fn daemon_up(prefix: &str) {
    use robcap::ipc::messages::{ServiceNames, Status};
    let names = ServiceNames::new(prefix);
    let n = robcap::ipc::node("robcap-test-up").unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(sub) =
            robcap::ipc::subscriber::<Status>(&n, &names.status, 1, robcap::ipc::Role::Peer)
        {
            while std::time::Instant::now() < deadline {
                if let Ok(Some(_)) = sub.receive() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no daemon on {prefix}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn h3_a_broken_stderr_neither_panics_nor_skips_the_stop() {
    let prefix = format!("robcap-h3-{}", std::process::id());
    let mut c = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["daemon", "--services", &prefix, "-v"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // close the reading end: every later log line meets a broken pipe
    drop(c.stderr.take());
    daemon_up(&prefix);
    for cmd in ["enable", "disable", "enable"] {
        // each exits 0 only once the daemon acknowledged it: the daemon logged it by then
        let o = robcap(&["command", cmd, "--services", &prefix]);
        assert!(o.status.success(), "{}", text(&o));
    }
    assert!(
        c.try_wait().unwrap().is_none(),
        "the daemon died on a broken stderr"
    );
    signal(&c, libc::SIGINT);
    assert_eq!(wait_exit(&mut c, Duration::from_secs(20)), Some(0));
}

/// Crafted C3D files like the audit's (see `common::crafted`).
mod crafted {
    use super::*;
    use robcap::io::c3d::parse_c3d;

    use common::crafted::{file, V};

    fn decode(
        b: &[u8],
    ) -> Result<
        (
            robcap::core::recording::Recording,
            robcap::io::c3d::ReadNotes,
        ),
        String,
    > {
        // a hang would time the test out; an allocation abort or a panic would fail it
        std::panic::catch_unwind(|| parse_c3d(b))
            .map_err(|_| "panicked".to_string())?
            .map_err(|e| e.to_string())
    }

    #[test]
    fn the_base_file_reads() {
        let (r, notes) = decode(&file(&[], 3)).unwrap();
        assert_eq!((r.n_frames(), r.n_points()), (10, 1));
        assert!(notes.warnings.is_empty());
        assert!(
            (r.position(0, 0).unwrap() - nalgebra::Vector3::new(1e-3, 2e-3, 3e-3)).norm() < 1e-12
        );
    }

    #[test]
    fn m1_a_lying_point_count_is_refused_before_allocating() {
        for used in [1e30f32, 5e7, 3e8, -1.0, f32::NAN, 1.5] {
            let e = decode(&file(&[("USED", V::F32(used))], 3)).unwrap_err();
            assert!(e.contains("USED") || e.contains("too short"), "{used}: {e}");
        }
        // a plausible count the file cannot hold: refused by size, at once
        let e = decode(&file(&[("USED", V::I16(30000))], 3)).unwrap_err();
        assert!(
            e.contains("too short") || e.contains("complete frames"),
            "{e}"
        );
    }

    #[test]
    fn m2_m3_no_points_with_data_past_the_end_or_endless_frames() {
        let e = decode(&file(
            &[("USED", V::I16(0)), ("DATA_START", V::I16(299))],
            299,
        ));
        assert!(e.is_err(), "{e:?}");
        for frames in [3e38f32, 2e9, f32::INFINITY] {
            let start = Instant::now();
            let r = decode(&file(&[("USED", V::I16(0)), ("FRAMES", V::F32(frames))], 3));
            assert!(start.elapsed() < Duration::from_secs(2), "{frames}");
            if let Ok((r, _)) = r {
                assert_eq!(r.n_points(), 0);
            }
        }
    }

    #[test]
    fn l3_a_file_with_no_frames_reads_as_empty() {
        let mut b = file(&[("FRAMES", V::I16(0))], 3);
        b[8..10].copy_from_slice(&0u16.to_le_bytes()); // last frame 0, first 1
        let (r, _) = decode(&b).unwrap();
        assert_eq!((r.n_frames(), r.n_points()), (0, 1));
        // a last frame further before the first is still refused
        b[6..8].copy_from_slice(&5u16.to_le_bytes());
        assert!(decode(&b).unwrap_err().contains("before first frame"));
    }

    #[test]
    fn data_start_zero_is_read_from_the_header_as_ezc3d_does() {
        let (r, notes) = decode(&file(&[("DATA_START", V::I16(0))], 3)).unwrap();
        assert_eq!(r.n_frames(), 10);
        assert!(
            notes
                .warnings
                .iter()
                .any(|w| w.contains("POINT:DATA_START")),
            "{:?}",
            notes.warnings
        );
        // with no usable header word it is still refused, naming the parameter
        let e = decode(&file(&[("DATA_START", V::I16(0))], 0)).unwrap_err();
        assert!(e.contains("DATA_START"), "{e}");
    }
}

mod writers {
    use super::*;
    use robcap::core::recording::{Recording, Sample};
    use robcap::io::c3d::{encode_c3d, parse_c3d};
    use robcap::io::csv::{encode_csv, parse_csv};

    fn rec(points: &[Option<[f64; 3]>]) -> Recording {
        let mut r = Recording::new(100.0, vec!["A".into()]);
        for p in points {
            r.push_frame(&[p.map(|p| Sample {
                position: nalgebra::Vector3::from(p),
                residual: 0.0,
            })]);
        }
        r
    }

    #[test]
    fn m9_a_parameter_over_the_format_limit_is_an_error_before_writing() {
        let labels: Vec<String> = (0..200).map(|k| format!("{k:0>205}")).collect();
        let mut r = Recording::new(100.0, labels);
        r.push_frame(&vec![None; 200]);
        let e = encode_c3d(&r).unwrap_err();
        assert!(e.contains("32767"), "{e}");
    }

    #[test]
    fn m10_values_that_do_not_fit_are_errors_and_the_origin_stays_a_sample() {
        // beyond f32 (1e39 mm = 1e36 m)
        let e = encode_c3d(&rec(&[Some([1e36, 1e36, 1e36]), Some([1.0, 2.0, 3.0])])).unwrap_err();
        assert!(
            e.contains("marker A in frame 1") && e.contains("does not fit"),
            "{e}"
        );
        // a real sample exactly at the origin survives C3D and CSV round trips
        let r = rec(&[Some([0.0, 0.0, 0.0]), None, Some([1.0, 0.0, 0.0])]);
        let (back, _) = parse_c3d(&encode_c3d(&r).unwrap()).unwrap();
        assert_eq!(back.position(0, 0), Some(nalgebra::Vector3::zeros()));
        assert_eq!(back.position(1, 0), None);
        let back = parse_csv(&encode_csv(&back).unwrap()).unwrap();
        assert_eq!(back.position(0, 0), Some(nalgebra::Vector3::zeros()));
    }

    #[test]
    fn l2_the_first_frame_is_kept_and_bad_timing_is_refused() {
        let mut r = rec(&[Some([1.0, 2.0, 3.0]), Some([1.0, 2.0, 3.0])]);
        r.first_frame = 100;
        let (back, _) = parse_c3d(&encode_c3d(&r).unwrap()).unwrap();
        assert_eq!(back.first_frame, 100);
        for (csv, needle) in [
            (
                "frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,5,1,2,3\n3,0.02,1,2,3\n",
                "does not increase",
            ),
            (
                "frame,time,A_x,A_y,A_z\n4294967295,0,1,2,3\n0,0.01,1,2,3\n",
                "past 4294967295",
            ),
            ("frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,1e-300,1,2,3\n", "Hz"),
            ("frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,1e300,1,2,3\n", "Hz"),
        ] {
            let e = parse_csv(csv).unwrap_err();
            assert!(e.1.contains(needle), "{csv:?}: {e:?}");
        }
        // a UTF-8 byte-order mark is not part of the header
        assert!(parse_csv("\u{feff}frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,0.01,1,2,3\n").is_ok());
    }

    #[test]
    fn l2_csv_coordinates_carry_no_binary_noise() {
        let (r, _) = parse_c3d(
            &encode_c3d(&rec(&[Some([1.001, -0.5, 0.0]), Some([0.0, 0.0, 0.0])])).unwrap(),
        )
        .unwrap();
        let csv = encode_csv(&r).unwrap();
        assert!(
            csv.contains(",1001,-500,0\n") && !csv.contains("-0,") && !csv.contains("0000000"),
            "{csv}"
        );
        // and C3D → CSV → C3D keeps every float
        let v = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/data/Vicon.c3d")).unwrap();
        let (a, _) = parse_c3d(&v).unwrap();
        let b = parse_csv(&encode_csv(&a).unwrap()).unwrap();
        let (c, _) = parse_c3d(&encode_c3d(&b).unwrap()).unwrap();
        for f in 0..a.n_frames() {
            for p in 0..a.n_points() {
                let (x, z) = (a.position(f, p), c.position(f, p));
                assert_eq!(x.is_some(), z.is_some());
                if let (Some(x), Some(z)) = (x, z) {
                    assert!((x - z).norm() < 1e-9, "frame {f} point {p}: {x:?} vs {z:?}");
                }
            }
        }
    }

    #[test]
    fn l1_non_finite_coordinates_are_never_written() {
        let r = rec(&[Some([f64::NAN, 0.0, 1.0]), Some([1.0, 2.0, 3.0])]);
        let csv = encode_csv(&r).unwrap();
        assert!(!csv.contains("NaN"), "{csv}");
        assert!(parse_csv(&csv).is_ok());
    }

    #[test]
    fn l3_write_errors_say_write_and_name_the_file_once() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("adir.csv");
        std::fs::create_dir_all(d.join("x")).unwrap();
        let t = refused(&["convert", "data/Vicon.c3d", s(&d)], "cannot write");
        assert!(!t.contains("cannot read"), "{t}");
        let d = dir.path().join("adir.c3d");
        std::fs::create_dir_all(d.join("x")).unwrap();
        let t = refused(&["convert", "data/Vicon.c3d", s(&d)], "cannot write");
        assert_eq!(t.matches("adir.c3d").count(), 1, "{t}");
    }
}

/// Audit M11: numbers in the rig, robot and Mocap files are finite and in range, and the
/// error names the file, table, key and value.
#[test]
fn m11_config_numbers_are_checked_when_loaded() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let read = |f: &str| std::fs::read_to_string(root.join(f)).unwrap();
    let cases: &[(&str, &str, &str, &str)] = &[
        // (file, original, replacement, expected in the message)
        (
            "rig.toml",
            "translation_mm = [0.0, 0.0, 150.0]",
            "translation_mm = [nan, 0.0, 150.0]",
            "[mount] translation_mm = [NaN",
        ),
        (
            "rig.toml",
            "rpy_deg = [0.0, 0.0, 90.0]",
            "rpy_deg = [inf, 0.0, 90.0]",
            "[mount] rpy_deg = [inf",
        ),
        (
            "rig.toml",
            "[base]\ntranslation_mm = [0.0, 0.0, 0.0]",
            "[base]\ntranslation_mm = [1e300, 0.0, 0.0]",
            "[base] translation_mm",
        ),
        (
            "rig.toml",
            "floor_z_m = 0.0",
            "floor_z_m = nan",
            "floor_z_m = NaN",
        ),
        (
            "rig.toml",
            "floor_z_m = 0.0",
            "floor_z_m = 100.0",
            "floor_z_m = 100",
        ),
        (
            "rig.toml",
            "start_joints_deg = [0.0,",
            "start_joints_deg = [nan,",
            "joint 1 is not a finite angle",
        ),
        (
            "rig.toml",
            "cycle_ms = 4.0",
            "cycle_ms = 0.000001",
            "cycle_ms = 0.000001",
        ),
        (
            "robots/kr500_r2830.toml",
            "d_mm = 1045.0",
            "d_mm = nan",
            "[joint A1] dh.d_mm = NaN",
        ),
        (
            "robots/kr500_r2830.toml",
            "alpha_deg = -90.0",
            "alpha_deg = inf",
            "[joint A2] dh.alpha_deg = inf",
        ),
        (
            "robots/kr500_r2830.toml",
            "a_mm = 500.0",
            "a_mm = 1e300",
            "[joint A2] dh.a_mm",
        ),
        (
            "robots/kr500_r2830.toml",
            "name = \"A2\"",
            "name = \"A1\"",
            "two joints have this name",
        ),
        (
            "robots/kr500_r2830.toml",
            "min_deg = -185.0, max_deg = 185.0",
            "min_deg = -3.2, max_deg = 3.2",
            "were these radians",
        ),
        (
            "mocap/cx1.toml",
            "latency_ms = 10.0",
            "latency_ms = -10.0",
            "latency_ms = -10",
        ),
        (
            "mocap/cx1.toml",
            "latency_ms = 10.0",
            "latency_ms = nan",
            "latency_ms = NaN",
        ),
        (
            "mocap/cx1.toml",
            "lateral_mm = 0.05",
            "lateral_mm = nan",
            "[noise] lateral_mm = NaN",
        ),
        (
            "mocap/cx1.toml",
            "depth_exponent = 2.0",
            "depth_exponent = nan",
            "[noise] depth_exponent = NaN",
        ),
        (
            "mocap/cx1.toml",
            "occlusion_rate_hz = 0.05",
            "occlusion_rate_hz = inf",
            "[dropouts] occlusion_rate_hz = inf",
        ),
        (
            "mocap/cx1.toml",
            "occlusion_mean_ms = 150.0",
            "occlusion_mean_ms = nan",
            "[dropouts] occlusion_mean_ms = NaN",
        ),
        (
            "mocap/cx1.toml",
            "max_markers = 56",
            "max_markers = 0",
            "max_markers = 0",
        ),
        // a fixed array with a value too many (read as its first values before)
        (
            "rig.toml",
            "start_joints_deg = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]",
            "start_joints_deg = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0, 7.0]",
            "invalid length 7, expected an array of 6 values",
        ),
        (
            "rig.toml",
            "rpy_deg = [0.0, 0.0, 90.0]",
            "rpy_deg = [0.0, 0.0, 90.0, 1.0]",
            "invalid length 4, expected an array of 3 values",
        ),
        (
            "mocap/cx1.toml",
            "size_m = [5.0, 3.0, 5.0]",
            "size_m = [5.0, 3.0, 5.0, 2.0]",
            "invalid length 4, expected an array of 3 values",
        ),
        (
            "mocap/cx1.toml",
            "# [distortion]\n# linear = [[1.0005, 0.0, 0.0], [0.0, 0.9998, 0.0], [0.0, 0.0, 1.0008]]\n# translation_mm = [0.0, 0.0, 0.0]",
            "[distortion]\nlinear = [[1.0005, 0.0, 0.0], [0.0, 0.9998, 0.0, 0.0], [0.0, 0.0, 1.0008]]\ntranslation_mm = [0.0, 0.0, 0.0]",
            "expected row 2 of 3 rows of 3 values",
        ),
    ];
    for (file, from, to, needle) in cases {
        let dir = tempfile::tempdir().unwrap();
        for f in ["rig.toml", "robots/kr500_r2830.toml", "mocap/cx1.toml"] {
            let p = dir.path().join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            let mut t = read(f);
            if f == *file {
                assert!(t.contains(from), "{from:?} not in {f}");
                t = t.replacen(from, to, 1);
            }
            std::fs::write(&p, t).unwrap();
        }
        let rig = dir.path().join("rig.toml");
        let out = dir.path().join("out");
        let t = refused(
            &[
                "replay",
                "--synthetic",
                "walk",
                "--duration",
                "0.5",
                "--config",
                s(&rig),
                "--out",
                s(&out),
            ],
            needle,
        );
        assert!(t.contains(file.rsplit('/').next().unwrap()), "{t}");
    }
}

/// Audit M12, M14, L8, L9: sizes and numbers from flags are bounded and finite before any
/// work; `--place-at X,Y,Z` works as documented.
#[test]
fn m12_m14_l8_flags_are_bounded_and_finite() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = s(&out);
    let walk = ["replay", "--synthetic", "walk", "--out", o];
    let with = |extra: &[&'static str]| -> Vec<&str> {
        walk.iter().copied().chain(extra.iter().copied()).collect()
    };
    for (extra, needle) in [
        (vec!["--duration", "1e9"], "--duration 1000000000"),
        (vec!["--duration", "1e-9"], "shorter than two samples"),
        (vec!["--duration", "nan"], "--duration NaN"),
        (vec!["--place-at", "nan,0,0"], "--place-at"),
        (vec!["--place-at", "1e30,0,0"], "--place-at"),
        (vec!["--place-at", "1,2"], "--place-at"),
        (vec!["--yaw-deg", "nan"], "--yaw-deg NaN"),
        (vec!["--servo-lag-ms", "inf"], "--servo-lag-ms inf"),
    ] {
        refused(&with(&extra), needle);
    }
    // the simulated robots say the range they check
    for sim in ["sim-driver", "sim-rsi"] {
        refused(
            &[sim, "--servo-lag-ms", "1e12"],
            "--servo-lag-ms 1000000000000: must be in [0, 10000] ms",
        );
    }
    // the documented form works
    let v = concat!(env!("CARGO_MANIFEST_DIR"), "/data/Vicon.c3d");
    let ok = robcap(&[
        "replay",
        "--trajectory",
        v,
        "--marker",
        "Daphnee:WRIST",
        "--place-at",
        "6,0,-0.5",
        "--yaw-deg",
        "-30",
        "--out",
        o,
    ]);
    assert!(ok.status.success(), "{}", text(&ok));
    assert!(
        text(&ok).contains("placed at (6.00, 0.00, -0.50)"),
        "{}",
        text(&ok)
    );
    let ds = dir.path().join("ds");
    let d = s(&ds);
    for (args, needle) in [
        (
            vec!["simulate-dataset", "--out", d, "--frames", "1000000000"],
            "--frames",
        ),
        (
            vec![
                "simulate-dataset",
                "--out",
                d,
                "--frames",
                "0",
                "--acquisitions",
                "1",
            ],
            "--frames 0",
        ),
        (
            vec!["simulate-dataset", "--out", d, "--plate-angle", "nan"],
            "--plate-angle NaN",
        ),
        (
            vec!["simulate-hand-eye", "--out", d, "--noise-mm", "-1"],
            "--noise-mm -1",
        ),
        (
            vec!["simulate-hand-eye", "--out", d, "--noise-mm", "nan"],
            "--noise-mm NaN",
        ),
        (
            vec!["volume", "--out", d, "--tolerance", "nan"],
            "--tolerance NaN",
        ),
        (
            vec!["volume", "--out", d, "--heading-deg", "-5"],
            "--heading-deg -5",
        ),
        (
            vec!["volume", "--out", d, "--voxel", "0.02"],
            "--voxel 0.02",
        ),
        (
            vec!["volume", "--out", d, "--batch", "1000000000"],
            "--batch",
        ),
        (
            vec!["evaluate", "--dataset", d, "--out", d, "--nc", "1000000000"],
            "--nc 1000000000",
        ),
    ] {
        refused(&args, needle);
    }
    for (v, shown) in [("-1", "-1"), ("nan", "NaN")] {
        let args = [
            "calibrate",
            "hand-eye",
            "--samples",
            d,
            "--out",
            d,
            "--min-rotation-deg",
            v,
        ];
        refused(&args, &format!("--min-rotation-deg {shown}"));
    }
    assert!(!ds.exists(), "a refused command wrote {}", ds.display());
}

/// Audit L6: a nominal plate of absurd size is refused with the reason.
#[test]
fn l6_an_absurd_nominal_plate_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    let spec = std::fs::read_to_string(ds.join("dataset.toml")).unwrap();
    let t = spec.replacen("A = [\n    100.0", "A = [\n    1e300", 1);
    assert_ne!(t, spec, "{spec}");
    std::fs::write(ds.join("dataset.toml"), t).unwrap();
    refused(
        &[
            "evaluate",
            "--dataset",
            s(&ds),
            "--out",
            s(&dir.path().join("o")),
            "--plate",
            "nominal",
        ],
        "[plate] A",
    );
}

/// A coordinate a text file can spell but no capture makes: 1e300 mm is finite, its square
/// is not, and the replay's centring error of infinity hung its plot. Refused at its line
/// and marker; one far out but within 1000 km (1e8 mm) runs, and every plot is written.
#[test]
fn a_coordinate_beyond_any_capture_is_refused_and_a_far_one_is_plotted() {
    let dir = tempfile::tempdir().unwrap();
    let csv = |far: &str| -> PathBuf {
        let mut t = String::from("frame,time,W_x,W_y,W_z\n");
        for k in 0..100 {
            let x = if k == 40 { far } else { "10.0" };
            t += &format!("{},{},{x},4000.0,1200.0\n", k + 1, k as f64 * 0.01);
        }
        let p = dir.path().join(format!("far{far}.csv"));
        std::fs::write(&p, t).unwrap();
        p
    };
    let out = dir.path().join("out");
    let bad = csv("1e300");
    let t = refused(
        &[
            "replay",
            "--trajectory",
            s(&bad),
            "--marker",
            "W",
            "--out",
            s(&out),
        ],
        "line 42: marker W: coordinate 1e300 mm is more than 1000 km from the origin",
    );
    assert!(t.contains("far1e300.csv"), "{t}");
    assert!(!out.exists());
    let far = csv("1e8");
    let o = robcap(&[
        "replay",
        "--trajectory",
        s(&far),
        "--marker",
        "W",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "summary.json",
        "marker_path.png",
        "centring_error.png",
        "joints.png",
    ] {
        assert!(out.join(f).exists(), "{f}: {}", text(&o));
    }
    // the hand-eye samples too
    let mut t = String::from(
        "a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg,O_x,O_y,O_z,A_x,A_y,A_z,B_x,B_y,B_z\n",
    );
    t += "0,-90,90,0,0,0,1e300,0,0,100,0,0,0,100,0\n";
    let samples = dir.path().join("samples.csv");
    std::fs::write(&samples, t).unwrap();
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml");
    refused(
        &[
            "calibrate",
            "hand-eye",
            "--samples",
            s(&samples),
            "--config",
            s(&rig),
            "--out",
            s(&dir.path().join("he.toml")),
        ],
        "line 2: O_x: 1e300 mm is more than 1000 km from the origin",
    );
}

/// A fixed array with a value too many, in each kind of settings file a person writes: the
/// follow settings, the RSI and CODA bridges' files and a dataset's plate. serde read the
/// first values and dropped the rest; now it is refused, naming the file and the line.
#[test]
fn a_fixed_array_with_a_value_too_many_is_refused_in_every_settings_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let edited = |file: &str, from: &str, to: &str| -> PathBuf {
        let t = std::fs::read_to_string(root.join(file)).unwrap();
        assert!(t.contains(from), "{from:?} not in {file}");
        let p = dir.path().join(file);
        std::fs::write(&p, t.replacen(from, to, 1)).unwrap();
        p
    };
    let follow = edited(
        "follow.toml",
        "gain = [1.0, 1.0, 0.8]",
        "gain = [1.0, 1.0, 0.8, 9.0]",
    );
    let t = refused(
        &[
            "replay",
            "--synthetic",
            "walk",
            "--duration",
            "0.5",
            "--follow",
            s(&follow),
            "--out",
            s(&out),
        ],
        "invalid length 4, expected an array of 3 values",
    );
    assert!(t.contains("follow.toml") && t.contains("line "), "{t}");
    for (command, file, from, to, needle) in [
        (
            "rsi-driver",
            "rsi.toml",
            "signs = [1, 1, 1, 1, 1, 1]",
            "signs = [1, 1, 1, 1, 1, 1, -1]",
            "invalid length 7, expected an array of 6 values",
        ),
        (
            "coda-bridge",
            "coda.toml",
            "rotation_rpy_deg = [0.0, 0.0, 0.0]",
            "rotation_rpy_deg = [0.0, 0.0, 0.0, 0.0]",
            "invalid length 4, expected an array of 3 values",
        ),
    ] {
        let p = edited(file, from, to);
        let t = refused(&[command, "--config", s(&p)], needle);
        assert!(t.contains(file) && t.contains("line "), "{t}");
    }
    let ds = small_dataset(dir.path());
    let spec = std::fs::read_to_string(ds.join("dataset.toml")).unwrap();
    let t = spec.replacen("A = [\n    100.0", "A = [\n    7.0,\n    100.0", 1);
    assert_ne!(t, spec, "{spec}");
    std::fs::write(ds.join("dataset.toml"), t).unwrap();
    let t = refused(
        &[
            "evaluate",
            "--dataset",
            s(&ds),
            "--out",
            s(&out),
            "--plate",
            "nominal",
        ],
        "invalid length 4, expected an array of 3 values",
    );
    assert!(t.contains("dataset.toml"), "{t}");
    assert!(!out.exists(), "a refused command wrote {}", out.display());
}

/// Audit H6: ROBCAP_IPC_ROOT moves every process's iceoryx2 root (so a rig can keep it in a
/// folder only its user can write), and processes with the same root talk.
#[test]
fn h6_the_iceoryx2_root_is_robcaps_own() {
    let root = tempfile::tempdir().unwrap();
    let r = format!("{}/iox", root.path().display());
    let prefix = format!("robcap-h6-{}", std::process::id());
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["daemon", "--services", &prefix])
        .env("ROBCAP_IPC_ROOT", &r)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // the daemon's services appear under its own root
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let entries = if Path::new(&r).exists() {
            tree(Path::new(&r))
        } else {
            Vec::new()
        };
        let services = entries
            .iter()
            .filter(|p| p.to_string_lossy().contains("services"))
            .count();
        if services >= 8 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no service files under {r}: {entries:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // a second daemon with the same root sees the first and is refused
    let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["daemon", "--services", &prefix])
        .env("ROBCAP_IPC_ROOT", &r)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        text(&o).contains("another daemon already drives"),
        "{}",
        text(&o)
    );
    signal(&daemon, libc::SIGINT);
    assert_eq!(wait_exit(&mut daemon, Duration::from_secs(20)), Some(0));
}

/// Audit L3: an --out that is a file, or a --summary that cannot be written, is said at the
/// start; a replay of a log finds the rig the log names.
#[test]
fn l3_output_paths_are_checked_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a_file");
    std::fs::write(&file, "").unwrap();
    let ds = small_dataset(dir.path());
    let start = Instant::now();
    refused(
        &["evaluate", "--dataset", s(&ds), "--out", s(&file)],
        "is a file, not a folder",
    );
    refused(
        &["replay", "--synthetic", "walk", "--out", s(&file)],
        "is a file, not a folder",
    );
    refused(&["volume", "--out", s(&file)], "is a file, not a folder");
    let sum = file.join("sum.json");
    refused(
        &["daemon", "--services", "robcap-l3", "--summary", s(&sum)],
        "--summary",
    );
    assert!(start.elapsed() < Duration::from_secs(20));
}

/// Audit L7: a second evaluation into the same folder leaves only its own outputs.
#[test]
fn l7_a_rerun_removes_the_outputs_it_did_not_write() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    let out = dir.path().join("out");
    let o = robcap(&["evaluate", "--dataset", s(&ds), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(out.join("transformed/gone.c3d"), b"old").unwrap();
    std::fs::write(out.join("notes.txt"), b"the user's").unwrap();
    let o = robcap(&[
        "evaluate",
        "--dataset",
        s(&ds),
        "--out",
        s(&out),
        "--calibration",
        "none",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!out.join("transformed/gone.c3d").exists());
    assert!(
        out.join("notes.txt").exists(),
        "a file robcap does not write was removed"
    );
}

/// Audit L7 in the other commands with outputs that depend on the run: a replay without
/// `--oracle` after one with it, and a smaller simulated dataset after a larger one, leave no
/// file of the earlier run beside their own (the oracle's ticks; the dropped acquisitions'
/// recordings), and touch nothing else.
#[test]
fn l7_replay_and_simulate_dataset_remove_what_an_earlier_run_left() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("replay");
    let replay = |extra: &[&str]| {
        let head = [
            "replay",
            "--synthetic",
            "walk",
            "--duration",
            "1",
            "--out",
            s(&out),
        ];
        let o = robcap(&[&head[..], extra].concat());
        assert!(o.status.success(), "{}", text(&o));
    };
    replay(&["--oracle"]);
    assert!(out.join("oracle_ticks.csv").exists());
    std::fs::write(out.join("notes.txt"), b"the user's").unwrap();
    replay(&[]);
    assert!(!out.join("oracle_ticks.csv").exists(), "a stale oracle");
    assert!(out.join("ticks.csv").exists() && out.join("notes.txt").exists());
    let ds = dir.path().join("ds");
    let sim = |n: &str| {
        let o = robcap(&["simulate-dataset", "--out", s(&ds), "--acquisitions", n]);
        assert!(o.status.success(), "{}", text(&o));
    };
    sim("4");
    std::fs::write(ds.join("trial_notes.c3d"), b"the user's").unwrap();
    sim("2");
    for k in ["mobile", "fixed", "truth"] {
        assert!(ds.join(format!("trial001_{k}.c3d")).exists(), "{k}");
        for j in [2, 3] {
            let p = ds.join(format!("trial{j:03}_{k}.c3d"));
            assert!(!p.exists(), "{} left", p.display());
        }
    }
    assert!(
        ds.join("trial_notes.c3d").exists(),
        "not a name simulate-dataset writes"
    );
}

/// Audit L10: a recording too long for C3D says to write CSV.
#[test]
fn l10_too_many_frames_for_c3d_suggests_csv() {
    let mut r = robcap::core::recording::Recording::new(100.0, vec!["A".into()]);
    for _ in 0..65536 {
        r.push_frame(&[None]);
    }
    let e = robcap::io::c3d::encode_c3d(&r).unwrap_err();
    assert!(e.contains(".csv"), "{e}");
}

/// Audit M8: a session log whose disk fills is reported while the session runs (the daemon
/// polls `failed()` each tick and logs it once) and the count of records kept is truthful.
#[test]
fn m8_a_failing_log_is_reported_and_counted_truthfully() {
    use robcap::ipc::session::SessionLog;
    /// A disk that holds `room` bytes, then answers ENOSPC.
    struct Disk {
        room: usize,
        bytes: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    }
    impl std::io::Write for Disk {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            let mut v = self.bytes.lock().unwrap();
            if v.len() + b.len() > self.room {
                return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
            }
            v.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let bytes = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let disk = Disk {
        room: 200_000,
        bytes: bytes.clone(),
    };
    let p = Path::new("full-disk.log");
    let l = SessionLog::over(disk, p, &logs::header(), 1 << 16).unwrap();
    let mut sent = 0;
    let start = Instant::now();
    while !l.failed() && start.elapsed() < Duration::from_secs(10) {
        for k in 0..100 {
            l.record(logs::tick(sent + k));
        }
        sent += 100;
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(l.failed(), "the failure was not seen while the session ran");
    let end = l.finish();
    let e = end.error.expect("the error is reported").to_string();
    assert!(
        e.contains("full-disk.log") && e.contains("disk full"),
        "{e}"
    );
    // what the summary will say is what the sink holds: whole records, none invented
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("kept.log");
    std::fs::write(&f, &*bytes.lock().unwrap()).unwrap();
    let kept = robcap::ipc::session::read(&f).unwrap();
    assert!(
        end.written > 0 && end.written as usize <= kept.records.len(),
        "{} vs {}",
        end.written,
        kept.records.len()
    );
    assert!(end.dropped + end.written < sent as u64 + 1);
}

/// Audit L2: what convert leaves out is said.
#[test]
fn l2_convert_says_analog_data_is_not_converted() {
    let dir = tempfile::tempdir().unwrap();
    let o = robcap(&["convert", "data/Vicon.c3d", s(&dir.path().join("v.c3d"))]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("analog samples per frame"),
        "{}",
        text(&o)
    );
}

/// Audit H3 (second part): a SIGKILLed launcher does not leave its processes orphaned.
#[test]
fn h3_a_killed_launcher_takes_its_processes_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let pidfile = dir.path().join("pid");
    let f = launch_file(
        dir.path(),
        &format!(
            r#"
[[process]]
name = "long"
program = "sh"
args = ["-c", "echo $$ > {}; exec sleep 60"]
"#,
            pidfile.display()
        ),
    );
    let mut c = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args(["launch", s(&f)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let until = Instant::now() + Duration::from_secs(5);
    while !pidfile.exists() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(100));
    let pid: i32 = std::fs::read_to_string(&pidfile)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    c.kill().unwrap();
    c.wait().unwrap();
    let until = Instant::now() + Duration::from_secs(5);
    // SAFETY: kill(pid, 0) only checks that the process exists
    while unsafe { libc::kill(pid, 0) } == 0 && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_ne!(
        unsafe { libc::kill(pid, 0) },
        0,
        "process {pid} outlived its launcher"
    );
}

/// Audit L6 (second part): an acquisition whose plate is degenerate in every frame is
/// rejected with the reason, not counted as used.
#[test]
fn l6_an_acquisition_without_a_usable_plate_pose_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    let fixed = ds.join("trial001_fixed.c3d");
    let (rec, _) = robcap::io::c3d::read_c3d(&fixed).unwrap();
    let (o, a) = (rec.point_index("O").unwrap(), rec.point_index("A").unwrap());
    let mut bad = robcap::core::recording::Recording::new(rec.rate_hz, rec.labels.clone());
    for f in 0..rec.n_frames() {
        let mut frame: Vec<_> = (0..rec.n_points()).map(|p| rec.sample(f, p)).collect();
        frame[a] = frame[o]; // A on O: no plate frame
        bad.push_frame(&frame);
    }
    robcap::io::c3d::write_c3d(&fixed, &bad).unwrap();
    let out = dir.path().join("o");
    let o = robcap(&["evaluate", "--dataset", s(&ds), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        report["acquisitions"]["used"], 1,
        "{}",
        report["acquisitions"]
    );
    assert!(
        report["acquisitions"]["rejected"]
            .to_string()
            .contains("no frame gives a usable plate pose"),
        "{}",
        report["acquisitions"]
    );
}

/// A followed marker that no frame has: the error names the file and the marker (or the
/// centroid's markers), for replay and tune alike, and nothing is written.
#[test]
fn a_marker_never_present_is_named_with_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("empty_wrist.csv");
    std::fs::write(
        &csv,
        "frame,time,W_x,W_y,W_z,V_x,V_y,V_z\n0,0,,,,1,2,3\n1,0.01,,,,1,2,3\n2,0.02,,,,4,5,6\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    for (command, flag, marker, needle) in [
        (
            "replay",
            "--trajectory",
            "W",
            "empty_wrist.csv: marker W is never present",
        ),
        (
            "replay",
            "--trajectory",
            "V,W",
            "empty_wrist.csv: the centroid of V, W is never present",
        ),
        (
            "tune",
            "--trajectories",
            "W",
            "empty_wrist.csv: marker W is never present",
        ),
    ] {
        refused(
            &[command, flag, s(&csv), "--marker", marker, "--out", s(&out)],
            needle,
        );
    }
    assert!(!out.exists());
}

/// `tune --weights`: every weight of `[score]` is checked when loaded — a NaN, infinite or
/// negative one (which would reward what it should penalise) is refused by file, table and
/// key before any work.
#[test]
fn tune_weights_are_checked_when_loaded() {
    let shipped =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/tune.toml")).unwrap();
    let cases = [
        (
            "in_nominal = 1.0",
            "in_nominal = nan",
            "[score] in_nominal = NaN",
        ),
        (
            "oscillation = 0.05",
            "oscillation = -1",
            "[score] oscillation = -1",
        ),
        (
            "behind_still_inside = 10.0",
            "behind_still_inside = inf",
            "[score] behind_still_inside = inf",
        ),
        (
            "aggressive_above = 0.9",
            "aggressive_above = 1.5",
            "[score] aggressive_above = 1.5",
        ),
    ];
    for (from, to, needle) in cases {
        let dir = tempfile::tempdir().unwrap();
        let w = dir.path().join("weights.toml");
        assert!(shipped.contains(from), "{from:?} not in tune.toml");
        std::fs::write(&w, shipped.replacen(from, to, 1)).unwrap();
        let out = dir.path().join("out");
        let t = refused(
            &[
                "tune",
                "--synthetic",
                "jump",
                "--duration",
                "0.5",
                "--marker",
                "W",
                "--budget",
                "2",
                "--weights",
                s(&w),
                "--out",
                s(&out),
            ],
            needle,
        );
        assert!(t.contains("weights.toml"), "{t}");
        assert!(!out.exists(), "{to}: wrote {out:?}");
    }
}

/// A pipe whose reader has already left: every write to it fails with EPIPE (Rust ignores
/// SIGPIPE, so the write returns the error rather than killing the process).
fn closed_pipe() -> std::os::fd::OwnedFd {
    use std::os::fd::FromRawFd;
    let mut fds = [0 as libc::c_int; 2];
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    unsafe {
        libc::close(fds[0]);
        std::os::fd::OwnedFd::from_raw_fd(fds[1])
    }
}

/// H3's class beyond the daemon: a command read through `| head -1`, or started from a
/// terminal since closed, has no stdout or stderr to write to. It used to panic at its next
/// line (exit 101): `tune` lost its whole search and wrote nothing, `replay` died after its
/// files. Now the text is dropped, the work and every output file are kept, and the exit
/// code is the command's own (0 done, 1 refused).
#[test]
fn h3_a_closed_stdout_and_stderr_lose_no_work() {
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_robcap"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(args)
            .stdout(Stdio::from(closed_pipe()))
            .stderr(Stdio::from(closed_pipe()))
            .status()
            .unwrap()
            .code()
    };
    let tune = dir.path().join("tune");
    let replay = dir.path().join("replay");
    let csv = dir.path().join("vicon.csv");
    let cases: [(&[&str], &Path, &[&str]); 3] = [
        (
            &[
                "tune",
                "--synthetic",
                "reaching",
                "--duration",
                "3",
                "--budget",
                "4",
                "-v",
            ],
            &tune,
            &[
                "best.toml",
                "report.json",
                "evaluations.csv",
                "objective.png",
                "cases.png",
            ],
        ),
        (
            &[
                "replay",
                "--synthetic",
                "walk",
                "--duration",
                "3",
                "--oracle",
                "-v",
            ],
            &replay,
            &[
                "summary.json",
                "ticks.csv",
                "oracle_ticks.csv",
                "marker_path.png",
            ],
        ),
        (&["convert", "data/Vicon.c3d", s(&csv)], &csv, &[]),
    ];
    for (args, out, files) in cases {
        let mut a = args.to_vec();
        if !files.is_empty() {
            a.extend(["--out", s(out)]);
        }
        assert_eq!(run(&a), Some(0), "{a:?}");
        for f in files {
            assert!(out.join(f).is_file(), "{a:?}: {f} written");
        }
        assert!(out.exists(), "{a:?}");
    }
    // a refusal keeps its exit code rather than a panic's
    assert_eq!(
        run(&[
            "replay",
            "--synthetic",
            "walk",
            "--duration",
            "0",
            "--out",
            s(&replay)
        ]),
        Some(1)
    );
}

/// Commands that write into `--out` (given `--out` after these arguments), each with one of
/// the files it writes there; `replay --oracle` plans for seconds before it writes anything.
fn commands_with_out(dataset: &str) -> Vec<(&'static str, Vec<&str>)> {
    vec![
        (
            "ticks.csv",
            vec![
                "replay",
                "--synthetic",
                "walk",
                "--duration",
                "20",
                "--oracle",
            ],
        ),
        (
            "best.toml",
            vec![
                "tune",
                "--synthetic",
                "reaching",
                "--duration",
                "3",
                "--budget",
                "4",
            ],
        ),
        ("table1.md", vec!["evaluate", "--dataset", dataset]),
        (
            "dataset.toml",
            vec!["simulate-dataset", "--acquisitions", "2"],
        ),
        (
            "paper/transformed/trial000_mobile.c3d",
            vec!["demo-evaluate"],
        ),
        ("volume.json", vec!["volume", "--voxel", "0.5"]),
    ]
}

/// An output folder where nothing can be made is refused before any work: `replay --oracle`
/// used to plan its oracle (seconds to a minute) and only then fail to write summary.json.
/// Under a file, and under /proc (where even root cannot make a file); nothing is created.
#[test]
fn an_output_folder_that_cannot_be_written_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    let a_file = dir.path().join("a_file");
    std::fs::write(&a_file, "x").unwrap();
    let under_file = a_file.join("out");
    let before = tree(dir.path());
    for out in [under_file.as_path(), Path::new("/proc/robcap-no-such/out")] {
        let o = s(out);
        for (_, mut args) in commands_with_out(s(&ds)) {
            args.extend(["--out", o]);
            let r = robcap(&args);
            let t = text(&r);
            assert_eq!(r.status.code(), Some(1), "{args:?}: {t}");
            assert!(
                t.contains("--out") && t.contains("cannot be"),
                "{args:?}: {t}"
            );
            assert!(
                r.stdout.is_empty(),
                "{args:?}: no work before the refusal: {t}"
            );
        }
    }
    assert_eq!(tree(dir.path()), before, "nothing is created");
}

/// A folder where a command writes a file of its name (`ticks.csv/`, planted or left by a
/// mistake): the outputs are written last, through a rename, so the command did all its
/// work and then failed on that one output. Each command now refuses such an `--out` at
/// the start, naming the folder, with nothing run or written.
#[test]
fn a_folder_named_as_an_output_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let ds = small_dataset(dir.path());
    for (n, (planted, args)) in commands_with_out(s(&ds)).into_iter().enumerate() {
        let out = dir.path().join(format!("out{n}"));
        let folder = out.join(planted);
        std::fs::create_dir_all(&folder).unwrap();
        let mut args = args;
        args.extend(["--out", s(&out)]);
        let r = robcap(&args);
        let t = text(&r);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {t}");
        assert!(
            t.contains("holds a folder named as an output file") && t.contains(s(&folder)),
            "{args:?}: {t}"
        );
        assert!(
            r.stdout.is_empty(),
            "{args:?}: no work before the refusal: {t}"
        );
        assert!(
            tree(&out).is_empty() && folder.is_dir(),
            "{args:?}: nothing written"
        );
    }
}

/// The output checks have no side effects: a command refused after them (here for a
/// settings file that does not exist) leaves no folder behind, not even the ones its
/// `--summary` or `--out` would have needed.
#[test]
fn a_refused_command_leaves_no_output_folder_behind() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.toml");
    let summary = dir.path().join("a/b/summary.json");
    let out = dir.path().join("c/d");
    for args in [
        vec![
            "daemon",
            "--services",
            "robcap-nofolder",
            "--summary",
            s(&summary),
            "--follow",
            s(&missing),
        ],
        vec![
            "replay",
            "--synthetic",
            "walk",
            "--out",
            s(&out),
            "--follow",
            s(&missing),
        ],
    ] {
        let r = robcap(&args);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {}", text(&r));
        assert!(text(&r).contains("missing.toml"), "{args:?}: {}", text(&r));
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        assert!(left.is_empty(), "{args:?} left {left:?}");
    }
}

/// M12's class for inputs: a file with no end to read to. A recording, a settings file, a
/// dataset, a session log or hand-eye samples that is a device (`/dev/zero` under a
/// recording's name) grew the reader's memory without bound (12 GB in 20 s) and a named pipe
/// blocked it; every reader now takes only a regular file and says what the path is. The kind
/// is that of the file opened (non-blocking), not of the name looked at before opening it.
#[test]
fn m12_an_input_with_no_end_is_refused_by_its_kind() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for name in ["zero.c3d", "zero.csv"] {
        std::os::unix::fs::symlink("/dev/zero", d.join(name)).unwrap();
    }
    let fifo = d.join("pipe.csv");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    // a socket cannot be opened at all: it is named by its kind, not "no such device"
    let socket = d.join("socket.c3d");
    let _listener = std::os::unix::net::UnixListener::bind(&socket).unwrap();
    let ds = d.join("ds");
    std::fs::create_dir(&ds).unwrap();
    std::os::unix::fs::symlink("/dev/zero", ds.join("dataset.toml")).unwrap();
    let out = d.join("out");
    let (zc3d, zcsv) = (d.join("zero.c3d"), d.join("zero.csv"));
    let (exported, handeye) = (d.join("e.csv"), d.join("h.toml"));
    let recordings = [
        (&zc3d, "a device"),
        (&zcsv, "a device"),
        (&fifo, "a named pipe"),
        (&socket, "a socket"),
    ];
    let mut cases: Vec<(Vec<&str>, &str)> = recordings
        .iter()
        .map(|(p, kind)| {
            let args = vec![
                "replay",
                "--trajectory",
                s(p),
                "--marker",
                "W",
                "--out",
                s(&out),
            ];
            (args, *kind)
        })
        .collect();
    cases.extend([
        (
            vec![
                "replay",
                "--synthetic",
                "walk",
                "--follow",
                s(&fifo),
                "--out",
                s(&out),
            ],
            "a named pipe",
        ),
        (
            vec![
                "replay",
                "--synthetic",
                "walk",
                "--config",
                "/dev/zero",
                "--out",
                s(&out),
            ],
            "a device",
        ),
        (
            vec!["evaluate", "--dataset", s(&ds), "--out", s(&out)],
            "a device",
        ),
        (
            vec!["export", "/dev/zero", "--out", s(&exported)],
            "a device",
        ),
        (
            vec![
                "calibrate",
                "hand-eye",
                "--samples",
                s(&zcsv),
                "--out",
                s(&handeye),
            ],
            "a device",
        ),
    ]);
    for (args, kind) in cases {
        let t = refused(&args, kind);
        assert!(
            t.contains("not a file with an end to read to"),
            "{args:?}: {t}"
        );
    }
    assert!(!out.exists());
}

/// A `--summary` that names a folder is refused at the start: its temporary sibling could be
/// made, so the check passed, and the summary was lost at exit, after the whole session.
#[test]
fn a_summary_that_names_a_folder_is_refused_at_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let d = s(dir.path());
    let mocap = [
        "sim-mocap",
        "--trajectory",
        "data/Vicon.c3d",
        "--marker",
        "WRIST",
    ];
    for (cmd, flag) in [
        (&["daemon"][..], "--summary"),
        (&["sim-driver"], "--summary"),
        (&mocap, "--summary"),
        (&mocap, "--truth-csv"),
        (&["rsi-driver"], "--summary"),
        (&["coda-bridge"], "--summary"),
    ] {
        let mut cmd = cmd.to_vec();
        cmd.extend(["--services", "robcap-summary-dir", flag, d]);
        refused(&cmd, "is a folder, not a file to write");
    }
}

/// H6's root, when it cannot mean one folder for every process: a relative path (each
/// process resolves it from where it starts), a file, or bytes that are not UTF-8 (it was
/// ignored, and the process fell back to the shared /tmp/iceoryx2) are refused naming the
/// variable; an empty value is unset.
#[test]
fn h6_a_root_that_is_not_one_folder_for_every_process_is_refused() {
    use std::os::unix::ffi::OsStrExt;
    let run = |root: &std::ffi::OsStr| {
        let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
            .args([
                "command",
                "enable",
                "--services",
                "robcap-h6-root",
                "--wait-ms",
                "50",
            ])
            .env("ROBCAP_IPC_ROOT", root)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1));
        text(&o)
    };
    for (root, why) in [
        (&b"relative/iox"[..], "not an absolute folder"),
        (b"/etc/passwd", "is a file, not a folder"),
        (b"/tmp/\xff", "not UTF-8"),
    ] {
        let t = run(std::ffi::OsStr::from_bytes(root));
        assert!(t.contains("ROBCAP_IPC_ROOT") && t.contains(why), "{t}");
    }
    // unset: no daemon on these services, said as such
    assert!(run(std::ffi::OsStr::new("")).contains("no daemon runs on these services"));
}

/// L3's class: a RUST_LOG that is set but is not a filter was replaced by the default level
/// without a word; the run goes on at the default, and says why.
#[test]
fn l3_a_rust_log_that_is_not_a_filter_is_said() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .args([
            "replay",
            "--synthetic",
            "walk",
            "--duration",
            "1",
            "--out",
            s(dir.path()),
        ])
        .env("RUST_LOG", "[[[")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("RUST_LOG=\"[[[\" is not a log filter") && e.contains("logging at info"),
        "{e}"
    );
}

/// A `--services` prefix iceoryx2 takes but no peer would type the same way (empty, with a
/// space a shell or launch file splits, with a slash, too long) is refused by every command
/// that opens services, before any service is made.
#[test]
fn a_services_prefix_outside_the_documented_characters_is_refused() {
    let long = "p".repeat(101);
    for prefix in ["", "a b", "x/y", "ü", long.as_str()] {
        for cmd in [
            &["daemon"][..],
            &["command", "enable"],
            &["sim-driver"],
            &["rsi-driver"],
            &["coda-bridge"],
        ] {
            let mut args = cmd.to_vec();
            args.extend(["--services", prefix]);
            let o = robcap(&args);
            let t = text(&o);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {t}");
            assert!(
                t.contains("a prefix is 1 to 100 letters, digits"),
                "{args:?}: {t}"
            );
        }
    }
}
