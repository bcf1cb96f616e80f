//! C3D reader and writer (point data only; analog data is skipped on read).
//!
//! Why our own: `c3dio` 0.8 refuses the Vicon file in `shared/data/c3d` ("InvalidParameterData"),
//! panics on truncated or mutated files (unwraps in its force-plate parsing) and its builder
//! panics when writing a file built from scratch. A reader that must never panic and must
//! name what is wrong is small enough to own.
//!
//! Layout (c3d.org, "The C3D file format"): 512-byte blocks. Block 1 is the header; the
//! parameter section starts at the block named by byte 0; byte 3 of the parameter section
//! gives the processor type (84 Intel, 85 DEC, 86 MIPS), which sets the byte order of every
//! integer and the float encoding (IEEE little-endian, VAX F, IEEE big-endian). The data
//! section stores per frame `points × (x, y, z, residual-word)` then the analog samples, as
//! int16 scaled by POINT:SCALE, or as float32 when POINT:SCALE < 0.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

use crate::core::recording::{Recording, Sample};
use crate::core::units::length_unit_to_m;

const BLOCK: usize = 512;

/// What is wrong with a C3D file, independent of its path.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum C3dProblem {
    #[error(
        "file is {len} bytes, too short to hold {what} (needs {needed} bytes from offset {offset})"
    )]
    Truncated {
        what: String,
        offset: u64,
        needed: u64,
        len: u64,
    },
    #[error("byte 2 of the header is 0x{0:02x}, not the C3D signature 0x50")]
    BadSignature(u8),
    #[error("the header points the parameter section at block {0}, which is not a valid block")]
    BadParameterBlock(u8),
    #[error("unknown processor type {0} in the parameter section (expected 84 Intel, 85 DEC or 86 MIPS)")]
    BadProcessor(u8),
    #[error("parameter section, byte offset {offset}: {what}")]
    BadParameterSection { offset: u64, what: String },
    #[error("parameter {group}:{name}: {what}")]
    BadParameter {
        group: String,
        name: String,
        what: String,
    },
    #[error("{0}")]
    Inconsistent(String),
}

/// A C3D error with the file it came from.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum C3dError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {problem}")]
    Format { path: PathBuf, problem: C3dProblem },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot be written as C3D: {what}")]
    Unwritable { path: PathBuf, what: String },
}

/// Byte order and float encoding, from the processor type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Processor {
    Intel,
    Dec,
    Mips,
}

/// Things a reader noticed that did not stop it, reported to the user.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadNotes {
    pub processor: Option<Processor>,
    pub float_storage: bool,
    pub units: String,
    /// Samples whose coordinates were NaN or infinite; read as missing.
    pub non_finite_samples: usize,
    /// Labels that the file did not provide and were named `POINT<n>`.
    pub synthesized_labels: usize,
    /// Contradictions the reader resolved as ezc3d does, each naming the parameter.
    pub warnings: Vec<String>,
    /// Analog samples per frame in the file, which the reader skips.
    pub analog_per_frame: usize,
}

/// Reads a C3D file's point data into a recording in metres.
pub fn read_c3d(path: &Path) -> Result<(Recording, ReadNotes), C3dError> {
    let bytes = super::read_input(path).map_err(|source| C3dError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let (rec, notes) = parse_c3d(&bytes).map_err(|problem| C3dError::Format {
        path: path.to_path_buf(),
        problem,
    })?;
    for w in &notes.warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    Ok((rec, notes))
}

struct Reader<'a> {
    bytes: &'a [u8],
    proc: Processor,
}

