//! The evaluation settings: the `[evaluate]` table of `config/evaluate.toml` and the flags of
//! `robcap evaluate` are the same [`EvaluateSettings`], applied over a base pipeline by one
//! function, so a value means the same in a file and on the command line.

use std::path::Path;

use serde::Deserialize;

use super::{load_toml, ConfigError};
use crate::core::calibration::{Model, Robust};
use crate::core::frames::Basis;
use crate::pipeline::evaluate::{
    Calibrate, CalibrationSet, EvaluateOptions, PlateSource, Selection, Smoothing,
};
use crate::pipeline::select::Window;

/// Evaluation settings, every one optional (absent = keep the base pipeline's); see
/// `config/evaluate.toml` for each key's meaning and the recommended values.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluateSettings {
    pub basis: Option<Basis>,
    pub plate: Option<PlateSource>,
    /// Frames (a whole number), seconds ("0.25s") or "auto".
    pub smooth: Option<SmoothSetting>,
    /// A model name, "none" or "auto".
    pub calibration: Option<String>,
    /// Huber threshold in robust standard deviations; absent or 0 = not robust.
    pub huber_k: Option<f64>,
    /// "auto", "first", or acquisition names separated by commas.
    pub calibrate_with: Option<String>,
    pub nc: Option<usize>,
    pub selection: Option<Selection>,
    pub min_presence: Option<f64>,
    pub nc_sweep: Option<Vec<usize>>,
    pub min_extent_mm: Option<f64>,
    pub min_axis_ratio: Option<f64>,
    pub max_condition: Option<f64>,
}

/// `smooth = 25`, `smooth = "0.25s"` or `smooth = "auto"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum SmoothSetting {
    Frames(usize),
    Text(String),
}

impl SmoothSetting {
    /// The setting a flag's text means (`--smooth 25`, `--smooth 0.25s`, `--smooth auto`).
    pub fn from_text(t: &str) -> Self {
        match t.trim().parse::<usize>() {
            Ok(n) => Self::Frames(n),
            Err(_) => Self::Text(t.trim().to_string()),
        }
    }

    fn smoothing(&self) -> Result<Smoothing, SettingError> {
        let refuse = |v: &str| {
            bad(
                "smooth",
                format!("{v:?}"),
                "is a half-window in frames (0 = off), in seconds (\"0.25s\"), or \"auto\"",
            )
        };
        match self {
            Self::Frames(n) if *n <= 100_000 => Ok(Smoothing::Window(Window::Frames(*n))),
            Self::Frames(n) => Err(bad("smooth", n, "at most 100000 frames")),
            Self::Text(t) if t == "auto" => Ok(Smoothing::Auto),
            Self::Text(t) => match t.strip_suffix('s').map(|v| v.trim().parse::<f64>()) {
                Some(Ok(v)) if v.is_finite() && (0.0..=60.0).contains(&v) => {
                    Ok(Smoothing::Window(Window::Seconds(v)))
                }
                _ => Err(refuse(t)),
            },
        }
    }
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    evaluate: EvaluateSettings,
}

/// A setting that is not allowed: the key (TOML spelling), its value and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {what}")]
pub struct SettingError {
    pub key: &'static str,
    pub value: String,
    pub what: String,
}

fn bad(key: &'static str, value: impl std::fmt::Display, what: impl Into<String>) -> SettingError {
    SettingError {
        key,
        value: value.to_string(),
        what: what.into(),
    }
}

/// Reads an evaluation config and applies it over `base`.
pub fn load_evaluate(path: &Path, base: EvaluateOptions) -> Result<EvaluateOptions, ConfigError> {
    let raw: RawFile = load_toml(path)?;
    raw.evaluate
        .apply(base)
        .map_err(|e| ConfigError::invalid(path, "evaluate", e.key, e.value, e.what))
}

