//! `scenario.tip.rise_rate_nm_per_s` / `fall_rate_nm_per_s`: alternatives to the ramp durations.

use std::path::PathBuf;

use driveline_hil::config::{self, Override};

fn set(name: &str, value: &str) -> Override {
    Override {
        name: name.into(),
        value: value.into(),
    }
}

fn write(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("baseline.toml"), config::EMBEDDED_BASELINE).unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    (dir, p)
}

#[test]
fn a_rise_rate_gives_the_same_ramp_as_its_duration() {
    // The baseline: 110 N m over 0.065 s.
    let by_time = config::load_embedded(&[]).unwrap();
    let by_rate =
        config::load_embedded(&[set("scenario.tip.rise_rate_nm_per_s", "1692.3076923076924")])
            .unwrap();
    let (a, b) = (
        by_time.scenario.mean_torque.points(),
        by_rate.scenario.mean_torque.points(),
    );
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        assert!((p.0 - q.0).abs() < 1e-12 && p.1 == q.1, "{a:?} vs {b:?}");
    }
    let fall = config::load_embedded(&[set("scenario.tip.fall_rate_nm_per_s", "1100")]).unwrap();
    let pts = fall.scenario.mean_torque.points();
    let (t_hold_end, t_end) = (pts[pts.len() - 2].0, pts[pts.len() - 1].0);
    assert!((t_end - t_hold_end - 0.1).abs() < 1e-12, "{pts:?}");
}

#[test]
fn a_variation_giving_the_rate_replaces_the_inherited_duration() {
    let (_d, p) = write(
        "fast.toml",
        "extends = \"baseline.toml\"\n[scenario.tip]\nrise_rate_nm_per_s = 11000.0\n",
    );
    let cfg = config::load(&p, &[]).unwrap();
    let pts = cfg.scenario.mean_torque.points();
    assert!((pts[2].0 - pts[1].0 - 0.01).abs() < 1e-12, "{pts:?}");
}

#[test]
fn both_in_one_file_is_an_error_naming_file_and_field() {
    let text = config::EMBEDDED_BASELINE.replace(
        "rise_s = 0.065",
        "rise_s = 0.065\nrise_rate_nm_per_s = 2000.0",
    );
    let (_d, p) = write("both.toml", &text);
    let msg = config::load(&p, &[]).unwrap_err().to_string();
    assert!(msg.contains(&p.display().to_string()), "{msg}");
    assert!(msg.contains("scenario.tip.rise_rate_nm_per_s"), "{msg}");
    assert!(msg.contains("not both"), "{msg}");
}

#[test]
fn neither_is_an_error_naming_the_field() {
    let text = config::EMBEDDED_BASELINE.replace("fall_s = 0.065", "");
    let (_d, p) = write("neither.toml", &text);
    let msg = config::load(&p, &[]).unwrap_err().to_string();
    assert!(msg.contains(&p.display().to_string()), "{msg}");
    assert!(msg.contains("scenario.tip.fall_s"), "{msg}");
    assert!(msg.contains("fall_rate_nm_per_s"), "{msg}");
}

#[test]
fn a_rate_must_be_positive_and_finite() {
    let (_d, p) = write("v.toml", "extends = \"baseline.toml\"\n");
    for bad in ["0", "-5.0", "nan", "inf"] {
        let msg = config::load(&p, &[set("scenario.tip.rise_rate_nm_per_s", bad)])
            .unwrap_err()
            .to_string();
        assert!(msg.contains(&p.display().to_string()), "{msg}");
        assert!(msg.contains("scenario.tip.rise_rate_nm_per_s"), "{msg}");
        assert!(msg.contains("> 0"), "{bad}: {msg}");
    }
}

#[test]
fn a_rate_without_a_torque_change_is_an_error() {
    let msg = config::load_embedded(&[
        set("scenario.tip.peak_torque_nm", "30.0"),
        set("scenario.tip.rise_rate_nm_per_s", "1000.0"),
    ])
    .unwrap_err()
    .to_string();
    assert!(msg.contains("scenario.tip.rise_rate_nm_per_s"), "{msg}");
    assert!(msg.contains("no ramp"), "{msg}");
}
