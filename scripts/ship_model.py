"""Ship a trained checkpoint inside the package as `pretrained:NAME`, with its model card.

Copies CHECKPOINT's pretrained_model folder to clothflat/pretrained/NAME (planner settings given with
--planner are written into its config.json, so the shipped model acts as it was evaluated) and writes
README.md: the dataset recipe, version and sha256, the exact training command and seed, the commit, every
acting setting it ships with, and the result tables of the given evaluation results (one section per bank);
`--earlier CARD --keep LABEL ...` carries rows measured earlier on the same banks (e.g. the model it
replaces, the reference rows) from another card's tables into this card's, marked as such.

    python scripts/ship_model.py outputs/run/checkpoints/last cpu-small --dataset datasets/generated/small \
        --command "clothflat train ..." --planner stop_gain=0.005 --results "eval bank=a.json,b.json" ...

`--card-only` re-cards a model already shipped, in place: CHECKPOINT is its folder (clothflat/pretrained/NAME);
its card keeps the rows above its notes (data, command, seed, acting settings) and gets the given notes and
result tables (results measured after shipping, on the shipped weights).

    python scripts/ship_model.py clothflat/pretrained/cpu-small cpu-small --card-only --results "eval bank=a.json"
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

import clothflat.policies  # noqa: F401  (registers clothflat's policy types)
from clothflat.data.hub import dataset_digest
from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.env import ClothConfig
from clothflat.cli import key_values
from clothflat.eval.report import DO_NOTHING_LABEL, load_results, markdown_table
from clothflat.eval.runner import make_actor
from clothflat.jsonfiles import read_json, write_text
from clothflat.policies.pretrained import SHIPPED_DIR

MAX_BYTES = 25 * 2**20
HALF_NOTE = ("float16 (cast to float32 on loading; planning is chaotic, so only results measured on these "
             "weights hold for them)")
NAME = re.compile(r"[a-z0-9][a-z0-9-]*")
# the card's first line, by policy type
DESCRIPTIONS = {
    "planet_clothpick": "A PlaNet-ClothPick world model (clothflat's `planet_clothpick` policy) acting with ClothMaskPick-MPC.",
    "transporter": "A Transporter-style pick-and-place imitation policy (clothflat's `transporter` policy): a pick "
                   "heatmap read on the observed cloth mask and a place heatmap given the pick.",
}


def dataset_rows(folder: Path) -> str:
    """The card's rows for one training dataset: recipe, version, hashes."""
    meta = read_json(folder / CLOTHFLAT_META)
    cloth = meta["cloth_config"]
    return "\n".join([
        f"| dataset | recipe `{meta['name']}` v{meta['version']} (`datasets/{meta['name']}.yaml`, recipe hash "
        f"`{meta['recipe_hash'][:16]}`); `clothflat generate {meta['name']} --out DIR` at clothflat "
        f"{meta['clothflat_version']} remakes it byte for byte |",
        f"| physics of the data | {ClothConfig.from_record(cloth).physics} (timestep {cloth['timestep']} s, "
        f"{cloth['solver_iterations']} solver iterations, noslip {cloth['noslip_iterations']}, cloth-cloth contact "
        f"{'on' if cloth.get('self_collision') else 'off'}; `cloth_config` in `meta/clothflat.json`) |",
        f"| dataset sha256 (`clothflat.data.hub.dataset_digest`) | `{dataset_digest(folder)}` |"])


def acting_text(config) -> str:
    """A policy config's acting settings as KEY=VALUE (values as JSON), as `clothflat eval --planner` takes them."""
    return ", ".join(f"{key}={json.dumps(getattr(config, key))}" for key in config.acting_fields()) or "none"


def half_precision(weights: Path) -> None:
    """Rewrite a safetensors file with its float32 tensors stored as float16 (half the bytes; loading casts
    them back to the model's float32). Planning is chaotic, so the results must be measured on these weights."""
    tensors = load_file(weights)
    save_file({k: v.half() if v.dtype == torch.float32 else v for k, v in tensors.items()}, weights)


