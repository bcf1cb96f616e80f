//! The `robcap` binary as a user runs it.

use std::path::Path;

mod common;
use common::robcap;

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn help_explains_the_commands() {
    let o = robcap(&["--help"]);
    assert!(o.status.success());
    let t = text(&o);
    for cmd in ["evaluate", "simulate-dataset", "convert", "demo"] {
        assert!(t.contains(cmd), "{t}");
    }
    let t = text(&robcap(&["evaluate", "--help"]));
    assert!(
        t.contains("--basis") && t.contains("--calibration") && t.contains("--nc"),
        "{t}"
    );
}

/// A command that takes a subject in several ways names every way when none is given (it
/// named only `--trajectory` and `--marker`, as if a recording were the only subject), and
/// a recording without its marker still asks for the marker.
#[test]
fn a_missing_subject_names_every_way_to_give_one() {
    for (args, ways) in [
        (
            &["replay"][..],
            &["--trajectory", "--synthetic", "--log"][..],
        ),
        (&["tune"][..], &["--trajectories", "--synthetic"][..]),
    ] {
        let o = robcap(args);
        assert_eq!(o.status.code(), Some(2));
        let t = text(&o);
        let line = t
            .lines()
            .find(|l| l.trim_start().starts_with("<--"))
            .unwrap_or_else(|| panic!("{args:?}: no line naming the alternatives: {t}"));
        for w in ways {
            assert!(line.contains(w), "{args:?}: {w} not in {line:?}");
        }
    }
    let o = robcap(&["replay", "--trajectory", "data/Vicon.c3d", "--out", "x"]);
    assert!(text(&o).contains("--marker <MARKER>"), "{}", text(&o));
}

#[test]
fn missing_dataset_is_a_clear_error() {
    let o = robcap(&[
        "evaluate",
        "--dataset",
        "/nonexistent/ds",
        "--out",
        "/tmp/robcap-nowhere",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("/nonexistent/ds/dataset.toml"),
        "{}",
        text(&o)
    );
}

#[test]
fn simulation_is_deterministic_and_evaluation_writes_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for d in [&a, &b] {
        let o = robcap(&[
            "simulate-dataset",
            "--out",
            d.to_str().unwrap(),
            "--acquisitions",
            "3",
            "--frames",
            "400",
            "--seed",
            "7",
        ]);
        assert!(o.status.success(), "{}", text(&o));
    }
    for f in [
        "dataset.toml",
        "trial000_mobile.c3d",
        "trial001_fixed.c3d",
        "trial002_truth.c3d",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between identical runs"
        );
    }
    let out = dir.path().join("out");
    let o = robcap(&[
        "evaluate",
        "--dataset",
        a.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--paper",
        "--nc",
        "150",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("basis=paper") && t.contains("nc=150") && t.contains("Table I"),
        "{t}"
    );
    assert!(Path::new(&out.join("report.json")).exists());
}

#[test]
fn convert_round_trips_c3d_through_csv() {
    let dir = tempfile::tempdir().unwrap();
    let src = concat!(env!("CARGO_MANIFEST_DIR"), "/data/Vicon.c3d");
    let csv = dir.path().join("v.csv");
    let back = dir.path().join("v.c3d");
    assert!(robcap(&["convert", src, csv.to_str().unwrap()])
        .status
        .success());
    assert!(
        robcap(&["convert", csv.to_str().unwrap(), back.to_str().unwrap()])
            .status
            .success()
    );
    let (a, _) = robcap::io::c3d::read_c3d(Path::new(src)).unwrap();
    let (b, _) = robcap::io::c3d::read_c3d(&back).unwrap();
    assert_eq!(a.labels, b.labels);
    assert!((a.rate_hz - b.rate_hz).abs() < 1e-6);
    for f in 0..a.n_frames() {
        for p in 0..a.n_points() {
            match (a.position(f, p), b.position(f, p)) {
                (None, None) => {}
                (Some(x), Some(y)) => assert!((x - y).norm() < 1e-6),
                _ => panic!("presence differs at {f},{p}"),
            }
        }
    }
    let o = robcap(&["convert", src, dir.path().join("v.xyz").to_str().unwrap()]);
    assert!(
        !o.status.success() && text(&o).contains("unknown recording format"),
        "{}",
        text(&o)
    );
}

