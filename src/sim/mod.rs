pub mod dataset;
pub mod handeye;
