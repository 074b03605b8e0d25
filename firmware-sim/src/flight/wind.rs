//! The air the vehicle flies in: a mean wind, Dryden turbulence after MIL-F-8785C at low
//! altitude, a "1 - cosine" discrete gust and a step of the mean wind, seeded and
//! deterministic (`--wind`, a scenario's `[wind]` table, the `wind` batch fault).
//!
//! The wind at the vehicle, earth frame, m/s, is drawn once per control tick at its start
//! and held over the tick (the plant integrates with it fixed, as it does the voltages):
//!
//! `wind = (U(t) + u + g(t)) e_dir + v e_lat + w e_z`
//!
//! - `e_dir = (cos dir, sin dir, 0)` is the direction the wind blows toward, `e_lat = (-sin
//!   dir, cos dir, 0)`, `e_z` up;
//! - `U(t)` the mean speed, `mean` until a `step=V@T` and V from `T` on;
//! - `g(t) = V/2 (1 - cos(2 pi (t - T) / D))` for `T <= t <= T + D` (a `gust=V@T+D`), zero
//!   outside: the full 1 - cosine pulse, peak V at `T + D/2`;
//! - `u, v, w` the Dryden components: shaping filters on white noise,
//!   `H_u = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u/V) s)` and
//!   `H_v,w = sigma sqrt(L / (pi V)) (1 + sqrt(3) (L/V) s) / (1 + (L/V) s)^2`, discretized
//!   exactly over the tick (the first-order one as a Gauss-Markov step, the second-order one
//!   by its matrix exponential and the exact integral of its noise), so that each component's
//!   variance is `sigma^2` at any tick. Their states are kept in time measured in `L/V` and
//!   in units of `sigma`, so that the vehicle's own speed, which sets `V`, changes how fast
//!   the turbulence goes by and never how strong it is.
//!
//! MIL-F-8785C's low-altitude figures, with the altitude `h` in feet clamped to [10, 1000] as
//! the specification (and MATLAB's Dryden block) do: `L_w = h`, `L_u = L_v = h / (0.177 +
//! 0.000823 h)^1.2`; `sigma_w = 0.1 W20`, `sigma_u = sigma_v = sigma_w / (0.177 + 0.000823
//! h)^0.4`; `W20`, the wind at 20 ft, 15 kt light, 30 kt moderate, 45 kt severe (MIL-HDBK-1797).
//! `V` is the vehicle's speed through the mean air, `|v - U e_dir|`, at least
//! [`MIN_AIRSPEED_MPS`]: a hovering vehicle in calm air still sees turbulence go by.

use crate::rng::Rng;
use nalgebra::Vector3;

/// One knot, m/s.
pub const KNOT_MPS: f64 = 1852.0 / 3600.0;
/// One foot, m.
pub const FOOT_M: f64 = 0.3048;
/// The least airspeed the turbulence is convected with, m/s.
pub const MIN_AIRSPEED_MPS: f64 = 1.0;
/// The latest time a gust or a step may start or last, s: the longest flight's.
const MAX_TIME_S: f64 = 1e6;
/// The fastest mean wind, step or gust `--wind` accepts, m/s (a wind faster than the vehicle
/// holds, [`plant::Derived::wind_hold_max`], is flown and lost).
pub const MAX_WIND_MPS: f64 = 100.0;

/// The Dryden intensity, by its wind at 20 ft.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Turbulence {
    /// No turbulence.
    #[default]
    None,
    /// W20 = 15 kt.
    Light,
    /// W20 = 30 kt.
    Moderate,
    /// W20 = 45 kt.
    Severe,
}

impl Turbulence {
    /// The wind at 20 ft, m/s.
    pub fn w20_mps(self) -> f64 {
        KNOT_MPS
            * match self {
                Self::None => 0.0,
                Self::Light => 15.0,
                Self::Moderate => 30.0,
                Self::Severe => 45.0,
            }
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "none" => Self::None,
            "light" => Self::Light,
            "moderate" => Self::Moderate,
            "severe" => Self::Severe,
            _ => return None,
        })
    }

    /// `none`, `light`, `moderate` or `severe`.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Light => "light",
            Self::Moderate => "moderate",
            Self::Severe => "severe",
        }
    }
}

