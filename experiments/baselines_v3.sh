#!/usr/bin/env bash
# The baselines table on task v3 (docs/baselines.md, "The v3 table"): every learned baseline trained on the v3
# data of the shipped model (DATA: `screen` at v3, 300 episodes) for the variants' budget, STEPS=8,280 updates
# (what 60 minutes gave RGB2Mask on an undisturbed core; a count rather than a clock, so that a row does not
# depend on how loaded the machine was), seed SEED, then evaluated for 20 steps on the v3 eval bank's first
# EPISODES states and on the held-out v3 bank's (seed 2027); each row's per-state result is packed to
# RESULTS/{eval,heldout}/LABEL.json.gz (tracked in git), and the tables are rebuilt from all packed rows there
# (beside the shipped models' rows of docs/task-v3-results) by `clothflat report`, paired against cpu-small.
#   ROWS="IQL IQL-nomask" experiments/baselines_v3.sh
# Environment: ROWS (default all; a row trains the run it needs), PLAN=1 (print the plan and stop), STEPS, SEED (a second seed's labels get
# -s<SEED>), EPISODES (100), DATA, OUT (outputs/bv3), RESULTS (docs/baselines-results), JOBS (2: jobs at a time,
# one core each); a stage is skipped when its output exists, so a later session continues where one stopped.
# The fair protocol (docs/baselines.md): the -fair runs store a stop as a terminal; rows without -nomask move
# the actor's pick onto the observed cloth (mask_pick); -paper rows are the set-up of the authors' code
# (every target bootstraps, no projection); -CMP rows plan with ClothMaskPick-MPC on the baseline's latents;
# -critic rows act by the critics' best of the actor's action and 64 on-cloth candidates.
set -euo pipefail
steps="${STEPS:-8280}"; seed="${SEED:-0}"; episodes="${EPISODES:-100}"; max_jobs="${JOBS:-2}"
data="${DATA:-datasets/generated/screen-v3}"; out="${OUT:-outputs/bv3}"; results="${RESULTS:-docs/baselines-results}"
heldout=outputs/v3/heldout-v3.npz
suffix=""; [ "$seed" = 0 ] || suffix="-s$seed"

# run: the config and flags of each training
declare -A run=(
  [iql]="iql-cpu"
  [curl-fair]="curl-sac-cpu --policy.terminal_at_stop=true --policy.mask_pick=true"
  [curl-paper]="curl-sac-cpu"
  [drq-fair]="drq-sac-cpu --policy.terminal_at_stop=true --policy.mask_pick=true"
  [drq-paper]="drq-sac-cpu"
  [slac-fair]="slac-cpu --policy.terminal_at_stop=true --policy.mask_pick=true"
  [dreamer-normal]="dreamer-normal-cpu --policy.mask_pick=true"
  [dreamer-categorical]="dreamer-categorical-cpu --policy.mask_pick=true"
  [tdmpc]="tdmpc-cpu"
  [bc-act]="bc-act-cpu"
)
# label|policy (a run, or a scripted policy's name)|acting overrides
rows=(
  "IQL|iql|" "IQL-nomask|iql|mask_pick=false" "IQL-critic|iql|critic_candidates=64"
  "CURL-SAC|curl-fair|" "CURL-SAC-nomask|curl-fair|mask_pick=false" "CURL-SAC-paper|curl-paper|"
  "DrQ-SAC|drq-fair|" "DrQ-SAC-nomask|drq-fair|mask_pick=false" "DrQ-SAC-paper|drq-paper|"
  "SLAC|slac-fair|" "SLAC-nomask|slac-fair|mask_pick=false" "SLAC-CMP|slac-fair|controller=cem"
  "Dreamer-N|dreamer-normal|" "Dreamer-N-nomask|dreamer-normal|mask_pick=false"
  "Dreamer-N-CMP|dreamer-normal|controller=cem population=2000 iterations=30"
  "Dreamer-cat|dreamer-categorical|" "Dreamer-cat-CMP|dreamer-categorical|controller=cem population=2000 iterations=30"
  "TD-MPC|tdmpc|" "TD-MPC-mask|tdmpc|mask_pick=true" "BC-ACT|bc-act|"
  "Wrinkle|wrinkle|" "mask-random|mask-random|"
)
all_labels=(); for spec in "${rows[@]}"; do all_labels+=("${spec%%|*}"); done
read -ra chosen <<< "${ROWS:-${all_labels[*]}}"
for label in "${chosen[@]}"; do
  [[ " ${all_labels[*]} " == *" $label "* ]] || { echo "ROWS: unknown row '$label' (known: ${all_labels[*]})" >&2; exit 2; }
