//! A synthetic RobCap dataset with known truth and the paper's error sources.
//!
//! The scene: a subject's wrist cluster (four markers, synthetic or taken from a real
//! recording) moves in the room; the bar follows it with a lag and a random wobble, looking
//! at it from about 3 m; the plate O, A, B sits on the bar's chassis. Error sources, each
//! with a default that puts the paper's pipeline near its Table I figures:
//! - the plate's angle AOB is not 90° (default 90.3°), while `dataset.toml` says it is;
//! - both Mocaps have noise growing with distance, larger along depth (CX1: 0.05 mm
//!   lateral, 0.3 mm depth at 3 m; lateral ∝ d, depth ∝ d²);
//! - the mobile Mocap has small scale errors per axis and an alignment error between its
//!   cameras and the plate frame M — errors fixed to the moving bar;
//! - the fixed Mocap has a small affine distortion — an error fixed to the room;
//! - occlusion gaps in both systems, and one acquisition with too many.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

use crate::core::geometry::AffineMap;
use crate::core::recording::{Recording, Sample};
use crate::core::rng::Rng;
use crate::io::dataset::{write_spec, RawAcquisition, RawDataset, RawPlate};

/// What moves in front of the bar.
#[derive(Debug, Clone)]
pub enum Subject {
    /// A smooth random wrist path (sum of sinusoids) with a turning four-marker cluster.
    Synthetic { frames: usize, rate_hz: f64 },
    /// Four markers of a real recording (their own gaps become the mobile Mocap's gaps).
    Recording {
        recording: Recording,
        markers: Vec<usize>,
    },
}

/// The simulated rig's error sources. Lengths in metres, angles in degrees.
#[derive(Debug, Clone)]
pub struct SimConfig {
    pub acquisitions: usize,
    pub seed: u64,
    pub subject: Subject,
    pub plate_angle_deg: f64,
    pub plate_side_m: f64,
    /// Noise at 3 m: (lateral, depth) standard deviations.
    pub mobile_noise_m: (f64, f64),
    pub fixed_noise_m: (f64, f64),
    /// Per-axis scale error of the mobile Mocap (in its camera frame).
    pub mobile_scale: [f64; 3],
    /// Alignment error between the mobile cameras and the plate frame M.
    pub mobile_alignment_deg: f64,
    pub mobile_alignment_m: f64,
    /// Size of the fixed Mocap's affine distortion (each linear entry up to this).
    pub fixed_distortion: f64,
    /// Occlusion bursts per marker and system (each 2–12 frames).
    pub gap_bursts: usize,
    /// Index of an acquisition given too many gaps (rejected by the detection filter).
    pub occluded_acquisition: Option<usize>,
    /// Spread of the bar's viewing direction between acquisitions (± degrees of yaw).
    pub bar_side_deg: f64,
    /// Amplitude of the bar's random rotation wobble within an acquisition (degrees).
    pub bar_wobble_deg: f64,
    /// How fast the synthetic subject and the bar's wobble move (1 = the default; 0.5 a
    /// robot and subject at half the speed).
    pub motion_speed: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            acquisitions: 12,
            seed: 1,
            subject: Subject::Synthetic {
                frames: 1000,
                rate_hz: 100.0,
            },
            plate_angle_deg: 90.3,
            plate_side_m: 0.1,
            mobile_noise_m: (0.05e-3, 0.3e-3),
            fixed_noise_m: (0.05e-3, 0.3e-3),
            mobile_scale: [4e-4, -3e-4, 8e-4],
            mobile_alignment_deg: 0.12,
            mobile_alignment_m: 0.5e-3,
            fixed_distortion: 4e-4,
            gap_bursts: 2,
            occluded_acquisition: Some(2),
            bar_side_deg: 10.0,
            bar_wobble_deg: 3.0,
            motion_speed: 1.0,
        }
    }
}

impl SimConfig {
    /// The default rig with four wrist markers of the bundled real recording as the subject
    /// (`robcap demo-evaluate`).
    pub fn around_bundled_recording() -> Result<Self, crate::sim::subject::SubjectError> {
        let (rec, _) =
            crate::io::c3d::parse_c3d(crate::io::BUNDLED_RECORDING).map_err(|problem| {
                crate::io::RecordingFileError::C3d(crate::io::c3d::C3dError::Format {
                    path: "data/Vicon.c3d (bundled)".into(),
                    problem,
                })
            })?;
        let markers = [
            "Daphnee:WRIST",
            "Daphnee:STYLr",
            "Daphnee:STYLu",
            "Daphnee:INDEX",
        ]
        .iter()
        .map(|m| rec.point_index(m))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| crate::sim::subject::SubjectError::Label {
            path: "data/Vicon.c3d (bundled)".into(),
            source,
        })?;
        Ok(Self {
            subject: Subject::Recording {
                recording: rec,
                markers,
            },
            ..Self::default()
        })
    }
}

