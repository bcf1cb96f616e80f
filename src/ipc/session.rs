//! The daemon's session log: every tick's inputs and set-point, and every marker frame in the
//! global frame, written by a separate thread fed through a bounded crossbeam channel so the
//! tick never blocks on the disk. If the writer falls behind (channel full) or the disk
//! fails, records are counted as dropped and reported — never waited for.
//!
//! File: the magic `ROBCAPLOG2\n`, one JSON line (schema, follow configuration, rig path),
//! then fixed-size little-endian records, each a tag byte followed by its fields and the
//! CRC-32 (IEEE) of the tag and fields, so that damage to any byte of a record is seen. Logs
//! of the first format (`ROBCAPLOG1\n`, no checksum) are still read.
//! `robcap replay --log` feeds the tick records back through the controller and reproduces
//! the set-points bit for bit; `robcap export` turns the marker records into C3D or CSV.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam_channel::{bounded, Sender, TrySendError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::messages::MAX_MARKERS;
use crate::control::{MarkerSample, RobotState, SetPoint};

/// The magic of the logs written: records carry a checksum.
const MAGIC: &[u8] = b"ROBCAPLOG2\n";
/// The magic of the first format, still read: records without a checksum.
const MAGIC_V1: &[u8] = b"ROBCAPLOG1\n";
/// The bytes of a record's checksum (format 2).
const CRC_BYTES: usize = 4;

/// A session log that could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    #[error("{}: {what}: {source}", path.display())]
    Io {
        path: PathBuf,
        what: &'static str,
        source: std::io::Error,
    },
    /// The writer failed part-way (a full disk): what it had written is kept.
    #[error("{}: writing the session log failed after {written} records: {source} (disk full?)", path.display())]
    WriteFailed {
        path: PathBuf,
        written: u64,
        source: std::io::Error,
    },
    #[error("the session-log writer thread panicked")]
    WriterPanicked,
    #[error("{}: a file is already there; pass --overwrite-log to replace it", path.display())]
    Exists { path: PathBuf },
    /// Not a session log, or a header or record that does not decode.
    #[error("{}: {what}", path.display())]
    Format { path: PathBuf, what: String },
    /// The controller replayed from the log did not reproduce a logged set-point.
    #[error("{}: tick {tick} (t = {now_s:.6} s) differs: logged {logged:?}, replayed {replayed:?} (replayed with the rig {} and this robcap's follow law: is that the rig the session ran with, and the robcap that wrote the log?)", path.display(), rig.display())]
    Mismatch {
        path: PathBuf,
        rig: PathBuf,
        tick: usize,
        now_s: f64,
        logged: Box<SetPoint>,
        replayed: Box<SetPoint>,
    },
    /// The session ran at another robot cycle than the rig it is replayed with.
    #[error("{}: the session ran at a {} ms robot cycle, {} says {} ms", path.display(), logged_s * 1e3, rig.display(), rig_s * 1e3)]
    CycleDiffers {
        path: PathBuf,
        rig: PathBuf,
        logged_s: f64,
        rig_s: f64,
    },
}
const TAG_TICK: u8 = 1;
const TAG_MARKERS: u8 = 2;
/// A tick in which the driver said it held the arm: the tick's fields, then the set-point
/// it held at.
const TAG_TICK_HELD: u8 = 3;

/// One tick: exactly what `Controller::step` received, and what it returned. The default
/// is the blank tick (no input, the zero set-point).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickLog {
    pub now_s: f64,
    pub enable: bool,
    pub robot: Option<RobotState>,
    pub n_markers: usize,
    pub markers: [(f64, [f64; 3]); MAX_MARKERS],
    pub setpoint: SetPoint,
    pub state: u32,
    /// `TickInputs::held`: where the driver held the arm instead of the latest set-points.
    pub held: Option<SetPoint>,
}

/// One marker frame in the global frame F.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkersLog {
    pub exposure_s: f64,
    pub count: usize,
    pub positions_m: [[f64; 3]; MAX_MARKERS],
    pub valid: [u8; MAX_MARKERS],
}

// Records travel by value through the preallocated channel; boxing the large variant would
// allocate once per tick.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    Tick(TickLog),
    Markers(MarkersLog),
}

/// The header line.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Header {
    pub schema: u32,
    /// Validated when the header is read: a log cannot smuggle in an invalid controller.
    pub follow: crate::control::FollowConfig,
    /// The robot cycle the session ran at (s); replay refuses a rig with another.
    pub cycle_s: f64,
    pub rig: PathBuf,
    pub rate_hz: f64,
}

