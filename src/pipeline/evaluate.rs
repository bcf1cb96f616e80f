//! The paper's offline evaluation (Section II-B to III), on loaded acquisitions. Pure: the
//! caller loads files and writes outputs ([`super::run_evaluate`]).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::core::calibration::{self, Calibration, Correspondence, FitLimits, Model, Robust};
use crate::core::frames::{plate_pose, smooth_poses, Basis, FrameError, PlateGeometry, PlatePose};
use crate::core::gaps::{fill_linear, presence};
use crate::core::geometry::AffineMap;
use crate::core::recording::{Recording, Sample};
use crate::core::stats::{AxisErrors, ErrorAccumulator};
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

#[derive(Debug, Clone, PartialEq)]
pub struct EvaluateOptions {
    pub basis: Basis,
    pub plate: PlateSource,
    /// Half-width of the centred moving average of plate poses (0 = off).
    pub smooth_frames: usize,
    /// `None`: no calibration.
    pub model: Option<Model>,
    pub robust: Robust,
    pub calibrate_with: Option<String>,
    /// Calibration frames; each gives one point per tracked marker.
    pub nc: usize,
    pub selection: Selection,
    /// The detection filter: a needed marker must be present in at least this fraction.
    pub min_presence: f64,
    pub limits: FitLimits,
    pub sweep: Vec<usize>,
}

impl Default for EvaluateOptions {
    /// The recommended pipeline (the most accurate on the synthetic rig; see the README).
    fn default() -> Self {
        Self {
            basis: Basis::Rigid,
            plate: PlateSource::Estimated,
            smooth_frames: 25,
            model: Some(Model::Similarity),
            robust: Robust::None,
            calibrate_with: None,
            nc: 100,
            selection: Selection::Spread,
            min_presence: 0.95,
            limits: FitLimits::default(),
            sweep: (0..=250).step_by(50).collect(),
        }
    }
}

impl EvaluateOptions {
    /// The paper's pipeline: Algorithm 1, the affine C from the first NC frames.
    pub fn paper() -> Self {
        Self {
            basis: Basis::Paper,
            plate: PlateSource::Estimated,
            smooth_frames: 0,
            model: Some(Model::Affine),
            selection: Selection::First,
            ..Self::default()
        }
    }

    pub fn describe(&self) -> String {
        format!(
            "basis={} plate={} smooth=±{} frames calibration={} robust={} selection={} nc={}",
            self.basis.name(),
            match self.plate {
                PlateSource::Estimated => "estimated",
                PlateSource::Nominal => "nominal",
            },
            self.smooth_frames,
            self.model.map_or("none", Model::name),
            match self.robust {
                Robust::None => "none".to_string(),
                Robust::Huber { k } => format!("huber(k={k})"),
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
    pub acquisition: String,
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

/// Computes `T_F_M` for every frame from the gap-filled plate markers.
pub fn compute_poses(
    p: &mut Prepared,
    plate_tracks: &[Vec<Vector3<f64>>; 3],
    basis: Basis,
    plate: &PlateGeometry,
    smooth: usize,
) {
    let raw: Vec<Option<PlatePose>> = (0..p.n_frames)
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
        .collect();
    p.poses = smooth_poses(&raw, smooth, basis != Basis::Paper);
}

fn select_frames(p: &Prepared, nc: usize, sel: Selection) -> Vec<usize> {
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

fn correspondences(p: &Prepared, frames: &[usize]) -> Vec<Correspondence> {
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

fn errors<'a>(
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
    for (p, (filled, _)) in prepared.iter_mut().zip(&plate_tracks) {
        compute_poses(p, filled, opts.basis, &plate, opts.smooth_frames);
    }
    // An acquisition without a single usable plate pose cannot be scored: rejected with the
    // reason, not counted as used (audit L6).
    let mut k = 0;
    while k < prepared.len() {
        if prepared[k].poses.iter().all(Option::is_none) {
            let p = prepared.remove(k);
            plate_tracks.remove(k);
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

    let cal_idx = match &opts.calibrate_with {
        None => 0,
        Some(name) => match prepared.iter().position(|p| &p.name == name) {
            Some(i) => i,
            None => {
                return Err(if rejected.iter().any(|r| &r.name == name) {
                    format!("calibration acquisition {name:?} was rejected by the detection filter")
                } else {
                    format!("no acquisition named {name:?} (--calibrate-with)")
                })
            }
        },
    };
    let cal_acq = &prepared[cal_idx];
    let held_out: Vec<&Prepared> = prepared
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != cal_idx)
        .map(|(_, p)| p)
        .collect();
    // With a single acquisition there is nothing held out: evaluate on it, and say so by
    // leaving `calibrated` equal to `calibration_acquisition`.
    let eval_set: Vec<&Prepared> = if held_out.is_empty() {
        vec![cal_acq]
    } else {
        held_out.clone()
    };

    let fit_nc = |nc: usize, model: Model| -> Result<Calibration, String> {
        let frames = select_frames(cal_acq, nc, opts.selection);
        let pts = correspondences(cal_acq, &frames);
        calibration::fit(model, opts.robust, &pts, &opts.limits)
            .map_err(|e| format!("acquisition {}: {e}", cal_acq.name))
    };

    let (calibration, calibration_error) = match opts.model {
        None => (None, None),
        Some(model) => match fit_nc(opts.nc, model) {
            Ok(c) => (Some(c), None),
            Err(e) => (None, Some(e)),
        },
    };
    let calibration_report = calibration.as_ref().map(|c| CalibrationReport {
        model: c.model.name().into(),
        acquisition: cal_acq.name.clone(),
        nc: opts.nc,
        points: c.n_points,
        selection: opts.selection,
        robust: match opts.robust {
            Robust::None => "none".into(),
            Robust::Huber { k } => format!("huber(k={k})"),
        },
        rms_residual_mm: c.rms_residual_m * 1e3,
        condition: c.condition,
        iterations: c.iterations,
        parameters: CalibrationParameters {
            room: mm_rows(&c.room),
            bar: mm_rows(&c.bar),
        },
    });

    let nc_sweep = match opts.model {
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
        .and_then(|c| errors([cal_acq], c, false));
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

    Ok(Evaluation {
        report: Report {
            pipeline,
            acquisitions: AcquisitionsReport {
                used: prepared.len(),
                rejected,
            },
            plate: Some(plate_report),
            uncalibrated,
            calibrated,
            calibrated_all,
            calibration_acquisition,
            calibration: calibration_report,
            calibration_error,
            nc_sweep,
            against_truth,
        },
        prepared,
        calibration,
    })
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
    pub fn overlay(&self, calibrate_with: Option<&str>) -> Option<Overlay> {
        let cal_name = calibrate_with
            .map(str::to_string)
            .or_else(|| self.prepared.first().map(|p| p.name.clone()))?;
        let p = self
            .prepared
            .iter()
            .find(|p| p.name != cal_name)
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
            nc_sweep: Vec::new(),
            against_truth: None,
        },
        prepared,
        calibration: None,
    }
}
