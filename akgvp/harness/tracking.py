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
#: The experiment tag of the MLflow 3 UI's experiment kind (its value for training runs:
#: ``custom_model_development``). MLflow 3.18's UI reads it only when its workflow switch is off,
#: and the build hard-codes the switch on, so the view comes from :data:`UI_TRAINING_VIEW` or the
#: browser's remembered choice instead (docs/harness.md, "MLflow"); older 3.x UIs read the tag.
EXPERIMENT_KIND, KIND_TRAINING = "mlflow.experimentKind", "custom_model_development"
#: The URL query that opens the MLflow 3.18 UI on its training-runs view whatever the browser
#: last chose (the UI's ``workflowType`` URL parameter wins over its localStorage).
UI_TRAINING_VIEW = "workflowType=machine_learning"
RANDOM_INIT_WARNING = "RANDOM-INIT ENCODER WEIGHTS: not the paper's pretrained encoder; numbers are not comparable to the paper"


def default_tracking_uri(explicit: str | None = None) -> str:
    """``explicit``, else ``$MLFLOW_TRACKING_URI``, else ``sqlite:///<cwd>/mlflow.db``."""
    return explicit or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path('mlflow.db').resolve()}"


def ui_url(experiment_id: str, base: str = "http://127.0.0.1:5000") -> str:
    """The experiment's training-runs view in the MLflow UI at ``base``."""
    return f"{base}/#/experiments/{experiment_id}/runs?{UI_TRAINING_VIEW}"


def experiment_name(family: str) -> str:
    """MLflow experiment of a family: ``"akgvp-main"``."""
    return f"akgvp-{family}"


#: Tracked paths that the pipeline itself rewrites while it runs; changes there are not "dirty".
PIPELINE_OUTPUTS = ("dvc.lock", "reports")


def project_root() -> str:
    """The git work tree holding this package's code (raises ``CalledProcessError`` outside one)."""
    here = Path(__file__).resolve().parent
    return subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=here, capture_output=True, text=True, check=True).stdout.strip()


