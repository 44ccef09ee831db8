"""A decoded, memory-mapped copy of a clothflat dataset for fast sequence batches.

Stock `LeRobotDataset.__getitem__` decodes images per frame (about 1,000 frames/s on one core); a
50 x 50 batch of three image keys is 7,500 frames. The cache decodes every frame once into `.npy`
arrays (uint8 RGB and mask, float32 depth in metres) and then samples (batch, length) windows by index
arithmetic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from clothflat.data.check import damaged_frame
from clothflat.data.hub import dataset_digest
from clothflat.data.lerobot_io import CLOTHFLAT_META, IMAGE_FEATURE, open_local_dataset
from clothflat.jsonfiles import read_json, write_json

CACHE_FORMAT = 2  # 2: the stop flag (clothflat 1.0)
SCALARS = {"action": ("action", 4), "reward": ("next.reward", 1), "nc": ("observation.nc", 1),
           "mispick": ("next.mispick", 1), "stop": ("next.stop", 1), "is_terminal": ("observation.is_terminal", 1),
           "policy_index": ("policy_index", 1), "episode_index": ("episode_index", 1),
           "frame_index": ("frame_index", 1)}


class SequenceCache:
    """Arrays of every frame of a dataset (memory-mapped `.npy` files, or arrays in memory), with sequence
    sampling inside episodes; `digest` names the dataset content it was decoded from (None in memory)."""

    def __init__(self, arrays: dict[str, np.ndarray], image_keys: tuple[str, ...], digest: str | None = None):
        self.image_keys = tuple(image_keys)
        self.arrays = arrays
        self.digest = digest
        episode = np.asarray(self.arrays["episode_index"])
        starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
        self.episode_start = starts
        self.episode_length = np.diff(np.r_[starts, len(episode)])

    @classmethod
    def load(cls, folder: str | Path) -> "SequenceCache":
        """The cache written by `build_cache` into `folder`, memory-mapped."""
        folder = Path(folder)
        meta = read_json(folder / "cache.json")
        return cls({name: np.load(folder / f"{name}.npy", mmap_mode="r") for name in meta["arrays"]},
                   meta["image_keys"], meta.get("digest"))

    def __len__(self) -> int:
        return len(self.arrays["action"])

    @property
    def num_episodes(self) -> int:
        return len(self.episode_start)

    def sample(self, batch: int, length: int, rng: np.random.Generator, episodes: np.ndarray | None = None) -> dict:
        """`batch` windows of `length` frames, each inside one episode (uniform over episodes, then over
        start frames); windows longer than an episode are padded at the end and flagged in `is_pad`."""
        pool = np.arange(self.num_episodes) if episodes is None else np.asarray(episodes)
        ep = pool[rng.integers(len(pool), size=batch)]
        room = np.maximum(self.episode_length[ep] - length, 0)
        start = self.episode_start[ep] + (rng.random(batch) * (room + 1)).astype(int)
        return self.gather(ep, start, length)

    def gather(self, ep: np.ndarray, start: np.ndarray, length: int) -> dict:
        """Windows of `length` frames from frame indices `start` inside episodes `ep` (padding past the end)."""
        ep, start = np.asarray(ep), np.asarray(start)
        offset = np.arange(length)
        is_pad = offset[None, :] >= self.episode_length[ep][:, None] - (start - self.episode_start[ep])[:, None]
        last = (self.episode_start[ep] + self.episode_length[ep] - 1)[:, None]
        index = np.minimum(start[:, None] + offset[None, :], last)
        out = {name: np.asarray(array[index.ravel()]).reshape(len(ep), length, *array.shape[1:])
               for name, array in self.arrays.items()}
        out["is_pad"] = is_pad
        return out


def build_cache(root: str | Path, folder: str | Path | None = None, progress: bool = True) -> SequenceCache:
    """Decode the dataset at `root` into `folder` (default `root/.cache/sequence-<digest>`), once."""
    root = Path(root)
    meta = read_json(root / CLOTHFLAT_META)
    digest = dataset_digest(root)[:16]
    folder = Path(folder) if folder else root / ".cache" / f"sequence-{digest}"
    stamp = folder / "cache.json"
    if stamp.exists() and read_json(stamp).get("digest") == digest and read_json(stamp).get("format") == CACHE_FORMAT:
        return SequenceCache.load(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ds = open_local_dataset(root, meta["name"])
    keys = [k for k, feature in IMAGE_FEATURE.items() if feature in ds.meta.features]
    n = len(ds)
    size = ds.meta.features[IMAGE_FEATURE[keys[0]]]["shape"][0]
    shapes = {"rgb": ((n, size, size, 3), np.uint8), "depth": ((n, size, size, 1), np.float32),
              "mask": ((n, size, size), np.uint8)}
    arrays = {k: np.lib.format.open_memmap(folder / f"{k}.npy", "w+", shapes[k][1], shapes[k][0]) for k in keys}
    for name, (_, width) in SCALARS.items():
        dtype = np.int64 if name.endswith("index") else (np.bool_ if name in ("mispick", "stop", "is_terminal") else np.float32)
        arrays[name] = np.lib.format.open_memmap(folder / f"{name}.npy", "w+", dtype, (n, width) if width > 1 else (n,))
    for i in tqdm(range(n), desc="decoding dataset", unit="frame", disable=not progress):
        try:
            _store_frame(arrays, i, ds[i])
        except Exception as err:  # noqa: BLE001 - PIL, pyav, datasets and numpy each raise their own types
            raise damaged_frame(root, i, err) from None
    for name in ("action", "reward", "nc"):  # a NaN here would surface as a torch error deep in training
        bad = np.flatnonzero(~np.isfinite(arrays[name]).reshape(n, -1).all(1))
        if len(bad):
            raise damaged_frame(root, int(bad[0]))
    for array in arrays.values():
        array.flush()
    write_json(stamp, {"format": CACHE_FORMAT, "digest": digest, "image_keys": keys,  # atomic, and last
                       "arrays": sorted(arrays)})
    return SequenceCache.load(folder)


def _store_frame(arrays: dict[str, np.ndarray], i: int, item: dict) -> None:
    """Frame `i` as stock LeRobot loads it into the cache's arrays (uint8 RGB and mask, depth in metres)."""
    if "rgb" in arrays:
        arrays["rgb"][i] = (item[IMAGE_FEATURE["rgb"]].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    if "depth" in arrays:
        arrays["depth"][i] = item[IMAGE_FEATURE["depth"]].permute(1, 2, 0).numpy() / 1000.0  # mm -> m
    if "mask" in arrays:
        arrays["mask"][i] = item[IMAGE_FEATURE["mask"]][0].numpy() > 0.5
    for name, (feature, _) in SCALARS.items():  # datasets before 1.0 have no stop column: none is a stop
        arrays[name][i] = item[feature].numpy() if feature in item else 0


def cache_batch(cache: SequenceCache, batch: int, length: int, rng: np.random.Generator, keys: tuple[str, ...],
                episodes: np.ndarray | None = None) -> dict[str, torch.Tensor]:
    """A random (batch, length) window batch in the layout LeRobot's loader gives with delta indices."""
    return to_lerobot_batch(cache.sample(batch, length, rng, episodes), keys)


def sibling_batch(cache: SequenceCache, groups: int, rng: np.random.Generator, keys: tuple[str, ...],
                  episodes: np.ndarray | None = None, prefix: str = "siblings.") -> dict[str, torch.Tensor]:
    """`groups` random sibling groups of a sibling-layout dataset (clothflat.data.siblings), under `prefix`:
    root images (G, 1, C, H, W) as `to_lerobot_batch` gives them, the root's NC `root_nc` (G,); the
    candidates' `action` (G, K, 4), `observation.nc` after each and `next.mispick` (G, K)."""
    pool = np.arange(cache.num_episodes) if episodes is None else np.asarray(episodes)
    ep = pool[rng.integers(len(pool), size=groups)]
    k = int(cache.episode_length[ep].min()) - 1
    if k < 1 or int(cache.episode_length[ep].max()) - 1 != k:
        raise ValueError(f"sibling groups need one root and the same number K >= 1 of outcomes each; got episode "
                         f"lengths {sorted(set(cache.episode_length[ep].tolist()))}")
    start = cache.episode_start[ep]
    outcome = (start[:, None] + np.arange(1, k + 1)[None, :]).ravel()
    out = lerobot_images({key: np.asarray(cache.arrays[key][start])[:, None] for key in keys}, keys)
    out["action"] = torch.from_numpy(np.asarray(cache.arrays["action"][outcome]).reshape(groups, k, 4))
    out["observation.nc"] = torch.from_numpy(np.asarray(cache.arrays["nc"][outcome]).reshape(groups, k))
    out["next.mispick"] = torch.from_numpy(np.asarray(cache.arrays["mispick"][outcome]).reshape(groups, k))
    out["root_nc"] = torch.from_numpy(np.asarray(cache.arrays["nc"][start]))
    return {prefix + name: value for name, value in out.items()}


FLAGS = ("mispick", "stop", "is_terminal")  # the boolean columns a batch carries (B, T) where the cache has them


def to_lerobot_batch(b: dict, keys: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """Cache windows as LeRobot batch tensors: images (B, T, C, H, W) in [0, 1] (depth in mm), the
    `next.mispick`, `next.stop` and `observation.is_terminal` flags (B, T) that the windows have, and the
    replayed `observation.vertices` (B, T, V, 3) where the cache holds them."""
    out = {"action": torch.from_numpy(b["action"]), "next.reward": torch.from_numpy(b["reward"]),
           "observation.nc": torch.from_numpy(b["nc"]), "action_is_pad": torch.from_numpy(b["is_pad"])}
    out.update({SCALARS[name][0]: torch.from_numpy(np.ascontiguousarray(b[name])) for name in FLAGS if name in b})
    if "vertices" in b:  # replayed for a particle model (clothflat.data.particles)
        out["observation.vertices"] = torch.from_numpy(np.ascontiguousarray(b["vertices"]))
    out.update(lerobot_images(b, keys))
    return out


def lerobot_images(b: dict, keys: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """Cached images (B, T, H, W[, C]) of `keys` as LeRobot image features (B, T, C, H, W)."""
    out = {}
    for key in keys:
        x = torch.from_numpy(np.ascontiguousarray(b[key]))
        if key == "rgb":
            x = x.permute(0, 1, 4, 2, 3).float() / 255.0
        elif key == "depth":
            x = x.permute(0, 1, 4, 2, 3) * 1000.0  # metres -> millimetres, as LeRobot loads depth
        else:
            x = x.unsqueeze(2).float()
        out[IMAGE_FEATURE[key]] = x
    return out
