//! `robcap replay`: the follow controller in closed loop on a simulated rig, or a daemon's
//! session log checked bit for bit.

use std::path::PathBuf;

use clap::ValueEnum;

use super::{CliError, CliResult, UpArg};
use crate::config::follow::load_follow_or_default;
use crate::sim::closed_loop::LoopOptions;
use crate::sim::subject::{load_placed, long_walk, placed, reaching, run as running, Trajectory};

/// A synthetic sprint's speed when `--speed` is not given (m/s).
pub const DEFAULT_SPRINT_SPEED: f64 = 2.5;

/// What the receding-horizon planner predicts (`--oracle-prediction`).
#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum PredictionArg {
    /// On at its mean velocity over the last 0.2 s (an MPC with a constant-velocity model).
    Velocity,
    /// On at its acceleration over the last 0.4 s (the difference of the two halves' mean
    /// velocities) until it reaches max_marker_speed of the follow settings, then at that
    /// speed.
    Acceleration,
    /// Told the subject's true future over the horizon (not causal): what the horizon
    /// alone costs against the oracle, the prediction aside.
    Truth,
}

impl From<PredictionArg> for crate::pipeline::oracle::Prediction {
    fn from(p: PredictionArg) -> Self {
        match p {
            PredictionArg::Velocity => Self::Velocity,
            PredictionArg::Acceleration => Self::Acceleration,
            PredictionArg::Truth => Self::Truth,
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum SyntheticArg {
    Walk,
    Run,
    Reaching,
    /// A sprint at --speed across the bar's view (perpendicular to its depth axis), from the
    /// nominal volume's centre, for the whole --duration.
    SprintAcross,
    /// A sprint at --speed straight at the bar, from 0.5 m beyond the nominal volume's far
    /// face to 0.5 m short of its near face (seen from the start pose), where the subject
    /// stops and stands: a person cannot run through the arm. With --place-at it starts there
    /// and runs as far.
    SprintTowards,
    /// A sprint at --speed straight away from the bar, from the nominal volume's centre, for
    /// the whole --duration.
    SprintAway,
    /// Standing, jumping 0.4 m every 1.5 s.
    Jump,
}

impl SyntheticArg {
    /// Whether `--speed` sets this subject's speed (the sprints).
    pub fn is_sprint(self) -> bool {
        matches!(
            self,
            Self::SprintAcross | Self::SprintTowards | Self::SprintAway
        )
    }

    /// A sprint's speed given with `flag`, refused unless a person could run it.
    pub fn check_speed(flag: &'static str, v: f64) -> Result<(), CliError> {
        if v.is_finite() && (0.1..=12.0).contains(&v) {
            Ok(())
        } else {
            Err(CliError::flag(flag, v, "a sprint of 0.1 to 12 m/s"))
        }
    }

    /// Where the subject's first sample goes in F unless --place-at says: the nominal
    /// volume's centre with the bar at its start pose; for the sprint towards, 0.5 m beyond
    /// the far face on the centre's line, so that it has the volume's depth to run.
    pub fn start(self, rig: &crate::config::rig::Rig) -> [f64; 3] {
        let p = match self {
            Self::SprintTowards => {
                let mut c = rig.mocap.nominal.centre();
                c.z = rig.mocap.nominal.depth_range().1 + 0.5;
                (rig.camera_pose(&rig.start_q) * nalgebra::Point3::from(c)).coords
            }
            _ => rig.start_centre(),
        };
        p.into()
    }

    /// The subject, in F, before placing; sprints are turned by the bar's heading at its
    /// start pose.
    pub fn trajectory(
        self,
        rig: &crate::config::rig::Rig,
        duration_s: f64,
        speed: f64,
        seed: u64,
    ) -> Trajectory {
        use crate::sim::subject::{jumps, sprint, sprint_to_stop};
        let cam = rig.camera_pose(&rig.start_q);
        let z = cam.rotation * nalgebra::Vector3::z();
        let heading = z.y.atan2(z.x);
        let turned = |t: Trajectory, yaw: f64| {
            let r = nalgebra::Isometry3::rotation(nalgebra::Vector3::z() * yaw);
            Trajectory {
                rate_hz: t.rate_hz,
                positions: t.positions.iter().map(|p| p.map(|p| r * p)).collect(),
            }
        };
        match self {
            Self::Walk => long_walk(250.0, duration_s, seed),
            Self::Run => running(250.0, duration_s, seed),
            Self::Reaching => reaching(250.0, duration_s, seed),
            Self::SprintAcross => turned(
                sprint(250.0, duration_s, speed, seed),
                heading + std::f64::consts::FRAC_PI_2,
            ),
            Self::SprintTowards => turned(
                {
                    let (near, far) = rig.mocap.nominal.depth_range();
                    sprint_to_stop(250.0, duration_s, far - near, speed, seed)
                },
                heading + std::f64::consts::PI,
            ),
            Self::SprintAway => turned(sprint(250.0, duration_s, speed, seed), heading),
            Self::Jump => jumps(250.0, duration_s),
        }
    }
}

#[derive(clap::Args, Debug)]
// one subject, named as such when none is given (not as "--trajectory and --marker")
#[command(group(clap::ArgGroup::new("subject").required(true).args(["trajectory", "synthetic", "log"])))]
pub struct Args {
    /// The subject's recording (C3D or CSV).
    #[arg(long, value_name = "FILE", requires = "marker", conflicts_with_all = ["synthetic", "log"])]
    pub trajectory: Option<PathBuf>,
    /// The marker to follow; several (comma-separated) follow their centroid.
    #[arg(
        long,
        value_delimiter = ',',
        requires = "trajectory",
        conflicts_with = "synthetic"
    )]
    pub marker: Vec<String>,
    /// Instead: run a daemon's session log back through the controller and check that it
    /// reproduces the daemon's set-points bit for bit (with the rig of --config; the follow
    /// settings, the subject and the robot are the log's, so the flags that set them for a
    /// simulated replay cannot be given with it).
    #[arg(long, value_name = "LOG", conflicts_with_all = ["synthetic", "marker", "duration", "speed", "follow", "out", "up", "place_at", "yaw_deg", "servo_lag_ms", "seed", "oracle"])]
    pub log: Option<PathBuf>,
    /// A synthetic subject instead of a recording.
    #[arg(long, value_enum)]
    pub synthetic: Option<SyntheticArg>,
    /// Duration of a synthetic subject (s), at most 3600 (a recording lasts as long as it
    /// does).
    #[arg(
        long,
        default_value_t = 30.0,
        allow_negative_numbers = true,
        conflicts_with = "trajectory"
    )]
    pub duration: f64,
    /// Speed of a synthetic sprint (m/s) [default: 2.5]; only the sprints have one.
    #[arg(long, allow_negative_numbers = true, conflicts_with = "trajectory")]
    pub speed: Option<f64>,
    /// Rig file (its cycle_ms is the tick). Default: config/rig.toml (in the working
    /// folder, else robcap's source tree); with --log, the rig the log's header names.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Follow-controller settings (default: the built-in values of config/follow.toml).
    #[arg(long, value_name = "FILE")]
    pub follow: Option<PathBuf>,
    /// Output folder.
    #[arg(long, required_unless_present = "log")]
    pub out: Option<PathBuf>,
    /// The recording's up axis (a synthetic subject is z-up).
    #[arg(long, value_enum, default_value = "z", conflicts_with = "synthetic")]
    pub up: UpArg,
    /// Put the first valid sample here (x,y,z in m, fixed frame) instead of at the centre of
    /// the nominal volume with the bar at its start pose.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "X,Y,Z",
        allow_hyphen_values = true
    )]
    pub place_at: Option<Vec<f64>>,
    /// Turn the recording about the vertical before placing it (deg).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw_deg: f64,
    /// The simulated robot's servo lag (ms).
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub servo_lag_ms: f64,
    /// Seed of the Mocap simulation (and of a synthetic subject).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Also plan the best the arm could do knowing the whole recording (an offline
    /// optimiser within every joint limit and the separation distance) and report it beside
    /// following and standing still (summary.json's `oracle`, same keys), with the
    /// controller's time in the nominal volume as a fraction of the oracle's. Ctrl-C while
    /// it plans abandons it and writes the rest (the summary's `oracle_report` then says
    /// `interrupted`).
    #[arg(long)]
    pub oracle: bool,
    /// With --oracle: the causal oracle instead — the bar held at its start until the
    /// subject has moved more than the smallest dead band from where it was first seen (the
    /// earliest a controller that sees only the past can tell it moves), free and
    /// clairvoyant after that. Its gap to the plain oracle is what moving before the
    /// subject does is worth.
    #[arg(long, requires = "oracle")]
    pub oracle_causal: bool,
    /// With --oracle: a planner that sees only the past instead — at every knot (0.2 s, or
    /// --oracle-knot) it re-plans the next HORIZON_S seconds by the oracle's optimiser,
    /// predicting the subject as --oracle-prediction says (by default on at its mean
    /// velocity over the last 0.2 s), and keeps the first knot's span. The best a
    /// model-predictive controller with that prediction could do (given the true past: no
    /// noise, no latency); its gap to the plain oracle is what knowing where the subject
    /// goes next is worth. Up to 1.5 s of CPU per second of recording at a 2 s horizon.
    #[arg(
        long,
        requires = "oracle",
        conflicts_with = "oracle_causal",
        value_name = "HORIZON_S",
        allow_negative_numbers = true
    )]
    pub oracle_receding: Option<f64>,
    /// With --oracle-receding: what the planner predicts the subject does over its horizon
    /// [default: velocity]. The three split the planner's gap to the oracle into what the
    /// horizon costs (truth) and what a model of the subject costs on top (velocity,
    /// acceleration); summary.json's `oracle_report.prediction` says which.
    #[arg(long, requires = "oracle_receding", value_enum)]
    pub oracle_prediction: Option<PredictionArg>,
    /// With --oracle: the knot spacing of the planned joint spline (s) [default: 0.2], from
    /// 0.02 to 1; the objective is sampled five times per knot. The knot is the time grain
    /// of every plan: the causal oracle's hold ends at a knot, the receding planner
    /// re-plans at each. Finer knots tell a 5 mm onset from a 50 mm one, and cost more CPU
    /// (0.05 s: about six times the default's).
    #[arg(
        long,
        requires = "oracle",
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub oracle_knot: Option<f64>,
}