impl Reader<'_> {
    fn slice(&self, offset: usize, len: usize, what: &str) -> Result<&[u8], C3dProblem> {
        offset
            .checked_add(len)
            .and_then(|end| self.bytes.get(offset..end))
            .ok_or_else(|| C3dProblem::Truncated {
                what: what.to_string(),
                offset: offset as u64,
                needed: len as u64,
                len: self.bytes.len() as u64,
            })
    }
    fn u16_at(&self, offset: usize, what: &str) -> Result<u16, C3dProblem> {
        let b = self.slice(offset, 2, what)?;
        Ok(decode_u16(self.proc, [b[0], b[1]]))
    }
    fn f32_at(&self, offset: usize, what: &str) -> Result<f32, C3dProblem> {
        let b = self.slice(offset, 4, what)?;
        Ok(decode_f32(self.proc, [b[0], b[1], b[2], b[3]]))
    }
}

fn decode_u16(proc: Processor, b: [u8; 2]) -> u16 {
    match proc {
        Processor::Intel | Processor::Dec => u16::from_le_bytes(b),
        Processor::Mips => u16::from_be_bytes(b),
    }
}

fn decode_i16(proc: Processor, b: [u8; 2]) -> i16 {
    decode_u16(proc, b) as i16
}

/// DEC files store VAX F floats: the two 16-bit words are swapped relative to IEEE
/// little-endian and the exponent bias is larger by 2, hence the division by 4.
fn decode_f32(proc: Processor, b: [u8; 4]) -> f32 {
    match proc {
        Processor::Intel => f32::from_le_bytes(b),
        Processor::Mips => f32::from_be_bytes(b),
        Processor::Dec => {
            if b[1] == 0 && b[0] == 0 {
                // exponent 0 is zero in VAX (no subnormals)
                0.0
            } else {
                f32::from_le_bytes([b[2], b[3], b[0], b[1]]) / 4.0
            }
        }
    }
}

/// A parameter's raw value.
#[derive(Debug, Clone)]
struct Param {
    kind: i8,
    dims: Vec<usize>,
    data: Vec<u8>,
}

type Params = HashMap<(String, String), Param>;

fn parse_parameters(r: &Reader, start: usize) -> Result<Params, C3dProblem> {
    let mut groups: HashMap<i8, String> = HashMap::new();
    let mut raw: Vec<(i8, String, Param)> = Vec::new();
    // The section's own block count bounds it: some writers leave a last offset that points
    // past the section (into the data), which must not be followed.
    let n_blocks = r.bytes.get(start + 2).copied().unwrap_or(0) as usize;
    let end = if n_blocks == 0 {
        r.bytes.len()
    } else {
        (start + n_blocks * BLOCK).min(r.bytes.len())
    };
    let mut pos = start + 4;
    let bad = |offset: usize, what: String| C3dProblem::BadParameterSection {
        offset: offset as u64,
        what,
    };
    // The section may end exactly at end of file without a terminator.
    while let Some(head) = r
        .bytes
        .get(pos..(pos + 2).min(end))
        .filter(|h| h.len() == 2)
    {
        let name_len = (head[0] as i8).unsigned_abs() as usize;
        let id = head[1] as i8;
        if name_len == 0 || id == 0 {
            break;
        }
        let name_bytes = r.slice(pos + 2, name_len, "a parameter name")?;
        let name = String::from_utf8_lossy(name_bytes).trim().to_uppercase();
        let off_pos = pos + 2 + name_len;
        let offset = decode_i16(
            r.proc,
            r.slice(off_pos, 2, "a parameter offset")?
                .try_into()
                .unwrap_or([0, 0]),
        );
        let body = off_pos + 2;
        if id < 0 {
            groups.insert(-id, name);
        } else {
            let t = r.slice(body, 2, "a parameter type")?;
            let kind = t[0] as i8;
            let ndims = t[1] as usize;
            if !matches!(kind, -1 | 1 | 2 | 4) {
                return Err(bad(
                    body,
                    format!("parameter {name} has unknown data type {kind}"),
                ));
            }
            let dims: Vec<usize> = r
                .slice(body + 2, ndims, "parameter dimensions")?
                .iter()
                .map(|&d| d as usize)
                .collect();
            let count: usize = dims.iter().product();
            let len = count * kind.unsigned_abs() as usize;
            let data = r
                .slice(
                    body + 2 + ndims,
                    len,
                    &format!("the value of parameter {name}"),
                )?
                .to_vec();
            raw.push((id, name, Param { kind, dims, data }));
        }
        if offset == 0 {
            break;
        }
        let next = off_pos as i64 + offset as i64;
        if next <= pos as i64 {
            return Err(bad(
                off_pos,
                format!("offset {offset} to the next item points backwards"),
            ));
        }
        pos = next as usize;
    }
    let mut params = Params::new();
    for (gid, name, p) in raw {
        // A parameter whose group is missing is kept under a numeric group name.
        let group = groups
            .get(&gid)
            .cloned()
            .unwrap_or_else(|| format!("#{gid}"));
        params.entry((group, name)).or_insert(p);
    }
    Ok(params)
}

