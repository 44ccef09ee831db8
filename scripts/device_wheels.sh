#!/usr/bin/env bash
# Download, here, the wheels clothflat needs on the GPU machine (Python 3.12, x86-64, no network) on top of
# what its Python already holds: the `carry` lines of scripts/device_wheels.txt.
#   scripts/device_wheels.sh [--print] [DIR=.whl]
# --print    only print the wheel list (NAME==VERSION, one a line) and exit
# DIR is git-ignored (/.whl/ in .gitignore). Also packs them into .whlpack/wheels.tar.xz (PACK), the folder
# to name in the device call's `carry`, and downloads the EGL/OpenGL loaders (the `gl` lines, Debian
# packages for x86-64) into .gl/ (GL, git-ignored) with apt-get where this machine has it: the device README
# has MuJoCo's EGL rendering run there with them, and gpu_run.sh unpacks them first. Prints the sizes.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
list="$root/scripts/device_wheels.txt"
print_only=0; dir=""
for arg in "$@"; do
  case "$arg" in
    --print) print_only=1 ;;
    -*) echo "unknown option $arg" >&2; exit 2 ;;
    *) dir="$arg" ;;
  esac
done
dir="${dir:-$root/.whl}"

carry=($(awk '$1 == "carry" {print $2}' "$list"))
gl_debs=($(awk '$1 == "gl" {print $2}' "$list"))
if [ "$print_only" = 1 ]; then printf '%s\n' "${carry[@]}"; exit 0; fi

pick_python() {  # any Python with pip will do: the downloads name the target interpreter and platform
  for cand in "${PYTHON:-}" "$root/.venv/bin/python" python3; do
    [ -n "$cand" ] && "$cand" -m pip --version >/dev/null 2>&1 && { echo "$cand"; return; }
  done
  echo "no Python with pip found (set PYTHON)" >&2; exit 1
}
py="$(pick_python)"
mkdir -p "$dir"
rm -f "$dir"/*.whl  # one version of each: two stop the whole install there
platforms=()
for p in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 manylinux1_x86_64; do
  platforms+=(--platform "$p")
done
OMP_NUM_THREADS=1 nice -n 19 "$py" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
  --implementation cp "${platforms[@]}" -d "$dir" "${carry[@]}" 2> >(grep -v 'is ignored: it is neither' >&2)

count=$(ls "$dir"/*.whl | wc -l)
expected=${#carry[@]}
[ "$count" = "$expected" ] || { echo "expected $expected wheels in $dir, found $count" >&2; exit 1; }
echo "$count wheels in $dir: $(du -ch "$dir"/*.whl | tail -1 | cut -f1) ($(du -cb "$dir"/*.whl | tail -1 | cut -f1) bytes)"
# What travels: the wheels' files as one xz archive in PACK (default .whlpack beside DIR, git-ignored),
# a third of their size off; gpu_run.sh rebuilds the wheels from it before pip installs them.
pack="${PACK:-$(dirname "$dir")/.whlpack}"
nice -n 19 "$py" "$root/scripts/wheel_pack.py" pack "$dir" "$pack"
echo "carry $pack: $(du -h "$pack/wheels.tar.xz" | cut -f1) ($(stat -c %s "$pack/wheels.tar.xz") bytes)"

gl="${GL:-$(dirname "$dir")/.gl}"
if command -v apt-get >/dev/null 2>&1; then
  lists=$(mktemp -d); mkdir -p "$gl" "$lists/partial"; rm -f "$gl"/*.deb
  apt_opts=(-q -oAPT::Architecture=amd64 -oAPT::Architectures=amd64 "-oDir::State::Lists=$lists" -oDebug::NoLocking=1)
  if apt-get "${apt_opts[@]}" update >/dev/null 2>&1 \
     && (cd "$gl" && apt-get "${apt_opts[@]}" download "${gl_debs[@]}" >/dev/null 2>&1); then
    echo "carry $gl: ${#gl_debs[@]} GL loader packages, $(du -ch "$gl"/*.deb | tail -1 | cut -f1)"
  else
    echo "warning: apt-get could not download ${gl_debs[*]} into $gl: the run relies on the machine's own libEGL" >&2
  fi
  rm -rf "$lists"
else
  echo "warning: no apt-get here: ${gl_debs[*]} not downloaded; the run relies on the machine's own libEGL" >&2
fi
