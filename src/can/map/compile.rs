//! A map file and its DBC → a [`CompiledMap`], or every mistake at once.
//!
//! Nothing touches a bus before this has passed. Each [`MapError`] names the
//! map file and line and the DBC object (`message` or `message.signal`), and
//! compilation goes on after an error so that one run lists them all: a
//! message or signal not in the DBC (with the nearest names), a direction
//! that contradicts the DBC's sender, a sent signal with no quantity,
//! constant or start value, an unknown unit or a conversion that makes no
//! sense, a checksum or counter that does not fit its field or algorithm,
//! no cycle time, duplicate ids, a frame too long for the interface, a
//! multiplexed signal without its page, no command mapped. [`MapWarning`]s
//! are for what works but looks wrong: a signal whose range cannot hold the
//! quantity's operating range.

use std::fmt;
use std::path::{Path, PathBuf};

use can_dbc::{
    AttributeValue, ByteOrder as DbcByteOrder, Dbc, Message, MessageId as DbcMessageId,
    MultiplexIndicator, NumericValue, Signal, SignalExtendedValueType, ValueType,
};
use toml::Spanned;

use super::schema::{self, CounterSpec, MapFile, TxSignalSpec};
use super::{
    BusKind, Checksum, CompiledMap, Counter, DriverDemand, Intervention, MessageId, RxMessage,
    RxSignal, TimeoutReaction, TorqueSemantics, TxMessage, TxPage, TxSignal, TxTrigger,
};
use crate::can::checksum::{ChecksumAlgorithm, ChecksumParseError};
use crate::can::dbc::{
    read_dbc, ATTR_CYCLE_TIME, ATTR_E2E_DATA_ID, ATTR_SIGNAL_TIMEOUT, BUILTIN_DBC,
};
use crate::can::signal::{ByteOrder, SignalLayout, SignalSpec, MAX_PAYLOAD_LEN};
use crate::quantity::{Command, Dimension, Quantity, Unit};

/// Signal attribute holding a signal's start value (raw).
pub const ATTR_START_VALUE: &str = "GenSigStartValue";

/// Environment variable: directories (`:`-separated) searched for a map's
/// DBC when it is not next to the map (the opendbc package's `dbc/`, say).
pub const DBC_PATH_ENV: &str = "DRIVELINE_DBC_PATH";

/// Receive timeout when neither the map nor the DBC gives one: this many cycles.
pub const DEFAULT_TIMEOUT_CYCLES: f64 = 5.0;

/// One mistake in a map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapError {
    /// The map file.
    pub file: String,
    /// The map line (1-based), where the mistake has one.
    pub line: Option<usize>,
    /// The DBC object: `message`, `message.signal`, or the map key.
    pub object: String,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: {}: {}", self.file, self.object, self.reason),
            None => write!(f, "{}: {}: {}", self.file, self.object, self.reason),
        }
    }
}

/// Something that works but looks wrong; same shape as [`MapError`].
pub type MapWarning = MapError;

/// Every mistake of a map, and the warnings found beside them.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct MapErrors {
    /// The mistakes, in map order.
    pub errors: Vec<MapError>,
    /// The warnings.
    pub warnings: Vec<MapWarning>,
}

impl MapErrors {
    /// The one error of a DBC that cannot be read or parsed.
    fn dbc(file: &str, reason: String) -> Self {
        Self {
            errors: vec![MapError {
                file: file.to_owned(),
                line: None,
                object: "dbc".into(),
                reason,
            }],
            warnings: Vec::new(),
        }
    }
}

impl fmt::Display for MapErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.errors.len();
        write!(
            f,
            "{n} error{} in the signal map:",
            if n == 1 { "" } else { "s" }
        )?;
        for e in &self.errors {
            write!(f, "\n  error: {e}")?;
        }
        for w in &self.warnings {
            write!(f, "\n  warning: {w}")?;
        }
        Ok(())
    }
}

/// What the map compiler needs from the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleContext {
    /// Tyre rolling radius, m: wheel speeds to road speed.
    pub tyre_radius_m: f64,
}

/// A compiled map and its warnings.
#[derive(Debug, Clone)]
pub struct Compiled {
    /// The map.
    pub map: CompiledMap,
    /// What works but looks wrong.
    pub warnings: Vec<MapWarning>,
}

impl CompiledMap {
    /// Our own map over the built-in DBC.
    pub fn builtin(vehicle: VehicleContext) -> Result<Compiled, MapErrors> {
        let dbc = crate::can::dbc::parse_dbc(BUILTIN_DBC)
            .map_err(|e| MapErrors::dbc("<built-in map>", e.to_string()))?;
        compile_text(
            super::BUILTIN_MAP,
            "<built-in hil-configs/maps/driveline-hil.toml>",
            &dbc,
            "dbc/driveline-hil.dbc",
            vehicle,
        )
    }

    /// The map of a config: its `node.can_map`; else our own map over its
    /// `node.dbc` (our interface under other ids or attributes); else the
    /// built-in map. The tyre radius comes from `node.tyre_radius_m`.
    pub fn for_config(cfg: &crate::config::RunConfig) -> Result<Compiled, MapErrors> {
        let vehicle = VehicleContext {
            tyre_radius_m: cfg.node.tyre_radius_m,
        };
        match (&cfg.node.can_map, &cfg.node.dbc) {
            (Some(map), _) => Self::load(map, vehicle),
            (None, Some(dbc_path)) => {
                let name = dbc_path.display().to_string();
                let dbc = read_dbc(dbc_path).map_err(|e| MapErrors::dbc(&name, e.to_string()))?;
                compile_text(
                    super::BUILTIN_MAP,
                    "<built-in hil-configs/maps/driveline-hil.toml>",
                    &dbc,
                    &name,
                    vehicle,
                )
            }
            (None, None) => Self::builtin(vehicle),
        }
    }

