//! Model selection for the offline pipeline, by cross-validation over acquisitions against
//! the fixed Mocap, and the bootstrap confidence intervals of the calibrated error. Pure:
//! no files, no clock (the candidates are scored on both cores with scoped threads).
//!
//! A candidate is a smoothing window, a calibration model and a robust loss. Each is scored
//! the way it will be used: in every fold, the calibration set is chosen from the other
//! folds' acquisitions by the same rule as the final fit, the candidate is fitted there and
//! its 3D error against the fixed Mocap is measured on the fold's acquisitions, which it
//! never saw. The candidate with the lowest mean over folds is chosen.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::evaluate::{correspondences, errors, select_frames, EvaluateOptions, Prepared};
use crate::core::calibration::{self, Calibration, Model, Robust};
use crate::core::frames::PlatePose;
use crate::core::geometry::nearest_rotation;
use crate::core::rng::Rng;

/// The Huber threshold tried when the loss is selected (the usual 95 %-efficiency value).
pub const HUBER_K: f64 = 1.345;

/// Smoothing half-windows tried by `--smooth auto` (s): off, then 0.05 to 1 s.
pub const WINDOWS_S: [f64; 6] = [0.0, 0.05, 0.1, 0.25, 0.5, 1.0];

/// Up to this many acquisitions each is left out in turn; beyond, they are grouped into
/// [`K_FOLDS`] folds.
pub const MAX_FOLDS: usize = 10;
pub const K_FOLDS: usize = 5;

/// Acquisitions the automatic calibration set takes at most.
pub const MAX_CALIBRATION_SET: usize = 4;

/// A smoothing half-window, in frames or in seconds (robots and rates differ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    Frames(usize),
    Seconds(f64),
}

impl Window {
    pub fn frames(self, rate_hz: f64) -> usize {
        match self {
            Window::Frames(n) => n,
            Window::Seconds(s) => (s * rate_hz).round().max(0.0) as usize,
        }
    }
    pub fn seconds(self, rate_hz: f64) -> f64 {
        match self {
            Window::Frames(n) => n as f64 / rate_hz,
            Window::Seconds(s) => s,
        }
    }
}

/// One candidate pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub window: Window,
    pub model: Model,
    pub robust: Robust,
}

pub fn robust_name(r: Robust) -> String {
    match r {
        Robust::None => "none".into(),
        Robust::Huber { k } => format!("huber(k={k})"),
    }
}

/// A candidate's cross-validated score (mm), or why it was skipped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scored {
    pub smooth_frames: usize,
    pub smooth_s: f64,
    pub model: String,
    pub robust: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cv_mean_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cv_std_mm: Option<f64>,
    /// Folds scored.
    pub n: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
}

/// What `report.json` says of the selection.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelSelection {
    pub method: String,
    pub folds: usize,
    pub candidates: Vec<Scored>,
    pub chosen: Scored,
    pub why: String,
}

/// The folds over `n` acquisitions: one each (leave-one-acquisition-out) up to
/// [`MAX_FOLDS`], else [`K_FOLDS`] groups taking every k-th acquisition (deterministic).
pub fn folds(n: usize) -> Vec<Vec<usize>> {
    let k = if n <= MAX_FOLDS { n } else { K_FOLDS };
    (0..k).map(|f| (f..n).step_by(k).collect()).collect()
}

/// The mean bar orientation of an acquisition (the rotation nearest the mean of its poses'
/// linear parts).
fn mean_orientation(p: &Prepared) -> Option<Matrix3<f64>> {
    let mut sum = Matrix3::zeros();
    let mut n = 0;
    for pose in p.poses.iter().flatten() {
        sum += pose.t_f_m.linear;
        n += 1;
    }
    (n > 0)
        .then(|| nearest_rotation(&(sum / n as f64)))
        .flatten()
}

fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos()
}

