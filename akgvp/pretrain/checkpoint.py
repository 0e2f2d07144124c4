"""Weights files of the in-world pre-trainings and their resumable training state.

A weights file ``<name>.pt`` is ``{"state_dict": ..., "akgvp_pretrain": meta}`` (what open_clip's
and torchvision's loaders read through ``--weights FILE``), with a sidecar ``<name>.pt.stamp.json``
``{"sha256": <file>, "stamp": "inworld:<corpus>:s<steps>:<sha12>", ...meta}`` that
:func:`akgvp.encoders.base.resolve_weights` reads, so every store, graph, table and MLflow tag
says "pretrained in-world (corpus, steps, sha)". The training state ``<name>.pt.resume`` (model,
optimiser, step, RNG) lets a killed pre-training continue where it stopped.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..io import atomic_torch_save, atomic_write_json, torch_load

STAMP_SUFFIX = ".stamp.json"
RESUME_SUFFIX = ".resume"


def save_weights(path: str | Path, state_dict: dict, meta: dict, extra: dict | None = None) -> str:
    """Write the weights file (``extra``: more tensors beside, e.g. a training head) and its stamp
    sidecar; returns the stamp."""
    from ..encoders.base import file_sha256

    path = Path(path)
    atomic_torch_save(path, {**(extra or {}), "state_dict": {k: v.detach().cpu() for k, v in state_dict.items()}, "akgvp_pretrain": meta})
    sha = file_sha256(path)
    stamp = f"inworld:{meta['corpus']}:s{meta['steps']}:{sha[:12]}"
    atomic_write_json(Path(str(path) + STAMP_SUFFIX), {**meta, "sha256": sha, "stamp": stamp})
    return stamp


def load_weights(path: str | Path) -> tuple[dict, dict]:
    """``(state_dict, meta)`` of a weights file; a missing or unreadable file is an InputError."""
    what = "a torch weights file written by `akgvp pretrain` (run `akgvp pretrain ...`)"
    obj = torch_load(path, "weights", what)
    if not isinstance(obj, dict) or not isinstance(obj.get("state_dict"), dict):
        raise InputError(path, "state_dict", what, type(obj).__name__ if not isinstance(obj, dict) else sorted(obj)[:5])
    return obj["state_dict"], dict(obj.get("akgvp_pretrain") or {})


def save_resume(path: str | Path, state: dict) -> None:
    atomic_torch_save(Path(str(path) + RESUME_SUFFIX), state)


def load_resume(path: str | Path) -> dict | None:
    """The training state saved beside ``path``, or None; a corrupt one is an InputError."""
    file = Path(str(path) + RESUME_SUFFIX)
    if not file.is_file():
        return None
    return torch_load(file, "resume state", "a training state written by `akgvp pretrain` (delete it to restart)")


def describe_stamp(stamp: str) -> str:
    """``inworld:demo-64px:s300:3f2a..`` -> ``pretrained in-world (corpus demo-64px, 300 steps, sha 3f2a..)``."""
    parts = stamp.split(":")
    if len(parts) == 4 and parts[0] == "inworld":
        return f"pretrained in-world (corpus {parts[1]}, {parts[2][1:]} steps, sha {parts[3]})"
    return stamp
