//! Adapters at the edge: recording and data file formats (C3D, CSV, datasets, hand-eye
//! samples). Configuration files are in [`crate::config`].

pub mod c3d;
pub mod coda;
pub mod csv;
pub mod dataset;
pub mod handeye;
pub mod rsi;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::core::recording::Recording;

/// The bytes of an input file. Only a regular file is read (links followed): a device such
/// as `/dev/zero`, a named pipe or a socket has no end to read to, and reading one as a
/// recording grew without bound (12 GB in 20 s) or blocked for ever. Its kind is said.
pub fn read_input(path: &Path) -> std::io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    open_input(path)?.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// [`read_input`] as UTF-8 text. Text in another encoding is refused saying where it
/// stops being UTF-8 (line and column), and what it is if its byte-order mark says (a
/// spreadsheet's "Unicode text" is UTF-16).
pub fn read_input_text(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read_input(path)?).map_err(|e| {
        let bytes = e.as_bytes();
        let what = if bytes.starts_with(&[0xFF, 0xFE]) || bytes.starts_with(&[0xFE, 0xFF]) {
            "UTF-16 text (its byte-order mark says so), not UTF-8: save it as UTF-8".to_string()
        } else {
            let at = e.utf8_error().valid_up_to();
            let before = &bytes[..at];
            let line = before.iter().filter(|b| **b == b'\n').count() + 1;
            let column = at
                - before
                    .iter()
                    .rposition(|b| *b == b'\n')
                    .map_or(0, |i| i + 1)
                + 1;
            format!(
                "not UTF-8 text: byte 0x{:02X} at line {line}, column {column} (a file saved \
                 as Latin-1 or Windows-1252?): save it as UTF-8",
                bytes[at]
            )
        };
        std::io::Error::new(std::io::ErrorKind::InvalidData, what)
    })
}

/// `path` opened for reading if it is a regular file (links followed), else an error that
/// says what it is. The kind is checked on the opened file, not on the name before opening
/// it, so a file swapped for a pipe or a device in between is still refused; the open is
/// non-blocking, so opening a named pipe with no writer returns at once.
pub fn open_input(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    let not_a_file = |kind: &str| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{kind}, not a file with an end to read to"),
        )
    };
    let file = match std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
    {
        Ok(f) => f,
        // a socket cannot be opened at all (ENXIO): say what it is, not "no such device"
        Err(e) => {
            return Err(
                match std::fs::metadata(path).map(|m| kind_of(m.file_type())) {
                    Ok(Some(kind)) => not_a_file(kind),
                    _ => e,
                },
            )
        }
    };
    match kind_of(file.metadata()?.file_type()) {
        // O_NONBLOCK means nothing to a regular file's reads; it is left set
        None => Ok(file),
        Some(kind) => Err(not_a_file(kind)),
    }
}

/// What a file that is not a regular one is, for the error; `None` for a regular file.
fn kind_of(t: std::fs::FileType) -> Option<&'static str> {
    use std::os::unix::fs::FileTypeExt;
    if t.is_file() {
        None
    } else if t.is_dir() {
        Some("a folder")
    } else if t.is_fifo() {
        Some("a named pipe")
    } else if t.is_socket() {
        Some("a socket")
    } else if t.is_char_device() || t.is_block_device() {
        Some("a device")
    } else {
        Some("not a regular file")
    }
}

/// The bundled real recording (`data/Vicon.c3d`, Apache-2.0, see `data/README.md`): the
/// subject of `robcap demo` and `robcap demo-evaluate`.
pub const BUNDLED_RECORDING: &[u8] = include_bytes!("../../data/Vicon.c3d");

/// A fresh temporary sibling of an output, renamed onto the output by [`TempFile::commit`]
/// and removed if dropped uncommitted (a failed run leaves no `.partial` behind). It is
/// created with `create_new` under a name unique to this process, so a symlink planted in
/// the output folder is never followed (audit M5); the rename replaces, never follows, a
/// link at the final name.
#[derive(Debug)]
pub struct TempFile {
    /// Where to write (the temporary name).
    pub path: PathBuf,
    target: PathBuf,
    file: Option<std::fs::File>,
    committed: bool,
}

