//! The CODA RTnet bridge's decisions, without I/O: which datagram is taken, each frame's
//! exposure in the host's clock from the device tick, and the `MarkerFrame` it becomes.
//! The shell is `ipc::coda` (`robcap coda-bridge`); the wire format `io::coda`.

use ::core::net::IpAddr;

use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use crate::config::coda::CodaConfig;
use crate::core::stats::{percentiles, Percentiles};
use crate::io::coda::{decode, detect, ByteOrder, CodaError, Payload};
use crate::ipc::messages::{MarkerFrame, MAX_MARKERS};

/// Maps device ticks to the host's CLOCK_MONOTONIC: exposure = offset + tick × period −
/// latency, the offset tracking the lower envelope of (arrival − tick × period) — the
/// fastest delivery seen, which jitter can only delay — with a slow upward leak, so that a
/// clock drifting either way is followed. Exposures never move backwards.
#[derive(Debug, Clone)]
pub struct TickClock {
    period_ns: f64,
    latency_ns: f64,
    offset_ns: Option<f64>,
    first: Option<(f64, u64)>,
    last_exposure: u64,
    last_arrival: Option<u64>,
    far: u32,
    /// Times the mapping started afresh on its own (ten frames far off it).
    pub resets: u64,
}

/// Of the excess of a sample over the envelope, the share taken each frame: follows a
/// drift of up to ~1e-3 of the excess per frame, ignores single late arrivals.
const LEAK: f64 = 1e-3;
/// Above the envelope by more than this, a frame is not late but mapped wrongly.
const FAR_NS: f64 = 100e6;

impl TickClock {
    pub fn new(tick_s: f64, latency_s: f64) -> Self {
        Self {
            period_ns: tick_s * 1e9,
            latency_ns: latency_s * 1e9,
            offset_ns: None,
            first: None,
            last_exposure: 0,
            last_arrival: None,
            far: 0,
            resets: 0,
        }
    }

    /// Starts afresh (the device's tick restarted).
    pub fn reset(&mut self) {
        self.offset_ns = None;
        self.first = None;
        self.far = 0;
    }

    /// The exposure of `tick`, given its datagram arrived at `arrival_ns`.
    pub fn exposure(&mut self, tick: u32, arrival_ns: u64) -> u64 {
        let t_dev = tick as f64 * self.period_ns;
        let sample = arrival_ns as f64 - t_dev;
        // ten frames in a row far above the envelope, arriving at the device's pace: the
        // tick no longer maps as it did (a restart, a jump back), not jitter — start afresh.
        // Frames read back to back (a queue: this process was paused) arrived earlier than
        // read, and say nothing of the mapping: they neither count nor clear the run, nor
        // raise the envelope.
        let paced = self
            .last_arrival
            .is_none_or(|a| arrival_ns.saturating_sub(a) as f64 >= 0.5 * self.period_ns);
        self.last_arrival = Some(arrival_ns);
        match self.offset_ns {
            Some(o) if sample - o > FAR_NS => self.far += paced as u32,
            _ => self.far = 0,
        }
        if self.far >= 10 {
            self.reset();
            self.resets += 1;
        }
        let offset = match self.offset_ns {
            Some(o) if sample < o => sample,
            // a queued frame's lateness is the pause's, not the clocks' drift
            Some(o) if !paced => o,
            Some(o) => o + LEAK * (sample - o),
            None => sample,
        };
        self.offset_ns = Some(offset);
        self.first.get_or_insert((offset, arrival_ns));
        let e = (offset + t_dev - self.latency_ns).max(0.0) as u64;
        let e = e.max(self.last_exposure + 1).min(arrival_ns);
        self.last_exposure = e;
        e
    }

    /// The estimated offset (host ns at tick 0, before the latency) and the drift of the
    /// device clock against the host's since the first frame (ppm).
    pub fn estimate(&self, now_ns: u64) -> (Option<f64>, Option<f64>) {
        let drift = match (self.offset_ns, self.first) {
            (Some(o), Some((o0, t0))) if now_ns > t0 + 1_000_000_000 => {
                Some((o - o0) / (now_ns - t0) as f64 * 1e6)
            }
            _ => None,
        };
        (self.offset_ns, drift)
    }
}

/// Why a datagram did not become a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drop {
    Foreign(IpAddr),
    Malformed(CodaError),
    /// An ID this bridge does not use (ADC16, CALCFLOAT32, another device's).
    NotMarkers,
    OtherUnit(u32),
    /// The same (device, page, tick) again (external sync), or an older tick.
    RepeatedTick,
}

