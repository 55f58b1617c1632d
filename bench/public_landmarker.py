#!/usr/bin/env python3
"""How close does a public 68-point landmarker trained on many faces come to dlib's points?

#15 asks for automatic frame-1 points within ~0.5 % IOD of tracking from
`fcp_init.json`, i.e. automatic points that agree with dlib's (the clips'
references) on a face never seen in training. Our face model is trained on
a dozen faces. This measures whether a model trained on tens of thousands
does better on the same frames: face-api.js's 68-point net (MIT; trained on
~35k face images by its author), its own SSD face box, its 68 points put
through `fcp_schema.json` exactly as the references are, scored against
dlib's points (mean and max % IOD over the 29 FCPs, and the mean over the 13
tracked ones; points a clip's `meta.json` marks unreliable left out).

    npm install --prefix /tmp/fa face-api.js@0.22.2 @vladmandic/face-api@1.7.15
    python3 bench/public_landmarker.py --modules /tmp/fa/node_modules        # frame 1, ~15 s a clip
    python3 bench/public_landmarker.py --modules /tmp/fa/node_modules --every 10

Compare with the frame-1 columns of `salam init-eval` (README, Initialisation).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def fcps(p68, schema):
    """iBUG-68 points to FCPs the way the references are made: each FCP the mean of its listed indices."""
    p = np.asarray(p68, dtype=float)
    return {q["id"]: p[q["ibug68"]].mean(0) for q in schema}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--modules", required=True, help="node_modules holding face-api.js and @vladmandic/face-api")
    ap.add_argument("--every", type=int, default=0, help="also score every N-th frame (0: frame 1 only)")
    args = ap.parse_args()
    schema = json.load(open(os.path.join(args.data, "fcp_schema.json")))["points"]
    tracked = [q["id"] for q in schema if q.get("tracked")]
    real = os.path.join(args.data, "real")
    clips = sorted(c for c in os.listdir(real) if os.path.isfile(os.path.join(real, c, "landmarks_ref.json")))
    with tempfile.TemporaryDirectory(prefix="salam-faceapi-") as tmp:
        index = {}
        for clip in clips:
            meta = json.load(open(os.path.join(real, clip, "meta.json")))
            frames = [1] + (list(range(args.every, meta["frames"] + 1, args.every)) if args.every else [])
            index[clip] = []
            for k in frames:
                img = cv2.imread(os.path.join(real, clip, "frames", f"{k:06d}.jpg"), cv2.IMREAD_GRAYSCALE)
                if img is None:
                    sys.exit(f"error: cannot read frame {k} of {clip}")
                raw = os.path.join(tmp, f"{clip}_{k}.raw")
                img.tofile(raw)
                index[clip].append({"frame": k, "width": img.shape[1], "height": img.shape[0], "raw": raw})
        with open(os.path.join(tmp, "index.json"), "w") as f:
            json.dump(index, f)
        out = os.path.join(tmp, "out.json")
        subprocess.run(["node", os.path.join(HERE, "public_landmarker.mjs"), os.path.abspath(args.modules),
                        os.path.join(tmp, "index.json"), out], check=True)
        found = json.load(open(out))
    every = f" every {args.every}-th frame: mean (29) | max | missed |" if args.every else ""
    print("| clip | frame 1 mean % IOD (29 FCPs) | frame 1 max | frame 1, 13 tracked |" + every)
    print("|---|---|---|---|" + ("---|---|---|" if args.every else ""))
    for clip in clips:
        ref = json.load(open(os.path.join(real, clip, "landmarks_ref.json")))["frames"]
        meta = json.load(open(os.path.join(real, clip, "meta.json")))
        bad = set(meta.get("reference_unreliable", {}).get("points", []))
        ids = [q["id"] for q in schema if q["id"] not in bad]
        ids13 = [i for i in tracked if i not in bad]
        rows, missed = {}, 0
        for k, pts in found[clip].items():
            r = ref[int(k) - 1]
            if pts is None or r is None:
                missed += 1
                continue
            iod = np.linalg.norm(np.subtract(r[36], r[45]))
            a, b = fcps(pts, schema), fcps(r, schema)
            rows[int(k)] = {i: 100 * np.linalg.norm(a[i] - b[i]) / iod for i in ids}
        f1 = rows.get(1)
        if f1:
            first = f"{np.mean(list(f1.values())):.2f} | {max(f1.values()):.1f} | {np.mean([f1[i] for i in ids13]):.2f}"
        else:
            first = "no face | – | –"
        line = f"| {clip} | {first} |"
        if args.every:
            means = [np.mean(list(e.values())) for e in rows.values()]
            worst = max((max(e.values()) for e in rows.values()), default=float("nan"))
            line += f" {np.mean(means):.2f} | {worst:.1f} | {missed} |"
        print(line)

if __name__ == "__main__":
    main()
