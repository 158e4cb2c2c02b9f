//! A Python with one PyPI tool for the tests that check against it: asammdf
//! (`tests/mf4_asammdf.rs`, `tests/telemetry_log.rs`), cantools
//! (`tests/can_cantools.rs`) and opendbc (`tests/can_checksum.rs`).

#![allow(dead_code)] // each test that includes this uses a part of it

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// A Python with `tool` (`asammdf`, `cantools`, `opendbc`) and the rest of
/// `tests/<tool>/requirements.txt`, made by `tests/support/python-venv.sh`
/// in a venv under the target directory. Under CI (`CI` set), failing to set
/// it up fails the test; elsewhere the comparison is skipped with the reason
/// printed.
pub fn venv_python(tool: &str) -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{tool}-venv"));
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let script = tests.join("support/python-venv.sh");
    let why = match Command::new("bash")
        .arg(&script)
        .arg(&venv)
        .arg(tests.join(tool).join("requirements.txt"))
        .arg(tool)
        .stdin(Stdio::null())
        .output()
    {
        Ok(out) if out.status.success() => {
            let python = String::from_utf8_lossy(&out.stdout).trim().to_owned();
            return Some(PathBuf::from(python));
        }
        Ok(out) => format!(
            "{} exited with {}:\n{}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(e) => format!("cannot run bash {}: {e}", script.display()),
    };
    let in_ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0");
    if in_ci {
        panic!("{tool} comparison cannot run, and CI is set so it may not be skipped: {why}");
    }
    eprintln!("SKIPPED {tool} comparison (CI is not set): {why}");
    None
}

/// Runs `tests/<script>` with `python` and `args`, feeds it `input` on
/// stdin, and returns its stdout; panics with its stderr if it fails.
pub fn run_script(python: &Path, script: &str, args: &[&str], input: &[u8]) -> Vec<u8> {
    use std::io::Write as _;
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join(script);
    let mut child = Command::new(python)
        .arg(&path)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    // Written from a thread, so that a script answering as it reads cannot
    // fill its stdout pipe while we are still writing.
    let mut stdin = child.stdin.take().expect("stdin is piped");
    let input = input.to_vec();
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let out = child.wait_with_output().expect("wait for the script");
    writer
        .join()
        .expect("stdin writer")
        .expect("write the script's stdin");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// The directory of opendbc's DBCs, as the package at `python` installed them.
pub fn opendbc_dbc_dir(python: &Path) -> PathBuf {
    let out = Command::new(python)
        .args([
            "-c",
            "import opendbc, os; print(os.path.join(os.path.dirname(opendbc.__file__), 'dbc'))",
        ])
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).expect("utf-8").trim())
}