    /// Reads the map file at `path` and its DBC, and compiles them.
    pub fn load(path: &Path, vehicle: VehicleContext) -> Result<Compiled, MapErrors> {
        let file = path.display().to_string();
        let fail = |line, object: &str, reason: String| MapErrors {
            errors: vec![MapError {
                file: file.clone(),
                line,
                object: object.to_owned(),
                reason,
            }],
            warnings: Vec::new(),
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| fail(None, "map", format!("cannot read: {e}")))?;
        let spec = parse(&text, &file)?;
        let dbc_path = find_dbc(path, spec.dbc.get_ref()).ok_or_else(|| {
            fail(
                Some(line_of(&text, spec.dbc.span().start)),
                "dbc",
                format!(
                    "{:?} is neither next to the map nor in ${DBC_PATH_ENV} ({})",
                    spec.dbc.get_ref(),
                    std::env::var(DBC_PATH_ENV).unwrap_or_else(|_| "not set".into())
                ),
            )
        })?;
        let dbc = read_dbc(&dbc_path).map_err(|e| {
            fail(
                Some(line_of(&text, spec.dbc.span().start)),
                "dbc",
                e.to_string(),
            )
        })?;
        compile_parsed(
            &spec,
            &text,
            &file,
            &dbc,
            &dbc_path.display().to_string(),
            vehicle,
        )
    }
}

/// Compiles map text against a parsed DBC (`dbc_name` for reports).
pub fn compile_text(
    text: &str,
    file: &str,
    dbc: &Dbc,
    dbc_name: &str,
    vehicle: VehicleContext,
) -> Result<Compiled, MapErrors> {
    let spec = parse(text, file)?;
    compile_parsed(&spec, text, file, dbc, dbc_name, vehicle)
}

fn parse(text: &str, file: &str) -> Result<MapFile, MapErrors> {
    toml::from_str::<MapFile>(text).map_err(|e| MapErrors {
        errors: vec![MapError {
            file: file.to_owned(),
            line: e.span().map(|s| line_of(text, s.start)),
            object: "map".into(),
            reason: e.message().to_owned(),
        }],
        warnings: Vec::new(),
    })
}

/// The DBC a map names: next to the map, else in `DRIVELINE_DBC_PATH`.
pub fn find_dbc(map: &Path, name: &str) -> Option<PathBuf> {
    let beside = map.parent().unwrap_or(Path::new(".")).join(name);
    if beside.is_file() {
        return Some(beside);
    }
    let dirs = std::env::var(DBC_PATH_ENV).ok()?;
    dirs.split(':')
        .filter(|d| !d.is_empty())
        .map(|d| Path::new(d).join(name))
        .find(|p| p.is_file())
}

fn line_of(text: &str, offset: usize) -> usize {
    text.get(..offset).unwrap_or(text).matches('\n').count() + 1
}

/// The compiler's state: the inputs and what it found so far.
struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
    dbc: &'a Dbc,
    bus: BusKind,
    vehicle: VehicleContext,
    errors: Vec<MapError>,
    warnings: Vec<MapWarning>,
    /// Every id used, with the message name, for duplicates.
    ids: Vec<(MessageId, String)>,
    /// Unmapped signals without a start value send physical 0 (`unmapped = "zero"`).
    unmapped_zero: bool,
}

impl Ctx<'_> {
    fn line<T>(&self, s: &Spanned<T>) -> Option<usize> {
        let span = s.span();
        (span.end > 0).then(|| line_of(self.text, span.start))
    }

    fn error(&mut self, line: Option<usize>, object: impl Into<String>, reason: impl Into<String>) {
        self.errors.push(MapError {
            file: self.file.to_owned(),
            line,
            object: object.into(),
            reason: reason.into(),
        });
    }

    /// The value, or `None` with its error reported.
    fn or_report<T, E: fmt::Display>(
        &mut self,
        r: Result<T, E>,
        line: Option<usize>,
        object: impl Into<String>,
    ) -> Option<T> {
        r.map_err(|e| self.error(line, object, e.to_string())).ok()
    }

    fn warn(&mut self, line: Option<usize>, object: impl Into<String>, reason: impl Into<String>) {
        self.warnings.push(MapError {
            file: self.file.to_owned(),
            line,
            object: object.into(),
            reason: reason.into(),
        });
    }
}

fn nearest<'n>(want: &str, names: impl Iterator<Item = &'n str>) -> String {
    let mut scored: Vec<(usize, &str)> = names
        .map(|n| {
            (
                strsim::levenshtein(&want.to_lowercase(), &n.to_lowercase()),
                n,
            )
        })
        .collect();
    scored.sort();
    let near: Vec<String> = scored
        .iter()
        .take(3)
        .filter(|(d, _)| *d <= want.len().max(4) / 2 + 2)
        .map(|(_, n)| format!("{n:?}"))
        .collect();
    if near.is_empty() {
        String::new()
    } else {
        format!(" (nearest: {})", near.join(", "))
    }
}

fn find_message<'d>(
    ctx: &mut Ctx<'_>,
    dbc: &'d Dbc,
    name: &Spanned<String>,
) -> Option<&'d Message> {
    let found = dbc.messages.iter().find(|m| &m.name == name.get_ref());
    if found.is_none() {
        let near = nearest(name.get_ref(), dbc.messages.iter().map(|m| m.name.as_str()));
        let line = ctx.line(name);
        ctx.error(
            line,
            name.get_ref().clone(),
            format!("no such message in the DBC{near}"),
        );
    }
    found
}

fn find_signal<'d>(
    ctx: &mut Ctx<'_>,
    msg: &'d Message,
    name: &str,
    line: Option<usize>,
) -> Option<&'d Signal> {
    let found = msg.signals.iter().find(|s| s.name == name);
    if found.is_none() {
        let near = nearest(name, msg.signals.iter().map(|s| s.name.as_str()));
        ctx.error(
            line,
            format!("{}.{name}", msg.name),
            format!("no such signal in message {}{near}", msg.name),
        );
    }
    found
}

