"""Decodes frames with opendbc's own DBC parser, for tests/can_map_opendbc.rs.

    decode.py DBC_NAME < frames
    decode.py DBC_NAME pack < messages

pack: stdin one message a line, `NAME<TAB>{"SIGNAL": physical, ...}`;
stdout one line each, `ID_HEX<TAB>PAYLOAD_HEX`, packed by opendbc's
CANPacker (which writes the checksum; a counter signal not named COUNTER is
packed as the value given).

decode: stdin: one frame a line, `ID_HEX<TAB>PAYLOAD_HEX`. stdout: one JSON object a
line, in the same order: {"message": NAME, "signals": {NAME: physical},
"checksum_ok": true|false|null}, where checksum_ok is opendbc's own
calc_checksum of the message's checksum signal (null when opendbc has no
checksum for it), computed with the field zeroed as CANPacker does. Signal
values come from opendbc's layout (lsb, size, byte order, sign, factor,
offset), not from the DBC text the Rust side read, so the two parsers are
checked against each other too.
"""

import json
import sys

from opendbc.can.dbc import DBC
from opendbc.can.packer import set_value

# The raw-field reader the checksum comparison uses (same directory).
from checksums import get_value


def pack(name):
    from opendbc.can.packer import CANPacker
    packer = CANPacker(name)
    for line in sys.stdin:
        if not line.strip():
            continue
        msg, values = line.split("\t", 1)
        addr, dat, _bus = packer.make_can_msg(msg, 0, json.loads(values))
        print(f"{addr:X}\t{bytes(dat).hex()}")


def main():
    if len(sys.argv) > 2 and sys.argv[2] == "pack":
        return pack(sys.argv[1])
    dbc = DBC(sys.argv[1])
    for line in sys.stdin:
        if not line.strip():
            continue
        addr, payload = line.split()
        # opendbc keys an extended id as the DBC writes it, with bit 31 set.
        a = int(addr, 16)
        msg = dbc.msgs[a] if a in dbc.msgs else dbc.msgs[a | 0x80000000]
        dat = bytes.fromhex(payload)
        signals = {}
        checksum_ok = None
        for sig in msg.sigs.values():
            raw = get_value(dat, sig)
            if sig.is_signed and raw >= 1 << (sig.size - 1):
                raw -= 1 << sig.size
            signals[sig.name] = raw * sig.factor + sig.offset
            if getattr(sig, "calc_checksum", None) is not None:
                zeroed = bytearray(dat)
                set_value(zeroed, sig, 0)
                want = sig.calc_checksum(msg.address, sig, zeroed)
                checksum_ok = get_value(dat, sig) == want
        print(json.dumps({"message": msg.name, "signals": signals, "checksum_ok": checksum_ok}))


if __name__ == "__main__":
    main()
