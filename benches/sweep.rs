//! Sweep throughput: baseline-length runs per second on all cores, and the
//! projected wall time of a 1000-run sweep on this machine.
//!
//! ```text
//! cargo bench --bench sweep
//! ```
//!
//! The grid is the tip-in rate × transmission lash around the paper baseline
//! (each run the full 1.93 s scenario at h = 1e-5 s, as `driveline sweep`
//! runs it, jerk trace included), with the step `solver.kernel = "auto"`
//! picks and with the scalar step, alternating. Each sweep is timed three
//! times; the median is reported (min and max beside it). Without `--bench` (as under
//! `cargo test --all-targets`) it runs once over a smaller grid, as a smoke test.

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
    for (k, kernel) in kernels.iter().enumerate() {
        let r = &mut rates[k];
        r.sort_by(f64::total_cmp);
        let median = r[r.len() / 2];
        println!(
            "| {kernel} | {median:.1} | {:.1} | {:.1} | {:.0} s |",
            r[0],
            r[r.len() - 1],
            1000.0 / median
        );
    }
    Ok(())
}
