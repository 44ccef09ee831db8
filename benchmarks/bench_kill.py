"""Fault injection: SIGKILL clothflat's long commands at random moments, rerun them, and check that nothing
was lost or left half-written.

For each command (generate, train, eval, dataset push, dataset pull, at tiny sizes) one unbroken run in a
fresh folder is timed and kept as the reference. Then, --kills times: a fresh folder, the command, a SIGKILL
of its process group after a delay drawn from --seed within the reference's duration, a look at what the
killed run left (the old version or the new one, never a half one; for training: no checkpoint or one of
the reference run's), then the rerun (`generate --resume`, `train --resume=true` from the last checkpoint,
or the same command again) and a comparison with the reference: the same paths (hidden and temporary ones
included) and the same outputs (file hashes; training: the safetensors tensors of the last checkpoint;
evaluation: result.json but for its measured seconds per action, table.md and nc_ni.png).

    python benchmarks/bench_kill.py [--kills 20] [--seed 0] [--commands generate train eval push pull]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import yaml
from tqdm import tqdm

from clothflat.data.hub import build_manifest
from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.data.recipe import SEMVER
from clothflat.jsonfiles import read_json
from clothflat.table import markdown_table

# the tests' 5-episode recipe: 3 shards of 2, 2 and 1 episodes of 3 steps (a merge of 3 shards)
RECIPE = {"name": "kill", "version": "0.1.0", "seed": 3, "steps": 3, "shard_episodes": 2, "test_episodes": 1,
          "groups": [{"episodes": 4, "policies": [{"policy": "random", "fraction": 0.5},
                                                  {"policy": "corner-pull", "fraction": 0.5}]},
                     {"episodes": 1, "start": "flattened", "policies": [{"policy": "random", "fraction": 1.0}]}]}
TRAIN = ["--policy.device=cpu", "--policy.cnn_depth=8", "--policy.embedding=256", "--policy.deter=32",
         "--policy.stoch=8", "--policy.hidden=32", "--policy.sequence_length=4", "--policy.overshooting_warmup=1",
         "--steps=4", "--batch_size=2", "--save_freq=1", "--log_freq=1"]
EVAL = ["--policy", "random", "--episodes", "2", "--steps", "2", "--seed", "0"]
REPO, OLD_REPO = "lab/kill", "lab/old"


@dataclass
class Workspace:
    """The shared inputs: the recipe file, a finished dataset and two directory mirrors (one with another
    repository published, one with the dataset published too)."""

    root: Path
    dataset: Path | None = None

    def __post_init__(self):
        self.recipe = self.root / "recipe.yaml"
        self.recipe.write_text(yaml.safe_dump(RECIPE))
        self.old_mirror, self.mirror = self.root / "mirror-old", self.root / "mirror"

    def prepare(self) -> None:
        """The dataset (unless given) and the mirrors, made in this process."""
        from clothflat.data.generate import generate
        from clothflat.data.hub import push
        from clothflat.data.recipe import parse_recipe

        if self.dataset is None:
            self.dataset = generate(parse_recipe(RECIPE), self.root / "dataset", progress=False)
        self.version = read_json(self.dataset / CLOTHFLAT_META)["version"]
        push(self.dataset, OLD_REPO, self.version, str(self.old_mirror))
        shutil.copytree(self.old_mirror, self.mirror)
        push(self.dataset, REPO, self.version, str(self.mirror))


def clothflat(*args) -> list[str]:
    """The `clothflat` command line with `args`, in this interpreter."""
    return [sys.executable, "-m", "clothflat.cli", *map(str, args)]


def tensors(path: Path) -> dict:
    """Each tensor of a safetensors file as (dtype, shape, sha256 of its bytes)."""
    import torch
    from safetensors.torch import load_file

    return {name: (str(t.dtype), tuple(t.shape), hashlib.sha256(t.contiguous().flatten().view(torch.uint8).numpy()
                                                                .tobytes()).hexdigest())
            for name, t in load_file(path).items()}


def checkpoint_view(ckpt: Path) -> tuple:
    """A checkpoint's step and tensors."""
    return read_json(ckpt / "training_state" / "training_step.json")["step"], \
        tensors(ckpt / "pretrained_model" / "model.safetensors")


def untimed(result: dict) -> dict:
    """An eval result without what varies between runs: the measured seconds per action."""
    return {**result, "episodes": [{k: v for k, v in e.items() if k != "seconds"} for e in result["episodes"]],
            "summary": {g: {k: v for k, v in row.items() if not k.startswith("s_per_action")}
                        for g, row in result["summary"].items()}}


