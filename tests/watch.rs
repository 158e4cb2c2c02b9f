//! `driveline watch --once` end to end: a real node publishing over iceoryx2,
//! read by the built binary as a user would.
//!
//! Instance names carry the test's pid and name, since tests run in parallel
//! and every process of a machine shares iceoryx2's service names.

use std::process::{Child, Command, Output, Stdio};

fn driveline() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_driveline"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// A node that is stopped with SIGTERM (so it removes its iceoryx2 resources)
/// when the test ends, pass or fail.
struct Node(Child);

impl Drop for Node {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child's pid, which has not been reaped.
        unsafe {
            libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM);
        }
        let _ = self.0.wait();
    }
}

fn start_node(instance: &str) -> Node {
    let child = driveline()
        .args([
            "run",
            "--instance",
            instance,
            "--priority",
            "0",
            "--duration",
            "5",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("driveline run starts");
    Node(child)
}

fn watch_once(instance: &str, wait_s: &str) -> Output {
    driveline()
        .args(["watch", "--instance", instance, "--once", "--wait", wait_s])
        .output()
        .expect("driveline watch runs")
}

/// The rpm figures of a snapshot's speed line `  NAME  VALUE rpm   (LO … HI rpm)`.
fn speed_line(text: &str, name: &str) -> (f64, f64, f64) {
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{name} ")) && l.contains(" rpm"))
        .unwrap_or_else(|| panic!("no speed line for {name} in\n{text}"));
    let nums: Vec<f64> = line
        .replace(['(', ')', '…'], " ")
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    assert_eq!(nums.len(), 3, "{line}");
    (nums[0], nums[1], nums[2])
}

#[test]
fn watch_once_shows_the_instance_meshes_and_speeds_of_a_running_node() {
    let instance = format!("watch-once-{}", std::process::id());
    let _node = start_node(&instance);
    // --wait covers the node's start (config, model, iceoryx2 services).
    let out = watch_once(&instance, "20");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.starts_with(&format!("driveline watch: instance {instance} — ")),
        "{text}"
    );
    assert!(text.contains(&format!("instance {instance}: ")), "{text}");
    // The embedded baseline's meshes and coordinates, named by the node's
    // status (the watch has no config of its own).
    for name in ["transmission", "final_drive", "turbine", "wheel_hub"] {
        assert!(text.contains(name), "no `{name}` in\n{text}");
    }
    let mesh_line = text
        .lines()
        .find(|l| l.trim_start().starts_with("transmission "))
        .unwrap();
    assert!(
        ["gap", "drive", "coast"]
            .iter()
            .any(|c| mesh_line.contains(&format!(" {c} "))),
        "{mesh_line}"
    );
    assert!(
        mesh_line.contains(" mm") && mesh_line.contains(" m/s"),
        "{mesh_line}"
    );
    // Speeds are the node's, in rpm: each within its own recent range, and
    // the turbine turns faster than the wheels behind two reductions.
    let (turbine, lo, hi) = speed_line(&text, "turbine");
    let (wheel, wlo, whi) = speed_line(&text, "wheel_hub");
    assert!(
        lo <= turbine && turbine <= hi,
        "{turbine} not in {lo}..{hi}"
    );
    assert!(wlo <= wheel && wheel <= whi, "{wheel} not in {wlo}..{whi}");
    assert!(
        turbine > wheel && wheel > 0.0,
        "turbine {turbine} wheel {wheel}"
    );
    let received: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("watch: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no watch count in\n{text}"));
    assert!(received > 0, "{text}");
}

#[test]
fn watch_once_without_a_node_says_so_and_fails() {
    let instance = format!("watch-nobody-{}", std::process::id());
    let out = watch_once(&instance, "0.2");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("no node is publishing as instance `{instance}`")),
        "{err}"
    );
}
