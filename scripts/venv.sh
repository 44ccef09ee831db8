#!/usr/bin/env bash
# Create or reuse the project's virtual environment (.venv, Python 3.12) and install clothflat into it.
# Usage: source scripts/venv.sh     (installs clothflat with its test extra; reinstalls only when
# pyproject.toml changed since the last install)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

find_python() {
  for cand in "${PYTHON:-}" python3.12 "$(pyenv root 2>/dev/null)/versions/3.12.1/bin/python" python3; do
    [ -n "$cand" ] && command -v "$cand" >/dev/null 2>&1 || continue
    if "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; then
      echo "$cand"; return 0
    fi
  done
  echo "clothflat needs Python 3.12 (set PYTHON=/path/to/python3.12)" >&2
  return 1
}

if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so'; then
  echo "installing Mesa EGL for headless MuJoCo rendering" >&2
  (apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri) >&2 || echo "could not install libEGL" >&2
fi

# No pip cache: torch's CUDA build is GBs, and a cached copy beside the installed one has filled a CI disk.
export PIP_NO_CACHE_DIR=1
venv="$root/.venv"
if [ ! -x "$venv/bin/python" ]; then
  "$(find_python)" -m venv "$venv"
  "$venv/bin/python" -m pip install -q --upgrade pip
fi
# The wheels carried to the GPU machine (scripts/device_wheels.txt, `carry` lines) pin their versions here
# too, so that a new release of a transitive dependency cannot make the two environments drift apart.
constraints="$venv/.clothflat-constraints.txt"
awk '$1 == "carry" {print $2}' "$root/scripts/device_wheels.txt" > "$constraints"
stamp="$venv/.clothflat-installed"
want="$(cat "$root/pyproject.toml" "$constraints" | sha256sum | cut -c1-16)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  "$venv/bin/python" -m pip install -q -e "$root[test]" -c "$constraints"
  echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
