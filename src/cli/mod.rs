//! The command line: one module per command, each parsing its flags and calling the library
//! module that does the work. `main` calls [`run`] and turns a [`CliError`] into a message and
//! an exit code. Nothing in the library imports this module.

mod bench;
mod calibrate;
mod coda;
mod command;
mod convert;
mod daemon;
mod demo;
mod evaluate;
mod export;
mod launch;
mod replay;
mod rsi;
mod sim;
mod simulate;
mod tune;
mod volume;

/// The synthetic subjects of `replay --synthetic` (and `tune`): the corpus, for tests that
/// run it without the command.
pub use replay::SyntheticArg;

use clap::{Parser, Subcommand, ValueEnum};

#[derive(Parser, Debug)]
#[command(
    name = "robcap",
    version,
    about = "A motion-capture bar carried by a robot arm: a real-time follow daemon, its simulated rig, and the offline global reconstruction, calibration and evaluation.",
    long_about = "robcap turns a Mocap bar carried by an industrial robot into a mobile capture rig.\n\nOnline: `daemon` steers the robot to keep the subject's wrist marker centred in the bar's capture volume (iceoryx2 shared memory, ticking on the robot's clock; `rsi-driver` connects a KUKA KR C4 over RSI and `coda-bridge` a Codamotion CX1 over CODA RTnet; `sim-driver`, `sim-rsi`, `sim-mocap` and `sim-coda` simulate the robot and the bar; `launch` starts them together; `command` enables or disables following). Offline: `replay` runs the same controller against a recorded subject on a simulated rig; `evaluate` expresses the bar's markers in the fixed frame through the frame markers O, A, B, calibrates against a fixed Mocap and reports the paper's Table I and Fig. 4; `volume`, `calibrate hand-eye` and the simulators model the rig.\n\nRun `robcap demo` for the embedded example (the closed loop over shared memory on a bundled real recording; `--rsi`, `--wire` over the real protocols)."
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
    /// With no options it runs the recommended pipeline and leaves no tuning to the user:
    /// rigid basis on the estimated plate; the plate-pose smoothing window, the calibration
    /// model and its loss chosen by cross-validation over acquisitions against the fixed
    /// Mocap (report.json's model_selection); the calibration fitted on 100 spread frames of
    /// each of a spread of acquisitions; bootstrap intervals of the calibrated error.
    /// `--paper` runs the paper's method exactly.
    Evaluate(evaluate::Args),
    /// Write a synthetic dataset with known truth and the paper's error sources.
    SimulateDataset(simulate::DatasetArgs),
    /// Convert a recording between C3D and CSV (by extension).
    Convert(convert::Args),
    /// The capture volume the robot sweeps with the bar (Monte Carlo over joint space,
    /// counted on voxels): writes OUT/volume.json and top and side views as PNG, and
    /// compares with the paper's 75 → 523 m³ (nominal) and 105 → 1436 m³ (operational).
    Volume(volume::Args),
    /// Closed-loop replay: the follow controller against a simulated rig (robot with servo
    /// lag and limits, the Mocap's sensor model) with the subject moving as recorded, on a
    /// simulated clock. Writes OUT/summary.json (with the bar standing still for
    /// comparison), OUT/ticks.csv and plots. With --log, checks a daemon's session log.
    Replay(replay::Args),
    /// The real-time follow daemon: one controller tick per robot cycle over iceoryx2
    /// shared memory (markers and joint state in, set-points, status and global markers
    /// out). SIGINT/SIGTERM bring the arm to rest before it exits.
    Daemon(daemon::Args),
    /// A simulated robot driver: each robot cycle (the rig's cycle_ms) it publishes its
    /// joint state, waits for the daemon's answer as an RSI robot does, and follows it with
    /// a servo lag within its limits; --summary says how its cycles were answered.
    SimDriver(sim::DriverArgs),
    /// The KUKA RSI driver: answers a KR C4's RSI packets (UDP, each 4 or 12 ms) with the
    /// daemon's set-points, publishing the measured axes as the joint state that clocks the
    /// daemon; holds when no safe set-point came in time (docs/rsi.md).
    RsiDriver(rsi::DriverArgs),
    /// A simulated KR C4 on loopback: sends RSI packets each cycle, applies the replies with
    /// a servo lag within the joint limits, and stops like the real controller after too
    /// many late replies.
    SimRsi(rsi::SimArgs),
    /// The CODA RTnet bridge: the Codamotion CX1's 3D results (UDP from the RTnet server)
    /// as robcap marker frames, exposure times from the device tick (docs/coda.md).
    CodaBridge(coda::BridgeArgs),
    /// A simulated CX1: plays a recording as sim-mocap does, sent as CODA RTnet
    /// 3DRESULT_EXT datagrams to the bridge (byte order, units, drops, duplicates,
    /// reordering on request).
    SimCoda(coda::SimArgs),
    /// A simulated mobile Mocap: plays a recording as the subject and publishes what the
    /// moving bar sees, from the robot state it reads; exits at the end of the recording.
    SimMocap(sim::MocapArgs),
    /// Start the processes of a launch file (TOML), stream their logs, stop them all on
    /// Ctrl-C or when one exits.
    Launch(launch::Args),
    /// Turn a daemon's session log into the global trajectories (C3D or CSV, by extension).
    Export(export::Args),
    /// Send an operator command (enable, disable) to a running daemon and wait for its
    /// acknowledgement; exit 1 if no daemon received it or it did not acknowledge.
    Command(command::Args),
    /// Search the follow controller's tunables on recorded movements: every candidate scored
    /// by the closed-loop replay (the daemon's own controller) over every recording — time in
    /// the nominal volume (of the oracle's with --oracle), centring error, visibility, with
    /// penalties for aggressiveness and oscillation; any limit violation rejects it — by
    /// CMA-ES, seeded, on every core. Writes OUT/best.toml (load it with --follow),
    /// report.json (baseline, best, validation), evaluations.csv and plots. Ctrl-C writes the
    /// best so far.
    Tune(tune::Args),
    /// Benchmarks of the live loop on this PC.
    #[command(subcommand)]
    Bench(bench::Command),
    /// Calibrations that need the robot.
    #[command(subcommand)]
    Calibrate(calibrate::Command),
    /// Write simulated hand-eye samples (a known mount and base, noisy O, A, B) to try
    /// `calibrate hand-eye` with.
    SimulateHandEye(simulate::HandEyeArgs),
    /// The embedded example: the simulated rig as three processes over shared memory
    /// (launch/sim.toml) following the bundled real recording's wrist — or over KUKA RSI
    /// (--rsi) or both real protocols (--wire); prints frames followed, time inside the
    /// nominal volume, centring error, latency and how the robot's cycles were answered, and
    /// writes plots to `--out`.
    Demo(demo::Args),
    /// The offline example: simulate a dataset around the bundled real recording, evaluate
    /// it with the paper's pipeline and robcap's, print Table I and write plots to `--out`.
    DemoEvaluate(demo::Args),
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum LogFormat {
    Human,
    Json,
}

