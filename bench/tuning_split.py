#!/usr/bin/env python3
"""Choose tracker constants on one half of the clips, report them on the other.

The honest-evaluation protocol for `sender::Params`: every clip found under
DATA/synth and DATA/real (any number; a new clip joins a half by itself) is
put in half A or B — within each kind, clips sorted by a hash of their name
(FNV-1a) alternate A, B, A, … so the split is fixed per name and balanced
per kind. For each half in turn, the constants named in --grid are chosen on
that half (coordinate descent from the current defaults, each value scored
as the mean of the real clips' mean NME plus the mean of the synthetic
clips'), then reported on the other half, which had no say. Both tables
are printed (markdown), with the clips used for choosing beside them, so the
gap between "tuned on" and "never seen" is visible.

Scoring is bench/compare_trackers.py's (NME over the 13 tracked points,
frames 2..N, `reference_unreliable` points left out). A key `salam track
--params` does not know is an error, so a misspelt constant stops the run.

With --inits DIR (the automatic frame-1 points of `salam init-eval
--no-tracking --save-inits DIR`, each from the half model that never saw
the clip) every clip is also tracked from its automatic start, and the
objective adds those runs' real and synthetic means: a constant is then
chosen only if it also survives a misplaced start, as a user's call has.

    python3 bench/tuning_split.py --grid '{"depth": [0, 0.5, 1]}' [--data ../shared/data] [--bin target/release/salam]
    python3 bench/tuning_split.py --inits /tmp/inits --grid '{"lower_tol": [0.04, 0.08, 0.15]}'
    python3 bench/tuning_split.py --inits /tmp/inits --copies /tmp/perturbed --grid '{"close_step": [0.25, 0.35, 0.5]}'

With --copies DIR (bench/perturb.py's output) each clip's re-encoded and
mirrored copies (and resized ones, `perturb.py --scale`) are scored with
it, in its half and in its kind's mean: the objective then averages over
three to five looks at each face, so a value that won on one lucky peak
choice of one clip counts for less.
"""

import argparse
import concurrent.futures as cf
import itertools
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_trackers as ct  # noqa: E402


def fnv1a(name):
    h = 0xCBF29CE484222325
    for b in name.encode():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def copy_suffixes(copies, kind, name):
    """The suffixes of `name`'s copies under `copies`: _reenc, _mirror and
    any resized _sNN (bench/perturb.py --scale)."""
    d = os.path.join(copies, kind) if copies else None
    if not d or not os.path.isdir(d):
        return []
    out = []
    for c in sorted(os.listdir(d)):
        rest = c[len(name) :] if c.startswith(name + "_") else ""
        tag = rest[1:]
        if (tag in ("reenc", "mirror") or (tag[:1] == "s" and tag[1:].isdigit())) and os.path.isdir(
            os.path.join(d, c, "frames")
        ):
            out.append(rest)
    return out


def split(data, copies=None):
    halves = {"A": [], "B": []}
    for kind in ("synth", "real"):
        d = os.path.join(data, kind)
        if not os.path.isdir(d):
            continue
        names = [n for n in os.listdir(d) if os.path.isdir(os.path.join(d, n, "frames"))]
        for i, n in enumerate(sorted(names, key=fnv1a)):
            half = halves["AB"[i % 2]]
            half.append((kind, n, os.path.join(d, n)))
            # A clip's changed copies (bench/perturb.py) go where it goes:
            # split apart, they would let a half choose on the other's faces.
            for suffix in copy_suffixes(copies, kind, n):
                half.append((kind, n + suffix, os.path.join(copies, kind, n + suffix)))
    return halves


def run_clip(args, ibug, regions, clip, params, init=None):
    kind, name, seq = clip
    extra = []
    if init:
        extra += ["--init", init]
    frames, _ = ct.track_salam(args.bin, seq, "default", json.dumps(params) if params else None, extra)
    ref = ct.load_reference(seq, ibug)
    s = ct.score(frames, ref, regions, ct.load_unscored(seq))
    # The automatic start is its own group: the objective averages it apart.
    return name, kind + (" auto" if init else ""), s


def auto_init(args, name):
    """DIR/<clip>.json from --inits, or None."""
    if not args.inits:
        return None
    p = os.path.join(args.inits, name + ".json")
    return p if os.path.isfile(p) else None


