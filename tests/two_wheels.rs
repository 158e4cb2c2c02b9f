//! Two driven wheels (issue 15 item 5): the paper's vehicle with one
//! coordinate per wheel keeps Table 1 and adds the modes of the two sides
//! moving against each other, which only an asymmetric load excites.

use std::path::{Path, PathBuf};

use driveline_hil::config::{self, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions};

fn two_wheels() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/two-wheels.toml")
}

fn load(extra: &str) -> (tempfile::TempDir, RunConfig) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(two_wheels()).unwrap();
    // Replace the scenario's brake table by `extra` (or keep it when empty).
    let text = if extra.is_empty() {
        text
    } else {
        let cut = text.find("[scenario.brake_torque_nm]").unwrap();
        let rest = &text[cut..];
        let end = rest.find("\n\n").map_or(text.len(), |e| cut + e);
        format!("{}{extra}{}", &text[..cut], &text[end..])
    };
    let p = dir.path().join("v.toml");
    std::fs::write(&p, text).unwrap();
    let cfg = config::load(&p, &[]).unwrap_or_else(|e| panic!("{e}"));
    (dir, cfg)
}

/// The two frequencies, Hz, of one side moving against the other with the
/// crown at rest: hub `i_h` on the half-shaft `k_s` (to the crown) and the
/// tyre `k_t` (to the vehicle half `i_v`), from `det(K − ω² M) = 0`.
fn antisymmetric_hz(i_h: f64, i_v: f64, k_s: f64, k_t: f64) -> (f64, f64) {
    // (k_s + k_t − i_h λ)(k_t − i_v λ) − k_t² = 0.
    let a = i_h * i_v;
    let b = -((k_s + k_t) * i_v + k_t * i_h);
    let c = k_s * k_t;
    let disc = (b * b - 4.0 * a * c).sqrt();
    let (l1, l2) = ((-b - disc) / (2.0 * a), (-b + disc) / (2.0 * a));
    let hz = |l: f64| l.sqrt() / (2.0 * std::f64::consts::PI);
    (hz(l1), hz(l2))
}

#[test]
fn table_1_stays_and_two_side_modes_join_it() {
    let (_d, cfg) = load("");
    let base = config::load_embedded(&[]).unwrap();
    let freqs = |c: &RunConfig| -> Vec<f64> {
        c.model.modes.modes.iter().map(|m| m.frequency_hz).collect()
    };
    let (two, one) = (freqs(&cfg), freqs(&base));
    assert_eq!(two.len(), one.len() + 2);
    // Every mode of the lumped model is a mode of the split one (the sides in phase).
    for f in &one {
        assert!(
            two.iter().any(|g| (g - f).abs() <= 1e-9 * f),
            "{f} Hz of the lumped model is missing from {two:?}"
        );
    }
    // The two others are the sides against each other, with the crown still.
    let (lo, hi) = antisymmetric_hz(1.9915, 68.7, 5000.0, 71750.0);
    for want in [lo, hi] {
        assert!(
            two.iter().any(|g| (g - want).abs() <= 1e-9 * want),
            "{want} Hz missing from {two:?}"
        );
    }
    assert!((lo - 1.296).abs() < 0.001, "{lo}");
    // The lowest mode is the new one, and it moves the vehicle halves, not the meshes.
    let m0 = &cfg.model.modes.modes[0];
    assert!((m0.frequency_hz - lo).abs() <= 1e-9 * lo);
    let crown = cfg.model.powertrain.coordinate_index("crown").unwrap();
    assert!(m0.shape[crown].abs() < 1e-9 * m0.shape.iter().fold(0.0_f64, |a, v| a.max(v.abs())));
    // Its damping ratio is the one the config gives it (2 %).
    assert!(
        (m0.damping_ratio - 0.02).abs() < 1e-6,
        "{}",
        m0.damping_ratio
    );
}

#[test]
fn only_an_asymmetric_brake_makes_the_sides_ring_at_the_side_mode() {
    let side = |cfg: &RunConfig, r: &sim::SimResult| -> (Vec<f64>, Vec<f64>) {
        let tr = r.trace.as_ref().unwrap();
        let p = &cfg.model.powertrain;
        let (l, rr) = (
            p.coordinate_index("left_vehicle").unwrap(),
            p.coordinate_index("right_vehicle").unwrap(),
        );
        let n = tr.coordinates.len();
        let d = (0..tr.len())
            .map(|k| tr.omega_rad_s[k * n + l] - tr.omega_rad_s[k * n + rr])
            .collect();
        (tr.t_s.clone(), d)
    };
    // The config's scenario: 300 N·m on the left wheel alone from 0.5 to 1.55 s.
    let (_d1, left) = load("");
    let r = sim::run(&left, SimOptions { decimate: 10 }).unwrap();
    let (t, d) = side(&left, &r);
    let zc: Vec<f64> = (1..d.len())
        .filter(|&i| t[i] > 1.6 && (d[i - 1] < 0.0) != (d[i] < 0.0))
        .map(|i| t[i])
        .collect();
    assert!(zc.len() >= 5, "{zc:?}");
    let f = (zc.len() - 1) as f64 / 2.0 / (zc[zc.len() - 1] - zc[0]);
    let want = left.model.modes.modes[0].frequency_hz;
    assert!((f - want).abs() < 0.01 * want, "{f} Hz vs {want} Hz");
    let swing = d.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    assert!(swing > 0.1, "{swing} rad/s");
    // The same torque on both wheels (the total, by the brakes' shares) leaves the sides together.
    let (_d2, both) = load(
        "brake_torque_nm = [[0.0, 0.0], [0.5, 0.0], [0.55, 300.0], [1.5, 300.0], [1.55, 0.0]]\n",
    );
    let rb = sim::run(&both, SimOptions { decimate: 10 }).unwrap();
    let (_, db) = side(&both, &rb);
    let swing_b = db.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    assert!(swing_b < 1e-9 * swing.max(1.0) + 1e-9, "{swing_b} rad/s");
}
