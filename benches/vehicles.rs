//! Cost of a real-time frame per vehicle, and of preparing a gearbox's steppers.
//!
//! ```text
//! cargo bench --bench vehicles
//! ```
//!
//! For each vehicle of `hil-configs/`, the compute of one 1 ms frame (100
//! solver steps of the drivetrain, with the clunk detector) over the
//! config's scenario: median, 99th percentile and maximum in µs, the
//! vehicles round-robin so that a load change on a shared machine hits each
//! alike. The gearbox car is measured twice: over its whole run and over the
//! frames of its 2-3 shift alone (both meshes, the lock-up clutch and both
//! shift clutches as rows, beside the converter's forcing), which is the
//! figure that issue 15 item 8 asks to stay under 10 % of the frame. Then
//! the time to prepare the drivetrain (one stepper per gear state).

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use driveline_hil::config::{self, RunConfig};
use driveline_hil::plant::clunk::ClunkDetector;
use driveline_hil::plant::drivetrain::Drivetrain;

/// Repetitions of each run under `cargo bench`.
const BENCH_REPS: usize = 15;
const STEPS_PER_FRAME: u64 = 100;

/// Frame computes of one run of `cfg`'s scenario, µs, and those of the shift's frames.
fn frames(cfg: &RunConfig) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
    let model = &cfg.model;
    let profile = &cfg.scenario.mean_torque;
    let mut dt = Drivetrain::new(model, cfg.solver)?;
    let (theta, omega) = model.steady_state(profile.at(0.0), cfg.initial_engine_speed_rad_s)?;
    let clutches = model.powertrain.element_clutches();
    cfg.scenario.set_clutch_capacities(clutches, 0.0, &mut dt);
    dt.set_state(&theta, &omega, profile.at(0.0), 0)?;
    let mut det = ClunkDetector::new(model, cfg.clunk);
    let h = cfg.solver.step_s;
    let total = (cfg.scenario.duration_s / h).round() as u64;
    let mut all = Vec::with_capacity((total / STEPS_PER_FRAME) as usize);
    let mut shifting = Vec::new();
    let mut shifts = cfg.scenario.shifts.iter().peekable();
    let mut k = 0u64;
    while k + STEPS_PER_FRAME <= total {
        // A gear request at a frame's start, as the node takes it.
        if let Some(s) = shifts.next_if(|s| s.at_s <= k as f64 * h + 0.5 * h) {
            dt.request_gear(s.gear, s.intervention)?;
        }
        let in_shift = dt.shift().is_some() || dt.requested_gear() != dt.gear();
        let t0 = Instant::now();
        for _ in 0..STEPS_PER_FRAME {
            k += 1;
            if cfg.scenario.drives_clutches() {
                cfg.scenario
                    .set_clutch_capacities(clutches, k as f64 * h, &mut dt);
            }
            let (report, _) = dt.step(profile.at(k as f64 * h));
            det.process(&report, dt.time_s(), |n| {
                black_box(n);
            });
        }
        let us = t0.elapsed().as_secs_f64() * 1e6;
        all.push(us);
        if in_shift {
            shifting.push(us);
        }
    }
    anyhow::ensure!(dt.is_finite(), "{} diverged", cfg.name);
    Ok((all, shifting))
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let reps = if std::env::args().any(|a| a == "--bench") {
        BENCH_REPS
    } else {
        1
    };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs");
    let files = [
        "paper/baseline.toml",
        "vehicle/lock-up-clutch.toml",
        "vehicle/torque-converter.toml",
        "vehicle/six-speed.toml",
        "vehicle/upshift-2-3.toml",
        "vehicle/converter-upshift.toml",
    ];
    let cfgs: Vec<RunConfig> = files
        .iter()
        .map(|f| config::load(&dir.join(f), &[]).map_err(anyhow::Error::from))
        .collect::<anyhow::Result<_>>()?;
    let mut all = vec![Vec::new(); cfgs.len()];
    let mut shift = vec![Vec::new(); cfgs.len()];
    for _ in 0..reps {
        for (i, cfg) in cfgs.iter().enumerate() {
            let (a, s) = frames(cfg)?;
            all[i].extend(a);
            shift[i].extend(s);
        }
    }
    println!("# Compute per 1 ms frame (100 steps with the clunk detector), µs, {reps} run(s) of each scenario\n");
    println!("| vehicle | frames | p50 | p99 | max | shift frames | p50 | p99 | max |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (i, cfg) in cfgs.iter().enumerate() {
        let a = &mut all[i];
        let n = a.len();
        let (p50, p99, max) = (pct(a, 0.5), pct(a, 0.99), pct(a, 1.0));
        let s = &mut shift[i];
        let shifts = if s.is_empty() {
            "– | – | – | –".to_owned()
        } else {
            let m = s.len();
            format!(
                "{m} | {:.1} | {:.1} | {:.1}",
                pct(s, 0.5),
                pct(s, 0.99),
                pct(s, 1.0)
            )
        };
        println!(
            "| {} | {n} | {p50:.1} | {p99:.1} | {max:.1} | {shifts} |",
            cfg.name
        );
    }
    println!("\n| vehicle | gear states | prepare the drivetrain, µs (median of {reps}) |");
    println!("|---|---|---|");
    for cfg in &cfgs {
        let mut t = Vec::with_capacity(reps);
        let mut states = 0;
        for _ in 0..reps {
            let t0 = Instant::now();
            let dt = black_box(Drivetrain::new(&cfg.model, cfg.solver)?);
            t.push(t0.elapsed().as_secs_f64() * 1e6);
            states = dt.gearbox().map_or(1, |g| {
                let n = usize::from(g.gear_count());
                n * n
            });
        }
        println!("| {} | {states} | {:.0} |", cfg.name, pct(&mut t, 0.5));
    }
    Ok(())
}
