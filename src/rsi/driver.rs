//! The RSI driver's decisions: which datagram is a controller packet, the joint state it
//! becomes (degrees → radians and the configured signs, here only), and the reply — the
//! daemon's set-point for this cycle if it came in time and is safe to send, else a hold.
//! Time is an argument; nothing here allocates once built, logs or panics on input.

use ::core::net::IpAddr;

use serde::Serialize;

use crate::config::rsi::{Correction, RsiConfig};
use crate::core::stats::{percentiles, Percentiles};
use crate::io::rsi::{write_sen, PacketError, Parser, AXES};
use crate::ipc::messages::{JointState, SetPointMsg, SCHEMA_VERSION};

/// Why a reply held the arm instead of sending the daemon's set-point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// No set-point answering this packet arrived by the deadline (no daemon yet, a dead,
    /// paused or restarted daemon, a late tick).
    NoSetPoint,
    /// The set-point moved further than one cycle at the joint's speed limit allows from
    /// the last commanded position: the daemon's answer is a jump.
    Jump { axis: usize },
    /// Absolute mode: the set-point is within a cycle of the last commanded position but
    /// not of an earlier one the arm may still hold, because a reply since the last one the
    /// controller surely took may have been dropped (sent late, or its next packet counts
    /// a late one more). The daemon plans on from the last commanded position and cannot
    /// know; holding there is within a cycle of both. How often this happens is the
    /// machine's timing (late replies), not the daemon's answers.
    Doubt { axis: usize },
    /// The set-point lies outside the AXISCORR window from the start angles.
    Window { axis: usize },
    /// A non-finite value.
    NonFinite,
}

/// What the shell should log (rarely: the first of each kind, and changes).
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The first packet: where the arm stands (deg), the reference of every AK.
    Started { start_deg: [f64; AXES], ipoc: u64 },
    /// A datagram refused (the first of each kind).
    Refused(Refusal),
    /// Holding started (or its reason changed).
    Holding(Hold),
    /// The daemon's set-points are sent again after a hold.
    Resumed { held_cycles: u64 },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    Foreign(IpAddr),
    Malformed(PacketError),
    IpocBackwards { last: u64, got: u64 },
}

/// The counts of a session, for `--summary` and the driver's status.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Counts {
    pub packets: u64,
    pub replies: u64,
    /// Replies that held (any reason).
    pub holds: u64,
    pub holds_no_setpoint: u64,
    pub holds_jump: u64,
    /// Holds for a reply the controller may have dropped ([`Hold::Doubt`]).
    pub holds_doubt: u64,
    pub holds_window: u64,
    /// Replies sent later than one cycle after their packet: late for the controller.
    pub late_replies: u64,
    pub malformed: u64,
    pub foreign: u64,
    pub ipoc_backwards: u64,
    /// The controller's own count of late packets (`<Delay D=…>`), the latest and the most.
    pub controller_delay: u64,
    pub controller_delay_max: u64,
    /// Controller packets never answered because a newer one was already waiting (the
    /// driver was late, e.g. paused): answering them would be late for the controller.
    pub unanswered: u64,
}

/// The packet being answered.
#[derive(Debug, Clone, Copy)]
struct Pending {
    ipoc: u64,
    stamp_ns: u64,
}

/// IPOC cycles a running session cannot skip without counting them late (100 ms at 4 ms):
/// beyond, the driver takes it as a new session (see [`RsiDriver::packet`]).
pub const NEW_SESSION_GAP: u64 = 25;

/// An RSI session whose start angles, the reference of every absolute AK, this driver does
/// not have: none of its packets is answered (see [`RsiDriver::packet`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnknownSession {
    /// The first packet counts `delay` late packets: another driver answered this session
    /// before (one killed and restarted while the KRL program runs).
    AnsweredBefore { delay: u64 },
    /// A new session began under this driver (RSI switched off and on): the controller's
    /// clock jumped from `last_ipoc` to `ipoc`, `cycles` cycles, with its `Delay` (before,
    /// after) if it sends one.
    NewSession {
        last_ipoc: u64,
        ipoc: u64,
        cycles: u64,
        delay: Option<(u64, u64)>,
    },
}

