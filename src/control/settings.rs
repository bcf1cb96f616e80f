//! The follow controller's settings (`config/follow.toml`, read by `config::follow`): SI units, validated once. A [`FollowConfig`] exists only
//! through [`FollowSettings::validate`], so a controller is never built from bad values.
//! The robot's interpolation cycle is not here: it belongs to the rig (`Rig::cycle_s`).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Every tunable of the follow loop. Defaults are the shipped `config/follow.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FollowSettings {
    /// From the set-point's computation to its effect on the bar (s): the prediction horizon
    /// of latency compensation (the robot's delay plus its servo lag).
    pub effect_latency_s: f64,
    /// Proportional gain on the centring error, per camera axis (x, y, depth), 1/s.
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub gain: [f64; 3],
    /// The commanded approach speed never exceeds √(2·a·|e|), so the bar can brake in time
    /// with this Cartesian deceleration (m/s²): without it a delayed, acceleration-limited
    /// loop overshoots and rings.
    pub max_cartesian_accel: f64,
    /// Feed-forward of the marker's estimated velocity (0 = none, 1 = full).
    pub feed_forward: f64,
    /// Centring errors smaller than this (per camera axis, m) are not chased.
    #[serde(deserialize_with = "crate::core::exact::array")]
    pub dead_band_m: [f64; 3],
    /// Gain of the orientation task (level bar, depth axis towards the subject), 1/s.
    pub orientation_gain: f64,
    /// While the aim is off the centre's line, towards the far corner (the subject farther
    /// than where that line keeps the widest margin: outrunning the arm), the corrective
    /// speed across the depth axis (x, y) is this many times its own: the aim then moves
    /// with the subject's distance, and a bar that turns after it at the centring pace lets
    /// the subject out first.
    pub corner_gain_scale: f64,
    /// The orientation task's gain, as many times its own, while the aim is off that line.
    pub corner_orientation_scale: f64,
    /// Weights of the task rows: translation, orientation.
    pub weight_translation: f64,
    pub weight_orientation: f64,
    /// Damping of joint velocities (Levenberg–Marquardt term).
    pub damping: f64,
    /// Weight and gain of the posture term pulling towards the pose following began from
    /// (the measured arm when it last entered following from idle).
    pub posture_weight: f64,
    pub posture_gain: f64,
    /// How far the bar draws back from a subject nearer than the centre's depth (m): the
    /// depth demand on that side fades to nothing as the camera's horizontal distance from
    /// where it stood when following began goes from half this to this, unless drawing back
    /// brings the camera nearer to that place. No pose meets a depth the arm cannot reach,
    /// and the task alone swings the arm aside and folds it against its limits.
    pub max_retreat_m: f64,
    /// Fractions of the robot's limits the controller plans with (the rest is margin).
    pub velocity_scale: f64,
    pub acceleration_scale: f64,
    /// Horizon over which the QP may change joint velocities by the acceleration limit (s).
    pub acceleration_horizon_s: f64,
    /// Keep joints this far from their position limits (rad).
    pub limit_margin_rad: f64,
    /// Minimum distance between the bar and the subject's marker (m), and how fast the
    /// distance may close towards it (1/s).
    pub min_separation_m: f64,
    pub separation_gain: f64,
    /// Marker samples older than this stop the follow: hold (s).
    pub marker_timeout_s: f64,
    /// Robot states older than this: stop (s).
    pub robot_timeout_s: f64,
    /// The measured arm this far from the plan on any joint while a plan is in motion
    /// (rad): the arm is not following (a driver holding, a stalled servo) — stop, fault,
    /// and re-anchor to the arm once at rest.
    pub max_tracking_error_rad: f64,
    /// Estimator: acceleration noise density (m²/s³), measurement noise (m), outlier gate
    /// (standard deviations), and rejections in a row after which the track restarts.
    pub process_noise: f64,
    pub measurement_noise_m: f64,
    pub gate_sigma: f64,
    pub gate_min_m: f64,
    pub max_rejections: u32,
    /// The marker counts as lost (hold) if its estimated speed exceeds this (m/s).
    pub max_marker_speed: f64,
    /// "active-set" (exact, allocation-free: the hot path) or "clarabel" (interior point;
    /// allocates inside clarabel 0.11's timers once per solve).
    pub qp_backend: crate::control::qp::QpBackend,
}

impl Default for FollowSettings {
    fn default() -> Self {
        Self {
            effect_latency_s: 0.05,
            gain: [1.0, 1.0, 0.8],
            max_cartesian_accel: 0.8,
            feed_forward: 0.5,
            dead_band_m: [0.05, 0.05, 0.10],
            orientation_gain: 1.5,
            corner_gain_scale: 2.0,
            corner_orientation_scale: 3.0,
            weight_translation: 1.0,
            weight_orientation: 10.0,
            damping: 0.02,
            posture_weight: 0.15,
            posture_gain: 0.5,
            max_retreat_m: 0.5,
            velocity_scale: 0.95,
            acceleration_scale: 0.9,
            acceleration_horizon_s: 0.1,
            limit_margin_rad: 0.05,
            min_separation_m: 1.5,
            separation_gain: 3.0,
            marker_timeout_s: 0.25,
            robot_timeout_s: 0.05,
            max_tracking_error_rad: 0.15,
            process_noise: 5.0,
            measurement_noise_m: 0.0005,
            gate_sigma: 6.0,
            gate_min_m: 0.05,
            max_rejections: 10,
            max_marker_speed: 10.0,
            qp_backend: crate::control::qp::QpBackend::ActiveSet,
        }
    }
}

