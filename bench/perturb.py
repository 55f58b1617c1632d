#!/usr/bin/env python3
"""Copies of every clip, changed in ways that must not matter: re-encoded, mirrored.

The tracker's constants were chosen on these clips, so their figures are
the best the tracker will look. Two copies of each clip estimate how much
of that is luck, with no new footage:

- `NAME_reenc`: every frame decoded and written again as JPEG quality 95
  (mean change 0.15 grey levels). A tracker whose discrete choices (which
  of two near-equal peaks, a threshold crossed or not) flip on that much
  noise can land anywhere between the copies' figures on a new clip.
- `NAME_mirror`: every frame flipped left to right, with the references and
  the frame-1 points flipped and their left/right ids swapped. The same
  motions on a face the constants never saw; and any left/right bias in
  the code (a sign, a side tried first) shows as a difference.
- with `--scale S` also `NAME_sS` (e.g. `_s70`): every frame resized by S
  (area filter), the points with it: a smaller face (a lower-resolution
  camera, a user further back), where any constant in pixels rather than
  face units shows.

The copies keep each clip's layout (frames/, fcp_init.json, the references,
meta.json with `reference_unreliable` ids swapped too), so every bench tool
takes them with `--data OUT`:

    python3 bench/perturb.py /tmp/perturbed [--data ../shared/data]
    python3 bench/compare_trackers.py --no-build --data /tmp/perturbed --methods default,live --markdown /tmp/p.md

Needs: pip install opencv-python-headless numpy.
"""

import argparse
import json
import os
import shutil

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCHEMA = os.path.join(ROOT, "crates", "fap", "fcp_schema.json")

# iBUG-68 index of each point's mirror image (0-based): jaw, brows, nose,
# eyes, outer and inner lips, each reversed about the face's axis.
IBUG_MIRROR = (
    list(range(16, -1, -1))
    + list(range(26, 16, -1))
    + [27, 28, 29, 30]
    + [35, 34, 33, 32, 31]
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55]
    + [64, 63, 62, 61, 60, 67, 66, 65]
)


def fcp_mirror_ids():
    """FCP id -> the id of its mirror image, from the schema's iBUG indices."""
    with open(SCHEMA) as f:
        pts = json.load(f)["points"]
    by_set = {frozenset(p["ibug68"]): p["id"] for p in pts}
    return {p["id"]: by_set[frozenset(IBUG_MIRROR[i] for i in p["ibug68"])] for p in pts}


def mirror_fcp(points, width, swap):
    """An fcp29 {"id": [x, y]} map, flipped about the frame's vertical centre line."""
    return {str(swap[int(k)]): [width - 1 - v[0], v[1]] for k, v in points.items()}


def mirror_ibug(frame, width):
    if frame is None:
        return None
    return [[width - 1 - frame[j][0], frame[j][1]] for j in IBUG_MIRROR]


def scale_pt(v, s):
    """A pixel-centre coordinate under a resize by s."""
    return [(v[0] + 0.5) * s - 0.5, (v[1] + 0.5) * s - 0.5]


def copy_clip(src, dst, mirror, swap, scale=1.0):
    names = sorted(n for n in os.listdir(os.path.join(src, "frames")) if n.lower().endswith((".jpg", ".jpeg", ".png")))
    os.makedirs(os.path.join(dst, "frames"), exist_ok=True)
    width = None
    for n in names:
        img = cv2.imread(os.path.join(src, "frames", n), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise SystemExit(f"perturb: cannot read {os.path.join(src, 'frames', n)}")
        if scale != 1.0:
            img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        width = img.shape[1]
        if mirror:
            img = np.ascontiguousarray(img[:, ::-1])
        # JPEG for both copies: the mirrored one is re-encoded as well, so
        # the two differ from the original by the same coding noise.
        cv2.imwrite(os.path.join(dst, "frames", os.path.splitext(n)[0] + ".jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    for name in os.listdir(src):
        path = os.path.join(src, name)
        if name == "frames" or not os.path.isfile(path):
            continue
        if not name.endswith(".json") or (not mirror and scale == 1.0):
            shutil.copy(path, os.path.join(dst, name))
            continue
        with open(path) as f:
            doc = json.load(f)
        if scale != 1.0:
            doc = scale_doc(doc, scale)
        if mirror:
            doc = mirror_doc(doc, name, width, swap)
        with open(os.path.join(dst, name), "w") as f:
            json.dump(doc, f)


def mirror_doc(doc, name, width, swap):
    """A clip's JSON file for the mirrored copy: points flipped, left/right ids swapped."""
    if name == "meta.json":
        bad = doc.get("reference_unreliable", {}).get("points")
        if bad is not None:
            doc["reference_unreliable"]["points"] = [swap[int(i)] for i in bad]
    elif doc.get("schema") == "fcp29" and "points" in doc:
        doc["points"] = mirror_fcp(doc["points"], width, swap)
    elif doc.get("schema") == "fcp29" and "frames" in doc:
        doc["frames"] = [mirror_fcp(m, width, swap) for m in doc["frames"]]
    elif doc.get("schema") == "ibug68" and "frames" in doc:
        doc["frames"] = [mirror_ibug(m, width) for m in doc["frames"]]
    return doc


def scale_doc(doc, s):
    """A points or references file with every coordinate resized by s."""
    if doc.get("schema") == "fcp29" and "points" in doc:
        doc["points"] = {k: scale_pt(v, s) for k, v in doc["points"].items()}
    elif doc.get("schema") == "fcp29" and "frames" in doc:
        doc["frames"] = [{k: scale_pt(v, s) for k, v in m.items()} for m in doc["frames"]]
    elif doc.get("schema") == "ibug68" and "frames" in doc:
        doc["frames"] = [None if m is None else [scale_pt(v, s) for v in m] for m in doc["frames"]]
    else:
        for key in ("width", "height"):
            if isinstance(doc.get(key), (int, float)):
                doc[key] = round(doc[key] * s)
    return doc


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--scale", type=float, help="also write NAME_sS copies resized by this factor")
    a = ap.parse_args()
    swap = fcp_mirror_ids()
    for kind in ("synth", "real"):
        d = os.path.join(a.data, kind)
        if not os.path.isdir(d):
            continue
        for n in sorted(os.listdir(d)):
            src = os.path.join(d, n)
            if not os.path.isdir(os.path.join(src, "frames")):
                continue
            for suffix, mirror in (("reenc", False), ("mirror", True)):
                copy_clip(src, os.path.join(a.out, kind, f"{n}_{suffix}"), mirror, swap)
            if a.scale:
                tag = f"s{round(a.scale * 100)}"
                copy_clip(src, os.path.join(a.out, kind, f"{n}_{tag}"), False, swap, a.scale)
            print(f"{kind}/{n}: _reenc, _mirror" + (f", _{tag}" if a.scale else ""))


if __name__ == "__main__":
    main()
