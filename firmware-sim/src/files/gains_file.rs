//! Controller gains by preset name or from a TOML file.
//!
//! Presets: `paper` (Section VI as printed, yaw-first, no thrust reserve), `baseline` (the
//! known working starting point: roll/pitch first, reserve 0.85), `yaw-last` (hand-tuned for
//! the full-size disturbances, with a yaw that yields), `tuned` (designed for the parameters
//! flown by [`bctt_core::design()`] from [`DesignSpec::tuned`], chosen on the paper flight),
//! `robust` (designed from [`DesignSpec::robust`], chosen on distributions) and `robust-id`
//! (the default, [`DesignSpec::robust_id`]: `robust` with the back-EMF constant and the drag
//! factor identified in flight, yaw last at the motors' top and a tighter yaw-rate bound). A
//! file starts from a preset (`base = "robust-id"`, the default) or from a `[design]` table
//! (the ratios and filter time constants of [`DesignSpec`]; the yaw supervisor, the yaw-rate
//! bound and the identifications go in `[options]`) over the spec of its base (`robust-id`,
//! `robust` or `tuned`), designed for the parameters flown, and
//! overrides any gain under its `Gains` field name
//! (`p11, p12, p2, p3, p4, p5, k11, k12, k2, k4, k5, beta, gamma_l, gamma_rho, kappa_l,
//! kappa_rho, tanh_width, filter_tc`), plus an `[options]` table (`priority =
//! "yaw-first" | "roll-pitch-first"`, `thrust_reserve`, `extraction = "nonsingular" |
//! "paper74"`, `max_tilt`, `speed_guard`, `dead_zone_inverse`, `yaw_from_measurement`, `anti_windup`, `vertical_priority`,
//! `yaw_yield = { after_s, retry_s, capture_rad, lost_rad, rate_lost, drift_lost, with_thrust, thrust_hold_s, reacquire_rate, from_start }` or
//! `true`/`false`, `max_yaw_rate`,
//! `yaw_reference_direct`, `yaw_robust`, `prop_observer`, `force_observer` and `attitude_observer` in 1/s, `rate_lead` in s, `reference_feedforward` in rad/s,
//! `reference_shaping` in 1/s or `false`, `back_emf_identification` and `drag_identification` in s or `false`, `yaw_desaturation` a share in (0, 1) or `false`). The result is validated by `Config::try_new`; a refused value is
//! reported with the file, line and field.

use crate::fileerr::FileError;
use bctt_core::{
    design, Config, DesignError, DesignReport, DesignSpec, Extraction, Gains, NominalModel,
    Options, PdGains, Priority, YawYield,
};

/// The yaw-yield timing a gains file gets with `yaw_yield = true`.
pub const DEFAULT_YAW_YIELD: YawYield = YawYield {
    after_s: 0.5,
    retry_s: 4.0,
    capture_rad: 0.2,
    lost_rad: 0.5,
    rate_lost: f32::MAX,
    drift_lost: f32::MAX,
    with_thrust: false,
    thrust_hold_s: 0.0,
    reacquire_rate: 0.0,
    from_start: false,
};
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

/// The preset flown when `--gains` is not given.
pub const DEFAULT_GAINS: &str = "robust-id";

/// Gains, options and the name they go by.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedGains {
    /// Preset name or file path.
    pub name: String,
    /// Gains.
    pub gains: Gains,
    /// Options.
    pub options: Options,
    /// What the design procedure built the gains from, when they were designed.
    pub design: Option<DesignReport>,
}

/// The preset names, as a message lists them.
const PRESETS: &str = "`paper`, `baseline`, `yaw-last`, `tuned`, `robust`, `robust-id`";

/// A preset for `model`: `tuned`, `robust` and `robust-id` are designed for it by
/// [`bctt_core::design()`] with [`DesignSpec::tuned`], [`DesignSpec::robust`] and
/// [`DesignSpec::robust_id`], the others are fixed gain sets.
fn preset(
    name: &str,
    model: &NominalModel,
    estimated: bool,
) -> Option<Result<Preset, DesignError>> {
    match name {
        "paper" => Some(Ok((Gains::paper(), Options::paper(), None))),
        "baseline" => Some(Ok((Gains::baseline(), Options::baseline(), None))),
        "yaw-last" => Some(Ok((Gains::yaw_last(), Options::yaw_last(), None))),
        _ => designed_spec(name).map(|spec| {
            design(model, &fed(spec, estimated)).map(|d| (d.gains, d.options, Some(d.report)))
        }),
    }
}

