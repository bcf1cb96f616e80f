//! The messages robcap's processes exchange over iceoryx2 (see `docs/ipc.md`).
//!
//! Every payload is `#[repr(C)]`, fixed-size, `ZeroCopySend`, with an explicit type name that
//! carries the schema version: a peer built against another schema fails to open the
//! service ("incompatible type") instead of reading garbage. Each payload also starts with
//! its `schema` number, checked on receipt. SI units; times are nanoseconds of the host's
//! `CLOCK_MONOTONIC`, which every process on the machine shares.

use iceoryx2::prelude::ZeroCopySend;

/// The schema of every message below; bump it (and the type names) on any layout change.
pub const SCHEMA_VERSION: u32 = 2;
/// The most markers one frame carries (the CX1 tracks 56 at 100 Hz; the follow loop needs few).
pub const MAX_MARKERS: usize = 16;
/// Joints of the arm.
pub const JOINTS: usize = 6;

/// Marker positions from the mobile Mocap, in its camera frame C.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::MarkerFrame::v2")]
pub struct MarkerFrame {
    pub schema: u32,
    /// Markers used in `positions_m` / `valid`.
    pub count: u32,
    pub sequence: u64,
    /// When the frame was exposed (ns, CLOCK_MONOTONIC).
    pub exposure_ns: u64,
    /// Positions in C (m); index 0 is the followed marker.
    pub positions_m: [[f64; 3]; MAX_MARKERS],
    /// 1 where the marker was seen, 0 where missing.
    pub valid: [u8; MAX_MARKERS],
}

/// The robot's measured joint state, from the driver.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::JointState::v2")]
pub struct JointState {
    pub schema: u32,
    /// The low 32 bits of the `sequence` of the last set-point the driver passed on to the
    /// robot before this state; 0 when none yet or not known. While it lags the daemon's
    /// latest set-point the driver has been holding the arm at that older one (docs/ipc.md).
    pub applied_setpoint: u32,
    pub sequence: u64,
    pub stamp_ns: u64,
    pub positions_rad: [f64; JOINTS],
    pub velocities_rad_s: [f64; JOINTS],
}

/// The set-point to the robot driver.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::SetPoint::v2")]
pub struct SetPointMsg {
    pub schema: u32,
    /// The supervisor's state: 0 idle, 1 following, 2 holding, 3 stopping, 4 faulted.
    pub state: u32,
    pub sequence: u64,
    pub stamp_ns: u64,
    pub positions_rad: [f64; JOINTS],
    pub velocities_rad_s: [f64; JOINTS],
    pub accelerations_rad_s2: [f64; JOINTS],
    /// The `stamp_ns` of the joint state this set-point answers; 0 for a set-point of the
    /// daemon's own timer (`--clock timer`, or no joint state for two cycles).
    pub joint_stamp_ns: u64,
}

/// The daemon's status, once per tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::Status::v2")]
pub struct Status {
    pub schema: u32,
    pub state: u32,
    pub sequence: u64,
    pub stamp_ns: u64,
    /// Estimated marker minus the volume centre, in C (m); valid if `centring_valid` = 1.
    pub centring_error_m: [f64; 3],
    pub centring_valid: u32,
    /// 0 none, 1 unconstrained, 2 solved, 3 fallback.
    pub solver: u32,
    /// The tick's computation time (ns).
    pub tick_ns: u64,
    /// Age of the newest marker sample at publication (ns): the end-to-end latency.
    pub marker_age_ns: u64,
    pub markers_received: u64,
    pub markers_rejected: u64,
    /// Why the daemon is stopping or faulted: 0 none, 1 disabled, 2 stale robot state,
    /// 3 non-finite input, 4 trajectory error, 5 tracking error.
    pub stop_reason: u32,
    /// 1 while the operator's enable holds.
    pub enabled: u32,
    /// The joint state this tick answered (its `stamp_ns`); 0 on a timer tick.
    pub joint_stamp_ns: u64,
    /// How old the newest joint state was at this tick (ns); 0 before the first one.
    pub robot_age_ns: u64,
    /// The longest gap between consecutive accepted joint states since start (ns): what a
    /// stale-state stop compares with `robot_timeout_s`.
    pub robot_gap_max_ns: u64,
    /// The sequence of the last command accepted: its acknowledgement.
    pub command_sequence: u64,
    /// Inputs ignored since start, per service (wrong schema, non-finite, malformed, older
    /// than the newest, stamped in the future; commands out of sequence or unknown).
    pub ignored_joint_states: u64,
    pub ignored_marker_frames: u64,
    pub ignored_commands: u64,
    /// Robot cycles the daemon did not answer (joint states superseded before a tick, or, on
    /// the timer clock, cycles skipped to re-synchronise instead of ticking back to back).
    pub missed_cycles: u64,
}

