//! The RSI processes: `robcap rsi-driver` (UDP from a KR C4 ↔ the daemon's services) and
//! `robcap sim-rsi` (the simulated KR C4 on loopback). Both are shells around their sans-IO
//! cores in [`crate::rsi`]; the wire format is [`crate::io::rsi`]; docs/rsi.md the robot side.

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::Serialize;

use super::messages::*;
use super::{
    clean_dead_nodes, listener, node, notifier, publisher, readable, subscriber, IpcError,
    IpcResult, Role,
};
use crate::config::rig::Rig;
use crate::config::rsi::RsiConfig;
use crate::core::stats::Percentiles;
use crate::io::rsi::{AXES, MAX_DATAGRAM};
use crate::rsi::controller::{ControllerSummary, SimController};
use crate::rsi::driver::{Counts, Event, Hold, Refusal, RsiDriver, UnknownSession};

/// How long the driver spins for the daemon's answer before it sleeps until the deadline.
const SPIN_NS: u64 = 500_000;

/// What `rsi-driver --summary` writes.
#[derive(Debug, Clone, Serialize)]
pub struct RsiDriverSummary {
    #[serde(flatten)]
    pub counts: Counts,
    /// Packet in → reply out (µs), every reply.
    pub reply_time_us: Percentiles,
    /// The same, of the replies that carried the daemon's set-point.
    pub answered_reply_time_us: Percentiles,
    /// The controller's axes at the first packet (deg): the reference of every AK.
    pub start_deg: Option<[f64; AXES]>,
}

/// The daemon's services, as the driver holds them (opened once the daemon created them).
struct Ports {
    joint: Publisher<ipc::Service, JointState, ()>,
    joint_ready: Notifier<ipc::Service>,
    setpoint: Subscriber<ipc::Service, SetPointMsg, ()>,
    setpoint_ready: Listener<ipc::Service>,
    status: Publisher<ipc::Service, DriverStatus, ()>,
}

/// The ports being opened, one per call of [`Connecting::advance`]: opening all five takes
/// several ms on this machine, more than a cycle's slack, so it is spread over the gaps after
/// replies.
#[derive(Default)]
struct Connecting {
    joint: Option<Publisher<ipc::Service, JointState, ()>>,
    joint_ready: Option<Notifier<ipc::Service>>,
    setpoint: Option<Subscriber<ipc::Service, SetPointMsg, ()>>,
    setpoint_ready: Option<Listener<ipc::Service>>,
    status: Option<Publisher<ipc::Service, DriverStatus, ()>>,
}

impl Connecting {
    /// Opens the next missing port; all five open → the ports.
    fn advance(
        &mut self,
        node: &Node<ipc::Service>,
        names: &ServiceNames,
    ) -> IpcResult<Option<Ports>> {
        if self.joint.is_none() {
            self.joint = Some(publisher::<JointState>(
                node,
                &names.joint_state,
                2,
                Role::Peer,
            )?);
        } else if self.joint_ready.is_none() {
            self.joint_ready = Some(notifier(node, &names.joint_state, Role::Peer)?);
        } else if self.setpoint.is_none() {
            self.setpoint = Some(subscriber::<SetPointMsg>(
                node,
                &names.setpoint,
                1,
                Role::Peer,
            )?);
        } else if self.setpoint_ready.is_none() {
            self.setpoint_ready = Some(listener(node, &names.setpoint, Role::Peer)?);
        } else if self.status.is_none() {
            self.status = Some(publisher::<DriverStatus>(
                node,
                &names.driver_status,
                2,
                Role::Peer,
            )?);
        }
        Ok(match std::mem::take(self) {
            Connecting {
                joint: Some(joint),
                joint_ready: Some(joint_ready),
                setpoint: Some(setpoint),
                setpoint_ready: Some(setpoint_ready),
                status: Some(status),
            } => Some(Ports {
                joint,
                joint_ready,
                setpoint,
                setpoint_ready,
                status,
            }),
            partial => {
                *self = partial;
                None
            }
        })
    }
}

fn io_error(what: &str, addr: impl std::fmt::Display) -> impl FnOnce(std::io::Error) -> IpcError {
    let what = format!("{what} {addr}");
    move |e| IpcError::Udp {
        what,
        detail: e.to_string(),
    }
}

fn log_events(rx: Receiver<Event>) {
    for e in rx {
        match e {
            Event::Started { start_deg, ipoc } => tracing::info!(
                ipoc,
                "the controller's first packet: the arm stands at {start_deg:?} deg; every AK is relative to it"
            ),
            Event::Refused(Refusal::Foreign(ip)) => tracing::warn!(
                %ip,
                "a datagram from {ip}, not the configured controller: ignored (later ones only counted)"
            ),
            Event::Refused(Refusal::Malformed(e)) => {
                tracing::warn!("a malformed packet ignored: {e} (later ones only counted)")
            }
            Event::Refused(Refusal::IpocBackwards { last, got }) => tracing::warn!(
                last,
                got,
                "a packet whose IPOC does not move on: ignored (later ones only counted)"
            ),
            Event::Holding(Hold::NoSetPoint) => tracing::warn!(
                "holding: no set-point from the daemon within the reply deadline (no daemon yet, or a dead, paused or restarted one)"
            ),
            Event::Holding(Hold::Jump { axis }) => tracing::warn!(
                axis = axis + 1,
                "holding: the daemon's set-point moved A{} further than one cycle at its speed limit from the last AK sent",
                axis + 1
            ),
            Event::Holding(Hold::Doubt { axis }) => tracing::warn!(
                axis = axis + 1,
                "holding: a reply went out late and the controller may have dropped it; the daemon's set-point is more than one cycle at its speed limit on A{} from the AK before it",
                axis + 1
            ),
            Event::Holding(Hold::Window { axis }) => tracing::warn!(
                axis = axis + 1,
                "holding: the daemon's set-point leaves the AXISCORR window on A{} (ak_limit_deg)",
                axis + 1
            ),
            Event::Holding(Hold::NonFinite) => {
                tracing::warn!("holding: a non-finite set-point")
            }
            Event::Resumed { held_cycles } => tracing::info!(
                held_cycles,
                "sending the daemon's set-points again"
            ),
        }
    }
}

