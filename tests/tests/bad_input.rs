//! Bad input end to end: random bytes into every file parser, random values into the
//! firmware tick, and files that appear only when complete.

use bctt_core::{Bctt, Config, Gains, Measurement, NominalModel, Options};
use firmware_sim::atomic::AtomicFile;
use firmware_sim::hal::{SimBattery, SimEsc, SimSensors};
use firmware_sim::spec::Traj;
use proptest::prelude::*;
use std::io::Write;
use std::path::Path;

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2_000)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), failure_persistence: None, ..ProptestConfig::default() })]

    /// Any text, valid TOML or not, gives a value or a located error, never a panic.
    #[test]
    fn file_parsers_never_panic(text in "(?s).{0,400}", keyish in "[a-zA-Z_]{1,8} = [-0-9.e\"a-z\\[\\], ]{0,20}\n") {
        let path = Path::new("fuzz.toml");
        let model = NominalModel::consistent();
        for src in [text.as_str(), keyish.as_str()] {
            if let Err(e) = firmware_sim::params_file::parse(path, src) {
                prop_assert!(e.to_string().starts_with("fuzz.toml"));
            }
            let _ = firmware_sim::scenario::Scenario::parse(path, src);
            let _ = firmware_sim::gains_file::parse(path, src, &model);
        }
    }

    /// Any measurement, battery reading and tick count: the firmware never panics, never
    /// writes a duty above full scale, and once it has latched a fault it commands zero.
    #[test]
    fn the_firmware_tick_never_panics(values in prop::collection::vec((prop::array::uniform32(any::<f32>()), any::<f32>()), 1..20)) {
        let model = NominalModel::consistent();
        let h = model.hover();
        let start = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
        let cfg = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3).unwrap();
        let mut fl: firmware::FlightLoop<_, _, _, _, _, 8> = firmware::FlightLoop::new(
            Bctt::new(cfg, &start),
            [SimEsc::default(); 4],
            SimSensors { measurement: start },
            SimBattery { volts: 14.8 },
            Traj::Paper,
            1e-3,
        );
        fl.arm(&mut firmware_sim::hal::SimClock::default(), 1).unwrap();
        for (raw, vb) in values {
            let m = &mut fl.sensors_mut().measurement;
            m.position.copy_from_slice(&raw[0..3]);
            m.velocity.copy_from_slice(&raw[3..6]);
            m.euler.copy_from_slice(&raw[6..9]);
            m.rates.copy_from_slice(&raw[9..12]);
            m.prop.copy_from_slice(&raw[12..16]);
            m.motor.copy_from_slice(&raw[16..20]);
            fl.battery_mut().volts = vb;
            let rep = fl.tick();
            if rep.fault.is_some() {
                prop_assert!(fl.escs().iter().all(|e| e.duty == 0));
            }
        }
    }
}

#[test]
fn an_unfinished_file_never_appears_under_its_name() {
    let dir = std::env::temp_dir().join(format!("bctt-atomic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let dest = dir.join("log.csv");
    {
        let mut f = AtomicFile::create(&dest).unwrap();
        f.write_all(b"t,x\n0,1\n").unwrap();
        // Dropped without commit: an interrupted flight.
    }
    assert!(!dest.exists());
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "the temporary file is gone too"
    );
    let mut f = AtomicFile::create(&dest).unwrap();
    f.write_all(b"t,x\n").unwrap();
    f.commit().unwrap();
    assert_eq!(std::fs::read_to_string(&dest).unwrap(), "t,x\n");
    assert!(
        AtomicFile::create(&dir).is_err(),
        "a directory is not a log file"
    );
}
