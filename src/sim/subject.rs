//! Subject trajectories: a wrist marker (or a cluster's centroid) from a real recording,
//! placed in the rig's world, or synthetic movements no recording covers. Positions in F,
//! metres; a missing sample stays missing.

use nalgebra::{Isometry3, Rotation3, Vector3};
use serde::Serialize;

use crate::core::recording::{LabelError, Recording};
use crate::core::rng::Rng;

/// A marker path at a fixed rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub rate_hz: f64,
    pub positions: Vec<Option<Vector3<f64>>>,
}

impl Trajectory {
    pub fn duration_s(&self) -> f64 {
        self.positions.len() as f64 / self.rate_hz
    }
    /// Straight-line distance between the first and last present samples (m).
    pub fn displacement_m(&self) -> f64 {
        let mut it = self.positions.iter().flatten();
        match (it.next(), self.positions.iter().rev().flatten().next()) {
            (Some(a), Some(b)) => (b - a).norm(),
            _ => 0.0,
        }
    }
    /// Peak speed between consecutive present samples (m/s).
    pub fn peak_speed(&self) -> f64 {
        self.positions
            .windows(2)
            .filter_map(|w| Some((w[1]? - w[0]?).norm() * self.rate_hz))
            .fold(0.0, f64::max)
    }
    pub fn first_present(&self) -> Option<Vector3<f64>> {
        self.positions.iter().flatten().next().copied()
    }

    /// The trajectory moved so that its first present sample lands on `target`; `None` if
    /// no sample is present.
    pub fn placed_first_at(&self, target: &Vector3<f64>) -> Option<Trajectory> {
        let place = place_first_at(&self.first_present()?, target);
        Some(Trajectory {
            rate_hz: self.rate_hz,
            positions: self
                .positions
                .iter()
                .map(|p| p.map(|p| (place * nalgebra::Point3::from(p)).coords))
                .collect(),
        })
    }
}

/// Which axis of a recording's lab frame points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum UpAxis {
    Z,
    Y,
}

impl UpAxis {
    /// The rotation that turns this lab frame into a z-up one.
    pub fn to_z_up(self) -> Rotation3<f64> {
        match self {
            UpAxis::Z => Rotation3::identity(),
            // y up → z up: a quarter turn about x (y ↦ z, z ↦ −y)
            UpAxis::Y => {
                Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
            }
        }
    }
}

/// The marker (or the centroid of a cluster, present only when all of its markers are)
/// taken from a recording, made z-up and placed with `placement` (applied after the up-axis
/// turn).
pub fn from_recording(
    rec: &Recording,
    labels: &[&str],
    up: UpAxis,
    placement: &Isometry3<f64>,
) -> Result<Trajectory, LabelError> {
    let idx = labels
        .iter()
        .map(|l| rec.point_index(l))
        .collect::<Result<Vec<_>, _>>()?;
    let turn = up.to_z_up();
    let positions = (0..rec.n_frames())
        .map(|f| {
            let mut sum = Vector3::zeros();
            for &i in &idx {
                sum += rec.position(f, i)?;
            }
            let c = sum / idx.len().max(1) as f64;
            Some(placement * (turn * nalgebra::Point3::from(c))).map(|p| p.coords)
        })
        .collect();
    Ok(Trajectory {
        rate_hz: rec.rate_hz,
        positions,
    })
}

/// A placement that puts `first` at `target` (translation only).
pub fn place_first_at(first: &Vector3<f64>, target: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::translation(target.x - first.x, target.y - first.y, target.z - first.z)
}

