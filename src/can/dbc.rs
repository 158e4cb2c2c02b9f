//! Loading a DBC into the fixed [`Codec`], at start-up.
//!
//! The node reads a DBC file (ours, `dbc/driveline-hil.dbc`, is built in as
//! [`BUILTIN_DBC`]) with the `can-dbc` crate and resolves, **by name**, each
//! message and signal it uses. The names are a parameter, [`DbcNames`], whose
//! default is our DBC's; a bench whose controller speaks another DBC maps its
//! names there (it derives `serde::Deserialize`, every field optional, so a
//! config file can override just the names that differ).
//!
//! Resolving checks what the codec relies on and fails with a
//! [`DbcLoadError`] naming the message or signal: classic 11-bit ids and
//! lengths of at most 8, Intel byte order, plain integer signals of at most
//! 32 bits that fit in the message and do not overlap, the expected unit on
//! every physical signal (a bench DBC in other units is refused, not
//! silently mis-scaled), an 8-bit byte-aligned CRC and a 4-bit counter, an
//! `E2EDataID` on every message, a `GenMsgCycleTime` (its default counts) and
//! a non-zero `GenSigTimeoutTime` on the throttle request.
//!
//! Multiplexing is taken where the node expects it and nowhere else:
//! `HIL_ShaftSpeeds` has a multiplexor (`SpeedPage M`, a raw unsigned
//! integer) and its speeds are on the two pages named in
//! [`ShaftSpeedsNames`] (`m0`, `m1`); signals of different pages may share
//! bits, never with the E2E header or the multiplexor. The E2E signals stay
//! plain (every page frame is protected on its own). A multiplexed signal
//! anywhere else, extended multiplexing (`SG_MUL_VAL_`), or a speed on the
//! wrong page is refused with a typed [`DbcLoadError`]. The page values must
//! lie in the multiplexor's range and, when it has a `VAL_` table, in that
//! table.
//!
//! Enum raw values (`Mesh`, `Flank`, `Sided`, `State`) are fixed by
//! [`messages`](super::messages), not read from `VAL_`.
//! Allocation happens here, never after: the result is plain data.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use can_dbc::{
    AttributeValue, ByteOrder, Dbc, Message, MessageId, MultiplexIndicator, NumericValue,
    SignalExtendedValueType, ValueType,
};

use super::codec::{
    ClunkEventLayout, Codec, LayoutError, MessageLayout, NodeStatusLayout, ShaftSpeedsLayout,
    SignalLayout, SignalSpec, ThrottleCmdLayout,
};
use super::e2e::E2eLayout;
use super::frame::{MAX_DATA_LEN, MAX_STANDARD_ID};

/// Our DBC, `dbc/driveline-hil.dbc`, compiled into the binary.
pub const BUILTIN_DBC: &str = include_str!("../../dbc/driveline-hil.dbc");

/// Message attribute holding the 16-bit E2E data id.
pub const ATTR_E2E_DATA_ID: &str = "E2EDataID";
/// Message attribute holding the cycle time, ms (0 for event messages).
pub const ATTR_CYCLE_TIME: &str = "GenMsgCycleTime";
/// Signal attribute holding the receive timeout, ms.
pub const ATTR_SIGNAL_TIMEOUT: &str = "GenSigTimeoutTime";

