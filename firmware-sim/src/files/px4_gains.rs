//! The peer's parameters as PX4 users hold them (`--px4-gains`): PX4's defaults, the set tuned
//! for this vehicle, a QGroundControl parameter file (`.params`: tab-separated
//! `vehicle component NAME value type` lines, `#` comments) or a TOML table of the same names
//! (`MPC_XY_P = 0.95`). Either file starts from PX4's defaults and changes what it names.

use crate::fileerr::FileError;
use bctt_core::{px4::params::ParamError, NominalModel, Px4Params};
use std::path::Path;

/// The parameters and the name reports give them.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedPx4 {
    /// `default`, `tuned` or the file's path.
    pub name: String,
    /// The parameters.
    pub params: Px4Params,
}

/// PX4's defaults. `MPC_THR_HOVER` is left to the vehicle (what PX4's hover thrust estimator
/// finds). They do not hold this vehicle's attitude (its rotors are slow: `docs/PX4_TUNING.md`).
pub const DEFAULT: &str = "default";

/// What flies when no set is named: the set tuned for this vehicle.
pub const TUNED_NAME: &str = "tuned";

/// The set tuned for this vehicle by `firmware-sim px4-tune` ([`crate::studies::px4_tune`],
/// `docs/PX4_TUNING.md`): `THR_MDL_FAC` from a static thrust test of `model`, and the rate and
/// attitude gains [`TUNED`] chose on attitude steps; the rest PX4's defaults. A test checks that
/// the procedure still chooses these.
pub fn tuned(model: &NominalModel) -> Px4Params {
    use crate::studies::px4_tune::{apply, Stage};
    let mut p = Px4Params::px4_default();
    p.thr_mdl_fac = bctt_core::px4::fit_thrust_model(model);
    let p = apply(&p, Stage::Roll, &TUNED[0], 1.0);
    let p = apply(&p, Stage::Yaw, &TUNED[1], 1.0);
    apply(&p, Stage::Position, &TUNED[2], 1.0)
}

/// What `px4-tune` chose on the consistent vehicle: roll and pitch, yaw, the velocity loop.
pub const TUNED: [crate::studies::px4_tune::Candidate; 3] = [
    crate::studies::px4_tune::Candidate {
        inner_p: 0.4,
        d_over_p: 0.1,
        outer_p: 3.0,
    },
    crate::studies::px4_tune::Candidate {
        inner_p: 1.0,
        d_over_p: 0.05,
        outer_p: 1.5,
    },
    crate::studies::px4_tune::Candidate {
        inner_p: 4.0,
        d_over_p: 0.1,
        outer_p: 1.2,
    },
];

/// A preset name or a file (`.params` or `.toml`), on the nominal `model`.
pub fn resolve(spec: Option<&str>, model: &NominalModel) -> Result<NamedPx4, FileError> {
    let spec = spec.unwrap_or(TUNED_NAME);
    let named = |params| NamedPx4 {
        name: spec.to_owned(),
        params,
    };
    match spec {
        DEFAULT => return Ok(named(Px4Params::px4_default())),
        TUNED_NAME => return Ok(named(tuned(model))),
        _ => {}
    }
    let path = Path::new(spec);
    let text = std::fs::read_to_string(path).map_err(|e| FileError {
        path: "<command line>".into(),
        line: None,
        field: Some("--px4-gains".into()),
        message: format!("`{spec}` is neither `default` nor `tuned` nor a readable file: {e}"),
    })?;
    let params = if spec.ends_with(".toml") {
        from_toml(path, &text)?
    } else {
        from_qgc(path, &text)?
    };
    Ok(named(params))
}

fn set(
    p: &mut Px4Params,
    path: &Path,
    line: usize,
    name: &str,
    value: f32,
) -> Result<(), FileError> {
    p.set(name, value).map_err(|e| FileError {
        path: path.to_path_buf(),
        line: Some(line),
        field: Some(name.to_owned()),
        message: match e {
            ParamError::Unknown => format!(
                "not a parameter of the PX4 cascade (it reads {})",
                Px4Params::names().collect::<Vec<_>>().join(", ")
            ),
            e => format!("{value}: {e}"),
        },
    })
}