/// Gait-like wrist motion: the body goes along +x at `speed` (with a small random drift of
/// heading), bobbing twice per stride; the wrist swings fore and aft once per stride.
/// The subject moves for the first `run_s` of `duration_s` and stands still after it.
#[allow(clippy::too_many_arguments)]
fn locomotion(
    rate_hz: f64,
    duration_s: f64,
    run_s: f64,
    speed: f64,
    stride_hz: f64,
    swing_m: f64,
    height_m: f64,
    seed: u64,
) -> Trajectory {
    let mut rng = Rng::new(seed);
    let n = (duration_s * rate_hz).round() as usize;
    let phase = rng.range(0.0, std::f64::consts::TAU);
    let drift = rng.range(-0.03, 0.03); // rad/s of slow heading change
    let mut heading: f64 = 0.0;
    let mut body = Vector3::new(0.0, 0.0, 0.0);
    let dt = 1.0 / rate_hz;
    let w = std::f64::consts::TAU * stride_hz;
    let positions = (0..n)
        .map(|f| {
            let t = f as f64 * dt;
            // speed ramps up over the run's first second and down over its last (zero after)
            let ramp = (t.min(run_s - t) / 1.0).clamp(0.0, 1.0);
            let s = speed * (0.5 - 0.5 * (std::f64::consts::PI * ramp).cos());
            if t < run_s {
                heading += drift * dt;
            }
            let dir = Vector3::new(heading.cos(), heading.sin(), 0.0);
            let side = Vector3::new(-heading.sin(), heading.cos(), 0.0);
            body += dir * s * dt;
            let k = s / speed.max(1e-9);
            let swing = swing_m * k * (w * t + phase).sin();
            let bob = 0.03 * k * (2.0 * w * t + phase).cos();
            Some(body + dir * swing + side * 0.25 + Vector3::new(0.0, 0.0, height_m + bob))
        })
        .collect();
    Trajectory { rate_hz, positions }
}

/// A long walk at 1.3 m/s: `duration_s` = 30 gives about 37 m.
pub fn long_walk(rate_hz: f64, duration_s: f64, seed: u64) -> Trajectory {
    locomotion(rate_hz, duration_s, duration_s, 1.3, 0.9, 0.22, 0.95, seed)
}

/// A sprint along +x at `speed` (m/s; ramped over the first and last second), the wrist
/// swinging with the stride; turn it to run across, towards or away from the bar.
pub fn sprint(rate_hz: f64, duration_s: f64, speed: f64, seed: u64) -> Trajectory {
    sprint_for(rate_hz, duration_s, duration_s, speed, seed)
}

/// A sprint along +x at `speed` that stops after `run_m` (m) and stands for the rest of
/// `duration_s`: a subject running up to something it cannot run through. The speed ramps
/// over a second at each end (less when `run_m` is shorter than a second at `speed`).
pub fn sprint_to_stop(
    rate_hz: f64,
    duration_s: f64,
    run_m: f64,
    speed: f64,
    seed: u64,
) -> Trajectory {
    sprint_for(rate_hz, duration_s, run_time_s(run_m, speed), speed, seed)
}

fn sprint_for(rate_hz: f64, duration_s: f64, run_s: f64, speed: f64, seed: u64) -> Trajectory {
    locomotion(
        rate_hz,
        duration_s,
        run_s,
        speed,
        0.9 + 0.15 * speed,
        0.2 + 0.05 * speed,
        1.0,
        seed,
    )
}