/// Why a DBC could not be compiled into a [`Codec`].
#[derive(Debug, thiserror::Error)]
pub enum DbcLoadError {
    /// The file could not be read.
    #[error("cannot read DBC file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is neither UTF-8 nor Windows-1252 text.
    #[error("DBC file {path} is neither UTF-8 nor Windows-1252 text")]
    Encoding {
        /// The file.
        path: PathBuf,
    },
    /// `can-dbc` could not parse the text.
    #[error("DBC does not parse: {0}")]
    Parse(#[source] Box<can_dbc::DbcError>),
    /// A message the node needs is not in the DBC.
    #[error("message {message:?} is not in the DBC")]
    MissingMessage {
        /// The message name looked for.
        message: String,
    },
    /// A signal the node needs is not in its message.
    #[error("signal {signal:?} is not in message {message:?}")]
    MissingSignal {
        /// The message.
        message: String,
        /// The signal name looked for.
        signal: String,
    },
    /// The message has a 29-bit id (or an 11-bit one above 0x7FF).
    #[error("message {message:?} has id {id:#X}; only 11-bit standard ids are supported")]
    BadId {
        /// The message.
        message: String,
        /// Its raw id.
        id: u32,
    },
    /// The message is empty or longer than classic CAN's 8 bytes.
    #[error("message {message:?} is {len} bytes long; classic CAN carries 1..=8")]
    BadLength {
        /// The message.
        message: String,
        /// Its DBC length.
        len: u64,
    },
    /// Two of the node's messages resolve to the same CAN id.
    #[error("messages {first:?} and {second:?} share CAN id {id:#05X}")]
    DuplicateId {
        /// The first message.
        first: String,
        /// The second message.
        second: String,
        /// The shared id.
        id: u16,
    },
    /// A required attribute has no value.
    #[error("{object} has no {attribute:?} attribute")]
    MissingAttribute {
        /// The message (or `message.signal`).
        object: String,
        /// The attribute.
        attribute: &'static str,
    },
    /// An attribute's value is not an integer in the allowed range.
    #[error("{attribute:?} of {object} is {value}; expected an integer in {min}..={max}")]
    BadAttribute {
        /// The message (or `message.signal`).
        object: String,
        /// The attribute.
        attribute: &'static str,
        /// The value found, as text.
        value: String,
        /// Smallest allowed value.
        min: u64,
        /// Largest allowed value.
        max: u64,
    },
    /// A Motorola (big-endian, `@0`) signal.
    #[error("signal {message}.{signal} is big-endian (@0); the codec takes Intel (@1) only")]
    BigEndian {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A multiplexor or multiplexed signal where the codec needs a plain one
    /// (any signal outside `HIL_ShaftSpeeds`' pages).
    #[error("signal {message}.{signal} is multiplexed; the codec takes plain signals here")]
    Multiplexed {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// The signal named as a message's multiplexor is not one (`M`).
    #[error("signal {message}.{signal} is not a multiplexor (M)")]
    NotMultiplexor {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// The multiplexor is not a raw, unsigned integer.
    #[error("signal {message}.{signal} cannot be the multiplexor: it must be unsigned, factor 1, offset 0")]
    BadMultiplexor {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A page signal is plain, or multiplexed on another page.
    #[error("signal {message}.{signal} must be on page {expected} (m{expected}); it is {}", found.map_or_else(|| "plain".to_owned(), |p| format!("on page {p}")))]
    WrongPage {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The page the node expects it on.
        expected: u32,
        /// The page it is on, `None` for a plain signal.
        found: Option<u64>,
    },
    /// A page value the multiplexor cannot carry, missing from its `VAL_`
    /// table, or the same for both pages.
    #[error("page {page} of {message}.{signal} is outside its range, not in its VAL_ table, or used twice")]
    BadPage {
        /// The message.
        message: String,
        /// The multiplexor.
        signal: String,
        /// The page value.
        page: u32,
    },
    /// The message uses extended multiplexing (`SG_MUL_VAL_`) or a signal
    /// that is both multiplexor and multiplexed (`m0M`).
    #[error(
        "message {message:?} uses extended multiplexing; the codec takes one multiplexor only"
    )]
    ExtendedMultiplexing {
        /// The message.
        message: String,
    },
    /// A float or double signal (`SIG_VALTYPE_`).
    #[error("signal {message}.{signal} is a float; the codec takes integer signals only")]
    FloatSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A physical signal in another unit than the codec's.
    #[error("signal {message}.{signal} has unit {found:?}; expected {expected:?}")]
    UnitMismatch {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The DBC's unit.
        found: String,
        /// The unit the codec's field is in.
        expected: &'static str,
    },
    /// A signal the codec cannot compile.
    #[error("signal {message}.{signal}: {reason}")]
    BadSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// What is wrong with it.
        reason: LayoutError,
    },
    /// Two signals the node uses share bits.
    #[error("signals {message}.{signal} and {message}.{other} overlap")]
    Overlap {
        /// The message.
        message: String,
        /// The signal resolved second.
        signal: String,
        /// The signal it overlaps.
        other: String,
    },
    /// The CRC signal is not a raw, unsigned, byte-aligned byte.
    #[error("signal {message}.{signal} cannot be the E2E CRC: it must be 8 bits, byte-aligned, unsigned, factor 1, offset 0")]
    BadCrcSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// The counter signal is not a raw, unsigned nibble.
    #[error("signal {message}.{signal} cannot be the alive counter: it must be 4 bits, unsigned, factor 1, offset 0")]
    BadCounterSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
}

/// DBC names of `TCU_ThrottleCmd` and its signals.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThrottleCmdNames {
    /// The message.
    pub message: String,
    /// E2E CRC byte.
    pub crc: String,
    /// E2E alive counter.
    pub alive_counter: String,
    /// Throttle request, %.
    pub throttle_req: String,
}

impl Default for ThrottleCmdNames {
    fn default() -> Self {
        Self {
            message: "TCU_ThrottleCmd".into(),
            crc: "CRC".into(),
            alive_counter: "AliveCounter".into(),
            throttle_req: "ThrottleReq".into(),
        }
    }
}

/// DBC names of the multiplexed `HIL_ShaftSpeeds`, its signals and its
/// pages.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShaftSpeedsNames {
    /// The message.
    pub message: String,
    /// E2E CRC byte (plain: on every page).
    pub crc: String,
    /// E2E alive counter (plain: on every page).
    pub alive_counter: String,
    /// The multiplexor (`M`).
    pub speed_page: String,
    /// The multiplexor value of the shaft page.
    pub shaft_page: u32,
    /// The multiplexor value of the wheel page.
    pub wheel_page: u32,
    /// Turbine speed, rpm (shaft page).
    pub turbine_speed: String,
    /// Output shaft speed, rpm (shaft page).
    pub output_shaft_speed: String,
    /// Propeller shaft speed, rpm (shaft page).
    pub prop_shaft_speed: String,
    /// Wheel speed, rpm (wheel page).
    pub wheel_speed: String,
    /// Vehicle speed, km/h (wheel page).
    pub vehicle_speed: String,
}

