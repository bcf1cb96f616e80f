//! Launch files (`launch/sim.toml`): the processes `robcap launch` starts, in order.
//!
//! ```toml
//! [[process]]
//! name = "driver"
//! args = ["sim-driver", "--services", "${PREFIX}"]   # robcap subcommand and arguments
//! delay_ms = 200                                      # wait before the next one starts
//! ```
//! `${NAME}` is replaced by `--var NAME=VALUE` (or the environment) when the launch runs.

use std::path::Path;

use serde::Deserialize;

use super::{load_toml, parse_toml, ConfigError};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    #[serde(rename = "process")]
    pub processes: Vec<LaunchProcess>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchProcess {
    pub name: String,
    /// The program; default: this robcap binary.
    pub program: Option<String>,
    pub args: Vec<String>,
    #[serde(default)]
    pub delay_ms: u64,
}

fn check(f: LaunchFile, origin: &Path) -> Result<LaunchFile, ConfigError> {
    if f.processes.is_empty() {
        return Err(ConfigError::invalid(
            origin,
            "",
            "process",
            "[]",
            "names no process",
        ));
    }
    Ok(f)
}

/// Parses launch-file text that came from `origin`.
pub fn parse_launch(text: &str, origin: &Path) -> Result<LaunchFile, ConfigError> {
    check(parse_toml(text, origin)?, origin)
}

/// Reads a launch file.
pub fn load_launch(path: &Path) -> Result<LaunchFile, ConfigError> {
    check(load_toml(path)?, path)
}
