//! The pure core: geometry, frames, calibration, kinematics, the Mocap model, statistics and
//! the domain types every edge shares (recordings, units). No clock, no I/O, no files, and
//! nothing of the crate outside `core` (a test reads the `use` lines).

pub mod calibration;
pub mod exact;
pub mod frames;
pub mod gaps;
pub mod geometry;
pub mod handeye;
pub mod kinematics;
pub mod lm;
pub mod mocap;
pub mod recording;
pub mod rng;
pub mod stats;
pub mod units;
