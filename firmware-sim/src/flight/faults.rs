//! Faults the harness injects, each seeded: a weak motor, stale samples, skipped ticks, battery
//! sag, wind gusts; and a nominal model that differs from the plant. Sensor noise is not a
//! fault: it is the sensor profile's (`--sensors`, [`crate::flight::sensors`]).

use crate::rng::Rng;
use bctt_core::NominalModel;
use plant::{Disturbance, DisturbanceValue, PaperDisturbances, State};

/// The faults `--faults all` names: a weak motor, stale samples, skipped ticks, battery sag,
/// gusts on d1.
pub const ALL: [&str; 5] = ["motor", "stale", "jitter", "battery", "gust"];

/// The faults `--faults physical` names, the physical counterparts of the paper's lumped
/// disturbances, each drawn per flight from its seed ([`Physical`]): a wind (the air model
/// with a mean wind, turbulence and perhaps a gust, [`crate::flight::wind`]), an offset centre of mass
/// (a constant torque), a damaged propeller (one rotor's lift lost), a payload (mass and
/// inertia up).
pub const PHYSICAL: [&str; 4] = ["wind", "com", "prop", "payload"];

/// Every fault name `--faults` accepts.
pub fn names() -> impl Iterator<Item = &'static str> {
    ALL.into_iter().chain(PHYSICAL).chain(["pose"])
}

/// When the `pose` fault loses the pose fix, s.
pub const POSE_LOST_S: f64 = 30.0;

/// What `--faults noise` says: the fault of that name was white noise on the true state, and
/// it is gone rather than silently redefined.
pub const NOISE_GONE: &str = "the `noise` fault (white noise on the true state) is gone: fly \
    `--sensors mocap` for an IMU, a late pose fix and telemetry through the estimator, and \
    `--sensor-noise-scale K` to scale their noise";

/// The faults of one flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultSpec {
    /// A motor with its torque constant scaled: `(index, factor)`, e.g. `(0, 0.7)`.
    pub motor: Option<(usize, f64)>,
    /// Stale samples: every `period_s` the sensors repeat one reading for `ticks` ticks.
    pub stale: Option<(f64, u32)>,
    /// Loop jitter: the probability that a tick is skipped (the ESCs keep the last duty).
    pub jitter: Option<f64>,
    /// Battery sag: the supply falls linearly from the first to the second voltage over the
    /// flight, V.
    pub battery: Option<(f64, f64)>,
    /// Wind gusts: acceleration amplitude (m/s^2) and mean interval (s); each gust blows for
    /// 1 s in a random horizontal direction.
    pub gust: Option<(f64, f64)>,
    /// The physical faults, drawn from the seed ([`FaultSpec::physical`]): a wind, an offset
    /// centre of mass, a damaged propeller, a payload.
    pub wind: bool,
    /// See [`FaultSpec::wind`].
    pub com: bool,
    /// See [`FaultSpec::wind`].
    pub prop: bool,
    /// See [`FaultSpec::wind`].
    pub payload: bool,
    /// The pose fix lost from the first time to the second, s (modelled sensors only): the
    /// motion-capture link down.
    pub pose_lost: Option<(f64, f64)>,
    /// Seed of the stale, jitter and gust draws, and of the sensor model.
    pub seed: u64,
}

impl FaultSpec {
    /// No faults.
    pub const NONE: Self = Self {
        motor: None,
        stale: None,
        jitter: None,
        battery: None,
        gust: None,
        wind: false,
        com: false,
        prop: false,
        payload: false,
        pose_lost: None,
        seed: 0,
    };

