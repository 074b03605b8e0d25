//! The figures a reader of the paper expects, as SVG (plotters).

use crate::flight::metrics::Metrics;
use crate::flight::observe::Row;
use crate::show::draw::{
    draw_legend, draw_panels, est_pts, out_pts, pts, series, PlotResult, COLORS, LEGEND_W, LIMIT,
    REF,
};
pub use crate::show::draw::{write_figures, Figure, Panel, Series, Trace};
use crate::show::numbers::sig;
use plant::Params;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// The firmware's estimate against the truth: position, velocity, attitude and propeller-speed
/// errors (estimate minus truth). `None` when the estimate is the truth (`ideal` sensors).
fn estimate_figure(
    name: String,
    rows: &[Row],
) -> Result<Option<Figure>, Box<dyn std::error::Error>> {
    let exact = rows.iter().all(|r| {
        r.estimate
            .as_ref()
            .is_none_or(|m| *m == crate::flight::sim::measure(&r.x))
    });
    if exact {
        return Ok(None);
    }
    let axes = ["x", "y", "z"];
    let group =
        |title: &str,
         unit: &str,
         names: [&str; 3],
         f: fn(&bctt_core::Measurement, &plant::State, usize) -> f64| Panel {
            title: title.into(),
            y_label: unit.into(),
            series: (0..3)
                .map(|i| series(names[i], COLORS[i], false, est_pts(rows, |m, x| f(m, x, i))))
                .collect(),
            limits: vec![("0".into(), 0.0)],
        };
    let panels = vec![
        group("position estimate minus truth", "m", axes, |m, x, i| {
            f64::from(m.position[i]) - x.position[i]
        }),
        group("velocity estimate minus truth", "m/s", axes, |m, x, i| {
            f64::from(m.velocity[i]) - x.velocity[i]
        }),
        group(
            "attitude estimate minus truth",
            "rad",
            ["phi", "theta", "psi"],
            |m, x, i| crate::flight::metrics::wrap_pi(f64::from(m.euler[i]) - x.euler[i]),
        ),
        group(
            "propeller speed estimate minus truth",
            "rad/s",
            ["w1", "w2", "w3"],
            |m, x, i| f64::from(m.prop[i]) - x.prop[i],
        ),
    ];
    Ok(Some(draw_panels(
        name,
        "The firmware's estimate against the truth",
        &panels,
    )?))
}

/// The thrust and drag factors the firmware identified and flew with, against the plant's.
/// `None` when neither was identified.
fn identified_figure(
    name: String,
    rows: &[Row],
    p: &Params,
) -> Result<Option<Figure>, Box<dyn std::error::Error>> {
    type Column = fn(&Row) -> Option<f64>;
    // Each factor the firmware flew with, scaled to the panel's unit, against the plant's:
    // `b` (`--identify`), `k` (`--identify-drag`, or the BCTTC's `drag_identification`) and
    // `C_e` (the BCTTC's `back_emf_identification`).
    let factors: [(&str, &str, Column, f64, f64); 3] = [
        (
            "identified thrust factor b, the effective one (it absorbs the mass and propeller-estimate errors), and the plant's",
            "b (1e-5 N s^2)",
            |r| r.est_b,
            1e5,
            p.b,
        ),
        (
            "identified drag factor k, and the plant's",
            "k (1e-7 N m s^2)",
            |r| r.est_k,
            1e7,
            p.k,
        ),
        (
            "identified back-EMF constant C_e, and the plant's",
            "C_e (1e-3 V s/rad)",
            |r| r.est_ce,
            1e3,
            p.ce,
        ),
    ];
    let panels: Vec<Panel> = factors
        .into_iter()
        .filter_map(|(title, y_label, column, scale, plant)| {
            let points: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|r| column(r).map(|v| (r.t, v * scale)))
                .collect();
            (!points.is_empty()).then(|| Panel {
                title: title.into(),
                y_label: y_label.into(),
                series: vec![series("identified", COLORS[0], false, points)],
                limits: vec![("plant".into(), plant * scale)],
            })
        })
        .collect();
    if panels.is_empty() {
        return Ok(None);
    }
    Ok(Some(draw_panels(
        name,
        "The vehicle's factors the firmware identified in flight",
        &panels,
    )?))
}