/// Runs the RSI driver until SIGINT/SIGTERM; then it goes on answering until the daemon's
/// set-points are at rest (or the controller stopped sending), so that a stop is never cut.
pub fn run_driver(
    rig: &Rig,
    cfg: &RsiConfig,
    prefix: &str,
    summary: Option<PathBuf>,
) -> IpcResult<RsiDriverSummary> {
    super::ignore_hangup();
    clean_dead_nodes();
    let socket = UdpSocket::bind(cfg.listen).map_err(io_error("cannot listen on", cfg.listen))?;
    let names = ServiceNames::new(prefix);
    let node = node("robcap-rsi-driver")?;
    let vel: [f64; AXES] = std::array::from_fn(|i| rig.chain.joints[i].limits.vel_rad_s);
    let mut core = RsiDriver::new(cfg.clone(), rig.cycle_s, vel, 1 << 20);
    let cycle_ns = (rig.cycle_s * 1e9).round() as u64;
    let (tx, rx) = bounded::<Event>(64);
    let logger = std::thread::Builder::new()
        .name("robcap-rsi-log".into())
        .spawn(move || log_events(rx))
        .map_err(io_error("cannot start the log thread", ""))?;
    let wake = super::Wake::new(&node)?;
    tracing::info!(listen = %cfg.listen, controller = %cfg.controller, correction = ?cfg.correction, deadline_ms = cfg.reply_deadline_s * 1e3, prefix, "RSI driver ready");
    let mut ports: Option<Ports> = None;
    let mut connecting = Connecting::default();
    let mut last_try = 0u64;
    let mut buf = vec![0u8; MAX_DATAGRAM + 1];
    let mut stopping_since: Option<u64> = None;
    let mut last_packet = monotonic_ns();
    let mut at_rest = true;
    let mut said_waiting = false;
    loop {
        if readable(socket.as_raw_fd(), 100_000_000) {
            let Ok((n, from)) = socket.recv_from(&mut buf) else {
                continue;
            };
            let arrived = monotonic_ns();
            let js = core.packet(datagram(&buf, n), from.ip(), arrived);
            let (js, arrived, from) = read_newest(&mut core, &mut buf, (js, arrived, from), |b| {
                if !readable(socket.as_raw_fd(), 0) {
                    return None;
                }
                let (n, from) = socket.recv_from(b).ok()?;
                Some((n, from, monotonic_ns()))
            });
            last_packet = arrived;
            if let Some(session) = core.unknown_session() {
                drop(tx);
                let _ = logger.join();
                return Err(match session {
                    UnknownSession::AnsweredBefore { delay } => {
                        IpcError::RsiJoinedRunning { delay }
                    }
                    UnknownSession::NewSession {
                        last_ipoc,
                        ipoc,
                        cycles,
                        delay,
                    } => IpcError::RsiNewSession {
                        last_ipoc,
                        ipoc,
                        cycles,
                        late: delay.map_or("sends no Delay".into(), |(a, b)| {
                            format!("counted {} late", b.saturating_sub(a))
                        }),
                    },
                });
            }
            if let Some(js) = js {
                let mut answer: Option<SetPointMsg> = None;
                if let Some(p) = &ports {
                    let _ = p.joint.send_copy(js);
                    let _ = p.joint_ready.notify();
                    let deadline = core.deadline().unwrap_or(arrived);
                    loop {
                        while let Ok(Some(s)) = p.setpoint.receive() {
                            if core.answers(&s) {
                                answer = Some(*s);
                            }
                            at_rest = matches!(s.state, 0 | 4)
                                && s.velocities_rad_s.iter().all(|v| v.abs() < 1e-6);
                        }
                        let now = monotonic_ns();
                        if answer.is_some() || now >= deadline {
                            break;
                        }
                        // The answer comes within ~0.1 ms: spin for it rather than sleep
                        // (a wake-up would add its own latency to every reply); sleep only
                        // while the daemon is silent (dead, paused), until the deadline.
                        if now - arrived < SPIN_NS {
                            std::hint::spin_loop();
                        } else if !wake
                            .wait(&p.setpoint_ready, Duration::from_nanos(deadline - now))?
                        {
                            stopping_since.get_or_insert(now);
                        }
                    }
                }
                if let Some(reply) = core.reply(answer.as_ref()) {
                    let _ = socket.send_to(reply, from);
                }
                let sent = monotonic_ns();
                core.sent(sent);
                if let Some(p) = &ports {
                    let c = core.counts();
                    let _ = p.status.send_copy(DriverStatus {
                        schema: SCHEMA_VERSION,
                        hold: match core.holding() {
                            None => 0,
                            Some(Hold::NoSetPoint) => 1,
                            Some(Hold::Jump { .. } | Hold::NonFinite) => 2,
                            Some(Hold::Window { .. }) => 3,
                            Some(Hold::Doubt { .. }) => 4,
                        },
                        sequence: c.replies,
                        stamp_ns: sent,
                        ipoc: core.ipoc().unwrap_or(0),
                        reply_ns: sent - arrived,
                        holds: c.holds,
                        late_replies: c.late_replies,
                        malformed: c.malformed,
                        foreign: c.foreign,
                        ipoc_backwards: c.ipoc_backwards,
                        controller_delay: c.controller_delay,
                    });
                }
            }
            for e in core.events() {
                let _ = tx.try_send(e);
            }
        }
        let now = monotonic_ns();
        // between packets (right after a reply, or when none comes): open the next port
        if ports.is_none()
            && (connecting.joint.is_some() || now.saturating_sub(last_try) > 100_000_000)
        {
            last_try = now;
            let t = monotonic_ns();
            match connecting.advance(&node, &names) {
                Ok(Some(p)) => {
                    tracing::info!(
                        last_port_us = (monotonic_ns() - t) / 1000,
                        "connected to the daemon's services"
                    );
                    ports = Some(p);
                }
                Ok(None) => {}
                Err(IpcError::NoService { service, .. }) => {
                    if !said_waiting {
                        said_waiting = true;
                        tracing::info!(
                            "waiting for the daemon to create {service}; holding meanwhile"
                        );
                    }
                }
                Err(e) => return Err(e),
            }
        }
        if stopping_since.is_none() {
            if let Err(iceoryx2::node::NodeWaitFailure::TerminationRequest) =
                node.wait(Duration::ZERO)
            {
                tracing::info!("termination requested: answering until the arm is at rest");
                stopping_since = Some(now);
            }
        }
        if let Some(since) = stopping_since {
            let silent = now.saturating_sub(last_packet) > 10 * cycle_ns;
            if at_rest || silent || now - since > 30_000_000_000 {
                break;
            }
        }
    }
    drop(tx);
    let _ = logger.join();
    let s = RsiDriverSummary {
        counts: core.counts(),
        reply_time_us: core.reply_times(),
        answered_reply_time_us: core.answered_reply_times(),
        start_deg: core.start_deg(),
    };
    tracing::info!(
        packets = s.counts.packets,
        holds = s.counts.holds,
        late = s.counts.late_replies,
        malformed = s.counts.malformed,
        foreign = s.counts.foreign,
        p99_us = s.reply_time_us.p99,
        "RSI driver exits"
    );
    if let Some(path) = summary {
        super::write_json(&path, &s)?;
    }
    Ok(s)
}

