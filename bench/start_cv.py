#!/usr/bin/env python3
"""Score the automatic start's identity-held-out predictions, per region.

Reads DIR/predictions.jsonl from `salam init-eval --folds K --fold-out DIR`
(every clip's frame 1 and 20 random frames, every London photo, each
predicted by the fold model that never saw that person) and prints markdown
tables, % IOD (IOD = the reference's FCPs 9-27; points a clip's meta.json
marks reference_unreliable left out):

- per clip: frame 1 mean / max over the 29 FCPs and per region (the
  schema's regions: mouth, eye, brow, nose, outline), and the 20 random
  frames' mean, against the clip's reference (dlib for real clips, the
  exact ground truth for synthetic ones);
- the London photos per region, against dlib (neutral, smiling) and against
  the hand-placed template mapped to the FCPs (bench/webmorph_fcp.py, the
  mapping fitted without that person), with the share of faces with a
  point over 6 % IOD.

    python3 bench/start_cv.py DIR [--data ../shared/data]
"""
import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import webmorph_fcp  # noqa: E402

REGIONS = ["mouth", "eye", "brow", "nose", "outline"]


def clip_reference(data, kind, name):
    d = os.path.join(data, kind, name)
    sch = webmorph_fcp.schema(data)
    meta = json.load(open(os.path.join(d, "meta.json")))
    skip = set(meta.get("reference_unreliable", {}).get("points", []))
    gt = os.path.join(d, "fcp_gt.json")
    if os.path.exists(gt):
        frames = [np.array([f[str(i)] for i in range(1, 30)]) for f in json.load(open(gt))["frames"]]
    else:
        lm = json.load(open(os.path.join(d, "landmarks_ref.json")))["frames"]
        frames = [None if f is None else webmorph_fcp.fcps_from_ibug(f, sch) for f in lm]
    return frames, skip


def errors(p, r, skip):
    """Per-point error % IOD (NaN for unscored points)."""
    iod = np.linalg.norm(r[8] - r[26])
    e = np.linalg.norm(np.asarray(p) - r, axis=1) / iod * 100
    for i in skip:
        e[i - 1] = np.nan
    return e


def region_means(e, reg):
    return [np.nanmean([e[i] for i in range(29) if reg[i] == r]) if any(
        reg[i] == r and not np.isnan(e[i]) for i in range(29)) else float("nan") for r in REGIONS]


def fmt(x):
    return "–" if x is None or np.isnan(x) else f"{x:.2f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir")
    ap.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "data"))
    a = ap.parse_args()
    reg = webmorph_fcp.region_of(a.data)
    rows = [json.loads(l) for l in open(os.path.join(a.dir, "predictions.jsonl"))]
    clips = {}
    for r in rows:
        if r["kind"] != "london":
            clips.setdefault((r["kind"], r["id"]), []).append(r)
    inner = [i for i in range(29) if reg[i] != "outline"]
    print("| clip | fold | frame 1 mean | frame 1 max | max without outline | " + " | ".join(REGIONS) +
          " | 20 random: mean | max | missed |")
    print("|---|---|---|---|---|" + "---|" * len(REGIONS) + "---|---|---|")
    real_means, real_max, real_inner = [], [], []
    for (kind, name) in sorted(clips, key=lambda c: (c[0] != "real", c[1])):
        ref, skip = clip_reference(a.data, kind, name)
        f1, rnd, missed = None, [], 0
        for r in clips[(kind, name)]:
            g = ref[r["frame"] - 1]
            if g is None:
                continue
            if r["points"] is None:
                missed += 1
                continue
            e = errors(r["points"], g, skip)
            if r["frame"] == 1:
                f1 = e
            else:
                rnd.append(e)
        fold = clips[(kind, name)][0]["fold"] + 1
        rm = np.nanmean([np.nanmean(e) for e in rnd]) if rnd else float("nan")
        rx = max(np.nanmax(e) for e in rnd) if rnd else float("nan")
        if f1 is None:
            print(f"| {name} | {fold} | missed | | | " + " | " * len(REGIONS) + f"{fmt(rm)} | {rx:.1f} | {missed} |")
            continue
        if kind == "real":
            real_means.append(np.nanmean(f1))
            real_max.append(np.nanmax(f1))
            real_inner.append(np.nanmax(f1[inner]))
        tag = " (real)" if kind == "real" else ""
        print(f"| {name}{tag} | {fold} | {fmt(np.nanmean(f1))} | {np.nanmax(f1):.1f} | {np.nanmax(f1[inner]):.1f} | " +
              " | ".join(fmt(x) for x in region_means(f1, reg)) + f" | {fmt(rm)} | {rx:.1f} | {missed} |")
    if real_means:
        print(f"\nreal clips, frame 1: mean {np.mean(real_means):.2f} % IOD, "
              f"worst point {max(real_max):.1f} (without the outline {max(real_inner):.1f}), "
              f"clips with a point over 6 %: {sum(m > 6 for m in real_max)} of {len(real_max)} "
              f"(without the outline {sum(m > 6 for m in real_inner)})")
    # London photos.
    sch = webmorph_fcp.schema(a.data)
    hand = webmorph_fcp.hand_fcps(a.data)
    d = os.path.join(a.data, "faces", "london")
    sets = {"neutral vs dlib": [], "smiling vs dlib": [], "neutral vs hand template": []}
    missed = 0
    for r in rows:
        if r["kind"] != "london":
            continue
        if r["points"] is None:
            missed += 1
            continue
        j = json.load(open(os.path.join(d, r["id"] + ".json")))
        g = webmorph_fcp.fcps_from_ibug(j["dlib68"], sch)
        expr = r["id"][4:]
        sets[f"{expr} vs dlib"].append(errors(r["points"], g, []))
        if expr == "neutral" and r["id"][:3] in hand:
            h = hand[r["id"][:3]]
            # IOD from dlib's eye corners, as everywhere.
            e = np.linalg.norm(np.asarray(r["points"]) - h, axis=1) / np.linalg.norm(g[8] - g[26]) * 100
            sets["neutral vs hand template"].append(e)
    print("\n| London photos | faces | mean | " + " | ".join(REGIONS) +
          " | faces with a point > 6 % | the same without the outline |")
    print("|---|---|---|" + "---|" * len(REGIONS) + "---|---|")
    for k, es in sets.items():
        if not es:
            continue
        es = np.array(es)
        print(f"| {k} | {len(es)} | {np.nanmean(es):.2f} | " +
              " | ".join(fmt(x) for x in region_means(np.nanmean(es, axis=0), reg)) +
              f" | {int((np.nanmax(es, axis=1) > 6).sum())} | {int((np.nanmax(es[:, inner], axis=1) > 6).sum())} |")
    if missed:
        print(f"\n{missed} London photos without exactly one detected face")


if __name__ == "__main__":
    main()
