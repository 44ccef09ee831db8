"""Generate a recipe's episodes as one LeRobot dataset, sharded, resumable, on local processes or Ray.

Episode i depends only on (recipe, i): its seed, start state and policy come from the plan. Shards of
`shard_episodes` consecutive episodes are written to `OUT/.shards/shard-NNNNN` (built under a temporary
name and renamed when complete), so a run killed at any point resumes with `resume=True` to the same
bytes. When every shard is there they are merged into `OUT` and the shards are removed; clothflat's
metadata file `meta/clothflat.json` is written last and marks a complete dataset.
"""

from __future__ import annotations

import inspect
import io
import json
import multiprocessing as mp
import os
import shutil
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from tqdm import tqdm

from clothflat.cluster import init_ray
from clothflat.data.lerobot_io import (
    CLOTHFLAT_META, EPISODES_META, FPS, SHARDS, VIDEO_BACKEND, EpisodeRecord, dataset_features, episode_frames,
    policy_table, quiet_library_progress,
)
from clothflat.data.merge import merge_shards
from clothflat.data.recipe import EpisodeSpec, Recipe, parse_recipe
from clothflat.data.siblings import run_group, sibling_frames
from clothflat.env import ClothFlattenEnv, load_states
from clothflat.experts import POLICIES, make_policy
from clothflat.jsonfiles import read_json, write_json
from clothflat.paths import out_folder
from clothflat.threads import share_cores, worker_pool

PLAN_FILE = "plan.json"
_worker_env: dict = {}


def _env_for(recipe: Recipe):
    """One environment per process and configuration, reused across episodes."""
    key = json.dumps(recipe.cloth_config().to_dict(), sort_keys=True)
    if key not in _worker_env:
        _worker_env[key] = ClothFlattenEnv(recipe.cloth_config())
    return _worker_env[key]


def start_state_index(bank, spec: EpisodeSpec) -> int:
    """The bank index an episode starts from: uniform over states with initial NC >= the group's min_nc."""
    eligible = np.flatnonzero(bank.initial_nc >= spec.min_nc)
    if len(eligible) == 0:
        raise ValueError(f"no start state with initial NC >= {spec.min_nc} in the bank")
    return int(eligible[np.random.default_rng(spec.seed).integers(len(eligible))])


def make_episode_policy(spec: EpisodeSpec, config):
    """The episode's policy, given the env configuration when its constructor takes one."""
    params = dict(spec.params)
    if "config" in inspect.signature(POLICIES[spec.policy]).parameters:
        params["config"] = config
    return make_policy(spec.policy, seed=spec.seed, **params)


def run_episode(recipe: Recipe, spec: EpisodeSpec, bank) -> tuple[dict, dict]:
    """Roll out one planned episode; returns (stacked arrays, its metadata record)."""
    env = _env_for(recipe)
    names = policy_table()
    state = start_state_index(bank, spec)
    policy = make_episode_policy(spec, env.config)
    obs, info = env.reset(options={"state": bank[state]})
    if recipe.siblings is not None:
        return _sibling_episode(recipe, spec, bank, state, env, policy, obs, info, names)
    record = EpisodeRecord(recipe.image_keys, obs, info)
    for _ in range(recipe.steps):
        action = np.asarray(policy(obs, info), dtype=np.float32)
        acting = getattr(policy, "active_name", spec.policy)
        obs, reward, _, _, info = env.step(action)
        record.add(obs, action, reward, info, names.index(acting), stop=getattr(policy, "stopped", False))
    episode, unstable = record.arrays(), record.unstable
    meta = {"episode_index": spec.index, "policy": spec.policy, "params": spec.params, "group": spec.group,
            "start": spec.start, "state_instance": int(bank.instance[state]), "initial_nc": float(episode["nc"][0]),
            "final_nc": float(episode["nc"][-1]), "seed": spec.seed, "split": spec.split, "sim_unstable": unstable}
    return episode, meta