/// The most datagrams read behind one packet before it is answered (a Linux UDP socket's
/// default buffer holds about this many RSI packets).
const MAX_QUEUED: usize = 256;

/// A packet in hand: the joint state it gave (none if refused), when it arrived, whence.
type InHand = (Option<JointState>, u64, SocketAddr);

/// The newest controller packet, reading on behind `hand` while `waiting` has another
/// datagram (its length in the buffer, its sender, when read). A newer controller packet
/// already waiting means the reply to the one in hand would come after the controller's
/// next cycle (the driver was paused or late) and be dropped: read on, and answer the
/// newest packet only (the core counts the others as unanswered, and no longer takes their
/// replies' fate for granted). At most `MAX_QUEUED` datagrams, a socket buffer's worth: a
/// flood of foreign datagrams cannot keep the packet in hand from its reply. Stops at once
/// on a packet of an unknown session (the caller ends).
fn read_newest(
    core: &mut RsiDriver,
    buf: &mut [u8],
    mut hand: InHand,
    mut waiting: impl FnMut(&mut [u8]) -> Option<(usize, SocketAddr, u64)>,
) -> InHand {
    for _ in 0..MAX_QUEUED {
        if core.unknown_session().is_some() {
            break;
        }
        let Some((n, from, at)) = waiting(buf) else {
            break;
        };
        if let Some(newer) = core.packet(datagram(buf, n), from.ip(), at) {
            hand = (Some(newer), at, from);
        }
    }
    hand
}

/// The datagram `recv_from` put in `buf`: one longer than `MAX_DATAGRAM` is passed whole
/// (`MAX_DATAGRAM + 1` bytes), for the parser to refuse as oversized.
fn datagram(buf: &[u8], n: usize) -> &[u8] {
    if n > MAX_DATAGRAM {
        buf
    } else {
        &buf[..n]
    }
}

/// How `robcap sim-rsi` runs.
#[derive(Debug, Clone)]
pub struct SimRsiOptions {
    /// Where the driver listens.
    pub driver: SocketAddr,
    /// Where this controller sends from.
    pub bind: SocketAddr,
    pub cycle_s: f64,
    pub servo_lag_s: f64,
    /// Late or missing replies in a row that stop RSI.
    pub timeout: u64,
    /// The arm's axes at start (deg).
    pub start_deg: [f64; AXES],
    pub summary: Option<PathBuf>,
}

