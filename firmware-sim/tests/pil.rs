//! `firmware-sim pil`: the firmware in another process, or at the far end of a serial port, flies
//! the same flight as `run`, byte for byte; wire faults are injected, counted and survived; a
//! link that goes silent latches zero throttle within the firmware's timeout.
//!
//! These run the real binaries (`firmware-sim` and the `bctt-firmware` child beside it).

use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_firmware-sim")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bctt-pil-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn sim(args: &[&str]) -> Output {
    let out = Command::new(bin())
        .args(args)
        .output()
        .expect("firmware-sim runs");
    assert!(
        out.status.code().is_some(),
        "firmware-sim was killed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// `run ARGS --log A` and `pil LINK ARGS --log B` write the same bytes.
fn same_log(link: &[&str], args: &[&str], name: &str) {
    let (a, b) = (
        tmp(&format!("{name}-run.csv")),
        tmp(&format!("{name}-pil.csv")),
    );
    let run = sim(&[&["run"], args, &["--log", a.to_str().unwrap()]].concat());
    let pil = sim(&[&["pil"], link, args, &["--log", b.to_str().unwrap()]].concat());
    assert_eq!(
        run.status.code(),
        pil.status.code(),
        "{}",
        String::from_utf8_lossy(&pil.stderr)
    );
    let (ra, rb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(ra.len() > 1000, "a log was written");
    assert!(
        ra == rb,
        "{name}: the logs differ ({} and {} bytes)",
        ra.len(),
        rb.len()
    );
}

#[test]
fn a_child_process_flies_the_paper_flight_byte_for_byte() {
    // Every disturbance at full size, 10 s.
    same_log(&["--child"], &["--duration", "10"], "paper");
}

/// The controller's own identifications cross the wire: the log's `est_k` and `est_ce`
/// columns, filled in process, are filled alike from the child's answers.
#[test]
fn a_child_process_reports_the_controllers_identified_factors_byte_for_byte() {
    let gains = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/identified.toml");
    let args = ["--duration", "3", "--mismatch", "0.2", "--gains", gains];
    same_log(&["--child"], &args, "identified");
    let log = std::fs::read_to_string(tmp("identified-pil.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = log.lines().last().unwrap().split(',').collect();
    for name in ["est_k", "est_ce"] {
        let i = header.iter().position(|h| *h == name).expect(name);
        assert!(last[i].parse::<f64>().is_ok(), "{name}: {}", last[i]);
    }
}

#[test]
fn a_child_process_flies_on_sensors_with_faults_byte_for_byte() {
    // The estimator path, and the loop-jitter fault that skips periods.
    same_log(
        &["--child"],
        &[
            "--duration",
            "5",
            "--sensors",
            "mocap",
            "--faults",
            "all",
            "--no-disturbances",
        ],
        "mocap",
    );
}

/// `pil --child --no-disturbances --json` for `seconds`, with `wire_faults`.
fn clean_child_flight(seconds: &str, wire_faults: &str) -> Output {
    sim(&[
        "pil",
        "--child",
        "--no-disturbances",
        "--duration",
        seconds,
        "--json",
        "--wire-faults",
        wire_faults,
    ])
}

#[test]
fn corrupted_and_dropped_frames_are_counted_and_the_clean_flight_completes() {
    let out = clean_child_flight("20", "corrupt=0.01,drop=0.01");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    assert_eq!(v["completed"], true);
    let w = &v["wire"];
    let n = |k: &str| w[k].as_u64().unwrap_or_else(|| panic!("wire.{k}: {w}"));
    // 20 000 periods at 1 % each: about 200 of each kind (binomial, sd 14); 100..300 is 7 sd.
    for k in ["corrupted", "dropped"] {
        assert!((100..300).contains(&n(k)), "{k}: {}", n(k));
    }
    assert_eq!(
        n("rejected"),
        n("corrupted"),
        "every corrupted frame was refused, no other"
    );
    assert_eq!(
        n("frames_sent"),
        20_001 - n("dropped"),
        "Hello plus every period not dropped"
    );
    assert_eq!(n("bad_answers"), 0);
    // The same seed injects the same faults.
    let again = json(&clean_child_flight("20", "corrupt=0.01,drop=0.01"));
    assert_eq!(again["wire"], v["wire"]);
}

#[test]
fn late_answers_are_counted_and_flown_through() {
    let out = clean_child_flight("20", "late=0.01");
    let v = json(&out);
    assert_eq!(v["completed"], true, "{v}");
    let late = v["wire"]["late"].as_u64().unwrap();
    // 20 000 periods at 1 %: about 200 (sd 14).
    assert!((100..300).contains(&late), "{late}");
    // A late answer still arrives: nothing is refused or lost on the wire itself.
    assert_eq!(v["wire"]["rejected"], 0);
    assert_eq!(v["wire"]["frames_sent"], 20_001);
}

#[test]
fn a_silent_link_latches_zero_throttle_within_the_timeout() {
    let out = clean_child_flight("10", "silence=5");
    assert_eq!(out.status.code(), Some(1), "the flight is lost");
    let v = json(&out);
    // The last answer was tick 4999; the firmware's 20 ms timeout is 20 periods.
    assert_eq!(v["wire"]["link_fault_tick"], 5020);
    let lost = v["diverged_at_s"].as_f64().unwrap_or_else(|| panic!("{v}"));
    assert!((lost - 5.020).abs() < 1e-9, "lost at {lost}");
}

#[test]
fn bad_wire_faults_exit_2_naming_the_flag() {
    for bad in [
        "corrupt=2",
        "drop",
        "late=x",
        "thunder=0.1",
        "corrupt=0.6,drop=0.6",
    ] {
        let out = sim(&["pil", "--child", "--duration", "1", "--wire-faults", bad]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("--wire-faults"),
            "{bad}"
        );
    }
    // A link is required.
    assert_eq!(sim(&["pil", "--duration", "1"]).status.code(), Some(2));
}

/// The master side of a pseudo-terminal, read patiently: until the harness opens the slave, a
/// read fails (no one is at the other end); once bytes have come, a failure is the end.
struct Patient {
    port: serialport::TTYPort,
    seen: bool,
}

impl std::io::Read for Patient {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let start = std::time::Instant::now();
        loop {
            match self.port.read(buf) {
                Ok(n) if n > 0 => {
                    self.seen = true;
                    return Ok(n);
                }
                _ if self.seen => return Ok(0),
                _ if start.elapsed().as_secs() > 60 => return Ok(0),
                _ => std::thread::sleep(std::time::Duration::from_millis(2)),
            }
        }
    }
}

/// A board stand-in on the master side of a pseudo-terminal: the firmware loop of `args`,
/// served until the link closes.
fn serve_board(master: serialport::TTYPort, args: firmware_sim::cli::ChildArgs) {
    let mut writer = master.try_clone_native().expect("the master clones");
    let mut reader = BufReader::new(Patient {
        port: master,
        seen: false,
    });
    let _ = firmware_sim::pil::serve(&mut reader, &mut writer, &|hello| {
        firmware_sim::cli::child_firmware(&args, hello)
    });
    let _ = writer.flush();
}

#[test]
fn the_serial_path_flies_over_a_pseudo_terminal_pair() {
    use serialport::SerialPort;
    let (mut master, slave) = serialport::TTYPort::pair().expect("a pseudo-terminal pair");
    master
        .set_timeout(std::time::Duration::from_millis(50))
        .unwrap();
    // The harness opens the slave by name, exclusively: the pair's own handle closes first (the
    // pseudo-terminal lives on while its master is open).
    let name = slave.name().expect("the slave has a name");
    drop(slave);
    let args = firmware_sim::cli::ChildArgs {
        flight: firmware_sim::cli::FlightArgs {
            scenario: "paper".into(),
            pd_gains: "flying".into(),
            duration: Some(3.0),
            ..Default::default()
        },
        controller: firmware_sim::cli::ControllerKind::Bcttc,
    };
    let board = std::thread::spawn(move || serve_board(master, args));
    let (a, b) = (tmp("serial-run.csv"), tmp("serial-pil.csv"));
    let pil = sim(&[
        "pil",
        "--serial",
        &name,
        "--duration",
        "3",
        "--log",
        b.to_str().unwrap(),
    ]);
    assert_eq!(
        pil.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&pil.stderr)
    );
    let run = sim(&["run", "--duration", "3", "--log", a.to_str().unwrap()]);
    assert_eq!(run.status.code(), Some(0));
    assert!(
        std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
        "the logs differ"
    );
    let text = String::from_utf8_lossy(&pil.stdout);
    assert!(text.contains("wire: 3001 frames sent"), "{text}");
    let _ = board.join();
}

#[test]
fn a_missing_qemu_image_is_named() {
    let out = sim(&[
        "pil",
        "--qemu",
        "--image",
        "/nonexistent/image.elf",
        "--duration",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/image.elf"), "{err}");
    assert!(Path::new(firmware_sim::pil::PIL_IMAGE).is_relative());
}
