#!/usr/bin/env bash
# The learning bar's levers at one budget: train `cpu-small` (today's recipe), the paper's configuration (reward
# head, paper loss weights, reset belief), `cpu-small` with action-local conditioning, and action-local with
# sibling groups and the ranking loss (on the first 1,000 episodes of `small` plus `siblings`: 60 minutes of
# generation on 2 cores), and action-local with the planner in the loop (from update 3,000 on, 16 episodes of
# 10 steps acted by the model's own ClothMaskPick-MPC every 500 updates, a quarter of every later batch),
# two at a time, one core each, MINUTES of wall clock each; then evaluate
# ClothMaskPick-MPC with and without the stop rule on the eval bank and on a held-out bank built from
# another seed (never tuned on), the oracle and doing nothing on both, and the within-state ranking check.
#   experiments/learning_bar.sh [MINUTES=55] [DATA=datasets/generated/small] [OUT=outputs/levers]
#     [SIBLINGS=datasets/generated/siblings]
# Each stage is skipped when its output exists, so a rerun continues where an earlier one stopped.
# A missing dataset folder is generated from the recipe its name gives (datasets/<name>.yaml).
set -euo pipefail
minutes="${1:-55}"; data="${2:-datasets/generated/small}"; out="${3:-outputs/levers}"
siblings="${4:-datasets/generated/siblings}"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1  # two single-threaded jobs beat two contending 2-thread ones
heldout="$out/heldout-s2026.npz"
stop="stop_gain=0.005 stop_nc=0.9"
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data" "$siblings"
mkdir -p "$out"
[ -f "$heldout" ] || clothflat states build --seed 2026 --count 1000 --eval-count 100 --out "$heldout"

cache_datasets "$data" "$siblings"
declare -A lever=([cpu-small]="" [cpu-small-local]="--policy.action_local=true"
  [paper-config]="--policy.head=reward --policy.reward_scale=1.0 --policy.prior_reward_scale=0.1 --policy.belief=reset"
  [local-rank]="--policy.action_local=true --policy.ranking_scale=10 --max_episodes=1000 --siblings_root=$siblings
    --sibling_groups=32"
  [local-collect]="--policy.action_local=true --collect_start=3000 --collect_every=500 --collect_episodes=16
    --collect_steps=10 --collect_share=0.25")
for run in cpu-small cpu-small-local paper-config local-rank local-collect; do
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  [ -e "$out/$run/checkpoints/last" ] || clothflat train --config_path=policies/cpu-small.json \
    --dataset.root="$data" --output_dir="$out/$run" --policy.device=cpu --time_budget_s=$((minutes * 60)) \
    ${lever[$run]} > "$out/$run.train.log" 2>&1 &
done
wait
[ -f "$out/rank_check.md" ] || python experiments/rank_check.py "$out"/{cpu-small,cpu-small-local,paper-config,local-rank}/checkpoints/last > "$out/rank_check.md"

evaluate() {  # label policy states ["KEY=VALUE ..." planner overrides]
  local label="$1" policy="$2" states="$3" extra=()
  [ -n "${4:-}" ] && read -ra extra <<< "--planner $4"
  local dir="$out/results/$label"
  [ -f "$dir/result.json" ] && return 0
  clothflat eval --policy "$policy" --states "$states" --label "${label#*/}" --steps 20 --out "$dir" "${extra[@]}" \
    > "$dir.log" 2>&1 || echo "evaluation $label failed: see $dir.log"
}
mkdir -p "$out/results"
held="$heldout:eval" local="$out/cpu-small-local/checkpoints/last" ref="$out/cpu-small/checkpoints/last"
rank="$out/local-rank/checkpoints/last" paper="$out/paper-config/checkpoints/last"
collect="$out/local-collect/checkpoints/last"
jobs_list=(  # the bar's rows first: the best recipes and the two references on both banks, then single levers
  "eval/CMP-local-rank-stop|$rank|eval|$stop" "heldout/CMP-local-rank-stop|$rank|$held|$stop"
  "eval/CMP-local-collect-stop|$collect|eval|$stop" "heldout/CMP-local-collect-stop|$collect|$held|$stop"
  "eval/CMP-paper-config|$paper|eval|" "heldout/CMP-paper-config|$paper|$held|"
  "eval/CMP-local-stop|$local|eval|$stop" "eval/CMP-cpu-small|$ref|eval|"
  "heldout/CMP-local-stop|$local|$held|$stop" "heldout/CMP-cpu-small|$ref|$held|"
  "eval/oracle|oracle|eval|" "heldout/oracle|oracle|$held|"
  "eval/CMP-local|$local|eval|" "eval/CMP-cpu-small-stop|$ref|eval|$stop"
)  # every table also carries the do-nothing row (the initial NC)
mkdir -p "$out/results/eval" "$out/results/heldout"
for spec in "${jobs_list[@]}"; do  # two evaluations at a time
  IFS='|' read -r label policy states planner <<< "$spec"
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  echo "evaluating $label"
  evaluate "$label" "$policy" "$states" "$planner" &
done
wait
for name in eval heldout; do
  clothflat report "$out/results/$name"/*/result.json --out "$out/results/$name" > /dev/null
done