def earlier_rows(card: str, labels: list[str]) -> dict[tuple[str, str], list[str]]:
    """The rows of `card`'s result tables whose policy label starts with one of `labels`, by (bank, group),
    each label marked as measured earlier."""
    rows, bank, group, found = {}, None, None, set()
    for line in card.splitlines():
        if line.startswith("## Results: "):
            bank = line.removeprefix("## Results: ")
        elif line.startswith("### "):
            group = line.removeprefix("### ")
        elif bank and line.startswith("| "):
            matched = {label for label in labels if line[2:].startswith(label)}
            if matched:
                found |= matched
                label, rest = line[2:].split(" | ", 1)
                rows.setdefault((bank, group), []).append(f"| {label} (earlier card) | {rest}")
    for label in labels:
        if label not in found:
            raise SystemExit(f"--keep {label!r}: no such row in the --earlier card")
    return rows


def with_kept_rows(table: str, kept: list[str]) -> list[str]:
    """`table`'s lines with the `kept` rows placed before its do-nothing row (at the end if it has none)."""
    lines = table.splitlines()
    at = next((i for i, line in enumerate(lines) if line.startswith(f"| {DO_NOTHING_LABEL} |")), len(lines))
    return [*lines[:at], *kept, *lines[at:]]


def refuse_unplaced(earlier: dict[tuple[str, str], list[str]], banks: dict[str, list[dict]]) -> None:
    """Refuse, before anything is written, kept rows whose (bank, group) has no table in the new results."""
    tables = {(bank, group) for bank, results in banks.items() for group in results[0]["summary"]}
    if unplaced := sorted(set(earlier) - tables):
        raise SystemExit(f"--earlier card's rows for {unplaced}: no such (bank, group) table in --results "
                         f"(banks: {sorted(banks)})")


def card_tail(name: str, notes: str, banks: dict[str, list[dict]],
              earlier: dict[tuple[str, str], list[str]]) -> list[str]:
    """The card's lines below its table: the notes, how to load it, one result section per bank."""
    folder = (SHIPPED_DIR / name).relative_to(SHIPPED_DIR.parent.parent)
    lines = ["", notes, "",
             f"Load: `PlaNetClothPickPolicy.from_pretrained(\"{folder}\")`, `clothflat eval --policy "
             f"pretrained:{name}`, `lerobot-eval --policy.path=<this folder>`.", ""]
    for bank, results in banks.items():
        lines += [f"## Results: {bank}", ""]
        for group in results[0]["summary"]:
            lines += [f"### {group}", "", *with_kept_rows(markdown_table(results, group), earlier.get((bank, group), [])), ""]
    return lines