impl Default for ShaftSpeedsNames {
    fn default() -> Self {
        Self {
            message: "HIL_ShaftSpeeds".into(),
            crc: "CRC".into(),
            alive_counter: "AliveCounter".into(),
            speed_page: "SpeedPage".into(),
            shaft_page: 0,
            wheel_page: 1,
            turbine_speed: "TurbineSpeed".into(),
            output_shaft_speed: "OutputShaftSpeed".into(),
            prop_shaft_speed: "PropShaftSpeed".into(),
            wheel_speed: "WheelSpeed".into(),
            vehicle_speed: "VehicleSpeed".into(),
        }
    }
}

/// DBC names of `HIL_ClunkEvent` and its signals.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClunkEventNames {
    /// The message.
    pub message: String,
    /// E2E CRC byte.
    pub crc: String,
    /// E2E alive counter.
    pub alive_counter: String,
    /// Mesh enum.
    pub mesh: String,
    /// Flank enum.
    pub flank: String,
    /// Sided enum.
    pub sided: String,
    /// Event number modulo 256.
    pub event_counter: String,
    /// Impact velocity, m/s.
    pub impact_velocity: String,
    /// Severity, J.
    pub severity: String,
    /// Manoeuvre code (`plant::manoeuvre::ManoeuvreKind::code`).
    pub manoeuvre: String,
}

