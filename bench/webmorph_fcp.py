#!/usr/bin/env python3
"""Map the London Set's hand-placed webmorph189 template onto the 29 FCPs.

The template is not in the FCP layout: no single template point sits where
dlib's points (through fcp_schema.json) put an FCP. Each FCP is therefore
predicted from its K nearest template points as an affine combination
(weights summing to one, so the map follows the face's position, size and
turn) plus an offset in the face's own frame (IOD units, x along the eye
line), fitted by least squares on the neutral photos, which carry both the
template and dlib's points. Reported by 5-fold cross-validation over people:
the distance from each face's dlib FCPs to the mapping fitted without that
face, beside the nearest single template point, per FCP and per region
(% IOD, IOD = dlib FCPs 9-27). `hand_fcps()` gives every neutral face's
hand-derived FCPs from the mapping fitted without it, for bench/start_cv.py.

    python3 bench/webmorph_fcp.py [--data ../shared/data] [--k 4]
"""
import argparse
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
FOLDS = 5


def schema(data):
    return json.load(open(os.path.join(data, "fcp_schema.json")))["points"]


def fcps_from_ibug(lm, sch):
    lm = np.asarray(lm, float)
    return np.array([lm[p["ibug68"]].mean(axis=0) for p in sch])


def load_neutral(data):
    """[(person id, template 189x2, dlib FCPs 29x2)] for every neutral photo with both."""
    d = os.path.join(data, "faces", "london")
    sch = schema(data)
    out = []
    for f in sorted(os.listdir(d)):
        if not f.endswith("_neutral.json"):
            continue
        j = json.load(open(os.path.join(d, f)))
        if "webmorph189" not in j or "dlib68" not in j:
            continue
        out.append((f[:3], np.asarray(j["webmorph189"], float), fcps_from_ibug(j["dlib68"], sch)))
    return out


def frame_of(fcp):
    """Origin, unit x (eye line) and unit y of a face, scaled by its IOD."""
    a, b = fcp[8], fcp[26]  # FCP 9 (right outer eye corner), 27 (left)
    ex = b - a
    ey = np.array([-ex[1], ex[0]])
    return (a + b) / 2, ex, ey


def template_frame(t, near_eyes):
    """The face frame from the template's own eye corners (no dlib at run time)."""
    a, b = t[near_eyes[0]], t[near_eyes[1]]
    ex = b - a
    return (a + b) / 2, ex, np.array([-ex[1], ex[0]])


def normalised(faces):
    """Every face's template and FCPs in its dlib face frame (IOD = 1)."""
    out = []
    for _, t, g in faces:
        o, ex, ey = frame_of(g)
        m = np.stack([ex, ey]) / (ex @ ex)
        out.append(((t - o) @ m.T, (g - o) @ m.T))
    return out


def fit(train, k):
    """Per FCP: the K template points nearest it (median over train) and their weights + offset."""
    nt = normalised(train)
    T = np.stack([t for t, _ in nt])  # faces x 189 x 2
    G = np.stack([g for _, g in nt])  # faces x 29 x 2
    # The eye corners of the template, to put the offset in a frame the template itself defines.
    eyes = [int(np.argmin(np.median(np.linalg.norm(T - G[:, i:i + 1], axis=2), axis=0))) for i in (8, 26)]
    maps = []
    for i in range(G.shape[1]):
        dist = np.median(np.linalg.norm(T - G[:, i:i + 1], axis=2), axis=0)
        idx = [int(j) for j in np.argsort(dist)[:k]]
        maps.append((idx, solve(train, i, idx, eyes)))
    return eyes, maps


def design(t, idx, eyes):
    """Rows (x, y) of the least-squares system for one face: P - T0 = sum w_j (Tj - T0) + b_x ex + b_y ey."""
    o, ex, ey = template_frame(t, eyes)
    t0 = t[idx[0]]
    cols = [t[j] - t0 for j in idx[1:]] + [ex, ey]
    return np.stack(cols, axis=1), t0  # 2 x (k-1+2)


def solve(train, i, idx, eyes):
    rows, rhs = [], []
    for _, t, g in train:
        a, t0 = design(t, idx, eyes)
        rows.append(a)
        rhs.append(g[i] - t0)
    a = np.concatenate(rows)
    r = np.concatenate(rhs)
    w, *_ = np.linalg.lstsq(a, r, rcond=None)
    return w


def apply(t, eyes, maps):
    out = []
    for idx, w in maps:
        a, t0 = design(t, idx, eyes)
        out.append(t0 + a @ w)
    return np.array(out)


def folds_of(faces):
    people = sorted({p for p, _, _ in faces})
    return {p: n % FOLDS for n, p in enumerate(people)}


def hand_fcps(data, k=4):
    """{person id: hand-derived 29x2 FCPs from the mapping fitted on the other folds}."""
    faces = load_neutral(data)
    fold = folds_of(faces)
    out = {}
    for f in range(FOLDS):
        train = [x for x in faces if fold[x[0]] != f]
        eyes, maps = fit(train, k)
        for p, t, _ in faces:
            if fold[p] == f:
                out[p] = apply(t, eyes, maps)
    return out


def region_of(data):
    return [p["region"] for p in schema(data)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "data"))
    ap.add_argument("--k", type=int, default=4, help="template points per FCP")
    a = ap.parse_args()
    faces = load_neutral(a.data)
    hand = hand_fcps(a.data, a.k)
    sch = schema(a.data)
    err, near = [], []
    for p, t, g in faces:
        iod = np.linalg.norm(g[8] - g[26])
        err.append(np.linalg.norm(hand[p] - g, axis=1) / iod * 100)
        near.append(np.min(np.linalg.norm(t[None, :, :] - g[:, None, :], axis=2), axis=1) / iod * 100)
    err, near = np.array(err), np.array(near)
    print(f"{len(faces)} neutral faces, {a.k} template points per FCP, {FOLDS}-fold by person")
    print("| FCP | region | nearest template point, median | mapped (held out), median | mean | 90th pct |")
    print("|---|---|---|---|---|---|")
    for i, p in enumerate(sch):
        print(f"| {p['id']} {p['name']} | {p['region']} | {np.median(near[:, i]):.2f} | "
              f"{np.median(err[:, i]):.2f} | {err[:, i].mean():.2f} | {np.percentile(err[:, i], 90):.2f} |")
    print("\n| region | nearest, median | mapped, median | mapped, mean |")
    print("|---|---|---|---|")
    for r in ["mouth", "eye", "brow", "nose", "outline"]:
        ix = [i for i, p in enumerate(sch) if p["region"] == r]
        print(f"| {r} | {np.median(near[:, ix]):.2f} | {np.median(err[:, ix]):.2f} | {err[:, ix].mean():.2f} |")
    print(f"| all 29 | {np.median(near):.2f} | {np.median(err):.2f} | {err.mean():.2f} |")


if __name__ == "__main__":
    main()
