"""Dataset recipes: YAML files that say which episodes to generate, validated before any work."""

from __future__ import annotations

import fnmatch
import hashlib
import json
import re
from collections.abc import Hashable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from clothflat.env import ClothConfig
from clothflat.env.config import DEFAULT_PHYSICS, PHYSICS

IMAGE_KEYS = ("rgb", "depth", "mask")
STORAGES = ("image", "video")
STARTS = ("crumpled", "flattened")
SEMVER = re.compile(r"^\d+\.\d+\.\d+$")
_TOP_FIELDS = {"name", "version", "description", "seed", "steps", "storage", "image_keys", "shard_episodes",
               "env", "states", "test_episodes", "groups", "siblings", "physics"}
_GROUP_FIELDS = {"episodes", "start", "min_nc", "policies"}
_ENTRY_FIELDS = {"policy", "fraction", "params"}


class RecipeError(ValueError):
    """A malformed recipe; the message names the field."""


@dataclass(frozen=True)
class PolicyShare:
    """Policies sharing a fraction of a group equally, with their constructor parameters."""

    names: tuple[str, ...]
    fraction: float
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Group:
    """A block of episodes with one kind of start state and one policy mixture."""

    episodes: int
    start: str
    min_nc: float
    policies: tuple[PolicyShare, ...]


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything one worker needs to make episode `index`."""

    index: int
    policy: str
    params: dict
    group: int
    start: str
    min_nc: float
    seed: int
    split: str


@dataclass(frozen=True)
class SiblingSpec:
    """How a sibling recipe branches (clothflat.data.siblings): `candidates` actions per root state, which
    the episode's policy reaches in 0..`lead_steps` steps; `noisy` of them are the oracle's action plus
    Gaussian noise of `noise`."""

    candidates: int = 8
    lead_steps: int = 6
    noisy: int = 2
    noise: float = 0.15

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Recipe:
    """A validated recipe."""

    name: str
    version: str
    seed: int
    steps: int
    storage: str
    image_keys: tuple[str, ...]
    shard_episodes: int
    env: dict
    states: str
    test_episodes: int
    groups: tuple[Group, ...]
    description: str = ""
    siblings: SiblingSpec | None = None  # set: each episode is one sibling group (clothflat.data.siblings)
    physics: str = DEFAULT_PHYSICS  # the physics preset the episodes are simulated at (and its bank)

    @property
    def episodes(self) -> int:
        """Total number of episodes, test split included."""
        return sum(g.episodes for g in self.groups)

    @property
    def num_shards(self) -> int:
        return -(-self.episodes // self.shard_episodes)

    def cloth_config(self) -> ClothConfig:
        """The environment configuration: defaults with the recipe's overrides."""
        return ClothConfig.for_physics(self.physics, **{**self.env, "max_steps": self.steps})

    def to_dict(self) -> dict:
        """Plain data in the recipe file's schema (globs expanded): `parse_recipe` reads it back."""
        data = asdict(self)
        data["image_keys"] = list(self.image_keys)
        data.pop("siblings")  # present only in sibling recipes, so that other recipes keep their hashes
        if self.siblings is not None:
            data["siblings"] = self.siblings.to_dict()
        data["groups"] = [
            {"episodes": g.episodes, "start": g.start, "min_nc": g.min_nc,
             "policies": [{"policy": list(p.names), "fraction": p.fraction, "params": dict(p.params)}
                          for p in g.policies]}
            for g in self.groups
        ]
        return data

    def content_hash(self) -> str:
        """SHA-256 of the canonical JSON of the recipe."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def plan(self) -> list[EpisodeSpec]:
        """Every episode of the recipe in order: groups allocated by largest remainder, then shuffled with
        the recipe seed; the last `test_episodes` form the world-model test split."""
        entries = []
        for g_index, group in enumerate(self.groups):
            counts = _allocate(group.episodes, [p.fraction for p in group.policies])
            for share, count in zip(group.policies, counts):
                for name, n in zip(share.names, _allocate(count, [1.0] * len(share.names))):
                    entries += [(name, share.params, g_index, group)] * n
        order = np.random.default_rng([self.seed, 0xC0FFEE]).permutation(len(entries))
        first_test = len(entries) - self.test_episodes
        specs = []
        for index, k in enumerate(order):
            name, params, g_index, group = entries[k]
            seed = int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0])
            specs.append(EpisodeSpec(index, name, dict(params), g_index, group.start, group.min_nc, seed,
                                     "test" if index >= first_test else "train"))
        return specs


def _allocate(total: int, weights: list[float]) -> list[int]:
    """Split `total` in proportion to `weights` by largest remainder (ties to the earlier entry)."""
    w = np.asarray(weights, dtype=np.float64)
    exact = total * w / w.sum()
    counts = np.floor(exact).astype(int)
    for k in np.argsort(-(exact - counts), kind="stable")[: total - counts.sum()]:
        counts[k] += 1
    return counts.tolist()


def _require(ok: bool, where: str, message: str) -> None:
    if not ok:
        raise RecipeError(f"recipe field {where!r}: {message}")


def _is_int(value, low: int) -> bool:
    """An int (not a bool) >= low."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _is_number(value) -> bool:
    """An int or a float, not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _expand(pattern: str, where: str, registry: list[str]) -> list[str]:
    names = sorted(fnmatch.filter(registry, pattern)) if any(c in pattern for c in "*?[") else [pattern]
    _require(bool(names) and all(n in registry for n in names), where,
             f"unknown policy {pattern!r}; known: {', '.join(registry)}")
    return names


def parse_recipe(data: dict, registry: list[str] | None = None) -> Recipe:
    """Validate plain data into a Recipe; every error names the field."""
    check_params = registry is None  # a given registry need not name constructible policies
    if registry is None:
        from clothflat.experts import POLICIES  # the experts import the env: parsing a recipe alone does not

        registry = sorted(POLICIES)
    _require(isinstance(data, dict), "<top>", "a recipe is a mapping")
    unknown = sorted(set(data) - _TOP_FIELDS)
    _require(not unknown, unknown[0] if unknown else "", "unknown field")
    for key in ("name", "version", "seed", "groups"):
        _require(key in data, key, "missing")
    _require(isinstance(data["name"], str) and data["name"].strip() != "", "name", "must be a non-empty string")
    version = str(data["version"]).removeprefix("v")
    _require(bool(SEMVER.match(version)), "version", f"{data['version']!r} is not semver X.Y.Z")
    seed = data["seed"]
    _require(_is_int(seed, 0), "seed", f"{seed!r} is not an int >= 0")
    steps = data.get("steps", 20)
    _require(_is_int(steps, 1), "steps", f"{steps!r} is not an int >= 1")
    storage = data.get("storage", "image")
    _require(storage in STORAGES, "storage", f"{storage!r} is not one of {STORAGES}")
    keys = data.get("image_keys", IMAGE_KEYS)
    _require(isinstance(keys, (list, tuple)), "image_keys", f"{keys!r} is not a list of names from {IMAGE_KEYS}")
    keys = tuple(keys)
    _require(len(keys) > 0 and set(keys) <= set(IMAGE_KEYS) and len(set(keys)) == len(keys), "image_keys",
             f"{list(keys)!r} must be distinct names from {IMAGE_KEYS}")
    shard = data.get("shard_episodes", 50)
    _require(_is_int(shard, 1), "shard_episodes", f"{shard!r} is not an int >= 1")
    physics = data.get("physics", DEFAULT_PHYSICS)
    _require(physics in PHYSICS, "physics", f"{physics!r} is not one of {', '.join(PHYSICS)}")
    env = data.get("env", {}) or {}
    _require(isinstance(env, dict), "env", "must be a mapping of ClothConfig fields")
    try:
        ClothConfig.from_dict({**ClothConfig.for_physics(physics).to_dict(), **env})
    except (TypeError, ValueError) as err:
        raise RecipeError(f"recipe field 'env': {err}") from None
    states = data.get("states", "dev")
    _require(isinstance(states, str) and states != "eval", "states",
             f"{states!r}: use 'dev', 'all' or a bank path (the eval states are reserved)")
    groups_data = data["groups"]
    _require(isinstance(groups_data, list) and len(groups_data) > 0, "groups", "must be a non-empty list")
    groups = tuple(_parse_group(g, f"groups[{i}]", registry, check_params) for i, g in enumerate(groups_data))
    total = sum(g.episodes for g in groups)
    test = data.get("test_episodes", 0)
    _require(_is_int(test, 0) and test < total, "test_episodes", f"{test!r} must be in [0, {total})")
    siblings = _parse_siblings(data.get("siblings"), _require)
    return Recipe(data["name"], version, seed, steps, storage, keys, shard, env, states, test, groups,
                  str(data.get("description", "")), siblings, physics)


def _parse_group(g: dict, where: str, registry: list[str], check_params: bool) -> Group:
    _require(isinstance(g, dict), where, "must be a mapping")
    unknown = sorted(set(g) - _GROUP_FIELDS)
    _require(not unknown, f"{where}.{unknown[0]}" if unknown else where, "unknown field")
    episodes = g.get("episodes")
    _require(_is_int(episodes, 1), f"{where}.episodes", f"{episodes!r} is not an int >= 1")
    start = g.get("start", "crumpled")
    _require(start in STARTS, f"{where}.start", f"{start!r} is not one of {STARTS}")
    min_nc = g.get("min_nc", 0.85 if start == "flattened" else 0.0)
    _require(_is_number(min_nc) and 0 <= min_nc < 1, f"{where}.min_nc", f"{min_nc!r} not in [0, 1)")
    entries = g.get("policies")
    _require(isinstance(entries, list) and len(entries) > 0, f"{where}.policies", "must be a non-empty list")
    shares = []
    for k, e in enumerate(entries):
        at = f"{where}.policies[{k}]"
        _require(isinstance(e, dict), at, "must be a mapping with policy and fraction")
        unknown = sorted(set(e) - _ENTRY_FIELDS)
        _require(not unknown, f"{at}.{unknown[0]}" if unknown else at, "unknown field")
        raw = e.get("policy")
        raw = [raw] if isinstance(raw, str) else raw
        _require(isinstance(raw, list) and raw and all(isinstance(n, str) for n in raw), f"{at}.policy",
                 "must be a policy name or a list of names (globs allowed)")
        names = tuple(n for pattern in raw for n in _expand(pattern, f"{at}.policy", registry))
        fraction = e.get("fraction")
        _require(_is_number(fraction) and 0 < fraction <= 1, f"{at}.fraction",
                 f"{fraction!r} not in (0, 1]")
        params = e.get("params", {}) or {}
        _require(isinstance(params, dict), f"{at}.params", "must be a mapping")
        if check_params:
            _check_params(names, params, f"{at}.params")
        shares.append(PolicyShare(names, float(fraction), params))
    total = sum(s.fraction for s in shares)
    _require(abs(total - 1.0) < 1e-6, f"{where}.policies", f"fractions sum to {total:.6g}, not 1")
    return Group(episodes, start, float(min_nc), tuple(shares))


def _check_params(names: tuple[str, ...], params: dict, where: str) -> None:
    """Build each named policy with `params` once, so that a bad parameter fails here, before any work."""
    from clothflat.experts import make_policy

    for name in names:
        try:
            make_policy(name, seed=0, **params)
        except (TypeError, ValueError) as err:
            raise RecipeError(f"recipe field {where!r}: {params!r} does not suit policy {name!r}: {err}") from None


def _parse_siblings(data, require) -> SiblingSpec | None:
    """The recipe's `siblings` mapping as a SiblingSpec (None when absent); `require(ok, where, message)`."""
    if data is None:
        return None
    require(isinstance(data, dict), "siblings", "must be a mapping of candidates, lead_steps, noisy, noise")
    unknown = sorted(set(data) - set(SiblingSpec.__dataclass_fields__))
    require(not unknown, f"siblings.{unknown[0]}" if unknown else "siblings", "unknown field")
    spec = SiblingSpec(**data)
    for name, low in (("candidates", 2), ("lead_steps", 0), ("noisy", 0)):
        value = getattr(spec, name)
        require(_is_int(value, low), f"siblings.{name}",
                f"{value!r} is not an int >= {low}")
    require(spec.noisy <= spec.candidates - 1, "siblings.noisy",
            f"{spec.noisy} noisy copies leave no room in {spec.candidates} candidates (the oracle's is one)")
    require(_is_number(spec.noise) and 0 < spec.noise <= 1, "siblings.noise",
            f"{spec.noise!r} not in (0, 1]")
    return spec


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader refusing a key given twice in one mapping (safe_load keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *anchor` merges on purpose
                continue
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, Hashable):  # the safe loader refuses it below
                continue
            if key in seen:
                raise yaml.constructor.ConstructorError("while reading a mapping", node.start_mark,
                                                        f"key {key!r} given twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_recipe(path_or_name: str | Path) -> Recipe:
    """Load a recipe file, or a shipped recipe by name (tiny, small, mix56k, siblings)."""
    path = Path(path_or_name)
    if not path.is_file() and not path.suffix:  # a name (a folder of that name here does not shadow it)
        path = recipes_dir() / f"{path_or_name}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"no recipe {path_or_name!r} (looked for {path}" +
                                (", a folder)" if path.is_dir() else ")"))
    try:
        data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except UnicodeDecodeError as err:
        raise RecipeError(f"recipe {path} is not text: {err}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise RecipeError(f"recipe {path} is not valid YAML: {getattr(err, 'problem', None) or err}{where}") from None
    return parse_recipe(data)


def recipes_dir() -> Path:
    """The repository's `datasets/` folder of shipped recipes."""
    return Path(__file__).resolve().parents[2] / "datasets"
