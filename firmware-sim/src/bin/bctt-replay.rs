//! Record a SIL flight's firmware inputs, and replay a recording through the flight loop.
//!
//! ```text
//! bctt-replay record FILE [TICKS]   fly the paper flight (robust-id gains, every disturbance at
//!                                   full size, 1 kHz) for TICKS ticks (default 10 000), write
//!                                   what the firmware read each tick, and check that replaying
//!                                   it gives the SIL's own voltages tick for tick
//! bctt-replay record-sensors FILE [TICKS]
//!                                   the paper flight on `--sensors mocap` without disturbances
//!                                   (d2, which no gyro sees, loses it): write where it started
//!                                   and what the firmware's sensors read each tick (IMU, pose
//!                                   fixes, ESC telemetry), and check that replaying it through
//!                                   the estimator gives the SIL's own voltages tick for tick
//! bctt-replay hash FILE [px4|sensors]
//!                                   replay FILE on this machine: ticks and the output hash
//!                                   (`px4`: through PX4's cascade, the tuned set, open loop;
//!                                   `sensors`: a `record-sensors` file, through the estimator)
//! ```
//!
//! The STM32F405 image (`boards/stm32f405`, feature `qemu`) replays the same file through the
//! same `firmware::replay` code and prints the same two lines; `scripts/arm-replay.sh` compares.

use firmware::replay::{
    replay_controller, replay_px4, replay_sensor_controller, replay_sensors, KeptDuty, Record,
    Replay, ReplayedSensors, SensorRecord, RECORD_BYTES, SENSOR_RECORD_BYTES,
};
use firmware::wire::{Answer, Inputs, Samples};
use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::hal::SimClock;
use firmware_sim::observe::{Observer, Row};
use firmware_sim::sim::{self, measure, Backend, InProcess};
use firmware_sim::spec::SimError;
use std::io::{Read, Write};
use std::process::ExitCode;

/// Every row's record, and the voltages the SIL's firmware commanded.
struct Recorder {
    supply_v: f32,
    records: Vec<Record>,
    voltages: Vec<Option<[f32; 4]>>,
    estimates: Vec<Option<bctt_core::Measurement>>,
}

impl Observer for Recorder {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        self.records.push(Record {
            measurement: measure(&r.x),
            supply_v: self.supply_v,
            reference: r.reference,
        });
        self.voltages.push(r.output.map(|o| o.voltages));
        self.estimates.push(r.estimate);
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

/// The paper flight of `ticks` ticks (on `--sensors mocap` without disturbances when
/// `sensors`), and its recorder.
fn paper_flight(
    ticks: u64,
    sensors: bool,
) -> Result<(firmware_sim::spec::FlightSpec, Recorder), String> {
    let args = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        duration: Some(ticks as f64 / 1000.0),
        // The paper's disturbances include d2, which no gyro sees: with it the sensor flight
        // is lost at 2.4 s (docs/ERRATA.md). The sensor replay flies the paper flight without.
        sensors: sensors.then(|| "mocap".into()),
        no_disturbances: sensors,
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Bcttc).map_err(|e| e.to_string())?;
    let rec = Recorder {
        supply_v: spec.battery_v as f32,
        records: Vec::new(),
        voltages: Vec::new(),
        estimates: Vec::new(),
    };
    Ok((spec, rec))
}

