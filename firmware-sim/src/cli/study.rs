//! The commands of many flights, or none: `margin`, `matrix`, `envelope`, `gains`, `batch`,
//! `scoreboard` and `px4-tune`.

use crate::cli::flags::{
    flag_error, flight_spec, BatchArgs, Cli, CliError, Command, ControllerKind, FlightArgs,
    MatrixArgs,
};
use crate::cli::fly::{check_plot_dir, figures_or_error, write_plots};
use crate::files::gains_file::{self};
use crate::files::params_file;
use crate::flight::spec::{nominal_from, FlightSpec, SimError};
use crate::show::plots::{self};
use clap::Parser;
use std::io::Write;
use std::path::{Path, PathBuf};

pub(crate) fn margin(gains: &str, json: bool, out: &mut dyn Write) -> Result<bool, CliError> {
    let args = FlightArgs {
        scenario: "paper".into(),
        gains: Some(gains.into()),
        pd_gains: "flying".into(),
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Bcttc)?;
    let v = crate::studies::margin::report(&spec).map_err(CliError::Sim)?;
    if json {
        let _ = writeln!(out, "{v}");
    } else {
        let _ = writeln!(
            out,
            "margins of `{gains}` on the 100 s paper flight (d1, d4, d5 full; d2 = d3 = s):"
        );
        for (name, what) in [
            (
                "survive",
                "completes, no violation, position error < 1 m after 20 s",
            ),
            (
                "track",
                "position error < 0.5 m and yaw error < 0.5 rad after 20 s",
            ),
            (
                "track_position",
                "position error < 0.5 m after 20 s, yaw aside, as the matrix counts",
            ),
        ] {
            let _ = writeln!(
                out,
                "  {name:<14} s = {:.4}  ({what})",
                v[name].as_f64().unwrap_or(0.0)
            );
            let iae = &v[format!("{name}_iae")];
            if iae.is_object() {
                let _ = writeln!(
                    out,
                    "                 IAE at that s: x {:.3}, y {:.3}, z {:.3} m s, psi {:.3} rad s",
                    iae["x"].as_f64().unwrap_or(0.0),
                    iae["y"].as_f64().unwrap_or(0.0),
                    iae["z"].as_f64().unwrap_or(0.0),
                    iae["psi"].as_f64().unwrap_or(0.0)
                );
            }
            let _ = writeln!(
                out,
                "                 scales flown [s, passed]: {}",
                v[format!("{name}_flown")]
            );
        }
    }
    Ok(true)
}

pub(crate) fn matrix(a: &MatrixArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    let f = &a.flight;
    for (set, flag) in [
        (f.no_disturbances, "--no-disturbances"),
        (f.dist_scale.is_some(), "--dist-scale"),
        (f.report.is_some(), "--report"),
        (f.plots.is_some(), "--plots"),
    ] {
        if set {
            return Err(flag_error(
                flag,
                "not for `matrix`, which sets the disturbances and draws no figure".into(),
            ));
        }
    }
    if a.runs == 0 {
        return Err(flag_error(
            "--runs",
            "at least one flight per subset".into(),
        ));
    }
    let mut spec = flight_spec(f, f.controller)?;
    spec.nominal = nominal_from(&spec.params);
    let total = a.runs * u64::from(crate::studies::matrix::SUBSETS);
    let bar = crate::studies::batch::flights_bar("matrix", total);
    let m = crate::studies::matrix::matrix(&spec, a.runs, a.seed, spec.mismatch, &|d| {
        bar.set_position(d)
    });
    bar.finish_and_clear();
    if f.json {
        let _ = writeln!(out, "{}", serde_json::to_value(&m).unwrap_or_default());
    } else {
        let _ = write!(out, "{}", crate::studies::matrix::table(&m));
    }
    Ok(m.panics_or_refused == 0 && m.completed_fraction == 1.0)
}

/// What `envelope` flies: the controller and its gains.
pub struct EnvelopeArgs<'a> {
    /// BCTTC gains.
    pub gains: &'a str,
    /// Which controller.
    pub controller: ControllerKind,
    /// PX4 parameters.
    pub px4_gains: Option<&'a str>,
}

