#!/usr/bin/env bash
# The CPU bar on a 2-core machine: train cpu-small on `small` with the reward head and with the NC head
# (in parallel, one core each, MINUTES of wall clock), diagnose every checkpoint, then evaluate per tier
# on the eval bank (20 steps): ClothMaskPick-MPC for both heads and both belief modes, MPC-CEM, random,
# mask-random, the oracle and doing nothing, and lay them side by side.
#   experiments/cpu_bar.sh [MINUTES=60] [DATA=datasets/generated/small] [OUT=outputs]
# Each stage is skipped when its output exists, so a rerun continues where an earlier one stopped.
# A missing dataset folder is generated from the recipe its name gives (datasets/<name>.yaml).
set -euo pipefail
minutes="${1:-60}"; data="${2:-datasets/generated/small}"; out="${3:-outputs}"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1  # two single-threaded jobs beat two contending 2-thread ones
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data"

for head in reward nc; do
  run="$out/cpu-small-$head"
  [ -e "$run/checkpoints/last" ] || clothflat train --config_path=policies/cpu-small.json --dataset.root="$data" \
    --output_dir="$run" --policy.head="$head" --policy.device=cpu --time_budget_s=$((minutes * 60)) &
done
wait

for head in reward nc; do  # the diagnostic at every checkpoint: a learning curve over updates
  for ckpt in "$out/cpu-small-$head"/checkpoints/[0-9]*; do
    [ -f "$ckpt/diagnosis.json" ] || clothflat diagnose "$ckpt" --dataset "$data" --out "$ckpt/diagnosis.json"
  done
done

results="$out/cpu-bar"
evaluate() {  # label policy ["KEY=VALUE ..." planner overrides]
  local label="$1" policy="$2" extra=()
  [ -n "${3:-}" ] && read -ra extra <<< "--planner $3"
  [ -f "$results/$label/result.json" ] && return 0
  clothflat eval --policy "$policy" --label "$label" --steps 20 --out "$results/$label" "${extra[@]}" \
    > "$results/$label.log" 2>&1 || echo "evaluation $label failed: see $results/$label.log"
}
mkdir -p "$results"
jobs_list=(
  "CMP-reward-reset|$out/cpu-small-reward/checkpoints/last|belief=reset"
  "CMP-nc-reset|$out/cpu-small-nc/checkpoints/last|belief=reset"
  "CMP-reward-filter|$out/cpu-small-reward/checkpoints/last|belief=filter"
  "CMP-nc-filter|$out/cpu-small-nc/checkpoints/last|belief=filter"
  "MPC-CEM-reward|$out/cpu-small-reward/checkpoints/last|mask_source=none belief=reset"
  "MPC-CEM-nc|$out/cpu-small-nc/checkpoints/last|mask_source=none belief=reset"
  "random|random|" "mask-random|mask-random|" "oracle|oracle|"
)  # every table also carries the do-nothing row (the initial NC)
for spec in "${jobs_list[@]}"; do  # two evaluations at a time
  IFS='|' read -r label policy planner <<< "$spec"
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  echo "evaluating $label"
  evaluate "$label" "$policy" "$planner" &
done
wait
clothflat report "$results"/*/result.json --paper --out "$results"
python experiments/diagnosis_table.py "$out"/cpu-small-*/checkpoints/[0-9]*/diagnosis.json | tee "$results/diagnosis.md"
