//! The pure core: geometry, frames, calibration, statistics. No clock, no I/O, no files.

pub mod calibration;
pub mod frames;
pub mod gaps;
pub mod geometry;
pub mod handeye;
pub mod kinematics;
pub mod mocap;
pub mod stats;
