//! `config::Prepared`: a config parsed once and loaded under many override
//! sets gives exactly what a fresh `load_or_embedded` gives per set, and
//! assembles one model per distinct powertrain, not one per point.

use std::path::Path;

use driveline_hil::config::{self, Override, Prepared};

fn set(name: &str, value: &str) -> Override {
    Override {
        name: name.into(),
        value: value.into(),
    }
}

/// Every point of `values` over `param` (under `base`), through one
/// [`Prepared`], equals a fresh load, field by field as `Debug` prints them
/// (every float to its last bit, every matrix entry of the model). Returns
/// the models the prepared config assembled.
fn same_as_fresh(path: Option<&Path>, base: &[Override], param: &str, values: &[&str]) -> usize {
    let prepared = Prepared::read_or_embedded(path).unwrap();
    for v in values {
        let mut o = base.to_vec();
        o.push(set(param, v));
        let cached = prepared.load(&o).unwrap();
        let fresh = config::load_or_embedded(path, &o).unwrap();
        assert_eq!(format!("{cached:#?}"), format!("{fresh:#?}"), "{param}={v}");
    }
    prepared.models_assembled()
}

#[test]
fn a_scenario_grid_assembles_the_model_once_and_equals_fresh_loads() {
    let rates = ["200.0", "1000.0", "1692.3", "5000.0", "20000.0"];
    let n = same_as_fresh(None, &[], "scenario.tip.rise_rate_nm_per_s", &rates);
    assert_eq!(n, 1, "one powertrain, one assembly");
    // A file that extends another, with a gearbox (every gear checked once).
    let six = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/hil-configs/vehicle/six-speed.toml"
    ));
    let n = same_as_fresh(Some(six), &[], "scenario.tip.rise_rate_nm_per_s", &rates);
    assert_eq!(n, 1);
    // Solver and clunk settings are not the model's either.
    let n = same_as_fresh(None, &[], "clunk.merge_window_s", &["0.001", "0.002"]);
    assert_eq!(n, 1);
}

#[test]
fn a_model_grid_assembles_one_model_per_value_and_equals_fresh_loads() {
    let lash = ["0.0005", "0.001", "0.002", "0.001"];
    let n = same_as_fresh(None, &[], "elements.transmission.lash_m", &lash);
    assert_eq!(
        n, 3,
        "three distinct lashes, the repeated one from the cache"
    );
    let k = ["5000.0", "8000.0"];
    let n = same_as_fresh(
        None,
        &[set("scenario.duration_s", "0.5")],
        "elements.propshaft.stiffness_nm_per_rad",
        &k,
    );
    assert_eq!(n, 2);
    // 0.0 and -0.0 compare equal but are different inputs: no shared model.
    let n = same_as_fresh(None, &[], "elements.transmission.lash_m", &["0.0", "-0.0"]);
    assert_eq!(n, 2);
}

#[test]
fn a_prepared_config_gives_the_errors_of_a_fresh_load() {
    let prepared = Prepared::embedded().unwrap();
    for o in [
        vec![set("elements.transmission.lash_m", "-1.0")],
        vec![set("scenario.tip.rise_rate_nm_per_s", "0.0")],
        vec![set("elements", "3")],
        vec![set("elements.transmission.lash_m.x", "1")],
    ] {
        let a = prepared.load(&o).unwrap_err().to_string();
        let b = config::load_embedded(&o).unwrap_err().to_string();
        assert_eq!(a, b);
    }
    // A failed point leaves the next one unharmed.
    assert!(prepared
        .load(&[set("elements.transmission.lash_m", "0.002")])
        .is_ok());
    let missing = Path::new("no/such/config.toml");
    assert_eq!(
        Prepared::read(missing).unwrap_err().to_string(),
        config::load(missing, &[]).unwrap_err().to_string()
    );
}
