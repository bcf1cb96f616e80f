use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = robcap::cli::Cli::parse();
    match robcap::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("robcap: error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
