"""Summaries by tier (the paper's Table 2 layout), Markdown tables, plots, and side-by-side reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clothflat.env.config import physics_name
from clothflat.eval.paper import PAPER_EPISODES, PAPER_TABLE2, PAPER_TIERS
from clothflat.jsonfiles import read_json
from clothflat.table import markdown_table as markdown_table_rows

REPORT_STEPS = (5, 10, 20)
SETBACK = 0.2  # an action that loses more NC than this undoes a good step's work (thrashing)


def paper_cell(name: str, group: str, step: int) -> str:
    """The paper's NC / NI of one Table 2 row for one group ('tier N' or 'all') at one step, or '-'."""
    row = PAPER_TABLE2[name].get(step)
    if row is None or group not in PAPER_TIERS:
        return "-"
    i = PAPER_TIERS.index(group)
    return f"{row[0][i]:.2f} / {row[1][i]:.2f}"


def report_steps(steps: int) -> list[int]:
    """The steps an episode of `steps` steps reports NC at: those of REPORT_STEPS it reaches, and its last."""
    return sorted({s for s in REPORT_STEPS if s <= steps} | ({steps} if steps else set()))


def summarise(episodes: list[dict]) -> dict:
    """Per tier and for all: NC and NI mean/std at the report steps and the last step, success, mis-picks, stops, setbacks
    (the share of episodes with an action that lost more than SETBACK NC), timing."""
    groups = {f"tier {t}": [e for e in episodes if e["tier"] == t] for t in sorted({e["tier"] for e in episodes})}
    groups["all"] = episodes
    out = {}
    for name, eps in groups.items():
        nc = np.array([e["nc"] for e in eps])
        ni = np.array([e["ni"] for e in eps])
        steps = nc.shape[1] - 1
        row = {"episodes": len(eps), "initial_nc": float(nc[:, 0].mean())}
        for s in report_steps(steps):
            row[f"nc@{s}"] = [float(nc[:, s].mean()), float(nc[:, s].std())]
            row[f"ni@{s}"] = [float(ni[:, s].mean()), float(ni[:, s].std())]
        row["success"] = float(np.mean([e["success"][-1] for e in eps]))
        picks = [m for e in eps for m in e["mispick"]]
        row["mispick_rate"] = float(np.mean(picks)) if picks else 0.0
        row["stop_rate"] = float(np.mean([e.get("stop") is not None for e in eps]))  # episodes the policy stopped
        row["setback_rate"] = float(np.mean((np.diff(nc, axis=1) < -SETBACK).any(axis=1)))
        seconds = [s for e in eps for s in e["seconds"]]
        row["s_per_action_mean"] = float(np.mean(seconds)) if seconds else 0.0
        row["s_per_action_p95"] = float(np.percentile(seconds, 95)) if seconds else 0.0
        out[name] = row
    return out


def reported_steps(row: dict) -> list[int]:
    """The steps a summary row reports NC at (those of REPORT_STEPS an episode reached, and its last)."""
    return sorted(int(key[3:]) for key in row if key.startswith("nc@"))


DO_NOTHING_LABEL = "do nothing (initial NC)"  # the reference row every table ends with (before the paper's)


def markdown_table(results: list[dict], group: str = "all", paper: bool = False) -> str:
    """One row per result for one group ('all' or 'tier N'), each with the physics it ran at, then the
    do-nothing reference row (the initial NC of the first result's episodes), then the paper's rows if asked."""
    steps = reported_steps(results[0]["summary"][group])
    cells = ["policy", "physics", "eps", "NC0", *(f"NC / NI @{s}" for s in steps), "success", "mis-pick", "stopped",
             "s/action (p95)", "params"]
    lines = ["| " + " | ".join(cells) + " |", "|" + "---|" * len(cells)]
    for r in results:
        g = r["summary"][group]
        at = "".join(f"{g[f'nc@{s}'][0]:.2f}±{g[f'nc@{s}'][1]:.2f} / {g[f'ni@{s}'][0]:.2f}±{g[f'ni@{s}'][1]:.2f} | "
                     for s in steps)
        label = str(r["label"]).replace("|", "\\|")  # a bar in a label would split the row's cells
        lines.append(f"| {label} | {result_physics(r)} | {g['episodes']} | {g['initial_nc']:.2f} | {at}{g['success']:.2f} | "
                     f"{g['mispick_rate']:.2f} | {g.get('stop_rate', 0.0):.2f} | "
                     f"{g['s_per_action_mean']:.3f} ({g['s_per_action_p95']:.3f}) | "
                     f"{r.get('transition_parameters') or '-'} |")
    start = np.array([e["nc"][0] for e in _group_episodes(results[0], group)])
    still = "".join(f"{start.mean():.2f}±{start.std():.2f} / 0.00±0.00 | " for _ in steps)
    lines.append(f"| {DO_NOTHING_LABEL} | {result_physics(results[0])} | {len(start)} | {start.mean():.2f} | {still}- | - | - | - | - |")
    if paper and group in PAPER_TIERS:
        for name in PAPER_TABLE2:
            vals = "".join(f"{paper_cell(name, group, s)} | " for s in steps)
            eps = PAPER_EPISODES[PAPER_TIERS.index(group)]
            lines.append(f"| {name} (paper) (reported) | FleX | {eps} | - | {vals}- | - | - | - | - |")
    return "\n".join(lines)


