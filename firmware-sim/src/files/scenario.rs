//! Scenarios: named (`paper`, `paper-cold-start`, `hover`, `step`) or from a TOML file.
//!
//! ```toml
//! trajectory = "paper"          # or "hover" (then hover_position, hover_yaw)
//! duration_s = 100.0
//! rate_hz = 1000.0
//! substeps = 2                  # RK4 substeps per control tick (default: ticks of 0.5 ms or less)
//! battery_v = 14.8
//! gains = "baseline"            # preset or gains file (the --gains flag wins)
//! params = "consistent"         # preset or parameter file (the --params flag wins)
//!
//! [initial]
//! position = [1.0, 0.0, 0.0]
//! velocity = [0.0, 0.0, 0.0]
//! euler = [0.0, 0.0, 0.0]
//! rates = [0.0, 0.0, 0.0]
//! actuators = "hover"           # "hover" or "stopped"; or give prop = [..] and motor = [..]
//!
//! faults = ["motor", "battery"] # injected faults (the --faults flag wins)
//! fault_seed = 1
//! mismatch = 0.0                # nominal model off by up to this fraction (--mismatch wins)
//!
//! [disturbances]                # scales, 1 = Section VI
//! d1 = 1.0
//! d2 = 1.0
//! d3 = 1.0
//! d4 = 1.0
//! d5 = 1.0
//! ```
//!
//! Every field is optional and defaults to the `paper` scenario's value. Unknown, mistyped
//! and out-of-range values are refused with the file, line and field.

use crate::fileerr::FileError;
use crate::files::trajectory::table_trajectory;
use crate::flight::spec::{check_duration, check_rate, check_substeps, Traj};
use nalgebra::{Vector3, Vector4};
use plant::{Params, State};
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

/// The propellers and motors at the start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Actuators {
    /// At the hover operating point of the plant's parameters.
    Hover,
    /// Stopped.
    Stopped,
    /// Given speeds, rad/s.
    Speeds {
        /// Propellers.
        prop: [f64; 4],
        /// Motors.
        motor: [f64; 4],
    },
}

/// A flight scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Name for reports.
    pub name: String,
    /// Reference.
    pub trajectory: Traj,
    /// Initial position, m.
    pub position: [f64; 3],
    /// Initial velocity, m/s.
    pub velocity: [f64; 3],
    /// Initial Euler angles, rad.
    pub euler: [f64; 3],
    /// Initial body rates, rad/s.
    pub rates: [f64; 3],
    /// Initial actuator speeds.
    pub actuators: Actuators,
    /// Scales of d1..d5.
    pub disturbances: [f64; 5],
    /// Flight time, s.
    pub duration_s: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// RK4 substeps per tick; `None`: [`default_substeps`] of the rate.
    pub substeps: Option<u32>,
    /// Supply voltage, V.
    pub battery_v: f64,
    /// Gains preset or file, if the scenario names one.
    pub gains: Option<String>,
    /// Parameter set, if the scenario names one.
    pub params: Option<String>,
    /// Injected faults, names of [`crate::flight::faults::ALL`].
    pub faults: Vec<&'static str>,
    /// Seed of the fault and mismatch draws.
    pub fault_seed: u64,
    /// Nominal-model mismatch fraction.
    pub mismatch: f64,
    /// The `[wind]` table.
    pub wind: Option<crate::flight::wind::WindSpec>,
}

/// The longest RK4 substep by default, s. At 0.5 ms every tick of a disturbed flight stays
/// within 3e-8 relative of a run with four times as many substeps (the `default_substeps_converge`
/// test measures it; the requirement is 1e-6), where 1 ms gives 4.5e-7.
pub const MAX_SUBSTEP_S: f64 = 5e-4;

/// RK4 substeps per tick at `rate_hz`: the fewest that keep substeps at or below
/// [`MAX_SUBSTEP_S`] (2 at 1 kHz, 4 at 500 Hz, 1 at 2 kHz).
pub fn default_substeps(rate_hz: f64) -> u32 {
    ((1.0 / (rate_hz * MAX_SUBSTEP_S)) - 1e-9).ceil().max(1.0) as u32
}

