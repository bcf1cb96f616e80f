//! The daemon's decisions, without I/O: which input is taken and which ignored, when a tick
//! is due, what the operator's commands do, what each tick publishes, and the session's
//! statistics. The shell in [`super::run`] only moves decoded messages in and out of
//! iceoryx2 and reads the clock; everything here takes `now` as an argument, so it is tested
//! deterministically without processes (duplicates, a restarted peer, reordered stamps,
//! commands, a clock that jumps).
//!
//! Like [`Controller::step`], nothing here allocates once built, logs, blocks or panics on
//! input: what a person should hear of goes out as [`Notice`]s for the shell to log off the
//! hot path.

use nalgebra::{Point3, Vector3};

use crate::config::rig::Rig;
use crate::control::{
    Controller, FollowConfig, MarkerSample, Probe, RobotState, SetPoint, State, StopReason,
    TickInputs,
};
use crate::core::mocap::Volume;
use crate::core::stats::percentiles;
use crate::ipc::messages::*;
use crate::ipc::session::{MarkersLog, TickLog};

use super::DaemonSummary;

/// What starts a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// Each new joint state (the robot's cycle); the daemon's own timer only when the robot
    /// is silent for two cycles.
    Robot,
    /// The daemon's own timer, one tick per cycle, unrelated to when the robot asks.
    Timer,
}

/// The input services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    JointState,
    MarkerFrame,
    Command,
}

impl Input {
    pub fn name(self) -> &'static str {
        match self {
            Input::JointState => "joint state",
            Input::MarkerFrame => "marker frame",
            Input::Command => "command",
        }
    }
}

/// Why an input was ignored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ignored {
    /// Its `schema` field is not [`SCHEMA_VERSION`].
    Schema(u32),
    /// A non-finite position or velocity (of a valid marker).
    NonFinite,
    /// A marker count a frame cannot hold, or a valid flag neither 0 nor 1.
    Malformed,
    /// Not newer than the newest taken (a duplicate, a replay, a reordered message; for
    /// commands: a sequence not above the last accepted one).
    NotNewer,
    /// Stamped more than [`FUTURE_TOLERANCE_NS`] ahead of the daemon's clock (a peer on
    /// another clock than CLOCK_MONOTONIC).
    Future { ahead_ns: u64 },
    /// A command code other than enable or disable.
    UnknownCommand(u32),
}

impl Ignored {
    fn index(self) -> u32 {
        match self {
            Ignored::Schema(_) => 0,
            Ignored::NonFinite => 1,
            Ignored::Malformed => 2,
            Ignored::NotNewer => 3,
            Ignored::Future { .. } => 4,
            Ignored::UnknownCommand(_) => 5,
        }
    }
}

/// What the shell should log (never from the hot loop itself: see [`Daemon::notices`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Notice {
    State {
        from: State,
        to: State,
        reason: Option<StopReason>,
        /// How old the robot state was at this tick (ns).
        robot_age_ns: u64,
    },
    /// The first input of its service ignored for this reason.
    Ignored {
        input: Input,
        why: Ignored,
    },
    Command {
        enable: bool,
        sequence: u64,
    },
    /// Cycles went unanswered; reported the first time and whenever the total doubles.
    Missed {
        total: u64,
    },
    /// Joint states arrive faster than the cycle: taken as measurements, but ticks come no
    /// faster than one per cycle (each tick advances the plan by a whole cycle).
    FastJointStates {
        gap_ns: u64,
    },
}

/// A stamp this far ahead of the daemon's clock is from another clock, not early.
pub const FUTURE_TOLERANCE_NS: u64 = 10_000_000;
/// Cycles without a joint state after which the robot clock falls back to the timer.
pub const SILENCE_CYCLES: u64 = 2;
const NOTICES: usize = 16;

/// How the daemon runs.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub clock: Clock,
    /// Enabled from the start.
    pub enable: bool,
    /// Ticks whose figures are kept for the summary (preallocated; later ticks are not
    /// counted in the percentiles).
    pub record_ticks: usize,
}

/// The daemon's state between messages.
pub struct Daemon {
    ctl: Controller,
    nominal: Volume,
    centre: Vector3<f64>,
    clock: Clock,
    cycle_ns: u64,
    enable: bool,
    shutting_down: bool,
    /// The daemon's time origin (ns): the controller's seconds count from here.
    t0_ns: Option<u64>,
    // joint states
    robot: Option<RobotState>,
    last_joint_stamp: u64,
    answered_stamp: u64,
    next_answer_ns: u64,
    pending_joint: bool,
    // markers
    last_exposure: u64,
    newest_exposure: Option<u64>,
    frames: [MarkerFrame; MAX_MARKERS],
    n_frames: usize,
    // commands
    last_command: u64,
    // tick timing
    last_tick_ns: Option<u64>,
    last_tick_timer: bool,
    next_deadline_ns: u64,
    tick_start_ns: u64,
    tick_answers: u64,
    first_tick_ns: Option<u64>,
    // outputs of the last tick
    sequence: u64,
    setpoint: Option<SetPointMsg>,
    /// The latest set-point that answered a joint state: the latest one a driver can have
    /// passed on (the timer's, while the robot is silent, answer none).
    answer: Option<SetPointMsg>,
    /// The set-point the driver last said it passed on (the latest one then), with its
    /// `applied_setpoint` code: where it holds the arm while it goes on naming it.
    applied: Option<(u32, SetPoint)>,
    /// Joint states in a row that named a hold.
    held_run: u32,
    /// A joint state named one of the daemon's set-points (see `held_by`: a new driver).
    driver_named: bool,
    /// From the newest joint state, for the next tick: the driver held the arm there.
    held: Option<SetPoint>,
    held_ticks: u64,
    globals: [GlobalMarkers; MAX_MARKERS],
    n_globals: usize,
    tick_log: TickLog,
    status: Status,
    mode: (State, Option<StopReason>),
    following_with_markers: bool,
    // counters
    markers_rx: u64,
    rejected: u64,
    joints_rx: u64,
    ignored: [u64; 3],
    ignored_logged: u32,
    missed: u64,
    missed_reported: u64,
    fast_reported: bool,
    frames_dropped: u64,
    early: u64,
    robot_gap_max_ns: u64,
    notices: [Notice; NOTICES],
    n_notices: usize,
    notices_dropped: u64,
    // statistics
    states: [u64; 5],
    tracked: u64,
    inside: u64,
    tick_us: Vec<f64>,
    age_ms: Vec<f64>,
    err_mm: Vec<f64>,
    answer_us: Vec<f64>,
}

/// Where a plan held by the driver at set-point `sp` goes on from, told by joint state `m`:
/// the held position, at the arm's measured velocity, accelerating from nothing. A hold
/// stops the commanded motion, and the arm slows under it (a servo's lag: a cycle's hold
/// leaves most of its speed, a paused daemon's several leave it standing); going on at the
/// held set-point's own velocity would restart a standing arm at that speed in one cycle.
fn resumed(sp: SetPoint, m: &JointState) -> SetPoint {
    SetPoint {
        q: sp.q,
        qd: m.velocities_rad_s,
        qdd: [0.0; JOINTS],
    }
}

/// The longest hold planned from: 64 cycles, 256 ms at 4 ms. After a longer one the plan runs
/// on from itself, and the tracking-error stop acts if the arm is too far from it.
const HOLD_LIMIT: u32 = 64;

fn state_code(s: State) -> u32 {
    StateCode::from(s).0
}

fn joint_finite(m: &JointState) -> bool {
    m.positions_rad
        .iter()
        .chain(&m.velocities_rad_s)
        .all(|v| v.is_finite())
}

/// Why a frame cannot be taken whole, if it cannot: a count it cannot hold, a valid flag
/// other than 0 or 1, a valid marker not finite. Slots at and beyond `count`, and the
/// positions of slots flagged 0, are never read.
fn frame_fault(f: &MarkerFrame) -> Option<Ignored> {
    let n = f.count as usize;
    if n > MAX_MARKERS {
        return Some(Ignored::Malformed);
    }
    for k in 0..n {
        match f.valid[k] {
            0 => {}
            1 if f.positions_m[k].iter().all(|v| v.is_finite()) => {}
            1 => return Some(Ignored::NonFinite),
            _ => return Some(Ignored::Malformed),
        }
    }
    None
}

