"""`clothflat train` for stock LeRobot policies (TD-MPC, ACT, diffusion, VQ-BeT): stock `lerobot-train` on a
one-camera view of the dataset (clothflat.data.view), restricted to the train split.

A preset (`policies/<name>-cpu.json`) is a `lerobot-train` config file plus an optional `clothflat` section:
`{"view": "rgb", "policies": ["oracle"]}` picks the camera and, for imitation, the scripted policies whose
episodes are kept. The view is written once into `<root>/.cache/view-<camera>-<digest>`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from clothflat.data.hub import dataset_digest
from clothflat.data.lerobot_io import EPISODES_META, read_episode_table
from clothflat.data.view import write_view
from clothflat.paths import out_folder
from clothflat.training.flags import flag_map, load_config_file

STOCK_TYPES = ("tdmpc", "act", "diffusion", "vqbet")
SECTION = "clothflat"
LOG = "lerobot_train.log"  # lerobot-train's output, kept in the output folder (losses at every log_freq)


def _preset(flags: dict[str, str]) -> dict:
    path = flags.get("config_path")
    if not path:
        return {}
    return load_config_file(path)


def stock_type(argv: list[str]) -> str | None:
    """The stock LeRobot policy type that `argv` (flags and `--config_path`) trains, or None for others."""
    flags = flag_map(argv)
    kind = flags.get("policy.type") or (_preset(flags).get("policy") or {}).get("type")
    return kind if kind in STOCK_TYPES else None


def ensure_view(root: Path, camera: str) -> Path:
    """The dataset's view with `camera`, written on first use (a digest of the dataset names it)."""
    view = root / ".cache" / f"view-{camera}-{dataset_digest(root)[:16]}"
    if not (view / "meta" / "info.json").exists():
        try:
            write_view(root, view, camera)
        except FileExistsError:  # another training wrote it between the check and the write
            if not (view / "meta" / "info.json").exists():
                raise
    return view


def selected_episodes(root: Path, policies: list[str] | None, option: str = "clothflat.policies") -> list[int]:
    """Train-split episode indices, only those acted by `policies` when given (unknown names refused, naming
    the `option` that gave them)."""
    records = read_episode_table(root)
    if policies is not None:
        unknown = sorted(set(policies) - {r["policy"] for r in records})
        if unknown:
            raise ValueError(f"{option} {unknown}: no episodes of them in {root}")
    chosen = [r["episode_index"] for r in records if r.get("split", "train") == "train"
              and (policies is None or r["policy"] in policies)]
    if not chosen:
        raise ValueError(f"no train episodes of {policies} in {root}")
    return sorted(chosen)


def train_stock(argv: list[str]) -> Path:
    """Run stock `lerobot-train` for the preset and flags in `argv`; returns the output folder."""
    flags = flag_map(argv)
    preset = _preset(flags)
    options = preset.pop(SECTION, {}) or {}
    unknown = sorted(set(options) - {"view", "policies"})
    if unknown:
        raise ValueError(f"--config_path={flags.get('config_path')}: unknown clothflat options {unknown}")
    if "dataset.root" not in flags:
        raise ValueError("--dataset.root=DIR is needed (a clothflat dataset)")
    root = Path(flags["dataset.root"])
    if not (root / EPISODES_META).exists():
        raise FileNotFoundError(f"--dataset.root={root}: no {EPISODES_META}, not a complete clothflat dataset")
    out = Path(flags.get("output_dir") or preset.get("output_dir") or "outputs/train")
    out_folder(out, "--output_dir")
    view = ensure_view(root, options.get("view", "rgb"))
    preset["dataset"] = {**(preset.get("dataset") or {}), "repo_id": f"clothflat/{root.name}-view", "root": str(view),
                         "episodes": selected_episodes(root, options.get("policies"))}
    passed = [a for a in argv if not a.split("=", 1)[0] in ("--config_path", "--dataset.root", "--dataset.repo_id")]
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "train_config.json"
        config.write_text(json.dumps(preset))
        cmd = [sys.executable, "-m", "lerobot.scripts.lerobot_train", f"--config_path={config}", *passed]
        lines = _run_echoed(cmd, {**os.environ, "HF_HUB_OFFLINE": "1"})
    if out.is_dir():
        (out / LOG).write_text("".join(lines))
    if lines.returncode:
        tail = "".join(lines[-20:])
        raise RuntimeError(f"lerobot-train failed (exit {lines.returncode}):\n{tail}")
    return out


class _Output(list):
    returncode = 0


def _run_echoed(cmd: list[str], env: dict) -> _Output:
    """Run `cmd`, echoing its output; returns the output lines with the exit status."""
    lines = _Output()
    with subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as proc:
        for line in proc.stdout:
            sys.stdout.write(line)
            lines.append(line)
    lines.returncode = proc.returncode
    return lines
