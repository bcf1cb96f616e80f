//! `robcap coda-bridge` and `robcap sim-coda`: the CODA RTnet edge and its simulated CX1.

use std::path::PathBuf;

use super::CliResult;
use crate::io::coda::ByteOrder;

#[derive(clap::Args, Debug)]
pub struct BridgeArgs {
    /// The bridge's file: the UDP port the RTnet server streams to, byte order, rate, the
    /// CX1 → C rotation and the marker map.
    #[arg(long, default_value_os_t = crate::config::default_file("coda.toml"))]
    pub config: PathBuf,
    /// Service-name prefix (processes that talk share it).
    #[arg(long, default_value = "robcap", value_parser = super::services_prefix)]
    pub services: String,
    /// Write, at exit, datagrams, frames, drops by reason, the decoded rate, inter-arrival
    /// jitter, the bridge's own receipt → publication time and the clock estimate (JSON).
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum OrderArg {
    Big,
    Little,
}

#[derive(clap::Args, Debug)]
pub struct SimArgs {
    #[command(flatten)]
    pub mocap: super::sim::MocapArgs,
    /// The bridge's file (where to send, the CX1 → C rotation, the device ID).
    #[arg(long, default_value_os_t = crate::config::default_file("coda.toml"))]
    pub coda: PathBuf,
    /// The byte order of the datagrams (the SDK's is big).
    #[arg(long, value_enum, default_value = "big")]
    pub byte_order: OrderArg,
    /// CX1 units: each sends its own packet (page = unit), as in separate packet mode.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8), allow_negative_numbers = true)]
    pub units: u32,
    /// Drop every Nth frame on purpose (0: none).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub drop_every: u64,
    /// Send every Nth frame twice.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub duplicate_every: u64,
    /// Swap every Nth frame with the next.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub reorder_every: u64,
}

pub fn bridge(a: &BridgeArgs) -> CliResult {
    let cfg = crate::config::coda::load_coda(&a.config)?;
    if let Some(p) = &a.summary {
        super::check_out_file("--summary", p)?;
    }
    crate::ipc::coda::run_bridge(&cfg, &a.services, a.summary.clone())?;
    Ok(())
}

pub fn sim(a: &SimArgs) -> CliResult {
    let cfg = crate::config::coda::load_coda(&a.coda)?;
    let sink = crate::ipc::coda::CodaSink::new(
        &cfg,
        match a.byte_order {
            OrderArg::Big => ByteOrder::Big,
            OrderArg::Little => ByteOrder::Little,
        },
        a.units,
        crate::ipc::coda::Faults {
            drop_every: a.drop_every,
            duplicate_every: a.duplicate_every,
            reorder_every: a.reorder_every,
        },
        "127.0.0.1:0".parse().expect("a literal address"),
    )?;
    super::sim::mocap_to(&a.mocap, crate::ipc::sim::MocapOutput::Coda(Box::new(sink)))
}
