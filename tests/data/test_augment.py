import numpy as np
import pytest
import torch

from clothflat.data.augment import add_noise, quantise, random_symmetry_batch, transform_action, transform_image
from clothflat.data.cache import build_cache
from clothflat.data.upsample import augment_dataset
from clothflat.env.camera import pixel_to_index, world_to_pixel

SYMMETRIES = [(k, f) for k in range(4) for f in (False, True)]


def _centre(index, size):
    return (index + 0.5) * 2 / size - 1


@pytest.mark.parametrize("k, flip", SYMMETRIES)
def test_transformed_pick_lands_on_the_same_cloth_point(env, k, flip):
    obs, info = env.reset(seed=11)
    size = obs["rgb"].shape[0]
    rgb = torch.from_numpy(obs["rgb"]).permute(2, 0, 1)
    mask = torch.from_numpy(obs["mask"])[None]
    rows, cols = np.nonzero(obs["mask"])
    picks = np.stack([_centre(cols, size), _centre(rows, size)], axis=1)
    action = torch.from_numpy(np.concatenate([picks, picks[::-1]], axis=1)).float()
    new_action = transform_action(action, k, flip).numpy()
    new_rgb = transform_image(rgb, k, flip).permute(1, 2, 0).numpy()
    new_mask = transform_image(mask, k, flip)[0].numpy()
    r2, c2 = pixel_to_index(new_action[:, :2], size).T
    assert new_mask[r2, c2].all()
    assert (new_rgb[r2, c2] == obs["rgb"][rows, cols]).all()
    # every cloth vertex, moved by the same symmetry, falls on the transformed mask
    px = world_to_pixel(info["vertices"][:, :2], env.config.view_half_extent)
    moved = transform_action(torch.from_numpy(np.concatenate([px, px], 1)), k, flip).numpy()[:, :2]
    vr, vc = pixel_to_index(moved[np.abs(moved).max(1) < 1], size).T
    assert new_mask[vr, vc].all()


def test_batch_symmetries_are_consistent_per_sample():
    gen = torch.Generator().manual_seed(0)
    images = {"rgb": torch.rand(16, 3, 3, 8, 8, generator=gen)}
    action = torch.rand(16, 3, 4, generator=gen) * 2 - 1
    out_images, out_action = random_symmetry_batch(images, action, torch.Generator().manual_seed(1))
    for b in range(16):
        matches = [(k, f) for k, f in SYMMETRIES
                   if torch.equal(transform_image(images["rgb"][b], k, f), out_images["rgb"][b])]
        assert len(matches) == 1
        assert torch.allclose(transform_action(action[b], *matches[0]), out_action[b])
    assert not torch.equal(out_images["rgb"], images["rgb"])


def test_noise_and_quantisation():
    x = torch.linspace(0, 1, 1000)
    q = quantise(x, bits=5)
    assert len(torch.unique(q)) == 32 and (q - x).abs().max() <= 1 / 64 + 1e-6
    noisy = add_noise(torch.zeros(10000), std=0.01, generator=torch.Generator().manual_seed(0))
    assert 0.009 < float(noisy.std()) < 0.011


def test_materialised_augmentation_keeps_actions_on_the_cloth(dataset, tmp_path):
    out = augment_dataset(dataset, tmp_path / "aug", copies=3, version="v0.2.0", seed=1)
    source, augmented = build_cache(dataset, progress=False), build_cache(out, progress=False)
    assert augmented.num_episodes == 3 * source.num_episodes
    assert np.array_equal(augmented.arrays["rgb"][: source.episode_length[0]],
                          source.arrays["rgb"][: source.episode_length[0]])  # the first copy is the original
    moved = ~np.asarray(augmented.arrays["mispick"]) & ~np.asarray(augmented.arrays["is_terminal"])
    masks = np.asarray(augmented.arrays["mask"]).astype(bool)
    size = masks.shape[1]
    padded = np.pad(masks, ((0, 0), (1, 1), (1, 1)))
    near = np.zeros_like(masks)  # the mask grown by one pixel: a transformed pick may round to a neighbour
    for dr in range(3):
        for dc in range(3):
            near |= padded[:, dr:dr + size, dc:dc + size]
    picks = pixel_to_index(np.asarray(augmented.arrays["action"])[:, :2], size)
    starts = np.r_[0, np.cumsum(augmented.episode_length)]
    original_on = []
    for e in range(source.num_episodes):  # an episode's copies follow it: the original, then two transforms
        frames = [np.flatnonzero(moved[starts[3 * e + k]:starts[3 * e + k + 1]]) + starts[3 * e + k] for k in range(3)]
        on = masks[frames[0], picks[frames[0], 0], picks[frames[0], 1]]
        original_on += list(on)
        for copy in frames[1:]:  # each copy keeps the original's on-cloth picks on the cloth, up to rounding
            assert (near[copy, picks[copy, 0], picks[copy, 1]] >= on).all()
    # a grasp reaches up to 2 cm, 1.3 pixels at task v3 where the cloth is 20 pixels across: some real picks
    # lie just off the mask (a quarter of this dataset's few on-cloth picks)
    assert np.mean(original_on) > 0.7
    stops = np.asarray(augmented.arrays["stop"])  # every copy keeps its episode's stop flags (next.stop)
    for e in range(source.num_episodes):
        first = stops[starts[3 * e]:starts[3 * e + 1]]
        assert all(np.array_equal(stops[starts[3 * e + k]:starts[3 * e + k + 1]], first) for k in (1, 2))
    assert np.array_equal(stops[:source.episode_length[0]], np.asarray(source.arrays["stop"])[:source.episode_length[0]])
    with pytest.raises(ValueError, match="copies"):
        augment_dataset(dataset, tmp_path / "x", copies=9, version="v0.3.0")
    for same_or_older in ("v0.1.0", "v0.0.9"):  # the source's version is 0.1.0
        with pytest.raises(ValueError, match=f"--version {same_or_older[1:]}: .*after its source's 0.1.0"):
            augment_dataset(dataset, tmp_path / "y", copies=2, version=same_or_older)
    assert not (tmp_path / "y").exists()
