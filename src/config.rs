//! Configuration files: TOML parsed into raw structs, then validated into typed options.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

use crate::core::calibration::{Model, Robust};
use crate::core::frames::Basis;
use crate::pipeline::evaluate::{EvaluateOptions, PlateSource, Selection};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}: [{table}] {key}: {what}")]
    Invalid {
        path: PathBuf,
        table: &'static str,
        key: &'static str,
        what: String,
    },
}

/// The `[evaluate]` table of an evaluation config (every key optional; see
/// `config/evaluate.toml` for the documented defaults).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEvaluate {
    pub basis: Option<Basis>,
    pub plate: Option<PlateSource>,
    pub smooth_frames: Option<usize>,
    /// A model name or "none".
    pub calibration: Option<String>,
    /// Huber threshold in robust standard deviations; absent or 0 = not robust.
    pub huber_k: Option<f64>,
    pub calibrate_with: Option<String>,
    pub nc: Option<usize>,
    pub selection: Option<Selection>,
    pub min_presence: Option<f64>,
    pub nc_sweep: Option<Vec<usize>>,
    pub min_extent_mm: Option<f64>,
    pub min_axis_ratio: Option<f64>,
    pub max_condition: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    evaluate: RawEvaluate,
}

/// Reads an evaluation config and applies it over `base`.
pub fn load_evaluate(path: &Path, base: EvaluateOptions) -> Result<EvaluateOptions, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raw: RawFile = toml::from_str(&text).map_err(|e| ConfigError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    apply(raw.evaluate, base).map_err(|(key, what)| ConfigError::Invalid {
        path: path.to_path_buf(),
        table: "evaluate",
        key,
        what,
    })
}

fn apply(
    r: RawEvaluate,
    mut o: EvaluateOptions,
) -> Result<EvaluateOptions, (&'static str, String)> {
    let positive = |key: &'static str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err((key, format!("{v} must be a positive number")))
        }
    };
    if let Some(b) = r.basis {
        o.basis = b;
    }
    if let Some(p) = r.plate {
        o.plate = p;
    }
    if let Some(s) = r.smooth_frames {
        o.smooth_frames = s;
    }
    if let Some(c) = r.calibration {
        o.model = match c.as_str() {
            "none" => None,
            name => Some(*Model::ALL.iter().find(|m| m.name() == name).ok_or((
                "calibration",
                format!("{name:?} is not one of none, affine, rigid, similarity, bilateral"),
            ))?),
        };
    }
    if let Some(k) = r.huber_k {
        o.robust = if k == 0.0 {
            Robust::None
        } else {
            Robust::Huber {
                k: positive("huber_k", k)?,
            }
        };
    }
    if r.calibrate_with.is_some() {
        o.calibrate_with = r.calibrate_with;
    }
    if let Some(nc) = r.nc {
        if nc == 0 {
            return Err((
                "nc",
                "0 calibration frames; set calibration = \"none\" instead".into(),
            ));
        }
        o.nc = nc;
    }
    if let Some(s) = r.selection {
        o.selection = s;
    }
    if let Some(p) = r.min_presence {
        if !(0.0..=1.0).contains(&p) {
            return Err((
                "min_presence",
                format!("{p} is not a fraction between 0 and 1"),
            ));
        }
        o.min_presence = p;
    }
    if let Some(s) = r.nc_sweep {
        o.sweep = s;
    }
    if let Some(v) = r.min_extent_mm {
        o.limits.min_extent_m = positive("min_extent_mm", v)? * 1e-3;
    }
    if let Some(v) = r.min_axis_ratio {
        o.limits.min_axis_ratio = positive("min_axis_ratio", v)?;
    }
    if let Some(v) = r.max_condition {
        o.limits.max_condition = positive("max_condition", v)?;
    }
    Ok(o)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_is_the_default_pipeline() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/evaluate.toml");
        let o = load_evaluate(&path, EvaluateOptions::paper()).unwrap();
        assert_eq!(o, EvaluateOptions::default());
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/evaluate_paper.toml");
        let o = load_evaluate(&path, EvaluateOptions::default()).unwrap();
        assert_eq!(o, EvaluateOptions::paper());
    }

    #[test]
    fn mistakes_name_the_key_or_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(
            &p,
            "[evaluate]\nbasis = \"rigid\"\ncalibration = \"cubic\"\n",
        )
        .unwrap();
        let e = load_evaluate(&p, EvaluateOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("calibration") && e.contains("cubic"), "{e}");
        std::fs::write(&p, "[evaluate]\nbasis = \"skewed\"\n").unwrap();
        let e = load_evaluate(&p, EvaluateOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::write(&p, "[evaluate]\nsmoth_frames = 3\n").unwrap();
        let e = load_evaluate(&p, EvaluateOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("smoth_frames"), "{e}");
    }
}
