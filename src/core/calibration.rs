//! System calibration (Algorithm 2 and better): maps the transformed points `p_tr = T_F_M · p_M`
//! onto the fixed Mocap's `p_F`.
//!
//! Every model has the form `p_F ≈ G · T_F_M(t) · E · p_M`: `G` corrects errors fixed to the
//! room (the fixed Mocap's distortion, the initial frame definitions), `E` errors fixed to
//! the moving bar (the mobile Mocap's alignment and scale). The paper's affine, and the rigid
//! and similarity models, estimate only `G` (`E = I`); `bilateral` estimates both.
//!
//! Linear least squares are solved by SVD of the (normalised) design matrix, never by the
//! normal equations, whose condition number is the square of the design's.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::geometry::{fit_similarity, AffineMap};

/// The calibration model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// The paper's 3×4 affine `C` (12 parameters), room-fixed.
    Affine,
    /// Rotation and translation (6), room-fixed.
    Rigid,
    /// Rotation, uniform scale and translation (7), room-fixed.
    Similarity,
    /// Affine `G` (room) and affine `E` (bar) together (24, with a weak prior `E ≈ I` that
    /// fixes the directions the motion cannot tell apart).
    Bilateral,
}

impl Model {
    pub const ALL: [Model; 4] = [
        Model::Affine,
        Model::Rigid,
        Model::Similarity,
        Model::Bilateral,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Model::Affine => "affine",
            Model::Rigid => "rigid",
            Model::Similarity => "similarity",
            Model::Bilateral => "bilateral",
        }
    }
    /// The fewest points for which the model is determined.
    pub fn min_points(self) -> usize {
        match self {
            Model::Affine => 4,
            Model::Rigid | Model::Similarity => 3,
            Model::Bilateral => 8,
        }
    }
}

/// Outlier handling.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Robust {
    None,
    /// Huber IRLS: residuals beyond `k` robust standard deviations get weight `k·σ/|r|`.
    Huber {
        k: f64,
    },
}

/// Limits beyond which a fit is refused as ill-posed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitLimits {
    /// The RMS distance of the points from their centroid must be at least this (m).
    pub min_extent_m: f64,
    /// Ratio of the thinnest to the widest axis of the point cloud (standard deviations)
    /// below which the cloud counts as flat (affine, bilateral) or as a line (rigid,
    /// similarity: second axis).
    pub min_axis_ratio: f64,
    /// The normalised design matrix's condition number must stay below this.
    pub max_condition: f64,
}

impl Default for FitLimits {
    fn default() -> Self {
        Self {
            min_extent_m: 0.02,
            min_axis_ratio: 0.01,
            max_condition: 1e6,
        }
    }
}

/// One correspondence: a marker seen by the mobile Mocap (`p_m`, in M), the plate pose at
/// that time (`t_f_m`) and the same marker seen by the fixed Mocap (`p_f`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    pub p_m: Vector3<f64>,
    pub t_f_m: AffineMap,
    pub p_f: Vector3<f64>,
}

impl Correspondence {
    pub fn p_tr(&self) -> Vector3<f64> {
        self.t_f_m.apply(&self.p_m)
    }
}

/// Why a calibration cannot be fitted.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CalibrationError {
    #[error("{model} calibration needs at least {needed} points, got {got}")]
    TooFewPoints {
        model: &'static str,
        needed: usize,
        got: usize,
    },
    #[error("{model} calibration refused: the points span only {extent_mm:.1} mm RMS around their centroid (need {min_mm:.1} mm); record a calibration movement that covers more space")]
    TooClustered {
        model: &'static str,
        extent_mm: f64,
        min_mm: f64,
    },
    #[error("{model} calibration refused: the points lie nearly on a {shape} (axis ratio {ratio:.2e} < {min:.0e}); the fit would be ill-posed")]
    Degenerate {
        model: &'static str,
        shape: &'static str,
        ratio: f64,
        min: f64,
    },
    #[error("{model} calibration refused: condition number {condition:.3e} exceeds {max:.1e}")]
    IllConditioned {
        model: &'static str,
        condition: f64,
        max: f64,
    },
    #[error("{model} calibration failed: {what}")]
    Numerical {
        model: &'static str,
        what: &'static str,
    },
}

