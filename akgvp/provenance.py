"""What a run is beyond its RunConfig: the data it reads and the machine it computes on.

:func:`data_identity` fingerprints the artifacts a run opens — the feature store (every scene's
manifest: scene digest, array sha256, compute mode fp32/bf16), the knowledge graphs (manifests
with each ``.npz``'s sha256, M, epsilon) and the episode lists (val and the evaluation split) —
so :func:`identify` can fold them into the run's digest: a rebuilt graph, re-encoded features
or a new episode list make a new run instead of reusing a stale FINISHED one.
:func:`compute_env` says which CPU, ISA, torch / BLAS build and threads computed it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import platform
from pathlib import Path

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


def data_identity(cfg: RunConfig) -> dict[str, str]:
    """``{name: value}`` of the data ``cfg`` reads (``"missing"`` where not built yet):
    ``features`` / ``graphs`` / ``episodes`` (sha256 over their manifests and files),
    ``features.compute`` (the scenes' compute modes), ``graph.zones`` and ``graph.epsilon``
    (from the graph manifest)."""
    from .envs.episodes import SPLIT_FILES
    from .rl.context import encoder_tag, run_paths

    paths = run_paths(cfg)
    try:
        tag = encoder_tag(cfg)
    except Exception:  # a weights file that does not exist: the run reports it itself
        tag = f"{cfg.encoder.name}@{cfg.encoder.weights}"
    store = paths.features(tag)
    feats = _folder_manifests(store, "*/manifest.json") | _folder_manifests(store, "manifest.json")
    compute = sorted({str(_json(store / k).get("compute", "?")) for k in feats if k != "manifest.json"})
    gdir = paths.graphs(tag) / ("zeroshot" if cfg.train.zero_shot else "")
    graphs = _folder_manifests(gdir, "*/manifest.json")
    cont = _json(gdir / "continuous" / "manifest.json")
    eps = {s: _file_sha(Path(paths.episodes) / SPLIT_FILES[s]) for s in sorted({"val", cfg.eval.episodes})}

    def h(d: dict) -> str:
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest() if d else "missing"

    return {"features": h(feats), "features.compute": ",".join(compute) or "missing", "graphs": h(graphs),
            "graph.zones": str(cont.get("zones", "missing")), "graph.epsilon": str(cont.get("epsilon", "missing")),
            "episodes": h(eps) if any(v != "missing" for v in eps.values()) else "missing"}


def identify(job):
    """``job`` (a :class:`~akgvp.spec.RunJob`) with its digest covering the data it reads:
    sha256 of the RunConfig digest and :func:`data_identity` (the run's MLflow identity and folder).
    Idempotent: computed from ``job.cfg``, not from ``job.digest``."""
    from .spec import digest

    data = data_identity(job.cfg)
    blob = json.dumps({"config": digest(job.cfg), "data": data}, sort_keys=True)
    return dataclasses.replace(job, digest=hashlib.sha256(blob.encode()).hexdigest())


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows: for run tags and
    every benchmark's header."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "Model")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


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

    flags = _cpu_flags()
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
