//! The CAN decoders with their E2E checks, on arbitrary frames.
//!
//! Input: byte 0 sets the receivers' `max_delta`; then 12-byte records
//! `[sel, id_lo, id_hi, len, d0..d7]`, one frame each, decoded by all five
//! `decode_*` with one `E2eReceiver` per message carried across frames:
//! - `sel & 7` < 5 takes the id of message `sel & 7`; otherwise the raw
//!   16-bit id (so `from_parts` also sees ids above 0x7FF);
//! - `sel & 0x08` writes the right CRC for that message, so that frames get
//!   past the CRC check to the counter and range checks;
//! - `sel & 0x10` resets every receiver first (a command timeout);
//! - `sel & 0x20` forces the message's DBC length.
//!
//! Invariants: nothing panics; a frame keeps its invariants and round-trips
//! through candump text; an accepted frame has its message's id and length,
//! its values are finite and within the DBC ranges of
//! `dbc/driveline-hil.dbc`, and re-encoding them decodes to the same values;
//! each receiver counts every frame once, as accepted or as one reject.
#![no_main]

use driveline_hil::can::{
    AliveCounter, CanFrame, Codec, E2eReceiver, MessageKind, RejectKind, SpeedsPage,
};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

/// Compiled once: parsing the DBC per input would dominate the run.
fn codec() -> &'static Codec {
    static CODEC: OnceLock<Codec> = OnceLock::new();
    CODEC.get_or_init(|| Codec::builtin().expect("the built-in DBC compiles"))
}

/// `value` within `[min, max]` of the DBC, allowing the last-bit error of
/// `raw * factor` (6.5535 is not exact in binary).
fn in_range(value: f64, min: f64, max: f64) -> bool {
    let slack = 1e-9 * min.abs().max(max.abs()).max(1.0);
    value.is_finite() && value >= min - slack && value <= max + slack
}

fn check_frame(frame: &CanFrame) {
    let dlc = usize::from(frame.dlc());
    assert!(dlc <= 8 && frame.id() <= 0x7FF, "{frame:?}");
    assert!(!frame.is_extended() && !frame.is_fd(), "{frame:?}");
    assert_eq!(frame.data().len(), dlc);
    assert!(
        frame.padded_data()[dlc..].iter().all(|&b| b == 0),
        "{frame:?}"
    );
    let text = frame.candump();
    assert_eq!(text.as_str(), frame.to_string());
    assert_eq!(CanFrame::parse_candump(text.as_str()), Ok(*frame));
}

struct Rx {
    rx: [E2eReceiver; MessageKind::ALL.len()],
    seen: u64,
}

impl Rx {
    fn counted(&self) {
        for rx in &self.rx {
            assert_eq!(rx.accepted() + rx.rejects().total(), self.seen);
        }
    }
}