impl Scenario {
    /// Section VI completed as the errata say: start at [1, 0, 0], level, at rest, with the
    /// propellers and motors at the hover operating point; every disturbance at full size.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            trajectory: Traj::Paper,
            position: [1.0, 0.0, 0.0],
            velocity: [0.0; 3],
            euler: [0.0; 3],
            rates: [0.0; 3],
            actuators: Actuators::Hover,
            disturbances: [1.0; 5],
            duration_s: 100.0,
            rate_hz: 1000.0,
            substeps: None,
            battery_v: 14.8,
            gains: None,
            params: None,
            faults: Vec::new(),
            fault_seed: 1,
            mismatch: 0.0,
            wind: None,
        }
    }

    /// The paper's scenario with the motors stopped at t = 0.
    pub fn paper_cold_start() -> Self {
        Self {
            name: "paper-cold-start".into(),
            actuators: Actuators::Stopped,
            ..Self::paper()
        }
    }

    /// Hold [0, 0, 1] at zero yaw for 20 s from the hover point, no disturbances.
    pub fn hover() -> Self {
        Self {
            name: "hover".into(),
            trajectory: Traj::Hover(bctt_core::reference::Hover {
                position: [0.0, 0.0, 1.0],
                yaw: 0.0,
            }),
            position: [0.0, 0.0, 1.0],
            disturbances: [0.0; 5],
            duration_s: 20.0,
            ..Self::paper()
        }
    }

    /// A named scenario or a TOML file.
    pub fn resolve(spec: &str) -> Result<Self, FileError> {
        match spec {
            "paper" => return Ok(Self::paper()),
            "paper-cold-start" => return Ok(Self::paper_cold_start()),
            "hover" => return Ok(Self::hover()),
            // A 1 m step in x from hover at 1 s, the file `examples/step.toml` built in.
            "step" => {
                let mut s = Self::parse(
                    Path::new("step"),
                    include_str!("../../../examples/step.toml"),
                )?;
                s.name = "step".into();
                return Ok(s);
            }
            // The figure-eight 1 m across at 1 m/s, `examples/figure-eight.toml` built in.
            "figure-eight" => {
                let src = include_str!("../../../examples/figure-eight.toml");
                let mut s = Self::parse(Path::new("figure-eight"), src)?;
                s.name = "figure-eight".into();
                return Ok(s);
            }
            _ => {}
        }
        let (path, src) = crate::fileerr::read_toml_spec(
            "--scenario",
            spec,
            "`paper`, `paper-cold-start`, `hover`, `step`, `figure-eight`",
        )?;
        Self::parse(&path, &src)
    }

    /// Parse a scenario file's text.
    pub fn parse(path: &Path, src: &str) -> Result<Self, FileError> {
        let f: File = toml::from_str(src).map_err(|e| FileError::from_toml(path, src, &e))?;
        let mut s = Self::paper();
        s.name = path.display().to_string();
        let err = |sp: &std::ops::Range<usize>, field: &str, msg: String| {
            FileError::at(path, src, Some(sp.start), Some(field), msg)
        };
        if let Some(t) = &f.trajectory {
            s.trajectory = match t.get_ref() {
                toml::Value::String(name) => named_trajectory(path, src, &f, t, name)?,
                toml::Value::Table(_) => table_trajectory(t.get_ref().clone())
                    .map_err(|m| err(&t.span(), "trajectory", m))?,
                _ => {
                    return Err(err(
                        &t.span(),
                        "trajectory",
                        "a name (`paper`, `hover`) or a [trajectory] table".into(),
                    ))
                }
            };
        }
        if let Some(d) = &f.duration_s {
            s.duration_s =
                check_duration(*d.get_ref()).map_err(|m| err(&d.span(), "duration_s", m))?;
        }
        if let Some(r) = &f.rate_hz {
            s.rate_hz = check_rate(*r.get_ref()).map_err(|m| err(&r.span(), "rate_hz", m))?;
        }
        if let Some(n) = &f.substeps {
            s.substeps =
                Some(check_substeps(*n.get_ref()).map_err(|m| err(&n.span(), "substeps", m))?);
        }
        if let Some(b) = &f.battery_v {
            let v = *b.get_ref();
            if !(v.is_finite() && v > 0.0) {
                return Err(err(
                    &b.span(),
                    "battery_v",
                    format!("{v} is not a positive voltage"),
                ));
            }
            s.battery_v = v;
        }
        if let Some(list) = &f.faults {
            let joined = list.get_ref().join(",");
            s.faults = crate::flight::faults::parse_list(&joined)
                .map_err(|m| err(&list.span(), "faults", m))?;
        }
        if let Some(seed) = &f.fault_seed {
            let v = *seed.get_ref();
            if v < 0 {
                return Err(err(&seed.span(), "fault_seed", format!("{v} is negative")));
            }
            s.fault_seed = v as u64;
        }
        if let Some(m) = &f.mismatch {
            let v = *m.get_ref();
            if !(v.is_finite() && (0.0..0.9).contains(&v)) {
                return Err(err(
                    &m.span(),
                    "mismatch",
                    format!("{v} is not in [0, 0.9)"),
                ));
            }
            s.mismatch = v;
        }
        if let Some(w) = &f.wind {
            let mut pairs = Vec::new();
            for (k, v) in w.get_ref() {
                let text = match v {
                    toml::Value::String(t) => t.clone(),
                    toml::Value::Integer(i) => i.to_string(),
                    toml::Value::Float(x) => x.to_string(),
                    other => {
                        return Err(err(
                            &w.span(),
                            "wind",
                            format!("`{k}` is {}, not a number or a string", other.type_str()),
                        ))
                    }
                };
                pairs.push((k.clone(), text));
            }
            s.wind = Some(
                crate::flight::wind::WindSpec::from_pairs(
                    pairs.iter().map(|(k, v)| (k.as_str(), v.as_str())),
                )
                .map_err(|m| err(&w.span(), "wind", m))?,
            );
        }
        s.gains = f.gains.map(|g| g.into_inner());
        s.params = f.params.map(|p| p.into_inner());
        if let Some(i) = &f.initial {
            for (field, v, dst) in [
                ("position", &i.position, &mut s.position),
                ("velocity", &i.velocity, &mut s.velocity),
                ("euler", &i.euler, &mut s.euler),
                ("rates", &i.rates, &mut s.rates),
            ] {
                if let Some(v) = v {
                    finite_all(path, src, v, field)?;
                    *dst = *v.get_ref();
                }
            }
            if s.euler[0].abs() >= 1.5 || s.euler[1].abs() >= 1.5 {
                let sp = i.euler.as_ref().map(|e| e.span()).unwrap_or(0..0);
                return Err(err(
                    &sp,
                    "euler",
                    "roll and pitch must be inside (-1.5, 1.5) rad".into(),
                ));
            }
            match (&i.actuators, &i.prop, &i.motor) {
                (Some(a), None, None) => {
                    s.actuators = match a.get_ref().as_str() {
                        "hover" => Actuators::Hover,
                        "stopped" => Actuators::Stopped,
                        other => {
                            return Err(err(&a.span(), "actuators", format!("unknown actuators `{other}` (expected `hover` or `stopped`, or give prop and motor)")))
                        }
                    }
                }
                (None, Some(p), Some(m)) => {
                    for (field, v) in [("prop", p), ("motor", m)] {
                        finite_all(path, src, v, field)?;
                        if v.get_ref().iter().any(|w| *w < 0.0) {
                            return Err(err(&v.span(), field, "speeds must be non-negative".into()));
                        }
                    }
                    s.actuators = Actuators::Speeds { prop: *p.get_ref(), motor: *m.get_ref() };
                }
                (None, None, None) => {}
                (Some(a), _, _) => {
                    return Err(err(&a.span(), "actuators", "give either `actuators` or both `prop` and `motor`".into()))
                }
                (None, Some(p), None) => return Err(err(&p.span(), "motor", "`prop` needs `motor` too".into())),
                (None, None, Some(m)) => return Err(err(&m.span(), "prop", "`motor` needs `prop` too".into())),
            }
        }
        if let Some(d) = &f.disturbances {
            for (k, v) in [&d.d1, &d.d2, &d.d3, &d.d4, &d.d5].into_iter().enumerate() {
                if let Some(v) = v {
                    let x = *v.get_ref();
                    let name = ["d1", "d2", "d3", "d4", "d5"][k];
                    if !(x.is_finite() && x >= 0.0) {
                        return Err(err(
                            &v.span(),
                            name,
                            format!("scale {x} must be finite and non-negative"),
                        ));
                    }
                    s.disturbances[k] = x;
                }
            }
        }
        Ok(s)
    }

    /// The initial plant state for a parameter set.
    pub fn initial_state(&self, p: &Params) -> State {
        let d = p.derived();
        let (prop, motor) = match self.actuators {
            Actuators::Hover => ([d.hover_w; 4], [d.hover_we; 4]),
            Actuators::Stopped => ([0.0; 4], [0.0; 4]),
            Actuators::Speeds { prop, motor } => (prop, motor),
        };
        State {
            position: Vector3::from(self.position),
            velocity: Vector3::from(self.velocity),
            euler: Vector3::from(self.euler),
            rates: Vector3::from(self.rates),
            prop: Vector4::from(prop),
            motor: Vector4::from(motor),
        }
    }
}

