//! The supervisor: which of idle, following, holding, stopping and faulted the controller is
//! in, as one pure transition function [`next`]. The controller feeds it three kinds of
//! event each tick, in order: a [`Event::Stop`] for every fault it detects (non-finite or
//! stale input, a planner failure), the tick's [`Event::Inputs`], and [`Event::AtRest`] when
//! the set-point it produced has come to rest.

use serde::Serialize;

/// The supervisor's states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum State {
    /// Not enabled, or waiting for a marker; at rest.
    Idle,
    Following,
    /// The marker is stale: decelerate to rest within limits and wait for it.
    Holding,
    /// Decelerating to rest (operator disable, stale robot state, non-finite input).
    Stopping,
    /// Stopped after a fault; re-enable (disable, then enable) to leave.
    Faulted,
}

impl State {
    pub const ALL: [State; 5] = [
        State::Idle,
        State::Following,
        State::Holding,
        State::Stopping,
        State::Faulted,
    ];
    pub fn name(self) -> &'static str {
        match self {
            State::Idle => "idle",
            State::Following => "following",
            State::Holding => "holding",
            State::Stopping => "stopping",
            State::Faulted => "faulted",
        }
    }
}

/// Why the controller is stopping or faulted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum StopReason {
    Disabled,
    StaleRobotState,
    NonFiniteInput,
    TrajectoryError,
    /// The measured arm left the plan by more than `max_tracking_error_rad`.
    TrackingError,
}

/// The supervisor's whole state: where it is and, while stopping or faulted, why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mode {
    pub state: State,
    pub stop_reason: Option<StopReason>,
}

impl Mode {
    pub const IDLE: Mode = Mode {
        state: State::Idle,
        stop_reason: None,
    };
}

/// What the supervisor is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A fault (or the operator's disable) that must bring the arm to rest.
    Stop(StopReason),
    /// The tick's inputs: the operator's enable, whether a fresh marker track with a
    /// plausible prediction exists, and whether the robot state is fresh and finite.
    Inputs {
        enable: bool,
        track: bool,
        robot: bool,
    },
    /// The set-point just produced is at rest.
    AtRest,
}

/// What the controller does with the joints this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Solve the follow QP towards the marker.
    Follow,
    /// Decelerate to rest (or stay there) within the limits.
    Decelerate,
}

/// One transition. Pure: the same mode and event always give the same answer.
pub fn next(m: Mode, e: Event) -> (Mode, Action) {
    use State::*;
    let stop = |reason: StopReason| match m.state {
        // a fault is only left by the operator
        Faulted => m,
        // idle is at rest: nothing to stop, and a stop here would end faulted and be
        // acknowledged by the very next tick without enable — a flap each tick while a
        // stale or bad input lasts. Idle cannot follow without fresh inputs anyway.
        Idle => m,
        _ => Mode {
            state: Stopping,
            // a fault outranks an operator stop
            stop_reason: match m.stop_reason {
                Some(r) if reason == StopReason::Disabled => Some(r),
                _ => Some(reason),
            },
        },
    };
    let to = |state: State| Mode { state, ..m };
    let n = match e {
        Event::Stop(reason) => stop(reason),
        Event::Inputs {
            enable,
            track,
            robot,
        } => match m.state {
            Idle if enable && track && robot => to(Following),
            Following | Holding if !enable => stop(StopReason::Disabled),
            Following if !track => to(Holding),
            Holding if track && robot => to(Following),
            Faulted if !enable => Mode::IDLE,
            _ => m,
        },
        Event::AtRest => match (m.state, m.stop_reason) {
            (Stopping, Some(StopReason::Disabled) | None) => Mode::IDLE,
            (Stopping, Some(_)) => to(Faulted),
            _ => m,
        },
    };
    let action = if n.state == Following {
        Action::Follow
    } else {
        Action::Decelerate
    };
    (n, action)
}

#[cfg(test)]
mod tests {
    use super::*;
    use State::*;
    use StopReason::*;

    fn mode(state: State, stop_reason: Option<StopReason>) -> Mode {
        Mode { state, stop_reason }
    }
    fn inputs(enable: bool, track: bool, robot: bool) -> Event {
        Event::Inputs {
            enable,
            track,
            robot,
        }
    }

