//! `driveline study DIR`: every config in a directory, in parallel, with a comparison table.
//!
//! Data enters as a directory of config files; every config is loaded first
//! (a bad one stops the study before any run), the runs go through one
//! [`run_many`] call (each keeps its trace, for `trace.csv` and the plots, so
//! each runs alone in it), and then each scenario's outputs are written in
//! parallel: `out/<name>/…`, `out/study.csv` and `out/study.md`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::config::{self, ConfigError};
use crate::offline::plot::run_figures as plots;
use crate::offline::sim::output::{write_run, OutputError};
use crate::offline::sim::{run_many, SimError, SimOptions, SimResult};

/// Errors of a study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The directory could not be listed.
    #[error("{path}: {source}")]
    Io {
        /// Directory.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The directory holds no `.toml` file.
    #[error("{0}: no .toml configs found")]
    Empty(PathBuf),
    /// A config did not load.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A run failed.
    #[error("{name}: {source}")]
    Sim {
        /// Scenario name.
        name: String,
        /// Cause.
        source: SimError,
    },
    /// Outputs could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// One scenario's row of the study.
#[derive(Debug, Clone)]
pub struct StudyRow {
    /// File stem (the output sub-directory).
    pub scenario: String,
    /// The run.
    pub result: SimResult,
}

/// The `.toml` files of a directory, sorted, baseline first.
pub fn configs_in(dir: &Path) -> Result<Vec<PathBuf>, StudyError> {
    let io = |source| StudyError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort_by_key(|p| (p.file_stem().is_none_or(|s| s != "baseline"), p.clone()));
    if files.is_empty() {
        return Err(StudyError::Empty(dir.to_owned()));
    }
    Ok(files)
}

/// Runs every config of `dir` on all cores, writes `out/<name>/…`, `out/study.csv` and `out/study.md`.
pub fn run_study(dir: &Path, out: &Path, opts: SimOptions) -> Result<Vec<StudyRow>, StudyError> {
    let files = configs_in(dir)?;
    let configs = files
        .iter()
        .map(|f| config::load(f, &[]))
        .collect::<Result<Vec<_>, _>>()?;
    let results = run_many(&configs, opts);
    let rows = files
        .par_iter()
        .zip(configs.par_iter())
        .zip(results.into_par_iter())
        .map(|((file, cfg), result)| {
            let scenario = file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let result = result.map_err(|source| StudyError::Sim {
                name: scenario.clone(),
                source,
            })?;
            let sub = out.join(&scenario);
            write_run(&sub, &result, cfg.solver.scheme.name(), cfg.solver.step_s)?;
            plots::write_plots(&sub, &result, cfg)?;
            Ok(StudyRow { scenario, result })
        })
        .collect::<Result<Vec<_>, StudyError>>()?;
    write_tables(out, &rows)?;
    Ok(rows)
}

fn mesh_names(rows: &[StudyRow]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        for m in &r.result.mesh_names {
            if !names.contains(m) {
                names.push(m.clone());
            }
        }
    }
    names
}

fn write_tables(out: &Path, rows: &[StudyRow]) -> Result<(), OutputError> {
    let meshes = mesh_names(rows);
    let mut csv_text = String::from("scenario");
    for m in &meshes {
        let _ = write!(csv_text, ",{m}_single,{m}_double,{m}_raw");
    }
    csv_text.push_str(
        ",events,first_impact_s,max_impact_velocity_m_s,max_severity_j,shuffle_p2p_rad_s\n",
    );
    let mut md = String::from("# Study\n\nClunk events per mesh (single/double-sided; raw contact re-entries in brackets).\n\n| scenario |");
    for m in &meshes {
        let _ = write!(md, " {m} |");
    }
    md.push_str(" first impact (s) | max impact velocity (m/s) | max severity (J) | shuffle p-p (rad/s) | events by manoeuvre |\n|---|");
    for _ in &meshes {
        md.push_str("---|");
    }
    md.push_str("---|---|---|---|---|\n");
    for row in rows {
        let r = &row.result;
        let per = r.impacts_per_mesh();
        let _ = write!(csv_text, "{}", row.scenario);
        let _ = write!(md, "| {} |", row.scenario);
        for m in &meshes {
            let (c, raw) = r
                .mesh_names
                .iter()
                .position(|n| n == m)
                .map_or((Default::default(), 0), |i| (per[i], r.raw_impacts[i]));
            let _ = write!(csv_text, ",{},{},{}", c.single, c.double, raw);
            let _ = write!(md, " {}/{} ({}) |", c.single, c.double, raw);
        }
        let first = r
            .first_impact_s()
            .map_or(String::new(), |t| format!("{t:.5}"));
        let _ = writeln!(
            csv_text,
            ",{},{},{},{},{}",
            r.events.len(),
            first,
            r.max_impact_velocity_m_s(),
            r.max_severity_j(),
            r.shuffle_peak_to_peak_rad_s
        );
        // Each manoeuvre window with its events (a shift's own row shows
        // which clunks the shift made, apart from the tip-in before it).
        let per_manoeuvre: Vec<String> = r
            .events_per_manoeuvre()
            .iter()
            .map(|(w, evs)| {
                format!(
                    "{} {:.2} s: {}",
                    w.manoeuvre.kind,
                    w.manoeuvre.start_s,
                    evs.len()
                )
            })
            .collect();
        let _ = writeln!(
            md,
            " {} | {:.4} | {:.3e} | {:.2} | {} |",
            if first.is_empty() {
                "–".into()
            } else {
                first
            },
            r.max_impact_velocity_m_s(),
            r.max_severity_j(),
            r.shuffle_peak_to_peak_rad_s,
            per_manoeuvre.join(", ")
        );
    }
    // Meshes with a transmission error: the driven gear's speed at the
    // tooth-mesh orders (`sim::mesh_order`).
    if rows.iter().any(|r| !r.result.mesh_orders.is_empty()) {
        md.push_str("\n## Mesh-order content\n\nThe driven gear's speed at the tooth-mesh order and twice it (amplitude over the run, order-tracked against the driving gear's angle), for the meshes with a transmission error.\n\n| scenario | mesh | teeth | 1× (rpm) | 2× (rpm) |\n|---|---|---|---|---|\n");
        for row in rows {
            for o in &row.result.mesh_orders {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {:.4} | {:.4} |",
                    row.scenario, o.mesh, o.teeth, o.driven_speed_rpm[0], o.driven_speed_rpm[1]
                );
            }
        }
    }
    let io = |path: PathBuf| move |source| OutputError::Io { path, source };
    std::fs::create_dir_all(out).map_err(io(out.to_owned()))?;
    std::fs::write(out.join("study.csv"), csv_text).map_err(io(out.join("study.csv")))?;
    std::fs::write(out.join("study.md"), md).map_err(io(out.join("study.md")))?;
    Ok(())
}
