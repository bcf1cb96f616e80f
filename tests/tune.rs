//! `robcap tune` as a user runs it: a small search on the bundled recording with a
//! synthetic subject kept apart for validation — deterministic for a seed, never worse than
//! where it started, its best.toml loadable by --follow, every evaluation recorded.

use std::path::Path;

use robcap::core::recording::{Recording, Sample};

mod common;
use common::robcap;

/// A synthetic reaching subject as a CSV recording (marker "WRIST").
fn synthetic(path: &Path) {
    let t = robcap::sim::subject::reaching(100.0, 8.0, 3);
    let mut rec = Recording::new(t.rate_hz, vec!["WRIST".into()]);
    for p in &t.positions {
        rec.push_frame(&[p.map(|p| Sample {
            position: p,
            residual: 0.001,
        })]);
    }
    robcap::io::write_recording(path, &rec).unwrap();
}

fn tune(out: &Path, val: &Path, seed: &str) -> (String, serde_json::Value) {
    let o = robcap(&[
        "tune",
        "--trajectories",
        "data/Vicon.c3d",
        "--validate",
        val.to_str().unwrap(),
        "--marker",
        "WRIST",
        "--budget",
        "24",
        "--seed",
        seed,
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let j =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    (text, j)
}

#[test]
fn a_small_search_is_deterministic_keeps_its_best_and_its_result_loads() {
    let dir = tempfile::tempdir().unwrap();
    let val = dir.path().join("reach.csv");
    synthetic(&val);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let (text, j) = tune(&a, &val, "7");
    let (_, j2) = tune(&b, &val, "7");
    // the same seed: the same evaluations and the same best
    assert_eq!(
        std::fs::read_to_string(a.join("best.toml")).unwrap(),
        std::fs::read_to_string(b.join("best.toml")).unwrap()
    );
    assert_eq!(
        std::fs::read_to_string(a.join("evaluations.csv")).unwrap(),
        std::fs::read_to_string(b.join("evaluations.csv")).unwrap()
    );
    assert_eq!(j["best"], j2["best"]);
    // the result is the lowest score evaluated (or the start, had none been lower): the
    // CSV's scores are an independent record of every evaluation
    let s = |v: &serde_json::Value| v["score"].as_f64().unwrap();
    let csv = std::fs::read_to_string(a.join("evaluations.csv")).unwrap();
    let lowest = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[3].is_empty().then(|| f[2].parse::<f64>().unwrap())
        })
        .fold(f64::INFINITY, f64::min);
    let best = s(&j["best"]["training"]);
    let base = s(&j["baseline"]["training"]);
    assert!(
        (best - lowest.min(base)).abs() < 1e-5,
        "best {best}, lowest evaluated {lowest}, start {base}"
    );
    // and on this recording the search does find better than the shipped defaults
    assert!(best < base, "{text}");
    // validation is scored apart, on the recording kept apart
    assert_eq!(
        j["best"]["validation"]["cases"].as_array().unwrap().len(),
        1
    );
    assert!(j["validation"]["cases"][0]["name"]
        .as_str()
        .unwrap()
        .contains("reach.csv"));
    assert_eq!(j["seed"], 7);
    // every evaluation is in the CSV (header + one row each)
    assert_eq!(
        csv.lines().count() as u64,
        1 + j["evaluations"].as_u64().unwrap()
    );
    assert!(j["evaluations"].as_u64().unwrap() >= 20);
    for f in ["objective.png", "cases.png"] {
        assert_eq!(&std::fs::read(a.join(f)).unwrap()[..4], b"\x89PNG");
    }
    // best.toml is a follow configuration replay accepts as it is
    let r = robcap(&[
        "replay",
        "--trajectory",
        "data/Vicon.c3d",
        "--marker",
        "Daphnee:WRIST",
        "--follow",
        a.join("best.toml").to_str().unwrap(),
        "--out",
        dir.path().join("replay").to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn tune_refuses_validation_on_a_training_recording_and_unknown_markers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = robcap(&[
        "tune",
        "--trajectories",
        "data/Vicon.c3d",
        "--validate",
        "data/Vicon.c3d",
        "--marker",
        "WRIST",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("kept apart"));
    let o = robcap(&[
        "tune",
        "--trajectories",
        "data/Vicon.c3d",
        "--marker",
        "NOSE",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("NOSE") && e.contains("Vicon.c3d"), "{e}");
}

/// `--marker` names a marker in recordings: needed with --trajectories or --validate, not
/// for synthetic subjects alone.
#[test]
fn the_marker_is_asked_for_only_with_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = robcap(&[
        "tune",
        "--synthetic",
        "jump",
        "--duration",
        "0.5",
        "--budget",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("best.toml").exists());
    for recordings in [
        &["--trajectories", "data/Vicon.c3d"][..],
        &["--synthetic", "jump", "--validate", "data/Vicon.c3d"][..],
    ] {
        let mut args = vec!["tune"];
        args.extend_from_slice(recordings);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let o = robcap(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("--marker"), "{args:?}: {e}");
    }
}

#[test]
fn synthetic_validation_subjects_are_other_subjects_than_the_training_ones() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = robcap(&[
        "tune",
        "--synthetic",
        "reaching,sprint-away",
        "--speed",
        "1,2",
        "--validate-synthetic",
        "reaching,sprint-across",
        "--validate-speed",
        "1.5,3",
        "--duration",
        "4",
        "--marker",
        "WRIST",
        "--budget",
        "8",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(j["validation_seed"], 8);
    let val = j["validation"]["cases"]
        .as_array()
        .expect("validation cases");
    let names: Vec<&str> = val.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "synthetic Reaching (seed 8)",
            "synthetic SprintAcross 1.5 m/s (seed 8)",
            "synthetic SprintAcross 3 m/s (seed 8)"
        ]
    );
    let train = j["best"]["training"]["cases"].as_array().unwrap();
    let names: Vec<&str> = train.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "synthetic Reaching",
            "synthetic SprintAway 1 m/s",
            "synthetic SprintAway 2 m/s"
        ]
    );
    // another seed draws another reaching subject: its score is not the training one's
    assert_ne!(
        train[0]["centring_error_mean_mm"],
        val[0]["centring_error_mean_mm"]
    );
    // a speed no sprint has is refused, naming its flag
    let o = robcap(&[
        "tune",
        "--synthetic",
        "sprint-away",
        "--validate-synthetic",
        "sprint-away",
        "--validate-speed",
        "1,0",
        "--marker",
        "WRIST",
        "--out",
        dir.path().join("q").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--validate-speed") && e.contains("0.1 to 12"),
        "{e}"
    );
    // the jump has no randomness: at the training's duration it is the same subject
    let o = robcap(&[
        "tune",
        "--synthetic",
        "jump",
        "--validate-synthetic",
        "jump",
        "--duration",
        "4",
        "--marker",
        "WRIST",
        "--out",
        dir.path().join("p").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--validate-synthetic") && e.contains("kept apart"),
        "{e}"
    );
}

/// The same subject twice is refused before anything runs, however it was given: one
/// recording under two names (a copy, or a folder that holds it) in training, a copy of a
/// training recording for validation, a speed listed twice. Each would count twice in the
/// score, or validate nothing.
#[test]
fn the_same_subject_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/Vicon.c3d");
    let copy = dir.path().join("copy.c3d");
    std::fs::copy(&src, &copy).unwrap();
    let folder = dir.path().join("folder");
    std::fs::create_dir(&folder).unwrap();
    std::fs::copy(&src, folder.join("Vicon.c3d")).unwrap();
    let (src, copy, folder) = (
        src.to_str().unwrap(),
        copy.to_str().unwrap(),
        folder.to_str().unwrap(),
    );
    let out = dir.path().join("out");
    for (args, flag, needle) in [
        (
            vec!["--trajectories", src, copy],
            "--trajectories",
            "it would count twice",
        ),
        (
            vec!["--trajectories", folder, src],
            "--trajectories",
            "it would count twice",
        ),
        (
            vec!["--trajectories", src, "--validate", copy],
            "--validate",
            "kept apart",
        ),
        (
            vec![
                "--synthetic",
                "sprint-away",
                "--speed",
                "1,1",
                "--duration",
                "2",
            ],
            "--synthetic",
            "it would count twice",
        ),
    ] {
        let head = [
            "tune",
            "--marker",
            "WRIST",
            "--budget",
            "2",
            "--out",
            out.to_str().unwrap(),
        ];
        let o = robcap(&[&head[..], &args[..]].concat());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} accepted");
        assert!(
            e.contains(flag) && e.contains("same subject") && e.contains(needle),
            "{args:?}: {e}"
        );
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

#[test]
fn a_candidate_that_loses_to_standing_still_pays_for_it() {
    use robcap::control::FollowConfig;
    use robcap::pipeline::replay::metrics;
    use robcap::pipeline::tune::{score, Case, Weights};
    use robcap::sim::closed_loop::{run, LoopOptions};
    let rig = robcap::config::rig::load_rig(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml"),
    )
    .unwrap();
    let only = Weights {
        in_nominal: 0.0,
        centring_mean_m: 0.0,
        centring_p95_m: 0.0,
        visible: 0.0,
        aggressiveness: 0.0,
        near_limits: 0.0,
        oscillation: 0.0,
        behind_still_inside: 10.0,
        behind_still_centring: 1.0,
        ..Weights::default()
    };
    let cfg = FollowConfig::default();
    // the jump (following centres worse than standing still) and reaching (better)
    for (name, t) in [
        ("jump", robcap::sim::subject::jumps(250.0, 6.0)),
        ("reaching", robcap::sim::subject::reaching(250.0, 6.0, 1)),
    ] {
        let traj = robcap::sim::subject::placed(&rig, t, None).unwrap();
        let follow = metrics(
            &rig,
            &traj,
            &run(&rig, &cfg, &traj, &LoopOptions::default()),
        );
        let still = metrics(
            &rig,
            &traj,
            &run(
                &rig,
                &cfg,
                &traj,
                &LoopOptions {
                    follow: false,
                    ..LoopOptions::default()
                },
            ),
        );
        let expected = 10.0 * (still.in_nominal_fraction - follow.in_nominal_fraction).max(0.0)
            + (follow.centring_error_mm.mean / still.centring_error_mm.mean - 1.0).max(0.0);
        let case = Case::new(&rig, name.into(), traj);
        let s = score(&rig, &cfg, std::slice::from_ref(&case), &only, 0.03);
        assert!(
            (s.score - expected).abs() < 1e-12,
            "{name}: {} vs {expected}",
            s.score
        );
        if name == "jump" {
            assert!(
                s.score > 0.0,
                "following centres the jump worse: {}",
                s.score
            );
        } else {
            assert_eq!(s.score, 0.0, "following beats standing still on reaching");
        }
    }
}

#[test]
fn tune_and_replay_measure_a_subject_against_the_same_oracle() {
    // the oracle is a local optimum of where its plan starts: tune must plan it as replay
    // does (from standing still and from the controller's own trajectory) for both to hold
    // a case to the same yardstick
    // two subjects: each case of tune must carry its own oracle
    let dir = tempfile::tempdir().unwrap();
    let common = ["--speed", "2.5", "--duration", "12", "--oracle"];
    let t = dir.path().join("t");
    let mut tune = vec!["tune", "--budget", "2", "--out", t.to_str().unwrap()];
    tune.extend(["--synthetic", "sprint-towards,sprint-away"]);
    tune.extend(common);
    let o = robcap(&tune);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let report = read(&t.join("report.json"));
    for (kind, name) in [
        ("sprint-towards", "synthetic SprintTowards 2.5 m/s"),
        ("sprint-away", "synthetic SprintAway 2.5 m/s"),
    ] {
        let r = dir.path().join(kind);
        let mut replay = vec!["replay", "--out", r.to_str().unwrap(), "--synthetic", kind];
        replay.extend(common);
        let o = robcap(&replay);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let tuned = &report["oracle"][name];
        let replayed = &read(&r.join("summary.json"))["oracle"];
        assert_eq!(
            tuned["in_nominal_fraction"], replayed["in_nominal_fraction"],
            "{name}"
        );
        assert_eq!(
            tuned["centring_error_mm"], replayed["centring_error_mm"],
            "{name}"
        );
    }
}

/// A folder of recordings loses nothing silently: an entry named as a recording that is not
/// a readable file (a dangling link, a folder) is refused by name before anything runs,
/// where it used to be passed over and the score computed without it.
#[test]
fn a_recording_in_a_folder_that_cannot_be_read_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("recordings");
    std::fs::create_dir(&folder).unwrap();
    synthetic(&folder.join("a.csv"));
    let out = dir.path().join("o");
    let run = || {
        robcap(&[
            "tune",
            "--trajectories",
            folder.to_str().unwrap(),
            "--marker",
            "WRIST",
            "--budget",
            "4",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    for (name, make) in [
        (
            "gone.c3d",
            Box::new(|p: &Path| std::os::unix::fs::symlink("/nonexistent/gone.c3d", p).unwrap())
                as Box<dyn Fn(&Path)>,
        ),
        (
            "more.CSV",
            Box::new(|p: &Path| std::fs::create_dir(p).unwrap()),
        ),
    ] {
        let bad = folder.join(name);
        make(&bad);
        let o = run();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}: {e}");
        assert!(
            e.contains(name) && e.contains("not a file that can be read"),
            "{e}"
        );
        assert!(!out.exists(), "{name}: nothing is written");
        std::fs::remove_file(&bad)
            .or_else(|_| std::fs::remove_dir(&bad))
            .unwrap();
    }
    // what remains is one readable recording, and the folder runs
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("report.json").is_file());
}
