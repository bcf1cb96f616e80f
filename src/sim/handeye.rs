//! Simulated hand-eye sessions with known truth: the robot stops at varied poses and the
//! fixed Mocap measures the plate's O, A, B with noise.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::core::frames::PlateGeometry;
use crate::core::kinematics::{Chain, Joints, N_JOINTS};
use crate::core::rng::Rng;
use crate::io::handeye::RawSample;

/// What is simulated.
#[derive(Debug, Clone)]
pub struct HandEyeSim {
    /// The robot as it really is (may differ from the nominal model the calibration uses).
    pub true_chain: Chain,
    pub t_e_m: Isometry3<f64>,
    pub t_f_b: Isometry3<f64>,
    pub plate: PlateGeometry,
    /// Standard deviation of each marker coordinate (m).
    pub marker_noise_m: f64,
    /// Standard deviation of the reported joint angles (rad).
    pub joint_noise_rad: f64,
    /// Poses are drawn around this one, ± `spread_deg` per joint, within limits.
    pub around: Joints,
    pub spread_deg: [f64; N_JOINTS],
}

impl HandEyeSim {
    /// A session on `rig`: its mount and base shifted by a few mm and tenths of a degree
    /// (what a calibration has to find), a 100 mm plate at 90.3°, poses spread widely
    /// around the start pose.
    pub fn around_rig(rig: &crate::config::rig::Rig, marker_noise_m: f64, seed: u64) -> Self {
        let mut rng = Rng::new(seed ^ 0xA11CE);
        let mut jitter = |t_mm: f64, r_deg: f64| {
            Isometry3::from_parts(
                nalgebra::Translation3::new(
                    rng.range(-t_mm, t_mm) * 1e-3,
                    rng.range(-t_mm, t_mm) * 1e-3,
                    rng.range(-t_mm, t_mm) * 1e-3,
                ),
                nalgebra::UnitQuaternion::from_euler_angles(
                    rng.range(-r_deg, r_deg).to_radians(),
                    rng.range(-r_deg, r_deg).to_radians(),
                    rng.range(-r_deg, r_deg).to_radians(),
                ),
            )
        };
        let t_e_m = rig.t_e_c * jitter(20.0, 2.0);
        let t_f_b = jitter(50.0, 1.0) * rig.t_f_b;
        HandEyeSim {
            true_chain: rig.chain.clone(),
            t_e_m,
            t_f_b,
            plate: PlateGeometry::from_shape(0.1, 0.1, 90.3f64.to_radians()),
            marker_noise_m,
            joint_noise_rad: 0.001f64.to_radians(),
            around: rig.start_q,
            spread_deg: [40.0, 20.0, 20.0, 60.0, 40.0, 90.0],
        }
    }

    /// A joint configuration drawn around `around`.
    pub fn draw_q(&self, rng: &mut Rng) -> Joints {
        std::array::from_fn(|i| {
            let l = &self.true_chain.joints[i].limits;
            (self.around[i] + rng.range(-1.0, 1.0) * self.spread_deg[i].to_radians())
                .clamp(l.min_rad, l.max_rad)
        })
    }

    /// `n` samples: reported joints (with encoder noise) and noisy O, A, B in F.
    pub fn samples(&self, n: usize, seed: u64) -> Vec<RawSample> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| {
                let q = self.draw_q(&mut rng);
                let pose = self.t_f_b * self.true_chain.flange_pose(&q) * self.t_e_m;
                let markers = [self.plate.o, self.plate.a, self.plate.b].map(|p| {
                    (pose * Point3::from(p)).coords
                        + Vector3::new(rng.normal(), rng.normal(), rng.normal())
                            * self.marker_noise_m
                });
                let reported: Joints =
                    std::array::from_fn(|i| q[i] + rng.normal() * self.joint_noise_rad);
                (reported, markers)
            })
            .collect()
    }
}