fn record(path: &str, ticks: u64) -> Result<(), String> {
    let (spec, mut rec) = paper_flight(ticks, false)?;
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

/// The in-process firmware, keeping every tick's sensor samples and supply.
struct Tap {
    inner: InProcess,
    samples: Vec<(Samples, f32)>,
}

impl Backend for Tap {
    fn exchange(&mut self, inputs: &Inputs) -> Result<Option<Answer>, SimError> {
        self.samples.push((inputs.samples, inputs.supply_v));
        self.inner.exchange(inputs)
    }
}

/// A sensor replay of `start`'s flight.
fn sensor_replay(start: &Record) -> Option<Replay<bctt_core::Bctt, 64, KeptDuty, ReplayedSensors>> {
    Some(Replay::with_source(
        replay_sensor_controller(start)?,
        [KeptDuty::default(); 4],
        replay_sensors(&start.measurement)?,
        &mut SimClock::default(),
    ))
}

fn record_sensors(path: &str, ticks: u64) -> Result<(), String> {
    let (spec, mut rec) = paper_flight(ticks, true)?;
    let mut tap = Tap {
        inner: InProcess::new(&spec).map_err(|e| e.to_string())?,
        samples: Vec::new(),
    };
    let r = sim::fly_with(&spec, &mut tap, &mut rec, &mut |_, _| {}).map_err(|e| e.to_string())?;
    if r.ticks != ticks || tap.samples.len() as u64 != ticks {
        return Err(format!(
            "the flight ended after {} of {ticks} ticks ({} exchanges)",
            r.ticks,
            tap.samples.len()
        ));
    }
    let start = *rec.records.first().ok_or("no tick")?;
    let mut sensor_records = Vec::with_capacity(rec.records.len());
    for (row, (samples, supply_v)) in rec.records.iter().zip(&tap.samples) {
        let Samples::Sensors {
            imu,
            pose,
            telemetry,
        } = *samples
        else {
            return Err("the mocap flight handed the firmware the true state".into());
        };
        sensor_records.push(SensorRecord {
            imu,
            pose,
            telemetry,
            supply_v: *supply_v,
            reference: row.reference,
        });
    }
    let mut out = Vec::with_capacity(RECORD_BYTES + sensor_records.len() * SENSOR_RECORD_BYTES);
    out.extend_from_slice(&start.encode());
    for x in &sensor_records {
        out.extend_from_slice(&x.encode());
    }
    std::fs::write(path, &out).map_err(|e| format!("{path}: {e}"))?;
    let mut rp = sensor_replay(&start).ok_or("no replay controller or estimator")?;
    for (k, (x, want)) in sensor_records.iter().zip(&rec.voltages).enumerate() {
        let rep = rp.step(x);
        if rep.measurement != rec.estimates[k] {
            return Err(format!(
                "tick {k}: estimate {:?}, SIL {:?}",
                rep.measurement, rec.estimates[k]
            ));
        }
        let got = rep.output.map(|o| o.voltages);
        if got.map(|v| v.map(f32::to_bits)) != want.map(|v| v.map(f32::to_bits)) {
            return Err(format!("tick {k}: replay {got:?}, SIL {want:?}"));
        }
    }
    println!(
        "recorded {ticks} ticks of sensors ({} bytes) to {path}",
        out.len()
    );
    println!("sil_match {ticks}");
    println!("hash 0x{:016x}", rp.hash.value());
    Ok(())
}

fn hash_sensors(bytes: &[u8], path: &str) -> Result<(u32, u64), String> {
    let body = bytes
        .len()
        .checked_sub(RECORD_BYTES)
        .filter(|n| n % SENSOR_RECORD_BYTES == 0);
    let Some(_) = body else {
        return Err(format!(
            "{path}: {} bytes is no start record and whole number of sensor records",
            bytes.len()
        ));
    };
    let start = Record::decode(bytes[..RECORD_BYTES].try_into().expect("a whole record"));
    let mut rp = sensor_replay(&start).ok_or("no replay controller or estimator")?;
    for c in bytes[RECORD_BYTES..].chunks_exact(SENSOR_RECORD_BYTES) {
        rp.step(&SensorRecord::decode(
            c.try_into().expect("chunks are whole records"),
        ));
    }
    Ok((rp.ticks, rp.hash.value()))
}

fn hash(path: &str, px4: bool, sensors: bool) -> Result<(), String> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| format!("{path}: {e}"))?;
    if sensors {
        let (ticks, hash) = hash_sensors(&bytes, path)?;
        println!("ticks {ticks}");
        println!("hash 0x{hash:016x}");
        return Ok(());
    }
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
        ["record-sensors", path] => record_sensors(path, 10_000),
        ["record-sensors", path, n] => n
            .parse()
            .map_err(|_| format!("TICKS: `{n}` is not a whole number"))
            .and_then(|n| record_sensors(path, n)),
        ["hash", path] => hash(path, false, false),
        ["hash", path, "px4"] => hash(path, true, false),
        ["hash", path, "sensors"] => hash(path, false, true),
        _ => Err("usage: bctt-replay record FILE [TICKS] | bctt-replay record-sensors FILE [TICKS] | bctt-replay hash FILE [px4|sensors]".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