/// One simulated acquisition.
#[derive(Debug, Clone)]
pub struct SimAcquisition {
    pub name: String,
    /// W1…W4 in M, as the mobile Mocap reports them.
    pub mobile: Recording,
    /// W1…W4 and O, A, B in F, as the fixed Mocap reports them.
    pub fixed: Recording,
    /// W1…W4 in F, exactly.
    pub truth: Recording,
}

pub const TRACKED: [&str; 4] = ["W1", "W2", "W3", "W4"];
pub const FRAME_MARKERS: [&str; 3] = ["O", "A", "B"];

/// Adds noise that is `lateral` across and `depth` along the line of sight from `camera`,
/// both scaled to the distance (lateral ∝ d, depth ∝ d², reference 3 m).
fn noisy(
    rng: &mut Rng,
    p: &Vector3<f64>,
    camera: &Vector3<f64>,
    (lat, dep): (f64, f64),
) -> Vector3<f64> {
    let los = p - camera;
    let d = los.norm().max(0.1);
    let z = los / d;
    let x = if z.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = (x - z * z.dot(&x)).normalize();
    let y = z.cross(&x);
    let k = d / 3.0;
    p + x * (rng.normal() * lat * k)
        + y * (rng.normal() * lat * k)
        + z * (rng.normal() * dep * k * k)
}

/// Camera orientation with depth `z` along `dir`, `y` as close to up as possible.
fn look(dir: &Vector3<f64>) -> Matrix3<f64> {
    let z = dir.normalize();
    let x = Vector3::z().cross(&z).normalize();
    let y = z.cross(&x);
    Matrix3::from_columns(&[x, y, z])
}

fn small_rotation(rng: &mut Rng, deg: f64) -> Matrix3<f64> {
    let axis = Unit::new_normalize(Vector3::new(rng.normal(), rng.normal(), rng.normal()));
    Rotation3::from_axis_angle(&axis, deg.to_radians()).into_inner()
}

/// Bursts of missing frames in a track (in place).
fn occlude(rng: &mut Rng, track: &mut [bool], bursts: usize, len: (usize, usize)) {
    let n = track.len();
    for _ in 0..bursts {
        let l = len.0 + rng.below(len.1 - len.0 + 1);
        let s = rng.below(n.saturating_sub(l).max(1));
        for v in track.iter_mut().skip(s).take(l) {
            *v = false;
        }
    }
}

/// Subject marker positions in the room (metres), `[frame][marker]`, and a presence mask.
/// Rate, positions `[frame][marker]` and presence `[frame][marker]` of the subject.
type SubjectPaths = (f64, Vec<[Vector3<f64>; 4]>, Vec<[bool; 4]>);

fn subject_paths(cfg: &SimConfig, rng: &mut Rng) -> SubjectPaths {
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), rng.range(-0.6, 0.6)).into_inner();
    let centre = Vector3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), 1.1);
    match &cfg.subject {
        Subject::Synthetic { frames, rate_hz } => {
            let ph: Vec<f64> = (0..8)
                .map(|_| rng.range(0.0, std::f64::consts::TAU))
                .collect();
            let offsets = [
                Vector3::new(0.03, 0.0, 0.0),
                Vector3::new(-0.03, 0.0, 0.0),
                Vector3::new(0.0, 0.03, 0.01),
                Vector3::new(0.0, -0.02, 0.03),
            ];
            let mut out = Vec::with_capacity(*frames);
            for f in 0..*frames {
                let t = f as f64 / rate_hz * cfg.motion_speed;
                let w = std::f64::consts::TAU;
                let c = centre
                    + yaw
                        * Vector3::new(
                            0.45 * (w * 0.11 * t + ph[0]).sin()
                                + 0.15 * (w * 0.37 * t + ph[1]).sin(),
                            0.35 * (w * 0.07 * t + ph[2]).sin()
                                + 0.12 * (w * 0.29 * t + ph[3]).sin(),
                            0.30 * (w * 0.13 * t + ph[4]).sin()
                                + 0.08 * (w * 0.41 * t + ph[5]).sin(),
                        );
                let hand = Rotation3::from_euler_angles(
                    0.6 * (w * 0.2 * t + ph[6]).sin(),
                    0.4 * (w * 0.17 * t + ph[7]).sin(),
                    0.8 * t,
                );
                out.push(offsets.map(|o| c + hand * o));
            }
            let n = out.len();
            (*rate_hz, out, vec![[true; 4]; n])
        }
        Subject::Recording { recording, markers } => {
            let n = recording.n_frames();
            let filled: Vec<Vec<Vector3<f64>>> = markers
                .iter()
                .map(|&m| {
                    crate::core::gaps::fill_linear(&recording.track(m))
                        .unwrap_or_else(|| vec![Vector3::zeros(); n])
                })
                .collect();
            let origin = (0..4).map(|k| filled[k][0]).sum::<Vector3<f64>>() / 4.0;
            let out = (0..n)
                .map(|f| std::array::from_fn(|k| centre + yaw * (filled[k][f] - origin)))
                .collect();
            let mask = (0..n)
                .map(|f| std::array::from_fn(|k| recording.sample(f, markers[k]).is_some()))
                .collect();
            (recording.rate_hz, out, mask)
        }
    }
}

