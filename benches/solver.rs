//! Cost of the fixed-step schemes and of the reference, side by side in one run.
//!
//! ```text
//! cargo bench --bench solver
//! ```
//!
//! For each scheme on the paper baseline at h = 1e-5 s, with the step that
//! `solver.kernel = "auto"` picks (the fused AVX2 + FMA step for the
//! trapezoidal rule where the CPU has it) and with the scalar step:
//! nanoseconds per step (the bare `Stepper::step` loop, and the offline loop
//! of `offline::sim::run` with the clunk detector), the real-time factor, and
//! the per-step work counts; the trapezoidal rule again without the engine's
//! harmonics (their chain of dependent operations, angle → sin/cos →
//! torque, is what a step waits on); instructions per step by callgrind
//! (where valgrind is installed: this VM has no hardware counters); the whole
//! `driveline sim` command; then the reference integrator's wall time for the
//! same 1.93 s. Each timing is the median of 25 repetitions (min in brackets;
//! the command: of 9), round-robin so that a load change hits all alike.
//! Prints markdown tables, the last one issue 16's goals against this run.

#[path = "../tests/support/reference.rs"]
mod reference;

use std::hint::black_box;
use std::process::Command;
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
    // The fused trapezoidal step's two medians, ns (issue 16's step goal).
    let mut fused_ns = None;
    // Every scheme with the kernel `auto` picks, and each again with the
    // scalar step where `auto` picks another (a scheme `auto` runs scalar
    // has one row); then the trapezoidal rule without harmonics, both ways.
    let no_harmonics: Vec<Override> = (0..3)
        .map(|k| Override {
            name: format!("engine.harmonics.{k}.amplitude"),
            value: "0.0".into(),
        })
        .collect();
    let (mut labels, mut sets, mut seen) = (Vec::new(), Vec::new(), Vec::new());
    for (kernel, scheme, harmonics) in Kernel::ALL
        .into_iter()
        .flat_map(|k| Scheme::ALL.into_iter().map(move |s| (k, s, true)))
        .chain(Kernel::ALL.map(|k| (k, Scheme::Trapezoidal, false)))
    {
        let label = if harmonics {
            scheme.name().to_owned()
        } else {
            format!("{} without harmonics", scheme.name())
        };
        {
            let mut o = vec![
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
            ];
            if !harmonics {
                o.extend(no_harmonics.iter().cloned());
            }
            let cfg = config::load_embedded(&o)?;
            let kernel = Stepper::new(&cfg.model, cfg.solver)?.kernel_name();
            if seen.contains(&(label.clone(), kernel)) {
                continue;
            }
            seen.push((label.clone(), kernel));
            labels.push(label);
            cfgs.push(cfg);
            sets.push(o);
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
    for k in 0..cfgs.len() {
        let c = counts[k];
        let steps = c.steps as f64;
        let (bm, bmin) = median_min(&mut bare[k]);
        let (fm, fmin) = median_min(&mut full[k]);
        if labels[k] == Scheme::Trapezoidal.name() && kernels[k] != "scalar" {
            fused_ns = Some((bm / steps * 1e9, fm / steps * 1e9));
        }
        println!(
            "| {} | {} | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.1} | {:.5} ({}) | {} | {} | {} |",
            labels[k],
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

    instructions(&cfgs, &sets, &labels, reps > 1)?;
    let sim_ms = whole_command(if reps > 1 { 9 } else { 1 })?;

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
    goals(fused_ns, sim_ms);
    Ok(())
}

/// Issue 16's goals for the step and for `driveline sim`, against this run's
/// medians (the sweep's is `benches/sweep.rs`'s).
fn goals(fused_ns: Option<(f64, f64)>, sim_ms: f64) {
    let verdict = |ok: bool| if ok { "met" } else { "not met" };
    println!("\n# Issue 16's goals, against this run\n");
    println!("| goal | measured (median) | |\n|---|---|---|");
    match fused_ns {
        Some((bare, run)) => println!(
            "| trapezoidal step ≤ 60 ns | {bare:.0} ns in the step loop, {run:.0} ns in the sim::run loop | {} in the step loop, {} in the sim::run loop |",
            verdict(bare <= 60.0),
            verdict(run <= 60.0)
        ),
        None => println!("| trapezoidal step ≤ 60 ns | no fused step on this CPU | not measured |"),
    }
    println!(
        "| `driveline sim --out DIR` ≤ 60 ms, whole process | {sim_ms:.1} ms (solver.kernel = auto) | {} |",
        verdict(sim_ms <= 60.0)
    );
}

/// Instructions per `Stepper::step` by callgrind, for each config (under
/// `--bench` only, and where valgrind is installed).
fn instructions(
    cfgs: &[RunConfig],
    sets: &[Vec<Override>],
    labels: &[String],
    bench: bool,
) -> anyhow::Result<()> {
    let have = Command::new("valgrind")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !bench || !have {
        println!(
            "\n(instructions per step: {})",
            if bench {
                "valgrind is not installed"
            } else {
                "under --bench only"
            }
        );
        return Ok(());
    }
    println!("\n| scheme | kernel | instructions/step (callgrind) |\n|---|---|---|");
    let dir = tempfile::tempdir()?;
    for ((cfg, set), label) in cfgs.iter().zip(sets).zip(labels) {
        let out = Command::new("valgrind")
            // `Stepper::step_into` alone, what every step of a run goes
            // through: a second matching function (the fused step it calls)
            // would toggle the collection off again.
            .args(["--tool=callgrind", "--toggle-collect=*Stepper::step_into"])
            .arg(format!(
                "--callgrind-out-file={}",
                dir.path().join("cg.out").display()
            ))
            .arg(env!("CARGO_BIN_EXE_driveline"))
            .args(["sim", "--decimate", "0"])
            .args(
                set.iter()
                    .flat_map(|o| ["--set".to_owned(), format!("{}={}", o.name, o.value)]),
            )
            .arg("--out")
            .arg(dir.path().join("run"))
            .output()?;
        let text = String::from_utf8_lossy(&out.stderr);
        let collected = text
            .lines()
            .find_map(|l| l.split("Collected :").nth(1))
            .and_then(|n| n.trim().parse::<f64>().ok())
            .ok_or_else(|| anyhow::anyhow!("callgrind said nothing of its count: {text}"))?;
        // A count of nothing is a toggle that matched no function (renamed,
        // or inlined into its caller), not a free step.
        anyhow::ensure!(
            collected > 0.0,
            "callgrind counted no instructions in Stepper::step_into: {text}"
        );
        let steps = (cfg.scenario.duration_s / cfg.solver.step_s).round();
        let st = Stepper::new(&cfg.model, cfg.solver)?;
        println!(
            "| {label} | {} | {:.0} |",
            st.kernel_name(),
            collected / steps
        );
    }
    Ok(())
}

/// The whole `driveline sim --out DIR` on the embedded baseline, default
/// outputs, process start to exit, with the step `auto` picks and the scalar
/// one; returns `auto`'s median, ms.
fn whole_command(reps: usize) -> anyhow::Result<f64> {
    let dir = tempfile::tempdir()?;
    let mut walls = [Vec::new(), Vec::new()];
    let mut inside = [Vec::new(), Vec::new()];
    for _ in 0..reps {
        for (k, kernel) in Kernel::ALL.iter().enumerate() {
            let out = dir.path().join(kernel.name());
            let t0 = Instant::now();
            let status = Command::new(env!("CARGO_BIN_EXE_driveline"))
                .args(["sim", "--set"])
                .arg(format!("solver.kernel={}", kernel.name()))
                .arg("--out")
                .arg(&out)
                .stdout(std::process::Stdio::null())
                .status()?;
            anyhow::ensure!(status.success(), "driveline sim failed");
            walls[k].push(t0.elapsed().as_secs_f64());
            let s: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
            inside[k].push((
                s["wall_time_s"].as_f64().unwrap_or(f64::NAN),
                s["command_wall_time_s"].as_f64().unwrap_or(f64::NAN),
            ));
        }
    }
    println!(
        "\n| `driveline sim --out DIR`, baseline, default outputs | whole process, ms | command (summary.json), ms | stepping loop, ms |\n|---|---|---|---|"
    );
    let mut auto_ms = f64::NAN;
    for (k, kernel) in Kernel::ALL.iter().enumerate() {
        let (w, wmin) = median_min(&mut walls[k]);
        if *kernel == Kernel::Auto {
            auto_ms = w * 1e3;
        }
        let mut c: Vec<f64> = inside[k].iter().map(|x| x.1).collect();
        let mut st: Vec<f64> = inside[k].iter().map(|x| x.0).collect();
        println!(
            "| solver.kernel = {} | {:.1} ({:.1}) | {:.1} | {:.1} |",
            kernel.name(),
            w * 1e3,
            wmin * 1e3,
            median_min(&mut c).0 * 1e3,
            median_min(&mut st).0 * 1e3
        );
    }
    Ok(auto_ms)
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
