"""Atomic training checkpoints: model, optimiser, RNG states, counters, curves.

A checkpoint is one ``torch.save`` file written to a temporary sibling and renamed into place
(:func:`akgvp.io.atomic_torch_save`), so a killed run leaves either the previous checkpoint or
the new one, never half of one. Loading uses ``torch.load(weights_only=True)``: only tensors and
plain containers, no pickled code.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import torch

from ..errors import InputError
from ..io import atomic_torch_save, expect_path, file_sha256, torch_load

FORMAT = "akgvp-checkpoint"
VERSION = 1


def rng_states() -> dict:
    """Python, numpy (legacy global) and torch RNG states as weights-only-loadable values."""
    np_state = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"key": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "python": list(random.getstate()[1]),
    }


def set_rng_states(states: dict) -> None:
    """Restore what :func:`rng_states` saved."""
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state(("MT19937", n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    random.setstate((3, tuple(states["python"]), None))


def save_checkpoint(path: str | Path, *, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None,
                    counters: dict, extra: dict | None = None) -> Path:
    """Write a checkpoint atomically. ``counters`` holds ints (steps, chunk, updates, episodes)."""
    payload = {
        "format": FORMAT, "version": VERSION,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "rng": rng_states(),
        "counters": dict(counters),
        "extra": extra or {},
    }
    atomic_torch_save(path, payload)
    return Path(path)


def load_checkpoint(path: str | Path) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` (weights only)."""
    path = Path(path)
    data = torch_load(path, "checkpoint", "a checkpoint written by `akgvp train` (train first)")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(path, "format", FORMAT, data.get("format") if isinstance(data, dict) else type(data).__name__)
    return data


def load_model_state(model: torch.nn.Module, ckpt: dict, path: str | Path, navigator: str = "") -> None:
    """``model.load_state_dict(ckpt["model"])``; a checkpoint of another navigator (or of other
    shapes) is an :class:`InputError` naming the file and the first keys that do not fit."""
    try:
        model.load_state_dict(ckpt["model"])
    except (RuntimeError, KeyError, TypeError) as e:
        msg = str(e).splitlines()
        detail = "; ".join(line.strip() for line in msg[1:4]) or (msg[0] if msg else type(e).__name__)
        raise InputError(path, "model", f"a checkpoint of the navigator {navigator or type(model).__name__} with its shapes "
                         "(was it trained by another navigator or config?)", detail[:400]) from None


#: Suffix of the pointer that stands where a checkpoint was before only MLflow kept it.
POINTER_SUFFIX = ".mlflow.json"


sha256 = file_sha256  # the run folder's checkpoint pointers name it


def pointer_path(path: str | Path) -> Path:
    """``checkpoints/best.pt`` -> ``checkpoints/best.pt.mlflow.json``."""
    path = Path(path)
    return path.with_name(path.name + POINTER_SUFFIX)


def resolve_checkpoint(path: str | Path) -> Path:
    """``path`` itself when it is a file, else the MLflow artifact its pointer names (checked
    against the pointer's sha256); neither is an :class:`InputError` naming ``path``."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        expect_path(path, "checkpoint", "file", "a checkpoint file (best | last | the path of a .pt file)")
    ptr = pointer_path(path)
    if not ptr.is_file():
        raise InputError(path, "checkpoint", f"a checkpoint file or its MLflow pointer {ptr.name} (train first)", "missing")
    try:
        p = json.loads(ptr.read_text())
        got = _artifact_file(p["tracking_uri"], p["run_id"], p["artifact_path"])
    except (ValueError, KeyError, OSError) as e:
        raise InputError(ptr, "checkpoint", "a pointer to a checkpoint in a reachable MLflow artifact store", f"{type(e).__name__}: {e}") from None
    except Exception as e:  # MlflowException: unknown run, unreachable server
        raise InputError(ptr, "run_id", "an MLflow run that holds the checkpoint (is the tracking URI right?)", str(e).splitlines()[0][:300]) from None
    if sha256(got) != p.get("sha256"):
        raise InputError(got, "sha256", p.get("sha256"), "a different file (the MLflow artifact changed)")
    return got


def _artifact_file(tracking_uri: str, run_id: str, artifact_path: str) -> Path:
    """The artifact's own file in a local (``file:``) artifact store; else a download into a
    fresh temporary folder."""
    import tempfile
    from urllib.parse import unquote, urlparse

    import mlflow
    from mlflow.tracking import MlflowClient

    root = urlparse(MlflowClient(tracking_uri).get_run(run_id).info.artifact_uri)
    if root.scheme in ("", "file"):
        local = Path(unquote(root.path)) / artifact_path
        if local.is_file():
            return local
    dst = tempfile.mkdtemp(prefix="akgvp-checkpoint-")
    return Path(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path=artifact_path, tracking_uri=tracking_uri, dst_path=dst))
