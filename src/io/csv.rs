//! CSV recordings: one row per frame, columns `frame,time,<label>_x,<label>_y,<label>_z`.
//! Coordinates are in millimetres (the unit of C3D files and of lab spreadsheets), written to
//! the nanometre (finer than any Mocap and than a C3D float), time in seconds; a missing
//! sample is three empty cells. Residuals are not stored.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

use crate::core::recording::{not_a_coordinate, Recording, Sample};
use crate::core::units::{m_to_mm, mm_to_m};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CsvError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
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

/// A CSV table written through the csv crate: a header, then rows of cells (quoted where a
/// cell needs it). Every CSV robcap writes goes through here.
pub struct Table {
    w: csv::Writer<Vec<u8>>,
}

impl Table {
    pub fn new<I, T>(header: I) -> Result<Self, csv::Error>
    where
        I: IntoIterator<Item = T>,
        T: AsRef<[u8]>,
    {
        let mut w = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(Vec::new());
        w.write_record(header)?;
        Ok(Self { w })
    }

    pub fn row<I, T>(&mut self, cells: I) -> Result<(), csv::Error>
    where
        I: IntoIterator<Item = T>,
        T: AsRef<[u8]>,
    {
        self.w.write_record(cells)
    }

    pub fn finish(self) -> Result<String, csv::Error> {
        let bytes = self
            .w
            .into_inner()
            .map_err(|e| csv::Error::from(e.into_error()))?;
        String::from_utf8(bytes).map_err(|e| csv::Error::from(std::io::Error::other(e)))
    }
}

/// The records of CSV text with their 1-based line numbers, cells trimmed, blank lines and
/// (if `comment` is given) comment lines skipped; a malformed record is an error naming its
/// line.
pub fn records(
    text: &str,
    comment: Option<u8>,
) -> impl Iterator<Item = Result<(usize, csv::StringRecord), (usize, String)>> + '_ {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(comment)
        .from_reader(text.as_bytes());
    let mut at = 0usize;
    std::iter::from_fn(move || loop {
        let mut rec = csv::StringRecord::new();
        match r.read_record(&mut rec) {
            Ok(false) => return None,
            Ok(true) => {
                at = rec
                    .position()
                    .map_or(at + 1, |p| record_line(text, p, comment));
                if rec.iter().all(str::is_empty) {
                    continue; // a line of blanks
                }
                return Some(Ok((at, rec)));
            }
            Err(e) => {
                let line = e.position().map_or(at + 1, |p| p.line() as usize);
                return Some(Err((line, e.to_string())));
            }
        }
    })
}

/// The line a record really starts on: the csv crate's position points at the blank or
/// comment lines it skipped before the record.
fn record_line(text: &str, p: &csv::Position, comment: Option<u8>) -> usize {
    let bytes = text.as_bytes();
    let (mut at, mut line) = (p.byte() as usize, p.line() as usize);
    while let Some(&b) = bytes.get(at) {
        match b {
            b'\n' => line += 1,
            b'\r' => {}
            c if Some(c) == comment => match bytes[at..].iter().position(|&b| b == b'\n') {
                Some(k) => {
                    at += k;
                    line += 1;
                }
                None => break,
            },
            _ => break,
        }
        at += 1;
    }
    line
}

/// A coordinate in mm as CSV text: to the nanometre, without the binary noise of the
/// mm → m → mm round trip (`1001.0000000000001` is written `1001`; audit L2).
fn mm_text(mm: f64) -> String {
    let r = (mm * 1e6).round() / 1e6;
    if r.abs() < 1e15 {
        // -0 prints as "-0"; a sample at the origin is 0
        (r + 0.0).to_string()
    } else {
        mm.to_string()
    }
}

