"""`clothflat demo`, the README's main job: the tiny dataset -> cpu-tiny training -> evaluation of
ClothMaskPick-MPC (the model just trained and the shipped `pretrained:cpu-small`), MPC-CEM and scripted
baselines on a few eval states per tier -> a table, plots and a rerun recording of the shipped model
flattening. Each stage reuses its output when re-run."""

from __future__ import annotations

import copy
from pathlib import Path

from clothflat.data.generate import generate
from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.data.recipe import Recipe, load_recipe
from clothflat.eval.evaluate import evaluate, write_result
from clothflat.eval.report import markdown_table, plot_results
from clothflat.eval.runner import apply_acting, make_actor
from clothflat.jsonfiles import read_json
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import resume_changes, train
from clothflat.viewer.views import view_rollout

BASELINES = ("oracle", "random", "mask-random")
PRESET = Path(__file__).resolve().parents[1] / "policies" / "cpu-tiny.json"
SHIPPED = "pretrained:cpu-small"
SHIPPED_LABEL = "ClothMaskPick-MPC (pretrained:cpu-small)"


def representative_episode(result: dict) -> int:
    """The index of the tier 2-4 episode whose NC gain is the median of that group's (any episode if none)."""
    candidates = [i for i, e in enumerate(result["episodes"]) if e["tier"] >= 2] or list(range(len(result["episodes"])))
    gains = sorted(candidates, key=lambda i: result["episodes"][i]["nc"][-1] - result["episodes"][i]["nc"][0])
    return gains[len(gains) // 2]


def _stage(name: str, path: Path, done: bool) -> bool:
    print(f"[demo] {name}: {'reusing ' if done else ''}{path}", flush=True)
    return done


def _refuse_other_runs(out: Path, recipe: Recipe, cfg) -> None:
    """Refuse an `out` whose dataset another recipe made or whose training ran with other settings (the
    stages would be reused as if they were this run's)."""
    meta_path = out / "dataset" / CLOTHFLAT_META
    if meta_path.exists() and read_json(meta_path).get("recipe_hash") != recipe.content_hash():
        raise ValueError(f"--out {out} holds a dataset of another recipe than {recipe.name!r}: give another --out")
    saved = out / "train" / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    changed = resume_changes(read_json(saved), cfg.to_dict()) if saved.exists() else []
    if changed:
        raise ValueError(f"--out {out} holds a training run with other settings ({', '.join(changed)}): "
                         f"give another --out")


def run_demo(out: Path, recipe: Recipe | None = None, train_steps: int | None = None, per_tier: int = 1,
             steps: int = 10, workers: int = 2, seed: int = 0, planner: dict | None = None) -> list[dict]:
    """Run (or reuse) every stage under `out`; returns the evaluation results. `planner`: acting settings for
    both world-model rows (e.g. fewer CEM samples); an evaluation saved with other settings is re-run."""
    planner = planner or {}
    for name, value in (("per_tier", per_tier), ("steps", steps), ("workers", workers), ("train_steps", train_steps)):
        if value is not None and value < 1:
            raise ValueError(f"demo {name}={value}: at least 1")
    out = Path(out)
    recipe = recipe or load_recipe("tiny")
    data = out / "dataset"
    run = out / "train"
    checkpoint = run / "checkpoints" / "last"
    flags = [f"--config_path={PRESET}", f"--dataset.root={data}", f"--output_dir={run}", "--policy.device=cpu",
             f"--seed={seed}"] + ([f"--steps={train_steps}"] if train_steps is not None else [])
    cfg = parse_train_flags(flags)
    make_actor(SHIPPED, seed, **planner)  # refuses bad acting settings before any work, for both models
    apply_acting(copy.deepcopy(cfg.policy), {**planner, "mask_source": "env"})
    _refuse_other_runs(out, recipe, cfg)
    if not _stage("dataset", data, (data / CLOTHFLAT_META).exists()):
        generate(recipe, data, workers=workers, resume=True)
    trained = checkpoint.exists() and read_json(checkpoint / "training_state" / "training_step.json")["step"] \
        >= cfg.steps
    if not _stage("training", run, trained):
        cfg.resume = checkpoint.exists()
        train(cfg)
    episodes = per_tier * 5
    candidates = [(SHIPPED_LABEL, SHIPPED, planner, "shipped"),
                  ("ClothMaskPick-MPC (cpu-tiny, just trained)", str(checkpoint), {**planner, "mask_source": "env"},
                   "ClothMaskPick-MPC"),
                  ("MPC-CEM (cpu-tiny)", str(checkpoint), {**planner, "mask_source": "none"}, "MPC-CEM"),
                  *((name, name, {}, name) for name in BASELINES)]  # every table adds the do-nothing row itself
    results = []
    for label, policy, overrides, name in candidates:
        folder = out / "eval" / name
        path = folder / "result.json"
        result = read_json(path) if path.exists() else None
        asked = {"episodes": episodes, "steps": steps, "seed": seed, "overrides": overrides}
        same = result is not None and {k: result["config"].get(k) for k in asked} == asked
        if not _stage(f"eval {label}", folder, same):
            write_result(evaluate(policy, episodes=episodes, steps=steps, seed=seed, workers=workers, label=label,
                                  overrides=overrides), folder)
            result = read_json(path)  # as saved (JSON), the same form as a reused one
        results.append(result)
    table = "\n\n".join(f"### {g}\n\n{markdown_table(results, g)}" for g in results[0]["summary"])
    (out / "report.md").write_text(table + "\n")
    plot_results(results, out / "report.png")
    recording = out / "rollout.rrd"
    view_rollout(out / "eval" / "shipped" / "result.json", representative_episode(results[0]), recording)
    print(markdown_table(results, "all"))
    print(f"\n[demo] dataset {data}\n[demo] checkpoint {checkpoint} (and the shipped {SHIPPED})\n[demo] tables {out / 'report.md'}\n"
          f"[demo] plots {out / 'report.png'}\n[demo] rerun recording {recording} (open with: rerun {recording})")
    return results
