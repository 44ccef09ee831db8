"""`clothflat dataset check`: counts, proportions against the recipe, a NaN scan, a stock LeRobot load."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from clothflat.data.lerobot_io import CLOTHFLAT_META, UnreadableDataset, open_local_dataset, read_episode_table
from clothflat.data.recipe import parse_recipe
from clothflat.jsonfiles import read_json

NUMERIC_COLUMNS = ("action", "next.reward", "observation.nc")


def check_dataset(root: str | Path) -> dict:
    """Inspect a clothflat dataset; returns a report with a list of `problems` (empty when healthy)."""
    root = Path(root)
    problems: list[str] = []
    meta_path = root / CLOTHFLAT_META
    if not meta_path.exists():
        raise FileNotFoundError(f"{root} is not a finished clothflat dataset (no {CLOTHFLAT_META})")
    meta = read_json(meta_path)
    info = read_json(root / "meta" / "info.json")
    recipe = parse_recipe(meta["recipe"])
    episodes = read_episode_table(root)
    copies = meta.get("augmentation", {}).get("copies", 1)  # an up-sampled version holds copies of each
    expected_episodes = recipe.episodes * copies
    expected_frames = expected_episodes * (recipe.steps + 1)
    if info["total_episodes"] != expected_episodes or len(episodes) != expected_episodes:
        problems.append(f"{info['total_episodes']} episodes in info.json, {len(episodes)} records, "
                        f"recipe plans {expected_episodes}")
    if info["total_frames"] != expected_frames:
        problems.append(f"{info['total_frames']} frames, expected {expected_frames}")
    planned = Counter({name: n * copies for name, n in Counter(spec.policy for spec in recipe.plan()).items()})
    actual = Counter(r["policy"] for r in episodes)
    if planned != actual:
        diff = {k: (actual.get(k, 0), planned.get(k, 0)) for k in planned | actual if actual[k] != planned[k]}
        problems.append(f"policy counts differ from the recipe's plan (actual, planned): {diff}")
    nan_counts: dict[str, int] = {}
    outside = 0
    for path in sorted((root / "data").rglob("*.parquet")):
        try:
            table = pq.read_table(path, columns=list(NUMERIC_COLUMNS))
        except Exception as err:  # noqa: BLE001 - a damaged file is a finding, not a crash
            problems.append(f"cannot read {path.relative_to(root)}: {type(err).__name__}: {err}")
            continue
        for column in NUMERIC_COLUMNS:
            values = np.asarray(table.column(column).to_pylist(), dtype=np.float64)
            nan_counts[column] = nan_counts.get(column, 0) + int((~np.isfinite(values)).sum())
            if column == "action":
                outside += int((np.abs(values) > 1.0).sum())
    for column, n in nan_counts.items():
        if n:
            problems.append(f"{n} non-finite values in {column}")
    if outside:
        problems.append(f"{outside} action values outside [-1, 1]")
    try:
        ds = open_local_dataset(root, recipe.name)
        first, last = ds[0], ds[len(ds) - 1]
        loaded = {"frames": len(ds), "episodes": ds.num_episodes, "keys": sorted(k for k in first if "." in k)}
        if not bool(last["observation.is_terminal"]):
            problems.append("the last frame is not a terminal observation")
    except Exception as err:  # noqa: BLE001 - any failure of the stock loader is a finding
        loaded = {}
        reason = err.reason if isinstance(err, UnreadableDataset) else f"{type(err).__name__}: {err}"
        problems.append(f"stock LeRobotDataset failed to load: {reason}")
    fractions = {k: v / max(len(episodes), 1) for k, v in sorted(actual.items())}
    return {"root": str(root), "version": meta["version"], "episodes": len(episodes),
            "frames": info["total_frames"], "policy_fractions": fractions, "nan": nan_counts, "stock_load": loaded,
            "problems": problems}


def format_report(report: dict) -> str:
    """Human-readable lines of a check report."""
    lines = [f"{report['root']}: version {report['version']}, {report['episodes']} episodes, {report['frames']} frames"]
    lines += [f"  {name:<24s} {frac:.3f}" for name, frac in report["policy_fractions"].items()]
    lines.append(f"  non-finite values: {report['nan']}")
    lines.append(f"  stock LeRobot load: {report['stock_load'] or 'FAILED'}")
    lines += [f"  PROBLEM: {p}" for p in report["problems"]] or ["  ok"]
    return "\n".join(lines)
