#!/usr/bin/env bash
# Issue 6: a `part` phantom larger than this machine's RAM (default 3200×3200×1300 u16 ≈
# 26.6 GB), generated slab by slab, then `ctmesh extract` on it with --memory-limit 4G and a
# work folder. Reports wall time, voxel rate, peak anonymous memory and peak RSS, and — in
# the same run — the rate on the 1024×1024×240 part for the ratio. Not part of CI; needs
# about 2× the volume in free disk space.
#
#   scripts/bigger-than-ram.sh                 # 3200,3200,1300
#   SIZE=2048,2048,1024 LIMIT=2G scripts/bigger-than-ram.sh
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${SIZE:-3200,3200,1300}
LIMIT=${LIMIT:-4G}
THREADS=${THREADS:-2}
WORK=${WORK:-${TMPDIR:-/tmp}/ctmesh-big}
mkdir -p "$WORK"
cargo build --release -q
BIN=$PWD/target/release/ctmesh
echo "== bigger than RAM: part $SIZE, --memory-limit $LIMIT, $THREADS threads; RAM $(free -g | awk '/Mem:/{print $2}') GB"

run() { # name, command… → wall s, peak RSS, peak anon (from --progress json)
  local name=$1; shift
  /usr/bin/time -f "%e %M" -o "$WORK/$name.time" "$@" --progress json 2> "$WORK/$name.log" || {
    echo "$name failed:"; tail -3 "$WORK/$name.log"; exit 1; }
}
report() { # name, voxels
  python3 - "$WORK" "$1" "$2" <<'PY'
import json, sys
work, name, vox = sys.argv[1], sys.argv[2], int(sys.argv[3])
wall, rss = open(f"{work}/{name}.time").read().split()[-2:]
anon = 0
for line in open(f"{work}/{name}.log"):
    try: anon = max(anon, json.loads(line).get("rss_anon_bytes", 0))
    except ValueError: pass
wall = float(wall)
print(f"{name:10s} {vox/1e9:6.2f} GVoxel  wall {wall:8.1f} s  {vox/wall/1e6:6.2f} MVoxel/s  "
      f"peak anon {anon/2**30:6.2f} GB  peak RSS {int(rss)/2**20:6.2f} GB")
open(f"{work}/{name}.rate", "w").write(str(vox / wall))
PY
}
vox() { python3 -c "import math;print(math.prod(int(v) for v in '$1'.split(',')))"; }

# The reference rate on the 1024×1024×240 part, same machine, same run.
run small_phantom "$BIN" phantom part --size 1024,1024,240 -o "$WORK/small.nrrd" --threads "$THREADS"
FLAGS=$(python3 -c "import json;print(json.load(open('$WORK/small.truth.json'))['flags'])")
run small "$BIN" extract "$WORK/small.nrrd" $FLAGS -o "$WORK/small.ply" --threads "$THREADS" --memory-limit "$LIMIT"
report small "$(vox 1024,1024,240)"

# The big one.
[ -f "$WORK/big.nrrd" ] || run big_phantom "$BIN" phantom part --size "$SIZE" -o "$WORK/big.nrrd" --threads "$THREADS"
[ -f "$WORK/big_phantom.time" ] && report big_phantom "$(vox "$SIZE")"
rm -rf "$WORK/job"
run big "$BIN" extract "$WORK/big.nrrd" $FLAGS -o "$WORK/big.ply" --threads "$THREADS" \
  --memory-limit "$LIMIT" --work-dir "$WORK/job"
report big "$(vox "$SIZE")"
python3 -c "print(f'voxel rate big / 1024x1024x240: {float(open(\"$WORK/big.rate\").read()) / float(open(\"$WORK/small.rate\").read()):.2f}')"
grep -h '"message"' "$WORK/big.log" | sed 's/.*"message":"\([^"]*\)".*/  \1/'
ls -la "$WORK/big.nrrd" "$WORK/big.ply"
