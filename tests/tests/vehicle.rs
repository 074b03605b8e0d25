//! The consistent vehicle is written twice: in f32 for the controller
//! (`bctt_core::NominalModel::consistent`, no_std, what the firmware and the board image fly)
//! and in f64 for the plant (`plant::Params::consistent`). This holds the two equal, field by
//! field, so that neither can move alone.

use bctt_core::NominalModel;
use firmware_sim::spec::nominal_from;
use plant::Params;

#[test]
fn the_controllers_vehicle_is_the_plants_to_the_f32() {
    let from_plant = nominal_from(&Params::consistent());
    let own = NominalModel::consistent();
    // `n = eta (k + c / w^m)` is computed in each precision: the f32 one may land one ulp
    // from the f64 one rounded; every other field is a typed-in figure and must agree exactly.
    let ulps = (own.n.to_bits() as i64 - from_plant.n.to_bits() as i64).abs();
    assert!(
        ulps <= 1,
        "n: {} against {} ({ulps} ulp)",
        own.n,
        from_plant.n
    );
    assert_eq!(
        NominalModel {
            n: from_plant.n,
            ..own
        },
        from_plant
    );
}

/// The derived figures the docs quote agree too: hover speeds and voltage.
#[test]
fn the_hover_of_the_two_vehicles_agrees() {
    let p = Params::consistent();
    let d = p.derived();
    let h = NominalModel::consistent().hover();
    assert!(
        (f64::from(h.w) / d.hover_w - 1.0).abs() < 1e-6,
        "{} {}",
        h.w,
        d.hover_w
    );
    assert!(
        (f64::from(h.we) / d.hover_we - 1.0).abs() < 1e-6,
        "{} {}",
        h.we,
        d.hover_we
    );
}
