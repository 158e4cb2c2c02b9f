//! `driveline calibrate`: the highest tip-in rate (or other field) whose clunk
//! events stay within a limit.

use std::path::PathBuf;

use anyhow::Result;

use driveline_hil::config::Override;
use driveline_hil::offline::calibrate::{bisect, sweep};
use driveline_hil::plant::manoeuvre::ManoeuvreKind;

/// Arguments of `driveline calibrate`.
#[derive(clap::Args)]
pub struct Args {
    /// Config file (default: the embedded paper baseline).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Most clunk events (rows of events.csv) allowed.
    #[arg(long)]
    max_impacts: u32,
    /// Largest event severity allowed, J.
    #[arg(long)]
    max_severity: Option<f64>,
    /// The calibrated field.
    #[arg(long, default_value = bisect::DEFAULT_PARAM)]
    param: String,
    /// Search range `LO:HI`.
    #[arg(long, default_value = "200:20000")]
    range: String,
    /// Write the runs either side of the limit and calibration.json here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override a config field under every run.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<Override>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Count only the events of one manoeuvre (`tip-in`, `tip-out`, `shift`, `steady`).
    #[arg(long)]
    manoeuvre: Option<ManoeuvreKind>,
}

/// Calibrates, writes the evidence if asked, prints the result.
pub fn run(a: Args) -> Result<()> {
    let (lo, hi) = bisect::parse_range(&a.range)?;
    let mut spec = bisect::CalibrateSpec::new(&a.param, lo, hi, a.max_impacts);
    spec.max_severity_j = a.max_severity;
    spec.manoeuvre = a.manoeuvre;
    // The evidence costs a batch of runs; only `--out` writes it.
    spec.evidence = a.out.is_some();
    let config = a.config.as_deref();
    let c = bisect::calibrate(config, &a.set, &spec)?;
    if let Some(dir) = &a.out {
        let cfg = sweep::load_with(config, &a.set, &[])?;
        bisect::write_evidence(dir, &c, &cfg)?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&c)?);
        // The text report says these in its own lines; JSON readers get them on stderr.
        for r in &c.non_monotonic {
            eprintln!(
                "warning: response not monotonic between {} and {}: {}",
                r.from, r.to, r.what
            );
        }
    } else {
        print!("{}", bisect::describe(&c));
        if let Some(dir) = &a.out {
            println!(
                "wrote {}/below, {}/above, calibration.json",
                dir.display(),
                dir.display()
            );
        }
    }
    Ok(())
}
