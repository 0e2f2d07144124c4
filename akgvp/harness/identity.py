"""What a run is and what it reads, as MLflow records it: its identity, tags, params and inputs.

- **Identity** (:func:`identify`, one rule; docs/harness.md, "Run identity"): the run's digest is
  the SHA-256 of the resolved config (:meth:`akgvp.rl.config.RunConfig.identity`, hashed by
  :func:`akgvp.spec.digest`) and the content of every file the run reads, listed once by
  :func:`run_inputs`: the feature store (every scene's manifest: scene digest, array sha256,
  compute mode fp32 / bf16), the knowledge graphs it opens (manifests with each ``.npz``'s sha256,
  M, epsilon), every episode list it uses (the list that selects checkpoints, ``val`` or
  ``val-seen`` for zero-shot, and the evaluation list) and the learned detector's weights file
  (:func:`data_identity` fingerprints them). A rebuilt graph, re-encoded features, a new episode
  list or another detector make a new run instead of reusing a stale FINISHED one.
- **Tags** (:func:`provenance_tags`, akgvp's own under :data:`TAG`): world, weights, profile,
  digest, the data identity, the compute environment (:mod:`akgvp.provenance`), the commit
  (:func:`git_commit`), the DVC md5s of the run's inputs, and MLflow's own ``mlflow.source.*``
  tags (:func:`source_tags`).
- **Params** (:func:`run_params`): the flattened resolved RunConfig plus the row it belongs to.
- **Inputs** (:func:`log_run_inputs`): every run logs the files of :func:`run_inputs` with
  ``MlflowClient.log_inputs`` (the client form of ``mlflow.log_input``): a ``MetaDataset`` whose
  digest is the DVC md5 of the folder when ``dvc.lock`` records it, else :func:`dir_digest`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import re
import subprocess
from pathlib import Path

import yaml

from ..io import json_or_empty
from ..machine import cpu_model
from ..provenance import environment_tags
from ..rl.config import RunConfig
from ..spec import RunJob, deep_merge, digest, flatten

TAG = "akgvp."
RANDOM_INIT_WARNING = "RANDOM-INIT ENCODER WEIGHTS: not the paper's pretrained encoder; numbers are not comparable to the paper"

#: Tracked paths that the pipeline itself rewrites while it runs; changes there are not "dirty".
#: ``params.yaml`` is the pipeline's parameters, which ``dvc exp run -S`` rewrites (DVC records them
#: with the experiment; every run logs its resolved config as params): not a change of the code.
PIPELINE_OUTPUTS = ("dvc.lock", "reports", "params.yaml")


def project_root() -> str:
    """The git work tree that tracks this package's code. Raises ``CalledProcessError`` outside a
    work tree, and when this code is an untracked copy inside another repository (that
    repository's HEAD says nothing about this code)."""
    here = Path(__file__).resolve()
    top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=here.parent, capture_output=True, text=True, check=True).stdout.strip()
    subprocess.run(["git", "ls-files", "--error-unmatch", "--", str(here)], cwd=top, capture_output=True, check=True)
    return top


def git_commit(cwd: str | Path | None = None) -> str:
    """``HEAD`` of the project (``+dirty`` when tracked files other than the pipeline's own
    outputs, :data:`PIPELINE_OUTPUTS`, have changes), or ``"unknown"``: outside a git work tree,
    and in a folder no file of which the work tree tracks (a copy of the project without its
    ``.git`` placed inside another repository). ``cwd`` None: the repository holding this
    package's code (:func:`project_root`), wherever the command was started from."""
    status = ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":(exclude){p}" for p in PIPELINE_OUTPUTS)]
    try:
        cwd = project_root() if cwd is None else cwd
        tracked = subprocess.run(["git", "ls-files", "--", "."], cwd=cwd, capture_output=True, text=True, check=True).stdout
        if not tracked.strip():
            return "unknown"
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


# ---------------------------------------------------------------------------------- identity

