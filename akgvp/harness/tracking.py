"""MLflow tracking of the experiment matrix: one experiment per family, one run per variant x seed.

The tracking URI is ``--tracking-uri``, else ``$MLFLOW_TRACKING_URI``, else a sqlite file in the
project (``sqlite:///<cwd>/mlflow.db``; no server needed). A run is identified by the tag
``akgvp.digest`` (:func:`akgvp.spec.digest` of its resolved RunConfig): a FINISHED run with the
digest is skipped, a RUNNING / FAILED / KILLED one is continued (same MLflow run id), and a new
run is created only when none exists — so reruns never duplicate or lose runs. What a run's tags,
params and inputs say is :mod:`akgvp.harness.identity`'s.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..spec import RunJob
from .identity import TAG, log_run_inputs, provenance_tags, run_params

Action = Literal["skip", "resume", "new"]
#: The experiment tag of the MLflow 3 UI's experiment kind (its value for training runs:
#: ``custom_model_development``). MLflow 3.18's UI reads it only when its workflow switch is off,
#: and the build hard-codes the switch on, so the view comes from :data:`UI_TRAINING_VIEW` or the
#: browser's remembered choice instead (docs/harness.md, "MLflow"); older 3.x UIs read the tag.
EXPERIMENT_KIND, KIND_TRAINING = "mlflow.experimentKind", "custom_model_development"
#: The URL query that opens the MLflow 3.18 UI on its training-runs view whatever the browser
#: last chose (the UI's ``workflowType`` URL parameter wins over its localStorage).
UI_TRAINING_VIEW = "workflowType=machine_learning"
#: MLflow's shared view of an experiment page (its "Share" button): an experiment tag
#: ``mlflow.sharedViewState.<key>`` holding the page state as JSON, opened by the URL parameter
#: ``viewStateShareKey=<key>``. Ours shows the table's numbers as columns (the runs table shows no
#: metric until chosen under "Columns"): each seed's test SR / SPL / DTS (a sweep trial's
#: val ..._best) and each parent's mean and std over seeds; parents stay expandable into seeds.
SHARED_VIEW_TAG, SHARED_VIEW_PARAM, SHARED_VIEW_KEY = "mlflow.sharedViewState.", "viewStateShareKey", "akgvp-table"


def table_columns(family: str) -> list[str]:
    """The runs table's columns of ``family``'s shared view (the UI's canonical column keys)."""
    names = ["val_SR_best", "val_SPL_best", "val_DTS_best"] if family.endswith("-sweep") else [
        *(f"test_{m}" for m in ("SR", "SPL", "DTS")), *(f"test_{m}_{s}" for m in ("SR", "SPL", "DTS") for s in ("mean", "std"))]
    return [f"metrics.`{n}`" for n in names]


def default_tracking_uri(explicit: str | None = None) -> str:
    """``explicit``, else ``$MLFLOW_TRACKING_URI``, else ``sqlite:///<cwd>/mlflow.db``. A local
    store (sqlite, file) whose folder does not exist is an :class:`~akgvp.errors.InputError`:
    MLflow would create an empty store there, and every FINISHED run would train again."""
    uri = explicit or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path('mlflow.db').resolve()}"
    local = _local_store(uri)
    if local is not None and not local.parent.is_dir():
        from ..errors import InputError

        raise InputError(local, _uri_field(explicit), "a tracking store in an existing folder (a typo? MLflow would start an "
                         "empty store there, and every FINISHED run would train again)", f"{local.parent} is missing")
    return uri


def _uri_field(explicit: str | None) -> str:
    return "--tracking-uri" if explicit else "$MLFLOW_TRACKING_URI" if os.environ.get("MLFLOW_TRACKING_URI") else "tracking URI"


def _local_store(uri: str) -> Path | None:
    """The database file (sqlite) or folder (file, a bare path) of a local tracking store, else None."""
    from urllib.parse import unquote, urlparse

    parsed = urlparse(uri)
    if parsed.scheme == "sqlite":
        return Path(unquote(uri.removeprefix("sqlite:///"))) if uri.startswith("sqlite:///") else None
    if parsed.scheme in ("", "file"):
        return Path(unquote(parsed.path))
    return None