impl TickLog {
    pub fn markers(&self) -> impl Iterator<Item = MarkerSample> + '_ {
        self.markers[..self.n_markers.min(MAX_MARKERS)]
            .iter()
            .map(|(t, p)| MarkerSample {
                exposure_s: *t,
                position_c: Vector3::new(p[0], p[1], p[2]),
                bar_pose: None,
            })
    }
}

fn put_f64s(out: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

fn encode(r: &Record, out: &mut Vec<u8>) {
    match r {
        Record::Tick(t) => {
            out.push(if t.held.is_some() {
                TAG_TICK_HELD
            } else {
                TAG_TICK
            });
            put_f64s(out, &[t.now_s]);
            out.push(t.enable as u8);
            out.push(t.robot.is_some() as u8);
            let rs = t.robot.unwrap_or(RobotState {
                stamp_s: 0.0,
                q: [0.0; 6],
                qd: [0.0; 6],
            });
            put_f64s(out, &[rs.stamp_s]);
            put_f64s(out, &rs.q);
            put_f64s(out, &rs.qd);
            out.extend_from_slice(&(t.n_markers as u32).to_le_bytes());
            for (e, p) in &t.markers {
                put_f64s(out, &[*e, p[0], p[1], p[2]]);
            }
            put_f64s(out, &t.setpoint.q);
            put_f64s(out, &t.setpoint.qd);
            put_f64s(out, &t.setpoint.qdd);
            out.extend_from_slice(&t.state.to_le_bytes());
            if let Some(h) = &t.held {
                put_f64s(out, &h.q);
                put_f64s(out, &h.qd);
                put_f64s(out, &h.qdd);
            }
        }
        Record::Markers(m) => {
            out.push(TAG_MARKERS);
            put_f64s(out, &[m.exposure_s]);
            out.extend_from_slice(&(m.count as u32).to_le_bytes());
            for p in &m.positions_m {
                put_f64s(out, p);
            }
            out.extend_from_slice(&m.valid);
        }
    }
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let s = self.b.get(self.at..self.at + n)?;
        self.at += n;
        Some(s)
    }
    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u8(&mut self) -> Option<u8> {
        Some(self.take(1)?[0])
    }
    fn joints(&mut self) -> Option<[f64; 6]> {
        let mut j = [0.0; 6];
        for v in j.iter_mut() {
            *v = self.f64()?;
        }
        Some(j)
    }
}

fn decode(c: &mut Cursor) -> Option<Record> {
    match c.u8()? {
        tag @ (TAG_TICK | TAG_TICK_HELD) => {
            let now_s = c.f64()?;
            let enable = c.u8()? == 1;
            let has_robot = c.u8()? == 1;
            let stamp_s = c.f64()?;
            let q = c.joints()?;
            let qd = c.joints()?;
            let n_markers = c.u32()? as usize;
            let mut markers = [(0.0, [0.0; 3]); MAX_MARKERS];
            for m in markers.iter_mut() {
                *m = (c.f64()?, [c.f64()?, c.f64()?, c.f64()?]);
            }
            let setpoint = SetPoint {
                q: c.joints()?,
                qd: c.joints()?,
                qdd: c.joints()?,
            };
            let state = c.u32()?;
            let held = match tag {
                TAG_TICK_HELD => Some(SetPoint {
                    q: c.joints()?,
                    qd: c.joints()?,
                    qdd: c.joints()?,
                }),
                _ => None,
            };
            Some(Record::Tick(TickLog {
                now_s,
                enable,
                robot: has_robot.then_some(RobotState { stamp_s, q, qd }),
                n_markers,
                markers,
                setpoint,
                state,
                held,
            }))
        }
        TAG_MARKERS => {
            let exposure_s = c.f64()?;
            let count = c.u32()? as usize;
            let mut positions_m = [[0.0; 3]; MAX_MARKERS];
            for p in positions_m.iter_mut() {
                *p = [c.f64()?, c.f64()?, c.f64()?];
            }
            let valid: [u8; MAX_MARKERS] = c.take(MAX_MARKERS)?.try_into().ok()?;
            Some(Record::Markers(MarkersLog {
                exposure_s,
                count,
                positions_m,
                valid,
            }))
        }
        _ => None,
    }
}

/// An I/O error on the log at `path`, saying what was being done.
fn io_error(path: &Path, what: &'static str) -> impl FnOnce(std::io::Error) -> SessionError {
    let path = path.to_path_buf();
    move |source| SessionError::Io { path, what, source }
}

