//! The flight review page (`run --report FILE.html`, `compare --report FILE.html`): one
//! self-contained HTML file to open after a flight instead of reading CSV. Every setting of the
//! flight, the gains with their Theorem 1 certificate, the metrics, the constraint counters and
//! the outcome, and every figure of `--plots` inline as SVG. Nothing is fetched: no script, no
//! style sheet, no font, no image from anywhere else.
//!
//! Each part is a `<section>` with a fixed `id` (`outcome`, `settings`, `gains`, `metrics`,
//! `constraints`, `figures`, and `comparison` on a comparison page), and each figure a
//! `<figure>` whose `id` is `fig-` and its `--plots` file stem, so tests and people can find
//! them.

use crate::flight::metrics::{AXES, SETTLE_S};
use crate::flight::sim::{FlightResult, Outcome};
use crate::flight::spec::{ControllerSpec, FlightSpec};
use crate::show::numbers::{rounded, sig};
use crate::show::plots::Figure;
use std::fmt::Write;

/// One flight on the page: its spec, its result and its figures.
pub struct Flown<'a> {
    /// The flight.
    pub spec: &'a FlightSpec,
    /// What happened.
    pub result: &'a FlightResult,
    /// Its figures.
    pub figures: &'a [Figure],
}

/// Text safe inside HTML elements and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1200px;\
margin:2em auto;padding:0 1em;color:#222;line-height:1.4}\
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;\
vertical-align:top}th{background:#f4f4f4}td.num{text-align:right;font-variant-numeric:tabular-nums}\
.outcome{font-size:1.2em;padding:.5em .8em;border-radius:4px;display:inline-block}\
.ok{background:#e3f4e1;border:1px solid #7bbf72}.lost{background:#fbe4e2;border:1px solid #d9776b}\
summary h2{display:inline-block;cursor:pointer}summary{margin-top:1.6em}\
table.glance td,table.glance th{padding:.35em .8em}figure{margin:1.5em 0}figcaption{font-weight:600;margin-bottom:.3em}svg{max-width:100%;height:auto}\
pre{background:#f7f7f7;padding:.6em;overflow-x:auto}code{font-size:.95em}";

fn head(title: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        escape(title)
    )
}

/// The top-level `key: value` fields of a [`rounded`] struct text, split where no parenthesis
/// or bracket is open.
fn fields(text: &str) -> Vec<(String, String)> {
    let (mut out, mut depth, mut start) = (Vec::new(), 0i32, 0);
    let t = text
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .unwrap_or(text);
    let mut push = |part: &str| {
        if let Some((k, v)) = part.split_once(": ") {
            out.push((k.trim().to_owned(), v.trim().to_owned()));
        }
    };
    for (i, c) in t.char_indices() {
        match c {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            ',' if depth == 0 => {
                push(&t[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    push(&t[start..]);
    out
}

/// A table row: the value's numbers [`rounded`].
fn row(out: &mut String, key: &str, value: &str) {
    let _ = writeln!(
        out,
        "<tr><th>{}</th><td>{}</td></tr>",
        escape(key),
        escape(&rounded(value))
    );
}

fn outcome_html(label: &str, r: &FlightResult) -> String {
    match &r.outcome {
        Outcome::Completed => format!("<p class=\"outcome ok\">{}: completed</p>\n", escape(label)),
        Outcome::Diverged { t_s, reason, .. } => format!(
            "<p class=\"outcome lost\">{}: lost at t = {} s, because {}</p>\n",
            escape(label),
            sig(*t_s, 6),
            escape(&rounded(reason))
        ),
    }
}

/// The flight at a glance, under its outcome: its position error, the ticks outside a limit and
/// the tilt (m, rad; three significant digits).
fn glance_html(label: &str, r: &FlightResult) -> String {
    let m = &r.metrics;
    let broken = m.violations.total();
    let late = m.after_20s().map_or_else(
        || "never reached".to_owned(),
        |e| format!("{} m", sig(e[0].max(e[1]).max(e[2]), 3)),
    );
    let rms = (m.rms[0].powi(2) + m.rms[1].powi(2) + m.rms[2].powi(2)).sqrt();
    format!(
        "<table class=\"glance\">\n<tr><th></th><th>position error, RMS</th><th>largest</th>\
         <th>largest on an axis after {SETTLE_S} s</th><th>ticks outside a limit</th>\
         <th>largest tilt</th></tr>\n<tr><th>{}</th><td class=\"num\">{} m</td>\
         <td class=\"num\">{} m</td><td class=\"num\">{late}</td><td class=\"num\">{broken}</td>\
         <td class=\"num\">{} rad</td></tr>\n</table>\n",
        escape(label),
        sig(rms, 3),
        sig(m.max_position_error_m, 3),
        sig(m.max_tilt, 3),
    )
}

/// The arming machine's events and refusals in time order (a flight with a pilot's script);
/// `None` for a flight armed throughout.
fn arming_html(r: &FlightResult) -> Option<String> {
    use firmware::arming::State;
    if r.arming.iter().all(|(_, a)| a.state == State::Armed) {
        return None;
    }
    let mut t = String::from("<table>\n<tr><th>t (s)</th><th>state</th><th>said</th></tr>\n");
    for (at, a) in &r.arming {
        let _ = writeln!(
            t,
            "<tr><td class=\"num\">{}</td><td>{}</td><td>{}</td></tr>",
            sig(*at, 6),
            a.state.name(),
            escape(&crate::show::report::said(a))
        );
    }
    t.push_str("</table>\n");
    Some(t)
}

fn settings_html(s: &FlightSpec) -> String {
    let mut t = String::from("<table>\n");
    let (x, f) = (&s.initial, &s.faults);
    let trajectory = s.trajectory.describe();
    for (k, v) in [
        ("scenario", s.scenario.clone()),
        ("controller", s.controller.kind().to_owned()),
        ("gains", s.controller.gains_name().to_owned()),
        ("parameters", s.params_name.clone()),
        ("trajectory", trajectory),
        (
            "pilot (--rc)",
            s.rc.as_ref().map_or("none: armed at t = 0".into(), |r| {
                format!("{} ({} rows)", r.source(), r.rows().len())
            }),
        ),
        (
            "initial position (m)",
            format!("{:?}", x.position.as_slice()),
        ),
        (
            "initial velocity (m/s)",
            format!("{:?}", x.velocity.as_slice()),
        ),
        (
            "initial Euler angles (rad)",
            format!("{:?}", x.euler.as_slice()),
        ),
        (
            "initial body rates (rad/s)",
            format!("{:?}", x.rates.as_slice()),
        ),
        (
            "initial propeller speeds (rad/s)",
            format!("{:?}", x.prop.as_slice()),
        ),
        (
            "initial motor speeds (rad/s)",
            format!("{:?}", x.motor.as_slice()),
        ),
        ("disturbance scales d1..d5", format!("{:?}", s.disturbances)),
        (
            "disturbance phases d1..d5 (rad)",
            format!("{:?}", s.disturbance_phase),
        ),
        ("faults", format!("{:?}", s.fault_names)),
        ("fault details", f.describe()),
        ("fault and mismatch seed", f.seed.to_string()),
        ("model mismatch (fraction)", s.mismatch.to_string()),
        (
            "wind (--wind)",
            s.wind
                .or(f.physical(s.duration_s).wind)
                .map_or("none: the paper's plant, no air".into(), |w| w.describe()),
        ),
        ("sensors", sensors_text(&s.sensors)),
        (
            "position/velocity low-pass (s)",
            s.position_filter_s.map_or("off".into(), |t| t.to_string()),
        ),
        ("control rate (Hz)", s.rate_hz.to_string()),
        ("duration (s)", s.duration_s.to_string()),
        ("RK4 substeps per tick", s.substeps.to_string()),
        ("battery (V)", s.battery_v.to_string()),
        ("arming hold (ms)", s.arm_ms.to_string()),
    ] {
        row(&mut t, k, &v);
    }
    t.push_str("</table>\n");
    t
}

fn sensors_text(s: &crate::flight::sensors::Sensing) -> String {
    match s {
        crate::flight::sensors::Sensing::Ideal => {
            "ideal: the true state (the paper's assumption)".into()
        }
        crate::flight::sensors::Sensing::Modelled { name, profile } => {
            let figures: Vec<String> = profile
                .fields()
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            format!(
                "{name}, through the firmware's estimator: {}",
                figures.join(", ")
            )
        }
    }
}

fn gains_html(s: &FlightSpec) -> String {
    let mut t = String::new();
    match &s.controller {
        ControllerSpec::Bcttc {
            name,
            gains,
            options,
        } => {
            let g = gains;
            let _ = writeln!(
                t,
                "<p>BCTTC gains <code>{}</code>.</p>\n<table>",
                escape(name)
            );
            for (k, v) in [
                ("P11, P12", format!("{:?}, {:?}", g.p11, g.p12)),
                ("K11, K12", format!("{:?}, {:?}", g.k11, g.k12)),
                ("P2, K2", format!("{:?}, {:?}", g.p2, g.k2)),
                ("P3", format!("{:?}", g.p3)),
                ("P4, K4", format!("{:?}, {:?}", g.p4, g.k4)),
                ("P5, K5", format!("{:?}, {:?}", g.p5, g.k5)),
                ("beta", format!("{:?}", g.beta)),
                (
                    "gamma_L, gamma_rho",
                    format!("{:?}, {:?}", g.gamma_l, g.gamma_rho),
                ),
                (
                    "kappa_L, kappa_rho",
                    format!("{:?}, {:?}", g.kappa_l, g.kappa_rho),
                ),
                ("epsilon (tanh width)", g.tanh_width.to_string()),
                ("epsilon_1..5 (s)", format!("{:?}", g.filter_tc)),
            ] {
                row(&mut t, k, &v);
            }
            for (k, v) in fields(&rounded(&format!("{options:?}"))) {
                row(&mut t, &format!("option {k}"), &v);
            }
            t.push_str("</table>\n");
            let cert = bctt_core::theorem::certificate(g);
            let verdict = if cert.holds() {
                format!(
                    "holds: the largest alpha is {}, limited by <code>{}</code>",
                    sig(f64::from(cert.alpha), 4),
                    escape(cert.limiting().text)
                )
            } else {
                "fails: no alpha > 0".to_owned()
            };
            let _ = writeln!(
                t,
                "<p>Theorem 1 certificate {verdict}. A certificate is necessary, not sufficient.</p>\n\
                 <table><tr><th>condition below (129)</th><th>alpha at most</th><th></th></tr>"
            );
            for c in &cert.conditions {
                let bound = if c.alpha_max.is_finite() {
                    sig(f64::from(c.alpha_max), 4)
                } else {
                    "any".into()
                };
                let ok = if c.alpha_max > 0.0 { "ok" } else { "fails" };
                let _ = writeln!(
                    t,
                    "<tr><td><code>{}</code></td><td class=\"num\">{bound}</td><td>{ok}</td></tr>",
                    escape(c.text)
                );
            }
            t.push_str("</table>\n");
        }
        ControllerSpec::Pd { name, gains } => {
            let _ = writeln!(t, "<p>PD gains <code>{}</code>.</p>\n<table>", escape(name));
            for (k, v) in fields(&rounded(&format!("{gains:?}"))) {
                row(&mut t, &k, &v);
            }
            t.push_str("</table>\n");
        }
        ControllerSpec::Px4 { name, params } => {
            let _ = writeln!(
                t,
                "<p>PX4 cascade, parameters <code>{}</code> (PX4's names and units).</p>\n<table>",
                escape(name)
            );
            for n in bctt_core::Px4Params::names() {
                let v = params
                    .get(n)
                    .map_or_else(|| "the vehicle's own".to_owned(), |v| v.to_string());
                row(&mut t, n, &v);
            }
            t.push_str("</table>\n");
        }
    }
    t
}

fn metrics_html(label: &str, r: &FlightResult) -> String {
    let m = &r.metrics;
    let mut t = format!(
        "<table>\n<tr><th>{}</th><th>IAE</th><th>ITAE</th><th>RMS</th><th>max |e| after {SETTLE_S} s</th></tr>\n",
        escape(label)
    );
    let after = m.after_20s();
    for (i, a) in AXES.iter().enumerate() {
        let late = after.map_or_else(|| "—".to_owned(), |v| sig(v[i], 4));
        let _ = writeln!(
            t,
            "<tr><th>{a}</th><td class=\"num\">{}</td><td class=\"num\">{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{late}</td></tr>",
            sig(m.iae[i], 4),
            sig(m.itae[i], 4),
            sig(m.rms[i], 4)
        );
    }
    t.push_str(
        "</table>\n<p>IAE in m s (psi rad s), ITAE in m s^2 (rad s^2), RMS and max in m (rad).",
    );
    if let Outcome::Diverged { t_s, .. } = &r.outcome {
        let _ = write!(t, " These cover the {} s flown.", sig(*t_s, 6));
    }
    t.push_str("</p>\n");
    t
}

fn constraints_html(label: &str, r: &FlightResult) -> String {
    let (m, v) = (&r.metrics, &r.metrics.violations);
    let mut t = format!(
        "<table>\n<tr><th colspan=\"2\">{} (ticks)</th></tr>\n",
        escape(label)
    );
    for (k, n) in [
        ("voltage outside [0, min(u_5^m, supply)]", v.voltage),
        ("motor speed above w_e^m", v.motor_speed),
        ("propeller speed above w^m", v.propeller_speed),
        ("negative rotor square demanded", v.negative_square_demand),
        ("non-finite command or state", v.non_finite),
    ] {
        let _ = writeln!(
            t,
            "<tr><th>{}</th><td class=\"num\">{n}</td></tr>",
            escape(k)
        );
    }
    let _ = writeln!(
        t,
        "</table>\n<p>Largest tilt {} rad, motor speed {} rad/s, propeller speed {} rad/s; \
         final yaw {} rad.</p>",
        sig(m.max_tilt, 4),
        sig(m.max_motor, 5),
        sig(m.max_prop, 5),
        sig(r.final_state.euler[2], 4)
    );
    let _ = writeln!(
        t,
        "<p>{}.</p>",
        escape(&rounded(&crate::show::report::sensing_summary(m)))
    );
    t
}

/// The figures a reader looks at first, by the end of their file stem: the path, the errors, and
/// the speeds against their limits.
const FIRST: [&str; 3] = ["_path3d", "_errors", "_speeds"];

fn figures_html(figures: &[Figure]) -> String {
    let mut t = String::new();
    let rank = |f: &Figure| {
        FIRST
            .iter()
            .position(|e| f.name.ends_with(e))
            .unwrap_or(FIRST.len())
    };
    let mut figures: Vec<&Figure> = figures.iter().collect();
    figures.sort_by_key(|f| rank(f));
    for f in figures {
        let svg = f.svg.find("<svg").map_or("", |i| &f.svg[i..]);
        let _ = writeln!(
            t,
            "<figure id=\"fig-{}\">\n<figcaption>{}</figcaption>\n{svg}\n</figure>",
            escape(&f.name),
            escape(&f.title)
        );
    }
    t
}

fn section(out: &mut String, id: &str, title: &str, body: &str) {
    let _ = write!(
        out,
        "<section id=\"{id}\">\n<h2>{}</h2>\n{body}</section>\n",
        escape(title)
    );
}

/// A section folded away until its title is clicked.
fn folded(out: &mut String, id: &str, title: &str, body: &str) {
    let _ = write!(
        out,
        "<section id=\"{id}\">\n<details>\n<summary><h2>{}</h2></summary>\n{body}</details>\n</section>\n",
        escape(title)
    );
}

/// The review page of one flight.
pub fn flight_page(f: &Flown) -> String {
    let (s, r) = (f.spec, f.result);
    let label = format!(
        "{} ({})",
        s.controller.kind().to_uppercase(),
        s.controller.gains_name()
    );
    let title = format!("Flight review: {label} on {}", s.scenario);
    let mut out = head(&title);
    let _ = writeln!(out, "<h1>{}</h1>", escape(&title));
    let outcome = outcome_html(&label, r) + &glance_html(&label, r);
    section(&mut out, "outcome", "Outcome", &outcome);
    section(&mut out, "figures", "Figures", &figures_html(f.figures));
    section(&mut out, "metrics", "Metrics", &metrics_html(&label, r));
    section(
        &mut out,
        "constraints",
        "Constraints",
        &constraints_html(&label, r),
    );
    if let Some(html) = arming_html(r) {
        section(&mut out, "arming", "Arming and failsafe", &html);
    }
    folded(&mut out, "settings", "Settings", &settings_html(s));
    folded(&mut out, "gains", "Gains", &gains_html(s));
    out.push_str("</body>\n</html>\n");
    out
}

/// The review page of a comparison: both flights, the comparison table (as `compare` prints
/// it), and every figure of both plus the comparison figures.
pub fn compare_page(b: &Flown, p: &Flown, table: &str, compare_figures: &[Figure]) -> String {
    let (nb, np) = (
        b.spec.controller.kind().to_uppercase(),
        p.spec.controller.kind().to_uppercase(),
    );
    let title = format!("Flight review: {nb} and {np} on {}", b.spec.scenario);
    let mut out = head(&title);
    let _ = writeln!(out, "<h1>{}</h1>", escape(&title));
    let both = |f: fn(&str, &FlightResult) -> String| {
        let lb = format!("{nb} ({})", b.spec.controller.gains_name());
        let lp = format!("{np} ({})", p.spec.controller.gains_name());
        f(&lb, b.result) + &f(&lp, p.result)
    };
    let outcome = both(outcome_html) + &both(glance_html);
    section(&mut out, "outcome", "Outcome", &outcome);
    let figures =
        figures_html(compare_figures) + &figures_html(b.figures) + &figures_html(p.figures);
    section(&mut out, "figures", "Figures", &figures);
    section(
        &mut out,
        "comparison",
        "Comparison",
        &format!("<pre>{}</pre>\n", escape(&rounded(table))),
    );
    section(&mut out, "metrics", "Metrics", &both(metrics_html));
    section(
        &mut out,
        "constraints",
        "Constraints",
        &both(constraints_html),
    );
    folded(&mut out, "settings", "Settings", &settings_html(b.spec));
    folded(
        &mut out,
        "gains",
        "Gains",
        &(gains_html(b.spec) + &gains_html(p.spec)),
    );
    out.push_str("</body>\n</html>\n");
    out
}

/// Write `page` into `file` and give it its final name.
pub fn write_page(mut file: crate::atomic::AtomicFile, page: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    file.write_all(page.as_bytes())?;
    file.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_debug_text_reads_as_fields_with_rounded_numbers() {
        let t =
            rounded("Options { k: Some(0.060000002), yaw: None, v: [1.0, 0.30000000000000004] }");
        assert_eq!(t, "(k: 0.06, yaw: off, v: [1, 0.3])");
        assert_eq!(
            fields(&t),
            [
                ("k".into(), "0.06".into()),
                ("yaw".into(), "off".into()),
                ("v".into(), "[1, 0.3]".into())
            ]
        );
        // Integers and names with digits are left as they are, and so are the parentheses
        // of prose.
        assert_eq!(rounded("motor 12345678 d2 x1.5"), "motor 12345678 d2 x1.5");
        assert_eq!(
            rounded("wind (drawn from the seed)"),
            "wind (drawn from the seed)"
        );
        assert_eq!(
            rounded("y: Some(Yaw { after_s: 0.2110000001, lost: None })"),
            "y: (after_s: 0.211, lost: off)"
        );
    }
}
