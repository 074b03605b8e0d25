//! The flight review page: parsed as a browser would (html5ever, through `scraper`), every
//! section and every figure is there, nothing is fetched from elsewhere, and a lost flight
//! says where and why.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};
use scraper::{Html, Selector};
use std::path::PathBuf;

fn page(args: &[&str], name: &str) -> (u8, Html) {
    let dir = std::env::temp_dir().join(format!("bctt-review-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path: PathBuf = dir.join(name);
    let mut all = vec!["firmware-sim"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--report", path.to_str().unwrap()]);
    let cli = Cli::try_parse_from(all).unwrap();
    let code = execute(&cli, &mut Vec::new());
    let html = std::fs::read_to_string(&path).unwrap();
    (code, Html::parse_document(&html))
}

fn select<'a>(doc: &'a Html, css: &str) -> Vec<scraper::ElementRef<'a>> {
    doc.select(&Selector::parse(css).unwrap()).collect()
}

fn text(e: &scraper::ElementRef) -> String {
    e.text().collect::<Vec<_>>().join("")
}

/// Every section, the figures by their `--plots` names, an inline SVG in each, and no
/// resource from anywhere else.
fn check_page(doc: &Html, figures: &[String]) {
    for id in [
        "outcome",
        "settings",
        "gains",
        "metrics",
        "constraints",
        "figures",
    ] {
        assert_eq!(
            select(doc, &format!("section#{id}")).len(),
            1,
            "section {id}"
        );
    }
    for f in figures {
        let fig = select(doc, &format!("figure#fig-{f}"));
        assert_eq!(fig.len(), 1, "figure {f}");
        let svg = fig[0].select(&Selector::parse("svg").unwrap()).count();
        assert_eq!(svg, 1, "figure {f} has its SVG inline");
        assert!(!text(&fig[0]).trim().is_empty(), "figure {f} has a caption");
    }
    assert_eq!(select(doc, "figure").len(), figures.len());
    // The page opens on the flight: the outcome, then the figures, the path first; the settings
    // and the gains folded away at the end, and no Debug text of a struct anywhere.
    let order: Vec<String> = select(doc, "section")
        .iter()
        .map(|s| s.value().attr("id").unwrap_or("").to_owned())
        .collect();
    assert_eq!(order[0], "outcome", "{order:?}");
    assert_eq!(order[1], "figures", "{order:?}");
    let first = select(doc, "figure")[0]
        .value()
        .attr("id")
        .unwrap_or("")
        .to_owned();
    assert!(
        first.ends_with("_errors") || first.ends_with("_path3d"),
        "{first}"
    );
    for id in ["settings", "gains"] {
        assert_eq!(
            select(doc, &format!("section#{id} > details > summary")).len(),
            1,
            "{id}"
        );
        assert!(order.iter().position(|o| o == id) > order.iter().position(|o| o == "constraints"));
    }
    let all = text(&select(doc, "body")[0]);
    for dump in [" { ", "Some(", "FaultSpec", "Options"] {
        assert!(!all.contains(dump), "a Debug text on the page: `{dump}`");
    }
    assert!(select(doc, "script, link, img, iframe, object").is_empty());
    let fetched: Vec<_> = select(doc, "[src], [href]")
        .iter()
        .map(|e| e.html())
        .collect();
    assert!(fetched.is_empty(), "resources fetched: {fetched:?}");
}

const FLIGHT: [&str; 7] = [
    "path3d", "states", "errors", "euler", "rates", "speeds", "voltages",
];

fn names(tag: &str) -> Vec<String> {
    FLIGHT.iter().map(|f| format!("{tag}_{f}")).collect()
}

#[test]
fn a_run_page_has_every_setting_metric_and_figure() {
    let (code, doc) = page(
        &["run", "--duration", "25", "--no-disturbances"],
        "run.html",
    );
    assert_eq!(code, 0);
    // The default, `robust-id`, identifies C_e and k itself: the page draws them.
    let mut figures = names("bcttc");
    figures.push("bcttc_identified".into());
    check_page(&doc, &figures);
    let outcome = text(&select(&doc, "section#outcome")[0]);
    assert!(outcome.contains("completed"), "{outcome}");
    let settings = text(&select(&doc, "section#settings")[0]);
    for key in [
        "scenario",
        "gains",
        "disturbance phases",
        "faults",
        "seed",
        "control rate",
        "duration",
        "sensors",
    ] {
        assert!(settings.contains(key), "settings name {key}");
    }
    let gains = text(&select(&doc, "section#gains")[0]);
    assert!(gains.contains("Theorem 1 certificate holds"), "{gains}");
    // 25 s flown: the after-20 s figure is a number.
    let metrics = text(&select(&doc, "section#metrics")[0]);
    assert!(!metrics.contains('—'), "{metrics}");
}

#[test]
fn a_lost_flight_says_where_and_has_no_after_20_s_figure() {
    let (code, doc) = page(
        &["run", "--gains", "paper", "--no-disturbances"],
        "lost.html",
    );
    assert_eq!(code, 1);
    check_page(&doc, &names("bcttc"));
    // The page gives the time of the loss the run reports (1.892 s for this flight), to the
    // millisecond, in the outcome and in what the metrics cover.
    let cli = Cli::try_parse_from([
        "firmware-sim",
        "run",
        "--gains",
        "paper",
        "--no-disturbances",
        "--json",
    ])
    .unwrap();
    let mut out = Vec::new();
    assert_eq!(execute(&cli, &mut out), 1);
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let lost = v["diverged_at_s"].as_f64().unwrap();
    assert!(lost > 0.0 && lost < 100.0, "{v}");
    let outcome = text(&select(&doc, "section#outcome")[0]);
    assert!(
        outcome.contains(&format!("lost at t = {lost:.3} s")),
        "{outcome}"
    );
    let metrics = text(&select(&doc, "section#metrics")[0]);
    assert_eq!(metrics.matches('—').count(), 4, "{metrics}");
    assert!(
        metrics.contains(&format!("cover the {lost:.3} s flown")),
        "{metrics}"
    );
}

#[test]
fn a_compare_page_has_both_flights_and_the_comparison() {
    let (code, doc) = page(&["compare", "--duration", "5"], "compare.html");
    assert_eq!(code, 0);
    let mut figures = vec![
        "compare_errors".to_owned(),
        "compare_pd_rotor_squares".into(),
    ];
    figures.extend(names("bcttc"));
    figures.push("bcttc_identified".into());
    figures.extend(names("pd"));
    check_page(&doc, &figures);
    let cmp = text(&select(&doc, "section#comparison")[0]);
    // The PD is lost at 1.888 s with every disturbance: no ratio over unequal flights.
    assert!(cmp.contains("PD lost at 1.888 s"), "{cmp}");
    assert!(
        cmp.contains("no ratio over flights of different length"),
        "{cmp}"
    );
}

#[test]
fn an_unwritable_report_path_fails_before_the_flight() {
    let cli = Cli::try_parse_from(["firmware-sim", "run", "--report", "/nonexistent-dir/r.html"])
        .unwrap();
    assert_eq!(execute(&cli, &mut Vec::new()), 2);
}
