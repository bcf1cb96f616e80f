//! The offline pipeline's automatic choices against hindsight, on simulated rigs with known
//! truth and different error mixes: the cross-validated default (smoothing, model, loss,
//! calibration set all `auto`) must come within 5 % of the best fixed setting on the truth
//! and never be more than 5 % worse than the defaults it replaced; bilateral calibration
//! must gain from several acquisitions when the bar turns, and be chosen only then.

use std::path::Path;

use robcap::core::calibration::{Model, Robust};
use robcap::pipeline::evaluate::{Calibrate, CalibrationSet, EvaluateOptions, Report, Smoothing};
use robcap::pipeline::run_evaluate;
use robcap::pipeline::select::Window;
use robcap::sim::dataset::{write_dataset, SimConfig, Subject};

fn run(dir: &Path, opts: &EvaluateOptions) -> Report {
    let out = tempfile::tempdir().unwrap();
    run_evaluate(dir, out.path(), opts)
        .unwrap()
        .evaluation
        .report
}

/// Calibrated 3D error against the simulated truth on the held-out acquisitions (mm).
fn truth(r: &Report) -> f64 {
    r.against_truth
        .as_ref()
        .and_then(|t| t.calibrated)
        .map(|e| e.d3.mean)
        .unwrap_or(f64::INFINITY)
}

fn rig(seed: u64) -> SimConfig {
    SimConfig {
        acquisitions: 10,
        seed,
        subject: Subject::Synthetic {
            frames: 500,
            rate_hz: 100.0,
        },
        occluded_acquisition: None,
        ..SimConfig::default()
    }
}

/// The auto pipeline, today's fixed default, and every fixed (window, model) on the same
/// calibration set as auto's: (auto, old default, best fixed, its name).
fn compare(cfg: &SimConfig) -> (f64, f64, f64, String, Report) {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), cfg).unwrap();
    let auto = run(ds.path(), &EvaluateOptions::default());
    let set = auto.calibration.as_ref().unwrap().acquisitions.clone();
    let old = truth(&run(ds.path(), &EvaluateOptions::fixed_default()));
    let mut best = (f64::INFINITY, String::new());
    for frames in [0, 5, 10, 25, 50, 100] {
        for model in Model::ALL {
            let o = EvaluateOptions {
                smoothing: Smoothing::Window(Window::Frames(frames)),
                calibration: Calibrate::Model(model),
                robust: Robust::None,
                calibrate_with: CalibrationSet::Named(set.clone()),
                ..EvaluateOptions::default()
            };
            let e = truth(&run(ds.path(), &o));
            if e < best.0 {
                best = (e, format!("±{frames} frames, {}", model.name()));
            }
        }
    }
    (truth(&auto), old, best.0, best.1, auto)
}

fn check(name: &str, cfg: SimConfig) {
    let (auto, old, best, best_name, r) = compare(&cfg);
    let chosen = &r.model_selection.as_ref().unwrap().chosen;
    eprintln!(
        "{name}: auto {auto:.3} mm (±{} frames, {}, {}), best fixed {best:.3} mm ({best_name}), old default {old:.3} mm",
        chosen.smooth_frames, chosen.model, chosen.robust
    );
    assert!(
        auto <= 1.05 * best,
        "{name}: auto {auto:.3} mm is more than 5 % above the best fixed setting {best:.3} mm ({best_name})"
    );
    assert!(
        auto <= 1.05 * old,
        "{name}: auto {auto:.3} mm is more than 5 % above the old default {old:.3} mm"
    );
}

#[test]
fn auto_is_within_five_percent_of_hindsight_on_robcaps_rig() {
    check("robcap's rig", rig(21));
}

#[test]
fn auto_is_within_five_percent_of_hindsight_without_mobile_scale_error() {
    check(
        "no mobile scale error",
        SimConfig {
            mobile_scale: [0.0; 3],
            ..rig(22)
        },
    );
}

#[test]
fn auto_is_within_five_percent_of_hindsight_with_noisy_plate_poses() {
    check(
        "larger plate-pose noise",
        SimConfig {
            fixed_noise_m: (0.2e-3, 1.0e-3),
            ..rig(23)
        },
    );
}

#[test]
fn auto_is_within_five_percent_of_hindsight_with_a_slower_robot() {
    check(
        "a slower robot",
        SimConfig {
            motion_speed: 0.4,
            ..rig(24)
        },
    );
}

/// Errors fixed to the bar (alignment, scale) and a bar that turns between acquisitions.
fn turning(seed: u64, bar_side_deg: f64) -> SimConfig {
    SimConfig {
        mobile_noise_m: (0.02e-3, 0.1e-3),
        fixed_noise_m: (0.02e-3, 0.1e-3),
        fixed_distortion: 0.0,
        mobile_alignment_deg: 0.5,
        mobile_scale: [2e-3, -1e-3, 1.5e-3],
        bar_side_deg,
        bar_wobble_deg: if bar_side_deg > 0.0 { 8.0 } else { 0.5 },
        plate_angle_deg: 90.0,
        ..rig(seed)
    }
}

