//! Cost of the fixed-step schemes and of the reference, side by side in one run.
//!
//! ```text
//! cargo bench --bench solver
//! ```
//!
//! For each scheme on the paper baseline at h = 1e-5 s: nanoseconds per step
//! (the bare `Stepper::step` loop, and the offline loop of `offline::sim::run` with the
//! clunk detector), the real-time factor, and the per-step work counts; then
//! the reference integrator's wall time for the same 1.93 s. Each figure is the
//! median of 25 repetitions (min in brackets). Prints a markdown table.

#[path = "../tests/support/reference.rs"]
mod reference;

use std::hint::black_box;
use std::time::{Duration, Instant};

use driveline_hil::config::{self, Override, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions};
use driveline_hil::plant::solver::{Kernel, Scheme, SolverCounts, Stepper};
use reference::{Method, ReferenceSettings};

const STEP_S: f64 = 1e-5;
/// Repetitions under `cargo bench`.
const BENCH_REPS: usize = 25;

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; `cargo test --all-targets` runs this binary
    // without it, as a smoke test: one repetition, same table.
    let reps = if std::env::args().any(|a| a == "--bench") {
        BENCH_REPS
    } else {
        1
    };
    let base = config::load_embedded(&[])?;
    let sim_s = base.scenario.duration_s;
    println!(
        "# Solver cost: paper baseline, {sim_s} s at h = {STEP_S:e} s, median of {reps} (min)\n"
    );
    println!("| scheme | kernel | ns/step, step loop | ns/step, sim::run loop | real-time factor (sim::run) | active-set iterations/step (beyond one per step) | contact switches | fallbacks | order-1 steps |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut cfgs = Vec::new();
    // Every scheme with the kernel `auto` picks, and each again with the
    // scalar step (the same where `auto` picks it).
    for kernel in Kernel::ALL {
        for scheme in Scheme::ALL {
            cfgs.push(config::load_embedded(&[
                Override {
                    name: "solver.scheme".into(),
                    value: scheme.name().into(),
                },
                Override {
                    name: "solver.step_s".into(),
                    value: format!("{STEP_S:e}"),
                },
                Override {
                    name: "solver.kernel".into(),
                    value: kernel.name().into(),
                },
            ])?);
        }
    }
    // Round-robin over the schemes, so that a load change on a shared machine
    // hits every scheme alike.
    let mut bare = vec![Vec::with_capacity(reps); cfgs.len()];
    let mut full = vec![Vec::with_capacity(reps); cfgs.len()];
    let mut counts = vec![SolverCounts::default(); cfgs.len()];
    let mut kernels = vec![""; cfgs.len()];
    for _ in 0..reps {
        for (k, cfg) in cfgs.iter().enumerate() {
            let (d, c, name) = step_loop(cfg)?;
            bare[k].push(d.as_secs_f64());
            counts[k] = c;
            kernels[k] = name;
            full[k].push(sim::run(cfg, SimOptions { decimate: 0 })?.wall_time_s);
        }
    }
    for (k, cfg) in cfgs.iter().enumerate() {
        let c = counts[k];
        let steps = c.steps as f64;
        let (bm, bmin) = median_min(&mut bare[k]);
        let (fm, fmin) = median_min(&mut full[k]);
        println!(
            "| {} | {} | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.1} | {:.5} ({}) | {} | {} | {} |",
            cfg.solver.scheme.name(),
            kernels[k],
            bm / steps * 1e9,
            bmin / steps * 1e9,
            fm / steps * 1e9,
            fmin / steps * 1e9,
            sim_s / fm,
            c.active_set_iterations as f64 / steps,
            c.active_set_iterations - c.steps,
            c.contact_switches,
            c.active_set_fallbacks,
            c.order_one_steps,
        );
    }

    println!("\n| reference | rtol = atol | wall, s | real-time factor | steps | rejected | Newton iterations | switches located |");
    println!("|---|---|---|---|---|---|---|---|");
    for method in [Method::Bdf, Method::Tsit45] {
        let s = ReferenceSettings {
            method,
            sample_dt_s: 0.0,
            ..ReferenceSettings::default()
        };
        let mut walls = Vec::with_capacity(reps);
        let mut last = None;
        for _ in 0..reps {
            let t0 = Instant::now();
            let r = black_box(reference::run(&base, &s)?);
            walls.push(t0.elapsed().as_secs_f64());
            last = Some(r.counts);
        }
        let c = last.unwrap_or_default();
        let (wm, wmin) = median_min(&mut walls);
        println!(
            "| {} | {:e} | {:.3} ({:.3}) | {:.1} | {} | {} | {} | {} |",
            method.name(),
            s.rtol,
            wm,
            wmin,
            sim_s / wm,
            c.steps,
            c.error_test_failures,
            c.nonlinear_iterations,
            c.roots
        );
    }
    Ok(())
}

/// The bare stepping loop: what a real-time frame spends in the solver.
fn step_loop(cfg: &RunConfig) -> anyhow::Result<(Duration, SolverCounts, &'static str)> {
    let model = &cfg.model;
    let profile = &cfg.scenario.mean_torque;
    let mut st = Stepper::new(model, cfg.solver)?;
    let (theta, omega) = model.steady_state(profile.at(0.0), cfg.initial_engine_speed_rad_s)?;
    st.set_state(&theta, &omega, profile.at(0.0), 0)?;
    let h = cfg.solver.step_s;
    let steps = (cfg.scenario.duration_s / h).round() as u64;
    let t0 = Instant::now();
    for k in 1..=steps {
        black_box(st.step(profile.at(k as f64 * h)));
    }
    let d = t0.elapsed();
    anyhow::ensure!(st.is_finite(), "{} diverged", cfg.solver.scheme.name());
    Ok((d, st.counts(), st.kernel_name()))
}

fn median_min(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}
