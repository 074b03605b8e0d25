//! Plant parameter sets by name or from a TOML file.
//!
//! A file lists every field of Table I under its Table I name (`g, m, b, l, c, n, k, r, Cm,
//! Ce, Jm, Jr, Ra, Ir, Dx, Dy, Dz, Jx, Jy, Jz, eta`), the rated speeds `w_max, we_max`
//! (rad/s), the ESC voltages `u5_dead, u5_max` (V) and `g5_includes_inertia`; and, optional in
//! every file, the air model's rotor drag `k_d` (N per rad/s per m/s) and frame drag `c_Dx,
//! c_Dy, c_Dz` (N/(m/s)^2), RotorPy's names, which may be zero. With
//! `base = "consistent"` (or `"paper-literal"`) the fields it omits come from that set;
//! without it every field is required. Unknown, mistyped, non-finite and non-positive values
//! are refused with the file, the line and the field.

use crate::fileerr::FileError;
use plant::Params;
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

/// A parameter set and the name it goes by in reports.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedParams {
    /// `consistent`, `paper-literal` or the file path.
    pub name: String,
    /// The values.
    pub params: Params,
}

/// `consistent`, `paper-literal`, or a path to a TOML file.
pub fn resolve(spec: &str) -> Result<NamedParams, FileError> {
    if let Some(p) = preset(spec) {
        return Ok(NamedParams {
            name: spec.to_owned(),
            params: p,
        });
    }
    let (path, src) =
        crate::fileerr::read_toml_spec("--params", spec, "`consistent`, `paper-literal`")?;
    Ok(NamedParams {
        name: spec.to_owned(),
        params: parse(&path, &src)?,
    })
}

fn preset(name: &str) -> Option<Params> {
    match name {
        "consistent" => Some(Params::consistent()),
        "paper-literal" | "paper_literal" => Some(Params::paper_literal()),
        _ => None,
    }
}

macro_rules! params_file {
    ($($name:ident => $field:ident),* $(,)?) => {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(non_snake_case)]
        struct File {
            base: Option<Spanned<String>>,
            g5_includes_inertia: Option<Spanned<bool>>,
            k_d: Option<Spanned<f64>>,
            c_Dx: Option<Spanned<f64>>,
            c_Dy: Option<Spanned<f64>>,
            c_Dz: Option<Spanned<f64>>,
            $($name: Option<Spanned<f64>>,)*
        }

        /// Parse a parameter file's text; `path` is used in messages.
        pub fn parse(path: &Path, src: &str) -> Result<Params, FileError> {
            let file: File = toml::from_str(src).map_err(|e| FileError::from_toml(path, src, &e))?;
            let mut p = match &file.base {
                Some(b) => preset(b.get_ref()).ok_or_else(|| {
                    FileError::at(path, src, Some(b.span().start), Some("base"),
                        format!("unknown base `{}` (expected `consistent` or `paper-literal`)", b.get_ref()))
                })?,
                None => Params::consistent(),
            };
            let has_base = file.base.is_some();
            $(
                match &file.$name {
                    Some(v) => {
                        let x = *v.get_ref();
                        check_value(path, src, stringify!($name), v.span().start, x)?;
                        p.$field = x;
                    }
                    None if !has_base => {
                        return Err(FileError::at(path, src, None, Some(stringify!($name)),
                            "missing field (give every field, or `base = \"consistent\"`)"));
                    }
                    None => {}
                }
            )*
            match &file.g5_includes_inertia {
                Some(v) => p.g5_includes_inertia = *v.get_ref(),
                None if !has_base => {
                    return Err(FileError::at(path, src, None, Some("g5_includes_inertia"),
                        "missing field (give every field, or `base = \"consistent\"`)"));
                }
                None => {}
            }
            // The air model's figures are optional in every file: [`plant::ROTOR_DRAG`] and
            // [`plant::BODY_DRAG`] unless given, zero allowed.
            let air = [
                ("k_d", &file.k_d),
                ("c_Dx", &file.c_Dx),
                ("c_Dy", &file.c_Dy),
                ("c_Dz", &file.c_Dz),
            ];
            for (i, (name, v)) in air.into_iter().enumerate() {
                if let Some(v) = v {
                    let x = *v.get_ref();
                    check_value(path, src, name, v.span().start, x)?;
                    match i {
                        0 => p.rotor_drag = x,
                        k => p.body_drag[k - 1] = x,
                    }
                }
            }
            if p.u5_dead >= p.u5_max {
                let off = file.u5_dead.as_ref().map(|s| s.span().start);
                return Err(FileError::at(path, src, off, Some("u5_dead"),
                    format!("dead zone {} V must be below u5_max {} V", p.u5_dead, p.u5_max)));
            }
            Ok(p)
        }
    };
}