fn get<'p>(params: &'p Params, group: &str, name: &str) -> Option<&'p Param> {
    params.get(&(group.to_string(), name.to_string()))
}

fn bad_param(group: &str, name: &str, what: impl Into<String>) -> C3dProblem {
    C3dProblem::BadParameter {
        group: group.into(),
        name: name.into(),
        what: what.into(),
    }
}

/// A scalar number from an int16, byte or float parameter.
fn param_number(
    params: &Params,
    proc: Processor,
    group: &str,
    name: &str,
) -> Result<Option<f64>, C3dProblem> {
    let Some(p) = get(params, group, name) else {
        return Ok(None);
    };
    let v = match p.kind {
        1 => p.data.first().map(|&b| b as f64),
        2 => p
            .data
            .get(0..2)
            .map(|b| decode_u16(proc, [b[0], b[1]]) as f64),
        4 => p
            .data
            .get(0..4)
            .map(|b| decode_f32(proc, [b[0], b[1], b[2], b[3]]) as f64),
        _ => {
            return Err(bad_param(
                group,
                name,
                "is text where a number was expected",
            ))
        }
    };
    v.map(Some)
        .ok_or_else(|| bad_param(group, name, "has no value"))
}

/// A character array parameter as a list of trimmed strings.
fn param_strings(
    params: &Params,
    group: &str,
    name: &str,
) -> Result<Option<Vec<String>>, C3dProblem> {
    let Some(p) = get(params, group, name) else {
        return Ok(None);
    };
    if p.kind != -1 {
        return Err(bad_param(group, name, "is not text"));
    }
    let trim = |b: &[u8]| {
        String::from_utf8_lossy(b)
            .trim_matches(|c: char| c == '\0' || c.is_whitespace())
            .to_string()
    };
    Ok(Some(match p.dims.as_slice() {
        [] => vec![trim(&p.data)],
        [_] => vec![trim(&p.data)],
        [w, ..] if *w == 0 => Vec::new(),
        [w, ..] => p.data.chunks(*w).map(trim).collect(),
    }))
}

