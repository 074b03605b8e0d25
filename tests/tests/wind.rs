//! The air: a windy flight's log re-integrates, a wind too strong to hold is flown and lost,
//! and bad wind options are refused naming the key.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};
use firmware_sim::scenario::Scenario;
use nalgebra::{Vector3, Vector4};
use plant::{NoDisturbance, Params, Plant, State};
use std::path::Path;

fn run_cli(args: &[&str]) -> (u8, String) {
    let cli =
        Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied())).unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, String::from_utf8(out).unwrap())
}

fn log_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("bctt-wind-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// What an outside checker does with a windy flight's log: the state, the applied voltages and
/// the wind of each row, stepped through the plant's own (4)-(20) with the air model, give the
/// next row's state, to the last bit (the log writes every f64 as the shortest text that reads
/// back to it). The hover scenario has no disturbance, 1 kHz with 2 substeps.
#[test]
fn a_windy_log_reintegrates_to_the_bit() {
    let log = log_path("windy.csv");
    let (code, _) = run_cli(&[
        "run",
        "--scenario",
        "hover",
        "--duration",
        "1",
        "--wind",
        "mean=5,dir=30,turbulence=moderate,seed=2",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0);
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let names = [
        "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "w1", "w2", "w3",
        "w4", "we1", "we2", "we3", "we4",
    ];
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let mut v: Vec<f64> = names.iter().map(|n| f[col(n)].parse().unwrap()).collect();
            for n in ["u1", "u2", "u3", "u4", "wind_x", "wind_y", "wind_z", "t"] {
                v.push(f[col(n)].parse().unwrap());
            }
            v
        })
        .collect();
    assert_eq!(rows.len(), 1000);
    let mut plant = Plant::new(Params::consistent(), NoDisturbance);
    let mut turbulent = 0;
    for pair in rows.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let x = State::from_array(&core::array::from_fn(|i| a[i]));
        let u = Vector4::new(a[20], a[21], a[22], a[23]);
        let wind = Vector3::new(a[24], a[25], a[26]);
        // 5 m/s toward 30 degrees, with turbulence on top.
        if (wind - Vector3::new(5.0 * 0.866_025, 2.5, 0.0)).norm() > 0.05 {
            turbulent += 1;
        }
        plant.set_wind(Some(wind));
        let next = plant.step(a[27], &x, &u, 1e-3, 2);
        assert_eq!(
            next.to_array().to_vec(),
            b[..20].to_vec(),
            "tick at {} s",
            a[27]
        );
    }
    assert!(turbulent > 900, "{turbulent}");
}

/// Without a wind the log's wind columns are zeros.
#[test]
fn still_air_logs_zeros() {
    let log = log_path("still.csv");
    let (code, _) = run_cli(&[
        "run",
        "--scenario",
        "hover",
        "--duration",
        "0.2",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text
        .lines()
        .next()
        .unwrap()
        .ends_with(",wind_x,wind_y,wind_z,arming"));
    for l in text.lines().skip(1) {
        assert!(l.ends_with(",0,0,0,armed"), "{l}");
    }
}

/// A 40 m/s wind is beyond what the thrust holds (`params`: the steadiest about 24 m/s): the
/// flight is flown, reported lost with its reason, and the command exits 1.
#[test]
fn a_wind_too_strong_is_flown_and_lost() {
    let (code, out) = run_cli(&[
        "run",
        "--scenario",
        "hover",
        "--duration",
        "10",
        "--wind",
        "mean=40",
        "--json",
    ]);
    assert_eq!(code, 1, "{out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["completed"], false);
    assert!(
        v["divergence_reason"]
            .as_str()
            .unwrap()
            .contains("position"),
        "{v}"
    );
    assert_eq!(v["wind"]["mean_mps"], 40.0);
    let held = Params::consistent().derived().wind_hold_max;
    assert!(held < 40.0 && held > 10.0, "{held}");
}

/// A bad `--wind` exits 2; a bad `[wind]` value is refused naming the table, the key and the
/// line; a good table is read as `--wind` reads the same keys.
#[test]
fn bad_wind_is_refused_naming_the_key() {
    for bad in [
        "mean=-3",
        "turbulence=stormy",
        "gust=2@5",
        "speed=3",
        "step=8@x",
    ] {
        let (code, _) = run_cli(&["run", "--scenario", "hover", "--wind", bad]);
        assert_eq!(code, 2, "{bad}");
    }
    let src = "trajectory = \"hover\"\n[wind]\nmean = 5\ndir = 45\nturbulence = \"moderate\"\ngust = \"3@10+2\"\nseed = 4\n";
    let s = Scenario::parse(Path::new("w.toml"), src).unwrap();
    let w = s.wind.unwrap();
    assert_eq!(
        w,
        firmware_sim::wind::WindSpec::parse("mean=5,dir=45,turbulence=moderate,gust=3@10+2,seed=4")
            .unwrap()
    );
    let bad = "trajectory = \"hover\"\n[wind]\nmean = 5\ngust = 7\n";
    let e = Scenario::parse(Path::new("w.toml"), bad)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("w.toml") && e.contains("wind") && e.contains("`gust`"),
        "{e}"
    );
    let bad = "trajectory = \"hover\"\n[wind]\nmean = [5]\n";
    let e = Scenario::parse(Path::new("w.toml"), bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`mean`"), "{e}");
}

/// The physical faults are drawn per flight from the seed, each within its stated range, and
/// the same seed draws the same.
#[test]
fn the_physical_faults_are_drawn_within_their_ranges() {
    let names = firmware_sim::faults::parse_list("physical").unwrap();
    assert_eq!(names, ["wind", "com", "prop", "payload"]);
    for seed in 0..200 {
        let f = firmware_sim::faults::FaultSpec::named(&names, seed).unwrap();
        let p = f.physical(100.0);
        assert_eq!(p, f.physical(100.0));
        let w = p.wind.unwrap();
        assert!((0.0..6.0).contains(&w.mean_mps), "{w:?}");
        let r = (p.com_offset_m[0].powi(2) + p.com_offset_m[1].powi(2)).sqrt();
        assert!(r <= 0.02, "{r}");
        let (i, keep) = p.prop.unwrap();
        assert!(i < 4 && (0.75..0.9).contains(&keep));
        assert!((0.1..0.3).contains(&p.payload));
    }
}
