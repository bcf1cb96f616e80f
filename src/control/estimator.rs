//! The marker's global position and velocity: a constant-velocity Kalman filter per axis
//! (white-noise acceleration), variable time steps, gaps handled by prediction, outliers
//! (marker swaps, ghosts) gated by their innovation, and a restart after too many
//! rejections in a row (the marker really did move there).

use nalgebra::{Matrix2, Vector2, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorSettings {
    /// Acceleration noise density (m²/s³).
    pub process_noise: f64,
    /// Measurement noise standard deviation (m).
    pub measurement_noise_m: f64,
    /// Innovations beyond this many standard deviations (any axis) are rejected …
    pub gate_sigma: f64,
    /// … unless smaller than this (m): a swap or a ghost lands centimetres away, while a
    /// quick hand can leave a constant-velocity prediction by millimetres.
    pub gate_min_m: f64,
    /// After this many rejections in a row, restart on the new position.
    pub max_rejections: u32,
}

/// What one measurement did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    /// The first sample (or the first after a restart) set the state.
    Initialised,
    Accepted,
    Rejected,
    /// A sample older than the state was ignored (out of order).
    Stale,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimator {
    settings: EstimatorSettings,
    /// Per axis: state [p, v] and covariance.
    x: [Vector2<f64>; 3],
    p: [Matrix2<f64>; 3],
    /// Time of the state (s); `None` before the first sample.
    t: Option<f64>,
    /// Time of the last accepted measurement.
    last_measurement: Option<f64>,
    rejections: u32,
}

impl Estimator {
    pub fn new(settings: EstimatorSettings) -> Self {
        Self {
            settings,
            x: [Vector2::zeros(); 3],
            p: [Matrix2::zeros(); 3],
            t: None,
            last_measurement: None,
            rejections: 0,
        }
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.settings);
    }

    fn initialise(&mut self, t: f64, z: &Vector3<f64>) {
        let r = self.settings.measurement_noise_m.powi(2);
        for k in 0..3 {
            self.x[k] = Vector2::new(z[k], 0.0);
            // unknown velocity: a subject can move at a few m/s
            self.p[k] = Matrix2::new(r, 0.0, 0.0, 4.0);
        }
        self.t = Some(t);
        self.last_measurement = Some(t);
        self.rejections = 0;
    }

    fn predict_to(&mut self, t: f64) {
        let Some(t0) = self.t else { return };
        let dt = t - t0;
        if dt <= 0.0 {
            return;
        }
        let q = self.settings.process_noise;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let qm = Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
        for k in 0..3 {
            self.x[k] = f * self.x[k];
            self.p[k] = f * self.p[k] * f.transpose() + qm;
        }
        self.t = Some(t);
    }

    /// Feeds one measurement of the marker's global position taken at `t`.
    pub fn update(&mut self, t: f64, z: &Vector3<f64>) -> Update {
        if !(t.is_finite() && z.iter().all(|v| v.is_finite())) {
            return Update::Rejected;
        }
        let Some(t0) = self.t else {
            self.initialise(t, z);
            return Update::Initialised;
        };
        if t < t0 {
            return Update::Stale;
        }
        self.predict_to(t);
        let r = self.settings.measurement_noise_m.powi(2);
        let gate = self.settings.gate_sigma;
        let outlier = (0..3).any(|k| {
            let s = self.p[k][(0, 0)] + r;
            (z[k] - self.x[k][0]).abs() > (gate * s.sqrt()).max(self.settings.gate_min_m)
        });
        if outlier {
            self.rejections += 1;
            if self.rejections > self.settings.max_rejections {
                self.initialise(t, z);
                return Update::Initialised;
            }
            return Update::Rejected;
        }
        for k in 0..3 {
            let s = self.p[k][(0, 0)] + r;
            let gain = Vector2::new(self.p[k][(0, 0)], self.p[k][(1, 0)]) / s;
            let innovation = z[k] - self.x[k][0];
            self.x[k] += gain * innovation;
            let h = Matrix2::new(1.0 - gain[0], 0.0, -gain[1], 1.0);
            self.p[k] = h * self.p[k];
        }
        self.rejections = 0;
        self.last_measurement = Some(t);
        Update::Accepted
    }

    /// Position and velocity predicted to `t` (no change of state), if initialised.
    pub fn predict(&self, t: f64) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let t0 = self.t?;
        let dt = (t - t0).max(0.0);
        let p = Vector3::new(
            self.x[0][0] + dt * self.x[0][1],
            self.x[1][0] + dt * self.x[1][1],
            self.x[2][0] + dt * self.x[2][1],
        );
        let v = Vector3::new(self.x[0][1], self.x[1][1], self.x[2][1]);
        Some((p, v))
    }

    /// Time of the last accepted measurement.
    pub fn last_measurement(&self) -> Option<f64> {
        self.last_measurement
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::rng::Rng;

    fn settings() -> EstimatorSettings {
        EstimatorSettings {
            process_noise: 5.0,
            measurement_noise_m: 0.0005,
            gate_sigma: 6.0,
            gate_min_m: 0.05,
            max_rejections: 5,
        }
    }

    #[test]
    fn tracks_a_constant_velocity_and_predicts_ahead() {
        let mut e = Estimator::new(settings());
        let mut rng = Rng::new(1);
        let v = Vector3::new(1.0, -0.5, 0.2);
        for k in 0..200 {
            let t = k as f64 * 0.01;
            let z = v * t + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.0005;
            assert_ne!(e.update(t, &z), Update::Rejected);
        }
        let (p, vel) = e.predict(1.99 + 0.05).unwrap();
        // a responsive filter (process noise 5 m²/s³) on 0.5 mm noise at 100 Hz nearly
        // differentiates: velocity noise ≈ √2·σ/T = 0.07 m/s per axis
        assert!((vel - v).norm() < 0.25, "{vel}");
        assert!((p - v * 2.04).norm() < 0.012, "{p}");
    }

    #[test]
    fn rejects_a_ghost_and_restarts_on_a_real_jump() {
        let mut e = Estimator::new(settings());
        for k in 0..50 {
            e.update(k as f64 * 0.01, &Vector3::new(0.0, 0.0, 1.0));
        }
        assert_eq!(
            e.update(0.50, &Vector3::new(0.5, 0.0, 1.0)),
            Update::Rejected
        );
        assert_eq!(
            e.update(0.51, &Vector3::new(0.0, 0.0, 1.0)),
            Update::Accepted
        );
        assert_eq!(e.update(0.505, &Vector3::new(0.0, 0.0, 1.0)), Update::Stale);
        let results: Vec<Update> = (0..7)
            .map(|k| e.update(0.52 + k as f64 * 0.01, &Vector3::new(1.0, 0.0, 1.0)))
            .collect();
        assert_eq!(&results[..5], &[Update::Rejected; 5]);
        assert_eq!(results[5], Update::Initialised);
        assert_eq!(results[6], Update::Accepted);
        assert!((e.predict(0.58).unwrap().0 - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-3);
        assert_eq!(
            e.update(0.6, &Vector3::new(f64::NAN, 0.0, 0.0)),
            Update::Rejected
        );
    }

    #[test]
    fn a_gap_widens_the_gate() {
        let mut e = Estimator::new(settings());
        for k in 0..50 {
            e.update(k as f64 * 0.01, &Vector3::new(0.0, 0.0, 1.0));
        }
        // after a second without samples, a hand 0.3 m away is plausible
        assert_eq!(
            e.update(1.5, &Vector3::new(0.3, 0.0, 1.0)),
            Update::Accepted
        );
    }
}
