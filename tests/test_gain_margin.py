"""experiments/gain_margin.py: a margin keeps the moves whose predicted gain reaches it, the per-state mean
counts held-back moves, stops and untouched states as 0, and the correlation reads only the moves made."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

SPEC = importlib.util.spec_from_file_location(
    "gain_margin", Path(__file__).resolve().parents[1] / "experiments" / "gain_margin.py")
screen = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(screen)


def test_a_margin_keeps_the_moves_whose_predicted_gain_reaches_it():
    gains = np.array([-0.02, 0.0, 0.03, 0.1])  # the first stopped: its true change is the stop's 0
    changes = np.array([0.0, -0.2, 0.1, 0.3])
    rows = screen.margin_rows(gains, changes, unplanned=1, margins=[0.0, 0.05, 0.5])
    assert rows[0] == ("0", "3", "+0.067", "+0.040")  # (-0.2 + 0.1 + 0.3) / 5 states
    assert rows[1] == ("0.05", "1", "+0.300", "+0.060")
    assert rows[2] == ("0.5", "0", "-", "+0.000")


def test_the_summary_correlates_only_the_moves_made():
    gains = np.array([-0.5, 0.01, 0.02, 0.03, 0.04])
    changes = np.array([9.0, 0.4, 0.3, 0.2, 0.1])  # a perfect inverse ranking among the four moves
    text = screen.summary(gains, changes, unplanned=2)
    assert "7 crumpled states, 2 left alone" in text and "1 stopped" in text and "4 moves made: -1.000" in text
    assert screen.spearman(np.arange(5.0), np.arange(5.0) ** 2) == pytest.approx(1.0)