pub struct RsiDriver {
    cfg: RsiConfig,
    cycle_s: f64,
    cycle_ns: u64,
    /// The speed limit of each axis, in the controller's degrees per cycle.
    step_deg: [f64; AXES],
    parser: Parser,
    reply: Vec<u8>,
    start_deg: Option<[f64; AXES]>,
    /// The absolute commanded axis angles last sent (deg, the controller's convention).
    commanded_deg: [f64; AXES],
    /// The `sequence` of the daemon's set-point `commanded_deg` came from (0: none yet),
    /// told back in every joint state so the daemon plans on from what the arm was sent.
    commanded_sequence: u64,
    /// Absolute mode: per axis, the lowest and highest angle the arm may be commanded to
    /// now — the last commanded one, and any sent since the last reply the controller surely
    /// took (one sent late, one whose next packet counted a late one, one before packets
    /// left unanswered). A reply it did not take is dropped and RSI keeps the AK before it,
    /// so a set-point is only safe within one cycle at the speed limit of all of them.
    possible_lo: [f64; AXES],
    possible_hi: [f64; AXES],
    /// Whether the last reply went out within its cycle (`sent`).
    replied_in_time: bool,
    last_ipoc: Option<u64>,
    last_q: Option<([f64; AXES], u64)>,
    pending: Option<Pending>,
    last_reply_stamp: u64,
    sequence: u64,
    holding: Option<Hold>,
    held_cycles: u64,
    /// Set when the packets showed a session this driver cannot answer: nothing more is.
    unknown: Option<UnknownSession>,
    /// The controller's IPOC advance per cycle, the smallest one seen.
    ipoc_step: Option<u64>,
    /// The `Delay` of the last packet that had one.
    last_delay: Option<u64>,
    counts: Counts,
    refused_told: u8,
    events: [Option<Event>; 4],
    reply_us: Vec<f64>,
    answered_us: Vec<f64>,
}

impl RsiDriver {
    /// `vel_rad_s`: each joint's speed limit (robcap's joints); `cycle_s`: the RSI cycle;
    /// figures kept for `record` replies.
    pub fn new(cfg: RsiConfig, cycle_s: f64, vel_rad_s: [f64; AXES], record: usize) -> Self {
        Self {
            step_deg: std::array::from_fn(|i| vel_rad_s[i].to_degrees() * cycle_s),
            cycle_s,
            cycle_ns: (cycle_s * 1e9).round() as u64,
            cfg,
            parser: Parser::rob(),
            reply: Vec::with_capacity(512),
            start_deg: None,
            commanded_deg: [0.0; AXES],
            commanded_sequence: 0,
            possible_lo: [0.0; AXES],
            possible_hi: [0.0; AXES],
            replied_in_time: false,
            last_ipoc: None,
            last_q: None,
            pending: None,
            last_reply_stamp: 0,
            sequence: 0,
            holding: None,
            held_cycles: 0,
            unknown: None,
            ipoc_step: None,
            last_delay: None,
            counts: Counts::default(),
            refused_told: 0,
            events: [None, None, None, None],
            reply_us: Vec::with_capacity(record),
            answered_us: Vec::with_capacity(record),
        }
    }

    fn tell(&mut self, e: Event) {
        if let Some(slot) = self.events.iter_mut().find(|s| s.is_none()) {
            *slot = Some(e);
        }
    }

    fn refuse(&mut self, r: Refusal) {
        let bit = match r {
            Refusal::Foreign(_) => 1,
            Refusal::Malformed(_) => 2,
            Refusal::IpocBackwards { .. } => 4,
        };
        if self.refused_told & bit == 0 {
            self.refused_told |= bit;
            self.tell(Event::Refused(r));
        }
    }

