//! The RSI driver's file (`config/rsi.toml`): addresses, the reply's type and deadline, the
//! correction mode and the AXISCORR window, the joint signs.

use std::net::{IpAddr, SocketAddr};
use std::path::Path;

use serde::Deserialize;

use super::{load_toml, ConfigError};

/// How the reply's AK is formed (the RSI AXISCORR object's mode must match).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Correction {
    /// AK = commanded − start angles (of the first packet).
    Absolute,
    /// AK = this cycle's change of the commanded angles.
    Relative,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    listen: String,
    controller: String,
    sen_type: String,
    correction: Correction,
    reply_deadline_ms: f64,
    #[serde(deserialize_with = "crate::core::exact::array")]
    ak_limit_deg: [f64; 6],
    #[serde(deserialize_with = "crate::core::exact::array")]
    signs: [i8; 6],
}

/// The validated RSI settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RsiConfig {
    pub listen: SocketAddr,
    pub controller: IpAddr,
    pub sen_type: String,
    pub correction: Correction,
    pub reply_deadline_s: f64,
    pub ak_limit_deg: [f64; 6],
    pub signs: [f64; 6],
}

/// Reads and checks `config/rsi.toml`, naming the key at fault.
pub fn load_rsi(path: &Path) -> Result<RsiConfig, ConfigError> {
    let f: File = load_toml(path)?;
    let bad = |key: &str, value: &dyn std::fmt::Display, what: &str| {
        ConfigError::invalid(path, "", key, value, what)
    };
    let listen: SocketAddr = f.listen.parse().map_err(|_| {
        bad(
            "listen",
            &f.listen,
            "an IP address and port, such as \"127.0.0.1:49152\"",
        )
    })?;
    let controller: IpAddr = f.controller.parse().map_err(|_| {
        bad(
            "controller",
            &f.controller,
            "an IP address, such as \"192.168.1.1\"",
        )
    })?;
    let type_ok = !f.sen_type.is_empty()
        && f.sen_type.len() <= 64
        && f.sen_type
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !type_ok {
        return Err(bad(
            "sen_type",
            &f.sen_type,
            "1 to 64 letters, digits or underscores (it goes into the reply's XML)",
        ));
    }
    if !(f.reply_deadline_ms.is_finite() && (0.1..=3.0).contains(&f.reply_deadline_ms)) {
        return Err(bad(
            "reply_deadline_ms",
            &f.reply_deadline_ms,
            "between 0.1 and 3 ms (inside the 4 ms cycle)",
        ));
    }
    if !f
        .ak_limit_deg
        .iter()
        .all(|v| v.is_finite() && *v > 0.0 && *v <= 360.0)
    {
        return Err(bad(
            "ak_limit_deg",
            &format!("{:?}", f.ak_limit_deg),
            "six angles above 0 and at most 360°",
        ));
    }
    if !f.signs.iter().all(|s| *s == 1 || *s == -1) {
        return Err(bad(
            "signs",
            &format!("{:?}", f.signs),
            "six values, each 1 or -1",
        ));
    }
    Ok(RsiConfig {
        listen,
        controller,
        sen_type: f.sen_type,
        correction: f.correction,
        reply_deadline_s: f.reply_deadline_ms * 1e-3,
        ak_limit_deg: f.ak_limit_deg,
        signs: f.signs.map(f64::from),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_loads_and_mistakes_name_their_key() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rsi.toml");
        let c = load_rsi(&shipped).unwrap();
        assert_eq!(c.correction, Correction::Absolute);
        assert_eq!(c.reply_deadline_s, 0.001);
        let text = std::fs::read_to_string(&shipped).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rsi.toml");
        for (from, to, key) in [
            ("\"127.0.0.1:49152\"", "\"localhost\"", "listen"),
            (
                "controller = \"127.0.0.1\"",
                "controller = \"kuka\"",
                "controller",
            ),
            ("\"ImFree\"", "\"Im\\\"Free\"", "sen_type"),
            (
                "reply_deadline_ms = 1.0",
                "reply_deadline_ms = 5.0",
                "reply_deadline_ms",
            ),
            ("[90.0, 60.0", "[-1.0, 60.0", "ak_limit_deg"),
            ("[1, 1, 1, 1, 1, 1]", "[1, 2, 1, 1, 1, 1]", "signs"),
            (
                "correction = \"absolute\"",
                "correction = \"both\"",
                "correction",
            ),
        ] {
            assert!(text.contains(from), "{from}");
            std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
            let e = load_rsi(&p).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("rsi.toml"), "{e}");
        }
    }
}
