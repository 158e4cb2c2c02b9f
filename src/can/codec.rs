//! The compiled codec: signal and message layouts resolved from a DBC at
//! start-up, and the typed encode/decode calls the real-time loop makes.
//!
//! Data enters as a physical value struct ([`ShaftSpeeds`], …) plus an
//! [`AliveCounter`] and leaves as a sealed [`CanFrame`] (signals written, then
//! counter and CRC); or enters as a received frame plus that stream's
//! [`E2eReceiver`] and leaves as the physical values or a [`RejectKind`].
//!
//! Signals are Intel (little-endian, `@1`) bit fields of up to 32 bits. The
//! scaling is DBC's: `physical = raw · factor + offset`. Encoding computes
//! `raw = (physical − offset) / factor`, rounds half to even (as Python's
//! `round`, so cantools produces the same bytes, ties included) and
//! saturates to the DBC `[min|max]` range and to what the bits hold; NaN
//! encodes as the raw value nearest physical 0. Decoding rejects a raw value
//! outside that range as [`RejectKind::OutOfRange`]; the range test is on
//! integers, so no float tolerance is involved.
//!
//! `HIL_ShaftSpeeds` is multiplexed: its `SpeedPage` multiplexor says whether
//! a frame carries the shaft speeds (page 0) or the wheel and vehicle speed
//! (page 1). Each page is encoded by its own call and sealed as a frame of
//! its own; one decoder, [`Codec::decode_speeds`], takes both, because the
//! pages share one id, one data id and one alive-counter sequence.
//!
//! Nothing here allocates: a [`Codec`] is plain data built once by
//! [`Codec::from_dbc_str`](crate::can::Codec::from_dbc_str) and friends
//! (`dbc.rs`), and every call works on an 8-byte stack buffer. The signals themselves are
//! [`super::signal`]'s.

use super::bits::mask;
use super::e2e::{AliveCounter, E2eLayout, E2eReceiver, RejectKind};
use super::frame::CanFrame;
use super::messages::{
    ClunkEventMsg, NodeStatus, RawEnum, ShaftSpeeds, SpeedsPage, SpeedsPageKind, ThrottleCmd,
    WheelSpeeds,
};
pub use super::signal::{LayoutError, SignalLayout, SignalSpec, MAX_SIGNAL_BITS};

/// The codec's own uses of a signal: enums and counts.
impl SignalLayout {
    fn encode_enum<T: RawEnum>(&self, data: &mut [u8], value: T) {
        self.write_raw(data, i128::from(value.raw()));
    }

    fn decode_enum<T: RawEnum>(&self, data: &[u8]) -> Result<T, RejectKind> {
        let raw = self.decode_raw(data)?;
        u8::try_from(raw)
            .ok()
            .and_then(T::from_raw)
            .ok_or(RejectKind::OutOfRange)
    }

    fn encode_count(&self, data: &mut [u8], count: u32) {
        self.encode(data, f64::from(count));
    }

    fn decode_count(&self, data: &[u8]) -> Result<u32, RejectKind> {
        // `as` saturates; the range check already bounded the value.
        self.decode(data).map(|v| v.round() as u32)
    }
}

/// A compiled message: id, length, cycle time and E2E layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageLayout {
    pub(crate) id: u16,
    pub(crate) len: u8,
    pub(crate) cycle_time_ms: u32,
    pub(crate) e2e: E2eLayout,
}

impl MessageLayout {
    /// The 11-bit CAN id.
    pub const fn id(&self) -> u16 {
        self.id
    }

    /// The data length, bytes.
    pub const fn dlc(&self) -> u8 {
        self.len
    }

    /// `GenMsgCycleTime`, ms; 0 for an event message.
    pub const fn cycle_time_ms(&self) -> u32 {
        self.cycle_time_ms
    }

    /// Data id, CRC and counter placement.
    pub const fn e2e(&self) -> &E2eLayout {
        &self.e2e
    }

    /// Whether `frame` carries this message's id: a standard id, the same
    /// number (an extended id with that number is another message).
    pub const fn is_frame_of(&self, frame: &CanFrame) -> bool {
        matches!(frame.standard_id(), Some(id) if id == self.id)
    }

    /// Writes counter and CRC into `data` and makes the frame.
    fn seal(&self, mut data: [u8; 8], counter: AliveCounter) -> CanFrame {
        self.e2e.protect(&mut data, self.len, counter);
        CanFrame::from_checked_parts(self.id, self.len, data)
    }

