#!/usr/bin/env bash
# The learning bar's data-size curve: the shipped recipe (`cpu-small` with action-local conditioning) trained on the
# first N episodes of `small` for the same number of updates as the shipped model (UPDATES, the compute of
# its 50-minute budget on one core), two at a time, one core each; then ClothMaskPick-MPC with the shipped
# acting settings on the first STATES eval-bank states, a table and a plot (learning_curve.{md,png}).
#   experiments/learning_curve.sh [SIZES="500 1000"] [UPDATES=6335] [STATES=50] [DATA=datasets/generated/small]
#     [OUT=outputs/curve] [FULL=outputs/levers/cpu-small-local/checkpoints/last: the all-episodes point, or none]
#     [RECIPE=small: what DATA is generated from when it is missing]
# Each stage is skipped when its output exists, so a rerun continues where an earlier one stopped.
set -euo pipefail
sizes="${1:-500 1000}"; updates="${2:-6335}"; states="${3:-50}"; data="${4:-datasets/generated/small}"
out="${5:-outputs/curve}"; full="${6:-outputs/levers/cpu-small-local/checkpoints/last}"; recipe="${7:-small}"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
acting="stop_gain=0.005 stop_nc=0.9"  # the shipped model's acting settings
[ -f "$data/meta/clothflat.json" ] || clothflat generate "$recipe" --out "$data" --workers 2 --resume
python -c "from clothflat.data.cache import build_cache; build_cache('$data')"
mkdir -p "$out/results"
for n in $sizes; do
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  [ -e "$out/episodes-$n/checkpoints/last" ] || clothflat train --config_path=policies/cpu-small.json \
    --dataset.root="$data" --output_dir="$out/episodes-$n" --policy.device=cpu --policy.action_local=true \
    --max_episodes="$n" --steps="$updates" > "$out/episodes-$n.train.log" 2>&1 &
done
wait
points="$sizes"; counts="$sizes"
if [ "$full" != none ]; then
  points="$sizes all"
  counts="$sizes $(python -c "import json; print(json.load(open('$data/meta/info.json'))['total_episodes'])")"
fi
runs=()
for n in $points; do
  policy="$out/episodes-$n/checkpoints/last"; [ "$n" = all ] && policy="$full"
  runs+=("$out/results/episodes-$n/result.json")
  [ -f "$out/results/episodes-$n/result.json" ] && continue
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  clothflat eval --policy "$policy" --episodes "$states" --steps 20 --label "episodes-$n" \
    --out "$out/results/episodes-$n" --planner $acting > "$out/results/episodes-$n.log" 2>&1 &
done
wait
python experiments/plot_learning_curve.py "${runs[@]}" --episodes $counts --out "$out/learning_curve"
