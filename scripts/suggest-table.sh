#!/usr/bin/env bash
# The materials `ctmesh info` suggests against the truth, as a Markdown table (docs/materials.md):
# every reconstructed scan of tests/data/scans/fixtures.json and the named phantoms
# tests/suggest.rs checks (written with `ctmesh phantom`, seed 7, as the tests write them).
# A row is right (yes) when it has the truth's number of materials and each value lies within
# 3 % of the contrast to its nearest neighbour of the truth's value — the tests' bar.
#
#   scripts/suggest-table.sh                       after only (this tree's release binary)
#   BEFORE=path/to/old/ctmesh scripts/suggest-table.sh   with a "before" column
#
# The "before" binary of docs/materials.md is commit 6871da0's, built apart:
#   git worktree add /tmp/before 6871da0
#   (cd /tmp/before && CARGO_TARGET_DIR=$PWD/target-before cargo build --release --bin ctmesh)
#   BEFORE=$PWD/target-before/release/ctmesh scripts/suggest-table.sh
#   git worktree remove /tmp/before
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q --bin ctmesh
AFTER=$PWD/target/release/ctmesh
BEFORE=${BEFORE:-}
if [ -n "$BEFORE" ] && [ ! -x "$BEFORE" ]; then
    echo "suggest-table.sh: BEFORE=$BEFORE is not an executable" >&2
    exit 2
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

rows=()   # name<TAB>volume<TAB>truth.json
while IFS=$'\t' read -r name file truth; do
    rows+=("$name"$'\t'"tests/data/scans/$file"$'\t'"tests/data/scans/$truth")
done < <(python3 -c '
import json
for f in json.load(open("tests/data/scans/fixtures.json")):
    print(f["name"], f["file"], f["truth"], sep="\t")')

# The phantoms of tests/suggest.rs: name, size, extra flags.
while read -r name size extra; do
    label="$name $size${extra:+ $extra}"
    out="$work/${name}_${size//,/x}${extra:+_noise}.nrrd"
    # shellcheck disable=SC2086
    "$AFTER" phantom "$name" --size "$size" --seed 7 $extra -o "$out" -q
    rows+=("$label"$'\t'"$out"$'\t'"${out%.nrrd}.truth.json")
done <<'EOF'
sphere 40,40,40
plane 32,32,32
three 40,36,34
touching 48,48,48
fig2 48,48,48
part 128,128,40
sphere 40,40,40 --noise 0.05
cupping 48,48,48 --noise 0.02
plates 64,64,64
plates 64,64,64 --noise 0.02
EOF

for r in "${rows[@]}"; do
    IFS=$'\t' read -r name vol truth <<<"$r"
    "$AFTER" info --json "$vol" > "$work/after.json"
    if [ -n "$BEFORE" ]; then
        "$BEFORE" info --json "$vol" > "$work/before.json"
    else
        echo '{}' > "$work/before.json"
    fi
    python3 - "$name" "$truth" "$work/before.json" "$work/after.json" <<'PY'
import json, re, sys
name, truth, before, after = sys.argv[1:]
t = [m["value"] for m in json.load(open(truth))["materials"]]

def fmt(v):
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}"

def column(path):
    j = json.load(open(path))
    if "suggested" not in j:
        return "–", "–"
    got = [m["value"] for m in j["suggested"]]
    text = " · ".join(f"{fmt(m['value'])}±{fmt(m['tol'])}" for m in j["suggested"]) or "none"
    aside = []
    for a in j.get("set_aside", []):
        # A repeated value is named by its histogram bin.
        m = re.search(r"\(in ([^)]*)\)", a["reason"])
        aside.append(m.group(1) if m else fmt(a["value"]))
    if aside:
        text += " (set aside: " + ", ".join(aside) + ")"
    right = len(got) == len(t)
    if right:
        for i, (a, b) in enumerate(zip(t, got)):
            c = min(abs(a - o) for j2, o in enumerate(t) if j2 != i)
            right &= abs(a - b) <= 0.03 * c
    return text, "yes" if right else "**no**"

bt, bok = column(before)
at, aok = column(after)
print(f"| `{name}` | {' · '.join(fmt(v) for v in t)} | {bt} | {bok} | {at} | {aok} |")
PY
done > "$work/table"
echo "| volume | truth | before: suggested | right | after: suggested | right |"
echo "|---|---|---|---|---|---|"
cat "$work/table"
