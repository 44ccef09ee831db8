import hashlib
import json

import numpy as np
import pytest

from clothflat.cli import main
from clothflat.env import ClothConfig, CrumpleConfig, build_bank, load_states
from clothflat.env import states
from clothflat.env.states import (BANKS, DEFAULT_TIER_BINS, StateBank, _make_instances, assign_tier, bank_cache,
                                   bank_recipe, packaged_bank, rebuild_bank, stratified_eval)


@pytest.fixture(scope="module")
def small_bank():
    return build_bank(count=8, eval_count=3, seed=5, progress=False)


def test_eval_bank_is_stratified_and_each_nc_is_inside_its_tier_bin(env):
    bank = load_states("eval")
    # task v3 plays v2's bank: the same states, seen at the paper's framing
    assert bank.meta["physics"] == "v2" and env.config.physics == "v3" and len(load_states("all")) == 1000
    assert len(bank) == 100 and bank.tier_counts() == {t: 20 for t in range(5)}
    for i in range(0, len(bank), 9):
        _, info = env.reset(options={"state": bank[i]})
        lo, hi = DEFAULT_TIER_BINS[bank.tier[i]]
        assert info["nc"] == pytest.approx(bank.initial_nc[i], abs=1e-12)
        assert lo <= info["nc"] <= hi


# sha256 of the positions of instances 0 and 57 in clothflat 0.6's v1 bank (the packaged file until 0.9)
V1_STATE_DIGESTS = {0: "d949b34b25ed70f7949b90397e67b372316ef1e41a5f729aa2dafe790aef43c8",
                    57: "7e00e3332cfcfe41c536934803d1b146b1ab6759d836a94c9190c5450eb09c58"}


def test_packaged_bank_reproduces_from_its_seed_byte_for_byte():
    """v2's bank (played by tasks v2 and v3) is what today's code makes from seed 0."""
    bank = load_states("eval", "v2")
    meta = bank.meta
    assert meta["physics"] == "v2" and ClothConfig.from_record(meta["cloth"]).physics == "v2"
    assert meta["crumple"] == CrumpleConfig.for_physics("v2").to_dict()
    picks = [0, 57]
    rebuilt = _make_instances(([int(bank.instance[i]) for i in picks], meta["seed"], meta["cloth"], meta["crumple"]))
    for (qpos, nc), i in zip(rebuilt, picks):
        assert qpos.tobytes() == bank.qpos[i].tobytes() and nc == bank.initial_nc[i]


def test_v1_recipe_crumples_the_states_of_clothflat_06_byte_for_byte():
    """v1's bank ships as its recipe; today's code crumples from it exactly the states v1 had."""
    meta = json.loads(bank_recipe("v1").read_text())
    assert packaged_bank("v1").parent == bank_cache() and not (BANKS / "default-v1.npz").exists()
    assert ClothConfig.from_record(meta["cloth"]).physics == "v1"
    assert meta["crumple"] == CrumpleConfig.for_physics("v1").to_dict()
    rebuilt = _make_instances((list(V1_STATE_DIGESTS), meta["seed"], meta["cloth"], meta["crumple"]))
    assert {i: hashlib.sha256(q.tobytes()).hexdigest() for i, (q, _) in zip(V1_STATE_DIGESTS, rebuilt)} == V1_STATE_DIGESTS