/// The recording's up axis (`--up`).
#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum UpArg {
    Z,
    Y,
}

impl From<UpArg> for crate::sim::subject::UpAxis {
    fn from(u: UpArg) -> Self {
        match u {
            UpArg::Z => Self::Z,
            UpArg::Y => Self::Y,
        }
    }
}

/// Why a command failed. Each edge keeps its own typed error; `main` prints the message.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CliError {
    /// A flag's value that no file would accept either.
    #[error("{flag} {value}: {what}")]
    Flag {
        flag: &'static str,
        value: String,
        what: String,
    },
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Ipc(#[from] crate::ipc::IpcError),
    #[error(transparent)]
    Session(#[from] crate::ipc::session::SessionError),
    #[error(transparent)]
    Launch(#[from] crate::ipc::launch::LaunchError),
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    #[error(transparent)]
    Recording(#[from] crate::io::RecordingFileError),
    #[error(transparent)]
    Subject(#[from] crate::sim::subject::SubjectError),
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
    #[error(transparent)]
    HandEyeSamples(#[from] crate::io::handeye::SamplesError),
    #[error("{}: {what}", path.display())]
    HandEye {
        path: std::path::PathBuf,
        what: String,
    },
    /// Processes of a launch that did not end cleanly.
    #[error("{}", describe_failures(failures))]
    ProcessFailed {
        failures: Vec<(String, crate::ipc::launch::Ending)>,
    },
    #[error("no acquisition was usable; see the rejections above")]
    NothingUsable,
}

fn describe_failures(f: &[(String, crate::ipc::launch::Ending)]) -> String {
    f.iter()
        .map(|(name, end)| format!("{name} failed: {end}"))
        .collect::<Vec<_>>()
        .join("; ")
}

impl CliError {
    pub(crate) fn flag(
        flag: &'static str,
        value: impl std::fmt::Display,
        what: impl Into<String>,
    ) -> Self {
        Self::Flag {
            flag,
            value: value.to_string(),
            what: what.into(),
        }
    }
}

pub type CliResult = Result<(), CliError>;

/// A `--services` prefix: 1 to 100 of `A–Z a–z 0–9 _ . -`. iceoryx2 also takes spaces,
/// slashes and an empty prefix, which make service names a shell or a launch file splits or
/// that no peer is likely to type the same way.
pub(crate) fn services_prefix(s: &str) -> Result<String, String> {
    let ok = |c: char| c.is_ascii_alphanumeric() || "_.-".contains(c);
    if s.is_empty() || s.len() > 100 || !s.chars().all(ok) {
        return Err(format!(
            "{s:?}: a prefix is 1 to 100 letters, digits, '_', '.' or '-' (services are PREFIX/v2/…)"
        ));
    }
    Ok(s.to_string())
}

/// An output folder must be a folder (or not exist yet) where files can be made: said before
/// any work is done, not when an oracle of a minute has been planned. The folder, or the
/// nearest one above it that exists, takes a probe file that is removed at once; nothing is
/// created.
pub(crate) fn check_out_dir(flag: &'static str, dir: &std::path::Path) -> CliResult {
    if dir.exists() && !dir.is_dir() {
        return Err(CliError::flag(
            flag,
            dir.display(),
            "is a file, not a folder for the outputs",
        ));
    }
    check_can_make(flag, dir, dir)?;
    match folder_named_as_output(dir) {
        Some(f) => Err(CliError::flag(
            flag,
            dir.display(),
            format!(
                "holds a folder named as an output file, {}: an output of that name could only fail to be written, at the end of the work; move or remove it",
                f.display()
            ),
        )),
        None => Ok(()),
    }
}

/// `dir` (shown as `shown`) can be made and written: probed with a file, removed at once, in
/// `dir` or the nearest folder above it that exists. Nothing is left behind, not even the
/// folders the outputs will need.
fn check_can_make(flag: &'static str, shown: &std::path::Path, dir: &std::path::Path) -> CliResult {
    let mut existing = dir;
    while !existing.exists() {
        match existing.parent() {
            Some(p) if !p.as_os_str().is_empty() => existing = p,
            _ => {
                existing = std::path::Path::new(".");
                break;
            }
        }
    }
    if !existing.is_dir() {
        return Err(CliError::flag(
            flag,
            shown.display(),
            format!("cannot be made: {} is a file", existing.display()),
        ));
    }
    crate::io::TempFile::new(&existing.join("write-check"))
        .map(drop)
        .map_err(|e| {
            CliError::flag(
                flag,
                shown.display(),
                format!("cannot be written ({}: {e})", existing.display()),
            )
        })
}

/// The kinds of file the commands write into an output folder (and its sub-folders).
const OUTPUT_KINDS: [&str; 9] = [
    "csv", "json", "png", "svg", "md", "toml", "c3d", "txt", "log",
];

/// A folder (or a link to one) in `dir`, down to the depth the commands write at
/// (`demo-evaluate`'s `paper/transformed/*.c3d`), whose name has the extension of a file they
/// write: written last, through a rename, an output of that name would fail only after the
/// work.
fn folder_named_as_output(dir: &std::path::Path) -> Option<std::path::PathBuf> {
    fn find(d: &std::path::Path, depth: u32) -> Option<std::path::PathBuf> {
        let folders = std::fs::read_dir(d).ok()?.flatten().map(|e| e.path());
        for f in folders.filter(|p| p.is_dir()) {
            if crate::io::extension(&f).is_some_and(|e| OUTPUT_KINDS.contains(&e.as_str())) {
                return Some(f);
            }
            if let Some(g) = (depth > 1).then(|| find(&f, depth - 1)).flatten() {
                return Some(g);
            }
        }
        None
    }
    find(dir, 3)
}

/// An output file must be creatable: checked at the start (its folder, or the nearest one
/// above it that exists, probed as for `--out`), not when the work is done.
pub(crate) fn check_out_file(flag: &'static str, path: &std::path::Path) -> CliResult {
    // written through a temporary sibling and a rename, which onto a folder would fail only
    // at exit, after a session
    if path.is_dir() {
        return Err(CliError::flag(
            flag,
            path.display(),
            "is a folder, not a file to write",
        ));
    }
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    check_can_make(flag, path, parent)
}

fn init_logging(verbose: u8, format: LogFormat) {
    // iceoryx2 logs through tracing; its start-up notes ("no config file was loaded") only
    // with -v.
    iceoryx2::prelude::set_log_level(match verbose {
        0 => iceoryx2::prelude::LogLevel::Error,
        1 => iceoryx2::prelude::LogLevel::Info,
        _ => iceoryx2::prelude::LogLevel::Debug,
    });
    let level = match verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    // a RUST_LOG that is set but not a filter is said, not silently replaced by the default
    let (filter, refused) = match tracing_subscriber::EnvFilter::try_from_default_env() {
        Ok(f) => (f, None),
        Err(e) => (
            tracing_subscriber::EnvFilter::new(level),
            std::env::var_os("RUST_LOG")
                .filter(|v| !v.is_empty())
                .map(|v| (v, e)),
        ),
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| crate::console::LossyStderr)
        .with_ansi(
            format == LogFormat::Human && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        )
        .with_target(false);
    let _ = match format {
        LogFormat::Human => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
    if let Some((value, e)) = refused {
        tracing::warn!("RUST_LOG={value:?} is not a log filter ({e}); logging at {level}");
    }
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> CliResult {
    init_logging(cli.verbose, cli.log_format);
    // A file-size limit (ulimit -f) must be a write error naming the file, not a silent
    // death by SIGXFSZ that leaves a temporary file behind (audit M7).
    // SAFETY: setting a signal's disposition to SIG_IGN.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    match cli.command {
        Command::Evaluate(a) => evaluate::run(&a),
        Command::SimulateDataset(a) => simulate::dataset(&a),
        Command::Convert(a) => convert::run(&a),
        Command::Volume(a) => volume::run(&a),
        Command::Replay(a) => replay::run(&a),
        Command::Daemon(a) => daemon::run(&a),
        Command::SimDriver(a) => sim::driver(&a),
        Command::SimMocap(a) => sim::mocap(&a),
        Command::RsiDriver(a) => rsi::driver(&a),
        Command::CodaBridge(a) => coda::bridge(&a),
        Command::SimCoda(a) => coda::sim(&a),
        Command::SimRsi(a) => rsi::sim(&a),
        Command::Launch(a) => launch::run(&a),
        Command::Export(a) => export::run(&a),
        Command::Command(a) => command::run(&a),
        Command::Calibrate(c) => calibrate::run(&c),
        Command::SimulateHandEye(a) => simulate::hand_eye(&a),
        Command::Bench(c) => bench::run(&c),
        Command::Tune(a) => tune::run(&a),
        Command::Demo(a) => demo::live(&a),
        Command::DemoEvaluate(a) => demo::offline(&a),
    }
}