/// Write every figure of one flight into `dir`; returns the files written.
pub fn flight_figures(
    dir: &Path,
    tag: &str,
    rows: &[Row],
    p: &Params,
) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    Ok(write_figures(dir, &flight_svgs(tag, rows, p)?)?)
}

/// The arming machine's state on the time axis (a flight with a pilot's script), with a mark
/// at every refusal and event; `None` for a flight that was armed throughout.
pub fn arming_svg(
    tag: &str,
    marks: &[(f64, crate::flight::sim::Supervision)],
    end_s: f64,
) -> Result<Option<Figure>, Box<dyn std::error::Error>> {
    use firmware::arming::State;
    if marks.iter().all(|(_, a)| a.state == State::Armed) {
        return Ok(None);
    }
    let level = |s: State| match s {
        State::Cut => -1.0,
        State::Disarmed => 0.0,
        State::Armed => 1.0,
        State::ReceiverHold => 2.0,
        State::ReceiverLand => 3.0,
        State::PoseDescent => 4.0,
    };
    let mut steps: Vec<(f64, f64)> = Vec::new();
    for (t, a) in marks {
        if let Some(&(_, last)) = steps.last() {
            steps.push((*t, last));
        }
        steps.push((*t, level(a.state)));
    }
    if let Some(&(_, last)) = steps.last() {
        steps.push((end_s, last));
    }
    // A refusal or an event is a spike of half a level above the state it happened in.
    let spikes = |pick: fn(&crate::flight::sim::Supervision) -> bool| -> Vec<(f64, f64)> {
        let mut v = Vec::new();
        for (t, a) in marks.iter().filter(|(_, a)| pick(a)) {
            let y = level(a.state);
            v.extend([(*t, f64::NAN), (*t, y), (*t, y + 0.5), (*t, f64::NAN)]);
        }
        v
    };
    let refused = spikes(|a| {
        a.refusal.is_some() || matches!(a.event, Some(firmware::arming::Event::Refused(_)))
    });
    let events = spikes(|a| {
        a.event
            .is_some_and(|e| !matches!(e, firmware::arming::Event::Refused(_)))
    });
    Ok(Some(draw_panels(
        format!("{tag}_arming"),
        "Arming and failsafe: -1 cut, 0 disarmed, 1 armed, 2 receiver hold, 3 receiver land, \
         4 pose descent",
        &[Panel {
            title: "the arming machine's state".into(),
            y_label: "state".into(),
            series: vec![
                series("state", COLORS[0], false, steps),
                series("refusal", COLORS[1], false, refused),
                series("event", COLORS[2], false, events),
            ],
            limits: vec![],
        }],
    )?))
}