def test_a_bank_built_on_demand_is_built_once_from_its_recipe_and_checked(tmp_path, monkeypatch):
    tiny = build_bank(count=6, eval_count=2, seed=3, cloth=ClothConfig.for_physics("v1-fast"), progress=False)
    tiny.save(tmp_path / "made.npz")
    recipe = tmp_path / "default-v1.json"
    recipe.write_text(json.dumps(tiny.meta))
    monkeypatch.setenv("CLOTHFLAT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(states, "bank_recipe", lambda physics: recipe)
    built = load_states("all", "v1")  # absent from the cache: built from the recipe
    assert (tmp_path / "cache" / "banks" / "default-v1.npz").is_file() and built.meta["hash"] == tiny.meta["hash"]
    assert np.array_equal(built.qpos, tiny.qpos) and len(load_states("eval", "v1")) == 2
    recipe.write_text(json.dumps({**tiny.meta, "hash": "0" * 64}))
    assert load_states("all", "v1").meta["hash"] == tiny.meta["hash"]  # built once: the cached file is read
    with pytest.raises(ValueError, match="not the recorded 0{12}: .*nothing was written"):
        rebuild_bank(recipe, tmp_path / "again.npz")
    assert not (tmp_path / "again.npz").exists()
    recipe.write_text(json.dumps({k: v for k, v in tiny.meta.items() if k != "crumple"}))
    with pytest.raises(ValueError, match="lacks crumple"):
        rebuild_bank(recipe, tmp_path / "again.npz")


def test_bank_round_trip_and_damage_detection(small_bank, tmp_path):
    path = small_bank.save(tmp_path / "bank.npz")
    loaded = StateBank.load(path)
    assert np.array_equal(loaded.qpos, small_bank.qpos) and loaded.meta["hash"] == small_bank.meta["hash"]
    assert loaded.is_eval.sum() == 3 and len(loaded.split("dev")) == 5
    qpos = loaded.qpos.copy()
    qpos[0, 0] += 1e-9
    np.savez_compressed(tmp_path / "tampered.npz", qpos=qpos, initial_nc=loaded.initial_nc, tier=loaded.tier,
                        is_eval=loaded.is_eval, instance=loaded.instance, meta=np.array(json.dumps(loaded.meta)))
    with pytest.raises(ValueError, match="hash"):
        StateBank.load(tmp_path / "tampered.npz")
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "bad.npz").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="bad.npz"):
        StateBank.load(tmp_path / "bad.npz")
    with pytest.raises(FileNotFoundError):
        StateBank.load(tmp_path / "missing.npz")


def test_tiers_follow_the_bins_and_the_build_parameters(small_bank):
    for nc, tier in zip(small_bank.initial_nc, small_bank.tier):
        assert tier == assign_tier(nc)
    assert assign_tier(0.5) == -1 and assign_tier(1.0) == 0 and assign_tier(0.3) == 4
    assert small_bank.meta["cloth"] == ClothConfig().to_dict()
    assert small_bank.meta["crumple"] == CrumpleConfig().to_dict()


def test_stratified_eval_takes_tiers_in_turn():
    tier = np.array([0, 0, 0, 1, -1, 2, 2, 1])
    assert np.flatnonzero(stratified_eval(tier, 4)).tolist() == [0, 1, 3, 5]
    assert stratified_eval(tier, 8).all()


def test_states_build_command_prints_counts(tmp_path, capsys):
    out = tmp_path / "b.npz"
    assert main(["states", "build", "--count", "4", "--eval-count", "2", "--seed", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "saved 4 states" in text and "tier" in text
    assert len(StateBank.load(out)) == 4
    assert main(["states", "build", "--count", "4", "--out", str(out)]) == 2  # --eval-count's default, 100
    assert "--count 4 --eval-count 100: need --count >= 1 and 0 <= --eval-count <= --count" in capsys.readouterr().err
    for flags, fragment in ((["--out", str(tmp_path)], "a folder is there"), (["--bins", "a:b"], "--bins 'a:b'"),
                            (["--bins", "0:2,nan:nan"], "finite"),
                            (["--bins", "0.5:1,0:0.6"], "do not overlap"), (["--bins=-5:50"], "in [0, 1]"), (["--workers", "0"], "--workers 0")):
        assert main(["states", "build", "--count", "4", "--eval-count", "2", "--out", str(out), *flags]) == 2
        assert fragment in capsys.readouterr().err


def test_a_bank_whose_arrays_disagree_is_refused_even_with_a_matching_hash(tmp_path, small_bank):
    import dataclasses

    short = dataclasses.replace(small_bank, tier=small_bank.tier[:-1], meta=dict(small_bank.meta))
    short.meta["hash"] = short.content_hash()  # a hand-made file whose hash was recomputed
    path = short.save(tmp_path / "short.npz")
    with pytest.raises(ValueError, match=r"short.npz is inconsistent \(lengths .*'tier': 7"):
        StateBank.load(path)
