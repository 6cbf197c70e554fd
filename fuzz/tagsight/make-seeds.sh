#!/usr/bin/env bash
# Regenerates fuzz/tagsight/seeds/ from the repository's own files and from two tiny simulated
# sessions (deterministic: the scene's seed and start time are fixed). Needs a tagsight binary:
# TAGSIGHT=path/to/tagsight (default: target/release/tagsight, `make release`).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin=${TAGSIGHT:-$root/target/release/tagsight}
seeds=$root/fuzz/tagsight/seeds
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
rm -rf "$seeds"
mkdir -p "$seeds"/{avi_index,frames_csv,manifest,config}

# Two simulated conveyor sessions with small frames (the AVIs stay a few KB):
# 5 frames of 160x120 and 2 frames of 32x24, at 5 fps.
sim() { # name width height duration
  local f=$(( $2 * 5 / 4 ))
  "$bin" simulate conveyor --out "$work/$1" --duration "$4" \
    --set camera.width="$2" --set camera.height="$3" --set camera.fps=5 \
    --set camera.intrinsics.fx="$f" --set camera.intrinsics.fy="$f" \
    --set camera.intrinsics.cx=$(( $2 / 2 )) --set camera.intrinsics.cy=$(( $3 / 2 )) >/dev/null
}
sim s160 160 120 1
sim s32 32 24 0.4
# and a second of 30 fps frames (only its frames.csv is kept)
"$bin" simulate conveyor --out "$work/s30" --duration 1 \
  --set camera.width=32 --set camera.height=24 --set camera.intrinsics.fx=40 \
  --set camera.intrinsics.fy=40 --set camera.intrinsics.cx=16 --set camera.intrinsics.cy=12 >/dev/null

cp "$work/s160/video.avi" "$seeds/avi_index/sim-160x120-5-frames.avi"
cp "$work/s32/video.avi" "$seeds/avi_index/sim-32x24-2-frames.avi"
cp "$work/s160/frames.csv" "$seeds/frames_csv/sim-5-frames.csv"
cp "$work/s32/frames.csv" "$seeds/frames_csv/sim-2-frames.csv"
cp "$work/s30/frames.csv" "$seeds/frames_csv/sim-30-frames.csv"
cp "$work/s160/manifest.toml" "$seeds/manifest/sim-format-4.toml"
cp "$root/replay/conveyor-2s-rfid/manifest.toml" "$seeds/manifest/conveyor-2s-rfid.toml"

# The shipped configurations as they are, and each without comments, calibration tables and
# self_calibration_file (what the config target validates through from_toml_str itself).
for c in tagsight demo cart; do
  cp "$root/config/$c.toml" "$seeds/config/$c.toml"
  python3 - "$root/config/$c.toml" > "$seeds/config/$c-no-files.toml" <<'PY'
import re, sys
out, skip = [], False
for line in open(sys.argv[1], encoding="utf-8"):
    s = line.split("#", 1)[0].rstrip()
    if s.startswith("["):
        skip = s == "[tasks.calibration]"
    if skip or not s or s.startswith("self_calibration_file"):
        continue
    out.append(s)
print("\n".join(out))
PY
done
# The reads task alone, with every default written out (`check-config --effective`).
python3 - "$seeds/config/demo-no-files.toml" > "$work/reads.toml" <<'PY'
import sys
text = open(sys.argv[1], encoding="utf-8").read()
print(text.split("[[tasks]]")[0] + '[[tasks]]\nkind = "reads"')
PY
"$bin" check-config --effective "$work/reads.toml" > "$seeds/config/reads-effective.toml"
du -sh "$seeds"