/// A discrete gust: peak speed (m/s), start (s) and length (s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Gust {
    /// Peak speed, m/s.
    pub peak_mps: f64,
    /// Start, s.
    pub at_s: f64,
    /// Length, s.
    pub length_s: f64,
}

/// A step of the mean wind.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WindStep {
    /// The mean speed from `at_s` on, m/s.
    pub speed_mps: f64,
    /// When, s.
    pub at_s: f64,
}

/// What `--wind` and `[wind]` say: the options as flown.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct WindSpec {
    /// Mean speed, m/s.
    pub mean_mps: f64,
    /// The direction the wind blows toward, degrees from x toward y.
    pub dir_deg: f64,
    /// Dryden intensity.
    pub turbulence: Turbulence,
    /// A 1 - cosine gust.
    pub gust: Option<Gust>,
    /// A step of the mean wind.
    pub step: Option<WindStep>,
    /// Seed of the turbulence (none: the flight's fault seed).
    pub seed: Option<u64>,
}

/// The keys of `--wind` and `[wind]`.
pub const KEYS: [&str; 6] = ["mean", "dir", "turbulence", "gust", "step", "seed"];

fn speed(key: &str, s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("wind: `{key}` is `{s}`, not a number"))?;
    if v.is_finite() && (0.0..=MAX_WIND_MPS).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "wind: `{key}` {v} m/s is not in [0, {MAX_WIND_MPS}]"
        ))
    }
}

fn time(key: &str, s: &str, positive: bool) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("wind: `{key}` time `{s}` is not a number"))?;
    if v.is_finite() && (v > 0.0 || (!positive && v == 0.0)) && v <= MAX_TIME_S {
        Ok(v)
    } else {
        Err(format!("wind: `{key}` time {v} s is out of range"))
    }
}

impl WindSpec {
    /// Calm: no mean wind, no turbulence, no gust; flown as the air model (rotor and frame
    /// drag in still air).
    pub const CALM: Self = Self {
        mean_mps: 0.0,
        dir_deg: 0.0,
        turbulence: Turbulence::None,
        gust: None,
        step: None,
        seed: None,
    };

