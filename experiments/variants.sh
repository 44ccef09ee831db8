#!/usr/bin/env bash
# The paper's Table 2 at CPU scale (docs/variants.md). Trains each input/output variant's preset
# (policies/<variant>-cpu.json) on the same data for the same number of updates, two at a time, one core each;
# evaluates each with ClothMaskPick-MPC on the environment's mask, and the mask-decoding variants also on their
# own decoded mask (the -fm rows), on the eval bank and on the held-out bank (seed 2027); then writes the tables.
#   experiments/variants.sh [VARIANT[:SEED] ...]     (default: the six variants, seed 0)
# Environment: OUT (outputs/variants), DATA and SIBLINGS (the v2 learning data, generated when missing),
# STEPS (8280: the updates the learning bar's 60 minutes gave RGB2Mask on an undisturbed core), EPISODES
# (states per bank, default all 100).
# A run is trained into $OUT/runs/<variant>-s<seed> and a row evaluated into $OUT/<bank>/<row>/result.json;
# each is skipped when it exists (a run cut short is resumed), so a rerun continues where an earlier one
# stopped; a run made elsewhere joins the table when linked there (ln -s ../../v3train/d2d-s0 outputs/variants/runs/d2d-s0).
set -euo pipefail
out="${OUT:-outputs/variants}"; data="${DATA:-datasets/generated/small-half-v2}"
siblings="${SIBLINGS:-datasets/generated/siblings-v2.1}"; steps="${STEPS:-8280}"
heldout="$out/heldout-v2.npz"
read -ra runs <<< "${*:-rgb2mask d2d rgb2rgb rgbd2rgbd d2mask d2rgb}"
source "$(dirname "$0")/../scripts/venv.sh"
export OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
source "$(dirname "$0")/datasets.sh"
ensure_datasets "$data" "$siblings"
cache_datasets "$data" "$siblings"
mkdir -p "$out/runs"
[ -f "$heldout" ] || clothflat states build --physics v2 --seed 2027 --count 500 --eval-count 100 --out "$heldout"

parse_run() {  # VARIANT[:SEED] -> variant, seed and the run's name VARIANT-sSEED
  variant="${1%%:*}"; seed=0; [[ "$1" == *:* ]] && seed="${1#*:}"; name="$variant-s$seed"
}
slot() { while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n || true; done; }  # at most two jobs at a time
for run in "${runs[@]}"; do
  parse_run "$run"; dir="$out/runs/$name"
  [ -f "policies/$variant-cpu.json" ] || { echo "no preset policies/$variant-cpu.json for '$run'" >&2; exit 2; }
  resume=()
  if [ -e "$dir/checkpoints/last" ]; then  # done, or interrupted: then it continues, bit-identically
    [ "$((10#$(basename "$(readlink -f "$dir/checkpoints/last")")))" -ge "$steps" ] && continue
    resume=(--resume=true)
  fi
  slot
  clothflat train --config_path="policies/$variant-cpu.json" --dataset.root="$data" --siblings_root="$siblings" \
    --output_dir="$dir" --seed="$seed" --steps="$steps" --time_budget_s=0 "${resume[@]}" >> "$dir.train.log" 2>&1 &
done
wait

evaluate() {  # bank row label checkpoint [planner overrides]
  local dir="$out/$1/$2" states=eval extra=()
  [ "$1" = v2-heldout ] && states="$heldout:eval"
  [ -n "${5:-}" ] && extra=(--planner "$5")
  [ -f "$dir/result.json" ] && return 0
  mkdir -p "$dir"
  clothflat eval --policy "$4" --states "$states" ${EPISODES:+--episodes "$EPISODES"} --steps 20 --workers 1 \
    --label "$3" --out "$dir" "${extra[@]}" > "$dir/eval.log" 2>&1 || echo "evaluation $1/$2 failed: see $dir/eval.log"
}
label() {  # the paper's name of a variant: rgb2mask -> RGB2Mask, d2d -> D2D
  sed -e 's/rgbd/RGBD/g; s/rgb/RGB/g; s/mask/Mask/g; s/^d/D/; s/2d$/2D/' <<< "$1"
}
for bank in v2-eval v2-heldout; do
  for run in "${runs[@]}"; do
    parse_run "$run"; row="${name%-s0}"; ckpt="$out/runs/$name/checkpoints/last"
    slot
    evaluate "$bank" "$row" "$(label "$variant")${row#"$variant"}" "$ckpt" &
    if [[ "$variant" == *2mask ]]; then
      slot
      evaluate "$bank" "$row-fm" "$(label "$variant")-fm${row#"$variant"}" "$ckpt" mask_source=model &
    fi
  done
  wait
  for expert in oracle wrinkle; do evaluate "$bank" "$expert" "$expert" "$expert"; done
done

for bank in v2-eval v2-heldout; do  # D2D first: every other row's paired difference from it (the first finding)
  rows=()
  for f in "$out/$bank"/d2d/result.json "$out/$bank"/*/result.json; do
    [[ -f "$f" && " ${rows[*]} " != *" $f "* ]] && rows+=("$f")
  done
  [ "${#rows[@]}" -gt 0 ] || continue
  clothflat report --by-tier --paired --paper "${rows[@]}" --out "$out/report-$bank" > /dev/null
  for twin in "$out/$bank"/*-fm; do  # the second finding: each -fm row against its env-mask twin
    [ -f "$twin/result.json" ] && [ -f "${twin%-fm}/result.json" ] && clothflat report --paired \
      "${twin%-fm}/result.json" "$twin/result.json" --out "$out/report-$bank-$(basename "$twin")" > /dev/null
  done
done
echo "tables: $out/report-v2-eval/report.md, $out/report-v2-heldout/report.md and $out/report-*-fm/report.md"
