"""`clothflat eval`: run a policy on the eval bank by tier and write JSON, Markdown and plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import clothflat
from clothflat.cluster import init_ray
from clothflat.env import load_states
from clothflat.env.config import DEFAULT_PHYSICS, physics_name, task_framing
from clothflat.eval.report import markdown_table, plot_results, summarise
from clothflat.eval.runner import check_model_task, checkpoint_dir, make_actor, run_episodes, select_states
from clothflat.jsonfiles import replacing, write_text
from clothflat.threads import worker_pool


def check_device(device: str) -> None:
    """Refuse a torch device name torch does not know, or CUDA where torch finds none, by the name."""
    import torch

    try:
        kind = torch.device(device).type
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"device={device!r}: {err}") from None
    if kind == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={device!r}: torch finds no CUDA device on this machine")


def machine() -> dict:
    """The CPU instruction set torch computes with, the CPU's model name (Linux; "" elsewhere) and torch's
    version: a learned policy's arithmetic, and so its choices, differ a little between instruction sets
    (AVX2, AVX-512), not between runs on one."""
    import torch

    cpuinfo = Path("/proc/cpuinfo")
    names = [line.split(":", 1)[1].strip() for line in (cpuinfo.read_text().splitlines() if cpuinfo.exists() else [])
             if line.startswith("model name")]
    return {"cpu": torch.backends.cpu.get_cpu_capability(), "cpu_model": names[0] if names else "",
            "torch": torch.__version__}


def evaluate(policy: str, states: str = "eval", episodes: int | None = None, steps: int = 20, seed: int = 0,
             workers: int = 1, backend: str = "local", ray_address: str | None = None, device: str = "cpu",
             label: str | None = None, overrides: dict | None = None, physics: str = DEFAULT_PHYSICS) -> dict:
    """Evaluate `policy` (a scripted name, `no-op` or a checkpoint) at the `physics` preset (see
    `ClothConfig.for_physics`; a named bank split is that physics' packaged bank) and return the result."""
    overrides = overrides or {}
    for name, value, least in (("steps", steps, 1), ("workers", workers, 1), ("seed", seed, 0)):
        if value < least:
            raise ValueError(f"{name}={value}: at least {least}")
    physics = physics_name(physics)  # refuses an unknown name before any work
    check_device(device)
    model_dir = checkpoint_dir(policy)
    if model_dir is not None:
        check_model_task(model_dir, physics)
    actor = make_actor(policy, seed, device, **overrides)  # refuses a bad policy or option before any work
    bank = load_states(states, physics)
    indices = select_states(bank, episodes)
    if not indices:
        raise ValueError(f"states {states!r}: the bank holds no states")
    chunks = [c.tolist() for c in np.array_split(np.array(indices), min(workers, len(indices))) if len(c)]
    args = [(policy, chunk, states, steps, seed, device, overrides, label, physics) for chunk in chunks]
    if backend == "ray":
        import ray  # optional at run time: only --backend ray needs it

        init_ray(ray_address)
        remote = ray.remote(run_episodes)
        parts = ray.get([remote.remote(*a) for a in args])
    elif backend == "local" and workers > 1:
        with worker_pool(len(args)) as pool:
            parts = pool.starmap(run_episodes, args)
    elif backend == "local":
        parts = [run_episodes(*args[0])]
    else:
        raise ValueError(f"unknown backend {backend!r}; choose local or ray")
    episodes_out = sorted((e for part in parts for e in part), key=lambda e: indices.index(e["bank_index"]))
    return {
        "label": label or Path(policy).name,
        "policy": policy,
        "config": {"states": states, "episodes": len(indices), "steps": steps, "seed": seed, "overrides": overrides,
                   "bank_hash": bank.meta.get("hash"), "clothflat_version": clothflat.__version__, "physics": physics,
                   "task": physics, "framing": task_framing(physics),
                   "machine": machine()},
        "transition_parameters": getattr(actor, "parameters", None),
        "summary": summarise(episodes_out),
        "episodes": episodes_out,
    }


def result_table(result: dict) -> str:
    """The text of table.md: one table per tier and one for all."""
    return "\n\n".join(f"### {g}\n\n{markdown_table([result], g)}" for g in result["summary"]) + "\n"


def write_result(result: dict, out: str | Path) -> dict[str, Path]:
    """result.json, table.md (per tier and all) and nc_ni.png under `out`, each written atomically;
    result.json, which marks a finished evaluation, is removed first and written last, so that a run killed
    at any moment leaves no result.json or one that table.md and nc_ni.png belong to."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "result.json", "markdown": out / "table.md", "plot": out / "nc_ni.png"}
    paths["json"].unlink(missing_ok=True)
    write_text(paths["markdown"], result_table(result))
    with replacing(paths["plot"]) as tmp:
        plot_results([result], tmp)
    write_text(paths["json"], json.dumps(result, indent=1))
    return paths