/// What the shell should log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    ByteOrder(ByteOrder),
    /// The first datagram dropped for this reason.
    Dropped(Drop),
    /// The device's tick went far back: a restarted server; the clock starts afresh.
    TickRestart {
        from: u32,
        to: u32,
    },
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Counts {
    pub datagrams: u64,
    pub frames: u64,
    pub foreign: u64,
    pub malformed: u64,
    pub unknown_packets: u64,
    pub not_markers: u64,
    pub other_unit: u64,
    pub repeated_ticks: u64,
    /// The tick went back after a silence, or far back: a restarted server.
    pub tick_restarts: u64,
    /// The tick clock started afresh because ten frames in a row were far off it.
    pub clock_resets: u64,
}

pub struct Bridge {
    cfg: CodaConfig,
    order: Option<ByteOrder>,
    clock: TickClock,
    last_tick: Option<u32>,
    /// CX1 record index (ID − 1) → MarkerFrame slot.
    slots: [(usize, usize); MAX_MARKERS],
    n_slots: usize,
    rotation: Rotation3<f64>,
    sequence: u64,
    counts: Counts,
    told: u16,
    events: [Option<Event>; 4],
    last_arrival: Option<u64>,
    gaps_us: Vec<f64>,
}

impl Bridge {
    pub fn new(cfg: CodaConfig, record: usize) -> Self {
        let mut slots = [(0, 0); MAX_MARKERS];
        let n_slots = cfg.markers.len().min(MAX_MARKERS);
        for (k, (id, _)) in cfg.markers.iter().take(n_slots).enumerate() {
            slots[k] = (*id as usize - 1, k);
        }
        Self {
            order: cfg.byte_order,
            clock: TickClock::new(cfg.tick_s, cfg.latency_s),
            rotation: cfg.rotation,
            cfg,
            last_tick: None,
            slots,
            n_slots,
            sequence: 0,
            counts: Counts::default(),
            told: 0,
            events: [None; 4],
            last_arrival: None,
            gaps_us: Vec::with_capacity(record),
        }
    }

    fn tell(&mut self, e: Event) {
        if let Some(s) = self.events.iter_mut().find(|s| s.is_none()) {
            *s = Some(e);
        }
    }

    fn drop(&mut self, d: Drop) -> Option<MarkerFrame> {
        let bit = match d {
            Drop::Foreign(_) => 1,
            Drop::Malformed(CodaError::UnknownPacket(_)) => 2,
            Drop::Malformed(_) => 4,
            Drop::NotMarkers => 8,
            Drop::OtherUnit(_) => 16,
            Drop::RepeatedTick => 32,
        };
        if self.told & bit == 0 {
            self.told |= bit;
            self.tell(Event::Dropped(d));
        }
        None
    }

    /// A datagram from `from`, arrived at `arrival_ns`: the frame to publish, if any.
    pub fn datagram(&mut self, d: &[u8], from: IpAddr, arrival_ns: u64) -> Option<MarkerFrame> {
        self.counts.datagrams += 1;
        if from != self.cfg.server {
            self.counts.foreign += 1;
            return self.drop(Drop::Foreign(from));
        }
        let order = match self.order {
            Some(o) => o,
            None => match detect(d) {
                Some(o) => {
                    self.order = Some(o);
                    self.tell(Event::ByteOrder(o));
                    o
                }
                None => {
                    self.counts.malformed += 1;
                    return self.drop(Drop::Malformed(CodaError::NoByteOrder));
                }
            },
        };
        let p = match decode(d, order) {
            Ok(p) => p,
            Err(e @ CodaError::UnknownPacket(_)) => {
                self.counts.unknown_packets += 1;
                return self.drop(Drop::Malformed(e));
            }
            Err(e) => {
                self.counts.malformed += 1;
                return self.drop(Drop::Malformed(e));
            }
        };
        let Payload::Markers(markers) = p.payload else {
            self.counts.not_markers += 1;
            return self.drop(Drop::NotMarkers);
        };
        if p.header.device != self.cfg.device {
            self.counts.not_markers += 1;
            return self.drop(Drop::NotMarkers);
        }
        if p.header.page != self.cfg.unit {
            self.counts.other_unit += 1;
            return self.drop(Drop::OtherUnit(p.header.page));
        }
        let tick = p.header.tick;
        if let Some(last) = self.last_tick {
            if tick <= last {
                // far back, or back after a silence: the server restarted its tick; near
                // and in the stream's flow: a repeat or a reordering
                let silent = self
                    .last_arrival
                    .is_some_and(|a| arrival_ns.saturating_sub(a) > 200_000_000);
                if (last - tick) as f64 > self.cfg.rate_hz || silent {
                    self.counts.tick_restarts += 1;
                    self.clock.reset();
                    self.tell(Event::TickRestart {
                        from: last,
                        to: tick,
                    });
                } else {
                    self.counts.repeated_ticks += 1;
                    return self.drop(Drop::RepeatedTick);
                }
            }
        }
        self.last_tick = Some(tick);
        if let Some(prev) = self.last_arrival {
            if self.gaps_us.len() < self.gaps_us.capacity() {
                self.gaps_us
                    .push(arrival_ns.saturating_sub(prev) as f64 * 1e-3);
            }
        }
        self.last_arrival = Some(arrival_ns);
        let mut f = MarkerFrame::empty();
        f.count = self.n_slots as u32;
        f.exposure_ns = self.clock.exposure(tick, arrival_ns);
        self.sequence += 1;
        f.sequence = self.sequence;
        for &(record, slot) in &self.slots[..self.n_slots] {
            if let Some(pos) = markers.get(record).and_then(|m| m.position_mm) {
                let v = self.rotation
                    * Vector3::new(pos[0] as f64, pos[1] as f64, pos[2] as f64)
                    * 1e-3;
                f.positions_m[slot] = [v.x, v.y, v.z];
                f.valid[slot] = 1;
            }
        }
        self.counts.frames += 1;
        Some(f)
    }

