"""The cloth's vertices at every frame of a dataset, by replay: a particle model's training targets.

A dataset stores images, actions and NC, not the simulator's vertices. Every episode replays byte for byte
from its bank start state and its stored actions (the recipe names the bank and the planned start state),
so the vertices are recomputed once, checked against the stored NC frame by frame, and cached beside the
decoded sequence cache as `vertices.npy` (frames, V, 3), aligned with its frames. Replaying costs what
generating cost (about 0.3 s of one core per step at task v3); `max_episodes` replays only the first
episodes of a split (the others stay NaN and are never sampled).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from clothflat.data.generate import start_state_index
from clothflat.data.hub import dataset_digest
from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.data.recipe import parse_recipe
from clothflat.env.config import ClothConfig
from clothflat.env.gym_env import ClothFlattenEnv
from clothflat.env.states import load_states
from clothflat.jsonfiles import read_json, replacing, write_json

NC_TOLERANCE = 1e-5  # a replayed frame's NC must match the stored one this closely


def vertex_cache_path(root: str | Path, digest: str | None = None) -> Path:
    """Where the vertex cache of the dataset at `root` lives (one per dataset content: `digest`, the
    sequence cache's, or hashed from the files when None)."""
    digest = digest or dataset_digest(Path(root))[:16]
    return Path(root) / ".cache" / f"vertices-{digest}" / "vertices.npy"


def build_vertex_cache(root: str | Path, cache, episodes: np.ndarray, progress: bool = True) -> np.ndarray:
    """The vertices (frames, V, 3) of every frame of the dataset at `root`, aligned with its sequence
    `cache`, replayed for `episodes` (cache episode numbers; the frames of others are NaN); built once and
    memory-mapped after. A replay whose NC differs from the stored NC is refused, naming the episode."""
    root = Path(root)
    path = vertex_cache_path(root, cache.digest)
    stamp = path.with_name("vertices.json")
    wanted = sorted(int(e) for e in episodes)
    if path.exists() and stamp.exists():
        done = set(read_json(stamp)["episodes"])
        if set(wanted) <= done:
            return np.load(path, mmap_mode="r")
        wanted = sorted(done | set(wanted))  # replayed again with the new ones: one file, one stamp
    meta = read_json(root / CLOTHFLAT_META)
    recipe = parse_recipe(meta["recipe"])
    if recipe.siblings is not None:
        raise ValueError(f"dataset {root} holds sibling groups: vertices are replayed for sequence datasets only")
    config = ClothConfig.from_record(meta["cloth_config"])
    bank = load_states(recipe.states, recipe.physics)
    specs = {spec.index: spec for spec in recipe.plan()}
    episode_index = np.asarray(cache.arrays["episode_index"])
    vertices = np.full((len(cache), config.resolution ** 2, 3), np.nan, np.float32)
    env = ClothFlattenEnv(config)
    try:
        for e in tqdm(wanted, desc="replaying vertices", unit="episode", disable=not progress):
            start, length = int(cache.episode_start[e]), int(cache.episode_length[e])
            spec = specs[int(episode_index[start])]
            _, info = env.reset(options={"state": bank[start_state_index(bank, spec)]})
            for t in range(length):
                frame = start + t
                if abs(info["nc"] - float(cache.arrays["nc"][frame])) > NC_TOLERANCE:
                    raise ValueError(f"dataset {root}: episode {spec.index} frame {t} replays to NC {info['nc']:.6f}, "
                                     f"the dataset stores {float(cache.arrays['nc'][frame]):.6f}: it was not made by "
                                     f"this clothflat's physics, or its files were changed")
                vertices[frame] = info["vertices"]
                if t + 1 < length:
                    _, _, _, _, info = env.step(np.asarray(cache.arrays["action"][frame], np.float32))
    finally:
        env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        np.save(tmp, vertices)
    write_json(stamp, {"episodes": wanted, "resolution": config.resolution})
    return np.load(path, mmap_mode="r")