impl Default for ClunkEventNames {
    fn default() -> Self {
        Self {
            message: "HIL_ClunkEvent".into(),
            crc: "CRC".into(),
            alive_counter: "AliveCounter".into(),
            mesh: "Mesh".into(),
            flank: "Flank".into(),
            sided: "Sided".into(),
            event_counter: "EventCounter".into(),
            impact_velocity: "ImpactVelocity".into(),
            severity: "Severity".into(),
            manoeuvre: "Manoeuvre".into(),
        }
    }
}

/// DBC names of `HIL_NodeStatus` and its signals.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeStatusNames {
    /// The message.
    pub message: String,
    /// E2E CRC byte.
    pub crc: String,
    /// E2E alive counter.
    pub alive_counter: String,
    /// State enum.
    pub state: String,
    /// Overrun count.
    pub overrun_count: String,
    /// E2E error count.
    pub e2e_error_count: String,
    /// Command timeout count.
    pub cmd_timeout_count: String,
    /// Maximum compute time, µs.
    pub max_compute_time: String,
}

impl Default for NodeStatusNames {
    fn default() -> Self {
        Self {
            message: "HIL_NodeStatus".into(),
            crc: "CRC".into(),
            alive_counter: "AliveCounter".into(),
            state: "State".into(),
            overrun_count: "OverrunCount".into(),
            e2e_error_count: "E2EErrorCount".into(),
            cmd_timeout_count: "CmdTimeoutCount".into(),
            max_compute_time: "MaxComputeTime".into(),
        }
    }
}

/// Which DBC message and signal each logical signal of the node is; the
/// default is `dbc/driveline-hil.dbc`'s names.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DbcNames {
    /// `TCU_ThrottleCmd`.
    pub throttle_cmd: ThrottleCmdNames,
    /// `HIL_ShaftSpeeds`, both pages.
    pub shaft_speeds: ShaftSpeedsNames,
    /// `HIL_ClunkEvent`.
    pub clunk_event: ClunkEventNames,
    /// `HIL_NodeStatus`.
    pub node_status: NodeStatusNames,
}

/// The unit a signal must carry: a physical one (first spelling is the
/// canonical one), or none checked (counters, enums, CRC).
#[derive(Clone, Copy)]
enum Unit {
    Any,
    OneOf(&'static [&'static str]),
}

const RPM: Unit = Unit::OneOf(&["rpm"]);
const KM_H: Unit = Unit::OneOf(&["km/h"]);
const PERCENT: Unit = Unit::OneOf(&["%"]);
const M_S: Unit = Unit::OneOf(&["m/s"]);
const JOULE: Unit = Unit::OneOf(&["J"]);
const MICROSECOND: Unit = Unit::OneOf(&["us", "µs"]);

impl Codec {
    /// The codec of our built-in DBC with the default names.
    pub fn builtin() -> Result<Self, DbcLoadError> {
        Self::from_dbc_str(BUILTIN_DBC, &DbcNames::default())
    }

    /// The codec of a config: its `node.dbc` (with the default names), else
    /// the built-in DBC.
    pub fn for_config(cfg: &crate::config::RunConfig) -> Result<Self, DbcLoadError> {
        match &cfg.node.dbc {
            Some(path) => Self::from_dbc_file(path, &DbcNames::default()),
            None => Self::builtin(),
        }
    }

    /// Reads a DBC file (UTF-8, or Windows-1252 as many DBC editors write)
    /// and compiles it.
    pub fn from_dbc_file(path: &Path, names: &DbcNames) -> Result<Self, DbcLoadError> {
        Self::from_dbc(&read_dbc(path)?, names)
    }

    /// Parses DBC text and compiles it.
    pub fn from_dbc_str(text: &str, names: &DbcNames) -> Result<Self, DbcLoadError> {
        Self::from_dbc(&parse_dbc(text)?, names)
    }

