//! Robot-world–hand-eye calibration (`A X = Z B` in its robot-world form `Z · A_i · X = B_i`):
//! from pairs (flange pose `A_i = T_B_E(q_i)` from the joint angles, bar pose `B_i = T_F_M`
//! seen by the fixed Mocap through O, A, B), find the mount `X = T_E_M` and the base
//! `Z = T_F_B`. Once they are known, robot kinematics alone put the bar in F and the fixed
//! Mocap is no longer needed.
//!
//! A closed-form start (rotations from the null vector of the linear system
//! `R_Ai R_X − R_Zᵀ R_Bi = 0`, Shah 2013, then translations by linear least squares), refined
//! by Levenberg–Marquardt on the frame markers' positions (the quantities the fixed Mocap
//! actually measures, so the residual is in metres and its noise is the Mocap's).

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use thiserror::Error;

use super::geometry::nearest_rotation;

/// One calibration sample.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyeSample {
    /// `T_B_E(q)`: the flange in the base frame, from forward kinematics.
    pub t_b_e: Isometry3<f64>,
    /// The frame markers as the fixed Mocap saw them (F) …
    pub observed: [Vector3<f64>; 3],
    /// … and `T_F_M` fitted to them.
    pub t_f_m: Isometry3<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEyeLimits {
    pub min_samples: usize,
    /// The flange orientations must spread over at least this angle (degrees) …
    pub min_rotation_deg: f64,
    /// … about at least two independent axes: the second-smallest singular value of the
    /// rotation system, relative to the largest, must exceed this.
    pub min_axis_ratio: f64,
}

