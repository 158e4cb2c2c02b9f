//! Inputs that broke an invariant of a `cargo fuzz` target (`fuzz/`), fed to
//! the library function they broke, one test per bug, named after what it
//! guards. See docs/fuzzing.md.

use driveline_hil::can::codec::{LayoutError, SignalLayout, SignalSpec};
use driveline_hil::can::signal::ByteOrder;
use driveline_hil::can::{
    AliveCounter, Codec, DbcLoadError, DbcNames, E2eReceiver, ThrottleCmd, BUILTIN_DBC,
};

/// `fuzz/fuzz_targets/dbc_load.rs`: `ThrottleReq` with factor 1e308 over its whole raw range
/// (`[0|0]`) compiled, and the decoder then accepted a frame as
/// `throttle_req_pct: inf`, to be handed to the model. A DBC whose valid raw
/// values do not all scale to finite physical values is now refused.
#[test]
fn dbc_signal_scaling_past_f64_max_is_refused_not_decoded_as_infinity() {
    let line = r#"SG_ ThrottleReq : 16|16@1+ (0.1,0) [0|100] "%" HIL"#;
    assert!(BUILTIN_DBC.contains(line));
    let text = BUILTIN_DBC.replace(
        line,
        r#"SG_ ThrottleReq : 16|16@1+ (1e308,0) [0|0] "%" HIL"#,
    );
    match Codec::from_dbc_str(&text, &DbcNames::default()) {
        Err(DbcLoadError::BadSignal {
            signal,
            reason: LayoutError::BadScaling { .. },
            ..
        }) => assert_eq!(signal, "ThrottleReq"),
        Err(other) => panic!("refused for another reason: {other}"),
        Ok(codec) => {
            // What the fuzzer saw: a saturated encode decodes to infinity.
            let cmd = ThrottleCmd {
                throttle_req_pct: f64::INFINITY,
            };
            let frame = codec.encode_throttle(&cmd, AliveCounter::ZERO);
            let got = codec.decode_throttle(&frame, &mut E2eReceiver::new());
            panic!("compiled, and decodes {got:?}");
        }
    }

    // The same at the layout level, for either end of a signed range.
    let spec = SignalSpec {
        start_bit: 16,
        bit_len: 16,
        byte_order: ByteOrder::Intel,
        signed: true,
        factor: -1e308,
        offset: 0.0,
        min: 0.0,
        max: 0.0,
    };
    assert!(matches!(
        SignalLayout::new(&spec, 8),
        Err(LayoutError::BadScaling { .. })
    ));
    // A finite physical range that uses the top of f64 still compiles.
    assert!(SignalLayout::new(
        &SignalSpec {
            factor: 1e300,
            ..spec
        },
        8
    )
    .is_ok());
}
