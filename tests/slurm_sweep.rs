//! A sweep on a real distributed engine: a one-node Slurm cluster
//! (`scripts/slurm/setup.sh`: Debian's slurm-wlm and munge) runs
//! `scripts/slurm/sweep.sbatch` as an array job, one `--shard K/N` per task,
//! then `scripts/slurm/merge.sbatch` as a job that depends on the whole array
//! (`afterok`); the merged table must be the one `driveline sweep` writes on
//! this machine alone. These are the scripts `docs/calibration.md` shows.
//!
//! Where the cluster cannot be set up (not root, no apt-get, no packages) the
//! test is skipped with the reason printed; under CI that is a failure.

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SHARDS: usize = 4;
/// 8 tip-in rates × 2 lashes = 16 points, 4 per shard: the whole baseline
/// scenario (clunks on both meshes), still a fraction of a second a shard.
const GRID: [&str; 4] = [
    "--param",
    "scenario.tip.rise_rate_nm_per_s=500:20000:8",
    "--param",
    "elements.transmission.lash_m=0.0005:0.002:2",
];
const POINTS: usize = 16;
/// Only against a hang (a node that never takes the jobs, a dependency that
/// never resolves): the array and merge take some seconds, most of them
/// Slurm's scheduling.
const TIMEOUT: Duration = Duration::from_secs(300);

fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `<target>/slurm`, the default of setup.sh, given explicitly so that the
/// cluster is the same whether or not CARGO_TARGET_DIR is exported.
fn slurm_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("CARGO_TARGET_TMPDIR is <target>/tmp")
        .join("slurm")
}

/// Runs setup.sh; the cluster's `SLURM_CONF`, or `None` when it cannot be
/// set up here and the test may be skipped.
fn cluster() -> Option<PathBuf> {
    let script = repo().join("scripts/slurm/setup.sh");
    let out = Command::new("bash")
        .arg(&script)
        .env("SLURM_DIR", slurm_dir())
        .stdin(Stdio::null())
        // The script's progress (an install takes a while) straight to the terminal.
        .stderr(Stdio::inherit())
        .output()
        .unwrap_or_else(|e| panic!("cannot run bash {}: {e}", script.display()));
    match out.status.code() {
        Some(0) => {
            let stdout = String::from_utf8_lossy(&out.stdout);
            let conf = stdout
                .lines()
                .find_map(|l| l.strip_prefix("export SLURM_CONF="))
                .unwrap_or_else(|| panic!("setup.sh printed no SLURM_CONF: {stdout}"));
            Some(PathBuf::from(conf.trim()))
        }
        Some(77) if in_ci() => {
            panic!("CI: no Slurm cluster can be set up on this machine (setup.sh exited 77)")
        }
        Some(77) => {
            let _ = writeln!(
                std::io::stderr().lock(),
                "SKIPPED slurm_sweep (CI is not set): scripts/slurm/setup.sh cannot set up \
                 a one-node Slurm cluster here (see its message above: run as root on \
                 Debian, or install slurm-wlm and munge). Under CI=true this is a failure."
            );
            None
        }
        code => panic!("{} failed (exit status {code:?})", script.display()),
    }
}

/// The jobs of one test run, in its own directory; on a panic it prints
/// what makes a failure diagnosable (job states, job logs, the daemons'
/// logs) and cancels what still runs.
struct Jobs {
    conf: PathBuf,
    dir: tempfile::TempDir,
    ids: Vec<String>,
}

