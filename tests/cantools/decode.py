#!/usr/bin/env python3
"""Decodes frames with cantools, for the OEM-map tests (tests/node_oem_map.rs):
an independent parser of the same DBC beside opendbc's.

stdin:  {"dbc": PATH, "frames": ["ID_HEX#PAYLOAD_HEX", ...]}
stdout: [{"message": NAME, "signals": {NAME: physical}}, ...], one entry a
        frame, in order; enum signals as numbers (decode_choices off), and
        no range check (cantools' strict mode is the encoder's business).
"""

import json
import sys

import cantools


def main():
    req = json.load(sys.stdin)
    db = cantools.database.load_file(req["dbc"], strict=False)
    out = []
    for f in req["frames"]:
        ident, payload = f.split("#")
        frame_id = int(ident, 16)
        msg = db.get_message_by_frame_id(frame_id)
        signals = msg.decode(bytes.fromhex(payload), decode_choices=False, scaling=True)
        out.append({"message": msg.name, "signals": {k: float(v) for k, v in signals.items()}})
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