pub(crate) fn envelope(
    e: &EnvelopeArgs<'_>,
    plots: &Option<PathBuf>,
    json: bool,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    let args = FlightArgs {
        scenario: "hover".into(),
        gains: Some(e.gains.into()),
        pd_gains: "flying".into(),
        px4_gains: e.px4_gains.map(str::to_owned),
        ..FlightArgs::default()
    };
    check_plot_dir(plots)?;
    let base = flight_spec(&args, e.controller)?;
    let e = crate::studies::envelope::envelope(&base).map_err(CliError::Sim)?;
    if json {
        let _ = writeln!(out, "{}", serde_json::to_value(&e).unwrap_or_default());
    } else {
        let _ = write!(out, "{}", crate::studies::envelope::table(&e));
    }
    if let Some(dir) = plots {
        let figs = figures_or_error(plots::envelope_svg(&e).map(|f| vec![f]))?;
        write_plots(dir, || Ok(plots::write_figures(dir, &figs)?))?;
    }
    Ok(e.points.iter().all(|p| p.completed))
}

pub(crate) fn gains_report(
    gains: &str,
    params: &str,
    json: bool,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    let np = params_file::resolve(params).map_err(CliError::Input)?;
    let ng = gains_file::resolve(gains, &nominal_from(&np.params)).map_err(CliError::Input)?;
    let cert = bctt_core::theorem::certificate(&ng.gains);
    let g = &ng.gains;
    let o = &ng.options;
    if json {
        let conditions: Vec<_> = cert
            .conditions
            .iter()
            .map(|c| {
                serde_json::json!({"condition": c.text,
                    "alpha_max": if c.alpha_max.is_finite() { serde_json::json!(c.alpha_max) } else { serde_json::Value::Null },
                    "holds": c.alpha_max > 0.0})
            })
            .collect();
        let v = serde_json::json!({
            "gains_name": ng.name,
            "gains": {"p11": g.p11, "p12": g.p12, "p2": g.p2, "p3": g.p3, "p4": g.p4, "p5": g.p5,
                "k11": g.k11, "k12": g.k12, "k2": g.k2, "k4": g.k4, "k5": g.k5, "beta": g.beta,
                "gamma_l": g.gamma_l, "gamma_rho": g.gamma_rho, "kappa_l": g.kappa_l,
                "kappa_rho": g.kappa_rho, "tanh_width": g.tanh_width, "filter_tc": g.filter_tc},
            "options": format!("{o:?}"),
            "alpha": cert.alpha,
            "certificate_holds": cert.holds(),
            "limiting": cert.limiting().text,
            "conditions": conditions,
            "design": ng.design.map(|d| serde_json::json!({
                "motor_slew_rad_s2": d.motor_slew,
                "motor_range_rad_s": d.motor_range,
                "roll_pitch_authority_rad_s2": d.roll_pitch_authority,
                "yaw_authority_rad_s2": d.yaw_authority,
                "bandwidths_1_s": {"position": d.bandwidths[0], "attitude_filter": d.bandwidths[1],
                    "angle": d.bandwidths[2], "rate": d.bandwidths[3],
                    "propeller": d.bandwidths[4], "motor": d.bandwidths[5]},
            })),
        });
        let _ = writeln!(out, "{v}");
    } else {
        let _ = writeln!(out, "gains `{}`", ng.name);
        let _ = writeln!(
            out,
            "  P11 {:?}  P12 {:?}  K11 {:?}  K12 {:?}  epsilon1 {}",
            g.p11, g.p12, g.k11, g.k12, g.filter_tc[0]
        );
        let _ = writeln!(
            out,
            "  P2 {:?}  K2 {:?}  epsilon2 {}",
            g.p2, g.k2, g.filter_tc[1]
        );
        let _ = writeln!(out, "  P3 {:?}  epsilon3 {}", g.p3, g.filter_tc[2]);
        let _ = writeln!(
            out,
            "  P4 {:?}  K4 {:?}  epsilon4 {}",
            g.p4, g.k4, g.filter_tc[3]
        );
        let _ = writeln!(
            out,
            "  P5 {:?}  K5 {:?}  epsilon5 {}",
            g.p5, g.k5, g.filter_tc[4]
        );
        let _ = writeln!(
            out,
            "  beta {:?}  gamma_L {:?}  gamma_rho {:?}",
            g.beta, g.gamma_l, g.gamma_rho
        );
        let _ = writeln!(
            out,
            "  kappa_L {:?}  kappa_rho {:?}  epsilon (tanh) {}",
            g.kappa_l, g.kappa_rho, g.tanh_width
        );
        let _ = writeln!(out, "options {o:?}");
        if let Some(d) = &ng.design {
            let b = d.bandwidths;
            let _ = writeln!(
                out,
                "designed from: motor slew {:.0} rad/s^2 over {:.2} rad/s, torque authority roll/pitch {:.2} rad/s^2 (at the cap), yaw {:.2} rad/s^2 (at hover)",
                d.motor_slew, d.motor_range, d.roll_pitch_authority, d.yaw_authority
            );
            let _ = writeln!(
                out,
                "  bandwidths 1/s: position {:.3}, attitude filter {:.3}, angle {:.3}, rate {:.3}, propeller {:.3}, motor {:.3}",
                b[0], b[1], b[2], b[3], b[4], b[5]
            );
        }
        let _ = writeln!(
            out,
            "Theorem 1, the conditions below (129), each solved for alpha:"
        );
        for c in &cert.conditions {
            let bound = if c.alpha_max.is_finite() {
                format!("{:>10.4}", c.alpha_max)
            } else {
                "       any".into()
            };
            let _ = writeln!(
                out,
                "  {:<40} alpha <= {bound}  {}",
                c.text,
                if c.alpha_max > 0.0 { "ok" } else { "FAILS" }
            );
        }
        if cert.holds() {
            let _ = writeln!(
                out,
                "largest alpha {:.4} (limited by {})",
                cert.alpha,
                cert.limiting().text
            );
        } else {
            let _ = writeln!(out, "no alpha > 0: the certificate fails");
        }
        let _ = writeln!(out, "(a certificate is necessary, not sufficient: the paper's gains hold one and are unstable at hover)");
    }
    Ok(cert.holds())
}