    /// Every transition, written out: (from, event, to).
    #[test]
    fn transition_table() {
        let idle = Mode::IDLE;
        let following = mode(Following, None);
        let holding = mode(Holding, None);
        let table = [
            // idle: follows only when enabled with a fresh track and robot state
            (idle, inputs(true, true, true), following),
            (idle, inputs(true, true, false), idle),
            (idle, inputs(true, false, true), idle),
            (idle, inputs(false, true, true), idle),
            (idle, Event::AtRest, idle),
            // a stop while idle changes nothing (the arm is at rest): no idle/faulted flap
            (idle, Event::Stop(StaleRobotState), idle),
            (idle, Event::Stop(NonFiniteInput), idle),
            // following: disable stops, a lost track holds
            (following, inputs(true, true, true), following),
            (following, inputs(true, true, false), following),
            (following, inputs(true, false, true), holding),
            (
                following,
                inputs(false, true, true),
                mode(Stopping, Some(Disabled)),
            ),
            (
                following,
                Event::Stop(NonFiniteInput),
                mode(Stopping, Some(NonFiniteInput)),
            ),
            (following, Event::AtRest, following),
            // holding: a fresh track with robot state resumes
            (holding, inputs(true, true, true), following),
            (holding, inputs(true, true, false), holding),
            (holding, inputs(true, false, true), holding),
            (
                holding,
                inputs(false, false, true),
                mode(Stopping, Some(Disabled)),
            ),
            (
                holding,
                Event::Stop(TrajectoryError),
                mode(Stopping, Some(TrajectoryError)),
            ),
            // stopping: ends at rest, in idle after a disable, faulted after a fault
            (mode(Stopping, Some(Disabled)), Event::AtRest, idle),
            (mode(Stopping, None), Event::AtRest, idle),
            (
                mode(Stopping, Some(StaleRobotState)),
                Event::AtRest,
                mode(Faulted, Some(StaleRobotState)),
            ),
            (
                mode(Stopping, Some(Disabled)),
                inputs(true, true, true),
                mode(Stopping, Some(Disabled)),
            ),
            // a fault outranks an operator stop, not the reverse
            (
                mode(Stopping, Some(Disabled)),
                Event::Stop(NonFiniteInput),
                mode(Stopping, Some(NonFiniteInput)),
            ),
            (
                mode(Stopping, Some(NonFiniteInput)),
                Event::Stop(Disabled),
                mode(Stopping, Some(NonFiniteInput)),
            ),
            (
                mode(Stopping, Some(NonFiniteInput)),
                Event::Stop(StaleRobotState),
                mode(Stopping, Some(StaleRobotState)),
            ),
            // faulted: only the operator's disable leaves, to idle
            (
                mode(Faulted, Some(NonFiniteInput)),
                inputs(true, true, true),
                mode(Faulted, Some(NonFiniteInput)),
            ),
            (
                mode(Faulted, Some(NonFiniteInput)),
                Event::Stop(StaleRobotState),
                mode(Faulted, Some(NonFiniteInput)),
            ),
            (
                mode(Faulted, Some(NonFiniteInput)),
                Event::AtRest,
                mode(Faulted, Some(NonFiniteInput)),
            ),
            (
                mode(Faulted, Some(NonFiniteInput)),
                inputs(false, true, true),
                idle,
            ),
        ];
        for (from, event, to) in table {
            let (got, action) = next(from, event);
            assert_eq!(got, to, "{from:?} on {event:?}");
            assert_eq!(action == Action::Follow, to.state == Following);
        }
    }

    /// Exhaustively: nothing but the inputs event enters following, a stop never leaves a
    /// fault, and nothing leaves faulted except an input without enable.
    #[test]
    fn invariants_over_every_mode_and_event() {
        let reasons = [
            None,
            Some(Disabled),
            Some(StaleRobotState),
            Some(NonFiniteInput),
            Some(TrajectoryError),
            Some(TrackingError),
        ];
        let mut events = vec![Event::AtRest];
        events.extend(
            [
                Disabled,
                StaleRobotState,
                NonFiniteInput,
                TrajectoryError,
                TrackingError,
            ]
            .map(Event::Stop),
        );
        for bits in 0..8u8 {
            events.push(inputs(bits & 1 != 0, bits & 2 != 0, bits & 4 != 0));
        }
        for state in State::ALL {
            for reason in reasons {
                for e in &events {
                    let from = mode(state, reason);
                    let (to, _) = next(from, *e);
                    if to.state == Following && state != Following {
                        assert!(
                            matches!(
                                e,
                                Event::Inputs {
                                    enable: true,
                                    track: true,
                                    robot: true
                                }
                            ),
                            "{from:?} {e:?}"
                        );
                    }
                    if state == Faulted && to.state != Faulted {
                        assert!(
                            matches!(e, Event::Inputs { enable: false, .. }),
                            "{from:?} {e:?}"
                        );
                    }
                    if state == Idle {
                        assert!(
                            matches!(to.state, Idle | Following),
                            "idle is at rest; {e:?} took it to {to:?}"
                        );
                    }
                    if matches!(to.state, Stopping | Faulted) {
                        assert!(
                            to.stop_reason.is_some() || from == to,
                            "{from:?} {e:?} → {to:?}"
                        );
                    }
                }
            }
        }
    }
}
