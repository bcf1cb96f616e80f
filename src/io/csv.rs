//! CSV recordings: one row per frame, columns `frame,time,<label>_x,<label>_y,<label>_z`.
//! Coordinates are in millimetres (the unit of C3D files and of lab spreadsheets), time in
//! seconds; a missing sample is three empty cells. Residuals are not stored.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

use crate::core::recording::{Recording, Sample};
use crate::core::units::{m_to_mm, mm_to_m};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CsvError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}, line {line}: {what}")]
    Format {
        path: PathBuf,
        line: usize,
        what: String,
    },
    #[error("{path}: cannot be written as CSV: {what}")]
    Unwritable { path: PathBuf, what: String },
}

/// Renders a recording as CSV text.
pub fn encode_csv(rec: &Recording) -> Result<String, String> {
    if let Some(l) = rec
        .labels
        .iter()
        .find(|l| l.contains([',', '"', '\n', '\r']))
    {
        return Err(format!("label {l:?} contains a comma, quote or line break"));
    }
    let mut s = String::from("frame,time");
    for l in &rec.labels {
        let _ = write!(s, ",{l}_x,{l}_y,{l}_z");
    }
    s.push('\n');
    for f in 0..rec.n_frames() {
        let _ = write!(
            s,
            "{},{}",
            rec.first_frame as usize + f,
            f as f64 / rec.rate_hz
        );
        for p in 0..rec.n_points() {
            match rec.position(f, p) {
                Some(v) => {
                    let _ = write!(s, ",{},{},{}", m_to_mm(v.x), m_to_mm(v.y), m_to_mm(v.z));
                }
                None => s.push_str(",,,"),
            }
        }
        s.push('\n');
    }
    Ok(s)
}

pub fn write_csv(path: &Path, rec: &Recording) -> Result<(), CsvError> {
    let text = encode_csv(rec).map_err(|what| CsvError::Unwritable {
        path: path.to_path_buf(),
        what,
    })?;
    crate::io::write_atomically(path, text.as_bytes()).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })
}

pub fn read_csv(path: &Path) -> Result<Recording, CsvError> {
    let text = std::fs::read_to_string(path).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_csv(&text).map_err(|(line, what)| CsvError::Format {
        path: path.to_path_buf(),
        line,
        what,
    })
}

/// Parses CSV text; errors carry the 1-based line number.
pub fn parse_csv(text: &str) -> Result<Recording, (usize, String)> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or((1, "empty file, no header".to_string()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.len() < 2 || cols[0] != "frame" || cols[1] != "time" {
        return Err((1, "header must start with frame,time".into()));
    }
    if (cols.len() - 2) % 3 != 0 {
        return Err((
            1,
            format!(
                "{} marker columns is not a multiple of 3 (x, y, z per marker)",
                cols.len() - 2
            ),
        ));
    }
    let mut labels = Vec::new();
    for (k, chunk) in cols[2..].chunks(3).enumerate() {
        let label = chunk[0].strip_suffix("_x").ok_or((
            1,
            format!("column {} is {:?}, expected <label>_x", 3 + 3 * k, chunk[0]),
        ))?;
        for (axis, c) in ["_y", "_z"].iter().zip(&chunk[1..]) {
            if c.strip_suffix(axis) != Some(label) {
                return Err((1, format!("column {c:?} should be {label}{axis}")));
            }
        }
        labels.push(label.to_string());
    }
    let n = labels.len();
    let mut samples = Vec::new();
    let mut times = Vec::new();
    let mut first_frame = None;
    for (i, line) in lines {
        let lineno = i + 1;
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != 2 + 3 * n {
            return Err((
                lineno,
                format!("{} cells, the header has {}", cells.len(), 2 + 3 * n),
            ));
        }
        let frame: u32 = cells[0].parse().map_err(|_| {
            (
                lineno,
                format!("frame {:?} is not a whole number", cells[0]),
            )
        })?;
        let expected = first_frame.map(|f0: u32| f0 + times.len() as u32);
        if let Some(e) = expected {
            if frame != e {
                return Err((
                    lineno,
                    format!("frame {frame} out of sequence, expected {e}"),
                ));
            }
        }
        first_frame.get_or_insert(frame);
        let t: f64 = cells[1]
            .parse()
            .map_err(|_| (lineno, format!("time {:?} is not a number", cells[1])))?;
        if !t.is_finite() {
            return Err((lineno, format!("time {t} is not finite")));
        }
        times.push(t);
        for (k, xyz) in cells[2..].chunks(3).enumerate() {
            let empty = xyz.iter().filter(|c| c.is_empty()).count();
            let sample = match empty {
                3 => None,
                0 => {
                    let mut v = [0.0f64; 3];
                    for (a, c) in v.iter_mut().zip(xyz) {
                        *a = c.parse().map_err(|_| {
                            (
                                lineno,
                                format!("marker {}: {c:?} is not a number", labels[k]),
                            )
                        })?;
                        if !a.is_finite() {
                            return Err((lineno, format!("marker {}: coordinate {c} is not finite (leave the cells empty for a missing sample)", labels[k])));
                        }
                    }
                    Some(Sample {
                        position: Vector3::new(mm_to_m(v[0]), mm_to_m(v[1]), mm_to_m(v[2])),
                        residual: 0.0,
                    })
                }
                _ => {
                    return Err((
                        lineno,
                        format!("marker {}: only some of x, y, z are empty", labels[k]),
                    ))
                }
            };
            samples.push(sample);
        }
    }
    let rate = match times.as_slice() {
        [] | [_] => return Err((2, "fewer than two frames: the rate cannot be known".into())),
        [t0, .., tn] => {
            let dt = (tn - t0) / (times.len() - 1) as f64;
            if dt.is_nan() || dt <= 0.0 {
                return Err((2, "time does not increase".into()));
            }
            // A rate is a round number of Hz in practice; keep the precision the file gives.
            1.0 / dt
        }
    };
    let mut rec = Recording::from_samples(rate, labels, samples)
        .ok_or((1, "inconsistent table".to_string()))?;
    rec.first_frame = first_frame.unwrap_or(1);
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_errors_name_the_line() {
        let bad = "frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,0.01,1,,3\n";
        let e = parse_csv(bad).unwrap_err();
        assert_eq!(e.0, 3);
        let bad = "frame,time,A_x,A_y,A_z\n1,0,1,2,3\n3,0.01,1,2,3\n";
        assert_eq!(parse_csv(bad).unwrap_err().0, 3);
        let bad = "frame,time,A_x,A_y\n";
        assert_eq!(parse_csv(bad).unwrap_err().0, 1);
        let bad = "frame,time,A_x,A_y,A_z\n1,0,NaN,2,3\n2,0.01,1,2,3\n";
        assert_eq!(parse_csv(bad).unwrap_err().0, 2);
    }

    #[test]
    fn missing_cells_are_missing_samples() {
        let t = "frame,time,A_x,A_y,A_z\n1,0,1000,2000,3000\n2,0.01,,,\n3,0.02,1,2,3\n";
        let r = parse_csv(t).unwrap();
        assert_eq!(r.n_frames(), 3);
        assert!((r.rate_hz - 100.0).abs() < 1e-9);
        assert_eq!(r.position(0, 0), Some(Vector3::new(1.0, 2.0, 3.0)));
        assert_eq!(r.position(1, 0), None);
    }
}