impl Jobs {
    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        // The job scripts take the binary and the output directory from the
        // environment, which sbatch hands on to the jobs.
        c.current_dir(self.dir.path())
            .env("SLURM_CONF", &self.conf)
            .env("DRIVELINE", env!("CARGO_BIN_EXE_driveline"))
            .env("SWEEP_DIR", self.dir.path().join("sweep"))
            .stdin(Stdio::null());
        c
    }

    /// Runs a Slurm client; its stdout, or a panic with its stderr.
    fn client(&self, program: &str, args: &[&str]) -> String {
        let out = self
            .command(program)
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {program}: {e}"));
        assert!(
            out.status.success(),
            "{program} {args:?} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// `sbatch --parsable ARGS`: the job id (the output may add `;cluster`).
    fn submit(&mut self, args: &[&str]) -> String {
        let mut all = vec!["--parsable"];
        all.extend_from_slice(args);
        let out = self.client("sbatch", &all);
        let id = out.trim().split(';').next().unwrap_or_default().to_owned();
        assert!(
            !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()),
            "sbatch printed no job id: {out:?}"
        );
        self.ids.push(id.clone());
        id
    }

    /// `scontrol show job ID`, one map of fields per job (one per task for
    /// an array). Slurm keeps finished jobs there for MinJobAge (300 s), so
    /// this gives their end states without accounting (sacct).
    fn show(&self, id: &str) -> Vec<HashMap<String, String>> {
        self.client("scontrol", &["--oneliner", "show", "job", id])
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                l.split_whitespace()
                    .filter_map(|f| f.split_once('='))
                    .map(|(k, v)| (k.to_owned(), v.to_owned()))
                    .collect()
            })
            .collect()
    }

    fn read(&self, name: &str) -> String {
        let p = self.dir.path().join(name);
        std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
    }
}

impl Drop for Jobs {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            return;
        }
        let mut report = String::from("\n=== slurm_sweep failed; what Slurm says:\n");
        if !self.ids.is_empty() {
            let ids = self.ids.join(",");
            for (program, args) in [
                ("scontrol", vec!["--oneliner", "show", "job", ids.as_str()]),
                ("scancel", vec![ids.as_str()]),
                ("sinfo", vec!["-N", "-l"]),
            ] {
                if let Ok(out) = self.command(program).args(&args).output() {
                    report += &format!(
                        "--- {program} {}\n{}{}",
                        args.join(" "),
                        String::from_utf8_lossy(&out.stdout),
                        String::from_utf8_lossy(&out.stderr)
                    );
                }
            }
        }
        let mut logs: Vec<PathBuf> = std::fs::read_dir(self.dir.path())
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        logs.retain(|p| p.extension().is_some_and(|x| x == "out"));
        logs.sort();
        let daemons = slurm_dir();
        logs.extend(
            ["log/slurmctld.log", "log/slurmd.log", "munge/munged.log"].map(|f| daemons.join(f)),
        );
        for p in logs {
            let text = std::fs::read_to_string(&p).unwrap_or_else(|e| format!("({e})\n"));
            let lines: Vec<&str> = text.lines().collect();
            let tail = &lines[lines.len().saturating_sub(60)..];
            report += &format!("--- {} (last {} lines)\n", p.display(), tail.len());
            for l in tail {
                report += l;
                report.push('\n');
            }
        }
        let _ = writeln!(std::io::stderr().lock(), "{report}");
    }
}

/// The ISO time that the job scripts' `LABEL` line ends with
/// (`… start 2026-01-01T00:00:00.000Z`); same format, so they order as strings.
fn stamp<'a>(log: &'a str, label: &str) -> &'a str {
    log.lines()
        .find_map(|l| l.rsplit_once(&format!(" {label} ")).map(|(_, t)| t.trim()))
        .unwrap_or_else(|| panic!("no `{label} <time>` line in the log:\n{log}"))
}

