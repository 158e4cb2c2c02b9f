"""Opens an .mf4 with asammdf and prints, as JSON on stdout, every group's
acquisition name and cycle count and every channel's name, unit, comment,
dtype and raw samples, so tests/mf4_asammdf.rs can compare them exactly.

Floats are printed as the integers of their bits (a JSON float would be a
second rounding between two parsers); integers as themselves, which JSON
carries exactly up to 2^64 for u64 frame indices.

    python dump.py FILE.mf4
"""
import json
import sys
import warnings

import numpy as np
from asammdf import MDF


def exact(a):
    if a.dtype.kind == "f":
        return a.view(np.uint64 if a.itemsize == 8 else np.uint32).tolist()
    return a.tolist()


def main(path):
    # asammdf warns about unfinished files; the test checks what it reads.
    warnings.simplefilter("ignore")
    mdf = MDF(path)
    out = {"version": mdf.version, "groups": []}
    for gi, grp in enumerate(mdf.groups):
        channels = []
        for ci, ch in enumerate(grp.channels):
            sig = mdf.get(group=gi, index=ci, raw=True)
            channels.append(
                {
                    "name": ch.name,
                    "unit": ch.unit,
                    "comment": ch.comment,
                    "dtype": str(sig.samples.dtype),
                    "samples": exact(sig.samples),
                    "timestamps": exact(sig.timestamps),
                }
            )
        out["groups"].append(
            {
                "acq_name": grp.channel_group.acq_name,
                "cycles": int(grp.channel_group.cycles_nr),
                "channels": channels,
            }
        )
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