/// The sending side, held by the daemon.
pub struct SessionLog {
    tx: Option<Sender<Record>>,
    dropped: Arc<AtomicU64>,
    /// Records the OS has accepted (flushed), for a truthful summary after a failure.
    flushed: Arc<AtomicU64>,
    failed: Arc<std::sync::atomic::AtomicBool>,
    writer: Option<std::thread::JoinHandle<Result<u64, SessionError>>>,
    pub path: PathBuf,
}

/// How a session log ended: records on disk, records dropped, and the write error if any.
#[derive(Debug)]
pub struct LogEnd {
    pub written: u64,
    pub dropped: u64,
    pub error: Option<SessionError>,
}

/// The writer flushes at least this often, so a SIGKILL or a power cut loses at most about
/// this much of the session (audit H4).
const FLUSH_EVERY: std::time::Duration = std::time::Duration::from_millis(250);

impl SessionLog {
    /// Creates the file and starts the writer thread; `capacity` records may wait. An
    /// existing file is refused unless `overwrite` (then it is replaced, never followed if it
    /// is a link: audit M5, M6).
    pub fn create(
        path: &Path,
        header: &Header,
        capacity: usize,
        overwrite: bool,
    ) -> Result<Self, SessionError> {
        let io = |what: &'static str| io_error(path, what);
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).map_err(io("cannot create its folder"))?;
        }
        if std::fs::symlink_metadata(path).is_ok() {
            if !overwrite {
                return Err(SessionError::Exists {
                    path: path.to_path_buf(),
                });
            }
            std::fs::remove_file(path).map_err(io("cannot replace the existing file"))?;
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io("cannot create the session log"))?;
        Self::over(file, path, header, capacity)
    }

    /// A session log written to any sink (`path` names it in messages): what `create` does
    /// after opening the file, and how tests give it a disk that fills.
    pub fn over(
        sink: impl Write + Send + 'static,
        path: &Path,
        header: &Header,
        capacity: usize,
    ) -> Result<Self, SessionError> {
        let io = |what: &'static str| io_error(path, what);
        let mut w = sink;
        let head = serde_json::to_string(header)
            .map_err(|e| io("cannot encode the header")(std::io::Error::other(e)))?;
        w.write_all(MAGIC)
            .and_then(|_| w.write_all(head.as_bytes()))
            .and_then(|_| w.write_all(b"\n"))
            .and_then(|_| w.flush())
            .map_err(io("cannot write the header"))?;
        let (tx, rx) = bounded::<Record>(capacity);
        let dropped = Arc::new(AtomicU64::new(0));
        let flushed = Arc::new(AtomicU64::new(0));
        let failed = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (shown, flushed_w, failed_w) = (path.to_path_buf(), flushed.clone(), failed.clone());
        let writer = std::thread::Builder::new()
            .name("session-log".into())
            .spawn(move || {
                // Records collect in `pending` and go to the sink whole, at least every
                // FLUSH_EVERY and at most 64 KiB at a time, so that the count of records on
                // disk is known exactly when a write fails.
                let mut pending = Vec::with_capacity(1 << 16);
                let (mut in_pending, mut flushed) = (0u64, 0u64);
                let mut last_flush = std::time::Instant::now();
                loop {
                    let r = rx.recv_timeout(FLUSH_EVERY);
                    if let Ok(r) = &r {
                        let start = pending.len();
                        encode(r, &mut pending);
                        let crc = crc32fast::hash(&pending[start..]);
                        pending.extend_from_slice(&crc.to_le_bytes());
                        in_pending += 1;
                    }
                    let closed =
                        matches!(r, Err(crossbeam_channel::RecvTimeoutError::Disconnected));
                    if closed || pending.len() >= 1 << 16 || last_flush.elapsed() >= FLUSH_EVERY {
                        if let Err(source) = w.write_all(&pending).and_then(|_| w.flush()) {
                            failed_w.store(true, Ordering::Relaxed);
                            return Err(SessionError::WriteFailed {
                                path: shown,
                                written: flushed,
                                source,
                            });
                        }
                        flushed += in_pending;
                        flushed_w.store(flushed, Ordering::Relaxed);
                        pending.clear();
                        in_pending = 0;
                        last_flush = std::time::Instant::now();
                    }
                    if closed {
                        return Ok(flushed);
                    }
                }
            })
            .map_err(io("cannot start the session-log writer"))?;
        Ok(Self {
            tx: Some(tx),
            dropped,
            flushed,
            failed,
            writer: Some(writer),
            path: path.to_path_buf(),
        })
    }

    /// Queues a record without blocking; a full queue (or a failed writer) drops it.
    pub fn record(&self, r: Record) {
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(r) {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Whether the writer has failed (a full disk): the daemon reports it at once (audit M8).
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }

    /// Flushes and closes.
    pub fn finish(mut self) -> LogEnd {
        self.tx = None;
        let r = match self.writer.take().map(|h| h.join()) {
            Some(Ok(r)) => r,
            _ => Err(SessionError::WriterPanicked),
        };
        let dropped = self.dropped();
        match r {
            Ok(written) => LogEnd {
                written,
                dropped,
                error: None,
            },
            Err(e) => LogEnd {
                written: self.flushed.load(Ordering::Relaxed),
                dropped,
                error: Some(e),
            },
        }
    }
}

