//! The rig files: `config/rig.toml` (robot, Mocap, mount `T_E_C`, base `T_F_B`, start
//! pose) and the Mocap model (`config/mocap/cx1.toml`). Millimetres and degrees in the
//! files, SI once loaded. A pose is `{ translation_mm = [x, y, z], rpy_deg = [r, p, y] }`,
//! the rotation `Rz(yaw) · Ry(pitch) · Rx(roll)` (URDF's convention).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::core::geometry::AffineMap;
use crate::core::kinematics::{Chain, Joints, N_JOINTS};
use crate::core::mocap::{MocapModel, NoiseModel, OcclusionModel, Volume};
use crate::io::robot::{load_robot, RobotFileError};
use crate::units::{m_to_mm, mm_to_m};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RigFileError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}: {key}: {what}")]
    Invalid {
        path: PathBuf,
        key: &'static str,
        what: String,
    },
    #[error(transparent)]
    Robot(#[from] RobotFileError),
}

/// A pose as the files write it.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RawPose {
    pub translation_mm: [f64; 3],
    pub rpy_deg: [f64; 3],
}

impl RawPose {
    pub fn isometry(&self) -> Isometry3<f64> {
        let t = self.translation_mm.map(mm_to_m);
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let (r, p, y) = iso.rotation.euler_angles();
        let v = iso.translation.vector;
        Self {
            translation_mm: [m_to_mm(v.x), m_to_mm(v.y), m_to_mm(v.z)],
            rpy_deg: [r.to_degrees(), p.to_degrees(), y.to_degrees()],
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    robot: String,
    mocap: String,
    start_joints_deg: [f64; N_JOINTS],
    floor_z_m: f64,
    mount: RawPose,
    base: RawPose,
}

/// The whole rig.
#[derive(Debug, Clone)]
pub struct Rig {
    pub path: PathBuf,
    pub chain: Chain,
    pub mocap: MocapModel,
    /// Flange → camera.
    pub t_e_c: Isometry3<f64>,
    /// Fixed frame → robot base.
    pub t_f_b: Isometry3<f64>,
    pub start_q: Joints,
    /// Height of the floor in F (m).
    pub floor_z_m: f64,
}

impl Rig {
    /// `T_F_C(q)`: the camera in the fixed frame.
    pub fn camera_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.t_f_b * self.chain.flange_pose(q) * self.t_e_c
    }

    /// The nominal volume's centre in F with the bar at its start pose: where replays and
    /// simulations put the subject's first sample by default.
    pub fn start_centre(&self) -> Vector3<f64> {
        (self.camera_pose(&self.start_q) * nalgebra::Point3::from(self.mocap.nominal.centre()))
            .coords
    }

    /// The follow controller for this rig (its kinematics, mount, base, volume and start pose).
    pub fn controller(&self, cfg: crate::control::FollowConfig) -> crate::control::Controller {
        crate::control::Controller::new(
            cfg,
            self.chain.clone(),
            self.t_e_c,
            self.t_f_b,
            self.mocap.nominal.centre(),
            self.start_q,
        )
    }
}

fn read(path: &Path) -> Result<String, RigFileError> {
    std::fs::read_to_string(path).map_err(|source| RigFileError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Loads `rig.toml` and the robot and Mocap files it names (relative to it).
pub fn load_rig(path: &Path) -> Result<Rig, RigFileError> {
    let raw: RawRig = toml::from_str(&read(path)?).map_err(|e| RigFileError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let chain = load_robot(&dir.join(&raw.robot))?;
    let mocap = load_mocap(&dir.join(&raw.mocap))?;
    let start_q = raw.start_joints_deg.map(f64::to_radians);
    if !chain.within_limits(&start_q) {
        let (j, m) = chain.limit_margin(&start_q);
        return Err(RigFileError::Invalid {
            path: path.to_path_buf(),
            key: "start_joints_deg",
            what: format!(
                "joint {} is {:.2}° beyond its limit",
                chain.joints[j].name,
                -m.to_degrees()
            ),
        });
    }
    Ok(Rig {
        path: path.to_path_buf(),
        chain,
        mocap,
        t_e_c: raw.mount.isometry(),
        t_f_b: raw.base.isometry(),
        start_q,
        floor_z_m: raw.floor_z_m,
    })
}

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
        center_m: [f64; 3],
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
    linear: [[f64; 3]; 3],
    translation_mm: [f64; 3],
}

fn volume(v: RawVolume) -> Result<Volume, String> {
    match v {
        RawVolume::Box { center_m, size_m } => {
            if size_m.iter().any(|s| !(s.is_finite() && *s > 0.0))
                || center_m.iter().any(|c| !c.is_finite())
            {
                return Err(format!(
                    "box size {size_m:?} must be positive and its centre finite"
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
pub fn load_mocap(path: &Path) -> Result<MocapModel, RigFileError> {
    let raw: RawMocap = toml::from_str(&read(path)?).map_err(|e| RigFileError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let invalid = |key: &'static str, what: String| RigFileError::Invalid {
        path: path.to_path_buf(),
        key,
        what,
    };
    let nominal = volume(raw.nominal).map_err(|w| invalid("nominal", w))?;
    let operational = volume(raw.operational).map_err(|w| invalid("operational", w))?;
    let centre = nominal.centre();
    if nominal
        .corners()
        .iter()
        .any(|c| !operational.contains(&(centre + (c - centre) * (1.0 - 1e-9))))
    {
        return Err(invalid(
            "operational",
            "does not contain the nominal volume".into(),
        ));
    }
    let positive = |key: &'static str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(invalid(key, format!("{v} must be a positive number")))
        }
    };
    let n = raw.noise;
    let noise = NoiseModel {
        lateral_m: mm_to_m(n.lateral_mm),
        depth_m: mm_to_m(n.depth_mm),
        reference_m: positive("noise.reference_m", n.reference_m)?,
        lateral_exponent: n.lateral_exponent,
        depth_exponent: n.depth_exponent,
    };
    if n.lateral_mm < 0.0 || n.depth_mm < 0.0 {
        return Err(invalid(
            "noise",
            "standard deviations cannot be negative".into(),
        ));
    }
    let d = raw.dropouts;
    if !(0.0..1.0).contains(&d.probability)
        || d.occlusion_rate_hz < 0.0
        || d.occlusion_mean_ms < 0.0
    {
        return Err(invalid(
            "dropouts",
            format!(
                "probability {} must be in [0, 1), rates and durations ≥ 0",
                d.probability
            ),
        ));
    }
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
            "linear part must be finite with a positive determinant".into(),
        ));
    }
    Ok(MocapModel {
        name: raw.name,
        nominal,
        operational,
        noise,
        rate_hz: positive("rate_hz", raw.rate_hz)?,
        max_markers: raw.max_markers,
        latency_s: raw.latency_ms.max(0.0) * 1e-3,
        dropout_probability: d.probability,
        occlusion: OcclusionModel {
            rate_hz: d.occlusion_rate_hz,
            mean_duration_s: d.occlusion_mean_ms * 1e-3,
        },
        distortion,
    })
}
