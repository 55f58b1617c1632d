#!/usr/bin/env python3
"""Tracking from the automatic start beside tracking from the reference start.

For every clip under DATA/real (and DATA/synth with --synth), `salam track`
runs twice: from the clip's fcp_init.json (the reference's frame 1) and from
INITS/init_<clip>.json (the automatic frame-1 points of `salam init-eval
--folds K --fold-out INITS`, each from the fold model that never saw that
person). Per run, over the 13 tracked points and frames 2..N (points the
clip's meta.json marks reference_unreliable left out, as score.py does),
% IOD of that frame's reference:

- NME: |p_k - g_k| / IOD, as tools/score.py (its mean_nme is printed beside
  as a check);
- motion error: |(p_k - p_1) - (g_k - g_1)| / IOD: how well the points
  move with the face, whatever their frame-1 offset;
- failed frames: any point over 10 % IOD (NME);

each overall and per region (mouth, eyes, brows, nose: score.py's regions).

    python3 bench/start_tracking.py INITS [--bin target/release/salam] [--data ../shared/data] [--synth]
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REGIONS = {"mouth": ["1", "2", "3", "23"], "eyes": ["6", "7", "24", "25"],
           "brows": ["10", "11", "28", "29"], "nose": ["22"]}


def reference(seq, schema):
    gt = os.path.join(seq, "fcp_gt.json")
    if os.path.exists(gt):
        return json.load(open(gt))["frames"]
    out = []
    for f in json.load(open(os.path.join(seq, "landmarks_ref.json")))["frames"]:
        if f is None:
            out.append(None)
            continue
        out.append({str(p["id"]): [sum(f[i][0] for i in p["ibug68"]) / len(p["ibug68"]),
                                   sum(f[i][1] for i in p["ibug68"]) / len(p["ibug68"])] for p in schema})
    return out


def metrics(tracks, ref, ids):
    """(nme, motion, fail fraction, {region: (nme, motion)}) over frames 2..N."""
    g1, t1 = ref[0], tracks[0]
    nme, mot, fails = [], [], 0
    reg = {r: ([], []) for r in REGIONS}
    for k in range(1, min(len(tracks), len(ref))):
        g, t = ref[k], tracks[k]
        if g is None:
            continue
        iod = math.dist(g["9"], g["27"])
        e = {i: math.dist(g[i], t[i]) / iod * 100 for i in ids}
        m = {i: math.hypot((t[i][0] - t1[i][0]) - (g[i][0] - g1[i][0]),
                           (t[i][1] - t1[i][1]) - (g[i][1] - g1[i][1])) / iod * 100 for i in ids}
        nme.append(sum(e.values()) / len(e))
        mot.append(sum(m.values()) / len(m))
        fails += any(x > 10 for x in e.values())
        for r, rids in REGIONS.items():
            rids = [i for i in rids if i in ids]
            if rids:
                reg[r][0].append(sum(e[i] for i in rids) / len(rids))
                reg[r][1].append(sum(m[i] for i in rids) / len(rids))
    mean = lambda v: sum(v) / len(v) if v else float("nan")  # noqa: E731
    return (mean(nme), mean(mot), fails / max(len(nme), 1),
            {r: (mean(a), mean(b)) for r, (a, b) in reg.items() if a})


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inits")
    ap.add_argument("--bin", default=os.path.join(HERE, "..", "target", "release", "salam"))
    ap.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "data"))
    ap.add_argument("--synth", action="store_true", help="also the synthetic clips")
    a = ap.parse_args()
    schema = json.load(open(os.path.join(a.data, "fcp_schema.json")))["points"]
    tracked = [str(p["id"]) for p in schema if p["tracked"]]
    score = os.path.join(a.data, "..", "tools", "score.py")
    kinds = ["real"] + (["synth"] if a.synth else [])
    print("| clip | start | NME | motion error | failed frames | " +
          " | ".join(f"{r} NME / motion" for r in REGIONS) + " | score.py NME |")
    print("|---|---|---|---|---|" + "---|" * len(REGIONS) + "---|")
    gaps = []
    with tempfile.TemporaryDirectory(prefix="salam-start-tracking-") as tmp:
        for kind in kinds:
            d = os.path.join(a.data, kind)
            for name in sorted(os.listdir(d)):
                seq = os.path.join(d, name)
                init = os.path.join(a.inits, f"init_{name}.json")
                if not os.path.isdir(os.path.join(seq, "frames")):
                    continue
                meta = json.load(open(os.path.join(seq, "meta.json")))
                skip = {str(i) for i in meta.get("reference_unreliable", {}).get("points", [])}
                ids = [i for i in tracked if i not in skip]
                ref = reference(seq, schema)
                mots = {}
                for label, extra in [("reference", []), ("automatic", ["--init", init])]:
                    if extra and not os.path.exists(init):
                        print(f"| {name} | automatic | (no {init}) |")
                        continue
                    out = os.path.join(tmp, f"{name}_{label}.json")
                    subprocess.run([a.bin, "track", seq, "--out", out, "--no-score"] + extra, check=True,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    tracks = json.load(open(out))["frames"]
                    nme, mot, fail, reg = metrics(tracks, ref, ids)
                    gt = os.path.join(seq, "fcp_gt.json" if kind == "synth" else "landmarks_ref.json")
                    s = json.loads(subprocess.run([sys.executable, score, out, gt], check=True,
                                                  capture_output=True, text=True).stdout)
                    mots[label] = mot
                    print(f"| {name} | {label} | {nme:.2f} | {mot:.2f} | {100 * fail:.1f} % | " +
                          " | ".join(f"{reg[r][0]:.2f} / {reg[r][1]:.2f}" if r in reg else "–" for r in REGIONS) +
                          f" | {s['mean_nme']:.2f} |")
                if len(mots) == 2:
                    gaps.append((name, mots["automatic"] - mots["reference"]))
    print("\nmotion error, automatic minus reference start (% IOD): " +
          ", ".join(f"{n} {g:+.2f}" for n, g in gaps))
    if gaps:
        print(f"worst {max(g for _, g in gaps):+.2f}; within +0.3 on {sum(g <= 0.3 for _, g in gaps)} of {len(gaps)}")


if __name__ == "__main__":
    main()
