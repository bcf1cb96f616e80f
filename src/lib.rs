//! robcap: a motion-capture bar carried by an industrial robot arm.
//!
//! See `ARCHITECTURE.md` for the map. In short: [`core`] is pure math (no clock, no I/O),
//! [`io`] holds the file adapters, [`pipeline`] runs the paper's offline evaluation, [`sim`]
//! generates synthetic rigs with known truth, and [`cli`] is the command line.

// Numeric code indexes several parallel arrays by the same frame or marker index; an
// iterator chain there reads worse than the loop.
#![allow(clippy::needless_range_loop)]

pub mod cli;
pub mod config;
pub mod control;
pub mod core;
pub mod io;
pub mod ipc;
pub mod pipeline;
pub mod sim;