pub(super) fn message_id(msg: &Message) -> MessageId {
    match msg.id {
        DbcMessageId::Standard(id) => MessageId {
            id: u32::from(id),
            extended: false,
        },
        DbcMessageId::Extended(id) => MessageId { id, extended: true },
    }
}

fn numeric(v: NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

pub(super) fn attr_f64(v: &AttributeValue) -> Option<f64> {
    match v {
        AttributeValue::Uint(u) => Some(*u as f64),
        AttributeValue::Int(i) => Some(*i as f64),
        AttributeValue::Double(d) => Some(*d),
        AttributeValue::String(s) => s.trim().parse().ok(),
    }
}

/// Compiles a DBC signal into a layout for a `len`-byte message.
fn layout(
    ctx: &mut Ctx<'_>,
    msg: &Message,
    sig: &Signal,
    line: Option<usize>,
) -> Option<SignalLayout> {
    let object = format!("{}.{}", msg.name, sig.name);
    if let Some(t) = ctx.dbc.extended_value_type_for_signal(msg.id, &sig.name) {
        if *t != SignalExtendedValueType::SignedOrUnsignedInteger {
            ctx.error(
                line,
                object,
                "is a float signal (SIG_VALTYPE_); only integer signals are supported",
            );
            return None;
        }
    }
    let spec = SignalSpec {
        start_bit: sig.start_bit,
        bit_len: sig.size,
        byte_order: match sig.byte_order {
            DbcByteOrder::LittleEndian => ByteOrder::Intel,
            DbcByteOrder::BigEndian => ByteOrder::Motorola,
        },
        signed: sig.value_type == ValueType::Signed,
        factor: sig.factor,
        offset: sig.offset,
        min: numeric(sig.min),
        max: numeric(sig.max),
    };
    let len = u8::try_from(msg.size).unwrap_or(u8::MAX);
    ctx.or_report(SignalLayout::new(&spec, len), line, object)
}

/// The page (multiplexor value) of a signal: `Ok(None)` for a plain signal.
fn page_of(
    ctx: &mut Ctx<'_>,
    msg: &Message,
    sig: &Signal,
    mux: Option<u64>,
    line: Option<usize>,
) -> Result<Option<u64>, ()> {
    let object = format!("{}.{}", msg.name, sig.name);
    match (&sig.multiplexer_indicator, mux) {
        (MultiplexIndicator::Plain | MultiplexIndicator::Multiplexor, None) => Ok(None),
        (MultiplexIndicator::Plain | MultiplexIndicator::Multiplexor, Some(_)) => {
            ctx.error(
                line,
                object,
                "is not multiplexed, but the map gives it a `mux` value",
            );
            Err(())
        }
        (MultiplexIndicator::MultiplexedSignal(p), m) => match m {
            Some(m) if m != *p => {
                ctx.error(
                    line,
                    object,
                    format!("is on page m{p} in the DBC, not mux = {m}"),
                );
                Err(())
            }
            _ => Ok(Some(*p)),
        },
        (MultiplexIndicator::MultiplexorAndMultiplexedSignal(_), _) => {
            ctx.error(
                line,
                object,
                "uses extended multiplexing (m…M), which the node does not support",
            );
            Err(())
        }
    }
}

fn unit_of(
    ctx: &mut Ctx<'_>,
    object: &str,
    dbc_unit: &str,
    map_unit: Option<&str>,
    line: Option<usize>,
) -> Option<Unit> {
    ctx.or_report(Unit::parse(map_unit.unwrap_or(dbc_unit)), line, object)
}

/// A counter spec → a [`Counter`] (modulus from the map, else the algorithm, else the width).
fn counter(
    ctx: &mut Ctx<'_>,
    msg: &Message,
    spec: &Spanned<CounterSpec>,
    algorithm: Option<ChecksumAlgorithm>,
) -> Option<(Counter, Vec<String>)> {
    let line = ctx.line(spec);
    let (names, modulus) = match spec.get_ref() {
        CounterSpec::Signal(s) => (vec![s.clone()], None),
        CounterSpec::Table(t) => {
            let mut names: Vec<String> = t.signal.iter().cloned().collect();
            names.extend(t.signals.iter().cloned());
            (names, t.modulus)
        }
    };
    if names.is_empty() || names.len() > 2 {
        ctx.error(
            line,
            msg.name.clone(),
            "a counter is one signal or two (`signals = [low, high]`)",
        );
        return None;
    }
    let mut parts = Vec::new();
    for n in &names {
        let sig = find_signal(ctx, msg, n, line)?;
        let l = layout(ctx, msg, sig, line)?;
        if !l.is_raw_unsigned() {
            ctx.error(
                line,
                format!("{}.{n}", msg.name),
                "cannot be a counter: it must be unsigned, factor 1, offset 0",
            );
            return None;
        }
        parts.push(l);
    }
    let width: u32 = parts.iter().map(|p| u32::from(p.bit_len())).sum();
    if width > 32 {
        ctx.error(
            line,
            msg.name.clone(),
            format!("counter of {width} bits; at most 32"),
        );
        return None;
    }
    let by_width = 1u64 << width;
    let modulus = modulus
        .map(u64::from)
        .or(algorithm.and_then(|a| a.counter_modulus()).map(u64::from))
        .unwrap_or(by_width);
    if modulus < 2 || modulus > by_width {
        let why = match algorithm.and_then(|a| a.counter_modulus()) {
            Some(m) => format!("counter runs through {modulus} values ({} needs {m}), but its {width} bits hold {by_width}", algorithm.map_or("", |a| a.name())),
            None => format!("counter modulus {modulus} does not fit its {width} bits (2..={by_width})"),
        };
        ctx.error(line, format!("{}.{}", msg.name, names.join("+")), why);
        return None;
    }
    let c = match parts.as_slice() {
        [one] => Counter::single(*one, modulus as u32),
        [lo, hi] => Counter::split(*lo, *hi, modulus as u32),
        _ => return None,
    };
    Some((c, names))
}

/// A checksum spec → a [`Checksum`], with the data id taken from the DBC
/// when the algorithm needs one and the map left it out.
fn checksum(
    ctx: &mut Ctx<'_>,
    msg: &Message,
    spec: &Spanned<schema::ChecksumSpec>,
) -> Option<Checksum> {
    let line = ctx.line(spec);
    let s = spec.get_ref();
    let object = format!("{}.{}", msg.name, s.signal);
    let algorithm = match s.algorithm.parse::<ChecksumAlgorithm>() {
        Ok(a) => a,
        Err(ChecksumParseError::MissingParameter { key: "data_id", .. }) => {
            let id = ctx
                .dbc
                .message_attribute(msg.id, ATTR_E2E_DATA_ID)
                .and_then(attr_f64);
            let Some(id) = id else {
                ctx.error(line, object, format!("{}: no data_id in the map and no {ATTR_E2E_DATA_ID} attribute on the message", s.algorithm));
                return None;
            };
            let with = match s.algorithm.trim().strip_suffix(')') {
                Some(head) => format!("{head}, data_id={})", id as u64),
                None => format!("{}(data_id={})", s.algorithm.trim(), id as u64),
            };
            ctx.or_report(with.parse::<ChecksumAlgorithm>(), line, object.clone())?
        }
        Err(e) => return ctx.or_report(Err(e), line, object),
    };
    let sig = find_signal(ctx, msg, &s.signal, line)?;
    let l = layout(ctx, msg, sig, line)?;
    if algorithm == ChecksumAlgorithm::None {
        ctx.error(line, object, "algorithm \"none\": set the checksum algorithm the OEM uses (docs/can-matrix.md), or drop the `checksum` line if the frame has none");
        return None;
    }
    if !l.is_raw_unsigned() || l.bit_len() != algorithm.width_bits() {
        ctx.error(
            line,
            object,
            format!(
                "{} gives {} bits; the signal is {} bits{}",
                algorithm.name(),
                algorithm.width_bits(),
                l.bit_len(),
                if l.is_raw_unsigned() {
                    ""
                } else {
                    " and not a raw unsigned field"
                }
            ),
        );
        return None;
    }
    let k = Checksum {
        layout: l,
        algorithm,
    };
    // The algorithm must skip its own field: if sealing a frame changes the
    // checksum of the sealed frame, the algorithm's idea of where its field
    // is (crc_byte, checksum_byte, …) is not the DBC's.
    let len = usize::from(u8::try_from(msg.size).unwrap_or(0)).min(MAX_PAYLOAD_LEN);
    let id = message_id(msg).id;
    let fits = (0u8..4).all(|seed| {
        let mut data = [0u8; MAX_PAYLOAD_LEN];
        for (i, b) in data.iter_mut().enumerate().take(len) {
            *b = (i as u8)
                .wrapping_mul(37)
                .wrapping_add(seed.wrapping_mul(101))
                ^ 0x5A;
        }
        k.seal(id, &mut data, len, u32::from(seed));
        k.verify(id, &data, len, u32::from(seed))
    });
    if !fits {
        ctx.error(
            line,
            object,
            format!("{} does not place its checksum where the DBC has this signal (bit {}); check its byte parameter", s.algorithm, l.start_bit()),
        );
        return None;
    }
    Some(k)
}

/// Checks a message's id and length against the interface and the other messages.
fn register(ctx: &mut Ctx<'_>, msg: &Message, line: Option<usize>) -> Option<(MessageId, u8)> {
    let id = message_id(msg);
    // A duplicate is reported and the message still compiled, so that its
    // own mistakes are listed too.
    if let Some((_, other)) = ctx.ids.iter().find(|(i, _)| *i == id) {
        let other = other.clone();
        ctx.error(
            line,
            msg.name.clone(),
            format!("shares CAN id {:#X} with {other}", id.id),
        );
    }
    ctx.ids.push((id, msg.name.clone()));
    let len = match u8::try_from(msg.size) {
        Ok(l) if usize::from(l) <= MAX_PAYLOAD_LEN => l,
        _ => {
            ctx.error(
                line,
                msg.name.clone(),
                format!("{} bytes; CAN FD carries at most 64", msg.size),
            );
            return None;
        }
    };
    if len > 8 && ctx.bus == BusKind::Classic {
        ctx.error(line, msg.name.clone(), format!("{len} bytes is longer than classic CAN allows (8); set `bus = \"fd\"` for a CAN FD interface"));
        return None;
    }
    if ctx.bus == BusKind::Fd && !matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64) {
        ctx.error(
            line,
            msg.name.clone(),
            format!("{len} bytes is not a CAN FD frame length"),
        );
        return None;
    }
    Some((id, len))
}