params_file! {
    g => g, m => m, b => b, l => l, c => c, n => n, k => k, r => r,
    Cm => cm, Ce => ce, Jm => jm, Jr => jr, Ra => ra, Ir => ir,
    Dx => dx, Dy => dy, Dz => dz, Jx => jx, Jy => jy, Jz => jz, eta => eta,
    w_max => w_max, we_max => we_max, u5_dead => u5_dead, u5_max => u5_max,
}

fn check_value(path: &Path, src: &str, name: &str, offset: usize, x: f64) -> Result<(), FileError> {
    let may_be_zero = matches!(name, "u5_dead" | "k_d" | "c_Dx" | "c_Dy" | "c_Dz");
    let msg = if !x.is_finite() {
        format!("{x} is not finite")
    } else if may_be_zero && x < 0.0 {
        format!("{x} is negative")
    } else if !may_be_zero && x <= 0.0 {
        format!("{x} is not positive")
    } else {
        return Ok(());
    };
    Err(FileError::at(path, src, Some(offset), Some(name), msg))
}

/// The `params --json` object: every parameter under its Table I name, the limits derived
/// from the physics, and the feasibility verdict with its reasons.
pub fn to_json(np: &NamedParams) -> serde_json::Value {
    let p = &np.params;
    let d = p.derived();
    let f = p.feasibility([1.0; 5]);
    let mut v = serde_json::json!({
        "params_name": np.name,
        "g": p.g, "m": p.m, "b": p.b, "l": p.l, "c": p.c, "n": p.n, "k": p.k, "r": p.r,
        "Cm": p.cm, "Ce": p.ce, "Jm": p.jm, "Jr": p.jr, "Ra": p.ra, "Ir": p.ir,
        "Dx": p.dx, "Dy": p.dy, "Dz": p.dz, "Jx": p.jx, "Jy": p.jy, "Jz": p.jz, "eta": p.eta,
        "w_max": p.w_max, "we_max": p.we_max, "u5_dead": p.u5_dead, "u5_max": p.u5_max,
        "g5_includes_inertia": p.g5_includes_inertia,
        "g5": p.g5(),
        "weight": d.weight,
        "we_at_full_voltage": d.we_at_full_voltage,
        "w_at_full_voltage": d.w_at_full_voltage,
        "voltage_at_we_max": d.voltage_at_we_max,
        "thrust_max": d.thrust_max,
        "thrust_to_weight": d.thrust_to_weight,
        "hover_w": d.hover_w,
        "hover_we": d.hover_we,
        "hover_voltage": d.hover_voltage,
        "hover_nominal_voltage": d.hover_nominal_voltage,
        "wind_hold_max": d.wind_hold_max,
        "feasible": f.is_feasible(),
        "reasons": f.reasons().map(|r| r.to_string()).collect::<Vec<_>>(),
    });
    // The air model's figures, under RotorPy's names.
    for (k, x) in [
        ("k_d", p.rotor_drag),
        ("c_Dx", p.body_drag[0]),
        ("c_Dy", p.body_drag[1]),
        ("c_Dz", p.body_drag[2]),
    ] {
        v[k] = serde_json::json!(x);
    }
    v
}