def git_commit(cwd: str | Path | None = None) -> str:
    """``HEAD`` of the project (``+dirty`` when tracked files other than the pipeline's own
    outputs, :data:`PIPELINE_OUTPUTS`, have changes), or ``"unknown"``. ``cwd`` None: the
    repository holding this package's code, wherever the command was started from."""
    status = ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":(exclude){p}" for p in PIPELINE_OUTPUTS)]
    try:
        cwd = project_root() if cwd is None else cwd
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(status, cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")



def wall_time_record(since: float, command: str, now: float | None = None) -> dict:
    """What ``make demo`` writes when it ends (``akgvp wall-time``): how long ``command`` took
    since the epoch second ``since``, on which CPU, at which commit of the checkout it ran in
    (:func:`git_commit`: ``+dirty`` for changes other than :data:`PIPELINE_OUTPUTS`), with the
    load average at the end (other jobs on the machine slow it)."""
    import time
    from datetime import UTC, datetime

    from ..provenance import cpu_model

    now = time.time() if now is None else now
    iso = lambda t: datetime.fromtimestamp(t, UTC).isoformat(timespec="seconds")  # noqa: E731
    return {"command": command, "started": iso(since), "finished": iso(now), "wall_s": round(now - since, 1),
            "wall_min": round((now - since) / 60, 1), "cpu": cpu_model(), "cores": os.cpu_count(),
            "load_avg_at_end": [round(x, 2) for x in os.getloadavg()], "commit": git_commit(Path.cwd())}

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
    (``clip-rn50@random-init``, ``clip-rn50@openai``, ``..@file-<sha>``; the store's rule), and for
    ``inworld`` the file's own stamp: ``clip-rn50-tiny@inworld (inworld:demo-64px:s300:45cd7d2fc453)``."""
    from ..errors import InputError
    from ..rl.context import encoder_tag, inworld_stamp

    try:
        tag, stamp = encoder_tag(cfg), inworld_stamp(cfg)
        return tag if stamp is None else f"{tag} ({stamp})"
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
    tags.update(_identity_tags(job))
    tags = {TAG + k: v for k, v in tags.items()}
    inputs = input_paths(cfg)
    tags.update({f"{TAG}dvc.{tag_key(p)}": h for p, h in dvc_hashes().items() if _same_path(p, inputs)})
    tags.update(source_tags(job))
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


def _identity_tags(job: RunJob) -> dict[str, str]:
    """The config digest, the data the run reads (graph M / epsilon from its manifest, features'
    compute mode, digests) and the compute environment (:mod:`akgvp.provenance`)."""
    from ..provenance import data_identity, environment_tags
    from ..spec import digest

    data = data_identity(job.cfg)
    return {"config_digest": digest(job.cfg), **{f"data.{k}": v for k, v in data.items()},
            "graph.zones": data["graph.zones"], "graph.epsilon": data["graph.epsilon"], **environment_tags(job.cfg)}


def input_paths(cfg: RunConfig) -> dict[str, Path]:
    """The data a run reads, by role: the episode lists, the feature store and the graphs."""
    from ..envs.episodes import SPLIT_FILES
    from ..rl.context import encoder_tag, graph_tag, run_paths

    paths = run_paths(cfg)
    return {"episodes": paths.episodes, "features": paths.features(encoder_tag(cfg)), "graphs": paths.graphs(graph_tag(cfg)),
            "eval_episodes": paths.episodes / SPLIT_FILES[cfg.eval.episodes]}


def _same_path(p: str, inputs: dict[str, Path]) -> bool:
    return any(Path(p).resolve() == q.resolve() for q in inputs.values())


def source_tags(job: RunJob, cwd: str | Path | None = None) -> dict[str, str]:
    """MLflow's standard tags (``mlflow.source.*``, ``mlflow.user``) and the DVC experiment
    (``$DVC_EXP_NAME``, ``$DVC_EXP_BASELINE_REV``, set by ``dvc exp run``) the run ran under."""
    import getpass

    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=project_root() if cwd is None else cwd, capture_output=True, text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return ""

    tags = {"mlflow.source.type": "LOCAL", "mlflow.source.name": f"akgvp run ({job.family}, Table {job.table})",
            "mlflow.user": os.environ.get("USER") or getpass.getuser()}
    head = git("rev-parse", "HEAD")
    if head:
        tags["mlflow.source.git.commit"] = head
        tags["mlflow.source.git.branch"] = git("rev-parse", "--abbrev-ref", "HEAD")
        url = git("config", "--get", "remote.origin.url")
        if url:
            tags["mlflow.source.git.repoURL"] = url
    for env, key in (("DVC_EXP_NAME", "dvc.exp_name"), ("DVC_EXP_BASELINE_REV", "dvc.exp_baseline_rev")):
        if os.environ.get(env):
            tags[TAG + key] = os.environ[env]
    return {k: v for k, v in tags.items() if v}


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
        from .parents import log_run_inputs

        log_run_inputs(c, self.run_id, job.cfg)

    def finish(self, status: str = "FINISHED") -> None:
        self.client.set_terminated(self.run_id, status)


class Tracking:
    """The matrix's view of MLflow: experiments per family, runs by digest."""

    def __init__(self, uri: str | None = None):
        from mlflow.tracking import MlflowClient

        from .leases import serialized_init

        self.uri = default_tracking_uri(uri)
        self.client = serialized_init(self.uri, lambda: MlflowClient(self.uri))  # migrates a new db

    def experiment_id(self, family: str) -> str:
        name = experiment_name(family)
        exp = self.client.get_experiment_by_name(name)
        if exp is not None:
            if exp.tags.get(EXPERIMENT_KIND) != KIND_TRAINING:  # made by an older akgvp
                self.client.set_experiment_tag(exp.experiment_id, EXPERIMENT_KIND, KIND_TRAINING)
            return exp.experiment_id
        try:
            return self.client.create_experiment(name, artifact_location=self._artifact_location(name),
                                                 tags={EXPERIMENT_KIND: KIND_TRAINING})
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
