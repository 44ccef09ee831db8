"""The LeRobot v3 layout of clothflat episodes: features, frames, and clothflat's own metadata files.

Each episode of `steps` pick-and-place actions is stored as `steps + 1` frames: frame t < steps holds
observation t, the action taken there and its reward; the last frame holds the final observation, with
`observation.is_terminal` true, a zero action and zero reward (mask it out of action losses).
`next.stop` marks an action that was the acting policy's stop (it left the cloth alone: the scripted
experts' no-op once the cloth is flat); a stop is not a mis-pick (`next.mispick` is false on it). Datasets
from before clothflat 1.0 have no `next.stop` column: their stops are stored as mis-picks.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from unittest import mock

import datasets
import numpy as np

from clothflat.jsonfiles import read_jsonl

FPS = 2  # nominal: one frame per pick-and-place step
TASK = "flatten the cloth"
IMAGE_FEATURE = {"rgb": "observation.images.rgb", "depth": "observation.images.depth",
                 "mask": "observation.images.mask"}
CLOTHFLAT_META = "meta/clothflat.json"
EPISODES_META = "meta/clothflat_episodes.jsonl"
SHARDS = ".shards"  # generation writes shards here; the merge moves them into the dataset and removes it
MERGED_ENTRIES = ("data", "meta", "videos", "images", "README.md")  # what a merge puts into a dataset
# Video decoding by pyav, which ships its own FFmpeg: LeRobot's default, torchcodec, needs a system FFmpeg
# of its build and prints a traceback on every load where it has none before falling back to pyav.
VIDEO_BACKEND = "pyav"
VERBOSE_ENV = "CLOTHFLAT_VERBOSE"  # set to 1 to see the datasets library's and LeRobot's own progress bars


@contextlib.contextmanager
def quiet_library_progress():
    """Silence the `datasets` library's per-episode progress bars ("Map") inside the block, unless
    CLOTHFLAT_VERBOSE=1; clothflat's own bars are unaffected."""
    if os.environ.get(VERBOSE_ENV) == "1":
        yield
        return
    was_enabled = datasets.utils.are_progress_bars_disabled() is False
    datasets.utils.disable_progress_bars()
    try:
        # LeRobot's own SuppressProgressBars re-enables the bars on exit: keep them off inside the block
        with mock.patch("datasets.utils.logging.enable_progress_bar", lambda: None):
            yield
    finally:
        if was_enabled:
            datasets.utils.enable_progress_bars()


def dataset_features(image_keys: tuple[str, ...], storage: str, image_size: int) -> dict:
    """The LeRobot feature dict: images, action, reward, done, NC, mis-pick, stop, acting policy, terminal flag."""
    dtype = "video" if storage == "video" else "image"
    hw = ["height", "width", "channels"]
    features = {}
    for key in image_keys:
        channels = 1 if key == "depth" else 3
        feature = {"dtype": dtype, "shape": (image_size, image_size, channels), "names": hw}
        if key == "depth":
            feature["info"] = {"is_depth_map": True}
        features[IMAGE_FEATURE[key]] = feature
    scalar = {"shape": (1,), "names": None}
    features.update({
        "action": {"dtype": "float32", "shape": (4,), "names": ["x_pick", "y_pick", "x_place", "y_place"]},
        "next.reward": {"dtype": "float32", **scalar},
        "next.done": {"dtype": "bool", **scalar},
        "next.mispick": {"dtype": "bool", **scalar},
        "next.stop": {"dtype": "bool", **scalar},
        "observation.nc": {"dtype": "float32", **scalar},
        "observation.is_terminal": {"dtype": "bool", **scalar},
        "policy_index": {"dtype": "int64", **scalar},
    })
    return features


class EpisodeRecord:
    """An episode's arrays as it is stepped: observations from the first, and per step the action, reward,
    mis-pick, stop, NC after it and the acting policy's index; `arrays()` stacks them (obs (T+1, ...), action
    (T, 4)). A stop is recorded as a stop, not as a mis-pick."""

    def __init__(self, image_keys: tuple[str, ...], obs: dict, info: dict):
        self.image_keys = image_keys
        self.lists: dict[str, list] = {k: [obs[k]] for k in image_keys}
        self.lists.update(action=[], reward=[], mispick=[], stop=[], nc=[info["nc"]], policy_index=[])
        self.unstable = 0

    def add(self, obs: dict, action: np.ndarray, reward: float, info: dict, policy_index: int,
            stop: bool = False) -> None:
        for k in self.image_keys:
            self.lists[k].append(obs[k])
        self.lists["action"].append(action)
        self.lists["reward"].append(reward)
        self.lists["mispick"].append(bool(info["mispick"]) and not stop)
        self.lists["stop"].append(bool(stop))
        self.lists["nc"].append(info["nc"])
        self.lists["policy_index"].append(policy_index)
        self.unstable += int(info["sim_unstable"])

    def arrays(self) -> dict:
        return {k: np.stack(v) if k in self.image_keys else np.asarray(v) for k, v in self.lists.items()}


