"""How many torch threads an evaluation gets: the CPUs that other work leaves free.

An evaluation's numbers do not depend on its thread count (every episode's actions come from its
own noise, and the per-row results are the same; ``tests/test_fast_paths.py``), so
:func:`akgvp.rl.evaluate.evaluate` asks for every CPU of the machine. On a machine that other processes keep busy (the
harness's second job, another user) more threads than free CPUs only make the threads wait for
each other, so it takes what :func:`busy_cpus` says is left (:func:`pick_threads`), at least one,
and says what it chose. Training keeps ``train.threads`` as configured (its float sums would
change with the count, and a run must resume bit-identically).
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def pick_threads(requested: int, cpus: int, busy: float) -> int:
    """Threads for this process: ``requested`` (>= 1), at most the ``cpus - busy`` CPUs free of
    other work rounded to the nearest whole CPU, and at least 1."""
    if requested < 1 or cpus < 1:
        raise ValueError(f"requested and cpus must be >= 1, got {requested} and {cpus}")
    free = int(max(cpus - busy, 0.0) + 0.5)
    return max(1, min(requested, free))


def busy_cpus(samples: int = 5, interval: float = 0.02, proc: Path = Path("/proc")) -> float:
    """CPUs that other processes' runnable threads want now: the mean over ``samples`` looks,
    ``interval`` s apart, of the count of runnable tasks (state ``R``) outside this process whose
    nice value is not above ours (a niced background job yields the CPU, so it does not count).
    Where ``/proc`` cannot be read, the 1-minute load average (which counts everything)."""
    counts = []
    for i in range(samples):
        if i:
            time.sleep(interval)
        n = _busy_once(proc)
        if n is None:
            return os.getloadavg()[0]
        counts.append(n)
    return sum(counts) / len(counts)


def _busy_once(proc: Path) -> int | None:
    me, my_nice = os.getpid(), os.nice(0)
    try:
        pids = [p for p in proc.iterdir() if p.name.isdigit() and int(p.name) != me]
    except OSError:
        return None
    busy = 0
    for pid in pids:
        try:
            tasks = list((pid / "task").iterdir())
        except OSError:
            continue
        busy += sum(_runnable(t / "stat", my_nice) for t in tasks)
    return busy


def _runnable(stat: Path, my_nice: int) -> bool:
    """Whether the task of ``/proc/PID/task/TID/stat`` is runnable at a nice value <= ``my_nice``."""
    try:
        fields = stat.read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return False
    # after "pid (comm)": state is field 3 of proc(5), nice is field 19
    return fields[0] == "R" and int(fields[16]) <= my_nice


def eval_threads(requested: int, cpus: int | None = None) -> tuple[int, str]:
    """``(threads, why)`` for an evaluation asking for ``requested`` threads on this machine."""
    cpus = cpus or os.cpu_count() or 1
    busy = busy_cpus()
    n = pick_threads(requested, cpus, busy)
    return n, f"{n} torch thread(s) of {requested} asked: {cpus} CPU(s), {busy:.0f} busy with other work"
