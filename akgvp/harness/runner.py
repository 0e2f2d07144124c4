"""Run the experiment matrix: variants x seeds, in a local process pool or on a Ray cluster.

Everything goes through :func:`run_one` (train, evaluate, log to one MLflow run). The parent
decides for each run, before any work starts, whether it is skipped (its digest FINISHED), resumed
(an unfinished MLflow run with its digest exists: same run id, ``train(..., resume=True)`` in the
same run folder) or new — so a rerun after ``kill -9`` duplicates and loses nothing. Workers die
with the parent (Linux ``PR_SET_PDEATHSIG``), so a killed runner leaves no orphan logging on.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import multiprocessing as mp
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..io import atomic_write_json
from ..rl.config import RunConfig
from ..spec import RunJob
from .conventions import final_metrics, link_and_summarize
from .recordings import evaluate_recorded
from .tracking import RunTracker, Tracking


@dataclass(frozen=True)
class Backend:
    """The train and evaluate functions a run calls (the real ones unless a test passes others).

    ``train(cfg, run_dir, log=, resume=) -> TrainResult``; ``evaluate(checkpoint, cfg, out_dir, record=)
    -> EvalResult`` (``record``: episode indices whose traces to keep, :mod:`.recordings`).
    """

    train: Callable
    evaluate: Callable

    @staticmethod
    def default() -> Backend:
        from ..rl.evaluate import evaluate
        from ..rl.train import train

        return Backend(train=train, evaluate=evaluate)


def _write_progress(run_dir: Path, steps: int) -> None:
    atomic_write_json(run_dir / "progress.json", {"steps": int(steps), "time": time.time()})


def run_one(cfg: RunConfig, run_dir: str | Path, tracking: RunTracker, backend: Backend | None = None) -> dict[str, float]:
    """Train (resuming from ``run_dir``'s checkpoint if any), evaluate the best-on-val checkpoint,
    log curves, SR/SPL/DTS and artifacts to ``tracking``. Returns the evaluation metrics."""
    backend = backend or Backend.default()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)

    def log(metrics: dict[str, float], step: int) -> None:
        tracking.log_metrics(metrics, step)
        _write_progress(run_dir, step)

    result = backend.train(cfg, run_dir, log=log, resume=True)
    _write_progress(run_dir, result.steps)
    ev = evaluate_recorded(backend.evaluate, result.best_checkpoint, cfg, run_dir / "eval")
    metrics = {k: float(v) for k, v in ev.metrics.items() if isinstance(v, int | float)}
    tracking.log_metrics({**final_metrics(cfg, metrics), "train_steps": result.steps}, result.steps)
    tracking.log_artifact(result.best_checkpoint, "checkpoint")
    if ev.csv is not None:
        tracking.log_artifact(ev.csv, "eval")
    for rrd in sorted((run_dir / "eval").glob("**/*.rrd")):
        tracking.log_artifact(rrd, "rerun")
    return metrics


@dataclass(frozen=True)
class WorkItem:
    """What a worker needs to run one job (picklable)."""

    job: RunJob
    run_id: str
    run_dir: Path
    uri: str
    backend: Backend | None = None
    threads: int = 1


class RunBusy(RuntimeError):
    """Another live process holds this run's folder lock (it is being run right now)."""


def _lock(run_dir: Path):
    """An exclusive ``flock`` on ``run_dir/.lock``, released when the process dies (even by kill -9)."""
    import fcntl

    run_dir.mkdir(parents=True, exist_ok=True)
    f = open(run_dir / ".lock", "a")  # noqa: SIM115  (held for the run's lifetime)
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise RunBusy(f"{run_dir} is being run by another live process") from None
    return f


def execute(item: WorkItem) -> dict[str, float]:
    """Worker entry: lock the run folder, mark the MLflow run RUNNING, :func:`run_one`, then
    FINISHED (FAILED on error; a run busy in another process is left alone)."""
    import torch

    torch.set_num_threads(max(1, item.threads))
    lock = _lock(item.run_dir)
    tracker = RunTracker(item.uri, item.run_id)
    try:
        tracker.start(item.job)
        metrics = run_one(item.job.cfg, item.run_dir, tracker, item.backend)
    except BaseException:
        tracker.finish("FAILED")
        raise
    finally:
        lock.close()
    tracker.finish("FINISHED")
    drop_resume_checkpoint(item.run_dir)
    return metrics


def drop_resume_checkpoint(run_dir: Path) -> None:
    """Delete ``checkpoints/last.pt`` (weights + optimiser state, ~4x ``best.pt``) of a run that
    FINISHED: its digest is skipped from now on, so it is never resumed; ``best.pt`` (weights only,
    also in MLflow) stays for ``akgvp viz``. Called only after the run is marked FINISHED."""
    last = Path(run_dir) / "checkpoints" / "last.pt"
    if last.is_file() and (Path(run_dir) / "checkpoints" / "best.pt").is_file():
        last.unlink()


def die_with_parent() -> None:
    """SIGKILL this process when its parent dies (Linux ``PR_SET_PDEATHSIG``). The pool's
    initializer, so kill -9 of the runner cannot leave a worker writing into a run that the next
    invocation resumes; ``akgvp run --die-with-parent`` applies it to the runner too (dvc.yaml)."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


@dataclass
class Outcome:
    """How one job of the matrix ended in this invocation."""

    job: RunJob
    run_id: str
    action: str
    status: str = "pending"
    metrics: dict[str, float] = field(default_factory=dict)
    error: str = ""

    def summary(self) -> dict:
        j = self.job
        return {"family": j.family, "variant": j.variant, "seed": j.seed, "digest": j.digest,
                "run_id": self.run_id, "action": self.action, "status": self.status,
                "metrics": self.metrics, "error": self.error}


def plan(jobs: list[RunJob], tracking: Tracking) -> list[Outcome]:
    """Claim every job in MLflow (skip / resume / new) before any work starts."""
    out = []
    for job in jobs:
        action, run_id = tracking.claim(job)
        out.append(Outcome(job, run_id, action, status="skipped" if action == "skip" else "pending"))
    return out


class _Board:
    """Rich progress: runs done / running / failed / skipped, and steps/s summed over runs."""

    def __init__(self, outcomes: list[Outcome], runs_root: Path, show: bool):
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        from ..progress import interactive

        self.outcomes, self.runs_root = outcomes, runs_root
        self.plain = _PlainBoard(outcomes, runs_root) if show and not interactive() else None
        self.progress = Progress(TextColumn("[bold]runs"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[status]}"), TimeElapsedColumn(), disable=not show or self.plain is not None)
        self.task = self.progress.add_task("runs", total=len(outcomes), status="")
        self._last: tuple[float, int] | None = None

    def _steps(self) -> int:
        total = 0
        for o in self.outcomes:
            f = o.job.run_dir(self.runs_root) / "progress.json"
            if o.action != "skip" and f.is_file():
                with contextlib.suppress(ValueError, KeyError, OSError):
                    total += int(json.loads(f.read_text())["steps"])
        return total

    def update(self, running: int) -> None:
        count = {s: sum(o.status == s for o in self.outcomes) for s in ("finished", "failed", "skipped")}
        now, steps = time.time(), self._steps()
        rate = 0.0
        if self._last is not None and now > self._last[0]:
            rate = max(0.0, (steps - self._last[1]) / (now - self._last[0]))
        self._last = (now, steps)
        status = (f"done {count['finished']}  running {running}  failed {count['failed']}  "
                  f"skipped {count['skipped']}  {rate:,.0f} steps/s")
        self.progress.update(self.task, completed=count["finished"] + count["failed"] + count["skipped"], status=status)
        if self.plain is not None:
            self.plain.update(count, running, steps)


class _PlainBoard:
    """The board as plain log lines when stderr is not a terminal (:mod:`akgvp.progress`):
    runs done / running / failed / skipped, env steps summed over the runs, steps/s and ETA."""

    def __init__(self, outcomes: list[Outcome], runs_root: Path):
        from ..progress import every_s

        self.outcomes, self.every, self.t0, self.last = outcomes, every_s(), time.monotonic(), -float("inf")
        self.total = sum(o.job.cfg.train.total_steps for o in outcomes if o.action != "skip")
        self.first_steps: int | None = None

    def update(self, count: dict[str, int], running: int, steps: int) -> None:
        import sys

        from ..progress import eta

        now = time.monotonic()
        self.first_steps = steps if self.first_steps is None else self.first_steps
        ended = sum(count.values()) == len(self.outcomes)
        if not ended and now - self.last < self.every:
            return
        self.last = now
        rate = (steps - self.first_steps) / (now - self.t0) if now > self.t0 else 0.0
        total = max(self.total, steps)  # a chunk may overshoot a run's budget
        print(f"[runs] {sum(count.values())}/{len(self.outcomes)} ended: {count['finished']} finished, "
              f"{running} running, {count['failed']} failed, {count['skipped']} skipped  "
              f"{steps:,}/{total:,} steps  {rate:,.0f} steps/s  ETA {eta(total - steps, rate)}",
              file=sys.stderr, flush=True)


def _settle(o: Outcome, fut) -> None:
    try:
        o.metrics, o.status = fut.result(), "finished"
    except Exception as e:  # a failed run is reported and resumed by the next invocation
        o.status, o.error = "failed", f"{type(e).__name__}: {e}"


def _run_local(todo: list[Outcome], items: list[WorkItem], board: _Board, n: int, tracking: Tracking) -> None:
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=die_with_parent) as pool:
        futs = {pool.submit(execute, it): o for it, o in zip(items, todo, strict=True)}
        pending = set(futs)
        while pending:
            done, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            for f in done:
                _settle(futs[f], f)
                if isinstance(f.exception(), cf.process.BrokenProcessPool):
                    tracking.tracker(futs[f].run_id).finish("KILLED")
            board.update(sum(f.running() for f in pending))


def _run_ray(todo: list[Outcome], items: list[WorkItem], board: _Board, address: str | None) -> None:
    import ray

    ray.init(address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(execute)
    refs = {remote.remote(it): o for it, o in zip(items, todo, strict=True)}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
        for r in done:
            _settle(refs[r], _RayFuture(r))
        board.update(len(pending))


class _RayFuture:
    def __init__(self, ref):
        self.ref = ref

    def result(self):
        import ray

        return ray.get(self.ref)


def _run_inline(todo: list[Outcome], items: list[WorkItem], board: _Board) -> None:
    for it, o in zip(items, todo, strict=True):
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(execute(it))
        except Exception as e:
            fut.set_exception(e)
        _settle(o, fut)
        board.update(0)


def run_jobs(jobs: list[RunJob], *, runs_root: str | Path = "runs", tracking_uri: str | None = None,
             parallel: int = 1, executor: str = "local", address: str | None = None,
             backend: Backend | None = None, show_progress: bool = True) -> list[Outcome]:
    """Run every job not yet FINISHED in MLflow; ``executor`` is ``local`` (process pool of
    ``parallel`` workers), ``ray`` (cluster at ``address``; None = a local Ray) or ``inline``."""
    import os

    runs_root = Path(runs_root).resolve()
    tracking = Tracking(tracking_uri)
    outcomes = plan(jobs, tracking)
    todo = [o for o in outcomes if o.action != "skip"]
    threads = max(1, (os.cpu_count() or 1) // max(1, parallel))
    items = [WorkItem(o.job, o.run_id, o.job.run_dir(runs_root), tracking.uri, backend, threads) for o in todo]
    board = _Board(outcomes, runs_root, show_progress)
    with board.progress:
        board.update(0)
        if not todo:
            pass
        elif executor == "ray":
            _run_ray(todo, items, board, address)
        elif executor == "inline":
            _run_inline(todo, items, board)
        else:
            _run_local(todo, items, board, max(1, parallel), tracking)
        board.update(0)
    link_and_summarize(tracking, outcomes)
    return outcomes


def write_summary(path: str | Path, outcomes: list[Outcome]) -> None:
    """Atomic JSON of how every run ended (the DVC output of a family's stage)."""
    atomic_write_json(path, {"runs": [o.summary() for o in outcomes]})
