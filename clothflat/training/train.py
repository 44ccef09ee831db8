"""The training loop: decoded-cache batches, a background loader, LeRobot-layout checkpoints that resume
exactly (the batch and augmentation randomness of update k derive from (seed, k))."""

from __future__ import annotations

import contextlib
import json
import shutil
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
from lerobot.optim.optimizers import load_optimizer_state, save_optimizer_state
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from tqdm import tqdm

from clothflat.data.cache import build_cache, cache_batch, sibling_batch
from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.data.particles import build_vertex_cache
from clothflat.env.config import ClothConfig, task_framing
from clothflat.jsonfiles import read_json, replacing
from clothflat.training import distributed
from clothflat.training.collect import SAVED, PlannerEpisodes, collect_round
from clothflat.training.flags import TrainConfig
from clothflat.training.stock import selected_episodes

CHECKPOINTS = "checkpoints"
# what a resumed run may set otherwise than the run it resumes (also every collect_* field: the planner in
# the loop can start at a resume), everything else must match
RESUMABLE = frozenset({"steps", "time_budget_s", "log_freq", "save_freq", "eval_freq", "eval_episodes",
                       "output_dir", "resume"})


def native_bf16_cpu(cpuinfo: Path = Path("/proc/cpuinfo")) -> bool | None:
    """Whether this machine's CPU computes bf16 natively (x86 `avx512_bf16` or `amx_bf16`, Arm `bf16` among
    the `cpuinfo` flags); None where that cannot be read. Without it, bf16 autocast on the CPU is emulated."""
    try:
        flags = set(cpuinfo.read_text().split())
    except OSError:
        return None
    return bool(flags & {"avx512_bf16", "amx_bf16", "bf16"})


def train_split(root: Path) -> np.ndarray | None:
    """Episode indices of the dataset's train split (info.json `splits`), or None for all."""
    info = read_json(root / "meta" / "info.json")
    span = info.get("splits", {}).get("train")
    if not span:
        return None
    lo, hi = (int(x) for x in span.split(":"))
    return np.arange(lo, hi)


def dataset_layout(root: Path) -> str:
    """"sequence" (episodes of consecutive steps) or "siblings" (clothflat.data.siblings) from the dataset's
    clothflat metadata (datasets from before sibling recipes are sequences)."""
    meta = Path(root) / CLOTHFLAT_META
    if not meta.exists():
        raise FileNotFoundError(f"{root} has no {CLOTHFLAT_META}: not a complete clothflat dataset")
    return read_json(meta).get("layout", "sequence")


def dataset_task(root: Path, siblings_root: Path | str | None = None) -> str:
    """The task (a ClothConfig.for_physics name, or 'custom') that a dataset was simulated at; a sibling
    dataset of another camera framing than `root`'s is refused, naming both."""
    def task_of(folder) -> str:
        return ClothConfig.from_record(read_json(Path(folder) / CLOTHFLAT_META)["cloth_config"]).physics

    task = task_of(root)
    if siblings_root:
        other = task_of(siblings_root)
        if task_framing(other) != task_framing(task):
            raise ValueError(f"--siblings_root={siblings_root} was made at task {other} ({task_framing(other)} "
                             f"framing), --dataset.root={root} at task {task} ({task_framing(task)} framing): "
                             f"their images and actions mean other places; generate both at one task")
    return task


def make_policy(config, device: str):
    """A fresh policy of the registered type `config.type` (any `--policy.type`), on `device`."""

    config.device = device
    return get_policy_class(config.type)(config).to(device)


def _update_key(seed: int, step: int, rank: int = 0, world: int = 1) -> list[int]:
    """What seeds update `step`'s batch and augmentation: (seed, step), and the rank when there are several."""
    return [seed, step] if world == 1 else [seed, step, rank]


def _step_seed(seed: int, step: int, rank: int = 0, world: int = 1) -> int:
    return int(np.random.SeedSequence(_update_key(seed, step, rank, world)).generate_state(1)[0])