/// A setting that is not allowed, with its key and value.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{key} = {value}: {what}")]
pub struct InvalidSetting {
    pub key: &'static str,
    pub value: String,
    pub what: String,
}

/// Validated follow settings; read them through `Deref` (`cfg.gain`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "FollowSettings", into = "FollowSettings")]
pub struct FollowConfig(FollowSettings);

impl Default for FollowConfig {
    fn default() -> Self {
        FollowSettings::default()
            .validate()
            .expect("the built-in follow settings are valid")
    }
}

impl std::ops::Deref for FollowConfig {
    type Target = FollowSettings;
    fn deref(&self) -> &FollowSettings {
        &self.0
    }
}

impl FollowConfig {
    /// The settings, to change and validate again.
    pub fn settings(&self) -> FollowSettings {
        self.0.clone()
    }
}

impl From<FollowConfig> for FollowSettings {
    fn from(c: FollowConfig) -> Self {
        c.0
    }
}

impl TryFrom<FollowSettings> for FollowConfig {
    type Error = InvalidSetting;
    fn try_from(s: FollowSettings) -> Result<Self, InvalidSetting> {
        s.validate()
    }
}

impl FollowSettings {
    /// Checks every value: the only way to a [`FollowConfig`].
    pub fn validate(self) -> Result<FollowConfig, InvalidSetting> {
        // (key, value, lowest, highest, whether the lowest is allowed): every value finite and
        // inside a range a real rig can use (`config/follow.toml` states them).
        let g = self.gain;
        let d = self.dead_band_m;
        let ranges: [(&'static str, f64, f64, f64, bool); 33] = [
            ("effect_latency_s", self.effect_latency_s, 0.0, 1.0, true),
            ("gain", g[0], 0.0, 100.0, true),
            ("gain", g[1], 0.0, 100.0, true),
            ("gain", g[2], 0.0, 100.0, true),
            (
                "max_cartesian_accel",
                self.max_cartesian_accel,
                0.0,
                100.0,
                false,
            ),
            ("feed_forward", self.feed_forward, 0.0, 2.0, true),
            ("dead_band_m", d[0], 0.0, 5.0, true),
            ("dead_band_m", d[1], 0.0, 5.0, true),
            ("dead_band_m", d[2], 0.0, 5.0, true),
            ("orientation_gain", self.orientation_gain, 0.0, 100.0, true),
            (
                "corner_gain_scale",
                self.corner_gain_scale,
                0.0,
                100.0,
                false,
            ),
            (
                "corner_orientation_scale",
                self.corner_orientation_scale,
                0.0,
                100.0,
                false,
            ),
            (
                "weight_translation",
                self.weight_translation,
                0.0,
                1e6,
                false,
            ),
            (
                "weight_orientation",
                self.weight_orientation,
                0.0,
                1e6,
                true,
            ),
            ("damping", self.damping, 0.0, 1e3, false),
            ("posture_weight", self.posture_weight, 0.0, 1e3, true),
            ("posture_gain", self.posture_gain, 0.0, 100.0, true),
            ("max_retreat_m", self.max_retreat_m, 0.0, 10.0, false),
            ("velocity_scale", self.velocity_scale, 0.0, 1.0, false),
            (
                "acceleration_scale",
                self.acceleration_scale,
                0.0,
                1.0,
                false,
            ),
            (
                "acceleration_horizon_s",
                self.acceleration_horizon_s,
                0.0,
                10.0,
                false,
            ),
            ("limit_margin_rad", self.limit_margin_rad, 0.0, 0.5, true),
            ("min_separation_m", self.min_separation_m, 0.0, 10.0, true),
            ("separation_gain", self.separation_gain, 0.0, 100.0, false),
            ("marker_timeout_s", self.marker_timeout_s, 0.0, 10.0, false),
            ("robot_timeout_s", self.robot_timeout_s, 0.001, 1.0, true),
            (
                "max_tracking_error_rad",
                self.max_tracking_error_rad,
                0.01,
                1.0,
                true,
            ),
            ("process_noise", self.process_noise, 0.0, 1e6, false),
            (
                "measurement_noise_m",
                self.measurement_noise_m,
                0.0,
                1.0,
                false,
            ),
            ("gate_sigma", self.gate_sigma, 0.0, 100.0, false),
            ("gate_min_m", self.gate_min_m, 0.0, 10.0, true),
            ("max_marker_speed", self.max_marker_speed, 0.0, 100.0, false),
            ("max_rejections", self.max_rejections as f64, 1.0, 1e6, true),
        ];
        for (key, v, lo, hi, lo_ok) in ranges {
            let above = if lo_ok { v >= lo } else { v > lo };
            if !(v.is_finite() && above && v <= hi) {
                let what = match key {
                    "velocity_scale" | "acceleration_scale" => {
                        "must be in (0, 1]: the controller may not plan beyond the robot's limits"
                            .to_string()
                    }
                    _ => format!(
                        "must be a number in {}{lo}, {hi}]",
                        if lo_ok { "[" } else { "(" }
                    ),
                };
                return Err(InvalidSetting {
                    key,
                    value: v.to_string(),
                    what,
                });
            }
        }
        Ok(FollowConfig(self))
    }
}