/// The automatic calibration set among `pool` (indices into `prepared`): the first, then
/// greedily the acquisition whose mean bar orientation is farthest from those taken — the
/// variety of orientations the bilateral model needs — up to `m`.
pub fn spread_set(prepared: &[Prepared], pool: &[usize], m: usize) -> Vec<usize> {
    let rot: Vec<Option<Matrix3<f64>>> = pool
        .iter()
        .map(|&i| mean_orientation(&prepared[i]))
        .collect();
    let mut taken: Vec<usize> = Vec::new();
    if pool.is_empty() || m == 0 {
        return taken;
    }
    taken.push(0);
    while taken.len() < m.min(pool.len()) {
        let next = (0..pool.len())
            .filter(|k| !taken.contains(k))
            .max_by(|&a, &b| {
                let d = |k: usize| {
                    taken
                        .iter()
                        .map(|&t| match (&rot[k], &rot[t]) {
                            (Some(x), Some(y)) => angle(x, y),
                            _ => 0.0,
                        })
                        .fold(f64::INFINITY, f64::min)
                };
                // ties keep the earlier acquisition
                d(a).total_cmp(&d(b)).then(b.cmp(&a))
            });
        match next {
            Some(k) => taken.push(k),
            None => break,
        }
    }
    taken.into_iter().map(|k| pool[k]).collect()
}

/// How many acquisitions the automatic set takes from `n`: about a quarter, one to
/// [`MAX_CALIBRATION_SET`], always leaving one out when there are two or more.
pub fn auto_set_size(n: usize) -> usize {
    n.div_ceil(4)
        .clamp(1, MAX_CALIBRATION_SET)
        .min(n.saturating_sub(1).max(1))
}

/// Fits `model` on NC frames of each acquisition of `set`.
pub fn fit_set(
    prepared: &[Prepared],
    set: &[usize],
    model: Model,
    robust: Robust,
    opts: &EvaluateOptions,
) -> Result<Calibration, String> {
    let mut pts = Vec::new();
    for &i in set {
        let p = &prepared[i];
        pts.extend(correspondences(
            p,
            &select_frames(p, opts.nc, opts.selection),
        ));
    }
    let names: Vec<&str> = set.iter().map(|&i| prepared[i].name.as_str()).collect();
    calibration::fit(model, robust, &pts, &opts.limits)
        .map_err(|e| format!("acquisition {}: {e}", names.join(", ")))
}

/// The calibration set of a fold from the acquisitions outside it, by the final fit's rule.
pub type SetRule<'a> = &'a (dyn Fn(&[Prepared], &[usize]) -> Vec<usize> + Sync);

/// Scores every model candidate for the poses currently in `prepared` (one window).
fn score_window(
    prepared: &[Prepared],
    window: Window,
    models: &[(Model, Robust)],
    fold_list: &[Vec<usize>],
    rule: SetRule,
    opts: &EvaluateOptions,
) -> Vec<Scored> {
    let rate = prepared.first().map_or(100.0, |p| p.rate_hz);
    // each fold's calibration set, the same for every model
    let sets: Vec<Vec<usize>> = fold_list
        .iter()
        .map(|fold| {
            let rest: Vec<usize> = (0..prepared.len()).filter(|i| !fold.contains(i)).collect();
            rule(prepared, &rest)
        })
        .collect();
    // every (model, fold) on every core: one fit and its score each
    let jobs: Vec<(usize, usize)> = (0..models.len())
        .flat_map(|m| (0..fold_list.len()).map(move |f| (m, f)))
        .collect();
    let results: Vec<Option<Result<f64, String>>> = parallel_map(&jobs, |&(m, f)| {
        let (model, robust) = models[m];
        if sets[f].is_empty() {
            return None;
        }
        match fit_set(prepared, &sets[f], model, robust, opts) {
            Ok(c) => {
                errors(fold_list[f].iter().map(|&i| &prepared[i]), &c, false).map(|e| Ok(e.d3.mean))
            }
            Err(e) => Some(Err(e)),
        }
    });
    models
        .iter()
        .enumerate()
        .map(|(m, &(model, robust))| {
            let mine = &results[m * fold_list.len()..(m + 1) * fold_list.len()];
            let mut skipped = mine.iter().flatten().find_map(|r| r.clone().err());
            let per_fold: Vec<f64> = mine
                .iter()
                .flatten()
                .filter_map(|r| r.clone().ok())
                .collect();
            let n = per_fold.len();
            let (mean, std) = if n > 0 && skipped.is_none() {
                let mean = per_fold.iter().sum::<f64>() / n as f64;
                let v = per_fold.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
                    / (n.saturating_sub(1).max(1)) as f64;
                (Some(mean), Some(v.sqrt()))
            } else {
                (None, None)
            };
            if skipped.is_none() && n == 0 {
                skipped = Some("no fold could be scored".into());
            }
            Scored {
                smooth_frames: window.frames(rate),
                smooth_s: window.seconds(rate),
                model: model.name().into(),
                robust: robust_name(robust),
                cv_mean_mm: mean,
                cv_std_mm: std,
                n: if skipped.is_some() { 0 } else { n },
                skipped,
            }
        })
        .collect()
}

