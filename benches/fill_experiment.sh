#!/bin/bash
# The `plan --fill` experiment (README, Measured): v1 from the default campaign (or, with
# `grid`, the same campaign on the grid generator at 0.35 m), a 20-trial follow-up planned and
# collected with --fill v1 and the same follow-up without it, both built as v2 with v1 as
# parent, the random forest's multi-array direction on each, `train compare` between them, and
# the table of cells and floors.
#
#   bash benches/fill_experiment.sh [stratified|grid] [WORKDIR]    (SCENSORY=path/to/binary)
set -euo pipefail
MODE=${1:-stratified}
W=$(realpath -m "${2:-fill-experiment-$MODE}")
B=${SCENSORY:-target/release/scensory}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
RIG="$ROOT/examples/rig.toml"
rm -rf "$W"; mkdir -p "$W"
step() { echo "== $(date +%T) $*" >&2; }
case $MODE in
  stratified) sed -e "s|^rig = \"rig.toml\"|rig = \"$RIG\"|" "$ROOT/examples/campaign.toml" > "$W/v1.toml" ;;
  grid) sed -e "s|^rig = \"rig.toml\"|rig = \"$RIG\"|" \
            -e 's/^generator = "stratified"/generator = "grid"\nheights_m = [0.35]/' \
            "$ROOT/examples/campaign.toml" > "$W/v1.toml" ;;
  *) echo "usage: $0 [stratified|grid] [WORKDIR]" >&2; exit 2 ;;
esac
sed -e 's/^name = "fungi-2026-12"/name = "fungi-2026-12-b"/' -e 's/^seed = 7/seed = 8/' \
    -e 's/^start_date = "2026-12-14"/start_date = "2026-12-21"/' -e 's/^days = 5/days = 2/' \
    -e "s|^rig = \"rig.toml\"|rig = \"$RIG\"|" "$ROOT/examples/campaign.toml" > "$W/follow.toml"

step collect v1
"$B" collect "$W/v1.toml" --sim --unattended --out "$W/c1" > /dev/null 2> "$W/collect-v1.log"
for name in fill plain; do
  "$B" dataset build --store "$W/store" --name $name --recordings "$W/c1" --test-days 5 --seed 2 \
    --json > "$W/$name-v1.json"
done
step plan and collect the follow-ups
"$B" plan "$W/follow.toml" --fill "$W/store/fill@v1" > "$W/plan-fill.txt"
"$B" collect "$W/follow.toml" --sim --unattended --out "$W/c2" --fill "$W/store/fill@v1" > /dev/null 2> "$W/collect-fill.log"
"$B" collect "$W/follow.toml" --sim --unattended --out "$W/c3" > /dev/null 2> "$W/collect-plain.log"
"$B" dataset build --store "$W/store" --name fill --recordings "$W/c1" "$W/c2" --json > "$W/fill-v2.json"
"$B" dataset build --store "$W/store" --name plain --recordings "$W/c1" "$W/c3" --json > "$W/plain-v2.json"
for run in fill@v1 fill@v2 plain@v2; do
  step train $run
  "$B" train --dataset "$W/store/$run" --task multi-direction --model rf --seeds 1,2,3,4,5 \
    --out "$W/runs/$run" > "$W/train-$run.log" 2>&1
done
for pair in "fill@v1 fill@v2" "plain@v2 fill@v2" "fill@v1 plain@v2"; do
  set -- $pair
  "$B" train compare "$W/runs/$1" "$W/runs/$2" | grep -E "^(A|B|accuracy|verdict)" || true
done
grep -A8 "^filling" "$W/plan-fill.txt"
python3 - "$W" <<'PY'
import json, os, sys
w = sys.argv[1]
def quadrants(m, splits):
    t = [0] * 4
    for s in splits:
        for c in m["coverage"].get(s, {}).values():
            t = [a + b for a, b in zip(t, c["testbed_bins"])]
    return t
def emptiest(m):
    cells = {}
    for s in ("train", "validation"):
        for sp, c in m["coverage"].get(s, {}).items():
            for a, x in c["arrays"].items():
                d = cells.setdefault((sp, a), [[0] * 4, [0] * len(x["slices"])])
                d[0] = [p + q for p, q in zip(d[0], x["bins"])]
                d[1] = [p + q for p, q in zip(d[1], x["slices"])]
    ratios = [min(f) / (sum(f) / len(f)) for d in cells.values() for f in d if sum(f) > 0]
    return min(ratios, default=0.0)
print("| version | trials | train + val BL/FL/BR/FR % | largest | test largest | emptiest array cell | forest, multi-direction |")
print("|---|---|---|---|---|---|---|")
for name in ("fill-v1", "fill-v2", "plain-v2"):
    m = json.load(open(f"{w}/{name}.json"))
    tv, te = quadrants(m, ("train", "validation")), quadrants(m, ("test",))
    shares = " / ".join(f"{100 * x / sum(tv):.1f}" for x in tv)
    r = json.load(open(f"{w}/runs/{name.replace('-', '@')}/metrics.json"))["summary"]["accuracy"]
    print(f"| {m['name']}@v{m['version']} | {len(m['sources'])} | {shares} | {100 * max(tv) / sum(tv):.1f} "
          f"| {100 * max(te) / sum(te):.1f} | {emptiest(m):.2f} | {100 * r['mean']:.1f} ± {100 * r['std']:.1f} % |")
PY
