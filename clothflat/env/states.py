"""The bank of crumpled initial states: building, tiers, the eval/dev split, versioned files."""

from __future__ import annotations

import hashlib
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from clothflat.env.cloth import ClothSim
from clothflat.env.config import DEFAULT_PHYSICS, ClothConfig, physics_name
from clothflat.env.crumple import CrumpleConfig, crumple

BANK_FORMAT_VERSION = "1.0.0"
# The authors' tier bins on the initial NC (reference section 1); NC outside every bin is untiered (-1).
DEFAULT_TIER_BINS: tuple[tuple[float, float], ...] = ((0.9, 1.0), (0.65, 0.85), (0.55, 0.65), (0.4, 0.45), (0.0, 0.35))
UNTIERED = -1
BANKS = Path(__file__).parent / "banks"  # the packaged banks: 1,000 states each, seed 0
# Task v3 plays v2's states: the same physics and crumple, the cloth centred under the camera; a state is
# vertex positions on the table, and NC and tiers are measured there, so only the camera's view differs.
BANK_OF_TASK = {"v3": "v2"}
# Banks shipped as their recipe (banks/default-<physics>.json: the parameters and the content hash) rather
# than their 5.8 MB of states, built on first use into the user's cache and checked against that hash: v1's,
# the bank of clothflat 0.6 (v1 is kept so that old results replay; no recipe of today's uses it).
BUILT_ON_DEMAND = ("v1",)


def bank_cache() -> Path:
    """Where banks built on demand are kept: $CLOTHFLAT_CACHE/banks, by default ~/.cache/clothflat/banks."""
    return Path(os.environ.get("CLOTHFLAT_CACHE") or Path.home() / ".cache" / "clothflat") / "banks"


def _bank_physics(physics: str) -> str:
    """The physics whose bank the task `physics` plays ('v1-fast' -> 'v1', 'v3' -> 'v2')."""
    task = physics_name(physics).split("-")[0]
    return BANK_OF_TASK.get(task, task)


def packaged_bank(physics: str = DEFAULT_PHYSICS) -> Path:
    """The bank file of the task `physics` ('v1' and 'v1-fast' share v1's bank, kept in `bank_cache()`
    once built; 'v2', 'v3' and their '-fast' twins v2's, packaged)."""
    bank = _bank_physics(physics)
    return (bank_cache() if bank in BUILT_ON_DEMAND else BANKS) / f"default-{bank}.npz"


def bank_recipe(physics: str) -> Path:
    """The packaged recipe of a bank built on demand (its build parameters and content hash)."""
    return BANKS / packaged_bank(physics).with_suffix(".json").name


def assign_tier(nc: float, bins: tuple[tuple[float, float], ...] = DEFAULT_TIER_BINS) -> int:
    """Index of the first bin [lo, hi] holding `nc`, or -1."""
    for tier, (lo, hi) in enumerate(bins):
        if lo <= nc <= hi:
            return tier
    return UNTIERED