def episode_frames(episode: dict, image_keys: tuple[str, ...]) -> list[dict]:
    """LeRobot frames from an episode dict of stacked arrays (obs (T+1, ...), action (T, 4), ...)."""
    steps = len(episode["action"])
    frames = []
    for t in range(steps + 1):
        last = t == steps
        frames.append(lerobot_frame(
            {k: episode[k][t] for k in image_keys}, np.zeros(4) if last else episode["action"][t],
            0.0 if last else episode["reward"][t], t >= steps - 1, False if last else episode["mispick"][t],
            episode["nc"][t], last, episode["policy_index"][min(t, steps - 1)],
            False if last else episode["stop"][t]))
    return frames


def lerobot_frame(images: dict, action, reward: float, done: bool, mispick: bool, nc: float, terminal: bool,
                  policy_index: int, stop: bool) -> dict:
    """One frame in the layout of `dataset_features` (images as the env gives them)."""
    frame = {IMAGE_FEATURE[k]: storage_image(k, value) for k, value in images.items()}
    frame.update({
        "action": np.asarray(action, np.float32),
        "next.reward": np.array([reward], np.float32),
        "next.done": np.array([bool(done)]),
        "next.mispick": np.array([bool(mispick)]),
        "next.stop": np.array([bool(stop)]),
        "observation.nc": np.array([nc], np.float32),
        "observation.is_terminal": np.array([bool(terminal)]),
        "policy_index": np.array([policy_index], np.int64),
        "task": TASK,
    })
    return frame


def storage_image(key: str, value: np.ndarray) -> np.ndarray:
    """An env image as stored: the bool mask as 3-channel uint8 0/255, others unchanged."""
    if key == "mask":
        return np.repeat((np.asarray(value, dtype=np.uint8) * 255)[..., None], 3, axis=2)
    return value


def observation_to_lerobot(obs: dict, keys: tuple[str, ...] = ("rgb", "depth", "mask")) -> dict:
    """An env observation as LeRobot would load it from a dataset: float tensors (1, C, H, W), RGB and
    mask in [0, 1] (mask as 3 channels), depth in millimetres."""
    import torch  # the dataset layout itself needs no torch; only this conversion does

    out = {}
    for key in keys:
        value = np.array(obs[key])
        if key == "rgb":
            tensor = torch.from_numpy(value).permute(2, 0, 1).float() / 255.0
        elif key == "depth":
            tensor = torch.from_numpy(value).permute(2, 0, 1).float() * 1000.0
        else:
            tensor = torch.from_numpy(value.astype(np.float32))[None].expand(3, -1, -1)
        out[IMAGE_FEATURE[key]] = tensor.unsqueeze(0).contiguous()
    return out


def policy_table() -> list[str]:
    """Every registered policy name; `policy_index` in the data indexes this list."""
    from clothflat.experts import POLICIES  # the experts import the env: kept out of this module's start-up

    return sorted(POLICIES)


def missing_parts(root: str | Path) -> list[str]:
    """The parts of a local LeRobot v3 dataset that `root` lacks (LeRobot would fetch them from the Hub)."""
    root = Path(root)
    parts = {"meta/info.json": (root / "meta" / "info.json").is_file(),
             "meta/tasks.parquet": (root / "meta" / "tasks.parquet").is_file(),
             "meta/episodes/*.parquet": any((root / "meta" / "episodes").rglob("*.parquet")),
             "data/*.parquet": any((root / "data").rglob("*.parquet"))}
    return [name for name, present in parts.items() if not present]


class UnreadableDataset(ValueError):
    """LeRobot failed to read a dataset on disk; `reason` is its own error, as `Type: message`."""

    def __init__(self, root: str | Path, reason: str):
        self.reason = reason
        super().__init__(f"dataset {root} cannot be read ({reason}); "
                         f"`clothflat dataset check {root}` names the damaged file")


def open_local_dataset(root: str | Path, name: str, **kwargs):
    """The stock LeRobotDataset of the dataset on disk at `root` (never the Hub): a missing part raises
    FileNotFoundError and an unreadable one UnreadableDataset, each naming the dataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    missing = missing_parts(root)
    if missing:
        raise FileNotFoundError(f"dataset {root} lacks {', '.join(missing)}")
    try:
        return LeRobotDataset(f"clothflat/{name}", root=root, video_backend=VIDEO_BACKEND, **kwargs)
    except Exception as err:  # noqa: BLE001 - pyarrow, datasets and LeRobot each raise their own types
        raise UnreadableDataset(root, f"{type(err).__name__}: {err}") from None


def read_episode_table(root: Path) -> list[dict]:
    """clothflat's per-episode records (policy, start state, seed, split) of a dataset."""
    path = Path(root) / EPISODES_META
    if not path.exists():
        raise FileNotFoundError(f"{root} has no {EPISODES_META}: not a clothflat dataset")
    return read_jsonl(path)
