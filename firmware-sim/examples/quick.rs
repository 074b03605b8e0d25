use bctt_core::*;
use nalgebra::{Vector3, Vector4};
use plant::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let gains = if args.get(1).map(|s| s.as_str()) == Some("paper") {
        (Gains::paper(), Options::paper())
    } else {
        (Gains::baseline(), Options::baseline())
    };
    let dist = args
        .get(2)
        .map(|s| s.parse::<f64>().unwrap())
        .unwrap_or(0.0);
    let p = Params::consistent();
    let d = p.derived();
    let plant = Plant::new(p, PaperDisturbances { scale: [dist; 5] });
    let mut x = State::at_rest(Vector3::new(1.0, 0.0, 0.0), d.hover_w, d.hover_we);
    let dt = 1e-3;
    let cfg = Config::try_new(NominalModel::consistent(), gains.0, gains.1, dt as f32).unwrap();
    let to_meas = |x: &State| Measurement {
        position: x.position.map(|v| v as f32).into(),
        velocity: x.velocity.map(|v| v as f32).into(),
        euler: x.euler.map(|v| v as f32).into(),
        rates: x.rates.map(|v| v as f32).into(),
        prop: x.prop.map(|v| v as f32).into(),
        motor: x.motor.map(|v| v as f32).into(),
    };
    let mut c = Bctt::new(cfg, &to_meas(&x));
    let traj = PaperTrajectory;
    let mut iae = [0.0f64; 4];
    for i in 0..100_000 {
        let t = i as f64 * dt;
        let r = traj.sample(t as f32);
        let cmd = match c.step(&to_meas(&x), &r) {
            Ok(c) => c,
            Err(e) => {
                println!("err {e:?} at {t}");
                break;
            }
        };
        let e = [
            x.position[0] - r.position[0] as f64,
            x.position[1] - r.position[1] as f64,
            x.position[2] - r.position[2] as f64,
            x.euler[2] - r.yaw as f64,
        ];
        for k in 0..4 {
            iae[k] += e[k].abs() * dt;
        }
        if i % 5000 == 0 {
            println!(
                "t={t:.1} pos={:.3?} eul={:.3?} w={:.1?} v={:.2?} Td={:.2} sat={:?}",
                x.position.as_slice(),
                x.euler.as_slice(),
                x.prop.as_slice(),
                cmd.voltages,
                cmd.t_d,
                cmd.saturation
            );
        }
        let u = Vector4::from(cmd.voltages)
            .map(|v| esc::applied_voltage(v as f64, p.u5_dead, p.u5_max));
        x = plant.step(t, &x, &u, dt, 2);
        if !x.is_finite() || x.position.norm() > 1e3 {
            println!("diverged at {t}");
            break;
        }
    }
    println!("IAE {:?}", iae);
}
