"""Models shipped inside the package: `pretrained:NAME` names the folder `clothflat/pretrained/NAME`
(a LeRobot `pretrained_model` folder with its model card, README.md)."""

from __future__ import annotations

from pathlib import Path

PREFIX = "pretrained:"
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "pretrained"
# names that shipped earlier under another name: old name -> (its weights' name now, since which version)
# (cpu-small-60min was renamed cpu-small in 0.6.0, and that cpu-small-v1 in 0.7.0)
RENAMED = {"cpu-small-60min": ("cpu-small-v1", "0.7.0")}
# names that shipped earlier and were dropped: name -> the version that dropped it (its folder, card included,
# stays in git history)
RETIRED = {"cpu-small-rgb": "0.7.0"}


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
        why = ""
        if name in RENAMED:
            why = f" (now {PREFIX}{RENAMED[name][0]}, since clothflat {RENAMED[name][1]})"
        elif name in RETIRED:
            why = (f" (dropped in clothflat {RETIRED[name]}; its folder and card are in git history: "
                   f"git log --diff-filter=D -- clothflat/pretrained/{name})")
        raise ValueError(f"no shipped model named {name!r}{why}; shipped: {', '.join(shipped) or 'none'}")
    return SHIPPED_DIR / name


def acting_words(model: str | Path, sep: str = " ") -> str:
    """A planet_clothpick model's acting settings (`pretrained:NAME` or a model folder) as `clothflat eval
    --planner` KEY=VALUE words (values as JSON) joined by `sep`, for acting another checkpoint as it does."""
    import json

    from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
    from clothflat.policies.planet_clothpick.configuration_planet_clothpick import acting_settings

    folder = resolve_pretrained(model) if is_pretrained(model) else Path(model)
    config = PlaNetClothPickConfig.from_pretrained(folder)
    return sep.join(f"{key}={json.dumps(value)}" for key, value in acting_settings(config).items())