/// Every figure of one flight, rendered: the 3-D path, states against references, errors,
/// Euler angles, body rates, propeller and motor speeds with their limits, voltages.
pub fn flight_svgs(
    tag: &str,
    rows: &[Row],
    p: &Params,
) -> Result<Vec<Figure>, Box<dyn std::error::Error>> {
    let mut files = Vec::new();
    let file = |name: &str| format!("{tag}_{name}");

    // 3-D path against the reference.
    files.push(path3d(file("path3d"), rows)?);
    if let Some(f) = estimate_figure(file("estimate"), rows)? {
        files.push(f);
    }
    if let Some(f) = identified_figure(file("identified"), rows, p)? {
        files.push(f);
    }
    if rows.iter().any(|r| r.wind != [0.0; 3]) {
        let axes = ["wind_x", "wind_y", "wind_z"];
        files.push(draw_panels(
            file("wind"),
            "The air's velocity at the vehicle (earth frame)",
            &[Panel {
                title: "wind".into(),
                y_label: "m/s".into(),
                series: (0..3)
                    .map(|i| series(axes[i], COLORS[i], false, pts(rows, |r| r.wind[i])))
                    .collect(),
                limits: vec![],
            }],
        )?);
    }

    let names = ["x (m)", "y (m)", "z (m)", "psi (rad)"];
    let refs: [fn(&Row) -> f64; 4] = [
        |r| f64::from(r.reference.position[0]),
        |r| f64::from(r.reference.position[1]),
        |r| f64::from(r.reference.position[2]),
        |r| f64::from(r.reference.yaw),
    ];
    let acts: [fn(&Row) -> f64; 4] = [
        |r| r.x.position[0],
        |r| r.x.position[1],
        |r| r.x.position[2],
        |r| r.x.euler[2],
    ];
    let panels: Vec<Panel> = (0..4)
        .map(|i| Panel {
            title: format!("{} and its reference", names[i]),
            y_label: names[i].into(),
            series: vec![
                series("actual", COLORS[0], false, pts(rows, acts[i])),
                series("reference", REF, true, pts(rows, refs[i])),
            ],
            limits: vec![],
        })
        .collect();
    files.push(draw_panels(
        file("states"),
        "Positions and yaw against their references",
        &panels,
    )?);

    let panels: Vec<Panel> = (0..4)
        .map(|i| Panel {
            title: format!("{} error", names[i]),
            y_label: names[i].into(),
            series: vec![series(
                "actual - reference",
                COLORS[1],
                false,
                pts(rows, |r| Metrics::errors(r)[i]),
            )],
            limits: vec![("0".into(), 0.0)],
        })
        .collect();
    files.push(draw_panels(file("errors"), "Tracking errors", &panels)?);

    files.push(draw_panels(
        file("euler"),
        "Euler angles against the desired attitude of (74)",
        &[
            Panel {
                title: "roll".into(),
                y_label: "phi (rad)".into(),
                series: vec![
                    series("phi", COLORS[0], false, pts(rows, |r| r.x.euler[0])),
                    series("phi_d", REF, true, out_pts(rows, |o| o.chi2d[0])),
                ],
                limits: vec![],
            },
            Panel {
                title: "pitch".into(),
                y_label: "theta (rad)".into(),
                series: vec![
                    series("theta", COLORS[0], false, pts(rows, |r| r.x.euler[1])),
                    series("theta_d", REF, true, out_pts(rows, |o| o.chi2d[1])),
                ],
                limits: vec![],
            },
        ],
    )?);

    let rate_names = ["p", "q", "r"];
    files.push(draw_panels(
        file("rates"),
        "Body rates",
        &[Panel {
            title: "body rates".into(),
            y_label: "rad/s".into(),
            series: (0..3)
                .map(|i| series(rate_names[i], COLORS[i], false, pts(rows, |r| r.x.rates[i])))
                .collect(),
            limits: vec![],
        }],
    )?);

    files.push(draw_panels(
        file("speeds"),
        "Propeller and motor speeds with their limits",
        &[
            Panel {
                title: "propeller speeds".into(),
                y_label: "rad/s".into(),
                series: (0..4)
                    .map(|i| {
                        series(
                            &format!("w{}", i + 1),
                            COLORS[i],
                            false,
                            pts(rows, |r| r.x.prop[i]),
                        )
                    })
                    .chain((0..1).map(|_| series("w1_d", REF, true, out_pts(rows, |o| o.chi4d[0]))))
                    .collect(),
                limits: vec![("w^m".into(), p.w_max)],
            },
            Panel {
                title: "motor speeds".into(),
                y_label: "rad/s".into(),
                series: (0..4)
                    .map(|i| {
                        series(
                            &format!("we{}", i + 1),
                            COLORS[i],
                            false,
                            pts(rows, |r| r.x.motor[i]),
                        )
                    })
                    .collect(),
                limits: vec![("w_e^m".into(), p.we_max)],
            },
        ],
    )?);

    files.push(draw_panels(
        file("voltages"),
        "Armature voltages applied after the ESC (18)-(19)",
        &[Panel {
            title: "applied voltages".into(),
            y_label: "V".into(),
            series: (0..4)
                .map(|i| {
                    series(
                        &format!("u{}", i + 1),
                        COLORS[i],
                        false,
                        pts(rows, |r| r.u[i]),
                    )
                })
                .collect(),
            limits: vec![
                ("0".into(), 0.0),
                ("u^m - u^0".into(), p.u5_max - p.u5_dead),
            ],
        }],
    )?);
    Ok(files)
}

