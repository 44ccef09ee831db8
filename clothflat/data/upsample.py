"""`clothflat dataset augment`: materialise an up-sampled dataset version of rotated and flipped copies."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from tqdm import tqdm

from clothflat.data.augment import transform_action, transform_image
from clothflat.data.cache import build_cache
from clothflat.data.hub import normalise_version
from clothflat.data.lerobot_io import CLOTHFLAT_META, EPISODES_META, FPS, VIDEO_BACKEND, dataset_features, episode_frames, \
    quiet_library_progress, read_episode_table
from clothflat.jsonfiles import read_json, write_json

SYMMETRIES = [(k, f) for f in (False, True) for k in range(4)]  # (0, False) is the identity


def augment_dataset(root: str | Path, out: str | Path, copies: int, version: str, seed: int = 0) -> Path:
    """Write `copies` versions of every episode of `root` to `out`: the original, then copies under
    distinct random non-identity symmetries (at most 8 in all)."""
    root, out = Path(root), Path(out)
    if not 1 <= copies <= len(SYMMETRIES):
        raise ValueError(f"copies must be in [1, {len(SYMMETRIES)}], got {copies}")
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"output folder {out} is not empty")
    version = normalise_version(version).removeprefix("v")
    meta = read_json(root / CLOTHFLAT_META)
    source = normalise_version(meta["version"]).removeprefix("v")
    if tuple(map(int, version.split("."))) <= tuple(map(int, source.split("."))):
        raise ValueError(f"--version {version}: the augmented dataset is new content under {meta['name']!r}, so "
                         f"its version must come after its source's {source}")
    records = read_episode_table(root)
    cache = build_cache(root)
    info = read_json(root / "meta" / "info.json")
    storage = "video" if any(f["dtype"] == "video" for f in info["features"].values()) else "image"
    size = cache.arrays[cache.image_keys[0]].shape[1]
    rng = np.random.default_rng(seed)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    with quiet_library_progress():  # the datasets library's per-episode "Map" bars
        ds = LeRobotDataset.create(f"clothflat/{meta['name']}-aug", fps=FPS, root=tmp,
                                   use_videos=storage == "video", video_backend=VIDEO_BACKEND,
                                   features=dataset_features(cache.image_keys, storage, size))
        new_records = []
        for e in tqdm(range(cache.num_episodes), desc="augmenting", unit="ep"):
            chosen = [0, *(1 + rng.permutation(len(SYMMETRIES) - 1)[: copies - 1])]
            for s in chosen:
                k, flip = SYMMETRIES[s]
                episode = _transformed_episode(cache, e, k, flip)
                for frame in episode_frames(episode, cache.image_keys):
                    ds.add_frame(frame)
                ds.save_episode()
                new_records.append({**records[e], "episode_index": len(new_records), "source_episode": e,
                                    "symmetry": {"rot90": k, "vflip": flip}})
        ds.finalize()
    (tmp / EPISODES_META).write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in new_records))
    new_meta = {**meta, "version": version, "augmentation": {"copies": copies, "seed": seed,
                                                             "source_version": meta["version"]}}
    tmp.rename(out)
    write_json(out / CLOTHFLAT_META, new_meta)
    return out


def _transformed_episode(cache, e: int, k: int, flip: bool) -> dict:
    """One cached episode as episode arrays (the generator's layout) under a symmetry."""
    start, length = cache.episode_start[e], cache.episode_length[e]
    rows = slice(start, start + length)
    episode = {}
    for key in cache.image_keys:
        images = torch.from_numpy(np.array(cache.arrays[key][rows]))
        chw = images.unsqueeze(1) if images.ndim == 3 else images.permute(0, 3, 1, 2)
        out = transform_image(chw, k, flip)
        episode[key] = (out[:, 0] if images.ndim == 3 else out.permute(0, 2, 3, 1)).numpy()
    if "mask" in episode:
        episode["mask"] = episode["mask"].astype(bool)
    action = torch.from_numpy(np.array(cache.arrays["action"][rows][:-1]))
    episode["action"] = transform_action(action, k, flip).numpy()
    episode["reward"] = np.asarray(cache.arrays["reward"][rows][:-1])
    episode["mispick"] = np.asarray(cache.arrays["mispick"][rows][:-1])
    episode["stop"] = np.asarray(cache.arrays["stop"][rows][:-1])
    episode["nc"] = np.asarray(cache.arrays["nc"][rows])
    episode["policy_index"] = np.asarray(cache.arrays["policy_index"][rows][:-1])
    return episode