/// Decodes C3D bytes; all problems are values, never panics.
pub fn parse_c3d(bytes: &[u8]) -> Result<(Recording, ReadNotes), C3dProblem> {
    if bytes.len() < BLOCK {
        return Err(C3dProblem::Truncated {
            what: "the 512-byte header".into(),
            offset: 0,
            needed: BLOCK as u64,
            len: bytes.len() as u64,
        });
    }
    if bytes[1] != 0x50 {
        return Err(C3dProblem::BadSignature(bytes[1]));
    }
    if bytes[0] == 0 {
        return Err(C3dProblem::BadParameterBlock(0));
    }
    let pstart = (bytes[0] as usize - 1) * BLOCK;
    let phead = bytes
        .get(pstart..pstart + 4)
        .ok_or(C3dProblem::BadParameterBlock(bytes[0]))?;
    let proc = match phead[3] {
        84 => Processor::Intel,
        85 => Processor::Dec,
        86 => Processor::Mips,
        p => return Err(C3dProblem::BadProcessor(p)),
    };
    let r = Reader { bytes, proc };
    let params = parse_parameters(&r, pstart)?;

    let header_points = r.u16_at(2, "header")? as usize;
    let analog_per_frame = r.u16_at(4, "header")? as usize;
    let first_frame = r.u16_at(6, "header")? as u32;
    let last_frame = r.u16_at(8, "header")? as u32;
    let header_scale = r.f32_at(12, "header")? as f64;
    let header_data_start = r.u16_at(16, "header")? as usize;
    let header_rate = r.f32_at(20, "header")? as f64;

    // Every count and offset from the file is a whole number ≥ 0 before it is used, and is
    // bounded by the file's size before anything is allocated or looped over.
    let count = |name: &'static str, v: f64| -> Result<usize, C3dProblem> {
        if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
            Ok(v as usize)
        } else {
            Err(bad_param("POINT", name, format!("is {v}, not a count")))
        }
    };
    let mut warnings = Vec::new();
    let n_points = match param_number(&params, proc, "POINT", "USED")? {
        Some(v) => count("USED", v)?,
        None => header_points,
    };
    let scale = param_number(&params, proc, "POINT", "SCALE")?.unwrap_or(header_scale);
    let rate = param_number(&params, proc, "POINT", "RATE")?.unwrap_or(header_rate);
    let data_start = match param_number(&params, proc, "POINT", "DATA_START")? {
        Some(v) => match count("DATA_START", v)? {
            // ezc3d and py-c3d read such files from the header's data-start word
            0 if header_data_start > 0 => {
                warnings.push(format!(
                    "POINT:DATA_START is 0; the data were read from block {header_data_start}, as the header says"
                ));
                header_data_start
            }
            d => d,
        },
        None => header_data_start,
    };
    if !scale.is_finite() || scale == 0.0 {
        return Err(bad_param(
            "POINT",
            "SCALE",
            format!("is {scale}, which cannot scale data"),
        ));
    }
    if !(rate.is_finite() && rate > 0.0) {
        return Err(bad_param(
            "POINT",
            "RATE",
            format!("is {rate}; a rate must be a positive number of Hz"),
        ));
    }
    // last = first − 1 is a file with no frames (as ezc3d reads it), e.g. first 1, last 0
    let header_frames = if last_frame + 1 >= first_frame {
        (last_frame + 1 - first_frame) as usize
    } else {
        return Err(C3dProblem::Inconsistent(format!(
            "header last frame {last_frame} is before first frame {first_frame}"
        )));
    };
    let n_frames = header_frames;
    // Files longer than 65535 frames keep the true count in POINT:FRAMES.
    let n_frames = match param_number(&params, proc, "POINT", "FRAMES")? {
        Some(f) if f > n_frames as f64 && f.is_finite() => count("FRAMES", f.floor())?,
        _ => n_frames,
    };
    if data_start == 0 {
        return Err(bad_param(
            "POINT",
            "DATA_START",
            "is 0; blocks are numbered from 1",
        ));
    }

    let units_raw = param_strings(&params, "POINT", "UNITS")?
        .and_then(|v| v.into_iter().next())
        .unwrap_or_else(|| "mm".to_string());
    let unit_m = length_unit_to_m(&units_raw).ok_or_else(|| {
        bad_param(
            "POINT",
            "UNITS",
            format!("is {units_raw:?}, not a length unit robcap knows (mm, cm, m)"),
        )
    })?;

    let float = scale < 0.0;
    let word = if float { 4 } else { 2 };
    let overflow = || {
        C3dProblem::Inconsistent(format!(
            "{n_frames} frames of {n_points} points and {analog_per_frame} analog values overflow"
        ))
    };
    let per_frame = n_points
        .checked_mul(4)
        .and_then(|v| v.checked_add(analog_per_frame))
        .and_then(|v| v.checked_mul(word))
        .ok_or_else(overflow)?;
    let offset = (data_start - 1).checked_mul(BLOCK).ok_or_else(overflow)?;
    let needed = per_frame.checked_mul(n_frames).ok_or_else(overflow)?;
    let available = bytes.len().saturating_sub(offset);
    if offset > bytes.len() || needed > available {
        return Err(C3dProblem::Truncated {
            what: format!(
                "{n_frames} frames of {n_points} points and {analog_per_frame} analog values (only {} complete frames are present)",
                available / per_frame.max(1)
            ),
            offset: offset as u64,
            needed: needed as u64,
            len: bytes.len() as u64,
        });
    }
    // Frames without data hold nothing to read: a huge frame count there is not a reason to
    // loop (audit M3).
    let n_frames = if per_frame == 0 {
        if n_frames > header_frames {
            warnings.push(format!(
                "POINT:FRAMES says {n_frames} frames of no data; read as the header's {header_frames}"
            ));
        }
        header_frames
    } else {
        n_frames
    };

    // The labels only now: n_points × 8 bytes ≤ the file (checked above), so their
    // allocation is one the file justifies (audit M1).
    let mut labels = Vec::with_capacity(n_points.min(bytes.len()));
    for name in ["LABELS", "LABELS2", "LABELS3", "LABELS4"] {
        if let Some(l) = param_strings(&params, "POINT", name)? {
            labels.extend(l);
        }
    }
    labels.truncate(n_points);
    let synthesized = n_points - labels.len();
    for i in labels.len()..n_points {
        labels.push(format!("POINT{}", i + 1));
    }

    let abs_scale = scale.abs();
    let mut notes = ReadNotes {
        processor: Some(proc),
        float_storage: float,
        units: units_raw,
        non_finite_samples: 0,
        synthesized_labels: synthesized,
        warnings,
        analog_per_frame,
    };
    let mut samples = Vec::with_capacity(n_frames * n_points);
    for f in 0..if n_points == 0 { 0 } else { n_frames } {
        let frame = &bytes[offset + f * per_frame..offset + (f + 1) * per_frame];
        for p in 0..n_points {
            let (xyz, res_word) = if float {
                let at = |k: usize| {
                    let i = (p * 4 + k) * 4;
                    decode_f32(proc, [frame[i], frame[i + 1], frame[i + 2], frame[i + 3]]) as f64
                };
                ([at(0), at(1), at(2)], at(3))
            } else {
                let at = |k: usize| {
                    let i = (p * 4 + k) * 2;
                    decode_i16(proc, [frame[i], frame[i + 1]]) as f64
                };
                ([at(0) * scale, at(1) * scale, at(2) * scale], at(3))
            };
            let v = Vector3::new(xyz[0], xyz[1], xyz[2]);
            let sample = if !v.iter().all(|c| c.is_finite()) || !res_word.is_finite() {
                notes.non_finite_samples += 1;
                None
            } else if res_word < 0.0 || is_unset(&xyz, float) {
                None
            } else {
                // The low byte of the residual word is the residual in units of |scale|.
                let residual = ((res_word as i64) & 0xff) as f64 * abs_scale * unit_m;
                Some(Sample {
                    position: v * unit_m,
                    residual,
                })
            };
            samples.push(sample);
        }
    }
    let mut rec = Recording::from_samples(rate, labels, samples)
        .ok_or_else(|| C3dProblem::Inconsistent("point count and sample count disagree".into()))?;
    rec.first_frame = first_frame;
    Ok((rec, notes))
}