def recard(folder: Path, name: str, notes: str, banks: dict[str, list[dict]],
           earlier: dict[tuple[str, str], list[str]]) -> None:
    """Rewrite the notes and result tables of the card of the model shipped as NAME in `folder`, keeping the
    rows above them (its data, command, seed and acting settings) as shipped."""
    if folder.resolve() != (SHIPPED_DIR / name).resolve():
        raise SystemExit(f"--card-only: CHECKPOINT {str(folder)!r} is not the shipped folder of {name!r} "
                         f"({SHIPPED_DIR / name})")
    card = folder / "README.md"
    lines = card.read_text().splitlines()
    end = next((i for i, line in enumerate(lines) if line.startswith("| weights |")), None)
    if end is None:
        raise SystemExit(f"--card-only: {card} has no '| weights |' row; it is not a card this script wrote")
    write_text(card, "\n".join([*lines[:end + 1], *card_tail(name, notes, banks, earlier)]))  # atomic
    print(f"re-carded pretrained:{name} in {card}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("name")
    parser.add_argument("--dataset", nargs="+", help="the dataset folders it was trained on (required but with "
                        "--card-only)")
    parser.add_argument("--command", help="the exact training command (required but with --card-only)")
    parser.add_argument("--card-only", action="store_true",
                        help="rewrite the notes and result tables of the card of NAME, shipped in CHECKPOINT")
    parser.add_argument("--planner", nargs="*", default=[], metavar="KEY=VALUE", help="acting settings to ship")
    parser.add_argument("--results", nargs="*", default=[], metavar="BANK=A.json,B.json",
                        help="evaluation results per bank, for the card's tables")
    parser.add_argument("--notes", default="", help="a paragraph for the card")
    parser.add_argument("--half", action="store_true",
                        help="store the weights as float16 (evaluate the shipped folder: results change)")
    parser.add_argument("--earlier", type=Path, help="a card whose table rows --keep carries over")
    parser.add_argument("--keep", nargs="*", default=[], metavar="LABEL",
                        help="label prefixes of the --earlier card's rows to carry over")
    args = parser.parse_args()
    if not NAME.fullmatch(args.name):
        raise SystemExit(f"NAME {args.name!r}: a shipped model's name is lower-case letters, digits and '-' "
                         f"(it becomes clothflat/pretrained/NAME)")
    earlier = earlier_rows(args.earlier.read_text(), args.keep) if args.earlier else {}
    banks = {}
    for item in args.results:
        bank, sep, files = item.partition("=")
        if not sep or not bank or not files:
            raise SystemExit(f"--results {item!r}: expected BANK=A.json,B.json")
        banks[bank] = load_results(files.split(","))
    refuse_unplaced(earlier, banks)
    if args.card_only:
        return recard(Path(args.checkpoint), args.name, args.notes, banks, earlier)
    if not args.dataset or not args.command:
        raise SystemExit("--dataset and --command are required (but with --card-only)")
    source = Path(args.checkpoint)
    source = source / "pretrained_model" if (source / "pretrained_model").is_dir() else source
    planner = key_values(args.planner)
    policy = make_actor(str(source), 0, **planner).policy  # loads it; checks the settings as eval --planner does
    if policy.name not in DESCRIPTIONS:
        raise ValueError(f"{source} is a {policy.name} checkpoint; ship_model.py ships {', '.join(DESCRIPTIONS)}")
    config = read_json(source / "config.json")
    config.update(planner)
    train_config = read_json(source / "train_config.json")
    rows = [dataset_rows(Path(folder)) for folder in args.dataset]  # a bad --dataset fails before any write
    out = SHIPPED_DIR / args.name
    staged = SHIPPED_DIR / f".{args.name}.staged"  # the card is written here first; the old model stays
    shutil.rmtree(staged, ignore_errors=True)
    shutil.copytree(source, staged, ignore=shutil.ignore_patterns("train_config.json"))
    (staged / "config.json").write_text(json.dumps(config, indent=4) + "\n")
    if args.half:
        half_precision(staged / "model.safetensors")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    step_file = source.parent / "training_state" / "training_step.json"
    step = read_json(step_file)["step"] if step_file.exists() else "?"
    lines = [
        f"# pretrained:{args.name}", "",
        DESCRIPTIONS[policy.name],
        "", "| | |", "|---|---|",
        *rows,
        f"| training command | `{args.command}` |",
        f"| seed | {train_config.get('seed')} |",
        f"| updates | {step} |",
        f"| commit (shipped from) | `{commit}` |",
        f"| acting settings | {acting_text(policy.config)} |",
        f"| weights | {HALF_NOTE if args.half else 'float32, as trained'} |",
    ]
    (staged / "README.md").write_text("\n".join([*lines, *card_tail(args.name, args.notes, banks, earlier)]))
    size = sum(p.stat().st_size for p in staged.iterdir())
    if size > MAX_BYTES:
        shutil.rmtree(staged)
        raise SystemExit(f"{args.checkpoint} would ship {size / 2**20:.1f} MiB, over the 25 MiB limit "
                         f"(--half halves it); {out} is as it was")
    if out.exists():
        shutil.rmtree(out)
    staged.rename(out)
    print(f"shipped {source} as pretrained:{args.name} ({size / 2**20:.1f} MiB) in {out}")

if __name__ == "__main__":
    try:
        main()
    except (OSError, ValueError) as err:  # a missing or bad checkpoint, dataset, result file or setting
        raise SystemExit(f"ship_model.py: error: {err}") from None