/// The spec of a designed preset: `tuned`, `robust` or `robust-id`.
fn designed_spec(name: &str) -> Option<DesignSpec> {
    match name {
        "tuned" => Some(DesignSpec::tuned()),
        "robust" => Some(DesignSpec::robust()),
        "robust-id" => Some(DesignSpec::robust_id()),
        _ => None,
    }
}

type Preset = (Gains, Options, Option<DesignReport>);

/// A design spec for a controller fed the truth, or an estimate ([`DesignSpec::for_estimate`]).
fn fed(spec: DesignSpec, estimated: bool) -> DesignSpec {
    if estimated {
        spec.for_estimate()
    } else {
        spec
    }
}

/// PD gains by preset: `flying` (the default, flies behind the open-loop ESC) or `paper`.
pub fn pd_preset(name: &str) -> Result<PdGains, FileError> {
    match name {
        "flying" => Ok(PdGains::flying()),
        "paper" => Ok(PdGains::paper()),
        _ => Err(FileError {
            path: "<command line>".into(),
            line: None,
            field: Some("--pd-gains".into()),
            message: format!("unknown PD gains `{name}` (expected `flying` or `paper`)"),
        }),
    }
}

/// A preset name or a TOML file; `model` is used to validate the result.
pub fn resolve(spec: &str, model: &NominalModel) -> Result<NamedGains, FileError> {
    resolve_for(spec, model, false)
}

