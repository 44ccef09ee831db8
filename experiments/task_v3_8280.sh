#!/usr/bin/env bash
# The shipped model's recipe chosen at the variants' budget (docs/results.md, "Task v3"): RGB2Mask
# (policies/rgb2mask-cpu.json) and RGB2RGB (policies/rgb2rgb-cpu.json), both with the sibling groups' ranking
# loss, trained side by side on one core each for 8,280 updates from the same v3 data and seed, cast to float16
# (as shipped) and evaluated with cpu-small's acting settings (the view screen) for 20 steps on the v3 eval
# bank's 100 states and the held-out v3 bank's 100; the better on the eval bank, confirmed held-out, ships as
# pretrained:cpu-small (scripts/ship_model.py, then --card-only with the tables).
#   experiments/task_v3_8280.sh
# Environment: OUT (outputs/v3-8280), DATA and SIBLINGS (generated when missing), RESULTS (docs/task-v3-results).
# A stage is skipped when its output exists.
set -euo pipefail
out="${OUT:-outputs/v3-8280}"; results="${RESULTS:-docs/task-v3-results}"
data="${DATA:-datasets/generated/screen-v3}"; siblings="${SIBLINGS:-datasets/generated/screen-siblings-v3}"
heldout=outputs/v3/heldout-v3.npz
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data" "$siblings"
mkdir -p "$out/runs"
[ -f "$heldout" ] || clothflat states build --task v3 --seed 2027 --count 500 --eval-count 100 --workers 2 \
  --out "$heldout"
for recipe in rgb2mask rgb2rgb; do
  [ -e "$out/runs/$recipe-s0/checkpoints/last" ] || clothflat train --config_path="policies/$recipe-cpu.json" \
    --dataset.root="$data" --siblings_root="$siblings" --output_dir="$out/runs/$recipe-s0" --seed=0 --steps=8280 \
    --time_budget_s=0 > "$out/runs/$recipe-s0.train.log" 2>&1 &
done
wait
for recipe in rgb2mask rgb2rgb; do  # the weights as they ship: float16
  half="$out/$recipe-half"
  [ -d "$half" ] && continue
  cp -rL "$out/runs/$recipe-s0/checkpoints/last/pretrained_model" "$half.tmp"
  python -c "import sys; sys.path.insert(0, 'scripts'); from pathlib import Path; from ship_model import half_precision; half_precision(Path('$half.tmp/model.safetensors'))"
  mv "$half.tmp" "$half"
done
for bank in eval heldout; do
  states=eval; [ "$bank" = heldout ] && states="$heldout:eval"
  for recipe in rgb2mask rgb2rgb; do
    dir="$out/$bank/$recipe"; mkdir -p "$dir" "$results/$bank"
    [ -f "$dir/result.json" ] || clothflat eval --policy "$out/$recipe-half" --planner view_screen=50 population=250 \
      --states "$states" --episodes 100 --steps 20 --label "$recipe-8280" --out "$dir" > "$dir.log" 2>&1 &
  done
  wait
  for recipe in rgb2mask rgb2rgb; do
    python scripts/pack_result.py "$out/$bank/$recipe/result.json" "$results/$bank/$recipe-8280.json.gz"
  done
  clothflat report --paired "$results/$bank"/{rgb2mask-8280,rgb2rgb-8280}.json.gz --out "$out/report-$bank" > /dev/null
done
