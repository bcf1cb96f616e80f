//! The command line. `main` calls [`run`] and maps its result to an exit code.

use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand, ValueEnum};

use crate::core::calibration::{Model, Robust};
use crate::core::frames::Basis;
use crate::pipeline::evaluate::{EvaluateOptions, PlateSource, Selection};
use crate::sim::dataset::{SimConfig, Subject};

#[derive(Parser, Debug)]
#[command(
    name = "robcap",
    version,
    about = "A motion-capture bar carried by a robot arm: global reconstruction, calibration and evaluation.",
    long_about = "robcap reproduces and improves the RobCap pipeline: it expresses the markers seen by a mobile Mocap (a bar carried by a robot) in the fixed global frame through the frame markers O, A, B, calibrates the result against a fixed Mocap, and reports the paper's Table I and Fig. 4.\n\nRun `robcap demo` for the embedded example."
)]
pub struct Cli {
    /// More log output (-v debug, -vv trace); logs go to stderr. RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Log format on stderr.
    #[arg(long, value_enum, default_value = "human", global = true)]
    pub log_format: LogFormat,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Evaluate a dataset (Table I, Fig. 3/4) and export the global trajectories.
    ///
    /// With no options it runs the recommended pipeline: rigid basis on the estimated plate,
    /// plate poses smoothed (local quadratic) over ±25 frames, similarity calibration from 100 frames spread
    /// over the first acquisition. `--paper` runs the paper's method exactly.
    Evaluate(EvaluateArgs),
    /// Write a synthetic dataset with known truth and the paper's error sources.
    SimulateDataset(SimulateArgs),
    /// Convert a recording between C3D and CSV (by extension).
    Convert {
        /// Input `.c3d` or `.csv`.
        input: PathBuf,
        /// Output `.c3d` or `.csv`.
        output: PathBuf,
    },
    /// The capture volume the robot sweeps with the bar (Monte Carlo over joint space,
    /// counted on voxels): writes OUT/volume.json and top and side views as PNG, and
    /// compares with the paper's 75 → 523 m³ (nominal) and 105 → 1436 m³ (operational).
    Volume(VolumeArgs),
    /// Closed-loop replay: the follow controller against a simulated rig (robot with servo
    /// lag and limits, the Mocap's sensor model) with the subject moving as recorded, on a
    /// simulated clock. Writes OUT/summary.json (with the bar standing still for
    /// comparison), OUT/ticks.csv and plots.
    Replay(ReplayArgs),
    /// The real-time follow daemon: one controller tick per robot cycle over iceoryx2
    /// shared memory (markers and joint state in, set-points, status and global markers
    /// out). SIGINT/SIGTERM bring the arm to rest before it exits.
    Daemon(DaemonArgs),
    /// A simulated robot driver: follows set-points with a servo lag within its limits and
    /// publishes its joint state each cycle.
    SimDriver {
        #[arg(long, default_value = "config/rig.toml")]
        config: PathBuf,
        /// Service-name prefix (processes that talk share it).
        #[arg(long, default_value = "robcap")]
        services: String,
        /// Servo lag (ms).
        #[arg(long, default_value_t = 30.0)]
        servo_lag_ms: f64,
    },
    /// A simulated mobile Mocap: plays a recording as the subject and publishes what the
    /// moving bar sees, from the robot state it reads; exits at the end of the recording.
    SimMocap {
        #[arg(long, default_value = "config/rig.toml")]
        config: PathBuf,
        #[arg(long, default_value = "robcap")]
        services: String,
        #[arg(long)]
        trajectory: PathBuf,
        #[arg(long, value_delimiter = ',')]
        marker: Vec<String>,
        #[arg(long, value_enum, default_value = "z")]
        up: UpArg,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the truth-based summary here at the end.
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Write the true marker in C, frame by frame, here (CSV).
        #[arg(long)]
        truth_csv: Option<PathBuf>,
    },
    /// Start the processes of a launch file (TOML), stream their logs, stop them all on
    /// Ctrl-C or when one exits.
    Launch {
        file: PathBuf,
        /// NAME=VALUE for ${NAME} in the file.
        #[arg(long = "var", value_name = "NAME=VALUE")]
        vars: Vec<String>,
    },
    /// Turn a daemon's session log into the global trajectories (C3D or CSV, by extension).
    Export {
        log: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Send an operator command to a running daemon.
    Command {
        #[arg(value_enum)]
        command: CommandArg,
        #[arg(long, default_value = "robcap")]
        services: String,
    },
    /// Calibrations that need the robot.
    #[command(subcommand)]
    Calibrate(CalibrateCommand),
    /// Write simulated hand-eye samples (a known mount and base, noisy O, A, B) to try
    /// `calibrate hand-eye` with.
    SimulateHandEye {
        /// Rig file: its mount and base are the truth, slightly perturbed.
        #[arg(long, default_value = "config/rig.toml")]
        config: PathBuf,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// Number of robot stops.
        #[arg(long, default_value_t = 30)]
        samples: usize,
        /// Standard deviation of the fixed Mocap's marker coordinates (mm).
        #[arg(long, default_value_t = 0.2)]
        noise_mm: f64,
        /// Random seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// The embedded example: the simulated rig as three processes over shared memory
    /// (launch/sim.toml) following the bundled real recording's wrist; prints frames
    /// followed, time inside the nominal volume, centring error and end-to-end latency, and
    /// writes plots to `--out`.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
    /// The offline example: simulate a dataset around the bundled real recording, evaluate
    /// it with the paper's pipeline and robcap's, print Table I and write plots to `--out`.
    DemoEvaluate {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
}

#[derive(clap::Args, Debug)]
pub struct EvaluateArgs {
    /// Dataset folder (holding dataset.toml).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output folder for report.json, table1.md, transformed/*.c3d and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Start from the paper's pipeline (Algorithm 1, affine C, first NC frames); other
    /// options still override it.
    #[arg(long)]
    pub paper: bool,
    /// An evaluation config (TOML, `[evaluate]` table; see config/evaluate.toml), applied
    /// before the flags below.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// How T_F_M is built from O, A, B.
    #[arg(long, value_enum)]
    pub basis: Option<BasisArg>,
    /// Where the rigid basis takes the plate's shape from.
    #[arg(long, value_enum)]
    pub plate: Option<PlateArg>,
    /// Smooth plate poses with a centred moving average of ±N frames (0 = off).
    #[arg(long)]
    pub smooth: Option<usize>,
    /// Calibration model, or none.
    #[arg(long, value_enum)]
    pub calibration: Option<CalibrationArg>,
    /// Robust fitting: Huber IRLS with threshold K robust standard deviations (e.g. 1.345).
    #[arg(long, value_name = "K")]
    pub huber: Option<f64>,
    /// Name of the acquisition to calibrate with (default: the first that is used).
    #[arg(long, value_name = "NAME")]
    pub calibrate_with: Option<String>,
    /// Number of calibration frames (each gives one point per tracked marker).
    #[arg(long)]
    pub nc: Option<usize>,
    /// Which frames of the calibration acquisition to use.
    #[arg(long, value_enum)]
    pub selection: Option<SelectionArg>,
    /// Detection filter: minimum fraction of frames a needed marker must be present in.
    #[arg(long)]
    pub min_presence: Option<f64>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum LogFormat {
    Human,
    Json,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum BasisArg {
    Paper,
    Orthonormal,
    Rigid,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum PlateArg {
    Estimated,
    Nominal,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum CalibrationArg {
    None,
    Affine,
    Rigid,
    Similarity,
    Bilateral,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum SelectionArg {
    First,
    Spread,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum UpArg {
    Z,
    Y,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum SyntheticArg {
    Walk,
    Run,
    Reaching,
}

#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The subject's recording (C3D or CSV).
    #[arg(long, value_name = "FILE", required_unless_present_any = ["synthetic", "log"], conflicts_with_all = ["synthetic", "log"])]
    pub trajectory: Option<PathBuf>,
    /// The marker to follow; several (comma-separated) follow their centroid.
    #[arg(long, value_delimiter = ',', required_unless_present_any = ["synthetic", "log"])]
    pub marker: Vec<String>,
    /// Instead: run a daemon's session log back through the controller and check that it
    /// reproduces the daemon's set-points bit for bit.
    #[arg(long, value_name = "LOG", conflicts_with = "synthetic")]
    pub log: Option<PathBuf>,
    /// A synthetic subject instead of a recording.
    #[arg(long, value_enum)]
    pub synthetic: Option<SyntheticArg>,
    /// Duration of a synthetic subject (s).
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Rig file.
    #[arg(long, default_value = "config/rig.toml")]
    pub config: PathBuf,
    /// Follow-controller settings (default: the built-in values of config/follow.toml).
    #[arg(long, value_name = "FILE")]
    pub follow: Option<PathBuf>,
    /// Output folder.
    #[arg(long, required_unless_present = "log")]
    pub out: Option<PathBuf>,
    /// The recording's up axis.
    #[arg(long, value_enum, default_value = "z")]
    pub up: UpArg,
    /// Put the first valid sample here (x,y,z in m, fixed frame) instead of at the centre of
    /// the nominal volume with the bar at its start pose.
    #[arg(long, value_delimiter = ',', num_args = 3, value_name = "X,Y,Z")]
    pub place_at: Option<Vec<f64>>,
    /// Turn the recording about the vertical before placing it (deg).
    #[arg(long, default_value_t = 0.0)]
    pub yaw_deg: f64,
    /// The simulated robot's servo lag (ms).
    #[arg(long, default_value_t = 30.0)]
    pub servo_lag_ms: f64,
    /// Seed of the Mocap simulation (and of a synthetic subject).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum CommandArg {
    Enable,
    Disable,
}

#[derive(clap::Args, Debug)]
pub struct DaemonArgs {
    /// Rig file.
    #[arg(long, default_value = "config/rig.toml")]
    pub config: PathBuf,
    /// Follow-controller settings.
    #[arg(long, value_name = "FILE")]
    pub follow: Option<PathBuf>,
    /// Service-name prefix.
    #[arg(long, default_value = "robcap")]
    pub services: String,
    /// Follow from the start instead of waiting for `robcap command enable`.
    #[arg(long)]
    pub enable: bool,
    /// Busy-poll instead of sleeping on a WaitSet (for a dedicated core).
    #[arg(long)]
    pub busy_poll: bool,
    /// Pin the daemon to this CPU.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// Run SCHED_FIFO at this priority (1–99).
    #[arg(long, value_name = "PRIO")]
    pub fifo: Option<i32>,
    /// Lock all memory (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// Write the session summary (JSON) here at exit.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Record the session (every tick's inputs and set-point, the markers in F) to this
    /// file, for `robcap replay --log` and `robcap export`.
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum CalibrateCommand {
    /// Robot-world–hand-eye calibration (Z·A·X = B): the mount T_E_M and the base T_F_B
    /// from robot stops seen by the fixed Mocap. Samples: CSV with
    /// a1_deg..a6_deg,O_x,O_y,O_z,A_x,A_y,A_z,B_x,B_y,B_z (mm in F), one row per stop.
    HandEye {
        /// Samples CSV.
        #[arg(long)]
        samples: PathBuf,
        /// Rig file (for the robot model).
        #[arg(long, default_value = "config/rig.toml")]
        config: PathBuf,
        /// Output TOML with [mount] and [base].
        #[arg(long)]
        out: PathBuf,
        /// Refuse sample sets whose flange rotations span less than this (degrees).
        #[arg(long, default_value_t = 15.0)]
        min_rotation_deg: f64,
    },
}

#[derive(clap::Args, Debug)]
pub struct VolumeArgs {
    /// Rig file (robot, Mocap, mount, base).
    #[arg(long, default_value = "config/rig.toml")]
    pub config: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Keep the bar's up axis within this many degrees of the vertical.
    #[arg(long, default_value_t = 10.0)]
    pub level_deg: f64,
    /// Keep the bar facing the base's +x axis within this many degrees (default: any heading).
    #[arg(long)]
    pub heading_deg: Option<f64>,
    /// Voxel edge (m).
    #[arg(long, default_value_t = 0.25)]
    pub voxel: f64,
    /// Samples per batch; batches go on until one adds less than --tolerance.
    #[arg(long, default_value_t = 4000)]
    pub batch: usize,
    /// Stop after this many samples even if not converged.
    #[arg(long, default_value_t = 64000)]
    pub max_samples: usize,
    /// Relative growth of a batch below which the volume counts as converged.
    #[arg(long, default_value_t = 0.005)]
    pub tolerance: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of acquisitions.
    #[arg(long, default_value_t = 12)]
    pub acquisitions: usize,
    /// Frames per acquisition (synthetic subject).
    #[arg(long, default_value_t = 1000)]
    pub frames: usize,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Use four markers of a real recording as the subject instead of a synthetic path.
    #[arg(long, value_name = "FILE.c3d")]
    pub subject: Option<PathBuf>,
    /// The four marker labels of --subject.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "Daphnee:WRIST,Daphnee:STYLr,Daphnee:STYLu,Daphnee:INDEX"
    )]
    pub markers: Vec<String>,
    /// The plate's true angle AOB (degrees); dataset.toml says 90.
    #[arg(long, default_value_t = 90.3)]
    pub plate_angle: f64,
}

impl EvaluateArgs {
    pub fn options(&self) -> Result<EvaluateOptions, String> {
        let mut o = if self.paper {
            EvaluateOptions::paper()
        } else {
            EvaluateOptions::default()
        };
        if let Some(path) = &self.config {
            o = crate::config::evaluate::load_evaluate(path, o).map_err(|e| e.to_string())?;
        }
        if let Some(b) = self.basis {
            o.basis = match b {
                BasisArg::Paper => Basis::Paper,
                BasisArg::Orthonormal => Basis::Orthonormal,
                BasisArg::Rigid => Basis::Rigid,
            };
        }
        if let Some(p) = self.plate {
            o.plate = match p {
                PlateArg::Estimated => PlateSource::Estimated,
                PlateArg::Nominal => PlateSource::Nominal,
            };
        }
        if let Some(s) = self.smooth {
            o.smooth_frames = s;
        }
        if let Some(c) = self.calibration {
            o.model = match c {
                CalibrationArg::None => None,
                CalibrationArg::Affine => Some(Model::Affine),
                CalibrationArg::Rigid => Some(Model::Rigid),
                CalibrationArg::Similarity => Some(Model::Similarity),
                CalibrationArg::Bilateral => Some(Model::Bilateral),
            };
        }
        if let Some(k) = self.huber {
            if !(k.is_finite() && k > 0.0) {
                return Err(format!(
                    "--huber {k}: the threshold must be a positive number"
                ));
            }
            o.robust = Robust::Huber { k };
        }
        if self.calibrate_with.is_some() {
            o.calibrate_with = self.calibrate_with.clone();
        }
        if let Some(nc) = self.nc {
            if nc == 0 && o.model.is_some() {
                return Err(
                    "--nc 0 calibrates with no points; use --calibration none instead".into(),
                );
            }
            o.nc = nc;
        }
        if let Some(s) = self.selection {
            o.selection = match s {
                SelectionArg::First => Selection::First,
                SelectionArg::Spread => Selection::Spread,
            };
        }
        if let Some(p) = self.min_presence {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "--min-presence {p}: must be a fraction between 0 and 1"
                ));
            }
            o.min_presence = p;
        }
        Ok(o)
    }
}

fn init_logging(verbose: u8, format: LogFormat) {
    let level = match verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(
            format == LogFormat::Human && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        )
        .with_target(false);
    let _ = match format {
        LogFormat::Human => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// Runs a parsed command line; errors are messages for the user.
pub fn run(cli: Cli) -> Result<(), String> {
    init_logging(cli.verbose, cli.log_format);
    match cli.command {
        Command::Evaluate(args) => {
            let opts = args.options()?;
            evaluate_and_print(&args.dataset, &args.out, &opts)
        }
        Command::SimulateDataset(args) => {
            let cfg = sim_config(&args)?;
            let n = crate::sim::dataset::write_dataset(&args.out, &cfg)?;
            println!("wrote {n} acquisitions to {}", args.out.display());
            Ok(())
        }
        Command::Convert { input, output } => {
            let rec = crate::io::read_recording(&input).map_err(|e| e.to_string())?;
            crate::io::write_recording(&output, &rec).map_err(|e| e.to_string())?;
            println!(
                "{} → {}: {} frames × {} markers at {} Hz",
                input.display(),
                output.display(),
                rec.n_frames(),
                rec.n_points(),
                rec.rate_hz
            );
            Ok(())
        }
        Command::Demo { out } => demo_live(&out),
        Command::DemoEvaluate { out } => demo(&out),
        Command::Volume(args) => volume(&args),
        Command::Replay(args) => replay(&args),
        Command::Daemon(a) => {
            let rig = crate::config::rig::load_rig(&a.config).map_err(|e| e.to_string())?;
            let cfg = match &a.follow {
                Some(p) => crate::config::follow::load_follow(p).map_err(|e| e.to_string())?,
                None => crate::control::FollowConfig::default(),
            };
            if let Some(c) = a.cpu {
                let n = std::thread::available_parallelism().map_or(1, |n| n.get());
                if c >= libc::CPU_SETSIZE as usize || c >= n {
                    return Err(format!("--cpu {c}: this machine has CPUs 0 to {}", n - 1));
                }
            }
            if let Some(p) = a.fifo {
                if !(1..=99).contains(&p) {
                    return Err(format!("--fifo {p}: SCHED_FIFO priorities are 1 to 99"));
                }
            }
            tracing::info!(rig = %rig.path.display(), follow = ?a.follow, "configuration loaded: {:?}", cfg);
            let opts = crate::ipc::daemon::DaemonOptions {
                prefix: a.services.clone(),
                busy_poll: a.busy_poll,
                enable: a.enable,
                cpu: a.cpu,
                fifo_priority: a.fifo,
                lock_memory: a.lock_memory,
                summary: a.summary.clone(),
                log: a.log.clone(),
                rig_path: a.config.clone(),
            };
            let s = crate::ipc::daemon::run(&rig, &cfg, &opts)?;
            tracing::info!(
                ticks = s.ticks,
                late = s.late_ticks,
                markers = s.markers_received,
                "session ended"
            );
            Ok(())
        }
        Command::SimDriver {
            config,
            services,
            servo_lag_ms,
        } => {
            let rig = crate::config::rig::load_rig(&config).map_err(|e| e.to_string())?;
            crate::ipc::sim::run_driver(&rig, &services, rig.cycle_s, servo_lag_ms * 1e-3)
        }
        Command::SimMocap {
            config,
            services,
            trajectory,
            marker,
            up,
            seed,
            summary,
            truth_csv,
        } => {
            let rig = crate::config::rig::load_rig(&config).map_err(|e| e.to_string())?;
            let traj = subject(&rig, &trajectory, &marker, up, None, 0.0)?;
            let s = crate::ipc::sim::run_mocap(&rig, &traj, &services, seed, summary, truth_csv)?;
            tracing::info!(
                frames = s.frames,
                in_nominal = s.in_nominal_fraction,
                "recording played"
            );
            Ok(())
        }
        Command::Launch { file, vars } => {
            let f = crate::config::launch::load_launch(&file).map_err(|e| e.to_string())?;
            let vars = parse_vars(&vars)?;
            let o = crate::ipc::launch::run(&f, &vars, std::time::Duration::from_secs(30))?;
            report_launch(&o)
        }
        Command::Command { command, services } => send_command(command, &services),
        Command::Export { log, out } => export_log(&log, &out),
        Command::Calibrate(CalibrateCommand::HandEye {
            samples,
            config,
            out,
            min_rotation_deg,
        }) => {
            let rig = crate::config::rig::load_rig(&config).map_err(|e| e.to_string())?;
            let rows = crate::io::handeye::read_samples(&samples).map_err(|e| e.to_string())?;
            let limits = crate::core::handeye::HandEyeLimits {
                min_rotation_deg,
                ..Default::default()
            };
            let run = crate::pipeline::handeye::run(&rig.chain, &rows, &limits)
                .map_err(|e| format!("{}: {e}", samples.display()))?;
            for (i, why) in &run.skipped {
                tracing::warn!("{}: sample row {} skipped: {why}", samples.display(), i + 1);
            }
            let text = crate::pipeline::handeye::render(&run, &samples.display().to_string());
            crate::io::write_atomically(&out, text.as_bytes())
                .map_err(|e| format!("{}: {e}", out.display()))?;
            print!("{text}");
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::SimulateHandEye {
            config,
            out,
            samples,
            noise_mm,
            seed,
        } => {
            let rig = crate::config::rig::load_rig(&config).map_err(|e| e.to_string())?;
            let sim = crate::sim::handeye::HandEyeSim::around_rig(
                &rig,
                crate::core::units::mm_to_m(noise_mm),
                seed,
            );
            let rows = sim.samples(samples, seed);
            crate::io::write_atomically(&out, crate::io::handeye::encode_samples(&rows).as_bytes())
                .map_err(|e| format!("{}: {e}", out.display()))?;
            let m = crate::config::rig::RawPose::from_isometry(&sim.t_e_m);
            let b = crate::config::rig::RawPose::from_isometry(&sim.t_f_b);
            println!("wrote {samples} samples to {}; the true mount is {:?} mm / {:?} deg, the true base {:?} mm / {:?} deg", out.display(), m.translation_mm, m.rpy_deg, b.translation_mm, b.rpy_deg);
            Ok(())
        }
    }
}

fn sim_config(args: &SimulateArgs) -> Result<SimConfig, String> {
    let subject = match &args.subject {
        None => Subject::Synthetic {
            frames: args.frames,
            rate_hz: 100.0,
        },
        Some(path) => subject_from(path, &args.markers)?,
    };
    if args.acquisitions == 0 {
        return Err("--acquisitions 0: a dataset needs at least one".into());
    }
    Ok(SimConfig {
        acquisitions: args.acquisitions,
        seed: args.seed,
        subject,
        plate_angle_deg: args.plate_angle,
        ..SimConfig::default()
    })
}

fn subject_from(path: &Path, markers: &[String]) -> Result<Subject, String> {
    if markers.len() != 4 {
        return Err(format!(
            "--markers names {} markers; the simulated wrist cluster has four",
            markers.len()
        ));
    }
    let rec = crate::io::read_recording(path).map_err(|e| e.to_string())?;
    let idx = markers
        .iter()
        .map(|m| {
            rec.point_index(m)
                .map_err(|e| format!("{}: {e}", path.display()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Subject::Recording {
        recording: rec,
        markers: idx,
    })
}

fn evaluate_and_print(dataset: &Path, out: &Path, opts: &EvaluateOptions) -> Result<(), String> {
    println!("pipeline: {}", opts.describe());
    let res = crate::pipeline::run_evaluate(dataset, out, opts).map_err(|e| e.to_string())?;
    println!("{}", res.table);
    println!("outputs in {}: {} files (report.json, table1.md, transformed/*.c3d, fig3_overlay.svg, fig4_nc_sweep.svg)", out.display(), res.files.len());
    if res.evaluation.report.acquisitions.used == 0 {
        return Err("no acquisition was usable; see the rejections above".into());
    }
    Ok(())
}

fn parse_vars(vars: &[String]) -> Result<std::collections::BTreeMap<String, String>, String> {
    vars.iter()
        .map(|v| {
            v.split_once('=')
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .ok_or(format!("--var {v:?}: write NAME=VALUE"))
        })
        .collect()
}

fn report_launch(o: &crate::ipc::launch::LaunchOutcome) -> Result<(), String> {
    for (name, code) in &o.codes {
        println!(
            "{name}: {}",
            code.map_or("stopped by a signal".to_string(), |c| format!(
                "exit code {c}"
            ))
        );
    }
    match &o.first_exit {
        Some((name, Some(c))) if *c != 0 => Err(format!("{name} failed with exit code {c}")),
        _ => Ok(()),
    }
}

fn send_command(command: CommandArg, services: &str) -> Result<(), String> {
    use crate::ipc::messages::*;
    let names = ServiceNames::new(services);
    let node = crate::ipc::node("robcap-command")?;
    let p = crate::ipc::publisher::<crate::ipc::messages::Command>(&node, &names.command, 4)?;
    let code = match command {
        CommandArg::Enable => COMMAND_ENABLE,
        CommandArg::Disable => COMMAND_DISABLE,
    };
    // A sequence from the clock: later commands always compare greater.
    p.send_copy(crate::ipc::messages::Command {
        schema: SCHEMA_VERSION,
        command: code,
        sequence: monotonic_ns(),
    })
    .map_err(|e| format!("{}: {e:?}", names.command))?;
    // give the subscriber a moment to connect before the publisher goes away
    std::thread::sleep(std::time::Duration::from_millis(50));
    println!("sent {command:?} to {}", names.command);
    Ok(())
}

/// A subject from a recording, placed as `replay` does.
fn subject(
    rig: &crate::config::rig::Rig,
    path: &Path,
    markers: &[String],
    up: UpArg,
    place_at: Option<&[f64]>,
    yaw_deg: f64,
) -> Result<crate::sim::subject::Trajectory, String> {
    use crate::sim::subject::{from_recording, UpAxis};
    let rec = crate::io::read_recording(path).map_err(|e| e.to_string())?;
    if markers.is_empty() {
        return Err("--marker names no marker".into());
    }
    let labels: Vec<&str> = markers.iter().map(String::as_str).collect();
    let up = match up {
        UpArg::Z => UpAxis::Z,
        UpArg::Y => UpAxis::Y,
    };
    let yaw = nalgebra::Isometry3::rotation(nalgebra::Vector3::z() * yaw_deg.to_radians());
    let raw =
        from_recording(&rec, &labels, up, &yaw).map_err(|e| format!("{}: {e}", path.display()))?;
    place(rig, raw, place_at)
}

fn place(
    rig: &crate::config::rig::Rig,
    raw: crate::sim::subject::Trajectory,
    place_at: Option<&[f64]>,
) -> Result<crate::sim::subject::Trajectory, String> {
    let target = match place_at {
        Some(v) => nalgebra::Vector3::new(v[0], v[1], v[2]),
        None => rig.start_centre(),
    };
    raw.placed_first_at(&target)
        .ok_or_else(|| "the marker is never present in the recording".to_string())
}

fn replay_log(log: &Path, rig_path: &Path) -> Result<(), String> {
    use crate::ipc::session::{read, Record};
    let (header, records) = read(log)?;
    let rig = crate::config::rig::load_rig(rig_path).map_err(|e| e.to_string())?;
    if rig.cycle_s != header.cycle_s {
        return Err(format!(
            "{}: the session ran at a {} ms robot cycle, {} says {} ms",
            log.display(),
            header.cycle_s * 1e3,
            rig_path.display(),
            rig.cycle_s * 1e3
        ));
    }
    let mut ctl = rig.controller(header.follow.clone());
    let (mut ticks, mut markers) = (0usize, 0usize);
    let mut samples = Vec::with_capacity(crate::ipc::messages::MAX_MARKERS);
    for r in &records {
        match r {
            Record::Tick(t) => {
                samples.clear();
                samples.extend(t.markers());
                let rep = ctl.step(&crate::control::TickInputs {
                    now: t.now_s,
                    markers: &samples,
                    robot: t.robot,
                    enable: t.enable,
                });
                if rep.setpoint != t.setpoint {
                    return Err(format!(
                        "{}: tick {} (t = {:.6} s) differs: logged {:?}, replayed {:?}",
                        log.display(),
                        ticks + 1,
                        t.now_s,
                        t.setpoint,
                        rep.setpoint
                    ));
                }
                ticks += 1;
            }
            Record::Markers(_) => markers += 1,
        }
    }
    println!("{}: {ticks} ticks replayed through the controller, every set-point identical bit for bit ({markers} marker frames)", log.display());
    Ok(())
}

fn export_log(log: &Path, out: &Path) -> Result<(), String> {
    use crate::ipc::session::{read, Record};
    let (header, records) = read(log)?;
    let count = records
        .iter()
        .filter_map(|r| {
            if let Record::Markers(m) = r {
                Some(m.count)
            } else {
                None
            }
        })
        .max()
        .unwrap_or(0);
    if count == 0 {
        return Err(format!("{}: the log holds no marker frame", log.display()));
    }
    let labels: Vec<String> = (0..count).map(|k| format!("M{k}")).collect();
    let mut rec = crate::core::recording::Recording::new(header.rate_hz, labels);
    let mut frame = vec![None; count];
    for r in &records {
        if let Record::Markers(m) = r {
            for (k, slot) in frame.iter_mut().enumerate() {
                *slot = (k < m.count && m.valid[k] == 1).then(|| crate::core::recording::Sample {
                    position: nalgebra::Vector3::from(m.positions_m[k]),
                    residual: 0.0,
                });
            }
            rec.push_frame(&frame);
        }
    }
    crate::io::write_recording(out, &rec).map_err(|e| e.to_string())?;
    println!(
        "{} → {}: {} frames × {} markers in the global frame F at {} Hz",
        log.display(),
        out.display(),
        rec.n_frames(),
        count,
        header.rate_hz
    );
    Ok(())
}

fn replay(args: &ReplayArgs) -> Result<(), String> {
    use crate::sim::subject::{long_walk, reaching, run};
    if let Some(log) = &args.log {
        return replay_log(log, &args.config);
    }
    let out_dir = args.out.clone().ok_or("--out is required")?;
    let rig = crate::config::rig::load_rig(&args.config).map_err(|e| e.to_string())?;
    let cfg = match &args.follow {
        Some(p) => crate::config::follow::load_follow(p).map_err(|e| e.to_string())?,
        None => crate::control::FollowConfig::default(),
    };
    if !(args.servo_lag_ms.is_finite() && args.servo_lag_ms >= 0.0) {
        return Err(format!("--servo-lag-ms {}: must be ≥ 0", args.servo_lag_ms));
    }
    let place_at = args.place_at.as_deref();
    let (traj, source) = match (&args.trajectory, args.synthetic) {
        (_, Some(kind)) => {
            if !(args.duration.is_finite() && args.duration > 0.0) {
                return Err(format!("--duration {}: must be positive", args.duration));
            }
            let t = match kind {
                SyntheticArg::Walk => long_walk(250.0, args.duration, args.seed),
                SyntheticArg::Run => run(250.0, args.duration, args.seed),
                SyntheticArg::Reaching => reaching(250.0, args.duration, args.seed),
            };
            let yaw =
                nalgebra::Isometry3::rotation(nalgebra::Vector3::z() * args.yaw_deg.to_radians());
            let turned = crate::sim::subject::Trajectory {
                rate_hz: t.rate_hz,
                positions: t.positions.iter().map(|p| p.map(|p| yaw * p)).collect(),
            };
            (
                place(&rig, turned, place_at)?,
                format!("synthetic {kind:?}"),
            )
        }
        (Some(path), None) => (
            subject(&rig, path, &args.marker, args.up, place_at, args.yaw_deg)?,
            format!("{} marker {}", path.display(), args.marker.join("+")),
        ),
        (None, None) => {
            return Err(
                "give --trajectory FILE --marker LABEL, or --synthetic walk|run|reaching".into(),
            )
        }
    };
    let target = traj.first_present().unwrap_or_default();
    println!("replaying {source}: {} frames at {} Hz ({:.1} s), first sample placed at ({:.2}, {:.2}, {:.2}) m", traj.positions.len(), traj.rate_hz, traj.duration_s(), target.x, target.y, target.z);
    let opts = crate::sim::closed_loop::LoopOptions {
        servo_lag_s: args.servo_lag_ms * 1e-3,
        mocap_seed: args.seed,
        follow: true,
    };
    let wall = std::time::Instant::now();
    let (summary, follow, still) = crate::pipeline::replay::replay(&rig, &cfg, &traj, &opts);
    let elapsed = wall.elapsed().as_secs_f64();
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    let wr = |name: &str, bytes: &[u8]| -> Result<PathBuf, String> {
        let p = out_dir.join(name);
        crate::io::write_atomically(&p, bytes).map_err(|e| format!("{}: {e}", p.display()))?;
        Ok(p)
    };
    wr("summary.json", json.as_bytes())?;
    wr(
        "ticks.csv",
        crate::pipeline::replay::ticks_csv(&follow).as_bytes(),
    )?;
    let plots = crate::pipeline::replay::plots(&out_dir, &rig, &follow, &still)?;
    let f = &summary.follow;
    let s = &summary.standing_still;
    println!("                         following   standing still");
    println!(
        "inside nominal volume    {:>8.1} %   {:>8.1} %",
        100.0 * f.in_nominal_fraction,
        100.0 * s.in_nominal_fraction
    );
    println!(
        "inside operational       {:>8.1} %   {:>8.1} %",
        100.0 * f.in_operational_fraction,
        100.0 * s.in_operational_fraction
    );
    println!(
        "marker visible           {:>8.1} %   {:>8.1} %",
        100.0 * f.visible_fraction,
        100.0 * s.visible_fraction
    );
    println!(
        "centring error mean      {:>8.0} mm  {:>8.0} mm",
        f.centring_error_mm.mean, s.centring_error_mm.mean
    );
    println!(
        "centring error p95 / max {:>5.0} / {:<5.0} mm {:>5.0} / {:<5.0} mm",
        f.centring_error_mm.p95,
        f.centring_error_mm.max,
        s.centring_error_mm.p95,
        s.centring_error_mm.max
    );
    println!("limits: {} violations; peak speed {:.2}, acceleration {:.2}, jerk {:.2} of the limits; closest joint {:.1}° from a limit; closest approach {:.2} m", f.limit_violations, f.max_joint_speed_ratio, f.max_joint_accel_ratio, f.max_joint_jerk_ratio, f.min_joint_limit_margin_deg, f.min_separation_m);
    println!(
        "states: {}",
        f.states
            .iter()
            .filter(|(_, v)| **v > 0.0)
            .map(|(k, v)| format!("{k} {v:.2} s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "QP: {} ticks unconstrained (solver skipped), {} solved, {} fell back",
        f.qp_unconstrained, f.qp_solved, f.qp_fallback
    );
    println!(
        "simulated {:.1} s in {:.2} s of CPU ({:.0}× real time)",
        f.duration_s,
        elapsed,
        f.duration_s / elapsed.max(1e-9)
    );
    println!(
        "wrote {}/summary.json, ticks.csv, {}",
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

fn volume(args: &VolumeArgs) -> Result<(), String> {
    use crate::pipeline::volume::{analyse, write_views, VolumeOptions};
    let rig = crate::config::rig::load_rig(&args.config).map_err(|e| e.to_string())?;
    if !(args.voxel.is_finite() && args.voxel >= 0.02) {
        return Err(format!("--voxel {}: use at least 0.02 m", args.voxel));
    }
    if !(0.0..=90.0).contains(&args.level_deg) {
        return Err(format!(
            "--level-deg {}: an angle between 0 and 90",
            args.level_deg
        ));
    }
    if args.batch < 2 {
        return Err("--batch must be at least 2".into());
    }
    let opts = VolumeOptions {
        level_deg: args.level_deg,
        voxel_m: args.voxel,
        batch: args.batch,
        max_samples: args.max_samples.max(args.batch),
        tolerance: args.tolerance,
        seed: args.seed,
        heading_deg: args.heading_deg,
        ..VolumeOptions::default()
    };
    println!("rig {}: {} with {} (nominal {:.0} m³, operational {:.0} m³); bar level within ±{}°, voxel {} m", rig.path.display(), rig.chain.name, rig.mocap.name, rig.mocap.nominal.volume_m3(), rig.mocap.operational.volume_m3(), opts.level_deg, opts.voxel_m);
    let res = analyse(&rig, &opts, |c| {
        eprintln!(
            "  {:>6} samples ({:>5} kept): nominal {:>7.1} m³, operational {:>7.1} m³",
            c.samples, c.accepted, c.nominal_m3, c.operational_m3
        )
    });
    let r = &res.report;
    let json = serde_json::to_string_pretty(r).map_err(|e| e.to_string())?;
    let path = args.out.join("volume.json");
    crate::io::write_atomically(&path, json.as_bytes())
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let views = write_views(&res, &rig, &args.out)?;
    println!(
        "{}",
        if r.converged {
            format!(
                "converged after {} samples ({} kept)",
                r.samples, r.accepted_samples
            )
        } else {
            format!(
                "NOT converged after {} samples ({} kept): raise --max-samples",
                r.samples, r.accepted_samples
            )
        }
    );
    println!("                     fixed bar    swept     paper (fixed → swept)");
    println!(
        "nominal volume     {:>8.1} m³ {:>7.1} m³   75 → 523 m³",
        r.fixed_nominal_m3, r.swept_nominal_m3
    );
    println!(
        "operational volume {:>8.1} m³ {:>7.1} m³  105 → 1436 m³",
        r.fixed_operational_m3, r.swept_operational_m3
    );
    println!(
        "(voxel error: the fixed volumes count {:.1} and {:.1} m³ on this grid)",
        r.fixed_nominal_voxelised_m3, r.fixed_operational_voxelised_m3
    );
    println!("The paper does not say how its swept volumes were computed. Sweeping every reachable, level bar pose in every direction gives far more; 523 / 1436 m³ fit a bar that keeps facing one motion area (try --heading-deg) over the part of the reach the lab used.");
    println!(
        "wrote {} and {}",
        path.display(),
        views
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

fn demo_live(out: &Path) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let recording = out.join("Vicon.c3d");
    crate::io::write_atomically(&recording, BUNDLED)
        .map_err(|e| format!("{}: {e}", recording.display()))?;
    let config = if Path::new("config/rig.toml").exists() {
        PathBuf::from("config")
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config")
    };
    let rig = crate::config::rig::load_rig(&config.join("rig.toml")).map_err(|e| e.to_string())?;
    for f in [
        "daemon_summary.json",
        "mocap_summary.json",
        "mocap_truth.csv",
    ] {
        let _ = std::fs::remove_file(out.join(f));
    }
    let launch = crate::config::launch::parse_launch(
        include_str!("../launch/sim.toml"),
        Path::new("launch/sim.toml (embedded)"),
    )
    .map_err(|e| e.to_string())?;
    let mut vars = std::collections::BTreeMap::new();
    vars.insert("CONFIG".to_string(), config.display().to_string());
    vars.insert(
        "PREFIX".to_string(),
        format!("robcap-demo-{}", std::process::id()),
    );
    vars.insert("RECORDING".to_string(), recording.display().to_string());
    vars.insert("MARKER".to_string(), "Daphnee:WRIST".to_string());
    vars.insert("OUT".to_string(), out.display().to_string());
    println!("demo: {} following the wrist of the bundled real recording (Vicon.c3d, 5.8 s) — driver, daemon and Mocap as three processes over shared memory", rig.chain.name);
    let outcome = crate::ipc::launch::run(&launch, &vars, std::time::Duration::from_secs(30))?;
    report_launch(&outcome)?;
    let read = |name: &str| -> Result<serde_json::Value, String> {
        let p = out.join(name);
        let t = std::fs::read_to_string(&p).map_err(|e| {
            format!(
                "{}: {e} (did a process fail? see its log above)",
                p.display()
            )
        })?;
        serde_json::from_str(&t).map_err(|e| format!("{}: {e}", p.display()))
    };
    let (d, m) = (read("daemon_summary.json")?, read("mocap_summary.json")?);
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    println!("\n== robcap demo: the closed loop over shared memory ==");
    println!("frames played by the Mocap        {}", m["frames"]);
    println!(
        "frames received by the daemon     {}",
        d["markers_received"]
    );
    println!(
        "following                         {:.2} s of {:.2} s",
        f(&d["states_s"]["following"]),
        f(&d["duration_s"])
    );
    println!(
        "marker inside the nominal volume  {:.1} % of frames (true position)",
        100.0 * f(&m["in_nominal_fraction"])
    );
    println!(
        "marker visible to the bar         {:.1} %",
        100.0 * f(&m["visible_fraction"])
    );
    println!(
        "centring error (true)             p50 {:.0} mm, p99 {:.0} mm, max {:.0} mm",
        f(&m["centring_error_mm"]["p50"]),
        f(&m["centring_error_mm"]["p99"]),
        f(&m["centring_error_mm"]["max"])
    );
    println!("end-to-end latency                p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (exposure → set-point published; 10 ms of it is the simulated Mocap's)", f(&d["end_to_end_latency_ms"]["p50"]), f(&d["end_to_end_latency_ms"]["p99"]), f(&d["end_to_end_latency_ms"]["max"]));
    println!(
        "tick computation                  p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} late ticks",
        f(&d["tick_compute_us"]["p50"]),
        f(&d["tick_compute_us"]["p99"]),
        f(&d["tick_compute_us"]["max"]),
        d["late_ticks"]
    );
    let plot = demo_plot(out, &rig)?;
    println!(
        "wrote {}, {}, {} and {}",
        out.join("daemon_summary.json").display(),
        out.join("mocap_summary.json").display(),
        out.join("mocap_truth.csv").display(),
        plot.display()
    );
    Ok(())
}

/// The marker's true path in the camera frame against the nominal volume, from the Mocap's CSV.
fn demo_plot(out: &Path, rig: &crate::config::rig::Rig) -> Result<PathBuf, String> {
    use plotters::prelude::*;
    crate::pipeline::plots::register_font();
    let csv = std::fs::read_to_string(out.join("mocap_truth.csv")).map_err(|e| e.to_string())?;
    let pts: Vec<(f64, f64, f64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let c: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (c.len() >= 4).then(|| (c[0], c[1], c[3]))
        })
        .collect();
    let path = out.join("demo_marker_path.png");
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    let root = BitMapBackend::new(&path, (1200, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let (left, right) = root.split_horizontally(600);
    let mut top = ChartBuilder::on(&left)
        .caption(
            "Marker in the moving camera frame (top view)",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(-4.0f64..4.0, 0.0f64..9.0)
        .map_err(e)?;
    top.configure_mesh()
        .x_desc("x along the bar (m)")
        .y_desc("depth (m)")
        .draw()
        .map_err(e)?;
    let c = rig.mocap.nominal.corners();
    let lo = c.iter().fold((f64::INFINITY, f64::INFINITY), |a, p| {
        (a.0.min(p.x), a.1.min(p.z))
    });
    let hi = c
        .iter()
        .fold((f64::NEG_INFINITY, f64::NEG_INFINITY), |a, p| {
            (a.0.max(p.x), a.1.max(p.z))
        });
    top.draw_series(std::iter::once(Rectangle::new(
        [lo, hi],
        RGBColor(40, 70, 160).stroke_width(2),
    )))
    .map_err(e)?;
    top.draw_series(LineSeries::new(
        pts.iter().map(|p| (p.1, p.2)),
        RGBColor(0, 140, 0),
    ))
    .map_err(e)?;
    let centre = rig.mocap.nominal.centre();
    let t_max = pts.last().map_or(1.0, |p| p.0).max(0.1);
    let csv_rows: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let c: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (c.len() >= 4).then(|| {
                (
                    c[0],
                    ((c[1] - centre.x).powi(2)
                        + (c[2] - centre.y).powi(2)
                        + (c[3] - centre.z).powi(2))
                    .sqrt()
                        * 1e3,
                )
            })
        })
        .collect();
    let y_max = csv_rows.iter().map(|p| p.1).fold(100.0, f64::max) * 1.1;
    let mut err = ChartBuilder::on(&right)
        .caption(
            "Distance from the nominal volume's centre",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..t_max, 0.0..y_max)
        .map_err(e)?;
    err.configure_mesh()
        .x_desc("time (s)")
        .y_desc("mm")
        .draw()
        .map_err(e)?;
    err.draw_series(LineSeries::new(csv_rows, RGBColor(0, 140, 0)))
        .map_err(e)?;
    root.present().map_err(e)?;
    drop(err);
    drop(top);
    drop(left);
    drop(right);
    drop(root);
    Ok(path)
}

/// The bundled real recording (Vicon.c3d, Apache-2.0, see data/README.md).
const BUNDLED: &[u8] = include_bytes!("../data/Vicon.c3d");

fn demo(out: &Path) -> Result<(), String> {
    let (rec, _) =
        crate::io::c3d::parse_c3d(BUNDLED).map_err(|e| format!("bundled Vicon.c3d: {e}"))?;
    let markers = [
        "Daphnee:WRIST",
        "Daphnee:STYLr",
        "Daphnee:STYLu",
        "Daphnee:INDEX",
    ];
    let idx = markers
        .iter()
        .map(|m| rec.point_index(m).map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let cfg = SimConfig {
        subject: Subject::Recording {
            recording: rec,
            markers: idx,
        },
        ..SimConfig::default()
    };
    let dataset = out.join("dataset");
    println!("simulating {} acquisitions of a RobCap rig following the bundled real wrist recording (Vicon.c3d) …", cfg.acquisitions);
    crate::sim::dataset::write_dataset(&dataset, &cfg)?;
    println!("\n== the paper's pipeline ==");
    evaluate_and_print(&dataset, &out.join("paper"), &EvaluateOptions::paper())?;
    println!("\n== robcap's recommended pipeline ==");
    evaluate_and_print(
        &dataset,
        &out.join("recommended"),
        &EvaluateOptions::default(),
    )
}