@dataclass
class StateBank:
    """Resting crumpled states (vertex joint positions) with their initial NC, tier and split."""

    qpos: np.ndarray  # (N, nq) float64
    initial_nc: np.ndarray  # (N,)
    tier: np.ndarray  # (N,) int, -1 untiered
    is_eval: np.ndarray  # (N,) bool
    instance: np.ndarray  # (N,) instance index in the build (its seed is derived from it)
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.qpos)

    def __getitem__(self, i: int) -> dict:
        """One state, in the form `ClothFlattenEnv.reset(options={"state": ...})` takes."""
        return {"qpos": self.qpos[i], "instance": int(self.instance[i]), "tier": int(self.tier[i]),
                "initial_nc": float(self.initial_nc[i])}

    def subset(self, mask: np.ndarray, name: str) -> "StateBank":
        """The states where `mask` holds, keeping the metadata."""
        return StateBank(self.qpos[mask], self.initial_nc[mask], self.tier[mask], self.is_eval[mask],
                         self.instance[mask], {**self.meta, "split": name})

    def split(self, name: str) -> "StateBank":
        """'eval', 'dev' or 'all'."""
        if name == "all":
            return self
        if name not in ("eval", "dev"):
            raise ValueError(f"unknown split {name!r}; choose eval, dev or all")
        return self.subset(self.is_eval if name == "eval" else ~self.is_eval, name)

    def tier_counts(self) -> dict[int, int]:
        """Number of states per tier (-1 = untiered)."""
        values, counts = np.unique(self.tier, return_counts=True)
        return {int(v): int(c) for v, c in zip(values, counts)}

    def content_hash(self) -> str:
        """SHA-256 of the arrays and the parameters (not of the hash itself)."""
        h = hashlib.sha256()
        for a in (self.qpos, self.initial_nc, self.tier, self.is_eval, self.instance):
            h.update(np.ascontiguousarray(a).tobytes())
        params = {k: v for k, v in self.meta.items() if k not in ("hash", "split")}
        h.update(json.dumps(params, sort_keys=True).encode())
        return h.hexdigest()

    def save(self, path: str | Path) -> Path:
        """Write one compressed .npz with the parameters and the content hash."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {**self.meta, "hash": self.content_hash()}
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")  # two writers never share one
        np.savez_compressed(tmp, qpos=self.qpos, initial_nc=self.initial_nc, tier=self.tier, is_eval=self.is_eval,
                            instance=self.instance, meta=np.array(json.dumps(meta)))
        os.replace(tmp, path)
        self.meta = meta
        return path

    @classmethod
    def load(cls, path: str | Path) -> "StateBank":
        """Read a bank, refusing a damaged file or one whose hash does not match its content."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no state bank at {path}")
        try:
            with np.load(path) as f:
                bank = cls(f["qpos"], f["initial_nc"], f["tier"], f["is_eval"], f["instance"],
                           json.loads(str(f["meta"])))
        except Exception as err:  # noqa: BLE001 - any read failure means a damaged file
            raise ValueError(f"state bank {path} is damaged or not a bank: {err}") from err
        if bank.meta.get("hash") != bank.content_hash():
            raise ValueError(f"state bank {path} fails its hash check (stored {bank.meta.get('hash')})")
        sizes = {name: len(getattr(bank, name)) for name in ("qpos", "initial_nc", "tier", "is_eval", "instance")}
        if len(set(sizes.values())) > 1 or bank.qpos.ndim != 2 or not np.isfinite(bank.qpos).all():
            raise ValueError(f"state bank {path} is inconsistent (lengths {sizes}, qpos {bank.qpos.shape}, "
                             f"{int((~np.isfinite(bank.qpos)).sum())} non-finite positions)")
        return bank


def _make_instances(args: tuple) -> list[tuple[np.ndarray, float]]:
    """Worker: crumple the given instances; each one's RNG derives from (seed, instance)."""
    indices, seed, cloth, crumple_cfg = args
    sim = ClothSim(ClothConfig.from_record(cloth))
    out = []
    for i in indices:
        crumple(sim, np.random.default_rng([seed, i]), CrumpleConfig(**crumple_cfg))
        out.append((sim.vertex_qpos(), sim.coverage() / sim.flat_coverage))
    return out


def build_bank(
    count: int = 1000,
    eval_count: int = 100,
    seed: int = 0,
    bins: tuple[tuple[float, float], ...] = DEFAULT_TIER_BINS,
    cloth: ClothConfig | None = None,
    crumple_config: CrumpleConfig | None = None,
    workers: int = 1,
    progress: bool = True,
) -> StateBank:
    """Crumple `count` instances, assign tiers and reserve `eval_count` of them, stratified by tier."""
    if count < 1 or not 0 <= eval_count <= count:
        raise ValueError(f"need count >= 1 and 0 <= eval_count <= count, got count={count}, eval_count={eval_count}")
    cloth = cloth or ClothConfig()
    crumple_config = crumple_config or CrumpleConfig.for_physics(cloth.physics)
    meta = {
        "format_version": BANK_FORMAT_VERSION,
        "seed": seed,
        "count": count,
        "eval_count": eval_count,
        "tier_bins": [list(b) for b in bins],
        "physics": cloth.physics,
        "cloth": cloth.to_dict(),
        "crumple": crumple_config.to_dict(),
    }
    return _bank_from_parameters(meta, workers, progress)


