//! The C3D reader against every real file in `shared/data/c3d`, with the reference values
//! of its README (read there with py-c3d and ezc3d).

use std::path::PathBuf;

use robcap::core::recording::Recording;
use robcap::io::c3d::{read_c3d, Processor};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/c3d")
        .join(name)
}

/// The shared data lives beside the checkout (the bundled Vicon copy is in `data/`); the
/// tests that read it are `#[ignore = "needs ../shared/data/c3d"]` and `.ci/run` runs them.
fn read(name: &str) -> (Recording, robcap::io::c3d::ReadNotes) {
    let p = data(name);
    assert!(
        p.exists(),
        "{} is not present: this test needs the shared recordings beside the checkout",
        p.display()
    );
    read_c3d(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn span(r: &Recording, label: &str) -> [f64; 3] {
    let i = r.point_index(label).unwrap();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in r.track(i).into_iter().flatten() {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]
}

fn missing_runs(r: &Recording, label: &str) -> Vec<(usize, usize)> {
    let i = r.point_index(label).unwrap();
    let t = r.track(i);
    let mut runs = Vec::new();
    let mut f = 0;
    while f < t.len() {
        if t[f].is_none() {
            let s = f;
            while f < t.len() && t[f].is_none() {
                f += 1;
            }
            runs.push((s, f - s));
        } else {
            f += 1;
        }
    }
    runs
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= tol)
}

#[test]
fn bundled_vicon_file_matches_its_description() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/Vicon.c3d");
    let (r, notes) = read_c3d(&path).unwrap();
    assert_eq!(notes.processor, Some(Processor::Intel));
    assert!(notes.float_storage);
    assert_eq!((r.rate_hz, r.n_frames(), r.n_points()), (100.0, 580, 51));
    assert!(r.labels.iter().any(|l| l == "Daphnee:WRIST"));
    assert!(
        close(span(&r, "WRIST#1"), [0.48, 0.32, 0.82], 0.006),
        "{:?}",
        span(&r, "WRIST#1")
    );
    // STYLu: gaps starting at frames 137 (14), 152 (3) and 157 (12), numbered from 0 as in the README
    let runs = missing_runs(&r, "Daphnee:STYLu");
    assert_eq!(runs, vec![(137, 14), (152, 3), (157, 12)]);
    for l in ["Daphnee:WRIST", "Daphnee:STYLr", "Daphnee:INDEX"] {
        assert!(missing_runs(&r, l).is_empty(), "{l}");
    }
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn shd01_fast_arm() {
    let (r, _) = read("shd01.c3d");
    assert_eq!((r.rate_hz, r.n_frames(), r.n_points()), (250.0, 237, 27));
    assert!(r.labels[0].starts_with("AbcdeFghijk:"));
    assert!(missing_runs(&r, "RWRA").is_empty());
    assert!(
        close(span(&r, "RWRA"), [0.57, 0.10, 0.28], 0.006),
        "{:?}",
        span(&r, "RWRA")
    );
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn gait_dec_int16_with_nul_padded_units_and_duplicate_labels() {
    let (r, notes) = read("Gait.c3d");
    assert_eq!(notes.processor, Some(Processor::Dec));
    assert!(!notes.float_storage);
    assert_eq!(notes.units, "mm");
    assert_eq!((r.rate_hz, r.n_frames(), r.n_points()), (100.0, 487, 33));
    let mut sorted = r.labels.clone();
    sorted.sort();
    assert!(
        sorted.windows(2).any(|w| w[0] == w[1]),
        "expected repeated labels"
    );
    for l in ["RWRI", "LWRI"] {
        let i = r.point_index(l).unwrap();
        let present: Vec<usize> = (0..r.n_frames())
            .filter(|&f| r.sample(f, i).is_some())
            .collect();
        let missing = 1.0 - present.len() as f64 / r.n_frames() as f64;
        assert!((missing - 0.602).abs() < 0.001, "{l} missing {missing}");
        // valid in frames 133–326, no interior gap
        assert_eq!(present.len(), present.last().unwrap() - present[0] + 1);
        assert_eq!((present[0], *present.last().unwrap()), (133, 326));
    }
    let s = span(&r, "RWRI");
    assert!(s.iter().cloned().fold(0.0, f64::max) > 2.7, "{s:?}");
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn codamotion_file() {
    let (r, _) = read("codamotion_gaitwands_19970212.c3d");
    assert_eq!((r.rate_hz, r.n_frames(), r.n_points()), (200.0, 512, 24));
    // "every marker misses frame 1" (numbered from 0): coordinates stored, residual -1
    for i in 0..r.n_points() {
        assert!(
            r.sample(1, i).is_none(),
            "{} present in frame 1",
            r.labels[i]
        );
        assert!(
            r.sample(0, i).is_some(),
            "{} missing in frame 0",
            r.labels[i]
        );
    }
    let total_missing = |l: &str| missing_runs(&r, l).iter().map(|x| x.1).sum::<usize>();
    assert_eq!(total_missing("L.Ankle"), 1 + 29);
    assert_eq!(total_missing("L.Heel"), 1 + 16);
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn eb015si_mips_int16() {
    let (r, notes) = read("Eb015si.c3d");
    assert_eq!(notes.processor, Some(Processor::Mips));
    assert_eq!((r.rate_hz, r.n_frames(), r.n_points()), (50.0, 450, 26));
    let p = r.position(10, 0).unwrap() * 1e3;
    assert!(
        close([p.x, p.y, p.z], [250.833, 225.833, 36.167], 1e-3),
        "{p:?}"
    );
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn six_format_variants_decode_to_the_same_positions() {
    let names = [
        "pc_real", "pc_int", "dec_real", "dec_int", "sgi_real", "sgi_int",
    ];
    let mut recs = Vec::new();
    for n in names {
        let (r, _) = read(&format!("format_variants/{n}.c3d"));
        assert_eq!(
            (r.rate_hz, r.n_frames(), r.n_points()),
            (50.0, 89, 36),
            "{n}"
        );
        recs.push(r);
    }
    let reference = &recs[0];
    let total = (reference.n_frames() * reference.n_points()) as f64;
    let missing = (0..reference.n_points())
        .map(|p| reference.n_frames() - reference.present_count(p))
        .sum::<usize>() as f64;
    assert!(
        (missing / total - 0.071).abs() < 0.001,
        "missing {}",
        missing / total
    );
    for (r, n) in recs.iter().zip(names) {
        assert_eq!(r.labels, reference.labels, "{n}");
        for f in 0..r.n_frames() {
            for p in 0..r.n_points() {
                match (reference.position(f, p), r.position(f, p)) {
                    (None, None) => {}
                    (Some(a), Some(b)) => assert!(
                        (a - b).norm() < 1e-3,
                        "{n} frame {f} point {p}: {a:?} vs {b:?}"
                    ),
                    (a, b) => panic!("{n} frame {f} point {p}: presence differs {a:?} vs {b:?}"),
                }
            }
        }
    }
}
