"""The one optimisation loop the three pre-trainings share: AdamW, warm-up + cosine learning rate,
batches drawn from ``(seed, step)`` (so a resumed run draws the same batches), a resumable state
saved every ``save_every`` steps, and a progress bar."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from .checkpoint import load_resume, save_resume


@dataclass
class LoopConfig:
    """Optimisation settings of one pre-training."""

    steps: int
    batch: int
    lr: float = 1e-3
    weight_decay: float = 0.1
    warmup: int = 10
    seed: int = 0
    save_every: int = 50
    #: torch threads; None = a start-up probe of 1 thread vs all cores (on a loaded 2-core machine
    #: one thread can be several times faster than two).
    threads: int | None = None


@dataclass
class LoopResult:
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    resumed_at: int = 0


#: Step key of the fixed held-out batch (no training step draws it).
EVAL_STEP = 10**9


def held_out_loss(batch_loss: Callable, model: nn.Module, train_idx: np.ndarray, val_idx: np.ndarray,
                  cfg: LoopConfig) -> float:
    """``batch_loss(idx, flip=None)`` on the fixed batch of the held-out scenes (eval mode, no grad)."""
    pool = val_idx if len(val_idx) >= 16 else train_idx
    with torch.no_grad():
        model.eval()
        return float(batch_loss(batch_indices(pool, cfg, EVAL_STEP), None))


def flipped_batch_loss(batch_loss: Callable, pool: np.ndarray, cfg: LoopConfig, stream: int,
                       weights: np.ndarray | None = None) -> Callable[[int], Tensor]:
    """The training loss of ``step``: its batch from ``pool`` (drawn in proportion to ``weights``
    ``(len(pool),)`` when given), half the frames flipped left-right."""
    def step_loss(step: int) -> Tensor:
        idx = batch_indices(pool, cfg, step, weights)
        return batch_loss(idx, np.random.default_rng([cfg.seed, step, stream]).random(len(idx)) < 0.5)

    return step_loss


def lr_at(step: int, cfg: LoopConfig) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine to 10 % of ``lr``."""
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t)))


def batch_indices(pool: np.ndarray, cfg: LoopConfig, step: int, weights: np.ndarray | None = None) -> np.ndarray:
    """The ``batch`` corpus frame indices of ``step`` (deterministic from seed and step), distinct,
    drawn uniformly or in proportion to ``weights`` ``(len(pool),)``."""
    rng = np.random.default_rng([cfg.seed, step])
    p = None if weights is None else weights / weights.sum()
    return pool[rng.choice(len(pool), size=min(cfg.batch, len(pool)), replace=False, p=p)]


def choose_threads(model: nn.Module, loss_fn: Callable[[int], Tensor], cfg: LoopConfig) -> tuple[int, dict]:
    """``cfg.threads``, else the faster of 1 thread and all cores on one timed forward+backward each."""
    import os

    if cfg.threads:
        return cfg.threads, {}
    counts = sorted({1, os.cpu_count() or 1})
    times = {}
    for n in counts:
        torch.set_num_threads(n)
        t0 = time.perf_counter()
        loss_fn(0).backward()
        times[n] = time.perf_counter() - t0
        model.zero_grad(set_to_none=True)
    return min(times, key=times.get), {f"{n} threads": f"{t:.2f} s/step" for n, t in times.items()}


def run(path: Path, model: nn.Module, cfg: LoopConfig, loss_fn: Callable[[int], Tensor], desc: str,
        progress: bool = True) -> LoopResult:
    """Minimise ``loss_fn(step)`` for ``cfg.steps`` steps; resumes from ``<path>.resume`` if present."""
    from ..progress import step_bar

    params = [p for p in model.parameters() if p.requires_grad]
    decay = [p for p in params if p.ndim >= 2]
    no_decay = [p for p in params if p.ndim < 2]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr)
    res = LoopResult()
    state = load_resume(path)
    if state is not None and state.get("steps") == cfg.steps:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        res.losses = list(state["losses"])
        res.resumed_at = len(res.losses)
    model.train()
    threads, probe = choose_threads(model, loss_fn, cfg) if res.resumed_at < cfg.steps else (1, {})
    torch.set_num_threads(threads)
    if progress and probe:
        print(f"{desc}: {threads} torch thread(s) (probe: {probe})")
    t0 = time.perf_counter()
    bar = step_bar(cfg.steps, res.resumed_at, desc) if progress else None
    for step in range(res.resumed_at, cfg.steps):
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg)
        loss = loss_fn(step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        res.losses.append(float(loss.detach()))
        if bar is not None:
            bar.update()
            bar.set_postfix(loss=f"{res.losses[-1]:.3f}")
        if (step + 1) % cfg.save_every == 0 and step + 1 < cfg.steps:
            save_resume(path, {"model": model.state_dict(), "optimizer": opt.state_dict(), "losses": res.losses,
                               "steps": cfg.steps})
    res.seconds = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    model.eval()
    return res


def clear_resume(path: Path) -> None:
    """Remove the training state once the weights file is written."""
    Path(str(path) + ".resume").unlink(missing_ok=True)
