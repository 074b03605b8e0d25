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