    /// A datagram from `from`, received at `now_ns`: the joint state to publish if it is a
    /// controller packet to answer.
    pub fn packet(&mut self, datagram: &[u8], from: IpAddr, now_ns: u64) -> Option<JointState> {
        if from != self.cfg.controller {
            self.counts.foreign += 1;
            self.refuse(Refusal::Foreign(from));
            return None;
        }
        let rob = match self.parser.parse_rob(datagram) {
            Ok(r) => r,
            Err(e) => {
                self.counts.malformed += 1;
                self.refuse(Refusal::Malformed(e));
                return None;
            }
        };
        if let Some(last) = self.last_ipoc.filter(|l| rob.ipoc <= *l) {
            self.counts.ipoc_backwards += 1;
            self.refuse(Refusal::IpocBackwards {
                last,
                got: rob.ipoc,
            });
            return None;
        }
        if self.unknown.is_some() {
            return None;
        }
        if let Some(last) = self.last_ipoc.filter(|_| self.start_deg.is_some()) {
            // A running session sends a packet every cycle, its IPOC (the controller's clock)
            // moving on by one cycle, and counts each reply it misses as late. IPOC jumping
            // on by many cycles that were not counted late (`Delay`; with no `Delay`, not
            // known to be) means the controller sent nothing meanwhile: RSI was switched
            // off and on again (the KRL program run anew) under this driver. The new
            // session's start angles, the reference of every absolute AK, are unknown here:
            // its last AK, or a hold, would move the arm by the whole correction of the
            // session before. Nothing more is answered. (Packets lost or left in a full
            // socket buffer while the driver was paused were counted late.)
            // (IPOC moves on here: one that does not was refused above)
            let delta = rob.ipoc - last;
            let step = self.ipoc_step.unwrap_or(delta);
            let cycles = delta / step;
            let late = match (self.last_delay, rob.delay) {
                (Some(before), Some(now)) => now.saturating_sub(before),
                _ => 0,
            };
            if cycles > NEW_SESSION_GAP && late < cycles / 2 {
                self.unknown = Some(UnknownSession::NewSession {
                    last_ipoc: last,
                    ipoc: rob.ipoc,
                    cycles,
                    delay: self.last_delay.zip(rob.delay),
                });
                return None;
            }
            self.ipoc_step = Some(step.min(delta));
        }
        self.last_ipoc = Some(rob.ipoc);
        self.counts.packets += 1;
        // Did the controller take the last reply? Not if it went out late, if this packet
        // counts a late one more, or if a packet since was left unanswered. Otherwise the
        // arm's command is the last commanded position again, and nothing else.
        let delay_grew = rob.delay.is_some_and(|d| d > self.counts.controller_delay);
        if self.pending.take().is_some() {
            self.counts.unanswered += 1;
        } else if self.replied_in_time && !delay_grew {
            self.possible_lo = self.commanded_deg;
            self.possible_hi = self.commanded_deg;
        }
        self.replied_in_time = false;
        if let Some(d) = rob.delay {
            self.last_delay = Some(d);
            self.counts.controller_delay = d;
            self.counts.controller_delay_max = self.counts.controller_delay_max.max(d);
        }
        if self.start_deg.is_none() && self.cfg.correction == Correction::Absolute {
            // Late packets already counted: another driver answered this RSI session before
            // (one killed and restarted while the KRL program runs). Its start angles, the
            // reference of every absolute AK, are unknown here: AK = 0 would send the arm
            // back to where the session began, as fast as the servo goes. Nothing is
            // answered; with HOLDON RSI holds the correction in effect until its timeout
            // stops the arm.
            if let Some(delay) = rob.delay.filter(|d| *d > 0) {
                self.unknown = Some(UnknownSession::AnsweredBefore { delay });
                return None;
            }
        }
        if self.start_deg.is_none() {
            // the arm starts wherever it stands
            self.start_deg = Some(rob.aipos_deg);
            self.commanded_deg = rob.aipos_deg;
            self.possible_lo = rob.aipos_deg;
            self.possible_hi = rob.aipos_deg;
            self.tell(Event::Started {
                start_deg: rob.aipos_deg,
                ipoc: rob.ipoc,
            });
        }
        let q: [f64; AXES] =
            std::array::from_fn(|i| self.cfg.signs[i] * rob.aipos_deg[i].to_radians());
        let qd = match self.last_q {
            Some((q0, t0)) => {
                let cycles = ((now_ns.saturating_sub(t0)) as f64 / self.cycle_ns as f64)
                    .round()
                    .max(1.0);
                std::array::from_fn(|i| (q[i] - q0[i]) / (cycles * self.cycle_s))
            }
            None => [0.0; AXES],
        };
        self.last_q = Some((q, now_ns));
        self.pending = Some(Pending {
            ipoc: rob.ipoc,
            stamp_ns: now_ns,
        });
        self.sequence += 1;
        Some(JointState::new(self.sequence, now_ns, q, qd).applied(self.commanded_sequence))
    }

    /// The session this driver cannot answer, if its packets showed one: none of its packets
    /// is answered any more.
    pub fn unknown_session(&self) -> Option<UnknownSession> {
        self.unknown
    }

    /// The stamp of the joint state awaiting its set-point, if a packet awaits a reply.
    pub fn awaiting(&self) -> Option<u64> {
        self.pending.map(|p| p.stamp_ns)
    }

    /// When the reply is due at the latest (ns), if a packet awaits one.
    pub fn deadline(&self) -> Option<u64> {
        self.pending
            .map(|p| p.stamp_ns + (self.cfg.reply_deadline_s * 1e9) as u64)
    }

    /// Whether `sp` is the daemon's answer to the packet awaiting its reply.
    pub fn answers(&self, sp: &SetPointMsg) -> bool {
        self.pending
            .is_some_and(|p| sp.schema == SCHEMA_VERSION && sp.joint_stamp_ns == p.stamp_ns)
    }

    /// Why `sp` cannot be sent, if it cannot.
    fn check(&self, sp: &SetPointMsg, start: &[f64; AXES]) -> Result<[f64; AXES], Hold> {
        let mut cmd = [0.0; AXES];
        for i in 0..AXES {
            let deg = self.cfg.signs[i] * sp.positions_rad[i].to_degrees();
            if !deg.is_finite() {
                return Err(Hold::NonFinite);
            }
            let step = self.step_deg[i] * (1.0 + 1e-6) + 1e-9;
            if (deg - self.commanded_deg[i]).abs() > step {
                return Err(Hold::Jump { axis: i });
            }
            // the arm may hold any commanded angle not yet surely taken (in the relative
            // mode each AK is the step itself: one lost is motion lost, never a jump)
            if self.cfg.correction == Correction::Absolute
                && (deg - self.possible_lo[i] > step || self.possible_hi[i] - deg > step)
            {
                return Err(Hold::Doubt { axis: i });
            }
            if (deg - start[i]).abs() > self.cfg.ak_limit_deg[i] {
                return Err(Hold::Window { axis: i });
            }
            cmd[i] = deg;
        }
        Ok(cmd)
    }