/// A session log as read: its header, every whole record, and what was cut off the end.
#[derive(Debug)]
pub struct SessionFile {
    pub header: Header,
    pub records: Vec<Record>,
    /// Bytes after the last whole record (a log cut by a kill or a full disk), and why.
    pub cut: Option<(usize, String)>,
    /// Damaged spans skipped inside the log ([`read_each`]).
    pub damaged: Vec<Damaged>,
}

/// Reads a session log: the header is checked (schema, rate, cycle, follow settings), and a
/// log that ends inside a record (a kill, a full disk) or at an unknown record is read up to
/// its last whole record, with what was cut in [`SessionFile::cut`] (audit H5, M15).
pub fn read(path: &Path) -> Result<SessionFile, SessionError> {
    let mut records = Vec::new();
    let (header, end) = read_each(path, |r| records.push(*r))?;
    Ok(SessionFile {
        header,
        records,
        cut: end.cut,
        damaged: end.damaged,
    })
}

/// The size of a whole record with this tag, or `None` for an unknown tag.
fn record_size(tag: u8) -> Option<usize> {
    let blank = match tag {
        TAG_TICK => Record::Tick(TickLog::default()),
        TAG_TICK_HELD => Record::Tick(TickLog {
            held: Some(SetPoint::default()),
            ..TickLog::default()
        }),
        TAG_MARKERS => Record::Markers(MarkersLog {
            exposure_s: 0.0,
            count: 0,
            positions_m: [[0.0; 3]; MAX_MARKERS],
            valid: [0; MAX_MARKERS],
        }),
        _ => return None,
    };
    let mut v = Vec::new();
    encode(&blank, &mut v);
    Some(v.len())
}

/// A session log opened, its header read and checked.
struct Opened {
    header: Header,
    /// Positioned at the first record.
    r: std::io::BufReader<std::fs::File>,
    /// The record section's byte offset, and the file's size.
    body_start: usize,
    total: usize,
    /// Whether its records carry a checksum (format 2).
    checksummed: bool,
}

/// Opens a session log and reads its checked header.
fn open_log(path: &Path) -> Result<Opened, SessionError> {
    use std::io::BufRead;
    let file = crate::io::open_input(path).map_err(io_error(path, "cannot read"))?;
    let total = file.metadata().map_or(0, |m| m.len() as usize);
    let mut r = std::io::BufReader::with_capacity(1 << 16, file);
    let format = |what: String| SessionError::Format {
        path: path.to_path_buf(),
        what,
    };
    if total == 0 {
        return Err(format(
            "the file is empty: the daemon was stopped before it wrote the log's header".into(),
        ));
    }
    let mut magic = [0u8; MAGIC.len()];
    if r.read_exact(&mut magic).is_err() || (magic != MAGIC && magic != MAGIC_V1) {
        return Err(format("not a robcap session log".into()));
    }
    let checksummed = magic == MAGIC;
    // the header is one JSON line; a megabyte is far more than any header
    let mut line = Vec::new();
    (&mut r)
        .take(1 << 20)
        .read_until(b'\n', &mut line)
        .map_err(io_error(path, "cannot read"))?;
    if line.last() != Some(&b'\n') {
        return Err(format("truncated header".into()));
    }
    let header: Header = serde_json::from_slice(&line[..line.len() - 1])
        .map_err(|e| format(format!("header: {e}")))?;
    if header.schema != super::messages::SCHEMA_VERSION {
        return Err(format(format!(
            "header: schema {} (this robcap reads schema {})",
            header.schema,
            super::messages::SCHEMA_VERSION
        )));
    }
    if !(header.rate_hz.is_finite() && header.rate_hz > 0.0 && header.rate_hz <= 100_000.0) {
        return Err(format(format!(
            "header: rate_hz = {} is not a Mocap rate",
            header.rate_hz
        )));
    }
    if !(header.cycle_s.is_finite() && (1e-3..=0.1).contains(&header.cycle_s)) {
        return Err(format(format!(
            "header: cycle_s = {} is not a robot cycle (1 to 100 ms)",
            header.cycle_s
        )));
    }
    Ok(Opened {
        header,
        r,
        body_start: MAGIC.len() + line.len(),
        total,
        checksummed,
    })
}

