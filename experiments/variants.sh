#!/usr/bin/env bash
# The paper's Table 2 at CPU scale (docs/variants.md). Trains each input/output variant's preset
# (policies/<variant>-cpu.json) on the same data for the same number of updates, two at a time, one core each;
# evaluates each with ClothMaskPick-MPC on the environment's mask, and the mask-decoding variants also on their
# own decoded mask (the -fm rows), on the eval bank and on the held-out bank (seed 2027); then writes the tables.
#   experiments/variants.sh [VARIANT[:SEED] ...]     (default: the six variants, seed 0)
# Environment: OUT (outputs/variants), DATA and SIBLINGS (the v2 learning data, generated when missing),
# STEPS (8280: the updates the learning bar's 60 minutes gave RGB2Mask on an undisturbed core), EPISODES
# (states per bank, default all 100), JOBS (trainings or evaluations at a time, 2), THREADS (torch threads per
# training, 1; 2 makes a lone run faster, with the same updates), EXPERTS (the scripted rows, "oracle wrinkle").
# A run is trained into $OUT/runs/<variant>-s<seed> and a row evaluated into $OUT/<bank>/<row>/; the row's
# per-state result is kept, compact and gzip-compressed, in RESULTS/<bank>/<row>.json.gz (docs/variants-results,
# tracked in git: the paired tables need every row's states, and outputs/ does not outlive a checkout). A row is
# skipped when its result is there, and a run when all its rows are (a run cut short is resumed), so a rerun
# continues where an earlier one stopped; a run made elsewhere joins the table when linked into $OUT/runs/.
set -euo pipefail
out="${OUT:-outputs/variants}"; data="${DATA:-datasets/generated/small-half-v2}"
siblings="${SIBLINGS:-datasets/generated/siblings-v2.1}"; steps="${STEPS:-8280}"; threads="${THREADS:-1}"
heldout="$out/heldout-v2.npz"; results="${RESULTS:-docs/variants-results}"; jobs="${JOBS:-2}"
experts="${EXPERTS-oracle wrinkle}"
read -ra runs <<< "${*:-rgb2mask d2d rgb2rgb rgbd2rgbd d2mask d2rgb}"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
source "$(dirname "$0")/datasets.sh"
mkdir -p "$out/runs"
[ -f "$heldout" ] || clothflat states build --physics v2 --seed 2027 --count 500 --eval-count 100 --out "$heldout"

parse_run() {  # VARIANT[:SEED] -> variant, seed, the run's name VARIANT-sSEED, its rows (-fm: mask variants)
  # and checkpoint; RGB2Mask's seed 0 is the shipped model (pretrained:cpu-small is that run, at 8,280 updates),
  # evaluated at the presets' acting settings (it ships with the view screen since 0.9.0), as every other row
  variant="${1%%:*}"; seed=0; [[ "$1" == *:* ]] && seed="${1#*:}"; name="$variant-s$seed"; row="${name%-s0}"
  ckpt="$out/runs/$name/checkpoints/last"; shipped=""; acting=""
  if [ "$name" = rgb2mask-s0 ]; then ckpt=pretrained:cpu-small shipped=" (cpu-small)" acting="view_screen=0 population=500"; fi
  rows=("$row")
  if [[ "$variant" == *2mask ]]; then rows+=("$row-fm"); fi
}
evaluated() {  # whether every row of the parsed run has its result on both banks
  local bank r
  for bank in v2-eval v2-heldout; do for r in "${rows[@]}"; do [ -f "$results/$bank/$r.json.gz" ] || return 1; done; done
}
slot() { while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done; }  # at most $jobs at a time
train=()  # the runs to train: not the shipped one, nor one whose rows are all evaluated or that is trained
for run in "${runs[@]}"; do
  parse_run "$run"; dir="$out/runs/$name"
  [ -f "policies/$variant-cpu.json" ] || { echo "no preset policies/$variant-cpu.json for '$run'" >&2; exit 2; }
  evaluated && continue
  [ -n "$shipped" ] && continue
  [ -e "$dir/checkpoints/last" ] && [ "$((10#$(basename "$(readlink -f "$dir/checkpoints/last")")))" -ge "$steps" ] \
    && continue
  train+=("$run")
