use super::*;

fn study(unit: &str, lower: bool, cells: &[(&str, Option<f64>, f64)]) -> Study {
    let mut results = serde_json::Map::new();
    for (c, v, d) in cells {
        results.insert(
            (*c).into(),
            serde_json::to_value(Cell {
                value: *v,
                completed_fraction: *d,
            })
            .unwrap(),
        );
    }
    Study {
        name: "s".into(),
        command: "firmware-sim run".into(),
        metric: "m".into(),
        unit: unit.into(),
        lower_is_better: lower,
        results,
    }
}

/// The better value leads; a figure over fewer completed flights does not beat one over
/// all of them; shares compare alone; equal values and no values lead nobody.
#[test]
fn the_leader_is_the_better_figure_over_as_many_flights() {
    let c = ["a", "b"];
    let s = study("m", true, &[("a", Some(1.0), 1.0), ("b", Some(0.5), 1.0)]);
    assert_eq!(leader(&s, &c), Some("b"));
    let s = study("m", true, &[("a", Some(1.0), 1.0), ("b", Some(0.5), 0.9)]);
    assert_eq!(leader(&s, &c), Some("a"));
    let s = study(
        "m/s",
        false,
        &[("a", Some(1.5), 1.0), ("b", Some(0.5), 1.0)],
    );
    assert_eq!(leader(&s, &c), Some("a"));
    let s = study("%", false, &[("a", Some(0.0), 0.97), ("b", Some(0.0), 0.0)]);
    assert_eq!(leader(&s, &c), None);
    let s = study("m", true, &[("a", None, 0.0), ("b", None, 0.0)]);
    assert_eq!(leader(&s, &c), None);
    let s = study("m", true, &[("a", None, 0.0), ("b", Some(3.0), 1.0)]);
    assert_eq!(leader(&s, &c), Some("b"));
}
