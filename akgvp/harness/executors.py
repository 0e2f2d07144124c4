"""Where runs execute: one spawned process per run (``local``), in this process (``inline``) or
on Ray (``ray``), behind one small interface the runner's claim loop drives.

``local`` runs each run in a spawned worker process (at most ``n`` at once; a worker whose run
ended well takes the next, so the start-up is paid once per worker; the first workers are
started with the executor and import what a run needs while the runner is still deciding what
to run) and reads its result from a pipe: a run that raises sends its exception back (made picklable by
:func:`akgvp.errors.portable`), and a worker that dies without a word (kill -9, the OOM killer)
is reported with its exit status — it ends only its own run, never the others.
"""

from __future__ import annotations

import contextlib
import ipaddress
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import InputError, portable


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


def _serve(fn: Callable, conn, warm: tuple[str, ...] = ()) -> None:
    """A local worker's loop: import the modules ``warm`` names, then run each item the runner
    sends and send back ``("ok", result)`` or ``("error", exception)``; at ``None``, flush and
    leave at once (``os._exit``: its results are sent, and the interpreter's teardown of torch and
    MLflow, 1.3-1.9 s measured, would only delay the runner that waits for it).

    The worker ignores SIGINT: Ctrl-C at a terminal reaches the whole process group, and the
    runner alone decides what it means (it ends its workers and marks their runs KILLED); a
    worker that acted on it too would race the runner, ending and reporting its run before the
    runner had seen the interrupt."""
    import importlib
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()
    for name in warm:  # a head start only: a module that fails here fails again in the run, which reports it
        with contextlib.suppress(Exception):
            importlib.import_module(name)
    while (item := conn.recv()) is not None:
        try:
            msg = ("ok", fn(item))
        except BaseException as e:  # noqa: BLE001  (everything goes back to the parent)
            msg = ("error", portable(e))
        try:
            conn.send(msg)
        except Exception as e:  # an unpicklable result
            conn.send(("error", portable(e)))
    conn.close()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


@dataclass
class _Worker:
    """One spawned worker process and the runner's end of its pipe."""

    proc: object
    conn: object
    used: bool = False  #: has been sent a run (an unused one holds nothing: it is terminated)

    @staticmethod
    def spawn(ctx, fn: Callable, warm: tuple[str, ...]) -> _Worker:
        here, there = ctx.Pipe(duplex=True)
        p = ctx.Process(target=_serve, args=(fn, there, warm), name="akgvp-run-worker")
        p.start()
        there.close()
        return _Worker(p, here)

    def ask_to_stop(self) -> None:
        """``None`` down the pipe (the worker flushes and leaves); one never sent a run, perhaps
        still importing, holds nothing to flush and is terminated."""
        if not self.used:
            self.proc.terminate()
        with contextlib.suppress(OSError, ValueError):  # already gone
            self.conn.send(None)

    def join(self, wait: float = 5.0) -> None:
        self.proc.join(wait)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(wait)
        self.conn.close()

    def stop(self, wait: float = 5.0) -> None:
        self.ask_to_stop()
        self.join(wait)


