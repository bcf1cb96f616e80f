//! `robcap demo` (the closed loop over shared memory) and `robcap demo-evaluate` (the offline
//! pipeline), both on the bundled real recording.

use std::path::PathBuf;

use super::CliResult;
use crate::pipeline::evaluate::EvaluateOptions;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Drive a simulated KUKA KR C4 over RSI (UDP on loopback, through `rsi-driver`)
    /// instead of the shared-memory `sim-driver` (launch/rsi.toml).
    #[arg(long, conflicts_with = "wire")]
    pub rsi: bool,
    /// The whole chain over the real parts' protocols: a simulated CX1 over CODA RTnet
    /// (`sim-coda` → `coda-bridge`) and the KR C4 over RSI (launch/wire.toml).
    #[arg(long)]
    pub wire: bool,
}

pub fn live(a: &Args) -> CliResult {
    super::check_out_dir("--out", &a.out)?;
    let robot = if a.wire {
        outln!("demo: the simulated rig follows the wrist of the bundled real recording (Vicon.c3d, 5.8 s) — a simulated CX1 over CODA RTnet, the bridge, the daemon, the RSI driver and a simulated KR C4: five processes over the real protocols");
        crate::ipc::demo::Robot::Wire
    } else if a.rsi {
        outln!("demo: the simulated rig follows the wrist of the bundled real recording (Vicon.c3d, 5.8 s) — a simulated KR C4 over RSI (UDP), the RSI driver, the daemon and the Mocap as four processes");
        crate::ipc::demo::Robot::Rsi
    } else {
        outln!("demo: the simulated rig follows the wrist of the bundled real recording (Vicon.c3d, 5.8 s) — robot driver, daemon and Mocap as three processes over shared memory");
        crate::ipc::demo::Robot::SimDriver
    };
    let r = crate::ipc::demo::run(&a.out, robot)?;
    super::launch::report(&r.launch)?;
    outln!("{}", r.render());
    Ok(())
}

pub fn offline(a: &Args) -> CliResult {
    super::check_out_dir("--out", &a.out)?;
    let dataset = a.out.join("dataset");
    let cfg = crate::sim::dataset::SimConfig::around_bundled_recording()?;
    outln!("simulating {} acquisitions of a RobCap rig following the bundled real wrist recording (Vicon.c3d) …", cfg.acquisitions);
    crate::sim::dataset::write_dataset(&dataset, &cfg)?;
    outln!("\n== the paper's pipeline ==");
    super::evaluate::evaluate_and_print(&dataset, &a.out.join("paper"), &EvaluateOptions::paper())?;
    outln!("\n== robcap's recommended pipeline ==");
    super::evaluate::evaluate_and_print(
        &dataset,
        &a.out.join("recommended"),
        &EvaluateOptions::default(),
    )
}
