"""experiments/baselines_v3.sh: the chosen rows train each run they need once (a second seed's labels marked),
scripted rows train nothing, and an unknown row is refused by name before any work."""

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "baselines_v3.sh"


def _plan(rows: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True,
                          env={**os.environ, "ROWS": rows, "PLAN": "1", **env})


def test_rows_train_each_run_once_and_scripted_rows_none():
    done = _plan("IQL IQL-nomask SLAC-CMP Wrinkle", SEED="1", STEPS="100")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    trains = [line for line in lines if line.startswith("train ")]
    assert trains == ["train iql-s1: iql-cpu --steps=100 --seed=1",
                      "train slac-fair-s1: slac-cpu --policy.terminal_at_stop=true --policy.mask_pick=true "
                      "--steps=100 --seed=1"]
    evaluations = [line.split(":")[0] for line in lines if line.startswith("evaluate ")]
    assert evaluations == ["evaluate IQL-s1", "evaluate IQL-nomask-s1", "evaluate SLAC-CMP-s1", "evaluate Wrinkle-s1"]
    assert "iql (mask_pick=false)" in lines[3] and "slac-fair (controller=cem)" in lines[4]


def test_an_unknown_row_is_refused_by_name():
    done = _plan("IQL Dreamer-X")
    assert done.returncode == 2 and "unknown row 'Dreamer-X'" in done.stderr and not done.stdout
