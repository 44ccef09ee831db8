import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from clothflat.cli import main
from clothflat.cluster import init_ray
from clothflat.env import ClothConfig, build_bank, load_states
from clothflat.eval.evaluate import evaluate, write_result
from clothflat.eval.paper import PAPER_TABLE2
from clothflat.eval.report import markdown_table, paper_cell, summarise
from clothflat.eval.runner import select_states


@pytest.fixture(scope="module")
def oracle_result():
    return evaluate("oracle", episodes=5, steps=5, seed=1)


def test_result_is_well_formed_per_tier(oracle_result, tmp_path):
    summary = oracle_result["summary"]
    assert set(summary) == {"tier 0", "tier 1", "tier 2", "tier 3", "tier 4", "all"}
    assert summary["all"]["episodes"] == 5 and all(summary[f"tier {t}"]["episodes"] == 1 for t in range(5))
    for row in summary.values():
        assert 0 <= row["nc@5"][0] <= 1 and row["nc@5"][1] >= 0 and 0 <= row["ni@5"][0] <= 1
        assert 0 <= row["success"] <= 1 and 0 <= row["mispick_rate"] <= 1
    bank = load_states("eval")
    for e in oracle_result["episodes"]:
        assert e["nc"][0] == pytest.approx(bank.initial_nc[e["bank_index"]]) and len(e["nc"]) == 6
    paths = write_result(oracle_result, tmp_path)
    table = paths["markdown"].read_text()
    assert "### tier 3" in table and "NC / NI @5" in table and paths["plot"].stat().st_size > 5000
    assert summary["all"]["nc@5"][0] > summary["all"]["initial_nc"] + 0.1  # the oracle flattens
    saved = json.loads(paths["json"].read_text())["config"]
    assert saved["steps"] == 5 and saved["machine"]["cpu"] == torch.backends.cpu.get_cpu_capability() != ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():  # the model name as the kernel gives it, e.g. "AMD EPYC"
        assert f"model name\t: {saved['machine']['cpu_model']}" in cpuinfo.read_text()


@pytest.mark.xdist_group("ray")  # Ray clusters start one at a time (tests run in two workers)
def test_same_seed_reproduces_exactly_and_ray_agrees(oracle_result):
    again = evaluate("oracle", episodes=5, steps=5, seed=1, workers=2)
    assert [e["nc"] for e in again["episodes"]] == [e["nc"] for e in oracle_result["episodes"]]
    import ray

    init_ray(num_cpus=2)
    try:
        on_ray = evaluate("oracle", episodes=5, steps=5, seed=1, workers=2, backend="ray")
    finally:
        ray.shutdown()
    assert [e["actions"] for e in on_ray["episodes"]] == [e["actions"] for e in oracle_result["episodes"]]


