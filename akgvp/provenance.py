"""What a run is beyond its RunConfig: the data it reads and the machine it computes on.

The run identity is one rule (docs/harness.md, "Run identity"): the resolved config
(:meth:`akgvp.rl.config.RunConfig.identity`, hashed by :func:`akgvp.spec.digest`) plus the
content of every file the run reads, listed once by :func:`run_inputs`: the feature store
(every scene's manifest: scene digest, array sha256, compute mode fp32/bf16), the knowledge
graphs it opens (manifests with each ``.npz``'s sha256, M, epsilon), every episode list it uses
(the list that selects checkpoints, ``val`` or ``val-seen`` for zero-shot, and the evaluation
list) and the learned detector's weights file. :func:`data_identity` fingerprints them and
:func:`identify` folds them into the run's digest: a rebuilt graph, re-encoded features, a new
episode list or another detector make a new run instead of reusing a stale FINISHED one.
:func:`compute_env` says which CPU, ISA, torch / BLAS build and threads computed it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import platform
from pathlib import Path

from .machine import cpu_flags, cpu_model
from .rl.config import RunConfig

#: CPU features that change which kernels (and so which rounding) torch uses.
ISA_FLAGS = ("avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile", "amx_int8", "neon", "sve")


def _file_sha(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return "missing"


def _folder_manifests(folder: Path, pattern: str) -> dict[str, str]:
    return {str(p.relative_to(folder)): _file_sha(p) for p in sorted(folder.glob(pattern))} if folder.is_dir() else {}


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def run_inputs(cfg: RunConfig) -> dict[str, Path]:
    """Every file or folder ``cfg``'s run reads, by role: ``features`` (the store), ``graphs``
    (the folder its navigator opens: ``+det-learned`` with the learned detector, ``zeroshot/``
    for zero-shot), ``episodes.<split>`` for each list it uses (the validation list that selects
    checkpoints and the evaluation list) and ``detector`` (the learned detector's weights file)."""
    from .envs.episodes import SPLIT_FILES
    from .rl.context import encoder_tag, graph_tag, run_paths, validation_split

    paths = run_paths(cfg)
    try:
        tag, gtag = encoder_tag(cfg), graph_tag(cfg)
    except Exception:  # a weights file that does not exist: the run reports it itself
        tag = gtag = f"{cfg.encoder.name}@{cfg.encoder.weights}"
    graphs = paths.graphs(gtag)
    out = {"features": paths.features(tag), "graphs": graphs / "zeroshot" if cfg.train.zero_shot else graphs}
    for split in sorted({validation_split(cfg), cfg.eval.episodes}):
        out[f"episodes.{split}"] = Path(paths.episodes) / SPLIT_FILES[split]
    if cfg.detector == "learned":
        from .pretrain.detector import default_detector_weights

        out["detector"] = Path(cfg.detector_weights) if cfg.detector_weights else default_detector_weights(paths.base)
    return out


def data_identity(cfg: RunConfig) -> dict[str, str]:
    """``{name: value}`` of the data ``cfg`` reads (:func:`run_inputs`; ``"missing"`` where not
    built yet): ``features`` / ``graphs`` (sha256 over their manifests, which hold their arrays'
    sha256), ``episodes`` (over every list's bytes), ``detector`` (the weights file's sha256),
    ``features.compute`` (the scenes' compute modes), ``graph.zones`` and ``graph.epsilon`` (from
    the graph manifest)."""
    inputs = run_inputs(cfg)
    store, gdir = inputs["features"], inputs["graphs"]
    feats = _folder_manifests(store, "*/manifest.json") | _folder_manifests(store, "manifest.json")
    compute = sorted({str(_json(store / k).get("compute", "?")) for k in feats if k != "manifest.json"})
    cont = _json(gdir / "continuous" / "manifest.json")
    eps = {k.removeprefix("episodes."): _file_sha(v) for k, v in inputs.items() if k.startswith("episodes.")}

    def h(d: dict) -> str:
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest() if d else "missing"

    out = {"features": h(feats), "features.compute": ",".join(compute) or "missing", "graphs": h(_folder_manifests(gdir, "*/manifest.json")),
           "graph.zones": str(cont.get("zones", "missing")), "graph.epsilon": str(cont.get("epsilon", "missing")),
           "episodes": h(eps) if any(v != "missing" for v in eps.values()) else "missing"}
    if "detector" in inputs:
        out["detector"] = _file_sha(inputs["detector"])
    return out


def identify(job):
    """``job`` (a :class:`~akgvp.spec.RunJob`) with its digest covering the data it reads:
    sha256 of the RunConfig digest and :func:`data_identity` (the run's MLflow identity and folder).
    Idempotent: computed from ``job.cfg``, not from ``job.digest``."""
    from .spec import digest

    data = data_identity(job.cfg)
    blob = json.dumps({"config": digest(job.cfg), "data": data}, sort_keys=True)
    return dataclasses.replace(job, digest=hashlib.sha256(blob.encode()).hexdigest())


def _blas() -> str:
    import torch

    cfg = torch.__config__.show()
    for name in ("MKL", "OpenBLAS", "BLIS", "Accelerate"):
        if f"BLAS_INFO={name.lower()}" in cfg.replace(" ", "").lower() or f"USE_{name.upper()}=ON" in cfg:
            return name
    for line in cfg.splitlines():
        if "BLAS_INFO" in line:
            return line.split("BLAS_INFO=")[1].split(",")[0]
    return "unknown"


@functools.cache
def compute_env() -> dict[str, str]:
    """The machine computing a run: CPU model, the ISA flags of :data:`ISA_FLAGS` it has, torch
    and its BLAS / oneDNN, numpy, intra-op threads."""
    import numpy as np
    import torch

    flags = cpu_flags()
    return {"cpu": cpu_model(), "isa": ",".join(f for f in ISA_FLAGS if f in flags) or "none",
            "torch": torch.__version__, "blas": _blas(), "mkldnn": str(torch.backends.mkldnn.is_available()),
            "numpy": np.__version__, "threads": str(torch.get_num_threads()), "python": platform.python_version()}


def environment_tags(cfg: RunConfig) -> dict[str, str]:
    """MLflow tags (without the ``akgvp.`` prefix) of the compute environment and the dtypes used."""
    env = {f"env.{k}": v for k, v in compute_env().items()}
    env["env.dtypes"] = (f"train {'bf16' if cfg.train.bf16 else 'fp32'}, eval {'bf16' if cfg.eval.bf16 else 'fp32'}, "
                         f"features fp16 store, {cfg.train.threads} thread(s) per run")
    return env


#: What ``--deterministic`` pins in every run, so a rerun gives the same numbers: fp32 navigator compute, one intra-op thread.
DETERMINISTIC = {"train": {"bf16": False, "threads": 1}, "eval": {"bf16": False}}


def make_deterministic(job):
    """``job`` under the ``deterministic`` setting: :data:`DETERMINISTIC` applied to its RunConfig
    (digest recomputed), and its feature store required to be fp32-computed (``akgvp features
    build --deterministic``); a bf16 store is an :class:`~akgvp.errors.InputError` naming it."""
    from .errors import InputError
    from .rl.context import encoder_tag, run_paths
    from .spec import deep_merge, digest

    cfg = RunConfig.model_validate(deep_merge(job.cfg.model_dump(mode="json"), DETERMINISTIC))
    compute = data_identity(cfg)["features.compute"]
    if compute not in ("fp32", "missing") and not compute.startswith("precomputed"):
        store = run_paths(cfg).features(encoder_tag(cfg))
        raise InputError(store, "compute", "features computed in fp32 under --deterministic "
                         "(rebuild them with `akgvp features build --deterministic`)", compute)
    return dataclasses.replace(job, cfg=cfg, digest=digest(cfg))
