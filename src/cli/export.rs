//! `robcap export LOG --out FILE`: a session log's markers in F as a recording.

use std::path::PathBuf;

use super::CliResult;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The daemon's session log (`robcap daemon --log`).
    pub log: PathBuf,
    /// Output `.c3d` or `.csv`.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: &Args) -> CliResult {
    let rec = crate::ipc::session::to_recording(&a.log)?;
    crate::io::write_recording(&a.out, &rec)?;
    outln!(
        "{} → {}: {} frames × {} markers in the global frame F at {} Hz",
        a.log.display(),
        a.out.display(),
        rec.n_frames(),
        rec.n_points(),
        rec.rate_hz
    );
    Ok(())
}
