"""Run the experiment matrix: variants x seeds, in local worker processes or on a Ray cluster.

Everything goes through :func:`run_one` (train, evaluate, log to one MLflow run). Right before a
run starts, the runner claims its digest (:mod:`akgvp.harness.leases`, atomic across processes)
and decides whether it is skipped (its digest FINISHED), reused (FINISHED in another family),
resumed (an unfinished MLflow run with its digest exists: same run id, ``train(..., resume=True)``
in the same run folder) or new — so a rerun after ``kill -9`` duplicates and loses nothing, and
two runners on one store run each digest once. Workers die with the parent (Linux
``PR_SET_PDEATHSIG``), so a killed runner leaves no orphan logging on; a run's error comes back
to the runner intact (:mod:`akgvp.harness.executors`), and a worker that dies ends only its run.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import disk_full, interrupt_on_sigterm, is_disk_full
from ..io import atomic_write_json, expect_path
from ..rl.config import RunConfig
from ..spec import RunJob
from .metrics import final_metrics
from .parents import link_and_summarize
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

    last = [0.0]

    def progress(steps: int) -> None:  # inside a chunk, at most every 2 s: the runner's board reads it
        if time.monotonic() - last[0] >= 2.0:
            last[0] = time.monotonic()
            _write_progress(run_dir, steps)

    kw = {"progress": progress} if "progress" in inspect.signature(backend.train).parameters else {}
    result = backend.train(cfg, run_dir, log=log, resume=True, **kw)
    _write_progress(run_dir, result.steps)
    ev = evaluate_recorded(backend.evaluate, result.best_checkpoint, cfg, run_dir / "eval")
    metrics = {k: float(v) for k, v in ev.metrics.items() if isinstance(v, int | float)}
    tracking.log_metrics({**final_metrics(cfg, metrics), "train_steps": result.steps}, result.steps)
    tracking.log_artifact(result.best_checkpoint, "checkpoint")
    if ev.csv is not None:
        tracking.log_artifact(ev.csv, "eval")
    for extra in getattr(ev, "artifacts", []):  # e.g. the TDE-scale histogram of CI navigators
        tracking.log_artifact(extra, "eval")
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


#: What a run imports (torch, the learner, evaluation, Rerun recording, MLflow): a local worker
#: imports them as it starts, before its first run arrives.
WORKER_MODULES = ("torch", "akgvp.rl.train", "akgvp.rl.evaluate", "akgvp.viz.runs", "akgvp.harness.artifacts",
                  "mlflow.tracking")


def execute(item: WorkItem) -> dict[str, float]:
    """Worker entry: lock the run folder, mark the MLflow run RUNNING, :func:`run_one`, then
    FINISHED (FAILED on error; a run busy in another process is left alone)."""
    import torch

    from .artifacts import drop_local_copies  # torch: imported in the workers, not the runner

    torch.set_num_threads(max(1, item.threads))
    lock = _lock(item.run_dir)
    tracker = RunTracker(item.uri, item.run_id)
    try:
        tracker.start(item.job)
        metrics = run_one(item.job.cfg, item.run_dir, tracker, item.backend)
    except KeyboardInterrupt as e:  # Ctrl-C to the inline executor (in the runner's process): KILLED, resumable
        _end(tracker, "KILLED", f"interrupted ({str(e) or 'SIGINT'}): rerun the same command to resume")
        raise
    except BaseException as e:
        if is_disk_full(e):  # an errno without a file name: say which run's folder it was writing
            e = disk_full(getattr(e, "filename", None) or item.run_dir)
        _end(tracker, "FAILED", f"{type(e).__name__}: {e}")
        raise e from None
    finally:
        lock.close()
    tracker.finish("FINISHED")
    drop_local_copies(item.run_dir, tracker.client, item.run_id, item.uri)
    return metrics


def _end(tracker: RunTracker, status: str, reason: str) -> None:
    """End the run ``status`` with ``akgvp.error = reason`` (the run's own error is what must
    reach the user, so a tracking failure here is not raised over it)."""
    with contextlib.suppress(Exception):
        tracker.client.set_tag(tracker.run_id, "akgvp.error", reason[:5000])
    with contextlib.suppress(Exception):
        tracker.finish(status)


@dataclass
class Outcome:
    """How one job of the matrix ended in this invocation."""

    job: RunJob
    run_id: str
    action: str
    status: str = "pending"
    metrics: dict[str, float] = field(default_factory=dict)
    error: str = ""
    note: str = ""

    def summary(self) -> dict:
        j = self.job
        return {"family": j.family, "variant": j.variant, "seed": j.seed, "digest": j.digest,
                "run_id": self.run_id, "action": self.action, "status": self.status,
                "metrics": self.metrics, "error": self.error, "note": self.note}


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


def _settle(o: Outcome, done, tracking: Tracking) -> None:
    """Record how a started run came back; a worker that died without a word ends its run KILLED
    (a worker's own FAILED, with its message, is kept)."""
    from .executors import WorkerDied
    from .leases import end_unfinished

    if done.error is None:
        o.metrics, o.status = done.result, "finished"
        return
    e = done.error
    o.status, o.error = "failed", f"{type(e).__name__}: {e}"
    if isinstance(e, WorkerDied):
        end_unfinished(tracking, o.run_id, "KILLED", o.error)


def _dispatch(outcomes: list[Outcome], make_item: Callable[[Outcome], WorkItem], executor, tracking: Tracking,
              claims, board: _Board, poll_s: float = 0.3) -> None:
    """Claim each job when a worker is free (so runners sharing a store share the matrix), start
    it, settle what comes back; a job claimed by another live runner is retried until that runner
    finishes it (then skipped) or dies (then resumed here)."""
    from .leases import claim

    waiting = [o for o in outcomes if o.action == "pending"]
    running: dict[int, Outcome] = {}
    while waiting or running:
        busy = []
        for o in waiting:
            if executor.free() <= 0:
                busy.append(o)
                continue
            action, run_id, note = claim(claims, tracking, o.job)
            if action == "busy":
                o.note = note
                busy.append(o)
                continue
            o.action, o.run_id, o.note = action, run_id, note
            if action in ("skip", "reuse"):
                o.status = "skipped"
                continue
            o.status = "running"
            running[id(o)] = o
            executor.start(id(o), make_item(o))
        waiting = busy
        for d in executor.poll():
            o = running.pop(d.key)
            _settle(o, d, tracking)
            claims.release(o.job.digest)
        claims.heartbeat()
        board.update(executor.running())
        if waiting or running:
            executor.wait(poll_s)  # back as soon as a run reports


def local_workers(parallel: int):
    """The ``local`` executor, its ``parallel`` workers already starting: their interpreters import
    :data:`WORKER_MODULES` while the caller reads its specs and opens MLflow, so the first run
    does not wait for them (``akgvp run`` makes it before anything else)."""
    from .executors import make_executor

    return make_executor("local", execute, parallel, None, warm=WORKER_MODULES, prestart=parallel)


def run_jobs(jobs: list[RunJob], *, runs_root: str | Path = "runs", tracking_uri: str | None = None,
             parallel: int = 1, executor="local", address: str | None = None,
             backend: Backend | None = None, show_progress: bool = True) -> list[Outcome]:
    """Run every job not yet FINISHED in MLflow; ``executor`` is ``local`` (one process per run,
    ``parallel`` at once), ``ray`` (the cluster at ``address``) or ``inline``. Ctrl-C or SIGTERM
    ends the runs in progress KILLED (resumed by the next invocation) and writes the parents:
    the runner ends its workers (they ignore SIGINT, so Ctrl-C to the process group is handled
    once, here), then marks their runs. A runner started with SIGINT ignored (a background job of
    a shell without job control; Python then keeps it ignored) ignores Ctrl-C, as POSIX expects:
    stop it with SIGTERM.

    ``executor`` is a kind or an executor already made (:func:`local_workers`); either way it is
    closed on return. Each job is claimed (:mod:`akgvp.harness.leases`) right before it starts,
    so any number of runners on one store run each digest once."""
    import os

    from .executors import make_executor
    from .identity import identify

    jobs = [identify(j) for j in jobs]  # the digest covers the data each run reads
    runs_root = expect_path(runs_root, "--runs-root", "out-dir", "a folder for the run folders").resolve()
    # first: a refused executor leaves no trace, and local workers import while the runner decides
    ex = executor if not isinstance(executor, str) else make_executor(
        executor, execute, parallel, address, warm=WORKER_MODULES, prestart=min(parallel, len(jobs)))
    try:
        return _run_matrix(jobs, runs_root, Tracking(tracking_uri), ex, max(1, (os.cpu_count() or 1) // max(1, parallel)),
                           backend, show_progress)
    finally:
        ex.close()


def _run_matrix(jobs: list[RunJob], runs_root: Path, tracking: Tracking, ex, threads: int, backend: Backend | None,
                show_progress: bool) -> list[Outcome]:
    from .leases import ClaimTable, claims_path, reap

    claims = ClaimTable(claims_path(tracking.uri, runs_root))
    reap(claims, tracking)
    outcomes = [Outcome(job, "", "pending") for job in jobs]

    def make_item(o: Outcome) -> WorkItem:
        return WorkItem(o.job, o.run_id, o.job.run_dir(runs_root), tracking.uri, backend, threads)

    board = _Board(outcomes, runs_root, show_progress)
    interrupt_on_sigterm()
    stopped = None
    try:
        with board.progress:
            board.update(0)
            _dispatch(outcomes, make_item, ex, tracking, claims, board)
            board.update(0)
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: end what runs here, keep it resumable
        stopped = e
        raise
    finally:
        ex.close()  # the workers first, then their runs are marked
        _wind_down(outcomes, tracking, claims, stopped)
    return outcomes


def _wind_down(outcomes: list[Outcome], tracking: Tracking, claims, stopped: BaseException | None) -> None:
    """On the way out, also when interrupted: the runs still running here end KILLED with the
    reason (MLflow shows no run RUNNING that nobody runs; the next invocation resumes each), their
    claims are released, and every row's parent is written (KILLED when its seeds are unfinished)."""
    from .leases import end_unfinished

    why = f"interrupted ({str(stopped) or 'SIGINT'}) while akgvp run ran it: rerun the same command to resume"
    for o in outcomes:
        if o.status == "running":
            end_unfinished(tracking, o.run_id, "KILLED", why)
            o.status, o.error = "failed", why
            claims.release(o.job.digest)
    claims.close()
    parents = link_and_summarize(tracking, [o for o in outcomes if o.run_id])
    if stopped is not None:
        for parent_id in parents.values():
            end_unfinished(tracking, parent_id, "KILLED", why)


def write_summary(path: str | Path, outcomes: list[Outcome]) -> None:
    """Atomic JSON of how every run ended (the DVC output of a family's stage)."""
    atomic_write_json(path, {"runs": [o.summary() for o in outcomes]})
