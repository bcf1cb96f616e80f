//! The paper's offline evaluation (Section II-B to III), on loaded acquisitions. Pure: the
//! caller loads files and writes outputs ([`super::run_evaluate`]).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::core::calibration::{Calibration, Correspondence, FitLimits, Model, Robust};
use crate::core::frames::{plate_pose, Basis, FrameError, PlateGeometry, PlatePose};
use crate::core::gaps::{fill_linear, presence};
use crate::core::geometry::AffineMap;
use crate::core::recording::{Recording, Sample};
use crate::core::stats::{AxisErrors, ErrorAccumulator};

use super::select::{self, Interval, ModelSelection, Window};
use crate::io::dataset::Acquisition;

/// Where the rigid basis takes the plate's shape from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlateSource {
    /// The mean |OA|, |OB| and angle AOB over every frame the fixed Mocap saw: the plate is
    /// rigid, so this is its true shape, and M (x to A, B in the xy-plane) is built on it.
    Estimated,
    /// The `[plate]` table of `dataset.toml`.
    Nominal,
}

/// Which frames of the calibration acquisition supply its NC points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// The first NC usable frames, as the paper.
    First,
    /// NC frames evenly spread over the acquisition: more of the volume, better posed.
    Spread,
}

/// How plate poses are smoothed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Smoothing {
    /// A local quadratic fit over this half-window (0 frames = off).
    Window(Window),
    /// Chosen by cross-validation among [`select::WINDOWS_S`].
    Auto,
}

/// The calibration model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Calibrate {
    None,
    Model(Model),
    /// Chosen by cross-validation among every model, least squares and Huber.
    Auto,
}