/// A fitted calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub model: Model,
    /// `G`, fixed to the room.
    pub room: AffineMap,
    /// `E`, fixed to the bar (identity for the room-only models).
    pub bar: AffineMap,
    pub n_points: usize,
    /// RMS of the residuals on the fitting points (m).
    pub rms_residual_m: f64,
    /// Condition number of the fit (normalised design matrix; for rigid and similarity the
    /// ratio of the cloud's first to second axis).
    pub condition: f64,
    pub iterations: usize,
}

impl Calibration {
    pub fn identity() -> Self {
        Self {
            model: Model::Affine,
            room: AffineMap::identity(),
            bar: AffineMap::identity(),
            n_points: 0,
            rms_residual_m: 0.0,
            condition: 1.0,
            iterations: 0,
        }
    }

    /// The calibrated global position `G · T_F_M · E · p_M`.
    #[inline]
    pub fn apply(&self, t_f_m: &AffineMap, p_m: &Vector3<f64>) -> Vector3<f64> {
        self.room.apply(&t_f_m.apply(&self.bar.apply(p_m)))
    }
}

/// Fits `model` to the correspondences.
pub fn fit(
    model: Model,
    robust: Robust,
    points: &[Correspondence],
    limits: &FitLimits,
) -> Result<Calibration, CalibrationError> {
    let name = model.name();
    if points.len() < model.min_points() {
        return Err(CalibrationError::TooFewPoints {
            model: name,
            needed: model.min_points(),
            got: points.len(),
        });
    }
    let src: Vec<Vector3<f64>> = points.iter().map(Correspondence::p_tr).collect();
    let spread = cloud_axes(&src);
    let extent = spread.iter().map(|s| s * s).sum::<f64>().sqrt();
    if extent < limits.min_extent_m {
        return Err(CalibrationError::TooClustered {
            model: name,
            extent_mm: extent * 1e3,
            min_mm: limits.min_extent_m * 1e3,
        });
    }
    let (axis, shape) = match model {
        Model::Affine | Model::Bilateral => (2, "plane"),
        Model::Rigid | Model::Similarity => (1, "line"),
    };
    let ratio = spread[axis] / spread[0];
    if ratio.is_nan() || ratio < limits.min_axis_ratio {
        return Err(CalibrationError::Degenerate {
            model: name,
            shape,
            ratio,
            min: limits.min_axis_ratio,
        });
    }

    let mut weights = vec![1.0; points.len()];
    let rounds = match robust {
        Robust::None => 1,
        Robust::Huber { .. } => 20,
    };
    let mut cal = Calibration::identity();
    for round in 0..rounds {
        cal = fit_weighted(
            model,
            points,
            &src,
            &weights,
            spread[0] / spread[1].max(1e-300),
        )?;
        if cal.condition > limits.max_condition {
            return Err(CalibrationError::IllConditioned {
                model: name,
                condition: cal.condition,
                max: limits.max_condition,
            });
        }
        let Robust::Huber { k } = robust else { break };
        let res: Vec<f64> = points
            .iter()
            .map(|c| (cal.apply(&c.t_f_m, &c.p_m) - c.p_f).norm())
            .collect();
        let sigma = (1.4826 * median(&res)).max(1e-6);
        let new: Vec<f64> = res
            .iter()
            .map(|&r| if r <= k * sigma { 1.0 } else { k * sigma / r })
            .collect();
        let change = new
            .iter()
            .zip(&weights)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        weights = new;
        cal.iterations = round + 1;
        if change < 1e-6 {
            break;
        }
    }
    let sq: f64 = points
        .iter()
        .map(|c| (cal.apply(&c.t_f_m, &c.p_m) - c.p_f).norm_squared())
        .sum();
    cal.rms_residual_m = (sq / points.len() as f64).sqrt();
    cal.n_points = points.len();
    Ok(cal)
}

