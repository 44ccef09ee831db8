"""LeRobot-style `--group.field=value` flags for `clothflat train`."""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class TrainConfig:
    """What `clothflat train` runs; `policy` holds PlaNetClothPickConfig fields."""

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
    policy: dict = field(default_factory=dict)


_ALIASES = {"dataset.root": "dataset_root", "job_name": None, "wandb.enable": None, "dataset.repo_id": None}


def _convert(value: str, kind) -> typing.Any:
    if kind is bool or kind == "bool":
        if value.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"expected true or false, got {value!r}")
        return value.lower() in ("true", "1")
    if kind is int or kind == "int":
        return int(value)
    if kind is float or kind == "float":
        return float(value)
    return value


def parse_train_flags(argv: list[str]) -> TrainConfig:
    """Parse `--steps=100 --policy.type=planet_clothpick --policy.device=cpu --dataset.root=DIR ...`;
    `--config_path=FILE.json` loads defaults (a JSON of these fields and a `policy` mapping) first."""
    from clothflat.policies.planet_clothpick import PlaNetClothPickConfig

    flags = {}
    for arg in argv:
        if not arg.startswith("--") or "=" not in arg:
            raise ValueError(f"flag {arg!r}: expected --name=value")
        key, value = arg[2:].split("=", 1)
        flags[key] = value
    cfg = TrainConfig()
    if "config_path" in flags:
        data = json.loads(Path(flags.pop("config_path")).read_text())
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(TrainConfig)})
        if unknown:
            raise ValueError(f"config file: unknown field(s) {unknown}")
        cfg = TrainConfig(**{**dataclasses.asdict(cfg), **data})
    policy_fields = {f.name: f.type for f in dataclasses.fields(PlaNetClothPickConfig)}
    train_fields = {f.name: f.type for f in dataclasses.fields(TrainConfig)}
    for key, value in flags.items():
        try:
            if key == "policy.type":
                if value != "planet_clothpick":
                    raise ValueError(f"only planet_clothpick trains here, got {value!r}")
            elif key.startswith("policy."):
                name = key.removeprefix("policy.")
                if name not in policy_fields:
                    raise ValueError("not a planet_clothpick config field")
                cfg.policy[name] = _convert(value, policy_fields[name])
            elif key in _ALIASES:
                if _ALIASES[key]:
                    setattr(cfg, _ALIASES[key], value)
            elif key in train_fields and key != "policy":
                setattr(cfg, key, _convert(value, train_fields[key]))
            else:
                raise ValueError("unknown flag")
        except ValueError as err:
            raise ValueError(f"--{key}={value}: {err}") from None
    if not cfg.dataset_root:
        raise ValueError("--dataset.root=DIR is required")
    return cfg