/// Which acquisitions the calibration is fitted on (the others are held out).
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationSet {
    /// The first used acquisition (the paper).
    First,
    /// These, by name.
    Named(Vec<String>),
    /// About a quarter of the acquisitions (one to four), the first and then those whose bar
    /// orientations differ most.
    Auto,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EvaluateOptions {
    pub basis: Basis,
    pub plate: PlateSource,
    pub smoothing: Smoothing,
    pub calibration: Calibrate,
    /// The loss of a fixed model (with `Calibrate::Auto` both are tried).
    pub robust: Robust,
    pub calibrate_with: CalibrationSet,
    /// Calibration frames per calibration acquisition; each gives one point per tracked
    /// marker.
    pub nc: usize,
    pub selection: Selection,
    /// The detection filter: a needed marker must be present in at least this fraction.
    pub min_presence: f64,
    pub limits: FitLimits,
    pub sweep: Vec<usize>,
}

impl Default for EvaluateOptions {
    /// The recommended pipeline: the rigid basis, and the smoothing, the calibration model
    /// and its loss chosen from the data by cross-validation, fitted on a spread of
    /// acquisitions.
    fn default() -> Self {
        Self {
            basis: Basis::Rigid,
            plate: PlateSource::Estimated,
            smoothing: Smoothing::Auto,
            calibration: Calibrate::Auto,
            robust: Robust::None,
            calibrate_with: CalibrationSet::Auto,
            nc: 100,
            selection: Selection::Spread,
            min_presence: 0.95,
            limits: FitLimits::default(),
            sweep: (0..=250).step_by(50).collect(),
        }
    }
}

impl EvaluateOptions {
    /// The paper's pipeline: Algorithm 1, the affine C from the first NC frames of the
    /// first acquisition.
    pub fn paper() -> Self {
        Self {
            basis: Basis::Paper,
            plate: PlateSource::Estimated,
            smoothing: Smoothing::Window(Window::Frames(0)),
            calibration: Calibrate::Model(Model::Affine),
            calibrate_with: CalibrationSet::First,
            selection: Selection::First,
            ..Self::default()
        }
    }

    /// The defaults before model selection (robcap 0.1's recommended pipeline): ±25 frames,
    /// similarity, the first acquisition.
    pub fn fixed_default() -> Self {
        Self {
            smoothing: Smoothing::Window(Window::Frames(25)),
            calibration: Calibrate::Model(Model::Similarity),
            calibrate_with: CalibrationSet::First,
            ..Self::default()
        }
    }

    pub fn describe(&self) -> String {
        format!(
            "basis={} plate={} smooth={} calibration={} robust={} calibrate_with={} selection={} nc={}",
            self.basis.name(),
            match self.plate {
                PlateSource::Estimated => "estimated",
                PlateSource::Nominal => "nominal",
            },
            match self.smoothing {
                Smoothing::Auto => "auto".to_string(),
                Smoothing::Window(Window::Frames(n)) => format!("±{n} frames"),
                Smoothing::Window(Window::Seconds(s)) => format!("±{s} s"),
            },
            match self.calibration {
                Calibrate::None => "none",
                Calibrate::Model(m) => m.name(),
                Calibrate::Auto => "auto",
            },
            match (self.calibration, self.robust) {
                (Calibrate::Auto, _) => "auto".to_string(),
                (_, r) => select::robust_name(r),
            },
            match &self.calibrate_with {
                CalibrationSet::First => "first".to_string(),
                CalibrationSet::Auto => "auto".to_string(),
                CalibrationSet::Named(n) => n.join(","),
            },
            match self.selection {
                Selection::First => "first",
                Selection::Spread => "spread",
            },
            self.nc
        )
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rejection {
    pub name: String,
    pub reason: String,
}

/// An acquisition that passed the detection filter, gap-filled, with its plate poses.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub name: String,
    pub rate_hz: f64,
    pub n_frames: usize,
    /// Per tracked marker, gap-filled.
    pub mobile: Vec<Vec<Vector3<f64>>>,
    pub fixed: Vec<Vec<Vector3<f64>>>,
    /// Frames where a tracked marker and all plate markers were really observed by both
    /// systems: `observed[marker][frame]`. Errors are computed there only: an interpolated
    /// sample is not a measurement.
    pub observed: Vec<Vec<bool>>,
    /// Residuals of the mobile samples (0 where interpolated).
    pub mobile_residual: Vec<Vec<f64>>,
    pub poses: Vec<Option<PlatePose>>,
    pub truth: Option<Vec<Vec<Option<Vector3<f64>>>>>,
    pub degenerate_frames: usize,
    pub first_degenerate: Option<(usize, FrameError)>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateReport {
    pub source: PlateSource,
    pub oa_mm: f64,
    pub ob_mm: f64,
    pub angle_aob_deg: f64,
    pub nominal_angle_aob_deg: Option<f64>,
    pub degenerate_frames: usize,
    /// Mean RMS residual of the rigid plate fit (mm); 0 for the other bases.
    pub mean_fit_residual_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationReport {
    pub model: String,
    /// The acquisitions the calibration was fitted on (held out of `calibrated`).
    pub acquisitions: Vec<String>,
    /// Frames per calibration acquisition.
    pub nc: usize,
    pub points: usize,
    pub selection: Selection,
    pub robust: String,
    pub rms_residual_mm: f64,
    pub condition: f64,
    pub iterations: usize,
    /// `room` is G (c11…c34 row by row; translation in mm), `bar` is E.
    pub parameters: CalibrationParameters,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationParameters {
    pub room: [[f64; 4]; 3],
    pub bar: [[f64; 4]; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepPoint {
    pub nc: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AcquisitionsReport {
    pub used: usize,
    pub rejected: Vec<Rejection>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthReport {
    pub fixed_mocap: Option<AxisErrors>,
    pub uncalibrated: Option<AxisErrors>,
    pub calibrated: Option<AxisErrors>,
}

/// Everything `report.json` holds. Errors in mm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub pipeline: String,
    pub acquisitions: AcquisitionsReport,
    pub plate: Option<PlateReport>,
    pub smoothing: Option<SmoothingReport>,
    pub uncalibrated: Option<AxisErrors>,
    /// Calibrated errors on the acquisitions not used to calibrate (the honest figure).
    pub calibrated: Option<AxisErrors>,
    /// Calibrated errors on every acquisition, the calibration one included (the paper's way).
    pub calibrated_all: Option<AxisErrors>,
    /// Calibrated errors on the calibration acquisition alone.
    pub calibration_acquisition: Option<AxisErrors>,
    pub calibration: Option<CalibrationReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration_error: Option<String>,
    /// How the smoothing window and the calibration model were chosen, when left to the
    /// data: every candidate's cross-validated error, the choice and why.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_selection: Option<ModelSelection>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_selection_note: Option<String>,
    /// Confidence intervals of the calibrated error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<UncertaintyReport>,
    pub nc_sweep: Vec<SweepPoint>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub against_truth: Option<TruthReport>,
}

/// The result of an evaluation: the report and what the outputs are made from.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub report: Report,
    pub prepared: Vec<Prepared>,
    pub calibration: Option<Calibration>,
}

/// Applies the detection filter and fills gaps.
pub fn prepare(
    acq: &Acquisition,
    min_presence: f64,
    tracked: &[String],
    frame_markers: &[String; 3],
) -> Result<Prepared, String> {
    let n = acq.n_frames;
    if n == 0 {
        return Err("no frames".into());
    }
    let mobile_pos: Vec<Vec<Option<Vector3<f64>>>> = acq
        .mobile
        .iter()
        .map(|t| t.iter().map(|s| s.map(|s| s.position)).collect())
        .collect();
    let mut needed: Vec<(String, &Vec<Option<Vector3<f64>>>)> = Vec::new();
    for (i, l) in tracked.iter().enumerate() {
        needed.push((format!("{l} in the mobile recording"), &mobile_pos[i]));
        needed.push((format!("{l} in the fixed recording"), &acq.fixed[i]));
    }
    for (i, l) in frame_markers.iter().enumerate() {
        needed.push((
            format!("frame marker {l} in the fixed recording"),
            &acq.plate[i],
        ));
    }
    let low: Vec<String> = needed
        .iter()
        .filter_map(|(what, t)| {
            let p = presence(t);
            (p < min_presence).then(|| format!("{what} present in {:.1} % of frames", 100.0 * p))
        })
        .collect();
    if !low.is_empty() {
        return Err(format!(
            "{} (detection filter: at least {:.1} %)",
            low.join("; "),
            100.0 * min_presence
        ));
    }
    let fill = |t: &Vec<Option<Vector3<f64>>>| {
        fill_linear(t).ok_or("a needed marker is never present".to_string())
    };
    let mobile = mobile_pos.iter().map(fill).collect::<Result<Vec<_>, _>>()?;
    let fixed = acq.fixed.iter().map(fill).collect::<Result<Vec<_>, _>>()?;
    let plate_seen: Vec<bool> = (0..n)
        .map(|f| acq.plate.iter().all(|t| t[f].is_some()))
        .collect();
    let observed = (0..tracked.len())
        .map(|i| {
            (0..n)
                .map(|f| plate_seen[f] && mobile_pos[i][f].is_some() && acq.fixed[i][f].is_some())
                .collect()
        })
        .collect();
    let mobile_residual = acq
        .mobile
        .iter()
        .map(|t| t.iter().map(|s| s.map_or(0.0, |s| s.residual)).collect())
        .collect();
    Ok(Prepared {
        name: acq.name.clone(),
        rate_hz: acq.rate_hz,
        n_frames: n,
        mobile,
        fixed,
        observed,
        mobile_residual,
        poses: Vec::new(),
        truth: acq.truth.clone(),
        degenerate_frames: 0,
        first_degenerate: None,
    })
}

/// `T_F_M` of every frame from the gap-filled plate markers, unsmoothed; counts the
/// degenerate frames of `p`.
pub fn raw_poses(
    p: &mut Prepared,
    plate_tracks: &[Vec<Vector3<f64>>; 3],
    basis: Basis,
    plate: &PlateGeometry,
) -> Vec<Option<PlatePose>> {
    p.degenerate_frames = 0;
    p.first_degenerate = None;
    (0..p.n_frames)
        .map(|f| {
            match plate_pose(
                basis,
                plate,
                &plate_tracks[0][f],
                &plate_tracks[1][f],
                &plate_tracks[2][f],
            ) {
                Ok(pose) => Some(pose),
                Err(e) => {
                    p.degenerate_frames += 1;
                    p.first_degenerate.get_or_insert((f, e));
                    None
                }
            }
        })
        .collect()
}

pub(crate) fn select_frames(p: &Prepared, nc: usize, sel: Selection) -> Vec<usize> {
    let usable: Vec<usize> = (0..p.n_frames)
        .filter(|&f| p.poses[f].is_some() && p.observed.iter().all(|o| o[f]))
        .collect();
    if nc >= usable.len() {
        return usable;
    }
    match sel {
        Selection::First => usable[..nc].to_vec(),
        Selection::Spread => (0..nc)
            .map(|k| usable[(k * usable.len() + usable.len() / (2 * nc)) / nc])
            .collect(),
    }
}

pub(crate) fn correspondences(p: &Prepared, frames: &[usize]) -> Vec<Correspondence> {
    let mut out = Vec::with_capacity(frames.len() * p.mobile.len());
    for &f in frames {
        let Some(pose) = p.poses[f] else { continue };
        for m in 0..p.mobile.len() {
            out.push(Correspondence {
                p_m: p.mobile[m][f],
                t_f_m: pose.t_f_m,
                p_f: p.fixed[m][f],
            });
        }
    }
    out
}

/// Accumulates the errors of `cal` (identity = uncalibrated) on one acquisition, against the
/// fixed Mocap, or against the truth when `truth` is set.
fn accumulate(p: &Prepared, cal: &Calibration, truth: bool, acc: &mut ErrorAccumulator) {
    for m in 0..p.mobile.len() {
        for f in 0..p.n_frames {
            let Some(pose) = p.poses[f] else { continue };
            if !p.observed[m][f] {
                continue;
            }
            let reference = if truth {
                match p.truth.as_ref().and_then(|t| t[m][f]) {
                    Some(r) => r,
                    None => continue,
                }
            } else {
                p.fixed[m][f]
            };
            acc.push(&cal.apply(&pose.t_f_m, &p.mobile[m][f]), &reference);
        }
    }
}

pub(crate) fn errors<'a>(
    ps: impl IntoIterator<Item = &'a Prepared>,
    cal: &Calibration,
    truth: bool,
) -> Option<AxisErrors> {
    let mut acc = ErrorAccumulator::default();
    ps.into_iter()
        .for_each(|p| accumulate(p, cal, truth, &mut acc));
    acc.summary_mm()
}

fn fixed_vs_truth<'a>(ps: impl IntoIterator<Item = &'a Prepared>) -> Option<AxisErrors> {
    let mut acc = ErrorAccumulator::default();
    for p in ps {
        let Some(t) = &p.truth else { continue };
        for m in 0..p.mobile.len() {
            for f in 0..p.n_frames {
                if let (true, Some(r)) = (p.observed[m][f], t[m][f]) {
                    acc.push(&p.fixed[m][f], &r);
                }
            }
        }
    }
    acc.summary_mm()
}

/// Runs the whole evaluation. `acquisitions` are the loaded ones; `load_failures` the ones
/// whose files could not be read (reported as rejected, the others still evaluated).
pub fn evaluate(
    acquisitions: &[Acquisition],
    load_failures: Vec<Rejection>,
    tracked: &[String],
    frame_markers: &[String; 3],
    nominal_plate: Option<&PlateGeometry>,
    opts: &EvaluateOptions,
) -> Result<Evaluation, String> {
    let mut rejected = load_failures;
    let mut prepared = Vec::new();
    let mut plate_tracks = Vec::new();
    for acq in acquisitions {
        match prepare(acq, opts.min_presence, tracked, frame_markers) {
            Ok(p) => {
                let filled = [0, 1, 2].map(|i| fill_linear(&acq.plate[i]).unwrap_or_default());
                prepared.push(p);
                plate_tracks.push((filled, acq.plate.clone()));
            }
            Err(reason) => rejected.push(Rejection {
                name: acq.name.clone(),
                reason,
            }),
        }
    }
    let pipeline = opts.describe();
    if prepared.is_empty() {
        return Ok(nothing_usable(
            pipeline,
            rejected,
            prepared,
            "no acquisition passed the detection filter",
        ));
    }

    let estimated = PlateGeometry::estimate(plate_tracks.iter().flat_map(|(_, raw)| {
        (0..raw[0].len()).filter_map(move |f| {
            Some([
                raw[0][f].as_ref()?,
                raw[1][f].as_ref()?,
                raw[2][f].as_ref()?,
            ])
        })
    }))
    .ok_or("no frame shows O, A and B in a usable configuration")?;
    let plate = match opts.plate {
        PlateSource::Estimated => estimated,
        PlateSource::Nominal => {
            *nominal_plate.ok_or("--plate nominal needs a [plate] table in dataset.toml")?
        }
    };
    let mut raw: Vec<Vec<Option<PlatePose>>> = prepared
        .iter_mut()
        .zip(&plate_tracks)
        .map(|(p, (filled, _))| raw_poses(p, filled, opts.basis, &plate))
        .collect();
    // An acquisition without a single usable plate pose cannot be scored: rejected with the
    // reason, not counted as used (audit L6).
    let mut k = 0;
    while k < prepared.len() {
        if raw[k].iter().all(Option::is_none) {
            let p = prepared.remove(k);
            plate_tracks.remove(k);
            raw.remove(k);
            let first = p
                .first_degenerate
                .as_ref()
                .map_or(String::new(), |(f, e)| format!("; first, frame {f}: {e}"));
            rejected.push(Rejection {
                name: p.name.clone(),
                reason: format!(
                    "no frame gives a usable plate pose ({} of {} frames degenerate{first})",
                    p.degenerate_frames, p.n_frames
                ),
            });
        } else {
            k += 1;
        }
    }
    if prepared.is_empty() {
        return Ok(nothing_usable(
            pipeline,
            rejected,
            prepared,
            "no acquisition gives a usable plate pose",
        ));
    }
    let orthonormal = opts.basis != Basis::Paper;
    // smoothed with a fixed window first (the mean orientations the calibration set is
    // chosen by come from these)
    let first_window = match opts.smoothing {
        Smoothing::Window(w) => w,
        Smoothing::Auto => Window::Frames(0),
    };
    select::smooth_all(&mut prepared, &raw, first_window, orthonormal);

    // The calibration set: named, the first, or a spread chosen by bar orientation.
    let all: Vec<usize> = (0..prepared.len()).collect();
    let cal_set: Vec<usize> = match &opts.calibrate_with {
        CalibrationSet::First => vec![0],
        CalibrationSet::Auto => {
            select::spread_set(&prepared, &all, select::auto_set_size(prepared.len()))
        }
        CalibrationSet::Named(names) => {
            let mut set = Vec::new();
            for name in names {
                match prepared.iter().position(|p| &p.name == name) {
                    Some(i) if !set.contains(&i) => set.push(i),
                    Some(_) => {}
                    None => {
                        return Err(if rejected.iter().any(|r| &r.name == name) {
                            format!("calibration acquisition {name:?} was rejected by the detection filter")
                        } else {
                            format!("no acquisition named {name:?} (--calibrate-with)")
                        })
                    }
                }
            }
            set
        }
    };
    // The same rule inside each cross-validation fold, among the acquisitions outside it.
    let set_size = cal_set.len();
    let named: Vec<String> = cal_set.iter().map(|&i| prepared[i].name.clone()).collect();
    let rule = |ps: &[Prepared], rest: &[usize]| -> Vec<usize> {
        match &opts.calibrate_with {
            CalibrationSet::First => rest.first().copied().into_iter().collect(),
            CalibrationSet::Auto => select::spread_set(ps, rest, set_size),
            CalibrationSet::Named(_) => rest
                .iter()
                .copied()
                .filter(|&i| named.contains(&ps[i].name))
                .collect(),
        }
    };

    // Model selection, when anything is left to the data.
    let windows: Vec<Window> = match opts.smoothing {
        Smoothing::Window(w) => vec![w],
        Smoothing::Auto => select::WINDOWS_S
            .iter()
            .map(|&s| Window::Seconds(s))
            .collect(),
    };
    let models: Vec<(Model, Robust)> = match opts.calibration {
        Calibrate::Auto => Model::ALL
            .iter()
            .flat_map(|&m| [(m, Robust::None), (m, Robust::Huber { k: select::HUBER_K })])
            .collect(),
        Calibrate::Model(m) => vec![(m, opts.robust)],
        Calibrate::None => vec![(Model::Similarity, Robust::None)],
    };
    let auto = opts.smoothing == Smoothing::Auto || opts.calibration == Calibrate::Auto;
    let mut model_selection: Option<ModelSelection> = None;
    let mut selection_note: Option<String> = None;
    let (mut window, mut model, mut robust) = (first_window, models[0].0, models[0].1);
    if auto {
        if opts.calibration == Calibrate::None {
            // nothing to score the smoothing by but the uncalibrated error: the similarity
            // model stands in for the selection only
            selection_note = Some("smoothing chosen with a similarity calibration as the yardstick (no calibration is applied)".into());
        }
        match select::select(
            &mut prepared,
            &raw,
            &windows,
            &models,
            &rule,
            orthonormal,
            opts,
        ) {
            Some((sel, chosen)) => {
                window = chosen.window;
                model = chosen.model;
                robust = chosen.robust;
                model_selection = Some(sel);
            }
            None => {
                // one acquisition: nothing to hold out; the pre-selection defaults
                window = match opts.smoothing {
                    Smoothing::Window(w) => w,
                    Smoothing::Auto => Window::Frames(25),
                };
                if opts.calibration == Calibrate::Auto {
                    model = Model::Similarity;
                    robust = Robust::None;
                }
                selection_note = Some(format!(
                    "no model selection: {} usable acquisition(s), nothing to cross-validate on; ±{} frames and {} used",
                    prepared.len(),
                    window.frames(prepared[0].rate_hz),
                    model.name()
                ));
                select::smooth_all(&mut prepared, &raw, window, orthonormal);
            }
        }
    }
    let chosen_model = match opts.calibration {
        Calibrate::None => None,
        _ => Some(model),
    };
    let rate0 = prepared[0].rate_hz;
    let bias: Vec<f64> = {
        let h = window.frames(rate0);
        let mut v: Vec<f64> = prepared
            .iter()
            .flat_map(|p| select::smoothing_bias_mm(&p.poses, h, p.rate_hz))
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let smoothing_report = SmoothingReport {
        frames: window.frames(rate0),
        seconds: window.seconds(rate0),
        bias_p95_mm: crate::core::stats::quantile(&bias, 0.95),
        bias_max_mm: bias.last().copied().unwrap_or(0.0),
    };

    let (res_sum, res_n) = prepared
        .iter()
        .flat_map(|p| p.poses.iter().flatten())
        .fold((0.0, 0usize), |(s, n), q| (s + q.residual_m, n + 1));
    let plate_report = PlateReport {
        source: opts.plate,
        oa_mm: (plate.a - plate.o).norm() * 1e3,
        ob_mm: (plate.b - plate.o).norm() * 1e3,
        angle_aob_deg: plate.angle_aob_rad().to_degrees(),
        nominal_angle_aob_deg: nominal_plate.map(|p| p.angle_aob_rad().to_degrees()),
        degenerate_frames: prepared.iter().map(|p| p.degenerate_frames).sum(),
        mean_fit_residual_mm: if res_n > 0 {
            res_sum / res_n as f64 * 1e3
        } else {
            0.0
        },
    };

    let identity = Calibration::identity();
    let uncalibrated = errors(&prepared, &identity, false);

    let cal_acqs: Vec<&Prepared> = cal_set.iter().map(|&i| &prepared[i]).collect();
    let held_out: Vec<&Prepared> = prepared
        .iter()
        .enumerate()
        .filter(|(i, _)| !cal_set.contains(i))
        .map(|(_, p)| p)
        .collect();
    // With every acquisition in the calibration set there is nothing held out: evaluate on
    // them, and say so by leaving `calibrated` equal to `calibration_acquisition`.
    let eval_set: Vec<&Prepared> = if held_out.is_empty() {
        cal_acqs.clone()
    } else {
        held_out.clone()
    };

    let fit_nc = |nc: usize, model: Model| -> Result<Calibration, String> {
        let o = EvaluateOptions { nc, ..opts.clone() };
        select::fit_set(&prepared, &cal_set, model, robust, &o)
    };

    let (calibration, calibration_error) = match chosen_model {
        None => (None, None),
        Some(model) => match fit_nc(opts.nc, model) {
            Ok(c) => (Some(c), None),
            Err(e) => (None, Some(e)),
        },
    };
    let calibration_report = calibration.as_ref().map(|c| CalibrationReport {
        model: c.model.name().into(),
        acquisitions: cal_acqs.iter().map(|p| p.name.clone()).collect(),
        nc: opts.nc,
        points: c.n_points,
        selection: opts.selection,
        robust: select::robust_name(robust),
        rms_residual_mm: c.rms_residual_m * 1e3,
        condition: c.condition,
        iterations: c.iterations,
        parameters: CalibrationParameters {
            room: mm_rows(&c.room),
            bar: mm_rows(&c.bar),
        },
    });

    let nc_sweep = match chosen_model {
        None => Vec::new(),
        Some(model) => opts
            .sweep
            .iter()
            .map(|&nc| {
                let r = if nc == 0 {
                    Ok(identity.clone())
                } else {
                    fit_nc(nc, model)
                };
                match r {
                    Ok(c) => {
                        let e = errors(eval_set.iter().copied(), &c, false).map(|e| e.d3);
                        SweepPoint {
                            nc,
                            mean: e.map(|s| s.mean),
                            std: e.map(|s| s.std),
                            max: e.map(|s| s.max),
                            error: None,
                        }
                    }
                    Err(e) => SweepPoint {
                        nc,
                        mean: None,
                        std: None,
                        max: None,
                        error: Some(e),
                    },
                }
            })
            .collect(),
    };

    let calibrated = calibration
        .as_ref()
        .and_then(|c| errors(eval_set.iter().copied(), c, false));
    let calibrated_all = calibration
        .as_ref()
        .and_then(|c| errors(&prepared, c, false));
    let calibration_acquisition = calibration
        .as_ref()
        .and_then(|c| errors(cal_acqs.iter().copied(), c, false));
    let against_truth = prepared
        .iter()
        .any(|p| p.truth.is_some())
        .then(|| TruthReport {
            fixed_mocap: fixed_vs_truth(eval_set.iter().copied()),
            uncalibrated: errors(eval_set.iter().copied(), &identity, true),
            calibrated: calibration
                .as_ref()
                .and_then(|c| errors(eval_set.iter().copied(), c, true)),
        });
    let uncertainty = calibration.as_ref().map(|c| uncertainty(&eval_set, c));

    Ok(Evaluation {
        report: Report {
            pipeline,
            acquisitions: AcquisitionsReport {
                used: prepared.len(),
                rejected,
            },
            plate: Some(plate_report),
            smoothing: Some(smoothing_report),
            uncalibrated,
            calibrated,
            calibrated_all,
            calibration_acquisition,
            calibration: calibration_report,
            calibration_error,
            model_selection,
            model_selection_note: selection_note,
            uncertainty,
            nc_sweep,
            against_truth,
        },
        prepared,
        calibration,
    })
}

/// Bootstrap intervals of the calibrated 3D error (vs the fixed Mocap): overall by
/// resampling the held-out acquisitions, per acquisition by resampling one-second blocks of
/// its frames.
fn uncertainty(eval_set: &[&Prepared], cal: &Calibration) -> UncertaintyReport {
    let mut units = Vec::new();
    let mut per = Vec::new();
    for (k, p) in eval_set.iter().enumerate() {
        let mut frames: Vec<(usize, f64)> = Vec::new();
        for f in 0..p.n_frames {
            let Some(pose) = p.poses[f] else { continue };
            for m in 0..p.mobile.len() {
                if p.observed[m][f] {
                    let e = (cal.apply(&pose.t_f_m, &p.mobile[m][f]) - p.fixed[m][f]).norm();
                    frames.push((f, e * 1e3));
                }
            }
        }
        let sum: f64 = frames.iter().map(|x| x.1).sum();
        units.push((sum, frames.len() as u64));
        let blocks = select::blocks(&frames, p.rate_hz.round().max(1.0) as usize);
        if let Some(i) = select::bootstrap_pooled(&blocks, 500, 1 + k as u64) {
            per.push(AcquisitionInterval {
                name: p.name.clone(),
                interval: i,
            });
        }
    }
    UncertaintyReport {
        method: "bootstrap, 2000 resamples of the held-out acquisitions (overall); 500 resamples of one-second blocks of frames (per acquisition); 95 % percentile intervals, seeded".into(),
        calibrated: select::bootstrap_pooled(&units, 2000, 0),
        per_acquisition: per,
    }
}

/// The confidence of the calibrated error (mm).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UncertaintyReport {
    pub method: String,
    pub calibrated: Option<Interval>,
    pub per_acquisition: Vec<AcquisitionInterval>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AcquisitionInterval {
    pub name: String,
    #[serde(flatten)]
    pub interval: Interval,
}

/// The smoothing window used and how much it can bias a fast-accelerating bar.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SmoothingReport {
    /// Half-window (frames, and seconds at the first acquisition's rate).
    pub frames: usize,
    pub seconds: f64,
    /// The local quadratic fit's bias where the bar's acceleration changes (mm; h⁴·|a''|/280
    /// from the fits' own accelerations), 95th percentile and largest over all frames.
    pub bias_p95_mm: f64,
    pub bias_max_mm: f64,
}

fn mm_rows(m: &AffineMap) -> [[f64; 4]; 3] {
    let mut r = m.to_rows();
    for row in r.iter_mut() {
        row[3] *= 1e3;
    }
    r
}

impl Evaluation {
    /// The tracked markers of one prepared acquisition in F (calibrated when a calibration
    /// was fitted), as a recording. Interpolated samples get residual 0; frames without a
    /// plate pose are missing.
    pub fn transformed(&self, p: &Prepared, labels: &[String]) -> Recording {
        let cal = self
            .calibration
            .clone()
            .unwrap_or_else(Calibration::identity);
        let mut rec = Recording::new(p.rate_hz, labels.to_vec());
        let mut frame = vec![None; labels.len()];
        for f in 0..p.n_frames {
            for (m, slot) in frame.iter_mut().enumerate() {
                *slot = p.poses[f].map(|pose| Sample {
                    position: cal.apply(&pose.t_f_m, &p.mobile[m][f]),
                    residual: p.mobile_residual[m][f],
                });
            }
            rec.push_frame(&frame);
        }
        rec
    }

    /// One marker's fixed, uncalibrated and calibrated coordinates over time (Fig. 3), from
    /// the first acquisition not used to calibrate (or the only one).
    pub fn overlay(&self) -> Option<Overlay> {
        let cal: Vec<&String> = self
            .report
            .calibration
            .as_ref()
            .map(|c| c.acquisitions.iter().collect())
            .unwrap_or_default();
        let p = self
            .prepared
            .iter()
            .find(|p| !cal.contains(&&p.name))
            .or(self.prepared.first())?;
        let cal = self.calibration.clone();
        let mut o = Overlay {
            acquisition: p.name.clone(),
            time_s: Vec::new(),
            fixed: Vec::new(),
            uncalibrated: Vec::new(),
            calibrated: Vec::new(),
        };
        for f in 0..p.n_frames {
            let Some(pose) = p.poses[f] else { continue };
            o.time_s.push(f as f64 / p.rate_hz);
            o.fixed.push(p.fixed[0][f]);
            o.uncalibrated.push(pose.t_f_m.apply(&p.mobile[0][f]));
            o.calibrated
                .push(cal.as_ref().map_or(Vector3::repeat(f64::NAN), |c| {
                    c.apply(&pose.t_f_m, &p.mobile[0][f])
                }));
        }
        Some(o)
    }
}

/// Data of the Fig. 3 overlay (metres).
#[derive(Debug, Clone)]
pub struct Overlay {
    pub acquisition: String,
    pub time_s: Vec<f64>,
    pub fixed: Vec<Vector3<f64>>,
    pub uncalibrated: Vec<Vector3<f64>>,
    pub calibrated: Vec<Vector3<f64>>,
}

/// The evaluation when no acquisition is usable: every rejection with its reason, no figures.
fn nothing_usable(
    pipeline: String,
    rejected: Vec<Rejection>,
    prepared: Vec<Prepared>,
    why: &str,
) -> Evaluation {
    Evaluation {
        report: Report {
            pipeline,
            acquisitions: AcquisitionsReport { used: 0, rejected },
            plate: None,
            uncalibrated: None,
            calibrated: None,
            calibrated_all: None,
            calibration_acquisition: None,
            calibration: None,
            calibration_error: Some(why.into()),
            smoothing: None,
            model_selection: None,
            model_selection_note: None,
            uncertainty: None,
            nc_sweep: Vec::new(),
            against_truth: None,
        },
        prepared,
        calibration: None,
    }
}
