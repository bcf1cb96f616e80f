//! The mobile Mocap as geometry: its camera frame C (x along the bar, y up, z = depth away
//! from the bar), its nominal and operational capture volumes, and its measurement model's
//! parameters. The random simulation of measurements lives in `sim::mocap`.

use nalgebra::Vector3;
use serde::Serialize;

use super::geometry::AffineMap;

/// A region of space fixed to the camera frame C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "shape", rename_all = "lowercase")]
pub enum Volume {
    /// An axis-aligned box in C: `size` (x, y, z) centred at `center`.
    Box { center: [f64; 3], size: [f64; 3] },
    /// A truncated pyramid along +z from the camera: depths `near..far`, half-angles about
    /// y (horizontal, `half_x_rad`) and x (vertical, `half_y_rad`).
    Frustum {
        near: f64,
        far: f64,
        half_x_rad: f64,
        half_y_rad: f64,
    },
}

impl Volume {
    /// Inside or on a face: the margin to the nearest face is not negative.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.margin(p) >= 0.0
    }

    /// The exact volume in m³.
    pub fn volume_m3(&self) -> f64 {
        match *self {
            Volume::Box { size, .. } => size[0] * size[1] * size[2],
            Volume::Frustum {
                near,
                far,
                half_x_rad,
                half_y_rad,
            } => 4.0 * half_x_rad.tan() * half_y_rad.tan() * (far.powi(3) - near.powi(3)) / 3.0,
        }
    }

    /// The eight corners of a hull that encloses the volume (its own corners).
    pub fn corners(&self) -> [Vector3<f64>; 8] {
        let mut out = [Vector3::zeros(); 8];
        match *self {
            Volume::Box { center, size } => {
                for (i, c) in out.iter_mut().enumerate() {
                    let s = |k: usize| if i >> k & 1 == 1 { 0.5 } else { -0.5 };
                    *c = Vector3::new(
                        center[0] + s(0) * size[0],
                        center[1] + s(1) * size[1],
                        center[2] + s(2) * size[2],
                    );
                }
            }
            Volume::Frustum {
                near,
                far,
                half_x_rad,
                half_y_rad,
            } => {
                for (i, c) in out.iter_mut().enumerate() {
                    let z = if i & 4 == 4 { far } else { near };
                    let sx = if i & 1 == 1 { 1.0 } else { -1.0 };
                    let sy = if i & 2 == 2 { 1.0 } else { -1.0 };
                    *c = Vector3::new(sx * z * half_x_rad.tan(), sy * z * half_y_rad.tan(), z);
                }
            }
        }
        out
    }

    /// The signed distance from `p` to the nearest face (m): positive inside.
    pub fn margin(&self, p: &Vector3<f64>) -> f64 {
        match *self {
            Volume::Box { center, size } => (0..3)
                .map(|k| 0.5 * size[k] - (p[k] - center[k]).abs())
                .fold(f64::INFINITY, f64::min),
            Volume::Frustum {
                near,
                far,
                half_x_rad,
                half_y_rad,
            } => {
                // a side plane through the camera at half-angle a: (z·tan a − |x|)·cos a
                let side = |lat: f64, a: f64| p.z * a.sin() - lat.abs() * a.cos();
                (p.z - near)
                    .min(far - p.z)
                    .min(side(p.x, half_x_rad))
                    .min(side(p.y, half_y_rad))
            }
        }
    }

    /// Where a marker `distance` from the camera keeps the widest margin to every face, on
    /// the side of `side` (the signs of its x and y are taken). Turning the camera moves the
    /// marker over the sphere of that radius; only a translation changes the radius. Up to
    /// a distance where the depth axis still has the widest margin this is on that axis;
    /// beyond it (a subject leaving faster than the arm can follow) it moves towards the far
    /// corner, the farthest point of the volume from the camera.
    ///
    /// The points with margin ≥ m form the volume shrunk by m (a box or a frustum again), and
    /// the sphere meets that convex set while its nearest point is no farther than the radius
    /// and its far corner no nearer: the widest margin is the largest such m (a bisection),
    /// and the point is on the shrunk volume, as deep as the radius allows, then out along
    /// x, then along y. Where no point at that distance is inside, the line through the centre
    /// (see below). Bounded work, no heap. A box off the depth axis is not searched: the point
    /// is on the line through its centre.
    pub fn widest_at(&self, distance: f64, side: &Vector3<f64>) -> Aim {
        let along_centre = self.on_centre_line(distance);
        if let Volume::Box { center, .. } = *self {
            if center[0] != 0.0 || center[1] != 0.0 {
                return along_centre;
            }
        }
        // The volume shrunk by m: the depth of its nearest point (on the axis), its lateral
        // half-widths at depth z, its far depth, and the widest m that leaves anything.
        let near = |m: f64| match *self {
            Volume::Box { center, size } => center[2] - 0.5 * size[2] + m,
            Volume::Frustum {
                near,
                half_x_rad,
                half_y_rad,
                ..
            } => (near + m)
                .max(m / half_x_rad.sin())
                .max(m / half_y_rad.sin()),
        };
        let lateral = |z: f64, m: f64| match *self {
            Volume::Box { size, .. } => (0.5 * size[0] - m, 0.5 * size[1] - m),
            Volume::Frustum {
                half_x_rad,
                half_y_rad,
                ..
            } => (
                (z * half_x_rad.sin() - m) / half_x_rad.cos(),
                (z * half_y_rad.sin() - m) / half_y_rad.cos(),
            ),
        };
        let far = |m: f64| match *self {
            Volume::Box { center, size } => center[2] + 0.5 * size[2] - m,
            Volume::Frustum { far, .. } => far - m,
        };
        let corner = |m: f64| {
            let (x, y) = lateral(far(m), m);
            Vector3::new(x, y, far(m))
        };
        let meets = |m: f64| {
            let c = corner(m);
            near(m) <= c.z
                && c.x >= 0.0
                && c.y >= 0.0
                && near(m) <= distance
                && distance <= c.norm()
        };
        if !(distance.is_finite() && meets(0.0)) {
            // Nearer than the near face or beyond the far corner no point is inside, and no
            // margin is worth keeping: face the subject again (centring is all that is left
            // to gain; the jerk-limited plan smooths the turn back). The least-outside point
            // beyond the corner would keep the camera turned away from a subject out of
            // reach: on the corpus the same time inside and a 1–9 % worse mean centring error.
            return along_centre;
        }
        // the axis (the common case, every tick of a followed subject): nothing wider
        let on_axis = Vector3::new(0.0, 0.0, distance);
        let m_axis = self.margin(&on_axis);
        if m_axis >= 0.0 && !meets(m_axis + 1e-9) {
            return Aim {
                point: on_axis,
                off_axis: false,
            };
        }
        let (mut lo, mut hi) = (m_axis.max(0.0), 0.5 * (far(0.0) - near(0.0)));
        for _ in 0..40 {
            let m = 0.5 * (lo + hi);
            if meets(m) {
                lo = m;
            } else {
                hi = m;
            }
        }
        let m = lo;
        let z = distance.clamp(near(m), far(m));
        let rho2 = (distance * distance - z * z).max(0.0);
        let (xb, yb) = lateral(z, m);
        let x = rho2.sqrt().min(xb.max(0.0));
        let y = (rho2 - x * x).max(0.0).sqrt().min(yb.max(0.0));
        let sx = if side.x < 0.0 { -1.0 } else { 1.0 };
        let sy = if side.y < 0.0 { -1.0 } else { 1.0 };
        Aim {
            point: Vector3::new(sx * x, sy * y, z),
            off_axis: true,
        }
    }

    /// The depths of the near and far faces (m, along the camera's z).
    pub fn depth_range(&self) -> (f64, f64) {
        match *self {
            Volume::Box { center, size } => (center[2] - 0.5 * size[2], center[2] + 0.5 * size[2]),
            Volume::Frustum { near, far, .. } => (near, far),
        }
    }

    /// The point `distance` from the camera on the line through the centre: the aim while
    /// that line is widest, and beyond the volume.
    pub fn on_centre_line(&self, distance: f64) -> Aim {
        Aim {
            point: self.centre().try_normalize(1e-12).unwrap_or(Vector3::z()) * distance,
            off_axis: false,
        }
    }

    /// The point the follow controller centres the marker on.
    pub fn centre(&self) -> Vector3<f64> {
        match *self {
            Volume::Box { center, .. } => Vector3::new(center[0], center[1], center[2]),
            Volume::Frustum { near, far, .. } => Vector3::new(0.0, 0.0, 0.5 * (near + far)),
        }
    }
}