def evaluate(args, ibug, regions, clips, params, pool):
    futs = [pool.submit(run_clip, args, ibug, regions, c, params) for c in clips]
    starts = [(c, auto_init(args, c[1])) for c in clips]
    futs += [pool.submit(run_clip, args, ibug, regions, c, params, p) for c, p in starts if p]
    return [f.result() for f in futs]


def objective(rows):
    by = {}
    for _, kind, s in rows:
        by.setdefault(kind, []).append(s["mean"])
    return sum(sum(v) / len(v) for v in by.values())


def choose(args, ibug, regions, clips, grid, pool):
    params = {}
    best = objective(evaluate(args, ibug, regions, clips, params, pool))
    log = [f"defaults: {best:.3f}"]
    if args.joint:
        # Every combination: the grid's values can help only together
        # (coordinate descent would reject each alone).
        keys = list(grid)
        for combo in itertools.product(*(grid[k] for k in keys)):
            trial = dict(zip(keys, combo))
            o = objective(evaluate(args, ibug, regions, clips, trial, pool))
            log.append(f"{json.dumps(trial)}: {o:.3f}")
            if o < best - 1e-9:
                best, params = o, trial
        return params, log
    for n in range(args.passes):
        before = dict(params)
        if n:
            log.append(f"pass {n + 1}")
        for key, values in grid.items():
            for v in values:
                if params.get(key) == v:
                    continue
                trial = dict(params, **{key: v})
                o = objective(evaluate(args, ibug, regions, clips, trial, pool))
                log.append(f"{key}={v}: {o:.3f}")
                if o < best - 1e-9:
                    best, params = o, trial
        if params == before:
            break
    return params, log


def table(rows):
    out = ["| clip | mean NME | final | frames > 10 % | mouth | eyes | brows | nose |",
           "|---|---|---|---|---|---|---|---|"]
    for name, kind, s in sorted(rows, key=lambda r: (r[1].split()[0], r[0], r[1])):
        r = s.get("regions", {})
        reg = " | ".join(f"{r[k]:.2f}" if k in r else "–" for k in ("mouth", "eye", "brow", "nose"))
        tag = {"real": " (real)", "synth": "", "real auto": " (real, automatic start)",
               "synth auto": " (automatic start)"}[kind]
        out.append(f"| {name}{tag} | {s['mean']:.2f} | {s['final']:.2f} | {s['fail']:.1f} % | {reg} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ct.ROOT, "..", "shared", "data"))
    ap.add_argument("--bin", default=os.path.join(ct.ROOT, "target", "release", "salam"))
    ap.add_argument("--grid", required=True, help='JSON: {"param": [values, ...], ...}')
    ap.add_argument("--joint", action="store_true",
                    help="search every combination of the grid's values instead of one key at a time")
    ap.add_argument("--passes", type=int, default=1,
                    help="coordinate-descent passes over the grid (stops early when a pass changes nothing)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--inits", help="also track every clip from DIR/<clip>.json (salam init-eval --save-inits DIR) "
                    "and add those runs to the objective")
    ap.add_argument("--copies", help="bench/perturb.py's output: each clip's re-encoded and mirrored copies join "
                    "its half and its kind's mean (scored from fcp_init.json only)")
    args = ap.parse_args()
    grid = json.loads(args.grid)
    ibug, regions = ct.load_schema()
    halves = split(args.data, args.copies)
    with cf.ThreadPoolExecutor(args.jobs) as pool:
        for tune, held in (("A", "B"), ("B", "A")):
            params, log = choose(args, ibug, regions, halves[tune], grid, pool)
            names = ", ".join(n for _, n, _ in halves[tune])
            print(f"## Chosen on half {tune} ({names})\n")
            print("search: " + "; ".join(log))
            print(f"\nchosen: {json.dumps(params) if params else 'the defaults'}\n")
            print(f"### Half {tune} (used for choosing)\n")
            print(table(evaluate(args, ibug, regions, halves[tune], params, pool)) + "\n")
            print(f"### Half {held} (held out)\n")
            print(table(evaluate(args, ibug, regions, halves[held], params, pool)) + "\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
