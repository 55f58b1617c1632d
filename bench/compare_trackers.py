#!/usr/bin/env python3
"""Compare FCP trackers on every shared sequence, in one table.

Rows per sequence: `salam track --method default` (a file, tracked whole:
zero-phase smoothed), the same `--live` (frame by frame, as `salam send`
tracks), `salam track --method paper`,
OpenCV pyramidal Lucas-Kanade (cv2.calcOpticalFlowPyrLK, winSize 21,
maxLevel 3, frame to frame from the same fcp_init.json on the same frames),
and the static baseline (points never move). Columns: mean NME, final-frame
NME, failure % (frames with any tracked point > 10 % IOD), and end-to-end
frames/s for salam (incl. JPEG decode).

NME (same definition as train::eval): distance to the reference FCP / that
frame's reference inter-ocular distance (points 9 and 27), %, averaged over
the 13 tracked points and frames 2..N. Reference: fcp_gt.json (synth) or
landmarks_ref.json through fcp_schema.json (real).

Needs: pip install opencv-python-headless numpy; a release build of salam
(`cargo build --release -p salam`, done here unless --no-build).

    python3 bench/compare_trackers.py [--data ../shared/data] [--only NAME]
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCHEMA = os.path.join(ROOT, "crates", "fap", "fcp_schema.json")
TRACKED = None  # 0-based indices, from the schema


def load_schema():
    global TRACKED
    with open(SCHEMA) as f:
        s = json.load(f)
    pts = sorted(s["points"], key=lambda p: p["id"])
    TRACKED = [p["id"] - 1 for p in pts if p["tracked"]]
    regions = [p["region"] for p in pts]
    return [p["ibug68"] for p in pts], regions


def fcp_map(m):
    return np.array([m[str(i + 1)] for i in range(29)], dtype=np.float64)


def load_reference(seq, ibug):
    gt = os.path.join(seq, "fcp_gt.json")
    if os.path.exists(gt):
        with open(gt) as f:
            return [fcp_map(m) for m in json.load(f)["frames"]]
    with open(os.path.join(seq, "landmarks_ref.json")) as f:
        frames = json.load(f)["frames"]
    out = []
    for lm in frames:
        if lm is None:
            out.append(None)
            continue
        lm = np.asarray(lm, dtype=np.float64)
        out.append(np.array([lm[idx].mean(axis=0) for idx in ibug]))
    return out


def load_unscored(seq):
    """0-based indices of the points meta.json marks reference_unreliable."""
    meta = os.path.join(seq, "meta.json")
    if not os.path.exists(meta):
        return set()
    with open(meta) as f:
        pts = json.load(f).get("reference_unreliable", {}).get("points", [])
    return {int(i) - 1 for i in pts}


def score(tracks, ref, regions=None, unscored=()):
    errs, last, fails = [], None, 0
    per_region = {}
    pts = [i for i in TRACKED if i not in unscored]
    for t, r in list(zip(tracks, ref))[1:]:
        if r is None:
            continue
        d = np.hypot(*(r[8] - r[26]))
        e = 100.0 * np.hypot(*(t[pts] - r[pts]).T) / d
        errs.append(e.mean())
        last = e.mean()
        fails += int((e > 10.0).any())
        if regions:
            for k, i in enumerate(pts):
                per_region.setdefault(regions[i], []).append(e[k])
    n = max(len(errs), 1)
    out = {"mean": float(np.mean(errs)), "final": float(last), "fail": 100.0 * fails / n}
    if regions:
        out["regions"] = {k: float(np.mean(v)) for k, v in per_region.items()}
    return out


def frame_paths(seq):
    d = os.path.join(seq, "frames")
    return [os.path.join(d, f) for f in sorted(os.listdir(d)) if f.lower().endswith((".png", ".jpg", ".jpeg"))]


def load_init(seq):
    with open(os.path.join(seq, "fcp_init.json")) as f:
        return fcp_map(json.load(f)["points"])


def track_lk(seq, init):
    """OpenCV LK, frame to frame, all 29 points (scored on the tracked 13)."""
    paths = frame_paths(seq)
    prev = cv2.imread(paths[0], cv2.IMREAD_GRAYSCALE)
    pts = init.astype(np.float32).reshape(-1, 1, 2)
    out = [init.copy()]
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    for p in paths[1:]:
        cur = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts, None, winSize=(21, 21), maxLevel=3, criteria=crit)
        # A lost point stays where it was rather than jumping to garbage.
        ok = st.reshape(-1) == 1
        pts[ok] = nxt[ok]
        out.append(pts.reshape(-1, 2).astype(np.float64).copy())
        prev = cur
    return out


def track_salam(bin_path, seq, method, params=None, extra=()):
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as tf:
        out = tf.name
    live = method == "live"
    cmd = [bin_path, "track", seq, "--method", "default" if live else method, "--out", out, "--no-score"]
    if live or method == "paper":
        cmd += ["--live"]
    if params:
        cmd += ["--params", params]
    cmd += list(extra)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, check=True, stderr=subprocess.PIPE, text=True)
    secs = time.perf_counter() - t0
    with open(out) as f:
        frames = [fcp_map(m) for m in json.load(f)["frames"]]
    os.unlink(out)
    # salam reports its own rate (decode + track, without process start-up).
    m = re.search(r"\(([0-9.]+) frames/s incl\. decode\)", res.stderr)
    return frames, float(m.group(1)) if m else len(frames) / secs


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "salam"))
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--only", help="comma-separated sequence names")
    ap.add_argument("--methods", default="default,live,paper,lk,static")
    ap.add_argument("--params", help="JSON tuning passed to --method default")
    ap.add_argument("--regions", action="store_true", help="also print per-region NME")
    ap.add_argument("--json", help="write all numbers here")
    ap.add_argument("--markdown", help="write one per-region table per method here (implies --regions)")
    args = ap.parse_args()
    args.regions = args.regions or bool(args.markdown)
    ibug, regions = load_schema()
    if not args.no_build:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "salam"], cwd=ROOT, check=True)
    seqs = []
    for kind in ("synth", "real"):
        d = os.path.join(args.data, kind)
        if not os.path.isdir(d):
            continue
        for name in sorted(os.listdir(d)):
            if os.path.isdir(os.path.join(d, name, "frames")):
                seqs.append((kind, name, os.path.join(d, name)))
    if args.only:
        keep = set(args.only.split(","))
        seqs = [s for s in seqs if s[1] in keep]
    methods = args.methods.split(",")
    print(f"{'sequence':34} {'method':8} {'mean NME %':>10} {'final %':>8} {'fail %':>7} {'fps':>7}")
    results = {}
    for kind, name, seq in seqs:
        ref = load_reference(seq, ibug)
        unscored = load_unscored(seq)
        init = load_init(seq)
        for m in methods:
            fps = None
            if m in ("default", "live", "paper"):
                frames, fps = track_salam(args.bin, seq, m, args.params if m in ("default", "live") else None)
            elif m == "lk":
                frames = track_lk(seq, init)
            else:
                frames = [init] * len(ref)
            s = score(frames, ref, regions if args.regions else None, unscored)
            s["fps"] = fps
            results.setdefault(name, {})[m] = s
            fps_s = f"{fps:7.0f}" if fps else "      -"
            line = f"{name:34} {m:8} {s['mean']:10.2f} {s['final']:8.2f} {s['fail']:7.1f} {fps_s}"
            if args.regions:
                line += "  " + " ".join(f"{k}={v:.2f}" for k, v in sorted(s["regions"].items()))
            print(line, flush=True)
    # Summary: is the default below the best baseline everywhere?
    if "default" in methods:
        print()
        for kind in ("synth", "real"):
            names = [n for k, n, _ in seqs if k == kind]
            if not names:
                continue
            for m in methods:
                v = np.mean([results[n][m]["mean"] for n in names])
                print(f"average over {kind:5} {m:8} {v:6.2f} %")
        worse = [
            n for n in results
            if any(results[n][m]["mean"] <= results[n]["default"]["mean"] for m in methods if m not in ("default", "live"))
        ]
        print("default beats every baseline on every sequence" if not worse else f"default NOT best on: {worse}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(markdown(results, seqs, methods))
    return 0


def markdown(results, seqs, methods):
    """One table per method: all-points and per-region mean NME, final, failures."""
    names = {"default": "salam (file)", "live": "salam --live", "paper": "--method paper",
             "lk": "OpenCV LK", "static": "static"}
    out = []
    for m in methods:
        out.append(f"**{names.get(m, m)}**\n")
        out.append("| clip | all | mouth | eyes | brows | nose | final | frames > 10 % |")
        out.append("|---|---|---|---|---|---|---|---|")
        for kind, name, seq in seqs:
            s = results[name][m]
            r = s.get("regions", {})
            reg = " | ".join(f"{r[k]:.2f}" if k in r else "–" for k in ("mouth", "eye", "brow", "nose"))
            tag = " (real)" if kind == "real" else ""
            out.append(f"| {name}{tag} | {s['mean']:.2f} | {reg} | {s['final']:.2f} | {s['fail']:.1f} |")
        out.append("")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.exit(main())