const PATH3D_TITLE: &str = "3-D path against the reference";

fn path3d(name: String, rows: &[Row]) -> Result<Figure, Box<dyn std::error::Error>> {
    let mut svg = String::new();
    {
        let whole = SVGBackend::with_string(&mut svg, (900 + LEGEND_W, 800)).into_drawing_area();
        whole.fill(&WHITE)?;
        let (root, legend) = whole.split_horizontally(900);
        draw_legend(
            &legend,
            &[
                ("actual (x, y, z)".into(), COLORS[0], false),
                ("reference".into(), REF, true),
            ],
        )?;
        path3d_on(&root, rows)?;
        whole.present()?;
    }
    Ok(Figure {
        name,
        title: PATH3D_TITLE.to_owned(),
        svg,
    })
}

fn path3d_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    rows: &[Row],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for r in rows {
        for i in 0..3 {
            for v in [r.x.position[i], f64::from(r.reference.position[i])] {
                if v.is_finite() {
                    lo[i] = lo[i].min(v);
                    hi[i] = hi[i].max(v);
                }
            }
        }
    }
    for i in 0..3 {
        if lo[i] > hi[i] {
            lo[i] = -1.0;
            hi[i] = 1.0;
        }
        if hi[i] - lo[i] < 1e-6 {
            lo[i] -= 0.5;
            hi[i] += 0.5;
        }
    }
    let mut chart = ChartBuilder::on(root)
        .caption(PATH3D_TITLE, ("sans-serif", 22))
        .margin(20)
        .build_cartesian_3d(lo[0]..hi[0], lo[2]..hi[2], lo[1]..hi[1])?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.35;
        pb.scale = 0.85;
        pb.into_matrix()
    });
    chart.configure_axes().draw()?;
    let actual = rows
        .iter()
        .filter(|r| r.x.is_finite())
        .map(|r| (r.x.position[0], r.x.position[2], r.x.position[1]));
    chart.draw_series(LineSeries::new(
        actual,
        ShapeStyle::from(&COLORS[0]).stroke_width(2),
    ))?;
    let reference = rows.iter().map(|r| {
        let p = r.reference.position;
        (f64::from(p[0]), f64::from(p[2]), f64::from(p[1]))
    });
    chart.draw_series(DashedLineSeries::new(
        reference,
        6,
        4,
        ShapeStyle::from(&REF).stroke_width(1),
    ))?;
    Ok(())
}

/// The comparison figures of the BCTTC against the PD: tracking errors of both controllers, and
/// the rotor squares the PD demanded (the paper's Fig. 15), negative ones below the zero line.
pub fn compare_figures(
    dir: &Path,
    bcttc: &[Row],
    pd: &[Row],
) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    Ok(write_figures(
        dir,
        &compare_svgs(bcttc, pd, ["BCTTC", "PD"])?,
    )?)
}

