"""Stock LeRobot baselines (TD-MPC, ACT behaviour cloning) through `clothflat train` and `clothflat eval`:
the one-camera view, episode selection, falling losses, reloaded actors and refused presets."""

import json
import re

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from clothflat.cli import main
from clothflat.data.view import write_view
from clothflat.eval.runner import StockActor, make_actor
from clothflat.training.stock import LOG, selected_episodes, stock_type, train_stock

TINY = {
    "tdmpc": {"latent_dim": 16, "mlp_dim": 32, "image_encoder_hidden_dim": 8, "state_encoder_hidden_dim": 16,
              "horizon": 2, "n_gaussian_samples": 32, "n_pi_samples": 4, "cem_iterations": 2, "n_elites": 8, "n_action_repeats": 1},
    "act": {"chunk_size": 1, "n_action_steps": 1, "pretrained_backbone_weights": None, "dim_model": 32,
            "n_heads": 2, "dim_feedforward": 64, "n_encoder_layers": 1, "use_vae": False, "optimizer_lr": 1e-3},
}


def test_view_keeps_one_camera_and_the_state(dataset, tmp_path):
    view = write_view(dataset, tmp_path / "view")
    ds, src = LeRobotDataset("clothflat/view", root=view), LeRobotDataset("clothflat/unit", root=dataset)
    assert sorted(k for k in ds.meta.features if k.startswith("observation")) == ["observation.image",
                                                                                 "observation.state"]
    for i in (0, 5, len(src) - 1):
        a, b = ds[i], src[i]
        assert torch.equal(a["observation.image"], b["observation.images.rgb"])
        assert torch.allclose(a["observation.state"], torch.stack([b["observation.nc"], b["frame_index"] / 20.0]))
        assert torch.equal(a["action"], b["action"])
    with pytest.raises(FileExistsError, match="exists"):
        write_view(dataset, view)
    with pytest.raises(ValueError, match="image='ir'"):
        write_view(dataset, tmp_path / "v2", image="ir")


def _preset(tmp_path, kind: str, **clothflat) -> str:
    path = tmp_path / f"{kind}.json"
    path.write_text(json.dumps({"batch_size": 4, "num_workers": 0, "log_freq": 5, "save_freq": 30, "seed": 0,
                                "wandb": {"enable": False},
                                "policy": {"type": kind, "device": "cpu", "push_to_hub": False, **TINY[kind]},
                                "clothflat": {"view": "rgb", **clothflat}}))
    return str(path)


@pytest.mark.parametrize("kind, policies", [("tdmpc", None), ("act", ["corner-pull"])])
def test_stock_baseline_trains_and_acts(dataset, tmp_path, env, kind, policies):
    options = {"policies": policies} if policies else {}
    argv = [f"--config_path={_preset(tmp_path, kind, **options)}", f"--dataset.root={dataset}", "--steps=30",
            f"--output_dir={tmp_path / kind}"]
    assert stock_type(argv) == kind
    out = train_stock(argv)
    losses = [float(v) for v in re.findall(r" loss:([0-9.]+)", (out / LOG).read_text())]
    assert len(losses) == 6 and losses[-1] < losses[0], losses
    saved = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text())
    assert saved["dataset"]["episodes"] == selected_episodes(dataset, policies)
    obs, info = env.reset(seed=2)
    actions = []
    for _ in range(2):  # two loads of the checkpoint, each reset to the same seed, act the same
        actor = make_actor(str(out / "checkpoints" / "last"), 0)
        assert isinstance(actor, StockActor)
        actor.reset()
        actions.append([actor(obs, info) for _ in range(2)])
    assert np.array_equal(np.array(actions[0]), np.array(actions[1]))
    assert np.all(np.abs(actions[0]) <= 1) and np.isfinite(actions[0]).all()
    with pytest.raises(ValueError, match="planner options"):
        make_actor(str(out / "checkpoints" / "last"), 0, population=10)
    if kind == "tdmpc":  # ClothMaskPick inside TD-MPC's CEM: the pick lands on the cloth
        masked = make_actor(str(out / "checkpoints" / "last"), 0, mask_pick=True)
        masked.reset()
        for step in range(3):
            action = masked(obs, info)
            col, row = (int((action[i] + 1) * 32) for i in (0, 1))
            assert obs["mask"][min(row, 63), min(col, 63)], (step, action)
            obs, _, _, _, info = env.step(action)
    else:
        with pytest.raises(ValueError, match="does not plan"):
            make_actor(str(out / "checkpoints" / "last"), 0, mask_pick=True)


def test_bad_presets_are_refused_by_name(dataset, tmp_path, capsys):
    with pytest.raises(ValueError, match="'fold-everything'"):
        train_stock([f"--config_path={_preset(tmp_path, 'act', policies=['fold-everything'])}",
                     f"--dataset.root={dataset}", f"--output_dir={tmp_path / 'x'}"])
    with pytest.raises(ValueError, match="'camera'"):
        train_stock([f"--config_path={_preset(tmp_path, 'tdmpc', camera='left')}", f"--dataset.root={dataset}",
                     f"--output_dir={tmp_path / 'y'}"])
    taken = tmp_path / "taken"
    taken.write_text("keep me")
    views_before = sorted((dataset / ".cache").glob("view-*"))
    for preset in ("policies/tdmpc-cpu.json", "policies/cpu-tiny.json"):  # stock lerobot-train, then clothflat's
        assert main(["train", f"--config_path={preset}", f"--dataset.root={dataset}", f"--output_dir={taken}"]) == 2
        assert f"--output_dir {taken}: a file is there; give a folder" in capsys.readouterr().err
    assert taken.read_text() == "keep me" and sorted((dataset / ".cache").glob("view-*")) == views_before


@pytest.mark.parametrize("preset", ["tdmpc-cpu", "tdmpc", "bc-act-cpu", "bc-act"])
def test_shipped_stock_presets_are_valid_configs(preset):
    from pathlib import Path

    from lerobot.configs.policies import PreTrainedConfig

    path = Path(__file__).resolve().parents[2] / "policies" / f"{preset}.json"
    data = json.loads(path.read_text())
    kind = stock_type([f"--config_path={path}"])
    fields = {k: v for k, v in data["policy"].items() if k != "type"}
    config = PreTrainedConfig.get_choice_class(kind)(**fields)  # the policy's own checks run here
    assert config.type == kind and set(data["clothflat"]) <= {"view", "policies"}
    if kind == "act":
        assert config.pretrained_backbone_weights is None  # nothing may be downloaded
    if kind == "tdmpc":
        assert config.n_action_repeats == 1


def test_writers_racing_for_one_view_both_get_it(dataset, tmp_path):
    import threading
    from concurrent.futures import ThreadPoolExecutor

    out = tmp_path / "raced"
    start = threading.Barrier(2)  # both writers start together: a loaded machine once let one finish first,
    # and a writer that starts after the view exists is refused by design (ensure_view takes the view then)

    def racer(_):
        start.wait()
        return write_view(dataset, out)

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(racer, range(2)))
    assert results == [out, out] and not list(tmp_path.glob("raced.partial*"))
    single = write_view(dataset, tmp_path / "single")
    for file in sorted(p.relative_to(single) for p in single.rglob("*") if p.is_file()):
        assert (out / file).read_bytes() == (single / file).read_bytes(), file

