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
mod tests {
    use super::*;

    #[test]
    fn the_low_altitude_figures_are_the_specifications_at_10_ft() {
        // h = 10 ft: k = 0.18523; L_u = 10 / k^1.2 ft; sigma_u = sigma_w / k^0.4.
        let w20 = Turbulence::Light.w20_mps();
        let (l_u, l_w, s_u, s_w) = dryden_figures(2.0, w20);
        let k: f64 = 0.177 + 0.00823;
        assert!((l_w - 3.048).abs() < 1e-12);
        assert!((l_u - 3.048 / k.powf(1.2)).abs() < 1e-12);
        assert!((s_w - 0.1 * 15.0 * KNOT_MPS).abs() < 1e-12);
        assert!((s_u / s_w - 1.0 / k.powf(0.4)).abs() < 1e-12);
        // Light: sigma_w 0.77 m/s, sigma_u 1.51 m/s, L_u 23.05 m.
        assert!((s_w - 0.772).abs() < 1e-3, "{s_w}");
        assert!((s_u - 1.515).abs() < 1e-3, "{s_u}");
        assert!((l_u - 23.05).abs() < 0.01, "{l_u}");
    }

    #[test]
    fn a_bad_key_or_value_names_it() {
        for (s, key) in [
            ("mean=-1", "mean"),
            ("mean=fast", "mean"),
            ("dir=inf", "dir"),
            ("turbulence=stormy", "turbulence"),
            ("gust=3@10", "gust"),
            ("gust=3@10+0", "gust"),
            ("step=8", "step"),
            ("step=800@2", "step"),
            ("seed=-2", "seed"),
            ("speed=3", "speed"),
            ("mean", "mean"),
        ] {
            let e = WindSpec::parse(s).unwrap_err();
            assert!(e.contains(key), "{s}: {e}");
        }
        let w = WindSpec::parse("mean=5, dir=90,turbulence=moderate,gust=3@10+2,step=8@20,seed=4")
            .unwrap();
        assert_eq!(w.mean_mps, 5.0);
        assert_eq!(w.turbulence, Turbulence::Moderate);
        assert_eq!(
            w.gust,
            Some(Gust {
                peak_mps: 3.0,
                at_s: 10.0,
                length_s: 2.0
            })
        );
        assert_eq!(WindSpec::parse(&w.describe()).unwrap(), w);
    }

    #[test]
    fn the_gust_and_the_step_have_their_shapes() {
        let w = WindSpec::parse("mean=2,gust=4@10+2,step=8@20").unwrap();
        assert_eq!(w.gust_at(9.99), 0.0);
        assert_eq!(w.gust_at(10.0), 0.0);
        assert!((w.gust_at(11.0) - 4.0).abs() < 1e-12);
        assert!((w.gust_at(10.5) - 2.0).abs() < 1e-12);
        assert!(w.gust_at(12.0).abs() < 1e-12);
        assert_eq!(w.gust_at(12.01), 0.0);
        assert_eq!(w.mean_at(19.999), 2.0);
        assert_eq!(w.mean_at(20.0), 8.0);
        // Along the direction: 90 deg blows toward +y.
        let mut f = WindField::new(WindSpec::parse("mean=3,dir=90").unwrap(), 1);
        let v = f.at(0.0, 1e-3, &Vector3::new(0.0, 0.0, 2.0), &Vector3::zeros());
        assert!(
            v[0].abs() < 1e-12 && (v[1] - 3.0).abs() < 1e-12 && v[2] == 0.0,
            "{v:?}"
        );
    }

    /// Mean of `f` over `x`.
    fn mean(x: &[f64]) -> f64 {
        x.iter().sum::<f64>() / x.len() as f64
    }

    /// Averaged periodogram of `x` sampled every `h` s, in Hann-windowed segments of `seg`
    /// samples (the window keeps the leakage of the low frequencies out of the steep 1/omega^2
    /// flank): the one-sided power spectral density over angular frequency (m^2/s^2 per
    /// rad/s) at the segment's bins `bins`, each averaged over the segments.
    fn psd(x: &[f64], h: f64, seg: usize, bins: &[usize]) -> Vec<f64> {
        let segs = x.len() / seg;
        bins.iter()
            .map(|&k| {
                let w = core::f64::consts::TAU * k as f64 / seg as f64;
                let hann =
                    |n: usize| 0.5 - 0.5 * (core::f64::consts::TAU * n as f64 / seg as f64).cos();
                let power: f64 = (0..seg).map(|n| hann(n) * hann(n)).sum();
                let twiddle: Vec<(f64, f64)> = (0..seg)
                    .map(|n| {
                        (
                            hann(n) * (w * n as f64).cos(),
                            hann(n) * (w * n as f64).sin(),
                        )
                    })
                    .collect();
                let mut p = 0.0;
                for s in 0..segs {
                    let chunk = &x[s * seg..(s + 1) * seg];
                    let (mut re, mut im) = (0.0, 0.0);
                    for (v, (c, sn)) in chunk.iter().zip(&twiddle) {
                        re += v * c;
                        im -= v * sn;
                    }
                    // |X|^2 h / (sum w^2 pi): one-sided density over omega.
                    p += (re * re + im * im) * h / (power * core::f64::consts::PI);
                }
                p / segs as f64
            })
            .collect()
    }