impl EvaluateSettings {
    /// These settings over `o`. `huber_k = 0` means not robust; `nc = 0` is refused while a
    /// calibration model is chosen.
    pub fn apply(self, mut o: EvaluateOptions) -> Result<EvaluateOptions, SettingError> {
        let r = self;
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(bad(key, v, "must be a positive number"))
            }
        };
        if let Some(b) = r.basis {
            o.basis = b;
        }
        if let Some(p) = r.plate {
            o.plate = p;
        }
        if let Some(s) = &r.smooth {
            o.smoothing = s.smoothing()?;
        }
        if let Some(c) = r.calibration {
            o.calibration = match c.as_str() {
                "none" => Calibrate::None,
                "auto" => Calibrate::Auto,
                name => {
                    Calibrate::Model(*Model::ALL.iter().find(|m| m.name() == name).ok_or_else(
                        || {
                            bad(
                                "calibration",
                                format!("{name:?}"),
                                "is not one of auto, none, affine, rigid, similarity, bilateral",
                            )
                        },
                    )?)
                }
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
        if let Some(c) = r.calibrate_with {
            o.calibrate_with = match c.trim() {
                "auto" => CalibrationSet::Auto,
                "first" => CalibrationSet::First,
                names => {
                    let v: Vec<String> = names.split(',').map(|n| n.trim().to_string()).collect();
                    if v.iter().any(String::is_empty) {
                        return Err(bad(
                            "calibrate_with",
                            format!("{c:?}"),
                            "is \"auto\", \"first\", or acquisition names separated by commas",
                        ));
                    }
                    CalibrationSet::Named(v)
                }
            };
        }
        if let Some(nc) = r.nc {
            if nc > 1_000_000 {
                return Err(bad("nc", nc, "at most 1000000 calibration frames"));
            }
            o.nc = nc;
        }
        if o.nc == 0 && o.calibration != Calibrate::None {
            return Err(bad(
                "nc",
                0,
                "calibrates with no points; set calibration = none instead",
            ));
        }
        if let Some(s) = r.selection {
            o.selection = s;
        }
        if let Some(p) = r.min_presence {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad("min_presence", p, "is not a fraction between 0 and 1"));
            }
            o.min_presence = p;
        }
        if let Some(s) = r.nc_sweep {
            // each a calibration length, bounded as `nc` is
            if let Some(nc) = s.iter().find(|&&nc| nc > 1_000_000) {
                return Err(bad(
                    "nc_sweep",
                    nc,
                    "at most 1000000 calibration frames each",
                ));
            }
            o.sweep = s;
        }
        if let Some(v) = r.min_extent_mm {
            o.limits.min_extent_m = crate::core::units::mm_to_m(positive("min_extent_mm", v)?);
        }
        if let Some(v) = r.min_axis_ratio {
            // the thinnest axis over the widest: a ratio above 1 would refuse every fit
            if v > 1.0 {
                return Err(bad("min_axis_ratio", v, "must be a ratio in (0, 1]"));
            }
            o.limits.min_axis_ratio = positive("min_axis_ratio", v)?;
        }
        if let Some(v) = r.max_condition {
            o.limits.max_condition = positive("max_condition", v)?;
        }
        Ok(o)
    }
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
        std::fs::write(&p, "[evaluate]\nsmoth = 3\n").unwrap();
        let e = load_evaluate(&p, EvaluateOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("smoth"), "{e}");
        for bad in ["\"fast\"", "\"-1s\"", "\"NaNs\""] {
            std::fs::write(&p, format!("[evaluate]\nsmooth = {bad}\n")).unwrap();
            let e = load_evaluate(&p, EvaluateOptions::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains("smooth") && e.contains("auto"), "{e}");
        }
        std::fs::write(&p, "[evaluate]\ncalibrate_with = \"a,,b\"\n").unwrap();
        let e = load_evaluate(&p, EvaluateOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("calibrate_with"), "{e}");
        for (line, needle) in [
            (
                "min_axis_ratio = 7.0",
                "min_axis_ratio = 7: must be a ratio in (0, 1]",
            ),
            (
                "min_axis_ratio = 0.0",
                "min_axis_ratio = 0: must be a positive number",
            ),
            (
                "nc_sweep = [0, 50, 1000000000000]",
                "nc_sweep = 1000000000000: at most 1000000",
            ),
        ] {
            std::fs::write(&p, format!("[evaluate]\n{line}\n")).unwrap();
            let e = load_evaluate(&p, EvaluateOptions::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{line}: {e}");
        }
        // the bounds themselves are accepted
        std::fs::write(
            &p,
            "[evaluate]\nmin_axis_ratio = 1.0\nnc_sweep = [1000000]\n",
        )
        .unwrap();
        load_evaluate(&p, EvaluateOptions::default()).unwrap();
    }
}
