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
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        match *self {
            Volume::Box { center, size } => {
                (0..3).all(|k| (p[k] - center[k]).abs() <= 0.5 * size[k])
            }
            Volume::Frustum {
                near,
                far,
                half_x_rad,
                half_y_rad,
            } => {
                p.z >= near
                    && p.z <= far
                    && p.x.abs() <= p.z * half_x_rad.tan()
                    && p.y.abs() <= p.z * half_y_rad.tan()
            }
        }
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

    /// The point the follow controller centres the marker on.
    pub fn centre(&self) -> Vector3<f64> {
        match *self {
            Volume::Box { center, .. } => Vector3::new(center[0], center[1], center[2]),
            Volume::Frustum { near, far, .. } => Vector3::new(0.0, 0.0, 0.5 * (near + far)),
        }
    }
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
    }
}
