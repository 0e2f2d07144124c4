"""Metric names of a run's final evaluation, and the statistic over seeds of every table and parent.

A run's final evaluation is logged as ``test_SR`` / ``test_SPL`` / ... when it was evaluated on a
test list (``test`` or ``zeroshot-test``) and as ``val_SR`` / ... when on the validation list (a
sweep trial), so ``SR`` never means two things. :func:`final_metric` reads a run's number back
(falling back to the bare key of runs logged before this rule). Over seeds a number is the mean
and the SAMPLE standard deviation (:func:`mean_std`, ddof = 1).
"""

from __future__ import annotations

import math

import numpy as np

from ..rl.config import RunConfig

METRICS = ("SR", "SPL", "DTS", "SR_L5", "SPL_L5")


def metric_prefix(cfg: RunConfig) -> str:
    """``"val_"`` for a run evaluated on the validation list, else ``"test_"``."""
    return "val_" if cfg.eval.episodes == "val" else "test_"


def final_metrics(cfg: RunConfig, metrics: dict[str, float]) -> dict[str, float]:
    """The evaluation's metrics under their logged names (``{"SR": .5} -> {"test_SR": .5}``)."""
    p = metric_prefix(cfg)
    return {p + k: v for k, v in metrics.items()}


def final_metric(run_metrics: dict[str, float], name: str, prefix: str = "test_") -> float | None:
    """``prefix + name`` of a run's logged metrics, else the bare ``name`` (older runs), else None."""
    for key in (prefix + name, name):
        if key in run_metrics:
            return float(run_metrics[key])
    return None


def mean_std(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Mean and sample std (ddof=1) of the per-seed values; std is NaN for fewer than 2 seeds."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan
