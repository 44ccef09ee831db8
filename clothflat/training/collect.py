"""The planner in the loop (PlaNet's own data collection; one of the learning bar's levers).

Every `collect_every` updates from `collect_start` on, the model being trained acts with its own planner
(ClothMaskPick-MPC, no stop rule: its mistakes on flat cloth are what it should see) for `collect_episodes`
episodes of `collect_steps` steps from dev-bank states, and those episodes join every later batch as a
`collect_share` of its windows. The episodes stay in memory as a `SequenceCache`; everything is seeded by
(seed, round), so a run, or a run resumed from one of its checkpoints, collects the same episodes.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from clothflat.data.cache import SequenceCache
from clothflat.data.lerobot_io import EpisodeRecord, observation_to_lerobot
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.config import DEFAULT_PHYSICS

PLANNER_POLICY_INDEX = -1  # the policy_index of collected frames (no scripted policy)
SAVED = "collected.npz"  # the collected episodes, in a checkpoint's training_state


def episode_arrays(record: dict, episode_index: int, image_keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """One recorded episode (EpisodeRecord.arrays(): obs (T+1, ...), action (T, 4), ...) as cache arrays of
    its T + 1 frames, laid out as the dataset stores them (the final frame: zero action and reward)."""
    steps = len(record["action"])
    pad = np.zeros((1, 4), np.float32)
    out = {k: np.asarray(record[k]) for k in image_keys}
    if "mask" in out:
        out["mask"] = out["mask"].astype(np.uint8)
    out.update(action=np.concatenate([np.asarray(record["action"], np.float32).reshape(steps, 4), pad]),
               reward=np.r_[np.asarray(record["reward"], np.float32), 0.0].astype(np.float32),
               nc=np.asarray(record["nc"], np.float32),
               mispick=np.r_[np.asarray(record["mispick"], bool), False],
               stop=np.r_[np.asarray(record["stop"], bool), False],
               is_terminal=np.r_[np.zeros(steps, bool), True],
               policy_index=np.full(steps + 1, PLANNER_POLICY_INDEX, np.int64),
               episode_index=np.full(steps + 1, episode_index, np.int64),
               frame_index=np.arange(steps + 1, dtype=np.int64))
    return out


class PlannerEpisodes:
    """Collected episodes, growing round by round; `cache` is a SequenceCache of all of them (None at first)."""

    def __init__(self, image_keys: tuple[str, ...]):
        self.image_keys = tuple(image_keys)
        self.episodes: list[dict[str, np.ndarray]] = []
        self.cache: SequenceCache | None = None

    def add(self, records: list[dict]) -> None:
        for record in records:
            self.episodes.append(episode_arrays(record, len(self.episodes), self.image_keys))
        self._rebuild()

    def _rebuild(self) -> None:
        arrays = {k: np.concatenate([e[k] for e in self.episodes]) for k in self.episodes[0]}
        self.cache = SequenceCache(arrays, self.image_keys)

    def save(self, path: Path) -> None:
        """All collected frames in one .npz (with a checkpoint: a resumed run samples the same episodes)."""
        if self.cache is not None:
            np.savez(path, **self.cache.arrays)

    def load(self, path: Path) -> None:
        with np.load(path) as saved:
            arrays = {k: saved[k] for k in saved.files}
        arrays.setdefault("stop", np.zeros(len(arrays["action"]), bool))  # saved before the stop flag was kept
        bounds = np.flatnonzero(np.diff(arrays["episode_index"])) + 1
        self.episodes = [dict(zip(arrays, parts)) for parts in zip(*(np.split(v, bounds) for v in arrays.values()))]
        self._rebuild()


def round_states(bank, episodes: int, seed: int, round_index: int) -> list[int]:
    """The bank states of one collection round: drawn without replacement, seeded by (seed, round)."""
    rng = np.random.default_rng([seed, 7919, round_index])
    return [int(i) for i in rng.choice(len(bank), size=min(episodes, len(bank)), replace=False)]


@torch.no_grad()
def collect_round(policy, episodes: int, steps: int, seed: int, round_index: int, image_keys: tuple[str, ...],
                  states: str = "dev", task: str = DEFAULT_PHYSICS) -> tuple[list[dict], dict]:
    """Act `episodes` episodes of `steps` steps with `policy`'s planner (in eval mode, restored after) at
    `task` (that of the training data) from its bank's `states`; returns the EpisodeRecord arrays and a
    summary (seconds, mean NC at the start and the end)."""
    began = time.perf_counter()
    bank, env = load_states(states, task), ClothFlattenEnv(ClothConfig.for_physics(task))
    was_training = policy.training
    policy.eval()
    stop_gain, policy.config.stop_gain = policy.config.stop_gain, None  # collect the planner's own moves
    records, first, final = [], [], []
    try:
        for index in round_states(bank, episodes, seed, round_index):
            obs, info = env.reset(options={"state": bank[index]})
            policy.reset()
            record = EpisodeRecord(image_keys, obs, info)
            first.append(info["nc"])
            for _ in range(steps):
                action = policy.select_action(observation_to_lerobot(obs))[0].cpu().numpy().astype(np.float64)
                obs, reward, _, _, info = env.step(action)
                record.add(obs, action, reward, info, PLANNER_POLICY_INDEX)
            final.append(info["nc"])
            records.append(record.arrays())
    finally:
        env.close()
        policy.config.stop_gain = stop_gain
        policy.train(was_training)
    return records, {"collect_s": time.perf_counter() - began, "collect_nc0": float(np.mean(first)),
                     "collect_nc_end": float(np.mean(final)), "collected": len(records)}
