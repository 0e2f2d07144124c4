"""``train()``: A3C training of one run with validation, best-on-val selection and resume.

Layout of a run folder: ``config.json`` (the RunConfig), ``checkpoints/last.pt`` (every chunk),
``checkpoints/best.pt`` (best validation SR, ties broken by SPL; never chosen on test; a
zero-shot run validates on ``val-seen``, seen targets only; weights and counters only — the
optimiser state lives in ``last.pt``, the local resume checkpoint),
``curves.json`` (one point per chunk: train reward/SR, and val SR/SPL where validated).

Work proceeds in chunks of ``train.checkpoint_every`` env steps (see :mod:`akgvp.rl.a3c`). After
each chunk the trainer validates if a multiple of ``train.val_every`` was crossed (and at the
end), then writes ``last.pt``. Inside a chunk (the paper profile's is 500k steps) the step count
reaches the progress bar and ``train(..., progress=)`` after every update. ``resume=True`` continues from ``last.pt``: with one worker the
resumed run ends with exactly the checkpoint an uninterrupted run ends with. With several
asynchronous workers the interleaving of their updates is decided by the OS scheduler, so two
runs (resumed or not) are statistically alike but not bit-identical.
"""

from __future__ import annotations

import contextlib
import math
import queue
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .. import kernels
from ..errors import InputError
from ..io import atomic_write_json
from ..kernels import torch_threads
from ..progress import step_bar
from ..seeding import seed_everything
from .a3c import Learner, SharedAdam, worker_main
from .checkpoint import load_checkpoint, load_model_state, save_checkpoint, set_rng_states
from .config import RunConfig
from .context import open_episodes, open_training, validation_split
from .device import resolve_device
from .evaluate import metrics_of, run_episodes

LAST = Path("checkpoints") / "last.pt"
BEST = Path("checkpoints") / "best.pt"
Log = Callable[[dict[str, float], int], None]
#: ``progress(steps)``: the run's env steps so far, called inside chunks (after each update).
OnSteps = Callable[[int], None]


@dataclass
class TrainResult:
    """Where the checkpoints are, how many env steps were taken, and the curves."""

    best_checkpoint: Path
    last_checkpoint: Path
    steps: int
    curves: list[dict] = field(default_factory=list)


@dataclass
class _Progress:
    steps: int = 0
    chunk: int = 0
    updates: int = 0
    episodes: int = 0
    best_sr: float = -math.inf
    best_spl: float = -math.inf
    curves: list[dict] = field(default_factory=list)

    def counters(self) -> dict:
        return {"steps": self.steps, "chunk": self.chunk, "updates": self.updates, "episodes": self.episodes}


class _Pool:
    """Worker processes (spawn) serving chunk commands; the shared model is quiescent between chunks."""

    def __init__(self, cfg: RunConfig, shared, optimizer):
        mp = torch.multiprocessing.get_context("spawn")
        self.counter = mp.Value("q", 0)
        self.commands = [mp.Queue() for _ in range(cfg.train.workers)]
        self.results = mp.Queue()
        self.procs = [mp.Process(target=worker_main, args=(w, cfg.model_dump_json(), shared, optimizer, self.counter, q, self.results), daemon=True)
                      for w, q in enumerate(self.commands)]
        for p in self.procs:
            p.start()

    def run(self, chunk: int, start: int, target: int, on_steps: OnSteps) -> dict:
        with self.counter.get_lock():
            self.counter.value = start
        for q in self.commands:
            q.put((chunk, start, target))
        merged: dict = {}
        for _ in self.procs:
            while True:  # the shared step counter reaches on_steps while the workers run
                try:
                    status, worker, stats = self.results.get(timeout=1.0)
                    break
                except queue.Empty:
                    on_steps(int(self.counter.value))
            if status != "ok":
                raise RuntimeError(f"A3C worker {worker} failed: {stats}")
            for k, v in stats.items():
                merged[k] = max(merged.get(k, 0), v) if k in ("seconds", "steps") else merged.get(k, 0) + v
        merged["steps"] = int(self.counter.value)
        return merged

    def close(self) -> None:
        for q in self.commands:
            q.put(None)
        for p in self.procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()


class _Counter:
    """The step counter :meth:`~akgvp.rl.a3c.Learner.run_chunk` takes (``get_lock()``,
    ``value``), for the in-process learner: the same count as its local one, reported to
    ``on_steps`` after each update."""

    def __init__(self, start: int, on_steps: OnSteps):
        self._value, self._on_steps = int(start), on_steps

    def get_lock(self):
        return contextlib.nullcontext()

    @property
    def value(self) -> int:
        return self._value

    @value.setter
    def value(self, steps: int) -> None:
        self._value = int(steps)
        self._on_steps(self._value)


def _check_resume_config(run_dir: Path, cfg: RunConfig) -> None:
    path = run_dir / "config.json"
    if not path.is_file():
        return
    old, new = RunConfig.model_validate_json(path.read_text()).identity(), cfg.identity()
    if old != new:  # the run identity's rule: the device or the data root may change, the run may not
        diff = sorted(k for k in new if new[k] != old.get(k))
        raise InputError(path, ",".join(diff), "the configuration of the run being resumed (use a new --run-dir)", "a different config")


