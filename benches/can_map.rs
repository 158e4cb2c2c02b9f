//! What the CAN side of a signal map costs per 1 ms frame, next to the
//! solver's 100 steps of the same frame, side by side in one run.
//!
//! ```text
//! cargo bench --bench can_map
//! DRIVELINE_DBC_PATH=…/opendbc/dbc cargo bench --bench can_map   # with the VW MQB map
//! ```
//!
//! For each map: one "cycle" is every sent message's every page encoded
//! (counter and checksum included) plus every received message decoded, the
//! most a frame ever does (in a frame only the messages due are sent).
//! Nanoseconds per cycle, median of 25 repetitions of 10 000 cycles (min in
//! brackets); then 100 trapezoidal steps of the paper baseline (one frame at
//! h = 10 µs) the same way. The MQB map's DBC comes from `DRIVELINE_DBC_PATH`
//! or the opendbc venv the tests build (`target/tmp/opendbc-venv`); without
//! it that row says so.
//!
//! Under `cargo test --all-targets` (no `--bench`) one short repetition of
//! each, as a smoke test.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use driveline_hil::can::map::compile::{VehicleContext, DBC_PATH_ENV};
use driveline_hil::can::map::{CompiledMap, RxState};
use driveline_hil::can::signal::MAX_PAYLOAD_LEN;
use driveline_hil::config;
use driveline_hil::plant::solver::Stepper;
use driveline_hil::quantity::{Command, CommandValues, Quantity, QuantityValues};

const BENCH_REPS: usize = 25;
const CYCLES: u32 = 10_000;

fn median_min(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

/// ns per cycle of `map`.
fn map_cycle(map: &CompiledMap, reps: usize, cycles: u32) -> (f64, f64, usize, usize) {
    let mut values = QuantityValues::default();
    for q in Quantity::ALL {
        values.set(
            q,
            q.operating_range()
                .map_or(1.0, |(lo, hi)| 0.4 * lo + 0.6 * hi),
        );
    }
    let mut commands = CommandValues::default();
    for c in Command::ALL {
        commands.set(c, 1.0);
    }
    // The received frames, encoded once: decoding is what the node does.
    let mut rx_frames = Vec::new();
    for m in &map.rx {
        let frames: Vec<Vec<u8>> = (0..cycles)
            .map(|c| {
                let mut d = [0u8; MAX_PAYLOAD_LEN];
                let len = usize::from(m.encode(&commands, c, &mut d));
                d[..len].to_vec()
            })
            .collect();
        rx_frames.push(frames);
    }
    let frames_per_cycle: usize =
        map.tx.iter().map(|m| m.pages.len()).sum::<usize>() + map.rx.len();
    let mut times = Vec::new();
    for _ in 0..reps {
        let mut states = vec![RxState::default(); map.rx.len()];
        let mut data = [0u8; MAX_PAYLOAD_LEN];
        let mut out = CommandValues::default();
        let t0 = Instant::now();
        for c in 0..cycles {
            for m in &map.tx {
                for page in 0..m.pages.len() {
                    black_box(m.encode(page, black_box(&values), c, &mut data));
                }
            }
            for ((m, frames), state) in map.rx.iter().zip(&rx_frames).zip(states.iter_mut()) {
                let _ = black_box(m.decode(&frames[c as usize], state, &mut out));
            }
        }
        times.push(t0.elapsed().as_nanos() as f64 / f64::from(cycles));
    }
    let (med, min) = median_min(times);
    (med, min, frames_per_cycle, map.tx.len() + map.rx.len())
}

fn main() -> anyhow::Result<()> {
    let bench = std::env::args().any(|a| a == "--bench");
    let (reps, cycles) = if bench {
        (BENCH_REPS, CYCLES)
    } else {
        (1, 200)
    };
    let vehicle = VehicleContext {
        tyre_radius_m: 0.31,
    };
    println!("# CAN side per 1 ms frame, median of {reps} × {cycles} cycles (min)\n");
    println!("| what | messages | frames | ns per cycle | per frame |");
    println!("|---|---|---|---|---|");
    let builtin = CompiledMap::builtin(vehicle)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .map;
    let (med, min, frames, msgs) = map_cycle(&builtin, reps, cycles);
    println!(
        "| default map (`driveline-hil.toml`) | {msgs} | {frames} | {med:.0} ({min:.0}) | {:.0} |",
        med / frames as f64
    );

    if std::env::var_os(DBC_PATH_ENV).is_none() {
        let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/tmp/opendbc-venv/lib");
        let found = std::fs::read_dir(&venv)
            .ok()
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path().join("site-packages/opendbc/dbc"))
            .find(|p| p.is_dir());
        if let Some(dir) = found {
            std::env::set_var(DBC_PATH_ENV, dir);
        }
    }
    let mqb = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/maps/vw_mqb.toml");
    match CompiledMap::load(&mqb, vehicle) {
        Ok(c) => {
            let (med, min, frames, msgs) = map_cycle(&c.map, reps, cycles);
            println!("| VW MQB map (`vw_mqb.toml`, CRC-8H2F with magic bytes) | {msgs} | {frames} | {med:.0} ({min:.0}) | {:.0} |", med / frames as f64);
        }
        Err(e) => println!(
            "| VW MQB map | – | – | not run: {} | – |",
            e.errors.first().map_or(String::new(), |e| e.reason.clone())
        ),
    }

    // The solver's share of the same frame: 100 steps at 10 µs.
    let cfg = config::load_embedded(&[])?;
    let torque = cfg.scenario.mean_torque.at(0.0);
    let mut times = Vec::new();
    for _ in 0..reps {
        let mut s = Stepper::new(&cfg.model, cfg.solver)?;
        let (theta, omega) = cfg
            .model
            .steady_state(torque, cfg.initial_engine_speed_rad_s)?;
        s.set_state(&theta, &omega, torque, 0)?;
        let frames = cycles / 10;
        let t0 = Instant::now();
        for _ in 0..frames {
            for _ in 0..100 {
                black_box(s.step(black_box(torque)));
            }
        }
        times.push(t0.elapsed().as_nanos() as f64 / f64::from(frames));
    }
    let (med, min) = median_min(times);
    println!("| solver: 100 trapezoidal steps (1 ms at h = 10 µs), paper baseline | – | – | {med:.0} ({min:.0}) | – |");
    Ok(())
}
