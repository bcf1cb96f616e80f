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
    let is_c3d = a
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("c3d"));
    let rec = if is_c3d {
        let (rec, notes) =
            crate::io::c3d::read_c3d(&a.input).map_err(crate::io::RecordingFileError::from)?;
        if notes.analog_per_frame > 0 {
            outln!(
                "note: {} analog samples per frame (and any groups beyond POINT) are not converted: robcap reads point data only",
                notes.analog_per_frame
            );
        }
        rec
    } else {
        crate::io::read_recording(&a.input)?
    };
    crate::io::write_recording(&a.output, &rec)?;
    outln!(
        "{} → {}: {} frames × {} markers at {} Hz",
        a.input.display(),
        a.output.display(),
        rec.n_frames(),
        rec.n_points(),
        rec.rate_hz
    );
    Ok(())
}