/// `f` over `items` on every core, in order.
fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len())
        .max(1);
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let chunk = items.len().div_ceil(threads);
    std::thread::scope(|s| {
        let handles: Vec<_> = items
            .chunks(chunk)
            .map(|c| s.spawn(|| c.iter().map(&f).collect::<Vec<R>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(v) => v,
                Err(e) => std::panic::resume_unwind(e),
            })
            .collect()
    })
}

/// Smooths every acquisition's raw poses with `window` (in parallel).
pub fn smooth_all(
    prepared: &mut [Prepared],
    raw: &[Vec<Option<PlatePose>>],
    window: Window,
    orthonormal: bool,
) {
    let smoothed = parallel_map(
        &prepared
            .iter()
            .zip(raw)
            .map(|(p, r)| (p.rate_hz, r))
            .collect::<Vec<_>>(),
        |(rate, r)| crate::core::frames::smooth_poses(r, window.frames(*rate), orthonormal),
    );
    for (p, s) in prepared.iter_mut().zip(smoothed) {
        p.poses = s;
    }
}

/// Cross-validates every candidate (windows × models) and returns the scores, the chosen
/// one, and the poses of `prepared` smoothed with the chosen window.
#[allow(clippy::too_many_arguments)]
pub fn select(
    prepared: &mut [Prepared],
    raw: &[Vec<Option<PlatePose>>],
    windows: &[Window],
    models: &[(Model, Robust)],
    rule: SetRule,
    orthonormal: bool,
    opts: &EvaluateOptions,
) -> Option<(ModelSelection, Candidate)> {
    let fold_list = folds(prepared.len());
    if fold_list.len() < 2 {
        return None;
    }
    // Coordinate search: every model at a middle window, then every window with the best
    // model, and again until neither changes (at most four rounds) — the full grid costs
    // three times as many fits and, on the rigs tried, chooses the same.
    let mut grid: Vec<Vec<Option<Scored>>> = vec![vec![None; models.len()]; windows.len()];
    let mut smoothed_at: Option<usize> = None;
    let mut ensure =
        |prepared: &mut [Prepared], w: usize, ms: &[usize], grid: &mut Vec<Vec<Option<Scored>>>| {
            let missing: Vec<usize> = ms
                .iter()
                .copied()
                .filter(|&m| grid[w][m].is_none())
                .collect();
            if missing.is_empty() {
                return;
            }
            if smoothed_at != Some(w) {
                smooth_all(prepared, raw, windows[w], orthonormal);
                smoothed_at = Some(w);
            }
            let subset: Vec<(Model, Robust)> = missing.iter().map(|&m| models[m]).collect();
            for (m, sc) in missing.iter().zip(score_window(
                prepared, windows[w], &subset, &fold_list, rule, opts,
            )) {
                grid[w][*m] = Some(sc);
            }
        };
    let argmin = |cells: &mut dyn Iterator<Item = (usize, &Option<Scored>)>| -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (k, c) in cells {
            if let Some(v) = c.as_ref().and_then(|c| c.cv_mean_mm) {
                // strictly better: ties keep the earlier (shorter window, simpler model)
                if best.is_none_or(|b| v < b.0) {
                    best = Some((v, k));
                }
            }
        }
        best.map(|b| b.1)
    };
    let all_models: Vec<usize> = (0..models.len()).collect();
    let mut wi = windows
        .iter()
        .position(|w| *w == Window::Seconds(0.25))
        .unwrap_or(0);
    let mut mi: Option<usize> = None;
    for _ in 0..4 {
        ensure(prepared, wi, &all_models, &mut grid);
        let Some(m) = argmin(&mut grid[wi].iter().enumerate()) else {
            break;
        };
        if mi == Some(m) {
            break;
        }
        mi = Some(m);
        for w in 0..windows.len() {
            ensure(prepared, w, &[m], &mut grid);
        }
        let Some(w) = argmin(&mut grid.iter().enumerate().map(|(w, row)| (w, &row[m]))) else {
            break;
        };
        if w == wi {
            break;
        }
        wi = w;
    }
    let mut all = Vec::new();
    let mut best: Option<(f64, Candidate, usize)> = None;
    for (w, row) in grid.into_iter().enumerate() {
        for (k, cell) in row.into_iter().enumerate() {
            let Some(s) = cell else { continue };
            if let Some(m) = s.cv_mean_mm {
                if best.as_ref().is_none_or(|b| m < b.0) {
                    best = Some((
                        m,
                        Candidate {
                            window: windows[w],
                            model: models[k].0,
                            robust: models[k].1,
                        },
                        all.len(),
                    ));
                }
            }
            all.push(s);
        }
    }
    let (_, chosen, at) = best?;
    smooth_all(prepared, raw, chosen.window, orthonormal);
    let n = prepared.len();
    let method = if fold_list.len() == n {
        format!("leave-one-acquisition-out over {n} acquisitions")
    } else {
        format!(
            "{}-fold over {n} acquisitions (every {}-th in a fold)",
            fold_list.len(),
            fold_list.len()
        )
    };
    let chosen_score = all[at].clone();
    let runner_up = all
        .iter()
        .enumerate()
        .filter(|(i, s)| *i != at && s.cv_mean_mm.is_some())
        .min_by(|a, b| {
            a.1.cv_mean_mm
                .unwrap_or(f64::INFINITY)
                .total_cmp(&b.1.cv_mean_mm.unwrap_or(f64::INFINITY))
        })
        .map(|(_, s)| s.clone());
    let why = match &runner_up {
        Some(r) => format!(
            "the lowest mean 3D error against the fixed Mocap on acquisitions not used to fit ({method}): {:.3} mm, next {} with ±{} frames, {}: {:.3} mm",
            chosen_score.cv_mean_mm.unwrap_or(f64::NAN),
            r.model,
            r.smooth_frames,
            r.robust,
            r.cv_mean_mm.unwrap_or(f64::NAN)
        ),
        None => format!("the only candidate that could be scored ({method})"),
    };
    Some((
        ModelSelection {
            method,
            folds: fold_list.len(),
            candidates: all,
            chosen: chosen_score,
            why,
        },
        chosen,
    ))
}

