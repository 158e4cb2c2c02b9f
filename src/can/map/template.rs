//! A starter map for the ECU the node stands in for, from a DBC alone.
//!
//! What enters: a parsed DBC, the name the map will use for it, and an ECU
//! (a `BU_` node). What leaves: map text (TOML) with a `[[send]]` for every
//! message the ECU sends and a `[[receive]]` for every message sent to it
//! that carries something the node can take, each signal bound to the
//! quantity or command its name and unit suggest — marked `# confirm` —
//! and every counter and checksum the names suggest. It is a starting point
//! for the user, not a guess the node trusts: `driveline map check` is run
//! on it next.

use std::fmt::Write as _;

use can_dbc::{Dbc, Message, MultiplexIndicator, Signal};

use super::compile::{attr_f64, message_id};
use crate::quantity::{Dimension, Unit};

/// Why no template could be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TemplateError {
    /// The ECU is not a node of the DBC.
    #[error("no ECU {ecu:?} in the DBC's BU_ list; it has: {known}")]
    UnknownEcu {
        /// The name given.
        ecu: String,
        /// The DBC's nodes.
        known: String,
    },
}

/// A guess for one signal.
enum Guess {
    Quantity(&'static str),
    Command(&'static str),
    Counter,
    Checksum,
}

fn guess(sig: &Signal, received: bool) -> Option<Guess> {
    let n = sig.name.to_ascii_lowercase();
    let has = |words: &[&str]| words.iter().any(|w| n.contains(w));
    if has(&["checksum", "crc", "chksum"]) || n.ends_with("_cs") {
        return Some(Guess::Checksum);
    }
    if has(&["counter", "alive", "rolling"]) || n.ends_with("_bz") || n == "bz" {
        return Some(Guess::Counter);
    }
    let dim = Unit::parse(&sig.unit).ok().map(Unit::dimension);
    let wheel = |n: &str| {
        let corner = [
            (["_fl", "vl_", "_vl"], "wheel_speed_fl"),
            (["_fr", "vr_", "_vr"], "wheel_speed_fr"),
            (["_rl", "hl_", "_hl"], "wheel_speed_rl"),
            (["_rr", "hr_", "_hr"], "wheel_speed_rr"),
        ];
        corner
            .iter()
            .find(|(keys, _)| keys.iter().any(|k| n.contains(k)))
            .map(|(_, q)| *q)
    };
    match dim {
        Some(Dimension::AngularSpeed) if has(&["turbine"]) => {
            Some(Guess::Quantity("turbine_speed"))
        }
        Some(Dimension::AngularSpeed) if has(&["output", "abtrieb"]) => {
            Some(Guess::Quantity("output_shaft_speed"))
        }
        Some(Dimension::AngularSpeed) if has(&["wheel", "whl", "rad"]) => {
            Some(Guess::Quantity(wheel(&n).unwrap_or("wheel_speed")))
        }
        Some(Dimension::AngularSpeed) if has(&["eng", "drehzahl", "rpm", "ne"]) => {
            Some(Guess::Quantity("engine_speed"))
        }
        Some(Dimension::LinearSpeed) if has(&["wheel", "whl", "radgeschw"]) => {
            wheel(&n).map(Guess::Quantity)
        }
        Some(Dimension::LinearSpeed) if has(&["speed", "v_signal", "geschw", "spd"]) => {
            Some(Guess::Quantity("vehicle_speed"))
        }
        Some(Dimension::Torque) if has(&["req", "soll", "cmd", "request"]) => {
            Some(Guess::Command("torque_request"))
        }
        Some(Dimension::Torque) if has(&["ist", "act", "actual", "eng"]) => {
            Some(Guess::Quantity("engine_torque"))
        }
        Some(Dimension::Ratio) if has(&["pedal", "throttle", "fahrpedal", "accel"]) => {
            Some(if received {
                Guess::Command("throttle")
            } else {
                Guess::Quantity("throttle")
            })
        }
        _ => None,
    }
}

fn cycle_ms(dbc: &Dbc, m: &Message) -> Option<f64> {
    dbc.resolved_message_attribute(m.id, crate::can::dbc::ATTR_CYCLE_TIME)
        .and_then(attr_f64)
}

/// The starter map of `ecu` in `dbc`, which the map will name `dbc_name`.
pub fn template(dbc: &Dbc, dbc_name: &str, ecu: &str) -> Result<String, TemplateError> {
    if !dbc.nodes.iter().any(|n| n.0 == ecu) {
        return Err(TemplateError::UnknownEcu {
            ecu: ecu.to_owned(),
            known: dbc
                .nodes
                .iter()
                .map(|n| n.0.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Starter map: the node as {ecu} of {dbc_name}, written by `driveline map template`.\n\
         # Every binding marked `# confirm` is a guess from the signal's name and unit;\n\
         # check each against the DBC's documentation, then run `driveline map check`.\n\
         # docs/can-matrix.md is the reference.\n"
    );
    let _ = writeln!(t, "dbc = {dbc_name:?}");
    let _ = writeln!(
        t,
        "bus = \"{}\"",
        if dbc.messages.iter().any(|m| m.size > 8) {
            "fd"
        } else {
            "classic"
        }
    );
    let _ = writeln!(t, "stand_in_for = [{ecu:?}]");
    let _ = writeln!(t, "# Unmapped signals without a GenSigStartValue send 0.");
    let _ = writeln!(t, "unmapped = \"zero\"\n");

    let sent: Vec<&Message> = dbc
        .messages
        .iter()
        .filter(|m| m.transmitter.as_deref() == Some(ecu))
        .collect();
    let received: Vec<&Message> = dbc
        .messages
        .iter()
        .filter(|m| m.transmitter.as_deref() != Some(ecu))
        .filter(|m| {
            m.signals
                .iter()
                .any(|s| s.receivers.iter().any(|r| r == ecu))
        })
        .filter(|m| {
            m.signals
                .iter()
                .any(|s| matches!(guess(s, true), Some(Guess::Command(_))))
        })
        .collect();

    let throttle = received.iter().any(|m| {
        m.signals
            .iter()
            .any(|s| matches!(guess(s, true), Some(Guess::Command("throttle"))))
    });
    let _ = writeln!(
        t,
        "[torque]\n# Where the driver's demand comes from: a received throttle, else the scenario.\n\
         driver = {:?}\nintervention = \"limit\"\n",
        if throttle { "throttle" } else { "profile" }
    );

    for m in received {
        let _ = writeln!(
            t,
            "[[receive]]\nmessage = {:?}  # id {:#X}, from {}",
            m.name,
            message_id(m).id,
            m.transmitter.as_deref().unwrap_or("?")
        );
        protocol_lines(&mut t, m);
        for s in &m.signals {
            if let Some(Guess::Command(c)) = guess(s, true) {
                let _ = writeln!(
                    t,
                    "commands.{c} = {{ signal = {:?} }}  # confirm ({})",
                    s.name,
                    describe(s)
                );
            }
        }
        t.push('\n');
    }
    for m in sent {
        let _ = writeln!(
            t,
            "[[send]]\nmessage = {:?}  # id {:#X}",
            m.name,
            message_id(m).id
        );
        match cycle_ms(dbc, m) {
            Some(c) if c > 0.0 => {
                let _ = writeln!(t, "# cycle: the DBC's GenMsgCycleTime, {c} ms");
            }
            Some(_) => {
                let _ = writeln!(
                    t,
                    "trigger = \"clunk\"  # confirm: an event message (cycle time 0), or give cycle_ms"
                );
            }
            None => {
                let _ = writeln!(
                    t,
                    "cycle_ms = 10  # confirm: the DBC gives no GenMsgCycleTime"
                );
            }
        }
        let mut pages: Vec<u64> = m
            .signals
            .iter()
            .filter_map(|s| match s.multiplexer_indicator {
                MultiplexIndicator::MultiplexedSignal(p) => Some(p),
                _ => None,
            })
            .collect();
        pages.sort_unstable();
        pages.dedup();
        if !pages.is_empty() {
            let _ = writeln!(
                t,
                "pages = {pages:?}  # confirm: the pages sent each cycle, in order"
            );
        }
        protocol_lines(&mut t, m);
        for s in &m.signals {
            if let Some(Guess::Quantity(q)) = guess(s, false) {
                let page = match s.multiplexer_indicator {
                    MultiplexIndicator::MultiplexedSignal(p) => format!(", page m{p}"),
                    _ => String::new(),
                };
                let _ = writeln!(
                    t,
                    "signals.{} = {q:?}  # confirm ({}{page})",
                    s.name,
                    describe(s)
                );
            }
        }
        t.push('\n');
    }
    Ok(t)
}

fn protocol_lines(t: &mut String, m: &Message) {
    if let Some(c) = m
        .signals
        .iter()
        .find(|s| matches!(guess(s, false), Some(Guess::Counter)))
    {
        let _ = writeln!(t, "counter = {:?}  # confirm", c.name);
    }
    if let Some(c) = m
        .signals
        .iter()
        .find(|s| matches!(guess(s, false), Some(Guess::Checksum)))
    {
        let _ = writeln!(
            t,
            "checksum = {{ signal = {:?}, algorithm = \"none\" }}  # set the OEM's algorithm (docs/can-matrix.md)",
            c.name
        );
    }
}

fn describe(s: &Signal) -> String {
    format!(
        "{}|{}@{}{} ({},{}) \"{}\"",
        s.start_bit,
        s.size,
        if s.byte_order == can_dbc::ByteOrder::LittleEndian {
            1
        } else {
            0
        },
        if s.value_type == can_dbc::ValueType::Signed {
            "-"
        } else {
            "+"
        },
        s.factor,
        s.offset,
        s.unit
    )
}
