//! The offline pipeline on simulated datasets with known truth: each of robcap's
//! improvements over the paper must lower the error against truth, and bad datasets must be
//! reported, not crash.

use std::path::Path;

use robcap::core::calibration::Model;
use robcap::core::frames::Basis;
use robcap::pipeline::evaluate::{Calibrate, EvaluateOptions, Report, Selection, Smoothing};
use robcap::pipeline::run_evaluate;
use robcap::pipeline::select::Window;
use robcap::sim::dataset::{write_dataset, SimConfig, Subject};

fn small(seed: u64) -> SimConfig {
    SimConfig {
        acquisitions: 5,
        seed,
        subject: Subject::Synthetic {
            frames: 600,
            rate_hz: 100.0,
        },
        ..SimConfig::default()
    }
}

fn run(dir: &Path, opts: &EvaluateOptions) -> Report {
    let out = tempfile::tempdir().unwrap();
    run_evaluate(dir, out.path(), opts)
        .unwrap()
        .evaluation
        .report
}

/// Mean 3D error against truth (mm) on the held-out acquisitions, calibrated if a model is set.
fn truth_err(r: &Report) -> f64 {
    let t = r.against_truth.as_ref().unwrap();
    let e = if r.calibration.is_some() {
        t.calibrated
    } else {
        t.uncalibrated
    };
    e.unwrap().d3.mean
}

fn uncal(basis: Basis, smooth: usize) -> EvaluateOptions {
    EvaluateOptions {
        basis,
        smoothing: Smoothing::Window(Window::Frames(smooth)),
        calibration: Calibrate::None,
        ..EvaluateOptions::fixed_default()
    }
}

#[test]
fn each_improvement_lowers_the_error_against_truth() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &small(11)).unwrap();

    let paper = truth_err(&run(ds.path(), &uncal(Basis::Paper, 0)));
    let ortho = truth_err(&run(ds.path(), &uncal(Basis::Orthonormal, 0)));
    let rigid = truth_err(&run(ds.path(), &uncal(Basis::Rigid, 0)));
    let smooth = truth_err(&run(ds.path(), &uncal(Basis::Rigid, 25)));
    eprintln!("uncalibrated vs truth: paper {paper:.2}, orthonormal {ortho:.2}, rigid {rigid:.2}, rigid+smooth {smooth:.2} mm");
    assert!(
        ortho < paper,
        "an orthonormal basis removes the shear of a plate at 90.3°"
    );
    assert!(rigid < ortho, "a rigid fit uses all three markers");
    assert!(
        smooth < rigid,
        "smoothing the plate pose removes tilt noise"
    );

    let cal = |model, sel| EvaluateOptions {
        calibration: Calibrate::Model(model),
        selection: sel,
        ..EvaluateOptions::fixed_default()
    };
    let first = truth_err(&run(ds.path(), &cal(Model::Affine, Selection::First)));
    let spread = truth_err(&run(ds.path(), &cal(Model::Affine, Selection::Spread)));
    let sim = truth_err(&run(ds.path(), &cal(Model::Similarity, Selection::Spread)));
    eprintln!("calibrated vs truth: affine/first {first:.2}, affine/spread {spread:.2}, similarity/spread {sim:.2} mm");
    assert!(
        spread < first,
        "NC points spread over the acquisition generalise better than its first NC frames"
    );
    assert!(
        sim < smooth,
        "calibration lowers the error of the recommended uncalibrated pipeline"
    );
    assert!(
        sim < spread,
        "the 7-parameter similarity overfits less than the 12-parameter affine"
    );

    let default = run(ds.path(), &EvaluateOptions::default());
    let paper_full = run(ds.path(), &EvaluateOptions::paper());
    assert!(
        truth_err(&default) < 0.5 * truth_err(&paper_full),
        "{} vs {}",
        truth_err(&default),
        truth_err(&paper_full)
    );
}

#[test]
fn bilateral_corrects_errors_fixed_to_the_bar() {
    // Noise-free rig whose only errors move with the bar (alignment 0.5°, scale 0.2 %),
    // and a bar that turns between acquisitions: a room-fixed affine cannot follow.
    let cfg = SimConfig {
        mobile_noise_m: (0.0, 0.0),
        fixed_noise_m: (0.0, 0.0),
        fixed_distortion: 0.0,
        mobile_alignment_deg: 0.5,
        mobile_scale: [2e-3, -1e-3, 1.5e-3],
        bar_side_deg: 30.0,
        bar_wobble_deg: 8.0,
        plate_angle_deg: 90.0,
        ..small(12)
    };
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &cfg).unwrap();
    let with = |m| EvaluateOptions {
        calibration: Calibrate::Model(m),
        smoothing: Smoothing::Window(Window::Frames(0)),
        ..EvaluateOptions::fixed_default()
    };
    let affine = truth_err(&run(ds.path(), &with(Model::Affine)));
    let bilateral = truth_err(&run(ds.path(), &with(Model::Bilateral)));
    eprintln!("bar-fixed errors, held out: affine {affine:.3} mm, bilateral {bilateral:.3} mm");
    assert!(bilateral < 0.2 * affine);
}