/// A map's time in ms: `Some(Some(t))` if given and positive, `Some(None)`
/// if not given, `None` (reported) if given and not positive.
fn positive_ms(
    ctx: &mut Ctx<'_>,
    value: &Option<Spanned<f64>>,
    key: &str,
    object: &str,
) -> Option<Option<f64>> {
    match value {
        None => Some(None),
        Some(t) if t.get_ref().is_finite() && *t.get_ref() > 0.0 => Some(Some(*t.get_ref())),
        Some(t) => {
            let line = ctx.line(t);
            ctx.error(
                line,
                object,
                format!("{key} = {}: must be positive", t.get_ref()),
            );
            None
        }
    }
}

fn cycle_ms(ctx: &Ctx<'_>, msg: &Message) -> Option<f64> {
    ctx.dbc
        .resolved_message_attribute(msg.id, ATTR_CYCLE_TIME)
        .and_then(attr_f64)
        .filter(|c| *c > 0.0)
}

fn compile_parsed(
    spec: &MapFile,
    text: &str,
    file: &str,
    dbc: &Dbc,
    dbc_name: &str,
    vehicle: VehicleContext,
) -> Result<Compiled, MapErrors> {
    let mut ctx = Ctx {
        text,
        file,
        dbc,
        bus: BusKind::Classic,
        vehicle,
        errors: Vec::new(),
        warnings: Vec::new(),
        ids: Vec::new(),
        unmapped_zero: false,
    };
    if let Some(u) = &spec.unmapped {
        match u.get_ref().as_str() {
            "error" => {}
            "zero" => ctx.unmapped_zero = true,
            other => {
                let line = ctx.line(u);
                ctx.error(
                    line,
                    "unmapped",
                    format!("{other:?}: expected \"error\" or \"zero\""),
                );
            }
        }
    }
    if let Some(b) = &spec.bus {
        match b.get_ref().as_str() {
            "classic" => {}
            "fd" => ctx.bus = BusKind::Fd,
            other => {
                let line = ctx.line(b);
                ctx.error(
                    line,
                    "bus",
                    format!("{other:?}: expected \"classic\" or \"fd\""),
                );
            }
        }
    }
    let ecus: Vec<String> = spec
        .stand_in_for
        .iter()
        .map(|e| e.get_ref().clone())
        .collect();
    for e in &spec.stand_in_for {
        if !dbc.nodes.iter().any(|n| &n.0 == e.get_ref()) {
            let near = nearest(e.get_ref(), dbc.nodes.iter().map(|n| n.0.as_str()));
            let line = ctx.line(e);
            ctx.error(
                line,
                e.get_ref().clone(),
                format!("no such node (BU_) in the DBC{near}"),
            );
        }
    }
    let torque = torque(&mut ctx, &spec.torque);

    let mut rx = Vec::new();
    for m in &spec.receive {
        if let Some(msg) = compile_rx(&mut ctx, m, &ecus) {
            rx.push(msg);
        }
    }
    let mut tx = Vec::new();
    for m in &spec.send {
        if let Some(msg) = compile_tx(&mut ctx, m, &ecus) {
            tx.push(msg);
        }
    }
    if let Some(r) = &spec.restbus {
        let mapped: Vec<&str> = spec
            .send
            .iter()
            .map(|m| m.get_ref().message.get_ref().as_str())
            .chain(
                spec.receive
                    .iter()
                    .map(|m| m.get_ref().message.get_ref().as_str()),
            )
            .collect();
        tx.extend(compile_restbus(&mut ctx, r, &mapped));
    }
    let commands = spec
        .receive
        .iter()
        .map(|m| m.get_ref().commands.len())
        .sum::<usize>();
    if commands == 0 {
        ctx.error(
            None,
            "receive",
            "no command is mapped: the controller could not drive the node",
        );
    }
    if torque.driver == DriverDemand::Throttle
        && ctx.errors.is_empty()
        && !rx
            .iter()
            .any(|m| m.signals.iter().any(|s| s.command == Command::ThrottlePct))
    {
        ctx.error(None, "torque.driver", "is \"throttle\", but no received message carries the `throttle` command; use driver = \"profile\"");
    }
    if ctx.errors.is_empty()
        && rx.iter().any(|m| {
            m.signals
                .iter()
                .any(|s| s.command == Command::TorqueRequestPct)
        })
        && torque.reference_nm.is_none()
    {
        ctx.error(
            None,
            "torque.reference_nm",
            "`torque_request_pct` is mapped, so the map must give the reference torque",
        );
    }
    if ctx.errors.is_empty() {
        Ok(Compiled {
            map: CompiledMap {
                source: file.to_owned(),
                dbc: dbc_name.to_owned(),
                bus: ctx.bus,
                torque,
                rx,
                tx,
            },
            warnings: ctx.warnings,
        })
    } else {
        Err(MapErrors {
            errors: ctx.errors,
            warnings: ctx.warnings,
        })
    }
}

