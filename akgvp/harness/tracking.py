"""MLflow tracking of the experiment matrix: one experiment per family, one run per variant x seed.

The tracking URI is ``--tracking-uri``, else ``$MLFLOW_TRACKING_URI``, else a sqlite file in the
project (``sqlite:///<cwd>/mlflow.db``; no server needed). A run is identified by the tag
``akgvp.digest`` (:func:`akgvp.spec.digest` of its resolved RunConfig): a FINISHED run with the
digest is skipped, a RUNNING / FAILED / KILLED one is continued (same MLflow run id), and a new
run is created only when none exists — so reruns never duplicate or lose runs.
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import yaml

from ..rl.config import RunConfig
from ..spec import RunJob, flatten

TAG = "akgvp."
Action = Literal["skip", "resume", "new"]
RANDOM_INIT_WARNING = "RANDOM-INIT ENCODER WEIGHTS: not the paper's pretrained encoder; numbers are not comparable to the paper"


def default_tracking_uri(explicit: str | None = None) -> str:
    """``explicit``, else ``$MLFLOW_TRACKING_URI``, else ``sqlite:///<cwd>/mlflow.db``."""
    return explicit or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path('mlflow.db').resolve()}"


def experiment_name(family: str) -> str:
    """MLflow experiment of a family: ``"akgvp-main"``."""
    return f"akgvp-{family}"


#: Tracked paths that the pipeline itself rewrites while it runs; changes there are not "dirty".
PIPELINE_OUTPUTS = ("dvc.lock", "reports")


def git_commit(cwd: str | Path = ".") -> str:
    """``HEAD`` of the project (``+dirty`` when tracked files other than the pipeline's own
    outputs, :data:`PIPELINE_OUTPUTS`, have changes), or ``"unknown"``."""
    status = ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":(exclude){p}" for p in PIPELINE_OUTPUTS)]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(status, cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def dvc_hashes(lock: str | Path = "dvc.lock") -> dict[str, str]:
    """``{out path: md5}`` of every stage output recorded in ``dvc.lock`` (empty without one)."""
    lock = Path(lock)
    if not lock.is_file():
        return {}
    data = yaml.safe_load(lock.read_text()) or {}
    out: dict[str, str] = {}
    for stage in (data.get("stages") or {}).values():
        for o in stage.get("outs") or []:
            if "md5" in o:
                out[str(o["path"])] = str(o["md5"])
    return out


def tag_key(text: str) -> str:
    """``text`` with the characters MLflow refuses in keys replaced by ``_`` (``@`` in tags)."""
    return re.sub(r"[^A-Za-z0-9_\-. :/]", "_", text)


def weights_stamp(cfg: RunConfig) -> str:
    """The encoder tag that names the run's feature store and graphs, stamp included
    (``clip-rn50@random-init``, ``clip-rn50@openai``, ``..@file-<sha>``; the store's rule)."""
    from ..errors import InputError
    from ..rl.context import encoder_tag

    try:
        return encoder_tag(cfg)
    except (InputError, KeyError):
        return f"{cfg.encoder.name}@{cfg.encoder.weights}"


def provenance_tags(job: RunJob) -> dict[str, str]:
    """Tags that say where a run came from (world, weights, profile, digest, commit, data)."""
    cfg = job.cfg
    tags = {
        "world": cfg.world, "profile": cfg.profile, "family": job.family, "table": job.table,
        "variant": job.variant, "seed": str(job.seed), "digest": job.digest,
        "encoder": cfg.encoder.name, "weights": cfg.encoder.weights, "weights_stamp": weights_stamp(cfg),
        "encoder_scale": cfg.encoder.resolved_scale(cfg.profile), "detector": cfg.detector,
        "navigator": cfg.navigator.name, "git_commit": git_commit(),
        "budget_steps": str(cfg.train.total_steps),
    }
    tags = {TAG + k: v for k, v in tags.items()}
    tags.update({f"{TAG}dvc.{tag_key(p)}": h for p, h in dvc_hashes().items()})
    if cfg.encoder.weights == "random-init":
        tags[TAG + "warning"] = RANDOM_INIT_WARNING
    if cfg.detector == "learned":
        from ..errors import InputError
        from ..rl.context import learned_detector

        try:
            tags[TAG + "detector_stamp"] = learned_detector(cfg).stamp
        except InputError as e:
            tags[TAG + "detector_stamp"] = f"unreadable: {e}"[:250]
    return tags


def run_params(job: RunJob) -> dict[str, str]:
    """MLflow params = the flattened resolved RunConfig plus the row it belongs to."""
    flat = flatten(job.cfg.model_dump(mode="json"))
    flat.update({"family": job.family, "variant": job.variant})
    return {k: str(v)[:6000] for k, v in flat.items()}


@dataclass
class RunTracker:
    """Logging into one MLflow run, by id (safe from any process)."""

    uri: str
    run_id: str

    @property
    def client(self):
        from mlflow.tracking import MlflowClient

        return MlflowClient(self.uri)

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
        """Mark the run RUNNING and (re)write its params and tags (identical values on resume)."""
        from mlflow.entities import Param, RunTag

        c = self.client
        c.update_run(self.run_id, status="RUNNING")
        c.log_batch(self.run_id, params=[Param(k, v) for k, v in run_params(job).items()],
                    tags=[RunTag(k, v) for k, v in provenance_tags(job).items()])

    def finish(self, status: str = "FINISHED") -> None:
        self.client.set_terminated(self.run_id, status)


class Tracking:
    """The matrix's view of MLflow: experiments per family, runs by digest."""

    def __init__(self, uri: str | None = None):
        from mlflow.tracking import MlflowClient

        self.uri = default_tracking_uri(uri)
        self.client = MlflowClient(self.uri)

    def experiment_id(self, family: str) -> str:
        name = experiment_name(family)
        exp = self.client.get_experiment_by_name(name)
        if exp is not None:
            return exp.experiment_id
        try:
            return self.client.create_experiment(name, artifact_location=self._artifact_location(name))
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
