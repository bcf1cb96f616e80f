//! The C3D and CSV writers: round trips through our reader, and re-reading our files with
//! independent readers (py-c3d and ezc3d from PyPI, installed by `.ci/run`).

use std::path::PathBuf;
use std::process::Command;

use nalgebra::Vector3;
use proptest::prelude::*;
use robcap::core::recording::{Recording, Sample};
use robcap::io::c3d::{encode_c3d, parse_c3d, read_c3d, write_c3d};
use robcap::io::csv::{encode_csv, parse_csv};

fn recording(frames: &[Vec<Option<[f64; 3]>>], labels: usize, rate: f64) -> Recording {
    let labels = (0..labels)
        .map(|i| {
            if i % 2 == 0 {
                format!("Subj:M{i}")
            } else {
                format!("M{i}")
            }
        })
        .collect();
    let mut r = Recording::new(rate, labels);
    for f in frames {
        let s: Vec<Option<Sample>> = f
            .iter()
            .map(|p| {
                p.map(|p| Sample {
                    position: Vector3::new(p[0], p[1], p[2]),
                    residual: 0.0005,
                })
            })
            .collect();
        r.push_frame(&s);
    }
    r
}

fn frames_strategy() -> impl Strategy<Value = (usize, Vec<Vec<Option<[f64; 3]>>>)> {
    (1usize..6).prop_flat_map(|n| {
        let sample = proptest::option::weighted(0.85, [-5.0..5.0f64, -5.0..5.0f64, 0.01..3.0f64]);
        (
            Just(n),
            proptest::collection::vec(proptest::collection::vec(sample, n), 1..40),
        )
    })
}

proptest! {
    // seeded: the same cases on every run
    #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
    #[test]
    fn c3d_round_trip((n, frames) in frames_strategy(), rate in prop::sample::select(vec![50.0, 100.0, 250.0, 800.0])) {
        let rec = recording(&frames, n, rate);
        let bytes = encode_c3d(&rec).unwrap();
        let (back, notes) = parse_c3d(&bytes).unwrap();
        prop_assert!(notes.float_storage);
        prop_assert_eq!(&back.labels, &rec.labels);
        prop_assert_eq!(back.rate_hz, rate);
        prop_assert_eq!(back.n_frames(), rec.n_frames());
        for f in 0..rec.n_frames() {
            for p in 0..n {
                match (rec.sample(f, p), back.sample(f, p)) {
                    (None, None) => {}
                    (Some(a), Some(b)) => {
                        // float32 millimetres: relative precision ~6e-8 of 5000 mm
                        prop_assert!((a.position - b.position).norm() < 1e-6, "{:?} vs {:?}", a, b);
                        prop_assert!((a.residual - b.residual).abs() < 1e-5 + 1e-9);
                    }
                    (a, b) => prop_assert!(false, "presence differs at {f},{p}: {a:?} {b:?}"),
                }
            }
        }
    }

    #[test]
    fn csv_round_trip((n, frames) in frames_strategy()) {
        let rec = recording(&frames, n, 100.0);
        prop_assume!(rec.n_frames() >= 2);
        let back = parse_csv(&encode_csv(&rec).unwrap()).unwrap();
        prop_assert_eq!(&back.labels, &rec.labels);
        prop_assert!((back.rate_hz - 100.0).abs() < 1e-6);
        for f in 0..rec.n_frames() {
            for p in 0..n {
                match (rec.position(f, p), back.position(f, p)) {
                    (None, None) => {}
                    // written to the nanometre (1e-6 mm): at most half of that per axis
                    (Some(a), Some(b)) => prop_assert!((a - b).norm() < 1e-9),
                    (a, b) => prop_assert!(false, "presence differs at {f},{p}: {a:?} {b:?}"),
                }
            }
        }
    }
}

#[test]
fn real_file_survives_a_round_trip() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/Vicon.c3d");
    let (rec, _) = read_c3d(&src).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vicon_copy.c3d");
    write_c3d(&out, &rec).unwrap();
    let (back, _) = read_c3d(&out).unwrap();
    assert_eq!(back.labels, rec.labels);
    for f in 0..rec.n_frames() {
        for p in 0..rec.n_points() {
            match (rec.position(f, p), back.position(f, p)) {
                (None, None) => {}
                (Some(a), Some(b)) => assert!((a - b).norm() < 1e-6),
                _ => panic!("presence differs at {f},{p}"),
            }
        }
    }
}

/// Writes a file with robcap and reads it with py-c3d and ezc3d.
#[test]
#[ignore = "needs python3 with c3d, ezc3d and numpy (.ci/run installs them)"]
fn independent_readers_accept_our_files() {
    let have = Command::new("python3")
        .args(["-c", "import c3d, ezc3d, numpy"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        have,
        "python3 with c3d, ezc3d and numpy is needed (`.ci/run` installs them)"
    );
    let frames: Vec<Vec<Option<[f64; 3]>>> = (0..25)
        .map(|f| {
            let t = f as f64 * 0.01;
            vec![
                Some([1.0 + t, -0.5, 2.0]),
                if f % 7 == 3 {
                    None
                } else {
                    Some([0.1, 0.2 + t, 0.3])
                },
                Some([-1.0, 0.0, 0.5 * t + 0.01]),
            ]
        })
        .collect();
    let rec = recording(&frames, 3, 200.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ours.c3d");
    write_c3d(&path, &rec).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/read_with_python.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python readers failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The script prints, per reader, frames, rate, labels and every sample in mm (or "missing").
    let text = String::from_utf8_lossy(&out.stdout);
    for reader in ["py-c3d", "ezc3d"] {
        let block: Vec<&str> = text
            .lines()
            .skip_while(|l| *l != format!("reader {reader}"))
            .skip(1)
            .take_while(|l| !l.starts_with("reader "))
            .collect();
        assert!(!block.is_empty(), "{reader} printed nothing:\n{text}");
        assert_eq!(block[0], "frames 25 rate 200", "{reader}");
        assert_eq!(block[1], "labels Subj:M0,M1,Subj:M2", "{reader}");
        for (i, line) in block[2..].iter().enumerate() {
            let (f, p) = (i / 3, i % 3);
            match rec.position(f, p) {
                None => assert_eq!(*line, "missing", "{reader} frame {f} point {p}"),
                Some(v) => {
                    let got: Vec<f64> = line
                        .split_whitespace()
                        .map(|x| x.parse().unwrap())
                        .collect();
                    let mm = v * 1000.0;
                    assert!(
                        (got[0] - mm.x).abs() < 1e-3
                            && (got[1] - mm.y).abs() < 1e-3
                            && (got[2] - mm.z).abs() < 1e-3,
                        "{reader} frame {f} point {p}: {line} vs {mm:?}"
                    );
                }
            }
        }
    }
}
