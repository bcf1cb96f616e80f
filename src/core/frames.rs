//! The local→global transform `T_F_M` from the frame markers O, A, B (Algorithm 1 and better).
//!
//! The mobile Mocap's frame M is defined by the plate: origin at O, x towards A, B in the
//! xy-plane. The fixed Mocap sees O, A, B in F each frame; from them we build `T_F_M(n)`.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use nalgebra::Rotation3;

use super::geometry::{nearest_rotation, AffineMap};

/// How `T_F_M` is built from the observed O, A, B.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Basis {
    /// Algorithm 1 exactly: columns û = OA/|OA|, v̂ = OB/|OB|, ŵ = (u×v)/|u×v|. Not
    /// orthogonal when the angle AOB is not 90°, which shears every transformed point.
    Paper,
    /// x = OA/|OA|, z = normal of the plate, y = z × x: the frame that the Mocap's own
    /// alignment defines. Uses B only for the plane.
    Orthonormal,
    /// Least-squares rigid fit (Söderkvist–Wedin / Kabsch) of the plate's geometry onto the
    /// observed O, A, B: every marker's noise is averaged, and the fit residual is reported.
    Rigid,
}

impl Basis {
    pub const ALL: [Basis; 3] = [Basis::Paper, Basis::Orthonormal, Basis::Rigid];
    pub fn name(self) -> &'static str {
        match self {
            Basis::Paper => "paper",
            Basis::Orthonormal => "orthonormal",
            Basis::Rigid => "rigid",
        }
    }
}

/// Why one frame's O, A, B cannot define a frame.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[non_exhaustive]
pub enum FrameError {
    #[error("a frame marker is missing")]
    Missing,
    #[error("a frame marker coordinate is not finite")]
    NonFinite,
    #[error("markers {0} coincide (closer than {MIN_SEPARATION_M} m)")]
    Coincident(&'static str),
    #[error("O, A, B are collinear (angle AOB {angle_deg:.2}°)")]
    Collinear { angle_deg: f64 },
}

/// Closer than this, two frame markers are taken as one (a marker swap or a ghost).
pub const MIN_SEPARATION_M: f64 = 1e-3;
/// Below this sine of the angle AOB, the plate's normal is not defined well enough.
pub const MIN_SINE: f64 = 0.1;

/// The frame markers' coordinates in M (metres): O at the origin, A on +x, B in the xy-plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlateGeometry {
    pub o: Vector3<f64>,
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
}

impl PlateGeometry {
    /// From the lengths |OA|, |OB| and the angle AOB.
    pub fn from_shape(oa: f64, ob: f64, angle_rad: f64) -> Self {
        Self {
            o: Vector3::zeros(),
            a: Vector3::new(oa, 0.0, 0.0),
            b: Vector3::new(ob * angle_rad.cos(), ob * angle_rad.sin(), 0.0),
        }
    }

    /// The shape of any three points, expressed in the plate's canonical frame.
    pub fn from_points(
        o: &Vector3<f64>,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
    ) -> Result<Self, FrameError> {
        let (u, v) = checked_edges(o, a, b)?;
        Ok(Self::from_shape(u.norm(), v.norm(), u.angle(&v)))
    }

    /// The mean shape over all frames where the three markers were observed: the plate is
    /// rigid, so its distances and angle are the same in every frame and averaging them
    /// removes the fixed Mocap's noise. `None` when no frame is usable.
    pub fn estimate<'a>(frames: impl IntoIterator<Item = [&'a Vector3<f64>; 3]>) -> Option<Self> {
        let (mut oa, mut ob, mut ang, mut n) = (0.0, 0.0, 0.0, 0usize);
        for [o, a, b] in frames {
            if let Ok((u, v)) = checked_edges(o, a, b) {
                oa += u.norm();
                ob += v.norm();
                ang += u.angle(&v);
                n += 1;
            }
        }
        (n > 0).then(|| Self::from_shape(oa / n as f64, ob / n as f64, ang / n as f64))
    }

    pub fn angle_aob_rad(&self) -> f64 {
        (self.a - self.o).angle(&(self.b - self.o))
    }
}

