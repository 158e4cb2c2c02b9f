"""Opens a `driveline log` .mf4 with asammdf and compares its `frames` group
with a `driveline replay --trace` CSV of the same run, frame by frame: the
replay is bit-for-bit the live node, so every value must be equal.

    python compare_trace.py LOG.mf4 TRACE.csv

Prints JSON: frames in the log, frames compared, values compared, mismatches
(with the first few), the channels compared and their units.
"""
import csv
import json
import sys
import warnings

from asammdf import MDF


def main(mf4, trace):
    warnings.simplefilter("ignore")
    mdf = MDF(mf4)
    frames = [i for i, g in enumerate(mdf.groups) if g.channel_group.acq_name == "frames"]
    if len(frames) != 1:
        raise SystemExit(f"{mf4}: expected one 'frames' group, found {len(frames)}")
    gi = frames[0]
    with open(trace, newline="") as f:
        rows = list(csv.DictReader(f))
    columns = [c for c in rows[0].keys() if c.startswith(("omega_", "x_rel_"))]
    index = mdf.get("frame_index", group=gi).samples.tolist()
    time = mdf.get("sim_time", group=gi).samples.tolist()
    logged = {c: mdf.get(c, group=gi) for c in columns}
    by_frame = {int(r["frame_index"]): r for r in rows}
    mismatches, compared, values = [], 0, 0
    for k, frame in enumerate(index):
        r = by_frame.get(int(frame))
        if r is None:
            mismatches.append({"frame": frame, "what": "not in the trace"})
            continue
        compared += 1
        pairs = [("sim_time", time[k], float(r["sim_time_s"]))]
        pairs += [(c, float(logged[c].samples[k]), float(r[c])) for c in columns]
        for name, got, want in pairs:
            values += 1
            if got != want:
                mismatches.append({"frame": frame, "channel": name, "log": got, "trace": want})
    json.dump(
        {
            "frames_in_log": len(index),
            "first_frame": index[0] if index else None,
            "last_frame": index[-1] if index else None,
            "frames_compared": compared,
            "values_compared": values,
            "mismatches": len(mismatches),
            "first_mismatches": mismatches[:5],
            "units": {c: logged[c].unit for c in columns},
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
