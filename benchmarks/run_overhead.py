"""The fixed cost of one run through ``akgvp run``, and where it goes.

    .venv/bin/python benchmarks/run_overhead.py --data-root data --profile demo     # Random, 30 steps
    .venv/bin/python benchmarks/run_overhead.py --data-root data --profile tiny --variant "AKGVP (CI)"

1. **End to end**: ``akgvp run <spec> --variant V --seeds 0 --jobs 1`` in a fresh process on an
   MLflow database that already exists (a pipeline's first run creates it once; its migration is
   timed apart), start to FINISHED, evaluation, recording and logging included, ``--repeat`` times
   (each on a copy of the empty database, so nothing is skipped).
2. **Imports** of a run's worker (spawned fresh, it imports what a run needs), in a fresh interpreter.
3. **The split**: the same run in this process (``--executor inline``, imports already done),
   with a timer around each step of its way through the harness; nested steps are indented and
   included in their parent's time.

Print ``uptime`` and the CPU beside the figures: the machine is shared.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: ``(module, attribute path)`` of each timed step, looked up where its caller finds it.
STEPS = (
    ("akgvp.harness.cli", "load"),
    ("akgvp.harness.runner", "Tracking.__init__"),
    ("akgvp.harness.identity", "identify"),
    ("akgvp.harness.leases", "decide"),
    ("akgvp.harness.runner", "RunTracker.start"),
    ("akgvp.harness.tracking", "provenance_tags"),
    ("akgvp.harness.identity", "run_datasets"),
    ("akgvp.harness.runner", "run_one"),
    ("akgvp.rl.train", "open_training"),
    ("akgvp.rl.train", "SharedAdam.__init__"),
    ("akgvp.rl.train", "open_episodes"),
    ("akgvp.rl.train", "Learner.run_chunk"),
    ("akgvp.rl.train", "_validate"),
    ("akgvp.rl.train", "_save"),
    ("akgvp.harness.runner", "RunTracker.log_metrics"),
    ("akgvp.rl.evaluate", "evaluate"),
    ("akgvp.rl.evaluate", "run_episodes"),
    ("akgvp.viz.runs", "record_traces"),
    ("akgvp.viz.runs", "episode_contexts"),
    ("akgvp.viz.record", "write_recording"),
    ("akgvp.harness.runner", "RunTracker.log_artifact"),
    ("akgvp.harness.runner", "RunTracker.finish"),
    ("akgvp.harness.artifacts", "drop_local_copies"),
    ("akgvp.harness.runner", "link_and_summarize"),
    ("akgvp.harness.cli", "_print_ui_hint"),
)


class Timeline:
    """Wraps functions with timers; records ``(depth, name, seconds)`` in call order."""

    def __init__(self):
        self.rows: list[list] = []
        self.depth = 0
        self.undo: list = []

    def wrap(self, module: str, path: str) -> None:
        owner = importlib.import_module(module)
        *parents, name = path.split(".")
        for p in parents:
            owner = getattr(owner, p, None)
            if owner is None:
                break
        fn = getattr(owner, name, None)
        if fn is None:  # a renamed step would otherwise drop out of the split unnoticed
            sys.exit(f"benchmarks/run_overhead.py: STEPS names {module}.{path}, which does not exist")
        label = path

        @functools.wraps(fn)
        def timed(*a, **kw):
            row = [self.depth, label, 0.0]
            self.rows.append(row)
            self.depth += 1
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                row[2] += time.perf_counter() - t0
                self.depth -= 1

        setattr(owner, name, timed)
        self.undo.append((owner, name, fn))

    def restore(self) -> None:
        for owner, name, fn in reversed(self.undo):
            setattr(owner, name, fn)

    def merged(self) -> list[tuple[int, str, int, float]]:
        """Consecutive calls of one step at one depth merged: ``(depth, name, calls, seconds)``."""
        out: list[list] = []
        for depth, name, s in self.rows:
            if out and out[-1][0] == depth and out[-1][1] == name:
                out[-1][2] += 1
                out[-1][3] += s
            else:
                out.append([depth, name, 1, s])
        return [tuple(r) for r in out]


def empty_db(folder: Path) -> Path:
    """A migrated, empty MLflow sqlite database (what exists after a pipeline's first run)."""
    from mlflow.tracking import MlflowClient

    db = folder / "empty.db"
    t0 = time.perf_counter()
    MlflowClient(f"sqlite:///{db}").search_experiments()
    print(f"new MLflow database (schema migration, once per database): {time.perf_counter() - t0:.2f} s")
    return db


def run_args(args, folder: Path) -> list[str]:
    return [str(ROOT / args.spec), "--profile", args.profile, "--variant", args.variant, "--seeds", "0",
            "--data-root", str(Path(args.data_root).resolve()), "--tracking-uri", f"sqlite:///{folder / 'mlflow.db'}",
            "--runs-root", str(folder / "runs"), "--no-progress"]


def end_to_end(args, db: Path, tmp: Path) -> list[float]:
    walls = []
    for i in range(args.repeat):
        folder = tmp / f"e2e{i}"
        folder.mkdir()
        shutil.copy(db, folder / "mlflow.db")
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "akgvp.cli", "run", *run_args(args, folder), "--jobs", "1"],
                              capture_output=True, text=True, cwd=folder)
        walls.append(time.perf_counter() - t0)
        if done.returncode != 0 or "1 finished" not in done.stdout:
            sys.exit(f"akgvp run failed:\n{done.stdout}\n{done.stderr}")
    return walls


def import_time() -> float:
    code = ("import time; t=time.perf_counter(); import akgvp.harness.runner, akgvp.rl.train, akgvp.rl.evaluate, "
            "akgvp.viz.runs, mlflow.tracking; print(time.perf_counter()-t)")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


def split(args, db: Path, tmp: Path) -> tuple[Timeline, float]:
    from akgvp.cli import main

    folder = tmp / "split"
    folder.mkdir()
    shutil.copy(db, folder / "mlflow.db")
    tl = Timeline()
    for module, path in STEPS:
        tl.wrap(module, path)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(open(os.devnull, "w")):  # noqa: SIM115
        code = main(["run", *run_args(args, folder), "--executor", "inline"])
    wall = time.perf_counter() - t0
    tl.restore()
    if code != 0:
        sys.exit(f"akgvp run --executor inline exited {code}")
    return tl, wall


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data-root", default="data")
    p.add_argument("--profile", default="demo")
    p.add_argument("--spec", default="experiments/main.yaml")
    p.add_argument("--variant", default="Random")
    p.add_argument("--repeat", type=int, default=3, help="end-to-end runs (default 3)")
    args = p.parse_args()
    from akgvp.provenance import cpu_model

    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores); load {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="run-overhead-") as t:
        tmp = Path(t)
        db = empty_db(tmp)
        walls = end_to_end(args, db, tmp)
        print(f"akgvp run, {args.variant} ({args.profile}), start to FINISHED: "
              + ", ".join(f"{w:.2f}" for w in walls) + f" s (min {min(walls):.2f})")
        print(f"imports of a run's worker, fresh interpreter: {import_time():.2f} s")
        tl, wall = split(args, db, tmp)
    print(f"the same run in this process (imports done), {wall:.2f} s:")
    for depth, name, calls, s in tl.merged():
        print(f"  {'  ' * depth}{name + (f' x{calls}' if calls > 1 else ''):<{44 - 2 * depth}} {s:7.3f} s")
    print(f"load at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
