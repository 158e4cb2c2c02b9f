//! `driveline sim`: a config's scenario offline, with its files and figures.

use std::path::PathBuf;

use anyhow::{Context, Result};

use driveline_hil::config::{self, Override};
use driveline_hil::offline::plot;
use driveline_hil::offline::sim::{self, SimOptions};

/// Arguments of `driveline sim`.
#[derive(clap::Args)]
pub struct Args {
    /// Config file (default: the embedded paper baseline).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Keep every N-th step in trace.csv.
    #[arg(long, default_value_t = 10)]
    decimate: usize,
    /// Override a config field by its dotted path, e.g. `elements.transmission.lash_m=0.002`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<Override>,
}

/// Runs the scenario, writes trace, events, summary and plots, prints the summary.
pub fn run(a: Args) -> Result<()> {
    let cfg = config::load_or_embedded(a.config.as_deref(), &a.set)?;
    let r = sim::run(
        &cfg,
        SimOptions {
            decimate: a.decimate,
        },
    )
    .with_context(|| format!("simulating {}", cfg.name))?;
    // The files and the figures on both cores (each figure on its own;
    // each side creates the directory, which tolerates the other doing so).
    let (files, figures) = rayon::join(
        || sim::output::write_run(&a.out, &r, cfg.solver.scheme.name(), cfg.solver.step_s),
        || plot::run_figures::write_plots(&a.out, &r, &cfg),
    );
    files?;
    figures?;
    print!("{}", sim::describe(&r));
    println!("wrote {}", a.out.display());
    Ok(())
}