done
selected() { [[ " ${chosen[*]} " == *" $1 "* ]]; }
needed=()  # the runs the chosen rows need, each once
for spec in "${rows[@]}"; do
  IFS='|' read -r label policy _ <<< "$spec"
  selected "$label" && [ -n "${run[$policy]+x}" ] && [[ " ${needed[*]} " != *" $policy "* ]] && needed+=("$policy")
done
if [ -n "${PLAN:-}" ]; then  # PLAN=1: say what would be trained and evaluated, and stop
  for name in "${needed[@]}"; do echo "train $name-s$seed: ${run[$name]} --steps=$steps --seed=$seed"; done
  for spec in "${rows[@]}"; do
    IFS='|' read -r label policy overrides <<< "$spec"
    selected "$label" && echo "evaluate $label$suffix: $policy${overrides:+ ($overrides)} on eval and heldout, $episodes states"
  done
  exit 0
fi
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
source "$(dirname "$0")/datasets.sh"

ensure_datasets "$data"
cache_datasets "$data"
[ -f "$heldout" ] || clothflat states build --task v3 --seed 2027 --count 500 --eval-count 100 --workers 2 \
  --out "$heldout"
mkdir -p "$out/runs"
stock() { [[ "$1" == tdmpc || "$1" == bc-act ]]; }  # trained by stock lerobot-train: no clock budget, no resume here
train() {  # name: trains run NAME into $out/runs/NAME-s$seed (an interrupted run resumes from its last checkpoint)
  local dir="$out/runs/$1-s$seed"
  [ -d "$dir/checkpoints/$(printf %06d "$steps")" ] && return 0
  if [ -e "$dir/checkpoints/last" ]; then
    stock "$1" && { echo "$dir stopped before $steps updates: resume it with lerobot-train" >&2; return 0; }
    clothflat train --output_dir="$dir" --resume=true >> "$dir.train.log" 2>&1 || echo "training $1 failed: see $dir.train.log"
    return 0
  fi
  read -ra spec <<< "${run[$1]}"
  stock "$1" || spec+=(--time_budget_s=0)
  clothflat train --config_path="policies/${spec[0]}.json" "${spec[@]:1}" --dataset.root="$data" \
    --output_dir="$dir" --seed="$seed" --steps="$steps" > "$dir.train.log" 2>&1 \
    || echo "training $1 failed: see $dir.train.log"
}
for name in "${needed[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$max_jobs" ]; do wait -n; done
  train "$name" &
done
wait

evaluate() {  # bank label policy [overrides]: one row on one bank, packed into $results/BANK/LABEL.json.gz
  local bank="$1" label="$2$suffix" policy="$3" states=eval extra=()
  [ "$bank" = heldout ] && states="$heldout:eval"
  [ -n "${run[$policy]+x}" ] && policy="$out/runs/$policy-s$seed"
  [ -n "${4:-}" ] && read -ra extra <<< "--planner $4"
  local dir="$out/$bank/$label" packed="$results/$bank/$label.json.gz"
  [ -f "$packed" ] && return 0
  [ -e "$policy" ] || [[ "$policy" != */* ]] || { echo "no model for $label: $policy" >&2; return 0; }
  mkdir -p "$dir" "$results/$bank"
  clothflat eval --policy "$policy" --states "$states" --episodes "$episodes" --steps 20 --seed "$seed" \
    --label "$label" --out "$dir" "${extra[@]}" > "$dir.log" 2>&1 \
    && python scripts/pack_result.py "$dir/result.json" "$packed" || echo "evaluation $label ($bank) failed: see $dir.log"
}
for bank in eval heldout; do
  for spec in "${rows[@]}"; do
    IFS='|' read -r label policy overrides <<< "$spec"
    selected "$label" || continue
    while [ "$(jobs -rp | wc -l)" -ge "$max_jobs" ]; do wait -n; done
    evaluate "$bank" "$label" "$policy" "$overrides" &
  done
done
wait
for bank in eval heldout; do  # the shipped models and the oracle from the task's own results, then every row
  shipped=(docs/task-v3-results/"$bank"/{cpu-small,cpu-paper,oracle}.json.gz "$results/$bank"/cpu-transporter.json.gz)
  others=(); for f in "$results/$bank"/*.json.gz; do [[ "$f" == */cpu-transporter.json.gz ]] || others+=("$f"); done
  clothflat report --paired "${shipped[@]}" "${others[@]}" --out "$out/report-$bank" > /dev/null
  clothflat report --by-tier "${shipped[@]}" "${others[@]}" --out "$out/tiers-$bank" > /dev/null
done
