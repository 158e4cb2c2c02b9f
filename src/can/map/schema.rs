//! The signal map's TOML schema, exactly as a user writes it.
//!
//! Unchecked: [`super::compile`] resolves every name against the DBC and
//! reports every mistake at once. Names and the tables that bind them carry
//! their byte spans ([`toml::Spanned`]), so an error can name the map line.
//! Every table rejects unknown keys.

use indexmap::IndexMap;
use serde::Deserialize;
use toml::Spanned;

/// A whole map file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapFile {
    /// The DBC, relative to the map file (else searched in `DRIVELINE_DBC_PATH`).
    pub dbc: Spanned<String>,
    /// `classic` (the default) or `fd`: whether the interface carries CAN FD frames.
    #[serde(default)]
    pub bus: Option<Spanned<String>>,
    /// The ECUs (DBC node names) the node stands in for: every sent message
    /// must have one of them as its sender, and no received one may.
    #[serde(default)]
    pub stand_in_for: Vec<Spanned<String>>,
    /// What a sent signal that the map does not bind and the DBC gives no
    /// `GenSigStartValue` carries: `error` (the default: say so) or `zero`
    /// (physical 0, or the nearest value its range holds), for DBCs without
    /// start values, as opendbc's are.
    #[serde(default)]
    pub unmapped: Option<Spanned<String>>,
    /// What a torque request does to the driver's demand.
    #[serde(default)]
    pub torque: TorqueSpec,
    /// Messages of absent ECUs, sent with start values.
    #[serde(default)]
    pub restbus: Option<Spanned<RestbusSpec>>,
    /// Messages the node receives (the controller's).
    #[serde(default)]
    pub receive: Vec<Spanned<RxSpec>>,
    /// Messages the node sends.
    #[serde(default)]
    pub send: Vec<Spanned<TxSpec>>,
}

/// Torque request semantics.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TorqueSpec {
    /// Where the driver's demand comes from: `profile` (the scenario's
    /// torque over time) or `throttle` (the throttle command through the
    /// throttle map).
    pub driver: Spanned<String>,
    /// What an active torque request does: `limit` (the smaller of demand and
    /// request) or `replace`.
    pub intervention: Spanned<String>,
    /// Torque that a `torque_request_pct` of 100 % stands for, N·m.
    pub reference_nm: Option<f64>,
}

impl Default for TorqueSpec {
    fn default() -> Self {
        Self {
            driver: Spanned::new(0..0, "throttle".to_owned()),
            intervention: Spanned::new(0..0, "limit".to_owned()),
            reference_nm: None,
        }
    }
}

/// The restbus: cyclic messages of ECUs that are absent from the bench.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestbusSpec {
    /// Every cyclic message these DBC nodes send (unless mapped or excluded).
    #[serde(default)]
    pub senders: Vec<Spanned<String>>,
    /// And these messages.
    #[serde(default)]
    pub messages: Vec<Spanned<String>>,
    /// But not these.
    #[serde(default)]
    pub exclude: Vec<Spanned<String>>,
    /// Cycle time, ms, of a restbus message whose DBC gives no
    /// `GenMsgCycleTime` (opendbc's DBCs give none).
    #[serde(default)]
    pub cycle_ms: Option<f64>,
    /// Counter signal names to look for in restbus messages (first match);
    /// `{message}` stands for the message's name (`"{message}_BZ"`).
    #[serde(default)]
    pub counter_signals: Vec<String>,
    /// The checksum of each message that has its signal, and its algorithm;
    /// `{message}` in the signal name stands for the message's name.
    #[serde(default)]
    pub checksum: Option<ChecksumSpec>,
    /// More checksum signal names to look for after `checksum.signal`
    /// (first match; `{message}` as above), with `checksum.algorithm`.
    #[serde(default)]
    pub checksum_signals: Vec<String>,
}

/// A counter: one signal, or split over several (low bits first).
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum CounterSpec {
    /// `counter = "COUNTER"`.
    Signal(String),
    /// `counter = { signal = "…", modulus = 15 }` or `{ signals = [lo, hi] }`.
    Table(CounterTable),
}

/// The long form of a counter.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterTable {
    /// The counter's signal.
    #[serde(default)]
    pub signal: Option<String>,
    /// Or its parts, least significant first (split counters).
    #[serde(default)]
    pub signals: Vec<String>,
    /// Values it runs through (`0..modulus`); default: the algorithm's, else the width's.
    #[serde(default)]
    pub modulus: Option<u32>,
}

