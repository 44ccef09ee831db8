#!/usr/bin/env bash
# The baselines table: every baseline trained on the same data at the same budget, two at a time, one core
# each, then evaluated on the eval bank (20 steps) beside PlaNet-ClothPick (the shipped model, the paper's
# configuration and the learning bar's best recipe: action-local, listwise ranking over SIBLINGS, only the cloth mask
# decoded, a 5-layer head, acting with the shipped settings), the oracle, random, mask-random and doing
# nothing, laid side by side by `clothflat report`. clothflat's own types train in fp32 on a CPU without native bf16.
#   experiments/baselines_bar.sh [MINUTES=60] [DATA=datasets/generated/small] [OUT=outputs/baselines]
#     [EPISODES=100: eval states, spread over the tiers] [STOCK_STEPS="tdmpc=12000 bc-act=6600"]
#     [SIBLINGS=datasets/generated/siblings]
# clothflat's own policy types (Dreamer-N, Dreamer-cat, SLAC, DrQ-SAC, CURL-SAC, PlaNet-ClothPick's two recipes)
# stop at MINUTES of wall clock; stock LeRobot ones (TD-MPC, BC-ACT) run STOCK_STEPS updates, sized from their
# measured rates to about an hour on one core of this machine. Dreamer and SLAC are evaluated twice: with their
# actor and with ClothMaskPick-MPC on their latent model (controller=cem). Each stage is skipped when its
# output exists, so a rerun (or a later session) continues where an earlier one stopped.
# SYSTEMS="planet-best tdmpc" trains and evaluates only the systems named (the scripted rows and the shipped
# model are always evaluated), so that the table can be made a few rows per session. AMP=false trains
# clothflat's own types in fp32 where bf16 would be the default (experiments/amp.sh).
set -euo pipefail
all_systems="planet-best paper-config dreamer-normal dreamer-categorical slac drq-sac curl-sac tdmpc bc-act"
read -ra systems <<< "${SYSTEMS:-$all_systems}"
for name in "${systems[@]}"; do
  [[ " $all_systems " == *" $name "* ]] || { echo "SYSTEMS: unknown system '$name' (known: $all_systems)" >&2; exit 2; }
done
minutes="${1:-60}"; data="${2:-datasets/generated/small}"; out="${3:-outputs/baselines}"; episodes="${4:-100}"
stock_steps="${5:-tdmpc=12000 bc-act=6600}"; siblings="${6:-datasets/generated/siblings}"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data" "$siblings"
cache_datasets "$data" "$siblings"
source "$(dirname "$0")/amp.sh"  # $amp: bf16 autocast only where the CPU has native bf16
declare -A steps
for pair in $stock_steps; do steps[${pair%%=*}]=${pair#*=}; done

train_one() {  # name: a preset policies/NAME-cpu.json (or paper-config, planet-best), trained into $out/NAME
  local name="$1" run="$out/$1"
  [ -e "$run/checkpoints/last" ] && return 0
  local flags=(--dataset.root="$data" --output_dir="$run")
  case "$name" in
    paper-config) flags+=(--config_path=policies/cpu-small.json --policy.head=reward --policy.reward_scale=1.0
                          --policy.prior_reward_scale=0.1 --policy.belief=reset --time_budget_s=$((minutes * 60))) ;;
    planet-best) flags+=(--config_path=policies/cpu-small.json --policy.action_local=true --policy.ranking_scale=10
                         --policy.ranking_loss=listwise --siblings_root="$siblings" --sibling_groups=32
                         --policy.outputs=mask --policy.head_layers=5 --time_budget_s=$((minutes * 60))) ;;
    tdmpc|bc-act) flags+=(--config_path="policies/$name-cpu.json" --steps="${steps[$name]}") ;;
    *) flags+=(--config_path="policies/$name-cpu.json" --time_budget_s=$((minutes * 60))) ;;
  esac
  case "$name" in tdmpc|bc-act) ;; *) flags+=(--policy.use_amp="$amp") ;; esac  # stock presets keep LeRobot's default
  clothflat train "${flags[@]}" > "$out/$name.train.log" 2>&1 || echo "training $name failed: see $out/$name.train.log"
}
mkdir -p "$out"
for name in "${systems[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  train_one "$name" &
done
wait

results="$out/results"
mkdir -p "$results"
evaluate() {  # label policy [planner overrides]
  local label="$1" policy="$2" extra=()
  [ -n "${3:-}" ] && read -ra extra <<< "--planner $3"
  [ -f "$results/$label/result.json" ] && return 0
  clothflat eval --policy "$policy" --label "$label" --episodes "$episodes" --steps 20 --workers 1 \
    --out "$results/$label" "${extra[@]}" > "$results/$label.log" 2>&1 \
    || echo "evaluation $label failed: see $results/$label.log"
}
# the best recipe acts as the shipped model does (its config.json's acting settings)
shipped_acting="$(python -c "from clothflat.policies.pretrained import acting_words; print(acting_words('pretrained:cpu-small'))")"
jobs_list=(
  "PlaNet-ClothPick-shipped|pretrained:cpu-small|"
  "PlaNet-ClothPick-best-recipe|$out/planet-best/checkpoints/last|$shipped_acting"
  "PlaNet-ClothPick-paper-config|$out/paper-config/checkpoints/last|"
  "Dreamer-N|$out/dreamer-normal/checkpoints/last|"
  "Dreamer-N-CMP|$out/dreamer-normal/checkpoints/last|controller=cem population=2000 iterations=30"
  "Dreamer-cat|$out/dreamer-categorical/checkpoints/last|"
  "Dreamer-cat-CMP|$out/dreamer-categorical/checkpoints/last|controller=cem population=2000 iterations=30"
  "SLAC|$out/slac/checkpoints/last|"
  "SLAC-CMP|$out/slac/checkpoints/last|controller=cem"
  "DrQ-SAC|$out/drq-sac/checkpoints/last|"
  "CURL-SAC|$out/curl-sac/checkpoints/last|"
  "TD-MPC|$out/tdmpc/checkpoints/last|"
  "TD-MPC-mask|$out/tdmpc/checkpoints/last|mask_pick=true"
  "BC-ACT|$out/bc-act/checkpoints/last|"
  "oracle|oracle|" "random|random|" "mask-random|mask-random|"
)  # every table also carries the do-nothing row (the initial NC)
for spec in "${jobs_list[@]}"; do
  IFS='|' read -r label policy planner <<< "$spec"
  case "$policy" in "$out"/*)  # a trained system's row: only for the systems selected
    name="${policy#"$out"/}"; [[ " ${systems[*]} " == *" ${name%%/*} "* ]] || continue ;;
  esac
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
  evaluate "$label" "$policy" "$planner" &
done
wait
clothflat report "$results"/*/result.json --out "$results"
