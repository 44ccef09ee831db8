"""Sibling groups: many candidate actions simulated from one stored state, for learning to rank actions.

A sequence episode shows one action per state, but the planner asks which of many actions from one state
is best. A sibling recipe (`siblings:` in the recipe) makes each planned episode one group: the episode's
policy leads from a bank state for a random number of steps (0..`lead_steps`) to a root state; the env's
exact state is saved there and each of `candidates` actions is simulated from it. The candidates are the
oracle's action, `noisy` copies of it with Gaussian noise of `noise` per coordinate, and picks drawn on
the cloth mask with a place either uniform in the image or near the pick (the planner's own sampling).

The LeRobot episode of a group has `candidates + 1` frames: frame 0 is the root observation (zero
action, its NC); frame k >= 1 is the outcome of candidate k taken at the root: its `action` is that
candidate, `next.reward` and `next.mispick` belong to it, `observation.nc` is the NC after it, and
`observation.is_terminal` is true. (Unlike a sequence episode, a frame's action led to it.)
"""

from __future__ import annotations

import numpy as np

from clothflat.data.lerobot_io import EpisodeRecord, lerobot_frame
from clothflat.data.recipe import SiblingSpec
from clothflat.experts import make_policy
from clothflat.experts.geometry import sample_in_mask

LAYOUT = "siblings"
LAYOUT_NOTE = ("each episode is one sibling group of K + 1 frames: frame 0 holds the root observation with a zero "
               "action; frame k >= 1 holds the outcome of candidate action k taken at the root (its action, reward, "
               "mis-pick, the NC after it) with observation.is_terminal = true")
LOCAL_PLACE_STD = 0.4  # a near-pick place: the pick plus this Gaussian step (pixel units)


def candidate_actions(spec: SiblingSpec, obs: dict, info: dict, config,
                      rng: np.random.Generator) -> tuple[np.ndarray, bool]:
    """The (candidates, 4) float32 actions tried at a root: the oracle's, its noisy copies, then mask picks
    whose place is uniform (even k) or the pick plus a Gaussian step (odd k); and whether the oracle's
    action is its stop."""
    oracle = make_policy("oracle", seed=int(rng.integers(2**31)), config=config)
    best = np.asarray(oracle(obs, info), dtype=np.float64)
    actions = [best]
    for _ in range(spec.noisy):
        actions.append(best + rng.normal(0.0, spec.noise, 4))
    mask = np.asarray(obs["mask"])
    for k in range(spec.candidates - 1 - spec.noisy):
        pick = sample_in_mask(mask, rng)
        pick = rng.uniform(-1.0, 1.0, 2) if pick is None else pick
        place = rng.uniform(-1.0, 1.0, 2) if k % 2 == 0 else pick + rng.normal(0.0, LOCAL_PLACE_STD, 2)
        actions.append(np.r_[pick, place])
    return np.clip(np.stack(actions), -1.0, 1.0).astype(np.float32), oracle.stopped


def run_group(env, policy, spec: SiblingSpec, image_keys: tuple[str, ...], obs: dict, info: dict,
              rng: np.random.Generator, names: list[str]) -> tuple[dict, int]:
    """Lead from the reset state with `policy`, then simulate every candidate from the root; returns the
    group as stacked arrays in the sibling layout (see the module docstring) and its unstable-step count."""
    for _ in range(int(rng.integers(spec.lead_steps + 1))):
        obs, _, _, _, info = env.step(np.asarray(policy(obs, info), dtype=np.float32))
    root_state = env.get_state()
    actions, oracle_stopped = candidate_actions(spec, obs, info, env.config, rng)
    source = ["oracle"] + ["noisy-oracle"] * spec.noisy + ["mask-random"] * (len(actions) - 1 - spec.noisy)
    record = EpisodeRecord(image_keys, obs, info)
    for k, (action, name) in enumerate(zip(actions, source)):
        env.set_state(root_state)
        out, reward, _, _, step_info = env.step(action)
        record.add(out, action, reward, step_info, names.index(name), stop=k == 0 and oracle_stopped)
    group = record.arrays()
    root = {"action": np.zeros((1, 4), np.float32), "reward": [0.0], "mispick": [False], "stop": [False],
            "policy_index": [names.index(source[0])]}  # frame 0 (the root) took no action
    for key, first in root.items():
        group[key] = np.concatenate([np.asarray(first, dtype=group[key].dtype), group[key]])
    return group, record.unstable


def sibling_frames(group: dict, image_keys: tuple[str, ...]) -> list[dict]:
    """LeRobot frames of one group in the sibling layout."""
    return [lerobot_frame({key: group[key][k] for key in image_keys}, group["action"][k], group["reward"][k], k > 0,
                          group["mispick"][k], group["nc"][k], k > 0, group["policy_index"][k], group["stop"][k])
            for k in range(len(group["action"]))]