/// A session log's checked header alone (the records are not read).
pub fn read_header(path: &Path) -> Result<Header, SessionError> {
    Ok(open_log(path)?.header)
}

/// How a read of a session log ended: the bytes after its last whole record, and why
/// (`cut`), and the damaged spans skipped inside it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadEnd {
    pub cut: Option<(usize, String)>,
    pub damaged: Vec<Damaged>,
}

/// A damaged span of a session log (a bad sector, a block of zeros): `bytes` bytes from byte
/// `at`, after `records_before` whole records. What follows it was read again from the next
/// place where records are whole and their times go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Damaged {
    pub at: usize,
    pub bytes: usize,
    pub records_before: usize,
}

/// Whole records in a row, with times that go on, that end a damaged span.
const RESYNC_RECORDS: usize = 3;

/// The log's bytes from the reading position, read ahead as far as asked.
struct Window<R> {
    r: R,
    buf: Vec<u8>,
    start: usize,
}

impl<R: Read> Window<R> {
    /// The next `n` bytes, fewer at the end of the file.
    fn peek(&mut self, n: usize) -> std::io::Result<&[u8]> {
        if self.buf.len() - self.start < n {
            self.buf.drain(..self.start);
            self.start = 0;
            while self.buf.len() < n {
                let old = self.buf.len();
                self.buf.resize(old + (n - old).max(1 << 16), 0);
                let got = loop {
                    match self.r.read(&mut self.buf[old..]) {
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        other => break other,
                    }
                };
                self.buf.truncate(old + *got.as_ref().unwrap_or(&0));
                if got? == 0 {
                    break;
                }
            }
        }
        let end = (self.start + n).min(self.buf.len());
        Ok(&self.buf[self.start..end])
    }
    fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.buf.len());
    }
}

/// The record at the start of `bytes`, if it is whole, of a known kind, its checksum right
/// (`checksummed`: `sizes` then count its bytes) and decodes; with its size. `Err(true)`: a
/// known kind cut short by the end of `bytes`.
fn record_in(
    bytes: &[u8],
    sizes: &[Option<usize>; 4],
    checksummed: bool,
) -> Result<(Record, usize), bool> {
    let tag = *bytes.first().ok_or(false)?;
    let size = sizes.get(tag as usize).copied().flatten().ok_or(false)?;
    let whole = bytes.get(..size).ok_or(true)?;
    if checksummed {
        let (fields, crc) = whole.split_at(size - CRC_BYTES);
        if crc32fast::hash(fields).to_le_bytes() != crc {
            return Err(false);
        }
    }
    let rec = decode(&mut Cursor { b: whole, at: 0 }).ok_or(false)?;
    Ok((rec, size))
}

/// The time a record was taken at (a tick's clock, a frame's exposure), if it is one a
/// daemon writes: finite, and its flags and counts in range.
fn plausible_time(rec: &Record, bytes: &[u8]) -> Option<f64> {
    match rec {
        Record::Tick(t) => {
            let flags_ok = bytes.get(9..11)?.iter().all(|b| *b <= 1);
            (flags_ok && t.now_s.is_finite() && t.n_markers <= MAX_MARKERS).then_some(t.now_s)
        }
        Record::Markers(m) => {
            (m.exposure_s.is_finite() && m.count <= MAX_MARKERS && m.valid.iter().all(|v| *v <= 1))
                .then_some(m.exposure_s)
        }
    }
}

