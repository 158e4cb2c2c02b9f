//! Assembly of small chains with known answers, the modal table against Table 1,
//! and the modal damping matrix reproducing its ratios.

use driveline_hil::offline::report::PAPER_TABLE_1;
use driveline_hil::plant::model::{Coordinate, Mesh, Model, Powertrain, Shaft};
use nalgebra::DMatrix;

fn coord(name: &str, i: f64) -> Coordinate {
    Coordinate {
        name: name.into(),
        inertia_kg_m2: i,
    }
}

fn chain(coords: Vec<Coordinate>, shafts: Vec<Shaft>, meshes: Vec<Mesh>, xi: f64) -> Powertrain {
    let n = coords.len();
    Powertrain {
        coordinates: coords,
        shafts,
        meshes,
        clutches: vec![],
        converters: vec![],
        damping_ratios: vec![xi; n - 1],
        engine_coordinate: 0,
        harmonics: vec![],
        road_load_coordinate: n - 1,
        road_load_nm: 0.0,
        loads: Default::default(),
        gearbox: None,
        gear_state: None,
    }
}

fn shaft(a: usize, b: usize, k: f64) -> Shaft {
    Shaft {
        name: format!("s{a}{b}"),
        a,
        b,
        stiffness_nm_per_rad: k,
    }
}

#[test]
fn two_inertias_on_a_shaft_have_the_textbook_frequency() {
    let (i1, i2, k) = (0.5, 2.0, 1000.0);
    let m = Model::new(chain(
        vec![coord("a", i1), coord("b", i2)],
        vec![shaft(0, 1, k)],
        vec![],
        0.0,
    ))
    .unwrap();
    assert_eq!(m.k_full, DMatrix::from_row_slice(2, 2, &[k, -k, -k, k]));
    let w = (k * (1.0 / i1 + 1.0 / i2)).sqrt();
    let f = m.modes.modes[0].frequency_hz;
    assert!(
        (f - w / (2.0 * std::f64::consts::PI)).abs() < 1e-9 * f,
        "{f}"
    );
    assert_eq!(m.modes.rigid_body_modes, 1);
}

#[test]
fn gear_pair_adds_the_mesh_stiffness_block_and_referred_inertia() {
    let (r1, r2, km) = (0.05, 0.15, 4e8);
    let (i1, i2) = (0.01, 0.09);
    let mesh = Mesh {
        name: "g".into(),
        driving: 0,
        driven: 1,
        r_driving_m: r1,
        r_driven_m: r2,
        stiffness_n_per_m: km,
        lash_m: 0.001,
        contact_damping_n_s_per_m: 0.0,
        transmission_error: None,
    };
    let m = Model::new(chain(
        vec![coord("p", i1), coord("w", i2)],
        vec![],
        vec![mesh],
        0.0,
    ))
    .unwrap();
    let want = DMatrix::from_row_slice(
        2,
        2,
        &[km * r1 * r1, -km * r1 * r2, -km * r1 * r2, km * r2 * r2],
    );
    assert!((&m.k_full - want).abs().max() < 1e-6);
    assert!(m.k_shafts.abs().max() == 0.0);
    // Geared speeds: the driven gear turns r1/r2 as fast.
    assert!((m.rigid_shape[1] - r1 / r2).abs() < 1e-15);
    // ω² = k (r1²/I1 + r2²/I2).
    let w = (km * (r1 * r1 / i1 + r2 * r2 / i2)).sqrt();
    let f = m.modes.modes[0].frequency_hz * 2.0 * std::f64::consts::PI;
    assert!((f - w).abs() < 1e-9 * w);
}

#[test]
fn branch_legs_assemble_like_parallel_shafts() {
    // A diff case feeding two wheels: two legs from coordinate 0.
    let p = chain(
        vec![coord("case", 0.1), coord("left", 1.0), coord("right", 1.0)],
        vec![shaft(0, 1, 500.0), shaft(0, 2, 700.0)],
        vec![],
        0.02,
    );
    let m = Model::new(p).unwrap();
    assert_eq!(m.k_full[(0, 0)], 1200.0);
    assert_eq!(m.k_full[(1, 2)], 0.0);
    assert_eq!(m.modes.modes.len(), 2);
}

#[test]
fn a_coordinate_without_elements_is_rejected() {
    let p = chain(
        vec![coord("a", 1.0), coord("b", 1.0), coord("c", 1.0)],
        vec![shaft(0, 1, 1.0)],
        vec![],
        0.0,
    );
    let err = Model::new(p).unwrap_err().to_string();
    assert!(
        err.contains("`c`") && err.contains("not connected"),
        "{err}"
    );
}

