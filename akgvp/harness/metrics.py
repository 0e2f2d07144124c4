"""Metric names of a run's final evaluation, and the statistic over seeds of every table and parent.

A run's final evaluation is logged as ``test_SR`` / ``test_SPL`` / ... when it was evaluated on a
test list (``test`` or ``zeroshot-test``) and as ``val_SR_best`` / ... when on a validation list (a
sweep trial: the best-on-val checkpoint's number), so ``SR`` never means two things and never
lands on the training curve's own ``val_SR`` at the same step. :func:`final_metric` reads a run's number back
(falling back to the bare key of runs logged before this rule). Over seeds a number is the mean
and the SAMPLE standard deviation (:func:`mean_std`, ddof = 1).
"""

from __future__ import annotations

import math

import numpy as np

from ..rl.config import RunConfig

METRICS = ("SR", "SPL", "DTS", "SR_L5", "SPL_L5")


#: The suffix of a validation-list run's final metrics (``val_SR_best``).
BEST = "_best"


def metric_prefix(cfg: RunConfig) -> str:
    """``"val_"`` for a run evaluated on a validation list (``val``, or ``val-seen`` of a zero-shot
    sweep), else ``"test_"``."""
    return "val_" if cfg.eval.episodes.startswith("val") else "test_"


def final_name(prefix: str, name: str) -> str:
    """The logged name of final metric ``name``: ``test_SR``, or ``val_SR_best`` on a validation list."""
    return prefix + name + (BEST if prefix == "val_" else "")


def final_metrics(cfg: RunConfig, metrics: dict[str, float]) -> dict[str, float]:
    """The evaluation's metrics under their logged names (``{"SR": .5} -> {"test_SR": .5}``)."""
    p = metric_prefix(cfg)
    return {final_name(p, k): v for k, v in metrics.items()}


def final_metric(run_metrics: dict[str, float], name: str, prefix: str = "test_") -> float | None:
    """Final metric ``name`` of a run's logged metrics (:func:`final_name`), else ``prefix + name``
    or the bare ``name`` (runs logged before these rules), else None."""
    for key in (final_name(prefix, name), prefix + name, name):
        if key in run_metrics:
            return float(run_metrics[key])
    return None


def mean_std(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Mean and sample std (ddof=1) of the per-seed values; std is NaN for fewer than 2 seeds."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan
