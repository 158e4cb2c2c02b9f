//! CAN interface to the transmission controller: frames (classic and CAN FD,
//! 11-bit and 29-bit ids), the DBC-driven codec, end-to-end protection, and
//! the buses that carry them (SocketCAN, classic or FD, and an in-process
//! pair).
//!
//! What enters: a DBC (the config's, or the built-in one) at start, then
//! frames from a [`Bus`] and message values from the node. What leaves:
//! frames on the bus and decoded commands or reject kinds. Layers inside, from
//! the bottom: [`bits`] → [`frame`], [`checksum`] → [`e2e`] → [`dbc`], [`codec`],
//! [`messages`] → [`bus`], [`socket`].
//!
//! ## How data moves
//!
//! At start-up, [`Codec::from_dbc_file`] (or [`Codec::builtin`] for
//! `dbc/driveline-hil.dbc`) parses a DBC with `can-dbc` and resolves, by the
//! names in [`DbcNames`], every message and signal the node uses into fixed
//! layouts ([`dbc`]). Then, in the loop, with no allocation:
//!
//! - **out**: physical values ([`ShaftSpeeds`], [`WheelSpeeds`],
//!   [`ClunkEventMsg`], [`NodeStatus`]) plus that id's [`AliveCounter`]
//!   → [`Codec::encode_shaft_speeds`] and friends → a sealed [`CanFrame`];
//! - **in**: a received [`CanFrame`] plus that stream's [`E2eReceiver`] →
//!   [`Codec::decode_throttle`] → a [`ThrottleCmd`] or a [`RejectKind`],
//!   counted per kind in the receiver (and, on the controller's side,
//!   [`Codec::decode_speeds`] → a [`SpeedsPage`] of either page).
//!
//! One alive counter, and one receiver, per CAN id: the two pages of
//! `HIL_ShaftSpeeds` are frames of one id and step one counter.
//!
//! The codec knows nothing of the model: the real-time executive converts
//! between solver outputs (rad/s, mesh indices) and these message structs.
//!
//! ## Messages (`dbc/driveline-hil.dbc`)
//!
//! Classic CAN, 11-bit ids, Intel byte order (the codec's layouts are classic
//! and standard-id; an extended-id or FD frame is never one of these
//! messages). Every message starts with the
//! E2E header: byte 0 CRC, bits 8…11 alive counter (see [`e2e`]).
//!
//! | id | message | dir | cycle | DLC | signals (start bit \| length, scaling) |
//! |---|---|---|---|---|---|
//! | 0x100 | `TCU_ThrottleCmd` | TCU → HIL | 10 ms, timeout 100 ms | 4 | `ThrottleReq` 16\|16 u, 0.1 %, 0…100 |
//! | 0x210 | `HIL_ShaftSpeeds` | HIL → TCU | 10 ms, 2 frames | 8 | `SpeedPage` M 12\|4 (0 `shaft`, 1 `wheel`); m0: `TurbineSpeed`, `OutputShaftSpeed`, `PropShaftSpeed` 16/32/48\|16 s, 0.25 rpm, ±8192; m1: `WheelSpeed` 16\|16 s, 0.125 rpm, ±4096, `VehicleSpeed` 32\|16 s, 0.01 km/h, ±327.68 |
//! | 0x220 | `HIL_ClunkEvent` | HIL → TCU | on event | 8 | `Mesh` 12\|2, `Flank` 14\|1, `Sided` 15\|1, `EventCounter` 16\|8, `ImpactVelocity` 24\|16 u 0.1 mm/s, `Severity` 40\|21 u 1 µJ, `Manoeuvre` 61\|3 |
//! | 0x230 | `HIL_NodeStatus` | HIL → TCU | 100 ms | 8 | `State` 12\|4, `OverrunCount` 16\|12, `E2EErrorCount` 28\|12, `CmdTimeoutCount` 40\|8, `MaxComputeTime` 48\|16 µs |
//!
//! Shaft speeds are signed: near standstill, shuffle can turn them briefly
//! backwards. `HIL_ShaftSpeeds` is multiplexed because five 16-bit speeds and
//! the 12-bit E2E header (76 bits) do not fit in 8 bytes, and 0.25 rpm over
//! thousands of rpm needs 16 bits: every cycle the node sends page 0 (shaft
//! speeds, [`Codec::encode_shaft_speeds`]) and then page 1 (wheel and vehicle
//! speed, [`Codec::encode_wheel_speeds`]) from the same solver step, as two
//! frames with consecutive alive counters, each sealed on its own with the
//! message's `E2EDataID`. A `SpeedPage` outside its `VAL_` table is rejected
//! as [`RejectKind::OutOfRange`].

pub mod bits;
pub mod bus;
pub mod checksum;
pub mod codec;
pub mod dbc;
pub mod e2e;
pub mod frame;
pub mod map;
pub mod messages;
pub mod signal;
pub mod socket;

pub use bus::{Bus, BusCounters, InProcessBus, TxError};
pub use checksum::{ChecksumAlgorithm, ChecksumParseError};
pub use codec::{Codec, MessageKind, MessageLayout, SignalLayout};
pub use dbc::{DbcLoadError, DbcNames, BUILTIN_DBC};
pub use e2e::{AliveCounter, E2eReceiver, RejectCounts, RejectKind};
pub use frame::{
    fd_len_for, is_fd_len, CanFrame, CanId, CandumpLine, CandumpParseError, FrameError,
};
pub use messages::{
    ClunkEventMsg, ClunkFlank, ClunkMesh, ClunkSided, NodeState, NodeStatus, ShaftSpeeds,
    SpeedsPage, SpeedsPageKind, ThrottleCmd, WheelSpeeds,
};