/// Plays the KR C4 until SIGINT/SIGTERM, or until RSI stops on too many late replies (an
/// error, as on the real controller).
pub fn run_sim_controller(
    rig: &Rig,
    cfg: &RsiConfig,
    o: &SimRsiOptions,
) -> IpcResult<ControllerSummary> {
    super::ignore_hangup();
    super::handle_termination();
    let socket = UdpSocket::bind(o.bind).map_err(io_error("cannot bind", o.bind))?;
    let mut ctl = SimController::new(
        &rig.chain,
        o.cycle_s,
        o.servo_lag_s,
        cfg.correction,
        o.timeout,
        o.start_deg,
        // IPOC is the controller's clock (ms): a controller restarted (RSI switched off and
        // on again) goes on from where the clock is, as a KR C4's does
        monotonic_ns() / 1_000_000,
    );
    let cycle_ns = (o.cycle_s * 1e9).round() as u64;
    let mut buf = vec![0u8; MAX_DATAGRAM];
    tracing::info!(driver = %o.driver, cycle_ms = o.cycle_s * 1e3, timeout = o.timeout, start_deg = ?o.start_deg, "simulated KR C4: RSI running");
    let mut cycle_start = monotonic_ns();
    let mut overruns = 0u64;
    while !super::termination_requested() {
        let Some(packet) = ctl.next_packet() else {
            break;
        };
        let _ = socket.send_to(packet, o.driver);
        // The reply is due by the next cycle; if this process itself sent late (a host
        // that is not real-time, unlike a KR C4), it still waits half a cycle from the send
        // before it judges: the controller's own lateness is not the driver's.
        let next = (cycle_start + cycle_ns).max(monotonic_ns() + cycle_ns / 2);
        loop {
            let now = monotonic_ns();
            // at the cycle's end, take what already arrived (this process may have been
            // run late), then judge
            let wait = next.saturating_sub(now);
            if readable(socket.as_raw_fd(), wait) {
                if let Ok((n, from)) = socket.recv_from(&mut buf) {
                    if from == o.driver || from.ip() == o.driver.ip() {
                        ctl.reply(&buf[..n]);
                    }
                }
            } else if wait == 0 {
                break;
            }
            if monotonic_ns() >= next && !readable(socket.as_raw_fd(), 0) {
                break;
            }
        }
        cycle_start = next;
        let now = monotonic_ns();
        if now >= cycle_start + cycle_ns {
            overruns += 1;
            cycle_start = now;
        }
    }
    let mut s = ctl.summary();
    s.controller_overruns = overruns;
    tracing::info!(
        cycles = s.cycles,
        late = s.late_replies,
        largest_ak_step_of_limit = s.largest_ak_step_of_limit,
        overruns,
        "simulated KR C4 ends"
    );
    if let Some(path) = &o.summary {
        super::write_json(path, &s)?;
    }
    if s.stopped.is_some() {
        return Err(IpcError::RsiStopped {
            late_in_a_row: s.largest_late_run,
        });
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::rsi::write_rob;

    const MS: u64 = 1_000_000;

    fn driver() -> RsiDriver {
        let cfg = crate::config::rsi::load_rsi(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rsi.toml"),
        )
        .unwrap();
        RsiDriver::new(cfg, 0.004, [1.0; AXES], 1000)
    }

    fn rob(ipoc: u64) -> Vec<u8> {
        let mut out = Vec::new();
        let q = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
        write_rob(&mut out, &q, &q, 0, ipoc);
        out
    }

    const CONTROLLER: &str = "127.0.0.1:49152";
    const STRANGER: &str = "10.0.0.9:49152";

    /// The packet in hand, as the driver's loop reads it first.
    fn first(core: &mut RsiDriver, buf: &mut [u8], ipoc: u64, at: u64) -> InHand {
        let p = rob(ipoc);
        buf[..p.len()].copy_from_slice(&p);
        let from: SocketAddr = CONTROLLER.parse().unwrap();
        let js = core.packet(datagram(buf, p.len()), from.ip(), at);
        assert!(
            js.is_some(),
            "the controller's first packet gives a joint state"
        );
        (js, at, from)
    }

    /// A flood of foreign datagrams behind a controller packet that never stops: the driver
    /// reads `MAX_QUEUED` of them at most, then answers the packet in hand.
    #[test]
    fn a_flood_behind_a_packet_cannot_keep_it_from_its_reply() {
        let mut core = driver();
        let mut buf = vec![0u8; MAX_DATAGRAM + 1];
        let hand = first(&mut core, &mut buf, 1000, 10 * MS);
        let mut read = 0;
        let junk = rob(1004);
        let newest = read_newest(&mut core, &mut buf, hand, |b| {
            read += 1;
            b[..junk.len()].copy_from_slice(&junk);
            Some((junk.len(), STRANGER.parse().unwrap(), 10 * MS + read * 1000))
        });
        assert_eq!(read, MAX_QUEUED as u64);
        assert_eq!(newest.1, 10 * MS, "the packet in hand is answered");
        assert_eq!(newest.2, CONTROLLER.parse::<SocketAddr>().unwrap());
        assert_eq!(core.counts().foreign, MAX_QUEUED as u64);
    }

    /// Newer controller packets waiting behind the one in hand (the driver was paused): the
    /// newest is answered, past foreign and malformed datagrams among them, and reading stops
    /// once nothing waits.
    #[test]
    fn the_newest_waiting_controller_packet_is_the_one_answered() {
        let mut core = driver();
        let mut buf = vec![0u8; MAX_DATAGRAM + 1];
        let hand = first(&mut core, &mut buf, 1000, 10 * MS);
        let queue: Vec<(Vec<u8>, &str)> = vec![
            (rob(1004), STRANGER),
            (rob(1004), CONTROLLER),
            (b"<Rob><Nonsense".to_vec(), CONTROLLER),
            (rob(1008), CONTROLLER),
            (rob(1012), STRANGER),
        ];
        let mut k = 0;
        let newest = read_newest(&mut core, &mut buf, hand, |b| {
            let (p, from) = queue.get(k)?;
            k += 1;
            b[..p.len()].copy_from_slice(p);
            Some((p.len(), from.parse().unwrap(), 10 * MS + k as u64 * MS))
        });
        assert_eq!(k, queue.len(), "read until nothing waits");
        assert_eq!(newest.1, 14 * MS, "the controller's packet of IPOC 1008");
        let c = core.counts();
        assert_eq!((c.foreign, c.malformed), (2, 1));
    }
}