/// The restbus: every cyclic message of the absent ECUs that the map does
/// not send or receive itself, with its start values (or 0), a counter and a
/// checksum where the message has the fields the restbus names.
fn compile_restbus(
    ctx: &mut Ctx<'_>,
    r: &Spanned<schema::RestbusSpec>,
    mapped: &[&str],
) -> Vec<TxMessage> {
    let dbc = ctx.dbc;
    let spec = r.get_ref();
    let span = r.span();
    let rline = ctx.line(r);
    let mut names: Vec<String> = Vec::new();
    for s in &spec.senders {
        if !dbc.nodes.iter().any(|n| &n.0 == s.get_ref()) {
            let near = nearest(s.get_ref(), dbc.nodes.iter().map(|n| n.0.as_str()));
            let line = ctx.line(s);
            ctx.error(
                line,
                s.get_ref().clone(),
                format!("restbus sender: no such node (BU_) in the DBC{near}"),
            );
            continue;
        }
        names.extend(
            dbc.messages
                .iter()
                .filter(|m| m.transmitter.as_deref() == Some(s.get_ref().as_str()))
                .map(|m| m.name.clone()),
        );
    }
    for m in spec.messages.iter().chain(&spec.exclude) {
        if !dbc.messages.iter().any(|d| &d.name == m.get_ref()) {
            let near = nearest(m.get_ref(), dbc.messages.iter().map(|d| d.name.as_str()));
            let line = ctx.line(m);
            ctx.error(
                line,
                m.get_ref().clone(),
                format!("restbus: no such message in the DBC{near}"),
            );
        }
    }
    names.extend(spec.messages.iter().map(|m| m.get_ref().clone()));
    names.retain(|n| {
        !mapped.contains(&n.as_str()) && !spec.exclude.iter().any(|e| e.get_ref() == n)
    });
    let mut seen = std::collections::HashSet::new();
    names.retain(|n| seen.insert(n.clone()));
    let mut out = Vec::new();
    for name in names {
        let Some(msg) = dbc.messages.iter().find(|m| m.name == name) else {
            continue;
        };
        let has = |sig: &str| msg.signals.iter().any(|s| s.name == sig);
        let named = |pattern: &str| pattern.replace("{message}", &name);
        let counter = spec
            .counter_signals
            .iter()
            .map(|c| named(c))
            .find(|c| has(c))
            .map(|c| Spanned::new(span.clone(), CounterSpec::Signal(c)));
        let checksum = spec.checksum.as_ref().and_then(|k| {
            std::iter::once(&k.signal)
                .chain(&spec.checksum_signals)
                .map(|c| named(c))
                .find(|c| has(c))
                .map(|signal| {
                    let mut k = k.clone();
                    k.signal = signal;
                    Spanned::new(span.clone(), k)
                })
        });
        let cycle_ms = match (cycle_ms(ctx, msg), spec.cycle_ms) {
            (Some(_), _) => None,
            (None, Some(c)) => Some(Spanned::new(span.clone(), c)),
            (None, None) => {
                ctx.error(rline, name.clone(), format!("restbus message without a cycle time: give the restbus a cycle_ms, or {ATTR_CYCLE_TIME} in the DBC"));
                continue;
            }
        };
        // Every page of a multiplexed message, in turn each cycle.
        let mut pages: Vec<u64> = msg
            .signals
            .iter()
            .filter_map(|s| match s.multiplexer_indicator {
                MultiplexIndicator::MultiplexedSignal(v)
                | MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => Some(v),
                _ => None,
            })
            .collect();
        pages.sort_unstable();
        pages.dedup();
        let tx_spec = schema::TxSpec {
            message: Spanned::new(span.clone(), name.clone()),
            cycle_ms,
            trigger: None,
            pages,
            counter,
            checksum,
            signals: Default::default(),
        };
        let item = Spanned::new(span.clone(), tx_spec);
        if let Some(mut m) = compile_tx(ctx, &item, &[]) {
            m.restbus = true;
            out.push(m);
        }
    }
    out
}