fn checked_edges(
    o: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
) -> Result<(Vector3<f64>, Vector3<f64>), FrameError> {
    if !(o
        .iter()
        .chain(a.iter())
        .chain(b.iter())
        .all(|c| c.is_finite()))
    {
        return Err(FrameError::NonFinite);
    }
    let u = a - o;
    let v = b - o;
    if u.norm() < MIN_SEPARATION_M {
        return Err(FrameError::Coincident("O and A"));
    }
    if v.norm() < MIN_SEPARATION_M {
        return Err(FrameError::Coincident("O and B"));
    }
    if (b - a).norm() < MIN_SEPARATION_M {
        return Err(FrameError::Coincident("A and B"));
    }
    let sine = u.cross(&v).norm() / (u.norm() * v.norm());
    if sine < MIN_SINE {
        return Err(FrameError::Collinear {
            angle_deg: u.angle(&v).to_degrees(),
        });
    }
    Ok((u, v))
}

/// The orthonormal basis (x to A, z normal) of the plate's coordinates in M: the identity
/// for a plate in canonical form, kept general for a nominal plate given otherwise.
fn plate_frame(plate: &PlateGeometry) -> Matrix3<f64> {
    let u = plate.a - plate.o;
    let v = plate.b - plate.o;
    let x = u.normalize();
    let z = u.cross(&v).normalize();
    Matrix3::from_columns(&[x, z.cross(&x), z])
}

/// `T_F_M` for one frame, and the rigid fit's RMS residual (0 for the other bases).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatePose {
    pub t_f_m: AffineMap,
    pub residual_m: f64,
}

/// Builds `T_F_M` from the observed O, A, B in F (Algorithm 1 for `Basis::Paper`).
pub fn plate_pose(
    basis: Basis,
    plate: &PlateGeometry,
    o: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
) -> Result<PlatePose, FrameError> {
    let (u, v) = checked_edges(o, a, b)?;
    match basis {
        Basis::Paper => {
            let w = u.cross(&v);
            let linear = Matrix3::from_columns(&[u.normalize(), v.normalize(), w.normalize()]);
            Ok(PlatePose {
                t_f_m: AffineMap::new(linear, *o),
                residual_m: 0.0,
            })
        }
        Basis::Orthonormal => {
            let x = u.normalize();
            let z = u.cross(&v).normalize();
            let y = z.cross(&x);
            Ok(PlatePose {
                t_f_m: AffineMap::new(Matrix3::from_columns(&[x, y, z]), *o),
                residual_m: 0.0,
            })
        }
        Basis::Rigid => {
            // Kabsch: the rotation maximising tr(Rᵀ H) is the polar factor of the
            // cross-covariance H. With three points H has rank 2, which rules out plain
            // Newton polar iterations; Müller et al.'s robust extraction
            // (`Rotation3::from_matrix_eps`) copes, and started from the orthonormal basis
            // (already within noise of the answer) it needs a few iterations instead of an
            // SVD. `rigid_basis_matches_svd_kabsch` checks it against the SVD solution.
            let src = [plate.o, plate.a, plate.b];
            let dst = [*o, *a, *b];
            let cs = (src[0] + src[1] + src[2]) / 3.0;
            let cd = (dst[0] + dst[1] + dst[2]) / 3.0;
            let h = (0..3).fold(Matrix3::zeros(), |h, i| {
                h + (dst[i] - cd) * (src[i] - cs).transpose()
            });
            let x = u.normalize();
            let z = u.cross(&v).normalize();
            let guess =
                Matrix3::from_columns(&[x, z.cross(&x), z]) * plate_frame(plate).transpose();
            let r =
                Rotation3::from_matrix_eps(&h, 1e-12, 50, Rotation3::from_matrix_unchecked(guess))
                    .into_inner();
            let map = AffineMap::new(r, cd - r * cs);
            if !map.is_finite() {
                return Err(FrameError::NonFinite);
            }
            let rms = (src
                .iter()
                .zip(&dst)
                .map(|(s, d)| (map.apply(s) - d).norm_squared())
                .sum::<f64>()
                / 3.0)
                .sqrt();
            Ok(PlatePose {
                t_f_m: map,
                residual_m: rms,
            })
        }
    }
}

