//! `robcap launch FILE`: a rig's processes together.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use super::{CliError, CliResult};
use crate::ipc::launch::LaunchOutcome;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The launch file (see launch/sim.toml).
    pub file: PathBuf,
    /// NAME=VALUE for ${NAME} in the file.
    #[arg(long = "var", value_name = "NAME=VALUE")]
    pub vars: Vec<String>,
}

pub fn run(a: &Args) -> CliResult {
    let f = crate::config::launch::load_launch(&a.file)?;
    let vars = a
        .vars
        .iter()
        .map(|v| {
            v.split_once('=')
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .ok_or_else(|| CliError::flag("--var", format!("{v:?}"), "write NAME=VALUE"))
        })
        .collect::<Result<BTreeMap<_, _>, _>>()?;
    let o = crate::ipc::launch::run(&f, &vars, Duration::from_secs(30))?;
    report(&o)
}

/// Prints every process's exit; fails if the one that ended the launch failed.
pub(super) fn report(o: &LaunchOutcome) -> CliResult {
    for (name, end) in &o.codes {
        outln!("{name}: {end}");
    }
    // every process must end cleanly: one that failed while being stopped, or was killed,
    // fails the launch too (audit M13)
    let failures = o.failures();
    if failures.is_empty() {
        Ok(())
    } else {
        Err(CliError::ProcessFailed { failures })
    }
}