fn finite_all<const N: usize>(
    path: &Path,
    src: &str,
    v: &Spanned<[f64; N]>,
    field: &str,
) -> Result<(), FileError> {
    if v.get_ref().iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(FileError::at(
            path,
            src,
            Some(v.span().start),
            Some(field),
            "every value must be finite",
        ))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    trajectory: Option<Spanned<toml::Value>>,
    hover_position: Option<Spanned<[f64; 3]>>,
    hover_yaw: Option<Spanned<f64>>,
    duration_s: Option<Spanned<f64>>,
    rate_hz: Option<Spanned<f64>>,
    substeps: Option<Spanned<i64>>,
    battery_v: Option<Spanned<f64>>,
    gains: Option<Spanned<String>>,
    params: Option<Spanned<String>>,
    initial: Option<InitialFile>,
    disturbances: Option<DistFile>,
    faults: Option<Spanned<Vec<String>>>,
    fault_seed: Option<Spanned<i64>>,
    mismatch: Option<Spanned<f64>>,
    wind: Option<Spanned<toml::Table>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InitialFile {
    position: Option<Spanned<[f64; 3]>>,
    velocity: Option<Spanned<[f64; 3]>>,
    euler: Option<Spanned<[f64; 3]>>,
    rates: Option<Spanned<[f64; 3]>>,
    actuators: Option<Spanned<String>>,
    prop: Option<Spanned<[f64; 4]>>,
    motor: Option<Spanned<[f64; 4]>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DistFile {
    d1: Option<Spanned<f64>>,
    d2: Option<Spanned<f64>>,
    d3: Option<Spanned<f64>>,
    d4: Option<Spanned<f64>>,
    d5: Option<Spanned<f64>>,
}

/// `trajectory = "paper"` or `"hover"` (with `hover_position`, `hover_yaw`).
fn named_trajectory(
    path: &Path,
    src: &str,
    f: &File,
    t: &Spanned<toml::Value>,
    name: &str,
) -> Result<Traj, FileError> {
    match name {
        "paper" => Ok(Traj::Paper),
        "hover" => {
            let pos = f
                .hover_position
                .as_ref()
                .map_or([0.0, 0.0, 1.0], |p| *p.get_ref());
            let yaw = f.hover_yaw.as_ref().map_or(0.0, |y| *y.get_ref());
            if let Some(p) = &f.hover_position {
                finite_all(path, src, p, "hover_position")?;
            }
            if let Some(y) = &f.hover_yaw {
                finite_all(
                    path,
                    src,
                    &Spanned::new(y.span(), [*y.get_ref()]),
                    "hover_yaw",
                )?;
            }
            Ok(Traj::Hover(bctt_core::reference::Hover {
                position: pos.map(|v| v as f32),
                yaw: yaw as f32,
            }))
        }
        other => Err(FileError::at(
            path,
            src,
            Some(t.span().start),
            Some("trajectory"),
            format!("unknown trajectory `{other}` (expected `paper` or `hover`, or a [trajectory] table)"),
        )),
    }
}

/// Parse `--dist-scale d1=S,d2=S,..` onto `scales`.
pub fn apply_dist_scale(spec: &str, scales: &mut [f64; 5]) -> Result<(), FileError> {
    let bad = |msg: String| FileError {
        path: "<command line>".into(),
        line: None,
        field: Some("--dist-scale".into()),
        message: msg,
    };
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = part
            .split_once('=')
            .ok_or_else(|| bad(format!("`{part}` is not NAME=SCALE")))?;
        let idx = match k.trim() {
            "d1" => 0,
            "d2" => 1,
            "d3" => 2,
            "d4" => 3,
            "d5" => 4,
            other => {
                return Err(bad(format!(
                    "unknown disturbance `{other}` (expected d1..d5)"
                )))
            }
        };
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| bad(format!("`{v}` is not a number")))?;
        if !(x.is_finite() && x >= 0.0) {
            return Err(bad(format!("scale {x} must be finite and non-negative")));
        }
        scales[idx] = x;
    }
    Ok(())
}
