//! Affine maps and least-squares fits of point sets (Kabsch / Umeyama).

use nalgebra::{Matrix3, Vector3};

/// `p ↦ linear · p + translation`. A rigid transform is the case `linear ∈ SO(3)`; the
/// paper's non-orthogonal plate basis and the affine calibration are general cases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AffineMap {
    pub linear: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl AffineMap {
    pub fn identity() -> Self {
        Self {
            linear: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    pub fn new(linear: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            linear,
            translation,
        }
    }

    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.linear * p + self.translation
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &AffineMap) -> AffineMap {
        AffineMap {
            linear: self.linear * other.linear,
            translation: self.linear * other.translation + self.translation,
        }
    }

    pub fn inverse(&self) -> Option<AffineMap> {
        let inv = self.linear.try_inverse()?;
        Some(AffineMap {
            linear: inv,
            translation: -(inv * self.translation),
        })
    }

    pub fn is_finite(&self) -> bool {
        self.linear
            .iter()
            .chain(self.translation.iter())
            .all(|v| v.is_finite())
    }

    /// The 12 numbers row by row, `[l00 l01 l02 t0, l10 …]` (the paper's c11 … c34).
    pub fn to_rows(&self) -> [[f64; 4]; 3] {
        let mut r = [[0.0; 4]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().take(3).enumerate() {
                *v = self.linear[(i, j)];
            }
            row[3] = self.translation[i];
        }
        r
    }
}

/// The rotation nearest to `m` in the Frobenius norm (polar decomposition by SVD).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
    r.iter().all(|v| v.is_finite()).then_some(r)
}

/// Result of a weighted similarity fit `dst ≈ s R src + t`.
#[derive(Debug, Clone, Copy)]
pub struct SimilarityFit {
    pub rotation: Matrix3<f64>,
    pub scale: f64,
    pub translation: Vector3<f64>,
    /// Singular values of the source cloud's weighted scatter, largest first (m²).
    pub spread: Vector3<f64>,
}

impl SimilarityFit {
    pub fn map(&self) -> AffineMap {
        AffineMap::new(self.rotation * self.scale, self.translation)
    }
}

/// Weighted least-squares rigid (`with_scale = false`, Kabsch) or similarity (Umeyama) fit
/// of `src` onto `dst`. `None` when there are fewer than three points of positive weight or
/// the numbers are not finite; degenerate clouds are judged by the caller from `spread`.
pub fn fit_similarity(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
    with_scale: bool,
) -> Option<SimilarityFit> {
    let n = src.len().min(dst.len());
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let wsum: f64 = (0..n).map(w).sum();
    if n < 3 || wsum.is_nan() || wsum <= 0.0 {
        return None;
    }
    let cs = (0..n).map(|i| src[i] * w(i)).sum::<Vector3<f64>>() / wsum;
    let cd = (0..n).map(|i| dst[i] * w(i)).sum::<Vector3<f64>>() / wsum;
    let mut h = Matrix3::zeros();
    let mut scatter = Matrix3::zeros();
    let mut var_src = 0.0;
    for i in 0..n {
        let a = src[i] - cs;
        let b = dst[i] - cd;
        h += w(i) * b * a.transpose();
        scatter += w(i) * a * a.transpose();
        var_src += w(i) * a.norm_squared();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let dm = Vector3::new(1.0, 1.0, d);
    let rotation = u * Matrix3::from_diagonal(&dm) * vt;
    let scale = if with_scale {
        let trace: f64 = svd.singular_values.component_mul(&dm).sum();
        if var_src > 0.0 {
            trace / var_src
        } else {
            return None;
        }
    } else {
        1.0
    };
    let translation = cd - scale * rotation * cs;
    let mut spread = scatter.symmetric_eigenvalues().map(|v| v.max(0.0) / wsum);
    spread.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    let fit = SimilarityFit {
        rotation,
        scale,
        translation,
        spread,
    };
    (fit.map().is_finite()).then_some(fit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn kabsch_recovers_a_known_transform() {
        let r = Rotation3::from_euler_angles(0.3, -0.2, 1.1).into_inner();
        let t = Vector3::new(1.0, -2.0, 0.5);
        let src: Vec<_> = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.3, 0.4, 1.5],
        ]
        .iter()
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .collect();
        let dst: Vec<_> = src.iter().map(|p| 1.5 * r * p + t).collect();
        let f = fit_similarity(&src, &dst, None, true).unwrap();
        assert!((f.rotation - r).norm() < 1e-12);
        assert!((f.scale - 1.5).abs() < 1e-12);
        assert!((f.translation - t).norm() < 1e-12);
        let f = fit_similarity(&src, &src, None, false).unwrap();
        assert!((f.rotation - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn affine_inverse_and_compose() {
        let a = AffineMap::new(
            Matrix3::new(1.0, 0.2, 0.0, 0.0, 1.1, 0.3, 0.1, 0.0, 0.9),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let id = a.compose(&a.inverse().unwrap());
        assert!((id.linear - Matrix3::identity()).norm() < 1e-12);
        assert!(id.translation.norm() < 1e-12);
    }
}
