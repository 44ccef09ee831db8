"""experiments/critic_probe.py: on-mask and off-mask picks fall where they should with the same drags, a
critic that prefers picks on the cloth is read as such, and the summary's shares count what they say."""

import importlib.util
from pathlib import Path

import numpy as np
import torch

from clothflat.planning import on_mask
from clothflat.policies import PixelSACConfig, PixelSACPolicy

SPEC = importlib.util.spec_from_file_location(
    "critic_probe", Path(__file__).resolve().parents[1] / "experiments" / "critic_probe.py")
probe = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(probe)


def test_drawn_picks_lie_on_and_off_the_mask_with_the_same_drags():
    mask = torch.zeros(16, 16, dtype=torch.bool)
    mask[4:9, 6:12] = True
    drawn = probe.drawn_actions(mask, 40, 0.3, np.random.default_rng(0))
    assert bool(on_mask(drawn["on"][:, :2], mask).all()) and not bool(on_mask(drawn["off"][:, :2], mask).any())
    for actions in drawn.values():
        assert actions.shape == (40, 4) and bool(actions.abs().max() <= 1)
        inside = actions[:, :2].abs().max(1).values <= 0.7  # picks whose places cannot be clipped
        drag = actions[inside, 2:] - actions[inside, :2]
        assert bool(inside.any()) and bool(drag.abs().max() <= 0.3 + 1e-6)


def test_a_critic_that_prefers_the_cloth_is_read_as_such(env):
    torch.manual_seed(0)
    policy = PixelSACPolicy(PixelSACConfig(device="cpu", filters=4, feature_dim=8, hidden=16)).eval()
    obs, info = env.reset(seed=4)
    mask = torch.from_numpy(obs["mask"])

    def q_on_cloth(features, action):  # Q = 1 for a pick on the cloth, 0 off it
        value = on_mask(action[:, :2], mask).float()
        return value, value

    policy.critic.q = q_on_cloth
    row = probe.probe_state(policy, obs, info, 16, 0.4, np.random.default_rng(1), seed=0)
    assert np.all(row["q"]["on"] == 1) and np.all(row["q"]["off"] == 0) and row["q"]["stop"][0] == 0
    assert row["q"]["oracle"][0] == 1  # the oracle picks the cloth
    assert probe.summary([row])[6:8] == ("1.00", "1.00")


def test_the_summary_counts_states():
    rows = [{"q": {"on": np.array([1.0, 2.0]), "off": np.array([3.0]), "stop": np.array([0.0]),
                   "oracle": np.array([1.5]), "actor": np.array([2.0])}, "actor_on_mask": True},
            {"q": {"on": np.array([1.0]), "off": np.array([0.0]), "stop": np.array([4.0]),
                   "oracle": np.array([0.5]), "actor": np.array([0.0])}, "actor_on_mask": False}]
    states, q_on, q_off, q_stop, q_oracle, q_actor, on_off, on_stop, actor_on = probe.summary(rows)
    assert (states, q_on, q_off, q_stop, q_oracle, q_actor) == (2, "+1.250", "+1.500", "+2.000", "+1.000", "+1.000")
    assert (on_off, on_stop, actor_on) == ("0.50", "0.50", "0.50")