impl Default for HandEyeLimits {
    fn default() -> Self {
        Self {
            min_samples: 6,
            min_rotation_deg: 15.0,
            min_axis_ratio: 1e-3,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum HandEyeError {
    #[error("hand-eye calibration needs at least {need} samples, got {got}")]
    TooFewSamples { got: usize, need: usize },
    #[error("the flange orientations span only {spread_deg:.1}° (need {min_deg:.1}°): move the wrist through larger rotations")]
    TooLittleRotation { spread_deg: f64, min_deg: f64 },
    #[error("the motions rotate about a single axis (singular-value ratio {ratio:.1e} < {min:.0e}): mount and base cannot be told apart; rotate about at least two different axes")]
    SingleAxis { ratio: f64, min: f64 },
    #[error("hand-eye calibration failed: {0}")]
    Numerical(&'static str),
}

/// The result, with the residuals that say how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyeResult {
    /// `X = T_E_M`, flange → bar frame M.
    pub t_e_m: Isometry3<f64>,
    /// `Z = T_F_B`, fixed frame → robot base.
    pub t_f_b: Isometry3<f64>,
    /// RMS distance between predicted and observed frame markers (m).
    pub rms_marker_m: f64,
    pub max_marker_m: f64,
    /// The same for the closed-form start, before refinement.
    pub closed_form_rms_m: f64,
    pub rotation_spread_deg: f64,
    pub iterations: usize,
}

fn so3(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*v)
}

/// Calibrates from samples; `plate` are O, A, B in M.
pub fn calibrate(
    samples: &[HandEyeSample],
    plate: &[Vector3<f64>; 3],
    limits: &HandEyeLimits,
) -> Result<HandEyeResult, HandEyeError> {
    let n = samples.len();
    if n < limits.min_samples.max(3) {
        return Err(HandEyeError::TooFewSamples {
            got: n,
            need: limits.min_samples.max(3),
        });
    }
    let spread = samples
        .iter()
        .flat_map(|a| {
            samples
                .iter()
                .map(move |b| a.t_b_e.rotation.angle_to(&b.t_b_e.rotation))
        })
        .fold(0.0, f64::max)
        .to_degrees();
    if spread < limits.min_rotation_deg {
        return Err(HandEyeError::TooLittleRotation {
            spread_deg: spread,
            min_deg: limits.min_rotation_deg,
        });
    }

    // Rotations: rows [I ⊗ R_A, −(R_Bᵀ ⊗ I)] on [vec R_X; vec Y], Y = R_Zᵀ (column-major vec).
    let mut m: DMatrix<f64> = DMatrix::zeros(9 * n, 18);
    for (s, smp) in samples.iter().enumerate() {
        let ra = smp.t_b_e.rotation.to_rotation_matrix().into_inner();
        let rb = smp.t_f_m.rotation.to_rotation_matrix().into_inner();
        for col in 0..3 {
            for row in 0..3 {
                let r = 9 * s + 3 * col + row;
                for k in 0..3 {
                    // (R_A X)[row, col] = Σ_k R_A[row, k] X[k, col]
                    m[(r, 3 * col + k)] += ra[(row, k)];
                    // (Y R_B)[row, col] = Σ_k Y[row, k] R_B[k, col]
                    m[(r, 9 + 3 * k + row)] -= rb[(k, col)];
                }
            }
        }
    }
    let svd = m.svd(false, true);
    let vt = svd.v_t.ok_or(HandEyeError::Numerical("SVD failed"))?;
    let sv = &svd.singular_values;
    let order: Vec<usize> = {
        let mut o: Vec<usize> = (0..18).collect();
        o.sort_by(|&a, &b| sv[a].total_cmp(&sv[b]));
        o
    };
    let ratio = sv[order[1]] / sv.max();
    if ratio < limits.min_axis_ratio {
        return Err(HandEyeError::SingleAxis {
            ratio,
            min: limits.min_axis_ratio,
        });
    }
    let v = vt.row(order[0]).transpose();
    let as_rot = |o: usize| -> Option<Matrix3<f64>> {
        let mut x = Matrix3::from_fn(|r, c| v[o + 3 * c + r]);
        if x.determinant() < 0.0 {
            x = -x;
        }
        nearest_rotation(&x)
    };
    let (rx, y) = (
        as_rot(0).ok_or(HandEyeError::Numerical("rotation X"))?,
        as_rot(9).ok_or(HandEyeError::Numerical("rotation Z"))?,
    );
    // The null vector's overall sign is free; both blocks flip together, so fixing each
    // block's determinant positive is consistent only if the blocks agree — check the fit.
    let rz = y.transpose();

    // Translations: R_Z R_A t_X + t_Z = t_B − R_Z t_A.
    let mut a = DMatrix::zeros(3 * n, 6);
    let mut b = DVector::zeros(3 * n);
    for (s, smp) in samples.iter().enumerate() {
        let ra = smp.t_b_e.rotation.to_rotation_matrix().into_inner();
        let k = rz * ra;
        let rhs = smp.t_f_m.translation.vector - rz * smp.t_b_e.translation.vector;
        for i in 0..3 {
            for j in 0..3 {
                a[(3 * s + i, j)] = k[(i, j)];
            }
            a[(3 * s + i, 3 + i)] = 1.0;
            b[3 * s + i] = rhs[i];
        }
    }
    let t = a
        .svd(true, true)
        .solve(&b, 1e-12)
        .map_err(|_| HandEyeError::Numerical("translation solve"))?;
    let iso = |r: Matrix3<f64>, t: Vector3<f64>| {
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        )
    };
    let x0 = iso(rx, Vector3::new(t[0], t[1], t[2]));
    let z0 = iso(rz, Vector3::new(t[3], t[4], t[5]));

    let residuals = |x: &Isometry3<f64>, z: &Isometry3<f64>, out: &mut DVector<f64>| {
        for (s, smp) in samples.iter().enumerate() {
            let pose = z * smp.t_b_e * x;
            for (k, p) in plate.iter().enumerate() {
                let d = pose * nalgebra::Point3::from(*p) - nalgebra::Point3::from(smp.observed[k]);
                out.fixed_rows_mut::<3>(9 * s + 3 * k).copy_from(&d);
            }
        }
    };
    let apply =
        |x: &Isometry3<f64>, z: &Isometry3<f64>, d: &[f64]| -> (Isometry3<f64>, Isometry3<f64>) {
            let dx = Isometry3::from_parts(
                Translation3::new(d[3], d[4], d[5]),
                so3(&Vector3::new(d[0], d[1], d[2])),
            );
            let dz = Isometry3::from_parts(
                Translation3::new(d[9], d[10], d[11]),
                so3(&Vector3::new(d[6], d[7], d[8])),
            );
            (x * dx, dz * z)
        };
    let rows = 9 * n;
    let mut r = DVector::zeros(rows);
    residuals(&x0, &z0, &mut r);
    let closed_form_rms = (r.norm_squared() / (3 * n) as f64).sqrt();
    // the Jacobian by forward differences on the 12 increments
    let linearise = |(x, z): &(Isometry3<f64>, Isometry3<f64>)| {
        let mut r = DVector::zeros(rows);
        residuals(x, z, &mut r);
        let mut jac = DMatrix::zeros(rows, 12);
        let mut rp = DVector::zeros(rows);
        let h = 1e-7;
        for p in 0..12 {
            let mut d = [0.0; 12];
            d[p] = h;
            let (xp, zp) = apply(x, z, &d);
            residuals(&xp, &zp, &mut rp);
            for i in 0..rows {
                jac[(i, p)] = (rp[i] - r[i]) / h;
            }
        }
        (jac, r)
    };
    let out = super::lm::minimise(
        (x0, z0),
        &super::lm::Settings {
            lambda: 1e-3,
            rel_tol: 1e-14,
            max_iterations: 100,
        },
        linearise,
        |(x, z), d| apply(x, z, d),
        |(x, z)| {
            let mut r = DVector::zeros(rows);
            residuals(x, z, &mut r);
            r.norm_squared()
        },
    )
    .ok_or(HandEyeError::Numerical("LM step"))?;
    let ((x, z), cost, iterations) = (out.x, out.cost, out.iterations);
    residuals(&x, &z, &mut r);
    let max = (0..3 * n)
        .map(|k| r.fixed_rows::<3>(3 * k).norm())
        .fold(0.0, f64::max);
    Ok(HandEyeResult {
        t_e_m: x,
        t_f_b: z,
        rms_marker_m: (cost / (3 * n) as f64).sqrt(),
        max_marker_m: max,
        closed_form_rms_m: closed_form_rms,
        rotation_spread_deg: spread,
        iterations,
    })
}
