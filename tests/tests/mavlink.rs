//! MAVLink a real client writes decodes in the firmware's code to the same pose: pymavlink
//! (`python3 -m pip install pymavlink`; CI installs it) packs 200 random `ATT_POS_MOCAP` and
//! `VISION_POSITION_ESTIMATE` messages, and `drivers::mocap` reads each back in the controller's
//! frame.

use drivers::mocap::PoseLink;
use firmware::PoseSource;
use std::process::Command;

/// Prints, per message: its kind, the pose in NED as f32 values (position, then the quaternion
/// or the Euler angles), the Euler angles the quaternion means (ZYX, in f64 from the f32
/// quaternion), and the packed bytes in hex.
const WRITER: &str = r#"
import math, random, struct
from pymavlink.dialects.v20 import common as m
f32 = lambda v: struct.unpack('<f', struct.pack('<f', v))[0]
mav = m.MAVLink(None, srcSystem=1, srcComponent=197)
rng = random.Random(7)
for i in range(200):
    p = [f32(rng.uniform(-20, 20)) for _ in range(3)]
    if i % 2 == 0:
        e = [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-math.pi, math.pi)]
        cr, sr = math.cos(e[0] / 2), math.sin(e[0] / 2)
        cp, sp = math.cos(e[1] / 2), math.sin(e[1] / 2)
        cy, sy = math.cos(e[2] / 2), math.sin(e[2] / 2)
        q = [f32(cr * cp * cy + sr * sp * sy), f32(sr * cp * cy - cr * sp * sy),
             f32(cr * sp * cy + sr * cp * sy), f32(cr * cp * sy - sr * sp * cy)]
        w, x, y, z = q
        n = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        eq = [math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
              math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
              math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))]
        b = m.MAVLink_att_pos_mocap_message(i * 10000, q, p[0], p[1], p[2], [0.0] * 21).pack(mav)
        print('mocap', *p, *eq, b.hex())
    else:
        e = [f32(rng.uniform(-0.6, 0.6)), f32(rng.uniform(-0.6, 0.6)), f32(rng.uniform(-math.pi, math.pi))]
        b = m.MAVLink_vision_position_estimate_message(i * 10000, p[0], p[1], p[2], e[0], e[1], e[2], [0.0] * 21, 0).pack(mav)
        print('vision', *p, *e, b.hex())
"#;

fn hex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).expect("hex"))
        .collect()
}

/// The difference of two angles, wrapped to [-pi, pi].
fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

#[test]
fn poses_pymavlink_writes_decode_to_the_same_pose() {
    let out = Command::new("python3")
        .args(["-c", WRITER])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "pymavlink writes the messages (python3 -m pip install pymavlink): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let mut link = PoseLink::new(1000);
    let mut n = 0;
    let mut worst = 0.0f64;
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let v: Vec<f64> = f[1..7].iter().map(|s| s.parse().expect("number")).collect();
        link.period(&hex(f[7]));
        let fix = link.read().expect("fresh").expect("a fix");
        // Positions are f32 on the wire: exact, NED to z up.
        let want = [v[0] as f32, -(v[1] as f32), -(v[2] as f32)];
        assert_eq!(fix.position, want, "{line}");
        let euler = [v[3], -v[4], -v[5]];
        for (&got, &want) in fix.euler.iter().zip(&euler) {
            worst = worst.max(angle_diff(f64::from(got), want));
            if f[0] == "vision" {
                assert_eq!(f64::from(got), want, "{line}");
            }
        }
        n += 1;
    }
    eprintln!("worst angle difference {worst:e} rad");
    assert_eq!(n, 200);
    assert_eq!(link.fixes(), 200);
    // The quaternion's angles in f32 (bctt-math's atan2 and asin, within 2 ulp, after an f32
    // normalization) against f64 from the same f32 quaternion: within 8 f32 ulps of pi (an ulp
    // there is 2.4e-7 rad; measured 2.5e-7).
    assert!(worst < 2e-6, "worst angle error {worst} rad");
}

/// Reads a `.tlog` with pymavlink and prints, per message: its type, the tlog's timestamp (us),
/// and its fields (ATTITUDE: time, roll, pitch, yaw, rates; LOCAL_POSITION_NED: time, x..vz;
/// SYS_STATUS: mV; STATUSTEXT: severity and text); a frame that does not decode stops it with
/// an error.
const READER: &str = r#"
import sys
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1], robust_parsing=False)
while True:
    msg = m.recv_match()
    if msg is None:
        break
    t = msg.get_type()
    if t == 'BAD_DATA':
        sys.exit('a frame did not decode: %r' % msg)
    us = int(round(msg._timestamp * 1e6))
    if t == 'ATTITUDE':
        print(t, us, msg.time_boot_ms, repr(msg.roll), repr(msg.pitch), repr(msg.yaw))
    elif t == 'LOCAL_POSITION_NED':
        print(t, us, msg.time_boot_ms, repr(msg.x), repr(msg.y), repr(msg.z), repr(msg.vx), repr(msg.vy), repr(msg.vz))
    elif t == 'SYS_STATUS':
        print(t, us, msg.voltage_battery)
    elif t == 'STATUSTEXT':
        print(t, us, msg.severity, msg.text.replace(' ', '_'))
    else:
        print(t, us)
"#;

fn run_cli(args: &[&str]) -> u8 {
    use clap::Parser;
    let cli = firmware_sim::cli::Cli::try_parse_from(
        std::iter::once("firmware-sim").chain(args.iter().copied()),
    )
    .expect("arguments parse");
    firmware_sim::cli::execute(&cli, &mut Vec::new())
}

/// The columns of the flight log by name, one row a tick.
fn log_columns(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("the log");
    let mut lines = text.lines();
    let header = lines.next().expect("a header").split(',').map(String::from);
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header.collect(), rows)
}

/// What [`READER`] prints of the `.tlog` at `path`.
fn read_tlog(path: &std::path::Path) -> String {
    let out = Command::new("python3")
        .args(["-c", READER, path.to_str().expect("utf-8 path")])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "pymavlink reads the tlog (python3 -m pip install pymavlink): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// A real client reads the telemetry: pymavlink decodes every message of a flight's `.tlog`,
/// and the attitude and position it reads are the flight log's estimate columns to the f32
/// (the frames are NED and FRD: y, z, pitch and yaw change sign).
#[test]
fn pymavlink_reads_a_flights_tlog_as_its_log() {
    let dir = std::env::temp_dir().join(format!("bctt-tlog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let (tlog, log) = (dir.join("flight.tlog"), dir.join("flight.csv"));
    let code = run_cli(&[
        "run",
        "--no-disturbances",
        "--duration",
        "6",
        "--sensors",
        "mocap",
        "--tlog",
        tlog.to_str().expect("utf-8 path"),
        "--log",
        log.to_str().expect("utf-8 path"),
    ]);
    assert_eq!(code, 0);
    let text = read_tlog(&tlog);
    let (header, rows) = log_columns(&log);
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    let est = |row: usize, name: &str| -> f32 { rows[row][col(name)].parse().expect(name) };
    let (mut attitudes, mut positions, mut heartbeats) = (0, 0, 0);
    let mut texts = Vec::new();
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let num = |i: usize| -> f32 { f[i].parse().expect("a number") };
        match f[0] {
            "ATTITUDE" | "LOCAL_POSITION_NED" => {
                let ms: usize = f[2].parse().expect("time_boot_ms");
                let us: u64 = f[1].parse().expect("timestamp");
                assert_eq!(us, ms as u64 * 1000, "the tlog stamps the flight's time");
                let r = ms; // one row a millisecond at 1 kHz
                if f[0] == "ATTITUDE" {
                    assert_eq!(num(3), est(r, "est_phi"), "{line}");
                    assert_eq!(num(4), -est(r, "est_theta"), "{line}");
                    assert_eq!(num(5), -est(r, "est_psi"), "{line}");
                    attitudes += 1;
                } else {
                    assert_eq!(num(3), est(r, "est_x"), "{line}");
                    assert_eq!(num(4), -est(r, "est_y"), "{line}");
                    assert_eq!(num(5), -est(r, "est_z"), "{line}");
                    assert_eq!(num(8), -est(r, "est_vz"), "{line}");
                    positions += 1;
                }
            }
            "HEARTBEAT" => heartbeats += 1,
            "STATUSTEXT" => texts.push(f[3].replace('_', " ")),
            _ => {}
        }
    }
    assert_eq!((attitudes, positions, heartbeats), (300, 300, 6));
    assert_eq!(texts, ["armed"]);
}

/// The arming machine's words reach the ground station: a scripted pilot who arms with the
/// throttle up is refused by name, then armed; the `.tlog`'s STATUSTEXT says both, in order,
/// as pymavlink reads them.
#[test]
fn the_tlog_carries_the_arming_refusals() {
    let dir = std::env::temp_dir().join(format!("bctt-tlog-rc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let (tlog, script) = (dir.join("flight.tlog"), dir.join("rc.csv"));
    std::fs::write(
        &script,
        "t,roll,pitch,throttle,yaw,arm,kill,mode\n\
         0,0,0,0.5,0,0,0,trajectory\n\
         1,0,0,0.5,0,1,0,trajectory\n\
         1.5,0,0,0,0,0,0,trajectory\n\
         2,0,0,0,0,1,0,trajectory\n",
    )
    .expect("the script");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/rc-takeoff.toml");
    let code = run_cli(&[
        "run",
        "--scenario",
        scenario,
        "--duration",
        "4",
        "--sensors",
        "mocap",
        "--rc",
        script.to_str().expect("utf-8 path"),
        "--tlog",
        tlog.to_str().expect("utf-8 path"),
    ]);
    assert_eq!(code, 0);
    let text = read_tlog(&tlog);
    let texts: Vec<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix("STATUSTEXT "))
        .map(|l| {
            l.split_whitespace()
                .nth(2)
                .expect("the text")
                .replace('_', " ")
        })
        .collect();
    assert_eq!(
        texts,
        [
            "arming refused: gyro not calibrated",
            "arming refused: throttle not low",
            "arming refused: throttle not low",
            "armed"
        ]
    );
}