#[test]
fn replay_writes_its_summary_and_is_byte_identical_twice() {
    let dir = tempfile::tempdir().unwrap();
    let src = concat!(env!("CARGO_MANIFEST_DIR"), "/data/Vicon.c3d");
    let rig = concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml");
    let mut outs = Vec::new();
    for run in ["a", "b"] {
        let out = dir.path().join(run);
        let o = robcap(&[
            "replay",
            "--trajectory",
            src,
            "--marker",
            "Daphnee:WRIST",
            "--config",
            rig,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(text(&o).contains("inside nominal volume"), "{}", text(&o));
        outs.push(out);
    }
    for f in [
        "summary.json",
        "ticks.csv",
        "marker_path.png",
        "centring_error.png",
        "joints.png",
    ] {
        assert_eq!(
            std::fs::read(outs[0].join(f)).unwrap(),
            std::fs::read(outs[1].join(f)).unwrap(),
            "{f} differs between identical runs"
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(outs[0].join("summary.json")).unwrap())
            .unwrap();
    for k in [
        "frames",
        "duration_s",
        "in_nominal_fraction",
        "in_operational_fraction",
        "visible_fraction",
        "centring_error_mm",
        "limit_violations",
        "max_joint_speed_ratio",
        "max_joint_accel_ratio",
        "max_joint_jerk_ratio",
        "min_joint_limit_margin_deg",
        "min_separation_m",
        "states",
        "standing_still",
    ] {
        assert!(!json[k].is_null(), "summary.json lacks {k}");
    }
    assert_eq!(json["limit_violations"], 0);
    assert_eq!(json["frames"], 580);
    for k in ["mean", "p95", "max"] {
        assert!(json["centring_error_mm"][k].as_f64().is_some());
    }
    let o = robcap(&[
        "replay",
        "--trajectory",
        src,
        "--marker",
        "NOPE",
        "--config",
        rig,
        "--out",
        dir.path().join("c").to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("NOPE"),
        "{}",
        text(&o)
    );
}

/// Run from a folder with no `config/`, a command's rig defaults to the shipped one: the
/// same replay as from the checkout, byte for byte.
#[test]
fn the_default_rig_is_found_from_any_folder() {
    let dir = tempfile::tempdir().unwrap();
    let run = |cwd: &std::path::Path, out: &str| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_robcap"))
            .current_dir(cwd)
            .args(["replay", "--synthetic", "jump", "--duration", "0.5"])
            .arg("--out")
            .arg(dir.path().join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        std::fs::read(dir.path().join(out).join("summary.json")).unwrap()
    };
    let elsewhere = tempfile::tempdir().unwrap();
    assert_eq!(
        run(elsewhere.path(), "elsewhere"),
        run(std::path::Path::new(env!("CARGO_MANIFEST_DIR")), "checkout")
    );
    let help = std::process::Command::new(env!("CARGO_BIN_EXE_robcap"))
        .current_dir(elsewhere.path())
        .args(["volume", "--help"])
        .output()
        .unwrap();
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml");
    assert!(text(&help).contains(shipped), "{}", text(&help));
}

/// A flag that would do nothing for the subject given is refused, not ignored: a speed for a
/// subject that is not a sprint, a marker or an up axis for a synthetic subject, a duration
/// or speed for a recording, and the simulation's flags with --log.
#[test]
fn flags_that_would_do_nothing_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let out = out.to_str().unwrap();
    let vicon = concat!(env!("CARGO_MANIFEST_DIR"), "/data/Vicon.c3d");
    let cases: &[(&[&str], i32, &str)] = &[
        (
            &[
                "replay",
                "--synthetic",
                "walk",
                "--speed",
                "3",
                "--out",
                out,
            ],
            1,
            "--speed 3: a synthetic Walk has no speed",
        ),
        (
            &[
                "replay",
                "--synthetic",
                "jump",
                "--marker",
                "W",
                "--out",
                out,
            ],
            2,
            "cannot be used with",
        ),
        (
            &["replay", "--synthetic", "run", "--up", "y", "--out", out],
            2,
            "cannot be used with",
        ),
        (
            &[
                "replay",
                "--trajectory",
                vicon,
                "--marker",
                "WRIST",
                "--duration",
                "5",
                "--out",
                out,
            ],
            2,
            "cannot be used with",
        ),
        (
            &[
                "replay",
                "--trajectory",
                vicon,
                "--marker",
                "WRIST",
                "--speed",
                "3",
                "--out",
                out,
            ],
            2,
            "cannot be used with",
        ),
        (
            &["replay", "--log", "session.log", "--oracle"],
            2,
            "cannot be used with",
        ),
        (
            &[
                "replay",
                "--log",
                "session.log",
                "--follow",
                "config/follow.toml",
            ],
            2,
            "cannot be used with",
        ),
        (
            &[
                "tune",
                "--synthetic",
                "walk,jump",
                "--speed",
                "3",
                "--out",
                out,
            ],
            1,
            "--speed 3: no synthetic subject is a sprint",
        ),
        (
            &[
                "tune",
                "--synthetic",
                "sprint-away",
                "--validate-synthetic",
                "walk",
                "--validate-speed",
                "3",
                "--out",
                out,
            ],
            1,
            "--validate-speed 3: no subject of --validate-synthetic is a sprint",
        ),
    ];
    let more: &[(&[&str], i32, &str)] = &[
        (
            &["simulate-dataset", "--out", out, "--markers", "A,B,C,D"],
            2,
            "--subject",
        ),
        (
            &[
                "simulate-dataset",
                "--out",
                out,
                "--subject",
                vicon,
                "--frames",
                "10",
            ],
            2,
            "cannot be used with",
        ),
    ];
    for (args, code, needle) in cases.iter().chain(more) {
        let o = robcap(args);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(*code), "{args:?}: {t}");
        assert!(t.contains(needle), "{args:?}: expected {needle:?} in {t}");
    }
    assert!(!std::path::Path::new(out).exists());
    // the sprint's speed is still the sprint's, and the default stays 2.5 m/s
    let run = |extra: &[&str], name: &str| {
        let o = dir.path().join(name);
        let mut args = vec!["replay", "--synthetic", "sprint-away", "--duration", "1"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", o.to_str().unwrap()]);
        let r = robcap(&args);
        assert!(r.status.success(), "{}", text(&r));
        std::fs::read(o.join("ticks.csv")).unwrap()
    };
    assert_eq!(run(&[], "default"), run(&["--speed", "2.5"], "given"));
    assert_ne!(run(&[], "default"), run(&["--speed", "4"], "faster"));
}

/// Every flag that takes a number takes a negative one (`--place-at -1,4,1`, `--yaw-deg
/// -90`, `--speed -1`): the command's own check (or the parser, for a count) then says what
/// is wrong with it, rather than the parser taking the value for an unknown flag. Walks every
/// command's flags, so a new flag is covered without a new line here; a negative number
/// given to a flag that takes none (a count) is refused by the parser, as it should be.
#[test]
fn every_value_flag_takes_a_negative_number() {
    use clap::{CommandFactory, Parser};
    use std::any::TypeId;
    fn walk(
        cmd: &clap::Command,
        path: &mut Vec<String>,
        failures: &mut Vec<String>,
        checked: &mut usize,
    ) {
        for arg in cmd.get_arguments() {
            let Some(long) = arg.get_long() else { continue };
            let takes_value = matches!(
                arg.get_action(),
                clap::ArgAction::Set | clap::ArgAction::Append
            );
            let id = arg.get_value_parser().type_id();
            let numeric = [
                TypeId::of::<f64>(),
                TypeId::of::<f32>(),
                TypeId::of::<i64>(),
                TypeId::of::<i32>(),
                TypeId::of::<u64>(),
                TypeId::of::<u32>(),
                TypeId::of::<u16>(),
                TypeId::of::<u8>(),
                TypeId::of::<usize>(),
            ]
            .iter()
            .any(|t| id == *t);
            if !takes_value || !numeric {
                continue;
            }
            // a list of one word per flag takes "-1,2,3" too; one that takes several words
            // cannot (it would swallow the next flag), and takes "-1" as its first
            let one_word = arg.get_num_args().is_none_or(|r| r.max_values() == 1);
            let values: &[&str] = if arg.get_value_delimiter().is_some() && one_word {
                &["-1", "-1,2,3"]
            } else {
                &["-1"]
            };
            *checked += 1;
            for v in values {
                let mut line: Vec<String> = path.clone();
                line.push(format!("--{long}"));
                line.push(v.to_string());
                if let Err(e) = robcap::cli::Cli::try_parse_from(&line) {
                    if e.kind() == clap::error::ErrorKind::UnknownArgument {
                        failures.push(format!("{}: {e}", line.join(" ")));
                    }
                }
            }
        }
        for sub in cmd.get_subcommands() {
            path.push(sub.get_name().to_string());
            walk(sub, path, failures, checked);
            path.pop();
        }
    }
    let mut failures = Vec::new();
    let mut checked = 0;
    let cmd = robcap::cli::Cli::command();
    walk(
        &cmd,
        &mut vec!["robcap".to_string()],
        &mut failures,
        &mut checked,
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // the walk found the numeric flags (a type check that matched none would pass vacuously)
    assert!(checked > 40, "{checked} numeric flags");
}
