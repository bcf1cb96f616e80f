//! The rig files: `config/rig.toml` (robot, Mocap, mount `T_E_C`, base `T_F_B`, start
//! pose) and the Mocap model (`config/mocap/cx1.toml`). Millimetres and degrees in the
//! files, SI once loaded. A pose is `{ translation_mm = [x, y, z], rpy_deg = [r, p, y] }`,
//! the rotation `Rz(yaw) · Ry(pitch) · Rx(roll)` (URDF's convention).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::mocap::load_mocap;
use super::robot::load_robot;
use super::{load_toml, ConfigError};
use crate::core::kinematics::{Chain, Joints, N_JOINTS};
use crate::core::mocap::MocapModel;
use crate::core::units::{m_to_mm, mm_to_m};

/// A pose as the files write it.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RawPose {
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub translation_mm: [f64; 3],
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub rpy_deg: [f64; 3],
}

impl RawPose {
    /// Finite, within 100 m of its parent frame (audit M11).
    pub fn check(&self, path: &Path, table: &str) -> Result<(), ConfigError> {
        if !self
            .translation_mm
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 1e5)
        {
            return Err(ConfigError::invalid(
                path,
                table,
                "translation_mm",
                format!("{:?}", self.translation_mm),
                "each a finite length within ±100 000 mm",
            ));
        }
        if !self
            .rpy_deg
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 360.0)
        {
            return Err(ConfigError::invalid(
                path,
                table,
                "rpy_deg",
                format!("{:?}", self.rpy_deg),
                "each a finite angle within ±360°",
            ));
        }
        Ok(())
    }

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
    /// The robot controller's interpolation cycle (ms): RSI's IPO_FAST is 4, IPO 12.
    cycle_ms: f64,
    mocap: String,
    #[serde(deserialize_with = "crate::core::exact::array")]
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
    /// The robot's interpolation cycle (s): one controller tick and one joint state per
    /// cycle, for every process (daemon, drivers, replay).
    pub cycle_s: f64,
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
            self.cycle_s,
            self.chain.clone(),
            self.t_e_c,
            self.t_f_b,
            self.mocap.nominal,
            self.start_q,
        )
    }
}

/// Loads `rig.toml` and the robot and Mocap files it names (relative to it).
pub fn load_rig(path: &Path) -> Result<Rig, ConfigError> {
    let raw: RawRig = load_toml(path)?;
    // RSI answers within its cycle or counts the packet late: 1 to 100 ms covers every
    // controller robcap knows (KR C4 RSI 4 or 12 ms, 1 ms for faster interfaces).
    if !(raw.cycle_ms.is_finite() && (1.0..=100.0).contains(&raw.cycle_ms)) {
        return Err(ConfigError::invalid(
            path,
            "",
            "cycle_ms",
            raw.cycle_ms,
            "a robot interpolation cycle between 1 and 100 ms (RSI: 4 or 12)",
        ));
    }
    if !(raw.floor_z_m.is_finite() && raw.floor_z_m.abs() <= 10.0) {
        return Err(ConfigError::invalid(
            path,
            "",
            "floor_z_m",
            raw.floor_z_m,
            "a height within ±10 m of the fixed frame",
        ));
    }
    for (table, pose) in [("mount", &raw.mount), ("base", &raw.base)] {
        pose.check(path, table)?;
    }
    if let Some(j) = raw.start_joints_deg.iter().position(|v| !v.is_finite()) {
        return Err(ConfigError::invalid(
            path,
            "",
            "start_joints_deg",
            format!("{:?}", raw.start_joints_deg),
            format!("joint {} is not a finite angle", j + 1),
        ));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let chain = load_robot(&dir.join(&raw.robot))?;
    let mocap = load_mocap(&dir.join(&raw.mocap))?;
    let start_q = raw.start_joints_deg.map(f64::to_radians);
    if !chain.within_limits(&start_q) {
        let (j, m) = chain.limit_margin(&start_q);
        return Err(ConfigError::invalid(
            path,
            "",
            "start_joints_deg",
            format!("{:?}", raw.start_joints_deg),
            format!(
                "joint {} is {:.2}° beyond its limit",
                chain.joints[j].name,
                -m.to_degrees()
            ),
        ));
    }
    Ok(Rig {
        path: path.to_path_buf(),
        chain,
        cycle_s: raw.cycle_ms * 1e-3,
        mocap,
        t_e_c: raw.mount.isometry(),
        t_f_b: raw.base.isometry(),
        start_q,
        floor_z_m: raw.floor_z_m,
    })
}
