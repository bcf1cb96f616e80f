//! `robcap evaluate`: flags → the same `EvaluateSettings` a config file gives → the pipeline.

use std::path::{Path, PathBuf};

use clap::ValueEnum;

use super::{CliError, CliResult};
use crate::config::evaluate::{load_evaluate, EvaluateSettings};
use crate::core::frames::Basis;
use crate::pipeline::evaluate::{EvaluateOptions, PlateSource, Selection};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (holding dataset.toml).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output folder for report.json, table1.md, transformed/*.c3d and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Start from the paper's pipeline (Algorithm 1, affine C, first NC frames); other
    /// options still override it.
    #[arg(long)]
    pub paper: bool,
    /// An evaluation config (TOML, `[evaluate]` table; see config/evaluate.toml), applied
    /// before the flags below; a flag means what the same key means in the file.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// How T_F_M is built from O, A, B.
    #[arg(long, value_enum)]
    pub basis: Option<BasisArg>,
    /// Where the rigid basis takes the plate's shape from.
    #[arg(long, value_enum)]
    pub plate: Option<PlateArg>,
    /// Smooth plate poses by a local quadratic fit over ±N frames (0 = off), ±S seconds
    /// (`0.25s`), or `auto` (the default): the window, from off to ±1 s, that gives the
    /// lowest cross-validated error against the fixed Mocap.
    #[arg(long, value_name = "N|Ss|auto")]
    pub smooth: Option<String>,
    /// Calibration model, none, or `auto` (the default): the model and loss (least squares
    /// or Huber) with the lowest error on acquisitions left out of the fit, over folds of
    /// acquisitions; report.json's model_selection lists every candidate.
    #[arg(long, value_enum)]
    pub calibration: Option<CalibrationArg>,
    /// Robust fitting: Huber IRLS with threshold K robust standard deviations (e.g. 1.345;
    /// 0 = not robust).
    #[arg(long, value_name = "K", allow_negative_numbers = true)]
    pub huber: Option<f64>,
    /// The acquisitions to calibrate with, by name (comma-separated), `first` (the first
    /// used, as the paper), or `auto` (the default): about a quarter of them, up to four,
    /// the first and then those whose bar orientations differ most. The others are held
    /// out and report the calibrated error.
    #[arg(long, value_name = "NAME,…|first|auto")]
    pub calibrate_with: Option<String>,
    /// Number of calibration frames per calibration acquisition (each gives one point per
    /// tracked marker), at most 1 000 000; 0 only with --calibration none.
    #[arg(long, allow_negative_numbers = true)]
    pub nc: Option<usize>,
    /// Which frames of the calibration acquisition to use.
    #[arg(long, value_enum)]
    pub selection: Option<SelectionArg>,
    /// Detection filter: minimum fraction of frames a needed marker must be present in.
    #[arg(long, allow_negative_numbers = true)]
    pub min_presence: Option<f64>,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum BasisArg {
    Paper,
    Orthonormal,
    Rigid,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum PlateArg {
    Estimated,
    Nominal,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum CalibrationArg {
    Auto,
    None,
    Affine,
    Rigid,
    Similarity,
    Bilateral,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum SelectionArg {
    First,
    Spread,
}

/// The flag that sets each settings key (for errors that name what the user typed).
fn flag_of(key: &str) -> &'static str {
    match key {
        "smooth" => "--smooth",
        "calibrate_with" => "--calibrate-with",
        "calibration" => "--calibration",
        "huber_k" => "--huber",
        "nc" => "--nc",
        "min_presence" => "--min-presence",
        _ => "a flag",
    }
}

impl Args {
    /// The flags as settings: the same keys, values and meaning as the `[evaluate]` table.
    fn settings(&self) -> EvaluateSettings {
        EvaluateSettings {
            basis: self.basis.map(|b| match b {
                BasisArg::Paper => Basis::Paper,
                BasisArg::Orthonormal => Basis::Orthonormal,
                BasisArg::Rigid => Basis::Rigid,
            }),
            plate: self.plate.map(|p| match p {
                PlateArg::Estimated => PlateSource::Estimated,
                PlateArg::Nominal => PlateSource::Nominal,
            }),
            smooth: self
                .smooth
                .as_deref()
                .map(crate::config::evaluate::SmoothSetting::from_text),
            calibration: self
                .calibration
                .and_then(|c| c.to_possible_value().map(|v| v.get_name().to_string())),
            huber_k: self.huber,
            calibrate_with: self.calibrate_with.clone(),
            nc: self.nc,
            selection: self.selection.map(|s| match s {
                SelectionArg::First => Selection::First,
                SelectionArg::Spread => Selection::Spread,
            }),
            min_presence: self.min_presence,
            ..EvaluateSettings::default()
        }
    }

    /// The pipeline: the base (paper or recommended), then the config file, then the flags.
    pub fn options(&self) -> Result<EvaluateOptions, CliError> {
        let mut o = if self.paper {
            EvaluateOptions::paper()
        } else {
            EvaluateOptions::default()
        };
        if let Some(path) = &self.config {
            o = load_evaluate(path, o)?;
        }
        self.settings()
            .apply(o)
            .map_err(|e| CliError::flag(flag_of(e.key), e.value, e.what))
    }
}

pub fn run(a: &Args) -> CliResult {
    let opts = a.options()?;
    super::check_out_dir("--out", &a.out)?;
    evaluate_and_print(&a.dataset, &a.out, &opts)
}

/// Evaluates a dataset folder and prints Table I (also used by `demo-evaluate`).
pub(super) fn evaluate_and_print(dataset: &Path, out: &Path, opts: &EvaluateOptions) -> CliResult {
    outln!("pipeline: {}", opts.describe());
    let res = crate::pipeline::run_evaluate(dataset, out, opts)?;
    outln!("{}", res.table);
    outln!("outputs in {}: {} files (report.json, table1.md, transformed/*.c3d, fig3_overlay.svg, fig4_nc_sweep.svg)", out.display(), res.files.len());
    if res.evaluation.report.acquisitions.used == 0 {
        return Err(CliError::NothingUsable);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn flags(extra: &[&str]) -> Result<EvaluateOptions, CliError> {
        let mut argv = vec!["robcap", "evaluate", "--dataset", "d", "--out", "o"];
        argv.extend(extra);
        match crate::cli::Cli::try_parse_from(argv).unwrap().command {
            crate::cli::Command::Evaluate(a) => a.options(),
            _ => unreachable!(),
        }
    }

    fn file(text: &str) -> Result<EvaluateOptions, crate::config::ConfigError> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.toml");
        std::fs::write(&p, format!("[evaluate]\n{text}\n")).unwrap();
        load_evaluate(&p, EvaluateOptions::default())
    }

    /// A flag and the same key in a file mean the same, and refuse the same values.
    #[test]
    fn flags_and_file_keys_agree() {
        let same = [
            (vec!["--huber", "0"], "huber_k = 0"),
            (vec!["--huber", "1.345"], "huber_k = 1.345"),
            (vec!["--smooth", "7"], "smooth = 7"),
            (vec!["--smooth", "0.3s"], "smooth = \"0.3s\""),
            (vec!["--smooth", "auto"], "smooth = \"auto\""),
            (vec!["--calibration", "auto"], "calibration = \"auto\""),
            (vec!["--calibrate-with", "a,b"], "calibrate_with = \"a,b\""),
            (
                vec!["--calibration", "none", "--nc", "0"],
                "calibration = \"none\"\nnc = 0",
            ),
            (
                vec!["--calibration", "bilateral"],
                "calibration = \"bilateral\"",
            ),
            (
                vec!["--basis", "paper", "--plate", "nominal"],
                "basis = \"paper\"\nplate = \"nominal\"",
            ),
            (
                vec!["--selection", "first", "--min-presence", "0.5"],
                "selection = \"first\"\nmin_presence = 0.5",
            ),
        ];
        for (f, t) in same {
            assert_eq!(flags(&f).unwrap(), file(t).unwrap(), "{f:?} vs {t:?}");
        }
        let refused = [
            (vec!["--huber", "-1"], "huber_k = -1"),
            (vec!["--nc", "0"], "nc = 0"),
            (vec!["--min-presence", "1.5"], "min_presence = 1.5"),
            (vec!["--smooth", "fast"], "smooth = \"fast\""),
        ];
        for (f, t) in refused {
            let a = flags(&f).unwrap_err().to_string();
            let b = file(t).unwrap_err().to_string();
            assert!(a.starts_with(f[0]), "{a}");
            assert!(b.contains(t.split(' ').next().unwrap()), "{b}");
            // the same reason
            assert_eq!(a.rsplit(": ").next(), b.rsplit(": ").next(), "{a} / {b}");
        }
    }
}
