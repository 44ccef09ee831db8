"""The shipped model: `pretrained:` names, its card, and its stop rule on flat and crumpled cloth."""

import json
import re

import numpy as np
import pytest

from clothflat.cli import main
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.coverage import mask_nc_scale
from clothflat.env.states import mask_readings
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.planet_clothpick.configuration_planet_clothpick import acting_settings
from clothflat.policies.pretrained import RENAMED, RETIRED, SHIPPED_DIR, resolve_pretrained, shipped_models


@pytest.mark.parametrize("name, head, task", [("cpu-small", "nc", "v3"), ("cpu-paper", "reward", "v3")])
def test_pretrained_names_resolve_to_loadable_folders(name, head, task):
    assert name in shipped_models()
    folder = resolve_pretrained(f"pretrained:{name}")
    assert folder == SHIPPED_DIR / name and (folder / "model.safetensors").is_file()
    assert sum(p.stat().st_size for p in folder.iterdir()) < 25 * 2**20
    policy = PlaNetClothPickPolicy.from_pretrained(folder)
    config = policy.config
    assert (config.head, config.outputs, config.trained_task) == (head, "mask", task)
    assert (config.stop_gain is not None) == (head == "nc")  # the paper's configuration has no stop rule
    card = (folder / "README.md").read_text()
    assert card.startswith(f"# pretrained:{name}\n")
    for fact in ("dataset sha256", "training command", "seed", "commit", "## Results: eval bank", "## Results: held-out bank"):
        assert fact in card, fact


def test_unknown_pretrained_name_is_refused_with_the_list(capsys):
    with pytest.raises(ValueError, match="shipped: .*cpu-small"):
        resolve_pretrained("pretrained:nope")
    assert main(["eval", "--policy", "pretrained:nope", "--out", "unused"]) == 2
    assert "no shipped model named 'nope'" in capsys.readouterr().err


def test_a_renamed_pretrained_name_is_refused_with_its_new_name():
    with pytest.raises(ValueError, match=r"'cpu-small-60min' \(now pretrained:cpu-small-v1, since clothflat 0.7.0; "
                                         r"dropped in clothflat 1.0.0\)"):
        resolve_pretrained("pretrained:cpu-small-60min")
    assert RENAMED["cpu-small-60min"][0] in RETIRED


def test_a_dropped_pretrained_name_is_refused_saying_where_it_went():
    with pytest.raises(ValueError, match=r"'cpu-small-rgb' \(dropped in clothflat 0.7.0; .*git log --diff-filter=D"):
        resolve_pretrained("pretrained:cpu-small-rgb")
    assert not set(RETIRED) & set(shipped_models())


@pytest.mark.parametrize("name, physics", [("cpu-small", "v3"), ("cpu-paper", "v3")])
def test_each_card_names_the_physics_of_its_data(name, physics):
    card = (SHIPPED_DIR / name / "README.md").read_text()
    assert f"| physics of the data | {physics} (" in card


def _first_step_stops(policy, env, bank, indices) -> list[bool]:
    stops = []
    for i in indices:
        obs, _ = env.reset(options={"state": bank[int(i)]})
        policy.reset()
        policy.select_action(observation_to_lerobot(obs))
        stops.append(policy.stopped)
    return stops


@pytest.mark.parametrize("name, physics", [("cpu-small", "v3")])
def test_shipped_model_leaves_flat_cloth_alone_and_works_nearly_flat_and_crumpled_cloth(name, physics):
    """On the task and bank each model was trained and measured on."""
    policy = PlaNetClothPickPolicy.from_pretrained(resolve_pretrained(f"pretrained:{name}")).eval()
    bank, env = load_states("eval", physics), ClothFlattenEnv(ClothConfig.for_physics(physics))
    flat = np.flatnonzero((bank.tier == 0) & (bank.initial_nc >= 0.97))
    nearly_flat = np.flatnonzero((bank.tier == 0) & (bank.initial_nc >= 0.92) & (bank.initial_nc < 0.945))
    crumpled = np.flatnonzero(bank.tier == 4)[:4]
    assert len(flat) >= 2 and len(nearly_flat) == 4  # in v2's eval bank, which v3 plays
    # stop_nc 0.95 (since the 8,280-update model's second shipping): cloth at NC >= 0.97 is left alone and cloth
    # at 0.92-0.945 is worked on (stopping at 0.9, every state in [0.92, 0.99) was left alone)
    assert policy.config.stop_nc == 0.95
    assert all(_first_step_stops(policy, env, bank, flat))
    assert not any(_first_step_stops(policy, env, bank, nearly_flat))
    assert not any(_first_step_stops(policy, env, bank, crumpled))
    env.close()


