//! `nbf`: bake transfer functions, prepare environment maps, train, export and inspect
//! blobs. Each subcommand lives in `nbf_trainer::cli`; this only dispatches.

use std::process::ExitCode;

use clap::Parser as _;
use nbf_trainer::cli::Cli;

fn main() -> ExitCode {
    nbf_trainer::io::output::remove_temporaries_on_interrupt();
    match Cli::parse().run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