class LocalExecutor:
    """At most ``n`` runs at once, each in a spawned worker process. A worker whose run ended
    well takes the next run, so a matrix pays the interpreter, torch's and MLflow's start-up
    once per worker, not once per run; a worker whose run raised is replaced (nothing a failed
    run left behind reaches the next), and one that dies ends only its own run.

    ``prestart`` workers are spawned at once, importing the modules ``warm`` names, so their
    start-up overlaps whatever the caller does before its first :meth:`start` (the runner's own
    imports, MLflow's store, the claims) instead of following it."""

    def __init__(self, fn: Callable, n: int, warm: tuple[str, ...] = (), prestart: int = 0):
        self.fn, self.n, self.warm = fn, max(1, n), tuple(warm)
        self.ctx = mp.get_context("spawn")
        self.live: dict = {}
        self.idle: list[_Worker] = [_Worker.spawn(self.ctx, fn, self.warm) for _ in range(min(prestart, self.n))]

    def free(self) -> int:
        return self.n - len(self.live)

    def start(self, key, item) -> None:
        while self.idle and not self.idle[-1].proc.is_alive():
            self.idle.pop().stop(0)
        w = self.idle.pop() if self.idle else _Worker.spawn(self.ctx, self.fn, self.warm)
        w.used = True
        w.conn.send(item)
        self.live[key] = w

    def poll(self) -> list[Done]:
        out = []
        for key, w in list(self.live.items()):
            if not w.conn.poll():
                if w.proc.is_alive() or w.conn.poll():
                    continue
                w.proc.join()  # exited and nothing was sent
                out.append(Done(key, error=WorkerDied(w.proc.pid, w.proc.exitcode)))
                del self.live[key]
                w.conn.close()
                continue
            keep = False
            try:
                kind, value = w.conn.recv()
                done, keep = (Done(key, result=value), True) if kind == "ok" else (Done(key, error=value), False)
            except (EOFError, OSError):
                w.proc.join()
                done = Done(key, error=WorkerDied(w.proc.pid, w.proc.exitcode))
            except Exception as e:  # a result that does not unpickle here
                done = Done(key, error=portable(e))
            del self.live[key]
            if keep:
                self.idle.append(w)
            else:
                w.stop()
            out.append(done)
        return out

    def running(self) -> int:
        return len(self.live)

    def close(self) -> None:
        for w in self.live.values():
            w.proc.terminate()
            w.proc.join(5)
            w.conn.close()
        self.live.clear()
        for w in self.idle:  # all asked first, so they leave together
            w.ask_to_stop()
        for w in self.idle:
            w.join()
        self.idle.clear()

    def wait(self, timeout: float) -> None:
        """Until a running worker reports or ends, or ``timeout`` seconds."""
        from multiprocessing.connection import wait

        wait([c for w in self.live.values() for c in (w.conn, w.proc.sentinel)], timeout)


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

    def wait(self, timeout: float) -> None:
        if not self.done:
            time.sleep(timeout)

    def close(self) -> None:
        pass


#: Ray's own switch (read when ``ray`` is imported) for whether this machine may be one node of a
#: cluster; ``0`` makes a local Ray take 127.0.0.1 as its node address, and Ray's servers bind
#: loopback only when that is their node address.
RAY_CLUSTER_SWITCH = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


class RayExecutor:
    """One Ray task per run (``num_cpus=1``); Ray schedules them on the cluster at ``address``
    (or ``$RAY_ADDRESS``), else on a Ray it starts on this machine, listening on 127.0.0.1 only.

    Ray turns a node address of 127.0.0.1 into the machine's network address unless
    :data:`RAY_CLUSTER_SWITCH` is 0 when it is imported, and then its GCS, raylet, dashboard
    agent and workers listen on every interface; so the local Ray is started with the switch at 0
    and without the dashboard, and one whose node address is not loopback anyway (``ray`` was
    imported earlier with the switch on) is shut down at once and refused."""

    def __init__(self, fn: Callable, address: str | None):
        address = address or os.environ.get("RAY_ADDRESS")
        if address:
            import ray

            ray.init(address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=True)  # runs' progress lines reach the driver's log
        else:
            ray = _local_ray()
        self.ray, self.remote, self.refs, self.local = ray, ray.remote(num_cpus=1)(fn), {}, not address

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

    def wait(self, timeout: float) -> None:
        """Until a run ends, or ``timeout`` seconds."""
        if self.refs:
            self.ray.wait(list(self.refs), num_returns=1, timeout=timeout)
        else:
            time.sleep(timeout)

    def close(self) -> None:
        for r in self.refs:
            self.ray.cancel(r, force=True)
        self.refs.clear()
        if self.local:  # the Ray started here ends with the runs
            self.ray.shutdown()


def _local_ray():
    """``ray``, initialised as a Ray of this machine alone whose servers listen on 127.0.0.1."""
    os.environ.setdefault(RAY_CLUSTER_SWITCH, "0")
    import ray

    ray.init(_node_ip_address="127.0.0.1", include_dashboard=False, dashboard_host="127.0.0.1", ignore_reinit_error=True,
             log_to_driver=True)
    node = ray.util.get_node_ip_address()
    if not ipaddress.ip_address(node).is_loopback:
        ray.shutdown()
        raise InputError(None, "--address", f"a Ray cluster's address, or {RAY_CLUSTER_SWITCH}=0 in the environment "
                         "before ray is imported (a local Ray then listens on 127.0.0.1 only)",
                         f"none, and a local Ray would listen on {node}")
    return ray


def make_executor(kind: str, fn: Callable, parallel: int, address: str | None, warm: tuple[str, ...] = (),
                  prestart: int = 0):
    """The executor ``kind`` (``local`` | ``inline`` | ``ray``); ``warm`` and ``prestart`` are the
    local workers' (:class:`LocalExecutor`)."""
    if kind == "ray":
        return RayExecutor(fn, address)
    if kind == "inline":
        return InlineExecutor(fn)
    return LocalExecutor(fn, parallel, warm, prestart)