/// Simulates every acquisition of the dataset.
pub fn simulate(cfg: &SimConfig) -> Vec<SimAcquisition> {
    let mut rng = Rng::new(cfg.seed);
    // Fixed to the room for the whole dataset: the fixed Mocap and its distortion.
    let fixed_camera = Vector3::new(2.0, -2.5, 1.8);
    let distortion = AffineMap::new(
        Matrix3::identity()
            + Matrix3::from_fn(|_, _| rng.range(-cfg.fixed_distortion, cfg.fixed_distortion)),
        Vector3::zeros(),
    );
    // Fixed to the bar: where the plate sits on the chassis and how the mobile Mocap's
    // cameras are aligned to it.
    let r_c_p = Rotation3::from_euler_angles(-std::f64::consts::FRAC_PI_2, 0.0, 0.0).into_inner();
    let t_c_p = AffineMap::new(r_c_p, Vector3::new(0.25, 0.12, -0.2));
    let t_p_c = t_c_p.inverse().unwrap_or_else(AffineMap::identity);
    let alignment = AffineMap::new(
        small_rotation(&mut rng, cfg.mobile_alignment_deg),
        Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize() * cfg.mobile_alignment_m,
    );
    let reported_p_c = alignment.compose(&t_p_c);
    let scale = Matrix3::from_diagonal(&Vector3::new(
        1.0 + cfg.mobile_scale[0],
        1.0 + cfg.mobile_scale[1],
        1.0 + cfg.mobile_scale[2],
    ));
    let s = cfg.plate_side_m;
    let ang = cfg.plate_angle_deg.to_radians();
    let plate_p = [
        Vector3::zeros(),
        Vector3::new(s, 0.0, 0.0),
        Vector3::new(s * ang.cos(), s * ang.sin(), 0.0),
    ];

    (0..cfg.acquisitions)
        .map(|j| {
            let (rate, paths, subject_mask) = subject_paths(cfg, &mut rng);
            let n = paths.len();
            let side = Rotation3::from_axis_angle(
                &Vector3::z_axis(),
                rng.range(-cfg.bar_side_deg, cfg.bar_side_deg).to_radians(),
            )
            .into_inner();
            let standoff = side * Vector3::new(3.0, 0.0, 0.3);
            let wob: Vec<f64> = (0..6)
                .map(|_| rng.range(0.0, std::f64::consts::TAU))
                .collect();
            let mut follow = (0..4).map(|k| paths[0][k]).sum::<Vector3<f64>>() / 4.0;
            let alpha = 1.0 - (-1.0 / (0.6 * rate)).exp(); // 0.6 s follow lag
            let mut masks_m = vec![vec![true; n]; 4];
            let mut masks_f = vec![vec![true; n]; 7];
            for k in 0..4 {
                for f in 0..n {
                    masks_m[k][f] = subject_mask[f][k];
                }
                // A real subject brings its own occlusions; only a synthetic one gets bursts.
                if matches!(cfg.subject, Subject::Synthetic { .. }) {
                    occlude(&mut rng, &mut masks_m[k], cfg.gap_bursts, (2, 12));
                }
                occlude(&mut rng, &mut masks_f[k], cfg.gap_bursts, (2, 12));
            }
            for m in masks_f.iter_mut().skip(4) {
                occlude(&mut rng, m, cfg.gap_bursts.min(1), (1, 4));
            }
            if cfg.occluded_acquisition == Some(j) {
                occlude(&mut rng, &mut masks_f[1], 1, (n / 10, n / 10 + 5));
            }
            let mut mobile = Recording::new(rate, TRACKED.map(String::from).to_vec());
            let mut fixed = Recording::new(
                rate,
                TRACKED
                    .iter()
                    .chain(&FRAME_MARKERS)
                    .map(|s| s.to_string())
                    .collect(),
            );
            let mut truth = Recording::new(rate, TRACKED.map(String::from).to_vec());
            for f in 0..n {
                let t = f as f64 / rate * cfg.motion_speed;
                let centroid = paths[f].iter().sum::<Vector3<f64>>() / 4.0;
                follow += (centroid - follow) * alpha;
                let w = std::f64::consts::TAU;
                let bar = follow
                    + standoff
                    + Vector3::new(
                        0.05 * (w * 0.3 * t + wob[0]).sin(),
                        0.05 * (w * 0.23 * t + wob[1]).sin(),
                        0.04 * (w * 0.19 * t + wob[2]).sin(),
                    );
                let a = cfg.bar_wobble_deg.to_radians();
                let tilt = Rotation3::from_euler_angles(
                    a * (w * 0.21 * t + wob[3]).sin(),
                    a * (w * 0.17 * t + wob[4]).sin(),
                    a * (w * 0.13 * t + wob[5]).sin(),
                )
                .into_inner();
                let t_w_c = AffineMap::new(tilt * look(&(follow - bar)), bar);
                let t_c_w = t_w_c.inverse().unwrap_or_else(AffineMap::identity);
                let t_w_p = t_w_c.compose(&t_c_p);
                let room = |p: &Vector3<f64>, rng: &mut Rng| {
                    noisy(rng, &distortion.apply(p), &fixed_camera, cfg.fixed_noise_m)
                };
                let mut fm = [None; 4];
                let mut ff = [None; 7];
                let mut ft = [None; 4];
                for k in 0..4 {
                    let p = paths[f][k];
                    let p_c = scale * t_c_w.apply(&p);
                    let p_c = noisy(&mut rng, &p_c, &Vector3::zeros(), cfg.mobile_noise_m);
                    let p_m = reported_p_c.apply(&p_c);
                    fm[k] = masks_m[k][f].then_some(Sample {
                        position: p_m,
                        residual: 1e-4,
                    });
                    let p_f = room(&p, &mut rng);
                    ff[k] = masks_f[k][f].then_some(Sample {
                        position: p_f,
                        residual: 1e-4,
                    });
                    ft[k] = Some(Sample {
                        position: p,
                        residual: 0.0,
                    });
                }
                for (i, q) in plate_p.iter().enumerate() {
                    let p_f = room(&t_w_p.apply(q), &mut rng);
                    ff[4 + i] = masks_f[4 + i][f].then_some(Sample {
                        position: p_f,
                        residual: 1e-4,
                    });
                }
                mobile.push_frame(&fm);
                fixed.push_frame(&ff);
                truth.push_frame(&ft);
            }
            SimAcquisition {
                name: format!("trial{j:03}"),
                mobile,
                fixed,
                truth,
            }
        })
        .collect()
}

