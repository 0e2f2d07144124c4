"""Run leases: at most one live runner owns a run's digest at a time, across processes.

A lease (a *claim* in the names below and in the table's file name) is a row of a small sqlite
table (``claims.sqlite`` beside an sqlite MLflow database, else in the runs root) taken and
released inside ``BEGIN IMMEDIATE`` transactions, so two runners deciding about one digest are
serialised. The row names its owner (host, PID and the process's start time, which guards against
PID reuse) and a heartbeat; an owner that is no longer alive (same host: the process is gone;
another host: no heartbeat for :data:`STALE_S` seconds) has lost its claim, and its unfinished
MLflow run is marked KILLED by whoever takes the claim next. While a runner holds a claim, every
other runner waits for it (or skips the run once it is FINISHED), so a digest never gets two MLflow
runs, and a dead runner leaves nothing RUNNING for longer than the next runner's start.

Decisions made under the claim (:func:`decide`): ``skip`` (a FINISHED run of the digest in the
job's family), ``reuse`` (a FINISHED run with the same digest in another family: the same
RunConfig x seed on the same data, so nothing trains twice), ``resume`` (an unfinished run: same MLflow run id)
or ``new``. Duplicated unfinished runs of one digest (left by older versions) are marked KILLED
and tagged ``akgvp.superseded_by``.
"""

from __future__ import annotations

import contextlib
import os
import socket
import sqlite3
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..spec import FAMILIES, RunJob
from .identity import TAG
from .tracking import Tracking, experiment_name

#: Seconds without a heartbeat after which a claim of another host counts as dead.
STALE_S = 120.0
#: MLflow statuses of a run that is not over.
UNFINISHED = ("RUNNING", "SCHEDULED")


@dataclass(frozen=True)
class Owner:
    """A runner process: host, PID and process start time (seconds since the epoch)."""

    host: str
    pid: int
    started: float

    @staticmethod
    def me() -> Owner:
        import psutil

        return Owner(socket.gethostname(), os.getpid(), psutil.Process().create_time())

    def alive(self, beat: float, now: float | None = None) -> bool:
        """Is this owner still running? (another host: a heartbeat within :data:`STALE_S`)."""
        import psutil

        if self.host != socket.gethostname():
            return (now or time.time()) - beat < STALE_S
        try:
            p = psutil.Process(self.pid)
            return abs(p.create_time() - self.started) < 1.0 and p.status() != psutil.STATUS_ZOMBIE
        except psutil.Error:
            return False

    def __str__(self) -> str:
        return f"pid {self.pid} on {self.host}"


@dataclass(frozen=True)
class Claim:
    digest: str
    run_id: str
    family: str
    owner: Owner
    beat: float


def claims_path(tracking_uri: str, runs_root: str | Path) -> Path:
    """Beside an sqlite MLflow database (``<db>.claims.sqlite``), else ``<runs_root>/claims.sqlite``.

    Runners on several machines sharing an MLflow server need a shared runs root on a file
    system with working POSIX locks (or ``--executor ray``)."""
    if tracking_uri.startswith("sqlite:///"):
        db = Path(tracking_uri.removeprefix("sqlite:///"))
        return db.with_name(db.name + ".claims.sqlite")
    return Path(runs_root) / "claims.sqlite"


