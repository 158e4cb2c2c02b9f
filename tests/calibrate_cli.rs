//! `driveline calibrate` and `driveline sweep` end to end, as a user runs them.

use std::process::Command;

fn driveline(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driveline"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn events_of_sim(set: &str) -> u64 {
    let dir = tempfile::tempdir().unwrap();
    let out = driveline(&[
        "sim",
        "--out",
        dir.path().to_str().unwrap(),
        "--decimate",
        "0",
        "--set",
        set,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    summary["events"].as_u64().unwrap()
}

#[test]
fn calibrate_brackets_the_limit_and_its_json_reproduces_with_sim_set() {
    let dir = tempfile::tempdir().unwrap();
    let out = driveline(&[
        "calibrate",
        "--max-impacts",
        "10",
        "--range",
        "200:20000",
        "--json",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["parameter"], "scenario.tip.rise_rate_nm_per_s");
    let (below, above) = (&j["below"], &j["above"]);
    let (vb, va) = (
        below["value"].as_f64().unwrap(),
        above["value"].as_f64().unwrap(),
    );
    assert!(vb < va && (va - vb) <= 0.05 * vb, "{vb} .. {va}");
    assert!(below["impacts"].as_u64().unwrap() <= 10);
    assert!(above["impacts"].as_u64().unwrap() > 10);
    for side in [below, above] {
        let set = format!(
            "scenario.tip.rise_rate_nm_per_s={}",
            side["value"].as_f64().unwrap()
        );
        assert_eq!(
            events_of_sim(&set),
            side["impacts"].as_u64().unwrap(),
            "{set}"
        );
    }
    for sub in ["below", "above"] {
        assert!(dir.path().join(sub).join("events.csv").exists());
        assert!(dir.path().join(sub).join("summary.json").exists());
    }
    assert!(dir.path().join("calibration.json").exists());
}

#[test]
fn calibrate_refuses_a_range_that_does_not_bracket_the_limit() {
    let out = driveline(&[
        "calibrate",
        "--max-impacts",
        "0",
        "--range",
        "200:400",
        "--set",
        "scenario.duration_s=0.5",
    ]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("low end already exceeds") || e.contains("high end stays"),
        "{e}"
    );
    let out = driveline(&[
        "calibrate",
        "--max-impacts",
        "1000",
        "--range",
        "200:400",
        "--set",
        "scenario.duration_s=0.3",
    ]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("high end stays within the limit"), "{e}");
    let out = driveline(&["calibrate", "--max-impacts", "3", "--range", "5:1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("LO:HI"));
}

#[test]
fn sweep_writes_csv_and_plots_and_rejects_bad_params() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let out = driveline(&[
        "sweep",
        "--param",
        "scenario.tip.rise_rate_nm_per_s=1000:3000:2",
        "--param",
        "damping.first_mode=0.05:0.1:2",
        "--set",
        "scenario.duration_s=0.3",
        "--out",
        d,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "sweep.csv",
        "sweep.json",
        "impacts_vs_rate.png",
        "heatmap_events.png",
    ] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
    let out = driveline(&["sweep", "--param", "lash=1:2", "--out", d]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("NAME=START:STOP:STEPS"));
    let out = driveline(&[
        "sweep",
        "--param",
        "a.b=1:2:2",
        "--shard",
        "3/2",
        "--out",
        d,
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("K/N"));
}
