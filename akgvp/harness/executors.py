"""Where runs execute: one spawned process per run (``local``), in this process (``inline``) or
on Ray (``ray``), behind one small interface the runner's claim loop drives.

``local`` starts a fresh process for each run (at most ``n`` at once) and reads its result from
a pipe: a run that raises sends its exception back (made picklable by
:func:`akgvp.errors.portable`), and a worker that dies without a word (kill -9, the OOM killer)
is reported with its exit status — it ends only its own run, never the others.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import portable


class WorkerDied(RuntimeError):
    """A run's worker process ended without reporting a result."""

    def __init__(self, pid: int | None, exitcode: int | None):
        self.pid, self.exitcode = pid, exitcode
        if exitcode is not None and exitcode < 0:
            try:
                how = f"killed by signal {signal.Signals(-exitcode).name}"
            except ValueError:
                how = f"killed by signal {-exitcode}"
        else:
            how = f"exited with status {exitcode} without a result"
        super().__init__(f"worker process {pid} {how} (out of memory? killed by hand?)")

    def __reduce__(self):
        return (type(self), (self.pid, self.exitcode))


@dataclass
class Done:
    """How one started run came back: its result, or the exception it raised / died with."""

    key: object
    result: object = None
    error: BaseException | None = None


def die_with_parent() -> None:
    """SIGKILL this process when its parent dies (Linux ``PR_SET_PDEATHSIG``). Every local worker
    calls it first, so kill -9 of the runner cannot leave a worker writing into a run that the next
    invocation resumes; ``akgvp run --die-with-parent`` applies it to the runner too (dvc.yaml)."""
    import ctypes
    import sys

    if sys.platform.startswith("linux"):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _child(fn: Callable, item, conn) -> None:
    die_with_parent()
    try:
        msg = ("ok", fn(item))
    except BaseException as e:  # noqa: BLE001  (everything goes back to the parent)
        msg = ("error", portable(e))
    try:
        conn.send(msg)
    except Exception as e:  # an unpicklable result
        conn.send(("error", portable(e)))
    conn.close()


class LocalExecutor:
    """A fresh spawned process per run, at most ``n`` at once."""

    def __init__(self, fn: Callable, n: int):
        self.fn, self.n = fn, max(1, n)
        self.ctx = mp.get_context("spawn")
        self.live: dict = {}

    def free(self) -> int:
        return self.n - len(self.live)

    def start(self, key, item) -> None:
        recv, send = self.ctx.Pipe(duplex=False)
        p = self.ctx.Process(target=_child, args=(self.fn, item, send), name=f"akgvp-run-{key}")
        p.start()
        send.close()
        self.live[key] = (p, recv)

    def poll(self) -> list[Done]:
        out = []
        for key, (p, recv) in list(self.live.items()):
            if not recv.poll():
                if p.is_alive():
                    continue
                if not recv.poll():  # exited and nothing was sent
                    p.join()
                    out.append(Done(key, error=WorkerDied(p.pid, p.exitcode)))
                    del self.live[key]
                    recv.close()
                    continue
            try:
                kind, value = recv.recv()
                done = Done(key, result=value) if kind == "ok" else Done(key, error=value)
            except (EOFError, OSError):
                p.join()
                done = Done(key, error=WorkerDied(p.pid, p.exitcode))
            except Exception as e:  # a result that does not unpickle here
                done = Done(key, error=portable(e))
            p.join()
            recv.close()
            del self.live[key]
            out.append(done)
        return out

    def running(self) -> int:
        return len(self.live)

    def close(self) -> None:
        for p, recv in self.live.values():
            p.terminate()
            p.join(5)
            recv.close()
        self.live.clear()


class InlineExecutor:
    """Runs each job in this process as it starts (debugging: tracebacks stay readable)."""

    def __init__(self, fn: Callable):
        self.fn = fn
        self.done: list[Done] = []

    def free(self) -> int:
        return 1

    def start(self, key, item) -> None:
        try:
            self.done.append(Done(key, result=self.fn(item)))
        except Exception as e:
            self.done.append(Done(key, error=e))

    def poll(self) -> list[Done]:
        out, self.done = self.done, []
        return out

    def running(self) -> int:
        return 0

    def close(self) -> None:
        pass


class RayExecutor:
    """One Ray task per run (``num_cpus=1``); Ray schedules them on its cluster."""

    def __init__(self, fn: Callable, address: str | None):
        import ray

        ray.init(address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False)
        self.ray, self.remote, self.refs = ray, ray.remote(num_cpus=1)(fn), {}

    def free(self) -> int:
        return 1 << 30

    def start(self, key, item) -> None:
        self.refs[self.remote.remote(item)] = key

    def poll(self) -> list[Done]:
        if not self.refs:
            return []
        ready, _ = self.ray.wait(list(self.refs), num_returns=len(self.refs), timeout=0)
        out = []
        for r in ready:
            key = self.refs.pop(r)
            try:
                out.append(Done(key, result=self.ray.get(r)))
            except Exception as e:
                out.append(Done(key, error=getattr(e, "cause", None) or e))
        return out

    def running(self) -> int:
        return len(self.refs)

    def close(self) -> None:
        for r in self.refs:
            self.ray.cancel(r, force=True)
        self.refs.clear()


def make_executor(kind: str, fn: Callable, parallel: int, address: str | None):
    if kind == "ray":
        return RayExecutor(fn, address)
    if kind == "inline":
        return InlineExecutor(fn)
    return LocalExecutor(fn, parallel)
