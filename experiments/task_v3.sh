#!/usr/bin/env bash
# Task v3's models (docs/results.md, "Task v3"): the shipped recipe (RGB2Mask, policies/rgb2mask-cpu.json, with
# the sibling groups' ranking loss) and the paper's own configuration (policies/paper-cpu.json: the reward
# head, the paper's loss weights and planner, no lever) trained side by side on the v3 data, one core each,
# MINUTES of wall clock each; then both, the oracle and doing nothing evaluated for 20 steps on the v3 eval
# bank and on a held-out v3 bank (seed 2027, never tuned on). The shipped recipe acts with the shipped model's
# settings (the view screen: population 250, view_screen 50), the paper's configuration with its own.
#   experiments/task_v3.sh [MINUTES=60]
# Environment: OUT (outputs/v3), DATA and SIBLINGS (generated when missing), RESULTS (docs/task-v3-results: each
# row's per-state result, compact, tracked in git). A stage is skipped when its output exists.
set -euo pipefail
minutes="${1:-60}"; out="${OUT:-outputs/v3}"; results="${RESULTS:-docs/task-v3-results}"
data="${DATA:-datasets/generated/screen-v3}"; siblings="${SIBLINGS:-datasets/generated/screen-siblings-v3}"
heldout="$out/heldout-v3.npz"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data" "$siblings"
cache_datasets "$data" "$siblings"
mkdir -p "$out/runs"
[ -f "$heldout" ] || clothflat states build --task v3 --seed 2027 --count 500 --eval-count 100 --workers 2 \
  --out "$heldout"

declare -A preset=([rgb2mask-s0]="rgb2mask-cpu --siblings_root=$siblings" [paper-s0]="paper-cpu")
for run in rgb2mask-s0 paper-s0; do
  read -ra spec <<< "${preset[$run]}"
  [ -e "$out/runs/$run/checkpoints/last" ] || clothflat train --config_path="policies/${spec[0]}.json" \
    --dataset.root="$data" "${spec[@]:1}" --output_dir="$out/runs/$run" --seed=0 \
    --time_budget_s=$((minutes * 60)) > "$out/runs/$run.train.log" 2>&1 &
done
wait

screen="view_screen=50 population=250"
rows=("cpu-small|$out/runs/rgb2mask-s0/checkpoints/last|$screen" "cpu-paper|$out/runs/paper-s0/checkpoints/last|"
      "oracle|oracle|" "wrinkle|wrinkle|")
for bank in eval heldout; do
  states=eval; [ "$bank" = heldout ] && states="$heldout:eval"
  for spec in "${rows[@]}"; do
    IFS='|' read -r label policy planner <<< "$spec"
    [ -f "$results/$bank/$label.json" ] && continue
    while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
    (
      extra=(); [ -n "$planner" ] && read -ra extra <<< "--planner $planner"
      dir="$out/$bank/$label"; mkdir -p "$dir" "$results/$bank"
      clothflat eval --policy "$policy" --states "$states" --steps 20 --label "$label" --out "$dir" "${extra[@]}" \
        > "$dir.log" 2>&1
      python -c 'import json, sys; json.dump(json.load(open(sys.argv[1])), open(sys.argv[2], "w"), separators=",:")' \
        "$dir/result.json" "$results/$bank/$label.json"
    ) &
  done
done
wait
for bank in eval heldout; do
  clothflat report --paired "$results/$bank"/{cpu-small,cpu-paper,oracle,wrinkle}.json --out "$out/report-$bank" > /dev/null
  clothflat report --by-tier "$results/$bank"/{cpu-small,cpu-paper,oracle,wrinkle}.json --out "$out/tiers-$bank" > /dev/null
done
