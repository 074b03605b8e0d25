//! `firmware-sim`: the command-line front end of the software-in-the-loop harness.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = Cli::parse();
    ExitCode::from(execute(&cli, &mut std::io::stdout().lock()))
}
