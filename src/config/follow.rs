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

    /// The ranges `config/follow.toml` states after each key are the ones `validate` checks:
    /// each bound is accepted or refused as written, and just outside it refused (audit M11).
    #[test]
    fn the_documented_ranges_are_the_checked_ones() {
        let text = include_str!("../../config/follow.toml");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.toml");
        let mut checked = 0;
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            let Some((kv, range)) = line.split_once("  # ") else {
                continue;
            };
            let key = kv.split('=').next().unwrap().trim();
            let array = range.starts_with("each ");
            let range = range.trim_start_matches("each ");
            let lo_ok = range.starts_with('[');
            let (lo, hi) = range[1..range.len() - 1].split_once(", ").unwrap();
            let (lo, hi): (f64, f64) = (lo.parse().unwrap(), hi.parse().unwrap());
            let set = |v: f64| {
                let v = if key == "max_rejections" {
                    format!("{}", v as i64)
                } else if v.is_nan() {
                    "nan".to_string()
                } else {
                    format!("{v:?}")
                };
                let v = if array { format!("[{v}, {v}, {v}]") } else { v };
                std::fs::write(&p, format!("{key} = {v}\n")).unwrap();
                load_follow(&p)
            };
            assert!(set(hi).is_ok(), "{key} = {hi}");
            let above = if key == "max_rejections" {
                hi + 1.0
            } else {
                hi * 1.0001 + 1e-9
            };
            let e = set(above).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
            if key != "max_rejections" {
                let e = set(f64::NAN).unwrap_err().to_string();
                assert!(e.contains(&format!("{key} = NaN")), "{e}");
            }
            assert_eq!(set(lo).is_ok(), lo_ok, "{key} = {lo}");
            checked += 1;
        }
        assert!(checked >= 25, "{checked} ranges found");
    }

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