    /// Compiles a parsed DBC.
    pub fn from_dbc(dbc: &Dbc, names: &DbcNames) -> Result<Self, DbcLoadError> {
        let throttle_cmd = {
            let n = &names.throttle_cmd;
            let mut r = Resolver::new(dbc, &n.message)?;
            let msg = r.layout(&n.crc, &n.alive_counter)?;
            ThrottleCmdLayout {
                msg,
                throttle_req: r.signal(&n.throttle_req, PERCENT)?,
                timeout_ms: r.signal_timeout_ms(&n.throttle_req)?,
            }
        };
        let shaft_speeds = {
            let n = &names.shaft_speeds;
            let mut r = Resolver::new(dbc, &n.message)?;
            r.no_extended_multiplexing()?;
            let msg = r.layout(&n.crc, &n.alive_counter)?;
            let (page, shaft_page, wheel_page) =
                r.multiplexor(&n.speed_page, n.shaft_page, n.wheel_page)?;
            let (shaft, wheel) = (Page(n.shaft_page), Page(n.wheel_page));
            ShaftSpeedsLayout {
                msg,
                page,
                shaft_page,
                wheel_page,
                turbine_speed: r.page_signal(&n.turbine_speed, RPM, shaft)?,
                output_shaft_speed: r.page_signal(&n.output_shaft_speed, RPM, shaft)?,
                prop_shaft_speed: r.page_signal(&n.prop_shaft_speed, RPM, shaft)?,
                wheel_speed: r.page_signal(&n.wheel_speed, RPM, wheel)?,
                vehicle_speed: r.page_signal(&n.vehicle_speed, KM_H, wheel)?,
            }
        };
        let clunk_event = {
            let n = &names.clunk_event;
            let mut r = Resolver::new(dbc, &n.message)?;
            ClunkEventLayout {
                msg: r.layout(&n.crc, &n.alive_counter)?,
                mesh: r.signal(&n.mesh, Unit::Any)?,
                flank: r.signal(&n.flank, Unit::Any)?,
                sided: r.signal(&n.sided, Unit::Any)?,
                event_counter: r.signal(&n.event_counter, Unit::Any)?,
                impact_velocity: r.signal(&n.impact_velocity, M_S)?,
                severity: r.signal(&n.severity, JOULE)?,
                manoeuvre: r.signal(&n.manoeuvre, Unit::Any)?,
            }
        };
        let node_status = {
            let n = &names.node_status;
            let mut r = Resolver::new(dbc, &n.message)?;
            NodeStatusLayout {
                msg: r.layout(&n.crc, &n.alive_counter)?,
                state: r.signal(&n.state, Unit::Any)?,
                overrun_count: r.signal(&n.overrun_count, Unit::Any)?,
                e2e_error_count: r.signal(&n.e2e_error_count, Unit::Any)?,
                cmd_timeout_count: r.signal(&n.cmd_timeout_count, Unit::Any)?,
                max_compute_time: r.signal(&n.max_compute_time, MICROSECOND)?,
            }
        };

        let ids = [
            (&names.throttle_cmd.message, throttle_cmd.msg.id),
            (&names.shaft_speeds.message, shaft_speeds.msg.id),
            (&names.clunk_event.message, clunk_event.msg.id),
            (&names.node_status.message, node_status.msg.id),
        ];
        for (i, (first, id)) in ids.iter().enumerate() {
            if let Some((second, _)) = ids.iter().skip(i + 1).find(|(_, other)| other == id) {
                return Err(DbcLoadError::DuplicateId {
                    first: (*first).clone(),
                    second: (*second).clone(),
                    id: *id,
                });
            }
        }

        Ok(Codec {
            throttle_cmd,
            shaft_speeds,
            clunk_event,
            node_status,
        })
    }
}