/// Where [`Volume::widest_at`] puts a marker: the point, and whether it left the line
/// through the volume's centre for the far corner (the subject beyond where that line keeps
/// the widest margin: leaving faster than the arm can follow).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aim {
    pub point: Vector3<f64>,
    pub off_axis: bool,
}

/// Noise standard deviations at `reference_m`, growing as `(d / reference)^exponent`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseModel {
    pub lateral_m: f64,
    pub depth_m: f64,
    pub reference_m: f64,
    pub lateral_exponent: f64,
    pub depth_exponent: f64,
}

impl NoiseModel {
    /// (lateral, depth) standard deviations at distance `d` (m).
    pub fn sigmas(&self, d: f64) -> (f64, f64) {
        let k = (d / self.reference_m).max(0.0);
        (
            self.lateral_m * k.powf(self.lateral_exponent),
            self.depth_m * k.powf(self.depth_exponent),
        )
    }
}

/// Occlusions that last: bursts starting at `rate_hz` per marker, lasting on average
/// `mean_duration_s` (exponentially distributed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OcclusionModel {
    pub rate_hz: f64,
    pub mean_duration_s: f64,
}

/// Everything the simulator and the controller need to know of the mobile Mocap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MocapModel {
    pub name: String,
    pub nominal: Volume,
    pub operational: Volume,
    pub noise: NoiseModel,
    /// Frame rate (Hz); the CX1 trades rate for marker count (100 Hz/56 … 800 Hz/6).
    pub rate_hz: f64,
    pub max_markers: usize,
    /// From exposure to the sample's arrival (s).
    pub latency_s: f64,
    /// Chance that a visible marker is missed in one frame.
    pub dropout_probability: f64,
    pub occlusion: OcclusionModel,
    /// A small systematic distortion of the reported positions, in C (identity for none).
    #[serde(skip)]
    pub distortion: AffineMap,
}