fn torque(ctx: &mut Ctx<'_>, t: &schema::TorqueSpec) -> TorqueSemantics {
    let driver = match t.driver.get_ref().as_str() {
        "profile" => DriverDemand::Profile,
        "throttle" => DriverDemand::Throttle,
        other => {
            let line = ctx.line(&t.driver);
            ctx.error(
                line,
                "torque.driver",
                format!("{other:?}: expected \"profile\" or \"throttle\""),
            );
            DriverDemand::Throttle
        }
    };
    let intervention = match t.intervention.get_ref().as_str() {
        "limit" => Intervention::Limit,
        "replace" => Intervention::Replace,
        other => {
            let line = ctx.line(&t.intervention);
            ctx.error(
                line,
                "torque.intervention",
                format!("{other:?}: expected \"limit\" or \"replace\""),
            );
            Intervention::Limit
        }
    };
    if let Some(r) = t.reference_nm {
        if !(r.is_finite() && r > 0.0) {
            ctx.error(
                None,
                "torque.reference_nm",
                format!("{r}: must be a positive torque"),
            );
        }
    }
    TorqueSemantics {
        driver,
        intervention,
        reference_nm: t.reference_nm,
    }
}

fn compile_rx(
    ctx: &mut Ctx<'_>,
    m: &Spanned<schema::RxSpec>,
    ecus: &[String],
) -> Option<RxMessage> {
    let dbc = ctx.dbc;
    let spec = m.get_ref();
    let line = ctx.line(&spec.message);
    let msg = find_message(ctx, dbc, &spec.message)?;
    if let Some(sender) = &msg.transmitter {
        if ecus.iter().any(|e| e == sender) {
            ctx.error(line, msg.name.clone(), format!("is sent by {sender} in the DBC, an ECU the node stands in for: the node cannot receive it"));
        }
    }
    let (id, len) = register(ctx, msg, line)?;
    let checksum = spec.checksum.as_ref().and_then(|c| checksum(ctx, msg, c));
    let counter = spec
        .counter
        .as_ref()
        .and_then(|c| counter(ctx, msg, c, checksum.map(|k| k.algorithm)));
    let mut signals = Vec::new();
    let mut mux_needed = false;
    let mut first_signal = None;
    for (name, s) in &spec.commands {
        let sline = ctx.line(s);
        let s = s.get_ref();
        let Some(command) = Command::from_name(name) else {
            let near = nearest(name, Command::ALL.iter().map(|c| c.name()));
            ctx.error(
                sline,
                format!("commands.{name}"),
                format!(
                    "no such command{near}; commands: {}",
                    Command::ALL.map(|c| c.name()).join(", ")
                ),
            );
            continue;
        };
        let Some(sig) = find_signal(ctx, msg, s.signal.get_ref(), sline) else {
            continue;
        };
        first_signal.get_or_insert(sig.name.clone());
        let object = format!("{}.{}", msg.name, sig.name);
        let Some(l) = layout(ctx, msg, sig, sline) else {
            continue;
        };
        let Ok(page) = page_of(ctx, msg, sig, s.mux, sline) else {
            continue;
        };
        mux_needed |= page.is_some();
        let to_si = if command.dimension() == Dimension::Number {
            1.0
        } else {
            let Some(unit) = unit_of(
                ctx,
                &object,
                &sig.unit,
                s.unit.as_ref().map(|u| u.get_ref().as_str()),
                sline,
            ) else {
                continue;
            };
            match unit.from_si(command.dimension(), None) {
                Ok(f) => 1.0 / f,
                Err(e) => {
                    ctx.error(sline, object, format!("{}: {e}", command.name()));
                    continue;
                }
            }
        };
        let (lo, hi) = (
            s.min.unwrap_or(f64::NEG_INFINITY),
            s.max.unwrap_or(f64::INFINITY),
        );
        if lo.is_nan() || hi.is_nan() || lo > hi {
            ctx.error(sline, object, format!("limits [{lo}, {hi}] are empty"));
            continue;
        }
        if command != Command::RequestActive && !s.active.is_empty() {
            ctx.error(
                sline,
                object,
                "`active` is for the request_active command only",
            );
            continue;
        }
        if signals.iter().any(|x: &RxSignal| x.command == command) {
            ctx.error(
                sline,
                object,
                format!("{} is mapped twice in this message", command.name()),
            );
            continue;
        }
        signals.push(RxSignal {
            name: sig.name.clone(),
            command,
            layout: l,
            mux: page.map(i128::from),
            to_si,
            limits: (lo, hi),
            active: s.active.iter().map(|&v| i128::from(v)).collect(),
        });
    }
    let mux = if mux_needed {
        let Some(sw) = msg
            .signals
            .iter()
            .find(|s| s.multiplexer_indicator == MultiplexIndicator::Multiplexor)
        else {
            ctx.error(
                line,
                msg.name.clone(),
                "has multiplexed signals but no multiplexor (M)",
            );
            return None;
        };
        layout(ctx, msg, sw, line)
    } else {
        None
    };
    let cycle = cycle_ms(ctx, msg);
    let timeout_ms = match positive_ms(ctx, &spec.timeout_ms, "timeout_ms", &msg.name)? {
        Some(t) => Some(t),
        None => first_signal
            .as_ref()
            .and_then(|s| dbc.resolved_signal_attribute(msg.id, s, ATTR_SIGNAL_TIMEOUT))
            .and_then(attr_f64)
            .filter(|t| *t > 0.0)
            .or(cycle.map(|c| c * DEFAULT_TIMEOUT_CYCLES)),
    };
    let Some(timeout_ms) = timeout_ms else {
        ctx.error(line, msg.name.clone(), format!("no timeout: give timeout_ms, or {ATTR_SIGNAL_TIMEOUT} or {ATTR_CYCLE_TIME} in the DBC"));
        return None;
    };
    let on_timeout = match &spec.on_timeout {
        None => TimeoutReaction::SafeState,
        Some(t) => {
            let tl = ctx.line(t);
            let t = t.get_ref();
            match (t.reaction.as_str(), t.value, t.rate_per_s) {
                ("hold", None, None) => TimeoutReaction::Hold,
                ("safe_state", None, None) => TimeoutReaction::SafeState,
                ("substitute", Some(value), None) => TimeoutReaction::Substitute { value },
                ("ramp", Some(value), Some(rate)) if rate > 0.0 => TimeoutReaction::Ramp {
                    value,
                    rate_per_s: rate,
                },
                _ => {
                    ctx.error(tl, msg.name.clone(), "on_timeout: `{ reaction = \"safe_state\" }`, `{ reaction = \"hold\" }`, `{ reaction = \"substitute\", value = V }` or `{ reaction = \"ramp\", value = V, rate_per_s = R > 0 }`");
                    return None;
                }
            }
        }
    };
    Some(RxMessage {
        name: msg.name.clone(),
        id,
        len,
        fd: ctx.bus == BusKind::Fd && len > 8,
        mux,
        signals,
        counter: counter.map(|(c, _)| c),
        checksum,
        timeout_ms,
        on_timeout,
        optional: spec.optional,
        cycle_ms: cycle.unwrap_or(0.0),
        sender: msg.transmitter.clone(),
    })
}

