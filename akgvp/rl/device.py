"""Where a run's model and rollouts live: ``device: auto | cpu | cuda[:N]``.

The vectorized environment and the observation builder always run on the CPU (numpy table
lookups); the navigator, its recurrent state, the A3C loss and the optimiser live on the device.
Every tensor crossing that boundary goes through :func:`to_device` / ``.cpu()`` even when the
device is the CPU, so the tests exercise the same code path a GPU run takes.
"""

from __future__ import annotations

import dataclasses
import re

import torch

from ..errors import InputError
from ..policy.base import Obs

DEVICE_PATTERN = r"^(auto|cpu|cuda(:\d+)?)$"


def resolve_device(spec: str, field: str = "train.device") -> torch.device:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; ``cuda[:N]`` must exist."""
    if not re.match(DEVICE_PATTERN, spec):
        raise InputError(None, field, "auto | cpu | cuda[:N]", spec)
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(spec)
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if (dev.index or 0) >= n:
            raise InputError(None, field, f"a CUDA device torch can see ({n} visible)", spec)
    return dev


def to_device(obs: Obs, device: torch.device) -> Obs:
    """``obs`` with every tensor on ``device`` (non-blocking copies from the CPU builder)."""
    return Obs(**{f.name: (None if (v := getattr(obs, f.name)) is None else v.to(device, non_blocking=True))
                  for f in dataclasses.fields(obs)})


def model_device(model: torch.nn.Module) -> torch.device:
    """The device of ``model``'s parameters (cpu for a model without any)."""
    return next(model.parameters(), torch.zeros(())).device


def autocast(device: torch.device, bf16: bool):
    """bf16 autocast on ``device`` when asked (the navigator's forward/backward), else nothing."""
    import contextlib

    return torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
