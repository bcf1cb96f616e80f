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
    for (k, p) in f.processes.iter().enumerate() {
        let table = format!("process #{}", k + 1);
        // the name prefixes every line of the process's log and names it in the outcome
        if !super::printable_name(&p.name, 32) {
            return Err(ConfigError::invalid(
                origin,
                table,
                "name",
                format!("{:?}", p.name),
                "1 to 32 printable characters",
            ));
        }
        if f.processes[..k].iter().any(|o| o.name == p.name) {
            return Err(ConfigError::invalid(
                origin,
                table,
                "name",
                &p.name,
                "each name once (it tells the processes' logs apart)",
            ));
        }
        if p.program.is_none() && p.args.is_empty() {
            return Err(ConfigError::invalid(
                origin,
                table,
                "args",
                "[]",
                "names no robcap subcommand (or give `program`)",
            ));
        }
        if p.delay_ms > MAX_DELAY_MS {
            return Err(ConfigError::invalid(
                origin,
                table,
                "delay_ms",
                p.delay_ms,
                format!("at most {MAX_DELAY_MS} (10 minutes)"),
            ));
        }
    }
    Ok(f)
}

/// The longest wait after a process before the next starts (ms).
const MAX_DELAY_MS: u64 = 600_000;

/// Parses launch-file text that came from `origin`.
pub fn parse_launch(text: &str, origin: &Path) -> Result<LaunchFile, ConfigError> {
    check(parse_toml(text, origin)?, origin)
}

/// Reads a launch file.
pub fn load_launch(path: &Path) -> Result<LaunchFile, ConfigError> {
    check(load_toml(path)?, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_files_load_and_mistakes_name_their_process_and_key() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch");
        for f in ["sim.toml", "rsi.toml", "wire.toml"] {
            load_launch(&root.join(f)).unwrap();
        }
        let one = |name: &str, args: &str, delay: &str| {
            format!("[[process]]\nname = {name}\nargs = {args}\ndelay_ms = {delay}\n")
        };
        let ok = one("\"driver\"", "[\"sim-driver\"]", "0");
        for (text, needle) in [
            (one("\"\"", "[\"sim-driver\"]", "0"), "[process #1] name"),
            (
                one("\"a\\nb\"", "[\"sim-driver\"]", "0"),
                "[process #1] name",
            ),
            (
                format!("{ok}{ok}"),
                "[process #2] name = driver: each name once",
            ),
            (one("\"driver\"", "[]", "0"), "[process #1] args"),
            (
                one("\"driver\"", "[\"sim-driver\"]", "600001"),
                "[process #1] delay_ms = 600001",
            ),
        ] {
            let e = parse_launch(&text, Path::new("x.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle) && e.contains("x.toml"), "{text}: {e}");
        }
        let with_program = "[[process]]\nname = \"sh\"\nprogram = \"/bin/true\"\nargs = []\n";
        parse_launch(with_program, Path::new("x.toml")).unwrap();
    }
}
