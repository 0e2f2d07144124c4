"""The encoder registry: one factory, encoders named by string in specs."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .base import INWORLD, RANDOM_INIT, SCALES, Encoder, format_tag, resolve_weights
from .clip import ClipRN50Encoder
from .imagenet import ImageNetRN50Encoder

__all__ = ["ENCODERS", "INWORLD", "RANDOM_INIT", "Encoder", "create_encoder", "encoder_names", "encoder_tag"]

ENCODERS: dict[str, type[Encoder]] = {c.name: c for c in (ClipRN50Encoder, ImageNetRN50Encoder)}



def encoder_names() -> list[str]:
    return sorted(ENCODERS)


def create_encoder(name: str, weights: str, scale: str = "full", pretrained_dir: str | Path | None = None) -> Encoder:
    """The encoder ``name`` with ``weights`` (a tag, a local file, ``"random-init"``, or
    ``"inworld"``: the file ``akgvp pretrain`` wrote under ``pretrained_dir``).

    ``scale`` is "full" (RN50, the paper) or "tiny" (a narrow net of the same classes, tests).
    """
    if name not in ENCODERS:
        raise InputError(None, "encoder", f"one of {encoder_names()}", name)
    if scale not in SCALES:
        raise InputError(None, "encoder scale", f"one of {list(SCALES)}", scale)
    return ENCODERS[name](weights, scale, None if pretrained_dir is None else Path(pretrained_dir))


def encoder_tag(name: str, weights: str, scale: str) -> str:
    """The folder tag that ``create_encoder(name, weights, scale).tag`` would have, without
    building the model (a file becomes ``file-<sha12>``; ``inworld`` stays ``inworld``)."""
    if name not in ENCODERS:
        raise InputError(None, "encoder", f"one of {encoder_names()}", name)
    if weights == INWORLD:
        return format_tag(name, scale, INWORLD)
    return format_tag(name, scale, resolve_weights(weights, ENCODERS[name].tags, "see `akgvp features build --help`").folder)