/// Old writers mark a missing sample by zero coordinates (residual 0): all three +0.0 (or
/// int16 0). robcap's writer stores a real sample at the origin with z = −0.0, which other
/// readers read as 0 and this test tells apart.
fn is_unset(xyz: &[f64; 3], float: bool) -> bool {
    if float {
        xyz.iter().all(|c| c.to_bits() == 0)
    } else {
        xyz.iter().all(|c| *c == 0.0)
    }
}

// ---------------------------------------------------------------------------------------
// Writer: Intel, float storage, millimetres, residual -1 for a missing sample; a present
// sample exactly at the origin is written (0, 0, −0.0) so that it stays present (see
// `is_unset`). Everything that does not fit the format (more than 255 points, a parameter
// over 32767 bytes, a coordinate beyond f32, a first frame past 65535) is an error before
// anything is written.

/// Residual resolution of written files: the residual word stores multiples of |SCALE| mm.
const WRITE_SCALE: f32 = -0.01;

struct ParamWriter {
    out: Vec<u8>,
    last_offset_pos: Option<usize>,
}

enum Value<'a> {
    I16(&'a [i16], Vec<u8>),
    F32(&'a [f32], Vec<u8>),
    Text(Vec<String>),
}

impl ParamWriter {
    fn item_start(&mut self, name: &str, id: i8) -> usize {
        if let Some(p) = self.last_offset_pos {
            let off = (self.out.len() - p) as i16;
            self.out[p..p + 2].copy_from_slice(&off.to_le_bytes());
        }
        self.out.push(name.len() as u8);
        self.out.push(id as u8);
        self.out.extend_from_slice(name.as_bytes());
        let p = self.out.len();
        self.out.extend_from_slice(&[0, 0]);
        self.last_offset_pos = Some(p);
        p
    }
    fn group(&mut self, id: i8, name: &str, desc: &str) {
        self.item_start(name, -id);
        self.out.push(desc.len() as u8);
        self.out.extend_from_slice(desc.as_bytes());
    }
    fn param(&mut self, group: i8, name: &str, value: Value, desc: &str) {
        self.item_start(name, group);
        match value {
            Value::I16(v, dims) => {
                self.out.push(2);
                self.out.push(dims.len() as u8);
                self.out.extend_from_slice(&dims);
                v.iter()
                    .for_each(|x| self.out.extend_from_slice(&x.to_le_bytes()));
            }
            Value::F32(v, dims) => {
                self.out.push(4);
                self.out.push(dims.len() as u8);
                self.out.extend_from_slice(&dims);
                v.iter()
                    .for_each(|x| self.out.extend_from_slice(&x.to_le_bytes()));
            }
            Value::Text(strings) => {
                let width = strings.iter().map(|s| s.len()).max().unwrap_or(0).max(1);
                self.out.push((-1i8) as u8);
                if strings.len() == 1 {
                    self.out.push(1);
                    self.out.push(width as u8);
                } else {
                    self.out.push(2);
                    self.out.push(width as u8);
                    self.out.push(strings.len() as u8);
                }
                for s in &strings {
                    self.out.extend_from_slice(s.as_bytes());
                    self.out.extend(std::iter::repeat_n(b' ', width - s.len()));
                }
            }
        }
        self.out.push(desc.len() as u8);
        self.out.extend_from_slice(desc.as_bytes());
    }
}

/// Encodes a recording as C3D bytes (Intel, float, mm). Fails for recordings C3D cannot
/// hold: more than 255 points, more than 65535 frames, labels over 255 bytes.
pub fn encode_c3d(rec: &Recording) -> Result<Vec<u8>, String> {
    let n_points = rec.n_points();
    let n_frames = rec.n_frames();
    if n_points > 255 {
        return Err(format!("{n_points} points; this writer stores at most 255"));
    }
    if n_frames == 0 || n_frames > 65535 {
        return Err(format!(
            "{n_frames} frames; C3D headers hold 1 to 65535 (write .csv for longer recordings)"
        ));
    }
    if let Some(l) = rec.labels.iter().find(|l| l.len() > 255 || !l.is_ascii()) {
        return Err(format!("label {l:?} is not ASCII or longer than 255 bytes"));
    }
    if !(rec.rate_hz.is_finite() && rec.rate_hz > 0.0) {
        return Err(format!("rate {} Hz is not a positive number", rec.rate_hz));
    }
    let last_frame = rec.first_frame as u64 + n_frames as u64 - 1;
    if rec.first_frame == 0 || last_frame > 65535 {
        return Err(format!(
            "frames {}..{last_frame}; C3D headers number frames 1 to 65535",
            rec.first_frame
        ));
    }
    // A parameter's offset to the next item is an int16: each item must stay under 32767
    // bytes (the labels are the only one that can grow).
    let label_bytes = n_points * rec.labels.iter().map(|l| l.len()).max().unwrap_or(0).max(1);
    if label_bytes > 32000 {
        return Err(format!(
            "the point labels take {label_bytes} bytes; a C3D parameter holds at most 32767 (shorten the labels, or write CSV)"
        ));
    }
    let labels: Vec<String> = rec.labels.clone();
    let descriptions: Vec<String> = labels.iter().map(|_| String::new()).collect();
    let rate = rec.rate_hz as f32;
    let frames_u16 = n_frames as u16 as i16;

    // The parameter section, with DATA_START patched once its size is known.
    let mut pw = ParamWriter {
        out: vec![0x01, 0x50, 0, 84],
        last_offset_pos: None,
    };
    pw.group(1, "POINT", "3-D point parameters");
    pw.param(
        1,
        "USED",
        Value::I16(&[n_points as i16], vec![]),
        "number of points",
    );
    pw.param(
        1,
        "SCALE",
        Value::F32(&[WRITE_SCALE], vec![]),
        "negative: float storage",
    );
    pw.param(1, "RATE", Value::F32(&[rate], vec![]), "frames per second");
    let data_start_pos = pw.out.len() + 2 + "DATA_START".len() + 2 + 2;
    pw.param(
        1,
        "DATA_START",
        Value::I16(&[0], vec![]),
        "first block of data",
    );
    pw.param(
        1,
        "FRAMES",
        Value::I16(&[frames_u16], vec![]),
        "number of frames",
    );
    pw.param(1, "UNITS", Value::Text(vec!["mm".into()]), "length unit");
    pw.param(1, "LABELS", Value::Text(labels), "point labels");
    pw.param(
        1,
        "DESCRIPTIONS",
        Value::Text(descriptions),
        "point descriptions",
    );
    pw.group(2, "ANALOG", "analog parameters");
    pw.param(2, "USED", Value::I16(&[0], vec![]), "no analog channels");
    pw.param(2, "RATE", Value::F32(&[rate], vec![]), "analog rate");
    pw.param(2, "GEN_SCALE", Value::F32(&[1.0], vec![]), "general scale");
    pw.group(3, "TRIAL", "trial parameters");
    pw.param(
        3,
        "ACTUAL_START_FIELD",
        Value::I16(&[rec.first_frame as u16 as i16, 0], vec![2]),
        "first frame",
    );
    let end = [last_frame as u16 as i16, (last_frame >> 16) as i16];
    pw.param(
        3,
        "ACTUAL_END_FIELD",
        Value::I16(&end, vec![2]),
        "last frame",
    );
    pw.group(4, "MANUFACTURER", "writer");
    pw.param(4, "COMPANY", Value::Text(vec!["robcap".into()]), "");
    pw.param(
        4,
        "SOFTWARE",
        Value::Text(vec![format!("robcap {}", env!("CARGO_PKG_VERSION"))]),
        "",
    );
    // The last item's offset stays 0: the end of the section.
    let mut params = pw.out;
    params.extend_from_slice(&[0, 0]);
    let n_blocks = params.len().div_ceil(BLOCK);
    if n_blocks > 255 {
        return Err("parameter section exceeds 255 blocks".into());
    }
    params.resize(n_blocks * BLOCK, 0);
    params[2] = n_blocks as u8;
    let data_start = 2 + n_blocks;
    params[data_start_pos..data_start_pos + 2].copy_from_slice(&(data_start as i16).to_le_bytes());

    let mut out = vec![0u8; BLOCK];
    out[0] = 2;
    out[1] = 0x50;
    out[2..4].copy_from_slice(&(n_points as u16).to_le_bytes());
    out[4..6].copy_from_slice(&0u16.to_le_bytes());
    out[6..8].copy_from_slice(&(rec.first_frame as u16).to_le_bytes());
    out[8..10].copy_from_slice(&(last_frame as u16).to_le_bytes());
    out[10..12].copy_from_slice(&0u16.to_le_bytes());
    out[12..16].copy_from_slice(&WRITE_SCALE.to_le_bytes());
    out[16..18].copy_from_slice(&(data_start as u16).to_le_bytes());
    // analog samples per point frame: ANALOG:RATE / POINT:RATE = 1 (there are no channels)
    out[18..20].copy_from_slice(&1u16.to_le_bytes());
    out[20..24].copy_from_slice(&rate.to_le_bytes());
    out.extend_from_slice(&params);

    let res_unit_mm = WRITE_SCALE.abs() as f64;
    for f in 0..n_frames {
        for p in 0..n_points {
            let (xyz, res) = match rec.sample(f, p) {
                Some(s) => {
                    let mm = s.position * 1000.0;
                    let xyz = [mm.x as f32, mm.y as f32, mm.z as f32];
                    if let Some(c) = mm
                        .iter()
                        .zip(&xyz)
                        .find(|(m, x)| !(x.is_finite() && m.is_finite()))
                    {
                        return Err(format!(
                            "marker {} in frame {}: coordinate {} mm does not fit a C3D float",
                            rec.labels[p],
                            rec.first_frame as usize + f,
                            c.0
                        ));
                    }
                    let r = (s.residual * 1000.0 / res_unit_mm)
                        .round()
                        .clamp(0.0, 255.0);
                    let xyz = if xyz.iter().all(|c| *c == 0.0) {
                        [0.0, 0.0, -0.0]
                    } else {
                        xyz
                    };
                    (xyz, r as f32)
                }
                None => ([0.0f32; 3], -1.0f32),
            };
            for v in xyz.iter().chain(std::iter::once(&res)) {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    let padded = out.len().div_ceil(BLOCK) * BLOCK;
    out.resize(padded, 0);
    Ok(out)
}

/// Writes a recording as a C3D file.
pub fn write_c3d(path: &Path, rec: &Recording) -> Result<(), C3dError> {
    let bytes = encode_c3d(rec).map_err(|what| C3dError::Unwritable {
        path: path.to_path_buf(),
        what,
    })?;
    crate::io::write_atomically(path, &bytes).map_err(|source| C3dError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dec_float_decodes_known_values() {
        // 1.0 in VAX F is 0x4080 0x0000 (high word first, each little-endian).
        assert_eq!(decode_f32(Processor::Dec, [0x80, 0x40, 0, 0]), 1.0);
        assert_eq!(decode_f32(Processor::Dec, [0x80, 0xC0, 0, 0]), -1.0);
        assert_eq!(decode_f32(Processor::Dec, [0, 0, 0, 0]), 0.0);
        assert_eq!(decode_f32(Processor::Mips, 2.5f32.to_be_bytes()), 2.5);
    }

    #[test]
    fn short_or_unsigned_bytes_are_errors() {
        assert!(matches!(
            parse_c3d(&[0u8; 10]),
            Err(C3dProblem::Truncated { .. })
        ));
        let mut b = vec![0u8; 1024];
        b[0] = 2;
        assert!(matches!(parse_c3d(&b), Err(C3dProblem::BadSignature(0))));
        b[1] = 0x50;
        assert!(matches!(parse_c3d(&b), Err(C3dProblem::BadProcessor(0))));
        b[0] = 9;
        assert!(matches!(
            parse_c3d(&b),
            Err(C3dProblem::BadParameterBlock(9))
        ));
    }
}
