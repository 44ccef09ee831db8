#!/usr/bin/env bash
# A cheap screen of the learning bar's levers 5 and 6 on top of the shipped recipe (action-local, listwise ranking
# over sibling groups): the recipe itself, with the dense pick map seeding CEM (lever 6,
# `pick_map_scale`), with only the cloth mask decoded (lever 5, `outputs=mask`, as LaGarNet) and with a
# deeper head too (`head_layers=5`), two trainings at a time, one core each, MINUTES of wall clock each;
# then each acts with the shipped model's acting settings on the first EPISODES eval-bank states. Trained in fp32 on
# a CPU without native bf16 (clothflat.training.train.native_bf16_cpu), else with the preset's bf16 autocast.
#   experiments/lever_screen.sh [MINUTES=22] [DATA=datasets/generated/screen] [SIBLINGS=datasets/generated/screen-siblings]
#     [OUT=outputs/screen] [EPISODES=50]
#   RUNS="mask-only-head5 head5" picks rows (default: the four above; head5 alone is the deeper head with RGB and
#   the mask decoded), to give the full budget to the few that matter.
# A screen ranks levers on small data at a short budget; the bar is judged at the full budget.
# Each stage is skipped when its output exists, so a rerun continues where an earlier one stopped.
# A missing dataset folder is generated from the recipe its name gives (datasets/<name>.yaml).
set -euo pipefail
minutes="${1:-22}"; data="${2:-datasets/generated/screen}"; siblings="${3:-datasets/generated/screen-siblings}"
out="${4:-outputs/screen}"; episodes="${5:-50}"
declare -A lever=([recipe]="" [pick-map]="--policy.pick_map_scale=1000" [mask-only]="--policy.outputs=mask"
  [mask-only-head5]="--policy.outputs=mask --policy.head_layers=5" [head5]="--policy.head_layers=5")
read -ra runs <<< "${RUNS:-recipe pick-map mask-only mask-only-head5}"
for run in "${runs[@]}"; do [ -n "${lever[$run]+set}" ] || { echo "RUNS: unknown row '$run' (known: ${!lever[*]})" >&2; exit 2; }; done
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1 MUJOCO_GL="${MUJOCO_GL:-egl}"
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data" "$siblings"
cache_datasets "$data" "$siblings"
mkdir -p "$out/results"
source "$(dirname "$0")/amp.sh"  # $amp: bf16 autocast only where the CPU has native bf16
recipe="--policy.use_amp=$amp --policy.action_local=true --policy.ranking_scale=10 --policy.ranking_loss=listwise --siblings_root=$siblings
  --sibling_groups=32"
for run in "${runs[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  [ -e "$out/$run/checkpoints/last" ] || clothflat train --config_path=policies/cpu-small.json \
    --dataset.root="$data" --output_dir="$out/$run" --policy.device=cpu --time_budget_s=$((minutes * 60)) \
    $recipe ${lever[$run]} > "$out/$run.train.log" 2>&1 &
done
wait
acting="$(python -c "from clothflat.policies.pretrained import acting_words; print(acting_words('pretrained:cpu-small'))")"
read -ra planner <<< "--planner $acting"
for run in "${runs[@]}"; do  # two evaluations at a time
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  [ -f "$out/results/$run/result.json" ] || clothflat eval --policy "$out/$run/checkpoints/last" --label "$run" \
    --episodes "$episodes" --steps 20 --workers 1 --out "$out/results/$run" "${planner[@]}" \
    > "$out/results/$run.log" 2>&1 &
done
wait
python experiments/tier_table.py "$out"/results/*/result.json | tee "$out/results/table.md"
