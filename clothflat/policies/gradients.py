"""Gradient helpers shared by clothflat's policies."""

from __future__ import annotations

import contextlib

from torch import nn


@contextlib.contextmanager
def frozen(*modules: nn.Module):
    """Parameters of `modules` take no gradient inside the block (activations still carry it through them)."""
    params = [p for m in modules for p in m.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)
