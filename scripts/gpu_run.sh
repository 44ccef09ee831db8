#!/usr/bin/env bash
# The GPU machine's run, as it is (Python 3.12 with torch, no network): install the carried wheels (.whlpack/
# or .whl/, from scripts/device_wheels.sh) with --no-index into a target folder, put clothflat on PYTHONPATH without
# building anything, measure the two GPU figures, generate a dataset on all cores, train the CPU-bar recipe
# (policies/cpu-small.json) on CUDA within a minutes budget, evaluate ClothMaskPick-MPC, MPC-CEM, the oracle
# and doing nothing, and write at most 8 files flat into OUT. One command of at most 10 minutes in all.
#   scripts/gpu_run.sh [TRAIN_MINUTES=3] [RECIPE=small] [TRAIN FLAGS...]
# OUT ($OUT where the device tool sets it, else outputs/gpu-run) receives report.md, bench.json, run.log,
# train_log.jsonl (lerobot_train.log for a stock preset) and result-<label>.json for each row (four by default;
# more than two ROWS go past the device's 8 returned files). Everything else stays in WORK.
# Environment (defaults in brackets):
#   GEN_EPISODES [500]    generate at most this many episodes: a larger recipe's groups are scaled down
#   DATASET               use this generated dataset instead of generating (one that travels, say)
#   CONFIG [policies/cpu-small.json]   the training preset; TRAIN FLAGS override it. A baseline's preset
#                         (policies/<name>.json, the authors' sizes) trains that baseline
#   ROWS ["ClothMaskPick-MPC:mask_source=env MPC-CEM:mask_source=none"]   the trained model's evaluation rows,
#                         LABEL:PLANNER each (PLANNER: KEY=VALUE,KEY=VALUE or empty), e.g. for Dreamer
#                         "Dreamer-N: Dreamer-N-CMP:controller=cem"; the oracle and doing nothing are always rows
#   STEPS                 train this many updates instead of the time budget (stock LeRobot presets, TD-MPC
#                         and BC-ACT, take only this: lerobot-train has no time budget)
#   EVAL_EPISODES [all]   bank states per evaluation; EVAL_STEPS [20]; EVAL_WORKERS [nproc/4 per row]
#   BENCH [1]             0 skips the measurements; BENCH_BATCH x BENCH_LEN [50 x 50] bf16 updates,
#                         BENCH_UPDATES [5]; planner BENCH_POP x BENCH_ITERS [5000 x 100], BENCH_REPEATS [2]
#   DEADLINE_S [560]      the training budget is cut so that, after it, EVAL_RESERVE_S [150] remain
#   SITE [/tmp/site], WORK [/tmp/clothflat-run], PYTHON [python3]
#   GL_ROOT [/]           where the carried GL loaders (.gl/*.deb) are unpacked (the rehearsal unpacks them aside)
set -euo pipefail
began=$(date +%s)
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
minutes="${1:-3}"; recipe="${2:-small}"
shift $(($# < 2 ? $# : 2))
out="${OUT:-$repo/outputs/gpu-run}"; work="${WORK:-/tmp/clothflat-run}"; site="${SITE:-/tmp/site}"
py="${PYTHON:-python3}"
mkdir -p "$out" "$work"
exec > >(tee -a "$out/run.log") 2>&1
stage() { echo "== [$(( $(date +%s) - began )) s] $*"; }

stage "install"
gl_root="${GL_ROOT:-/}"
if ls .gl/*.deb >/dev/null 2>&1; then  # carried GL loaders (scripts/device_wheels.sh; device README)
  for f in .gl/*.deb; do dpkg -x "$f" "$gl_root"; done
  [ "$gl_root" = / ] && ldconfig
  echo "unpacked $(ls .gl/*.deb | wc -l) GL loader packages into $gl_root"
fi
nvidia_egl=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json  # where the driver is mounted (device README)
if [ -z "${__EGL_VENDOR_LIBRARY_FILENAMES:-}" ] && [ -f "$nvidia_egl" ] \
   && ! ls /usr/share/glvnd/egl_vendor.d/*nvidia*.json >/dev/null 2>&1; then
  export __EGL_VENDOR_LIBRARY_FILENAMES="$nvidia_egl"; echo "EGL vendor: $nvidia_egl"
fi
wheels=.whl
if [ -f .whlpack/wheels.tar.xz ]; then  # the packed form that travels (scripts/wheel_pack.py)
  wheels="$work/wheels"; rm -rf "$wheels"
  "$py" scripts/wheel_pack.py unpack .whlpack/wheels.tar.xz "$wheels"
fi
if ls "$wheels"/*.whl >/dev/null 2>&1; then
  "$py" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" "$wheels"/*.whl
  export PYTHONPATH="$site:$repo${PYTHONPATH:+:$PYTHONPATH}"
else
  echo "no .whlpack/ or .whl/ here: using what $py already imports (scripts/device_wheels.sh makes them)"
  export PYTHONPATH="$repo${PYTHONPATH:+:$PYTHONPATH}"
fi
export MUJOCO_GL=egl PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 TOKENIZERS_PARALLELISM=false
cf() { "$py" -m clothflat.cli "$@"; }
"$py" -c 'import clothflat, lerobot, mujoco, datasets, gymnasium, torch; print("imports ok: torch", torch.__version__)'
# Fail in seconds, not after the training, where MuJoCo cannot render headless here
"$py" -c 'from clothflat.env import ClothFlattenEnv
env = ClothFlattenEnv(); obs, _ = env.reset(seed=0); env.close()
print("render ok: rgb", obs["rgb"].shape, "with", int(obs["mask"].sum()), "cloth pixels")' \
  || { echo "MuJoCo cannot render with MUJOCO_GL=egl here: carry .gl (scripts/device_wheels.sh makes it)"; exit 3; }
nvidia-smi -L 2>/dev/null || echo "no nvidia-smi"
device=$("$py" -c 'import torch; print("cuda" if torch.cuda.is_available() else "cpu")')
cores=$(env -u OMP_NUM_THREADS nproc)  # nproc heeds OMP_NUM_THREADS
echo "device $device, $cores cores"

if [ "${BENCH:-1}" = 1 ]; then
  stage "measure: bf16 updates/s at ${BENCH_BATCH:-50} x ${BENCH_LEN:-50}, planner ms/action at ${BENCH_POP:-5000} x ${BENCH_ITERS:-100}"
  DEVICE="$device" BENCH_JSON="$out/bench.json" "$py" - <<'EOF'
"""The same code paths as benchmarks/bench_train.py (policy.forward + backward + Adam; the default, paper-size
model) and benchmarks/bench_planner.py ("ours, all iterations": select_action, stop rule off), on DEVICE."""
import json, os, time

import torch

from clothflat.data.lerobot_io import IMAGE_FEATURE, observation_to_lerobot
from clothflat.env import ClothFlattenEnv
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy

device = os.environ["DEVICE"]
env = lambda k, d: int(os.environ.get(k, d))
batch, length, updates = env("BENCH_BATCH", 50), env("BENCH_LEN", 50), env("BENCH_UPDATES", 5)
population, iterations, repeats = env("BENCH_POP", 5000), env("BENCH_ITERS", 100), env("BENCH_REPEATS", 2)
sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
result = {"device": torch.cuda.get_device_name() if device == "cuda" else "cpu", "torch": torch.__version__}

torch.manual_seed(0)
policy = PlaNetClothPickPolicy(PlaNetClothPickConfig(use_amp=True, sequence_length=length, device=device)).to(device)
data = {IMAGE_FEATURE["rgb"]: torch.rand(batch, length, 3, 64, 64), "action": torch.rand(batch, length, 4) * 2 - 1,
        "next.reward": torch.rand(batch, length), "observation.nc": torch.rand(batch, length),
        IMAGE_FEATURE["mask"]: (torch.rand(batch, length, 1, 64, 64) > 0.5).float()}
data = {k: v.to(device) for k, v in data.items()}
optimizer = torch.optim.Adam(policy.parameters(), lr=1e-4)
policy.train()
for i in range(updates + 1):  # the first is warm-up
    if i == 1:
        sync(); t0 = time.perf_counter()
    with torch.autocast(torch.device(device).type, dtype=torch.bfloat16):
        loss, _ = policy.forward(data)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
sync()
per = (time.perf_counter() - t0) / updates
result["train"] = {"batch": batch, "sequence": length, "dtype": "bf16", "updates": updates,
                   "updates_per_s": round(1 / per, 3), "s_per_update": round(per, 4)}
if device == "cuda":
    result["train"]["peak_gib"] = round(torch.cuda.max_memory_allocated() / 2**30, 2)
print(f"train: {1 / per:.2f} updates/s at {batch} x {length} bf16 ({per * 1000:.0f} ms each)")
del policy, optimizer, data

cloth = ClothFlattenEnv()
obs, _ = cloth.reset(seed=3)
cloth.close()
obs_batch = observation_to_lerobot(obs)
result["planner"] = {"population": population, "iterations": iterations}
for dtype in ("fp32", "bf16"):
    torch.manual_seed(0)
    planner = PlaNetClothPickPolicy(PlaNetClothPickConfig(device=device, population=population,
                                    iterations=iterations, planner_dtype=dtype, planner_stop_std=0.0)).to(device).eval()
    times = []
    for _ in range(repeats + 1):  # the first is warm-up
        planner.reset()
        sync(); t0 = time.perf_counter()
        with torch.no_grad():
            planner.select_action(obs_batch)
        sync(); times.append(time.perf_counter() - t0)
    best = min(times[1:])
    result["planner"][f"ms_per_action_{dtype}"] = round(best * 1000, 1)
    print(f"ClothMaskPick-MPC {population} x {iterations} {dtype}: {best * 1000:.1f} ms per action "
          f"({len(planner.last_plan_trace)} iterations run)")
with open(os.environ["BENCH_JSON"], "w") as f:
    json.dump(result, f, indent=1)
EOF
fi

if [ -n "${DATASET:-}" ]; then
  data="$DATASET"; stage "dataset: $data (given)"
else
  data="$work/dataset"
  recipe_file="$work/recipe.yaml"
  GEN_EPISODES="${GEN_EPISODES:-500}" "$py" - "$recipe" "$recipe_file" <<'EOF'
"""RECIPE (a file or a name in datasets/) written to OUT, its groups scaled to at most GEN_EPISODES."""
import os, sys
from pathlib import Path

import yaml

name, out = sys.argv[1], Path(sys.argv[2])
path = Path(name) if Path(name).is_file() else Path("datasets") / f"{name}.yaml"
recipe = yaml.safe_load(path.read_text())
total, cap = sum(g["episodes"] for g in recipe["groups"]), int(os.environ["GEN_EPISODES"])
if total > cap:
    for g in recipe["groups"]:
        g["episodes"] = max(1, round(g["episodes"] * cap / total))
    recipe["name"] = f"{recipe['name']}-{cap}"
    recipe["description"] = f"{recipe.get('description', '')} Scaled to {cap} episodes by scripts/gpu_run.sh."
    recipe["test_episodes"] = min(recipe.get("test_episodes", 0), max(1, cap // 20))
out.write_text(yaml.safe_dump(recipe, sort_keys=False))
print(f"recipe {recipe['name']}: {sum(g['episodes'] for g in recipe['groups'])} episodes of {recipe['steps']} steps")
EOF
  stage "generate on $cores workers"
  OMP_NUM_THREADS=1 cf generate "$recipe_file" --out "$data" --workers "$cores" --resume
fi

deadline="${DEADLINE_S:-560}"; reserve="${EVAL_RESERVE_S:-150}"
budget=$(( minutes * 60 )); left=$(( deadline - reserve - ($(date +%s) - began) ))
[ "$budget" -le "$left" ] || budget=$(( left > 30 ? left : 30 ))
train="$work/train"
length=(--time_budget_s="$budget"); [ -n "${STEPS:-}" ] && length=(--steps="$STEPS")
stage "train ${CONFIG:-policies/cpu-small.json} on $device for ${length[*]}"
cf train --config_path="${CONFIG:-policies/cpu-small.json}" --dataset.root="$data" --output_dir="$train" \
  --policy.device="$device" "${length[@]}" \
  $( [ -e "$train/checkpoints/last" ] && echo --resume=true ) "$@"
ckpt="$train/checkpoints/last"
log="$out/train_log.jsonl"; [ -f "$train/train_log.jsonl" ] || log="$out/lerobot_train.log"  # a stock preset's
cp "$train/$(basename "$log")" "$log"

specs=()
for row in ${ROWS:-ClothMaskPick-MPC:mask_source=env MPC-CEM:mask_source=none}; do
  planner=""; [[ "$row" == *:* ]] && planner="${row#*:}"  # LABEL alone: no planner options
  specs+=("${row%%:*}|$ckpt|$planner")
done
specs+=("oracle|oracle|" "no-op|no-op|")
stage "evaluate (${#specs[@]} rows at once)"
per=$(( cores / ${#specs[@]} > 0 ? cores / ${#specs[@]} : 1 )); workers="${EVAL_WORKERS:-$per}"
episodes=(); [ -n "${EVAL_EPISODES:-}" ] && episodes=(--episodes "$EVAL_EPISODES")
pids=()
for spec in "${specs[@]}"; do
  IFS='|' read -r label policy planner <<< "$spec"
  extra=(); [ "$policy" = "$ckpt" ] && extra=(--device "$device")
  [ -n "$planner" ] && extra+=(--planner ${planner//,/ })
  OMP_NUM_THREADS=2 cf eval --policy "$policy" --label "$label" --steps "${EVAL_STEPS:-20}" "${episodes[@]}" \
    --workers "$workers" --out "$work/results/$label" "${extra[@]}" > "$work/eval-$label.log" 2>&1 &
  pids+=("$!:$label")
done
failed=0
for entry in "${pids[@]}"; do
  wait "${entry%%:*}" || { failed=1; echo "evaluation ${entry#*:} failed:"; tail -20 "$work/eval-${entry#*:}.log"; }
done
for d in "$work"/results/*/; do
  label=$(basename "$d"); [ -f "$d/result.json" ] && cp "$d/result.json" "$out/result-$label.json"
done

stage "report"
cf report "$work"/results/*/result.json --paper --out "$work/report" > /dev/null
{
  cat "$work/report/report.md"
  echo
  echo "### Run"
  echo
  echo "- device: $device ($(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null || echo no GPU)), $cores cores"
  echo "- data: $data ($( [ -n "${DATASET:-}" ] && echo given || echo "generated from $recipe, at most ${GEN_EPISODES:-500} episodes"))"
  echo "- training: ${CONFIG:-policies/cpu-small.json} $*, budget $budget s; last log line: $(tail -1 "$log")"
  echo "- evaluation: ${EVAL_EPISODES:-all} bank states, ${EVAL_STEPS:-20} steps, $workers workers per row"
  [ -f "$out/bench.json" ] && { echo "- measurements:"; echo; echo '```json'; cat "$out/bench.json"; echo; echo '```'; }
  echo
  echo "Wall time $(( $(date +%s) - began )) s, install included."
} > "$out/report.md"
cat "$out/report.md"
stage "done: $(ls "$out" | wc -l) files in $out"
exit "$failed"