/// Renders a recording as CSV text.
pub fn encode_csv(rec: &Recording) -> Result<String, csv::Error> {
    let mut header = vec!["frame".to_string(), "time".to_string()];
    for l in &rec.labels {
        header.extend(["_x", "_y", "_z"].map(|a| format!("{l}{a}")));
    }
    let mut t = Table::new(&header)?;
    let mut row: Vec<String> = Vec::with_capacity(header.len());
    for f in 0..rec.n_frames() {
        row.clear();
        row.push((rec.first_frame as usize + f).to_string());
        row.push((f as f64 / rec.rate_hz).to_string());
        for p in 0..rec.n_points() {
            match rec.position(f, p) {
                Some(v) if v.iter().all(|c| c.is_finite()) => {
                    row.extend([v.x, v.y, v.z].map(|c| mm_text(m_to_mm(c))))
                }
                // a non-finite coordinate is not a sample: written missing, as it reads back
                Some(_) | None => row.extend(["", "", ""].map(String::from)),
            }
        }
        t.row(&row)?;
    }
    t.finish()
}

pub fn write_csv(path: &Path, rec: &Recording) -> Result<(), CsvError> {
    let text = encode_csv(rec).map_err(|e| CsvError::Unwritable {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    crate::io::write_atomically(path, text.as_bytes()).map_err(|source| CsvError::Write {
        path: path.to_path_buf(),
        source,
    })
}

pub fn read_csv(path: &Path) -> Result<Recording, CsvError> {
    let text = super::read_input_text(path).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_csv(&text).map_err(|(line, what)| CsvError::Format {
        path: path.to_path_buf(),
        line,
        what,
    })
}

/// A cell as an error message shows it: quoted, cut short if long, and one that runs over
/// lines named for what it is (a quote left open, which takes in the rest of the file).
pub(crate) fn shown(cell: &str) -> String {
    let lines = cell.split('\n').count();
    if lines > 1 {
        return format!(
            "a cell running over {lines} lines (a quote \" opened here and never closed?)"
        );
    }
    match cell.char_indices().nth(40) {
        Some((at, _)) => format!("{:?}…", &cell[..at]),
        None => format!("{cell:?}"),
    }
}

/// Parses CSV text; errors carry the 1-based line number.
pub fn parse_csv(text: &str) -> Result<Recording, (usize, String)> {
    // spreadsheets often save UTF-8 with a byte-order mark
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = records(text, None);
    let (hl, header) = lines
        .next()
        .ok_or((1, "empty file, no header".to_string()))??;
    let cols: Vec<&str> = header.iter().collect();
    if cols.len() < 2 || cols[0] != "frame" || cols[1] != "time" {
        // a spreadsheet set to a decimal comma saves with ';' or tabs between the cells
        if let Some(sep) = [';', '\t']
            .into_iter()
            .find(|c| cols[0].starts_with(&format!("frame{c}")))
        {
            return Err((
                hl,
                format!("the cells are separated by {sep:?}, not commas: save the file as comma-separated, with '.' as the decimal point"),
            ));
        }
        return Err((hl, "header must start with frame,time".into()));
    }
    if (cols.len() - 2) % 3 != 0 {
        return Err((
            hl,
            format!(
                "{} marker columns is not a multiple of 3 (x, y, z per marker)",
                cols.len() - 2
            ),
        ));
    }
    let mut labels = Vec::new();
    for (k, chunk) in cols[2..].chunks(3).enumerate() {
        let label = chunk[0].strip_suffix("_x").ok_or((
            hl,
            format!(
                "column {} is {}, expected <label>_x",
                3 + 3 * k,
                shown(chunk[0])
            ),
        ))?;
        for (axis, c) in ["_y", "_z"].iter().zip(&chunk[1..]) {
            if c.strip_suffix(axis) != Some(label) {
                return Err((hl, format!("column {} should be {label}{axis}", shown(c))));
            }
        }
        labels.push(label.to_string());
    }
    let n = labels.len();
    let mut samples = Vec::new();
    let mut times = Vec::new();
    let mut time_lines = Vec::new();
    let mut first_frame = None;
    let mut first_data_line = None;
    for row in lines {
        let (lineno, row) = row?;
        first_data_line.get_or_insert(lineno);
        let cells: Vec<&str> = row.iter().collect();
        if let Some(open) = cells.iter().find(|c| c.contains('\n')) {
            return Err((lineno, shown(open)));
        }
        if cells.len() != 2 + 3 * n {
            return Err((
                lineno,
                format!("{} cells, the header has {}", cells.len(), 2 + 3 * n),
            ));
        }
        let frame: u32 = cells[0].parse().map_err(|_| {
            let digits = !cells[0].is_empty() && cells[0].bytes().all(|b| b.is_ascii_digit());
            let what = if digits {
                format!("frame {} is beyond 4294967295", cells[0])
            } else if cells[0] == "frame" {
                "a second header (two files joined?): one recording per file".to_string()
            } else {
                format!("frame {} is not a whole number", shown(cells[0]))
            };
            (lineno, what)
        })?;
        let expected = first_frame.map(|f0: u32| f0.checked_add(times.len() as u32));
        let expected = match expected {
            Some(None) => {
                return Err((lineno, "frame numbers run past 4294967295".into()));
            }
            Some(Some(e)) => Some(e),
            None => None,
        };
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
            .map_err(|_| (lineno, format!("time {} is not a number", shown(cells[1]))))?;
        if !t.is_finite() {
            return Err((lineno, format!("time {t} is not finite")));
        }
        if let Some(prev) = times.last() {
            if t <= *prev {
                return Err((
                    lineno,
                    format!("time {t} does not increase (previous {prev})"),
                ));
            }
        }
        times.push(t);
        time_lines.push(lineno);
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
                                format!("marker {}: {} is not a number", labels[k], shown(c)),
                            )
                        })?;
                        if let Some(why) = not_a_coordinate(*a) {
                            return Err((lineno, format!("marker {}: coordinate {} {why} (leave the cells empty for a missing sample)", labels[k], if c.len() > 40 { shown(c) } else { c.to_string() })));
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
    let data_line = first_data_line.unwrap_or(hl + 1);
    let rate = match times.as_slice() {
        [] | [_] => {
            return Err((
                data_line,
                "fewer than two frames: the rate cannot be known".into(),
            ))
        }
        [t0, .., tn] => {
            let dt = (tn - t0) / (times.len() - 1) as f64;
            if dt.is_nan() || dt <= 0.0 {
                return Err((data_line, "time does not increase".into()));
            }
            // A rate is a round number of Hz in practice; keep the precision the file gives.
            let rate = 1.0 / dt;
            if !(rate.is_finite() && (1e-3..=1e6).contains(&rate)) {
                return Err((
                    data_line,
                    format!("a rate of {rate:.3e} Hz is not a recording's"),
                ));
            }
            // The frames are read as evenly spaced at that rate, so a time off its slot
            // would be moved there silently (a pause, a frame left out instead of left
            // empty): refuse it. Half a frame keeps every slot unambiguous and takes times
            // rounded to a millisecond up to 500 Hz.
            for (i, (t, line)) in times.iter().zip(&time_lines).enumerate() {
                let off = (t - t0 - i as f64 * dt) / dt;
                if off.abs() >= 0.5 {
                    return Err((
                        *line,
                        format!(
                            "time {t} is {off:+.2} frames off the file's even {rate:.6} Hz \
                             (from its first and last times): frames must be evenly spaced; \
                             leave a missing frame's cells empty rather than leave it out"
                        ),
                    ));
                }
            }
            rate
        }
    };
    let mut rec = Recording::from_samples(rate, labels, samples)
        .ok_or((hl, "inconsistent table".to_string()))?;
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

    /// A spreadsheet set to a decimal comma saves with ';' (or tabs) between the cells: the
    /// header said only that it must start with frame,time.
    #[test]
    fn cells_separated_otherwise_than_by_commas_are_named() {
        for (sep, name) in [(";", "';'"), ("\t", "'\\t'")] {
            let t = format!("frame{sep}time{sep}A_x{sep}A_y{sep}A_z\n1{sep}0{sep}1{sep}2{sep}3\n");
            let (line, what) = parse_csv(&t).unwrap_err();
            assert_eq!(line, 1);
            assert!(
                what.contains(&format!("separated by {name}, not commas")),
                "{what}"
            );
        }
        let (_, what) = parse_csv("time,frame,A_x,A_y,A_z\n").unwrap_err();
        assert_eq!(what, "header must start with frame,time");
    }

    /// A quote left open takes in the rest of the file as one cell, and the message quoted
    /// all of it (megabytes for a long recording); a long cell is cut short.
    #[test]
    fn a_quote_left_open_and_a_long_cell_are_named_not_printed_whole() {
        let rows: String = (2..1000)
            .map(|f| format!("{f},{},1,2,3\n", f as f64 * 0.01))
            .collect();
        let t = format!("frame,time,A_x,A_y,A_z\n1,0.01,\"1,2,3\n{rows}");
        let (line, what) = parse_csv(&t).unwrap_err();
        assert_eq!(line, 2);
        assert!(
            what.contains("quote \" opened here and never closed"),
            "{what}"
        );
        assert!(what.len() < 100, "{what}");
        let long = "7".repeat(5000);
        let (_, what) =
            parse_csv(&format!("frame,time,A_x,A_y,A_z\n1,0,{long}x,2,3\n")).unwrap_err();
        assert!(what.contains("\"7777") && what.len() < 150, "{what}");
    }

    #[test]
    fn line_numbers_count_blank_and_comment_lines() {
        let bad = "frame,time,A_x,A_y,A_z\n1,0,1,2,3\n\n\r\n2,0.01,1,,3\n";
        assert_eq!(parse_csv(bad).unwrap_err().0, 5);
        let lines: Vec<usize> = records("# c\nh\n\n# c\nx\n", Some(b'#'))
            .map(|r| r.unwrap().0)
            .collect();
        assert_eq!(lines, [2, 5]);
    }

    #[test]
    fn quoted_cells_and_labels_round_trip() {
        let mut rec = Recording::new(100.0, vec!["a,b \"c\"".into()]);
        let s = Some(Sample {
            position: Vector3::new(1.0, 2.0, 3.0),
            residual: 0.0,
        });
        rec.push_frame(&[s]);
        rec.push_frame(&[None]);
        let back = parse_csv(&encode_csv(&rec).unwrap()).unwrap();
        assert_eq!(back.labels, rec.labels);
        assert_eq!(back.position(0, 0), rec.position(0, 0));
        assert_eq!(back.position(1, 0), None);
    }

    #[test]
    fn a_time_off_the_even_grid_is_refused_with_its_line() {
        // increasing, a 100 Hz mean from the ends, but the second frame 0.9 of a frame late
        let t = "frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,0.019,1,2,3\n3,0.02,1,2,3\n";
        let (line, what) = parse_csv(t).unwrap_err();
        assert_eq!(line, 3, "{what}");
        assert!(what.contains("+0.90 frames"), "{what}");
        // a pause: frames 1–3 at 100 Hz, then frame 4 a second later
        let t = "frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,0.01,1,2,3\n3,0.02,1,2,3\n4,1.0,1,2,3\n";
        assert!(parse_csv(t).is_err());
        // times rounded to the millisecond at 300 Hz are on the grid
        let mut t = String::from("frame,time,A_x,A_y,A_z\n");
        for f in 0..300 {
            t += &format!("{},{:.3},1,2,3\n", f + 1, f as f64 / 300.0);
        }
        let r = parse_csv(&t).unwrap();
        assert!((r.rate_hz - 300.0).abs() < 0.2, "{}", r.rate_hz);
        // a frame number too large for the format says so, and so does a second header
        let t = "frame,time,A_x,A_y,A_z\n99999999999,0,1,2,3\n";
        assert!(parse_csv(t).unwrap_err().1.contains("beyond 4294967295"));
        let t = "frame,time,A_x,A_y,A_z\n1,0,1,2,3\nframe,time,A_x,A_y,A_z\n1,0,1,2,3\n";
        let (line, what) = parse_csv(t).unwrap_err();
        assert_eq!(line, 3);
        assert!(what.contains("a second header"), "{what}");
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
