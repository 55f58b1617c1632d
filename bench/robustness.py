#!/usr/bin/env python3
"""Copies of each real clip that must not change the tracker's figures, and how much they do.

Seven copies per clip: `grey` (OpenCV's BT.601 luma, as PNG), `reenc`
(colour JPEG q95 again), `mirror` (flipped, references and ids swapped as
`perturb.py` does), `bright`/`dark` (every channel x1.1 / x0.9, clipped),
`contrast`/`flat` (about the frame's mean x1.1 / x0.9). ZNCC is blind to
gain and offset, so only clipping, re-quantisation and the tracker's own
discrete choices can move a figure. Prints, per clip and copy, the change
of the mean NME, the largest change of a region's NME, and the copy's
failed frames (%); the issue's bar is 0.1 % NME on every figure.

    cargo build --release -p salam
    python3 bench/robustness.py /tmp/rob [--data ../shared/data] [--bin target/release/salam]

Needs: pip install opencv-python-headless numpy.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import perturb  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GAINS = {"bright": 1.1, "dark": 0.9, "contrast": 1.1, "flat": 0.9}
KINDS = ["grey", "reenc", "mirror", "bright", "dark", "contrast", "flat"]


def copy(src, dst, kind, swap):
    os.makedirs(os.path.join(dst, "frames"), exist_ok=True)
    width = None
    for f in sorted(os.listdir(os.path.join(src, "frames"))):
        path = os.path.join(src, "frames", f)
        stem = os.path.splitext(f)[0]
        if kind == "grey":
            cv2.imwrite(os.path.join(dst, "frames", stem + ".png"), cv2.imread(path, cv2.IMREAD_GRAYSCALE))
            continue
        img = cv2.imread(path, cv2.IMREAD_COLOR).astype(np.float32)
        width = img.shape[1]
        if kind == "mirror":
            img = img[:, ::-1]
        elif kind in ("bright", "dark"):
            img = img * GAINS[kind]
        elif kind in ("contrast", "flat"):
            img = (img - img.mean()) * GAINS[kind] + img.mean()
        img = np.ascontiguousarray(np.clip(img, 0, 255).round().astype(np.uint8))
        cv2.imwrite(os.path.join(dst, "frames", stem + ".jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    for name in os.listdir(src):
        p = os.path.join(src, name)
        if name == "frames" or not os.path.isfile(p) or not name.endswith(".json"):
            continue
        if kind != "mirror":
            shutil.copy(p, os.path.join(dst, name))
            continue
        with open(p) as fh:
            doc = perturb.mirror_doc(json.load(fh), name, width, swap)
        with open(os.path.join(dst, name), "w") as fh:
            json.dump(doc, fh)


def score(binary, seq, out):
    subprocess.run([binary, "track", seq, "--out", out, "--no-score"], check=True, capture_output=True)
    tool = os.path.join(ROOT, "..", "shared", "tools", "score.py")
    r = subprocess.run([sys.executable, tool, out, os.path.join(seq, "landmarks_ref.json")],
                       check=True, capture_output=True, text=True)
    return json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "salam"))
    a = ap.parse_args()
    swap = perturb.fcp_mirror_ids()
    real = os.path.join(a.data, "real")
    print("| clip | mean NME | " + " | ".join(KINDS) + " |")
    print("|---|---|" + "---|" * len(KINDS))
    worst = 0.0
    for n in sorted(os.listdir(real)):
        src = os.path.join(real, n)
        if not os.path.isdir(os.path.join(src, "frames")):
            continue
        base = score(a.bin, src, os.path.join(a.out, n + ".json"))
        cells = []
        for k in KINDS:
            dst = os.path.join(a.out, f"{n}_{k}")
            copy(src, dst, k, swap)
            s = score(a.bin, dst, dst + ".json")
            dm = s["mean_nme"] - base["mean_nme"]
            dr = max(abs(s["regions"][r] - base["regions"][r]) for r in s["regions"])
            worst = max(worst, abs(dm), dr)
            cells.append(f"{dm:+.2f} / {dr:.2f} / {100 * s['fail_frac']:.0f}")
        print(f"| {n} | {base['mean_nme']:.2f} (fail {100 * base['fail_frac']:.0f}) | " + " | ".join(cells) + " |",
              flush=True)
    print(f"\nlargest change of any figure: {worst:.2f} % NME")


if __name__ == "__main__":
    main()