def _file_sha(path: Path) -> str:
    """sha256 of the file at ``path`` ("missing" if it cannot be read), hashed once per version of
    it in this process: a file is identified again by its inode, size and change times (every run
    of a matrix reads the same stores, graphs and lists; a table identifies its runs more than once)."""
    try:
        st = path.stat()
        return _sha_of(str(path), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    except OSError:
        return "missing"


@functools.lru_cache(maxsize=8192)
def _sha_of(path: str, ino: int, size: int, mtime_ns: int, ctime_ns: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _folder_manifests(folder: Path, pattern: str) -> dict[str, str]:
    return {str(p.relative_to(folder)): _file_sha(p) for p in sorted(folder.glob(pattern))} if folder.is_dir() else {}


def run_inputs(cfg: RunConfig) -> dict[str, Path]:
    """Every file or folder ``cfg``'s run reads, by role: ``features`` (the store), ``graphs``
    (the folder its navigator opens: ``+det-learned`` with the learned detector, ``zeroshot/``
    for zero-shot), ``episodes.<split>`` for each list it uses (the validation list that selects
    checkpoints and the evaluation list) and ``detector`` (the learned detector's weights file)."""
    from ..envs.episodes import SPLIT_FILES
    from ..rl.context import encoder_tag, graph_tag, run_paths, validation_split

    paths = run_paths(cfg)
    try:
        tag, gtag = encoder_tag(cfg), graph_tag(cfg)
    except Exception:  # a weights file that does not exist: the run reports it itself
        tag = gtag = f"{cfg.encoder.name}@{cfg.encoder.weights}"
    graphs = paths.graphs(gtag)
    out = {"features": paths.features(tag), "graphs": graphs / "zeroshot" if cfg.train.zero_shot else graphs}
    for split in sorted({validation_split(cfg), cfg.eval.episodes}):
        out[f"episodes.{split}"] = Path(paths.episodes) / SPLIT_FILES[split]
    if cfg.detector == "learned":
        from ..pretrain.detector import default_detector_weights

        out["detector"] = Path(cfg.detector_weights) if cfg.detector_weights else default_detector_weights(paths.base)
    return out


def data_identity(cfg: RunConfig) -> dict[str, str]:
    """``{name: value}`` of the data ``cfg`` reads (:func:`run_inputs`; ``"missing"`` where not
    built yet): ``features`` / ``graphs`` (sha256 over their manifests, which hold their arrays'
    sha256), ``episodes`` (over every list's bytes), ``detector`` (the weights file's sha256),
    ``features.compute`` (the scenes' compute modes), ``graph.zones`` and ``graph.epsilon`` (from
    the graph manifest)."""
    inputs = run_inputs(cfg)
    store, gdir = inputs["features"], inputs["graphs"]
    feats = _folder_manifests(store, "*/manifest.json") | _folder_manifests(store, "manifest.json")
    compute = sorted({str(json_or_empty(store / k).get("compute", "?")) for k in feats if k != "manifest.json"})
    cont = json_or_empty(gdir / "continuous" / "manifest.json")
    eps = {k.removeprefix("episodes."): _file_sha(v) for k, v in inputs.items() if k.startswith("episodes.")}

    def h(d: dict) -> str:
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest() if d else "missing"

    out = {"features": h(feats), "features.compute": ",".join(compute) or "missing", "graphs": h(_folder_manifests(gdir, "*/manifest.json")),
           "graph.zones": str(cont.get("zones", "missing")), "graph.epsilon": str(cont.get("epsilon", "missing")),
           "episodes": h(eps) if any(v != "missing" for v in eps.values()) else "missing"}
    if "detector" in inputs:
        out["detector"] = _file_sha(inputs["detector"])
    return out


def identify(job: RunJob) -> RunJob:
    """``job`` (a :class:`~akgvp.spec.RunJob`) with its digest covering the data it reads:
    sha256 of the RunConfig digest and :func:`data_identity` (the run's MLflow identity and folder).
    Idempotent: computed from ``job.cfg``, not from ``job.digest``."""
    data = data_identity(job.cfg)
    blob = json.dumps({"config": digest(job.cfg), "data": data}, sort_keys=True)
    return dataclasses.replace(job, digest=hashlib.sha256(blob.encode()).hexdigest())


#: What ``--deterministic`` pins in every run, so a rerun gives the same numbers: fp32 navigator compute, one intra-op thread,
#: torch's own products (``train.matmul: auto`` chooses by a timing).
DETERMINISTIC = {"train": {"bf16": False, "threads": 1, "matmul": "torch"}, "eval": {"bf16": False}}


def make_deterministic(job: RunJob) -> RunJob:
    """``job`` under the ``deterministic`` setting: :data:`DETERMINISTIC` applied to its RunConfig
    (digest recomputed), and its feature store required to be fp32-computed (``akgvp features
    build --deterministic``); a bf16 store is an :class:`~akgvp.errors.InputError` naming it."""
    from ..errors import InputError
    from ..rl.context import encoder_tag, run_paths

    cfg = RunConfig.model_validate(deep_merge(job.cfg.model_dump(mode="json"), DETERMINISTIC))
    compute = data_identity(cfg)["features.compute"]
    if compute not in ("fp32", "missing") and not compute.startswith("precomputed"):
        store = run_paths(cfg).features(encoder_tag(cfg))
        raise InputError(store, "compute", "features computed in fp32 under --deterministic "
                         "(rebuild them with `akgvp features build --deterministic`)", compute)
    return dataclasses.replace(job, cfg=cfg, digest=digest(cfg))


# -------------------------------------------------------------------------------------- tags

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
            det = learned_detector(cfg)
            tags[TAG + "detector_stamp"] = det.stamp
            tags[TAG + "detector_thresholds"] = det.meta.get("threshold_rule", "not recorded")
        except InputError as e:
            tags[TAG + "detector_stamp"] = f"unreadable: {e}"[:250]
    return tags


def _identity_tags(job: RunJob) -> dict[str, str]:
    """The config digest, the data the run reads (graph M / epsilon from its manifest, features'
    compute mode, digests) and the compute environment (:mod:`akgvp.provenance`)."""
    data = data_identity(job.cfg)
    return {"config_digest": digest(job.cfg), **{f"data.{k}": v for k, v in data.items()},
            "graph.zones": data["graph.zones"], "graph.epsilon": data["graph.epsilon"], **environment_tags(job.cfg)}


def input_paths(cfg: RunConfig) -> dict[str, Path]:
    """The data a run reads, by role: the episode folder and every input of
    :func:`run_inputs` (the one list the run identity hashes)."""
    from ..rl.context import run_paths

    return {"episodes": run_paths(cfg).episodes, **run_inputs(cfg)}


def _same_path(p: str, inputs: dict[str, Path]) -> bool:
    """The DVC output ``p`` is one of ``inputs`` or the folder holding one (a graphs folder holds
    the zero-shot graphs a run opens)."""
    out = Path(p).resolve()
    return any(out == q.resolve() or out in q.resolve().parents for q in inputs.values())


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
        tags["mlflow.source.git.branch"] = git("symbolic-ref", "--short", "-q", "HEAD")  # none when detached (dvc exp run)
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


# ---------------------------------------------------------------------------------------- inputs

def dir_digest(path: Path) -> str:
    """A cheap content digest of a data folder: SHA-256 over every file's relative name and size,
    and the full bytes of its JSON files (the manifests, which hold the arrays' own sha256)."""
    h = hashlib.sha256()
    files = sorted(p for p in Path(path).rglob("*") if p.is_file()) if Path(path).is_dir() else [Path(path)]
    for f in files:
        if not f.is_file():
            continue
        h.update(f"{f.relative_to(path) if f != Path(path) else f.name}\0{f.stat().st_size}\0".encode())
        if f.suffix == ".json" or f == Path(path):
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _digest(path: Path, dvc: dict[str, str]) -> str:
    for p, md5 in dvc.items():
        if Path(p).resolve() == path.resolve():
            return md5
    return dir_digest(path)


def run_datasets(cfg: RunConfig) -> list:
    """``DatasetInput``s of the run's inputs that exist on disk (context tag = their role)."""
    import warnings

    from mlflow.data.dataset_source_registry import resolve_dataset_source
    from mlflow.data.meta_dataset import MetaDataset
    from mlflow.entities import DatasetInput, InputTag

    from ..rl.context import validation_split

    paths, dvc = input_paths(cfg), dvc_hashes()
    lists = {"train_val": paths[f"episodes.{validation_split(cfg)}"], cfg.eval.episodes: paths[f"episodes.{cfg.eval.episodes}"]}
    roles = {**lists, **{k: v for k, v in paths.items() if not k.startswith("episodes")}}  # features, graphs, detector
    out = []
    for role, path in roles.items():
        if not path.exists():
            continue
        name = f"{cfg.world}/{cfg.profile}/{path.parent.name}/{path.name}"
        with warnings.catch_warnings():  # MLflow registers its local source twice and says so at every resolve
            warnings.filterwarnings("ignore", message="The specified dataset source can be interpreted in multiple ways")
            source = resolve_dataset_source(str(path.resolve()))
        ds = MetaDataset(source, name=name, digest=_digest(path, dvc))
        out.append(DatasetInput(ds._to_mlflow_entity(), tags=[InputTag("mlflow.data.context", role)]))
    return out


def log_run_inputs(client, run_id: str, cfg: RunConfig) -> None:
    """Log the run's datasets (a rerun logs the same name/digest again; MLflow keeps one). Two runs
    starting together on a new database both insert the same dataset rows: ``client`` is the
    harness's :class:`~akgvp.harness.tracking.SharedStoreClient`, which retries the loser."""
    datasets = run_datasets(cfg)
    if datasets:
        client.log_inputs(run_id, datasets=datasets)
