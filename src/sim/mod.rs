//! Simulations with known truth: datasets, the Mocap's measurements, subjects, hand-eye sessions.

pub mod closed_loop;
pub mod dataset;
pub mod handeye;
pub mod mocap;
pub mod subject;