pub fn run(a: &Args) -> CliResult {
    if let Some(log) = &a.log {
        let rig_path = match &a.config {
            Some(p) => p.clone(),
            None => crate::ipc::session::read_header(log)?.rig,
        };
        let rig = crate::config::rig::load_rig(&rig_path)?;
        let r = crate::ipc::session::replay(log, &rig)?;
        outln!("{}: {} ticks replayed through the controller, every set-point identical bit for bit ({} marker frames)", log.display(), r.ticks, r.marker_frames);
        return Ok(());
    }
    let rig = crate::config::rig::load_rig(
        &a.config
            .clone()
            .unwrap_or_else(|| crate::config::default_file("rig.toml")),
    )?;
    let Some(out_dir) = a.out.clone() else {
        return Err(CliError::flag(
            "--out",
            "(absent)",
            "is required without --log",
        ));
    };
    super::check_out_dir("--out", &out_dir)?;
    let cfg = load_follow_or_default(a.follow.as_deref())?;
    if !(a.servo_lag_ms.is_finite() && (0.0..=10_000.0).contains(&a.servo_lag_ms)) {
        return Err(CliError::flag(
            "--servo-lag-ms",
            a.servo_lag_ms,
            "must be in [0, 10000] ms",
        ));
    }
    if !(a.yaw_deg.is_finite() && a.yaw_deg.abs() <= 360.0) {
        return Err(CliError::flag(
            "--yaw-deg",
            a.yaw_deg,
            "an angle within ±360°",
        ));
    }
    let place_at = match a.place_at.as_deref() {
        None => None,
        Some(&[x, y, z]) if [x, y, z].iter().all(|v| v.is_finite() && v.abs() <= 100.0) => {
            Some([x, y, z])
        }
        Some(v) => {
            return Err(CliError::flag(
                "--place-at",
                format!("{v:?}"),
                "three finite coordinates within 100 m, written X,Y,Z",
            ))
        }
    };
    let (traj, source) = match (&a.trajectory, a.synthetic) {
        (_, Some(kind)) => {
            // a simulated second costs about 200 kB of records: an hour is the bound
            if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
                return Err(CliError::flag(
                    "--duration",
                    a.duration,
                    "must be in (0, 3600] s",
                ));
            }
            if a.duration * 250.0 < 2.0 {
                return Err(CliError::flag(
                    "--duration",
                    a.duration,
                    "is shorter than two samples at 250 Hz",
                ));
            }
            let speed = match a.speed {
                Some(v) if !kind.is_sprint() => {
                    return Err(CliError::flag(
                        "--speed",
                        v,
                        format!("a synthetic {kind:?} has no speed: only the sprints do"),
                    ))
                }
                Some(v) => v,
                None => DEFAULT_SPRINT_SPEED,
            };
            SyntheticArg::check_speed("--speed", speed)?;
            let t = kind.trajectory(&rig, a.duration, speed, a.seed);
            let yaw =
                nalgebra::Isometry3::rotation(nalgebra::Vector3::z() * a.yaw_deg.to_radians());
            let turned = Trajectory {
                rate_hz: t.rate_hz,
                positions: t.positions.iter().map(|p| p.map(|p| yaw * p)).collect(),
            };
            (
                placed(&rig, turned, Some(place_at.unwrap_or(kind.start(&rig))))?,
                format!("synthetic {kind:?}"),
            )
        }
        (Some(path), None) => (
            load_placed(&rig, path, &a.marker, a.up.into(), place_at, a.yaw_deg)?,
            format!("{} marker {}", path.display(), a.marker.join("+")),
        ),
        (None, None) => {
            return Err(CliError::flag(
                "--trajectory",
                "(absent)",
                "give --trajectory FILE --marker LABEL, or --synthetic walk|run|reaching",
            ))
        }
    };
    // checked before anything runs, so a bad knot or horizon costs nothing
    let knot = match a.oracle_knot {
        Some(k) if !(k.is_finite() && (0.02..=1.0).contains(&k)) => {
            return Err(CliError::flag(
                "--oracle-knot",
                k,
                "the knot spacing must be between 0.02 and 1 s",
            ))
        }
        Some(k) => k,
        None => crate::pipeline::oracle::OracleOptions::default().knot_s,
    };
    if let Some(why) = crate::pipeline::oracle::too_many_spans(traj.duration_s(), knot) {
        if a.oracle {
            return Err(CliError::flag("--oracle-knot", knot, why));
        }
    }
    if let Some(h) = a.oracle_receding {
        if !(h.is_finite() && h >= knot && h <= 10.0) {
            return Err(CliError::flag(
                "--oracle-receding",
                h,
                format!("the horizon must be between one knot ({knot} s) and 10 s"),
            ));
        }
    }
    let target = traj.first_present().unwrap_or_default();
    outln!("replaying {source}: {} frames at {} Hz ({:.1} s), first sample placed at ({:.2}, {:.2}, {:.2}) m", traj.positions.len(), traj.rate_hz, traj.duration_s(), target.x, target.y, target.z);
    let opts = LoopOptions {
        servo_lag_s: a.servo_lag_ms * 1e-3,
        mocap_seed: a.seed,
        follow: true,
    };
    let wall = std::time::Instant::now();
    let (mut summary, follow, still) = crate::pipeline::replay::replay(&rig, &cfg, &traj, &opts);
    let elapsed = wall.elapsed().as_secs_f64();
    let mut oracle = None;
    if a.oracle {
        let t = std::time::Instant::now();
        // Ctrl-C abandons the plan, and following's and standing still's results are
        // still written
        crate::ipc::handle_termination();
        let mut o = crate::pipeline::oracle::OracleOptions {
            mocap_seed: a.seed,
            receding_horizon_s: a.oracle_receding,
            prediction: a
                .oracle_prediction
                .map_or(crate::pipeline::oracle::Prediction::Velocity, Into::into),
            stop: Some(crate::ipc::termination_requested),
            knot_s: knot,
            sample_s: knot / crate::pipeline::oracle::SAMPLES_PER_KNOT,
            ..Default::default()
        };
        match a.oracle_receding {
            Some(h) => outln!(
                "receding-horizon planner{}: re-planned every {knot} s over the next {h} s, {} …",
                match o.prediction {
                    crate::pipeline::oracle::Prediction::Truth => "",
                    _ => " (sees only the past)",
                },
                o.prediction.describe()
            ),
            None => outln!("planning the oracle (knows the whole recording) …"),
        }
        if a.oracle_causal {
            let threshold = cfg
                .dead_band_m
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
            match crate::pipeline::oracle::motion_onset(&traj, threshold) {
                Some(t) => {
                    o.hold_until_s = t;
                    outln!(
                        "causal: the subject first moves {:.0} mm from where it was first seen at {t:.3} s; the bar is held until then",
                        threshold * 1e3
                    );
                }
                None => {
                    o.hold_until_s = traj.duration_s();
                    outln!(
                        "causal: the subject never moves {:.0} mm from where it was first seen; the bar is held throughout",
                        threshold * 1e3
                    );
                }
            }
        }
        oracle = crate::pipeline::replay::add_oracle(&mut summary, &rig, &cfg, &traj, &follow, &o);
        if oracle.is_none() {
            outln!(
                "oracle interrupted (Ctrl-C) after {:.1} s: writing following's and standing still's results without it (summary.json's oracle_report says interrupted)",
                t.elapsed().as_secs_f64()
            );
        } else if let Some(r) = &summary.oracle_report {
            outln!(
                "oracle planned in {:.1} s: {} SCP steps from {} ({} knots, {} samples), objective {:.4} → {:.4}",
                t.elapsed().as_secs_f64(),
                r.iterations,
                r.started_from,
                r.knots,
                r.samples,
                r.objective_start,
                r.objective_end
            );
        }
    }
    let path = out_dir.join("summary.json");
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| crate::io::OutputError::new(&path, e))?;
    crate::io::write_output(&path, json.as_bytes())?;
    let ticks = out_dir.join("ticks.csv");
    let text = crate::pipeline::replay::ticks_csv(&follow)
        .map_err(|e| crate::io::OutputError::new(&ticks, e))?;
    crate::io::write_output(&ticks, text.as_bytes())?;
    let mut written = String::from("ticks.csv");
    if let Some(o) = &oracle {
        // the oracle's trajectory in the same columns, to set beside the controller's
        let path = out_dir.join("oracle_ticks.csv");
        let text = crate::pipeline::replay::ticks_csv(o)
            .map_err(|e| crate::io::OutputError::new(&path, e))?;
        crate::io::write_output(&path, text.as_bytes())?;
        written += ", oracle_ticks.csv";
    } else {
        // an oracle planned by an earlier run into this folder is not this run's
        crate::io::remove_stale([out_dir.join("oracle_ticks.csv")], &[]);
    }
    let plots = crate::pipeline::replay::plots(&out_dir, &rig, &follow, &still, oracle.as_ref())?;
    outln!("{}", crate::pipeline::replay::render(&summary, elapsed));
    outln!(
        "wrote {}/summary.json, {written}, {}",
        out_dir.display(),
        plots
            .iter()
            .filter_map(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
