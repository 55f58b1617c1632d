#!/usr/bin/env bash
# Seven synthetic sequences kept out of ../shared and out of every tuning
# run: a check of the tracker on expressions, faces and head motion it was
# not chosen on (docs/tracking-log.md, "The 3-D head pose on by default"); the
# next two open the mouth wide in frame 1 and smile later, which no shared
# clip does (docs/tracking-log.md, `mask_interior`); the last two smile broadly
# (1.3x synth_face's smile, held for a second), where the corners stretch
# into a look no frame-1 template knows (docs/tracking-log.md, "Tried on 2026-12-21, none kept").
#   bash bench/validation_synth.sh [OUT]          # default OUT=/tmp/salam-val
#   python3 bench/compare_trackers.py --no-build --data OUT --methods default,live --regions
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
shared="${SHARED:-$here/../shared}"
out="${1:-/tmp/salam-val}"
tool="$shared/tools/synth_face.py"
bases="$shared/data/synth/bases"
[ -f "$tool" ] || { echo "validation_synth: $tool not found (set SHARED=...)" >&2; exit 1; }
mkdir -p "$out/synth"
gen() { # name base seed iod events head-trans head-rot head-scale auto-blink
  python3 "$tool" --base "$bases/$2.png" --landmarks "$bases/$2_68.json" --out "$out/synth/$1" \
    --seed "$3" --frames 160 --iod "$4" --events "$5" --head-trans "$6" --head-rot "$7" \
    --head-scale "$8" --auto-blink "$9" > /dev/null
}
gen v_anger_winkl london_021 101 110 'anger@10:15/25/15,wink_l@60,browraise_l@80:10/15/10,disgust@110:12/18/12' 3 1.5 0.01 12 &
gen v_pucker_jaw london_043 102 105 'pucker@10:12/20/12,jaw@55:10/15/10,wink_r@90,fear@110:12/20/12' 4 2 0.02 14 &
gen v_smile_sad london_005 103 115 'smile@10:15/25/15*1.2,sadness@65:15/20/15,surprise@110:12/20/12' 6 3 0.03 10 &
wait
open_start='jaw@1:0/45/15*1.2,smile@75:12/20/12,jaw@110:8/10/8'
gen v_open_011 london_011 201 110 "$open_start" 3 1.5 0.01 10 &
gen v_open_134 london_134 202 105 "$open_start" 3 1.5 0.01 10 &
wait
broad='smile@5:15/30/15*1.3,jaw@60:8/10/8*0.5,smile@100:10/20/10*0.9'
gen v_broad_021 london_021 301 108 "$broad" 3 2 0.02 10 &
gen v_broad_134 london_134 302 116 "$broad" 3 2 0.02 10 &
wait
echo "wrote $out/synth/{v_anger_winkl,v_pucker_jaw,v_smile_sad,v_open_011,v_open_134,v_broad_021,v_broad_134}"
