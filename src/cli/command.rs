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
    #[arg(long, default_value = "robcap")]
    pub services: String,
}

pub fn run(a: &Args) -> CliResult {
    let service = crate::ipc::send_command(&a.services, matches!(a.command, CommandArg::Enable))?;
    println!("sent {:?} to {service}", a.command);
    Ok(())
}
