//! robcap: a motion-capture bar carried by an industrial robot arm.
//!
//! See `ARCHITECTURE.md` for the map. In short: [`core`] is pure math and the shared domain
//! types (no clock, no I/O); [`control`] is the follow controller (pure, time is an input);
//! [`config`] reads and validates every configuration file; [`io`] holds the recording and
//! data file formats; [`pipeline`] runs the offline work (evaluation, replay, volume,
//! hand-eye) and writes its outputs; [`sim`] generates synthetic rigs and subjects with
//! known truth; [`ipc`] is the shared-memory edge (the daemon, its simulated peers, the
//! session log, the launcher); [`cli`] is the command line, which nothing else imports.

// Numeric code indexes several parallel arrays by the same frame or marker index; an
// iterator chain there reads worse than the loop.
#![allow(clippy::needless_range_loop)]

// first: its macros are for every module below
#[macro_use]
mod console;

pub mod cli;
pub mod coda;
pub mod config;
pub mod control;
pub mod core;
pub mod io;
pub mod ipc;
pub mod pipeline;
pub mod rsi;
pub mod sim;