class ClaimTable:
    """The claim rows of one store; every method is one ``BEGIN IMMEDIATE`` transaction or runs
    inside :meth:`transaction`."""

    def __init__(self, path: str | Path, owner: Owner | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.owner = owner or Owner.me()
        self.conn = sqlite3.connect(self.path, timeout=120.0, isolation_level=None)
        with self.transaction():
            self.conn.execute(
                "CREATE TABLE IF NOT EXISTS claims (digest TEXT PRIMARY KEY, run_id TEXT, family TEXT,"
                " host TEXT, pid INTEGER, started REAL, beat REAL)")

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        if self.conn.in_transaction:  # nested: part of the outer transaction
            yield self.conn
            return
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            yield self.conn
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise
        self.conn.execute("COMMIT")

    def get(self, digest: str) -> Claim | None:
        row = self.conn.execute("SELECT digest, run_id, family, host, pid, started, beat FROM claims WHERE digest = ?", (digest,)).fetchone()
        return None if row is None else Claim(row[0], row[1], row[2], Owner(row[3], int(row[4]), float(row[5])), float(row[6]))

    def all(self) -> list[Claim]:
        rows = self.conn.execute("SELECT digest FROM claims").fetchall()
        return [c for (d,) in rows if (c := self.get(d)) is not None]

    def put(self, digest: str, run_id: str, family: str) -> None:
        o = self.owner
        self.conn.execute("INSERT OR REPLACE INTO claims VALUES (?, ?, ?, ?, ?, ?, ?)",
                          (digest, run_id, family, o.host, o.pid, o.started, time.time()))

    def release(self, digest: str) -> None:
        """Drop this owner's claim of ``digest`` (a claim taken over by another owner stays)."""
        with self.transaction() as c:
            c.execute("DELETE FROM claims WHERE digest = ? AND host = ? AND pid = ?", (digest, self.owner.host, self.owner.pid))

    def heartbeat(self) -> None:
        with self.transaction() as c:
            c.execute("UPDATE claims SET beat = ? WHERE host = ? AND pid = ?", (time.time(), self.owner.host, self.owner.pid))

    def close(self) -> None:
        self.conn.close()


def end_unfinished(tracking: Tracking, run_id: str, status: str, reason: str) -> bool:
    """Mark ``run_id`` ``status`` with tag ``akgvp.error = reason`` if it is not over yet."""
    c = tracking.client
    try:
        if c.get_run(run_id).info.status not in UNFINISHED:
            return False
    except Exception:  # deleted meanwhile
        return False
    c.set_tag(run_id, TAG + "error", reason[:5000])
    c.set_terminated(run_id, status)
    return True


def reap(table: ClaimTable, tracking: Tracking) -> list[Claim]:
    """Drop every claim whose owner died; their unfinished MLflow runs end KILLED (tagged why)."""
    dead = []
    with table.transaction() as c:
        for cl in table.all():
            if cl.owner != table.owner and not cl.owner.alive(cl.beat):
                end_unfinished(tracking, cl.run_id, "KILLED", f"its runner ({cl.owner}) died")
                c.execute("DELETE FROM claims WHERE digest = ?", (cl.digest,))
                dead.append(cl)
    return dead


def _finished_elsewhere(tracking: Tracking, job: RunJob) -> str | None:
    names = [experiment_name(f) for f in FAMILIES if f != job.family]
    ids = [e.experiment_id for n in names if (e := tracking.client.get_experiment_by_name(n)) is not None]
    if not ids:
        return None
    runs = tracking.client.search_runs(ids, filter_string=f"tags.`{TAG}digest` = '{job.digest}' and attributes.status = 'FINISHED'",
                                       max_results=1)
    return runs[0].info.run_id if runs else None


def _supersede(tracking: Tracking, runs: list, keep: str) -> None:
    for r in runs:
        if r.info.run_id != keep and r.info.status in UNFINISHED:
            tracking.client.set_tag(r.info.run_id, TAG + "superseded_by", keep)
            end_unfinished(tracking, r.info.run_id, "KILLED", f"a duplicate of run {keep} (same digest)")


def decide(tracking: Tracking, job: RunJob) -> tuple[str, str]:
    """``(action, run_id)`` for ``job`` (call while holding its claim): skip | reuse | resume | new."""
    runs = tracking.runs_with_digest(job.family, job.digest)
    done = [r for r in runs if r.info.status == "FINISHED"]
    if done:
        _supersede(tracking, runs, done[0].info.run_id)
        return "skip", done[0].info.run_id
    other = _finished_elsewhere(tracking, job)
    if other is not None:
        return "reuse", other
    if runs:
        keep = runs[0].info.run_id
        _supersede(tracking, runs, keep)
        tracking.client.update_run(keep, status="SCHEDULED")
        return "resume", keep
    run = tracking.client.create_run(
        tracking.experiment_id(job.family), run_name=job.run_name,
        tags={TAG + "digest": job.digest, TAG + "variant": job.variant, TAG + "seed": str(job.seed)},
    )
    tracking.client.update_run(run.info.run_id, status="SCHEDULED")  # RUNNING only once a worker starts it
    return "new", run.info.run_id


def claim(table: ClaimTable, tracking: Tracking, job: RunJob) -> tuple[str, str, str]:
    """Claim ``job``: ``(action, run_id, note)``; action ``busy`` when a live runner (this one
    included, for the same digest in another family) holds it — try again later."""
    with table.transaction() as c:
        held = table.get(job.digest)
        if held is not None:
            if held.owner == table.owner or held.owner.alive(held.beat):
                return "busy", held.run_id, f"being run by {held.owner}"
            end_unfinished(tracking, held.run_id, "KILLED", f"its runner ({held.owner}) died")
            c.execute("DELETE FROM claims WHERE digest = ?", (job.digest,))
        action, run_id = decide(tracking, job)
        if action in ("new", "resume"):
            table.put(job.digest, run_id, job.family)
        note = "reused: a FINISHED run of the same RunConfig x seed in another family" if action == "reuse" else ""
        return action, run_id, note
