#!/usr/bin/env bash
# The test suite (slow end-to-end tests run in their tiny CI variants; add `-m slow` for the full ones), in
# CLOTHFLAT_TEST_WORKERS processes (default 2, the CI machine's cores; 0 runs in this one); tests that start
# Ray clusters share one worker (`xdist_group("ray")`), so clusters start one at a time.
set -euo pipefail
source "$(dirname "$0")/venv.sh"
workers="${CLOTHFLAT_TEST_WORKERS:-2}"
# one torch thread per worker process: two workers with torch's default (a thread per core) each ran the
# suite's planning tests 8x slower on 2 cores
if [ "$workers" -gt 1 ]; then export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"; fi
python -m pytest -n "$workers" --dist loadgroup "$@"
