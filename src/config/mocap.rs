//! Mocap model files (`config/mocap/cx1.toml`): volumes in the camera frame C, noise,
//! dropouts, latency and distortion. Millimetres in the file, metres once loaded.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use super::{load_toml, ConfigError};
use crate::core::geometry::AffineMap;
use crate::core::mocap::{MocapModel, NoiseModel, OcclusionModel, Volume};
use crate::core::units::mm_to_m;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMocap {
    name: String,
    rate_hz: f64,
    max_markers: usize,
    latency_ms: f64,
    nominal: RawVolume,
    operational: RawVolume,
    noise: RawNoise,
    dropouts: RawDropouts,
    distortion: Option<RawDistortion>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
enum RawVolume {
    Box {
        #[serde(deserialize_with = "crate::core::exact::array")]
        center_m: [f64; 3],
        #[serde(deserialize_with = "crate::core::exact::array")]
        size_m: [f64; 3],
    },
    Frustum {
        near_m: f64,
        far_m: f64,
        half_angle_x_deg: f64,
        half_angle_y_deg: f64,
    },
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNoise {
    lateral_mm: f64,
    depth_mm: f64,
    reference_m: f64,
    lateral_exponent: f64,
    depth_exponent: f64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDropouts {
    probability: f64,
    occlusion_rate_hz: f64,
    occlusion_mean_ms: f64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDistortion {
    #[serde(deserialize_with = "crate::core::exact::matrix")]
    linear: [[f64; 3]; 3],
    #[serde(deserialize_with = "crate::core::exact::array")]
    translation_mm: [f64; 3],
}

fn volume(v: RawVolume) -> Result<Volume, String> {
    match v {
        RawVolume::Box { center_m, size_m } => {
            if size_m
                .iter()
                .any(|s| !(s.is_finite() && *s > 0.0 && *s <= 100.0))
                || center_m
                    .iter()
                    .any(|c| !(c.is_finite() && c.abs() <= 100.0))
            {
                return Err(format!(
                    "box size {size_m:?} must be positive and its centre {center_m:?} finite (both within 100 m)"
                ));
            }
            Ok(Volume::Box {
                center: center_m,
                size: size_m,
            })
        }
        RawVolume::Frustum {
            near_m,
            far_m,
            half_angle_x_deg,
            half_angle_y_deg,
        } => {
            let ok_angle = |a: f64| a > 0.0 && a < 89.0;
            if !(near_m >= 0.0
                && far_m > near_m
                && far_m <= 100.0
                && ok_angle(half_angle_x_deg)
                && ok_angle(half_angle_y_deg))
            {
                return Err(format!("frustum needs 0 ≤ near < far and half-angles in (0, 89)°, got near {near_m}, far {far_m}, {half_angle_x_deg}°, {half_angle_y_deg}°"));
            }
            Ok(Volume::Frustum {
                near: near_m,
                far: far_m,
                half_x_rad: half_angle_x_deg.to_radians(),
                half_y_rad: half_angle_y_deg.to_radians(),
            })
        }
    }
}

/// Loads a Mocap model file.
pub fn load_mocap(path: &Path) -> Result<MocapModel, ConfigError> {
    let raw: RawMocap = load_toml(path)?;
    let invalid = |table: &str, key: &str, value: &dyn std::fmt::Display, what: &str| {
        ConfigError::invalid(path, table, key, value, what)
    };
    let nominal = volume(raw.nominal)
        .map_err(|w| invalid("nominal", "shape", &format!("{:?}", raw.nominal), &w))?;
    let operational = volume(raw.operational).map_err(|w| {
        invalid(
            "operational",
            "shape",
            &format!("{:?}", raw.operational),
            &w,
        )
    })?;
    let centre = nominal.centre();
    if nominal
        .corners()
        .iter()
        .any(|c| !operational.contains(&(centre + (c - centre) * (1.0 - 1e-9))))
    {
        return Err(invalid(
            "operational",
            "shape",
            &format!("{:?}", raw.operational),
            "does not contain the nominal volume",
        ));
    }
    let positive = |table: &str, key: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(invalid(table, key, &v, "must be a positive number"))
        }
    };
    let within = |table: &str, key: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(invalid(
                table,
                key,
                &v,
                &format!("must be a number in [{lo}, {hi}]"),
            ))
        }
    };
    let n = raw.noise;
    let noise = NoiseModel {
        lateral_m: mm_to_m(within("noise", "lateral_mm", n.lateral_mm, 0.0, 1000.0)?),
        depth_m: mm_to_m(within("noise", "depth_mm", n.depth_mm, 0.0, 1000.0)?),
        reference_m: positive("noise", "reference_m", n.reference_m)?,
        lateral_exponent: within("noise", "lateral_exponent", n.lateral_exponent, 0.0, 4.0)?,
        depth_exponent: within("noise", "depth_exponent", n.depth_exponent, 0.0, 4.0)?,
    };
    let latency_ms = within("", "latency_ms", raw.latency_ms, 0.0, 1000.0)?;
    if !(1..=1000).contains(&raw.max_markers) {
        return Err(invalid(
            "",
            "max_markers",
            &raw.max_markers,
            "must be 1 to 1000",
        ));
    }
    within("", "rate_hz", raw.rate_hz, 0.001, 100_000.0)?;
    let d = raw.dropouts;
    if !(0.0..1.0).contains(&d.probability) {
        return Err(invalid(
            "dropouts",
            "probability",
            &d.probability,
            "must be in [0, 1)",
        ));
    }
    within(
        "dropouts",
        "occlusion_rate_hz",
        d.occlusion_rate_hz,
        0.0,
        1000.0,
    )?;
    within(
        "dropouts",
        "occlusion_mean_ms",
        d.occlusion_mean_ms,
        0.0,
        1e6,
    )?;
    let distortion = match raw.distortion {
        None => AffineMap::identity(),
        Some(x) => AffineMap::new(
            Matrix3::from_fn(|i, j| x.linear[i][j]),
            Vector3::from(x.translation_mm.map(mm_to_m)),
        ),
    };
    if !distortion.is_finite() || distortion.linear.determinant() <= 0.0 {
        return Err(invalid(
            "distortion",
            "linear",
            &format!("{:?}", raw.distortion.map(|x| x.linear)),
            "must be finite with a positive determinant",
        ));
    }
    Ok(MocapModel {
        name: raw.name,
        nominal,
        operational,
        noise,
        rate_hz: positive("", "rate_hz", raw.rate_hz)?,
        max_markers: raw.max_markers,
        latency_s: latency_ms * 1e-3,
        dropout_probability: d.probability,
        occlusion: OcclusionModel {
            rate_hz: d.occlusion_rate_hz,
            mean_duration_s: d.occlusion_mean_ms * 1e-3,
        },
        distortion,
    })
}