    /// The named faults at their default sizes: one rotor at 70 %, 5 stale ticks every 0.5 s,
    /// 2 % of ticks skipped, 14.8 V falling to 11.5 V, 2 m/s^2 gusts every 10 s on average; the
    /// pose fix lost from 30 s for good (`pose`, which `all` leaves out).
    pub fn named(names: &[&str], seed: u64) -> Result<Self, String> {
        let mut f = Self { seed, ..Self::NONE };
        for n in names {
            match *n {
                "motor" => f.motor = Some((0, 0.7)),
                "noise" => return Err(NOISE_GONE.into()),
                "stale" => f.stale = Some((0.5, 5)),
                "jitter" => f.jitter = Some(0.02),
                "battery" => f.battery = Some((14.8, 11.5)),
                "gust" => f.gust = Some((2.0, 10.0)),
                "wind" => f.wind = true,
                "com" => f.com = true,
                "prop" => f.prop = true,
                "payload" => f.payload = true,
                "pose" => f.pose_lost = Some((POSE_LOST_S, f64::INFINITY)),
                other => return Err(unknown(other)),
            }
        }
        Ok(f)
    }

    /// The faults in words with their sizes (units in each), `none` when there are none; the
    /// physical ones by name, since each flight draws its own from the seed.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some((i, k)) = self.motor {
            parts.push(format!("motor {} at {k} of its torque constant", i + 1));
        }
        if let Some((every, ticks)) = self.stale {
            parts.push(format!("stale samples: {ticks} ticks every {every} s"));
        }
        if let Some(p) = self.jitter {
            parts.push(format!("jitter: a tick skipped with probability {p}"));
        }
        if let Some((from, to)) = self.battery {
            parts.push(format!("battery sag from {from} V to {to} V"));
        }
        if let Some((a, every)) = self.gust {
            parts.push(format!(
                "gusts of {a} m/s^2 for 1 s, every {every} s on average"
            ));
        }
        for (on, name) in [
            (self.wind, "wind"),
            (self.com, "centre-of-mass offset"),
            (self.prop, "damaged propeller"),
            (self.payload, "payload"),
        ] {
            if on {
                parts.push(format!("{name} (drawn from the seed)"));
            }
        }
        if let Some((from, to)) = self.pose_lost {
            parts.push(if to.is_finite() {
                format!("pose lost from {from} s to {to} s")
            } else {
                format!("pose lost from {from} s on")
            });
        }
        if parts.is_empty() {
            "none".into()
        } else {
            parts.join("; ")
        }
    }

    /// The supply at time `t_s` of a flight of `duration_s`, V.
    pub fn battery_at(&self, nominal_v: f64, t_s: f64, duration_s: f64) -> f64 {
        match self.battery {
            Some((from, to)) => from + (to - from) * (t_s / duration_s.max(1e-9)).clamp(0.0, 1.0),
            None => nominal_v,
        }
    }
}

fn unknown(name: &str) -> String {
    format!(
        "unknown fault `{name}` (expected one of {}, all or physical)",
        names().collect::<Vec<_>>().join(", ")
    )
}

/// `--faults LIST`: a comma-separated list of [`names`], `all` ([`ALL`]) or `physical`
/// ([`PHYSICAL`]).
pub fn parse_list(list: &str) -> Result<Vec<&'static str>, String> {
    let mut out = Vec::new();
    for part in list.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        match part {
            "all" => out.extend(ALL),
            "physical" => out.extend(PHYSICAL),
            "noise" => return Err(NOISE_GONE.into()),
            _ => out.push(names().find(|n| *n == part).ok_or_else(|| unknown(part))?),
        }
    }
    let mut seen = Vec::new();
    out.retain(|n| {
        let new = !seen.contains(n);
        seen.push(*n);
        new
    });
    Ok(out)
}

/// The physical faults of one flight, as drawn ([`FaultSpec::physical`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Physical {
    /// The wind (`wind`): a mean of 0 to 6 m/s toward a uniform direction, light or moderate
    /// turbulence, and on half the flights a 1 - cosine gust of 2 to 5 m/s lasting 1 to 3 s
    /// somewhere in the flight.
    pub wind: Option<crate::flight::wind::WindSpec>,
    /// The centre of mass's offset in body x, y (`com`), m: up to 2 cm in a uniform
    /// direction; at hover a torque of up to 0.13 N m.
    pub com_offset_m: [f64; 2],
    /// A damaged propeller (`prop`): the rotor and the fraction of its lift kept, 0.75 to 0.9.
    pub prop: Option<(usize, f64)>,
    /// A payload (`payload`): mass and inertia up by this fraction, 0.1 to 0.3 (0 without).
    pub payload: f64,
}