/// A checksum: the signal that holds it and the algorithm (by name, with
/// parameters; see `can::checksum`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChecksumSpec {
    /// The checksum's signal.
    pub signal: String,
    /// `"vw_mqb"`, `"toyota"`, `"e2e_p05(data_id=0x1234)"`, …; a data id left
    /// out is taken from the message's `E2EDataID` attribute.
    pub algorithm: String,
}

/// A received message.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RxSpec {
    /// The DBC message.
    pub message: Spanned<String>,
    /// Whether the bench may do without it: its timeout runs only once it
    /// has been seen, so that a controller that never sends it keeps the
    /// node out of command timeout (its commands keep their defaults).
    #[serde(default)]
    pub optional: bool,
    /// Receive timeout, ms; default: `GenSigTimeoutTime` of its first command
    /// signal, else five cycles of `GenMsgCycleTime`.
    #[serde(default)]
    pub timeout_ms: Option<Spanned<f64>>,
    /// What the node does when it times out.
    #[serde(default)]
    pub on_timeout: Option<Spanned<TimeoutSpec>>,
    /// The counter the node checks.
    #[serde(default)]
    pub counter: Option<Spanned<CounterSpec>>,
    /// The checksum the node checks.
    #[serde(default)]
    pub checksum: Option<Spanned<ChecksumSpec>>,
    /// The commands it carries, by command name.
    pub commands: IndexMap<String, Spanned<RxSignalSpec>>,
}

/// The reaction to a receive timeout.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeoutSpec {
    /// `safe_state` (the default: throttle ramps to 0 at the config's
    /// `node.timeout_ramp_pct_per_s`, `request_active` falls to 0, the rest
    /// hold), `hold` (keep the last values), `ramp` (towards `value` at
    /// `rate_per_s`), or `substitute` (`value` at once).
    pub reaction: String,
    /// The substitute or ramp target, in the command's SI unit.
    #[serde(default)]
    pub value: Option<f64>,
    /// Ramp rate, SI units per second.
    #[serde(default)]
    pub rate_per_s: Option<f64>,
}

/// One command's signal.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RxSignalSpec {
    /// The DBC signal.
    pub signal: Spanned<String>,
    /// Its unit, where the DBC gives none (or to override it).
    #[serde(default)]
    pub unit: Option<Spanned<String>>,
    /// For a multiplexed signal: the multiplexor value it is on.
    #[serde(default)]
    pub mux: Option<u64>,
    /// Smallest accepted value, in the command's SI unit (frames below are rejected).
    #[serde(default)]
    pub min: Option<f64>,
    /// Largest accepted value.
    #[serde(default)]
    pub max: Option<f64>,
    /// For `request_active`: the raw values that mean "active" (default: any non-zero).
    #[serde(default)]
    pub active: Vec<i64>,
}

/// A sent message.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TxSpec {
    /// The DBC message.
    pub message: Spanned<String>,
    /// Cycle time, ms; default `GenMsgCycleTime`.
    #[serde(default)]
    pub cycle_ms: Option<Spanned<f64>>,
    /// `cycle` (the default) or `clunk`: sent once per clunk event as it opens.
    #[serde(default)]
    pub trigger: Option<Spanned<String>>,
    /// For a multiplexed message: the pages sent each cycle, in order
    /// (default: every page a mapped signal is on, ascending).
    #[serde(default)]
    pub pages: Vec<u64>,
    /// The counter the node writes.
    #[serde(default)]
    pub counter: Option<Spanned<CounterSpec>>,
    /// The checksum the node writes.
    #[serde(default)]
    pub checksum: Option<Spanned<ChecksumSpec>>,
    /// The signals, by DBC name: a quantity, or a constant.
    #[serde(default)]
    pub signals: IndexMap<String, Spanned<TxSignalSpec>>,
}

/// One sent signal.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum TxSignalSpec {
    /// `Signal = "engine_speed"`.
    Quantity(String),
    /// `Signal = { quantity = "…", unit = "rpm" }` or `{ value = 3.0 }`.
    Table(TxSignalTable),
}

/// The long form of a sent signal.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TxSignalTable {
    /// The quantity it carries.
    #[serde(default)]
    pub quantity: Option<String>,
    /// Or a constant physical value.
    #[serde(default)]
    pub value: Option<f64>,
    /// Its unit, where the DBC gives none (or to override it).
    #[serde(default)]
    pub unit: Option<String>,
}
