//! The KUKA RSI edge, without I/O: [`driver::RsiDriver`] decides what `robcap rsi-driver`
//! publishes for each controller packet and what it answers; [`controller::SimController`]
//! is the simulated KR C4 of `robcap sim-rsi` (it sends the packets, applies the replies with
//! a servo lag within the joint limits, and stops on too many late replies, as RSI does).
//! The UDP and iceoryx2 shells are in [`crate::ipc::rsi`]; the wire format in
//! [`crate::io::rsi`]; the robot side in docs/rsi.md.

pub mod controller;
pub mod driver;