/// [`resolve`] for a controller fed a state estimate (`estimated`) or the truth: designed gains
/// (`tuned`, a `[design]` table) are designed for it; fixed gain sets do not change.
pub fn resolve_for(
    spec: &str,
    model: &NominalModel,
    estimated: bool,
) -> Result<NamedGains, FileError> {
    if let Some(p) = preset(spec, model, estimated) {
        let (gains, options, design) = p.map_err(|e| FileError {
            path: "<command line>".into(),
            line: None,
            field: Some("--gains".into()),
            message: format!("cannot design `{spec}` for these parameters: {e}"),
        })?;
        return Ok(NamedGains {
            name: spec.to_owned(),
            gains,
            options,
            design,
        });
    }
    let (path, src) = crate::fileerr::read_toml_spec("--gains", spec, PRESETS)?;
    let (gains, options, design) = parse_full(&path, &src, model, estimated)?;
    Ok(NamedGains {
        name: spec.to_owned(),
        gains,
        options,
        design,
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OptionsFile {
    priority: Option<Spanned<String>>,
    thrust_reserve: Option<f32>,
    extraction: Option<Spanned<String>>,
    max_tilt: Option<f32>,
    speed_guard: Option<bool>,
    dead_zone_inverse: Option<bool>,
    yaw_from_measurement: Option<bool>,
    anti_windup: Option<bool>,
    /// A multiple of g, or `false`.
    vertical_priority: Option<toml::Value>,
    max_yaw_rate: Option<f32>,
    yaw_reference_direct: Option<bool>,
    yaw_robust: Option<bool>,
    prop_observer: Option<f32>,
    force_observer: Option<f32>,
    rate_lead: Option<f32>,
    attitude_observer: Option<f32>,
    reference_feedforward: Option<f32>,
    /// Poles of the setpoint shaper, 1/s, or `false`.
    reference_shaping: Option<toml::Value>,
    back_emf_identification: Option<toml::Value>,
    drag_identification: Option<toml::Value>,
    /// The share of the yaw torque level given up at a motor's top voltage, or `false`.
    yaw_desaturation: Option<toml::Value>,
    /// A table of `YawYield` fields, `true` for the defaults, or `false` to track yaw always.
    yaw_yield: Option<YieldFile>,
}

/// `[design]`: [`DesignSpec`] fields over the spec of the file's base (`tuned`, `robust` or
/// `robust-id`); the yaw supervisor and the identifications are set in `[options]`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignFile {
    thrust_reserve: Option<f32>,
    vertical_priority: Option<f32>,
    motor_headroom: Option<f32>,
    propeller_ratio: Option<f32>,
    rate_error: Option<[f32; 2]>,
    angle_ratio: Option<[f32; 2]>,
    angle_integral: Option<f32>,
    attitude_filter_ratio: Option<f32>,
    position_ratio: Option<f32>,
    velocity_ratio: Option<f32>,
    velocity_filter_ratio: Option<f32>,
    vertical_ratio: Option<f32>,
    position_integral: Option<[f32; 2]>,
    position_adaptation: Option<f32>,
    inner_integral: Option<[f32; 2]>,
    inner_filter_s: Option<f32>,
    estimated_inner_filter_s: Option<f32>,
}

impl DesignFile {
    fn spec(&self, base: DesignSpec) -> DesignSpec {
        let mut s = base;
        macro_rules! take {
            ($($f:ident),*) => { $(if let Some(v) = self.$f { s.$f = v; })* };
        }
        take!(
            thrust_reserve,
            vertical_priority,
            motor_headroom,
            propeller_ratio,
            rate_error,
            angle_ratio,
            angle_integral,
            attitude_filter_ratio,
            position_ratio,
            velocity_ratio,
            velocity_filter_ratio,
            vertical_ratio,
            position_integral,
            position_adaptation,
            inner_integral,
            inner_filter_s,
            estimated_inner_filter_s
        );
        s
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum YieldFile {
    Off(bool),
    On(YieldTable),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct YieldTable {
    after_s: Option<f32>,
    retry_s: Option<f32>,
    capture_rad: Option<f32>,
    lost_rad: Option<f32>,
    rate_lost: Option<f32>,
    drift_lost: Option<f32>,
    with_thrust: Option<bool>,
    thrust_hold_s: Option<f32>,
    reacquire_rate: Option<f32>,
    from_start: Option<bool>,
}

macro_rules! gains_file {
    ($($field:ident : $ty:ty),* $(,)?) => {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            base: Option<Spanned<String>>,
            design: Option<DesignFile>,
            options: Option<OptionsFile>,
            $($field: Option<$ty>,)*
        }

        fn apply(file: &File, g: &mut Gains) {
            $(if let Some(v) = file.$field { g.$field = v; })*
        }
    };
}

gains_file! {
    p11: [f32; 3], p12: [f32; 3], p2: [f32; 3], p3: [f32; 3], p4: [f32; 4], p5: [f32; 4],
    k11: [f32; 3], k12: [f32; 3], k2: [f32; 3], k4: [f32; 4], k5: [f32; 4], beta: [f32; 4],
    gamma_l: [f32; 5], gamma_rho: [f32; 3], kappa_l: [f32; 5], kappa_rho: [f32; 3],
    tanh_width: f32, filter_tc: [f32; 5],
}

/// Parse a gains file's text.
pub fn parse(path: &Path, src: &str, model: &NominalModel) -> Result<(Gains, Options), FileError> {
    parse_full(path, src, model, false).map(|(g, o, _)| (g, o))
}

fn parse_full(
    path: &Path,
    src: &str,
    model: &NominalModel,
    estimated: bool,
) -> Result<Preset, FileError> {
    let file: File = toml::from_str(src).map_err(|e| FileError::from_toml(path, src, &e))?;
    // A file without `base` starts from the default preset, like the command line.
    let base = file
        .base
        .as_ref()
        .map_or(DEFAULT_GAINS, |b| b.get_ref().as_str());
    let base_error = |message: String| {
        let at = file.base.as_ref().map(|b| b.span().start);
        FileError::at(path, src, at, Some("base"), message)
    };
    let cannot = |e: DesignError| format!("cannot design gains for these parameters: {e}");
    let (mut gains, mut options, report) = if let Some(d) = &file.design {
        let Some(over) = designed_spec(base) else {
            return Err(base_error(format!(
                "a [design] table designs the gains; it cannot start from `{base}` (use `robust-id`, `robust` or `tuned`, or leave `base` out)"
            )));
        };
        let out = design(model, &fed(d.spec(over), estimated)).map_err(|e| {
            FileError::at(path, src, src.find("[design]"), Some("design"), cannot(e))
        })?;
        (out.gains, out.options, Some(out.report))
    } else {
        preset(base, model, estimated)
            .ok_or_else(|| base_error(format!("unknown base `{base}` (expected {PRESETS})")))?
            .map_err(|e| base_error(cannot(e)))?
    };
    apply(&file, &mut gains);
    if let Some(o) = &file.options {
        if let Some(p) = &o.priority {
            options.priority = match p.get_ref().as_str() {
                "yaw-first" => Priority::YawFirst,
                "roll-pitch-first" => Priority::RollPitchFirst,
                other => {
                    return Err(FileError::at(
                        path,
                        src,
                        Some(p.span().start),
                        Some("priority"),
                        format!(
                        "unknown priority `{other}` (expected `yaw-first` or `roll-pitch-first`)"
                    ),
                    ))
                }
            };
        }
        if let Some(e) = &o.extraction {
            options.extraction = match e.get_ref().as_str() {
                "nonsingular" => Extraction::Nonsingular,
                "paper74" => Extraction::Paper74,
                other => {
                    return Err(FileError::at(
                        path,
                        src,
                        Some(e.span().start),
                        Some("extraction"),
                        format!(
                            "unknown extraction `{other}` (expected `nonsingular` or `paper74`)"
                        ),
                    ))
                }
            };
        }
        if let Some(r) = o.thrust_reserve {
            options.thrust_reserve = r;
        }
        if let Some(t) = o.max_tilt {
            options.max_tilt = t;
        }
        if let Some(g) = o.speed_guard {
            options.speed_guard = g;
        }
        if let Some(g) = o.dead_zone_inverse {
            options.dead_zone_inverse = g;
        }
        if let Some(g) = o.yaw_from_measurement {
            options.yaw_from_measurement = g;
        }
        if let Some(g) = o.anti_windup {
            options.anti_windup = g;
        }
        if let Some(r) = o.max_yaw_rate {
            options.max_yaw_rate = Some(r);
        }
        if let Some(d) = o.yaw_reference_direct {
            options.yaw_reference_direct = d;
        }
        if let Some(d) = o.yaw_robust {
            options.yaw_robust = d;
        }
        if let Some(l) = o.prop_observer {
            options.prop_observer = Some(l);
        }
        if let Some(t) = o.rate_lead {
            options.rate_lead = Some(t);
        }
        if let Some(l) = o.force_observer {
            options.force_observer = Some(l);
        }
        if let Some(l) = o.attitude_observer {
            options.attitude_observer = Some(l);
        }
        if let Some(f) = o.reference_feedforward {
            options.reference_feedforward = Some(f);
        }

        if let Some(v) = &o.vertical_priority {
            options.vertical_priority = number_or_off(path, src, "vertical_priority", v)?;
        }
        if let Some(v) = &o.reference_shaping {
            options.reference_shaping = number_or_off(path, src, "reference_shaping", v)?;
        }
        if let Some(v) = &o.back_emf_identification {
            options.back_emf_identification =
                number_or_off(path, src, "back_emf_identification", v)?;
        }
        if let Some(v) = &o.drag_identification {
            options.drag_identification = number_or_off(path, src, "drag_identification", v)?;
        }
        if let Some(v) = &o.yaw_desaturation {
            options.yaw_desaturation = number_or_off(path, src, "yaw_desaturation", v)?;
        }
        match &o.yaw_yield {
            Some(YieldFile::Off(false)) => options.yaw_yield = None,
            Some(YieldFile::Off(true)) => {
                options.yaw_yield = Some(options.yaw_yield.unwrap_or(DEFAULT_YAW_YIELD));
            }
            Some(YieldFile::On(t)) => {
                let d = options.yaw_yield.unwrap_or(DEFAULT_YAW_YIELD);
                options.yaw_yield = Some(YawYield {
                    after_s: t.after_s.unwrap_or(d.after_s),
                    retry_s: t.retry_s.unwrap_or(d.retry_s),
                    capture_rad: t.capture_rad.unwrap_or(d.capture_rad),
                    lost_rad: t.lost_rad.unwrap_or(d.lost_rad),
                    rate_lost: t.rate_lost.unwrap_or(d.rate_lost),
                    drift_lost: t.drift_lost.unwrap_or(d.drift_lost),
                    with_thrust: t.with_thrust.unwrap_or(d.with_thrust),
                    thrust_hold_s: t.thrust_hold_s.unwrap_or(d.thrust_hold_s),
                    reacquire_rate: t.reacquire_rate.unwrap_or(d.reacquire_rate),
                    from_start: t.from_start.unwrap_or(d.from_start),
                });
            }
            None => {}
        }
    }
    // Validate with the controller's own rules, then point at the offending key.
    Config::try_new(*model, gains, options, 1e-3).map_err(|e| {
        let key = e.field.rsplit('.').next().unwrap_or(e.field);
        let offset = find_key(src, key);
        FileError::at(path, src, offset, Some(key), e.to_string())
    })?;
    Ok((gains, options, report))
}

/// An option that is a number or `false` (off): `Some(x)` or `None`, or an error at `key`.
fn number_or_off(
    path: &Path,
    src: &str,
    key: &'static str,
    v: &toml::Value,
) -> Result<Option<f32>, FileError> {
    match v {
        toml::Value::Boolean(false) => Ok(None),
        toml::Value::Float(k) => Ok(Some(*k as f32)),
        toml::Value::Integer(k) => Ok(Some(*k as f32)),
        other => Err(FileError::at(
            path,
            src,
            find_key(src, key),
            Some(key),
            format!("expected a number or false, found {other}"),
        )),
    }
}

/// Byte offset of `key = ..` at the start of a line, if present.
fn find_key(src: &str, key: &str) -> Option<usize> {
    let mut off = 0;
    for line in src.split_inclusive('\n') {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix(key) {
            if rest.trim_start().starts_with('=') {
                return Some(off + (line.len() - t.len()));
            }
        }
        off += line.len();
    }
    None
}