#[test]
fn rejections_are_reported_with_reasons_and_the_rest_is_evaluated() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &small(13)).unwrap();
    // acquisition 2 is simulated with too many gaps; corrupt acquisition 3's fixed file and
    // give acquisition 4 a mobile file with other frames.
    let fixed3 = ds.path().join("trial003_fixed.c3d");
    let bytes = std::fs::read(&fixed3).unwrap();
    std::fs::write(&fixed3, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::copy(
        ds.path().join("trial000_truth.c3d"),
        ds.path().join("trial004_mobile.c3d"),
    )
    .unwrap();
    let other = SimConfig {
        acquisitions: 1,
        subject: Subject::Synthetic {
            frames: 300,
            rate_hz: 100.0,
        },
        ..small(14)
    };
    let ds2 = tempfile::tempdir().unwrap();
    write_dataset(ds2.path(), &other).unwrap();
    std::fs::copy(
        ds2.path().join("trial000_mobile.c3d"),
        ds.path().join("trial004_mobile.c3d"),
    )
    .unwrap();

    let r = run(ds.path(), &EvaluateOptions::default());
    assert_eq!(r.acquisitions.used, 2);
    let reason = |name: &str| {
        r.acquisitions
            .rejected
            .iter()
            .find(|x| x.name == name)
            .map(|x| x.reason.clone())
            .unwrap_or_default()
    };
    assert!(
        reason("trial002").contains("W2 in the fixed recording present in"),
        "{}",
        reason("trial002")
    );
    assert!(
        reason("trial003").contains("trial003_fixed.c3d") && reason("trial003").contains("frames"),
        "{}",
        reason("trial003")
    );
    assert!(
        reason("trial004").contains("differ in frame count (300 vs 600)"),
        "{}",
        reason("trial004")
    );
    assert!(r.calibrated.is_some());
}

#[test]
fn dataset_mistakes_name_the_file_and_line() {
    let ds = tempfile::tempdir().unwrap();
    std::fs::write(ds.path().join("dataset.toml"), "frame_markers = [\"O\", \"A\", \"B\"]\ntracked = [\"W1\"]\n[[acquisition]]\nname = \"t\"\nmobile = 3\n").unwrap();
    let e = run_evaluate(ds.path(), ds.path(), &EvaluateOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("dataset.toml") && e.contains("line 5"), "{e}");
    std::fs::write(ds.path().join("dataset.toml"), "frame_markers = [\"O\", \"A\"]\ntracked = [\"W1\"]\n[[acquisition]]\nname = \"t\"\nmobile = \"m.c3d\"\nfixed = \"f.c3d\"\n").unwrap();
    let e = run_evaluate(ds.path(), ds.path(), &EvaluateOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("exactly three"), "{e}");
}

#[test]
fn outputs_are_written_and_transformed_files_cover_every_frame() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &small(15)).unwrap();
    let out = tempfile::tempdir().unwrap();
    let res = run_evaluate(ds.path(), out.path(), &EvaluateOptions::default()).unwrap();
    for f in [
        "report.json",
        "table1.md",
        "fig3_overlay.svg",
        "fig4_nc_sweep.svg",
        "transformed/trial000.c3d",
    ] {
        assert!(out.path().join(f).exists(), "{f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("report.json")).unwrap())
            .unwrap();
    for k in [
        "acquisitions",
        "uncalibrated",
        "calibrated",
        "calibration",
        "nc_sweep",
    ] {
        assert!(!json[k].is_null(), "report.json lacks {k}");
    }
    assert_eq!(json["nc_sweep"].as_array().unwrap().len(), 6);
    let svg = std::fs::read_to_string(out.path().join("fig4_nc_sweep.svg")).unwrap();
    assert!(
        svg.contains("Fig. 4") && svg.contains("<line"),
        "the NC plot lacks its caption or axes"
    );
    assert!(json["uncalibrated"]["3d"]["mean"].as_f64().unwrap() > 0.0);
    let (t, _) = robcap::io::c3d::read_c3d(&out.path().join("transformed/trial000.c3d")).unwrap();
    assert_eq!(t.n_frames(), 600);
    assert_eq!(t.labels, ["W1", "W2", "W3", "W4"]);
    // the transformed file agrees with the fixed Mocap to the reported error level
    let p = &res.evaluation.prepared[0];
    let mean = (0..600)
        .filter_map(|f| Some((t.position(f, 0)? - p.fixed[0][f]).norm()))
        .sum::<f64>()
        / 600.0;
    assert!(mean < 0.01, "{mean}");
}

#[test]
fn degenerate_frame_markers_are_counted_not_fatal() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &small(16)).unwrap();
    let path = ds.path().join("trial001_fixed.c3d");
    let (mut rec, _) = robcap::io::c3d::read_c3d(&path).unwrap();
    let (o, a, b) = (
        rec.point_index("O").unwrap(),
        rec.point_index("A").unwrap(),
        rec.point_index("B").unwrap(),
    );
    for f in 100..110 {
        let s = rec.sample(f, o);
        rec.set_sample(f, a, s); // A on top of O: a marker swap or ghost
    }
    for f in 200..205 {
        let (so, sa) = (rec.sample(f, o).unwrap(), rec.sample(f, a).unwrap());
        let mut sb = so;
        sb.position = so.position + (sa.position - so.position) * 2.0; // B on the line OA
        rec.set_sample(f, b, Some(sb));
    }
    robcap::io::c3d::write_c3d(&path, &rec).unwrap();
    let r = run(
        ds.path(),
        &EvaluateOptions {
            smoothing: Smoothing::Window(Window::Frames(0)),
            ..EvaluateOptions::default()
        },
    );
    assert_eq!(r.plate.as_ref().unwrap().degenerate_frames, 15);
    assert_eq!(r.acquisitions.used, 4);
    assert!(r.uncalibrated.unwrap().d3.mean < 20.0);
}
