"""Seeding in one place. Every random stream of the package comes from here."""

from __future__ import annotations

import hashlib
import random

import numpy as np


def _key(part: object) -> int:
    if isinstance(part, int):
        return part & 0xFFFFFFFF
    return int.from_bytes(hashlib.sha256(str(part).encode()).digest()[:4], "little")


def rng(seed: int, *keys: object) -> np.random.Generator:
    """An independent numpy generator for ``(seed, *keys)``, e.g. ``rng(0, "scene", "FloorPlan1")``.

    Streams with different keys are independent, and the same key always gives the same stream
    regardless of what else was drawn before (numpy ``SeedSequence`` spawn keys).
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(_key(k) for k in keys)))


def seed_everything(seed: int) -> None:
    """Seed python, numpy's legacy global state and torch (CPU and CUDA) with ``seed``."""
    random.seed(seed)
    np.random.seed(seed & 0xFFFFFFFF)
    import torch

    torch.manual_seed(seed)
