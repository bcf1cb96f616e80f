//! Robot model files: a TOML of modified-DH rows, or a URDF chain with limits from the TOML.
//! Degrees and millimetres in the file; radians and metres once loaded.
//!
//! ```toml
//! name = "KUKA KR 500 R2830"
//! [[joint]]
//! name = "A1"
//! dh = { alpha_deg = 0.0, a_mm = 0.0, d_mm = 1045.0, theta_offset_deg = 0.0 }
//! sign = -1
//! limits = { min_deg = -185.0, max_deg = 185.0, vel_deg_s = 80.0, acc_rad_s2 = 1.43, jerk_rad_s3 = 10.0 }
//! ```
//! or `urdf = "arm.urdf"`, `base_link`, `tip_link`, and `[[joint]]` entries giving each URDF
//! joint's `limits` by name (`acc_rad_s2` and `jerk_rad_s3` are required; position and
//! velocity limits fall back to the URDF's).

use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Deserialize;

use super::{load_toml, ConfigError};
use crate::core::kinematics::{Chain, DhRow, Joint, JointLimits, N_JOINTS};
use crate::core::units::mm_to_m;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: String,
    urdf: Option<String>,
    base_link: Option<String>,
    tip_link: Option<String>,
    #[serde(rename = "joint")]
    joints: Vec<RawJoint>,
}

/// One `[[joint]]` entry of a robot file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawJoint {
    name: String,
    dh: Option<RawDh>,
    sign: Option<f64>,
    limits: RawLimits,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDh {
    alpha_deg: f64,
    a_mm: f64,
    d_mm: f64,
    theta_offset_deg: f64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    min_deg: Option<f64>,
    max_deg: Option<f64>,
    vel_deg_s: Option<f64>,
    acc_rad_s2: f64,
    jerk_rad_s3: f64,
}

/// Loads a robot model file.
pub fn load_robot(path: &Path) -> Result<Chain, ConfigError> {
    let raw: RawRobot = load_toml(path)?;
    if raw.joints.len() != N_JOINTS {
        return Err(ConfigError::invalid(
            path,
            "",
            "joint",
            format!("{} entries", raw.joints.len()),
            format!("robcap models {N_JOINTS}-axis arms"),
        ));
    }
    let mut names: Vec<&str> = raw.joints.iter().map(|j| j.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(ConfigError::invalid(
            path,
            format!("joint {}", w[0]),
            "name",
            w[0],
            "two joints have this name",
        ));
    }
    match &raw.urdf {
        None => {
            let mut joints = Vec::with_capacity(N_JOINTS);
            for j in &raw.joints {
                let table = format!("joint {}", j.name);
                let bad = |key: &str, value: &dyn std::fmt::Display, what: &str| {
                    ConfigError::invalid(path, table.as_str(), key, value, what)
                };
                let dh = j.dh.ok_or_else(|| {
                    bad(
                        "dh",
                        &"(absent)",
                        "every joint needs a dh row when the file names no urdf",
                    )
                })?;
                for (key, v, max) in [
                    ("dh.alpha_deg", dh.alpha_deg, 360.0),
                    ("dh.a_mm", dh.a_mm, 1e5),
                    ("dh.d_mm", dh.d_mm, 1e5),
                    ("dh.theta_offset_deg", dh.theta_offset_deg, 360.0),
                ] {
                    if !(v.is_finite() && v.abs() <= max) {
                        return Err(bad(key, &v, &format!("must be finite, within ±{max}")));
                    }
                }
                let sign = j.sign.unwrap_or(1.0);
                if sign != 1.0 && sign != -1.0 {
                    return Err(bad("sign", &sign, "must be 1 or -1"));
                }
                let limits = limits(&j.limits, None)
                    .map_err(|(key, value, what)| bad(&format!("limits.{key}"), &value, &what))?;
                let row = DhRow {
                    alpha_rad: dh.alpha_deg.to_radians(),
                    a_m: mm_to_m(dh.a_mm),
                    d_m: mm_to_m(dh.d_mm),
                    theta_offset_rad: dh.theta_offset_deg.to_radians(),
                    sign,
                };
                joints.push(row.joint(&j.name, limits));
            }
            let joints: [Joint; N_JOINTS] = joints.try_into().map_err(|j: Vec<Joint>| {
                ConfigError::invalid(path, "", "joint", format!("{} entries", j.len()), "six")
            })?;
            Ok(Chain {
                name: raw.name,
                joints,
                flange: Isometry3::identity(),
            })
        }
        Some(urdf) => {
            let upath = path.parent().unwrap_or(Path::new(".")).join(urdf);
            let text = super::read_text(&upath)?;
            chain_from_urdf(
                &raw.name,
                &text,
                raw.base_link.as_deref(),
                raw.tip_link.as_deref(),
                &raw.joints,
            )
            .map_err(|what| ConfigError::Syntax {
                path: upath,
                message: what,
            })
        }
    }
}

