"""The `clothflat` command: thin argument parsing over library functions.

Each subcommand imports its library module when it runs (a measured start-up cost: torch, lerobot and
mujoco take seconds to import, and `clothflat --help`, `--version` or `states info` need none of them)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import clothflat
from clothflat.env.config import DEFAULT_PHYSICS, PHYSICS
from clothflat.jsonfiles import write_text
from clothflat.paths import out_file, out_folder


def _states_build(args: argparse.Namespace) -> None:
    from clothflat.env import ClothConfig
    from clothflat.env.states import DEFAULT_TIER_BINS, build_bank

    bins = DEFAULT_TIER_BINS
    if args.bins:
        try:
            bins = tuple(tuple(float(x) for x in b.split(":")) for b in args.bins.split(","))
        except ValueError:
            bins = ()
        if not bins or any(len(b) != 2 or not all(map(math.isfinite, b)) or b[0] > b[1] for b in bins):
            raise ValueError(f"--bins {args.bins!r}: expected finite lo:hi pairs separated by commas, lo <= hi")
        ordered = sorted(bins)
        if any(not 0 <= b[0] <= b[1] <= 1 for b in bins) or any(a[1] > b[0] for a, b in zip(ordered, ordered[1:])):
            raise ValueError(f"--bins {args.bins!r}: NC bins lie in [0, 1] and do not overlap")
    if args.workers < 1:
        raise ValueError(f"--workers {args.workers}: at least 1")
    if not 1 <= args.count or not 0 <= args.eval_count <= args.count:
        raise ValueError(f"--count {args.count} --eval-count {args.eval_count}: need --count >= 1 and "
                         f"0 <= --eval-count <= --count (--eval-count defaults to 100)")
    out_file(args.out, "--out")
    cloth = ClothConfig.for_physics(args.physics)
    bank = build_bank(count=args.count, eval_count=args.eval_count, seed=args.seed, bins=bins, cloth=cloth,
                      workers=args.workers)
    out = bank.save(args.out)
    counts = bank.tier_counts()
    eval_counts = bank.split("eval").tier_counts()
    print(f"saved {len(bank)} states to {out} (hash {bank.meta['hash'][:12]})")
    print("tier  bin           all  eval")
    for t in sorted(counts):
        label = "untiered" if t < 0 else f"{t:<4d}  [{bins[t][0]:.2f}, {bins[t][1]:.2f}]"
        print(f"{label:<20s}{counts[t]:>4d}  {eval_counts.get(t, 0):>4d}")


def _states_info(args: argparse.Namespace) -> None:
    from clothflat.env.states import load_states

    bank = load_states(args.name, args.physics)
    print(f"{len(bank)} states, physics {bank.meta.get('physics', 'v1')}, split {bank.meta.get('split', 'all')}, seed {bank.meta.get('seed', '?')}, "
          f"hash {bank.meta['hash'][:12]}; per tier: {bank.tier_counts()}")


def _demo(args: argparse.Namespace) -> None:
    from clothflat.demo import run_demo

    from clothflat.data.recipe import load_recipe

    out_folder(args.out, "--out")
    run_demo(out=Path(args.out), recipe=load_recipe(args.recipe), train_steps=args.train_steps,
             per_tier=args.episodes_per_tier, steps=args.steps, workers=args.workers, seed=args.seed,
             planner=key_values(args.planner))


def _generate(args: argparse.Namespace) -> None:
    from clothflat.data.generate import generate
    from clothflat.data.recipe import load_recipe

    recipe = load_recipe(args.recipe)
    out = generate(recipe, args.out, workers=args.workers, backend=args.backend, ray_address=args.ray_address,
                   resume=args.resume)
    print(f"wrote {recipe.episodes} episodes of recipe {recipe.name} v{recipe.version} to {out}")


def _dataset_push(args: argparse.Namespace) -> None:
    from clothflat.data.hub import push

    print(f"published {args.dir} as {args.repo_id} {args.version}: {push(args.dir, args.repo_id, args.version, args.remote)}")


def _dataset_pull(args: argparse.Namespace) -> None:
    from clothflat.data.hub import pull

    out = pull(args.repo_id, args.version, args.out, args.remote)
    print(f"pulled {args.repo_id} {args.version} into {out} (checksums verified)")


def _dataset_check(args: argparse.Namespace) -> None:
    from clothflat.data.check import check_dataset, format_report

    report = check_dataset(args.dir, progress=True)
    print(format_report(report))
    if report["problems"]:
        raise SystemExit(1)


def _dataset_augment(args: argparse.Namespace) -> None:
    from clothflat.data.upsample import augment_dataset

    out = augment_dataset(args.dir, args.out, copies=args.copies, version=args.version, seed=args.seed)
    print(f"wrote {args.copies} copies of every episode of {args.dir} to {out}")


def _train(args: argparse.Namespace, extra: list[str]) -> None:
    from clothflat.training.stock import stock_type, train_stock

    nproc = [a for a in extra if a.startswith("--nproc=")]
    if nproc:  # data-parallel ranks on this machine, rendezvous on loopback
        from clothflat.training.distributed import launch

        try:
            count = int(nproc[-1].split("=", 1)[1])
        except ValueError:
            raise SystemExit(f"clothflat train: {nproc[-1]}: expected an integer") from None
        code = launch(count, [a for a in extra if not a.startswith("--nproc=")])
        if code:
            raise SystemExit(code)
        return

    if stock_type(extra):  # TD-MPC, ACT, ...: stock lerobot-train on a one-camera view
        out = train_stock(extra)
    else:
        from clothflat.data.lerobot_io import CLOTHFLAT_META
        from clothflat.env import ClothConfig
        from clothflat.eval.runner import training_evaluator
        from clothflat.jsonfiles import read_json
        from clothflat.training.flags import parse_train_flags
        from clothflat.training.train import train

        cfg = parse_train_flags(extra)
        out_folder(cfg.output_dir, "--output_dir")
        evaluate = None
        if cfg.eval_freq:  # at the physics the training data was made at
            physics = ClothConfig.from_record(read_json(Path(cfg.dataset_root) / CLOTHFLAT_META)["cloth_config"]).physics
            evaluate = training_evaluator(cfg.eval_episodes, physics=physics if physics in PHYSICS else DEFAULT_PHYSICS)
        out = train(cfg, evaluate=evaluate)
    if os.environ.get("RANK", "0") != "0":
        return  # under torchrun, rank 0 reports
    print(f"checkpoints in {out / 'checkpoints'} (last: {out / 'checkpoints' / 'last'})")


def key_values(values: list[str] | None) -> dict:
    """`KEY=VALUE` strings as a dict, each value read as JSON where it parses (numbers, true/false, lists),
    else kept as the string."""
    out = {}
    for item in values or []:
        key, sep, raw = item.partition("=")
        if not key or not sep:
            raise ValueError(f"{item!r}: expected KEY=VALUE")
        if key in out:
            raise ValueError(f"{key!r} given twice ({key}={out[key]!r} and {item})")
        try:
            out[key] = json.loads(raw)
        except ValueError:
            out[key] = raw
    return out


def _eval(args: argparse.Namespace) -> None:
    from clothflat.eval.evaluate import evaluate, write_result
    from clothflat.eval.report import markdown_table

    out_folder(args.out, "--out")
    result = evaluate(args.policy, args.states, args.episodes, args.steps, args.seed, args.workers, args.backend,
                      args.ray_address, args.device, args.label, key_values(args.planner), args.physics)
    paths = write_result(result, args.out)
    print(markdown_table([result], "all"))
    print(f"wrote {paths['json']}, {paths['markdown']} and {paths['plot']}")


def _report(args: argparse.Namespace) -> None:
    from clothflat.eval.report import (load_results, markdown_table, paired_table, plot_results, reported_steps,
                                       tier_table)

    if args.out:
        out_folder(args.out, "--out")
    results = load_results(args.results)
    groups = [g for g in results[0]["summary"] if all(g in r["summary"] for r in results)]
    states = [(r["config"].get("bank_hash"), sorted(e["bank_index"] for e in r["episodes"])) for r in results]
    if any(s != states[0] for s in states[1:]):
        print(f"clothflat: note: the results cover different states (their episode counts: "
              f"{', '.join(str(len(s[1])) for s in states)}); the do-nothing rows are those of "
              f"{args.results[0]}", file=sys.stderr)
    for key in ("steps", "physics"):  # other states: the note above
        values = [r["config"].get(key) for r in results]
        if len(set(map(str, values))) > 1:
            print(f"clothflat: note: the results differ in {key} ({', '.join(map(str, values))})", file=sys.stderr)
    labels = [r["label"] for r in results]
    if len(set(labels)) < len(labels):
        print(f"clothflat: note: rows share a label ({', '.join(sorted({x for x in labels if labels.count(x) > 1}))});"
              f" give each evaluation its own --label", file=sys.stderr)
    if args.by_tier:  # the paper's Table 2: rows of results, columns of tiers, one table per step
        steps = [s for s in reported_steps(results[0]["summary"]["all"])
                 if all(f"nc@{s}" in r["summary"]["all"] for r in results)]
        text = "\n\n".join(f"### NC / NI at step {s}\n\n{tier_table(results, s, paper=args.paper)}" for s in steps)
    else:
        text = "\n\n".join(f"### {g}\n\n{markdown_table(results, g, paper=args.paper)}" for g in groups)
    if args.paired:
        if len(results) < 2:
            raise ValueError("--paired compares results with the first: give at least two")
        text += f"\n\n### paired differences (each result minus the first, same states)\n\n{paired_table(results)}"
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "report.md", text + "\n")
        plot_results(results, out / "report.png")
        print(f"wrote {out / 'report.md'} and {out / 'report.png'}")


def _view(args: argparse.Namespace) -> None:
    from clothflat.viewer import views

    if args.kind == "model" and not args.dataset:
        raise ValueError("view model needs --dataset DIR")
    if args.kind == "model" and args.figure:
        _model_figure(args)
        return
    if len(args.source) > 1:
        raise ValueError(f"view {args.kind} takes one source, not {len(args.source)} "
                         "(several checkpoints only with `view model --figure FILE.png`)")
    args.source = args.source[0]
    if args.save:
        out_file(args.save, "--save")
        if Path(args.save).suffix != ".rrd":  # so that no dataset or result file is written over
            raise ValueError(f"--save {args.save}: a rerun recording's name ends in .rrd")
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
    elif sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ValueError("no display to spawn the rerun viewer on: pass --save FILE.rrd and open it elsewhere")
    if args.kind == "crumple":
        if not args.source.isdigit():
            raise ValueError(f"view crumple {args.source!r}: the source is the crumple's seed, an integer >= 0")
        pairs = views.view_crumple(int(args.source), args.physics, args.save)
        print("close pairs (layers through each other): " + ", ".join(f"{k} {v}" for k, v in pairs.items()))
    elif args.kind == "dataset":
        views.view_dataset(args.source, args.episode, args.save)
    elif args.kind == "rollout":
        views.view_rollout(args.source, args.episode, args.save)
    elif args.kind == "particles":
        errors = views.view_particles(args.source, args.episode, args.save)
        print("mean distance to the true vertices after the action: " +
              ", ".join(f"{k} {1000 * v:.1f} mm" for k, v in errors.items()))
    else:
        views.view_model(args.source, args.dataset, args.episode, args.save)
    print(f"wrote {args.save}" if args.save else "sent to the rerun viewer")


def _model_figure(args: argparse.Namespace) -> None:
    from clothflat.viewer.figures import reconstruction_figure

    if Path(args.figure).suffix != ".png":
        raise ValueError(f"--figure {args.figure}: the figure's name ends in .png")
    out_file(args.figure, "--figure")
    print(f"wrote {reconstruction_figure(args.source, args.dataset, args.episode, args.frame, args.figure, args.labels)}")


def _diagnose(args: argparse.Namespace) -> None:
    from clothflat.eval.runner import planet_actor
    from clothflat.policies.planet_clothpick.diagnostics import diagnose, format_diagnosis

    if args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes}: at least 1")
    if args.out:
        out_file(args.out, "--out")
    actor = planet_actor(args.checkpoint, "diagnose", **({"belief": args.belief} if args.belief else {}))
    result = diagnose(actor.policy, args.dataset, args.split, args.episodes)
    print(format_diagnosis(result))
    if args.out:
        write_text(args.out, json.dumps(result, indent=1))


class _HelpFormatter(argparse.HelpFormatter):
    """argparse's help, with each option's default where it has one its help does not already name."""

    def _get_help_string(self, action):
        text = action.help or ""
        unset = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        if action.option_strings and not unset and "default" not in text:
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose help (its subcommands' too) shows the defaults."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the `clothflat` command."""
    parser = _Parser(prog="clothflat", description="A MuJoCo cloth-flattening environment, LeRobot datasets of "
                     "scripted policies, PlaNet-ClothPick world models and their evaluation (README.md).",
                     epilog="`clothflat COMMAND --help` gives a command's flags. Documentation: README.md and "
                     "docs/README.md (one page per concern) in the clothflat repository.")
    parser.add_argument("--version", action="version", version=f"clothflat {clothflat.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    states = sub.add_parser("states", help="initial-state banks").add_subparsers(dest="action", required=True)
    build = states.add_parser("build", help="crumple a bank of initial states")
    build.add_argument("--count", type=int, default=1000, help="states in the bank")
    build.add_argument("--eval-count", type=int, default=100,
                       help="of them, the states of its eval split (the rest: dev)")
    build.add_argument("--seed", type=int, default=0, help="the crumpling seed (the shipped bank: 0)")
    build.add_argument("--bins", help="tier bins on the initial NC as lo:hi,lo:hi,... (default: the authors')")
    build.add_argument("--workers", type=int, default=1, help="processes crumpling in parallel")
    build.add_argument("--task", "--physics", dest="physics", choices=PHYSICS, default=DEFAULT_PHYSICS,
                       help="crumple at this task's physics (v3: physics v2 at the paper's framing; v2: the same "
                            "physics at the close framing; v1: no cloth-cloth contact; docs/environment.md)")
    build.add_argument("--out", required=True, help="output .npz")
    build.set_defaults(func=_states_build)
    info = states.add_parser("info", help="summarise a bank: eval, dev, all or a path")
    info.add_argument("name", nargs="?", default="eval",
                      help="eval, dev, all (the shipped bank), a bank .npz, or PATH:eval / PATH:dev")
    info.set_defaults(func=_states_info)

    gen = sub.add_parser("generate", help="generate a recipe's episodes as a LeRobot dataset")
    gen.add_argument("recipe", help="a recipe file, or the name of one in datasets/ (tiny, small, mix56k)")
    gen.add_argument("--out", required=True, help="output dataset folder")
    gen.add_argument("--workers", type=int, default=1, help="worker processes (or Ray tasks)")
    gen.add_argument("--backend", choices=["local", "ray"], default="local",
                     help="local processes, or Ray tasks on a cluster")
    gen.add_argument("--ray-address", help="address of a running Ray cluster (default: start Ray locally)")
    gen.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    gen.set_defaults(func=_generate)

    dataset = sub.add_parser("dataset", help="publish, fetch, check and augment datasets")
    dsub = dataset.add_subparsers(dest="action", required=True)
    p = dsub.add_parser("push", help="publish a dataset version to the Hub or a mirror")
    p.add_argument("dir", help="the dataset folder")
    p.add_argument("repo_id", help="owner/name")
    p.add_argument("--version", required=True, help="semver vX.Y.Z (must match the dataset's recorded version)")
    p.add_argument("--remote", help="a mirror: a directory, file:// or s3://bucket/prefix (default: the Hub)")
    p.set_defaults(func=_dataset_push)
    p = dsub.add_parser("pull", help="fetch a dataset version, verifying checksums")
    p.add_argument("repo_id", help="owner/name")
    p.add_argument("--version", required=True, help="semver vX.Y.Z of the published version")
    p.add_argument("--out", required=True, help="the folder to pull into")
    p.add_argument("--remote", help="the mirror it was pushed to (default: the Hub)")
    p.set_defaults(func=_dataset_pull)
    p = dsub.add_parser("check", help="counts, metadata, every frame decoded, every value checked, a stock load")
    p.add_argument("dir", help="the dataset folder")
    p.set_defaults(func=_dataset_check)
    p = dsub.add_parser("augment", help="materialise rotated/flipped copies as a new dataset version")
    p.add_argument("dir", help="the source dataset folder")
    p.add_argument("--out", required=True, help="the new dataset's folder")
    p.add_argument("--copies", type=int, default=4, help="episodes per source episode: the original, then COPIES - 1 under distinct random symmetries")
    p.add_argument("--version", required=True, help="the new version, after the source's")
    p.add_argument("--seed", type=int, default=0, help="seeds the symmetries drawn for each copy")
    p.set_defaults(func=_dataset_augment)

    train = sub.add_parser("train", help="train any registered policy type (default planet_clothpick), "
                           "LeRobot-style --name=value flags",
                           description="e.g. clothflat train --policy.type=planet_clothpick --dataset.root=DIR "
                           "--steps=1000 --batch_size=16 --policy.device=cpu [--config_path=policies/cpu-small.json]")
    train.set_defaults(func=_train, passthrough=True)

    ev = sub.add_parser("eval", help="evaluate a policy on the eval bank by tier")
    ev.add_argument("--policy", required=True,
                    help="a scripted policy name, no-op, a checkpoint folder or pretrained:NAME")
    ev.add_argument("--states", default="eval",
                    help="the bank: eval, dev, all, a bank .npz, or PATH:eval / PATH:dev")
    ev.add_argument("--episodes", type=int, help="the first N bank states spread over the tiers (default all)")
    ev.add_argument("--steps", type=int, default=20, help="actions per episode")
    ev.add_argument("--seed", type=int, default=0, help="seeds scripted policies and a checkpoint's planner")
    ev.add_argument("--out", default="outputs/eval", help="folder for result.json, table.md and nc_ni.png")
    ev.add_argument("--workers", type=int, default=1, help="processes (or Ray tasks), each a share of the states")
    ev.add_argument("--backend", choices=["local", "ray"], default="local",
                    help="local processes, or Ray tasks on a cluster")
    ev.add_argument("--ray-address", help="address of a running Ray cluster (default: start Ray locally)")
    ev.add_argument("--device", default="cpu", help="torch device of a checkpoint: cpu, cuda")
    ev.add_argument("--label", help="the row's name in tables (default: the policy's)")
    ev.add_argument("--task", "--physics", dest="physics", choices=PHYSICS, default=DEFAULT_PHYSICS,
                    help="the task (physics and camera framing; v3, the default: the paper's framing; v2 and v1: "
                         "the close framing of clothflat 0.x), and of it the packaged bank for a named split")
    ev.add_argument("--planner", nargs="*", metavar="KEY=VALUE",
                    help="planner overrides for checkpoints, e.g. population=1000 iterations=30 mask_source=none")
    ev.set_defaults(func=_eval)
    rep = sub.add_parser("report", help="lay several eval results side by side")
    rep.add_argument("results", nargs="+", help="result.json files of clothflat eval (or gzip-compressed, .json.gz)")
    rep.add_argument("--paper", action="store_true", help="add the paper's reported rows")
    rep.add_argument("--paired", action="store_true",
                     help="add each result's paired NC difference from the first, ± its standard error")
    rep.add_argument("--by-tier", action="store_true",
                     help="the paper's Table 2 layout: a row per result, a column per tier, a table per step")
    rep.add_argument("--out", help="also write report.md and report.png in this folder")
    rep.set_defaults(func=_report)

    view = sub.add_parser("view", help="rerun views: a dataset episode, an eval rollout, a model's predictions")
    view.add_argument("kind", choices=["dataset", "rollout", "model", "crumple", "particles"],
                      help="what the source is (particles: a VCD checkpoint, its predicted points for one action)")
    view.add_argument("source", nargs="+",
                      help="dataset folder, eval result.json, checkpoint folder, or a crumple's seed; "
                           "`view model --figure` takes several checkpoints")
    view.add_argument("--episode", type=int, default=0,
                      help="the episode: a dataset's episode index, the position in a result's episodes, or "
                           "(view particles) the eval-bank state")
    view.add_argument("--dataset", help="for `view model`: the dataset whose episode to reconstruct")
    view.add_argument("--save", help="write a .rrd recording instead of spawning the viewer")
    view.add_argument("--figure", help="for `view model`: write the reconstruction figure (a PNG, a row per "
                                       "checkpoint) instead of a recording")
    view.add_argument("--frame", type=int, default=1,
                      help="for `view model --figure`: the frame shown (its one-step prediction is from the one before)")
    view.add_argument("--labels", nargs="+", help="for `view model --figure`: row names, one per checkpoint")
    view.add_argument("--task", "--physics", dest="physics", nargs="+", choices=PHYSICS, default=["v2", DEFAULT_PHYSICS],
                      help="for `view crumple`: the tasks side by side (default: the close framing beside the paper's)")
    view.set_defaults(func=_view)

    diag = sub.add_parser("diagnose", help="held-out model diagnostics: reconstruction, ΔNC error, sign accuracy")
    diag.add_argument("checkpoint", help="a planet_clothpick checkpoint folder or pretrained:NAME")
    diag.add_argument("--dataset", required=True, help="the dataset folder whose episodes it predicts")
    diag.add_argument("--split", default="test", help="the episodes of this split: test or train")
    diag.add_argument("--episodes", type=int, default=100, help="at most this many episodes")
    diag.add_argument("--belief", choices=("reset", "filter"), help="override the checkpoint's belief mode")
    diag.add_argument("--out", help="also write the figures as JSON")
    diag.set_defaults(func=_diagnose)

    demo = sub.add_parser("demo", help="tiny dataset -> cpu-tiny training -> evaluation table, plots, rerun file")
    demo.add_argument("--out", default="outputs/demo", help="folder of every stage's output (reused when run again)")
    demo.add_argument("--recipe", default="tiny", help="the dataset recipe to generate and train on")
    demo.add_argument("--train-steps", type=int, help="default: the cpu-tiny preset's")
    demo.add_argument("--workers", type=int, default=2, help="processes for generation and evaluation")
    demo.add_argument("--episodes-per-tier", type=int, default=1, help="eval states of each tier")
    demo.add_argument("--steps", type=int, default=10, help="actions per evaluation episode")
    demo.add_argument("--seed", type=int, default=0, help="seeds training and evaluation")
    demo.add_argument("--planner", nargs="*", metavar="KEY=VALUE",
                      help="acting settings for both world-model rows (e.g. views=1 population=100)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `clothflat` console script."""
    args, extra = build_parser().parse_known_args(argv)
    try:
        if getattr(args, "passthrough", False):
            args.func(args, extra)
        elif extra:
            raise ValueError(f"unrecognised arguments: {' '.join(extra)}")
        else:
            args.func(args)
    except (ValueError, OSError, RuntimeError) as err:  # OSError: a missing, unreadable or misplaced file
        print(f"clothflat: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
