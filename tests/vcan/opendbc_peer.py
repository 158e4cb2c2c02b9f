#!/usr/bin/env python3
"""An independent controller for the vcan OEM cases: opendbc's own CANPacker
packs the controller's command message (with the OEM's checksum and counter,
opendbc's), sent on a raw SocketCAN socket from Python's standard library;
every frame the node sends is recorded, then checked with opendbc's own DBC
parser and checksum code.

    opendbc_peer.py DBC_NAME IFACE DURATION_S COMMAND FRAMES_OUT

COMMAND is JSON: {"message": NAME, "counter": SIGNAL or null, "default":
{SIGNAL: VALUE}, "windows": [{"from": S, "to": S, "signals": {…}}],
"corrupt": {"at": S, "byte": I, "xor": M} or {"at": S, "byte": I, "set": V}}:
the message's signals are "default" overridden by the window holding the
time, the counter signal (if any) counts 0…15, and the first frame at or
after "corrupt.at" has one payload byte changed after packing. Says "ready"
on stderr once it has imported its packages and opened the socket, then
waits for a line on stdin (the test starts the node meanwhile), then for the
node's first frame; from there it sends the message every 10 ms for
DURATION_S, without catch-up bursts (a late peer sends one frame with the
current values), and goes on reading for 0.5 s more. Decoding waits until
the end: under the guest's TCG, an interpreter decoding as it reads falls
behind the node.

Then it writes every frame received as `T_S ID_HEX PAYLOAD_HEX` (T_S in the
peer's clock) to FRAMES_OUT and prints a JSON summary on stdout: commands
sent, the corrupted one, and per message of the node's: frames, frames whose
checksum opendbc refuses (where opendbc has a checksum for the message),
counter breaks (the field COUNTER or NAME_BZ, consecutive modulo its
width), and the gaps between frames, ms (median, min, max).
"""
import json
import select
import socket
import statistics
import struct
import sys
import time

from opendbc.can.dbc import DBC
from opendbc.can.packer import CANPacker, set_value

sys.path.insert(0, __file__.rsplit("/", 2)[0] + "/opendbc")
from checksums import get_value  # noqa: E402  (tests/opendbc/checksums.py)

CAN_EFF_FLAG = 0x80000000
CAN_EFF_MASK = 0x1FFFFFFF
FRAME = struct.Struct("=IB3x8s")


def main():
    dbc_name, iface, duration, command, frames_out = sys.argv[1:6]
    duration = float(duration)
    command = json.loads(command)
    corrupt = command["corrupt"]
    packer = CANPacker(dbc_name)
    dbc = DBC(dbc_name)
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind((iface,))
    # A slow interpreter in a loaded guest must not lose frames: vcan drops
    # silently when a reader's buffer is full. SO_RCVBUFFORCE (32) needs root.
    try:
        s.setsockopt(socket.SOL_SOCKET, 32, 4 << 20)
    except OSError:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.setblocking(False)
    print("ready", file=sys.stderr, flush=True)
    sys.stdin.readline()

    received = []

    def read_until(deadline):
        while True:
            wait = deadline - time.monotonic()
            if wait <= 0:
                return
            r, _, _ = select.select([s], [], [], wait)
            if not r:
                return
            while True:
                try:
                    raw = s.recv(16)
                except BlockingIOError:
                    break
                can_id, dlc, data = FRAME.unpack(raw)
                received.append((time.monotonic(), can_id, bytes(data[:dlc])))

    # The node's first frame: it computes from here on.
    first_wait = time.monotonic()
    while not received and time.monotonic() - first_wait < 120:
        read_until(time.monotonic() + 1.0)
    start = time.monotonic()
    sent, corrupted, counter = 0, None, 0
    while True:
        t = time.monotonic() - start
        if t > duration:
            break
        values = dict(command["default"])
        for w in command["windows"]:
            if w["from"] <= t <= w["to"]:
                values.update(w["signals"])
        if command["counter"]:
            values[command["counter"]] = counter
        addr, dat, _bus = packer.make_can_msg(command["message"], 0, values)
        dat = bytearray(dat)
        if corrupted is None and t >= corrupt["at"]:
            i = corrupt["byte"]
            dat[i] = corrupt["set"] if "set" in corrupt else dat[i] ^ corrupt["xor"]
            corrupted = {"t_s": t, "counter": counter}
        s.send(FRAME.pack(addr, len(dat), bytes(dat).ljust(8, b"\0")))
        sent += 1
        counter = (counter + 1) % 16
        # The next period boundary after now: late, the missed ones are dropped.
        k = int((time.monotonic() - start) / 0.010) + 1
        read_until(start + k * 0.010)
    read_until(time.monotonic() + 0.5)
    s.close()

    with open(frames_out, "w") as f:
        for t, can_id, data in received:
            ident = can_id & CAN_EFF_MASK if can_id & CAN_EFF_FLAG else can_id & 0x7FF
            f.write(f"{t - start:.6f} {ident:X} {data.hex()}\n")

    by_message = {}
    last = {}
    for t, can_id, data in received:
        addr = can_id & CAN_EFF_MASK | (CAN_EFF_FLAG if can_id & CAN_EFF_FLAG else 0)
        msg = dbc.msgs.get(addr)
        if msg is None:
            continue
        m = by_message.setdefault(msg.name, {"frames": 0, "bad_checksum": 0,
                                             "checked_checksum": 0, "bad_counter": 0,
                                             "gaps_ms": []})
        m["frames"] += 1
        for sig in msg.sigs.values():
            if getattr(sig, "calc_checksum", None) is not None:
                zeroed = bytearray(data)
                set_value(zeroed, sig, 0)
                m["checked_checksum"] += 1
                if get_value(data, sig) != sig.calc_checksum(msg.address, sig, zeroed):
                    m["bad_checksum"] += 1
        for name in ("COUNTER", msg.name + "_BZ"):
            sig = msg.sigs.get(name)
            if sig is not None:
                c = get_value(data, sig)
                prev = last.get((msg.name, "counter"))
                if prev is not None and c != (prev + 1) % (1 << sig.size):
                    m["bad_counter"] += 1
                last[(msg.name, "counter")] = c
                break
        prev_t = last.get((msg.name, "t"))
        if prev_t is not None:
            m["gaps_ms"].append((t - prev_t) * 1e3)
        last[(msg.name, "t")] = t
    for m in by_message.values():
        g = m.pop("gaps_ms")
        m["gap_ms"] = {"median": statistics.median(g), "min": min(g), "max": max(g)} if g else None
    print(json.dumps({"sent": sent, "corrupted": corrupted, "received": len(received),
                      "waited_for_node_s": start - first_wait, "by_message": by_message}))


if __name__ == "__main__":
    main()
