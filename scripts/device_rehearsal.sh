#!/usr/bin/env bash
# Rehearse the GPU machine's run on this CPU: a fresh virtual environment holding only what that machine's
# Python holds (the `device` lines of scripts/device_wheels.txt, at clothflat's installed versions), then
# scripts/gpu_run.sh end to end with a tiny budget, the wheels rebuilt from .whlpack/ and installed with --no-index, and the
# whole run in a network namespace of its own (no network at all) where `unshare -n` is allowed.
#   scripts/device_rehearsal.sh [OUT=outputs/device-rehearsal]
# The stand-in is built once (VENV, default /tmp/devicesim; pip's index, the only step with network);
# .whlpack/ and .gl/ are made by scripts/device_wheels.sh when absent. Tiny settings: recipe tiny scaled to 4 episodes,
# policies/cpu-tiny.json capped at TRAIN_STEPS [4] updates within a 1-minute budget (planner 100 x 3),
# 2 evaluation episodes of 3 steps, and measurements at toy sizes. Every process runs at nice 19 with one
# thread (this machine is shared).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
out="${1:-outputs/device-rehearsal}"; venv="${VENV:-/tmp/devicesim}"
began=$(date +%s)
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

if [ ! -f "$venv/.device-set" ]; then
  echo "== building the stand-in environment $venv"
  python_for_venv=$("$(pyenv root 2>/dev/null)/versions/3.12.1/bin/python" -c 'import sys; print(sys.executable)' \
    2>/dev/null || command -v python3.12)
  nice -n 19 "$python_for_venv" -m venv --clear "$venv"
  constraints=$(mktemp)  # clothflat's environment pins the versions of their own requirements too
  "$root/.venv/bin/python" -m pip freeze --exclude-editable 2>/dev/null | grep -v '^clothflat' > "$constraints" || true
  nice -n 19 "$venv/bin/python" -m pip install -q --no-compile -c "$constraints" \
    $(awk '$1 == "device" {print $2}' scripts/device_wheels.txt)
  rm -f "$constraints"
  touch "$venv/.device-set"
fi
"$venv/bin/python" -P -c 'import importlib.util as u, sys; bad = [m for m in ("lerobot", "mujoco", "datasets", "gymnasium",
"draccus", "av", "ray", "rerun") if u.find_spec(m)]; sys.exit(f"stand-in holds {bad}" if bad else 0)'
# the run installs from the packed form and unpacks the GL loaders (here aside, into GL_ROOT, not into /)
{ [ -f .whlpack/wheels.tar.xz ] && ls .gl/*.deb >/dev/null 2>&1; } || scripts/device_wheels.sh

echo "== rehearsal: scripts/gpu_run.sh on CPU in $venv"
rm -rf "$out" /tmp/devicesim-site /tmp/devicesim-run /tmp/devicesim-gl
mkdir -p "$out"
isolate=(); unshare -n true 2>/dev/null && isolate=(unshare -n)
[ ${#isolate[@]} -gt 0 ] && echo "no network: unshare -n" || echo "warning: unshare -n not allowed, network stays up"
env -u PIP_FIND_LINKS PIP_CONFIG_FILE=/dev/null PIP_NO_INDEX=1 PATH="$venv/bin:$PATH" PYTHON="$venv/bin/python" \
  OUT="$out" SITE=/tmp/devicesim-site WORK=/tmp/devicesim-run GL_ROOT=/tmp/devicesim-gl CONFIG=policies/cpu-tiny.json GEN_EPISODES=4 DEADLINE_S=100000 \
  EVAL_EPISODES=2 EVAL_STEPS=3 EVAL_WORKERS=1 \
  BENCH_BATCH=2 BENCH_LEN=4 BENCH_UPDATES=1 BENCH_POP=200 BENCH_ITERS=5 BENCH_REPEATS=1 \
  nice -n 19 "${isolate[@]}" bash scripts/gpu_run.sh 1 tiny --steps="${TRAIN_STEPS:-4}" --save_freq=1000000 \
    --policy.population=100 --policy.iterations=3
egl=$(find /tmp/devicesim-gl -name 'libEGL.so.1' | head -1)
[ -n "$egl" ] || { echo "the carried GL loaders hold no libEGL.so.1" >&2; exit 1; }
echo "GL loaders unpacked aside: $egl"
echo "== rehearsal done in $(( $(date +%s) - began )) s: $(ls "$out" | wc -l) files in $out"
ls -la "$out"
