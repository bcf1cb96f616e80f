//! The CODA RTnet processes: `robcap coda-bridge` (UDP from the RTnet server → the marker
//! service) and the CX1 side of `robcap sim-coda` ([`CodaSink`], used by the simulated
//! Mocap). The decisions are in [`crate::coda`], the wire format in [`crate::io::coda`].

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::time::Duration;

use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use super::messages::*;
use super::{clean_dead_nodes, node, publisher, readable, IpcError, IpcResult, Role};
use crate::coda::{Bridge, Counts, Drop, Event};
use crate::config::coda::CodaConfig;
use crate::core::stats::{percentiles, Percentiles};
use crate::io::coda::{
    encode_ext, ByteOrder, Header, MarkerOut, MAX_DATAGRAM, PACKET_3DRESULT_EXT,
};

/// What `coda-bridge --summary` writes.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeSummary {
    #[serde(flatten)]
    pub counts: Counts,
    /// Frames taken while no daemon's marker service existed (not published).
    pub frames_unpublished: u64,
    pub byte_order: Option<ByteOrder>,
    /// Decoded frame rate over the session (Hz).
    pub decoded_rate_hz: f64,
    pub inter_arrival_us: Percentiles,
    /// Datagram receipt → marker frame published (µs): the bridge's own time.
    pub receipt_to_publish_us: Percentiles,
    /// Host ns at tick 0 (before the latency), and the device clock's drift (ppm).
    pub clock_offset_ns: Option<f64>,
    pub clock_drift_ppm: Option<f64>,
    /// The marker map: slot k of `MarkerFrame` is CX1 marker `id`, named `label`; slot 0 is
    /// the one followed.
    pub markers: Vec<SlotSummary>,
}

/// One slot of the marker map in [`BridgeSummary`].
#[derive(Debug, Clone, Serialize)]
pub struct SlotSummary {
    pub slot: usize,
    pub id: u16,
    pub label: String,
}

fn udp_error(what: &str, addr: impl std::fmt::Display) -> impl FnOnce(std::io::Error) -> IpcError {
    let what = format!("{what} {addr}");
    move |e| IpcError::Udp {
        what,
        detail: e.to_string(),
    }
}

fn log(e: Event) {
    match e {
        Event::ByteOrder(o) => {
            tracing::info!(?o, "byte order detected from the first consistent datagram")
        }
        Event::Dropped(Drop::Foreign(ip)) => tracing::warn!(
            %ip,
            "a datagram from {ip}, not the configured RTnet server: ignored (later ones only counted)"
        ),
        Event::Dropped(Drop::Malformed(e)) => {
            tracing::warn!("a datagram dropped: {e} (later ones only counted)")
        }
        Event::Dropped(Drop::NotMarkers) => tracing::info!(
            "a datagram that is not the CX1's 3D markers (ADC, another device): skipped (later ones only counted)"
        ),
        Event::Dropped(Drop::OtherUnit(u)) => tracing::info!(
            unit = u,
            "a packet of another CX1 unit: not the configured one (later ones only counted)"
        ),
        Event::Dropped(Drop::RepeatedTick) => tracing::info!(
            "a repeated or older tick dropped (external sync, or a reordered datagram; later ones only counted)"
        ),
        Event::TickRestart { from, to } => tracing::warn!(
            from,
            to,
            "the CX1's tick went back from {from} to {to}: a restarted server; the clock starts afresh"
        ),
    }
}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run_bridge(
    cfg: &CodaConfig,
    prefix: &str,
    summary: Option<PathBuf>,
) -> IpcResult<BridgeSummary> {
    super::ignore_hangup();
    clean_dead_nodes();
    let socket = UdpSocket::bind(cfg.listen).map_err(udp_error("cannot listen on", cfg.listen))?;
    let size = cfg.receive_buffer_bytes as libc::c_int;
    // SAFETY: setsockopt on our socket with a valid int.
    let r = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &size as *const libc::c_int as *const libc::c_void,
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r != 0 {
        tracing::warn!(
            "the receive buffer of {size} bytes was refused: {}",
            std::io::Error::last_os_error()
        );
    }
    let names = ServiceNames::new(prefix);
    let node = node("robcap-coda-bridge")?;
    let mut bridge = Bridge::new(cfg.clone(), 1 << 20);
    tracing::info!(listen = %cfg.listen, server = %cfg.server, rate_hz = cfg.rate_hz, order = ?cfg.byte_order, prefix, "CODA bridge ready");
    for (slot, (id, label)) in cfg.markers.iter().enumerate() {
        let role = if slot == 0 { " (followed)" } else { "" };
        tracing::info!("marker slot {slot}{role}: CX1 marker {id}, {label}");
    }
    let mut out: Option<
        iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, MarkerFrame, ()>,
    > = None;
    let mut last_try = 0u64;
    let mut said = false;
    let mut unpublished = 0u64;
    let mut publish_us: Vec<f64> = Vec::with_capacity(1 << 20);
    let mut buf = vec![0u8; MAX_DATAGRAM + 1];
    let (mut first, mut last) = (None::<u64>, 0u64);
    // on a termination request, what already arrived is still taken, then the loop ends
    let mut stopping = false;
    loop {
        let wait = if stopping { 0 } else { 100_000_000 };
        if !readable(socket.as_raw_fd(), wait) {
            if stopping {
                break;
            }
        } else {
            if let Ok((n, from)) = socket.recv_from(&mut buf) {
                let arrival = monotonic_ns();
                if let Some(f) = bridge.datagram(&buf[..n], from.ip(), arrival) {
                    first.get_or_insert(arrival);
                    last = arrival;
                    match &out {
                        Some(p) => {
                            let _ = p.send_copy(f);
                            if publish_us.len() < publish_us.capacity() {
                                publish_us.push((monotonic_ns() - arrival) as f64 * 1e-3);
                            }
                        }
                        None => unpublished += 1,
                    }
                }
                for e in bridge.events() {
                    log(e);
                }
            }
        }
        let now = monotonic_ns();
        if out.is_none() && now.saturating_sub(last_try) > 100_000_000 {
            last_try = now;
            match publisher::<MarkerFrame>(&node, &names.markers, 2, Role::Peer) {
                Ok(p) => {
                    tracing::info!("publishing to {}", names.markers);
                    out = Some(p);
                }
                Err(IpcError::NoService { service, .. }) => {
                    if !said {
                        said = true;
                        tracing::info!("waiting for the daemon to create {service}");
                    }
                }
                Err(e) => return Err(e),
            }
        }
        if !stopping {
            if let Err(iceoryx2::node::NodeWaitFailure::TerminationRequest) =
                node.wait(Duration::ZERO)
            {
                stopping = true;
            }
        }
    }
    let counts = bridge.counts();
    let (offset, drift) = bridge.clock().estimate(last);
    let s = BridgeSummary {
        counts,
        frames_unpublished: unpublished,
        byte_order: bridge.byte_order(),
        decoded_rate_hz: match first {
            Some(f) if last > f && counts.frames > 1 => {
                (counts.frames - 1) as f64 / ((last - f) as f64 * 1e-9)
            }
            _ => 0.0,
        },
        inter_arrival_us: bridge.inter_arrival(),
        receipt_to_publish_us: percentiles(&mut publish_us),
        clock_offset_ns: offset,
        clock_drift_ppm: drift,
        markers: cfg
            .markers
            .iter()
            .enumerate()
            .map(|(slot, (id, label))| SlotSummary {
                slot,
                id: *id,
                label: label.clone(),
            })
            .collect(),
    };
    tracing::info!(
        datagrams = s.counts.datagrams,
        frames = s.counts.frames,
        p99_us = s.receipt_to_publish_us.p99,
        "CODA bridge exits"
    );
    if let Some(path) = summary {
        super::write_json(&path, &s)?;
    }
    Ok(s)
}