/// A limit at fault: its key, value and why.
type LimitError = (&'static str, String, String);

fn limits(raw: &RawLimits, urdf: Option<(f64, f64, f64)>) -> Result<JointLimits, LimitError> {
    let need = |key: &'static str| (key, "(absent)".to_string(), "is required".to_string());
    let min = raw
        .min_deg
        .map(f64::to_radians)
        .or(urdf.map(|u| u.0))
        .ok_or_else(|| need("min_deg"))?;
    let max = raw
        .max_deg
        .map(f64::to_radians)
        .or(urdf.map(|u| u.1))
        .ok_or_else(|| need("max_deg"))?;
    let vel = raw
        .vel_deg_s
        .map(f64::to_radians)
        .or(urdf.map(|u| u.2))
        .ok_or_else(|| need("vel_deg_s"))?;
    let l = JointLimits {
        min_rad: min,
        max_rad: max,
        vel_rad_s: vel,
        acc_rad_s2: raw.acc_rad_s2,
        jerk_rad_s3: raw.jerk_rad_s3,
    };
    if !(min.is_finite() && max.is_finite() && min < max) {
        return Err((
            "max_deg",
            format!("{:.3}", max.to_degrees()),
            format!(
                "the position limits {:.3}..{:.3} deg are not an interval",
                min.to_degrees(),
                max.to_degrees()
            ),
        ));
    }
    // Limits that all fit within ±2π "degrees" are what limits written in radians look like.
    if min.to_degrees().abs().max(max.to_degrees().abs()) <= std::f64::consts::TAU + 1e-6 {
        return Err((
            "max_deg",
            format!("{:.3}", max.to_degrees()),
            format!(
                "a joint range of {:.2}° ({:.3}..{:.3}); limits are in degrees — were these radians?",
                (max - min).to_degrees(),
                min.to_degrees(),
                max.to_degrees()
            ),
        ));
    }
    for (key, v, shown, top) in [
        ("vel_deg_s", vel, vel.to_degrees(), 2000.0),
        ("acc_rad_s2", l.acc_rad_s2, l.acc_rad_s2, 1000.0),
        ("jerk_rad_s3", l.jerk_rad_s3, l.jerk_rad_s3, 1e5),
    ] {
        if !(v.is_finite() && v > 0.0 && shown <= top) {
            return Err((
                key,
                shown.to_string(),
                format!("must be a number in (0, {top}]"),
            ));
        }
    }
    Ok(l)
}

fn iso(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *p.xyz;
    let [r, pi, ya] = *p.rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

/// The revolute chain from `base` to `tip` (default: the URDF's root and its only leaf
/// path). Fixed joints fold into the next joint's fixed transform, or into the flange.
pub fn chain_from_urdf(
    name: &str,
    text: &str,
    base: Option<&str>,
    tip: Option<&str>,
    raw_joints: &[RawJoint],
) -> Result<Chain, String> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| format!("URDF: {e}"))?;
    let children: Vec<&str> = robot.joints.iter().map(|j| j.child.link.as_str()).collect();
    let root = match base {
        Some(b) => b.to_string(),
        None => robot
            .links
            .iter()
            .map(|l| l.name.clone())
            .find(|l| !children.contains(&l.as_str()))
            .ok_or("URDF has no root link")?,
    };
    let mut joints = Vec::new();
    let mut pending = Isometry3::identity();
    let mut link = root.clone();
    loop {
        if Some(link.as_str()) == tip {
            break;
        }
        let next: Vec<&urdf_rs::Joint> = robot
            .joints
            .iter()
            .filter(|j| j.parent.link == link)
            .collect();
        let j = match next.as_slice() {
            [] => break,
            [j] => *j,
            many => match tip {
                Some(_) => {
                    return Err(format!(
                    "link {link} branches ({} children); robcap follows one chain — check tip_link",
                    many.len()
                ))
                }
                None => {
                    return Err(format!(
                        "link {link} branches ({} children); name tip_link",
                        many.len()
                    ))
                }
            },
        };
        pending *= iso(&j.origin);
        match &j.joint_type {
            urdf_rs::JointType::Fixed => {}
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                let raw = raw_joints.iter().find(|r| r.name == j.name).ok_or(format!(
                    "joint {} has no [[joint]] entry with its limits",
                    j.name
                ))?;
                let u = (j.limit.lower, j.limit.upper, j.limit.velocity);
                let lim = limits(&raw.limits, Some(u)).map_err(|(key, value, what)| {
                    format!("joint {}: limits.{key} = {value}: {what}", j.name)
                })?;
                let [ax, ay, az] = *j.axis.xyz;
                let axis = Unit::try_new(Vector3::new(ax, ay, az), 1e-9)
                    .ok_or(format!("joint {} has a zero axis", j.name))?;
                joints.push(Joint {
                    name: j.name.clone(),
                    fixed: pending,
                    axis,
                    limits: lim,
                });
                pending = Isometry3::identity();
            }
            other => {
                return Err(format!(
                    "joint {} is {other:?}; robcap models revolute arms",
                    j.name
                ))
            }
        }
        link = j.child.link.clone();
    }
    if let Some(t) = tip {
        if link != t {
            return Err(format!("tip_link {t} is not below {root}"));
        }
    }
    let n = joints.len();
    let joints: [Joint; N_JOINTS] = joints.try_into().map_err(|_| {
        format!("the chain from {root} to {link} has {n} revolute joints, not {N_JOINTS}")
    })?;
    Ok(Chain {
        name: name.to_string(),
        joints,
        flange: pending,
    })
}

