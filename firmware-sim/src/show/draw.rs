//! The drawing the figures share: series, panels and their legends on plotters' SVG backend,
//! and the rows of a flight as points.

use crate::flight::observe::{Observer, Row};
use crate::show::numbers::sig;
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
    pub(crate) label: String,
    pub(crate) color: RGBColor,
    pub(crate) dashed: bool,
    pub(crate) points: Vec<(f64, f64)>,
}

/// One panel: curves sharing axes, and horizontal limit lines.
pub struct Panel {
    pub(crate) title: String,
    pub(crate) y_label: String,
    pub(crate) series: Vec<Series>,
    pub(crate) limits: Vec<(String, f64)>,
}

pub(crate) const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];
pub(crate) const REF: RGBColor = RGBColor(0, 0, 0);
pub(crate) const LIMIT: RGBColor = RGBColor(255, 127, 14);

pub(crate) fn series(
    label: &str,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
) -> Series {
    Series {
        label: label.to_owned(),
        color,
        dashed,
        points,
    }
}

pub(crate) type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// One rendered figure: its file stem, its title and the SVG text.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem, e.g. `bcttc_states`.
    pub name: String,
    /// What it shows.
    pub title: String,
    /// The SVG document.
    pub svg: String,
}

/// Width of the legend column right of every panel, px: legends never cover a curve.
pub(crate) const LEGEND_W: u32 = 150;

/// One legend entry per series and limit line, drawn in `area` beside the plot.
pub(crate) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, RGBColor, bool)],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let font = ("sans-serif", 14).into_font();
    for (k, (label, color, dashed)) in entries.iter().enumerate() {
        let y = 24 + 20 * k as i32;
        let style = ShapeStyle::from(color).stroke_width(if *dashed { 1 } else { 2 });
        if *dashed {
            for x in [8, 18] {
                area.draw(&PathElement::new(vec![(x, y), (x + 6, y)], style))?;
            }
        } else {
            area.draw(&PathElement::new(vec![(8, y), (32, y)], style))?;
        }
        area.draw(&Text::new(label.clone(), (40, y - 7), font.clone()))?;
    }
    Ok(())
}

/// Write rendered figures into `dir` as `NAME.svg`; returns the files written.
pub fn write_figures(dir: &Path, figures: &[Figure]) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    figures
        .iter()
        .map(|f| {
            let path = dir.join(format!("{}.svg", f.name));
            std::fs::write(&path, &f.svg).map(|_| path)
        })
        .collect()
}

pub(crate) fn draw_panels(
    name: String,
    title: &str,
    panels: &[Panel],
) -> Result<Figure, Box<dyn std::error::Error>> {
    let height = 260 * panels.len() as u32 + 40;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000 + LEGEND_W, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 22))?;
        panels_on(&root, panels)?;
        root.present()?;
    }
    Ok(Figure {
        name,
        title: title.to_owned(),
        svg,
    })
}

pub(crate) fn panels_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    panels: &[Panel],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let areas = root.split_evenly((panels.len(), 1));
    for (whole, p) in areas.iter().zip(panels) {
        let (area, legend) = whole.split_horizontally(whole.dim_in_pixel().0 - LEGEND_W);
        let mut entries: Vec<(String, RGBColor, bool)> = p
            .series
            .iter()
            .map(|s| (s.label.clone(), s.color, s.dashed))
            .collect();
        entries.extend(p.limits.iter().map(|(l, _)| (l.clone(), LIMIT, true)));
        draw_legend(&legend, &entries)?;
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
        let mut chart = ChartBuilder::on(&area)
            .caption(&p.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(p.y_label.as_str())
            .x_label_formatter(&|v| sig(*v, 4))
            .y_label_formatter(&|v| sig(*v, 4))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for s in &p.series {
            let style = ShapeStyle::from(&s.color).stroke_width(if s.dashed { 1 } else { 2 });
            // A point that is not finite breaks the line.
            let runs = s
                .points
                .split(|(x, y)| !(x.is_finite() && y.is_finite()))
                .filter(|r| !r.is_empty());
            for run in runs {
                let pts = run.iter().copied();
                if s.dashed {
                    chart.draw_series(DashedLineSeries::new(pts, 6, 4, style))?;
                } else {
                    chart.draw_series(LineSeries::new(pts, style))?;
                }
            }
        }
        for (_, l) in &p.limits {
            let l = *l;
            chart.draw_series(DashedLineSeries::new(
                [(x0, l), (x1, l)],
                4,
                4,
                ShapeStyle::from(&LIMIT).stroke_width(1),
            ))?;
        }
    }
    Ok(())
}

pub(crate) fn pts(rows: &[Row], f: impl Fn(&Row) -> f64) -> Vec<(f64, f64)> {
    rows.iter().map(|r| (r.t, f(r))).collect()
}

pub(crate) fn out_pts(
    rows: &[Row],
    f: impl Fn(&firmware::ControlOutput) -> f32,
) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| r.output.as_ref().map(|o| (r.t, f64::from(f(o)))))
        .collect()
}

/// Estimate minus truth of one state component, on the ticks the firmware ran.
pub(crate) fn est_pts(
    rows: &[Row],
    f: impl Fn(&bctt_core::Measurement, &plant::State) -> f64,
) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| r.estimate.as_ref().map(|m| (r.t, f(m, &r.x))))
        .collect()
}