def _sibling_episode(recipe: Recipe, spec: EpisodeSpec, bank, state: int, env, policy, obs, info, names):
    """A sibling recipe's episode: one group of candidate outcomes from a root state (clothflat.data.siblings)."""
    rng = np.random.default_rng([spec.seed, 1])
    group, unstable = run_group(env, policy, recipe.siblings, recipe.image_keys, obs, info, rng, names)
    meta = {"episode_index": spec.index, "policy": spec.policy, "params": spec.params, "group": spec.group,
            "start": spec.start, "state_instance": int(bank.instance[state]), "initial_nc": float(group["nc"][0]),
            "final_nc": float(group["nc"][1:].max()), "seed": spec.seed, "split": spec.split,
            "sim_unstable": unstable}
    return group, meta


def shard_specs(recipe: Recipe, shard: int, plan: list[EpisodeSpec] | None = None) -> list[EpisodeSpec]:
    """The planned episodes of shard `shard`."""
    plan = plan if plan is not None else recipe.plan()
    return plan[shard * recipe.shard_episodes:(shard + 1) * recipe.shard_episodes]


def build_shard(recipe: Recipe, shard: int, root: Path, progress=None) -> Path:
    """Write shard `shard` as a LeRobot dataset at `root` (which must not exist)."""
    bank = load_states(recipe.states, recipe.physics)
    features = dataset_features(recipe.image_keys, recipe.storage, recipe.cloth_config().image_size)
    ds = LeRobotDataset.create(f"clothflat/{recipe.name}", fps=FPS, features=features, root=root,
                               use_videos=recipe.storage == "video", video_backend=VIDEO_BACKEND)
    records = []
    for spec in shard_specs(recipe, shard):
        episode, meta = run_episode(recipe, spec, bank)
        frames = sibling_frames(episode, recipe.image_keys) if recipe.siblings is not None \
            else episode_frames(episode, recipe.image_keys)
        for frame in frames:
            ds.add_frame(frame)
        with quiet_library_progress():
            ds.save_episode(parallel_encoding=False)  # workers are daemonic processes: no encoder pool of their own
        records.append(meta)
        if progress is not None:
            progress(1)
    ds.finalize()
    (root / EPISODES_META).write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in records))
    return root