impl FaultSpec {
    /// The physical faults drawn for a flight of `duration_s`: each from its own stream of the
    /// seed, so that adding one leaves the others' draws as they were.
    pub fn physical(&self, duration_s: f64) -> Physical {
        let mut out = Physical::default();
        if self.wind {
            let mut rng = Rng::for_flight(self.seed, 0x3170);
            let mean = rng.range(0.0, 6.0);
            let dir = rng.range(0.0, 360.0);
            let turbulence = if rng.unit() < 0.5 {
                crate::flight::wind::Turbulence::Light
            } else {
                crate::flight::wind::Turbulence::Moderate
            };
            let gust = (rng.unit() < 0.5).then(|| crate::flight::wind::Gust {
                peak_mps: rng.range(2.0, 5.0),
                at_s: rng.range(0.0, duration_s),
                length_s: rng.range(1.0, 3.0),
            });
            out.wind = Some(crate::flight::wind::WindSpec {
                mean_mps: mean,
                dir_deg: dir,
                turbulence,
                gust,
                step: None,
                seed: None,
            });
        }
        if self.com {
            let mut rng = Rng::for_flight(self.seed, 0xc03);
            let r = rng.range(0.0, 0.02);
            let a = rng.range(-core::f64::consts::PI, core::f64::consts::PI);
            out.com_offset_m = [r * a.cos(), r * a.sin()];
        }
        if self.prop {
            let mut rng = Rng::for_flight(self.seed, 0x960);
            out.prop = Some((rng.index(4), rng.range(0.75, 0.9)));
        }
        if self.payload {
            let mut rng = Rng::for_flight(self.seed, 0xba7);
            out.payload = rng.range(0.1, 0.3);
        }
        out
    }
}

impl Physical {
    /// The plant's parameters with the payload on: mass and inertia scaled by `1 + payload`.
    pub fn load(&self, p: &plant::Params) -> plant::Params {
        let mut p = *p;
        if self.payload > 0.0 {
            let k = 1.0 + self.payload;
            p.m *= k;
            p.jx *= k;
            p.jy *= k;
            p.jz *= k;
        }
        p
    }

    /// Put the centre-of-mass offset and the damaged propeller on `plant`.
    pub fn apply<D: Disturbance>(&self, plant: &mut plant::Plant<D>) {
        if self.com_offset_m != [0.0; 2] {
            plant.set_com_offset(self.com_offset_m);
        }
        if let Some((i, keep)) = self.prop {
            plant.set_prop_factor(i, keep);
        }
    }
}

/// Stale samples and skipped ticks. `T` is what the sensors deliver in a tick: the state
/// (`ideal`) or the IMU and telemetry samples.
pub struct SensorFaults<T> {
    rng: Rng,
    held: Option<(T, u32)>,
    next_stale_s: f64,
}

impl<T: Copy> SensorFaults<T> {
    /// Draws from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Rng::for_flight(seed, 0x5e4),
            held: None,
            next_stale_s: 0.0,
        }
    }

    /// What the sensors deliver at `t_s` when they would deliver `m`, and whether it is a
    /// repeated (stale) sample.
    pub fn apply(&mut self, f: &FaultSpec, t_s: f64, m: T) -> (T, bool) {
        if let Some((held, left)) = &mut self.held {
            if *left > 0 {
                *left -= 1;
                return (*held, true);
            }
            self.held = None;
        }
        if let Some((period, ticks)) = f.stale {
            if t_s >= self.next_stale_s {
                self.next_stale_s = t_s + period;
                if t_s > 0.0 {
                    self.held = Some((m, ticks));
                }
            }
        }
        (m, false)
    }

    /// Whether this tick is skipped (loop jitter).
    pub fn skip(&mut self, f: &FaultSpec) -> bool {
        f.jitter.is_some_and(|p| self.rng.unit() < p)
    }
}

/// Maximum gusts per flight.
const MAX_GUSTS: usize = 64;

/// The Section VI disturbances plus wind gusts.
#[derive(Clone, Copy, Debug)]
pub struct WithGusts {
    /// Section VI.
    pub paper: PaperDisturbances,
    gusts: [(f64, f64, f64); MAX_GUSTS],
    n: usize,
    amplitude: f64,
}

impl WithGusts {
    /// Gusts drawn for a flight of `duration_s` (none when `gust` is `None`).
    pub fn new(
        paper: PaperDisturbances,
        gust: Option<(f64, f64)>,
        duration_s: f64,
        seed: u64,
    ) -> Self {
        let mut g = Self {
            paper,
            gusts: [(0.0, 0.0, 0.0); MAX_GUSTS],
            n: 0,
            amplitude: 0.0,
        };
        if let Some((amp, interval)) = gust {
            let mut rng = Rng::for_flight(seed, 0x9057);
            g.amplitude = amp;
            let mut t = 0.0;
            while g.n < MAX_GUSTS {
                t += rng.exponential(interval);
                if t >= duration_s {
                    break;
                }
                let dir = rng.range(-core::f64::consts::PI, core::f64::consts::PI);
                g.gusts[g.n] = (t, dir.cos(), dir.sin());
                g.n += 1;
            }
        }
        g
    }

    /// Add the gusts blowing at `t_s` to `d1` (m/s^2).
    fn blow(&self, t_s: f64, d1: &mut nalgebra::Vector3<f64>) {
        for (start, cx, cy) in &self.gusts[..self.n] {
            if t_s >= *start && t_s < start + 1.0 {
                d1[0] += self.amplitude * cx;
                d1[1] += self.amplitude * cy;
            }
        }
    }
}

impl Disturbance for WithGusts {
    fn eval(&self, t_s: f64, x: &State) -> DisturbanceValue {
        let mut d = self.paper.eval(t_s, x);
        self.blow(t_s, &mut d.d1);
        d
    }

    fn d1(&self, t_s: f64, x: &State) -> nalgebra::Vector3<f64> {
        let mut d1 = self.paper.d1(t_s, x);
        self.blow(t_s, &mut d1);
        d1
    }
}

/// The controller's belief when it differs from the plant: mass, inertia, thrust and drag
/// factors and motor constants each scaled by `1 + u`, `u` uniform in `[-fraction, fraction]`.
pub fn mismatch(nominal: &NominalModel, fraction: f64, seed: u64) -> NominalModel {
    if fraction <= 0.0 {
        return *nominal;
    }
    let mut rng = Rng::for_flight(seed, 0x3a7c);
    let mut s = |x: f32| x * (1.0 + rng.range(-fraction, fraction)) as f32;
    let mut m = *nominal;
    m.m = s(m.m);
    m.inertia = [s(m.inertia[0]), s(m.inertia[1]), s(m.inertia[2])];
    m.b = s(m.b);
    m.k = s(m.k);
    m.cm = s(m.cm);
    m.ce = s(m.ce);
    m.ra = s(m.ra);
    m.ir = s(m.ir);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The accelerometer's `d1` alone is the derivative's, bit for bit, in and out of a gust.
    #[test]
    fn gusts_reach_d1_alone_as_they_reach_eval() {
        let g = WithGusts::new(PaperDisturbances::FULL, Some((2.0, 5.0)), 100.0, 7);
        assert!(g.n > 3, "{} gusts", g.n);
        let mut x = State::at_rest(nalgebra::Vector3::new(1.0, 2.0, 3.0), 600.0, 700.0);
        x.velocity = nalgebra::Vector3::new(0.3, -0.2, 0.1);
        let start = g.gusts[0].0;
        for t in [0.0, start, start + 0.5, start + 1.0, 50.0] {
            assert_eq!(g.d1(t, &x), g.eval(t, &x).d1, "t = {t}");
        }
        // Before the first gust d1 is the paper's; inside it, horizontal gust on top.
        let paper = |t: f64| PaperDisturbances::FULL.d1(t, &x);
        assert_eq!(g.d1(0.5 * start, &x), paper(0.5 * start));
        let blown = g.d1(start + 0.5, &x) - paper(start + 0.5);
        assert!(blown.z == 0.0 && blown.xy().norm() > 0.0, "{blown:?}");
    }
}
