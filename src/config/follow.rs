//! `config/follow.toml`: the follow controller's tunables (see the shipped file for each
//! key's meaning), validated into a [`FollowConfig`].

use std::path::Path;

use super::{parse_toml, ConfigError};
use crate::control::{FollowConfig, FollowSettings};

/// Reads and validates a follow-controller file.
pub fn load_follow(path: &Path) -> Result<FollowConfig, ConfigError> {
    let text = super::read_text(path)?;
    let table: toml::Table = parse_toml(&text, path)?;
    if let Some(v) = table.get("cycle_s") {
        return Err(ConfigError::invalid(
            path,
            "",
            "cycle_s",
            v,
            "the robot's interpolation cycle is a property of the rig: set cycle_ms in rig.toml",
        ));
    }
    let settings: FollowSettings = parse_toml(&text, path)?;
    settings
        .validate()
        .map_err(|e| ConfigError::invalid(path, "", e.key, e.value, e.what))
}

/// The shipped file when given, else the built-in defaults (the same values).
pub fn load_follow_or_default(path: Option<&Path>) -> Result<FollowConfig, ConfigError> {
    path.map_or_else(|| Ok(FollowConfig::default()), load_follow)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_cycle_in_the_follow_file_says_where_it_lives() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.toml");
        std::fs::write(&p, "cycle_s = 0.012\n").unwrap();
        let e = load_follow(&p).unwrap_err().to_string();
        assert!(e.contains("cycle_s") && e.contains("rig.toml"), "{e}");
        std::fs::write(&p, "velocity_scale = 1.5\n").unwrap();
        let e = load_follow(&p).unwrap_err().to_string();
        assert!(e.contains("velocity_scale = 1.5"), "{e}");
    }
}