    pub fn events(&mut self) -> impl Iterator<Item = Event> + '_ {
        self.events.iter_mut().filter_map(Option::take)
    }

    pub fn counts(&self) -> Counts {
        Counts {
            clock_resets: self.clock.resets,
            ..self.counts
        }
    }

    pub fn byte_order(&self) -> Option<ByteOrder> {
        self.order
    }

    pub fn clock(&self) -> &TickClock {
        &self.clock
    }

    /// Inter-arrival of the frames taken (µs).
    pub fn inter_arrival(&mut self) -> Percentiles {
        percentiles(&mut self.gaps_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::coda::{encode_ext, Header, MarkerOut, PACKET_3DRESULT_EXT};
    use std::net::Ipv4Addr;

    const SERVER: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);
    const MS: u64 = 1_000_000;

    fn bridge() -> Bridge {
        let cfg = crate::config::coda::load_coda(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/coda.toml"),
        )
        .unwrap();
        Bridge::new(cfg, 1000)
    }

    fn datagram(tick: u32, page: u32, order: ByteOrder, p: Option<[f32; 3]>) -> Vec<u8> {
        let mut out = Vec::new();
        encode_ext(
            &mut out,
            order,
            Header {
                device: 1,
                packet: PACKET_3DRESULT_EXT,
                tick,
                page,
            },
            &[MarkerOut {
                position_mm: p,
                intensities: &[90, 90, 90],
                residuals_um: &[],
            }],
            [0; 4],
        );
        out
    }

    #[test]
    fn a_frame_in_metres_with_its_exposure_from_the_tick() {
        let mut b = bridge();
        let t0 = 1_000 * MS;
        let f = b
            .datagram(
                &datagram(100, 0, ByteOrder::Little, Some([100.0, -50.0, 3000.0])),
                SERVER,
                t0,
            )
            .unwrap();
        assert_eq!(b.byte_order(), Some(ByteOrder::Little), "detected");
        assert_eq!(f.count, 1);
        assert_eq!(f.valid[0], 1);
        assert!(
            (f.positions_m[0][0] - 0.1).abs() < 1e-9 && (f.positions_m[0][2] - 3.0).abs() < 1e-9
        );
        // the first frame: exposure = arrival − latency (10 ms)
        assert_eq!(f.exposure_ns, t0 - 10 * MS);
        // jittered arrivals (0–3 ms late): exposures stay on the 10 ms grid of the ticks
        let jitter = [0, 3, 1, 2, 0, 3, 0, 1];
        for (k, j) in jitter.iter().enumerate() {
            let tick = 101 + k as u32;
            let arrival = t0 + (k as u64 + 1) * 10 * MS + j * MS;
            let f = b
                .datagram(
                    &datagram(tick, 0, ByteOrder::Little, Some([0.0; 3])),
                    SERVER,
                    arrival,
                )
                .unwrap();
            let want = t0 - 10 * MS + (k as u64 + 1) * 10 * MS;
            assert!(
                f.exposure_ns.abs_diff(want) < MS / 100,
                "tick {tick}: {} vs {want}",
                f.exposure_ns
            );
        }
    }

    #[test]
    fn repeated_older_foreign_other_unit_and_garbage_are_dropped_and_counted() {
        let mut b = bridge();
        let d = |t, page| datagram(t, page, ByteOrder::Big, Some([1.0; 3]));
        assert!(b.datagram(&d(10, 0), SERVER, 100 * MS).is_some());
        assert!(
            b.datagram(&d(10, 0), SERVER, 101 * MS).is_none(),
            "repeated tick"
        );
        assert!(
            b.datagram(&d(9, 0), SERVER, 102 * MS).is_none(),
            "older tick"
        );
        assert!(
            b.datagram(&d(11, 1), SERVER, 103 * MS).is_none(),
            "another unit"
        );
        let other = IpAddr::V4(Ipv4Addr::new(10, 1, 1, 1));
        assert!(b.datagram(&d(12, 0), other, 104 * MS).is_none());
        assert!(b
            .datagram(b"garbage!garbage!garbage", SERVER, 105 * MS)
            .is_none());
        let c = b.counts();
        assert_eq!(
            (c.frames, c.repeated_ticks, c.other_unit, c.foreign),
            (1, 2, 1, 1)
        );
        assert_eq!(c.malformed + c.unknown_packets, 1, "the garbage: {c:?}");
        let told: Vec<Event> = b.events().collect();
        assert_eq!(told.len(), 4, "{told:?}"); // repeated, other unit, foreign, malformed
    }

    #[test]
    fn a_restarted_tick_resets_the_clock_and_a_jump_forward_is_taken() {
        let mut b = bridge();
        let d = |t| datagram(t, 0, ByteOrder::Big, Some([1.0; 3]));
        for k in 0..50u32 {
            b.datagram(&d(5000 + k), SERVER, (1000 + 10 * k as u64) * MS)
                .unwrap();
        }
        // the server restarts: tick 0 again, 2 s later
        let f = b.datagram(&d(0), SERVER, 3490 * MS).unwrap();
        assert_eq!(b.counts().tick_restarts, 1);
        assert_eq!(f.exposure_ns, 3480 * MS, "arrival − latency, a fresh clock");
        let g = b.datagram(&d(1), SERVER, 3500 * MS).unwrap();
        assert!(g.exposure_ns > f.exposure_ns);
        // a jump forward (a lost stretch): taken, exposure still from the arrival
        let h = b.datagram(&d(10_000), SERVER, 3510 * MS).unwrap();
        assert!(h.exposure_ns <= 3510 * MS && h.exposure_ns > g.exposure_ns);
    }

    /// The bridge paused 0.3 s: thirty datagrams queue, and are read back to back. Their
    /// exposures still come from the device's ticks, and the clock does not start afresh.
    /// (Before, ten of them far above the envelope reset it: the rest of the queue was
    /// stamped up to 0.2 s late, as if just exposed.) A real remap, at the device's pace,
    /// still resets it.
    #[test]
    fn a_queue_read_after_a_pause_keeps_its_true_exposures() {
        // 100 Hz, datagrams 1 ms after the exposure (the configured latency)
        let mut c = TickClock::new(0.01, 0.001);
        let truth = |k: u32| (1000 + 10 * k as u64) * MS;
        for k in 0..100 {
            assert_eq!(c.exposure(k, truth(k) + MS), truth(k));
        }
        // ticks 100..130 exposed on time, all read at 1.3 s + 20 µs apart
        for k in 100..130 {
            let read = truth(130) + (k - 100) as u64 * 20_000;
            let e = c.exposure(k, read);
            assert!(e.abs_diff(truth(k)) < MS, "tick {k}: {e} vs {}", truth(k));
        }
        assert_eq!(c.resets, 0);
        for k in 130..140 {
            assert!(c.exposure(k, truth(k) + MS).abs_diff(truth(k)) < MS);
        }
        // the same excess at the device's pace: the tick maps elsewhere now
        for k in 140..150 {
            c.exposure(k, truth(k) + 500 * MS);
        }
        assert_eq!(c.resets, 1);
    }

    #[test]
    fn unseen_and_non_finite_markers_are_not_valid() {
        let mut b = bridge();
        let f = b
            .datagram(&datagram(1, 0, ByteOrder::Big, None), SERVER, 100 * MS)
            .unwrap();
        assert_eq!(f.valid[0], 0);
        let f = b
            .datagram(
                &datagram(2, 0, ByteOrder::Big, Some([f32::NAN, 0.0, 0.0])),
                SERVER,
                110 * MS,
            )
            .unwrap();
        assert_eq!(f.valid[0], 0);
    }
}