#[test]
fn bilateral_gains_from_several_acquisitions_when_the_bar_turns() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &turning(31, 30.0)).unwrap();
    let with = |set: CalibrationSet| EvaluateOptions {
        calibration: Calibrate::Model(Model::Bilateral),
        smoothing: Smoothing::Window(Window::Frames(0)),
        calibrate_with: set,
        ..EvaluateOptions::default()
    };
    let several = run(ds.path(), &with(CalibrationSet::Auto));
    let set = several.calibration.as_ref().unwrap().acquisitions.clone();
    assert!(set.len() >= 2, "{set:?}");
    // one acquisition: the first of the same set, scored on the same held-out acquisitions
    // (the others of the set are left out of both)
    let one = run(
        ds.path(),
        &with(CalibrationSet::Named(vec![set[0].clone()])),
    );
    let held = |r: &Report| {
        let t = r.against_truth.as_ref().unwrap();
        t.calibrated.unwrap().d3.mean
    };
    eprintln!(
        "bilateral, turning bar: from {} acquisitions {:.3} mm, from one {:.3} mm",
        set.len(),
        held(&several),
        held(&one)
    );
    assert!(held(&several) < 0.8 * held(&one));
    // and the selection picks bilateral here
    let auto = run(ds.path(), &EvaluateOptions::default());
    assert_eq!(
        auto.model_selection.as_ref().unwrap().chosen.model,
        "bilateral",
        "{:?}",
        auto.model_selection
    );
}

#[test]
fn bilateral_is_not_chosen_when_nothing_is_fixed_to_the_bar() {
    // only room-fixed errors (the fixed Mocap's distortion) and a bar that barely turns:
    // the bilateral model's extra parameters have nothing to explain
    let cfg = SimConfig {
        mobile_alignment_deg: 0.0,
        mobile_alignment_m: 0.0,
        mobile_scale: [0.0; 3],
        bar_side_deg: 0.0,
        bar_wobble_deg: 0.5,
        ..rig(32)
    };
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &cfg).unwrap();
    let auto = run(ds.path(), &EvaluateOptions::default());
    let sel = auto.model_selection.as_ref().unwrap();
    assert_ne!(sel.chosen.model, "bilateral", "{sel:?}");
    // every candidate scored is reported with its score or why it was skipped: at least
    // every model at one window and every window with the chosen model
    assert!(sel.candidates.len() >= 8 + 5, "{}", sel.candidates.len());
    for c in &sel.candidates {
        assert!(c.cv_mean_mm.is_some() != c.skipped.is_some(), "{c:?}");
    }
}

#[test]
fn the_report_and_table_say_what_was_chosen_and_how_sure_it_is() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &rig(33)).unwrap();
    let out = tempfile::tempdir().unwrap();
    let res = run_evaluate(ds.path(), out.path(), &EvaluateOptions::default()).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("report.json")).unwrap())
            .unwrap();
    let ms = &json["model_selection"];
    assert!(ms["candidates"].as_array().unwrap().len() >= 13, "{ms}");
    for k in ["method", "folds", "chosen", "why"] {
        assert!(!ms[k].is_null(), "model_selection.{k}");
    }
    let c = &json["uncertainty"]["calibrated"];
    let (lo, m, hi) = (
        c["ci95_mm"][0].as_f64().unwrap(),
        c["mean_mm"].as_f64().unwrap(),
        c["ci95_mm"][1].as_f64().unwrap(),
    );
    assert!(lo <= m && m <= hi && lo < hi, "{c}");
    // the overall figure is the calibrated error's mean
    let cal = json["calibrated"]["3d"]["mean"].as_f64().unwrap();
    assert!((m - cal).abs() < 1e-9 * cal.max(1.0), "{m} vs {cal}");
    assert_eq!(
        json["uncertainty"]["per_acquisition"]
            .as_array()
            .unwrap()
            .len() as u64,
        json["acquisitions"]["used"].as_u64().unwrap()
            - json["calibration"]["acquisitions"]
                .as_array()
                .unwrap()
                .len() as u64
    );
    assert!(json["smoothing"]["bias_max_mm"].as_f64().unwrap() >= 0.0);
    assert!(
        res.table.contains("chosen by cross-validation"),
        "{}",
        res.table
    );
    assert!(res.table.contains("95 % interval"), "{}", res.table);
}

#[test]
fn the_papers_pipeline_selects_nothing() {
    let ds = tempfile::tempdir().unwrap();
    write_dataset(ds.path(), &rig(34)).unwrap();
    let r = run(ds.path(), &EvaluateOptions::paper());
    assert!(r.model_selection.is_none());
    let c = r.calibration.unwrap();
    assert_eq!(c.model, "affine");
    assert_eq!(c.acquisitions, vec!["trial000".to_string()]);
    assert_eq!(r.smoothing.unwrap().frames, 0);
}