/// Renders a chain as a URDF (for ROS users, and to check the URDF path against DH).
pub fn to_urdf(chain: &Chain) -> String {
    let mut s = format!(
        "<?xml version=\"1.0\"?>\n<robot name=\"{}\">\n  <link name=\"base_link\"/>\n",
        chain.name.replace(['"', '<', '>', '&'], "_")
    );
    let mut parent = "base_link".to_string();
    let fmt_pose = |t: &Isometry3<f64>| {
        let (r, p, y) = t.rotation.euler_angles();
        let v = t.translation.vector;
        format!(
            "<origin xyz=\"{:.9} {:.9} {:.9}\" rpy=\"{:.12} {:.12} {:.12}\"/>",
            v.x, v.y, v.z, r, p, y
        )
    };
    for (i, j) in chain.joints.iter().enumerate() {
        let child = format!("link_{}", i + 1);
        let a = j.axis.into_inner();
        s += &format!(
            "  <link name=\"{child}\"/>\n  <joint name=\"{}\" type=\"revolute\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    {}\n    <axis xyz=\"{} {} {}\"/>\n    <limit lower=\"{}\" upper=\"{}\" velocity=\"{}\" effort=\"0\"/>\n  </joint>\n",
            j.name, fmt_pose(&j.fixed), a.x, a.y, a.z, j.limits.min_rad, j.limits.max_rad, j.limits.vel_rad_s
        );
        parent = child;
    }
    s += &format!("  <link name=\"flange\"/>\n  <joint name=\"flange_joint\" type=\"fixed\">\n    <parent link=\"{parent}\"/>\n    <child link=\"flange\"/>\n    {}\n  </joint>\n</robot>\n", fmt_pose(&chain.flange));
    s
}

impl RawJoint {
    /// A `[[joint]]` entry with the given limits (for URDF chains built in code).
    pub fn with_limits(name: &str, l: &JointLimits) -> Self {
        RawJoint {
            name: name.into(),
            dh: None,
            sign: None,
            limits: RawLimits {
                min_deg: Some(l.min_rad.to_degrees()),
                max_deg: Some(l.max_rad.to_degrees()),
                vel_deg_s: Some(l.vel_rad_s.to_degrees()),
                acc_rad_s2: l.acc_rad_s2,
                jerk_rad_s3: l.jerk_rad_s3,
            },
        }
    }
}
