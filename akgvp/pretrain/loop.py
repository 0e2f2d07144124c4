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
    #: torch threads; None = every core of the machine. Never a timing at start-up: the count
    #: changes the float sums of the convolutions' backward, so a count chosen by the load of the
    #: moment would make the weights depend on it (a resumed run keeps the count it started with).
    threads: int | None = None


@dataclass
class LoopResult:
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    resumed_at: int = 0
    #: torch threads it trained with (:func:`training_threads`)
    threads: int = 1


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


def training_threads(cfg: LoopConfig, state: dict | None = None) -> int:
    """``cfg.threads``, else the count the resumed ``state`` was trained with, else every core."""
    import os

    return cfg.threads or (state or {}).get("threads") or os.cpu_count() or 1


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
    res.threads = training_threads(cfg, state if res.resumed_at else None)
    torch.set_num_threads(res.threads)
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
                               "steps": cfg.steps, "threads": res.threads})
    res.seconds = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    model.eval()
    return res


def clear_resume(path: Path) -> None:
    """Remove the training state once the weights file is written."""
    Path(str(path) + ".resume").unlink(missing_ok=True)
