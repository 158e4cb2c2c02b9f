//! `driveline modes`: the modal table beside the paper's Table 1.

use std::path::PathBuf;

use anyhow::{Context, Result};

use driveline_hil::config;
use driveline_hil::offline::report;
use driveline_hil::plant::drivetrain::model_in_gear;

/// Arguments of `driveline modes`.
#[derive(clap::Args)]
pub struct Args {
    /// Config file (default: the embedded paper baseline).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// The gear whose modes to give (a model with a gearbox; default: its initial gear).
    #[arg(long)]
    gear: Option<u8>,
}

/// Prints the modal table (or its JSON).
pub fn run(a: Args) -> Result<()> {
    let cfg = config::load_or_embedded(a.config.as_deref(), &[])?;
    let (model, name) = match a.gear {
        None => (cfg.model, cfg.name),
        Some(g) => (
            model_in_gear(&cfg.model, g).with_context(|| format!("{}: --gear {g}", cfg.name))?,
            format!("{} in gear {g}", cfg.name),
        ),
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report::modes_json(&model))?
        );
    } else {
        print!("{}", report::modes_table(&model, &name));
    }
    Ok(())
}
