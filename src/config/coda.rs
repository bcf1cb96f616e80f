//! The CODA bridge's file (`config/coda.toml`): addresses, byte order, rate and tick, the
//! latency, the unit, the CX1 → C rotation and the marker map.

use std::net::{IpAddr, SocketAddr};
use std::path::Path;

use nalgebra::{Rotation3, UnitQuaternion};
use serde::Deserialize;

use super::{load_toml, ConfigError};
use crate::io::coda::ByteOrder;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OrderSetting {
    Big,
    Little,
    Auto,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerEntry {
    id: u16,
    label: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    listen: String,
    server: String,
    byte_order: OrderSetting,
    device: u16,
    rate_hz: f64,
    tick_seconds: f64,
    latency_ms: f64,
    unit: u32,
    receive_buffer_bytes: usize,
    #[serde(deserialize_with = "crate::core::exact::array")]
    rotation_rpy_deg: [f64; 3],
    marker: Vec<MarkerEntry>,
}

/// The validated bridge settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CodaConfig {
    pub listen: SocketAddr,
    pub server: IpAddr,
    /// `None`: detect.
    pub byte_order: Option<ByteOrder>,
    pub device: u16,
    pub rate_hz: f64,
    pub tick_s: f64,
    pub latency_s: f64,
    pub unit: u32,
    pub receive_buffer_bytes: usize,
    /// CX1 axes → C.
    pub rotation: Rotation3<f64>,
    /// (CX1 marker ID, label); the first is followed.
    pub markers: Vec<(u16, String)>,
}

pub fn load_coda(path: &Path) -> Result<CodaConfig, ConfigError> {
    let f: File = load_toml(path)?;
    let bad = |table: &str, key: &str, value: &dyn std::fmt::Display, what: &str| {
        ConfigError::invalid(path, table, key, value, what)
    };
    let listen: SocketAddr = f.listen.parse().map_err(|_| {
        bad(
            "",
            "listen",
            &f.listen,
            "an IP address and port, such as \"127.0.0.1:7000\"",
        )
    })?;
    let server: IpAddr = f
        .server
        .parse()
        .map_err(|_| bad("", "server", &f.server, "an IP address"))?;
    if ![100.0, 120.0, 200.0, 400.0, 800.0].contains(&f.rate_hz) {
        return Err(bad(
            "",
            "rate_hz",
            &f.rate_hz,
            "one of the CX1's 100, 120, 200, 400, 800 Hz",
        ));
    }
    if !(f.tick_seconds.is_finite() && (0.0..=1.0).contains(&f.tick_seconds)) {
        return Err(bad(
            "",
            "tick_seconds",
            &f.tick_seconds,
            "0 (= 1/rate_hz) to 1 s",
        ));
    }
    if !(f.latency_ms.is_finite() && (0.0..=200.0).contains(&f.latency_ms)) {
        return Err(bad("", "latency_ms", &f.latency_ms, "0 to 200 ms"));
    }
    if f.unit > 7 {
        return Err(bad("", "unit", &f.unit, "a CX1 unit index, 0 to 7"));
    }
    if !(65_536..=(256 << 20)).contains(&f.receive_buffer_bytes) {
        return Err(bad(
            "",
            "receive_buffer_bytes",
            &f.receive_buffer_bytes,
            "64 KiB to 256 MiB",
        ));
    }
    if !f
        .rotation_rpy_deg
        .iter()
        .all(|v| v.is_finite() && v.abs() <= 360.0)
    {
        return Err(bad(
            "",
            "rotation_rpy_deg",
            &format!("{:?}", f.rotation_rpy_deg),
            "three finite angles within ±360°",
        ));
    }
    let max = crate::ipc::messages::MAX_MARKERS;
    if f.marker.is_empty() || f.marker.len() > max {
        return Err(bad(
            "marker",
            "id",
            &f.marker.len(),
            "1 to 16 [[marker]] entries",
        ));
    }
    for (k, m) in f.marker.iter().enumerate() {
        if m.id == 0 || m.id as usize > crate::io::coda::MAX_MARKERS {
            return Err(bad(
                &format!("marker #{}", k + 1),
                "id",
                &m.id,
                "a CX1 marker ID, 1 to 56",
            ));
        }
        if f.marker[..k].iter().any(|o| o.id == m.id) {
            return Err(bad(
                &format!("marker #{}", k + 1),
                "id",
                &m.id,
                "each ID once",
            ));
        }
        // the label names the slot in the bridge's log and summary: it must tell slots apart
        if !super::printable_name(&m.label, 64) {
            return Err(bad(
                &format!("marker #{}", k + 1),
                "label",
                &format!("{:?}", m.label),
                "1 to 64 printable characters",
            ));
        }
        if f.marker[..k].iter().any(|o| o.label == m.label) {
            return Err(bad(
                &format!("marker #{}", k + 1),
                "label",
                &m.label,
                "each label once",
            ));
        }
    }
    let [r, p, y] = f.rotation_rpy_deg.map(f64::to_radians);
    Ok(CodaConfig {
        listen,
        server,
        byte_order: match f.byte_order {
            OrderSetting::Big => Some(ByteOrder::Big),
            OrderSetting::Little => Some(ByteOrder::Little),
            OrderSetting::Auto => None,
        },
        device: f.device,
        rate_hz: f.rate_hz,
        tick_s: if f.tick_seconds == 0.0 {
            1.0 / f.rate_hz
        } else {
            f.tick_seconds
        },
        latency_s: f.latency_ms * 1e-3,
        unit: f.unit,
        receive_buffer_bytes: f.receive_buffer_bytes,
        rotation: UnitQuaternion::from_euler_angles(r, p, y).to_rotation_matrix(),
        markers: f.marker.into_iter().map(|m| (m.id, m.label)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_loads_and_mistakes_name_their_key() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/coda.toml");
        let c = load_coda(&shipped).unwrap();
        assert_eq!(c.byte_order, None);
        assert_eq!(c.tick_s, 0.01);
        assert_eq!(c.markers, [(1, "Daphnee:WRIST".to_string())]);
        let text = std::fs::read_to_string(&shipped).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("coda.toml");
        for (from, to, key) in [
            ("\"127.0.0.1:7000\"", "\"7000\"", "listen"),
            ("rate_hz = 100.0", "rate_hz = 150.0", "rate_hz"),
            ("latency_ms = 10.0", "latency_ms = -1.0", "latency_ms"),
            ("unit = 0", "unit = 9", "unit"),
            ("id = 1", "id = 0", "id"),
            ("label = \"Daphnee:WRIST\"", "label = \" \"", "label"),
            (
                "label = \"Daphnee:WRIST\"",
                "label = \"Daphnee:WRIST\"\n[[marker]]\nid = 2\nlabel = \"Daphnee:WRIST\"",
                "each label once",
            ),
            (
                "byte_order = \"auto\"",
                "byte_order = \"middle\"",
                "byte_order",
            ),
        ] {
            assert!(text.contains(from), "{from}");
            std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
            let e = load_coda(&p).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("coda.toml"), "{e}");
        }
    }
}
