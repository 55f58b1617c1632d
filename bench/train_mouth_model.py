#!/usr/bin/env python3
"""Train the mouth's point distribution model (sender::shape) from references.

For every frame of every clip given, the four tracked mouth points (1, 2, 3,
23) are taken relative to the clip's first frame, in the first frame's head
coordinates (a least-squares similarity of the rigid points 8, 9, 21, 26, 27
from frame t back to frame 1, as the tracker's canonical frame is), in units
of the first frame's inter-ocular distance. PCA of those 8-D displacements
gives the mean, the modes that carry `--keep` of the variance, their
variances, and the residual noise per coordinate the dropped modes leave —
the scale the tracker's robust fit uses.

    python3 bench/train_mouth_model.py ../shared/data/{synth,real}/* --out crates/sender/mouth_model.json

Each clip contributes the same weight whatever its length (frames are
subsampled to at most --per-clip), so one long clip cannot define "a mouth".
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_trackers as ct  # noqa: E402

MOUTH = [1, 2, 3, 23]
RIGID = [8, 9, 21, 26, 27]


def similarity(src, dst):
    """Least-squares similarity taking src (n×2) onto dst: returns a function."""
    ms, md = src.mean(0), dst.mean(0)
    s, d = src - ms, dst - md
    den = (s ** 2).sum()
    a = (s * d).sum() / den
    b = (s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0]).sum() / den
    m = np.array([[a, -b], [b, a]])
    return lambda p: (p - ms) @ m.T + md


def clip_samples(seq, ibug, per_clip):
    ref = [r for r in ct.load_reference(seq, ibug) if r is not None]
    first = ref[0]
    iod = np.hypot(*(first[8] - first[26]))
    idx = [i - 1 for i in RIGID]
    out = []
    step = max(1, len(ref) // per_clip)
    for r in ref[1::step]:
        back = similarity(r[idx], first[idx])  # frame t → frame-1 coordinates
        m = back(r[[i - 1 for i in MOUTH]])
        out.append(((m - first[[i - 1 for i in MOUTH]]) / iod).reshape(-1))
    return np.array(out)


def train(seqs, keep=0.95, per_clip=150):
    ibug, _ = ct.load_schema()
    x = np.vstack([clip_samples(s, ibug, per_clip) for s in seqs])
    mean = x.mean(0)
    cov = np.cov((x - mean).T)
    val, vec = np.linalg.eigh(cov)
    order = np.argsort(val)[::-1]
    val, vec = val[order], vec[:, order]
    m = int(np.searchsorted(np.cumsum(val) / val.sum(), keep) + 1)
    m = min(m, len(val) - 2)  # leave room to see an outlier
    noise = float(np.sqrt(val[m:].mean()))
    return {
        "points": MOUTH,
        "mean": mean.round(6).tolist(),
        "modes": vec[:, :m].T.round(6).tolist(),
        "variances": val[:m].round(8).tolist(),
        "noise": round(noise, 6),
        "trained_on": [os.path.basename(os.path.normpath(s)) for s in seqs],
        "frames": int(len(x)),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("seqs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--keep", type=float, default=0.95)
    ap.add_argument("--per-clip", type=int, default=150)
    args = ap.parse_args()
    seqs = [s for s in args.seqs if os.path.isdir(os.path.join(s, "frames"))]
    model = train(seqs, args.keep, args.per_clip)
    with open(args.out, "w") as f:
        json.dump(model, f, indent=1)
    print(f"{args.out}: {len(model['modes'])} modes from {model['frames']} frames of {len(seqs)} clips, "
          f"noise {model['noise']:.4f} IOD")


if __name__ == "__main__":
    sys.exit(main())
