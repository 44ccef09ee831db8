"""Models shipped inside the package: `pretrained:NAME` names the folder `clothflat/pretrained/NAME`
(a LeRobot `pretrained_model` folder with its model card, README.md)."""

from __future__ import annotations

from pathlib import Path

PREFIX = "pretrained:"
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "pretrained"
# names that shipped earlier under another name: old name -> (new name, the version that renamed it)
RENAMED = {"cpu-small-60min": ("cpu-small", "0.6.0")}


def shipped_models() -> list[str]:
    """Names of the shipped models."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "config.json").is_file())


def is_pretrained(spec: str) -> bool:
    return str(spec).startswith(PREFIX)


def resolve_pretrained(spec: str) -> Path:
    """`pretrained:NAME` -> the folder that `PlaNetClothPickPolicy.from_pretrained` and `lerobot-eval
    --policy.path` load; an unknown name is refused with the list of shipped names."""
    if not is_pretrained(spec):
        raise ValueError(f"{spec!r} is not a pretrained name: use {PREFIX}NAME")
    name, shipped = str(spec)[len(PREFIX):], shipped_models()
    if name not in shipped:
        renamed = f" (renamed {PREFIX}{RENAMED[name][0]} in clothflat {RENAMED[name][1]})" if name in RENAMED else ""
        raise ValueError(f"no shipped model named {name!r}{renamed}; shipped: {', '.join(shipped) or 'none'}")
    return SHIPPED_DIR / name


def acting_words(spec: str) -> str:
    """A shipped planet_clothpick model's acting settings as `clothflat eval --planner` KEY=VALUE words
    (values as JSON), for acting another checkpoint as the shipped one does."""
    import json

    from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
    from clothflat.policies.planet_clothpick.configuration_planet_clothpick import acting_settings

    config = PlaNetClothPickConfig.from_pretrained(resolve_pretrained(spec))
    return " ".join(f"{key}={json.dumps(value)}" for key, value in acting_settings(config).items())
