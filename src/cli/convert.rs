//! `robcap convert IN OUT`: a recording between C3D and CSV.

use std::path::PathBuf;

use super::CliResult;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input `.c3d` or `.csv`.
    pub input: PathBuf,
    /// Output `.c3d` or `.csv`.
    pub output: PathBuf,
}

pub fn run(a: &Args) -> CliResult {
    let rec = crate::io::read_recording(&a.input)?;
    crate::io::write_recording(&a.output, &rec)?;
    println!(
        "{} → {}: {} frames × {} markers at {} Hz",
        a.input.display(),
        a.output.display(),
        rec.n_frames(),
        rec.n_points(),
        rec.rate_hz
    );
    Ok(())
}