/// A 95 % interval and the estimate it surrounds (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub mean_mm: f64,
    pub ci95_mm: [f64; 2],
    pub resamples: usize,
}

/// The pooled mean of per-unit (sum, count) with its bootstrap 95 % interval: units drawn
/// with replacement `b` times (seeded). `None` without data.
pub fn bootstrap_pooled(units: &[(f64, u64)], b: usize, seed: u64) -> Option<Interval> {
    let total: u64 = units.iter().map(|u| u.1).sum();
    if units.is_empty() || total == 0 {
        return None;
    }
    let mean = units.iter().map(|u| u.0).sum::<f64>() / total as f64;
    let mut rng = Rng::new(seed);
    let mut stats: Vec<f64> = (0..b)
        .filter_map(|_| {
            let (mut s, mut n) = (0.0, 0u64);
            for _ in 0..units.len() {
                let u = units[rng.below(units.len())];
                s += u.0;
                n += u.1;
            }
            (n > 0).then(|| s / n as f64)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let q = |p: f64| crate::core::stats::quantile(&stats, p);
    Some(Interval {
        mean_mm: mean,
        ci95_mm: [q(0.025), q(0.975)],
        resamples: stats.len(),
    })
}

/// Per-frame errors (mm) grouped in blocks of `block` consecutive frames (errors of nearby
/// frames are correlated: resampling blocks, not frames, keeps that), as bootstrap units.
pub fn blocks(errors_mm: &[(usize, f64)], block: usize) -> Vec<(f64, u64)> {
    let block = block.max(1);
    let mut out: Vec<(f64, u64)> = Vec::new();
    let mut current: Option<usize> = None;
    for &(frame, e) in errors_mm {
        let b = frame / block;
        if current != Some(b) {
            out.push((0.0, 0));
            current = Some(b);
        }
        if let Some(last) = out.last_mut() {
            last.0 += e;
            last.1 += 1;
        }
    }
    out
}

/// How much a local quadratic fit over ±`h` frames can bias the bar's position where its
/// acceleration changes: for x(t) with fourth derivative s, the fit's value at the window's
/// centre is off by s/24 times the intercept the fit gives u⁴ (for a continuous window
/// h⁴/280·s; here the exact sum over the window's frames), and s ≈ Δ²a/h², the second
/// difference of the acceleration the fits estimate at t−h, t, t+h. Returns the bias of
/// every frame where the three windows exist (mm), from the bar origin's path.
pub fn smoothing_bias_mm(poses: &[Option<PlatePose>], h: usize, rate_hz: f64) -> Vec<f64> {
    if h == 0 || poses.len() < 4 * h + 1 {
        return Vec::new();
    }
    let dt = 1.0 / rate_hz;
    let accel: Vec<Option<Vector3<f64>>> = (0..poses.len())
        .map(|i| {
            if i < h || i + h >= poses.len() {
                return None;
            }
            quadratic_acceleration(&poses[i - h..=i + h], dt)
        })
        .collect();
    let hs = h as f64 * dt;
    // the intercept of the least-squares quadratic fitted to u⁴ over the window's offsets
    let mom = |k: i32| -> f64 {
        (-(h as i64)..=h as i64)
            .map(|j| (j as f64 * dt).powi(k))
            .sum()
    };
    let (m0, m2, m4, m6) = (mom(0), mom(2), mom(4), mom(6));
    let gain = ((m4 * m4 - m2 * m6) / (m0 * m4 - m2 * m2)).abs();
    (2 * h..poses.len().saturating_sub(2 * h))
        .filter_map(|i| {
            let (a, b, c) = (accel[i - h]?, accel[i]?, accel[i + h]?);
            let snap = (a - 2.0 * b + c) / (hs * hs);
            Some(gain * snap.norm() / 24.0 * 1e3)
        })
        .collect()
}

/// The acceleration of the bar origin from a least-squares quadratic over `w` (centred).
fn quadratic_acceleration(w: &[Option<PlatePose>], dt: f64) -> Option<Vector3<f64>> {
    let c = (w.len() / 2) as f64;
    let mut m = [0.0f64; 5];
    let mut sy = [Vector3::zeros(); 3];
    for (j, p) in w.iter().enumerate() {
        let Some(p) = p else { continue };
        let t = (j as f64 - c) * dt;
        let tp = [1.0, t, t * t];
        for (k, mk) in m.iter_mut().enumerate() {
            *mk += t.powi(k as i32);
        }
        for d in 0..3 {
            sy[d] += tp[d] * p.t_f_m.translation;
        }
    }
    if m[0] < 4.0 {
        return None;
    }
    let a = Matrix3::new(m[0], m[1], m[2], m[1], m[2], m[3], m[2], m[3], m[4]);
    let inv = a.try_inverse()?;
    // the t² coefficient c2 = row 2 of A⁻¹ · [Σy, Σty, Σt²y]; acceleration = 2·c2
    let c2 = inv[(2, 0)] * sy[0] + inv[(2, 1)] * sy[1] + inv[(2, 2)] * sy[2];
    Some(2.0 * c2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::AffineMap;

    #[test]
    fn folds_cover_every_acquisition_once() {
        for n in [2, 5, 10, 11, 140] {
            let f = folds(n);
            assert_eq!(f.len(), if n <= MAX_FOLDS { n } else { K_FOLDS });
            let mut all: Vec<usize> = f.concat();
            all.sort();
            assert_eq!(all, (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn the_bootstrap_interval_holds_the_mean_and_narrows_with_more_units() {
        let mut rng = Rng::new(3);
        let units = |n: usize, rng: &mut Rng| -> Vec<(f64, u64)> {
            (0..n).map(|_| (2.0 + 0.5 * rng.normal(), 1)).collect()
        };
        let few = bootstrap_pooled(&units(10, &mut rng), 2000, 1).unwrap();
        let many = bootstrap_pooled(&units(1000, &mut rng), 2000, 1).unwrap();
        for i in [few, many] {
            assert!(
                i.ci95_mm[0] <= i.mean_mm && i.mean_mm <= i.ci95_mm[1],
                "{i:?}"
            );
        }
        let w = |i: Interval| i.ci95_mm[1] - i.ci95_mm[0];
        // the width of a mean's interval shrinks as 1/√n: 10× for 100× the units
        assert!(w(many) < w(few) / 5.0, "{few:?} {many:?}");
        // 1000 units of σ 0.5: the 95 % interval is about ±1.96·0.5/√1000 = ±0.031
        assert!((w(many) / 2.0 - 0.031).abs() < 0.01, "{many:?}");
        assert!(bootstrap_pooled(&[], 10, 1).is_none());
    }

    #[test]
    fn the_smoothing_bias_is_exact_for_a_quartic_path() {
        // x(t) = t⁴ (m): fourth derivative 24 everywhere, so the bias is h⁴·24/280
        let rate = 100.0;
        let poses: Vec<Option<PlatePose>> = (0..400)
            .map(|i| {
                let t = i as f64 / rate;
                Some(PlatePose {
                    t_f_m: AffineMap::new(Matrix3::identity(), Vector3::new(t.powi(4), 0.0, 0.0)),
                    residual_m: 0.0,
                })
            })
            .collect();
        let h = 25;
        let b = smoothing_bias_mm(&poses, h, rate);
        // the smoother's real bias at a centre (the same everywhere for a quartic)
        let sm = crate::core::frames::smooth_poses(&poses, h, true);
        let i = 200;
        let real = (sm[i].unwrap().t_f_m.translation.x - poses[i].unwrap().t_f_m.translation.x)
            .abs()
            * 1e3;
        assert!(!b.is_empty());
        for v in &b {
            assert!((v - real).abs() < 1e-6 * real, "{v} vs {real}");
        }
        // near the continuous window's h⁴·s/280 (within the discretisation)
        let hs: f64 = 0.25;
        let continuous = hs.powi(4) * 24.0 / 280.0 * 1e3;
        assert!(
            (real - continuous).abs() < 0.1 * continuous,
            "{real} vs {continuous}"
        );
    }

    #[test]
    fn the_automatic_set_takes_the_most_different_orientations() {
        let rot = |deg: f64| {
            nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), deg.to_radians()).into_inner()
        };
        let acq = |name: &str, deg: f64| Prepared {
            name: name.into(),
            rate_hz: 100.0,
            n_frames: 1,
            mobile: vec![],
            fixed: vec![],
            observed: vec![],
            mobile_residual: vec![],
            poses: vec![Some(PlatePose {
                t_f_m: AffineMap::new(rot(deg), Vector3::zeros()),
                residual_m: 0.0,
            })],
            truth: None,
            degenerate_frames: 0,
            first_degenerate: None,
        };
        let p = vec![
            acq("a", 0.0),
            acq("b", 2.0),
            acq("c", 40.0),
            acq("d", -30.0),
            acq("e", 1.0),
        ];
        assert_eq!(spread_set(&p, &[0, 1, 2, 3, 4], 3), vec![0, 2, 3]);
        assert_eq!(spread_set(&p, &[1, 4], 1), vec![1]);
        assert_eq!(auto_set_size(1), 1);
        assert_eq!(auto_set_size(2), 1);
        assert_eq!(auto_set_size(12), 3);
        assert_eq!(auto_set_size(140), 4);
    }
}