/// Streams a session log record by record (a long session is never held in memory whole:
/// audit L10), with the checks of [`read`]; returns the header and how the read ended.
/// A record of no known kind inside the log (a bad sector, a block of zeros), or of contents
/// no daemon writes ([`plausible_time`]: a damaged kind byte makes one) is damage: the
/// bytes up to the next place where [`RESYNC_RECORDS`] whole records in a row have times
/// that go on from the last ones read are skipped and reported, and reading goes on there,
/// so what follows the damage is not lost. A record whose checksum is wrong is damage too;
/// in a log of the first format, without checksums, damage inside a record's values that
/// leaves its kind byte whole and its contents plausible is not seen.
pub fn read_each(
    path: &Path,
    mut each: impl FnMut(&Record),
) -> Result<(Header, ReadEnd), SessionError> {
    let Opened {
        header,
        r,
        body_start,
        total,
        checksummed,
    } = open_log(path)?;
    let (mut at, mut n) = (body_start, 0usize);
    let crc = if checksummed { CRC_BYTES } else { 0 };
    let sizes: [Option<usize>; 4] =
        std::array::from_fn(|tag| record_size(tag as u8).map(|n| n + crc));
    let max = sizes.iter().flatten().copied().max().unwrap_or(1);
    let mut w = Window {
        r,
        buf: Vec::with_capacity(1 << 17),
        start: 0,
    };
    let mut end = ReadEnd::default();
    // the last tick time and exposure read: a resynchronised run must go on from them (the
    // last, not the largest: one damaged time read as plausible must not block every later
    // resynchronisation)
    let mut last = [f64::NEG_INFINITY; 2];
    let io = |e| io_error(path, "cannot read")(e);
    loop {
        let bytes = w.peek(max).map_err(io)?;
        if bytes.is_empty() {
            return Ok((header, end));
        }
        let cut = |why: &str| {
            Some((
                total.saturating_sub(at),
                format!(
                    "record {} at byte {at} is {why}; {n} whole records were read before it",
                    n + 1
                ),
            ))
        };
        let why = match record_in(bytes, &sizes, checksummed) {
            Ok((rec, size)) => match plausible_time(&rec, bytes) {
                Some(t) => {
                    last[matches!(rec, Record::Markers(_)) as usize] = t;
                    each(&rec);
                    w.consume(size);
                    at += size;
                    n += 1;
                    continue;
                }
                // a kind byte that damage made (or left) with contents no daemon writes
                None => "not one a daemon writes (a time that is not finite, or a flag or count out of range)",
            },
            Err(true) => {
                end.cut = cut("truncated");
                return Ok((header, end));
            }
            Err(false) if bytes.starts_with(MAGIC) || bytes.starts_with(MAGIC_V1) => {
                // two logs joined (`cat a.log b.log`): say where the second begins
                let why = format!(
                    "the start of another session log (two logs joined: `tail -c +{}` of this \
                     file is the next one)",
                    at + 1
                );
                end.cut = cut(&why);
                return Ok((header, end));
            }
            Err(false) => "of an unknown kind",
        };
        // damage: look for the next run of whole records whose times go on
        let (from, mut skipped) = (at, 0usize);
        let resumed = loop {
            w.consume(1);
            skipped += 1;
            let ahead = w.peek(RESYNC_RECORDS * max).map_err(io)?;
            if ahead.is_empty() {
                break false;
            }
            let (mut off, mut times, mut whole) = (0usize, last, 0usize);
            while whole < RESYNC_RECORDS {
                let Ok((rec, size)) = record_in(&ahead[off..], &sizes, checksummed) else {
                    break;
                };
                let k = matches!(rec, Record::Markers(_)) as usize;
                match plausible_time(&rec, &ahead[off..]) {
                    Some(t) if t >= times[k] => times[k] = t,
                    _ => break,
                }
                (off, whole) = (off + size, whole + 1);
                if off == ahead.len() {
                    break;
                }
            }
            // enough whole records in a row, or every one left to the end of the file
            if whole == RESYNC_RECORDS || (whole > 0 && off == ahead.len()) {
                break true;
            }
        };
        if !resumed {
            end.cut = cut(why);
            return Ok((header, end));
        }
        end.damaged.push(Damaged {
            at: from,
            bytes: skipped,
            records_before: n,
        });
        at += skipped;
    }
}

fn warn_read(path: &Path, cut: &Option<(usize, String)>, damaged: &[Damaged]) {
    for d in damaged {
        tracing::warn!(
            "{}: {} damaged bytes at byte {} (after {} whole records) were skipped; reading \
             went on after them",
            path.display(),
            d.bytes,
            d.at,
            d.records_before
        );
    }
    if let Some((bytes, why)) = cut {
        tracing::warn!(
            "{}: the last {bytes} bytes were not read: {why}",
            path.display()
        );
    }
}

/// What [`replay`] checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Replayed {
    pub ticks: usize,
    pub marker_frames: usize,
}