/// Writes a simulated dataset folder (`dataset.toml`, and mobile, fixed and truth C3D files).
pub fn write_dataset(dir: &Path, cfg: &SimConfig) -> Result<usize, crate::io::OutputError> {
    let acqs = simulate(cfg);
    std::fs::create_dir_all(dir).map_err(|e| crate::io::OutputError::new(dir, e))?;
    let mut raw = RawDataset {
        frame_markers: FRAME_MARKERS.map(String::from).to_vec(),
        tracked: TRACKED.map(String::from).to_vec(),
        plate: Some(RawPlate {
            o: [0.0, 0.0, 0.0],
            a: [cfg.plate_side_m * 1e3, 0.0, 0.0],
            b: [0.0, cfg.plate_side_m * 1e3, 0.0],
        }),
        acquisition: Vec::new(),
    };
    let mut written = Vec::new();
    for a in &acqs {
        let files = [
            ("mobile", &a.mobile),
            ("fixed", &a.fixed),
            ("truth", &a.truth),
        ]
        .map(|(kind, rec)| {
            let file = format!("{}_{kind}.c3d", a.name);
            let path = dir.join(&file);
            written.push(path.clone());
            crate::io::c3d::write_c3d(&path, rec)
                .map(|_| file)
                .map_err(crate::io::OutputError::from)
        });
        let [mobile, fixed, truth] = files;
        raw.acquisition.push(RawAcquisition {
            name: a.name.clone(),
            mobile: mobile?,
            fixed: fixed?,
            truth: Some(truth?),
        });
    }
    write_spec(dir, &raw).map_err(|e| crate::io::OutputError::new(&dir.join("dataset.toml"), e))?;
    // the recordings of acquisitions an earlier, larger run wrote here
    let own = |p: &Path| {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        name.strip_prefix("trial")
            .and_then(|rest| rest.split_once('_'))
            .is_some_and(|(n, kind)| {
                !n.is_empty()
                    && n.bytes().all(|b| b.is_ascii_digit())
                    && ["mobile.c3d", "fixed.c3d", "truth.c3d"].contains(&kind)
            })
    };
    if let Ok(entries) = std::fs::read_dir(dir) {
        let candidates = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| own(p));
        crate::io::remove_stale(candidates, &written);
    }
    Ok(acqs.len())
}