/// Smooths a sequence of plate poses by a local quadratic fit over ±`half_window` frames
/// (missing poses skipped; Savitzky–Golay where no pose is missing). The bar is carried by
/// a robot and moves smoothly, while the fixed Mocap's noise on a 100 mm plate tilts each
/// frame's pose independently; the fit cuts that tilt noise by about √(2k+1)·0.6 and, unlike
/// a moving average, has no bias for motion with constant acceleration. Rotations are
/// fitted entry by entry then projected back onto SO(3); the paper's non-orthogonal basis
/// is kept as it is.
pub fn smooth_poses(
    poses: &[Option<PlatePose>],
    half_window: usize,
    orthonormal: bool,
) -> Vec<Option<PlatePose>> {
    if half_window == 0 {
        return poses.to_vec();
    }
    let n = poses.len();
    (0..n)
        .map(|i| {
            poses[i]?;
            let lo = i.saturating_sub(half_window);
            let hi = (i + half_window + 1).min(n);
            // Moments of the offsets t = j − i and the entries' weighted sums.
            let mut m = [0.0f64; 5];
            let mut sy = [[0.0f64; 13]; 3];
            for (j, p) in poses.iter().enumerate().take(hi).skip(lo) {
                let Some(p) = p else { continue };
                let t = j as f64 - i as f64;
                let tp = [1.0, t, t * t];
                for (k, mk) in m.iter_mut().enumerate() {
                    *mk += t.powi(k as i32);
                }
                let y = pose_entries(p);
                for (d, row) in sy.iter_mut().enumerate() {
                    for (e, v) in row.iter_mut().enumerate() {
                        *v += tp[d] * y[e];
                    }
                }
            }
            // Solve the 3×3 normal equations of the quadratic for its value at t = 0 (the
            // design is tiny and well conditioned with centred offsets); fall back to the
            // mean when fewer than four poses or a one-sided window leave it ill-posed.
            let a = Matrix3::new(m[0], m[1], m[2], m[1], m[2], m[3], m[2], m[3], m[4]);
            let intercept_weights = if m[0] >= 4.0 {
                a.try_inverse()
                    .map(|inv| Vector3::new(inv[(0, 0)], inv[(0, 1)], inv[(0, 2)]))
            } else {
                None
            };
            let mut y = [0.0f64; 13];
            for (e, v) in y.iter_mut().enumerate() {
                *v = match intercept_weights {
                    Some(w) => w[0] * sy[0][e] + w[1] * sy[1][e] + w[2] * sy[2][e],
                    None => sy[0][e] / m[0],
                };
            }
            let lin = Matrix3::from_fn(|r, c| y[3 * r + c]);
            let lin = if orthonormal {
                nearest_rotation(&lin)?
            } else {
                lin
            };
            Some(PlatePose {
                t_f_m: AffineMap::new(lin, Vector3::new(y[9], y[10], y[11])),
                residual_m: y[12].max(0.0),
            })
        })
        .collect()
}

