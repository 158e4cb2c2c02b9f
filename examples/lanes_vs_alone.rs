//! The same tip-in rates run in SIMD lanes and each alone, for counting
//! instructions where hardware counters are absent (`docs/solver.md`,
//! "Scenarios in SIMD lanes"):
//!
//! ```text
//! cargo build --release --example lanes_vs_alone
//! RAYON_NUM_THREADS=1 valgrind --tool=callgrind target/release/examples/lanes_vs_alone lanes 8 0.3
//! RAYON_NUM_THREADS=1 valgrind --tool=callgrind target/release/examples/lanes_vs_alone alone 8 0.3
//! ```
//!
//! Arguments: `lanes` or `alone`, the number of rates (500 N·m/s and up in
//! steps of 300), the scenario's duration in s. Prints the runs per second
//! and the events, which are the same both ways.

use driveline_hil::config::{self, Override};
use driveline_hil::offline::sim::{batch, SimOptions};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mode = args.next().unwrap_or_else(|| "lanes".into());
    let n: usize = args.next().map_or(Ok(8), |s| s.parse())?;
    let duration = args.next().unwrap_or_else(|| "1.93".into());
    let cfgs = (0..n)
        .map(|i| {
            config::load_or_embedded(
                None,
                &[
                    Override {
                        name: "scenario.tip.rise_rate_nm_per_s".into(),
                        value: format!("{}", 500.0 + 300.0 * i as f64),
                    },
                    Override {
                        name: "scenario.duration_s".into(),
                        value: duration.clone(),
                    },
                ],
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    // The sweep's trace spacing (1 ms at h = 1e-5 s).
    let opts = SimOptions { decimate: 100 };
    let t0 = std::time::Instant::now();
    let results = match mode.as_str() {
        "lanes" => batch::run_in_lanes(&cfgs, opts),
        "alone" => batch::run_each_alone(&cfgs, opts),
        other => anyhow::bail!("{other}: `lanes` or `alone`"),
    };
    let wall = t0.elapsed().as_secs_f64();
    let mut events = 0;
    for r in results {
        events += r?.events.len();
    }
    println!("{mode}: {:.1} runs/s, {events} events", n as f64 / wall);
    Ok(())
}