fn fit_weighted(
    model: Model,
    points: &[Correspondence],
    src: &[Vector3<f64>],
    weights: &[f64],
    line_condition: f64,
) -> Result<Calibration, CalibrationError> {
    let name = model.name();
    let dst: Vec<Vector3<f64>> = points.iter().map(|c| c.p_f).collect();
    let mut cal = Calibration {
        model,
        ..Calibration::identity()
    };
    match model {
        Model::Rigid | Model::Similarity => {
            let f = fit_similarity(src, &dst, Some(weights), model == Model::Similarity).ok_or(
                CalibrationError::Numerical {
                    model: name,
                    what: "SVD did not converge",
                },
            )?;
            cal.room = f.map();
            cal.condition = line_condition;
        }
        Model::Affine => {
            let (map, cond) =
                affine_lsq(src, &dst, weights).ok_or(CalibrationError::Numerical {
                    model: name,
                    what: "SVD did not converge",
                })?;
            cal.room = map;
            cal.condition = cond;
        }
        Model::Bilateral => {
            let (g, e, cond, iters) =
                bilateral(points, weights).ok_or(CalibrationError::Numerical {
                    model: name,
                    what: "alternating least squares diverged",
                })?;
            cal.room = g;
            cal.bar = e;
            cal.condition = cond;
            cal.iterations = iters;
        }
    }
    if !(cal.room.is_finite() && cal.bar.is_finite()) {
        return Err(CalibrationError::Numerical {
            model: name,
            what: "non-finite parameters",
        });
    }
    Ok(cal)
}

/// Standard deviations of the cloud along its principal axes, largest first (m).
fn cloud_axes(p: &[Vector3<f64>]) -> Vector3<f64> {
    let n = p.len().max(1) as f64;
    let c = p.iter().sum::<Vector3<f64>>() / n;
    let mut s = Matrix3::zeros();
    for q in p {
        let d = q - c;
        s += d * d.transpose();
    }
    let mut ev = (s / n).symmetric_eigenvalues().map(|v| v.max(0.0).sqrt());
    ev.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    ev
}

/// Solves `min Σ w ‖A src + t − dst‖²` by SVD of the normalised design `[ (src − c)/s, 1 ]`;
/// returns the map and the design's condition number.
fn affine_lsq(src: &[Vector3<f64>], dst: &[Vector3<f64>], w: &[f64]) -> Option<(AffineMap, f64)> {
    let n = src.len();
    let c = src.iter().sum::<Vector3<f64>>() / n as f64;
    let s = (src.iter().map(|p| (p - c).norm_squared()).sum::<f64>() / n as f64)
        .sqrt()
        .max(1e-12);
    let mut a = DMatrix::zeros(n, 4);
    let mut b = DMatrix::zeros(n, 3);
    for i in 0..n {
        let sw = w[i].sqrt();
        let q = (src[i] - c) / s;
        for j in 0..3 {
            a[(i, j)] = sw * q[j];
            b[(i, j)] = sw * dst[i][j];
        }
        a[(i, 3)] = sw;
    }
    let svd = a.svd(true, true);
    let sv = &svd.singular_values;
    let cond = sv.max() / sv.min();
    let x = svd.solve(&b, 1e-14).ok()?; // 4×3: rows are [q coefficients; constant]
                                        // dst = Mᵀ q + k with q = (p − c)/s  ⇒  dst = (Mᵀ/s) p + (k − Mᵀ c / s)
    let mt = Matrix3::from_fn(|i, j| x[(j, i)]) / s;
    let k = Vector3::new(x[(3, 0)], x[(3, 1)], x[(3, 2)]);
    Some((AffineMap::new(mt, k - mt * c), cond))
}