def tier_table(results: list[dict], step: int, paper: bool = False) -> str:
    """The paper's Table 2 layout at one step: a row per result (then doing nothing, then the paper's rows
    if asked), a column per tier and one for all tiers, each cell NC / NI at `step`."""
    groups = [g for g in results[0]["summary"] if all(g in r["summary"] for r in results)]

    def cell(row: dict) -> str:
        return f"{row[f'nc@{step}'][0]:.2f} / {row[f'ni@{step}'][0]:.2f}" if f"nc@{step}" in row else "-"

    rows = [(str(r["label"]).replace("|", "\\|"), result_physics(r), *(cell(r["summary"][g]) for g in groups))
            for r in results]
    first = results[0]["summary"]
    rows.append((DO_NOTHING_LABEL, result_physics(results[0]), *(f"{first[g]['initial_nc']:.2f} / 0.00" for g in groups)))
    if paper and step in REPORT_STEPS:
        rows += [(f"{name} (paper) (reported)", "FleX", *(paper_cell(name, g, step) for g in groups))
                 for name in PAPER_TABLE2]
    return markdown_table_rows(["policy", "physics", *groups], rows)


def paired_episodes(result: dict, base: dict) -> list[tuple[dict, dict]]:
    """(episode of `result`, episode of `base`) for each state both evaluated (the same bank and bank index)."""
    by_state = {(base["config"].get("bank_hash"), e["bank_index"]): e for e in base["episodes"]}
    return [(e, by_state[key]) for e in result["episodes"]
            if (key := (result["config"].get("bank_hash"), e["bank_index"])) in by_state]


def paired_differences(pairs: list[tuple[dict, dict]], step: int) -> np.ndarray:
    """Per-state NC differences at `step` of paired episodes (those that reached it)."""
    return np.array([e["nc"][step] - b["nc"][step] for e, b in pairs if len(e["nc"]) > step])


def paired_table(results: list[dict]) -> str:
    """Each result against the first on the states both evaluated (the same bank and bank index): the mean
    per-state difference of NC at each report step, ± its standard error, and how many states were paired."""
    base = results[0]
    steps = reported_steps(base["summary"]["all"])
    rows = []
    for r in results[1:]:
        pairs = paired_episodes(r, base)
        cells = []
        for s in steps:
            diff = paired_differences(pairs, s)
            se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
            cells.append(f"{diff.mean():+.3f} ± {se:.3f}" if len(diff) else "-")
        rows.append((str(r["label"]).replace("|", "\\|"), len(pairs), *cells))
    return markdown_table_rows([f"minus {base['label']}", "states", *(f"NC @{s}" for s in steps)], rows)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Rank correlation of two samples (stable ranks; 0 where either is constant)."""
    ra, rb = (np.argsort(np.argsort(x, kind="stable"), kind="stable").astype(float) for x in (a, b))
    return float(np.corrcoef(ra, rb)[0, 1]) if ra.std() > 0 and rb.std() > 0 else 0.0


def result_physics(result: dict) -> str:
    """The physics a result was evaluated at, by its versioned name (results before 0.7.0 ran at v1)."""
    return physics_name(result.get("config", {}).get("physics", "v1"))


def _group_episodes(result: dict, group: str) -> list[dict]:
    if group == "all":
        return result["episodes"]
    tier = int(group.split()[-1])
    return [e for e in result["episodes"] if e["tier"] == tier]


def plot_results(results: list[dict], path: Path) -> Path:
    """NC and NI against step, one panel per tier and one for all, one line per result."""
    import matplotlib  # a measured start-up cost (about 0.5 s), paid only when a plot is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({e["tier"] for r in results for e in r["episodes"]})
    fig, axes = plt.subplots(2, len(groups) + 1, figsize=(3.2 * (len(groups) + 1), 5.5), squeeze=False)
    tab20 = plt.get_cmap("tab20").colors  # (dark, light) pairs: the 10 dark hues first, then the light ones
    colours = tab20[::2] + tab20[1::2]  # distinct lines for up to 20 results (tab10 repeats after 10)
    styles = ("-", "--", ":")  # the light hues dashed, and a result past the 20th dotted, so none share a look
    for col, tier in enumerate([*groups, None]):
        for i, r in enumerate(results):
            eps = [e for e in r["episodes"] if tier is None or e["tier"] == tier]
            if not eps:
                continue
            for row, key in enumerate(("nc", "ni")):
                axes[row, col].plot(np.mean([e[key] for e in eps], axis=0), label=r["label"],
                                    color=colours[i % 20], linestyle=styles[i // 10 % 3])
        axes[0, col].set_title("all tiers" if tier is None else f"tier {tier}")
        axes[1, col].set_xlabel("step")
        for row in range(2):
            axes[row, col].set_ylim(0, 1.02)
    axes[0, 0].set_ylabel("NC")
    axes[1, 0].set_ylabel("NI")
    fig.tight_layout()
    handles, labels = axes[0, -1].get_legend_handles_labels()  # beside the panels: inside, many rows hide lines
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def load_results(paths: list[str | Path]) -> list[dict]:
    """Read result JSON files written by `clothflat eval` (.json, or gzip-compressed .json.gz); one of another
    shape is named."""
    results = []
    for path in paths:
        result = read_json(path)
        summary = result.get("summary") if isinstance(result, dict) else None
        if not (isinstance(summary, dict) and isinstance(summary.get("all"), dict) and "episodes" in summary["all"]):
            raise ValueError(f"{path} is not a result of `clothflat eval` (no summary of all episodes)")
        missing = [key for key in ("label", "config", "episodes") if key not in result]
        if missing or not isinstance(result["episodes"], list):
            raise ValueError(f"{path} is not a whole result of `clothflat eval` (missing {', '.join(missing) or 'episodes'})")
        results.append(result)
    return results
