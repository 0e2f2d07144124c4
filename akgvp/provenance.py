"""The machine a run computes on: which CPU, ISA, torch / BLAS build and threads
(:func:`compute_env`), tagged on every run (:func:`environment_tags`). What a run *is* and
*reads*, its identity, is :mod:`akgvp.harness.identity`'s."""

from __future__ import annotations

import functools
import platform

from .machine import cpu_flags, cpu_model
from .rl.config import RunConfig

#: CPU features that change which kernels (and so which rounding) torch uses.
ISA_FLAGS = ("avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile", "amx_int8", "neon", "sve")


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
    from . import kernels  # torch: only where a run is tagged

    env["env.matmul"] = kernels.resolve(cfg.train.matmul, cfg.train.threads)  # the run's process probes the same way
    env["env.dtypes"] = (f"train {'bf16' if cfg.train.bf16 else 'fp32'}, eval {'bf16' if cfg.eval.bf16 else 'fp32'}, "
                         f"features fp16 store, {cfg.train.threads} thread(s) per run")
    return env