def _build_shard_into(recipe_dict: dict, shard: int, shards_dir: str, queue=None) -> int:
    """Local-process worker: build a shard under a temporary name, then rename it into place."""
    recipe = parse_recipe(recipe_dict)
    final = Path(shards_dir) / f"shard-{shard:05d}"
    tmp = final.with_name(f"{final.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    build_shard(recipe, shard, tmp, progress=(lambda n: queue.put(n)) if queue is not None else None)
    os.rename(tmp, final)
    return shard


def _build_shard_bytes(recipe_dict: dict, shard: int) -> bytes:
    """Ray worker: build a shard in local scratch space and return it as a tar archive."""
    share_cores()  # torch threads = this Ray task's CPUs
    recipe = parse_recipe(recipe_dict)
    with tempfile.TemporaryDirectory() as scratch:
        root = build_shard(recipe, shard, Path(scratch) / "shard")
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w") as tar:
            tar.add(root, arcname=".")
        return buffer.getvalue()


def _prepare(recipe: Recipe, out: Path, resume: bool) -> Path:
    """Check the output folder against the recipe and return the shards folder."""
    shards_dir = out / SHARDS
    plan_file = shards_dir / PLAN_FILE
    out_folder(out, "output folder")
    if (out / CLOTHFLAT_META).exists():
        done = read_json(out / CLOTHFLAT_META)
        if done.get("recipe_hash") != recipe.content_hash():
            raise ValueError(f"{out} holds a finished dataset of another recipe ({done.get('recipe', {}).get('name')})")
        return shards_dir
    if out.exists() and any(out.iterdir()) and not resume:
        raise ValueError(f"output folder {out} is not empty; pass --resume to continue an interrupted run")
    if plan_file.exists():
        plan = read_json(plan_file)
        if not isinstance(plan, dict) or "recipe_hash" not in plan:
            raise ValueError(f"{plan_file} is damaged (no recipe_hash): the shards beside it cannot be matched to "
                             f"a recipe; use another output folder")
        if plan["recipe_hash"] != recipe.content_hash():
            raise ValueError(f"{out} holds shards of a different recipe; use another output folder")
    shards_dir.mkdir(parents=True, exist_ok=True)
    write_json(plan_file, {"recipe_hash": recipe.content_hash(), "recipe": recipe.to_dict()})
    for leftover in shards_dir.glob("shard-*.tmp-*"):
        shutil.rmtree(leftover)
    return shards_dir


def generate(recipe: Recipe, out: str | Path, workers: int = 1, backend: str = "local",
             ray_address: str | None = None, resume: bool = False, progress: bool = True) -> Path:
    """Generate `recipe` into the LeRobot dataset folder `out`; see the module docstring."""
    out = Path(out)
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; choose local or ray")
    if workers < 1:
        raise ValueError(f"workers={workers}: at least 1")
    shards_dir = _prepare(recipe, out, resume)
    if (out / CLOTHFLAT_META).exists():
        shutil.rmtree(shards_dir, ignore_errors=True)  # a run killed while it removed its merged shards
        return out
    todo = [k for k in range(recipe.num_shards) if not (shards_dir / f"shard-{k:05d}").exists()]
    done_episodes = recipe.episodes - sum(len(shard_specs(recipe, k)) for k in todo)
    began = time.perf_counter()
    bar = tqdm(total=recipe.episodes, initial=done_episodes, desc=f"generating {recipe.name}", unit="ep",
               disable=not progress, smoothing=0.1)
    try:
        if backend == "ray":
            _run_ray(recipe, todo, shards_dir, ray_address, bar)
        elif workers == 1:
            for k in todo:
                _build_shard_into(recipe.to_dict(), k, str(shards_dir), _BarQueue(bar))
        else:
            _run_local(recipe, todo, shards_dir, workers, bar)
    finally:
        bar.close()
    generated = f"generated {recipe.episodes - done_episodes} episodes in {time.perf_counter() - began:.1f} s"
    return merge_shards(recipe, out, report=(lambda line: print(f"{generated}; {line}")) if progress else _silent)


def _silent(line: str) -> None:
    """A report that says nothing (progress off)."""


class _BarQueue:
    """The in-process stand-in for the workers' progress queue."""

    def __init__(self, bar):
        self.bar = bar

    def put(self, n: int) -> None:
        self.bar.update(n)


def _run_local(recipe: Recipe, todo: list[int], shards_dir: Path, workers: int, bar) -> None:
    with mp.get_context("spawn").Manager() as manager, worker_pool(workers) as pool:
        queue = manager.Queue()
        pending = [pool.apply_async(_build_shard_into, (recipe.to_dict(), k, str(shards_dir), queue)) for k in todo]
        while pending:
            while not queue.empty():
                bar.update(queue.get())
            for job in [j for j in pending if j.ready()]:
                job.get()  # re-raise a worker's error
                pending.remove(job)
            if pending:
                pending[0].wait(0.2)
        while not queue.empty():
            bar.update(queue.get())


def _run_ray(recipe: Recipe, todo: list[int], shards_dir: Path, address: str | None, bar) -> None:
    import ray  # only --backend ray needs it

    init_ray(address)
    remote = ray.remote(_build_shard_bytes)
    jobs = {remote.remote(recipe.to_dict(), k): k for k in todo}
    while jobs:
        ready, _ = ray.wait(list(jobs), num_returns=1)
        shard = jobs.pop(ready[0])
        final = shards_dir / f"shard-{shard:05d}"
        tmp = final.with_name(f"{final.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        with tarfile.open(fileobj=io.BytesIO(ray.get(ready[0]))) as tar:
            tar.extractall(tmp, filter="data")
        os.rename(tmp, final)
        bar.update(len(shard_specs(recipe, shard)))