    /// The reply to the packet awaiting one: the daemon's set-point `sp` if it answers this
    /// packet and is safe to send, else the last commanded position (a hold; in the
    /// absolute mode never a zero correction, which would send the arm to its start).
    pub fn reply(&mut self, sp: Option<&SetPointMsg>) -> Option<&[u8]> {
        let p = self.pending.take()?;
        let start = self.start_deg?;
        let decision = match sp.filter(|s| s.joint_stamp_ns == p.stamp_ns) {
            Some(s) => self.check(s, &start).map(|cmd| (cmd, s.sequence)),
            None => Err(Hold::NoSetPoint),
        };
        let previous = self.commanded_deg;
        match decision {
            Ok((cmd, sequence)) => {
                self.commanded_deg = cmd;
                self.commanded_sequence = sequence;
                for i in 0..AXES {
                    self.possible_lo[i] = self.possible_lo[i].min(cmd[i]);
                    self.possible_hi[i] = self.possible_hi[i].max(cmd[i]);
                }
                if self.holding.take().is_some() {
                    self.tell(Event::Resumed {
                        held_cycles: self.held_cycles,
                    });
                }
                self.held_cycles = 0;
            }
            Err(h) => {
                self.counts.holds += 1;
                self.held_cycles += 1;
                match h {
                    Hold::NoSetPoint => self.counts.holds_no_setpoint += 1,
                    Hold::Jump { .. } | Hold::NonFinite => self.counts.holds_jump += 1,
                    Hold::Doubt { .. } => self.counts.holds_doubt += 1,
                    Hold::Window { .. } => self.counts.holds_window += 1,
                }
                let changed = self.holding.map(|h| std::mem::discriminant(&h))
                    != Some(std::mem::discriminant(&h));
                if changed {
                    self.tell(Event::Holding(h));
                }
                self.holding = Some(h);
            }
        }
        let ak: [f64; AXES] = match self.cfg.correction {
            Correction::Absolute => std::array::from_fn(|i| self.commanded_deg[i] - start[i]),
            Correction::Relative => std::array::from_fn(|i| self.commanded_deg[i] - previous[i]),
        };
        write_sen(&mut self.reply, &self.cfg.sen_type, &ak, p.ipoc);
        self.counts.replies += 1;
        // kept for `sent`
        self.last_reply_stamp = p.stamp_ns;
        Some(&self.reply)
    }

    /// The reply just built went out at `sent_ns`: its time from the packet's arrival. Call
    /// it after every reply: a reply not known to have gone out in time is not taken as
    /// the arm's command (see `possible_lo`).
    pub fn sent(&mut self, sent_ns: u64) {
        let took = sent_ns.saturating_sub(self.last_reply_stamp);
        if took > self.cycle_ns {
            self.counts.late_replies += 1;
        }
        self.replied_in_time = took <= self.cycle_ns;
        if self.reply_us.len() < self.reply_us.capacity() {
            self.reply_us.push(took as f64 * 1e-3);
        }
        if self.holding.is_none() && self.answered_us.len() < self.answered_us.capacity() {
            self.answered_us.push(took as f64 * 1e-3);
        }
    }

    /// Packet in → reply out (µs) of the replies that carried the daemon's set-point: the
    /// round trip through the daemon (holds wait out the deadline, or go at once).
    pub fn answered_reply_times(&mut self) -> Percentiles {
        percentiles(&mut self.answered_us)
    }

