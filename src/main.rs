//! `driveline`: the command line. Parses arguments and wires library parts together.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use driveline_hil::config::{self, Override};
use driveline_hil::sim::{self, SimOptions};
use driveline_hil::{export, report};

#[derive(Parser)]
#[command(
    name = "driveline",
    version,
    about = "Driveline shuffle and clunk HIL node"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the modal table (frequencies, damping, dominant coordinates) beside the paper's Table 1.
    Modes {
        /// Config file (default: the embedded paper baseline).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Run a config's scenario offline, faster than real time, and write trace, events, summary and plots.
    Sim {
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
    },
    /// Run every config of a directory (e.g. hil-configs/paper) on all cores and compare them.
    Study {
        /// Directory of configs.
        dir: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Keep every N-th step in each trace.csv.
        #[arg(long, default_value_t = 10)]
        decimate: usize,
    },
    /// Model utilities.
    Model {
        #[command(subcommand)]
        command: ModelCommand,
    },
}

#[derive(Subcommand)]
enum ModelCommand {
    /// Print JSON with everything needed to re-simulate the model with another tool.
    Export {
        /// Config file (default: the embedded paper baseline).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` prints the whole cause chain on one line, without a backtrace.
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Modes { config, json } => {
            let cfg = config::load_or_embedded(config.as_deref(), &[])?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report::modes_json(&cfg.model))?
                );
            } else {
                print!("{}", report::modes_table(&cfg.model, &cfg.name));
            }
        }
        Command::Sim {
            config,
            out,
            decimate,
            set,
        } => {
            let cfg = config::load_or_embedded(config.as_deref(), &set)?;
            let r = sim::run(&cfg, SimOptions { decimate })
                .with_context(|| format!("simulating {}", cfg.name))?;
            sim::output::write_run(&out, &r, cfg.solver.scheme.name(), cfg.solver.step_s)?;
            sim::plots::write_plots(&out, &r, &cfg)?;
            print!("{}", sim::describe(&r));
            println!("wrote {}", out.display());
        }
        Command::Study { dir, out, decimate } => {
            let rows = sim::study::run_study(&dir, &out, SimOptions { decimate })?;
            print!("{}", std::fs::read_to_string(out.join("study.md"))?);
            println!("\n{} scenarios; wrote {}", rows.len(), out.display());
        }
        Command::Model {
            command: ModelCommand::Export { config },
        } => {
            let cfg = config::load_or_embedded(config.as_deref(), &[])?;
            println!("{}", serde_json::to_string_pretty(&export::export(&cfg)?)?);
        }
    }
    Ok(())
}