/// Operator commands to the daemon.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::Command::v2")]
pub struct Command {
    pub schema: u32,
    /// 1 enable, 2 disable.
    pub command: u32,
    pub sequence: u64,
}

/// The wire code of a supervisor state (`SetPoint.state`, `Status.state`, docs/ipc.md):
/// 0 idle, 1 following, 2 holding, 3 stopping, 4 faulted.
pub struct StateCode(pub u32);

impl From<crate::control::State> for StateCode {
    fn from(s: crate::control::State) -> Self {
        use crate::control::State::*;
        StateCode(match s {
            Idle => 0,
            Following => 1,
            Holding => 2,
            Stopping => 3,
            Faulted => 4,
        })
    }
}

/// The wire code of how a tick's joint velocities came about (`Status.solver`): 0 none,
/// 1 unconstrained optimum, 2 QP solved, 3 fallback.
pub struct SolverCode(pub u32);

impl From<crate::control::SolverReport> for SolverCode {
    fn from(s: crate::control::SolverReport) -> Self {
        use crate::control::SolverReport::*;
        SolverCode(match s {
            None => 0,
            Unconstrained => 1,
            Solved { .. } => 2,
            Fallback => 3,
        })
    }
}

/// The wire code of why the daemon stops (`Status.stop_reason`): 0 none, 1 disabled, 2 stale
/// robot state, 3 non-finite input, 4 trajectory error, 5 tracking error.
pub struct StopCode(pub u32);

impl From<Option<crate::control::StopReason>> for StopCode {
    fn from(r: Option<crate::control::StopReason>) -> Self {
        use crate::control::StopReason::*;
        StopCode(match r {
            None => 0,
            Some(Disabled) => 1,
            Some(StaleRobotState) => 2,
            Some(NonFiniteInput) => 3,
            Some(TrajectoryError) => 4,
            Some(TrackingError) => 5,
        })
    }
}

pub const COMMAND_ENABLE: u32 = 1;
pub const COMMAND_DISABLE: u32 = 2;

/// The tracked markers in the global frame F — the paper's output, live.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::GlobalMarkers::v2")]
pub struct GlobalMarkers {
    pub schema: u32,
    pub count: u32,
    pub sequence: u64,
    pub exposure_ns: u64,
    pub positions_m: [[f64; 3]; MAX_MARKERS],
    pub valid: [u8; MAX_MARKERS],
}

/// The RSI driver's status, once per controller packet (`robcap rsi-driver`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("robcap::DriverStatus::v2")]
pub struct DriverStatus {
    pub schema: u32,
    /// This cycle's reply: 0 the daemon's set-point, 1 held (no set-point in time), 2 held
    /// (a jump beyond one cycle at the speed limit, or a non-finite value), 3 held (outside
    /// the AXISCORR window), 4 held (a reply went out late and the controller may have
    /// dropped it: the set-point is more than a cycle from the AK before it).
    pub hold: u32,
    /// Packets answered since start.
    pub sequence: u64,
    /// When the reply went out (ns, CLOCK_MONOTONIC).
    pub stamp_ns: u64,
    /// The controller's IPOC this reply echoed.
    pub ipoc: u64,
    /// Packet in → reply out (ns).
    pub reply_ns: u64,
    pub holds: u64,
    pub late_replies: u64,
    pub malformed: u64,
    pub foreign: u64,
    pub ipoc_backwards: u64,
    /// The controller's own late-packet count (`<Delay D=…>`).
    pub controller_delay: u64,
}

