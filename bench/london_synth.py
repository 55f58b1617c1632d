#!/usr/bin/env python3
"""Synthetic sequences from London Set faces no constant was chosen on.

The tracker's constants were chosen on the shared clips, whose synthetic
ones are drawn from five London people (005, 011, 021, 043, 134: the
synthetic bases). This script takes other London people by a fixed rule
set before any result was seen — the neutral photos in id order without
those five, every 19th from the first (001, 026, 064, 101, 126 on the
99-person set) — converts each photo's dlib68 points to synth_face.py's
`_68.json` form, renders one scripted sequence per face (seed 9001 + its
position, 150 frames, IOD 110 px, expressions, speech, blinks and head
motion like the shared clips), tracks it with `salam track` from its
`fcp_init.json` (the exact frame-1 points) and scores it with
`score.py` against the exact ground truth. Everything is written under OUT
(default /tmp/salam-london-synth), never into the repository.

    python3 bench/london_synth.py [--bin target/release/salam] [--out /tmp/salam-london-synth] [--keep]
"""
import argparse
import json
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
BASES = {"005", "011", "021", "043", "134"}
EVERY = 19
SCRIPTS = [
    "smile@10:15/25/15,blink@50,speech@70=salam khubi,surprise@115:10/15/10",
    "anger@10:12/20/12,speech@55=merci,wink_r@90,disgust@105:12/18/12",
    "halfsmile_l@10:15/20/15,browraise_r@50:10/15/10,speech@80=salam,jaw@120:8/10/8",
    "fear@10:12/20/12,speech@50=baba mama,smile@95:15/25/15",
    "sadness@10:15/20/15,pucker@55:10/15/10,speech@85=salam khubi,blink@130",
]


def faces(data):
    d = os.path.join(data, "faces", "london")
    ids = sorted(f[:3] for f in os.listdir(d) if f.endswith("_neutral.json"))
    ids = [i for i in ids if i not in BASES]
    return ids[::EVERY], d


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    shared = os.path.join(HERE, "..", "..", "shared")
    ap.add_argument("--shared", default=os.environ.get("SHARED", shared))
    ap.add_argument("--bin", default=os.path.join(HERE, "..", "target", "release", "salam"))
    ap.add_argument("--out", default="/tmp/salam-london-synth")
    ap.add_argument("--keep", action="store_true", help="keep the generated sequences")
    a = ap.parse_args()
    tool = os.path.join(a.shared, "tools", "synth_face.py")
    score = os.path.join(a.shared, "tools", "score.py")
    if not os.path.isfile(tool) or not os.path.isfile(a.bin):
        sys.exit(f"london_synth: need {tool} and {a.bin}")
    ids, d = faces(os.path.join(a.shared, "data"))
    ids = ids[:len(SCRIPTS)]
    os.makedirs(a.out, exist_ok=True)
    rows = []
    for n, pid in enumerate(ids):
        name = f"london_{pid}_s{9001 + n}"
        seq = os.path.join(a.out, name)
        lm = os.path.join(a.out, f"london_{pid}_68.json")
        j = json.load(open(os.path.join(d, f"{pid}_neutral.json")))
        json.dump({"schema": "ibug68", "points": j["dlib68"], "source": j["dlib68_source"],
                   "licence": "Face Research Lab London Set, CC BY 4.0"}, open(lm, "w"))
        if os.path.exists(seq):
            shutil.rmtree(seq)
        subprocess.run([sys.executable, tool, "--base", os.path.join(d, f"{pid}_neutral.jpg"),
                        "--landmarks", lm, "--out", seq, "--seed", str(9001 + n), "--frames", "150",
                        "--iod", "110", "--events", SCRIPTS[n], "--auto-blink", "10",
                        "--head-trans", "4", "--head-rot", "2", "--head-scale", "0.02"],
                       check=True, stdout=subprocess.DEVNULL)
        tracks = os.path.join(a.out, f"{name}_tracks.json")
        subprocess.run([a.bin, "track", seq, "--out", tracks], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        s = json.loads(subprocess.run([sys.executable, score, tracks, os.path.join(seq, "fcp_gt.json")],
                                      check=True, capture_output=True, text=True).stdout)
        rows.append((name, SCRIPTS[n], s))
        if not a.keep:
            shutil.rmtree(seq)
            os.remove(tracks)
    print("| sequence (face, seed) | script | mean NME % IOD | final | failed frames | mouth | eyes | brows | nose |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, script, s in rows:
        r = s["regions"]
        print(f"| {name} | `{script}` | {s['mean_nme']:.2f} | {s['final_nme']:.2f} | "
              f"{100 * s['fail_frac']:.1f} % | {r['mouth']:.2f} | {r['eyes']:.2f} | {r['brows']:.2f} | {r['nose']:.2f} |")
    tot = sum(s["frames"] for _, _, s in rows)
    mean = sum(s["mean_nme"] * s["frames"] for _, _, s in rows) / tot
    fails = sum(s["fail_frac"] * s["frames"] for _, _, s in rows) / tot
    print(f"| **all {len(rows)}** ({tot} frames) | | **{mean:.2f}** | | **{100 * fails:.1f} %** | | | | |")


if __name__ == "__main__":
    main()
