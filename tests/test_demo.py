import numpy as np
import pytest

from clothflat.demo import pick_states, run_demo
from clothflat.env import load_states


def test_tiny_demo_writes_plots_and_starts_from_the_bank_nc(tmp_path):
    results = run_demo(tmp_path, episodes_per_tier=1, steps=2)
    bank = load_states("eval")
    start = bank.initial_nc[pick_states(bank, 1)]
    for name, nc in results.items():
        assert nc.shape == (5, 3)
        assert np.allclose(nc[:, 0], start)
        assert ((nc >= 0) & (nc <= 1)).all()
    for name in ("nc_per_step.png", "frames_random.png", "frames_corner-pull.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.slow
def test_full_demo_corner_pulling_beats_random(tmp_path):
    results = run_demo(tmp_path, episodes_per_tier=2, steps=10)
    assert results["corner-pull"][:, -1].mean() > results["random"][:, -1].mean() + 0.1
