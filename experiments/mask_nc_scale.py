"""How well does the observed cloth mask tell the NC? Measures the `stop_mask_scale` of the stop rule.

Restores every state of a bank (by default the dev split of the packaged bank: none of the eval states),
counts the pixels of its 64 x 64 cloth mask and prints, per band of true NC, how many pixels one unit of
NC is worth and how far the mask's NC estimate (pixels / scale) lands from the true NC. The scale is fitted
on the states at NC >= --min-nc, where the stop rule reads it.

    python experiments/mask_nc_scale.py                          # dev split of the packaged bank
    python experiments/mask_nc_scale.py --states outputs/levers/heldout-s2026.npz:dev
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from clothflat.env import ClothFlattenEnv, load_states  # noqa: E402
from clothflat.env.coverage import mask_nc_scale  # noqa: E402
from clothflat.env.states import mask_readings  # noqa: E402
from clothflat.table import print_table  # noqa: E402

BANDS = ((0.0, 0.5), (0.5, 0.8), (0.8, 0.9), (0.9, 0.95), (0.95, 1.01))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", default="dev", help="bank: eval, dev, all, or PATH[:eval|:dev]")
    parser.add_argument("--min-nc", type=float, default=0.9, help="fit the scale on states at this NC or more")
    args = parser.parse_args()
    bank = load_states(args.states)
    env = ClothFlattenEnv()
    pixels, nc = mask_readings(env, bank, range(len(bank)), progress=True)
    env.close()
    scale = mask_nc_scale(pixels, nc, args.min_nc)
    rows = []
    for lo, hi in BANDS:
        band = (nc >= lo) & (nc < hi)
        if band.any():
            ratio, error = pixels[band] / nc[band], pixels[band] / scale - nc[band]
            rows.append((f"[{lo:.2f}, {min(hi, 1):.2f}{']' if hi > 1 else ')'}", int(band.sum()), f"{ratio.mean():.0f}",
                         f"{ratio.min():.0f} - {ratio.max():.0f}", f"{error.mean():+.3f}",
                         f"{np.abs(error).max():.3f}"))
    print(f"bank {args.states}: {len(bank)} states; scale (median pixels / NC at NC >= {args.min_nc}): {scale:.0f}")
    print_table(["true NC", "states", "pixels / NC", "range", "mask NC - NC (mean)", "|error| max"], rows)


if __name__ == "__main__":
    main()