/// Feeds every logged tick back through a controller built from the log's settings on `rig`
/// and checks that each set-point is the logged one, bit for bit.
pub fn replay(path: &Path, rig: &crate::config::rig::Rig) -> Result<Replayed, SessionError> {
    let SessionFile {
        header,
        mut records,
        cut,
        damaged,
    } = read(path)?;
    if let Some(d) = damaged.first() {
        // the controller's state across the damage is lost: the ticks after it cannot be
        // reproduced bit for bit
        tracing::warn!(
            "{}: replaying the {} records before the damaged bytes at byte {}; those after \
             them cannot be replayed bit for bit (the controller's state across them is lost)",
            path.display(),
            d.records_before,
            d.at
        );
        records.truncate(d.records_before);
    }
    warn_read(path, &cut, &damaged);
    if !records.iter().any(|r| matches!(r, Record::Tick(_))) {
        return Err(SessionError::Format {
            path: path.to_path_buf(),
            what: "the log holds no tick: nothing to replay".into(),
        });
    }
    if rig.cycle_s != header.cycle_s {
        return Err(SessionError::CycleDiffers {
            path: path.to_path_buf(),
            rig: rig.path.clone(),
            logged_s: header.cycle_s,
            rig_s: rig.cycle_s,
        });
    }
    let mut ctl = rig.controller(header.follow.clone());
    let mut done = Replayed {
        ticks: 0,
        marker_frames: 0,
    };
    let mut samples = Vec::with_capacity(MAX_MARKERS);
    for r in &records {
        match r {
            Record::Tick(t) => {
                samples.clear();
                samples.extend(t.markers());
                let rep = ctl.step(&crate::control::TickInputs {
                    now: t.now_s,
                    markers: &samples,
                    robot: t.robot,
                    enable: t.enable,
                    held: t.held,
                });
                if rep.setpoint != t.setpoint {
                    return Err(SessionError::Mismatch {
                        path: path.to_path_buf(),
                        rig: rig.path.clone(),
                        tick: done.ticks + 1,
                        now_s: t.now_s,
                        logged: Box::new(t.setpoint),
                        replayed: Box::new(rep.setpoint),
                    });
                }
                done.ticks += 1;
            }
            Record::Markers(_) => done.marker_frames += 1,
        }
    }
    Ok(done)
}