#[test]
fn slurm_array_shards_and_dependent_merge_equal_the_single_machine_sweep() {
    let Some(conf) = cluster() else { return };
    let driveline = env!("CARGO_BIN_EXE_driveline");
    let config = repo().join("hil-configs/paper/baseline.toml");
    let config = config.to_str().expect("UTF-8 repo path");
    let mut sweep_args = vec!["--config", config];
    sweep_args.extend_from_slice(&GRID);

    // Under the target directory rather than /tmp: on a real cluster the
    // nodes share the checkout, seldom a /tmp.
    let dir = tempfile::Builder::new()
        .prefix("slurm-sweep-")
        .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
        .expect("temp dir");
    let mut jobs = Jobs {
        conf,
        dir,
        ids: Vec::new(),
    };
    let scripts = repo().join("scripts/slurm");
    let sweep_sbatch = scripts.join("sweep.sbatch");
    let merge_sbatch = scripts.join("merge.sbatch");
    let started = Instant::now();
    let array = format!("--array=1-{SHARDS}");
    let mut args = vec![array.as_str(), sweep_sbatch.to_str().expect("UTF-8 path")];
    args.extend_from_slice(&sweep_args);
    let array_id = jobs.submit(&args);
    let after = format!("--dependency=afterok:{array_id}");
    let merge_id = jobs.submit(&[&after, merge_sbatch.to_str().expect("UTF-8 path")]);

    // Until the merge has ended: it cannot start before the array has.
    let merge = loop {
        let job = jobs.show(&merge_id).remove(0);
        let state = job.get("JobState").cloned().unwrap_or_default();
        if !matches!(
            state.as_str(),
            "PENDING" | "CONFIGURING" | "RUNNING" | "COMPLETING" | "REQUEUED" | "RESIZING"
        ) {
            break job;
        }
        assert!(
            started.elapsed() < TIMEOUT,
            "the merge job is still {state} after {TIMEOUT:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let wall = started.elapsed();

    let tasks = jobs.show(&array_id);
    assert_eq!(tasks.len(), SHARDS, "one job per array task: {tasks:?}");
    for t in &tasks {
        assert_eq!(
            (t["JobState"].as_str(), t["ExitCode"].as_str()),
            ("COMPLETED", "0:0"),
            "array task {}",
            t["ArrayTaskId"]
        );
    }
    assert_eq!(
        (merge["JobState"].as_str(), merge["ExitCode"].as_str()),
        ("COMPLETED", "0:0"),
        "merge job"
    );

    // The dependency held: the merge started after every shard had written
    // its part (the scripts' own millisecond stamps; scontrol's are seconds).
    let merge_log = jobs.read(&format!("driveline-merge-{merge_id}.out"));
    let merge_start = stamp(&merge_log, "start");
    for k in 1..=SHARDS {
        let log = jobs.read(&format!("driveline-sweep-{array_id}_{k}.out"));
        assert!(
            log.contains(&format!("(shard {k}/{SHARDS} of a {POINTS}-point grid)")),
            "task {k} ran another shard:\n{log}"
        );
        let done = stamp(&log, "done");
        assert!(
            merge_start > done,
            "merge started at {merge_start}, before task {k} was done at {done}"
        );
    }
    assert!(
        merge_log.contains(&format!(
            "merged {SHARDS} parts: {POINTS} points of {POINTS}"
        )),
        "{merge_log}"
    );

    // The same sweep on this machine alone.
    let single = jobs.dir.path().join("single");
    let out = Command::new(driveline)
        .arg("sweep")
        .args(&sweep_args)
        .arg("--out")
        .arg(&single)
        .env_remove("RAYON_NUM_THREADS")
        .output()
        .expect("run driveline sweep");
    assert!(
        out.status.success(),
        "single-machine sweep failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Byte for byte: sweep.csv has no column that varies from run to run
    // (no wall time, host or thread count; every point is deterministic),
    // and the merged manifest is the unsharded one (`shard: null`).
    let merged = jobs.dir.path().join("sweep/merged");
    for file in ["sweep.csv", "sweep.json"] {
        let a = jobs.read(&format!("sweep/merged/{file}"));
        let b = std::fs::read_to_string(single.join(file)).expect("single-machine table");
        if let Some((i, (x, y))) = a
            .lines()
            .zip(b.lines())
            .enumerate()
            .find(|(_, (x, y))| x != y)
        {
            panic!(
                "{} differs from the single-machine {file} at line {}:\n  merged: {x}\n  single: {y}",
                merged.join(file).display(),
                i + 1
            );
        }
        assert_eq!(a, b, "{file}: same lines, different length");
    }
    assert_eq!(
        jobs.read("sweep/merged/sweep.csv").lines().count(),
        1 + POINTS
    );

    let _ = writeln!(
        std::io::stderr().lock(),
        "slurm_sweep: {SHARDS}-task array and dependent merge of a {POINTS}-point sweep \
         took {:.1} s from submission to the merge's end",
        wall.as_secs_f64()
    );
}

/// docs/calibration.md shows the job scripts as they are, not a sketch of
/// them: each is there whole, in a code block.
#[test]
fn calibration_doc_shows_the_job_scripts_this_test_runs() {
    let doc = std::fs::read_to_string(repo().join("docs/calibration.md")).expect("the doc");
    for script in ["sweep.sbatch", "merge.sbatch"] {
        let text =
            std::fs::read_to_string(repo().join("scripts/slurm").join(script)).expect("the script");
        assert!(
            doc.contains(&format!("`scripts/slurm/{script}`:\n\n```sh\n{text}```\n")),
            "docs/calibration.md does not show scripts/slurm/{script} as it is; copy it in again"
        );
    }
}
