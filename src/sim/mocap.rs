//! The mobile Mocap's measurements, simulated: visibility (outside the operational volume a
//! marker is missing), noise growing with distance with separate lateral and depth parts,
//! single-frame dropouts, occlusion bursts, an optional small affine distortion, and the
//! latency after which a sample arrives. Seeded and deterministic; no allocation per sample.

use nalgebra::Vector3;

use crate::core::mocap::MocapModel;
use crate::core::rng::Rng;

/// One simulated sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// When the cameras exposed the frame (s).
    pub exposure_s: f64,
    /// When the sample reaches the consumer: exposure + latency (s).
    pub arrival_s: f64,
    /// The measured position in C, or `None` when the marker was not seen.
    pub position: Option<Vector3<f64>>,
}

/// Why a marker was not seen, for statistics and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Miss {
    OutsideVolume,
    Occluded,
    Dropout,
}

pub struct MocapSim {
    pub model: MocapModel,
    rng: Rng,
    occluded_until: Vec<f64>,
}

impl MocapSim {
    pub fn new(model: MocapModel, markers: usize, seed: u64) -> Self {
        Self {
            model,
            rng: Rng::new(seed),
            occluded_until: vec![f64::NEG_INFINITY; markers],
        }
    }

    /// Measures marker `marker` at true position `p_c` (in C) for the frame exposed at `t`.
    /// Call once per marker and frame, at the model's rate. Markers beyond the count given
    /// to `new` are treated as never occluded.
    pub fn observe(&mut self, t: f64, marker: usize, p_c: &Vector3<f64>) -> Observation {
        let position = self.measure(t, marker, p_c).ok();
        Observation {
            exposure_s: t,
            arrival_s: t + self.model.latency_s,
            position,
        }
    }

    /// As [`observe`](Self::observe), saying why a marker was missed.
    pub fn measure(
        &mut self,
        t: f64,
        marker: usize,
        p_c: &Vector3<f64>,
    ) -> Result<Vector3<f64>, Miss> {
        let m = &self.model;
        let dt = 1.0 / m.rate_hz;
        // Occlusion bursts run on even outside the volume, so their statistics do not
        // depend on where the subject is.
        let occluded = match self.occluded_until.get_mut(marker) {
            Some(until) if t < *until => true,
            Some(until)
                if m.occlusion.rate_hz > 0.0 && self.rng.uniform() < m.occlusion.rate_hz * dt =>
            {
                let u = self.rng.uniform().max(1e-300);
                *until = t - m.occlusion.mean_duration_s * u.ln();
                true
            }
            _ => false,
        };
        if !m.operational.contains(p_c) {
            return Err(Miss::OutsideVolume);
        }
        if occluded {
            return Err(Miss::Occluded);
        }
        if self.rng.uniform() < m.dropout_probability {
            return Err(Miss::Dropout);
        }
        let (lat, dep) = m.noise.sigmas(p_c.norm());
        let noisy = p_c
            + Vector3::new(
                self.rng.normal() * lat,
                self.rng.normal() * lat,
                self.rng.normal() * dep,
            );
        Ok(m.distortion.apply(&noisy))
    }
}
