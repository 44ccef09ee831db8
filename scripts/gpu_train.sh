#!/usr/bin/env bash
# One prepared run for a short GPU loan: generate data on all cores, train the paper-scale RGB2RGB
# model on CUDA within a time budget, evaluate ClothMaskPick-MPC and the baselines, and print the table.
#   scripts/gpu_train.sh [TRAIN_MINUTES=20] [RECIPE=small] [OUT=outputs/gpu] [TRAIN FLAGS...]
# TRAIN FLAGS go to `clothflat train`, e.g. the CPU bar's winning head: --policy.head=nc
# --policy.reward_scale=1000 --policy.prior_reward_scale=1000.
# Everything lands under OUT (copy it back: results/, report.md, report.png, train/train_log.jsonl).
set -euo pipefail
minutes="${1:-20}"; recipe="${2:-small}"; out="${3:-outputs/gpu}"
shift $(($# < 3 ? $# : 3))
source "$(dirname "$0")/venv.sh"
export PYTHONUNBUFFERED=1
nvidia-smi -L || echo "no nvidia-smi: training falls back to what torch finds"
device=$(python -c 'import torch; print("cuda" if torch.cuda.is_available() else "cpu")')
clothflat generate "$recipe" --out "$out/dataset" --workers "$(nproc)" --resume
clothflat train --config_path=policies/rgb2rgb.json --dataset.root="$out/dataset" --output_dir="$out/train" \
  --policy.device="$device" --policy.use_amp=true --time_budget_s=$((minutes * 60)) --save_freq=1000 \
  $( [ -e "$out/train/checkpoints/last" ] && echo --resume=true ) "$@"
ckpt="$out/train/checkpoints/last"
clothflat diagnose "$ckpt" --dataset "$out/dataset" --out "$out/diagnosis.json"
for spec in "ClothMaskPick-MPC|$ckpt|mask_source=env" "MPC-CEM|$ckpt|mask_source=none"; do
  IFS='|' read -r label policy planner <<< "$spec"
  clothflat eval --policy "$policy" --label "$label" --device "$device" --planner "$planner" \
    --workers 4 --out "$out/results/$label"
done
for name in oracle random mask-random no-op; do
  clothflat eval --policy "$name" --workers "$(nproc)" --out "$out/results/$name"
done
clothflat report "$out"/results/*/result.json --paper --out "$out"
