//! The offline pipeline as commands: load a dataset, evaluate, write the outputs.

pub mod evaluate;
pub mod handeye;
pub mod oracle;
pub mod plots;
pub mod replay;
pub mod select;
pub mod table;
pub mod tune;
pub mod volume;

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::io::dataset::{load_acquisition, load_spec, DatasetError};
use evaluate::{evaluate, EvaluateOptions, Evaluation, Rejection};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PipelineError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{0}")]
    Evaluation(String),
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
}

/// Everything `robcap evaluate` produced.
pub struct EvaluateOutput {
    pub evaluation: Evaluation,
    pub table: String,
    pub files: Vec<PathBuf>,
}

/// Loads `dataset`, evaluates it and writes `out/report.json`, `out/table1.md`,
/// `out/transformed/<name>.c3d`, `out/fig3_overlay.svg` and `out/fig4_nc_sweep.svg`.
pub fn run_evaluate(
    dataset: &Path,
    out: &Path,
    opts: &EvaluateOptions,
) -> Result<EvaluateOutput, PipelineError> {
    let spec = load_spec(dataset)?;
    let mut loaded = Vec::new();
    let mut failures = Vec::new();
    for (i, a) in spec.acquisitions.iter().enumerate() {
        tracing::debug!(acquisition = %a.name, "loading {}/{}", i + 1, spec.acquisitions.len());
        match load_acquisition(&spec, a) {
            Ok(acq) => loaded.push(acq),
            Err(e) => {
                tracing::warn!(acquisition = %a.name, "rejected: {e}");
                failures.push(Rejection {
                    name: a.name.clone(),
                    reason: e.to_string(),
                });
            }
        }
    }
    tracing::info!(
        loaded = loaded.len(),
        failed = failures.len(),
        "dataset read"
    );
    let ev = evaluate(
        &loaded,
        failures,
        &spec.tracked,
        &spec.frame_markers,
        spec.nominal_plate.as_ref(),
        opts,
    )
    .map_err(PipelineError::Evaluation)?;
    let mut files = Vec::new();
    let wr = |path: PathBuf, bytes: &[u8], files: &mut Vec<PathBuf>| -> Result<(), PipelineError> {
        crate::io::write_output(&path, bytes)?;
        files.push(path);
        Ok(())
    };
    let json = serde_json::to_string_pretty(&ev.report)
        .map_err(|e| PipelineError::Evaluation(e.to_string()))?;
    wr(out.join("report.json"), json.as_bytes(), &mut files)?;
    let table = table::table1(&ev.report);
    wr(out.join("table1.md"), table.as_bytes(), &mut files)?;
    for p in &ev.prepared {
        let path = out.join("transformed").join(format!("{}.c3d", p.name));
        crate::io::c3d::write_c3d(&path, &ev.transformed(p, &spec.tracked))
            .map_err(crate::io::OutputError::from)?;
        files.push(path);
    }
    if let Some(o) = ev.overlay() {
        let path = out.join("fig3_overlay.svg");
        plots::overlay(&path, &o, &spec.tracked[0])?;
        files.push(path);
    }
    if !ev.report.nc_sweep.is_empty() {
        let path = out.join("fig4_nc_sweep.svg");
        plots::nc_sweep(&path, &ev.report.nc_sweep)?;
        files.push(path);
    }
    remove_stale(out, &files);
    Ok(EvaluateOutput {
        evaluation: ev,
        table,
        files,
    })
}

/// Outputs of an earlier run into the same folder that this run did not write again (an
/// acquisition since removed, a plot not drawn this time) are removed, so that the folder
/// holds one run's outputs (audit L7). Only robcap's own output names are touched.
fn remove_stale(out: &Path, written: &[PathBuf]) {
    let mut candidates: Vec<PathBuf> = ["fig3_overlay.svg", "fig4_nc_sweep.svg"]
        .iter()
        .map(|n| out.join(n))
        .collect();
    if let Ok(dir) = std::fs::read_dir(out.join("transformed")) {
        candidates.extend(
            dir.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "c3d")),
        );
    }
    crate::io::remove_stale(candidates, written);
}
