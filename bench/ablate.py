#!/usr/bin/env python3
"""Tracker settings flipped one at a time, scored on the real clips and their changed copies.

Each JSON object in SETS (`[]`-wrapped; `{}` is the defaults) is passed as
`salam track --params` to every real clip under DATA/real and under each
COPIES/real (the output of bench/perturb.py), and one row is printed per
set: per folder, the mean over its clips of all-points NME / mouth NME /
frames > 10 %, and the worst clip's all / mouth. Scoring is
compare_trackers.py's (frames 2..N, `reference_unreliable` points left
out). A setting that helps only on the clips it was chosen on shows here.

    python3 bench/perturb.py /tmp/perturbed
    python3 bench/ablate.py '[{}, {"bank": 0}, {"flat_share": 1}]' --copies /tmp/perturbed
"""

import argparse
import concurrent.futures as cf
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_trackers as ct  # noqa: E402


def clips(root, suffix=""):
    d = os.path.join(root, "real")
    if not os.path.isdir(d):
        return []
    return sorted(
        os.path.join(d, n)
        for n in os.listdir(d)
        if n.endswith(suffix) and os.path.isdir(os.path.join(d, n, "frames"))
    )


def score_clip(bin_path, seq, params, ibug, regions):
    tracks, _ = ct.track_salam(bin_path, seq, "default", params)
    s = ct.score(tracks, ct.load_reference(seq, ibug), regions, ct.load_unscored(seq))
    return s["mean"], s["regions"]["mouth"], s["fail"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sets", help="JSON list of --params objects")
    ap.add_argument("--data", default=os.path.join(ct.ROOT, "..", "shared", "data"))
    ap.add_argument("--copies", help="bench/perturb.py's output folder")
    ap.add_argument("--bin", default=os.path.join(ct.ROOT, "target", "release", "salam"))
    a = ap.parse_args()
    ibug, regions = ct.load_schema()
    folders = {"original": clips(a.data)}
    if a.copies:
        for suffix in ("_reenc", "_mirror"):
            folders[suffix.strip("_")] = clips(a.copies, suffix)
    with cf.ThreadPoolExecutor(os.cpu_count() or 2) as pool:
        for params in json.loads(a.sets):
            pj = json.dumps(params) if params else None
            cells = []
            for name, seqs in folders.items():
                r = list(pool.map(lambda s: score_clip(a.bin, s, pj, ibug, regions), seqs))
                if not r:
                    continue
                m = np.array(r)
                cells.append(
                    f"{name} {m[:, 0].mean():.3f} / {m[:, 1].mean():.2f} / {m[:, 2].mean():.1f}, "
                    f"max {m[:, 0].max():.2f} / {m[:, 1].max():.2f}"
                )
            print(f"{json.dumps(params)} | " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
