//! Adapters at the edge: recording and data file formats (C3D, CSV, datasets, hand-eye
//! samples). Configuration files are in [`crate::config`].

pub mod c3d;
pub mod csv;
pub mod dataset;
pub mod handeye;

use std::io::Write;
use std::path::Path;

use crate::core::recording::Recording;

/// The bundled real recording (`data/Vicon.c3d`, Apache-2.0, see `data/README.md`): the
/// subject of `robcap demo` and `robcap demo-evaluate`.
pub const BUNDLED_RECORDING: &[u8] = include_bytes!("../../data/Vicon.c3d");

/// Writes a file through a temporary sibling and a rename, so that a crash or a full disk
/// never leaves a half-written output under the final name.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = std::path::PathBuf::from(tmp);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// An output (a plot, a dataset, a report) that could not be written, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot write: {what}", path.display())]
pub struct OutputError {
    pub path: std::path::PathBuf,
    pub what: String,
}

impl OutputError {
    pub fn new(path: &Path, what: impl std::fmt::Display) -> Self {
        Self {
            path: path.to_path_buf(),
            what: what.to_string(),
        }
    }
}

/// [`write_atomically`] with the error naming the file.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_atomically(path, bytes).map_err(|e| OutputError::new(path, e))
}

/// Errors of reading or writing any recording file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingFileError {
    #[error(transparent)]
    C3d(#[from] c3d::C3dError),
    #[error(transparent)]
    Csv(#[from] csv::CsvError),
    #[error("{0}: unknown recording format (expected a .c3d or .csv extension)")]
    UnknownFormat(std::path::PathBuf),
}

/// Reads a `.c3d` or `.csv` recording, chosen by extension.
pub fn read_recording(path: &Path) -> Result<Recording, RecordingFileError> {
    match extension(path).as_deref() {
        Some("c3d") => Ok(c3d::read_c3d(path)?.0),
        Some("csv") => Ok(csv::read_csv(path)?),
        _ => Err(RecordingFileError::UnknownFormat(path.to_path_buf())),
    }
}

/// Writes a `.c3d` or `.csv` recording, chosen by extension.
pub fn write_recording(path: &Path, rec: &Recording) -> Result<(), RecordingFileError> {
    match extension(path).as_deref() {
        Some("c3d") => Ok(c3d::write_c3d(path, rec)?),
        Some("csv") => Ok(csv::write_csv(path, rec)?),
        _ => Err(RecordingFileError::UnknownFormat(path.to_path_buf())),
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}