impl Daemon {
    pub fn new(rig: &Rig, cfg: FollowConfig, s: Settings) -> Self {
        let cycle_ns = ((rig.cycle_s * 1e9).round() as u64).max(1);
        let empty_globals = GlobalMarkers {
            schema: SCHEMA_VERSION,
            count: 0,
            sequence: 0,
            exposure_ns: 0,
            positions_m: [[0.0; 3]; MAX_MARKERS],
            valid: [0; MAX_MARKERS],
        };
        Self {
            ctl: rig.controller(cfg),
            nominal: rig.mocap.nominal,
            centre: rig.mocap.nominal.centre(),
            clock: s.clock,
            cycle_ns,
            enable: s.enable,
            shutting_down: false,
            t0_ns: None,
            robot: None,
            last_joint_stamp: 0,
            answered_stamp: 0,
            next_answer_ns: 0,
            pending_joint: false,
            last_exposure: 0,
            newest_exposure: None,
            frames: [MarkerFrame::empty(); MAX_MARKERS],
            n_frames: 0,
            last_command: 0,
            last_tick_ns: None,
            last_tick_timer: true,
            next_deadline_ns: 0,
            tick_start_ns: 0,
            tick_answers: 0,
            first_tick_ns: None,
            sequence: 0,
            setpoint: None,
            answer: None,
            applied: None,
            held_run: 0,
            driver_named: false,
            held: None,
            held_ticks: 0,
            globals: [empty_globals; MAX_MARKERS],
            n_globals: 0,
            tick_log: TickLog::default(),
            status: Status {
                schema: SCHEMA_VERSION,
                state: 0,
                sequence: 0,
                stamp_ns: 0,
                centring_error_m: [0.0; 3],
                centring_valid: 0,
                solver: 0,
                tick_ns: 0,
                marker_age_ns: 0,
                markers_received: 0,
                markers_rejected: 0,
                stop_reason: 0,
                enabled: 0,
                joint_stamp_ns: 0,
                robot_age_ns: 0,
                robot_gap_max_ns: 0,
                command_sequence: 0,
                ignored_joint_states: 0,
                ignored_marker_frames: 0,
                ignored_commands: 0,
                missed_cycles: 0,
            },
            mode: (State::Idle, None),
            following_with_markers: false,
            markers_rx: 0,
            rejected: 0,
            joints_rx: 0,
            ignored: [0; 3],
            ignored_logged: 0,
            missed: 0,
            missed_reported: 0,
            fast_reported: false,
            frames_dropped: 0,
            early: 0,
            robot_gap_max_ns: 0,
            notices: [Notice::Missed { total: 0 }; NOTICES],
            n_notices: 0,
            notices_dropped: 0,
            states: [0; 5],
            tracked: 0,
            inside: 0,
            tick_us: Vec::with_capacity(s.record_ticks),
            age_ms: Vec::with_capacity(s.record_ticks),
            err_mm: Vec::with_capacity(s.record_ticks),
            answer_us: Vec::with_capacity(s.record_ticks),
        }
    }

    /// The controller's clock (s) for a time of the host's (ns).
    fn secs(&self, ns: u64) -> f64 {
        let t0 = self.t0_ns.unwrap_or(ns);
        (ns as i128 - t0 as i128) as f64 * 1e-9
    }

    fn note(&mut self, n: Notice) {
        if self.n_notices < NOTICES {
            self.notices[self.n_notices] = n;
            self.n_notices += 1;
        } else {
            self.notices_dropped += 1;
        }
    }

    fn ignore(&mut self, input: Input, why: Ignored) {
        self.ignored[input as usize] += 1;
        let bit = 1u32 << (input as u32 * 8 + why.index());
        if self.ignored_logged & bit == 0 {
            self.ignored_logged |= bit;
            self.note(Notice::Ignored { input, why });
        }
    }

    fn miss(&mut self, cycles: u64) {
        self.missed += cycles;
        if self.missed >= 2 * self.missed_reported.max(1) || self.missed_reported == 0 {
            self.missed_reported = self.missed;
            self.note(Notice::Missed { total: self.missed });
        }
    }