impl TempFile {
    pub fn new(target: &Path) -> std::io::Result<Self> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let dir = target.parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(dir) = dir {
            std::fs::create_dir_all(dir)?;
        }
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        // the output's name last: plot encoders choose the format by the extension
        let tmp_name = format!(
            ".partial.{}.{}.{name}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        let path = dir.map_or_else(|| PathBuf::from(&tmp_name), |d| d.join(&tmp_name));
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)?;
        Ok(Self {
            path,
            target: target.to_path_buf(),
            file: Some(file),
            committed: false,
        })
    }

    /// The open temporary file, to write into (`None` once handed to a plot backend).
    pub fn file(&mut self) -> Option<&mut std::fs::File> {
        self.file.as_mut()
    }

    /// Syncs the temporary file and renames it onto the target.
    pub fn commit(mut self) -> std::io::Result<()> {
        if let Some(f) = self.file.take() {
            f.sync_all()?;
        }
        std::fs::rename(&self.path, &self.target)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Writes a file through a [`TempFile`] and a rename, so that a crash or a full disk never
/// leaves a half-written output under the final name.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut t = TempFile::new(path)?;
    if let Some(f) = t.file() {
        f.write_all(bytes)?;
    }
    t.commit()
}

/// Runs `draw` on a [`TempFile`] for `path` (a plot backend writes the temporary name) and
/// renames the result into place; on failure nothing is left under either name.
pub fn draw_atomically(
    path: &Path,
    draw: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), OutputError> {
    let mut t = TempFile::new(path).map_err(|e| OutputError::new(path, e))?;
    // plotters opens the path itself
    t.file.take();
    draw(&t.path).map_err(|e| OutputError::new(path, e))?;
    t.commit().map_err(|e| OutputError::new(path, e))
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

impl From<c3d::C3dError> for OutputError {
    /// The file once, with what went wrong (not the C3D error's own path again).
    fn from(e: c3d::C3dError) -> Self {
        match e {
            c3d::C3dError::Write { path, source } => OutputError::new(&path, source),
            c3d::C3dError::Unwritable { path, what } => OutputError { path, what },
            c3d::C3dError::Io { path, source } => OutputError::new(&path, source),
            c3d::C3dError::Format { path, problem } => OutputError::new(&path, problem),
        }
    }
}

/// [`write_atomically`] with the error naming the file.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_atomically(path, bytes).map_err(|e| OutputError::new(path, e))
}

/// Removes those of `candidates` (a command's own output names) that are files and that this
/// run did not write: left by an earlier run into the same folder (an acquisition since
/// dropped, an oracle not planned this time), they would sit beside outputs that no longer
/// match them (audit L7). What cannot be removed is logged, not fatal: the outputs are written.
pub fn remove_stale(candidates: impl IntoIterator<Item = PathBuf>, written: &[PathBuf]) {
    for p in candidates {
        if p.is_file() && !written.contains(&p) {
            match std::fs::remove_file(&p) {
                Ok(()) => tracing::info!("removed {} (left by an earlier run)", p.display()),
                Err(e) => tracing::warn!(
                    "{}: left by an earlier run, cannot remove: {e}",
                    p.display()
                ),
            }
        }
    }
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

pub(crate) fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A spreadsheet's "Unicode text" (UTF-16) or a file saved as Latin-1 was refused as
    /// "stream did not contain valid UTF-8", with no place and no hint.
    #[test]
    fn text_that_is_not_utf8_is_named_with_where_it_stops() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        let said = |bytes: &[u8]| {
            std::fs::write(&p, bytes).unwrap();
            read_input_text(&p).unwrap_err().to_string()
        };
        let utf16: Vec<u8> = [0xFF, 0xFE]
            .into_iter()
            .chain("frame,time".encode_utf16().flat_map(u16::to_le_bytes))
            .collect();
        assert!(said(&utf16).starts_with("UTF-16 text"), "{}", said(&utf16));
        let latin1 = b"frame,time\n1,0 \xb5m\n";
        assert!(
            said(latin1).contains("byte 0xB5 at line 2, column 5"),
            "{}",
            said(latin1)
        );
        std::fs::write(&p, "frame,time\n\u{b5}m\n").unwrap();
        assert_eq!(read_input_text(&p).unwrap(), "frame,time\n\u{b5}m\n");
    }
}
