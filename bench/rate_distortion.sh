#!/usr/bin/env bash
# Rate–distortion of the FAP codec on the shared clips: for every clip of
# ../shared/data/{synth,real} and every qscale, `salam encode --json` (which
# decodes its own output and measures the coding error against its input).
# Inputs: synth fcp_gt.json (exact), real landmarks_ref.json (dlib, via the
# fcp29 schema). With SALAM_TRACK=1 each clip is also tracked by `salam track`
# and the tracker's output encoded (rows with in=trk: what `salam eval` codes).
# SALAM_LIVE=1 codes (and tracks) as a live call does (`--live`: frame by
# frame, no look-ahead) instead of as a file.
# Usage: bench/rate_distortion.sh [QSCALES...]  (default 16 24 32 40 48; 32 is the default)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
data="${SALAM_DATA:-$root/../shared/data}"
salam="${SALAM_BIN:-$root/target/debug/salam}"
[ -x "$salam" ] || cargo build -q -p salam --manifest-path "$root/Cargo.toml"
qs=("$@"); [ ${#qs[@]} -gt 0 ] || qs=(16 24 32 40 48)
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
live=(); [ "${SALAM_LIVE:-0}" = 1 ] && live=(--live)
printf '%-32s %3s %5s %9s %9s %9s %9s %8s %8s %8s %8s\n' clip in q pay_kbps file_kbps wire1_kbps wire5_kbps trk_mean trk_max all_mean all_max
for dir in "$data"/synth/* "$data"/real/*; do
  name="$(basename "$dir")"
  if [ -f "$dir/fcp_gt.json" ]; then in="$dir/fcp_gt.json"; elif [ -f "$dir/landmarks_ref.json" ]; then in="$dir/landmarks_ref.json"; else continue; fi
  inputs=("ref:$in")
  if [ "${SALAM_TRACK:-0}" = 1 ] && [ -d "$dir/frames" ]; then
    "$salam" track "$dir" --out "$tmp/$name.tracks.json" --no-score "${live[@]}" >/dev/null 2>&1
    inputs+=("trk:$tmp/$name.tracks.json")
  fi
  for input in "${inputs[@]}"; do
  kind="${input%%:*}"; in="${input#*:}"
  for q in "${qs[@]}"; do
    "$salam" encode "$in" --out "$tmp/x.salam" --qscale "$q" --json "${live[@]}" > "$tmp/r.json"
    python3 - "$name" "$q" "$tmp/r.json" "$kind" <<'PY'
import json, sys
r = json.load(open(sys.argv[3]))
w1 = [w for w in r["wire"] if w["frames_per_packet"] == 1][0]["wire_kbps"]
w5 = [w for w in r["wire"] if w["frames_per_packet"] == 5][0]["wire_kbps"]
print(f'{sys.argv[1]:<32} {sys.argv[4]:>3} {sys.argv[2]:>5} {r["payload_kbps"]:9.3f} {r["file_kbps"]:9.3f} {w1:9.3f} {w5:9.3f} '
      f'{r["error_tracked_mean_pct_iod"]:8.3f} {r["error_tracked_max_pct_iod"]:8.3f} '
      f'{r["error_all_mean_pct_iod"]:8.3f} {r["error_all_max_pct_iod"]:8.3f}')
PY
  done
  done
done