/// How long [`locomotion`]'s speed profile must last to cover `run_m` at `speed`. With a
/// run of T ≥ 2 s each 1 s cosine ramp covers half a second's travel: `run_m` = speed·(T − 1).
/// Shorter, the ramps meet at T/2 and the travel is speed·(T/2 − sin(πT/2)/π), increasing
/// in T: bisected.
fn run_time_s(run_m: f64, speed: f64) -> f64 {
    let run_m = run_m.max(0.0);
    if run_m >= speed {
        return run_m / speed + 1.0;
    }
    let travel =
        |t: f64| speed * (0.5 * t - (0.5 * std::f64::consts::PI * t).sin() / std::f64::consts::PI);
    let (mut lo, mut hi) = (0.0, 2.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if travel(mid) < run_m {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Standing, jumping 0.4 m every 1.5 s (0.57 s of flight, a ballistic arc), the wrist
/// raised during each jump.
pub fn jumps(rate_hz: f64, duration_s: f64) -> Trajectory {
    let n = (duration_s * rate_hz).round() as usize;
    let flight = 2.0 * (2.0 * 0.4 / 9.81f64).sqrt();
    let positions = (0..n)
        .map(|f| {
            let t = f as f64 / rate_hz;
            let u = t % 1.5;
            let z = if u < flight {
                // z(u) = v0·u − g·u²/2 with v0 = g·flight/2
                9.81 * flight / 2.0 * u - 9.81 * u * u / 2.0
            } else {
                0.0
            };
            let raise = if u < flight {
                0.3 * (std::f64::consts::PI * u / flight).sin()
            } else {
                0.0
            };
            Some(Vector3::new(0.0, 0.0, 1.0 + z + raise))
        })
        .collect();
    Trajectory { rate_hz, positions }
}

/// A run at 3.5 m/s with a larger, faster arm swing.
pub fn run(rate_hz: f64, duration_s: f64, seed: u64) -> Trajectory {
    locomotion(rate_hz, duration_s, duration_s, 3.5, 1.4, 0.35, 1.05, seed)
}

/// Reaching: minimum-jerk moves (0.5–1.2 s) between random targets within 0.7 m of the
/// shoulder at (0, 0, 1.4), with pauses of up to 0.5 s.
pub fn reaching(rate_hz: f64, duration_s: f64, seed: u64) -> Trajectory {
    let mut rng = Rng::new(seed);
    let shoulder = Vector3::new(0.0, 0.0, 1.4);
    let mut target = || loop {
        let v = Vector3::new(
            rng.range(-0.7, 0.7),
            rng.range(-0.7, 0.7),
            rng.range(-0.7, 0.7),
        );
        if v.norm() <= 0.7 && v.norm() > 0.25 {
            return shoulder + v;
        }
    };
    let n = (duration_s * rate_hz).round() as usize;
    let mut positions = Vec::with_capacity(n);
    let mut from = target();
    let mut rng2 = Rng::new(seed ^ 0xBEEF);
    while positions.len() < n {
        let to = target();
        let dur = rng2.range(0.5, 1.2);
        let pause = rng2.range(0.0, 0.5);
        let steps = (dur * rate_hz).round().max(1.0) as usize;
        for k in 0..steps {
            let s = (k + 1) as f64 / steps as f64;
            let blend = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            positions.push(Some(from + (to - from) * blend));
        }
        for _ in 0..(pause * rate_hz).round() as usize {
            positions.push(Some(to));
        }
        from = to;
    }
    positions.truncate(n);
    Trajectory { rate_hz, positions }
}

/// Why a subject could not be taken from a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SubjectError {
    #[error(transparent)]
    File(#[from] crate::io::RecordingFileError),
    #[error("{}: {source}", path.display())]
    Label {
        path: std::path::PathBuf,
        source: LabelError,
    },
    #[error("no marker to follow was named")]
    NoMarker,
    #[error("the followed marker is never present in the subject's path")]
    NeverPresent,
    #[error("{}: {}", path.display(), never_present(markers))]
    NeverPresentIn {
        path: std::path::PathBuf,
        markers: Vec<String>,
    },
}

/// "marker W is never present (no frame has it)", or for a centroid, of all its markers.
fn never_present(markers: &[String]) -> String {
    match markers {
        [one] => format!("marker {one} is never present (no frame has it)"),
        _ => format!(
            "the centroid of {} is never present (no frame has all of them)",
            markers.join(", ")
        ),
    }
}

/// Where a subject's first present sample goes in F: given, or the nominal volume's centre
/// with the bar at its start pose (replay's and the simulated Mocap's default).
pub fn placed(
    rig: &crate::config::rig::Rig,
    raw: Trajectory,
    place_at: Option<[f64; 3]>,
) -> Result<Trajectory, SubjectError> {
    let target = place_at.map_or_else(|| rig.start_centre(), Vector3::from);
    raw.placed_first_at(&target)
        .ok_or(SubjectError::NeverPresent)
}

/// A subject from a recording file: the marker (or centroid) named, made z-up, turned by
/// `yaw_deg` about the vertical, and [`placed`].
pub fn load_placed(
    rig: &crate::config::rig::Rig,
    path: &std::path::Path,
    markers: &[String],
    up: UpAxis,
    place_at: Option<[f64; 3]>,
    yaw_deg: f64,
) -> Result<Trajectory, SubjectError> {
    let rec = crate::io::read_recording(path)?;
    if markers.is_empty() {
        return Err(SubjectError::NoMarker);
    }
    let labels: Vec<&str> = markers.iter().map(String::as_str).collect();
    let yaw = Isometry3::rotation(Vector3::z() * yaw_deg.to_radians());
    let raw = from_recording(&rec, &labels, up, &yaw).map_err(|source| SubjectError::Label {
        path: path.to_path_buf(),
        source,
    })?;
    placed(rig, raw, place_at).map_err(|e| match e {
        SubjectError::NeverPresent => SubjectError::NeverPresentIn {
            path: path.to_path_buf(),
            markers: markers.to_vec(),
        },
        e => e,
    })
}
