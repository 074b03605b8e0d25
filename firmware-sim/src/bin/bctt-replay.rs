//! Record a SIL flight's firmware inputs, and replay a recording through the flight loop.
//!
//! ```text
//! bctt-replay record FILE [TICKS]   fly the paper flight (robust-id gains, every disturbance at
//!                                   full size, 1 kHz) for TICKS ticks (default 10 000), write
//!                                   what the firmware read each tick, and check that replaying
//!                                   it gives the SIL's own voltages tick for tick
//! bctt-replay hash FILE [px4]       replay FILE on this machine: ticks and the output hash
//!                                   (`px4`: through PX4's cascade, the tuned set, open loop)
//! ```
//!
//! The STM32F405 image (`boards/stm32f405`, feature `qemu`) replays the same file through the
//! same `firmware::replay` code and prints the same two lines; `scripts/arm-replay.sh` compares.

use firmware::replay::{replay_controller, replay_px4, Record, Replay, RECORD_BYTES};
use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::hal::SimClock;
use firmware_sim::observe::{Observer, Row};
use firmware_sim::sim::{self, measure};
use std::io::{Read, Write};
use std::process::ExitCode;

/// Every row's record, and the voltages the SIL's firmware commanded.
struct Recorder {
    supply_v: f32,
    records: Vec<Record>,
    voltages: Vec<Option<[f32; 4]>>,
}

impl Observer for Recorder {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        self.records.push(Record {
            measurement: measure(&r.x),
            supply_v: self.supply_v,
            reference: r.reference,
        });
        self.voltages.push(r.output.map(|o| o.voltages));
        Ok(())
    }
}

fn replay(records: &[Record]) -> Option<Replay<bctt_core::Bctt, 64>> {
    let first = records.first()?;
    Some(Replay::new(
        replay_controller(first)?,
        &mut SimClock::default(),
    ))
}

fn record(path: &str, ticks: u64) -> Result<(), String> {
    let args = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        duration: Some(ticks as f64 / 1000.0),
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Bcttc).map_err(|e| e.to_string())?;
    let mut rec = Recorder {
        supply_v: spec.battery_v as f32,
        records: Vec::new(),
        voltages: Vec::new(),
    };
    let r = sim::fly(&spec, &mut rec, &mut |_, _| {}).map_err(|e| e.to_string())?;
    if r.ticks != ticks {
        return Err(format!(
            "the flight ended after {} of {ticks} ticks",
            r.ticks
        ));
    }
    let mut out = Vec::with_capacity(rec.records.len() * RECORD_BYTES);
    for x in &rec.records {
        out.extend_from_slice(&x.encode());
    }
    std::fs::write(path, &out).map_err(|e| format!("{path}: {e}"))?;
    // The replay must be the SIL's firmware path: the same voltages, tick for tick.
    let mut rp = replay(&rec.records).ok_or("no replay controller")?;
    for (k, (x, want)) in rec.records.iter().zip(&rec.voltages).enumerate() {
        let got = rp.step(x).output.map(|o| o.voltages);
        if got.map(|v| v.map(f32::to_bits)) != want.map(|v| v.map(f32::to_bits)) {
            return Err(format!("tick {k}: replay {got:?}, SIL {want:?}"));
        }
    }
    println!("recorded {ticks} ticks ({} bytes) to {path}", out.len());
    println!("sil_match {ticks}");
    println!("hash 0x{:016x}", rp.hash.value());
    Ok(())
}

fn hash(path: &str, px4: bool) -> Result<(), String> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| format!("{path}: {e}"))?;
    if bytes.is_empty() || bytes.len() % RECORD_BYTES != 0 {
        return Err(format!(
            "{path}: {} bytes is no whole number of records",
            bytes.len()
        ));
    }
    let records: Vec<Record> = bytes
        .chunks_exact(RECORD_BYTES)
        .map(|c| Record::decode(c.try_into().expect("chunks are whole records")))
        .collect();
    let (ticks, hash) = if px4 {
        let c = replay_px4().ok_or("no replay controller")?;
        let mut rp: Replay<bctt_core::Px4, 64> = Replay::new(c, &mut SimClock::default());
        for x in &records {
            rp.step(x);
        }
        (rp.ticks, rp.hash.value())
    } else {
        let mut rp = replay(&records).ok_or("no replay controller")?;
        for x in &records {
            rp.step(x);
        }
        (rp.ticks, rp.hash.value())
    };
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ticks {ticks}");
    let _ = writeln!(out, "hash 0x{hash:016x}");
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["record", path] => record(path, 10_000),
        ["record", path, n] => n
            .parse()
            .map_err(|_| format!("TICKS: `{n}` is not a whole number"))
            .and_then(|n| record(path, n)),
        ["hash", path] => hash(path, false),
        ["hash", path, "px4"] => hash(path, true),
        _ => Err("usage: bctt-replay record FILE [TICKS] | bctt-replay hash FILE [px4]".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