/// The `params` table for people.
pub fn to_table(np: &NamedParams) -> String {
    use std::fmt::Write;
    let p = &np.params;
    let d = p.derived();
    let f = p.feasibility([1.0; 5]);
    let mut s = String::new();
    let _ = writeln!(s, "parameter set: {}", np.name);
    let rows: [(&str, f64, &str); 29] = [
        ("g", p.g, "m/s^2"),
        ("m", p.m, "kg"),
        ("b", p.b, "N s^2"),
        ("l", p.l, "m"),
        ("c", p.c, "N m s"),
        ("n", p.n, "N m s^2"),
        ("k", p.k, "N m s^2"),
        ("r", p.r, "-"),
        ("Cm", p.cm, "N m/A"),
        ("Ce", p.ce, "V s"),
        ("Jm", p.jm, "kg m^2"),
        ("Jr", p.jr, "kg m^2"),
        ("Ra", p.ra, "ohm"),
        ("Ir", p.ir, "kg m^2"),
        ("Dx", p.dx, "N/(m/s)^2"),
        ("Dy", p.dy, "N/(m/s)^2"),
        ("Dz", p.dz, "N/(m/s)^2"),
        ("Jx", p.jx, "kg m^2"),
        ("Jy", p.jy, "kg m^2"),
        ("Jz", p.jz, "kg m^2"),
        ("eta", p.eta, "-"),
        ("w_max", p.w_max, "rad/s"),
        ("we_max", p.we_max, "rad/s"),
        ("u5_dead", p.u5_dead, "V"),
        ("u5_max", p.u5_max, "V"),
        ("k_d", p.rotor_drag, "N/(rad/s m/s)"),
        ("c_Dx", p.body_drag[0], "N/(m/s)^2"),
        ("c_Dy", p.body_drag[1], "N/(m/s)^2"),
        ("c_Dz", p.body_drag[2], "N/(m/s)^2"),
    ];
    for (name, v, unit) in rows {
        let _ = writeln!(s, "  {name:<8} {v:>22}  {unit}");
    }
    let _ = writeln!(
        s,
        "  G5 {} ({:.4} rad/s^2/V)",
        if p.g5_includes_inertia {
            "= Cm/(Ra (Jr r^2 + Jm eta))"
        } else {
            "= Cm/Ra (as printed)"
        },
        p.g5()
    );
    let _ = writeln!(s, "derived from the physics:");
    let _ = writeln!(
        s,
        "  motor speed at full voltage      {:>10.3} rad/s",
        d.we_at_full_voltage
    );
    let _ = writeln!(
        s,
        "  propeller speed at full voltage  {:>10.3} rad/s",
        d.w_at_full_voltage
    );
    let _ = writeln!(
        s,
        "  voltage for 3000 rpm (applied)   {:>10.3} V",
        d.voltage_at_we_max
    );
    let _ = writeln!(
        s,
        "  max thrust 4 b w_max^2           {:>10.4} N",
        d.thrust_max
    );
    let _ = writeln!(s, "  weight m g                       {:>10.4} N", d.weight);
    let _ = writeln!(
        s,
        "  thrust/weight                    {:>10.4}",
        d.thrust_to_weight
    );
    let _ = writeln!(
        s,
        "  hover propeller / motor speed    {:>10.3} / {:.3} rad/s",
        d.hover_w, d.hover_we
    );
    let _ = writeln!(
        s,
        "  hover voltage applied / nominal  {:>10.3} / {:.3} V",
        d.hover_voltage, d.hover_nominal_voltage
    );
    let _ = writeln!(
        s,
        "  steadiest wind held (air model)  {:>10.2} m/s",
        d.wind_hold_max
    );
    if f.is_feasible() {
        let _ = writeln!(
            s,
            "feasible: yes (with every Section VI disturbance at full size)"
        );
    } else {
        let _ = writeln!(s, "feasible: NO");
        for r in f.reasons() {
            let _ = writeln!(s, "  - {r}");
        }
    }
    s
}
