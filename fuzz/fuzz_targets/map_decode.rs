//! Received frames under every checksum algorithm: arbitrary payloads
//! decoded by a map's received message whose checksum is each of the
//! library's algorithms in turn.
//!
//! Input: one byte choosing the algorithm (modulo the list below), one byte
//! choosing the message (an 8-byte classic one or a 64-byte CAN FD one),
//! then payload bytes (cut or zero-padded to the message's length, so most
//! inputs reach the checksum check; a length byte of 0xFF keeps the input's
//! own length, for wrong-length frames).
//!
//! Invariants: decoding never panics; an accepted frame carries the
//! algorithm's checksum (re-sealing it changes nothing), and its command
//! values are finite; a frame the node's own encoder seals is accepted.
#![no_main]

use driveline_hil::can::dbc::parse_dbc;
use driveline_hil::can::map::compile::{compile_text, VehicleContext};
use driveline_hil::can::map::RxState;
use driveline_hil::can::signal::MAX_PAYLOAD_LEN;
use driveline_hil::quantity::{Command, CommandValues};
use libfuzzer_sys::fuzz_target;

/// Every algorithm, with the parameters that put its field where the DBC
/// below has it (8 or 16 bits at the start, or the end of the payload).
const ALGORITHMS: [(&str, &str); 17] = [
    ("e2e_p01(data_id=0x1234, crc_byte=0)", "CRC_START"),
    ("e2e_p01(data_id=0x1234, mode=alt, crc_byte=0)", "CRC_START"),
    ("e2e_p02(data_ids=00112233445566778899AABBCCDDEEFF)", "CRC_START"),
    ("e2e_p05(data_id=0x1234, offset=0)", "CRC16_START"),
    ("e2e_p11(data_id=0x1234, crc_byte=0)", "CRC_START"),
    ("driveline_e2e(data_id=0x1A01, crc_byte=0)", "CRC_START"),
    ("crc8(poly=0x2F, init=0xFF, xorout=0xFF, bytes=1..)", "CRC_START"),
    ("crc16(poly=0x1021, init=0xFFFF, bytes=2.., id=le2)", "CRC16_START"),
    ("toyota", "CS_END"),
    ("subaru", "CRC_START"),
    ("chrysler", "CS_END"),
    ("fca_giorgio", "CS_END"),
    ("hyundai_canfd", "CRC16_START"),
    ("vw_mqb", "CRC_START"),
    ("vw_mlb", "CRC_START"),
    ("xor(checksum_byte=0)", "CRC_START"),
    ("tesla(checksum_byte=7)", "CS_END"),
];

fn dbc(fd: bool) -> String {
    let len = if fd { 64 } else { 8 };
    let end = if fd { 511 } else { 63 }; // Motorola MSB of the last byte
    format!(
        "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: TCU HIL\n\n\
         BO_ 291 REQ: {len} TCU\n\
          SG_ CRC_START : 0|8@1+ (1,0) [0|255] \"\" HIL\n\
          SG_ CRC16_START : 0|16@1+ (1,0) [0|65535] \"\" HIL\n\
          SG_ CS_END : {end}|8@0+ (1,0) [0|255] \"\" HIL\n\
          SG_ COUNTER : 16|4@1+ (1,0) [0|15] \"\" HIL\n\
          SG_ TORQUE : 24|16@1- (0.1,0) [-3276.8|3276.7] \"Nm\" HIL\n\
          SG_ ACTIVE : 40|2@1+ (1,0) [0|3] \"\" HIL\n"
    )
}

fuzz_target!(|data: &[u8]| {
    let [algo, which, len_byte, payload @ ..] = data else {
        return;
    };
    let (algorithm, signal) = ALGORITHMS[usize::from(*algo) % ALGORITHMS.len()];
    let fd = which & 1 == 1;
    let Ok(dbc) = parse_dbc(&dbc(fd)) else {
        panic!("the target's own DBC parses")
    };
    // A counter modulus the algorithm allows (P01/P11: 15, Honda: 4, …).
    let map = format!(
        "dbc = \"fuzz.dbc\"\nbus = \"{}\"\n[torque]\ndriver = \"profile\"\n[[receive]]\nmessage = \"REQ\"\ntimeout_ms = 100\n\
         counter = \"COUNTER\"\nchecksum = {{ signal = \"{signal}\", algorithm = \"{algorithm}\" }}\n\
         commands.torque_request = {{ signal = \"TORQUE\" }}\ncommands.request_active = {{ signal = \"ACTIVE\" }}\n",
        if fd { "fd" } else { "classic" }
    );
    let compiled = match compile_text(&map, "fuzz.toml", &dbc, "fuzz.dbc", VehicleContext { tyre_radius_m: 0.3 }) {
        Ok(c) => c.map,
        // An algorithm whose field or counter this layout does not fit is
        // refused at compile time, which is what the compiler is for.
        Err(_) => return,
    };
    let rx = &compiled.rx[0];
    let n = usize::from(rx.len);
    let mut frame = [0u8; MAX_PAYLOAD_LEN];
    let frame_len = if *len_byte == 0xFF { payload.len().min(MAX_PAYLOAD_LEN) } else { n };
    for (d, s) in frame.iter_mut().zip(payload) {
        *d = *s;
    }
    let mut out = CommandValues::default();
    let mut state = RxState::default();
    if rx.decode(&frame[..frame_len], &mut state, &mut out).is_ok() {
        for c in Command::ALL {
            if let Some(v) = out.get(c) {
                assert!(v.is_finite(), "{c:?} = {v}");
            }
        }
        let k = rx.checksum.expect("the map has a checksum");
        let counter = rx.counter.map_or(0, |c| c.read(&frame));
        let mut sealed = frame;
        k.seal(rx.id.id, &mut sealed, n, counter);
        assert_eq!(sealed, frame, "{algorithm}: an accepted frame is not sealed");
    }
    // The encoder's own frame is always taken.
    let mut commands = CommandValues::default();
    commands.set(Command::TorqueRequestNm, f64::from(payload.first().copied().unwrap_or(0)));
    let mut own = [0u8; MAX_PAYLOAD_LEN];
    let len = usize::from(rx.encode(&commands, u32::from(*which), &mut own));
    assert_eq!(rx.decode(&own[..len], &mut RxState::default(), &mut out), Ok(()), "{algorithm}");
});