fn compile_tx(
    ctx: &mut Ctx<'_>,
    m: &Spanned<schema::TxSpec>,
    ecus: &[String],
) -> Option<TxMessage> {
    let dbc = ctx.dbc;
    let spec = m.get_ref();
    let line = ctx.line(&spec.message);
    let msg = find_message(ctx, dbc, &spec.message)?;
    if !ecus.is_empty() {
        match &msg.transmitter {
            Some(sender) if !ecus.contains(sender) => ctx.error(
                line,
                msg.name.clone(),
                format!("is sent by {sender} in the DBC, which the node does not stand in for (stand_in_for = [{}])", ecus.join(", ")),
            ),
            _ => {}
        }
    }
    let (id, len) = register(ctx, msg, line)?;
    let trigger = match spec.trigger.as_ref().map(|t| t.get_ref().as_str()) {
        None | Some("cycle") => TxTrigger::Cycle,
        Some("clunk") => TxTrigger::Clunk,
        Some(other) => {
            let tl = spec.trigger.as_ref().and_then(|t| ctx.line(t));
            ctx.error(
                tl,
                msg.name.clone(),
                format!("trigger = {other:?}: expected \"cycle\" or \"clunk\""),
            );
            return None;
        }
    };
    let cycle = match positive_ms(ctx, &spec.cycle_ms, "cycle_ms", &msg.name)? {
        Some(c) => Some(c),
        None => cycle_ms(ctx, msg),
    };
    if trigger == TxTrigger::Cycle && cycle.is_none() {
        ctx.error(
            line,
            msg.name.clone(),
            format!("no cycle time: give cycle_ms, or {ATTR_CYCLE_TIME} in the DBC"),
        );
        return None;
    }
    let checksum = spec.checksum.as_ref().and_then(|c| checksum(ctx, msg, c));
    let counter = spec
        .counter
        .as_ref()
        .and_then(|c| counter(ctx, msg, c, checksum.map(|k| k.algorithm)));
    let mut protocol: Vec<String> = counter.as_ref().map(|(_, n)| n.clone()).unwrap_or_default();
    if let Some(c) = &spec.checksum {
        protocol.push(c.get_ref().signal.clone());
    }
    // Bind the mapped signals.
    let mut bound: Vec<(TxSignal, Option<u64>)> = Vec::new();
    let mut constants: Vec<(SignalLayout, i128, Option<u64>)> = Vec::new();
    let mut constant_names: Vec<(String, f64)> = Vec::new();
    for (name, s) in &spec.signals {
        let sline = ctx.line(s);
        let Some(sig) = find_signal(ctx, msg, name, sline) else {
            continue;
        };
        let object = format!("{}.{}", msg.name, sig.name);
        let Some(l) = layout(ctx, msg, sig, sline) else {
            continue;
        };
        let Ok(page) = page_of(ctx, msg, sig, None, sline) else {
            continue;
        };
        let (quantity, value, unit) = match s.get_ref() {
            TxSignalSpec::Quantity(q) => (Some(q.as_str()), None, None),
            TxSignalSpec::Table(t) => (t.quantity.as_deref(), t.value, t.unit.as_deref()),
        };
        match (quantity, value) {
            (Some(q), None) => {
                let Some(q) = Quantity::from_name(q) else {
                    let names = Quantity::names();
                    let near = nearest(q, names.iter().map(String::as_str));
                    ctx.error(sline, object, format!("no such quantity {q:?}{near}"));
                    continue;
                };
                let from_si = if q.dimension() == Dimension::Number {
                    1.0
                } else {
                    let Some(u) = unit_of(ctx, &object, &sig.unit, unit, sline) else {
                        continue;
                    };
                    let radius = q.rolls().then_some(ctx.vehicle.tyre_radius_m);
                    match u.from_si(q.dimension(), radius) {
                        Ok(f) => f,
                        Err(e) => {
                            ctx.error(sline, object, format!("{}: {e}", q.name()));
                            continue;
                        }
                    }
                };
                if let Some((lo, hi)) = q.operating_range() {
                    let (plo, phi) = l.physical_range();
                    let (a, b) = (lo * from_si, hi * from_si);
                    let (a, b) = (a.min(b), a.max(b));
                    // Within one step of the signal's resolution is holding
                    // it (a range of [0|250] mph with an offset of -67.67
                    // starts at 0.003 mph).
                    let step = l.factor().abs() + 1e-9 * a.abs().max(b.abs());
                    if plo > a + step || phi < b - step {
                        ctx.warn(sline, object, format!("carries {} over [{plo}, {phi}] {}, which cannot hold its operating range [{a:.4}, {b:.4}]: values saturate", q.name(), unit.unwrap_or(&sig.unit)));
                    }
                }
                bound.push((
                    TxSignal {
                        name: sig.name.clone(),
                        quantity: q,
                        layout: l,
                        from_si,
                    },
                    page,
                ));
            }
            (None, Some(v)) => {
                constants.push((l, l.raw_from_physical(v), page));
                constant_names.push((sig.name.clone(), v));
            }
            _ => ctx.error(sline, object, "give `quantity` or `value`, one of them"),
        }
    }
    // Every other signal: its start value.
    let mut rest: Vec<(SignalLayout, i128, Option<u64>)> = Vec::new();
    for sig in &msg.signals {
        if spec.signals.contains_key(&sig.name)
            || protocol.contains(&sig.name)
            || sig.multiplexer_indicator == MultiplexIndicator::Multiplexor
        {
            continue;
        }
        let Some(l) = layout(ctx, msg, sig, line) else {
            continue;
        };
        let Ok(page) = page_of(ctx, msg, sig, None, line) else {
            continue;
        };
        match dbc.resolved_signal_attribute(msg.id, &sig.name, ATTR_START_VALUE).and_then(attr_f64) {
            Some(raw) => rest.push((l, raw as i128, page)),
            None if ctx.unmapped_zero => rest.push((l, l.raw_from_physical(0.0), page)),
            None => ctx.error(line, format!("{}.{}", msg.name, sig.name), format!("is sent, but the map gives it no quantity or value and the DBC no {ATTR_START_VALUE} (`unmapped = \"zero\"` sends 0)")),
        }
    }
    // Pages: the map's, else those of the mapped signals.
    let mux = msg
        .signals
        .iter()
        .find(|s| s.multiplexer_indicator == MultiplexIndicator::Multiplexor);
    if mux.is_none() && bound.iter().any(|(_, p)| p.is_some()) {
        ctx.error(
            line,
            msg.name.clone(),
            "has multiplexed signals but no multiplexor (M)",
        );
        return None;
    }
    let mut pages: Vec<Option<u64>> = if mux.is_some() {
        let mut p: Vec<u64> = if spec.pages.is_empty() {
            let mut p: Vec<u64> = bound.iter().filter_map(|(_, p)| *p).collect();
            p.sort_unstable();
            p.dedup();
            p
        } else {
            spec.pages.clone()
        };
        if p.is_empty() {
            ctx.error(
                line,
                msg.name.clone(),
                "is multiplexed: give `pages`, or map a signal of a page",
            );
            p.clear();
        }
        p.into_iter().map(Some).collect()
    } else {
        vec![None]
    };
    if mux.is_none() && !spec.pages.is_empty() {
        ctx.error(
            line,
            msg.name.clone(),
            "has no multiplexor, but the map gives `pages`",
        );
        pages = vec![None];
    }
    let mux_layout = match mux {
        Some(sw) => Some(layout(ctx, msg, sw, line)?),
        None => None,
    };
    let mut frames = Vec::new();
    for page in pages {
        let on = |p: &Option<u64>| p.is_none() || *p == page;
        let mut template = [0u8; MAX_PAYLOAD_LEN];
        for (l, raw, p) in rest.iter().chain(constants.iter()) {
            if on(p) {
                l.write_raw(&mut template, *raw);
            }
        }
        if let (Some(m), Some(v)) = (&mux_layout, page) {
            m.write_raw(&mut template, i128::from(v));
        }
        frames.push(TxPage {
            mux_value: page.map(i128::from),
            template,
            signals: bound
                .iter()
                .filter(|(_, p)| on(p))
                .map(|(s, _)| s.clone())
                .collect(),
        });
    }
    Some(TxMessage {
        name: msg.name.clone(),
        id,
        len,
        fd: ctx.bus == BusKind::Fd && len > 8,
        mux: mux_layout,
        trigger,
        cycle_ms: cycle.unwrap_or(0.0),
        pages: frames,
        counter: counter.map(|(c, _)| c),
        checksum,
        restbus: false,
        sender: msg.transmitter.clone(),
        constants: constant_names,
    })
}