/// A QGroundControl parameter file: `vehicle component NAME value type` per line, separated
/// by tabs (or spaces), `#` comments and blank lines skipped.
pub fn from_qgc(path: &Path, text: &str) -> Result<Px4Params, FileError> {
    let mut p = Px4Params::px4_default();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = l.split_whitespace().collect();
        let malformed = |field: Option<&str>, message: String| FileError {
            path: path.to_path_buf(),
            line: Some(line),
            field: field.map(str::to_owned),
            message,
        };
        if fields.len() != 5 {
            return Err(malformed(
                fields.get(2).copied(),
                format!(
                    "expected `vehicle component NAME value type` (5 fields), found {}",
                    fields.len()
                ),
            ));
        }
        let name = fields[2];
        for (what, v) in [
            ("vehicle id", fields[0]),
            ("component id", fields[1]),
            ("type", fields[4]),
        ] {
            if v.parse::<u32>().is_err() {
                return Err(malformed(
                    Some(name),
                    format!("the {what} `{v}` is not a number"),
                ));
            }
        }
        let value: f32 = fields[3].parse().map_err(|_| {
            malformed(
                Some(name),
                format!("the value `{}` is not a number", fields[3]),
            )
        })?;
        set(&mut p, path, line, name, value)?;
    }
    Ok(p)
}

/// A TOML table of PX4's names: `MPC_XY_P = 0.95`.
pub fn from_toml(path: &Path, text: &str) -> Result<Px4Params, FileError> {
    let table: toml::Table =
        toml::from_str(text).map_err(|e| FileError::from_toml(path, text, &e))?;
    let mut p = Px4Params::px4_default();
    for (name, v) in &table {
        let line = text
            .lines()
            .position(|l| l.trim_start().starts_with(name.as_str()))
            .map_or(1, |i| i + 1);
        let value = match v {
            toml::Value::Float(f) => *f as f32,
            toml::Value::Integer(i) => *i as f32,
            other => {
                return Err(FileError {
                    path: path.to_path_buf(),
                    line: Some(line),
                    field: Some(name.clone()),
                    message: format!("expected a number, found {}", other.type_str()),
                })
            }
        };
        set(&mut p, path, line, name, value)?;
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every tuned value is within PX4's range (a QGroundControl file of it loads), and the
    /// procedure, run again, chooses the same set.
    #[test]
    fn the_tuned_set_is_in_range_and_reproduced() {
        let model = NominalModel::consistent();
        let t = tuned(&model);
        let mut p = Px4Params::px4_default();
        for n in Px4Params::names() {
            if let Some(v) = t.get(n) {
                p.set(n, v).unwrap_or_else(|e| panic!("{n} = {v}: {e}"));
            }
        }
        assert_eq!(p, t);
        let (found, _) = crate::studies::px4_tune::tune(&model).expect("an acceptable set");
        assert_eq!(found, t);
        // What the board flashes for this vehicle is the same set.
        assert_eq!(Px4Params::tuned_consistent(), t);
    }

    /// A QGroundControl file sets what it names and keeps the rest; its errors name the line
    /// and the parameter.
    #[test]
    fn qgc_files_are_read_by_name() {
        let path = Path::new("x.params");
        let text = "# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n1\t1\tMPC_XY_P\t1.2\t9\n1\t1\tMC_ROLL_P\t5\t9\n";
        let p = from_qgc(path, text).unwrap();
        assert_eq!(p.mpc_xy_p, 1.2);
        assert_eq!(p.mc_roll_p, 5.0);
        assert_eq!(p.mpc_z_p, Px4Params::px4_default().mpc_z_p);
        let e = from_qgc(path, "1\t1\tMPC_XY_PP\t1.2\t9\n").unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(1), Some("MPC_XY_PP")));
        let e = from_qgc(path, "\n1\t1\tMPC_XY_P\tfast\t9\n").unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(2), Some("MPC_XY_P")));
        let e = from_qgc(path, "1\t1\tMPC_XY_P\t9.0\t9\n").unwrap_err();
        assert!(e.message.contains("[0, 2]"), "{e}");
        let e = from_qgc(path, "1 1 MPC_XY_P\n").unwrap_err();
        assert_eq!(e.line, Some(1));
    }

    /// The TOML form reads the same names.
    #[test]
    fn toml_tables_are_read_by_name() {
        let path = Path::new("x.toml");
        let p = from_toml(path, "MPC_XY_P = 1.1\nMC_YAW_WEIGHT = 1\n").unwrap();
        assert_eq!((p.mpc_xy_p, p.mc_yaw_weight), (1.1, 1.0));
        let e = from_toml(path, "MPC_XY_P = 1.1\nMPC_Z_PP = 1\n").unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(2), Some("MPC_Z_PP")));
        let e = from_toml(path, "MPC_XY_P = \"x\"\n").unwrap_err();
        assert_eq!(e.field.as_deref(), Some("MPC_XY_P"));
    }
}
