#!/usr/bin/env bash
# The scripted experts on the 100 eval states of each physics' own bank, 20 steps, one core, then one report
# per physics (NC / NI per tier at steps 5, 10, 20): the experts table of docs/physics-v2.md.
# Usage: experiments/experts_by_physics.sh [OUT=outputs/experts] [PHYSICS="v2 v1"] [POLICIES="oracle ..."]
set -euo pipefail
source "$(dirname "$0")/../scripts/venv.sh"
out="${1:-outputs/experts}"
physics="${2:-v2 v1}"
policies="${3:-oracle noisy-oracle corner wrinkle random mask-random}"
export OMP_NUM_THREADS=1
for p in $physics; do
  for policy in $policies; do
    [ -f "$out/$p/$policy/result.json" ] && continue  # done in an earlier run
    clothflat eval --policy "$policy" --physics "$p" --steps 20 --workers 1 --out "$out/$p/$policy"
  done
  results=()
  for policy in $policies; do results+=("$out/$p/$policy/result.json"); done
  clothflat report "${results[@]}" --paper --out "$out/$p"
done
# every physics in one table per step, the paper's layout (the do-nothing row is the first physics')
all=()
for p in $physics; do for policy in $policies; do all+=("$out/$p/$policy/result.json"); done; done
clothflat report "${all[@]}" --by-tier --paper > "$out/by_tier.md"