    /// What happened since the last call, for the shell to log.
    pub fn events(&mut self) -> impl Iterator<Item = Event> + '_ {
        self.events.iter_mut().filter_map(Option::take)
    }

    /// The IPOC of the last packet taken.
    pub fn ipoc(&self) -> Option<u64> {
        self.last_ipoc
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Why the last reply held, if it did.
    pub fn holding(&self) -> Option<Hold> {
        self.holding
    }

    /// The controller's axis angles at the first packet (deg).
    pub fn start_deg(&self) -> Option<[f64; AXES]> {
        self.start_deg
    }

    /// The absolute commanded angles last sent (deg).
    pub fn commanded_deg(&self) -> [f64; AXES] {
        self.commanded_deg
    }

    /// Packet in → reply out (µs) over the session.
    pub fn reply_times(&mut self) -> Percentiles {
        percentiles(&mut self.reply_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::rsi::{write_rob, Parser};
    use std::net::Ipv4Addr;

    const CTL: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);
    const MS: u64 = 1_000_000;

    fn driver(correction: Correction) -> RsiDriver {
        let mut cfg = crate::config::rsi::load_rsi(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rsi.toml"),
        )
        .unwrap();
        cfg.correction = correction;
        cfg.signs = [1.0, -1.0, 1.0, 1.0, 1.0, 1.0];
        // 1 rad/s on every axis: 0.229° per 4 ms cycle
        RsiDriver::new(cfg, 0.004, [1.0; AXES], 1000)
    }

    fn rob(q: [f64; AXES], ipoc: u64) -> Vec<u8> {
        rob_delayed(q, 0, ipoc)
    }

    /// A packet whose `Delay` counts `delay` late packets.
    fn rob_delayed(q: [f64; AXES], delay: u64, ipoc: u64) -> Vec<u8> {
        let mut out = Vec::new();
        write_rob(&mut out, &q, &q, delay, ipoc);
        out
    }

    fn ak(reply: &[u8]) -> [f64; AXES] {
        Parser::sen().parse_sen(reply).unwrap().ak_deg
    }

    fn answer(stamp: u64, q_rad: [f64; AXES]) -> SetPointMsg {
        SetPointMsg {
            schema: SCHEMA_VERSION,
            state: 1,
            sequence: 1,
            stamp_ns: stamp,
            positions_rad: q_rad,
            velocities_rad_s: [0.0; AXES],
            accelerations_rad_s2: [0.0; AXES],
            joint_stamp_ns: stamp,
        }
    }

    #[test]
    fn the_arm_starts_where_it_stands_and_holds_without_a_set_point() {
        let mut d = driver(Correction::Absolute);
        let start = [10.0, -80.0, 85.0, 1.0, 2.0, 3.0];
        let js = d.packet(&rob(start, 100), CTL, 5 * MS).unwrap();
        assert_eq!(js.stamp_ns, 5 * MS);
        assert!((js.positions_rad[0] - 10f64.to_radians()).abs() < 1e-12);
        assert!(
            (js.positions_rad[1] - 80f64.to_radians()).abs() < 1e-12,
            "sign −1 on A2"
        );
        assert_eq!(d.start_deg(), Some(start));
        assert_eq!(ak(d.reply(None).unwrap()), [0.0; AXES], "hold at the start");
        assert_eq!(d.counts().holds_no_setpoint, 1);
        // a set-point for this packet: AK = commanded − start
        let js = d.packet(&rob(start, 104), CTL, 9 * MS).unwrap();
        let mut q = js.positions_rad;
        q[0] += 0.002; // 0.115°, inside one cycle at 1 rad/s
        assert_eq!(js.applied_setpoint, 0, "nothing passed on yet");
        let mut sp = answer(js.stamp_ns, q);
        sp.sequence = 41;
        let a = ak(d.reply(Some(&sp)).unwrap());
        assert!((a[0] - 0.002f64.to_degrees()).abs() < 1e-6, "{a:?}");
        // the daemon dies: holds repeat the last AK — never zero, which would jump to start
        // — and every state tells the daemon which set-point the arm still follows
        for k in 0..3 {
            let js = d
                .packet(&rob(start, 108 + 4 * k), CTL, (13 + 4 * k) * MS)
                .unwrap();
            assert_eq!(js.applied_setpoint, 41);
            let mut late = answer(js.stamp_ns - 1, q);
            late.sequence = 42 + k;
            assert_eq!(ak(d.reply(Some(&late)).unwrap()), a);
        }
        assert!(matches!(
            d.events().last(),
            Some(Event::Holding(Hold::NoSetPoint))
        ));
    }

    /// A first packet that counts late packets: this RSI session was answered before. In
    /// the absolute mode the start angles are unknown, so nothing is answered, ever; in the
    /// relative mode a hold (zero) keeps the arm where it is, so it is taken.
    #[test]
    fn an_absolute_session_answered_before_this_driver_is_not_answered() {
        let q = [5.0, -80.0, 70.0, 1.0, 2.0, 3.0];
        let late = |delay: u64, ipoc: u64| rob_delayed(q, delay, ipoc);
        let mut d = driver(Correction::Absolute);
        assert!(d.packet(&late(7, 100), CTL, MS).is_none());
        assert_eq!(
            d.unknown_session(),
            Some(UnknownSession::AnsweredBefore { delay: 7 })
        );
        assert!(d.packet(&late(8, 104), CTL, 5 * MS).is_none());
        assert!(d.reply(None).is_none(), "nothing to answer");
        assert_eq!((d.start_deg(), d.counts().replies), (None, 0));
        // a fresh session (no late packet yet), or the relative mode: taken
        let mut d = driver(Correction::Absolute);
        assert!(d.packet(&late(0, 100), CTL, MS).is_some());
        assert_eq!(d.unknown_session(), None);
        let mut d = driver(Correction::Relative);
        assert!(d.packet(&late(7, 100), CTL, MS).is_some());
        assert_eq!(d.unknown_session(), None);
    }

    /// RSI switched off and on again under a running driver (the KRL program run anew): the
    /// controller's clock (IPOC) jumps on by more cycles than it counted late. The new
    /// session's reference is not the driver's start angles: nothing more is answered (its
    /// last AK, sent again, would move the arm by the whole correction of the session
    /// before). The same jump counted late (packets lost while the driver was paused) is
    /// the same session, and a queue of consecutive packets is nothing new.
    #[test]
    fn a_new_rsi_session_under_a_running_driver_is_not_answered() {
        let start = [5.0, -80.0, 70.0, 1.0, 2.0, 3.0];
        let moved = [9.0, -80.0, 70.0, 1.0, 2.0, 3.0];
        let session = |d: &mut RsiDriver| {
            // the first session: the arm moved 4° on A1 by AK
            let mut t = MS;
            let mut ipoc = 1000;
            for k in 0..=40u64 {
                let q = std::array::from_fn(|i| start[i] + (moved[i] - start[i]) * k as f64 / 40.0);
                let js = d.packet(&rob(q, ipoc), CTL, t).unwrap();
                let q_rad: [f64; AXES] = std::array::from_fn(|i| js.positions_rad[i]);
                assert!(d.reply(Some(&answer(t, q_rad))).is_some());
                d.sent(t + 100_000);
                (t, ipoc) = (t + 4 * MS, ipoc + 4);
            }
            assert_eq!(d.holding(), None);
            (t, ipoc)
        };
        for delay in [true, false] {
            let mut d = driver(Correction::Absolute);
            let (t, ipoc) = session(&mut d);
            let packet = |late: u64, ipoc: u64| {
                if delay {
                    rob_delayed(moved, late, ipoc)
                } else {
                    let p = String::from_utf8(rob_delayed(moved, late, ipoc)).unwrap();
                    p.replace(&format!("<Delay D=\"{late}\" />"), "")
                        .into_bytes()
                }
            };
            // two seconds later, a new session from where the arm stands: Delay 0 again
            let next = ipoc + 2000;
            assert!(
                d.packet(&packet(0, next), CTL, t + 2000 * MS).is_none(),
                "{delay}"
            );
            let Some(UnknownSession::NewSession {
                last_ipoc, cycles, ..
            }) = d.unknown_session()
            else {
                panic!("{:?}", d.unknown_session())
            };
            assert_eq!((last_ipoc, cycles), (ipoc - 4, 501));
            assert!(d.reply(None).is_none(), "nothing to answer");
            assert!(d.packet(&packet(0, next + 4), CTL, t + 2004 * MS).is_none());
        }
        // lost packets the controller counted late: the same session, answered
        let mut d = driver(Correction::Absolute);
        let (t, ipoc) = session(&mut d);
        assert!(d
            .packet(&rob_delayed(moved, 120, ipoc + 500), CTL, t + 500 * MS)
            .is_some());
        assert_eq!(d.unknown_session(), None);
        // a queue of consecutive packets read back to back: the same session
        let mut d = driver(Correction::Absolute);
        let (t, ipoc) = session(&mut d);
        for k in 0..30 {
            assert!(d
                .packet(&rob(moved, ipoc + 4 * k), CTL, t + 300 * MS)
                .is_some());
        }
        assert_eq!(d.unknown_session(), None);
    }

    #[test]
    fn a_set_point_for_another_packet_a_jump_or_beyond_the_window_is_held() {
        let mut d = driver(Correction::Absolute);
        let start = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
        let js = d.packet(&rob(start, 1), CTL, MS).unwrap();
        // the answer to an older packet: not this cycle's
        let mut stale = answer(js.stamp_ns - 1, js.positions_rad);
        stale.positions_rad[0] += 0.001;
        assert_eq!(ak(d.reply(Some(&stale)).unwrap()), [0.0; AXES]);
        // a jump: 0.01 rad is 2.5 cycles at 1 rad/s
        let js = d.packet(&rob(start, 2), CTL, 5 * MS).unwrap();
        let mut q = js.positions_rad;
        q[3] += 0.01;
        assert_eq!(
            ak(d.reply(Some(&answer(js.stamp_ns, q))).unwrap()),
            [0.0; AXES]
        );
        assert_eq!(d.holding(), Some(Hold::Jump { axis: 3 }));
        // the window: walk A1 out at the speed limit until the 90° window holds it
        let mut cmd = js.positions_rad;
        let mut t = 5 * MS;
        let mut last = [0.0; AXES];
        for k in 0..2000u64 {
            t += 4 * MS;
            let js = d.packet(&rob(start, 3 + k), CTL, t).unwrap();
            cmd[0] += 0.0039;
            last = ak(d.reply(Some(&answer(js.stamp_ns, cmd))).unwrap());
            d.sent(t + MS / 10);
        }
        // held at the window's edge; the set-points walking on beyond it are then more
        // than a cycle from the commanded position too, and stay held
        assert!(last[0] <= 90.0 && last[0] > 89.0, "{last:?}");
        assert_eq!(d.counts().holds_window, 1);
        assert!(d.counts().holds_jump > 1);
    }

    /// A reply the controller may have dropped (sent late, or followed by a packet that
    /// counts a late one more) may have left the arm at the AK before it: the next set-point
    /// must be within one cycle at the speed limit of both, else it is held. Packets left
    /// unanswered for a newer one add nothing to doubt. (Before, a dropped reply was taken
    /// as sent, and the controller's next AK carried two or more cycles of travel.)
    #[test]
    fn a_reply_the_controller_may_have_dropped_is_not_taken_as_sent() {
        let start = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
        let rob_delay = |ipoc: u64, delay: u64| rob_delayed(start, delay, ipoc);
        // 0.003 rad per cycle on A1: 3/4 of a cycle at its 1 rad/s, so two are a jump
        let a1 = |k: f64| start[0] + (0.003 * k).to_degrees();
        // one cycle: the packet at `t` ms with `delay`, the set-point `k` steps out, the
        // reply sent `took` ms later; the AK on A1 sent
        let cycle = |d: &mut RsiDriver, ipoc: u64, delay: u64, k: f64, took: f64| {
            let t = ipoc * 4 * MS;
            let js = d.packet(&rob_delay(ipoc, delay), CTL, t).unwrap();
            let mut q = js.positions_rad;
            q[0] += 0.003 * k;
            let a = ak(d.reply(Some(&answer(js.stamp_ns, q))).unwrap())[0];
            d.sent(t + (took * MS as f64) as u64);
            a
        };
        let close = |a: f64, b: f64| (a - b).abs() < 1e-5; // AK has six decimals
        for late_by in ["its own clock", "the controller's Delay"] {
            let mut d = driver(Correction::Absolute);
            assert!(close(cycle(&mut d, 1, 0, 0.0, 0.1), 0.0));
            assert!(close(cycle(&mut d, 2, 0, 1.0, 0.1), a1(1.0)));
            let (took, delay) = if late_by == "its own clock" {
                (5.0, 0)
            } else {
                (0.1, 1)
            };
            // step 2 goes out; the controller may drop it (late, or its next Delay says so)
            assert!(close(cycle(&mut d, 3, 0, 2.0, took), a1(2.0)));
            // step 3 is one cycle from step 2 but two from step 1, where the arm may be
            let a = cycle(&mut d, 4, delay, 3.0, 0.1);
            assert!(close(a, a1(2.0)), "{late_by}: held at step 2, sent {a}");
            assert_eq!(d.holding(), Some(Hold::Doubt { axis: 0 }), "{late_by}");
            // that hold went out in time and was taken: the arm is at step 2 again
            assert!(
                close(cycle(&mut d, 5, delay, 3.0, 0.1), a1(3.0)),
                "{late_by}"
            );
            assert_eq!(d.counts().holds, 1, "{late_by}");
        }
        // a packet left unanswered for a newer one: RSI kept the AK it took, nothing else
        let mut d = driver(Correction::Absolute);
        cycle(&mut d, 1, 0, 0.0, 0.1);
        assert!(close(cycle(&mut d, 2, 0, 1.0, 0.1), a1(1.0)));
        d.packet(&rob_delay(3, 0), CTL, 12 * MS).unwrap();
        assert!(close(cycle(&mut d, 4, 1, 2.0, 0.1), a1(2.0)));
        assert_eq!((d.counts().unanswered, d.counts().holds), (1, 0));
    }

    #[test]
    fn foreign_malformed_and_backward_packets_are_refused_and_counted() {
        let mut d = driver(Correction::Absolute);
        let q = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
        let other = IpAddr::V4(Ipv4Addr::new(10, 0, 0, 9));
        assert!(d.packet(&rob(q, 10), other, MS).is_none());
        assert!(d.packet(b"<Rob><AIPos A1='1'/>", CTL, MS).is_none());
        assert!(d.packet(&rob(q, 10), CTL, MS).is_some());
        d.reply(None);
        assert!(
            d.packet(&rob(q, 10), CTL, 5 * MS).is_none(),
            "IPOC repeated"
        );
        assert!(
            d.packet(&rob(q, 6), CTL, 5 * MS).is_none(),
            "IPOC backwards"
        );
        assert!(d.reply(None).is_none(), "nothing to answer");
        let c = d.counts();
        assert_eq!(
            (c.foreign, c.malformed, c.ipoc_backwards, c.packets),
            (1, 1, 2, 1)
        );
        let told: Vec<Event> = d.events().collect();
        assert_eq!(told.len(), 4, "{told:?}"); // started, and the first of each refusal
    }

    #[test]
    fn relative_corrections_are_the_cycle_s_change_and_a_hold_is_zero() {
        let mut d = driver(Correction::Relative);
        let start = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
        let js = d.packet(&rob(start, 1), CTL, MS).unwrap();
        let mut q = js.positions_rad;
        q[2] += 0.003;
        let a = ak(d.reply(Some(&answer(js.stamp_ns, q))).unwrap());
        assert!((a[2] - 0.003f64.to_degrees()).abs() < 1e-6);
        d.packet(&rob(start, 2), CTL, 5 * MS).unwrap();
        assert_eq!(ak(d.reply(None).unwrap()), [0.0; AXES]);
    }

    /// One cycle of the model controller below: its packet lost on the way, or left queued
    /// behind the next one (the driver paused); the daemon's answer, in steps of the speed
    /// limit from where the arm is (none, or not a number); when the reply goes out (µs
    /// after the packet; late after 4000) and whether the network drops it.
    #[derive(Debug, Clone)]
    struct Cycle {
        lost: bool,
        queued: bool,
        answer: Option<[f64; AXES]>,
        nan: bool,
        reply_us: u64,
        dropped: bool,
    }

    fn cycle() -> impl proptest::strategy::Strategy<Value = Cycle> {
        use proptest::prelude::*;
        let steps = prop_oneof![
            8 => proptest::array::uniform6(-1.6..1.6f64),
            1 => proptest::array::uniform6(-30.0..30.0f64),
        ];
        (
            proptest::bool::weighted(0.05),
            proptest::bool::weighted(0.1),
            proptest::option::weighted(0.9, steps),
            proptest::bool::weighted(0.02),
            prop_oneof![8 => 0..3000u64, 1 => 3000..9000u64],
            proptest::bool::weighted(0.05),
        )
            .prop_map(|(lost, queued, answer, nan, reply_us, dropped)| Cycle {
                lost,
                queued,
                answer,
                nan,
                reply_us,
                dropped,
            })
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 400,
            rng_seed: proptest::test_runner::RngSeed::Fixed(1),
            ..proptest::prelude::ProptestConfig::default()
        })]
        /// Against a model KR C4 (it takes a reply that arrives within its cycle, keeps the
        /// correction in effect otherwise and counts the packet late in `Delay`), whatever
        /// the packets lost or queued, the daemon's answers (within a cycle at the speed
        /// limit, jumps, none, not a number) and replies sent late or dropped: every
        /// correction the controller takes moves each axis at most one cycle at the speed
        /// limit, and an absolute one stays inside the AXISCORR window.
        #[test]
        fn no_correction_the_controller_takes_moves_an_axis_faster_than_its_limit(
            absolute: bool,
            cycles in proptest::collection::vec(cycle(), 1..300),
        ) {
            let correction = if absolute { Correction::Absolute } else { Correction::Relative };
            let mut d = driver(correction);
            let limit = d.cfg.ak_limit_deg;
            let step_deg = 1f64.to_degrees() * 0.004;
            let start = [10.0, -80.0, 85.0, 1.0, 2.0, 3.0];
            // the controller: the correction in effect (absolute: the last AK taken;
            // relative: the sum of those taken), its late count, packets queued
            let (mut in_effect, mut delay) = ([0.0f64; AXES], 0u64);
            let mut queue: Vec<Vec<u8>> = Vec::new();
            for (c, cy) in cycles.iter().enumerate() {
                let ipoc = 1000 + 4 * c as u64;
                let t = (c as u64 + 1) * 4 * MS;
                let arm: [f64; AXES] = std::array::from_fn(|i| start[i] + in_effect[i]);
                let packet = rob_delayed(arm, delay, ipoc);
                if cy.lost || cy.queued {
                    if cy.queued {
                        queue.push(packet);
                    }
                    delay += 1;
                    continue;
                }
                for q in queue.drain(..) {
                    d.packet(&q, CTL, t);
                }
                let Some(js) = d.packet(&packet, CTL, t + 100_000) else {
                    delay += 1;
                    continue;
                };
                let sp = cy.answer.map(|m| {
                    let q = std::array::from_fn(|i| {
                        if cy.nan && i == 2 {
                            f64::NAN
                        } else {
                            js.positions_rad[i] + m[i] * 0.004
                        }
                    });
                    answer(js.stamp_ns, q)
                });
                let Some(reply) = d.reply(sp.as_ref()) else {
                    delay += 1;
                    continue;
                };
                let sen = Parser::sen().parse_sen(reply).unwrap();
                d.sent(t + 100_000 + cy.reply_us * 1000);
                let taken = cy.reply_us <= 4000 && !cy.dropped && sen.ipoc == ipoc;
                if !taken {
                    delay += 1;
                    continue;
                }
                for i in 0..AXES {
                    let moved = if absolute { sen.ak_deg[i] - in_effect[i] } else { sen.ak_deg[i] };
                    proptest::prop_assert!(
                        moved.abs() <= step_deg + 1e-5,
                        "cycle {}: A{} moved {}° (limit {}°)", c, i + 1, moved, step_deg
                    );
                    in_effect[i] = if absolute { sen.ak_deg[i] } else { in_effect[i] + sen.ak_deg[i] };
                    if absolute {
                        proptest::prop_assert!(in_effect[i].abs() <= limit[i] + 1e-5);
                    }
                }
            }
        }
    }

    #[test]
    fn a_reply_after_the_cycle_is_late() {
        let mut d = driver(Correction::Absolute);
        let q = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
        d.packet(&rob(q, 1), CTL, MS).unwrap();
        d.reply(None);
        d.sent(MS + 200_000);
        d.packet(&rob(q, 2), CTL, 5 * MS).unwrap();
        d.reply(None);
        d.sent(10 * MS);
        assert_eq!(d.counts().late_replies, 1);
        let p = d.reply_times();
        assert_eq!(p.count, 2);
        assert!((p.max - 5000.0).abs() < 1e-6);
    }
}