/// Service names under a prefix (default `robcap`; tests use unique ones).
pub struct ServiceNames {
    pub markers: String,
    pub joint_state: String,
    pub setpoint: String,
    pub status: String,
    pub command: String,
    pub global_markers: String,
    pub driver_status: String,
}

impl ServiceNames {
    pub fn new(prefix: &str) -> Self {
        let n = |s: &str| format!("{prefix}/v{SCHEMA_VERSION}/{s}");
        Self {
            markers: n("markers"),
            joint_state: n("joint_state"),
            setpoint: n("setpoint"),
            status: n("status"),
            command: n("command"),
            global_markers: n("global_markers"),
            driver_status: n("driver_status"),
        }
    }
}

/// The host's monotonic clock in nanoseconds, shared by every process on the machine.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we pass; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl MarkerFrame {
    pub fn empty() -> Self {
        Self {
            schema: SCHEMA_VERSION,
            count: 0,
            sequence: 0,
            exposure_ns: 0,
            positions_m: [[0.0; 3]; MAX_MARKERS],
            valid: [0; MAX_MARKERS],
        }
    }
}

/// The low 32 bits of a set-point's sequence, as `JointState::applied_setpoint` carries it.
pub fn applied_code(setpoint_sequence: u64) -> u32 {
    setpoint_sequence as u32
}

impl JointState {
    /// The state with `applied_setpoint` set: the last set-point passed on to the robot.
    pub fn applied(mut self, setpoint_sequence: u64) -> Self {
        self.applied_setpoint = applied_code(setpoint_sequence);
        self
    }

    pub fn new(sequence: u64, stamp_ns: u64, q: [f64; JOINTS], qd: [f64; JOINTS]) -> Self {
        Self {
            schema: SCHEMA_VERSION,
            applied_setpoint: 0,
            sequence,
            stamp_ns,
            positions_rad: q,
            velocities_rad_s: qd,
        }
    }
}

#[cfg(test)]
mod codes {
    use super::*;
    use crate::control::{SolverReport, State};

    /// The codes docs/ipc.md gives for every state and solver path.
    #[test]
    fn wire_codes_match_the_document() {
        let doc = include_str!("../../docs/ipc.md");
        assert!(doc.contains("0 idle, 1 following, 2 holding, 3 stopping, 4 faulted"));
        assert!(doc.contains("0 none, 1 unconstrained optimum, 2 QP solved, 3 fallback"));
        let states: Vec<u32> = State::ALL.iter().map(|s| StateCode::from(*s).0).collect();
        assert_eq!(states, [0, 1, 2, 3, 4]);
        let solvers = [
            SolverReport::None,
            SolverReport::Unconstrained,
            SolverReport::Solved { iterations: 3 },
            SolverReport::Fallback,
        ]
        .map(|s| SolverCode::from(s).0);
        assert_eq!(solvers, [0, 1, 2, 3]);
        assert!(doc.contains(
            "0 none, 1 disabled, 2 stale robot state, 3 non-finite input, 4 trajectory error, 5 tracking error"
        ));
        use crate::control::StopReason::*;
        let stops = [
            None,
            Some(Disabled),
            Some(StaleRobotState),
            Some(NonFiniteInput),
            Some(TrajectoryError),
            Some(TrackingError),
        ]
        .map(|r| StopCode::from(r).0);
        assert_eq!(stops, [0, 1, 2, 3, 4, 5]);
    }
}
