//! `driveline sweep` and `driveline sweep merge`: a config's scenario over a
//! grid of fields on all cores, and the join of a grid's shards.

use std::path::PathBuf;

use anyhow::Result;

use driveline_hil::config::Override;
use driveline_hil::offline::calibrate::grid::{self, Grid, ParamRange, Shard};
use driveline_hil::offline::calibrate::sweep;
use driveline_hil::offline::plot;
use driveline_hil::plant::manoeuvre::ManoeuvreKind;

/// Arguments of `driveline sweep`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    /// Config file (default: the embedded paper baseline).
    #[arg(long)]
    config: Option<PathBuf>,
    /// A swept field, `NAME=START:STOP:STEPS` (repeatable; the grid is their product).
    #[arg(long = "param", value_name = "NAME=START:STOP:STEPS", required = true)]
    params: Vec<ParamRange>,
    /// Output directory.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Run only part K of N of the grid's points (for clusters; join with `sweep merge`).
    #[arg(long, value_name = "K/N")]
    shard: Option<Shard>,
    /// Override a config field under every point.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<Override>,
    /// Count only the events of one manoeuvre (`tip-in`, `tip-out`, `shift`, `steady`).
    #[arg(long)]
    manoeuvre: Option<ManoeuvreKind>,
}

#[derive(clap::Subcommand)]
enum SweepCommand {
    /// Join the directories of a sweep's `--shard` parts and draw the plots.
    Merge {
        /// The parts' output directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Runs the sweep (progress bar on stderr, a short report on stdout), or the merge.
pub fn run(a: Args) -> Result<()> {
    if let Some(SweepCommand::Merge { dirs, out }) = a.command {
        let t = sweep::merge(&dirs)?;
        sweep::write_table(&out, &t)?;
        let figs = plot::sweep_figures::write_sweep_plots(&out, &t)?;
        println!(
            "merged {} parts: {} points of {}; wrote {}/sweep.csv and {} figures",
            dirs.len(),
            t.rows.len(),
            t.manifest.points,
            out.display(),
            figs.len()
        );
        return Ok(());
    }
    let out = a
        .out
        .ok_or_else(|| anyhow::anyhow!("--out DIR is required"))?;
    let g = Grid::new(a.params)?;
    let shard = a.shard.unwrap_or(Shard::ALL);
    let n = g.shard_points(shard).len();
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let t = sweep::run_sweep_of(a.config.as_deref(), &a.set, &g, shard, a.manoeuvre, &|| {
        bar.inc(1)
    })?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    sweep::write_table(&out, &t)?;
    let figs = if shard == grid::Shard::ALL {
        plot::sweep_figures::write_sweep_plots(&out, &t)?.len()
    } else {
        0
    };
    println!(
        "{} runs (shard {shard} of a {}-point grid) in {wall:.1} s ({:.1} runs/s) on {} threads; wrote {}/sweep.csv, sweep.json and {figs} figures",
        t.rows.len(),
        g.len(),
        t.rows.len() as f64 / wall.max(1e-9),
        rayon::current_num_threads(),
        out.display()
    );
    Ok(())
}
