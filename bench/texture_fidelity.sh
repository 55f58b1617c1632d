#!/usr/bin/env bash
# Face and mouth SSIM of the texture-mode render of a live call (salam
# encode --live --keyframe, then salam render --texture) on every clip of a
# data folder, scored by ../shared/tools/fidelity.py against the real
# frames, with frame 1 held as a still for comparison. One JSON line per
# clip on stdout. Renders go to a temporary folder, deleted clip by clip.
# usage: bench/texture_fidelity.sh [DATA_DIR] (default ../shared/data/real)
# env:   SALAM_BIN (default target/debug/salam), FIDELITY (the scorer)
set -euo pipefail
data=${1:-../shared/data/real}
bin=${SALAM_BIN:-target/debug/salam}
tool=${FIDELITY:-../shared/tools/fidelity.py}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for seq in "$data"/*/; do
  seq=${seq%/}
  name=$(basename "$seq")
  "$bin" encode "$seq" --live --keyframe --json --out "$tmp/$name.salam" > "$tmp/$name.json"
  "$bin" render "$tmp/$name.salam" --texture --out "$tmp/$name" > /dev/null
  printf '{"clip": "%s", "keyframe_bytes": %s, "fidelity": %s}\n' "$name" \
    "$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["keyframe_bytes"])' "$tmp/$name.json")" \
    "$(python3 "$tool" "$seq" "$tmp/$name")"
  rm -rf "$tmp/$name" "$tmp/$name.salam"
done
