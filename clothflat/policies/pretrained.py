"""Models shipped inside the package: `pretrained:NAME` names the folder `clothflat/pretrained/NAME`
(a LeRobot `pretrained_model` folder with its model card, README.md)."""

from __future__ import annotations

from pathlib import Path

PREFIX = "pretrained:"
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "pretrained"
# names that shipped earlier under another name: old name -> (its weights' name now, since which version)
# (cpu-small-60min was renamed cpu-small in 0.6.0, and that cpu-small-v1 in 0.7.0; since 1.0.0 cpu-small names
# a model of task v3, and 0.9.0's cpu-small, of task v2, is in git history as cpu-small-close, its last name)
RENAMED = {"cpu-small-60min": ("cpu-small-v1", "0.7.0")}
# names that shipped earlier and were dropped: name -> the version that dropped it (its folder, card included,
# stays in git history)
RETIRED = {"cpu-small-rgb": "0.7.0", "cpu-small-v1": "1.0.0", "cpu-small-screen": "1.0.0", "cpu-small-close": "1.0.0"}


# what a model folder may hold: weights and processor states, configs, its card; never a pickle (.pt, .bin, .pkl,
# .ckpt), which can run code when loaded
MODEL_FILES = (".safetensors", ".json", ".md")


def check_model_folder(folder: str | Path) -> Path:
    """`folder`, if its files are safetensors, JSON and a card only; any other file (a pickle such as `model.pt`
    or `pytorch_model.bin` first of all) is refused by name before anything in the folder is read."""
    folder = Path(folder)
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix not in MODEL_FILES:
            raise ValueError(f"model folder {folder} holds {path.name}: clothflat loads only safetensors and JSON "
                             f"({', '.join(MODEL_FILES)} files), never a pickle, which can run code when loaded; "
                             "remove the file or convert the weights to model.safetensors")
    return folder


class SafetensorsOnly:
    """A policy mixin, listed before PreTrainedPolicy: `from_pretrained` of a local folder runs
    `check_model_folder` on it first."""

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, **kwargs):
        if Path(pretrained_name_or_path).is_dir():
            check_model_folder(pretrained_name_or_path)
        return super().from_pretrained(pretrained_name_or_path, **kwargs)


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
            new, since = RENAMED[name]
            gone = f"; dropped in clothflat {RETIRED[new]}" if new in RETIRED else ""
            why = f" (now {PREFIX}{new}, since clothflat {since}{gone})"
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
