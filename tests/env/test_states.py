import json

import numpy as np
import pytest

from clothflat.cli import main
from clothflat.env import ClothConfig, CrumpleConfig, build_bank, load_states
from clothflat.env.states import DEFAULT_TIER_BINS, StateBank, _make_instances, assign_tier, stratified_eval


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


@pytest.mark.parametrize("physics", ["v2", "v1"])
def test_packaged_bank_reproduces_from_its_seed_byte_for_byte(physics):
    """Each physics has its bank, made by today's code from seed 0 (v1's: the bank of clothflat 0.6, so v1
    simulates exactly what it did before v2 existed)."""
    bank = load_states("eval", physics)
    meta = bank.meta
    assert meta.get("physics", "v1") == physics and ClothConfig.from_record(meta["cloth"]).physics == physics
    assert meta["crumple"] == CrumpleConfig.for_physics(physics).to_dict()
    picks = [0, 57]
    rebuilt = _make_instances(([int(bank.instance[i]) for i in picks], meta["seed"], meta["cloth"], meta["crumple"]))
    for (qpos, nc), i in zip(rebuilt, picks):
        assert qpos.tobytes() == bank.qpos[i].tobytes() and nc == bank.initial_nc[i]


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
