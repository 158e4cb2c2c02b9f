//! `driveline log` and `driveline status` against real `driveline run`
//! processes over iceoryx2: the `.mf4` of a real run, opened with asammdf,
//! holds every frame with the values of the node's own offline replay;
//! loggers started before or after the node, killed and restarted, or
//! several at once never change what the node does; a node killed with
//! SIGKILL is restarted under the same instance and followed by the same
//! logger.
//!
//! Each test uses its own instance name (tests run in parallel). Timing is
//! only used to sequence processes, never asserted.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value as Json;

#[path = "support/notify.rs"]
mod notify;
use notify::Notify;
#[path = "support/python_venv.rs"]
mod python_venv;
use python_venv::venv_python;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_driveline")
}

fn instance(name: &str) -> String {
    format!("tlog-{}-{name}", std::process::id())
}

fn node(instance: &str, duration_s: f64, dir: &Path) -> Child {
    std::fs::create_dir_all(dir).unwrap();
    Command::new(bin())
        .args(["run", "--priority", "0", "--instance", instance])
        .args(["--duration", &duration_s.to_string()])
        .arg("--record")
        .arg(dir.join("rec"))
        .arg("--stats-json")
        .arg(dir.join("stats.json"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start driveline run")
}

/// `driveline log` into `out`, returned once it is subscribed (`READY=1`): a
/// logger started "before the node" really is.
fn logger(instance: &str, out: &Path) -> Child {
    let mut cmd = Command::new(bin());
    cmd.args(["log", "--instance", instance, "--out"])
        .arg(out)
        .arg("--summary-json")
        .arg(out.with_extension("summary.json"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let dir = out.parent().expect("the output has a directory");
    let name = out.file_stem().expect("a file name").to_string_lossy();
    Notify::bind(dir, &name)
        .and_then(|n| n.spawn_ready(&mut cmd, Duration::from_secs(60)))
        .expect("start driveline log")
}

fn signal(child: &Child, sig: i32) {
    let r = unsafe { libc::kill(child.id() as i32, sig) };
    assert_eq!(r, 0, "kill({}, {sig})", child.id());
}

fn finish(child: Child, what: &str) -> Output {
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "{what} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Waits until the node's status service answers (the node's loop runs).
fn wait_for_node(instance: &str) -> Json {
    let start = Instant::now();
    loop {
        let out = Command::new(bin())
            .args(["status", "--json", "--wait", "2", "--instance", instance])
            .output()
            .expect("driveline status");
        if out.status.success() {
            return serde_json::from_slice(&out.stdout).expect("status prints JSON");
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the node never published its status:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

fn summary(out: &Path) -> Json {
    let path = out.with_extension("summary.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// The replay of a record is bit-for-bit the live node: what `driveline replay` says.
fn replay_is_identical(dir: &Path) {
    let out = Command::new(bin())
        .arg("replay")
        .arg(dir.join("rec"))
        .output()
        .expect("driveline replay");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("identical to the live run"),
        "replay differs from the live run:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn u(j: &Json, path: &[&str]) -> u64 {
    let mut v = j;
    for p in path {
        v = &v[*p];
    }
    v.as_u64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {j}"))
}

#[test]
fn the_mf4_of_a_real_run_holds_every_frame_of_the_replayed_node() {
    let dir = tempfile::tempdir().unwrap();
    let inst = instance("mf4");
    let mf4 = dir.path().join("run.mf4");
    // The logger first: it creates the services the node then opens.
    let log = logger(&inst, &mf4);
    let run = node(&inst, 3.0, dir.path());
    finish(run, "driveline run");
    signal(&log, libc::SIGINT);
    let out = finish(log, "driveline log");
    let s = summary(&mf4);
    let stats: Json =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("stats.json")).unwrap())
            .unwrap();
    // Every frame the node computed: 3000 deadlines, plus the frames of a
    // catch-up burst at the last one on a loaded machine.
    let frames = u(&stats, &["frames"]);
    assert!(frames >= 3000, "{stats}");
    assert_eq!(u(&s, &["counts", "frames", "received"]), frames, "{s}");
    assert_eq!(u(&s, &["counts", "frames", "lost"]), 0, "{s}");
    assert_eq!(s["rows"][0], frames, "{s}");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("wrote {frames} frames")),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(stats["telemetry_dropped"], 0, "{stats}");
    let clunks = u(&stats, &["node", "clunk_events"]);
    assert!(clunks > 0, "the run must pass the tip-out clunks");
    assert_eq!(s["rows"][2], clunks, "every clunk event logged: {s}");

    // The node's own offline trace: the replay of its record.
    let trace = dir.path().join("trace.csv");
    let rep = Command::new(bin())
        .arg("replay")
        .arg(dir.path().join("rec"))
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    assert!(
        rep.status.success(),
        "{}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let Some(python) = venv_python("asammdf") else {
        return;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/asammdf/compare_trace.py");
    let cmp = Command::new(python)
        .arg(script)
        .arg(&mf4)
        .arg(&trace)
        .output()
        .unwrap();
    assert!(
        cmp.status.success(),
        "compare_trace.py: {}",
        String::from_utf8_lossy(&cmp.stderr)
    );
    let r: Json = serde_json::from_slice(&cmp.stdout).unwrap();
    assert_eq!(r["frames_in_log"], frames, "{r}");
    assert_eq!(r["first_frame"], 0, "{r}");
    assert_eq!(r["frames_compared"], frames, "{r}");
    assert_eq!(r["mismatches"], 0, "{r}");
    assert_eq!(r["units"]["omega_turbine"], "rad/s", "{r}");
    assert!(u(&r, &["values_compared"]) >= frames * 13, "{r}");
}

/// The unsigned values of channel `name` of the `frames` group of `mf4`
/// (read by mdf4-rs), with its unit.
fn frame_channel(mf4: &Path, name: &str) -> (String, Vec<Option<mdf4_rs::DecodedValue>>) {
    let mdf = mdf4_rs::MDF::from_file(mf4.to_str().unwrap()).unwrap();
    let groups = mdf.channel_groups();
    let frames = groups
        .iter()
        .find(|g| g.name().unwrap().as_deref() == Some("frames"))
        .expect("a frames group");
    let channels = frames.channels();
    let ch = channels
        .iter()
        .find(|c| c.name().unwrap().as_deref() == Some(name))
        .unwrap_or_else(|| {
            let names: Vec<_> = channels.iter().map(|c| c.name().unwrap()).collect();
            panic!("no channel {name} among {names:?}")
        });
    (ch.unit().unwrap().unwrap_or_default(), ch.values().unwrap())
}

fn unsigned(values: &[Option<mdf4_rs::DecodedValue>]) -> Vec<u64> {
    values
        .iter()
        .map(|v| match v {
            Some(mdf4_rs::DecodedValue::UnsignedInteger(u)) => *u,
            other => panic!("not an unsigned value: {other:?}"),
        })
        .collect()
}

#[test]
fn the_mf4_of_a_converter_car_shifting_has_its_clutch_converter_and_gear_channels() {
    let dir = tempfile::tempdir().unwrap();
    let inst = instance("clutches");
    let mf4 = dir.path().join("shift.mf4");
    let log = logger(&inst, &mf4);
    let config =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/converter-upshift.toml");
    // The lock-up clutch closed by the scenario's controller, as offline.
    let run = Command::new(bin())
        .args(["run", "--priority", "0", "--instance", &inst])
        .args(["--duration", "1.6"])
        .arg("--config")
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start driveline run");
    finish(run, "driveline run");
    signal(&log, libc::SIGINT);
    finish(log, "driveline log");
    let s = summary(&mf4);
    assert_eq!(u(&s, &["counts", "frames", "lost"]), 0, "{s}");
    assert_eq!(
        s["rows"][0],
        u(&s, &["counts", "frames", "received"]),
        "{s}"
    );

    for (name, unit) in [
        ("clutch_slip_lockup", "rad/s"),
        ("clutch_slip_gear", "rad/s"),
        ("clutch_slip_oncoming_gear", "rad/s"),
        ("clutch_torque_lockup", "N*m"),
        ("clutch_torque_gear", "N*m"),
        ("clutch_capacity_oncoming_gear", "N*m"),
        ("converter_speed_ratio", ""),
        ("converter_pump_torque", "N*m"),
        ("converter_turbine_torque", "N*m"),
    ] {
        assert_eq!(frame_channel(&mf4, name).0, unit, "{name}");
    }
    // 2nd, then 3rd; the shift's phases between; the on-coming slot empty
    // (255) outside the shift; the lock-up clutch stuck (0) throughout.
    let gear = unsigned(&frame_channel(&mf4, "gear").1);
    assert!(gear.len() >= 1600, "{} frames", gear.len());
    assert_eq!((gear[0], gear[gear.len() - 1]), (2, 3));
    let mut phases = unsigned(&frame_channel(&mf4, "shift_phase").1);
    phases.dedup();
    assert!(
        phases == [0, 2, 3, 0] || phases == [0, 1, 2, 3, 0],
        "{phases:?}"
    );
    let requested = unsigned(&frame_channel(&mf4, "requested_gear").1);
    assert_eq!(requested[requested.len() - 1], 3);
    let oncoming = unsigned(&frame_channel(&mf4, "clutch_state_oncoming_gear").1);
    assert_eq!((oncoming[0], oncoming[oncoming.len() - 1]), (255, 255));
    assert!(oncoming.iter().any(|&c| c != 255), "no shift in the log");
    let lockup = unsigned(&frame_channel(&mf4, "clutch_state_lockup").1);
    assert!(lockup.iter().all(|&c| c == 0), "the lock-up clutch slipped");
}

#[test]
fn loggers_that_come_go_and_die_do_not_change_the_node() {
    let dir = tempfile::tempdir().unwrap();
    let inst = instance("churn");
    let path = |n: &str| dir.path().join(format!("{n}.mf4"));
    // A: from before the node to after it.
    let a = logger(&inst, &path("a"));
    let run = node(&inst, 8.0, dir.path());
    wait_for_node(&inst);
    // B: joins mid-run and is killed (SIGKILL: no clean-up of its own).
    let b = logger(&inst, &path("b"));
    std::thread::sleep(Duration::from_millis(1500));
    signal(&b, libc::SIGKILL);
    let _ = b.wait_with_output();
    // C and D: join after B died, so three follow the node at once.
    let c = logger(&inst, &path("c"));
    let d = logger(&inst, &path("d"));
    std::thread::sleep(Duration::from_millis(1500));
    // D stops mid-run, cleanly.
    signal(&d, libc::SIGTERM);
    let d_out = finish(d, "logger D");
    let status = wait_for_node(&inst);
    finish(run, "driveline run");
    signal(&a, libc::SIGINT);
    signal(&c, libc::SIGINT);
    finish(a, "logger A");
    finish(c, "logger C");

    // The node published every sample and did what the replay of its record does.
    let stats: Json =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("stats.json")).unwrap())
            .unwrap();
    assert_eq!(stats["telemetry_dropped"], 0, "{stats}");
    assert_eq!(u(&status, &["telemetry_dropped"]), 0, "{status}");
    replay_is_identical(dir.path());

    // A has every frame; C and D lost nothing from when they joined.
    let sa = summary(&path("a"));
    let frames = u(&stats, &["frames"]);
    assert!(frames >= 8000, "{stats}");
    assert_eq!(u(&sa, &["counts", "frames", "received"]), frames, "{sa}");
    assert_eq!(u(&sa, &["counts", "frames", "lost"]), 0, "{sa}");
    for (name, s) in [("c", summary(&path("c"))), ("d", summary(&path("d")))] {
        assert!(u(&s, &["counts", "frames", "received"]) > 0, "{name}: {s}");
        assert_eq!(u(&s, &["counts", "frames", "lost"]), 0, "{name}: {s}");
    }
    assert!(String::from_utf8_lossy(&d_out.stdout).contains("wrote "));
    // B's file was left unfinished; it exists with what B flushed.
    assert!(path("b").exists());
}

#[test]
fn a_node_killed_with_sigkill_restarts_under_its_instance_and_the_logger_follows() {
    let dir = tempfile::tempdir().unwrap();
    let inst = instance("kill");
    let mf4 = dir.path().join("log.mf4");
    let log = logger(&inst, &mf4);
    let first = node(&inst, 60.0, &dir.path().join("first"));
    wait_for_node(&inst);
    std::thread::sleep(Duration::from_millis(500));
    signal(&first, libc::SIGKILL);
    let _ = first.wait_with_output();
    // The same instance again: the dead node's publishers must be cleaned up
    // for the new ones to be created.
    let second = node(&inst, 2.0, &dir.path().join("second"));
    finish(second, "the restarted node");
    signal(&log, libc::SIGINT);
    finish(log, "driveline log");
    let s = summary(&mf4);
    assert!(u(&s, &["counts", "frames", "restarts"]) >= 1, "{s}");
    // The second node's 2000 frames all arrived after the restart.
    assert!(u(&s, &["counts", "frames", "received"]) >= 2000, "{s}");
    replay_is_identical(&dir.path().join("second"));
}

#[test]
fn a_logger_with_an_unusable_output_fails_at_once_with_the_path() {
    let dir = tempfile::tempdir().unwrap();
    // A directory that cannot be made, and an extension that is not written.
    for (out, says) in [
        (
            "/proc/driveline-no/run.mf4".to_owned(),
            "/proc/driveline-no",
        ),
        (
            dir.path().join("run.txt").to_string_lossy().into_owned(),
            "must end in .mf4 or .csv",
        ),
    ] {
        let o = Command::new(bin())
            .args(["log", "--instance", &instance("badout"), "--out", &out])
            .args(["--duration", "30"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{out}: {err}");
        assert!(err.contains(says), "{out}: {err}");
    }
    // A directory that does not exist yet is made.
    let nested = dir.path().join("a/b/run.mf4");
    let o = Command::new(bin())
        .args([
            "log",
            "--instance",
            &instance("mkdir"),
            "--duration",
            "0.2",
            "--out",
        ])
        .arg(&nested)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(nested.parent().unwrap().is_dir());
}