done
if [ "${#train[@]}" -gt 0 ]; then  # the data only when something is trained
  ensure_datasets "$data" "$siblings"
  cache_datasets "$data" "$siblings"
fi
for run in "${train[@]}"; do
  parse_run "$run"; dir="$out/runs/$name"; resume=()
  [ -e "$dir/checkpoints/last" ] && resume=(--resume=true)  # interrupted: it continues, bit-identically
  slot
  OMP_NUM_THREADS="$threads" clothflat train --config_path="policies/$variant-cpu.json" --dataset.root="$data" \
    --siblings_root="$siblings" --output_dir="$dir" --seed="$seed" --steps="$steps" --time_budget_s=0 "${resume[@]}" \
    >> "$dir.train.log" 2>&1 &
done
wait

evaluate() {  # bank row label checkpoint [planner overrides, one word: "KEY=VALUE ..."]
  local dir="$out/$1/$2" states=eval extra=() words
  [ "$1" = v2-heldout ] && states="$heldout:eval"
  if [ -n "${5:-}" ]; then read -ra words <<< "$5"; extra=(--planner "${words[@]}"); fi
  [ -f "$results/$1/$2.json.gz" ] && return 0
  mkdir -p "$dir" "$results/$1"
  if clothflat eval --policy "$4" --states "$states" ${EPISODES:+--episodes "$EPISODES"} --steps 20 --workers 1 \
    --label "$3" --out "$dir" "${extra[@]}" > "$dir/eval.log" 2>&1; then
    python scripts/pack_result.py "$dir/result.json" "$results/$1/$2.json.gz"
  else
    echo "evaluation $1/$2 failed: see $dir/eval.log"
  fi
}
label() {  # the paper's name of a variant: rgb2mask -> RGB2Mask, d2d -> D2D
  sed -e 's/rgbd/RGBD/g; s/rgb/RGB/g; s/mask/Mask/g; s/^d/D/; s/2d$/2D/' <<< "$1"
}
for run in "${runs[@]}"; do  # each run's rows on both banks, two at a time, then the experts': a session cut
  parse_run "$run"            # short keeps whole runs (a checkpoint does not outlive its checkout)
  for bank in v2-eval v2-heldout; do
    slot
    evaluate "$bank" "$row" "$(label "$variant")$shipped${row#"$variant"}" "$ckpt" "$acting" &
    if [ "${#rows[@]}" -gt 1 ]; then
      slot
      evaluate "$bank" "$row-fm" "$(label "$variant")-fm${row#"$variant"}" "$ckpt" "mask_source=model $acting" &
    fi
  done
done
for bank in v2-eval v2-heldout; do
  for expert in $experts; do slot; evaluate "$bank" "$expert" "$expert" "$expert" & done
done
wait

for bank in v2-eval v2-heldout; do  # D2D first: every other row's paired difference from it (the first finding)
  files=()  # then the paper's order, each variant's seeds and -fm rows together, the experts, anything else
  for stem in d2d rgb2rgb rgbd2rgbd rgb2mask d2mask d2rgb oracle wrinkle; do
    for f in "$results/$bank/$stem".json.gz "$results/$bank/$stem"-fm.json.gz "$results/$bank/$stem"-s*.json.gz; do
      [ -f "$f" ] && files+=("$f")
    done
  done
  for f in "$results/$bank"/*.json.gz; do [[ -f "$f" && " ${files[*]} " != *" $f "* ]] && files+=("$f"); done
  [ "${#files[@]}" -gt 0 ] || continue
  clothflat report --by-tier --paired --paper "${files[@]}" --out "$out/report-$bank" > /dev/null
  for twin in "$results/$bank"/*-fm.json.gz; do  # the second finding: each -fm row against its env-mask twin
    [ -f "$twin" ] && [ -f "${twin%-fm.json.gz}.json.gz" ] && clothflat report --paired "${twin%-fm.json.gz}.json.gz" \
      "$twin" --out "$out/report-$bank-$(basename "$twin" .json.gz)" > /dev/null
  done
done
echo "tables: $out/report-v2-eval/report.md, $out/report-v2-heldout/report.md and $out/report-*-fm/report.md"
