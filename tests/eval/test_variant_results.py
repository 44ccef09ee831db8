"""The per-state results kept in docs/variants-results and docs/planner-results (gzip-compressed JSON,
`<row>.json.gz`; plain `.json` is read alike): each a whole `clothflat eval` result of 100 states at v2 and 20
steps, named for its acting settings, and every row of a bank, in either folder, on the same states in the same
order (what pairing needs)."""

from pathlib import Path

import pytest

from clothflat.env import load_states
from clothflat.eval.report import load_results

DOCS = Path(__file__).resolve().parents[2] / "docs"
FOLDERS = (DOCS / "variants-results", DOCS / "planner-results")
BANKS = {"v2-eval": load_states("eval", "v2").meta["hash"], "v2-heldout": "c840042938b7"}


def results_in(folder: Path, pattern: str = "*") -> list[Path]:
    """The result files in `folder` matching `pattern` (a bank's folder: "v2-eval/*"), .json or .json.gz."""
    return sorted(p for suffix in (".json", ".json.gz") for p in folder.glob(pattern + suffix))


def row(path: Path) -> str:
    """The row a result file is named for: d2d-s1 for d2d-s1.json.gz."""
    return path.name.removesuffix(".gz").removesuffix(".json")


FILES = sorted(path for folder in FOLDERS for path in results_in(folder, "*/*"))


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_results_are_kept_only_for_the_two_banks(folder):
    files = results_in(folder, "*/*")
    assert files, f"no results in {folder}"
    assert {f.parent.name for f in files} <= set(BANKS)


@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{p.parents[1].name}/{p.parent.name}/{row(p)}")
def test_result_is_a_whole_run_on_its_bank(path):
    (result,) = load_results([path])
    config = result["config"]
    assert (config["episodes"], config["steps"], config["physics"]) == (100, 20, "v2")
    assert config["bank_hash"].startswith(BANKS[path.parent.name])
    assert (config["states"] == "eval") == (path.parent.name == "v2-eval")
    name = row(path)
    assert name.endswith("-fm") == (config["overrides"].get("mask_source") == "model")
    if path.parents[1].name == "planner-results":  # e.g. screen50-pop250-seed1: the overrides and seed it names
        assert name.endswith(f"-seed{config['seed']}") or config["seed"] == 0
        assert ("screen50-pop250" in name) == (config["overrides"] == {"view_screen": 50, "population": 250})
        assert name.startswith("rgb2rgb-s1") == ("rgb2rgb-s1" in result["policy"])
    assert [result["summary"][f"tier {t}"]["episodes"] for t in range(5)] == [20] * 5
    for episode in result["episodes"]:
        assert len(episode["nc"]) == 21 and all(0 <= nc <= 1.05 for nc in episode["nc"])


@pytest.mark.parametrize("bank", sorted(BANKS))
def test_rows_of_a_bank_share_their_states(bank):
    results = load_results([path for folder in FOLDERS for path in results_in(folder / bank)])
    orders = {tuple(e["bank_index"] for e in r["episodes"]) for r in results}
    starts = {tuple(e["nc"][0] for e in r["episodes"]) for r in results}
    assert len(orders) == 1 and len(starts) == 1