/// Reads and parses a DBC file: UTF-8, or Windows-1252 as many DBC editors
/// write.
pub fn read_dbc(path: &Path) -> Result<Dbc, DbcLoadError> {
    let bytes = std::fs::read(path).map_err(|source| DbcLoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let text = match std::str::from_utf8(&bytes) {
        Ok(text) => Cow::Borrowed(text),
        Err(_) => can_dbc::decode_cp1252(&bytes).ok_or_else(|| DbcLoadError::Encoding {
            path: path.to_path_buf(),
        })?,
    };
    parse_dbc(&text)
}

/// Parses DBC text.
pub fn parse_dbc(text: &str) -> Result<Dbc, DbcLoadError> {
    Dbc::try_from(text).map_err(|e| DbcLoadError::Parse(Box::new(e)))
}

/// A multiplexor value: the page a multiplexed signal is on.
#[derive(Clone, Copy, PartialEq, Eq)]
struct Page(u32);

/// Resolves the signals of one message, remembering which bits are taken
/// and on which page (`None`: a plain signal, on every page).
struct Resolver<'a> {
    dbc: &'a Dbc,
    msg: &'a Message,
    id: u16,
    len: u8,
    taken: Vec<(&'a str, Option<Page>, SignalLayout)>,
}

impl<'a> Resolver<'a> {
    fn new(dbc: &'a Dbc, message: &str) -> Result<Self, DbcLoadError> {
        let msg = dbc
            .messages
            .iter()
            .find(|m| m.name == message)
            .ok_or_else(|| DbcLoadError::MissingMessage {
                message: message.to_owned(),
            })?;
        let id = match msg.id {
            MessageId::Standard(id) if id <= MAX_STANDARD_ID => id,
            other => {
                return Err(DbcLoadError::BadId {
                    message: msg.name.clone(),
                    id: other.raw(),
                })
            }
        };
        let len = match u8::try_from(msg.size) {
            Ok(len) if (1..=MAX_DATA_LEN as u8).contains(&len) => len,
            _ => {
                return Err(DbcLoadError::BadLength {
                    message: msg.name.clone(),
                    len: msg.size,
                })
            }
        };
        Ok(Self {
            dbc,
            msg,
            id,
            len,
            taken: Vec::new(),
        })
    }

    fn message_name(&self) -> String {
        self.msg.name.clone()
    }

    /// The message layout: E2E signals, data id and cycle time.
    fn layout(&mut self, crc: &str, counter: &str) -> Result<MessageLayout, DbcLoadError> {
        let crc_sig = self.signal(crc, Unit::Any)?;
        if crc_sig.bit_len() != 8 || crc_sig.start_bit() % 8 != 0 || !crc_sig.is_raw_unsigned() {
            return Err(DbcLoadError::BadCrcSignal {
                message: self.message_name(),
                signal: crc.to_owned(),
            });
        }
        let counter_sig = self.signal(counter, Unit::Any)?;
        if counter_sig.bit_len() != 4 || !counter_sig.is_raw_unsigned() {
            return Err(DbcLoadError::BadCounterSignal {
                message: self.message_name(),
                signal: counter.to_owned(),
            });
        }
        let object = self.message_name();
        let data_id = self
            .dbc
            .message_attribute(self.msg.id, ATTR_E2E_DATA_ID)
            .ok_or_else(|| DbcLoadError::MissingAttribute {
                object: object.clone(),
                attribute: ATTR_E2E_DATA_ID,
            })
            .and_then(|v| attr_int(v, &object, ATTR_E2E_DATA_ID, 0, u64::from(u16::MAX)))?;
        let cycle_time_ms = self
            .dbc
            .resolved_message_attribute(self.msg.id, ATTR_CYCLE_TIME)
            .ok_or_else(|| DbcLoadError::MissingAttribute {
                object: object.clone(),
                attribute: ATTR_CYCLE_TIME,
            })
            .and_then(|v| attr_int(v, &object, ATTR_CYCLE_TIME, 0, u64::from(u32::MAX)))?;
        Ok(MessageLayout {
            id: self.id,
            len: self.len,
            cycle_time_ms: cycle_time_ms as u32,
            e2e: E2eLayout {
                data_id: data_id as u16,
                crc_byte: (crc_sig.start_bit() / 8) as u8,
                counter_start_bit: counter_sig.start_bit() as u8,
            },
        })
    }

    /// Refuses `SG_MUL_VAL_` lines and `m0M` signals in this message.
    fn no_extended_multiplexing(&self) -> Result<(), DbcLoadError> {
        let nested = self.msg.signals.iter().any(|s| {
            matches!(
                s.multiplexer_indicator,
                MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
            )
        });
        if nested
            || self
                .dbc
                .extended_multiplex
                .iter()
                .any(|x| x.message_id == self.msg.id)
        {
            return Err(DbcLoadError::ExtendedMultiplexing {
                message: self.message_name(),
            });
        }
        Ok(())
    }

    /// The plain signal `name`, checked and compiled, its bits marked taken.
    fn signal(&mut self, name: &str, unit: Unit) -> Result<SignalLayout, DbcLoadError> {
        self.resolve(name, unit, Kind::Plain)
    }

    /// The signal `name` multiplexed on `page`.
    fn page_signal(
        &mut self,
        name: &str,
        unit: Unit,
        page: Page,
    ) -> Result<SignalLayout, DbcLoadError> {
        self.resolve(name, unit, Kind::OnPage(page))
    }

    /// The multiplexor `name` and the raw values of the two pages, checked
    /// against its range, its `VAL_` table (if any) and each other.
    fn multiplexor(
        &mut self,
        name: &str,
        first: u32,
        second: u32,
    ) -> Result<(SignalLayout, i128, i128), DbcLoadError> {
        let layout = self.resolve(name, Unit::Any, Kind::Multiplexor)?;
        if layout.is_signed() || layout.factor() != 1.0 || layout.offset() != 0.0 {
            return Err(DbcLoadError::BadMultiplexor {
                message: self.message_name(),
                signal: name.to_owned(),
            });
        }
        let table = self.dbc.value_descriptions_for_signal(self.msg.id, name);
        let check = |page: u32| {
            let raw = i128::from(page);
            let in_range = (layout.raw_min()..=layout.raw_max()).contains(&raw);
            let in_table = table.is_none_or(|t| t.iter().any(|v| i128::from(v.id) == raw));
            if in_range && in_table && first != second {
                Ok(raw)
            } else {
                Err(DbcLoadError::BadPage {
                    message: self.message_name(),
                    signal: name.to_owned(),
                    page,
                })
            }
        };
        Ok((layout, check(first)?, check(second)?))
    }

    /// The signal `name`, of the multiplexing `kind` wanted, checked and
    /// compiled, its bits marked taken.
    fn resolve(
        &mut self,
        name: &str,
        unit: Unit,
        kind: Kind,
    ) -> Result<SignalLayout, DbcLoadError> {
        let sig = self
            .msg
            .signals
            .iter()
            .find(|s| s.name == name)
            .ok_or_else(|| DbcLoadError::MissingSignal {
                message: self.message_name(),
                signal: name.to_owned(),
            })?;
        let names = || (self.message_name(), name.to_owned());
        let page = match (kind, &sig.multiplexer_indicator) {
            (Kind::Plain, MultiplexIndicator::Plain) => None,
            (Kind::Multiplexor, MultiplexIndicator::Multiplexor) => None,
            (Kind::OnPage(want), MultiplexIndicator::MultiplexedSignal(p))
                if u64::from(want.0) == *p =>
            {
                Some(want)
            }
            (Kind::Plain, _) => {
                let (message, signal) = names();
                return Err(DbcLoadError::Multiplexed { message, signal });
            }
            (Kind::Multiplexor, _) => {
                let (message, signal) = names();
                return Err(DbcLoadError::NotMultiplexor { message, signal });
            }
            (Kind::OnPage(want), found) => {
                let (message, signal) = names();
                return Err(DbcLoadError::WrongPage {
                    message,
                    signal,
                    expected: want.0,
                    found: match found {
                        MultiplexIndicator::MultiplexedSignal(p)
                        | MultiplexIndicator::MultiplexorAndMultiplexedSignal(p) => Some(*p),
                        MultiplexIndicator::Plain | MultiplexIndicator::Multiplexor => None,
                    },
                });
            }
        };
        if sig.byte_order != ByteOrder::LittleEndian {
            let (message, signal) = names();
            return Err(DbcLoadError::BigEndian { message, signal });
        }
        if let Some(t) = self.dbc.extended_value_type_for_signal(self.msg.id, name) {
            if *t != SignalExtendedValueType::SignedOrUnsignedInteger {
                let (message, signal) = names();
                return Err(DbcLoadError::FloatSignal { message, signal });
            }
        }
        if let Unit::OneOf(units) = unit {
            if !units.contains(&sig.unit.as_str()) {
                let (message, signal) = names();
                return Err(DbcLoadError::UnitMismatch {
                    message,
                    signal,
                    found: sig.unit.clone(),
                    expected: units.first().copied().unwrap_or(""),
                });
            }
        }
        let spec = SignalSpec {
            start_bit: sig.start_bit,
            bit_len: sig.size,
            byte_order: crate::can::signal::ByteOrder::Intel,
            signed: sig.value_type == ValueType::Signed,
            factor: sig.factor,
            offset: sig.offset,
            min: numeric(sig.min),
            max: numeric(sig.max),
        };
        let layout = SignalLayout::new(&spec, self.len).map_err(|reason| {
            let (message, signal) = names();
            DbcLoadError::BadSignal {
                message,
                signal,
                reason,
            }
        })?;
        // Signals on different pages never share a frame, so they may share bits.
        let shares_frame = |other: Option<Page>| page.is_none() || other.is_none() || other == page;
        if let Some((other, _, _)) = self
            .taken
            .iter()
            .find(|(_, p, other)| shares_frame(*p) && other.overlaps(&layout))
        {
            let (message, signal) = names();
            return Err(DbcLoadError::Overlap {
                message,
                signal,
                other: (*other).to_owned(),
            });
        }
        self.taken.push((sig.name.as_str(), page, layout));
        Ok(layout)
    }

    /// The signal's `GenSigTimeoutTime` (its default counts), which must be > 0.
    fn signal_timeout_ms(&self, name: &str) -> Result<u32, DbcLoadError> {
        let object = format!("{}.{}", self.msg.name, name);
        let value = self
            .dbc
            .resolved_signal_attribute(self.msg.id, name, ATTR_SIGNAL_TIMEOUT)
            .ok_or_else(|| DbcLoadError::MissingAttribute {
                object: object.clone(),
                attribute: ATTR_SIGNAL_TIMEOUT,
            })?;
        attr_int(value, &object, ATTR_SIGNAL_TIMEOUT, 1, u64::from(u32::MAX)).map(|v| v as u32)
    }
}

/// What multiplexing a signal must have.
#[derive(Clone, Copy)]
enum Kind {
    /// None: on every frame of the message.
    Plain,
    /// It is the multiplexor (`M`).
    Multiplexor,
    /// Multiplexed on this page (`m<page>`).
    OnPage(Page),
}

/// An integer attribute value in `min..=max`.
fn attr_int(
    value: &AttributeValue,
    object: &str,
    attribute: &'static str,
    min: u64,
    max: u64,
) -> Result<u64, DbcLoadError> {
    let int = match value {
        AttributeValue::Uint(u) => Some(*u),
        AttributeValue::Int(i) => u64::try_from(*i).ok(),
        AttributeValue::Double(d) if d.fract() == 0.0 && *d >= 0.0 && *d <= u64::MAX as f64 => {
            Some(*d as u64)
        }
        _ => None,
    };
    int.filter(|v| (min..=max).contains(v))
        .ok_or_else(|| DbcLoadError::BadAttribute {
            object: object.to_owned(),
            attribute,
            value: match value {
                AttributeValue::Uint(u) => u.to_string(),
                AttributeValue::Int(i) => i.to_string(),
                AttributeValue::Double(d) => d.to_string(),
                AttributeValue::String(s) => format!("{s:?}"),
            },
            min,
            max,
        })
}

fn numeric(v: NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}
