//! The systemd side: every unit verifies, the node's unit rates ≤ 2.0 on
//! `systemd-analyze security`, and the node speaks the notify protocol:
//! READY once the loop runs, watchdog pets while it keeps up and none while
//! it is stopped (SIGSTOP), so systemd would restart it.

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The units with ExecStart pointing at the binary under test (the installed path does not exist here).
fn units_for_test(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(repo().join("systemd")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "service") {
            let text = std::fs::read_to_string(&p)
                .unwrap()
                .replace("/usr/local/bin/driveline", env!("CARGO_BIN_EXE_driveline"));
            let dst = dir.join(p.file_name().unwrap());
            std::fs::write(&dst, text).unwrap();
            out.push(dst);
        }
    }
    assert!(!out.is_empty());
    out
}

fn analyze(args: &[&str], unit: &Path) -> (bool, String) {
    let out = Command::new("systemd-analyze")
        .args(args)
        .arg(unit)
        .output()
        .expect("systemd-analyze runs (scripts/test.sh installs systemd when missing)");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn every_unit_verifies() {
    let dir = tempfile::tempdir().unwrap();
    for unit in units_for_test(dir.path()) {
        let (ok, text) = analyze(&["verify"], &unit);
        assert!(ok && text.trim().is_empty(), "{}: {text}", unit.display());
    }
}

fn exposure(unit: &Path) -> (f64, String) {
    let (_, text) = analyze(&["security", "--offline=true"], unit);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| panic!("{text}"));
    let score: f64 = line
        .split(':')
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap();
    (score, line.to_owned())
}

#[test]
fn the_node_unit_rates_at_most_2_on_systemd_analyze_security() {
    let dir = tempfile::tempdir().unwrap();
    let unit = units_for_test(dir.path())
        .into_iter()
        .find(|u| u.ends_with("driveline-hil@.service"))
        .unwrap();
    let (score, line) = exposure(&unit);
    assert!(score <= 2.0, "{line}");
    // What the node needs stays granted.
    let unit_text = std::fs::read_to_string(&unit).unwrap();
    for needed in [
        "CPUSchedulingPolicy=fifo",
        "LimitMEMLOCK=infinity",
        "LimitRTPRIO=",
        "CPUAffinity=",
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK",
    ] {
        assert!(unit_text.contains(needed), "{needed}");
    }
}

#[test]
fn the_logger_unit_rates_at_most_2_and_shares_the_nodes_ipc_root() {
    let dir = tempfile::tempdir().unwrap();
    let units = units_for_test(dir.path());
    let find = |name: &str| units.iter().find(|u| u.ends_with(name)).unwrap().clone();
    let logger = find("driveline-logger@.service");
    let (score, line) = exposure(&logger);
    assert!(score <= 2.0, "{line}");
    // Both units run with a private /tmp, so iceoryx2's root must be elsewhere
    // and the same for both; neither may get its own /dev/shm.
    let env = "Environment=DRIVELINE_IPC_ROOT=/run/driveline-hil/ipc";
    for unit in [find("driveline-hil@.service"), logger] {
        let text = std::fs::read_to_string(&unit).unwrap();
        assert!(text.contains(env), "{}: {env}", unit.display());
        assert!(text.contains("driveline-hil/ipc"), "{}", unit.display());
        assert!(!text.contains("PrivateDevices=yes"), "{}", unit.display());
        assert!(text.contains("RemoveIPC=no"), "{}", unit.display());
    }
}

#[test]
fn networkd_files_define_vcan0_and_can0() {
    let netdev = std::fs::read_to_string(repo().join("systemd/80-vcan0.netdev")).unwrap();
    assert!(
        netdev.contains("[NetDev]")
            && netdev.contains("Kind=vcan")
            && netdev.contains("Name=vcan0")
    );
    let can = std::fs::read_to_string(repo().join("systemd/80-can0.network")).unwrap();
    assert!(can.contains("Name=can0") && can.contains("BitRate=") && can.contains("RestartSec="));
}

/// Collects notify datagrams for `dur`.
fn collect(sock: &UnixDatagram, dur: Duration) -> Vec<String> {
    let end = Instant::now() + dur;
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    while Instant::now() < end {
        if let Ok(n) = sock.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    }
    got
}

#[test]
fn the_node_notifies_ready_and_pets_the_watchdog_only_while_it_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify.sock");
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let mut node = Command::new(env!("CARGO_BIN_EXE_driveline"))
        .args(["run", "--duration", "30", "--priority", "0"])
        .env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "400000")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = node.id() as libc::pid_t;
    let running = collect(&sock, Duration::from_millis(1500));
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let stopped = collect(&sock, Duration::from_millis(1200));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let resumed = collect(&sock, Duration::from_millis(1500));
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let status = node.wait().unwrap();
    assert!(
        status.success(),
        "SIGTERM must stop the node cleanly: {status}"
    );
    let pets = |v: &[String]| v.iter().filter(|m| m.contains("WATCHDOG=1")).count();
    assert!(running.iter().any(|m| m.contains("READY=1")), "{running:?}");
    assert!(pets(&running) >= 3, "pets while running: {running:?}");
    // A message already in flight when the process stopped may still arrive.
    assert!(pets(&stopped) <= 1, "pets while stopped: {stopped:?}");
    assert!(pets(&resumed) >= 2, "pets after SIGCONT: {resumed:?}");
}