    /// `mean=U,dir=DEG,turbulence=...,gust=V@T+D,step=V@T,seed=S`, any subset, any order.
    pub fn parse(s: &str) -> Result<Self, String> {
        let mut pairs = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("wind: `{part}` is not KEY=VALUE"))?;
            pairs.push((k.trim().to_owned(), v.trim().to_owned()));
        }
        Self::from_pairs(pairs.iter().map(|(k, v)| (k.as_str(), v.as_str())))
    }

    /// The options from key-value pairs (the `[wind]` table's, as text); every error names the
    /// key.
    pub fn from_pairs<'a>(
        pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Result<Self, String> {
        let mut w = Self::CALM;
        for (k, v) in pairs {
            match k {
                "mean" => w.mean_mps = speed(k, v)?,
                "dir" => {
                    let d: f64 = v
                        .parse()
                        .map_err(|_| format!("wind: `dir` is `{v}`, not a number of degrees"))?;
                    if !d.is_finite() {
                        return Err(format!("wind: `dir` {d} is not finite"));
                    }
                    w.dir_deg = d;
                }
                "turbulence" => {
                    w.turbulence = Turbulence::parse(v).ok_or_else(|| {
                        format!(
                        "wind: `turbulence` is `{v}` (expected none, light, moderate or severe)"
                    )
                    })?
                }
                "gust" => {
                    let bad = || {
                        format!(
                            "wind: `gust` is `{v}` (expected V@T+D: peak m/s, start s, length s)"
                        )
                    };
                    let (peak, rest) = v.split_once('@').ok_or_else(bad)?;
                    let (at, len) = rest.split_once('+').ok_or_else(bad)?;
                    w.gust = Some(Gust {
                        peak_mps: speed("gust", peak)?,
                        at_s: time("gust", at, false)?,
                        length_s: time("gust", len, true)?,
                    });
                }
                "step" => {
                    let (spd, at) = v.split_once('@').ok_or_else(|| {
                        format!("wind: `step` is `{v}` (expected V@T: m/s from T s on)")
                    })?;
                    w.step = Some(WindStep {
                        speed_mps: speed("step", spd)?,
                        at_s: time("step", at, false)?,
                    });
                }
                "seed" => {
                    w.seed = Some(v.parse().map_err(|_| {
                        format!("wind: `seed` is `{v}`, not a non-negative integer")
                    })?)
                }
                other => {
                    return Err(format!(
                        "wind: unknown key `{other}` (expected one of {})",
                        KEYS.join(", ")
                    ))
                }
            }
        }
        Ok(w)
    }

    /// The options in `--wind`'s words.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "mean={},dir={},turbulence={}",
            self.mean_mps,
            self.dir_deg,
            self.turbulence.name()
        );
        if let Some(g) = self.gust {
            s += &format!(",gust={}@{}+{}", g.peak_mps, g.at_s, g.length_s);
        }
        if let Some(st) = self.step {
            s += &format!(",step={}@{}", st.speed_mps, st.at_s);
        }
        if let Some(seed) = self.seed {
            s += &format!(",seed={seed}");
        }
        s
    }

    /// The mean speed at `t_s`, m/s.
    pub fn mean_at(&self, t_s: f64) -> f64 {
        match self.step {
            Some(st) if t_s >= st.at_s => st.speed_mps,
            _ => self.mean_mps,
        }
    }

    /// The gust's speed at `t_s`, m/s.
    pub fn gust_at(&self, t_s: f64) -> f64 {
        match self.gust {
            Some(g) if t_s >= g.at_s && t_s <= g.at_s + g.length_s => {
                let phase = core::f64::consts::TAU * (t_s - g.at_s) / g.length_s;
                0.5 * g.peak_mps * (1.0 - phase.cos())
            }
            _ => 0.0,
        }
    }
}

/// MIL-F-8785C low-altitude scales and intensities at altitude `h_m` (m) for `w20` (m/s):
/// `(L_u, L_w, sigma_u, sigma_w)`, lengths in m, intensities in m/s; `L_v = L_u`, `sigma_v =
/// sigma_u`.
pub fn dryden_figures(h_m: f64, w20: f64) -> (f64, f64, f64, f64) {
    let h_ft = (h_m / FOOT_M).clamp(10.0, 1000.0);
    let k = 0.177 + 0.000823 * h_ft;
    let l_u = h_ft / k.powf(1.2) * FOOT_M;
    let l_w = h_ft * FOOT_M;
    let sigma_w = 0.1 * w20;
    (l_u, l_w, sigma_w / k.powf(0.4), sigma_w)
}

/// The second-order Dryden filter `(1 + sqrt(3) tau s) / (1 + tau s)^2` in time measured in
/// `tau`: state `x` of `x1' = x2, x2' = -x1 - 2 x2 + n` (`'` per `tau`, `n` white of unit
/// intensity per `tau`), output `sigma (x1 + sqrt(3) x2)`, whose variance is `sigma^2`. In
/// these units the state's statistics do not depend on `tau` or `sigma`, so a change of the
/// airspeed or the altitude changes the time scale and the size of what comes out, never
/// makes it jump or feed back through the vehicle's speed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SecondOrder {
    x: [f64; 2],
}

