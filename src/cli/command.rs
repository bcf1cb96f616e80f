//! `robcap command enable|disable`: an operator command to a running daemon.

use clap::ValueEnum;

use super::CliResult;

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum CommandArg {
    Enable,
    Disable,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(value_enum)]
    pub command: CommandArg,
    /// Service-name prefix of the daemon.
    #[arg(long, default_value = "robcap", value_parser = super::services_prefix)]
    pub services: String,
    /// How long to wait for the daemon's status to acknowledge the command (ms).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=60_000), allow_negative_numbers = true)]
    pub wait_ms: u64,
}

/// Exits 0 only when the daemon acknowledged the command in its status; a command that
/// reached no daemon, or that the daemon did not acknowledge in time, is an error (exit 1).
pub fn run(a: &Args) -> CliResult {
    let ack = crate::ipc::send_command(
        &a.services,
        matches!(a.command, CommandArg::Enable),
        std::time::Duration::from_millis(a.wait_ms),
    )?;
    let state = crate::control::State::ALL
        .get(ack.state as usize)
        .map_or("unknown", |s| s.name());
    outln!(
        "the daemon on {} acknowledged {:?} (sequence {}): {}, state {state}",
        a.services,
        a.command,
        ack.sequence,
        if ack.enabled { "enabled" } else { "disabled" }
    );
    Ok(())
}
