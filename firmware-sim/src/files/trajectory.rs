//! The trajectories a scenario writes as a `[trajectory]` table.

use crate::flight::spec::Traj;
use serde::Deserialize;

/// A `[trajectory]` table: `kind` and the parameters of that kind (m, s, m/s, rad, rad/s).
///
/// ```toml
/// [trajectory]
/// kind = "step"          # from, to, at_s, yaw
/// kind = "circle"        # center, radius_m, speed
/// kind = "figure-eight"  # center, width_m, speed (the peak)
/// kind = "lissajous"     # center, amplitude, omega, phase, yaw
/// kind = "waypoints"     # points = [{ t_s = 0.0, position = [..], yaw = 0.0 }, ..]
/// ```
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrajectoryTable {
    kind: String,
    from: Option<[f64; 3]>,
    to: Option<[f64; 3]>,
    at_s: Option<f64>,
    center: Option<[f64; 3]>,
    radius_m: Option<f64>,
    width_m: Option<f64>,
    speed: Option<f64>,
    amplitude: Option<[f64; 3]>,
    omega: Option<[f64; 3]>,
    phase: Option<[f64; 3]>,
    yaw: Option<f64>,
    points: Option<Vec<WaypointFile>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WaypointFile {
    t_s: f64,
    position: [f64; 3],
    yaw: Option<f64>,
}

fn need<T>(v: Option<T>, kind: &str, field: &str) -> Result<T, String> {
    v.ok_or_else(|| format!("a `{kind}` trajectory needs `{field}`"))
}

fn f3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

pub(crate) fn table_trajectory(v: toml::Value) -> Result<Traj, String> {
    let t: TrajectoryTable = v
        .try_into()
        .map_err(|e: toml::de::Error| e.message().to_owned())?;
    let yaw = t.yaw.unwrap_or(0.0) as f32;
    let center = f3(t.center.unwrap_or([0.0, 0.0, 1.0]));
    let bad = |e: bctt_core::TrajectoryError| e.to_string();
    Ok(match t.kind.as_str() {
        "step" => Traj::Step(
            bctt_core::Step::new(
                f3(need(t.from, "step", "from")?),
                f3(need(t.to, "step", "to")?),
                t.at_s.unwrap_or(0.0) as f32,
                yaw,
            )
            .map_err(bad)?,
        ),
        "circle" => Traj::Lissajous(
            bctt_core::Lissajous::circle(
                center,
                need(t.radius_m, "circle", "radius_m")? as f32,
                need(t.speed, "circle", "speed")? as f32,
            )
            .map_err(bad)?,
        ),
        "figure-eight" => Traj::Lissajous(
            bctt_core::Lissajous::figure_eight(
                center,
                t.width_m.unwrap_or(1.0) as f32,
                need(t.speed, "figure-eight", "speed")? as f32,
            )
            .map_err(bad)?,
        ),
        "lissajous" => Traj::Lissajous(
            bctt_core::Lissajous::new(
                center,
                f3(need(t.amplitude, "lissajous", "amplitude")?),
                f3(need(t.omega, "lissajous", "omega")?),
                f3(t.phase.unwrap_or([0.0; 3])),
                yaw,
            )
            .map_err(bad)?,
        ),
        "waypoints" => {
            let pts: Vec<bctt_core::Waypoint> = need(t.points, "waypoints", "points")?
                .iter()
                .map(|p| bctt_core::Waypoint {
                    t_s: p.t_s as f32,
                    position: f3(p.position),
                    yaw: p.yaw.unwrap_or(0.0) as f32,
                })
                .collect();
            Traj::Waypoints(Box::new(bctt_core::Waypoints::new(&pts).map_err(bad)?))
        }
        other => {
            return Err(format!(
                "unknown kind `{other}` (expected step, circle, figure-eight, lissajous, waypoints)"
            ))
        }
    })
}
