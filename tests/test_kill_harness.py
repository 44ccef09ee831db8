"""benchmarks/bench_kill.py at CI size: `dataset push` and `dataset pull` SIGKILLed at 2 random moments each
lose nothing; the slow variant kills every command (generate, train, eval too)."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def harness():
    spec = importlib.util.spec_from_file_location("bench_kill", ROOT / "benchmarks" / "bench_kill.py")
    module = sys.modules["bench_kill"] = importlib.util.module_from_spec(spec)  # dataclasses look it up
    spec.loader.exec_module(module)
    return module


def counts(rows: list[dict]) -> list[tuple]:
    return [(r["command"], r["tried"], r["identical"], r["lost"]) for r in rows]


def test_killed_push_and_pull_leave_the_old_or_the_new_version(dataset, tmp_path):
    rows = harness().run(["push", "pull"], kills=2, seed=0, work=tmp_path, dataset=dataset)
    assert counts(rows) == [("push", 2, 2, 0), ("pull", 2, 2, 0)], rows
    assert "| push |" in harness().table(rows)


@pytest.mark.slow
def test_every_killed_command_resumes_to_the_unbroken_result(dataset, tmp_path):
    kill = harness()
    rows = kill.run([c.name for c in kill.COMMANDS], kills=2, seed=1, work=tmp_path, dataset=dataset)
    assert counts(rows) == [(c.name, 2, 2, 0) for c in kill.COMMANDS], rows
