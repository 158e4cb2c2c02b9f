//! Sweep throughput: baseline-length runs per second on all cores, and the
//! projected wall time of a 1000-run sweep on this machine.
//!
//! ```text
//! cargo bench --bench sweep
//! ```
//!
//! The grid is the tip-in rate × transmission lash around the paper baseline
//! (each run the full 1.93 s scenario at h = 1e-5 s, as `driveline sweep`
//! runs it, jerk trace included). The first table is `driveline sweep`
//! itself with `solver.kernel = "auto"` (the runs stepped eight to a batch
//! in SIMD lanes on a CPU with AVX2 and FMA) and with the scalar step (each
//! run alone), alternating; the second the same grid's runs through
//! `batch::run_in_lanes` against each alone with the fused step
//! (`batch::run_each_alone`), their results checked equal. Each is timed
//! three times; the median is reported (min and max beside it). Last, issue
//! 16's throughput goal against this run's `auto` median. Without
//! `--bench` (as under `cargo test --all-targets`) it runs once over a
//! smaller grid, as a smoke test.

use std::time::Instant;

use driveline_hil::config::Override;
use driveline_hil::offline::calibrate::grid::{Grid, Shard};
use driveline_hil::offline::calibrate::sweep;

fn main() -> anyhow::Result<()> {
    let bench = std::env::args().any(|a| a == "--bench");
    let (steps, reps) = if bench { (8, 3) } else { (2, 1) };
    let grid = Grid::new(vec![
        format!("scenario.tip.rise_rate_nm_per_s=500:8000:{steps}").parse()?,
        "elements.transmission.lash_m=0.0005:0.002:4".parse()?,
    ])?;
    let threads = rayon::current_num_threads();
    // The step `solver.kernel = "auto"` picks (the fused AVX2 + FMA step on
    // a CPU with both) and the scalar step, alternating, one table.
    let kernels = ["auto", "scalar"];
    let mut rates = vec![Vec::with_capacity(reps); kernels.len()];
    let mut rows = vec![Vec::new(); kernels.len()];
    for _ in 0..reps {
        for (k, kernel) in kernels.iter().enumerate() {
            let base = [Override {
                name: "solver.kernel".into(),
                value: (*kernel).into(),
            }];
            let t0 = Instant::now();
            let t = sweep::run_sweep(None, &base, &grid, Shard::ALL, &|| {})?;
            let wall = t0.elapsed().as_secs_f64();
            rates[k].push(t.rows.len() as f64 / wall);
            rows[k] = t.rows;
        }
    }
    // The same sweep either way: the same events at every point.
    let impacts = |rows: &[sweep::SweepRow]| -> Vec<_> {
        rows.iter()
            .map(|r| (r.metrics.events, r.metrics.per_mesh.clone()))
            .collect()
    };
    anyhow::ensure!(
        impacts(&rows[0]) == impacts(&rows[1]),
        "the kernels' sweeps differ in their event counts"
    );
    println!(
        "# Sweep throughput: {} baseline-length runs (1.93 s at h = 1e-5 s) on {threads} threads\n",
        grid.len()
    );
    println!("| solver.kernel | runs/s (median of {reps}) | min | max | projected 1000 runs |");
    println!("|---|---|---|---|---|");
    let mut medians = Vec::new();
    for (k, kernel) in kernels.iter().enumerate() {
        let r = &mut rates[k];
        r.sort_by(f64::total_cmp);
        let median = r[r.len() / 2];
        medians.push(median);
        println!(
            "| {kernel} | {median:.1} | {:.1} | {:.1} | {:.0} s |",
            r[0],
            r[r.len() - 1],
            1000.0 / median
        );
    }
    lanes_vs_alone(&grid, reps)?;
    goal(medians[0]);
    Ok(())
}

/// Issue 16's goal for `driveline sweep`: ≥ 8× the 47–61 runs/s its author
/// measured at 80eab59 on this kind of machine. This bench cannot run
/// 80eab59; `docs/calibration.md` ("Throughput") measures the whole command
/// beside it, which is the fairer ratio on a VM whose speed drifts.
fn goal(auto_runs_per_s: f64) {
    const TODAY: (f64, f64) = (47.0, 61.0);
    let (lo, hi) = (8.0 * TODAY.0, 8.0 * TODAY.1);
    let verdict = if auto_runs_per_s >= hi {
        "met"
    } else if auto_runs_per_s >= lo {
        "met against 47, not against 61"
    } else {
        "not met"
    };
    println!("\n# Issue 16's goal, against this run\n");
    println!("| goal | measured (median) | ratio to 47–61 runs/s | |");
    println!("|---|---|---|---|");
    println!(
        "| `driveline sweep` ≥ 8× 47–61 runs/s, i.e. ≥ {lo:.0}–{hi:.0} runs/s | {auto_runs_per_s:.1} runs/s (auto) | {:.1}–{:.1}× | {verdict} |",
        auto_runs_per_s / TODAY.1,
        auto_runs_per_s / TODAY.0
    );
}

/// The same grid's runs stepped in SIMD lanes (`batch::run_in_lanes`, eight
/// scenarios a batch) against each alone with the fused step
/// (`batch::run_each_alone`), side by side; results checked
/// equal bit for bit.
fn lanes_vs_alone(grid: &Grid, reps: usize) -> anyhow::Result<()> {
    use driveline_hil::offline::sim::{batch, SimOptions};
    let cfgs = grid
        .points()
        .iter()
        .map(|p| sweep::load_with(None, &[], &p.overrides(grid)))
        .collect::<Result<Vec<_>, _>>()?;
    let opts = SimOptions { decimate: 100 };
    let (mut alone, mut lanes) = (Vec::new(), Vec::new());
    let mut fingerprints = [Vec::new(), Vec::new()];
    for _ in 0..reps {
        for (k, rates) in [&mut alone, &mut lanes].into_iter().enumerate() {
            let t0 = Instant::now();
            let r = if k == 0 {
                batch::run_each_alone(&cfgs, opts)
            } else {
                batch::run_in_lanes(&cfgs, opts)
            };
            rates.push(cfgs.len() as f64 / t0.elapsed().as_secs_f64());
            fingerprints[k] = r
                .into_iter()
                .map(|r| r.map(|r| format!("{:?} {:?} {:?}", r.events, r.counts, r.trace)))
                .collect::<Result<Vec<_>, _>>()?;
        }
    }
    anyhow::ensure!(
        fingerprints[0] == fingerprints[1],
        "the lanes' results differ from the runs alone"
    );
    let lane_ready = cfgs.iter().filter(|c| batch::lane_ready(c)).count();
    println!(
        "\n# Runs in SIMD lanes ({} a batch, {} where a thread would wait) against each alone, {} runs ({lane_ready} lane-ready), same results\n",
        batch::LANES,
        batch::HALF_LANES,
        cfgs.len()
    );
    println!("| runs | runs/s (median of {reps}) | min | max |");
    println!("|---|---|---|---|");
    for (name, r) in [
        ("each alone (batch::run_each_alone)", &mut alone),
        (
            "in lanes (batch::run_in_lanes, what sim::run_many runs)",
            &mut lanes,
        ),
    ] {
        r.sort_by(f64::total_cmp);
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} |",
            r[r.len() / 2],
            r[0],
            r[r.len() - 1]
        );
    }
    Ok(())
}