    /// Id, length, CRC and counter checks; the payload if they pass.
    ///
    /// The node's messages are classic frames with standard ids: an extended
    /// id is another message whatever its number ([`RejectKind::WrongId`]),
    /// and an FD frame under the message's id is not the frame the DBC
    /// describes — its length field means another thing, and its payload
    /// may run past the message's ([`RejectKind::WrongLength`]).
    fn open<'f>(
        &self,
        frame: &'f CanFrame,
        rx: &mut E2eReceiver,
    ) -> Result<&'f [u8; 8], RejectKind> {
        if !self.is_frame_of(frame) {
            return Err(RejectKind::WrongId);
        }
        if frame.is_fd() || frame.data_len() != self.len {
            return Err(RejectKind::WrongLength);
        }
        let counter = self.e2e.verify(frame.padded_data(), self.len)?;
        rx.check_counter(counter)?;
        Ok(frame.padded_data())
    }
}

/// The messages the node speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `TCU_ThrottleCmd`, controller → node.
    ThrottleCmd,
    /// `HIL_ShaftSpeeds`, node → controller: multiplexed, both pages
    /// ([`ShaftSpeeds`], [`WheelSpeeds`]) every cycle, under this one id.
    ShaftSpeeds,
    /// `HIL_ClunkEvent`, node → controller, on event.
    ClunkEvent,
    /// `HIL_NodeStatus`, node → controller.
    NodeStatus,
}

