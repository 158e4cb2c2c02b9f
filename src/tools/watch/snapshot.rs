//! `--once`: the watch without a terminal.
//!
//! [`gather`] subscribes, waits for the node's status and folds samples for
//! a moment; [`snapshot`] turns the state into plain text (the status as
//! `driveline status` prints it, then speeds, meshes, the drive — clutches,
//! converter, gear — and the newest clunk events) for the command layer to
//! print.

use std::time::{Duration, Instant};

use super::state::{rpm, WatchState};
use super::text::{contact_name, drive_text, fmt_energy, headline, no_negative_zero};
use super::WatchError;
use crate::telemetry::subscriber::{Streams, TelemetrySubscriber};

/// The state as plain text: the status (as `driveline status` prints it),
/// then speeds, meshes, the drive (for a model with clutches, a converter or
/// a gearbox) and the newest clunk events.
pub fn snapshot(s: &WatchState) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "driveline watch: instance {} — {}",
        s.instance(),
        headline(s)
    );
    if let Some(st) = s.status() {
        out.push_str(&crate::tools::status::describe(s.instance(), st));
    }
    let names = s.coordinates();
    if let Some(f) = s.frame() {
        let w = names.iter().map(|n| n.len()).max().unwrap_or(5);
        let span = s
            .history()
            .back()
            .zip(s.history().front())
            .map_or(0.0, |(b, a)| b.t_s - a.t_s);
        let _ = writeln!(
            out,
            "speeds at t = {:.3} s (frame {}; range over the last {span:.2} s):",
            f.sim_time_s, f.frame_index
        );
        for (i, n) in names.iter().enumerate() {
            let (lo, hi) = s.rpm_range(i).unwrap_or((0.0, 0.0));
            let _ = writeln!(
                out,
                "  {n:<w$}  {:>9.1} rpm   ({lo:.1} … {hi:.1} rpm)",
                rpm(f.omega_rad_s[i])
            );
        }
        let _ = writeln!(out, "meshes:");
        for (i, n) in s.mesh_names().iter().enumerate() {
            let m = &s.meshes()[i];
            let _ = writeln!(
                out,
                "  {n:<w$}  {:<5} for {}{:.3} s   x_rel {:+.4} mm   v_rel {:+.4} m/s   {} clunks{}",
                contact_name(m.contact),
                if m.since_before_watch { "≥ " } else { "" },
                (f.sim_time_s - m.since_t_s).max(0.0),
                no_negative_zero(m.x_mm, 4),
                no_negative_zero(m.v_m_s, 4),
                m.clunks,
                m.half_lash_mm().map_or(String::new(), |h| format!(
                    "   lash edge seen at ±{h:.4} mm"
                ))
            );
        }
        if let Some(d) = s.drive() {
            let _ = writeln!(out, "drive: {}", drive_text(&d));
        }
    } else {
        let _ = writeln!(out, "no frames received");
    }
    const NEWEST: usize = 10;
    let _ = writeln!(
        out,
        "clunk events: {} received{}",
        s.clunks().len(),
        if s.clunks().len() > NEWEST {
            format!(", newest {NEWEST}:")
        } else if s.clunks().is_empty() {
            String::new()
        } else {
            ":".into()
        }
    );
    for c in s.clunks().iter().rev().take(NEWEST) {
        let e = &c.sample;
        let _ = writeln!(
            out,
            "  #{:<4} t {:>8.3} s  {:<14} {:<5} {:<6}  impact {:.3} m/s  severity {}  rebounds {}  {}",
            e.index,
            e.t_s,
            s.mesh_name(usize::from(e.mesh)),
            e.flank_name(),
            e.sided_name(),
            e.impact_velocity_m_s,
            fmt_energy(e.severity_j),
            e.rebounds,
            e.manoeuvre_name()
        );
    }
    let fc = s.frame_count();
    let _ = writeln!(
        out,
        "watch: {} frames received, {} lost; {} node restarts seen",
        fc.received,
        fc.lost,
        s.restarts()
    );
    out
}

/// `--once`: waits up to `wait` for the node's status, then gathers frames
/// for `settle` (so speeds and a short history are there) and returns the
/// state.
pub fn gather(instance: &str, wait: Duration, settle: Duration) -> Result<WatchState, WatchError> {
    let mut sub = TelemetrySubscriber::create(instance, "watch", Streams::DEFAULT)?;
    let mut state = WatchState::new(instance);
    let start = Instant::now();
    let mut settle_from = None;
    loop {
        let now = Instant::now();
        sub.drain(|r| state.fold(r, now))?;
        state.tick(now, sub.node_present());
        if state.status().is_some() && settle_from.is_none() {
            settle_from = Some(now);
        }
        match settle_from {
            Some(t) if now.saturating_duration_since(t) >= settle && state.frame().is_some() => {
                return Ok(state)
            }
            // A node that publishes status but no frames still gets its
            // snapshot, once the wait is over.
            Some(_) if now.saturating_duration_since(start) >= wait + settle => return Ok(state),
            None if now.saturating_duration_since(start) >= wait => {
                return Err(WatchError::NoNode {
                    instance: instance.to_owned(),
                    waited_s: wait.as_secs_f64(),
                })
            }
            _ => {}
        }
        sub.wait(Duration::from_millis(10));
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{clunk, run_for, run_shift_for, MESHES, NAMES};
    use super::*;

    #[test]
    fn the_snapshot_has_the_instance_speeds_meshes_and_clunks() {
        let t0 = Instant::now();
        let mut s = run_for(2.0, t0);
        s.fold_clunk(&clunk(5, 0, 1.5), t0);
        let text = snapshot(&s);
        assert!(
            text.starts_with("driveline watch: instance bench1 — RUNNING"),
            "{text}"
        );
        assert!(text.contains("instance bench1: running"), "{text}");
        for n in NAMES.iter().chain(&MESHES) {
            assert!(text.contains(n), "no `{n}` in\n{text}");
        }
        let want = format!("{:.1} rpm", rpm(s.frame().unwrap().omega_rad_s[0]));
        assert!(text.contains(&want), "{text}");
        assert!(text.contains("#5"), "{text}");
        assert!(
            text.contains("transmission   coast double  impact 0.123 m/s"),
            "{text}"
        );
        assert!(!text.contains("drive:"), "{text}");
    }

    #[test]
    fn the_snapshot_has_the_gear_the_converter_and_the_clutches() {
        let text = snapshot(&run_shift_for(0.85, Instant::now()));
        let want = "drive: gear 2 → 3, inertia phase · converter speed ratio 0.998 · \
                    clutches lockup stuck +0.0 rpm, gear 2 clutch slip- -95.5 rpm, \
                    gear 3 clutch slip+ +191.0 rpm\n";
        assert!(text.contains(want), "no `{want}` in\n{text}");
    }
}