#[test]
fn baseline_modes_match_table_1_within_one_percent() {
    let cfg = driveline_hil::config::load_embedded(&[]).unwrap();
    let modes = &cfg.model.modes;
    assert_eq!(modes.rigid_body_modes, 1);
    assert_eq!(modes.modes.len(), 9);
    for (m, &(f, xi)) in modes.modes.iter().zip(&PAPER_TABLE_1) {
        let err = (m.damped_frequency_hz - f).abs() / f;
        assert!(err < 0.01, "{} Hz vs Table 1 {f} Hz", m.damped_frequency_hz);
        // Ratios read back from the state-space eigenvalues.
        assert!(
            (m.damping_ratio - xi).abs() < 1e-6,
            "zeta {} vs {xi}",
            m.damping_ratio
        );
        // f_d = f_n sqrt(1 − ζ²).
        let fd = m.frequency_hz * (1.0 - xi * xi).sqrt();
        assert!((m.damped_frequency_hz - fd).abs() < 1e-6 * fd);
    }
}

#[test]
fn modal_damping_matrix_is_diagonal_in_the_modes_and_leaves_rigid_motion_undamped() {
    let cfg = driveline_hil::config::load_embedded(&[]).unwrap();
    let m = &cfg.model;
    let c = &m.damping;
    assert!(
        (c - c.transpose()).abs().max() < 1e-9 * c.abs().max(),
        "C symmetric"
    );
    // C u = 0 for the rigid-body shape.
    let cu = c * &m.rigid_shape;
    assert!(
        cu.abs().max() < 1e-9 * c.abs().max(),
        "rigid mode damped: {cu}"
    );
    // ψᵢᵀ C ψⱼ = 2 ζ ω δᵢⱼ for the mass-normalised shapes.
    let ratios = &m.powertrain.damping_ratios;
    for (i, mi) in m.modes.modes.iter().enumerate() {
        let psi_i = nalgebra::DVector::from_column_slice(&mi.shape);
        for (j, mj) in m.modes.modes.iter().enumerate() {
            let psi_j = nalgebra::DVector::from_column_slice(&mj.shape);
            let v = psi_i.dot(&(c * &psi_j));
            let want = if i == j {
                2.0 * ratios[i] * 2.0 * std::f64::consts::PI * mi.frequency_hz
            } else {
                0.0
            };
            let scale = 2.0
                * ratios[i.max(j)]
                * 2.0
                * std::f64::consts::PI
                * mi.frequency_hz.max(mj.frequency_hz);
            assert!((v - want).abs() < 1e-6 * scale, "({i},{j}): {v} vs {want}");
        }
    }
}

#[test]
fn damping_variation_changes_only_the_first_mode() {
    let base = driveline_hil::config::load_embedded(&[]).unwrap();
    let ten = driveline_hil::config::load_embedded(&[driveline_hil::config::Override {
        name: "damping.first_mode".into(),
        value: "0.1".into(),
    }])
    .unwrap();
    assert!((ten.model.modes.modes[0].damping_ratio - 0.1).abs() < 1e-9);
    for (a, b) in base
        .model
        .modes
        .modes
        .iter()
        .zip(&ten.model.modes.modes)
        .skip(1)
    {
        assert!((a.damping_ratio - b.damping_ratio).abs() < 1e-9);
    }
}

#[test]
fn steady_state_loads_both_drive_flanks_and_balances_the_cruise() {
    let cfg = driveline_hil::config::load_embedded(&[]).unwrap();
    let m = &cfg.model;
    let (theta, omega) = m
        .steady_state(30.0, cfg.initial_engine_speed_rad_s)
        .unwrap();
    for mesh in &m.powertrain.meshes {
        let x = mesh.x_rel_m(&theta);
        assert!(
            x > 0.5 * mesh.lash_m,
            "{} not on the drive flank: {x}",
            mesh.name
        );
        // Mesh force carries the torque: 30 N m / r_sun on the transmission mesh.
        let f = mesh.force_n(x);
        assert!(f > 0.0);
    }
    let f_tr = m.powertrain.meshes[0].force_n(m.powertrain.meshes[0].x_rel_m(&theta));
    assert!(
        (f_tr * m.powertrain.meshes[0].r_driving_m - 30.0).abs() < 1e-6,
        "{f_tr}"
    );
    // Geared speeds: 1500 rpm / 1.5 / 3.518 at the wheel.
    let wheel_rpm = omega[9] * 30.0 / std::f64::consts::PI;
    assert!(
        (wheel_rpm - 1500.0 / 1.5 / 3.518).abs() < 1e-6,
        "{wheel_rpm}"
    );
}