pub(crate) fn batch(a: &BatchArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    if a.flight.report.is_some() || a.flight.plots.is_some() {
        let flag = if a.flight.report.is_some() {
            "--report"
        } else {
            "--plots"
        };
        return Err(flag_error(
            flag,
            "applies to `run` and `compare`, not to `batch`".into(),
        ));
    }
    if a.runs == 0 {
        return Err(flag_error("--runs", "at least one flight".into()));
    }
    // The base flight carries the faults; the mismatch is drawn per flight, not once, from the
    // plant's own parameters.
    let mut spec = flight_spec(&a.flight, a.flight.controller)?;
    spec.nominal = nominal_from(&spec.params);
    let names: Vec<String> = spec.fault_names.iter().map(|s| s.to_string()).collect();
    let mismatch = spec.mismatch;
    let v = crate::studies::batch::run_with_progress(&spec, a.runs, a.seed, &names, mismatch);
    if a.flight.json {
        let _ = writeln!(out, "{}", v.to_json());
    } else {
        let _ = write!(out, "{}", crate::studies::batch::table(&v));
    }
    Ok(v.clean())
}

pub(crate) fn scoreboard(
    controllers: &[ControllerKind],
    runs: u64,
    seed: u64,
    json: bool,
    markdown: Option<&Path>,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    let mut unique = controllers.to_vec();
    unique.dedup();
    if unique.is_empty() || unique.len() != controllers.len() {
        return Err(flag_error(
            "--controllers",
            "name each controller once".into(),
        ));
    }
    if runs == 0 {
        return Err(flag_error("--runs", "at least one flight".into()));
    }
    let file = markdown
        .map(|p| {
            crate::atomic::AtomicFile::create(p)
                .map_err(|e| flag_error("--markdown", format!("cannot write {}: {e}", p.display())))
        })
        .transpose()?;
    let names: Vec<&str> = controllers.iter().map(|c| c.name()).collect();
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "scoreboard [{bar:30}] {pos}/{len} studies x controllers {elapsed_precise} (eta {eta}): {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let b = crate::studies::scoreboard::board(
        &names,
        runs,
        seed,
        &scoreboard_flight,
        &mut |d, t, what| {
            bar.set_length(t);
            bar.set_position(d);
            bar.set_message(what.to_owned());
        },
    )
    .map_err(|e| CliError::Sim(SimError::Spec(e)))?;
    bar.finish_and_clear();
    if let (Some(mut f), Some(p)) = (file, markdown) {
        let text = crate::studies::scoreboard::markdown(&b, &names);
        f.write_all(text.as_bytes())
            .and_then(|()| f.commit())
            .map_err(|e| flag_error("--markdown", format!("cannot write {}: {e}", p.display())))?;
        eprintln!("wrote {}", p.display());
    }
    if json {
        let _ = writeln!(out, "{}", serde_json::to_value(&b).unwrap_or_default());
    } else {
        let _ = write!(out, "{}", crate::studies::scoreboard::table(&b, &names));
    }
    Ok(true)
}

