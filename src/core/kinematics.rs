//! Serial-chain kinematics of a 6-axis arm: forward kinematics of every link frame and the
//! geometric Jacobian, without heap allocation.
//!
//! Every joint is stored the URDF way — a fixed transform from the previous joint frame,
//! then a rotation by `q` about a unit axis — so that modified-DH rows (Craig) and URDF
//! chains share one code path. A DH row `(α_{i-1}, a_{i-1}, d_i, θ_offset)` with joint sign
//! `s` becomes `RotX(α) · TransX(a) · RotZ(θ_offset) · TransZ(d)`, then `Rot(s·z, q)` (a
//! rotation about z commutes with a translation along z).

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use serde::Serialize;

/// Joints of the arm. The KR 500 and every arm robcap targets have six.
pub const N_JOINTS: usize = 6;

/// Joint-space vector (radians, rad/s, …).
pub type Joints = [f64; N_JOINTS];

/// Limits of one joint, in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointLimits {
    pub min_rad: f64,
    pub max_rad: f64,
    pub vel_rad_s: f64,
    pub acc_rad_s2: f64,
    pub jerk_rad_s3: f64,
}

/// One revolute joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// From the previous joint's frame (or the base) to this joint's frame at q = 0.
    pub fixed: Isometry3<f64>,
    /// Rotation axis in this joint's frame.
    pub axis: Unit<Vector3<f64>>,
    pub limits: JointLimits,
}

/// A 6-joint serial chain from the robot base B to the flange E.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    pub name: String,
    pub joints: [Joint; N_JOINTS],
    /// From the last joint's frame to the flange (identity for DH models).
    pub flange: Isometry3<f64>,
}

/// A modified-DH row (Craig), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    pub alpha_rad: f64,
    pub a_m: f64,
    pub d_m: f64,
    pub theta_offset_rad: f64,
    /// +1 or −1: the joint's positive direction against the DH z axis.
    pub sign: f64,
}

impl DhRow {
    pub fn joint(&self, name: &str, limits: JointLimits) -> Joint {
        let fixed = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha_rad),
        ) * Isometry3::translation(self.a_m, 0.0, 0.0)
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.theta_offset_rad),
            )
            * Isometry3::translation(0.0, 0.0, self.d_m);
        Joint {
            name: name.to_string(),
            fixed,
            axis: Unit::new_unchecked(Vector3::z() * self.sign.signum()),
            limits,
        }
    }
}

/// Every link frame in the base frame: `[joint 1 … joint 6, flange]`.
pub type LinkFrames = [Isometry3<f64>; N_JOINTS + 1];

impl Chain {
    /// Frames of every joint (after its rotation) and of the flange, in the base frame.
    pub fn link_frames(&self, q: &Joints) -> LinkFrames {
        let mut frames = [Isometry3::identity(); N_JOINTS + 1];
        let mut t = Isometry3::identity();
        for i in 0..N_JOINTS {
            let j = &self.joints[i];
            t = t
                * j.fixed
                * Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&j.axis, q[i]),
                );
            frames[i] = t;
        }
        frames[N_JOINTS] = t * self.flange;
        frames
    }

    /// `T_B_E(q)`: the flange in the base frame.
    pub fn flange_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.link_frames(q)[N_JOINTS]
    }

    /// Geometric Jacobian of a frame rigidly attached to the flange (`T_E_X`, e.g. the
    /// camera mount), expressed in the base frame: rows 0–2 the linear velocity of X's origin,
    /// rows 3–5 the angular velocity. Returns X's pose too.
    pub fn jacobian(&self, q: &Joints, t_e_x: &Isometry3<f64>) -> (Isometry3<f64>, Matrix6<f64>) {
        let frames = self.link_frames(q);
        let x = frames[N_JOINTS] * t_e_x;
        let p = x.translation.vector;
        let mut jac = Matrix6::zeros();
        for i in 0..N_JOINTS {
            let z = frames[i].rotation * self.joints[i].axis.into_inner();
            let o = frames[i].translation.vector;
            let v = z.cross(&(p - o));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        (x, jac)
    }

    /// Whether every joint is within its position limits.
    pub fn within_limits(&self, q: &Joints) -> bool {
        q.iter()
            .zip(&self.joints)
            .all(|(v, j)| *v >= j.limits.min_rad && *v <= j.limits.max_rad)
    }

    /// The joint nearest a position limit: `(index, margin in rad)` (negative when beyond).
    pub fn limit_margin(&self, q: &Joints) -> (usize, f64) {
        (0..N_JOINTS)
            .map(|i| {
                let l = &self.joints[i].limits;
                (i, (q[i] - l.min_rad).min(l.max_rad - q[i]))
            })
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
    }

    /// Distance to the limits normalised to each joint's half-range: 1 at mid-range, 0 at a
    /// limit (the smallest over the joints).
    pub fn normalised_limit_margin(&self, q: &Joints) -> f64 {
        (0..N_JOINTS)
            .map(|i| {
                let l = &self.joints[i].limits;
                let half = 0.5 * (l.max_rad - l.min_rad);
                (q[i] - l.min_rad).min(l.max_rad - q[i]) / half
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// Yoshikawa's manipulability `√det(J Jᵀ)` of the full 6×6 Jacobian (0 at a singularity).
pub fn manipulability(jac: &Matrix6<f64>) -> f64 {
    (jac * jac.transpose()).determinant().max(0.0).sqrt()
}

/// Manipulability of the translational part only, `√det(J_v J_vᵀ)` (m³/rad³).
pub fn translational_manipulability(jac: &Matrix6<f64>) -> f64 {
    let jv = jac.fixed_view::<3, 6>(0, 0);
    let m: Matrix3<f64> = jv * jv.transpose();
    m.determinant().max(0.0).sqrt()
}

/// Twist of a pose change (for finite differences and tests): linear part from the
/// translation, angular from the rotation vector of `b · a⁻¹`.
pub fn pose_difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector6<f64> {
    let dp = b.translation.vector - a.translation.vector;
    let dr = (b.rotation * a.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}
