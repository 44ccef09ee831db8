#!/usr/bin/env bash
# Task v3's models (docs/results.md, "Task v3"): the shipped recipe (RGB2Mask, policies/rgb2mask-cpu.json, with
# the sibling groups' ranking loss) and the paper's own configuration (policies/paper-cpu.json: the reward
# head, the paper's loss weights and planner, no lever) trained side by side on the v3 data, one core each,
# STEPS updates each (8,280: what the learning bar's 60 minutes gave RGB2Mask on an undisturbed core); then
# both are shipped (float16) and evaluated by name, with the oracle and doing nothing, for 20 steps on the v3
# eval bank and on a held-out v3 bank (seed 2027, never tuned on). The shipped recipe acts with the view
# screen (population 250, view_screen 50, as cpu-small since 0.9.0), the paper's configuration with its own.
#   experiments/task_v3.sh [STEPS=8280]
# Environment: OUT (outputs/v3), DATA and SIBLINGS (generated when missing), RESULTS (docs/task-v3-results: each
# row's per-state result, compact and gzip-compressed, tracked in git). A stage is skipped when its output exists.
set -euo pipefail
steps="${1:-8280}"; out="${OUT:-outputs/v3}"; results="${RESULTS:-docs/task-v3-results}"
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
    --steps="$steps" --time_budget_s=0 > "$out/runs/$run.train.log" 2>&1 &
done
wait

# shipped as float16 first (planning is chaotic: the results must be measured on the weights that ship), the
# shipped recipe with the shipped model's acting settings (the view screen); the cards' tables are written by
# the second scripts/ship_model.py call at the end
ship() {  # name run datasets command [planner words]
  [ -d "clothflat/pretrained/$1" ] || python scripts/ship_model.py "$out/runs/$2/checkpoints/last" "$1" --half \
    --dataset $3 --command "$4" ${5:+--planner $5}
}
screen="view_screen=50 population=250"
ship cpu-small rgb2mask-s0 "$data $siblings" "clothflat train --config_path=policies/rgb2mask-cpu.json \
--dataset.root=$data --siblings_root=$siblings --output_dir=$out/runs/rgb2mask-s0 --seed=0 --steps=$steps \
--time_budget_s=0" "$screen"
ship cpu-paper paper-s0 "$data" "clothflat train --config_path=policies/paper-cpu.json --dataset.root=$data \
--output_dir=$out/runs/paper-s0 --seed=0 --steps=$steps --time_budget_s=0"
# label|policy|eval-bank states|held-out states (the first N of a bank, N/5 per tier; the oracle's held-out
# row was measured on 50)
rows=("cpu-small|pretrained:cpu-small|100|100" "cpu-paper|pretrained:cpu-paper|100|100" "oracle|oracle|100|50")
for bank in eval heldout; do
  states=eval; [ "$bank" = heldout ] && states="$heldout:eval"
  for spec in "${rows[@]}"; do
    IFS='|' read -r label policy on_eval on_heldout <<< "$spec"
    episodes=$on_eval; [ "$bank" = heldout ] && episodes=$on_heldout
    [ -f "$results/$bank/$label.json.gz" ] && continue
    while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
    (
      dir="$out/$bank/$label"; mkdir -p "$dir" "$results/$bank"
      clothflat eval --policy "$policy" --states "$states" --episodes "$episodes" --steps 20 --label "$label" --out "$dir" > "$dir.log" 2>&1
      python scripts/pack_result.py "$dir/result.json" "$results/$bank/$label.json.gz"
    ) &
  done
done
wait
for bank in eval heldout; do
  clothflat report --paired "$results/$bank"/{cpu-small,cpu-paper,oracle}.json.gz --out "$out/report-$bank" > /dev/null
  clothflat report --by-tier "$results/$bank"/{cpu-small,cpu-paper,oracle}.json.gz --out "$out/tiers-$bank" > /dev/null
done
# the cards' notes (experiments/task_v3-notes/NAME.md, written after reading the tables) and result tables,
# each card's own model first
for name in cpu-small cpu-paper; do
  other=cpu-paper; [ "$name" = cpu-paper ] && other=cpu-small
  banks=()
  for bank in eval heldout; do
    files="$results/$bank/$name.json.gz,$results/$bank/$other.json.gz,$results/$bank/oracle.json.gz"
    # cpu-small's card carries the RGB2RGB rows too where they were measured (docs/results.md)
    rgb="$results/$bank/rgb2rgb.json.gz"
    [ "$name" = cpu-small ] && [ -f "$rgb" ] && files="$results/$bank/$name.json.gz,$rgb,${files#*,}"
    banks+=("$([ "$bank" = eval ] && echo "eval bank" || echo "held-out bank")=$files")
  done
  notes="experiments/task_v3-notes/$name.md"
  python scripts/ship_model.py "clothflat/pretrained/$name" "$name" --card-only --results "${banks[@]}" \
    --notes "$([ -f "$notes" ] && cat "$notes")"
done
