"""Shared fixtures: one environment per module (building the model and GL context costs ~0.5 s)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from clothflat.env import ClothFlattenEnv  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = ClothFlattenEnv()
    yield e
    e.close()
