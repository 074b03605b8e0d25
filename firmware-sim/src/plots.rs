//! The figures a reader of the paper expects, as SVG (plotters).

use crate::metrics::Metrics;
use crate::observe::{Observer, Row};
use plant::Params;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Keeps about `target` evenly spaced rows of a flight for plotting.
pub struct Trace {
    stride: u64,
    seen: u64,
    /// The kept rows.
    pub rows: Vec<Row>,
}

impl Trace {
    /// A trace of a flight of `ticks` ticks keeping about `target` rows.
    pub fn new(ticks: u64, target: u64) -> Self {
        Self {
            stride: (ticks / target.max(1)).max(1),
            seen: 0,
            rows: Vec::new(),
        }
    }
}

impl Observer for Trace {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        if self.seen % self.stride == 0 {
            self.rows.push(*row);
        }
        self.seen += 1;
        Ok(())
    }
}

/// One curve.
pub struct Series {
    label: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// One panel: curves sharing axes, and horizontal limit lines.
pub struct Panel {
    title: String,
    y_label: String,
    series: Vec<Series>,
    limits: Vec<(String, f64)>,
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];
const REF: RGBColor = RGBColor(0, 0, 0);
const LIMIT: RGBColor = RGBColor(255, 127, 14);

fn series(label: &str, color: RGBColor, dashed: bool, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.to_owned(),
        color,
        dashed,
        points,
    }
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

fn draw_panels(path: &Path, title: &str, panels: &[Panel]) -> PlotResult {
    let height = 260 * panels.len() as u32 + 40;
    let root = SVGBackend::new(path, (1000, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, p) in areas.iter().zip(panels) {
        let all = p.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in all.filter(|(x, y)| x.is_finite() && y.is_finite()) {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            y0 = y0.min(*y);
            y1 = y1.max(*y);
        }
        for (_, l) in &p.limits {
            y0 = y0.min(*l);
            y1 = y1.max(*l);
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if y1 - y0 < 1e-9 {
            y0 -= 1.0;
            y1 += 1.0;
        }
        let pad = 0.05 * (y1 - y0);
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(p.y_label.as_str())
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for s in &p.series {
            let style = ShapeStyle::from(&s.color).stroke_width(if s.dashed { 1 } else { 2 });
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite());
            let c = s.color;
            if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, style))?
                    .label(&s.label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c));
            } else {
                chart
                    .draw_series(LineSeries::new(pts, style))?
                    .label(&s.label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c));
            }
        }
        for (label, l) in &p.limits {
            let l = *l;
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, l), (x1, l)],
                    4,
                    4,
                    ShapeStyle::from(&LIMIT).stroke_width(1),
                ))?
                .label(label.as_str())
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], LIMIT));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

fn pts(rows: &[Row], f: impl Fn(&Row) -> f64) -> Vec<(f64, f64)> {
    rows.iter().map(|r| (r.t, f(r))).collect()
}

fn out_pts(rows: &[Row], f: impl Fn(&firmware::ControlOutput) -> f32) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| r.output.as_ref().map(|o| (r.t, f64::from(f(o)))))
        .collect()
}

/// Write every figure of one flight into `dir`; returns the files written.
pub fn flight_figures(
    dir: &Path,
    tag: &str,
    rows: &[Row],
    p: &Params,
) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir)?;
    let mut files = Vec::new();
    let file = |name: &str| dir.join(format!("{tag}_{name}.svg"));

    // 3-D path against the reference.
    let f = file("path3d");
    path3d(&f, rows)?;
    files.push(f);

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
    let f = file("states");
    draw_panels(&f, "Positions and yaw against their references", &panels)?;
    files.push(f);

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
    let f = file("errors");
    draw_panels(&f, "Tracking errors", &panels)?;
    files.push(f);

    let f = file("euler");
    draw_panels(
        &f,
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
    )?;
    files.push(f);

    let f = file("rates");
    let rate_names = ["p", "q", "r"];
    draw_panels(
        &f,
        "Body rates",
        &[Panel {
            title: "body rates".into(),
            y_label: "rad/s".into(),
            series: (0..3)
                .map(|i| series(rate_names[i], COLORS[i], false, pts(rows, |r| r.x.rates[i])))
                .collect(),
            limits: vec![],
        }],
    )?;
    files.push(f);

    let f = file("speeds");
    draw_panels(
        &f,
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
    )?;
    files.push(f);

    let f = file("voltages");
    draw_panels(
        &f,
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
    )?;
    files.push(f);
    Ok(files)
}

fn path3d(path: &Path, rows: &[Row]) -> PlotResult {
    let root = SVGBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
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
    let mut chart = ChartBuilder::on(&root)
        .caption("3-D path against the reference", ("sans-serif", 22))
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
    chart
        .draw_series(LineSeries::new(
            actual,
            ShapeStyle::from(&COLORS[0]).stroke_width(2),
        ))?
        .label("actual (x, y, z)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], COLORS[0]));
    let reference = rows.iter().map(|r| {
        let p = r.reference.position;
        (f64::from(p[0]), f64::from(p[2]), f64::from(p[1]))
    });
    chart
        .draw_series(LineSeries::new(
            reference,
            ShapeStyle::from(&REF).stroke_width(1),
        ))?
        .label("reference")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], REF));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()?;
    root.present()?;
    Ok(())
}

/// The comparison figures: tracking errors of both controllers, and the rotor squares the PD
/// demanded (the paper's Fig. 15), negative ones below the zero line.
pub fn compare_figures(
    dir: &Path,
    bcttc: &[Row],
    pd: &[Row],
) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir)?;
    let names = ["x (m)", "y (m)", "z (m)", "psi (rad)"];
    let panels: Vec<Panel> = (0..4)
        .map(|i| Panel {
            title: format!("{} error", names[i]),
            y_label: names[i].into(),
            series: vec![
                series(
                    "BCTTC",
                    COLORS[0],
                    false,
                    pts(bcttc, |r| Metrics::errors(r)[i]),
                ),
                series("PD", COLORS[1], false, pts(pd, |r| Metrics::errors(r)[i])),
            ],
            limits: vec![("0".into(), 0.0)],
        })
        .collect();
    let f1 = dir.join("compare_errors.svg");
    draw_panels(
        &f1,
        "Tracking errors: BCTTC against the PD baseline",
        &panels,
    )?;
    let f2 = dir.join("compare_pd_rotor_squares.svg");
    draw_panels(
        &f2,
        "Rotor squares the PD demanded (negative ones cannot be flown)",
        &[Panel {
            title: "w_i^2 demanded by the PD".into(),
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