    /// A joint state from the driver, received at `now_ns`. Taken if it is sane and newer
    /// than the newest taken, by stamp: a restarted driver starts its sequence again but
    /// its stamps move on.
    pub fn joint_state(&mut self, m: &JointState, now_ns: u64) {
        let why = if m.schema != SCHEMA_VERSION {
            Some(Ignored::Schema(m.schema))
        } else if !joint_finite(m) {
            // the driver's error; if no good state follows, the stale-state stop acts
            Some(Ignored::NonFinite)
        } else if m.stamp_ns <= self.last_joint_stamp {
            Some(Ignored::NotNewer)
        } else if m.stamp_ns > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            Some(Ignored::Future {
                ahead_ns: m.stamp_ns - now_ns,
            })
        } else {
            None
        };
        if let Some(why) = why {
            self.ignore(Input::JointState, why);
            return;
        }
        self.t0_ns.get_or_insert(now_ns);
        if self.last_joint_stamp != 0 {
            self.robot_gap_max_ns = self
                .robot_gap_max_ns
                .max(m.stamp_ns - self.last_joint_stamp);
        }
        self.last_joint_stamp = m.stamp_ns;
        self.joints_rx += 1;
        self.robot = Some(RobotState {
            stamp_s: self.secs(m.stamp_ns),
            q: m.positions_rad,
            qd: m.velocities_rad_s,
        });
        self.held = self.held_by(m);
        if self.clock != Clock::Robot {
            return;
        }
        if m.stamp_ns < self.next_answer_ns {
            self.early += 1;
            // a measurement, but no tick of its own: each tick plans a whole cycle ahead, so
            // ticks may come no faster than the cycle on average, whatever the driver does
            if !self.fast_reported {
                self.fast_reported = true;
                self.note(Notice::FastJointStates {
                    gap_ns: m.stamp_ns.saturating_sub(self.answered_stamp),
                });
            }
            return;
        }
        if self.pending_joint {
            // the previous state was superseded before a tick answered it
            self.miss(1);
        }
        self.pending_joint = true;
    }

    /// Where the driver holds the arm, if joint state `m`'s code (docs/ipc.md,
    /// `applied_setpoint`) says the last set-point it passed on is not the latest one
    /// published. A hold names the set-point an earlier state named as the latest, and goes
    /// on naming it; or it names the latest set-point that answered a state, past which only
    /// the timer ticked (the robot silent: those answer no state and no driver passes them
    /// on). A code that moves in any other way (a driver filling the field with something
    /// else) or holds longer than `HOLD_LIMIT` says nothing: planned on from an older
    /// set-point than the arm was sent, the next one would move it back.
    ///
    /// A 0 says the driver passed none on. After states that named one it is a new driver
    /// (one restarted; the relative RSI mode rejoins a running session), its arm stopped
    /// where the old one left it: a plan still in motion (a stale-state stop under way, or
    /// following after a short gap) would go on from the old driver's last set-point and
    /// its own cycles since, several cycles' travel from the arm. While the arm stands it
    /// is held there, at rest, until the new driver names a set-point it passed on (its
    /// first replies may be held, for no set-point in time). While it moves, or from a driver
    /// that always sends 0, a 0 says nothing.
    fn held_by(&mut self, m: &JointState) -> Option<SetPoint> {
        let code = m.applied_setpoint;
        if code == 0 {
            let standing = m
                .velocities_rad_s
                .iter()
                .all(|v| v.abs() < crate::control::STANDING_RAD_S);
            if !(self.driver_named && standing) {
                self.applied = None;
                return None;
            }
            (self.applied, self.held_run) = (None, 0);
            return Some(SetPoint {
                q: m.positions_rad,
                qd: [0.0; JOINTS],
                qdd: [0.0; JOINTS],
            });
        }
        self.driver_named = true;
        let latest = self.setpoint?;
        let plan = |m: SetPointMsg| SetPoint {
            q: m.positions_rad,
            qd: m.velocities_rad_s,
            qdd: m.accelerations_rad_s2,
        };
        if code == applied_code(latest.sequence) {
            (self.applied, self.held_run) = (Some((code, plan(latest))), 0);
            // The driver passed the latest set-point on, but the robot ran two cycles or more
            // past the state it answered with no newer one (the daemon paused): the driver
            // held the arm there meanwhile. (Half a cycle more, so that a state delayed on
            // its way, whose robot did not hold, is not taken for one; after a single missed
            // cycle the arm has most of its speed, and the plan's own velocity is as good.)
            let ran_on = latest.joint_stamp_ns != 0
                && m.stamp_ns
                    >= latest
                        .joint_stamp_ns
                        .saturating_add(2 * self.cycle_ns + self.cycle_ns / 2);
            return ran_on.then(|| resumed(plan(latest), m));
        }
        let newly_named = self.applied.is_none_or(|(named, _)| named != code);
        if let Some(a) = self
            .answer
            .filter(|a| newly_named && code == applied_code(a.sequence))
        {
            (self.applied, self.held_run) = (Some((code, plan(a))), 0);
        }
        match self.applied {
            Some((named, sp)) if named == code && self.held_run < HOLD_LIMIT => {
                self.held_run += 1;
                Some(resumed(sp, m))
            }
            _ => {
                self.applied = None;
                None
            }
        }
    }

    /// A marker frame from the Mocap, received at `now_ns`: taken whole or not at all.
    pub fn marker_frame(&mut self, f: &MarkerFrame, now_ns: u64) {
        let why = if f.schema != SCHEMA_VERSION {
            Some(Ignored::Schema(f.schema))
        } else if let Some(fault) = frame_fault(f) {
            Some(fault)
        } else if f.exposure_ns <= self.last_exposure {
            Some(Ignored::NotNewer)
        } else if f.exposure_ns > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            Some(Ignored::Future {
                ahead_ns: f.exposure_ns - now_ns,
            })
        } else {
            None
        };
        if let Some(why) = why {
            self.ignore(Input::MarkerFrame, why);
            return;
        }
        self.t0_ns.get_or_insert(now_ns);
        self.last_exposure = f.exposure_ns;
        self.markers_rx += 1;
        if self.n_frames == MAX_MARKERS {
            // more frames than a tick takes: the oldest goes (the newest matter most)
            self.frames.copy_within(1.., 0);
            self.n_frames -= 1;
            self.frames_dropped += 1;
        }
        self.frames[self.n_frames] = *f;
        self.n_frames += 1;
    }

    /// An operator command. Its sequence must exceed the last accepted one (from any
    /// publisher); the acknowledgement is `Status.command_sequence`.
    pub fn command(&mut self, c: &Command) {
        let why = if c.schema != SCHEMA_VERSION {
            Some(Ignored::Schema(c.schema))
        } else if c.sequence <= self.last_command {
            Some(Ignored::NotNewer)
        } else if c.command != COMMAND_ENABLE && c.command != COMMAND_DISABLE {
            Some(Ignored::UnknownCommand(c.command))
        } else {
            None
        };
        if let Some(why) = why {
            self.ignore(Input::Command, why);
            return;
        }
        self.last_command = c.sequence;
        self.enable = c.command == COMMAND_ENABLE;
        self.note(Notice::Command {
            enable: self.enable,
            sequence: c.sequence,
        });
    }

    /// From now on, disabled whatever the commands say: the arm is brought to rest.
    pub fn shut_down(&mut self) {
        self.shutting_down = true;
    }

    /// The next time (ns) a tick is due without a new input.
    pub fn next_wake(&self, now_ns: u64) -> u64 {
        match (self.clock, self.last_tick_ns) {
            (_, None) => now_ns,
            (Clock::Robot, _) if self.pending_joint => now_ns,
            (Clock::Robot, Some(t)) => {
                t + if self.last_tick_timer {
                    self.cycle_ns
                } else {
                    SILENCE_CYCLES * self.cycle_ns
                }
            }
            (Clock::Timer, Some(_)) => self.next_deadline_ns,
        }
    }

    /// Whether a tick is due at `now_ns`.
    pub fn due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_wake(now_ns)
    }

    /// One tick at `now_ns`: the controller steps on what arrived; the set-point to publish,
    /// if any (none before the first robot state: there is nothing safe to command).
    /// [`Daemon::globals`], [`Daemon::tick_log`] hold the tick's other outputs, and
    /// [`Daemon::finish`] its status once published.
    pub fn tick(&mut self, now_ns: u64) -> Option<SetPointMsg> {
        self.tick_probed(now_ns, &mut ())
    }

    /// [`Daemon::tick`], with the controller's stages told to `probe`.
    pub fn tick_probed<P: Probe>(&mut self, now_ns: u64, probe: &mut P) -> Option<SetPointMsg> {
        self.t0_ns.get_or_insert(now_ns);
        let answers = self.clock == Clock::Robot && self.pending_joint;
        self.pending_joint = false;
        if answers {
            self.answered_stamp = self.last_joint_stamp;
            // The earliest stamp the next answered state may carry: a token bucket of one
            // tick per cycle, which lets a state come up to ¾ of a cycle early after a late
            // one (a driver's jitter) but never lets ticks outrun the cycle on average, nor
            // burst after a pause (the bucket never lags more than ¾ cycle behind).
            self.next_answer_ns = self
                .next_answer_ns
                .max(self.answered_stamp.saturating_sub(self.cycle_ns * 3 / 4))
                + self.cycle_ns;
        }
        self.tick_answers = if answers { self.last_joint_stamp } else { 0 };
        match self.clock {
            Clock::Timer if self.last_tick_ns.is_some() => {
                if now_ns >= self.next_deadline_ns + self.cycle_ns {
                    // late: re-synchronise, never tick back to back to catch up (each tick
                    // advances the plan by a cycle: the driver would see a jump)
                    let behind = (now_ns - self.next_deadline_ns) / self.cycle_ns;
                    self.miss(behind);
                    self.next_deadline_ns = now_ns + self.cycle_ns;
                } else {
                    self.next_deadline_ns += self.cycle_ns;
                }
            }
            Clock::Timer => self.next_deadline_ns = now_ns + self.cycle_ns,
            Clock::Robot => {}
        }
        self.last_tick_timer = !answers;
        self.last_tick_ns = Some(now_ns);
        self.first_tick_ns.get_or_insert(now_ns);
        self.tick_start_ns = now_ns;

        let now = self.secs(now_ns);
        let mut batch = [MarkerSample {
            exposure_s: 0.0,
            position_c: Vector3::zeros(),
            bar_pose: None,
        }; MAX_MARKERS];
        let mut n = 0;
        for k in 0..self.n_frames {
            let f = self.frames[k];
            if f.count >= 1 && f.valid[0] == 1 {
                let p = f.positions_m[0];
                batch[n] = MarkerSample {
                    exposure_s: self.secs(f.exposure_ns),
                    position_c: Vector3::new(p[0], p[1], p[2]),
                    bar_pose: None,
                };
                n += 1;
                self.newest_exposure = Some(f.exposure_ns);
            }
        }
        let enable = self.enable && !self.shutting_down;
        let held = self.held.take();
        self.held_ticks += held.is_some() as u64;
        let r = self.ctl.step_probed(
            &TickInputs {
                now,
                markers: &batch[..n],
                robot: self.robot,
                enable,
                held,
            },
            probe,
        );
        // The frames in F, each with the bar pose at its exposure (after the step, whose
        // joint history now covers this tick). Only what was seen is flagged valid.
        self.n_globals = 0;
        for k in 0..self.n_frames {
            let f = self.frames[k];
            let Some(cam) = self.ctl.bar_pose_at(self.secs(f.exposure_ns)) else {
                continue;
            };
            let g = &mut self.globals[self.n_globals];
            g.count = f.count;
            g.sequence = f.sequence;
            g.exposure_ns = f.exposure_ns;
            g.positions_m = [[0.0; 3]; MAX_MARKERS];
            g.valid = [0; MAX_MARKERS];
            for j in 0..(f.count as usize).min(MAX_MARKERS) {
                if f.valid[j] != 1 {
                    continue;
                }
                let q = cam * Point3::from(Vector3::from(f.positions_m[j]));
                if q.coords.iter().all(|v| v.is_finite()) {
                    g.positions_m[j] = [q.x, q.y, q.z];
                    g.valid[j] = 1;
                }
            }
            self.n_globals += 1;
        }
        self.n_frames = 0;

        self.tick_log.now_s = now;
        self.tick_log.enable = enable;
        self.tick_log.robot = self.robot;
        self.tick_log.n_markers = n;
        for (m, b) in self.tick_log.markers.iter_mut().zip(&batch[..n]) {
            *m = (
                b.exposure_s,
                [b.position_c.x, b.position_c.y, b.position_c.z],
            );
        }
        self.tick_log.setpoint = r.setpoint;
        self.tick_log.state = state_code(r.state);
        self.tick_log.held = held;

        let robot_age_ns = match self.last_joint_stamp {
            0 => 0,
            s => now_ns.saturating_sub(s),
        };
        if (r.state, r.stop_reason) != self.mode {
            self.note(Notice::State {
                from: self.mode.0,
                to: r.state,
                reason: r.stop_reason,
                robot_age_ns,
            });
            self.mode = (r.state, r.stop_reason);
        }
        self.rejected += r.rejected as u64;
        self.sequence += 1;
        if applied_code(self.sequence) == 0 {
            // a driver names the set-point it passed on by these 32 bits, and 0 names none:
            // no set-point carries 0 (one number skipped every 2³² ticks, 199 days at 4 ms)
            self.sequence += 1;
        }
        self.states[state_code(r.state) as usize] += 1;
        self.following_with_markers = n > 0 && r.state == State::Following;
        if let Some(e) = r.centring_error {
            self.tracked += 1;
            self.inside += self.nominal.contains(&(e + self.centre)) as u64;
            if self.err_mm.len() < self.err_mm.capacity() {
                self.err_mm.push(e.norm() * 1e3);
            }
        }
        let e = r.centring_error.unwrap_or_else(Vector3::zeros);
        self.status = Status {
            schema: SCHEMA_VERSION,
            state: state_code(r.state),
            sequence: self.sequence,
            stamp_ns: now_ns,
            centring_error_m: [e.x, e.y, e.z],
            centring_valid: r.centring_error.is_some() as u32,
            solver: SolverCode::from(r.solver).0,
            tick_ns: 0,
            marker_age_ns: 0,
            markers_received: self.markers_rx,
            markers_rejected: self.rejected,
            stop_reason: StopCode::from(r.stop_reason).0,
            enabled: enable as u32,
            joint_stamp_ns: self.tick_answers,
            robot_age_ns,
            robot_gap_max_ns: self.robot_gap_max_ns,
            command_sequence: self.last_command,
            ignored_joint_states: self.ignored[Input::JointState as usize],
            ignored_marker_frames: self.ignored[Input::MarkerFrame as usize],
            ignored_commands: self.ignored[Input::Command as usize],
            missed_cycles: self.missed,
        };
        self.setpoint = self.ctl.setpoint().map(|_| SetPointMsg {
            schema: SCHEMA_VERSION,
            state: state_code(r.state),
            sequence: self.sequence,
            stamp_ns: now_ns,
            positions_rad: r.setpoint.q,
            velocities_rad_s: r.setpoint.qd,
            accelerations_rad_s2: r.setpoint.qdd,
            joint_stamp_ns: self.tick_answers,
        });
        if self.tick_answers != 0 {
            self.answer = self.setpoint;
        }
        self.setpoint
    }

    /// The status of the last tick, completed with when it is published (`done_ns`), and
    /// the tick's figures recorded.
    pub fn finish(&mut self, done_ns: u64) -> Status {
        let tick_ns = done_ns.saturating_sub(self.tick_start_ns);
        let age = self
            .newest_exposure
            .map_or(0, |e| done_ns.saturating_sub(e));
        self.status.stamp_ns = done_ns;
        self.status.tick_ns = tick_ns;
        self.status.marker_age_ns = age;
        if self.tick_us.len() < self.tick_us.capacity() {
            self.tick_us.push(tick_ns as f64 * 1e-3);
        }
        if self.following_with_markers && self.age_ms.len() < self.age_ms.capacity() {
            self.age_ms.push(age as f64 * 1e-6);
        }
        if self.tick_answers != 0
            && self.setpoint.is_some()
            && self.answer_us.len() < self.answer_us.capacity()
        {
            self.answer_us
                .push(done_ns.saturating_sub(self.tick_answers) as f64 * 1e-3);
        }
        self.status
    }

    /// The last tick's marker frames in F.
    pub fn globals(&self) -> &[GlobalMarkers] {
        &self.globals[..self.n_globals]
    }

    /// A marker frame in F as the session log records it.
    pub fn marker_log(&self, g: &GlobalMarkers) -> MarkersLog {
        MarkersLog {
            exposure_s: self.secs(g.exposure_ns),
            count: g.count as usize,
            positions_m: g.positions_m,
            valid: g.valid,
        }
    }

    /// The last tick as the session log records it (its inputs and set-point).
    pub fn tick_log(&self) -> &TickLog {
        &self.tick_log
    }

    /// What happened since the last call, for the shell to log; then forgotten.
    pub fn notices(&mut self) -> &[Notice] {
        let n = self.n_notices;
        self.n_notices = 0;
        &self.notices[..n]
    }

    pub fn state(&self) -> State {
        self.mode.0
    }

    pub fn enabled(&self) -> bool {
        self.enable && !self.shutting_down
    }

    /// Idle or faulted with the set-point at rest (or never a set-point): the arm stands.
    pub fn at_rest(&self) -> bool {
        let resting = self
            .ctl
            .setpoint()
            .is_none_or(|sp| sp.qd.iter().all(|v| v.abs() < 1e-6));
        matches!(self.mode.0, State::Idle | State::Faulted) && resting
    }

    /// Robot cycles not answered so far.
    pub fn missed_cycles(&self) -> u64 {
        self.missed
    }

    /// The session's figures; the shell adds what only it knows (the log's fate, the OS's
    /// real-time refusals).
    pub fn summary(&mut self) -> DaemonSummary {
        let ticks: u64 = self.states.iter().sum();
        let cycle_s = self.cycle_ns as f64 * 1e-9;
        DaemonSummary {
            ticks,
            duration_s: match (self.first_tick_ns, self.last_tick_ns) {
                (Some(a), Some(b)) => (b - a) as f64 * 1e-9 + cycle_s,
                _ => 0.0,
            },
            states_s: State::ALL
                .iter()
                .map(|s| {
                    (
                        s.name().to_string(),
                        self.states[state_code(*s) as usize] as f64 * cycle_s,
                    )
                })
                .collect(),
            in_nominal_fraction: if self.tracked > 0 {
                self.inside as f64 / self.tracked as f64
            } else {
                0.0
            },
            centring_error_mm: percentiles(&mut self.err_mm),
            tick_compute_us: percentiles(&mut self.tick_us),
            end_to_end_latency_ms: percentiles(&mut self.age_ms),
            joint_state_to_setpoint_us: percentiles(&mut self.answer_us),
            missed_cycles: self.missed,
            driver_held_ticks: self.held_ticks,
            markers_received: self.markers_rx,
            markers_rejected: self.rejected,
            marker_frames_dropped: self.frames_dropped,
            joint_states_received: self.joints_rx,
            joint_states_too_early: self.early,
            ignored_joint_states: self.ignored[Input::JointState as usize],
            ignored_marker_frames: self.ignored[Input::MarkerFrame as usize],
            ignored_commands: self.ignored[Input::Command as usize],
            robot_gap_max_ms: self.robot_gap_max_ns as f64 * 1e-6,
            notices_dropped: self.notices_dropped,
            realtime_refusals: Vec::new(),
            log_records_written: 0,
            log_records_dropped: 0,
            log_error: None,
            // timed by the shell, which reads the clock
            stages_us: Default::default(),
            cycle_reply_us: Default::default(),
            tick_jitter_us: Default::default(),
            curves_us: Default::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::State;

    const MS: u64 = 1_000_000;
    const T0: u64 = 1_000_000_000_000;

    fn rig() -> Rig {
        crate::config::rig::load_rig(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml"),
        )
        .unwrap()
    }

    fn daemon(clock: Clock, enable: bool) -> (Daemon, Rig) {
        let rig = rig();
        let d = Daemon::new(
            &rig,
            FollowConfig::default(),
            Settings {
                clock,
                enable,
                record_ticks: 10_000,
            },
        );
        (d, rig)
    }

    fn js(seq: u64, stamp: u64, q: [f64; JOINTS]) -> JointState {
        JointState::new(seq, stamp, q, [0.0; JOINTS])
    }

    /// A frame seeing marker 0 at `offset` from the nominal volume's centre, in C.
    fn frame(rig: &Rig, exposure_ns: u64, offset: [f64; 3]) -> MarkerFrame {
        let c = rig.mocap.nominal.centre();
        let mut f = MarkerFrame::empty();
        f.exposure_ns = exposure_ns;
        f.count = 1;
        f.valid[0] = 1;
        f.positions_m[0] = [c.x + offset[0], c.y + offset[1], c.z + offset[2]];
        f
    }

    /// Runs the robot clock as a perfect driver would for `cycles`, from `t`: one joint
    /// state per cycle (the set-point's position, as measured), a marker frame every
    /// 10 ms; returns the set-points and the time after.
    fn drive(
        d: &mut Daemon,
        rig: &Rig,
        mut t: u64,
        cycles: usize,
        q: &mut [f64; JOINTS],
        marker: Option<[f64; 3]>,
    ) -> (Vec<SetPointMsg>, u64) {
        let mut out = Vec::new();
        let mut seq = t / MS;
        for _ in 0..cycles {
            seq += 1;
            d.joint_state(&js(seq, t, *q), t);
            if let Some(m) = marker {
                if (t / MS) % 10 < 4 {
                    d.marker_frame(&frame(rig, t - 2 * MS, m), t);
                }
            }
            assert!(d.due(t));
            if let Some(sp) = d.tick(t) {
                assert_eq!(sp.joint_stamp_ns, t, "a set-point answers its joint state");
                *q = sp.positions_rad;
                out.push(sp);
            }
            d.finish(t + 50_000);
            assert!(!d.due(t + 100_000), "one tick per joint state");
            t += 4 * MS;
        }
        (out, t)
    }

    #[test]
    fn no_set_point_before_a_robot_state_then_the_measured_arm() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        // the first tick comes at once (a status for monitors), with no set-point
        assert!(d.due(T0));
        assert_eq!(d.tick(T0), None);
        let s = d.finish(T0 + 10_000);
        assert_eq!((s.state, s.joint_stamp_ns, s.robot_age_ns), (0, 0, 0));
        // silence: timer ticks each cycle, still nothing to command
        assert!(!d.due(T0 + 3 * MS));
        assert!(d.due(T0 + 4 * MS));
        assert_eq!(d.tick(T0 + 4 * MS), None);
        let q = rig.start_q;
        d.joint_state(&js(1, T0 + 5 * MS, q), T0 + 5 * MS);
        let sp = d
            .tick(T0 + 5 * MS)
            .expect("a set-point once the arm is known");
        assert_eq!(sp.positions_rad, q);
        assert_eq!(sp.velocities_rad_s, [0.0; JOINTS]);
        assert_eq!(sp.joint_stamp_ns, T0 + 5 * MS);
        assert_eq!(sp.sequence, 3, "the tick's sequence, shared with Status");
        assert_eq!(d.finish(T0 + 5 * MS).sequence, 3);
    }

    /// `applied_setpoint` is a set-point's sequence's low 32 bits and 0 names none, so no
    /// set-point may carry a sequence whose low 32 bits are 0: across 2³² the daemon skips
    /// that one number, and a driver naming the set-points around it is taken as passing
    /// each on (no hold, no new driver).
    #[test]
    fn no_set_point_sequence_reads_as_none_passed_on_across_two_to_the_32() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (_, mut t) = drive(&mut d, &rig, T0, 5, &mut q, None);
        d.sequence = (1u64 << 32) - 3;
        let mut seqs = Vec::new();
        let mut passed = None;
        for k in 0..6 {
            let m = js(100 + k, t, q);
            let m = passed.map_or(m, |p| m.applied(p));
            d.joint_state(&m, t);
            let sp = d.tick(t).expect("a set-point each state");
            d.finish(t + 50_000);
            seqs.push(sp.sequence);
            passed = Some(sp.sequence);
            t += 4 * MS;
        }
        let base = 1u64 << 32;
        assert_eq!(
            d.summary().driver_held_ticks,
            0,
            "a state naming 0 read as a new driver"
        );
        assert!(d
            .applied
            .is_some_and(|(code, _)| code == applied_code(base + 3)));
        assert_eq!(
            seqs,
            [base - 2, base - 1, base + 1, base + 2, base + 3, base + 4]
        );
    }

    #[test]
    fn each_joint_state_is_answered_once_and_a_superseded_one_is_a_missed_cycle() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (sps, t) = drive(&mut d, &rig, T0, 50, &mut q, None);
        assert_eq!(sps.len(), 50);
        assert!(sps.windows(2).all(|w| w[1].sequence == w[0].sequence + 1));
        assert_eq!(d.missed_cycles(), 0);
        // the daemon was late: two states before a tick; one tick answers the newest
        d.joint_state(&js(1000, t, q), t);
        d.joint_state(&js(1001, t + 4 * MS, q), t + 4 * MS + MS);
        let sp = d.tick(t + 4 * MS + MS).unwrap();
        assert_eq!(sp.joint_stamp_ns, t + 4 * MS);
        assert_eq!(d.missed_cycles(), 1);
        assert!(!d.due(t + 5 * MS + 10_000), "no catch-up tick");
        assert_eq!(d.finish(t + 5 * MS).missed_cycles, 1);
        assert!(d
            .notices()
            .iter()
            .any(|n| matches!(n, Notice::Missed { total: 1 })));
    }

    #[test]
    fn duplicates_old_and_future_stamps_are_ignored_counted_and_told_once() {
        let (mut d, rig) = daemon(Clock::Robot, false);
        let q = rig.start_q;
        d.joint_state(&js(1, T0, q), T0);
        d.tick(T0);
        d.notices();
        d.joint_state(&js(1, T0, q), T0 + MS); // duplicate
        d.joint_state(&js(2, T0 - MS, q), T0 + MS); // older
        let mut wrong = js(3, T0 + 2 * MS, q);
        wrong.schema = 1;
        d.joint_state(&wrong, T0 + 2 * MS);
        let mut nan = js(4, T0 + 2 * MS, q);
        nan.velocities_rad_s[3] = f64::NAN;
        d.joint_state(&nan, T0 + 2 * MS);
        // a peer on another clock: one state from "the future" must not poison the order
        d.joint_state(&js(5, T0 + 3_600_000 * MS, q), T0 + 3 * MS);
        d.joint_state(&js(6, T0 + 4 * MS, q), T0 + 4 * MS);
        assert!(d.due(T0 + 4 * MS), "a good state after them all is taken");
        let sp = d.tick(T0 + 4 * MS).unwrap();
        assert_eq!(sp.joint_stamp_ns, T0 + 4 * MS);
        let s = d.finish(T0 + 4 * MS);
        assert_eq!(s.ignored_joint_states, 5);
        let told: Vec<Ignored> = d
            .notices()
            .iter()
            .filter_map(|n| match n {
                Notice::Ignored { why, .. } => Some(*why),
                _ => None,
            })
            .collect();
        assert_eq!(
            told.len(),
            4,
            "{told:?}: the second 'not newer' is only counted"
        );
        assert!(told.contains(&Ignored::Schema(1)));
        assert!(matches!(told.last(), Some(Ignored::Future { .. })));
        // the same reasons again: counted, not told
        d.joint_state(&js(7, T0 + 4 * MS, q), T0 + 5 * MS);
        d.tick(T0 + 5 * MS);
        assert_eq!(d.finish(T0 + 5 * MS).ignored_joint_states, 6);
        assert!(d.notices().is_empty());
    }

    #[test]
    fn a_restarted_driver_is_taken_by_its_stamps() {
        let (mut d, rig) = daemon(Clock::Robot, false);
        let mut q = rig.start_q;
        let (_, t) = drive(&mut d, &rig, T0, 10, &mut q, None);
        // a new driver process: sequence from 1 again, a second later, the arm elsewhere
        let mut moved = q;
        moved[1] += 0.36;
        let t = t + 1000 * MS;
        d.joint_state(&js(1, t, moved), t);
        let sp = d.tick(t).unwrap();
        assert_eq!(sp.joint_stamp_ns, t);
        assert_eq!(sp.positions_rad, moved, "idle: the set-point is the arm");
        assert_eq!(d.finish(t).ignored_joint_states, 0);
    }

    #[test]
    fn commands_need_a_growing_sequence_and_are_acknowledged_in_the_status() {
        let (mut d, rig) = daemon(Clock::Robot, false);
        let q = rig.start_q;
        let cmd = |command, sequence| Command {
            schema: SCHEMA_VERSION,
            command,
            sequence,
        };
        d.joint_state(&js(1, T0, q), T0);
        d.command(&cmd(COMMAND_ENABLE, 0)); // not above the (initial) zero
        d.command(&cmd(COMMAND_ENABLE, 10));
        d.command(&cmd(COMMAND_DISABLE, 10)); // a repeat
        d.command(&cmd(COMMAND_DISABLE, 9)); // older
        d.command(&cmd(7, 11)); // unknown
        d.tick(T0);
        let s = d.finish(T0);
        assert_eq!(
            (s.enabled, s.command_sequence, s.ignored_commands),
            (1, 10, 4)
        );
        d.command(&cmd(COMMAND_DISABLE, 12));
        d.joint_state(&js(2, T0 + 4 * MS, q), T0 + 4 * MS);
        d.tick(T0 + 4 * MS);
        let s = d.finish(T0 + 4 * MS);
        assert_eq!((s.enabled, s.command_sequence), (0, 12));
        let commands = d
            .notices()
            .iter()
            .filter(|n| matches!(n, Notice::Command { .. }))
            .count();
        assert_eq!(commands, 2, "the enable and the disable");
    }

    /// A driver that held the arm for a few cycles (its replies late) says so by the set-point
    /// it last passed on; the daemon plans on from there, so its next set-point moves the
    /// arm no more than a cycle at the speed limit. Told nothing (0), the plan runs on from
    /// itself and the next set-point is further than the driver may pass on. The session
    /// log keeps what the driver said: replayed, it gives the same set-points bit for bit.
    #[test]
    fn a_driver_that_held_is_planned_on_from_where_it_holds() {
        let steps = |told: bool| {
            let (mut d, rig) = daemon(Clock::Robot, true);
            let mut q = rig.start_q;
            let mut log = Vec::new();
            let (mut t, mut passed) = (T0, None);
            for _ in 0..300 {
                let (sps, after) = drive(&mut d, &rig, t, 1, &mut q, Some([2.0, 0.0, 0.5]));
                (t, passed) = (after, sps.last().copied().or(passed));
                log.push(*d.tick_log());
            }
            let passed = passed.unwrap();
            assert_eq!(passed.state, 1, "following");
            // the first state says `passed` was passed on; the next eight, that the set-points
            // answering the states before them were not: the arm stays where `passed` sent it
            let mut seq = 10_000;
            let mut next = None;
            for _ in 0..9 {
                seq += 1;
                let m = js(seq, t, passed.positions_rad);
                let m = if told { m.applied(passed.sequence) } else { m };
                d.joint_state(&m, t);
                next = d.tick(t);
                log.push(*d.tick_log());
                d.finish(t + 50_000);
                t += 4 * MS;
            }
            let next = next.unwrap();
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("held.log");
            let header = crate::ipc::session::Header {
                schema: SCHEMA_VERSION,
                follow: FollowConfig::default(),
                cycle_s: rig.cycle_s,
                rig: rig.path.clone(),
                rate_hz: rig.mocap.rate_hz,
            };
            let w = crate::ipc::session::SessionLog::create(&path, &header, 1024, false).unwrap();
            for r in &log {
                w.record(crate::ipc::session::Record::Tick(*r));
            }
            assert!(w.finish().error.is_none());
            let replayed = crate::ipc::session::replay(&path, &rig).unwrap();
            assert_eq!(replayed.ticks, log.len());
            let read = crate::ipc::session::read(&path).unwrap().records;
            let logged_held = read
                .iter()
                .filter(|r| matches!(r, crate::ipc::session::Record::Tick(t) if t.held.is_some()))
                .count();
            let worst = (0..JOINTS)
                .map(|i| {
                    let step = rig.chain.joints[i].limits.vel_rad_s * rig.cycle_s;
                    (next.positions_rad[i] - passed.positions_rad[i]).abs() / step
                })
                .fold(0.0, f64::max);
            (worst, d.summary().driver_held_ticks, logged_held)
        };
        let (told, held_ticks, logged) = steps(true);
        assert!(told <= 1.0, "{told} of a cycle at the speed limit");
        assert_eq!((held_ticks, logged), (8, 8));
        let (untold, held_ticks, logged) = steps(false);
        assert!(
            untold > 1.0,
            "{untold}: the case must be one that jumps untold"
        );
        assert_eq!((held_ticks, logged), (0, 0));
    }

    /// A driver that passes every set-point on but fills `applied_setpoint` with something
    /// else (here a code three set-points behind, moving on each cycle, or one fixed value)
    /// never makes the daemon plan from an older set-point than the arm was sent: no tick is
    /// taken as held, and the set-points stay one plan.
    #[test]
    fn a_code_that_does_not_name_a_hold_is_not_taken() {
        for trailing in [true, false] {
            let (mut d, rig) = daemon(Clock::Robot, true);
            let mut q = rig.start_q;
            let (sps, mut t) = drive(&mut d, &rig, T0, 100, &mut q, Some([2.0, 0.0, 0.5]));
            let mut last = *sps.last().unwrap();
            for k in 0..200u64 {
                let code = if trailing { last.sequence - 3 } else { 7 };
                d.joint_state(&js(20_000 + k, t, q).applied(code), t);
                if (t / MS) % 10 < 4 {
                    d.marker_frame(&frame(&rig, t - 2 * MS, [2.0, 0.0, 0.5]), t);
                }
                let sp = d.tick(t).unwrap();
                for i in 0..JOINTS {
                    let step = rig.chain.joints[i].limits.vel_rad_s * rig.cycle_s;
                    assert!(
                        (sp.positions_rad[i] - last.positions_rad[i]).abs() <= step * (1.0 + 1e-9),
                        "tick {k}, joint {i}"
                    );
                }
                q = sp.positions_rad;
                last = sp;
                d.finish(t + 50_000);
                t += 4 * MS;
            }
            assert_eq!(last.state, 1, "following");
            assert_eq!(d.summary().driver_held_ticks, 0, "trailing {trailing}");
        }
    }

    /// A daemon following a subject 2 m aside for 300 cycles of a perfect driver: its latest
    /// set-point (moving) and the time of the next state.
    fn following_fast() -> (Daemon, Rig, SetPointMsg, u64) {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (sps, t) = drive(&mut d, &rig, T0, 300, &mut q, Some([2.0, 0.0, 0.5]));
        let latest = *sps.last().unwrap();
        assert_eq!(latest.state, 1, "following");
        (d, rig, latest, t)
    }

    /// Every joint of `next` moves from `from` at `velocity`, to within one cycle at its
    /// acceleration limit.
    fn goes_on_at(rig: &Rig, from: &SetPointMsg, next: &SetPointMsg, velocity: [f64; JOINTS]) {
        for i in 0..JOINTS {
            let v = (next.positions_rad[i] - from.positions_rad[i]) / rig.cycle_s;
            let a = rig.chain.joints[i].limits.acc_rad_s2 * rig.cycle_s;
            assert!(
                (v - velocity[i]).abs() <= a * (1.0 + 1e-9),
                "joint {i}: {v} rad/s, not {} (the held set-point's {})",
                velocity[i],
                from.velocities_rad_s[i]
            );
        }
    }

    /// The daemon paused for 12 cycles while following fast: the driver passed its latest
    /// set-point on and held the arm there, and the arm stands when the daemon runs again.
    /// The plan goes on from the held position at the arm's velocity, so the first set-point
    /// after the pause starts the standing arm within its acceleration limit. Planned on at
    /// the held set-point's own velocity, it restarted the arm at that speed in one cycle.
    #[test]
    fn after_a_pause_of_the_daemon_the_held_arm_starts_again_from_rest() {
        let (mut d, rig, latest, mut t) = following_fast();
        let accel_step = |i: usize| rig.chain.joints[i].limits.acc_rad_s2 * rig.cycle_s;
        assert!(
            (0..JOINTS).any(|i| latest.velocities_rad_s[i].abs() > 10.0 * accel_step(i)),
            "the case must be one that moves: {:?}",
            latest.velocities_rad_s
        );
        // the pause: the driver's states go on (the daemon takes them late), naming `latest`
        for k in 0..12u64 {
            d.joint_state(
                &js(30_000 + k, t, latest.positions_rad).applied(latest.sequence),
                t,
            );
            t += 4 * MS;
        }
        let next = d.tick(t - 4 * MS + MS).expect("a set-point");
        d.finish(t);
        goes_on_at(&rig, &latest, &next, [0.0; JOINTS]);
        assert_eq!(d.summary().driver_held_ticks, 1);
    }

    /// A state that comes two cycles after the one the latest set-point answered (delayed on
    /// its way, or one missed cycle) is not taken for a hold: the plan goes on from itself.
    #[test]
    fn a_state_two_cycles_late_is_not_taken_for_a_hold() {
        let (mut d, rig, latest, t) = following_fast();
        let at = t + 4 * MS;
        d.joint_state(
            &js(50_000, at, latest.positions_rad).applied(latest.sequence),
            at,
        );
        let next = d.tick(at).expect("a set-point");
        assert_eq!(d.summary().driver_held_ticks, 0);
        goes_on_at(&rig, &latest, &next, latest.velocities_rad_s);
    }

    /// A hold named by the driver goes on at the velocity the arm still has (a one-cycle
    /// hold leaves most of it), not at the held set-point's: the first set-point after it
    /// moves at the measured velocity, to within the acceleration limit's one cycle.
    #[test]
    fn a_named_hold_goes_on_at_the_arms_measured_velocity() {
        let (mut d, rig, passed, mut t) = following_fast();
        // the driver passes `passed` on and says so; the set-point answering this state
        // comes too late, and the next state names `passed` again, the arm slowed under it
        let q = passed.positions_rad;
        let m = JointState::new(40_000, t, q, passed.velocities_rad_s).applied(passed.sequence);
        d.joint_state(&m, t);
        assert!(d.tick(t).is_some());
        d.finish(t + 50_000);
        t += 4 * MS;
        let measured = passed.velocities_rad_s.map(|v| 0.6 * v);
        let m = JointState::new(40_001, t, q, measured).applied(passed.sequence);
        d.joint_state(&m, t);
        let next = d.tick(t).expect("a set-point");
        d.finish(t + 50_000);
        goes_on_at(&rig, &passed, &next, measured);
        assert_eq!(d.summary().driver_held_ticks, 1);
    }

    /// A robot silent for a few cycles (its driver descheduled) lets the daemon's timer tick
    /// on: set-points that answer no state, which no driver passes on. The state after the
    /// silence names the last set-point that answered one, where the arm is. The daemon
    /// plans on from that set-point, not from its timer's latest one: planned on from those,
    /// its next set-point moved the arm further than a cycle at the speed limit, the RSI
    /// driver held on every later one as a jump, and the daemon stopped on the tracking error
    /// (`robcap demo --rsi` on a noisy 2-core host, 4 runs in 4).
    #[test]
    fn after_a_silence_the_plan_goes_on_from_the_last_set_point_passed_on() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (sps, mut t) = drive(&mut d, &rig, T0, 300, &mut q, Some([2.0, 0.0, 0.5]));
        let passed = *sps.last().unwrap();
        assert_eq!(passed.state, 1, "following");
        // the driver passed `passed` on and says so in its next state, which the silence delays
        let silence_end = t + 40 * MS;
        let mut timer_ticks = 0;
        while t < silence_end {
            if d.due(t) {
                let sp = d.tick(t).unwrap();
                assert_eq!(sp.joint_stamp_ns, 0, "a timer set-point answers nothing");
                d.finish(t + 50_000);
                timer_ticks += 1;
            }
            t += MS;
        }
        assert!(timer_ticks >= 5, "{timer_ticks}");
        let mut last = passed;
        for k in 0..20u64 {
            d.joint_state(
                &js(50_000 + k, t, last.positions_rad).applied(last.sequence),
                t,
            );
            if (t / MS) % 10 < 4 {
                d.marker_frame(&frame(&rig, t - 2 * MS, [2.0, 0.0, 0.5]), t);
            }
            let sp = d.tick(t).unwrap();
            assert_eq!(sp.state, 1, "still following");
            for i in 0..JOINTS {
                let step = rig.chain.joints[i].limits.vel_rad_s * rig.cycle_s;
                let moved = (sp.positions_rad[i] - last.positions_rad[i]).abs() / step;
                assert!(moved <= 1.0 + 1e-9, "state {k}, joint {i}: {moved} cycles");
            }
            d.finish(t + 50_000);
            last = sp;
            t += 4 * MS;
        }
        // the first state after the silence named a set-point the timer had passed by
        assert_eq!(d.summary().driver_held_ticks, 1);
    }

    /// A hold longer than `HOLD_LIMIT` cycles is no longer planned from: the plan runs on,
    /// and the tracking-error stop judges the arm.
    #[test]
    fn a_hold_is_planned_from_for_at_most_the_limit() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (sps, mut t) = drive(&mut d, &rig, T0, 300, &mut q, Some([2.0, 0.0, 0.5]));
        let passed = *sps.last().unwrap();
        for k in 0..(HOLD_LIMIT as u64 + 20) {
            d.joint_state(&js(20_000 + k, t, q).applied(passed.sequence), t);
            d.tick(t);
            d.finish(t + 50_000);
            t += 4 * MS;
        }
        // the first state named the latest set-point: a hold from the second on
        assert_eq!(d.summary().driver_held_ticks, HOLD_LIMIT as u64);
    }

    #[test]
    fn following_then_silence_falls_back_to_the_timer_and_stops_stale() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (sps, t) = drive(&mut d, &rig, T0, 200, &mut q, Some([0.4, 0.0, 0.0]));
        assert_eq!(sps.last().unwrap().state, 1, "following");
        assert!(sps
            .last()
            .unwrap()
            .velocities_rad_s
            .iter()
            .any(|v| v.abs() > 1e-3));
        d.notices();
        // the driver goes silent: no tick before two cycles, then one per cycle
        let last = t - 4 * MS;
        assert!(!d.due(last + 7 * MS));
        let mut now = last + 8 * MS;
        let mut stopped_at = None;
        for k in 0..100u64 {
            assert!(d.due(now), "tick {k}");
            let sp = d.tick(now).unwrap();
            assert_eq!(sp.joint_stamp_ns, 0, "a timer set-point answers nothing");
            let s = d.finish(now);
            if s.stop_reason == 2 && stopped_at.is_none() {
                stopped_at = Some(now - last);
                assert_eq!(s.state, 3, "stopping");
                assert!(s.robot_age_ns > 50 * MS);
            }
            assert!(!d.due(now + 3 * MS));
            now += 4 * MS;
        }
        let age = stopped_at.expect("a stale-state stop");
        assert!(
            age <= 56 * MS,
            "stopped {} ms after the last state",
            age / MS
        );
        let told = d.notices().iter().any(|n| {
            matches!(n, Notice::State { to: State::Stopping, reason: Some(StopReason::StaleRobotState), robot_age_ns, .. } if *robot_age_ns > 50 * MS)
        });
        assert!(told, "the stop is told with the robot state's age");
    }

    #[test]
    fn a_pause_resynchronises_the_timer_instead_of_catching_up() {
        let (mut d, rig) = daemon(Clock::Timer, false);
        let q = rig.start_q;
        let mut now = T0;
        for _ in 0..10 {
            d.joint_state(&js(now / MS, now, q), now);
            assert!(d.due(now));
            let sp = d.tick(now).unwrap();
            assert_eq!(sp.joint_stamp_ns, 0);
            d.finish(now);
            assert!(!d.due(now + 3 * MS));
            now += 4 * MS;
        }
        // the machine pauses 100 ms: one tick, 25 cycles counted missed, next one a cycle on
        now += 100 * MS;
        d.joint_state(&js(now / MS, now, q), now);
        assert!(d.due(now));
        d.tick(now);
        assert_eq!(d.finish(now).missed_cycles, 25);
        assert!(!d.due(now + MS), "no tick back to back");
        assert!(d.due(now + 4 * MS));
    }

    #[test]
    fn a_clock_that_jumps_back_or_far_ahead_neither_panics_nor_breaks_the_limits() {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut q = rig.start_q;
        let (_, t) = drive(&mut d, &rig, T0, 100, &mut q, Some([0.3, 0.1, 0.0]));
        let mut prev = d.tick(t).unwrap();
        for now in [t - 500 * MS, t + 1, t + 10_000 * MS, 0, u64::MAX / 2] {
            d.joint_state(&js(9, now, q), now);
            d.marker_frame(&frame(&rig, now, [0.2, 0.0, 0.0]), now);
            let sp = d.tick(now).unwrap();
            d.finish(now);
            for i in 0..JOINTS {
                let l = &rig.chain.joints[i].limits;
                assert!(sp.velocities_rad_s[i].abs() <= l.vel_rad_s * (1.0 + 1e-9));
                assert!(sp.accelerations_rad_s2[i].abs() <= l.acc_rad_s2 * (1.0 + 1e-9));
                let jerk = (sp.accelerations_rad_s2[i] - prev.accelerations_rad_s2[i]) / 0.004;
                assert!(
                    jerk.abs() <= l.jerk_rad_s3 * (1.0 + 1e-6),
                    "joint {i}: jerk {jerk}"
                );
            }
            prev = sp;
        }
    }

    #[test]
    fn global_markers_carry_only_what_was_seen_and_bad_frames_are_refused() {
        let (mut d, rig) = daemon(Clock::Robot, false);
        let q = rig.start_q;
        d.joint_state(&js(1, T0, q), T0);
        d.tick(T0);
        d.finish(T0);
        let mut f = frame(&rig, T0 + MS, [0.0; 3]);
        f.count = 3;
        f.valid = [0; MAX_MARKERS];
        f.valid[0] = 1;
        f.valid[2] = 1;
        f.positions_m[1] = [f64::NAN; 3]; // flagged missing: never read
        f.positions_m[2] = [0.1, 0.2, 3.0];
        f.valid[5] = 1; // beyond the count: never read
        f.positions_m[5] = [f64::NAN; 3];
        d.marker_frame(&f, T0 + MS);
        let mut two = frame(&rig, T0 + 2 * MS, [0.0; 3]);
        two.valid[0] = 2;
        two.positions_m[0] = [f64::NAN; 3];
        d.marker_frame(&two, T0 + 2 * MS);
        let mut nan = frame(&rig, T0 + 2 * MS, [0.0; 3]);
        nan.positions_m[0][2] = f64::INFINITY;
        d.marker_frame(&nan, T0 + 2 * MS);
        let mut wide = frame(&rig, T0 + 2 * MS, [0.0; 3]);
        wide.count = 17;
        d.marker_frame(&wide, T0 + 2 * MS);
        d.joint_state(&js(2, T0 + 4 * MS, q), T0 + 4 * MS);
        d.tick(T0 + 4 * MS);
        assert_eq!(d.finish(T0 + 4 * MS).ignored_marker_frames, 3);
        let g = d.globals();
        assert_eq!(g.len(), 1);
        let g = g[0];
        assert_eq!(&g.valid[..6], &[1, 0, 1, 0, 0, 0]);
        assert!(g.positions_m.iter().flatten().all(|v| v.is_finite()));
        assert_eq!(g.positions_m[1], [0.0; 3]);
        // marker 2 in F is the bar's pose applied to its position in C
        let cam = rig.camera_pose(&q);
        let want = cam * Point3::new(0.1, 0.2, 3.0);
        let got = Vector3::from(g.positions_m[2]);
        assert!((got - want.coords).norm() < 1e-9);
    }

    #[test]
    fn joint_states_faster_than_the_cycle_tick_once_per_cycle() {
        let (mut d, rig) = daemon(Clock::Robot, false);
        let q = rig.start_q;
        let mut ticks = 0;
        for k in 0..40u64 {
            let t = T0 + k * MS; // 1 kHz against a 4 ms cycle
            d.joint_state(&js(k + 1, t, q), t);
            if d.due(t) {
                d.tick(t);
                d.finish(t);
                ticks += 1;
            }
        }
        assert!((10..=11).contains(&ticks), "{ticks} ticks in 40 ms");
        assert!(d
            .notices()
            .iter()
            .any(|n| matches!(n, Notice::FastJointStates { .. })));
    }

    /// `cycles` robot cycles without a joint state from `t`, the daemon's timer ticking as
    /// it is due (checked every millisecond); the time after.
    fn silence(d: &mut Daemon, mut t: u64, cycles: u64) -> u64 {
        let end = t + cycles * 4 * MS;
        while t < end {
            if d.due(t) {
                d.tick(t);
                d.finish(t + 50_000);
            }
            t += MS;
        }
        t
    }

    /// A driver killed while following and another started in its place (the relative RSI
    /// mode can rejoin a running session): the robot stopped the arm where the last set-point
    /// passed on left it, the daemon's timer went on through the silence and began the
    /// stale-state stop from its own plan, and the new driver has passed none of the daemon's
    /// set-points on (`applied_setpoint` 0). Every set-point answering it is within one cycle
    /// at the speed limit of the standing arm, and the stop ends at rest where the arm is.
    #[test]
    fn a_driver_restarted_while_following_gets_no_jump_from_the_stop_under_way() {
        // 30 cycles: past the robot timeout, the stop under way; 5: following goes on
        for silent in [30, 5] {
            driver_restarted_after(silent);
        }
    }

    fn driver_restarted_after(silent: u64) {
        let (mut d, rig) = daemon(Clock::Robot, true);
        let mut arm = rig.start_q;
        let offset = [2.0, 0.0, 0.5];
        // the old driver, telling what it passed on, for 0.6 s (at 0.2 s the plan is still
        // too slow for 5 cycles of silence to make a jump)
        let (mut t, mut passed, mut moving) = (T0, 0, false);
        for seq in 1..=150 {
            d.joint_state(&js(seq, t, arm).applied(passed), t);
            if (t / MS) % 10 < 4 {
                d.marker_frame(&frame(&rig, t - 2 * MS, offset), t);
            }
            let sp = d.tick(t).unwrap();
            (arm, passed) = (sp.positions_rad, sp.sequence);
            moving = sp.velocities_rad_s.iter().any(|v| v.abs() > 0.05);
            d.finish(t + 50_000);
            t += 4 * MS;
        }
        assert!(moving, "following the subject when the driver dies");
        // the old driver dies: silence, the daemon's timer ticking
        t = silence(&mut d, t, silent);
        let (mut seq, mut passed) = (0u64, 0u64);
        let mut standing_at_rest = 0;
        for k in 0..300 {
            seq += 1;
            d.joint_state(&js(seq, t, arm).applied(passed), t);
            let sp = d.tick(t).expect("a set-point answers the new driver");
            assert_eq!(sp.joint_stamp_ns, t);
            for i in 0..JOINTS {
                let step = rig.chain.joints[i].limits.vel_rad_s * rig.cycle_s;
                let moved = (sp.positions_rad[i] - arm[i]).abs() / step;
                assert!(
                    moved <= 1.0 + 1e-9,
                    "silent {silent}, cycle {k}, joint {i}: {moved} cycles at the speed limit"
                );
            }
            if k >= 7 {
                // its first answers come too late for it (a new process's first cycles)
                arm = sp.positions_rad;
                passed = sp.sequence;
            }
            if sp.velocities_rad_s.iter().all(|v| *v == 0.0) {
                standing_at_rest += 1;
            }
            if (t / MS) % 10 < 4 {
                d.marker_frame(&frame(&rig, t - 2 * MS, offset), t);
            }
            d.finish(t + 50_000);
            t += 4 * MS;
        }
        let s = d.finish(t);
        if silent * 4 * MS > 50 * MS {
            // past `robot_timeout_s` (50 ms): the stale-state stop ends at rest, faulted,
            // where the arm stands
            assert!(standing_at_rest > 200, "{standing_at_rest}");
            assert_eq!((s.state, s.stop_reason), (4, 2), "{s:?}");
        } else {
            assert_eq!((s.state, s.stop_reason), (1, 0), "still following: {s:?}");
        }
    }

    /// What the model driver below does in one cycle: pass the daemon's answer on to the
    /// arm, hold (pass nothing on: its own deadline, a jump it refused), or go silent for
    /// some cycles (paused, shorter than the robot timeout), the daemon's timer ticking.
    #[derive(Debug, Clone, Copy)]
    enum Drive {
        Pass,
        Hold,
        Silent(u64),
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 256,
            rng_seed: proptest::test_runner::RngSeed::Fixed(1),
            ..proptest::prelude::ProptestConfig::default()
        })]
        /// Whatever the driver holds and however it falls silent, every set-point answering
        /// a joint state is within one cycle at the speed limit of where the arm is (the
        /// last set-point the driver passed on): a driver that checks that (the RSI
        /// driver) never has to hold one as a jump.
        #[test]
        fn no_answer_is_a_jump_from_where_the_arm_is_whatever_the_driver_does(
            offset in proptest::sample::select(vec![[2.0, 0.0, 0.5], [0.4, 0.0, 0.0], [-1.0, 0.3, -0.5]]),
            acts in proptest::collection::vec(
                proptest::prop_oneof![
                    20 => proptest::strategy::Just(Drive::Pass),
                    3 => proptest::strategy::Just(Drive::Hold),
                    1 => proptest::strategy::Strategy::prop_map(2..12u64, Drive::Silent),
                ],
                1..400,
            ),
        ) {
            let (mut d, rig) = daemon(Clock::Robot, true);
            let mut arm = rig.start_q;
            let (sps, mut t) = drive(&mut d, &rig, T0, 50, &mut arm, Some(offset));
            let mut passed = sps.last().map_or(0, |sp| sp.sequence);
            let mut seq = 1_000_000u64;
            for (k, act) in acts.iter().enumerate() {
                if let Drive::Silent(n) = *act {
                    t = silence(&mut d, t, n);
                }
                seq += 1;
                d.joint_state(&js(seq, t, arm).applied(passed), t);
                if (t / MS) % 10 < 4 {
                    d.marker_frame(&frame(&rig, t - 2 * MS, offset), t);
                }
                if let Some(sp) = d.tick(t).filter(|sp| sp.joint_stamp_ns == t) {
                    for i in 0..JOINTS {
                        let step = rig.chain.joints[i].limits.vel_rad_s * rig.cycle_s;
                        let moved = (sp.positions_rad[i] - arm[i]).abs() / step;
                        proptest::prop_assert!(
                            moved <= 1.0 + 1e-9,
                            "act {} ({:?}), joint {}: {} cycles at the speed limit", k, act, i, moved
                        );
                    }
                    if !matches!(act, Drive::Hold) {
                        arm = sp.positions_rad;
                        passed = sp.sequence;
                    }
                }
                d.finish(t + 50_000);
                t += 4 * MS;
            }
        }
    }
}