fn pose_entries(p: &PlatePose) -> [f64; 13] {
    let l = &p.t_f_m.linear;
    let t = &p.t_f_m.translation;
    [
        l[(0, 0)],
        l[(0, 1)],
        l[(0, 2)],
        l[(1, 0)],
        l[(1, 1)],
        l[(1, 2)],
        l[(2, 0)],
        l[(2, 1)],
        l[(2, 2)],
        t.x,
        t.y,
        t.z,
        p.residual_m,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use proptest::prelude::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn all_bases_agree_on_a_right_angled_plate() {
        let r = Rotation3::from_euler_angles(0.1, 0.2, 0.3).into_inner();
        let t = v(1.0, 2.0, 3.0);
        let plate = PlateGeometry::from_shape(0.1, 0.1, std::f64::consts::FRAC_PI_2);
        let [o, a, b] = [plate.o, plate.a, plate.b].map(|p| r * p + t);
        let p_m = v(0.3, -1.0, 2.5);
        for basis in Basis::ALL {
            let pose = plate_pose(basis, &plate, &o, &a, &b).unwrap();
            assert!(
                (pose.t_f_m.apply(&p_m) - (r * p_m + t)).norm() < 1e-12,
                "{basis:?}"
            );
        }
    }

    #[test]
    fn paper_basis_shears_when_the_plate_is_not_square() {
        // B at 91.5°: the paper's basis maps M's y axis along OB, 1.5° off the true y.
        let plate = PlateGeometry::from_shape(0.1, 0.1, 91.5f64.to_radians());
        let p_m = v(0.0, 3.0, 0.0);
        let paper = plate_pose(Basis::Paper, &plate, &plate.o, &plate.a, &plate.b).unwrap();
        let ortho = plate_pose(Basis::Orthonormal, &plate, &plate.o, &plate.a, &plate.b).unwrap();
        let rigid = plate_pose(Basis::Rigid, &plate, &plate.o, &plate.a, &plate.b).unwrap();
        let shear = (paper.t_f_m.apply(&p_m) - p_m).norm();
        assert!(
            (shear - 3.0 * 2.0 * (0.75f64.to_radians()).sin()).abs() < 1e-9,
            "{shear}"
        );
        assert!((ortho.t_f_m.apply(&p_m) - p_m).norm() < 1e-12);
        assert!((rigid.t_f_m.apply(&p_m) - p_m).norm() < 1e-12);
        assert!(rigid.residual_m < 1e-12);
    }

    #[test]
    fn degenerate_markers_are_errors() {
        let plate = PlateGeometry::from_shape(0.1, 0.1, 1.5);
        let o = v(0.0, 0.0, 0.0);
        let a = v(0.1, 0.0, 0.0);
        for basis in Basis::ALL {
            assert_eq!(
                plate_pose(basis, &plate, &o, &o, &a),
                Err(FrameError::Coincident("O and A"))
            );
            assert!(matches!(
                plate_pose(basis, &plate, &o, &a, &v(0.2, 0.001, 0.0)),
                Err(FrameError::Collinear { .. })
            ));
            assert_eq!(
                plate_pose(basis, &plate, &o, &a, &v(f64::NAN, 0.0, 0.0)),
                Err(FrameError::NonFinite)
            );
        }
    }

    proptest! {
        // seeded: the same cases on every run
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
        #[test]
        fn rigid_and_orthonormal_are_rotations_and_invert_the_plate(
            roll in -3.0..3.0f64, pitch in -1.5..1.5f64, yaw in -3.0..3.0f64,
            tx in -5.0..5.0f64, ty in -5.0..5.0f64, tz in -5.0..5.0f64,
            angle in 60.0..120.0f64, oa in 0.05..0.3f64, ob in 0.05..0.3f64,
        ) {
            let r = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
            let t = v(tx, ty, tz);
            let plate = PlateGeometry::from_shape(oa, ob, angle.to_radians());
            let [o, a, b] = [plate.o, plate.a, plate.b].map(|p| r * p + t);
            for basis in [Basis::Orthonormal, Basis::Rigid] {
                let pose = plate_pose(basis, &plate, &o, &a, &b).unwrap();
                let l = pose.t_f_m.linear;
                prop_assert!((l.transpose() * l - Matrix3::identity()).norm() < 1e-9);
                prop_assert!((l.determinant() - 1.0).abs() < 1e-9);
                prop_assert!((l - r).norm() < 1e-7);
                prop_assert!((pose.t_f_m.translation - t).norm() < 1e-9);
            }
            let est = PlateGeometry::from_points(&o, &a, &b).unwrap();
            prop_assert!((est.b - plate.b).norm() < 1e-9);
        }
    }

    proptest! {
        // seeded: the same cases on every run
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
        #[test]
        fn rigid_basis_matches_svd_kabsch(
            roll in -3.0..3.0f64, pitch in -1.5..1.5f64, yaw in -3.0..3.0f64,
            noise in proptest::collection::vec(-2e-3..2e-3f64, 9), angle in 80.0..100.0f64,
        ) {
            let r = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
            let t = v(0.5, -1.0, 2.0);
            let plate = PlateGeometry::from_shape(0.1, 0.12, angle.to_radians());
            let src = [plate.o, plate.a, plate.b];
            let dst: Vec<Vector3<f64>> = src.iter().enumerate().map(|(i, p)| r * p + t + v(noise[3 * i], noise[3 * i + 1], noise[3 * i + 2])).collect();
            let fast = plate_pose(Basis::Rigid, &plate, &dst[0], &dst[1], &dst[2]).unwrap();
            let svd = crate::core::geometry::fit_similarity(&src, &dst, None, false).unwrap();
            prop_assert!((fast.t_f_m.linear - svd.rotation).norm() < 1e-9, "{} vs {}", fast.t_f_m.linear, svd.rotation);
            prop_assert!((fast.t_f_m.translation - svd.translation).norm() < 1e-9);
        }
    }

    #[test]
    fn smoothing_is_exact_for_quadratic_translation_and_cuts_noise() {
        let mut rng = crate::core::rng::Rng::new(3);
        let truth = |f: usize| v(0.01 * f as f64, 0.0005 * (f * f) as f64, 1.0);
        let poses: Vec<Option<PlatePose>> = (0..200)
            .map(|f| {
                let r = Rotation3::from_euler_angles(
                    0.003 * rng.normal(),
                    0.003 * rng.normal(),
                    0.003 * rng.normal(),
                )
                .into_inner();
                (f % 17 != 0).then_some(PlatePose {
                    t_f_m: AffineMap::new(r, truth(f)),
                    residual_m: 0.0,
                })
            })
            .collect();
        let s = smooth_poses(&poses, 10, true);
        let mut raw_tilt = 0.0;
        let mut smooth_tilt = 0.0;
        for (f, (p, q)) in poses.iter().zip(&s).enumerate() {
            let (Some(p), Some(q)) = (p, q) else { continue };
            assert!((q.t_f_m.translation - truth(f)).norm() < 1e-9, "frame {f}");
            raw_tilt += (p.t_f_m.linear - Matrix3::identity()).norm();
            smooth_tilt += (q.t_f_m.linear - Matrix3::identity()).norm();
        }
        assert!(smooth_tilt < 0.4 * raw_tilt, "{smooth_tilt} vs {raw_tilt}");
    }

    #[test]
    fn smoothing_keeps_a_constant_pose_and_skips_gaps() {
        let p = PlatePose {
            t_f_m: AffineMap::new(
                Rotation3::from_euler_angles(0.1, 0.0, 0.2).into_inner(),
                v(1.0, 0.0, 0.0),
            ),
            residual_m: 0.0,
        };
        let poses = vec![Some(p), None, Some(p), Some(p)];
        let s = smooth_poses(&poses, 2, true);
        assert!(s[1].is_none());
        for q in s.iter().flatten() {
            assert!((q.t_f_m.linear - p.t_f_m.linear).norm() < 1e-12);
        }
    }
}