/// Levenberg–Marquardt on the 24 parameters of `p_F ≈ G · T(t) · E · p_M`, from `E = I`
/// and the affine `G`. (Alternating least squares, the obvious method for a bilinear model,
/// crawls when the bar turns little: the directions that trade G against E are weak.)
fn bilateral(points: &[Correspondence], w: &[f64]) -> Option<(AffineMap, AffineMap, f64, usize)> {
    let n = points.len();
    let dst: Vec<Vector3<f64>> = points.iter().map(|c| c.p_f).collect();
    let g0 = affine_lsq(
        &points.iter().map(Correspondence::p_tr).collect::<Vec<_>>(),
        &dst,
        w,
    )?
    .0;
    // Parameters: G row by row [a00 a01 a02 t0 …] then E likewise.
    let pack = |g: &AffineMap, e: &AffineMap| -> [f64; 24] {
        let mut x = [0.0; 24];
        for (k, m) in [g, e].iter().enumerate() {
            for i in 0..3 {
                for j in 0..3 {
                    x[12 * k + 4 * i + j] = m.linear[(i, j)];
                }
                x[12 * k + 4 * i + 3] = m.translation[i];
            }
        }
        x
    };
    let unpack = |x: &[f64]| -> (AffineMap, AffineMap) {
        let m = |o: usize| {
            AffineMap::new(
                Matrix3::from_fn(|i, j| x[o + 4 * i + j]),
                Vector3::new(x[o + 3], x[o + 7], x[o + 11]),
            )
        };
        (m(0), m(12))
    };
    let identity = pack(&AffineMap::identity(), &AffineMap::identity());
    // A weak prior E ≈ I (weight μ per parameter) picks, among the (G, E) pairs that fit
    // the data equally, the one nearest a perfect bar; it is far below the data term.
    let mu = 1e-8 * n as f64;
    let cost = |x: &[f64; 24]| -> f64 {
        let (g, e) = unpack(x);
        let data: f64 = points
            .iter()
            .zip(w)
            .map(|(c, wi)| wi * (g.apply(&c.t_f_m.apply(&e.apply(&c.p_m))) - c.p_f).norm_squared())
            .sum();
        data + mu * (12..24).map(|k| (x[k] - identity[k]).powi(2)).sum::<f64>()
    };
    // Rows: the weighted data, then the prior's 12 (E's parameters against I).
    let linearise = |x: &[f64; 24]| -> (DMatrix<f64>, DVector<f64>) {
        let (g, e) = unpack(x);
        let rows = 3 * n + 12;
        let mut jac = DMatrix::zeros(rows, 24);
        let mut r = DVector::zeros(rows);
        for (k, cp) in points.iter().enumerate() {
            let sw = w[k].sqrt();
            let ep = e.apply(&cp.p_m);
            let q = cp.t_f_m.apply(&ep);
            let res = g.apply(&q) - cp.p_f;
            let m = g.linear * cp.t_f_m.linear;
            for i in 0..3 {
                let row = 3 * k + i;
                for j in 0..3 {
                    jac[(row, 4 * i + j)] = sw * q[j];
                    for b in 0..3 {
                        jac[(row, 12 + 4 * j + b)] = sw * m[(i, j)] * cp.p_m[b];
                    }
                    jac[(row, 12 + 4 * j + 3)] = sw * m[(i, j)];
                }
                jac[(row, 4 * i + 3)] = sw;
                r[row] = sw * res[i];
            }
        }
        let smu = mu.sqrt();
        for p in 0..12 {
            jac[(3 * n + p, 12 + p)] = smu;
            r[3 * n + p] = smu * (x[12 + p] - identity[12 + p]);
        }
        (jac, r)
    };
    let x0 = pack(&g0, &AffineMap::identity());
    // the data's conditioning at the start, reported with the fit
    let sv = linearise(&x0).0.rows(0, 3 * n).singular_values();
    let cond = sv.max() / sv.min().max(1e-300);
    let out = super::lm::minimise(
        x0,
        &super::lm::Settings {
            lambda: 1e-6,
            rel_tol: 1e-12,
            max_iterations: 100,
        },
        linearise,
        |x, d| {
            let mut t = *x;
            for (t, d) in t.iter_mut().zip(d) {
                *t += d;
            }
            t
        },
        cost,
    )?;
    let (g, e) = unpack(&out.x);
    Some((g, e, cond, out.iterations))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => 0.0,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// Deterministic pseudo-random numbers in [-1, 1) (SplitMix64).
    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    fn scene(g: AffineMap, e: AffineMap, n: usize, seed: u64) -> Vec<Correspondence> {
        let mut r = rng(seed);
        (0..n)
            .map(|_| {
                let rot =
                    Rotation3::from_euler_angles(0.3 * r(), 0.3 * r(), 3.0 * r()).into_inner();
                let t_f_m =
                    AffineMap::new(rot, Vector3::new(2.0 * r(), 2.0 * r(), 1.0 + 0.3 * r()));
                let p_m = Vector3::new(0.5 * r(), 0.5 * r(), 3.0 + 0.5 * r());
                let p_f = g.apply(&t_f_m.apply(&e.apply(&p_m)));
                Correspondence { p_m, t_f_m, p_f }
            })
            .collect()
    }

    fn small_affine(seed: u64, size: f64) -> AffineMap {
        let mut r = rng(seed);
        AffineMap::new(
            Matrix3::identity() + Matrix3::from_fn(|_, _| size * r()),
            Vector3::new(size * r(), size * r(), size * r()),
        )
    }

    #[test]
    fn affine_recovers_an_exact_affine_map() {
        let g = small_affine(1, 0.01);
        let pts = scene(g, AffineMap::identity(), 60, 2);
        let cal = fit(Model::Affine, Robust::None, &pts, &FitLimits::default()).unwrap();
        assert!((cal.room.linear - g.linear).norm() < 1e-9);
        assert!((cal.room.translation - g.translation).norm() < 1e-9);
        assert!(cal.rms_residual_m < 1e-9);
    }

    #[test]
    fn bilateral_recovers_bar_and_room_errors_that_affine_cannot() {
        let g = small_affine(3, 0.003);
        let e = small_affine(4, 0.003);
        let pts = scene(g, e, 200, 5);
        let lim = FitLimits::default();
        let aff = fit(Model::Affine, Robust::None, &pts, &lim).unwrap();
        let bil = fit(Model::Bilateral, Robust::None, &pts, &lim).unwrap();
        assert!(aff.rms_residual_m > 1e-3, "{}", aff.rms_residual_m);
        assert!(bil.rms_residual_m < 1e-7, "{}", bil.rms_residual_m);
        let test = scene(g, e, 50, 6);
        let worst = test
            .iter()
            .map(|c| (bil.apply(&c.t_f_m, &c.p_m) - c.p_f).norm())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{worst}");
    }

    #[test]
    fn rigid_and_similarity_recover_their_maps() {
        let rot = Rotation3::from_euler_angles(0.01, -0.02, 0.03).into_inner();
        let g = AffineMap::new(rot * 1.002, Vector3::new(0.01, -0.02, 0.005));
        let pts = scene(g, AffineMap::identity(), 40, 7);
        let sim = fit(Model::Similarity, Robust::None, &pts, &FitLimits::default()).unwrap();
        assert!((sim.room.linear - g.linear).norm() < 1e-9);
        let g = AffineMap::new(rot, Vector3::new(0.01, -0.02, 0.005));
        let pts = scene(g, AffineMap::identity(), 40, 7);
        let rig = fit(Model::Rigid, Robust::None, &pts, &FitLimits::default()).unwrap();
        assert!((rig.room.linear - g.linear).norm() < 1e-9);
    }

    #[test]
    fn huber_ignores_gross_outliers() {
        let g = small_affine(8, 0.005);
        let mut pts = scene(g, AffineMap::identity(), 100, 9);
        let mut r = rng(10);
        for c in pts.iter_mut() {
            c.p_f += Vector3::new(r(), r(), r()) * 2e-4;
        }
        for c in pts.iter_mut().step_by(10) {
            c.p_f += Vector3::new(0.05, -0.08, 0.03); // marker swaps: 10 cm off
        }
        let lim = FitLimits::default();
        let plain = fit(Model::Affine, Robust::None, &pts, &lim).unwrap();
        let huber = fit(Model::Affine, Robust::Huber { k: 1.345 }, &pts, &lim).unwrap();
        let err = |c: &Calibration| {
            (c.room.linear - g.linear).norm() + (c.room.translation - g.translation).norm()
        };
        assert!(
            err(&huber) < 0.2 * err(&plain),
            "{} vs {}",
            err(&huber),
            err(&plain)
        );
    }

    #[test]
    fn ill_posed_fits_are_refused_with_reasons() {
        let lim = FitLimits::default();
        let pts = scene(AffineMap::identity(), AffineMap::identity(), 3, 11);
        assert!(matches!(
            fit(Model::Affine, Robust::None, &pts, &lim),
            Err(CalibrationError::TooFewPoints { .. })
        ));
        let mut pts = scene(AffineMap::identity(), AffineMap::identity(), 50, 12);
        for c in pts.iter_mut() {
            c.t_f_m = AffineMap::identity();
            c.p_m = Vector3::new(0.0, 0.0, 3.0) + (c.p_m - Vector3::new(0.0, 0.0, 3.0)) * 0.001;
            c.p_f = c.p_m;
        }
        assert!(matches!(
            fit(Model::Affine, Robust::None, &pts, &lim),
            Err(CalibrationError::TooClustered { .. })
        ));
        let mut pts = scene(AffineMap::identity(), AffineMap::identity(), 50, 13);
        for c in pts.iter_mut() {
            c.t_f_m = AffineMap::identity();
            c.p_m.z = 3.0; // a flat calibration movement
            c.p_f = c.p_m;
        }
        let e = fit(Model::Affine, Robust::None, &pts, &lim).unwrap_err();
        assert!(
            matches!(e, CalibrationError::Degenerate { shape: "plane", .. }),
            "{e}"
        );
        assert!(fit(Model::Rigid, Robust::None, &pts, &lim).is_ok());
    }
}
