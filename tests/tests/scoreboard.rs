//! The scoreboard: every controller on every study, deterministic, each row reproduced by its
//! own command.

use clap::Parser;
use firmware_sim::cli::{execute, scoreboard_flight, Cli};
use firmware_sim::scoreboard::{board, Board};

fn small() -> Board {
    let c = ["bcttc", "px4", "pd"];
    board(&c, 2, 7, &scoreboard_flight, &mut |_, _, _| {}).unwrap()
}

fn values(b: &Board) -> Vec<(String, String, serde_json::Value)> {
    b.studies
        .iter()
        .filter(|s| !s.name.contains("not deterministic"))
        .map(|s| {
            (
                s.name.clone(),
                s.metric.clone(),
                serde_json::Value::Object(s.results.clone()),
            )
        })
        .collect()
}

/// The same seed gives the same board (but the wall time); every study has a cell for every
/// controller and a command that names `firmware-sim`; and a batch row is what its own command
/// prints.
#[test]
fn the_board_is_deterministic_and_each_row_is_its_command() {
    let (a, b) = (small(), small());
    assert_eq!(values(&a), values(&b));
    assert!(a.studies.len() >= 24, "{}", a.studies.len());
    for s in &a.studies {
        assert!(s.command.starts_with("firmware-sim "), "{}", s.command);
        for c in ["bcttc", "px4", "pd"] {
            let r = &s.results[c];
            assert!(r["completed_fraction"].is_f64(), "{} {c}", s.name);
        }
    }
    let row = a
        .studies
        .iter()
        .find(|s| s.name == "gust on ideal" && s.metric.starts_with("p50"))
        .unwrap();
    let mut args: Vec<&str> = row.command.split_whitespace().collect();
    args.push("--json");
    let cli = Cli::try_parse_from(args).unwrap();
    let mut out = Vec::new();
    execute(&cli, &mut out);
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(
        v["error_after_20s"]["p50"].as_f64(),
        row.results["bcttc"]["value"].as_f64()
    );
    // A run row of the wind is its command's: the step of wind's largest deviation.
    let row = a
        .studies
        .iter()
        .find(|s| s.name.contains("step of wind") && s.metric == "largest deviation")
        .unwrap();
    let mut args: Vec<&str> = row.command.split_whitespace().collect();
    args.push("--json");
    let mut out = Vec::new();
    execute(&Cli::try_parse_from(args).unwrap(), &mut out);
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert!(
        v["wind"]["step"]["speed_mps"].as_f64() == Some(8.0),
        "{}",
        v["wind"]
    );
    assert_eq!(
        v["max_position_error_m"].as_f64(),
        row.results["bcttc"]["value"].as_f64()
    );
}