def test_card_config_is_valid_json_with_the_acting_settings():
    config = json.loads((SHIPPED_DIR / "cpu-small" / "config.json").read_text())
    assert config["type"] == "planet_clothpick" and 0 <= config["stop_nc"] <= 1


def _card_acting_settings(name: str) -> dict:
    row = next(line for line in (SHIPPED_DIR / name / "README.md").read_text().splitlines()
               if line.startswith("| acting settings |"))
    return {key: json.loads(value) for key, value in re.findall(r'(\w+)=("[^"]*"|[^,\s]+)', row.split("|")[2])}


def _world_models() -> list[str]:
    return [name for name in shipped_models()
            if json.loads((SHIPPED_DIR / name / "config.json").read_text())["type"] == "planet_clothpick"]


@pytest.mark.parametrize("name", _world_models())
def test_each_card_states_the_acting_settings_its_config_acts_with(name):
    # a field the card leaves out (added after it was written) must be at its default: off
    acting = acting_settings(PlaNetClothPickConfig.from_pretrained(resolve_pretrained(f"pretrained:{name}")))
    card = _card_acting_settings(name)
    assert len(card) >= 19 and set(card) <= set(acting)
    default = acting_settings(PlaNetClothPickConfig())
    assert acting == {key: card.get(key, default[key]) for key in acting}


def test_the_shipped_model_plans_with_the_view_screen_and_its_card_says_how_to_undo_it():
    acting = acting_settings(PlaNetClothPickConfig.from_pretrained(resolve_pretrained("pretrained:cpu-small")))
    assert (acting["views"], acting["view_screen"], acting["population"]) == (8, 50, 250)
    assert "`--planner view_screen=0 population=500 stop_nc=0.9` acts as the presets do" in (SHIPPED_DIR / "cpu-small" / "README.md").read_text()


@pytest.mark.parametrize("name, physics", [("cpu-small", "v3")])
def test_shipped_mask_scale_is_what_the_env_shows_near_flat(name, physics):
    # the stop rule's mask NC (pixels / stop_mask_scale) must match the camera of the model's task: re-measure
    # the scale on 40 near-flat dev states (experiments/mask_nc_scale.py measures all 900); the framing sets it
    # (1,340 mask pixels at the close framing of tasks v1 and v2, 433 at v3's)
    config = json.loads((SHIPPED_DIR / name / "config.json").read_text())
    bank, env = load_states("dev", physics), ClothFlattenEnv(ClothConfig.for_physics(physics))
    try:
        pixels, nc = mask_readings(env, bank, np.flatnonzero(bank.initial_nc >= 0.9)[:40])
    finally:
        env.close()
    assert mask_nc_scale(pixels, nc, 0.9) == pytest.approx(config["stop_mask_scale"], rel=0.01)


def test_the_shipped_transporter_loads_by_name_and_picks_on_the_cloth(env):
    import torch

    from clothflat.eval.runner import make_actor
    from clothflat.planning import on_mask
    from clothflat.policies import TransporterPolicy

    folder = resolve_pretrained("pretrained:cpu-transporter")
    policy = TransporterPolicy.from_pretrained(folder)
    assert (policy.config.trained_task, policy.config.width, policy.config.mask_pick) == ("v3", 8, True)
    assert sum(p.stat().st_size for p in folder.iterdir()) < 2**20  # it must fit the device carry's headroom
    card = (folder / "README.md").read_text()
    assert card.startswith("# pretrained:cpu-transporter\n") and "Transporter-style" in card
    for fact in ("dataset sha256", "training command", "seed", "commit"):
        assert fact in card, fact
    assert _card_acting_settings("cpu-transporter") == {"mask_pick": True, "stop_nc": policy.config.stop_nc,
                                                        "stop_mask_scale": policy.config.stop_mask_scale}
    obs, info = env.reset(options={"state": load_states("eval", "v3")[60]})
    action = np.asarray(make_actor("pretrained:cpu-transporter", 0)(obs, info))
    assert action.shape == (4,) and np.all(np.abs(action) <= 1)
    assert on_mask(torch.from_numpy(action[None, :2]).float(), torch.from_numpy(obs["mask"]))[0]
