#!/usr/bin/env python3
"""Offline evidence for the wide looks (`sender::wide`, `sender::jaw`).

Two measurements on every real clip under DATA/real, from its reference
landmarks alone (no tracker involved):

1. The lower lip found anywhere in the opening's range: frame 1's patch at
   the reference lower lip (FCP 2, ibug 57) of width W x height H (fractions
   of the inter-ocular distance), its ZNCC argmax over the rows from 0.05 to
   0.9 IOD below the reference upper lip (±0.08 IOD across). Printed: the
   share of frames where that argmax is within 0.04 IOD of the reference, per
   size. The paper's 11x11 is about 0.08 x 0.08 here.
2. The chin (FCP 16, ibug 8) tracked frame to frame by the same kind of
   look (argmax within ±0.15 IOD down/up, ±0.05 across of the last place):
   its mean |dy| from the reference, and the ratio of its step to the
   reference lower lip's on the frames where the lip moves more than 0.05
   IOD (how far the lip moves when the jaw does).

    python3 bench/wide_lip.py [--data ../shared/data] [--clips lp_d10,st_aoc]

Sizes looked at on tuning half A of bench/tuning_split.py (st_aoc, lp_d13,
lp_d18, lp_d3): 0.3 x 0.12 had the highest mean hit rate there (90 %,
against 64 % for 0.08 x 0.08); on half B (lp_d10, lp_d14, lp_d9) the best
were 0.3 x 0.08 (84 %) and 0.4 x 0.12 (83 %), 0.3 x 0.12 82 %. The
tracker's width (Params::lower_wide 0.22, height 0.4 of it) was then chosen
by the split itself; the chin keeps 0.3 x 0.12 (sender::jaw::JAW_LOOK).
"""

import argparse
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_trackers as ct  # noqa: E402

SIZES = [(0.08, 0.08), (0.15, 0.12), (0.22, 0.12), (0.3, 0.08), (0.3, 0.12), (0.4, 0.12)]


def cut(img, x, y, w, h):
    x, y = int(round(x)), int(round(y))
    return img[y - h // 2 : y + h // 2 + 1, x - w // 2 : x + w // 2 + 1]


def lip_hits(imgs, ref, d, wf, hf):
    w, h = 2 * int(wf * d / 2) + 1, 2 * int(hf * d / 2) + 1
    t = cut(imgs[0], *ref[0][1], w, h)
    ok = n = 0
    for f in range(1, len(imgs)):
        r = ref[f]
        if r is None:
            continue
        cx = int(round(r[1][0]))
        ya, yb = int(r[0][1] + 0.05 * d), int(r[0][1] + 0.9 * d)
        xa, xb = cx - int(0.08 * d), cx + int(0.08 * d)
        s = imgs[f][ya - h // 2 : yb + h // 2 + 1, xa - w // 2 : xb + w // 2 + 1]
        if s.shape[0] < h or s.shape[1] < w:
            continue
        iy, _ = np.unravel_index(np.argmax(cv2.matchTemplate(s, t, cv2.TM_CCOEFF_NORMED)), (s.shape[0] - h + 1, s.shape[1] - w + 1))
        ok += abs(ya + iy - r[1][1]) < 0.04 * d
        n += 1
    return 100.0 * ok / max(n, 1)


def chin_track(imgs, ref, d, wf=0.3, hf=0.12):
    w, h = 2 * int(wf * d / 2) + 1, 2 * int(hf * d / 2) + 1
    # A chin near the frame's edge: the border repeated, as the tracker's
    # clamped sampling does.
    pad = int(0.5 * d)
    imgs = [cv2.copyMakeBorder(i, pad, pad, pad, pad, cv2.BORDER_REPLICATE) for i in imgs]
    cx, cy = (int(round(v)) + pad for v in ref[0][15])
    t = cut(imgs[0], cx, cy, w, h)
    err, steps, lip = [], [], []
    ry, rx = int(0.15 * d), int(0.05 * d)
    for f in range(1, len(imgs)):
        s = imgs[f][cy - ry - h // 2 : cy + ry + h // 2 + 1, cx - rx - w // 2 : cx + rx + w // 2 + 1]
        if s.shape[0] < h + 2 * ry or s.shape[1] < w + 2 * rx:
            break
        r = cv2.matchTemplate(s, t, cv2.TM_CCOEFF_NORMED)
        iy, ix = np.unravel_index(np.argmax(r), r.shape)
        ny, nx = cy - ry + iy, cx - rx + ix
        if ref[f] is not None and ref[f - 1] is not None:
            err.append(abs(ny - pad - ref[f][15][1]) / d * 100)
            steps.append(ny - cy)
            lip.append(ref[f][1][1] - ref[f - 1][1][1])
        cx, cy = nx, ny
    steps, lip = np.array(steps), np.array(lip)
    big = np.abs(lip) > 0.05 * d
    ratio = float(np.median(steps[big] / lip[big])) if big.any() else float("nan")
    return float(np.mean(err)), ratio, int(big.sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ct.ROOT, "..", "shared", "data"))
    ap.add_argument("--clips", help="comma-separated real clip names (default: every one)")
    a = ap.parse_args()
    ibug, _ = ct.load_schema()
    real = os.path.join(a.data, "real")
    names = a.clips.split(",") if a.clips else sorted(os.listdir(real))
    print("| clip | " + " | ".join(f"lip {w}x{h}" for w, h in SIZES) + " | chin mean abs dy % IOD | chin/lip step |")
    print("|---" * (len(SIZES) + 3) + "|")
    for name in names:
        seq = os.path.join(real, name)
        ref = ct.load_reference(seq, ibug)
        if not ref or ref[0] is None:
            continue
        imgs = [cv2.imread(p, cv2.IMREAD_GRAYSCALE).astype(np.float32) for p in ct.frame_paths(seq)]
        d = float(np.hypot(*(ref[0][8] - ref[0][26])))
        hits = [lip_hits(imgs, ref, d, w, h) for w, h in SIZES]
        e, ratio, n = chin_track(imgs, ref, d)
        print(f"| {name} | " + " | ".join(f"{x:.0f} %" for x in hits) + f" | {e:.1f} | {ratio:.2f} ({n} steps) |", flush=True)


if __name__ == "__main__":
    main()
