"""LeRobot-style `--group.field=value` flags for `clothflat train`, parsed with draccus as LeRobot does:
`--policy.type` picks any registered policy config (PreTrainedConfig.register_subclass; planet_clothpick when
none is named) and `--config_path=FILE.json` loads defaults that the flags then override."""

from __future__ import annotations

import argparse
import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import torch
from draccus.utils import DecodingError, DraccusException
from lerobot.configs.policies import PreTrainedConfig

import clothflat.policies  # noqa: F401  registers planet_clothpick (and clothflat's other policies) with LeRobot
from clothflat.jsonfiles import read_json

DEFAULT_POLICY = "planet_clothpick"
DEFAULT_DEVICE = "cpu"  # LeRobot would pick the best available device; clothflat trains on the CPU unless told


@dataclass
class TrainConfig:
    """What `clothflat train` runs; `policy` is the registered policy config that `--policy.type` chose."""

    dataset_root: str = ""
    output_dir: str = "outputs/train"
    steps: int = 1000
    batch_size: int = 16
    seed: int = 0
    log_freq: int = 50
    save_freq: int = 500
    eval_freq: int = 0
    eval_episodes: int = 4
    resume: bool = False
    time_budget_s: float = 0.0  # > 0: stop (and save) once training has run this long
    max_episodes: int = 0  # > 0: train on the first this many episodes of the train split (a data-size curve)
    # only the train episodes acted by these scripted policies (names as in meta/clothflat_episodes.jsonl, e.g.
    # ["oracle"] for imitation); empty: every train episode
    episode_policies: list[str] = field(default_factory=list)
    siblings_root: str = ""  # a sibling-layout dataset (clothflat.data.siblings): its groups join every batch
    sibling_groups: int = 16  # sibling groups per batch when siblings_root is set
    # the planner in the loop (clothflat.training.collect): every `collect_every` updates (0: never) from
    # `collect_start` on, `collect_episodes` episodes of `collect_steps` steps acted by the model's planner
    # join the data, as `collect_share` of every later batch's windows
    collect_every: int = 0
    collect_start: int = 0
    collect_episodes: int = 20
    collect_steps: int = 10
    collect_share: float = 0.25
    policy: PreTrainedConfig | None = None

    def __post_init__(self) -> None:
        if self.policy is None:  # built in code without flags: the default policy type, on the CPU
            self.policy = PreTrainedConfig.get_choice_class(DEFAULT_POLICY)(device=DEFAULT_DEVICE)
        for name, low in (("steps", 1), ("batch_size", 1), ("seed", 0), ("log_freq", 1), ("save_freq", 1),
                          ("eval_freq", 0), ("eval_episodes", 1), ("max_episodes", 0), ("sibling_groups", 1),
                          ("collect_every", 0), ("collect_start", 0), ("collect_episodes", 1), ("collect_steps", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"train {name}={value!r} must be an integer >= {low}")
        if not (isinstance(self.episode_policies, (list, tuple)) and all(isinstance(p, str) and p
                                                                          for p in self.episode_policies)):
            raise ValueError(f"train episode_policies={self.episode_policies!r} must be a list of scripted policy "
                             f"names (e.g. [oracle])")
        if not (isinstance(self.time_budget_s, (int, float)) and self.time_budget_s >= 0):
            raise ValueError(f"train time_budget_s={self.time_budget_s!r} must be >= 0 (0: no budget)")
        if not (isinstance(self.collect_share, (int, float)) and 0 < self.collect_share < 1):
            raise ValueError(f"train collect_share={self.collect_share!r} must be a fraction in (0, 1)")

    def to_dict(self) -> dict:
        """JSON-ready fields, the policy config with its `type` (draccus's encoding)."""
        return {**{f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "policy"},
                "policy": {"type": self.policy.type, **draccus.encode(self.policy)} if self.policy else None}


@dataclass
class _Dataset:
    root: str = ""
    repo_id: str | None = None  # accepted for LeRobot's command lines; the data is read from `root`


@dataclass
class _Wandb:
    enable: bool = False  # accepted for LeRobot's command lines; clothflat logs to train_log.jsonl


@dataclass
class _Flags(TrainConfig):
    """The command line's layout: TrainConfig's fields plus LeRobot's `--dataset.*`, `--job_name`, `--wandb.*`."""

    dataset: _Dataset = field(default_factory=_Dataset)
    job_name: str | None = None
    wandb: _Wandb = field(default_factory=_Wandb)
    policy: PreTrainedConfig = None  # type: ignore[assignment]  # always given: parse_train_flags names a type


def flag_map(argv: list[str]) -> dict[str, str]:
    """`--name=value` flags as {name: value}; anything else is refused."""
    flags = {}
    for arg in argv:
        if not arg.startswith("--") or "=" not in arg:
            raise ValueError(f"flag {arg!r}: expected --name=value")
        key, value = arg[2:].split("=", 1)
        flags[key] = value
    return flags


def _blame(err: Exception, flags: dict[str, str], config_path: str | None) -> str:
    """The flag (or config file entry) a draccus error is about, as `--name=value: reason`."""
    where = f"config file {config_path}: " if config_path else ""
    cause = err.__cause__
    if "instantiate" in str(err) and cause is not None:  # a config's own check refused a value
        named = [k for k in flags if re.search(rf"\b{re.escape(k.rsplit('.', 1)[-1])}\b", str(cause))]
        return f"--{named[0]}={flags[named[0]]}: {cause}" if named else f"{where}{err} {cause}"
    if isinstance(err, DecodingError):
        path = [str(p) for p in err.key_path]
        inner = re.findall(r"`(\w+)`", err.message)  # a nested field named in the message (`deter`: ...)
        if inner and (not path or inner[0] != path[-1]):
            path.append(inner[0])
        for depth in range(len(path), 0, -1):
            key = ".".join(path[:depth])
            if key in flags:
                return f"--{key}={flags[key]}: {err.message.strip()}"
        return f"{where}{'.'.join(path) + ': ' if path else ''}{err.message.strip()}"
    if getattr(err, "argument_name", None):  # argparse: an invalid --policy.type choice
        key = err.argument_name.lstrip("-")
        return f"--{key}={flags.get(key, '')}: {err.message}"
    unknown = re.match(r"unrecognized arguments: (.*)", str(err))
    if unknown:
        return f"{unknown.group(1)}: unknown flag"
    return str(err)


def load_config_file(path: str):
    """The JSON in a `--config_path` file; an unreadable or malformed file is refused by its path."""
    try:
        data = read_json(path)
    except (OSError, ValueError) as err:
        raise ValueError(f"--config_path={path}: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"--config_path={path}: a config file is a JSON mapping of train fields, got "
                         f"{type(data).__name__}")
    if not isinstance(data.get("policy", {}), dict):
        raise ValueError(f"--config_path={path}: 'policy' must be a mapping of policy fields, got {data['policy']!r}")
    return data


def parse_train_flags(argv: list[str]) -> TrainConfig:
    """Parse `--steps=100 --policy.type=planet_clothpick --policy.device=cpu --dataset.root=DIR ...`;
    `--config_path=FILE.json` loads defaults (a JSON of these fields and a `policy` mapping) first; with
    `--resume=true` and no `--config_path`, the run's own `train_config.json` (under `--output_dir`) does.
    Any registered policy type trains; errors are ValueErrors that name the flag and its value."""
    flags = flag_map(argv)
    saved = Path(flags.get("output_dir", "")) / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    if flags.get("resume", "").lower() == "true" and "config_path" not in flags and saved.is_file():
        argv = [f"--config_path={saved}", *argv]  # a resumed run's own settings are its defaults
        flags = flag_map(argv)
    config_path = flags.get("config_path")
    file_policy: dict = {}
    if config_path:
        data = load_config_file(config_path)
        file_policy = data.get("policy") or {}
    device = str(flags.get("policy.device", file_policy.get("device", "")))
    if device.startswith("cuda") and not torch.cuda.is_available():  # LeRobot would train on the CPU instead
        raise ValueError(f"--policy.device={device}: torch finds no CUDA device on this machine")
    args = list(argv)
    if "policy.type" not in flags and "type" not in file_policy:
        args.append(f"--policy.type={DEFAULT_POLICY}")
    if "policy.device" not in flags and "device" not in file_policy:
        args.append(f"--policy.device={DEFAULT_DEVICE}")
    try:
        parsed = draccus.parse(_Flags, args=args, exit_on_error=False)
    except (DraccusException, argparse.ArgumentError, ValueError, TypeError) as err:
        raise ValueError(_blame(err, flags, config_path)) from None
    root = parsed.dataset.root or parsed.dataset_root
    if not root:
        raise ValueError("--dataset.root=DIR is required")
    return TrainConfig(**{f.name: getattr(parsed, f.name) for f in dataclasses.fields(TrainConfig)
                          if f.name not in ("dataset_root",)}, dataset_root=root)
