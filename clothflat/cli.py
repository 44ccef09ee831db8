"""The `clothflat` command: thin argument parsing over library functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _states_build(args: argparse.Namespace) -> None:
    from clothflat.env.states import DEFAULT_TIER_BINS, build_bank, default_bank_path

    bins = DEFAULT_TIER_BINS
    if args.bins:
        bins = tuple(tuple(float(x) for x in b.split(":")) for b in args.bins.split(","))
        if any(len(b) != 2 or b[0] > b[1] for b in bins):
            raise SystemExit(f"--bins {args.bins!r}: expected lo:hi pairs separated by commas, lo <= hi")
    bank = build_bank(count=args.count, eval_count=args.eval_count, seed=args.seed, bins=bins, workers=args.workers)
    out = bank.save(args.out or default_bank_path())
    counts = bank.tier_counts()
    eval_counts = bank.split("eval").tier_counts()
    print(f"saved {len(bank)} states to {out} (hash {bank.meta['hash'][:12]})")
    print("tier  bin           all  eval")
    for t in sorted(counts):
        label = "untiered" if t < 0 else f"{t:<4d}  [{bins[t][0]:.2f}, {bins[t][1]:.2f}]"
        print(f"{label:<20s}{counts[t]:>4d}  {eval_counts.get(t, 0):>4d}")


def _states_info(args: argparse.Namespace) -> None:
    from clothflat.env.states import load_states

    bank = load_states(args.name)
    print(f"{len(bank)} states, split {bank.meta.get('split', 'all')}, seed {bank.meta['seed']}, "
          f"hash {bank.meta['hash'][:12]}; per tier: {bank.tier_counts()}")


def _demo(args: argparse.Namespace) -> None:
    from clothflat.demo import run_demo

    run_demo(out=Path(args.out), episodes_per_tier=args.episodes_per_tier, steps=args.steps, seed=args.seed)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the `clothflat` command."""
    parser = argparse.ArgumentParser(prog="clothflat", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    states = sub.add_parser("states", help="initial-state banks").add_subparsers(dest="action", required=True)
    build = states.add_parser("build", help="crumple a bank of initial states")
    build.add_argument("--count", type=int, default=1000)
    build.add_argument("--eval-count", type=int, default=100)
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--bins", help="tier bins on the initial NC as lo:hi,lo:hi,... (default: the authors')")
    build.add_argument("--workers", type=int, default=1)
    build.add_argument("--out", help="output .npz (default: the cached default bank)")
    build.set_defaults(func=_states_build)
    info = states.add_parser("info", help="summarise a bank: eval, dev, all or a path")
    info.add_argument("name", nargs="?", default="eval")
    info.set_defaults(func=_states_info)

    demo = sub.add_parser("demo", help="roll out simple policies on a few eval states; print NC, write PNGs")
    demo.add_argument("--out", default="outputs/demo")
    demo.add_argument("--episodes-per-tier", type=int, default=1)
    demo.add_argument("--steps", type=int, default=10)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `clothflat` console script."""
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"clothflat: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
