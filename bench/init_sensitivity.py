#!/usr/bin/env python3
"""Which frame-1 errors of the automatic fit does the tracker carry or grow?

Tracks every clip from its automatic frame-1 points with one group of points
at a time replaced by the reference's (`fcp_init.json`), and prints mean NME /
mouth NME / frames with a point over 10 % IOD (the 13 tracked points, as
`compare_trackers.py` scores them). A group whose replacement recovers most of
the gap to the `fcp_init.json` start is where the tracker needs robustness to
a misplaced start (#15: "tracking from the automatic init within 0.5 % IOD").

The automatic points come from held-out models:
    salam init-eval --no-tracking --save-inits /tmp/inits
    python3 bench/init_sensitivity.py --inits /tmp/inits
"""

import argparse
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_trackers as ct  # noqa: E402
import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# FCP ids (1-based) swapped in per column.
GROUPS = [
    ("auto", []),
    ("corners", [3, 23]),
    ("lower lip", [2]),
    ("upper lip", [1]),
    ("inner lips", [4, 5]),
    ("mouth", [1, 2, 3, 4, 5, 23]),
    ("eyes", [6, 7, 8, 9, 24, 25, 26, 27]),
    ("brows", [10, 11, 28, 29]),
    ("all (fcp_init)", list(range(1, 30))),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "salam"))
    ap.add_argument("--inits", required=True, help="folder of <clip>.json from salam init-eval --save-inits")
    ap.add_argument("--kind", default="real", help="real, synth or all")
    args = ap.parse_args()
    ibug, regions = ct.load_schema()
    kinds = ["real", "synth"] if args.kind == "all" else [args.kind]
    print("| clip | frame-1 error of the start | " + " | ".join(g for g, _ in GROUPS) + " |")
    print("|---|---|" + "---|" * len(GROUPS))
    for kind in kinds:
        folder = os.path.join(args.data, kind)
        for name in sorted(os.listdir(folder)):
            seq = os.path.join(folder, name)
            auto = os.path.join(args.inits, name + ".json")
            if not (os.path.isfile(os.path.join(seq, "fcp_init.json")) and os.path.isfile(auto)):
                continue
            ref = ct.load_reference(seq, ibug)
            unscored = ct.load_unscored(seq)
            with open(auto) as f:
                start = json.load(f)
            with open(os.path.join(seq, "fcp_init.json")) as f:
                given = json.load(f)["points"]
            # The automatic start's own error on frame 1 (scored points).
            pts = [i for i in ct.TRACKED if i not in unscored]
            a, r0 = ct.fcp_map(start["points"]), ref[0]
            iod = np.hypot(*(r0[8] - r0[26]))
            cells = [f"{100.0 * np.hypot(*(a[pts] - r0[pts]).T).mean() / iod:.2f}"]
            for _, ids in GROUPS:
                mixed = json.loads(json.dumps(start))
                for i in ids:
                    mixed["points"][str(i)] = given[str(i)]
                with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as tf:
                    json.dump(mixed, tf)
                frames, _ = ct.track_salam(args.bin, seq, "default", None, ["--init", tf.name])
                os.unlink(tf.name)
                s = ct.score(frames, ref, regions, unscored)
                cells.append(f"{s['mean']:.2f} / {s['regions'].get('mouth', float('nan')):.2f} / {s['fail']:.0f}")
            print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