    #[test]
    fn the_dryden_filters_have_the_specifications_variance_and_spectrum() {
        // Moderate turbulence at 2 m (10 ft), 5 m/s: tau_u = L_u / V = 4.4 s, tau_w = 0.61 s.
        // 40 000 s at 100 Hz: the sample variance of a process with correlation time tau is
        // within about sqrt(2 tau / T) (1.5 % for u) of the truth, 3 of those is 4.5 %;
        // tolerance 6 %.
        let h = 0.01;
        let n = 4_000_000;
        let spec = WindSpec::parse("turbulence=moderate,seed=7").unwrap();
        let mut f = WindField::new(spec, 0);
        let mut s = [
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        ];
        for _ in 0..n {
            let c = f.turbulence_step(h, 2.0, 5.0);
            for i in 0..3 {
                s[i].push(c[i]);
            }
        }
        let (l_u, l_w, s_u, s_w) = dryden_figures(2.0, Turbulence::Moderate.w20_mps());
        for (i, sigma) in [s_u, s_u, s_w].into_iter().enumerate() {
            let m = mean(&s[i]);
            let var = s[i].iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64;
            assert!(
                (var / (sigma * sigma) - 1.0).abs() < 0.06,
                "component {i}: variance {var} against {}",
                sigma * sigma
            );
        }
        // The spectrum against MIL-F-8785C's, Phi(omega) over omega >= 0:
        // Phi_u = sigma^2 (2 L / (pi V)) / (1 + (L omega / V)^2),
        // Phi_v,w = sigma^2 (L / (pi V)) (1 + 3 (L omega / V)^2) / (1 + (L omega / V)^2)^2.
        // Segments of 4096 samples (40.96 s, bins of 0.153 rad/s), 976 of them: each averaged
        // bin has a relative spread of 1 / sqrt(976) = 3.2 %; three neighbouring bins average
        // to 1.9 %, 5 sigma of it and the periodogram's leakage at the lowest bin, 12 %.
        let seg = 4096;
        let v = 5.0;
        for (i, (sigma, l)) in [(s_u, l_u), (s_u, l_u), (s_w, l_w)].into_iter().enumerate() {
            for centre in [3usize, 10, 40] {
                let bins = [centre - 1, centre, centre + 1];
                let got = mean(&psd(&s[i], h, seg, &bins));
                let want = mean(
                    &bins
                        .iter()
                        .map(|&k| {
                            let om = core::f64::consts::TAU * k as f64 / (seg as f64 * h);
                            let x = l * om / v;
                            if i == 0 {
                                sigma * sigma * 2.0 * l
                                    / (core::f64::consts::PI * v)
                                    / (1.0 + x * x)
                            } else {
                                sigma * sigma * l / (core::f64::consts::PI * v)
                                    * (1.0 + 3.0 * x * x)
                                    / (1.0 + x * x).powi(2)
                            }
                        })
                        .collect::<Vec<_>>(),
                );
                assert!(
                    (got / want - 1.0).abs() < 0.12,
                    "component {i} at bin {centre}: {got} against {want}"
                );
            }
        }
    }

    #[test]
    fn the_turbulence_keeps_its_strength_when_the_airspeed_changes() {
        // The airspeed jumps between 1 and 12 m/s every tick: every step keeps the state's
        // stationary distribution whatever its time constant, so the variance stays sigma^2.
        // 1 000 000 ticks of 10 ms with correlation times of 0.25 to 23 s: the variance of u is
        // within about 4 % (two standard deviations) of the truth, 8 % is the tolerance.
        let spec = WindSpec::parse("turbulence=light,seed=3").unwrap();
        let mut f = WindField::new(spec, 0);
        let n = 1_000_000;
        let mut sq = [0.0; 3];
        for k in 0..n {
            let c = f.turbulence_step(0.01, 2.0, if k % 2 == 0 { 1.0 } else { 12.0 });
            for i in 0..3 {
                sq[i] += c[i] * c[i];
            }
        }
        let (_, _, s_u, s_w) = dryden_figures(2.0, Turbulence::Light.w20_mps());
        for (i, sigma) in [s_u, s_u, s_w].into_iter().enumerate() {
            let var = sq[i] / n as f64;
            assert!(
                (var / (sigma * sigma) - 1.0).abs() < 0.08,
                "component {i}: {var}"
            );
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_wind() {
        let spec = WindSpec::parse("mean=5,turbulence=severe").unwrap();
        let run = |seed| {
            let mut f = WindField::new(spec, seed);
            (0..1000)
                .map(|k| {
                    f.at(
                        k as f64 * 1e-3,
                        1e-3,
                        &Vector3::new(0.0, 0.0, 2.0),
                        &Vector3::zeros(),
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}
