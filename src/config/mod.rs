//! Every configuration file robcap reads, in one place: the evaluation (`config/evaluate.toml`),
//! the follow controller (`config/follow.toml`), the rig (`config/rig.toml`) with its robot
//! (`config/robots/*.toml` or a URDF) and Mocap (`config/mocap/*.toml`), and launch files
//! (`launch/*.toml`).
//!
//! Each file is read by [`load_toml`] into a raw serde struct (unknown keys refused), then
//! validated into the type the rest of the crate uses: a value of those types has been
//! validated. Every mistake is one [`ConfigError`] that names the file, and for a bad value
//! the table, key and value at fault. Millimetres and degrees end here; the types are SI.

pub mod coda;
pub mod evaluate;
pub mod follow;
pub mod launch;
pub mod mocap;
pub mod rig;
pub mod robot;
pub mod rsi;

use std::fmt::Display;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A configuration file that could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Not TOML, an unknown key, or a value of the wrong type; toml's message gives the
    /// line and column.
    #[error("{}: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    /// A value of the right type that is not allowed.
    #[error("{}: {}{key} = {value}: {what}", path.display(), table_prefix(table))]
    Invalid {
        path: PathBuf,
        /// The TOML table (`evaluate`, `joint A3`, `noise`…), empty for top-level keys.
        table: String,
        key: String,
        value: String,
        what: String,
    },
}

fn table_prefix(table: &str) -> String {
    if table.is_empty() {
        String::new()
    } else {
        format!("[{table}] ")
    }
}

impl ConfigError {
    /// A value at fault in `path`.
    pub fn invalid(
        path: &Path,
        table: impl Into<String>,
        key: impl Into<String>,
        value: impl Display,
        what: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            table: table.into(),
            key: key.into(),
            value: value.to_string(),
            what: what.into(),
        }
    }
}

/// The default of a `--config`-style flag: `config/NAME` in the working folder when there is
/// one (a checkout), else the copy in the source tree robcap was built from — so a command
/// run from another folder still finds the shipped rig. `--help` shows which one it is.
pub fn default_file(name: &str) -> std::path::PathBuf {
    let here = Path::new("config").join(name);
    if here.exists() {
        here
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name)
    }
}

/// A name that labels something in logs and summaries: not blank, at most `max` characters,
/// no control character (a newline would forge a log line).
pub fn printable_name(name: &str, max: usize) -> bool {
    !name.trim().is_empty() && name.chars().count() <= max && !name.chars().any(char::is_control)
}

/// Reads `path` as TOML into `T`.
pub fn load_toml<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    parse_toml(&read_text(path)?, path)
}

fn read_text(path: &Path) -> Result<String, ConfigError> {
    crate::io::read_input_text(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses TOML text that came from `origin` (a file, or an embedded copy of one).
pub fn parse_toml<T: DeserializeOwned>(text: &str, origin: &Path) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Syntax {
        path: origin.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_file_table_key_and_value() {
        let e = ConfigError::invalid(
            Path::new("a/b.toml"),
            "noise",
            "depth_mm",
            -1.0,
            "must be ≥ 0",
        );
        assert_eq!(
            e.to_string(),
            "a/b.toml: [noise] depth_mm = -1: must be ≥ 0"
        );
        let e = ConfigError::invalid(Path::new("f.toml"), "", "gain", "[1, 2]", "three values");
        assert_eq!(e.to_string(), "f.toml: gain = [1, 2]: three values");
    }
}
