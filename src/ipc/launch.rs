//! `robcap launch FILE`: starts the processes a launch file (`config::launch`) names, in
//! order, streams their logs with a prefix each, and stops them all (SIGINT, then SIGKILL
//! after a grace period) on Ctrl-C or as soon as one of them exits.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::launch::LaunchFile;

/// A launch that could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LaunchError {
    #[error("process {process}: {what}")]
    Variable { process: String, what: String },
    #[error("process {process}: cannot start {program}: {source}")]
    Spawn {
        process: String,
        program: String,
        source: std::io::Error,
    },
    #[error("cannot find the robcap binary: {0}")]
    Exe(std::io::Error),
}

/// How one process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    Code(i32),
    Signal(i32),
}

impl Ending {
    fn of(s: std::process::ExitStatus) -> Self {
        use std::os::unix::process::ExitStatusExt;
        match (s.code(), s.signal()) {
            (Some(c), _) => Ending::Code(c),
            (None, Some(sig)) => Ending::Signal(sig),
            (None, None) => Ending::Signal(0),
        }
    }

    /// Exit code 0, or death by the SIGINT the launcher sends to stop a process.
    pub fn is_clean(self) -> bool {
        matches!(self, Ending::Code(0) | Ending::Signal(libc::SIGINT))
    }
}

impl std::fmt::Display for Ending {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Ending::Code(c) => write!(f, "exit code {c}"),
            Ending::Signal(s) => write!(f, "killed by signal {s}"),
        }
    }
}

/// How the launch ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LaunchOutcome {
    /// The process whose exit ended the launch (None: Ctrl-C).
    pub first_exit: Option<(String, Option<i32>)>,
    /// How every process ended.
    pub codes: Vec<(String, Ending)>,
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

fn substitute(s: &str, vars: &BTreeMap<String, String>) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        let j = after
            .find('}')
            .ok_or_else(|| format!("unclosed ${{ in {s:?}"))?;
        let name = &after[..j];
        let value = vars
            .get(name)
            .cloned()
            .or_else(|| std::env::var(name).ok())
            .ok_or_else(|| format!("${{{name}}} is not set (pass --var {name}=VALUE)"))?;
        out.push_str(&value);
        rest = &after[j + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The first of `children` that has exited, with its status (without waiting).
pub fn first_exited(
    children: &mut [(String, Child)],
) -> Option<(String, std::process::ExitStatus)> {
    children
        .iter_mut()
        .find_map(|(n, c)| c.try_wait().ok().flatten().map(|s| (n.clone(), s)))
}

/// Sleeps up to `d`, returning early (true) on Ctrl-C or when a started process has exited.
fn wait_or_event(d: Duration, children: &mut [(String, Child)]) -> bool {
    let until = Instant::now() + d;
    loop {
        if INTERRUPTED.load(Ordering::SeqCst)
            || children
                .iter_mut()
                .any(|(_, c)| !matches!(c.try_wait(), Ok(None)))
        {
            return true;
        }
        if Instant::now() >= until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// If the starting process dies (SIGKILL), the child is told to stop (SIGTERM) rather than
/// being orphaned.
pub(crate) fn stop_with_parent(cmd: &mut Command) {
    // SAFETY: prctl is async-signal-safe and touches only the child's own state.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(cmd, || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
}

/// Stops the running processes in reverse start order, each before the next (SIGINT, then
/// SIGKILL after `grace`), so that the daemon brings the arm to rest while the driver still
/// runs.
pub(crate) fn stop_all(children: &mut [(String, Child)], grace: Duration) {
    for (name, c) in children.iter_mut().rev() {
        if matches!(c.try_wait(), Ok(None)) {
            // SAFETY: sending a signal to our own child process.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGINT) };
            let deadline = Instant::now() + grace;
            while Instant::now() < deadline && matches!(c.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
            if matches!(c.try_wait(), Ok(None)) {
                tracing::warn!(process = %name, "did not stop within {:?}: killed", grace);
                let _ = c.kill();
            }
        }
    }
}

/// Runs a launch file; returns when every process has ended. Ctrl-C (or SIGTERM, SIGHUP)
/// during the start starts nothing more (audit M13); a process that cannot be started stops
/// the ones already running the same graceful way.
pub fn run(
    file: &LaunchFile,
    vars: &BTreeMap<String, String>,
    grace: Duration,
) -> Result<LaunchOutcome, LaunchError> {
    INTERRUPTED.store(false, Ordering::SeqCst);
    // SAFETY: installing a handler that only stores to an atomic.
    unsafe {
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::signal(sig, on_signal as *const () as libc::sighandler_t);
        }
    }
    let exe = std::env::current_exe().map_err(LaunchError::Exe)?;
    let mut children: Vec<(String, Child)> = Vec::new();
    let width = file
        .processes
        .iter()
        .map(|p| p.name.len())
        .max()
        .unwrap_or(0);
    for p in &file.processes {
        if INTERRUPTED.load(Ordering::SeqCst) {
            tracing::info!(process = %p.name, "interrupted during the start: not started");
            break;
        }
        let args = p
            .args
            .iter()
            .map(|a| substitute(a, vars))
            .collect::<Result<Vec<_>, _>>()
            .and_then(|args| {
                let program = match &p.program {
                    Some(prog) => substitute(prog, vars)?,
                    None => exe.display().to_string(),
                };
                Ok((args, program))
            });
        let (args, program) = match args {
            Ok(a) => a,
            Err(what) => {
                stop_all(&mut children, grace);
                return Err(LaunchError::Variable {
                    process: p.name.clone(),
                    what,
                });
            }
        };
        let mut cmd = Command::new(&program);
        cmd.args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .stdin(Stdio::null());
        stop_with_parent(&mut cmd);
        let mut child = match cmd.spawn() {
            Ok(c) => c,
            Err(source) => {
                stop_all(&mut children, grace);
                return Err(LaunchError::Spawn {
                    process: p.name.clone(),
                    program: program.clone(),
                    source,
                });
            }
        };
        for stream in [
            child
                .stdout
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child
                .stderr
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let prefix = format!("[{:<width$}] ", p.name);
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    // a closed stdout must not kill the launcher (and orphan the others)
                    let _ = writeln!(std::io::stdout().lock(), "{prefix}{line}");
                }
            });
        }
        tracing::info!(process = %p.name, pid = child.id(), "started {} {}", program, args.join(" "));
        children.push((p.name.clone(), child));
        if wait_or_event(Duration::from_millis(p.delay_ms), &mut children) {
            break;
        }
    }
    let mut first_exit = None;
    loop {
        if INTERRUPTED.load(Ordering::SeqCst) {
            tracing::info!("interrupted: stopping every process");
            break;
        }
        if let Some((name, code)) = first_exited(&mut children).map(|(n, s)| (n, s.code())) {
            tracing::info!(process = %name, code = ?code, "exited: stopping the others");
            first_exit = Some((name, code));
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    stop_all(&mut children, grace);
    let codes = children
        .iter_mut()
        .map(|(n, c)| {
            let end = c.wait().map_or(Ending::Signal(0), Ending::of);
            (n.clone(), end)
        })
        .collect();
    Ok(LaunchOutcome { first_exit, codes })
}

impl LaunchOutcome {
    /// The processes that did not end cleanly.
    pub fn failures(&self) -> Vec<(String, Ending)> {
        self.codes
            .iter()
            .filter(|(_, c)| !c.is_clean())
            .cloned()
            .collect()
    }
}
