//! `firmware-sim`: the command-line front end of the software-in-the-loop harness.

use clap::{Parser, Subcommand};
use firmware_sim::params_file;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    version,
    about = "Software-in-the-loop harness for the BCTTC quadrotor firmware"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The plant parameters, the limits derived from them and a feasibility verdict
    /// (exit status 1 when infeasible).
    Params {
        /// `consistent` (Table I with the errata corrected), `paper-literal` (as printed),
        /// or a TOML file.
        #[arg(long, default_value = "consistent")]
        params: String,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Params { params, json } => {
            let np = match params_file::resolve(&params) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            if json {
                println!("{}", params_file::to_json(&np));
            } else {
                print!("{}", params_file::to_table(&np));
            }
            if np.params.feasibility([1.0; 5]).is_feasible() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
    }
}