/// The log's marker frames in the global frame F as a recording (labels `M0`, `M1`, … at the
/// Mocap's rate; a marker not seen in a frame is missing).
pub fn to_recording(path: &Path) -> Result<crate::core::recording::Recording, SessionError> {
    use crate::core::recording::Recording;
    // two passes over the file: the marker count, then the frames
    // and the span of the ticks: a frame is exposed while the daemon ticks. Each pair of
    // ticks in a row counts at the earlier of its times for the end and the later for the
    // start, so that one damaged tick time cannot move either (two in a row must agree).
    let (mut count, mut prev_tick, mut ticks) = (0usize, None::<f64>, None::<(f64, f64)>);
    let (header, end) = read_each(path, |r| match r {
        Record::Markers(m) => count = count.max(m.count.min(MAX_MARKERS)),
        Record::Tick(t) => {
            if let Some(p) = prev_tick {
                let (lo, hi) = (p.max(t.now_s), p.min(t.now_s));
                if lo.is_finite() && hi.is_finite() {
                    ticks = Some(ticks.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
                }
            }
            prev_tick = Some(t.now_s);
        }
    })?;
    warn_read(path, &end.cut, &end.damaged);
    if count == 0 {
        return Err(SessionError::Format {
            path: path.to_path_buf(),
            what: "the log holds no marker frame".into(),
        });
    }
    let labels: Vec<String> = (0..count).map(|k| format!("M{k}")).collect();
    let rec = Recording::new(header.rate_hz, labels);
    let mut placer = Placer {
        rate_hz: header.rate_hz,
        ticks,
        rec,
        frame: vec![None; count],
        missing: vec![None; count],
        first: None,
        last: None,
        pending: None,
        absent: 0,
        out_of_place: 0,
    };
    read_each(path, |r| {
        if let Record::Markers(m) = r {
            placer.take(m);
        }
    })?;
    let (rec, absent, out_of_place) = placer.finish();
    if absent > 0 || out_of_place > 0 {
        tracing::warn!(
            "{}: {absent} frames missing from the log (lost to damage, dropped by its \
             writer, or the Mocap was silent) are left empty; {out_of_place} frames out of \
             place (a repeated or damaged exposure time) were left out",
            path.display()
        );
    }
    Ok(rec)
}

/// Places a session log's marker frames, in the order read, at their exposures (for
/// [`to_recording`]).
///
/// A frame more than a frame's period and a half after the last one placed leaves the frames
/// between missing (dropped by the daemon's writer, a Mocap that paused), so the frames after
/// keep their times. A frame no later than the last one placed (a repeated or damaged
/// exposure time), or exposed outside the log's ticks (after the last, or `PAST_S` before
/// the first: a damaged time, which filled up to would ask for any number of empty frames),
/// is left out and counted; no gap is filled longer than the ticks span (`MAX_GAP_S` in a
/// log with fewer than two ticks).
///
/// A frame that jumps ahead, and the first frame, wait (`pending`) for the next frame to go
/// on from them: a damaged exposure time that jumped ahead is followed by frames earlier than
/// it, and placed it would leave out every one of them up to its time. A frame earlier than
/// the one waiting but not than the last placed means the waiting one jumped ahead; one
/// earlier than the last placed is the damaged one itself. A first frame the next does not
/// go on from, or further before it than the log is long, is left out. (Checksums make a
/// damaged time rare: this is for logs of the first format, and for times that are wrong
/// although written so.)
struct Placer {
    rate_hz: f64,
    /// The first and last tick times, as two ticks in a row agree on them.
    ticks: Option<(f64, f64)>,
    rec: crate::core::recording::Recording,
    frame: Vec<Option<crate::core::recording::Sample>>,
    missing: Vec<Option<crate::core::recording::Sample>>,
    first: Option<f64>,
    last: Option<f64>,
    pending: Option<MarkersLog>,
    absent: usize,
    out_of_place: usize,
}

impl Placer {
    fn take(&mut self, m: &MarkersLog) {
        let t = m.exposure_s;
        let (start, end) = match self.ticks {
            Some((a, b)) => (a - PAST_S, b + FUTURE_S),
            None => (f64::NEG_INFINITY, self.first.unwrap_or(t) + MAX_GAP_S),
        };
        if !(start..=end).contains(&t) {
            self.out_of_place += 1;
            return;
        }
        // no gap between two frames is longer than the log
        let max_gap = self
            .ticks
            .map_or(MAX_GAP_S, |(a, b)| b - a + PAST_S + FUTURE_S);
        if let Some(p) = self.pending.take() {
            let goes_on = t > p.exposure_s
                // a first frame further before the next than the log is long is damaged
                && (self.last.is_some() || t - p.exposure_s <= max_gap);
            if goes_on {
                self.place(&p);
            } else if t == p.exposure_s || self.last.is_some_and(|l| t <= l) {
                // a repeat, or earlier than the last placed (this one is damaged): the
                // waiting frame waits on
                self.pending = Some(p);
                self.out_of_place += 1;
                return;
            } else {
                // the waiting frame jumped ahead (or, the first, is out of line with the next)
                self.out_of_place += 1;
            }
        }
        let gap = self.last.map_or(1.0, |l| (t - l) * self.rate_hz);
        if !(gap > 0.0 && gap <= max_gap * self.rate_hz) {
            self.out_of_place += 1;
        } else if self.last.is_none() || gap >= 1.5 {
            self.pending = Some(*m);
        } else {
            self.place(m);
        }
    }

    fn place(&mut self, m: &MarkersLog) {
        use crate::core::recording::Sample;
        let gap = self.last.map_or(1.0, |l| (m.exposure_s - l) * self.rate_hz);
        if gap >= 1.5 {
            for _ in 1..gap.round() as usize {
                self.rec.push_frame(&self.missing);
                self.absent += 1;
            }
        }
        self.first.get_or_insert(m.exposure_s);
        self.last = Some(m.exposure_s);
        for (k, slot) in self.frame.iter_mut().enumerate() {
            let finite = m.positions_m[k].iter().all(|v| v.is_finite());
            *slot = (k < m.count && m.valid[k] == 1 && finite).then(|| Sample {
                position: Vector3::from(m.positions_m[k]),
                residual: 0.0,
            });
        }
        self.rec.push_frame(&self.frame);
    }

    /// The recording, the frames left empty between those placed, and those left out.
    fn finish(mut self) -> (crate::core::recording::Recording, usize, usize) {
        if let Some(p) = self.pending.take() {
            self.place(&p);
        }
        (self.rec, self.absent, self.out_of_place)
    }
}

/// How far past its first frame [`to_recording`] fills a log with fewer than two ticks (s):
/// ten minutes, 600 000 frames at 1 kHz.
const MAX_GAP_S: f64 = 600.0;
/// How far after the last tick a frame may be exposed (s): the daemon takes frames stamped
/// up to 10 ms ahead of its clock (`FUTURE_TOLERANCE_NS`), and the bound is the last tick
/// but one (a cycle earlier).
const FUTURE_S: f64 = 0.1;
/// How long before the first tick a frame may be exposed (s): the daemon receives only
/// frames published after it started (no history), a Mocap's latency later.
const PAST_S: f64 = 1.0;
