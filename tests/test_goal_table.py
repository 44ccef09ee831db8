"""experiments/goal_table.py: a tier counts as beaten only where its mean NC at the step is above the same
states' initial NC, and the paired difference reads only the states both results evaluated."""

import importlib.util
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location(
    "goal_table", Path(__file__).resolve().parents[1] / "experiments" / "goal_table.py")
goal = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(goal)


def _result(label, episodes):
    return {"label": label, "config": {"bank_hash": "h"},
            "episodes": [{"bank_index": i, "tier": t, "nc": nc} for i, t, nc in episodes]}


def test_a_tier_is_beaten_only_above_the_initial_nc_of_its_own_states():
    result = _result("r", [(0, 0, [0.97, 0.90]), (1, 1, [0.70, 0.80]), (2, 1, [0.80, 0.65]),
                           (3, 2, [0.60, 0.60]), (4, 3, [0.40, 0.50])])
    above, not_above = goal.tiers_against_nothing(result, step=1)
    assert above == [3] and not_above == [1, 2]  # tier 1: 0.725 against 0.75; tier 2 level; tier 0 not counted
    cells = goal.bank_cells(result, result, step=1)
    assert cells[0] == "5" and cells[2] == "1/3 (not 1, 2)" and cells[3] == "+0.000 ± 0.000"


def test_the_paired_difference_reads_only_shared_states():
    base = _result("base", [(0, 1, [0.5, 0.6]), (1, 1, [0.5, 0.7]), (2, 1, [0.5, 0.9])])
    row = _result("row", [(0, 1, [0.5, 0.8]), (1, 1, [0.5, 0.8]), (7, 1, [0.5, 0.1])])
    assert goal.paired(row, base, step=1) == "+0.150 ± 0.050"
    assert goal.paired(_result("one", [(0, 1, [0.5, 0.8])]), base, step=1) == "-"
    assert goal.bank_cells(None, base, step=1) == ("-",) * 4
    assert float(goal.paired(row, base, step=1).split()[0]) == pytest.approx(0.15)
