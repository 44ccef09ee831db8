"""experiments/move_stats.py: the figures of a row's moves, checked on a hand-made result."""

import importlib.util
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location(
    "move_stats", Path(__file__).resolve().parents[1] / "experiments" / "move_stats.py")
stats = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(stats)


def test_moves_are_measured_from_the_actions_and_the_nc_they_made():
    episodes = [  # two moves then a stop (the stop's step keeps NC); one move that missed the cloth
        {"nc": [0.5, 0.6, 0.598, 0.598], "actions": [[0.0, 0.0, 0.3, 0.4], [0.2, 0.0, 0.2, 0.0]],
         "mispick": [False, False], "stop": 2},
        {"nc": [0.7, 0.6], "actions": [[-0.2, 0.0, -0.2, 0.6]], "mispick": [True], "stop": None},
    ]
    row = stats.move_stats({"label": "hand", "episodes": episodes})
    label, states, moves, stopped, mispicks, spread, drag, change, raise_, lower, still = row
    assert (label, states, moves, stopped, mispicks) == ("hand", 2, 3, "0.50", "0.33")
    # picks x: 0, 0.2, -0.2 (std 0.163), y: 0, 0, 0 (std 0); drags 0.5, 0, 0.6
    assert float(spread) == pytest.approx((0.163299 + 0.0) / 2, abs=1e-3)
    assert float(drag) == pytest.approx(1.1 / 3, abs=1e-3)
    assert float(change) == pytest.approx((0.1 - 0.002 - 0.1) / 3, abs=1e-4)
    assert (raise_, lower, still) == ("0.33", "0.33", "0.33")


def test_a_row_that_never_moves_has_no_move_figures():
    row = stats.move_stats({"label": "still", "episodes": [{"nc": [0.5, 0.5], "actions": [], "stop": 0}]})
    assert row[:4] == ("still", 1, 0, "1.00") and set(row[4:]) == {"-"}