@dataclass
class Command:
    """A command run in a trial folder: `view` is what a reader finds there (None: nothing finished)."""

    name: str
    argv: Callable[[Workspace, Path], list[str]]
    view: Callable[[Path], object]
    rerun: Callable[[Workspace, Path], list[str]] | None = None  # default: argv again
    prepare: Callable[[Workspace, Path], None] = lambda ws, trial: None
    midway: Callable[[Path], list] = lambda ref: []  # views of the reference run's partial progress

    def rerun_argv(self, ws: Workspace, trial: Path) -> list[str]:
        return (self.rerun or self.argv)(ws, trial)


def generate_view(trial: Path):
    out = trial / "out"
    return build_manifest(out) if (out / CLOTHFLAT_META).exists() else None


def train_view(trial: Path):
    last = trial / "run" / "checkpoints" / "last"
    return checkpoint_view(last) if last.exists() else None


def eval_view(trial: Path):
    from clothflat.eval.evaluate import result_table

    out = trial / "out"
    if not (out / "result.json").exists():
        return None
    result = read_json(out / "result.json")
    return {"result": untimed(result), "table.md": (out / "table.md").read_text() == result_table(result),
            "nc_ni.png": hashlib.sha256((out / "nc_ni.png").read_bytes()).hexdigest()}


def push_view(trial: Path):
    """The published versions: folders `owner/name/vX.Y.Z` with a manifest."""
    mirror = trial / "mirror"
    return {m.parent.relative_to(mirror).as_posix(): build_manifest(m.parent)
            for m in sorted(mirror.glob("*/*/*/manifest.json")) if SEMVER.match(m.parent.name.removeprefix("v"))}


def pull_view(trial: Path):
    out = trial / "out"
    return build_manifest(out) if out.is_dir() and any(out.iterdir()) else None


def _copy_dataset(ws: Workspace, trial: Path) -> None:
    shutil.copytree(ws.dataset, trial / "data", ignore=shutil.ignore_patterns(".cache"))  # the cache is rebuilt


def generate_argv(ws: Workspace, trial: Path) -> list[str]:
    return clothflat("generate", ws.recipe, "--out", trial / "out")


def train_argv(ws: Workspace, trial: Path) -> list[str]:
    return clothflat("train", f"--dataset.root={trial / 'data'}", f"--output_dir={trial / 'run'}", *TRAIN)


def train_rerun(ws: Workspace, trial: Path) -> list[str]:
    """From the last checkpoint, or afresh where the killed run saved none."""
    return [*train_argv(ws, trial), *(["--resume=true"] if (trial / "run/checkpoints/last").exists() else [])]


COMMANDS = [
    Command("generate", generate_argv, generate_view, rerun=lambda ws, t: [*generate_argv(ws, t), "--resume"]),
    Command("train", train_argv, train_view, rerun=train_rerun, prepare=_copy_dataset,
            midway=lambda ref: [checkpoint_view(c) for c in sorted((ref / "run" / "checkpoints").glob("[0-9]*"))]),
    Command("eval", lambda ws, t: clothflat("eval", *EVAL, "--out", t / "out"), eval_view),
    Command("push", lambda ws, t: clothflat("dataset", "push", ws.dataset, REPO, "--version", ws.version,
                                            "--remote", t / "mirror"), push_view,
            prepare=lambda ws, t: shutil.copytree(ws.old_mirror, t / "mirror")),
    Command("pull", lambda ws, t: clothflat("dataset", "pull", REPO, "--version", ws.version, "--out", t / "out",
                                            "--remote", ws.mirror), pull_view),
]


def paths(root: Path) -> set[str]:
    """Every file, folder and link under `root`, relative (links are not followed)."""
    found = set()
    for folder, dirs, files in os.walk(root):
        found.update(Path(folder, name).relative_to(root).as_posix() for name in dirs + files)
    return found


def safe_view(command: Command, trial: Path):
    """The command's view, or a string saying why it cannot be read (a corrupted output)."""
    try:
        return command.view(trial)
    except Exception as err:  # noqa: BLE001 - any unreadable output counts as corrupted
        return f"unreadable: {type(err).__name__}: {err}"


