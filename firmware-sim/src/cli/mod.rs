//! The command line of `firmware-sim` (`docs/INTERFACES.md`): the flags and the spec they
//! build ([`flags`]), the commands of one flight ([`fly`]: `run`, `pil`, `compare`), and those of
//! many ([`study`]: `batch`, `matrix`, `margin`, `envelope`, `scoreboard`, `gains`, `px4-tune`).

pub mod flags;
pub mod fly;
pub mod study;

pub use flags::{
    flight_spec, BatchArgs, Cli, CliError, Command, CompareArgs, ControllerKind, FlightArgs,
    MatrixArgs, PilArgs, RunArgs,
};
pub use fly::{child_firmware, fly_reporting, ChildArgs, Progress};
use fly::{compare, pil, run};
use study::{batch, envelope, gains_report, margin, matrix, px4_tune, scoreboard};
pub use study::{scoreboard_flight, EnvelopeArgs};

use crate::files::params_file;
use std::io::Write;

/// Run a parsed command line, printing to `out`; returns the exit status: 0 on a completed
/// flight (or a feasible parameter set), 1 when the flight diverged or a constraint was
/// violated (or the set is infeasible), 2 on bad arguments or a bad file.
pub fn execute(cli: &Cli, out: &mut dyn Write) -> u8 {
    let result = match &cli.command {
        Command::Run(a) => run(a, out),
        Command::Compare(a) => compare(&a.flight, a.against, out),
        Command::Pil(a) => pil(a, out),
        Command::Batch(a) => batch(a, out),
        Command::Margin { gains, json } => margin(gains, *json, out),
        Command::Envelope {
            gains,
            controller,
            px4_gains,
            plots,
            json,
        } => {
            let e = EnvelopeArgs {
                gains,
                controller: *controller,
                px4_gains: px4_gains.as_deref(),
            };
            envelope(&e, plots, *json, out)
        }
        Command::Matrix(a) => matrix(a, out),
        Command::Px4Tune { params_file, json } => px4_tune(params_file.as_deref(), *json, out),
        Command::Scoreboard {
            controllers,
            runs,
            seed,
            json,
            markdown,
        } => scoreboard(controllers, *runs, *seed, *json, markdown.as_deref(), out),
        Command::Gains {
            gains,
            params,
            json,
        } => gains_report(gains, params, *json, out),
        Command::Params { params, json } => match params_file::resolve(params) {
            Ok(np) => {
                if *json {
                    let _ = writeln!(out, "{}", params_file::to_json(&np));
                } else {
                    let _ = write!(out, "{}", params_file::to_table(&np));
                }
                Ok(np.params.feasibility([1.0; 5]).is_feasible())
            }
            Err(e) => Err(CliError::Input(e)),
        },
    };
    match result {
        Ok(true) => 0,
        Ok(false) => 1,
        Err(e) => {
            eprintln!("error: {e}");
            2
        }
    }
}
