use std::io::Write;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = robcap::cli::Cli::parse();
    match robcap::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // a closed stderr must not turn a clean refusal into a panic
            let _ = writeln!(std::io::stderr(), "robcap: error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