def environment() -> dict:
    """The commands' environment: one thread each, headless rendering, no network to the Hub."""
    return {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1"}


@dataclass
class Reference:
    """An unbroken run: its duration, what it leaves, and every path in its folder."""

    seconds: float
    new: object
    allowed: list  # views a killed run may leave
    paths: set[str]


def reference(command: Command, ws: Workspace, trial: Path) -> Reference:
    """One unbroken run, timed."""
    trial.mkdir(parents=True)
    command.prepare(ws, trial)
    old = safe_view(command, trial)
    began = time.perf_counter()
    done = subprocess.run(command.argv(ws, trial), capture_output=True, text=True, env=environment())
    seconds = time.perf_counter() - began
    if done.returncode:
        raise RuntimeError(f"the unbroken {command.name} failed: {done.stderr[-2000:]}")
    new = safe_view(command, trial)
    return Reference(seconds, new, [old, new, *command.midway(trial)], paths(trial))


def trial_run(command: Command, ws: Workspace, ref: Reference, trial: Path, delay: float) -> dict:
    """Kill the command after `delay` seconds, look at what it left, rerun it and compare with `ref`."""
    trial.mkdir(parents=True)
    command.prepare(ws, trial)
    proc = subprocess.Popen(command.argv(ws, trial), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=environment(), start_new_session=True)
    try:
        proc.wait(timeout=delay)
        ended = True
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        ended = False
    problems = []
    if safe_view(command, trial) not in ref.allowed:
        problems.append("the killed run left a half version")
    done = subprocess.run(command.rerun_argv(ws, trial), capture_output=True, text=True, env=environment())
    if done.returncode:
        problems.append(f"the rerun failed: {(done.stderr.strip().splitlines() or [done.returncode])[-1]}")
    elif safe_view(command, trial) != ref.new:
        problems.append("the rerun's output differs from the unbroken run's")
    elif paths(trial) != ref.paths:
        problems.append(f"other files than the unbroken run's: {sorted(paths(trial) ^ ref.paths)[:3]}")
    return {"ended": ended, "problems": problems}


def run(names: list[str], kills: int, seed: int, work: Path, dataset: Path | None = None) -> list[dict]:
    """Kill each named command `kills` times; a row per command (and its failures' reasons)."""
    ws = Workspace(work, dataset)
    ws.prepare()
    commands = [next(c for c in COMMANDS if c.name == name) for name in names]
    rows = []
    with tqdm(total=len(commands) * (kills + 1), desc="kill harness", unit="run") as bar:
        for command in commands:
            bar.set_postfix(command=command.name)
            ref = reference(command, ws, work / command.name / "reference")
            bar.update()
            rng = random.Random(f"{seed}:{command.name}")
            outcomes = []
            for k in range(kills):
                delay = rng.uniform(0, ref.seconds)
                outcomes.append({**trial_run(command, ws, ref, work / command.name / f"kill-{k:02d}", delay),
                                 "delay": delay})
                shutil.rmtree(work / command.name / f"kill-{k:02d}")
                bar.set_postfix(command=command.name, lost=sum(bool(o["problems"]) for o in outcomes))
                bar.update()
            rows.append({"command": command.name, "seconds": ref.seconds, "tried": kills,
                         "ended": sum(o["ended"] for o in outcomes),
                         "identical": sum(not o["problems"] for o in outcomes),
                         "lost": sum(bool(o["problems"]) for o in outcomes),
                         "failures": [(round(o["delay"], 2), o["problems"]) for o in outcomes if o["problems"]]})
            bar.write(table(rows[-1:]).splitlines()[-1])  # each command's row as soon as it is done
    return rows


def table(rows: list[dict]) -> str:
    header = ["command", "unbroken run (s)", "kill points tried", "of them after the run ended",
              "resumed identical", "lost or corrupted"]
    return markdown_table(header, [(r["command"], f"{r['seconds']:.1f}", r["tried"], r["ended"], r["identical"],
                                    r["lost"]) for r in rows])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kills", type=int, default=20, help="kill points per command")
    parser.add_argument("--seed", type=int, default=0, help="seeds the kill delays")
    parser.add_argument("--commands", nargs="+", choices=[c.name for c in COMMANDS], default=[c.name for c in COMMANDS])
    parser.add_argument("--dataset", type=Path, help="a finished dataset to train on, push and pull (default: "
                                                     "generated from the harness's recipe)")
    parser.add_argument("--work", type=Path, help="keep the runs' folders here (default: a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        work = args.work or Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        rows = run(args.commands, args.kills, args.seed, work, args.dataset)
    print(table(rows))
    for r in rows:
        for delay, problems in r["failures"]:
            print(f"{r['command']}, killed after {delay} s: {'; '.join(problems)}")
    if any(r["lost"] for r in rows):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