/// The CX1's marker capacity at each rate it supports.
pub const CX1_RATES: [(f64, usize); 4] = [(100.0, 56), (200.0, 28), (400.0, 12), (800.0, 6)];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volumes_and_containment() {
        let b = Volume::Box {
            center: [0.0, 0.0, 4.0],
            size: [5.0, 3.0, 5.0],
        };
        assert_eq!(b.volume_m3(), 75.0);
        assert!(b.contains(&Vector3::new(2.4, -1.4, 6.4)));
        assert!(!b.contains(&Vector3::new(0.0, 0.0, 1.4)));
        let f = Volume::Frustum {
            near: 1.0,
            far: 7.0,
            half_x_rad: 0.5,
            half_y_rad: 0.3,
        };
        // Monte Carlo of the frustum inside its bounding box agrees with the formula
        let mut rng = crate::core::rng::Rng::new(5);
        let (hx, hy) = (7.0 * 0.5f64.tan(), 7.0 * 0.3f64.tan());
        let n = 200_000;
        let inside = (0..n)
            .filter(|_| {
                f.contains(&Vector3::new(
                    rng.range(-hx, hx),
                    rng.range(-hy, hy),
                    rng.range(0.0, 7.0),
                ))
            })
            .count();
        let mc = inside as f64 / n as f64 * (2.0 * hx) * (2.0 * hy) * 7.0;
        assert!(
            (mc - f.volume_m3()).abs() / f.volume_m3() < 0.02,
            "{mc} vs {}",
            f.volume_m3()
        );
        for c in f.corners() {
            assert!(f.contains(&(c * (1.0 - 1e-9) + Vector3::new(0.0, 0.0, 1e-9))));
        }
        // the depth range is the corners' nearest and farthest depth, for either shape
        for v in [f, nominal()] {
            let z: Vec<f64> = v.corners().iter().map(|c| c.z).collect();
            let lo = z.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = z.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(v.depth_range(), (lo, hi));
        }
    }

    fn nominal() -> Volume {
        Volume::Box {
            center: [0.0, 0.0, 4.0],
            size: [5.0, 3.0, 5.0],
        }
    }

    #[test]
    fn the_widest_point_is_on_the_axis_while_the_axis_is_widest() {
        let b = nominal();
        for d in [3.0, 4.0, 4.9, 5.0] {
            let a = b.widest_at(d, &Vector3::new(0.3, -0.2, 0.0));
            assert!(!a.off_axis, "{d}");
            let p = a.point;
            assert!((p - Vector3::new(0.0, 0.0, d)).norm() < 1e-9, "{d}: {p}");
        }
    }

    #[test]
    fn the_widest_point_beyond_the_far_face_equalises_the_margins() {
        // at 6.5 m (the far face on the axis) the margins to the far face and to the
        // nearest side and top are equal: (2.5 − m)² + (1.5 − m)² + (6.5 − m)² = 6.5²,
        // i.e. 3m² − 21m + 8.5 = 0
        let b = nominal();
        let m = (21.0 - (21.0f64 * 21.0 - 12.0 * 8.5).sqrt()) / 6.0;
        let a = b.widest_at(6.5, &Vector3::new(-1.0, 1.0, 0.0));
        assert!(a.off_axis);
        let p = a.point;
        assert!((p.norm() - 6.5).abs() < 1e-9);
        assert!((b.margin(&p) - m).abs() < 1e-9, "{} vs {m}", b.margin(&p));
        assert!(p.x < 0.0 && p.y > 0.0, "on the side asked: {p}");
        // the far corner itself at its own distance
        let corner = Vector3::new(2.5, 1.5, 6.5);
        let p = b
            .widest_at(corner.norm(), &Vector3::new(1.0, 1.0, 0.0))
            .point;
        assert!((p - corner).norm() < 1e-6, "{p}");
        // where nothing at that distance is inside, it faces the centre again
        for d in [1.0, corner.norm() + 0.01, 9.0] {
            let a = b.widest_at(d, &Vector3::new(1.0, 1.0, 0.0));
            assert!(!a.off_axis, "{d}");
            let p = a.point;
            assert!((p - Vector3::new(0.0, 0.0, d)).norm() < 1e-9, "{d}: {p}");
        }
    }

    #[test]
    fn no_point_at_that_distance_has_a_wider_margin() {
        // brute force over the sphere's directions in front of the camera
        let mut rng = crate::core::rng::Rng::new(11);
        let f = Volume::Frustum {
            near: 1.0,
            far: 7.0,
            half_x_rad: 0.5,
            half_y_rad: 0.3,
        };
        for v in [nominal(), f] {
            for d in [2.0, 4.0, 5.5, 6.5, 6.9, 7.1] {
                let best = v.margin(&v.widest_at(d, &Vector3::new(1.0, 1.0, 0.0)).point);
                for _ in 0..20_000 {
                    let u = Vector3::new(rng.range(0.0, 1.0), rng.range(0.0, 1.0), 1.0);
                    let m = v.margin(&(u.normalize() * d));
                    assert!(m <= best + 1e-9, "{v:?} at {d}: {m} > {best}");
                }
            }
        }
    }

    #[test]
    fn the_margin_is_the_distance_to_the_nearest_face() {
        let b = nominal();
        assert!((b.margin(&Vector3::new(0.0, 0.0, 4.0)) - 1.5).abs() < 1e-12);
        assert!((b.margin(&Vector3::new(2.0, 0.0, 4.0)) - 0.5).abs() < 1e-12);
        assert!((b.margin(&Vector3::new(0.0, 0.0, 7.0)) + 0.5).abs() < 1e-12);
        let f = Volume::Frustum {
            near: 1.0,
            far: 7.0,
            half_x_rad: std::f64::consts::FRAC_PI_4,
            half_y_rad: std::f64::consts::FRAC_PI_4,
        };
        // on the axis at z = 4: 3 to the near and far faces, 4·sin 45° to the sides
        let m = f.margin(&Vector3::new(0.0, 0.0, 4.0));
        assert!(
            (m - 4.0 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12,
            "{m}"
        );
        let m = f.margin(&Vector3::new(0.0, 0.0, 6.5));
        assert!((m - 0.5).abs() < 1e-12, "{m}");
        assert!(f.margin(&Vector3::new(5.0, 0.0, 4.0)) < 0.0);
    }
}
