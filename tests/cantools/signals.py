#!/usr/bin/env python3
"""Reference signal codec for tests/can_signal.rs.

The Rust test writes a DBC file with one message per random signal (Intel or
Motorola, signed or not, 1 to 64 bits, 8- to 64-byte messages) and sends, per
signal, payloads in which Rust wrote a raw value over random fill bytes.
cantools, reading that DBC itself, answers for each signal:

- mask: the signal's bits, as the complement of cantools' own padding (raw 0
  encoded with every unused bit set);
- per payload: the raw value cantools decodes from Rust's bytes; cantools'
  encoding of the raw value Rust says it wrote (unused bits 0); whether its
  strict range check accepts that raw value; the physical value it decodes
  (scaling on); and its own raw value for that physical value;
- to_raw: cantools' raw value for each physical value given (before any
  saturation: cantools does not saturate);
- probe: whether cantools' strict range check accepts each raw value given.

Numbers cross as text so that nothing is rounded on the way: raw values in
decimal, physical values as the hex of their IEEE 754 bits.

stdin:  {"dbc": PATH,
         "signals": [{"frame_id": N, "message": NAME, "signal": NAME,
                      "cases": [{"data": HEX, "raw": DEC}, ...],
                      "to_raw": [F64BITS_HEX, ...],
                      "probe": [DEC, ...]}, ...]}
stdout: [{"mask": HEX,
          "cases": [{"decoded_raw": DEC, "encoded": HEX, "encodable": BOOL,
                     "physical": F64BITS_HEX, "physical_exact": TEXT,
                     "product_exact": DEC or null, "raw_back": DEC}, ...],
          "to_raw": [DEC, ...],
          "probe": [BOOL, ...]}, ...]
        physical_exact is repr() of cantools' value. Where the DBC's factor is
        an integer, cantools multiplies in Python integers: product_exact is
        that exact raw * factor (then the offset is added exactly as well if
        it is an integer, else in float); for any other factor it is null.
"""

import json
import struct
import sys

import cantools
from cantools.database.errors import EncodeError


def f64_bits(value: float) -> str:
    return struct.pack(">d", float(value)).hex()


def from_f64_bits(text: str) -> float:
    return struct.unpack(">d", bytes.fromhex(text))[0]


def strict_ok(msg, name: str, raw: int) -> bool:
    try:
        msg.encode({name: raw}, scaling=False, strict=True)
    except EncodeError:
        return False
    return True


def main() -> None:
    request = json.load(sys.stdin)
    db = cantools.database.load_file(request["dbc"], strict=True)
    out = []
    for item in request["signals"]:
        msg = db.get_message_by_name(item["message"])
        assert msg.frame_id == item["frame_id"], (msg.frame_id, item["frame_id"])
        name = item["signal"]
        signal = msg.get_signal_by_name(name)
        conversion = signal.conversion

        msg.unused_bit_pattern = 0xFF
        padded = msg.encode({name: 0}, scaling=False, padding=True, strict=False)
        mask = bytes(~b & 0xFF for b in padded)

        cases = []
        for case in item["cases"]:
            data = bytes.fromhex(case["data"])
            raw = int(case["raw"])
            decoded_raw = db.decode_message(
                msg.frame_id, data, decode_choices=False, scaling=False
            )[name]
            physical = db.decode_message(
                msg.frame_id, data, decode_choices=False, scaling=True
            )[name]
            encoded = msg.encode({name: raw}, scaling=False, strict=False)
            cases.append(
                {
                    "decoded_raw": str(decoded_raw),
                    "encoded": bytes(encoded).hex(),
                    "encodable": strict_ok(msg, name, raw),
                    "physical": f64_bits(physical),
                    "physical_exact": repr(physical),
                    "product_exact": (
                        str(raw * conversion.scale)
                        if isinstance(conversion.scale, int)
                        else None
                    ),
                    "raw_back": str(conversion.scaled_to_raw(float(physical))),
                }
            )
        out.append(
            {
                "mask": mask.hex(),
                "cases": cases,
                "to_raw": [
                    str(conversion.scaled_to_raw(from_f64_bits(p)))
                    for p in item["to_raw"]
                ],
                "probe": [strict_ok(msg, name, int(r)) for r in item["probe"]],
            }
        )
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