def _bank_from_parameters(meta: dict, workers: int, progress: bool) -> StateBank:
    """Crumple the instances a bank's parameters describe, assign their tiers and reserve the eval split."""
    count, seed = meta["count"], meta["seed"]
    chunks = [list(range(i, min(i + 10, count))) for i in range(0, count, 10)]
    jobs = [(c, seed, meta["cloth"], meta["crumple"]) for c in chunks]
    results: list[tuple[np.ndarray, float]] = []
    bar = tqdm(total=count, desc="crumpling", unit="state", disable=not progress)
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            for part in pool.map(_make_instances, jobs):
                results.extend(part)
                bar.update(len(part))
    else:
        for job in jobs:
            part = _make_instances(job)
            results.extend(part)
            bar.update(len(part))
    bar.close()
    nc = np.array([r[1] for r in results])
    bins = tuple(tuple(b) for b in meta["tier_bins"])
    tier = np.array([assign_tier(x, bins) for x in nc], dtype=np.int64)
    return StateBank(np.stack([r[0] for r in results]), nc, tier, stratified_eval(tier, meta["eval_count"]),
                     np.arange(count), {k: v for k, v in meta.items() if k != "hash"})


def rebuild_bank(recipe: str | Path, out: str | Path, workers: int = 1, progress: bool = True) -> StateBank:
    """Build the bank a recipe file (a bank's parameters and content hash, JSON) describes and save it to
    `out`, refusing, without writing, a result whose hash differs from the recorded one."""
    recipe = Path(recipe)
    try:
        meta = json.loads(recipe.read_text())
        missing = [k for k in ("seed", "count", "eval_count", "tier_bins", "cloth", "crumple", "hash") if k not in meta]
    except (OSError, ValueError) as err:
        raise ValueError(f"bank recipe {recipe} is unreadable: {err}") from err
    if missing:
        raise ValueError(f"bank recipe {recipe} lacks {', '.join(missing)}")
    bank = _bank_from_parameters(meta, workers, progress)
    if (built := bank.content_hash()) != meta["hash"]:
        raise ValueError(f"the bank rebuilt from {recipe} has hash {built[:12]}, not the recorded "
                         f"{meta['hash'][:12]}: this MuJoCo or NumPy crumples differently; nothing was written")
    bank.save(out)
    return bank


def bank_file(physics: str = DEFAULT_PHYSICS) -> Path:
    """The bank file of `physics`, built first (a few minutes) when it is one of BUILT_ON_DEMAND and absent."""
    path = packaged_bank(physics)
    if not path.exists() and _bank_physics(physics) in BUILT_ON_DEMAND:
        print(f"building the state bank of physics {physics} from {bank_recipe(physics).name} into {path} "
              "(once; 1,000 states, a few minutes)", flush=True)
        rebuild_bank(bank_recipe(physics), path, workers=min(4, os.cpu_count() or 1))
    return path


def stratified_eval(tier: np.ndarray, eval_count: int) -> np.ndarray:
    """Reserve `eval_count` instances, taking tiers in turn (lowest index first); untiered ones last."""
    queues = [list(np.flatnonzero(tier == t)) for t in sorted(set(tier.tolist()) - {UNTIERED})]
    queues.append(list(np.flatnonzero(tier == UNTIERED)))
    chosen: list[int] = []
    while len(chosen) < eval_count:
        for q in queues[:-1] if any(queues[:-1]) else queues[-1:]:
            if q and len(chosen) < eval_count:
                chosen.append(q.pop(0))
    mask = np.zeros(len(tier), dtype=bool)
    mask[chosen] = True
    return mask


def load_states(name: str = "eval", physics: str = DEFAULT_PHYSICS) -> StateBank:
    """A bank by name: 'eval', 'dev' or 'all' of the bank shipped with clothflat for `physics` (1,000
    states built from seed 0 at that physics; v1's built on first use), or the path of a bank file (all of it), or `PATH:eval` /
    `PATH:dev` for a split of a bank file (e.g. the eval states of a bank built with `clothflat states
    build --seed ...`)."""
    if name in ("eval", "dev", "all"):
        return StateBank.load(bank_file(physics)).split(name)
    path, _, split = str(name).rpartition(":")
    if path and split in ("eval", "dev", "all"):
        return StateBank.load(path).split(split)
    return StateBank.load(name)


def mask_readings(env, bank: StateBank, indices, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The observed cloth mask's pixel count and the true NC (two arrays) of the bank states `indices`,
    each restored in `env` (a ClothFlattenEnv)."""
    indices = [int(i) for i in indices]
    pixels, nc = np.zeros(len(indices)), np.zeros(len(indices))
    for k, i in enumerate(tqdm(indices, desc="states", unit="state", disable=not progress)):
        obs, info = env.reset(options={"state": bank[i]})
        pixels[k], nc[k] = obs["mask"].sum(), info["nc"]
    return pixels, nc
