//! `robcap bench latency` as a user runs it: a short run writes a complete and consistent
//! report (the CI smoke run: no timing is asserted, only that every figure is there, counts
//! agree and percentiles are ordered), and its flags are checked.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

mod common;
use common::robcap;

fn figure_is_consistent(name: &str, v: &Value) -> u64 {
    let f = |k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("{name}.{k} missing in {v}"))
    };
    let (p50, p99, p999, max) = (f("p50_us"), f("p99_us"), f("p999_us"), f("max_us"));
    assert!(
        0.0 <= p50 && p50 <= p99 && p99 <= p999 && p999 <= max * (1.0 + 1e-3),
        "{name}: percentiles out of order: {v}"
    );
    v["samples"]
        .as_u64()
        .unwrap_or_else(|| panic!("{name}.samples missing"))
}

#[test]
fn a_short_bench_latency_writes_a_complete_consistent_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let o = robcap(&[
        "bench",
        "latency",
        "--duration",
        "4",
        "--rate",
        "250",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "bench latency failed: {stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let j: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).unwrap()).unwrap();
    // the keys the issue and docs name
    for k in [
        "rate_hz",
        "duration_s",
        "samples",
        "deadline_misses",
        "machine",
        "stages",
        "loop",
        "cycle_reply",
        "rsi_reply",
        "jitter",
    ] {
        assert!(j.get(k).is_some(), "latency.json lacks {k}: {j}");
    }
    assert_eq!(j["rate_hz"], 250.0);
    assert!(j["machine"]["cores"].as_u64().unwrap() >= 1);
    assert!(j["machine"]["preempt_rt"].is_boolean());
    assert!(j["rsi_reply"].is_null(), "no RSI driver ran");
    let samples = j["samples"].as_u64().unwrap();
    let duration = j["duration_s"].as_f64().unwrap();
    // about rate × duration cycles (a VM may stall; never more than the clock allows)
    assert!(
        samples > 0 && (samples as f64) <= 250.0 * duration + 2.0,
        "{samples} cycles in {duration} s"
    );
    let misses = j["deadline_misses"].as_u64().unwrap();
    let replies = figure_is_consistent("cycle_reply", &j["cycle_reply"]);
    // every cycle either got its reply in time or was a miss (the first answered cycle
    // starts the measurement and is not itself a sample)
    assert!(
        replies + misses <= samples && replies + misses + 2 >= samples,
        "{replies} replies + {misses} misses vs {samples} cycles"
    );
    let frames = figure_is_consistent("loop", &j["loop"]);
    assert!(
        frames > 0 && frames <= replies,
        "{frames} marker frames answered, {replies} cycles"
    );
    figure_is_consistent("jitter", &j["jitter"]);
    let mut ticks = None;
    for st in [
        "drain",
        "estimator",
        "kinematics",
        "qp",
        "ruckig",
        "braking_check",
        "publish",
        "tick",
    ] {
        let n = figure_is_consistent(st, &j["stages"][st]);
        assert!(n >= replies, "stage {st}: {n} samples, {replies} replies");
        if st == "tick" {
            ticks = Some(n);
        }
    }
    // a stage is part of the tick: it cannot take longer than the whole at the median
    let tick_p50 = j["stages"]["tick"]["p50_us"].as_f64().unwrap();
    for st in ["estimator", "kinematics", "qp", "ruckig", "braking_check"] {
        assert!(
            j["stages"][st]["p50_us"].as_f64().unwrap() <= tick_p50,
            "{st}"
        );
    }
    assert!(ticks.unwrap() >= samples - misses);
    // the table is printed and written; the plot is a PNG
    let table = std::fs::read_to_string(out.join("latency.txt")).unwrap();
    assert!(
        stdout.contains(table.trim_end()),
        "the printed table is the file"
    );
    for row in ["cycle_reply", "loop", "jitter", "stage qp", "stage tick"] {
        assert!(table.contains(row), "table lacks {row}:\n{table}");
    }
    let png = std::fs::read(out.join("latency.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(Path::new(&out.join("daemon_summary.json")).exists());
    assert!(Path::new(&out.join("daemon.log")).exists());
}

#[test]
fn bench_latency_refuses_bad_flags_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    for (args, flag) in [
        (vec!["--rate", "0"], "--rate"),
        (vec!["--rate", "5000"], "--rate"),
        (vec!["--duration", "0.1"], "--duration"),
        (vec!["--fifo", "120"], "--fifo"),
        (vec!["--cpu", "4096"], "--cpu"),
        (vec!["--driver", "rsi", "--rate", "1000"], "--rate"),
    ] {
        let mut a = vec!["bench", "latency", "--out", out.to_str().unwrap()];
        a.extend(args.iter());
        let o = robcap(&a);
        assert!(!o.status.success(), "{args:?} accepted");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(flag), "{args:?}: {e}");
    }
}

#[test]
fn bench_latency_stops_with_the_daemons_error_when_the_daemon_cannot_start() {
    // a config folder whose follow.toml the daemon refuses: the bench must not wait for
    // services that never come, and must say which child failed and why
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("config");
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    copy_dir(&src, &config);
    std::fs::write(
        config.join("follow.toml"),
        "gain = [1.0, 1.0]\nno_such_key = 3\n",
    )
    .unwrap();
    let out = dir.path().join("b");
    // before the fix it waited for ever: a hang must fail the test, not stall CI (the bound
    // is whether it ends at all, not how fast: it ends in well under a second)
    let mut child = Command::new(env!("CARGO_BIN_EXE_robcap"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["bench", "latency", "--duration", "2", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(120) {
            let _ = child.kill();
            panic!("bench latency still waiting 120 s after its daemon exited");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("daemon") && e.contains("follow.toml"), "{e}");
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}