/// What the command line `line` (without `firmware-sim`) flies, for the scoreboard: it parses
/// the line as the CLI does and builds its flights as the command would.
pub fn scoreboard_flight(line: &str) -> Result<crate::studies::scoreboard::Flight, String> {
    use crate::studies::scoreboard::Flight;
    let cli = Cli::try_parse_from(std::iter::once("firmware-sim").chain(line.split_whitespace()))
        .map_err(|e| e.to_string())?;
    let spec = |f: &FlightArgs| -> Result<FlightSpec, String> {
        flight_spec(f, f.controller).map_err(|e| e.to_string())
    };
    let plant_nominal = |mut s: FlightSpec| {
        s.nominal = nominal_from(&s.params);
        s
    };
    Ok(match cli.command {
        Command::Run(a) => Flight::Run(spec(&a.flight)?),
        Command::Batch(a) => Flight::Batch {
            spec: plant_nominal(spec(&a.flight)?),
            runs: a.runs,
            seed: a.seed,
        },
        Command::Matrix(a) => Flight::Matrix {
            spec: plant_nominal(spec(&a.flight)?),
            runs: a.runs,
            seed: a.seed,
        },
        Command::Envelope {
            gains,
            controller,
            px4_gains,
            ..
        } => {
            let args = FlightArgs {
                scenario: "hover".into(),
                gains: Some(gains),
                pd_gains: "flying".into(),
                px4_gains,
                ..FlightArgs::default()
            };
            Flight::Envelope(flight_spec(&args, controller).map_err(|e| e.to_string())?)
        }
        _ => return Err(format!("`{line}` is not a command the scoreboard flies")),
    })
}

pub(crate) fn px4_tune(
    file: Option<&Path>,
    json: bool,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    use crate::studies::px4_tune as t;
    let model = bctt_core::NominalModel::consistent();
    let Some((params, [roll, yaw, position])) = t::tune(&model) else {
        let _ = writeln!(out, "no candidate of the grid passed on some axis");
        return Ok(false);
    };
    let changed: Vec<(&str, f32)> = bctt_core::Px4Params::names()
        .filter_map(|n| {
            let v = params.get(n)?;
            (Some(v) != bctt_core::Px4Params::px4_default().get(n)).then_some((n, v))
        })
        .collect();
    if let Some(path) = file {
        let mut text = String::from(
            "# PX4 peer tuned for the consistent vehicle by `firmware-sim px4-tune`\n\
             # Vehicle-Id\tComponent-Id\tName\tValue\tType\n",
        );
        for (n, v) in &changed {
            text.push_str(&format!("1\t1\t{n}\t{v}\t9\n"));
        }
        std::fs::write(path, text).map_err(|e| {
            flag_error(
                "--params-file",
                format!("cannot write {}: {e}", path.display()),
            )
        })?;
        eprintln!("wrote {}", path.display());
    }
    if json {
        let v = serde_json::json!({
            "changed": changed.iter().map(|(n, v)| (n.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "roll": roll, "yaw": yaw, "position": position,
            "max_overshoot": t::MAX_OVERSHOOT, "gain_margin": t::GAIN_MARGIN,
        });
        let _ = writeln!(out, "{v}");
    } else {
        let _ = writeln!(
            out,
            "attitude steps of {} rad and a {} m step in y from hover; accepted: overshoot <= {:.0} %, settled within {:.0} % with the gains and with the inner loop's x{}",
            t::STEP_RAD,
            t::POSITION_STEP.0,
            100.0 * t::MAX_OVERSHOOT,
            100.0 * t::SETTLE_BAND,
            t::GAIN_MARGIN
        );
        for (stage, r, inner, outer) in [
            ("roll/pitch", roll, "rate P x K", "attitude P"),
            ("yaw", yaw, "rate P x K", "attitude P"),
            ("velocity", position, "velocity P", "position P"),
        ] {
            let c = r.candidate;
            let _ = writeln!(
                out,
                "  {stage:<10} {inner} {:.2}, D/P {:.3} s, {outer} {:.2}: overshoot {:.1} %, settled after {:.3} s (x{}: {:.3} s)",
                c.inner_p,
                c.d_over_p,
                c.outer_p,
                100.0 * r.nominal.overshoot,
                r.nominal.settling_s.unwrap_or(f64::NAN),
                t::GAIN_MARGIN,
                r.raised.settling_s.unwrap_or(f64::NAN)
            );
        }
        let _ = writeln!(out, "parameters that differ from PX4's defaults:");
        for (n, v) in &changed {
            let _ = writeln!(out, "  {n:<18} {v}");
        }
    }
    Ok(true)
}