def ui_url(experiment_id: str, base: str = "http://127.0.0.1:5000") -> str:
    """The experiment's training-runs view in the MLflow UI at ``base``, with its SR / SPL / DTS columns."""
    return f"{base}/#/experiments/{experiment_id}/runs?{UI_TRAINING_VIEW}&{SHARED_VIEW_PARAM}={SHARED_VIEW_KEY}"


def experiment_tags(family: str) -> dict[str, str]:
    """The tags of ``family``'s experiment: the training kind and the shared table view."""
    import json

    view = {"selectedColumns": table_columns(family), "orderByKey": "attributes.start_time", "orderByAsc": False}
    return {EXPERIMENT_KIND: KIND_TRAINING, SHARED_VIEW_TAG + SHARED_VIEW_KEY: json.dumps(view)}


def experiment_name(family: str) -> str:
    """MLflow experiment of a family: ``"akgvp-main"``."""
    return f"akgvp-{family}"


@contextlib.contextmanager
def file_lock(path: str | Path) -> Iterator[None]:
    """An exclusive ``fcntl`` lock on ``path`` (created) for the ``with`` block; released on exit,
    also when the process dies."""
    import fcntl

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextlib.contextmanager
def store_lock(uri: str, what: str) -> Iterator[None]:
    """Hold ``<db>.<what>.lock`` beside an sqlite database for the ``with`` block, so processes
    sharing the store do one thing at a time (no lock for other stores: a server orders its writes)."""
    if uri.startswith("sqlite:///"):
        db = Path(uri.removeprefix("sqlite:///"))
        with file_lock(db.with_name(f"{db.name}.{what}.lock")):
            yield
    else:
        yield


def serialized_init(uri: str, init):
    """``init()`` (the first touch of an MLflow store, which runs its schema migrations)
    under a lock file beside an sqlite database, so two processes never migrate one new
    database at once (``sqlite3.OperationalError: duplicate column name``)."""
    with store_lock(uri, "init"):
        return init()


#: The MlflowClient methods with which the harness writes rows that another process may write too
#: (a new run or experiment is its own row; a lost ``create_experiment`` is caught where it is called).
WRITES = frozenset({"update_run", "set_terminated", "set_tag", "delete_tag", "log_batch", "log_inputs", "set_experiment_tag"})


def retry_lost_race(call, *args, attempts: int = 5, **kwargs):
    """``call(*args, **kwargs)``, again (up to ``attempts`` times, 0.2 s, 0.4 s, ... apart) while it
    loses a race for a row: MLflow's SQL store reads, then inserts (``session.merge``, the dataset
    rows of ``log_inputs``), so two processes writing the same row at once — two runners nesting
    one seed under its parent, two runs logging one dataset into a new database — both insert, and
    the second fails on the UNIQUE constraint. Once the first has committed, the same call finds
    the row and updates it; any other error is raised at once."""
    import time

    from mlflow.exceptions import MlflowException

    for attempt in range(attempts):
        try:
            return call(*args, **kwargs)
        except MlflowException as e:
            if "UNIQUE constraint failed" not in str(e) or attempt == attempts - 1:
                raise
            time.sleep(0.2 * (attempt + 1))


class SharedStoreClient:
    """An ``MlflowClient`` for a store other processes write at the same time: its writes
    (:data:`WRITES`) go through :func:`retry_lost_race`; everything else is the client's."""

    def __init__(self, client):
        self._client = client

    def __getattr__(self, name: str):
        attr = getattr(self._client, name)
        return functools.partial(retry_lost_race, attr) if name in WRITES else attr


def shared_client(uri: str) -> SharedStoreClient:
    """The harness's client of the store at ``uri``."""
    from mlflow.tracking import MlflowClient

    return SharedStoreClient(MlflowClient(uri))