def save_checkpoint(out: Path, step: int, policy, optimizer, cfg: TrainConfig,
                    collected: PlannerEpisodes | None = None) -> Path:
    """checkpoints/<step>/pretrained_model (config.json, model.safetensors, the processors) and training_state
    (optimizer, step, the planner's collected episodes); `checkpoints/last` points at the newest."""
    ckpt = out / CHECKPOINTS / f"{step:06d}"
    tmp = ckpt.with_name(ckpt.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)  # what a run killed while saving left
    policy.save_pretrained(tmp / "pretrained_model")
    for processor in make_pre_post_processors(policy.config):  # the type's make_<type>_pre_post_processors
        processor.save_pretrained(tmp / "pretrained_model")
    (tmp / "pretrained_model" / "train_config.json").write_text(json.dumps(cfg.to_dict(), indent=2, default=str))
    (tmp / "training_state").mkdir(parents=True, exist_ok=True)
    save_optimizer_state(optimizer, tmp / "training_state")
    (tmp / "training_state" / "training_step.json").write_text(json.dumps({"step": step}))
    if collected is not None:
        collected.save(tmp / "training_state" / SAVED)
    if ckpt.exists():
        shutil.rmtree(ckpt)
    tmp.rename(ckpt)
    last = out / CHECKPOINTS / "last"
    with replacing(last) as link:  # a new link renamed over the old one: `last` never goes missing
        link.symlink_to(ckpt.name)
    return ckpt


def resume_changes(saved: dict, now: dict) -> list[str]:
    """The training settings (`name=saved -> now`) in which a resumed run differs from the one it resumes,
    except those a resumed run may change (RESUMABLE, and the policy's device) and the task its data were
    made at (`policy.trained_task`, which train() reads off the dataset: other data show as dataset_root)."""
    def same(key: str, a, b) -> bool:  # dataset folders compare as resolved paths
        if key in ("dataset_root", "siblings_root") and a and b:
            return Path(a).resolve() == Path(b).resolve()
        return a == b

    saved, now = (json.loads(json.dumps(d, default=str)) for d in (saved, now))  # tuples as lists, as saved
    flat = [(k, v) for k, v in saved.items() if k != "policy"] + \
        [(f"policy.{k}", v) for k, v in (saved.get("policy") or {}).items() if k not in ("device", "trained_task")]
    current = {**now, **{f"policy.{k}": v for k, v in (now.get("policy") or {}).items()}}
    return [f"{k}={v!r} -> {current.get(k)!r}" for k, v in flat
            if k not in RESUMABLE and not k.startswith("collect_") and not same(k, v, current.get(k))]


def refuse_changed_resume(cfg: TrainConfig, last: Path) -> None:
    """Refuse `--resume` without a checkpoint at `last`, or with settings other than the run's it resumes."""
    if not last.exists():
        raise FileNotFoundError(f"--resume: no checkpoint at {last}")
    changed = resume_changes(read_json(last / "pretrained_model" / "train_config.json"), cfg.to_dict())
    if changed:
        raise ValueError(f"--resume: {', '.join(changed)} differ from the run in {cfg.output_dir}; resume it as it "
                         f"was started (only {', '.join(sorted(RESUMABLE))}, the collect_* fields and policy.device may change) "
                         f"or train into another --output_dir")