/// The comparison figures, rendered: `names` of the first side and of the second, whose rotor
/// squares are drawn.
pub fn compare_svgs(
    bcttc: &[Row],
    pd: &[Row],
    names: [&str; 2],
) -> Result<Vec<Figure>, Box<dyn std::error::Error>> {
    let [nb, np] = names;
    let names = ["x (m)", "y (m)", "z (m)", "psi (rad)"];
    let panels: Vec<Panel> = (0..4)
        .map(|i| Panel {
            title: format!("{} error", names[i]),
            y_label: names[i].into(),
            series: vec![
                series(nb, COLORS[0], false, pts(bcttc, |r| Metrics::errors(r)[i])),
                series(np, COLORS[1], false, pts(pd, |r| Metrics::errors(r)[i])),
            ],
            limits: vec![("0".into(), 0.0)],
        })
        .collect();
    let f1 = draw_panels(
        "compare_errors".into(),
        &format!("Tracking errors: {nb} against {np}"),
        &panels,
    )?;
    let f2 = draw_panels(
        format!("compare_{}_rotor_squares", np.to_lowercase()),
        &format!("Rotor squares the {np} demanded (negative ones cannot be flown)"),
        &[Panel {
            title: format!("w_i^2 demanded by the {np}"),
            y_label: "rad^2/s^2".into(),
            series: (0..4)
                .map(|i| {
                    series(
                        &format!("w{}^2", i + 1),
                        COLORS[i],
                        false,
                        out_pts(pd, |o| o.rotor_squares[i]),
                    )
                })
                .collect(),
            limits: vec![("0".into(), 0.0)],
        }],
    )?;
    Ok(vec![f1, f2])
}

/// The tracking envelope: RMS and largest error after the first lap against peak speed, with
/// the physical edge as a vertical line.
pub fn envelope_svg(
    e: &crate::studies::envelope::Envelope,
) -> Result<Figure, Box<dyn std::error::Error>> {
    let title = "Tracking envelope: figure-eight 1 m across, errors after the first lap";
    let mut svg = String::new();
    {
        let whole = SVGBackend::with_string(&mut svg, (900 + LEGEND_W, 500)).into_drawing_area();
        whole.fill(&WHITE)?;
        let (area, legend) = whole.split_horizontally(900);
        let pick = |f: fn(&crate::studies::envelope::Point) -> Option<f64>| -> Vec<(f64, f64)> {
            e.points
                .iter()
                .filter_map(|p| f(p).map(|v| (p.peak_speed_mps, v)))
                .collect()
        };
        let rms = pick(|p| p.rms_m);
        let max = pick(|p| p.max_m);
        let top = max.iter().map(|p| p.1).fold(0.1, f64::max) * 1.1;
        let x1 = crate::studies::envelope::SPEEDS
            .iter()
            .copied()
            .fold(e.edge_speed_mps, f64::max)
            * 1.05;
        let mut chart = ChartBuilder::on(&area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x1, 0.0..top)?;
        chart
            .configure_mesh()
            .x_desc("peak speed (m/s)")
            .y_desc("position error (m)")
            .x_label_formatter(&|v| sig(*v, 4))
            .y_label_formatter(&|v| sig(*v, 4))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for (pts, c) in [(&rms, COLORS[0]), (&max, COLORS[1])] {
            chart.draw_series(LineSeries::new(
                pts.iter().copied(),
                ShapeStyle::from(&c).stroke_width(2),
            ))?;
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
        }
        let edge = e.edge_speed_mps;
        chart.draw_series(DashedLineSeries::new(
            [(edge, 0.0), (edge, top)],
            4,
            4,
            ShapeStyle::from(&LIMIT).stroke_width(1),
        ))?;
        draw_legend(
            &legend,
            &[
                ("RMS".into(), COLORS[0], false),
                ("max".into(), COLORS[1], false),
                ("thrust edge".into(), LIMIT, true),
            ],
        )?;
        whole.present()?;
    }
    Ok(Figure {
        name: "envelope".into(),
        title: title.to_owned(),
        svg,
    })
}