/// Decodes `frame` as message `k` and checks what is accepted.
fn decode_as(codec: &Codec, k: usize, frame: &CanFrame, rx: &mut E2eReceiver) {
    let kind = MessageKind::ALL[k];
    let layout = *codec.message(kind);
    let counter = || -> AliveCounter {
        layout
            .e2e()
            .verify(frame.padded_data(), frame.dlc())
            .expect("an accepted frame passed the E2E check")
    };
    let accepted = match kind {
        MessageKind::ThrottleCmd => codec.decode_throttle(frame, rx).map(|v| {
            assert!(in_range(v.throttle_req_pct, 0.0, 100.0), "{v:?}");
            let again = codec.encode_throttle(&v, counter());
            assert_eq!(
                codec.decode_throttle(&again, &mut E2eReceiver::new()),
                Ok(v)
            );
        }),
        // Both pages of the multiplexed speeds message share one id and one counter.
        MessageKind::ShaftSpeeds => codec.decode_speeds(frame, rx).map(|page| match page {
            SpeedsPage::Shaft(v) => {
                for s in [
                    v.turbine_speed_rpm,
                    v.output_shaft_speed_rpm,
                    v.prop_shaft_speed_rpm,
                ] {
                    assert!(in_range(s, -8192.0, 8191.75), "{v:?}");
                }
                let again = codec.encode_shaft_speeds(&v, counter());
                assert_eq!(
                    codec.decode_speeds(&again, &mut E2eReceiver::new()),
                    Ok(SpeedsPage::Shaft(v))
                );
            }
            SpeedsPage::Wheel(v) => {
                assert!(in_range(v.wheel_speed_rpm, -4096.0, 4095.875), "{v:?}");
                assert!(in_range(v.vehicle_speed_km_h, -327.68, 327.67), "{v:?}");
                let again = codec.encode_wheel_speeds(&v, counter());
                assert_eq!(
                    codec.decode_speeds(&again, &mut E2eReceiver::new()),
                    Ok(SpeedsPage::Wheel(v))
                );
            }
        }),
        MessageKind::ClunkEvent => codec.decode_clunk_event(frame, rx).map(|v| {
            assert!(in_range(v.impact_velocity_m_s, 0.0, 6.5535), "{v:?}");
            assert!(in_range(v.severity_j, 0.0, 16.777215), "{v:?}");
            let again = codec.encode_clunk_event(&v, counter());
            assert_eq!(
                codec.decode_clunk_event(&again, &mut E2eReceiver::new()),
                Ok(v)
            );
        }),
        MessageKind::NodeStatus => codec.decode_node_status(frame, rx).map(|v| {
            assert!(
                v.overrun_count <= 4095 && v.e2e_error_count <= 4095,
                "{v:?}"
            );
            assert!(v.cmd_timeout_count <= 255, "{v:?}");
            assert!(v.max_compute_time_us <= 65535, "{v:?}");
            let again = codec.encode_node_status(&v, counter());
            assert_eq!(
                codec.decode_node_status(&again, &mut E2eReceiver::new()),
                Ok(v)
            );
        }),
    };
    match accepted {
        Ok(()) => {
            assert_eq!(frame.standard_id(), Some(layout.id()));
            assert_eq!(frame.dlc(), layout.dlc());
            assert_eq!(codec.kind_of_frame(frame), Some(kind));
        }
        Err(RejectKind::WrongId) => assert_ne!(frame.standard_id(), Some(layout.id())),
        Err(RejectKind::WrongLength) => assert_ne!(frame.dlc(), layout.dlc()),
        Err(_) => {}
    }
}

fuzz_target!(|input: &[u8]| {
    let codec = codec();
    let Some((&max_delta, records)) = input.split_first() else {
        return;
    };
    let mut rx = Rx {
        rx: [E2eReceiver::with_max_delta(max_delta); MessageKind::ALL.len()],
        seen: 0,
    };
    for rec in records.chunks_exact(12) {
        let sel = rec[0];
        let target = MessageKind::ALL
            .get(usize::from(sel & 7))
            .map(|&k| *codec.message(k));
        let id = match target {
            Some(l) => l.id(),
            None => u16::from_le_bytes([rec[1], rec[2]]),
        };
        let mut data = [0u8; 8];
        data.copy_from_slice(&rec[4..12]);
        let len = match (target, sel & 0x20 != 0) {
            (Some(l), true) => l.dlc(),
            _ => rec[3],
        };
        if let (Some(l), true) = (target, sel & 0x08 != 0) {
            let payload = &data[..usize::from(len.min(8))];
            let crc = l.e2e().crc(payload);
            if let Some(slot) = data.get_mut(usize::from(l.e2e().crc_byte)) {
                *slot = crc;
            }
        }
        let frame = match CanFrame::from_parts(id, len, data) {
            Ok(f) => f,
            Err(_) => {
                assert!(id > 0x7FF || len > 8);
                continue;
            }
        };
        check_frame(&frame);
        if sel & 0x10 != 0 {
            rx.rx.iter_mut().for_each(E2eReceiver::reset);
        }
        for (k, r) in rx.rx.iter_mut().enumerate() {
            decode_as(codec, k, &frame, r);
        }
        rx.seen += 1;
        rx.counted();
    }
});