@dataclass
class RunTracker:
    """Logging into one MLflow run, by id (safe from any process)."""

    uri: str
    run_id: str

    @property
    def client(self) -> SharedStoreClient:
        return shared_client(self.uri)

    def log_metrics(self, metrics: dict[str, float], step: int = 0) -> None:
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        batch = [Metric(k, float(v), now, int(step)) for k, v in metrics.items()]
        if batch:
            self.client.log_batch(self.run_id, metrics=batch)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(path), artifact_path)

    def start(self, job: RunJob) -> None:
        """Mark the run RUNNING and (re)write its params and tags (identical values on resume);
        a resumed run's ``akgvp.error`` (why it stopped before) is dropped: it is running again."""
        from mlflow.entities import Param, RunTag

        c = self.client
        if TAG + "error" in c.get_run(self.run_id).data.tags:
            c.delete_tag(self.run_id, TAG + "error")
        c.update_run(self.run_id, status="RUNNING")
        c.log_batch(self.run_id, params=[Param(k, v) for k, v in run_params(job).items()],
                    tags=[RunTag(k, v) for k, v in provenance_tags(job).items()])
        log_run_inputs(c, self.run_id, job.cfg)

    def finish(self, status: str = "FINISHED") -> None:
        self.client.set_terminated(self.run_id, status)


class Tracking:
    """The matrix's view of MLflow: experiments per family, runs by digest."""

    def __init__(self, uri: str | None = None):
        from mlflow.exceptions import MlflowException

        self.uri = default_tracking_uri(uri)
        try:
            self.client = serialized_init(self.uri, lambda: shared_client(self.uri))  # migrates a new db
        except MlflowException as e:  # an unknown scheme, an unreachable database
            from ..errors import InputError

            raise InputError(None, _uri_field(uri), "a tracking URI MLflow reads: sqlite:///FILE.db, http(s)://HOST:PORT, "
                             "file:///FOLDER, postgresql://..., mysql://...", f"{self.uri} ({str(e).strip().splitlines()[0][:160]})") from None

    def experiment_id(self, family: str) -> str:
        name = experiment_name(family)
        want = experiment_tags(family)
        exp = self.client.get_experiment_by_name(name)
        if exp is not None:
            for k, v in want.items():
                if exp.tags.get(k) != v:  # made by an older akgvp
                    self.client.set_experiment_tag(exp.experiment_id, k, v)
            return exp.experiment_id
        try:
            return self.client.create_experiment(name, artifact_location=self._artifact_location(name), tags=want)
        except Exception:  # created meanwhile by another process
            return self.client.get_experiment_by_name(name).experiment_id

    def _artifact_location(self, name: str) -> str | None:
        """Beside a sqlite database: ``<db folder>/mlartifacts/<experiment>`` (not the cwd's ./mlruns)."""
        if not self.uri.startswith("sqlite:///"):
            return None
        db = Path(self.uri.removeprefix("sqlite:///"))
        return (db.parent / "mlartifacts" / name).resolve().as_uri()

    def runs_with_digest(self, family: str, digest: str) -> list:
        """Every (non-deleted) run of ``family`` whose digest tag is ``digest``, newest first."""
        return self.client.search_runs(
            [self.experiment_id(family)], filter_string=f"tags.`{TAG}digest` = '{digest}'",
            order_by=["attributes.start_time DESC"],
        )

    def claim(self, job: RunJob) -> tuple[Action, str]:
        """What to do with ``job``: ``("skip", id)`` if FINISHED, ``("resume", id)`` for an
        unfinished run with its digest, else ``("new", id)`` of a freshly created run."""
        runs = self.runs_with_digest(job.family, job.digest)
        for r in runs:
            if r.info.status == "FINISHED":
                return "skip", r.info.run_id
        if runs:
            return "resume", runs[0].info.run_id
        run = self.client.create_run(
            self.experiment_id(job.family), run_name=job.run_name,
            tags={TAG + "digest": job.digest, TAG + "variant": job.variant, TAG + "seed": str(job.seed)},
        )
        return "new", run.info.run_id

    def tracker(self, run_id: str) -> RunTracker:
        return RunTracker(self.uri, run_id)