impl MessageKind {
    /// Every message.
    pub const ALL: [MessageKind; 4] = [
        MessageKind::ThrottleCmd,
        MessageKind::ShaftSpeeds,
        MessageKind::ClunkEvent,
        MessageKind::NodeStatus,
    ];
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ThrottleCmdLayout {
    pub(crate) msg: MessageLayout,
    pub(crate) throttle_req: SignalLayout,
    pub(crate) timeout_ms: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ShaftSpeedsLayout {
    pub(crate) msg: MessageLayout,
    /// The multiplexor.
    pub(crate) page: SignalLayout,
    /// Its raw value on the shaft page.
    pub(crate) shaft_page: i128,
    /// Its raw value on the wheel page.
    pub(crate) wheel_page: i128,
    pub(crate) turbine_speed: SignalLayout,
    pub(crate) output_shaft_speed: SignalLayout,
    pub(crate) prop_shaft_speed: SignalLayout,
    pub(crate) wheel_speed: SignalLayout,
    pub(crate) vehicle_speed: SignalLayout,
}

impl ShaftSpeedsLayout {
    /// The page a raw multiplexor value names, if either.
    fn page_kind(&self, raw: i128) -> Option<SpeedsPageKind> {
        if raw == self.shaft_page {
            Some(SpeedsPageKind::Shaft)
        } else if raw == self.wheel_page {
            Some(SpeedsPageKind::Wheel)
        } else {
            None
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ClunkEventLayout {
    pub(crate) msg: MessageLayout,
    pub(crate) mesh: SignalLayout,
    pub(crate) flank: SignalLayout,
    pub(crate) sided: SignalLayout,
    pub(crate) event_counter: SignalLayout,
    pub(crate) impact_velocity: SignalLayout,
    pub(crate) severity: SignalLayout,
    pub(crate) manoeuvre: SignalLayout,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct NodeStatusLayout {
    pub(crate) msg: MessageLayout,
    pub(crate) state: SignalLayout,
    pub(crate) overrun_count: SignalLayout,
    pub(crate) e2e_error_count: SignalLayout,
    pub(crate) cmd_timeout_count: SignalLayout,
    pub(crate) max_compute_time: SignalLayout,
}

/// The fixed codec of the node's messages, compiled from a DBC (see
/// [`Codec::from_dbc_str`]). Plain data (about 1 KiB, so `Clone` but not
/// `Copy`: hold it by reference): build it before the loop, then every call
/// is allocation-free.
///
/// Decoding takes the stream's [`E2eReceiver`] besides the frame, because
/// the counter check needs the last counter, and the receiver is where the
/// rejects are counted.
#[derive(Debug, Clone, PartialEq)]
pub struct Codec {
    pub(crate) throttle_cmd: ThrottleCmdLayout,
    pub(crate) shaft_speeds: ShaftSpeedsLayout,
    pub(crate) clunk_event: ClunkEventLayout,
    pub(crate) node_status: NodeStatusLayout,
}

impl Codec {
    /// The layout of message `kind`.
    pub const fn message(&self, kind: MessageKind) -> &MessageLayout {
        match kind {
            MessageKind::ThrottleCmd => &self.throttle_cmd.msg,
            MessageKind::ShaftSpeeds => &self.shaft_speeds.msg,
            MessageKind::ClunkEvent => &self.clunk_event.msg,
            MessageKind::NodeStatus => &self.node_status.msg,
        }
    }

    /// The message with CAN id `id`, if it is one of ours.
    pub fn kind_of(&self, id: u16) -> Option<MessageKind> {
        MessageKind::ALL
            .into_iter()
            .find(|&k| self.message(k).id == id)
    }

    /// The message `frame` carries by its id, if it is one of ours (a
    /// standard id: an extended id with our number is another message).
    pub fn kind_of_frame(&self, frame: &CanFrame) -> Option<MessageKind> {
        MessageKind::ALL
            .into_iter()
            .find(|&k| self.message(k).is_frame_of(frame))
    }

    /// The throttle command's `GenSigTimeoutTime`, ms: how long the node
    /// holds the last command before it enters command timeout.
    pub const fn throttle_timeout_ms(&self) -> u32 {
        self.throttle_cmd.timeout_ms
    }

    /// `TCU_ThrottleCmd` (the controller's side; for tests, replays and a
    /// controller stand-in).
    pub fn encode_throttle(&self, cmd: &ThrottleCmd, counter: AliveCounter) -> CanFrame {
        let l = &self.throttle_cmd;
        let mut data = [0u8; 8];
        l.throttle_req.encode(&mut data, cmd.throttle_req_pct);
        l.msg.seal(data, counter)
    }

    /// A `TCU_ThrottleCmd` whose throttle field holds the largest raw value
    /// its bits can carry, beyond the DBC's `[min|max]` when the range does
    /// not fill the bits (`None` when it does: no such frame exists), with a
    /// valid counter and CRC. Fault injection: a controller that sends a
    /// well-protected but impossible request, which [`Codec::decode_throttle`]
    /// must reject as [`RejectKind::OutOfRange`].
    pub fn encode_throttle_out_of_range(&self, counter: AliveCounter) -> Option<CanFrame> {
        let l = &self.throttle_cmd;
        let s = &l.throttle_req;
        let top = mask(s.bit_len());
        // Signed fields: the all-ones pattern is -1, so take the largest
        // positive pattern; unsigned fields: all ones.
        let raw = if s.is_signed() { top >> 1 } else { top };
        if i128::from(raw) <= s.raw_max() {
            return None;
        }
        let mut data = [0u8; 8];
        s.write_bits(&mut data, raw);
        Some(l.msg.seal(data, counter))
    }

    /// Checks and decodes a `TCU_ThrottleCmd` frame; counts the outcome in `rx`.
    pub fn decode_throttle(
        &self,
        frame: &CanFrame,
        rx: &mut E2eReceiver,
    ) -> Result<ThrottleCmd, RejectKind> {
        let l = &self.throttle_cmd;
        let outcome = l.msg.open(frame, rx).and_then(|d| {
            Ok(ThrottleCmd {
                throttle_req_pct: l.throttle_req.decode(d)?,
            })
        });
        rx.record(outcome)
    }

    /// `HIL_ShaftSpeeds` page 0 (`SpeedPage` = shaft). Send it first in the
    /// cycle, then [`Codec::encode_wheel_speeds`] with the next counter.
    pub fn encode_shaft_speeds(&self, v: &ShaftSpeeds, counter: AliveCounter) -> CanFrame {
        let l = &self.shaft_speeds;
        let mut data = [0u8; 8];
        l.page.write_raw(&mut data, l.shaft_page);
        l.turbine_speed.encode(&mut data, v.turbine_speed_rpm);
        l.output_shaft_speed
            .encode(&mut data, v.output_shaft_speed_rpm);
        l.prop_shaft_speed.encode(&mut data, v.prop_shaft_speed_rpm);
        l.msg.seal(data, counter)
    }

    /// `HIL_ShaftSpeeds` page 1 (`SpeedPage` = wheel): same id and data id
    /// as page 0, and the counter after page 0's.
    pub fn encode_wheel_speeds(&self, v: &WheelSpeeds, counter: AliveCounter) -> CanFrame {
        let l = &self.shaft_speeds;
        let mut data = [0u8; 8];
        l.page.write_raw(&mut data, l.wheel_page);
        l.wheel_speed.encode(&mut data, v.wheel_speed_rpm);
        l.vehicle_speed.encode(&mut data, v.vehicle_speed_km_h);
        l.msg.seal(data, counter)
    }

    /// Checks and decodes a `HIL_ShaftSpeeds` frame of either page; counts
    /// the outcome in `rx`, the one receiver of that id (both pages step its
    /// counter). A `SpeedPage` value that names neither page is
    /// [`RejectKind::OutOfRange`], checked after the E2E checks as every
    /// range is, so its counter is consumed.
    pub fn decode_speeds(
        &self,
        frame: &CanFrame,
        rx: &mut E2eReceiver,
    ) -> Result<SpeedsPage, RejectKind> {
        let l = &self.shaft_speeds;
        let outcome = l.msg.open(frame, rx).and_then(|d| {
            let page = l
                .page_kind(l.page.decode_raw(d)?)
                .ok_or(RejectKind::OutOfRange)?;
            Ok(match page {
                SpeedsPageKind::Shaft => SpeedsPage::Shaft(ShaftSpeeds {
                    turbine_speed_rpm: l.turbine_speed.decode(d)?,
                    output_shaft_speed_rpm: l.output_shaft_speed.decode(d)?,
                    prop_shaft_speed_rpm: l.prop_shaft_speed.decode(d)?,
                }),
                SpeedsPageKind::Wheel => SpeedsPage::Wheel(WheelSpeeds {
                    wheel_speed_rpm: l.wheel_speed.decode(d)?,
                    vehicle_speed_km_h: l.vehicle_speed.decode(d)?,
                }),
            })
        });
        rx.record(outcome)
    }

    /// The page of a `HIL_ShaftSpeeds` frame by its id, length and
    /// multiplexor alone, without E2E checks or a receiver: for sorting
    /// recorded frames (a log, a bench), not for accepting them.
    pub fn speeds_page_kind(&self, frame: &CanFrame) -> Option<SpeedsPageKind> {
        let l = &self.shaft_speeds;
        if !l.msg.is_frame_of(frame) || frame.is_fd() || frame.data_len() != l.msg.len {
            return None;
        }
        l.page_kind(l.page.read_raw(frame.padded_data()))
    }

    /// `HIL_ClunkEvent`.
    pub fn encode_clunk_event(&self, v: &ClunkEventMsg, counter: AliveCounter) -> CanFrame {
        let l = &self.clunk_event;
        let mut data = [0u8; 8];
        l.mesh.encode_enum(&mut data, v.mesh);
        l.flank.encode_enum(&mut data, v.flank);
        l.sided.encode_enum(&mut data, v.sided);
        l.event_counter
            .write_raw(&mut data, i128::from(v.event_counter));
        l.impact_velocity.encode(&mut data, v.impact_velocity_m_s);
        l.severity.encode(&mut data, v.severity_j);
        l.manoeuvre.write_raw(&mut data, i128::from(v.manoeuvre));
        l.msg.seal(data, counter)
    }

    /// Checks and decodes a `HIL_ClunkEvent` frame; counts the outcome in `rx`.
    pub fn decode_clunk_event(
        &self,
        frame: &CanFrame,
        rx: &mut E2eReceiver,
    ) -> Result<ClunkEventMsg, RejectKind> {
        let l = &self.clunk_event;
        let outcome = l.msg.open(frame, rx).and_then(|d| {
            Ok(ClunkEventMsg {
                mesh: l.mesh.decode_enum(d)?,
                flank: l.flank.decode_enum(d)?,
                sided: l.sided.decode_enum(d)?,
                event_counter: u8::try_from(l.event_counter.decode_raw(d)?)
                    .map_err(|_| RejectKind::OutOfRange)?,
                impact_velocity_m_s: l.impact_velocity.decode(d)?,
                severity_j: l.severity.decode(d)?,
                manoeuvre: u8::try_from(l.manoeuvre.decode_raw(d)?)
                    .map_err(|_| RejectKind::OutOfRange)?,
            })
        });
        rx.record(outcome)
    }

    /// `HIL_NodeStatus` (counts saturate at their signal's maximum).
    pub fn encode_node_status(&self, v: &NodeStatus, counter: AliveCounter) -> CanFrame {
        let l = &self.node_status;
        let mut data = [0u8; 8];
        l.state.encode_enum(&mut data, v.state);
        l.overrun_count.encode_count(&mut data, v.overrun_count);
        l.e2e_error_count.encode_count(&mut data, v.e2e_error_count);
        l.cmd_timeout_count
            .encode_count(&mut data, v.cmd_timeout_count);
        l.max_compute_time
            .encode_count(&mut data, v.max_compute_time_us);
        l.msg.seal(data, counter)
    }

    /// Checks and decodes a `HIL_NodeStatus` frame; counts the outcome in `rx`.
    pub fn decode_node_status(
        &self,
        frame: &CanFrame,
        rx: &mut E2eReceiver,
    ) -> Result<NodeStatus, RejectKind> {
        let l = &self.node_status;
        let outcome = l.msg.open(frame, rx).and_then(|d| {
            Ok(NodeStatus {
                state: l.state.decode_enum(d)?,
                overrun_count: l.overrun_count.decode_count(d)?,
                e2e_error_count: l.e2e_error_count.decode_count(d)?,
                cmd_timeout_count: l.cmd_timeout_count.decode_count(d)?,
                max_compute_time_us: l.max_compute_time.decode_count(d)?,
            })
        });
        rx.record(outcome)
    }
}