/// Faults `sim-coda` puts into its stream on request.
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    /// Drop every Nth frame (0: none).
    pub drop_every: u64,
    /// Send every Nth frame twice.
    pub duplicate_every: u64,
    /// Swap every Nth frame with the next.
    pub reorder_every: u64,
}

/// The CX1 side: each simulated frame as 3DRESULT_EXT datagrams (one per unit) to the bridge.
pub struct CodaSink {
    socket: UdpSocket,
    target: SocketAddr,
    order: ByteOrder,
    device: u16,
    units: u32,
    to_cx1: Rotation3<f64>,
    faults: Faults,
    tick0: u32,
    n: u64,
    buf: Vec<u8>,
    held: Option<Vec<u8>>,
    /// Frames dropped on purpose.
    pub dropped: u64,
}

impl CodaSink {
    pub fn new(
        cfg: &CodaConfig,
        order: ByteOrder,
        units: u32,
        faults: Faults,
        bind: SocketAddr,
    ) -> IpcResult<Self> {
        let socket = UdpSocket::bind(bind).map_err(udp_error("cannot bind", bind))?;
        Ok(Self {
            socket,
            target: cfg.listen,
            order,
            device: cfg.device,
            units: units.max(1),
            to_cx1: cfg.rotation.inverse(),
            faults,
            tick0: 1000,
            n: 0,
            buf: Vec::with_capacity(MAX_DATAGRAM),
            held: None,
            dropped: 0,
        })
    }

    /// Sends one frame (marker 0 of `f`, in C) as the CX1 would.
    pub fn send(&mut self, f: &MarkerFrame) {
        self.n += 1;
        let every = |k: u64| k > 0 && self.n % k == 0;
        if every(self.faults.drop_every) {
            self.dropped += 1;
            return;
        }
        let position = (f.count >= 1 && f.valid[0] == 1).then(|| {
            let p = self.to_cx1 * Vector3::from(f.positions_m[0]) * 1e3;
            [p.x as f32, p.y as f32, p.z as f32]
        });
        let residuals = vec![
            0u16;
            if self.units > 1 {
                self.units as usize
            } else {
                0
            }
        ];
        let reorder = every(self.faults.reorder_every);
        let duplicate = every(self.faults.duplicate_every);
        for unit in 0..self.units {
            encode_ext(
                &mut self.buf,
                self.order,
                Header {
                    device: self.device,
                    packet: PACKET_3DRESULT_EXT,
                    tick: self.tick0.wrapping_add(f.sequence as u32),
                    page: unit,
                },
                &[MarkerOut {
                    position_mm: position,
                    intensities: &[90, 90, 90],
                    residuals_um: &residuals,
                }],
                [0; 4],
            );
            if reorder && self.held.is_none() {
                self.held = Some(self.buf.clone());
                continue;
            }
            let _ = self.socket.send_to(&self.buf, self.target);
            if duplicate {
                let _ = self.socket.send_to(&self.buf, self.target);
            }
        }
        if !reorder {
            if let Some(h) = self.held.take() {
                let _ = self.socket.send_to(&h, self.target);
            }
        }
    }
}
