//! `robcap launch FILE`: starts the processes a launch file (`config::launch`) names, in
//! order, streams their logs with a prefix each, and stops them all (SIGINT, then SIGKILL
//! after a grace period) on Ctrl-C or as soon as one of them exits.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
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

/// How the launch ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LaunchOutcome {
    /// The process whose exit ended the launch (None: Ctrl-C).
    pub first_exit: Option<(String, Option<i32>)>,
    /// Every process's exit code (None: killed by a signal).
    pub codes: Vec<(String, Option<i32>)>,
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

fn signal_all(children: &mut [(String, Child)], sig: libc::c_int) {
    for (_, c) in children.iter_mut() {
        if matches!(c.try_wait(), Ok(None)) {
            // SAFETY: sending a signal to our own child process.
            unsafe { libc::kill(c.id() as libc::pid_t, sig) };
        }
    }
}

/// Runs a launch file; returns when every process has ended.
pub fn run(
    file: &LaunchFile,
    vars: &BTreeMap<String, String>,
    grace: Duration,
) -> Result<LaunchOutcome, LaunchError> {
    // SAFETY: installing a handler that only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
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
        let (args, program) = args.map_err(|what| {
            signal_all(&mut children, libc::SIGKILL);
            LaunchError::Variable {
                process: p.name.clone(),
                what,
            }
        })?;
        let mut child = Command::new(&program)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .stdin(Stdio::null())
            .spawn()
            .map_err(|source| {
                signal_all(&mut children, libc::SIGKILL);
                LaunchError::Spawn {
                    process: p.name.clone(),
                    program: program.clone(),
                    source,
                }
            })?;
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
                    println!("{prefix}{line}");
                }
            });
        }
        tracing::info!(process = %p.name, pid = child.id(), "started {} {}", program, args.join(" "));
        children.push((p.name.clone(), child));
        if p.delay_ms > 0 {
            std::thread::sleep(Duration::from_millis(p.delay_ms));
        }
    }
    let mut first_exit = None;
    loop {
        if INTERRUPTED.load(Ordering::SeqCst) {
            tracing::info!("interrupted: stopping every process");
            break;
        }
        if let Some((name, code)) = children
            .iter_mut()
            .find_map(|(n, c)| c.try_wait().ok().flatten().map(|s| (n.clone(), s.code())))
        {
            tracing::info!(process = %name, code = ?code, "exited: stopping the others");
            first_exit = Some((name, code));
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Stop in reverse start order, each before the next, so that the daemon brings the arm
    // to rest while the driver still runs.
    for k in (0..children.len()).rev() {
        let (name, c) = &mut children[k];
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
    let codes = children
        .iter_mut()
        .map(|(n, c)| (n.clone(), c.wait().ok().and_then(|s| s.code())))
        .collect();
    Ok(LaunchOutcome { first_exit, codes })
}
