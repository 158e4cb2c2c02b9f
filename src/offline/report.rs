//! Human and JSON reports of a model: the modal table beside the paper's Table 1.

use std::fmt::Write as _;

use serde::Serialize;

use crate::plant::model::{GearState, Model};

/// Table 1 of the study: (damped natural frequency Hz, damping ratio) of the nine flexible modes.
pub const PAPER_TABLE_1: [(f64, f64); 9] = [
    (5.0, 0.05),
    (30.5, 0.02),
    (32.6, 0.02),
    (91.6, 0.02),
    (119.0, 0.02),
    (401.0, 0.02),
    (1591.0, 0.02),
    (3343.0, 0.02),
    (3567.0, 0.02),
];

/// One mode in the JSON form.
#[derive(Debug, Clone, Serialize)]
pub struct ModeJson {
    /// Undamped natural frequency, Hz.
    pub frequency_hz: f64,
    /// Damped natural frequency, Hz.
    pub damped_frequency_hz: f64,
    /// Damping ratio from the state-space eigenvalue.
    pub damping_ratio: f64,
    /// Coordinates holding most of the mode's kinetic energy, largest first, with their shares.
    pub dominant: Vec<(String, f64)>,
}

/// `driveline modes --json`.
#[derive(Debug, Clone, Serialize)]
pub struct ModesJson {
    /// Rigid-body modes.
    pub rigid_body_modes: usize,
    /// Flexible modes ascending.
    pub modes: Vec<ModeJson>,
}

fn dominant(model: &Model, k: usize) -> Vec<(String, f64)> {
    let mode = &model.modes.modes[k];
    mode.dominant_coordinates()
        .into_iter()
        .take(3)
        .filter(|&i| mode.energy_share[i] >= 0.05)
        .map(|i| {
            (
                model.powertrain.coordinates[i].name.clone(),
                mode.energy_share[i],
            )
        })
        .collect()
}

/// The modal table as JSON.
pub fn modes_json(model: &Model) -> ModesJson {
    ModesJson {
        rigid_body_modes: model.modes.rigid_body_modes,
        modes: model
            .modes
            .modes
            .iter()
            .enumerate()
            .map(|(k, m)| ModeJson {
                frequency_hz: m.frequency_hz,
                damped_frequency_hz: m.damped_frequency_hz,
                damping_ratio: m.damping_ratio,
                dominant: dominant(model, k),
            })
            .collect(),
    }
}

/// The mode whose damped frequency is nearest `f_hz`.
fn nearest_mode(model: &Model, f_hz: f64) -> Option<usize> {
    (0..model.modes.modes.len()).min_by(|&a, &b| {
        let d = |k: usize| (model.modes.modes[k].damped_frequency_hz - f_hz).abs();
        d(a).total_cmp(&d(b))
    })
}

/// The modal table as text, beside Table 1 (in the gear the paper's car was
/// fitted in; in any other gear Table 1 does not apply).
pub fn modes_table(model: &Model, name: &str) -> String {
    let p = &model.powertrain;
    let beside_table_1 = match (&p.gearbox, p.gear_state) {
        (Some(gb), Some(GearState::InGear(g))) => g == gb.fitted_gear,
        _ => true,
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Modes of `{name}`: {} rigid-body mode(s), {} flexible",
        model.modes.rigid_body_modes,
        model.modes.modes.len()
    );
    let _ = writeln!(
        s,
        "{:>4} {:>11} {:>11} {:>7} | {:>9} {:>6} {:>8} | moves most (share of kinetic energy)",
        "mode", "f_n (Hz)", "f_d (Hz)", "zeta", "Table 1", "zeta", "f_d err"
    );
    for (k, m) in model.modes.modes.iter().enumerate() {
        // The paper's row of this mode: the row whose nearest mode this is,
        // within 5 % (a model with more modes than the paper's, like two
        // wheel coordinates, has modes that Table 1 does not list).
        let row = PAPER_TABLE_1.iter().filter(|_| beside_table_1).find(|r| {
            nearest_mode(model, r.0) == Some(k) && (r.0 - m.damped_frequency_hz).abs() <= 0.05 * r.0
        });
        let (paper, err) = match row {
            Some(&(f, z)) => (
                format!("{f:>9.1} {:>5.1}%", 100.0 * z),
                format!("{:>+7.2}%", 100.0 * (m.damped_frequency_hz - f) / f),
            ),
            None => (format!("{:>16}", "–"), format!("{:>8}", "")),
        };
        let dom: Vec<String> = dominant(model, k)
            .into_iter()
            .map(|(n, e)| format!("{n} {:.0}%", 100.0 * e))
            .collect();
        let _ = writeln!(
            s,
            "{:>4} {:>11.3} {:>11.3} {:>6.2}% | {} {} | {}",
            k + 1,
            m.frequency_hz,
            m.damped_frequency_hz,
            100.0 * m.damping_ratio,
            paper,
            err,
            dom.join(", ")
        );
    }
    s
}