def _restore(path: Path, shared, optimizer) -> _Progress:
    ckpt = load_checkpoint(path)
    load_model_state(shared, ckpt, path)
    optimizer.load_state_dict(ckpt["optimizer"])
    set_rng_states(ckpt["rng"])
    extra = ckpt["extra"]
    return _Progress(**ckpt["counters"], best_sr=extra["best_sr"], best_spl=extra["best_spl"], curves=list(extra["curves"]))


def _curve_point(prog: _Progress, stats: dict) -> dict:
    n = max(stats["episodes"], 1)
    return {"steps": float(prog.steps), "train_reward": stats["reward"] / n, "train_SR": stats["successes"] / n,
            "train_length": stats["length"] / n, "loss": stats["loss"] / max(stats["updates"], 1),
            "steps_per_s": stats["chunk_steps"] / max(stats["seconds"], 1e-9)}


def _validate(model, cfg: RunConfig, val) -> dict[str, float]:
    episodes, world, builder = val
    ec = cfg.eval.model_copy(update={"episodes": validation_split(cfg)})
    rows, _ = run_episodes(model, world, builder, episodes, ec, seed=cfg.seed, bf16=cfg.eval.bf16)
    return metrics_of(rows)


def _save(run_dir: Path, name: Path, shared, optimizer, prog: _Progress) -> Path:
    extra = {"best_sr": prog.best_sr, "best_spl": prog.best_spl, "curves": prog.curves}
    return save_checkpoint(run_dir / name, model=shared, optimizer=optimizer, counters=prog.counters(), extra=extra)


def train(cfg: RunConfig, run_dir: Path, log: Log | None = None, resume: bool = True,
          progress: OnSteps | None = None) -> TrainResult:
    """Train ``cfg`` into ``run_dir`` (see the module docstring); ``log(metrics, steps)`` per chunk,
    ``progress(steps)`` inside chunks."""
    with torch_threads(cfg.train.threads), kernels.using(cfg.train.matmul):
        return _train(cfg, Path(run_dir), log, resume, progress)


def _train(cfg: RunConfig, run_dir: Path, log: Log | None, resume: bool, progress: OnSteps | None) -> TrainResult:
    if resume:
        _check_resume_config(run_dir, cfg)
    atomic_write_json(run_dir / "config.json", cfg.model_dump(mode="json"))
    seed_everything(cfg.seed)
    ctx = open_training(cfg)
    shared = ctx.make_navigator()
    if cfg.train.workers == 1:  # in-process: model and optimiser on the device; else the workers' copies are
        shared.to(resolve_device(cfg.train.device))
    shared.train()
    optimizer = SharedAdam(shared.parameters(), lr=cfg.train.lr)
    prog = _restore(run_dir / LAST, shared, optimizer) if resume and (run_dir / LAST).is_file() else _Progress()
    val = open_episodes(cfg, validation_split(cfg))
    tc = cfg.train
    pool = None
    if tc.workers > 1:
        shared.share_memory()
        optimizer.share_memory()
        pool = _Pool(cfg, shared, optimizer)
    else:
        learner = Learner(cfg, ctx.world, ctx.builder, shared, shared, optimizer, 0)
    bar = step_bar(tc.total_steps, prog.steps, f"train {cfg.navigator.name} seed {cfg.seed}")
    shown = [prog.steps]

    def on_steps(steps: int) -> None:
        steps = min(steps, tc.total_steps)
        if steps > shown[0]:
            bar.update(steps - shown[0])
            shown[0] = steps
            if progress is not None:
                progress(steps)

    try:
        while prog.steps < tc.total_steps:
            start = prog.steps
            target = min((start // tc.checkpoint_every + 1) * tc.checkpoint_every, tc.total_steps)
            stats = (pool.run(prog.chunk, start, target, on_steps) if pool
                     else learner.run_chunk(prog.chunk, start, target, _Counter(start, on_steps)))
            stats["chunk_steps"] = stats["steps"] - start
            prog.steps, prog.chunk = stats["steps"], prog.chunk + 1
            prog.updates += stats["updates"]
            prog.episodes += stats["episodes"]
            point = _curve_point(prog, stats)
            if prog.steps // tc.val_every > start // tc.val_every or prog.steps >= tc.total_steps:
                m = _validate(shared, cfg, val)
                point.update({"val_SR": m["SR"], "val_SPL": m["SPL"], "val_DTS": m["DTS"]})
                if (m["SR"], m["SPL"]) > (prog.best_sr, prog.best_spl):
                    prog.best_sr, prog.best_spl = m["SR"], m["SPL"]
                    prog.curves.append(point)
                    _save(run_dir, BEST, shared, None, prog)  # weights only: resume reads last.pt
                    prog.curves.pop()
            prog.curves.append(point)
            _save(run_dir, LAST, shared, optimizer, prog)
            atomic_write_json(run_dir / "curves.json", prog.curves)
            bar.set_postfix(reward=f"{point['train_reward']:.2f}", sr=f"{point['train_SR']:.2f}")
            on_steps(prog.steps)
            if log is not None:
                log(point, prog.steps)
    finally:
        bar.close()
        if pool is not None:
            pool.close()
    best = run_dir / BEST if (run_dir / BEST).is_file() else run_dir / LAST
    return TrainResult(best, run_dir / LAST, prog.steps, prog.curves)