impl SecondOrder {
    /// Advance `h` s with time constant `tau` s and intensity `sigma` m/s on two standard
    /// normal draws; the output after the step, m/s.
    pub fn step(&mut self, h: f64, tau: f64, sigma: f64, n: [f64; 2]) -> f64 {
        let h = h / tau;
        let e = (-h).exp();
        let [x1, x2] = self.x;
        // e^{A h} for the double eigenvalue -1.
        let y1 = e * ((1.0 + h) * x1 + h * x2);
        let y2 = e * (-h * x1 + (1.0 - h) * x2);
        // Q = int_0^h e^{-2s} [s, 1 - s]^T [s, 1 - s] ds.
        let ech = (-2.0 * h).exp();
        let i0 = (1.0 - ech) / 2.0;
        let i1 = (i0 - h * ech) / 2.0;
        let i2 = (2.0 * i1 - h * h * ech) / 2.0;
        let q11 = i2;
        let q12 = i1 - i2;
        let q22 = i0 - 2.0 * i1 + i2;
        let l11 = q11.max(0.0).sqrt();
        let l21 = if l11 > 0.0 { q12 / l11 } else { 0.0 };
        let l22 = (q22 - l21 * l21).max(0.0).sqrt();
        self.x = [y1 + l11 * n[0], y2 + l21 * n[0] + l22 * n[1]];
        sigma * (self.x[0] + 3f64.sqrt() * self.x[1])
    }
}

/// The first-order Dryden filter `1 / (1 + tau s)` as a Gauss-Markov step of a state of unit
/// variance `xi`, over `h` s with time constant `tau` s on a standard normal draw `n`: the
/// next state (the output is `sigma xi`).
pub fn first_order(xi: f64, h: f64, tau: f64, n: f64) -> f64 {
    let e = (-h / tau).exp();
    e * xi + (1.0 - e * e).max(0.0).sqrt() * n
}

/// A wind field over one flight.
#[derive(Clone, Debug)]
pub struct WindField {
    spec: WindSpec,
    rng: Rng,
    u: f64,
    v: SecondOrder,
    w: SecondOrder,
    dir: (f64, f64),
}

impl WindField {
    /// The field of `spec`; its turbulence is seeded by `spec.seed`, else by `flight_seed`.
    pub fn new(spec: WindSpec, flight_seed: u64) -> Self {
        let rad = spec.dir_deg.to_radians();
        Self {
            rng: Rng::for_flight(spec.seed.unwrap_or(flight_seed), 0x3171d),
            spec,
            u: 0.0,
            v: SecondOrder::default(),
            w: SecondOrder::default(),
            dir: (rad.cos(), rad.sin()),
        }
    }

    /// The options flown.
    pub fn spec(&self) -> &WindSpec {
        &self.spec
    }

    /// The turbulence components `(u, v, w)` after a step of `h` s at altitude `h_m` m with
    /// airspeed `airspeed` m/s, m/s.
    pub fn turbulence_step(&mut self, h: f64, h_m: f64, airspeed: f64) -> [f64; 3] {
        let w20 = self.spec.turbulence.w20_mps();
        if w20 == 0.0 {
            return [0.0; 3];
        }
        let va = airspeed.max(MIN_AIRSPEED_MPS);
        let (l_u, l_w, s_u, s_w) = dryden_figures(h_m, w20);
        let n: [f64; 5] = core::array::from_fn(|_| self.rng.gauss());
        self.u = first_order(self.u, h, l_u / va, n[0]);
        let v = self.v.step(h, l_u / va, s_u, [n[1], n[2]]);
        let w = self.w.step(h, l_w / va, s_w, [n[3], n[4]]);
        [s_u * self.u, v, w]
    }

    /// The wind at the vehicle at `t_s` (s), for the tick of `h` s that starts there, with the
    /// vehicle at `position` moving at `velocity` (earth frame, m, m/s): earth frame, m/s.
    pub fn at(
        &mut self,
        t_s: f64,
        h: f64,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
    ) -> Vector3<f64> {
        let (c, s) = self.dir;
        let mean = self.spec.mean_at(t_s);
        let air = velocity - Vector3::new(mean * c, mean * s, 0.0);
        let [u, v, w] = self.turbulence_step(h, position[2], air.norm());
        let along = mean + u + self.spec.gust_at(t_s);
        Vector3::new(along * c - v * s, along * s + v * c, w)
    }
}

#[cfg(test)]
mod tests;