def test_an_eval_with_two_workers_exits_without_leaked_semaphores(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    run = subprocess.run([sys.executable, "-m", "clothflat.cli", "eval", "--policy", "oracle", "--episodes", "2",
                          "--steps", "1", "--workers", "2", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600, env=env)
    output = run.stdout + run.stderr
    assert run.returncode == 0, output[-3000:]
    assert "leaked semaphore" not in output and "Traceback" not in output  # workers closed and joined
    assert json.loads((tmp_path / "result.json").read_text())["config"]["episodes"] == 2


def test_no_op_row_keeps_the_initial_nc():
    result = evaluate("no-op", episodes=5, steps=5)
    for e in result["episodes"]:
        assert e["nc"] == [e["nc"][0]] * 6 and e["ni"] == [0.0] * 6
    assert result["summary"]["all"]["nc@5"][0] == pytest.approx(result["summary"]["all"]["initial_nc"])


def test_states_are_spread_over_tiers_first():
    bank = load_states("eval")
    assert [int(bank.tier[i]) for i in select_states(bank, 7)] == [0, 1, 2, 3, 4, 0, 1]


def test_ni_summary_edge_cases():
    flat_start = {"tier": 0, "nc": [1.0, 0.98, 1.0], "ni": [0.0, 0.0, 0.0], "success": [True, False, True],
                  "mispick": [False, False], "seconds": [0.1, 0.3]}
    worse = {"tier": 4, "nc": [0.3, 0.2, 0.25], "ni": [0.0, 0.0, 0.0], "success": [False] * 3,
             "mispick": [True, False], "seconds": [0.2, 0.2]}
    s = summarise([flat_start, worse])
    assert s["all"]["mispick_rate"] == 0.25 and s["all"]["success"] == 0.5
    assert s["all"]["setback_rate"] == 0.0  # losses of 0.02 and 0.1 are not setbacks
    s = summarise([flat_start, {**worse, "nc": [0.6, 0.3, 0.7]}])
    assert s["all"]["setback_rate"] == 0.5 and s["tier 4"]["setback_rate"] == 1.0
    assert s["tier 0"]["initial_nc"] == 1.0 and "nc@5" not in s["all"]  # 2-step episodes report no step 5
    assert s["all"]["nc@2"][0] == pytest.approx(0.85) and s["tier 0"]["nc@2"][0] == 1.0  # but their last step
    table = markdown_table([{"label": "short", "summary": s, "episodes": [flat_start, worse]}], "all", paper=True)
    assert "NC / NI @2" in table and all(line.count("|") == table.splitlines()[0].count("|")
                                          for line in table.splitlines())  # paper rows fit the short columns


def test_report_lays_results_side_by_side_with_the_paper(oracle_result, tmp_path, capsys):
    a = write_result(oracle_result, tmp_path / "a")["json"]
    other = {**oracle_result, "label": "other"}
    b = write_result(other, tmp_path / "b")["json"]
    assert main(["report", str(a), str(b), "--paper", "--out", str(tmp_path / "r")]) == 0
    text = (tmp_path / "r" / "report.md").read_text()
    assert "| oracle | v3 |" in text and "| other | v3 |" in text and "| RGB2RGB (paper) (reported) | FleX |" in text
    assert text.count("| do nothing (initial NC) |") == 6  # a reference row in every table
    assert (tmp_path / "r" / "report.png").exists()
    tier2 = markdown_table([oracle_result], "tier 2")
    assert tier2.count("\n") == 3 and "| do nothing (initial NC) | v3 | 1 |" in tier2
    assert "different states" not in capsys.readouterr().err  # the same five states


def test_report_of_results_on_different_states_says_so_and_keeps_the_shared_tiers(oracle_result, tmp_path, capsys):
    a = write_result(oracle_result, tmp_path / "a")["json"]
    first = oracle_result["episodes"][:1]  # one tier-0 episode
    fewer = {**oracle_result, "label": "fewer", "episodes": first, "summary": summarise(first)}
    b = write_result(fewer, tmp_path / "b")["json"]
    assert main(["report", str(a), str(b)]) == 0
    captured = capsys.readouterr()
    assert "different states (their episode counts: 5, 1)" in captured.err
    assert "### tier 0" in captured.out and "### tier 3" not in captured.out and "### all" in captured.out


def test_report_notes_other_steps_or_physics_and_shared_labels(oracle_result, tmp_path, capsys):
    a = write_result(oracle_result, tmp_path / "a")["json"]
    fast = {**oracle_result, "config": {**oracle_result["config"], "physics": "v1", "steps": 7}}
    b = write_result(fast, tmp_path / "b")["json"]
    assert main(["report", str(a), str(b)]) == 0
    err = capsys.readouterr().err
    assert "differ in steps (5, 7)" in err and "differ in physics (v3, v1)" in err
    assert "rows share a label (oracle); give each evaluation its own --label" in err


def test_cli_refuses_planner_options_for_scripted_policies(capsys):
    assert main(["eval", "--policy", "oracle", "--planner", "population=10", "--out", "unused"]) == 2
    assert "apply to checkpoints only" in capsys.readouterr().err
    assert main(["eval", "--policy", "no-op", "--planner", "stop_gain=0.01", "--out", "unused"]) == 2


@pytest.mark.parametrize("words, message", [
    (["deter=10"], "planner option deter=10: it shapes or trains the model, not how it acts"),
    (["inputs=rgbd"], "planner option inputs='rgbd': it shapes or trains the model"),
    (["type=foo"], "planner option type='foo': it shapes or trains the model"),
    (["bogus=1"], "planner option bogus=1: no such field; planet_clothpick's acting settings: belief, population"),
    (["population=-5"], "population=-5 must be an integer >= 2"),
    (["population"], "'population': expected KEY=VALUE"),
    (["views=2", "views=4"], "'views' given twice"),
])
def test_cli_refuses_planner_words_that_are_not_acting_settings(words, message, tmp_path, capsys):
    assert main(["eval", "--policy", "pretrained:cpu-small", "--planner", *words, "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_acting_settings_per_policy_type():
    from clothflat.policies.dreamer import DreamerConfig
    from clothflat.policies.pixel_sac import PixelSACConfig
    from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
    from clothflat.policies.slac import SLACConfig

    planet = PlaNetClothPickConfig().acting_fields()
    assert {"population", "views", "stop_nc", "mask_source"} <= set(planet) and not {"deter", "inputs", "head"} & set(planet)
    assert DreamerConfig().acting_fields() == (*planet, "controller", "mask_pick")
    assert SLACConfig().acting_fields() == ("controller", "population", "iterations", "elite_fraction", "mask_pick")
    assert PixelSACConfig().acting_fields() == ("mask_pick", "critic_candidates", "critic_drag")


def test_cli_says_no_checkpoint_at_a_missing_path(tmp_path, capsys):
    missing = tmp_path / "nothing" / "here"
    assert main(["eval", "--policy", str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"no checkpoint at '{missing}'" in err and "oracle" in err and "pretrained:" in err
    assert not (tmp_path / "o").exists()


def test_cli_version(capsys):
    import clothflat

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"clothflat {clothflat.__version__}"


def test_a_split_of_a_bank_file_by_suffix(tmp_path):
    bank = load_states("all")
    path = bank.save(tmp_path / "bank.npz")
    assert len(load_states(f"{path}:eval")) == len(bank.split("eval")) == 100
    assert len(load_states(str(path))) == len(bank)


def test_evaluation_runs_at_the_physics_it_is_asked_for_and_records_it(tmp_path):
    default = evaluate("mask-random", episodes=2, steps=2)
    fast = evaluate("mask-random", episodes=2, steps=2, physics="v3-fast")
    assert default["config"]["physics"] == default["config"]["task"] == "v3" and fast["config"]["physics"] == "v3-fast"
    assert default["config"]["framing"] == "paper"
    assert default["config"]["bank_hash"] == fast["config"]["bank_hash"]  # v2's bank serves both
    v1_states = build_bank(count=2, eval_count=2, cloth=ClothConfig.for_physics("v1"), progress=False)
    path = str(v1_states.save(tmp_path / "v1.npz"))  # (v1's own bank is built on first use: minutes)
    old = evaluate("mask-random", states=path, steps=2, physics="safe")  # the legacy name of v1
    assert old["config"]["physics"] == "v1" and old["config"]["bank_hash"] == v1_states.meta["hash"]
    # the same seeded actions from the same states end differently under the other physics
    assert [e["nc"] for e in default["episodes"]] != [e["nc"] for e in fast["episodes"]]
    with pytest.raises(ValueError, match="'quick'"):
        evaluate("mask-random", episodes=1, steps=1, physics="quick")


@pytest.mark.parametrize("flags, fragment", [
    (["--episodes", "0"], "episodes=0"), (["--episodes", "-1"], "episodes=-1"), (["--steps", "0"], "steps=0"),
    (["--workers", "0"], "workers=0"), (["--seed", "-1"], "seed=-1"),
])
def test_cli_refuses_counts_below_one_before_any_work(flags, fragment, tmp_path, capsys):
    assert main(["eval", "--policy", "oracle", *flags, "--out", str(tmp_path / "o")]) == 2
    assert fragment in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_cli_refuses_an_output_that_is_a_file_before_evaluating(tmp_path, capsys, monkeypatch):
    taken = tmp_path / "taken"
    taken.write_text("keep me")
    ran = []
    monkeypatch.setattr("clothflat.eval.evaluate.make_actor", lambda *a, **k: ran.append(a))
    assert main(["eval", "--policy", "oracle", "--episodes", "1", "--out", str(taken)]) == 2
    assert "a file is there" in capsys.readouterr().err and ran == [] and taken.read_text() == "keep me"


@pytest.mark.parametrize("content", ["", "[1, 2]", "{}", '{"summary": {"all": {}}}'])
def test_report_names_a_file_that_is_not_a_result(content, tmp_path, capsys):
    bad = tmp_path / "result.json"
    bad.write_text(content)
    assert main(["report", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(bad) in err and len(err.splitlines()) == 1


def test_a_damaged_checkpoint_is_named(tmp_path, capsys):
    import shutil

    from clothflat.policies.pretrained import resolve_pretrained

    damaged = tmp_path / "ckpt"
    shutil.copytree(resolve_pretrained("pretrained:cpu-small"), damaged)
    weights = damaged / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:50])
    assert main(["eval", "--policy", str(damaged), "--episodes", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"checkpoint {damaged} cannot be loaded" in err and len(err.splitlines()) == 1
    (damaged / "config.json").write_text("{ not json")
    assert main(["eval", "--policy", str(damaged), "--episodes", "1", "--out", str(tmp_path / "o")]) == 2
    assert f"{damaged / 'config.json'} is not valid JSON" in capsys.readouterr().err


def test_the_eval_seed_seeds_a_checkpoints_planner(env):
    from clothflat.eval.runner import make_actor

    obs, info = env.reset(options={"state": load_states("eval")[40]})  # a crumpled state: the planner acts
    small = {"views": 1, "population": 30, "iterations": 2, "stop_gain": None}

    def first_action(eval_seed, **extra):
        actor = make_actor("pretrained:cpu-small", eval_seed, **small, **extra)
        actor.reset()
        return actor(obs, info), actor.policy.config.seed

    (a0, s0), (again, _), (a1, s1) = first_action(0), first_action(0), first_action(1)
    assert (s0, s1) == (0, 1) and (again == a0).all() and not (a1 == a0).all()
    with pytest.raises(ValueError, match=r"planner option seed=3: the seed is the evaluation's own \(--seed\)"):
        first_action(0, seed=3)


def test_policy_paths_devices_and_banks_are_checked_before_any_episode(tmp_path, capsys):
    import shutil

    from clothflat.eval.runner import checkpoint_dir
    from clothflat.policies.pretrained import resolve_pretrained

    run = tmp_path / "run"  # a training run's folder stands for its last checkpoint
    shutil.copytree(resolve_pretrained("pretrained:cpu-small"), run / "checkpoints" / "last" / "pretrained_model")
    assert checkpoint_dir(str(run)) == run / "checkpoints" / "last" / "pretrained_model"
    (tmp_path / "empty").mkdir()
    for argv, message in (
        (["--policy", str(tmp_path / "empty")], "is no checkpoint (no config.json in"),
        (["--policy", "oracle", "--device", "bogus"], "device='bogus': Expected one of cpu"),
        (["--policy", "oracle", "--states", str(tmp_path / "none.npz")], "no state bank at"),
    ):
        assert main(["eval", *argv, "--episodes", "1", "--out", str(tmp_path / "o")]) == 2
        assert message in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_label_with_a_bar_keeps_the_table_s_columns(oracle_result):
    table = markdown_table([{**oracle_result, "label": "a|b"}], "all")
    assert "a\\|b" in table and len({line.replace("\\|", "").count("|") for line in table.splitlines()}) == 1


def test_report_by_tier_lays_out_the_papers_table_2(oracle_result, tmp_path, capsys):
    a = write_result(oracle_result, tmp_path / "a")["json"]
    b = write_result({**oracle_result, "label": "x|y"}, tmp_path / "b")["json"]
    assert main(["report", str(a), str(b), "--by-tier", "--paper"]) == 0
    out = capsys.readouterr().out
    tables = out.split("### NC / NI at step ")[1:]
    assert [t.split("\n")[0] for t in tables] == ["5"]  # the fixture's episodes have 5 steps
    header, _, *rows = tables[0].strip().split("\n")[2:]
    groups = list(oracle_result["summary"])
    assert header == "| policy | physics | " + " | ".join(groups) + " |"
    s = oracle_result["summary"]
    expected = " | ".join(f"{s[g]['nc@5'][0]:.2f} / {s[g]['ni@5'][0]:.2f}" for g in groups)
    assert rows[0] == f"| oracle | v3 | {expected} |" and rows[1].startswith("| x\\|y | v3 | ")
    assert rows[2].startswith("| do nothing (initial NC) | v3 | ") and rows[2].endswith(
        f"{s['all']['initial_nc']:.2f} / 0.00 |")
    assert rows[3] == "| RGB2RGB (paper) (reported) | FleX | " + " | ".join(
        paper_cell("RGB2RGB", g, 5) for g in groups) + " |"
    assert rows[3].endswith(" | 0.78 / 0.54 |") and len(rows) == 3 + len(PAPER_TABLE2)
    assert "| 1.00 / 1.10 |" in rows[3] or "tier 0" not in groups  # the paper's tier 0 of RGB2RGB at step 5


def test_the_papers_table_2_is_transcribed_whole_and_holds_its_findings():
    variants = ["RGB2RGB", "D2D", "RGBD2RGBD", "RGB2Mask", "RGB2Mask-fm", "D2Mask", "D2Mask-fm", "D2RGB"]
    assert list(PAPER_TABLE2) == [*variants, "Oracle expert", "Wrinkle"]
    for row in PAPER_TABLE2.values():
        assert sorted(row) == [5, 10, 20] and all(len(nc) == len(ni) == 6 for nc, ni in row.values())
    at10 = {v: PAPER_TABLE2[v][10][0][-1] for v in variants if not v.endswith("-fm")}  # the env's mask
    assert min(at10, key=at10.get) == "D2D" and max(at10, key=at10.get) == "RGB2Mask"  # 0.83 and 0.94
    for twin in ("RGB2Mask", "D2Mask"):  # the model's own mask is worse at step 20 (0.98 < 1.00, 0.93 < 0.99)
        assert PAPER_TABLE2[f"{twin}-fm"][20][0][-1] < PAPER_TABLE2[twin][20][0][-1]
    assert paper_cell("D2D", "tier 4", 20) == "0.86 / 0.80" and paper_cell("D2D", "untiered", 20) == "-"


def test_report_paired_differences_are_per_state_with_their_standard_error(oracle_result, tmp_path, capsys):
    a = write_result(oracle_result, tmp_path / "a")["json"]
    shifted = {**oracle_result, "label": "better", "episodes": [
        {**e, "nc": [x + 0.01 * (i + 1) for x in e["nc"]]} for i, e in enumerate(oracle_result["episodes"])]}
    b = write_result(shifted, tmp_path / "b")["json"]
    assert main(["report", str(a), str(b), "--paired"]) == 0
    header, _, row = capsys.readouterr().out.split("### paired differences")[1].strip().split("\n")[-3:]
    diffs = 0.01 * np.arange(1, 6)  # five states, each raised by its own amount
    se = diffs.std(ddof=1) / np.sqrt(5)
    assert header == "| minus oracle | states | NC @5 |"  # the fixture's episodes have 5 steps
    assert row == f"| better | 5 | {diffs.mean():+.3f} ± {se:.3f} |"
    assert main(["report", str(a), "--paired"]) == 2
    assert "--paired compares results with the first" in capsys.readouterr().err