def train(cfg: TrainConfig, device: str | None = None, progress: bool = True, evaluate=None) -> Path:
    """Train and return the output folder; `evaluate(policy, step) -> dict` runs every `eval_freq`."""

    root = Path(cfg.dataset_root)
    out = Path(cfg.output_dir)
    last = out / CHECKPOINTS / "last"
    if cfg.resume:
        refuse_changed_resume(cfg, last)
    if dataset_layout(root) != "sequence":
        raise ValueError(f"--dataset.root={root} holds sibling groups, not sequences: pass it as --siblings_root")
    task = cfg.policy.trained_task = dataset_task(root, cfg.siblings_root)
    device = distributed.rank_device(device or cfg.policy.device or "cpu")
    start = 0
    if cfg.resume:
        policy = get_policy_class(cfg.policy.type).from_pretrained(last / "pretrained_model").to(device)
        start = read_json(last / "training_state" / "training_step.json")["step"]
    else:
        if last.exists():
            raise ValueError(f"{out} already holds checkpoints; pass --resume=true or another --output_dir")
        torch.manual_seed(cfg.seed)
        policy = make_policy(cfg.policy, device)
    rank, world = distributed.init(device)
    if world > 1:
        if cfg.collect_every:
            raise ValueError(f"collect_every={cfg.collect_every}: the planner in the loop runs in one process, "
                             f"not under torchrun ({world} ranks)")
        distributed.broadcast_parameters(policy)
    main = rank == 0
    progress = progress and main
    c = policy.config
    preset = c.get_optimizer_preset()
    optimizer = preset.build(policy.get_optim_params())
    if cfg.resume:
        optimizer = load_optimizer_state(optimizer, last / "training_state")
    if cfg.siblings_root and dataset_layout(Path(cfg.siblings_root)) != "siblings":
        raise ValueError(f"--siblings_root={cfg.siblings_root} is not a sibling dataset (datasets/siblings.yaml)")
    if world > 1 and not main:
        distributed.barrier()  # rank 0 decodes the cache first, the others then open it
    cache = build_cache(root, progress=progress)
    if world > 1 and main:
        distributed.barrier()
    episodes = train_split(root)
    if episodes is None:
        episodes = np.arange(cache.num_episodes)
    if cfg.episode_policies:
        episodes = np.intersect1d(episodes, selected_episodes(root, list(cfg.episode_policies), "episode_policies"))
    if cfg.max_episodes:
        if cfg.max_episodes > len(episodes):
            raise ValueError(f"max_episodes={cfg.max_episodes}: {root} has only {len(episodes)} train episodes")
        episodes = episodes[: cfg.max_episodes]
    if getattr(c, "needs_vertices", False):  # a particle model: the vertices of its episodes, replayed once
        if world > 1:
            raise ValueError(f"{c.type} replays the dataset's vertices in one process: train it without torchrun "
                             f"({world} ranks)")
        cache.arrays["vertices"] = build_vertex_cache(root, cache, episodes, progress=progress)
    siblings = build_cache(cfg.siblings_root, progress=progress) if cfg.siblings_root else None
    sibling_episodes = train_split(Path(cfg.siblings_root)) if siblings is not None else None
    keys = tuple(dict.fromkeys(c.input_keys + c.output_keys))
    amp = torch.autocast(torch.device(device).type, dtype=torch.bfloat16) if c.use_amp else contextlib.nullcontext()
    if c.use_amp and torch.device(device).type == "cpu" and native_bf16_cpu() is False and main:
        warnings.warn("use_amp=True on a CPU without native bf16 (no avx512_bf16 or amx_bf16 in /proc/cpuinfo): "
                      "autocast emulates bf16 here, 3x (an AVX-512 machine) to 15x (an AVX2 one) slower per update than "
                      "fp32; "
                      "--policy.use_amp=false trains in fp32 (other weights than a bf16 run of the same seed)",
                      RuntimeWarning, stacklevel=2)
    out.mkdir(parents=True, exist_ok=True)
    log = (out / "train_log.jsonl").open("a") if main else None

    collected = PlannerEpisodes(keys) if cfg.collect_every else None
    if collected is not None and cfg.resume:
        saved = last / "training_state" / SAVED
        if saved.exists():
            collected.load(saved)
        elif start > cfg.collect_start:
            raise ValueError(f"--resume from update {start} with collect_start={cfg.collect_start}: {saved} is "
                             "missing, so the episodes collected before it cannot be restored")
        elif start == cfg.collect_start:  # a checkpoint of a run without collection: its first round is due now
            records, first_round = collect_round(policy, cfg.collect_episodes, cfg.collect_steps, cfg.seed, 0, keys,
                                                 task=task)
            collected.add(records)
            log.write(json.dumps({"step": start, "round": 0, **first_round}) + "\n")

    def load(step: int):
        rng = np.random.default_rng(_update_key(cfg.seed, step, rank, world))
        online = collected.cache if collected is not None else None
        share = round(cfg.batch_size * cfg.collect_share) if online is not None else 0
        batch = cache_batch(cache, cfg.batch_size - share, c.sequence_length, rng, keys, episodes)
        if share:
            extra = cache_batch(online, share, c.sequence_length, rng, keys)
            batch = {k: torch.cat([batch[k], extra[k]]) for k in batch}
        if siblings is not None:
            batch.update(sibling_batch(siblings, cfg.sibling_groups, rng, c.input_keys, sibling_episodes))
        return batch

    policy.train()
    began = time.perf_counter()
    data_s = model_s = 0.0
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, desc="training", unit="upd",
               disable=not progress)
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(load, start) if start < cfg.steps else None
        for step in bar:
            t0 = time.perf_counter()
            batch = pending.result()
            if step + 1 < cfg.steps:
                pending = pool.submit(load, step + 1)
            t1 = time.perf_counter()
            torch.manual_seed(_step_seed(cfg.seed, step, rank, world))
            batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
            with amp:
                loss, terms = policy.forward(batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if world > 1:
                distributed.average_gradients(policy, world)
            grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), preset.grad_clip_norm)
            optimizer.step()
            t2 = time.perf_counter()
            data_s += t1 - t0
            model_s += t2 - t1
            done = step + 1
            if done % cfg.log_freq == 0 or done == cfg.steps:
                value = float(loss.detach()) if world == 1 else distributed.mean(float(loss.detach()), device)
                record = {"step": done, "loss": value, **terms, "grad_norm": float(grad_norm),
                          "data_wait_s": data_s, "model_s": model_s, **({"ranks": world} if world > 1 else {})}
                if main:
                    log.write(json.dumps(record) + "\n")
                    log.flush()
                shown = {k: f"{terms[k]:.4f}" for k in ("reward", "critic") if k in terms}  # the head's or the critic's
                bar.set_postfix(loss=f"{float(loss.detach()):.1f}", **shown,
                                wait=f"{data_s / max(data_s + model_s, 1e-9):.0%}")
                data_s = model_s = 0.0
            if collected is not None and done >= cfg.collect_start and (done - cfg.collect_start) % cfg.collect_every == 0:
                round_index = (done - cfg.collect_start) // cfg.collect_every
                records, summary = collect_round(policy, cfg.collect_episodes, cfg.collect_steps, cfg.seed,
                                                 round_index, keys, task=task)
                collected.add(records)
                log.write(json.dumps({"step": done, "round": round_index, **summary}) + "\n")
                if done < cfg.steps:  # the next batch was drawn before this round: draw it again with it
                    pending.result()
                    pending = pool.submit(load, done)
            out_of_time = cfg.time_budget_s > 0 and time.perf_counter() - began > cfg.time_budget_s
            if world > 1 and cfg.time_budget_s > 0:
                out_of_time = distributed.any_rank(out_of_time, device)
            if main and (done % cfg.save_freq == 0 or done == cfg.steps or out_of_time):
                save_checkpoint(out, done, policy, optimizer, cfg, collected)
            if main and evaluate is not None and cfg.eval_freq and done % cfg.eval_freq == 0:
                policy.eval()
                log.write(json.dumps({"step": done, "eval": evaluate(policy, done)}) + "\n")
                policy.train()
            if out_of_time:
                if main:
                    log.write(json.dumps({"step": done, "stopped": f"time budget {cfg.time_budget_s:.0f} s"}) + "\n")
                break
    if world > 1:
        synced = distributed.in_sync(policy, device)
        if main:
            log.write(json.dumps({"ranks": world, "ranks_in_sync": synced}) + "\n")
        distributed.close()
        if not synced:
            raise RuntimeError(f"the {world} ranks ended with different weights")
    if main:
        log.close()
    return out
