//! Every run config under `hil-configs/` loads into a checked, assembled
//! config, and every signal map under `hil-configs/maps/` compiles.

use std::path::{Path, PathBuf};

use driveline_hil::can::map::compile::VehicleContext;
use driveline_hil::can::map::CompiledMap;

/// Where the signal maps live; everything else under `hil-configs/` is a run config.
const MAPS: &str = "maps";

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("hil-configs is readable") {
        let path = entry.expect("directory entry").path();
        if path.is_dir() && path.file_name().is_some_and(|n| n == MAPS) {
            continue;
        } else if path.is_dir() {
            toml_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

#[test]
fn every_file_under_hil_configs_loads() {
    let mut files = Vec::new();
    toml_files(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs"),
        &mut files,
    );
    assert!(
        files.len() >= 9,
        "expected the paper study at least, found {files:?}"
    );
    for f in &files {
        let cfg = driveline_hil::config::load(f, &[]).unwrap_or_else(|e| panic!("{e}"));
        assert!(!cfg.name.is_empty());
        assert_eq!(cfg.model.modes.rigid_body_modes, 1, "{}", f.display());
    }
}

#[test]
fn embedded_default_is_the_paper_baseline_file() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/paper/baseline.toml");
    let a = driveline_hil::config::load(&file, &[]).unwrap();
    let b = driveline_hil::config::load_embedded(&[]).unwrap();
    assert_eq!(a.model.powertrain, b.model.powertrain);
    assert_eq!(a.scenario, b.scenario);
}

#[test]
fn variations_change_only_what_the_paper_changed() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/paper");
    let base = driveline_hil::config::load(&dir.join("baseline.toml"), &[]).unwrap();
    let lash = driveline_hil::config::load(&dir.join("lash-x2.toml"), &[]).unwrap();
    for (a, b) in base
        .model
        .powertrain
        .meshes
        .iter()
        .zip(&lash.model.powertrain.meshes)
    {
        assert_eq!(b.lash_m, 2.0 * a.lash_m);
        assert_eq!(a.stiffness_n_per_m, b.stiffness_n_per_m);
    }
    assert_eq!(
        base.model.powertrain.coordinates,
        lash.model.powertrain.coordinates
    );
    assert_eq!(base.scenario, lash.scenario);
    let damp = driveline_hil::config::load(&dir.join("damping-10.toml"), &[]).unwrap();
    assert_eq!(damp.model.powertrain.damping_ratios[0], 0.10);
    assert_eq!(
        damp.model.powertrain.damping_ratios[1..],
        base.model.powertrain.damping_ratios[1..]
    );
    let tip = driveline_hil::config::load(&dir.join("tip-period-x2.toml"), &[]).unwrap();
    let (bp, tp) = (
        base.scenario.mean_torque.points(),
        tip.scenario.mean_torque.points(),
    );
    assert_eq!(bp.len(), tp.len());
    for (b, t) in bp.iter().zip(tp) {
        assert_eq!(b.1, t.1, "same torque levels");
        assert!((t.0 - (0.1 + 2.0 * (b.0 - 0.1).max(0.0))).abs() < 1e-12 || b.0 <= 0.1);
    }
}

#[test]
fn every_map_under_hil_configs_maps_compiles_or_names_a_dbc_from_outside() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("hil-configs")
        .join(MAPS);
    let mut compiled = 0;
    let mut outside = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("hil-configs/maps is readable") {
        let path = entry.expect("directory entry").path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        match CompiledMap::load(
            &path,
            VehicleContext {
                tyre_radius_m: 0.31,
            },
        ) {
            Ok(c) => {
                assert!(
                    c.warnings.is_empty(),
                    "{}: {:?}",
                    path.display(),
                    c.warnings
                );
                compiled += 1;
            }
            // An OEM DBC is not copied into the repository (tests/can_map_opendbc.rs
            // and tests/node_oem_map.rs compile the VW MQB and Toyota maps against
            // opendbc's); everything else must compile.
            Err(e)
                if e.errors.len() == 1
                    && e.errors[0].object == "dbc"
                    && e.errors[0].reason.contains("is neither next to the map") =>
            {
                outside.push(path.display().to_string());
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert!(compiled >= 1, "our own map compiles");
    outside.sort();
    let names: Vec<&str> = outside
        .iter()
        .filter_map(|p| Path::new(p).file_name()?.to_str())
        .collect();
    // (They compile too where DRIVELINE_DBC_PATH names opendbc's DBCs.)
    assert!(
        names
            .iter()
            .all(|n| ["toyota_prius.toml", "vw_mqb.toml"].contains(n)),
        "only the opendbc maps may name a DBC from outside: {names:?}"
    );
}

#[test]
fn a_config_extending_a_bench_elsewhere_finds_the_benchs_map() {
    // A user's own file beside nothing, extending the shipped MQB bench: the
    // bench's `can_map = "../maps/vw_mqb.toml"` is the bench's, not the user's.
    let dir = tempfile::tempdir().unwrap();
    let bench = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/bench/vw_mqb.toml");
    let mine = dir.path().join("mine.toml");
    std::fs::write(
        &mine,
        format!(
            "extends = {:?}\n[node]\ncan = \"can0\"\n",
            bench.to_string_lossy()
        ),
    )
    .unwrap();
    let cfg = driveline_hil::config::load(&mine, &[]).unwrap();
    let map = cfg.node.can_map.expect("the bench's map");
    assert_eq!(
        map.canonicalize().unwrap(),
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("hil-configs/maps/vw_mqb.toml")
            .canonicalize()
            .unwrap()
    );
    // Its own relative map wins, relative to itself.
    std::fs::write(
        &mine,
        format!(
            "extends = {:?}\n[node]\ncan_map = \"maps/other.toml\"\n",
            bench.to_string_lossy()
        ),
    )
    .unwrap();
    let cfg = driveline_hil::config::load(&mine, &[]).unwrap();
    assert_eq!(
        cfg.node.can_map.unwrap(),
        dir.path().join("maps/other.toml")
    );
}
