"""``akgvp sweep``: Optuna over the hyperparameters a spec marks searchable, on val SR.

Each trial is one run (:func:`akgvp.harness.runner.run_one`) of the sweep's variant with the
spec's first seed, evaluated on the val episodes, and one MLflow run in the experiment
``akgvp-<family>-sweep``. The intermediate key (``sweep.intermediate``, e.g. ``val/SR``) of the
training log is reported to Optuna, and the median pruner stops hopeless trials (their MLflow run
ends KILLED, tagged pruned). Storage: sqlite ``optuna.db`` in the project, or any RDB URL so many
workers share one study.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..rl.config import RunConfig
from ..spec import ExperimentSpec, RunJob, SearchParam, deep_merge, digest, resolve, slug
from .artifacts import drop_local_copies
from .metrics import final_metric
from .parents import PARENT_TAG, study_parent
from .runner import Backend, run_one
from .tracking import RunTracker, Tracking


def default_storage(explicit: str | None = None) -> str:
    """``explicit``, else ``sqlite:///<cwd>/optuna.db``."""
    return explicit or f"sqlite:///{Path('optuna.db').resolve()}"


def value_at(cfg: RunConfig, path: str):
    """The value of ``cfg`` at the dotted ``path`` (``"train.lr"``); None where it holds none."""
    cur = cfg.model_dump(mode="json")
    for part in path.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def suggest(trial, p: SearchParam, base: RunConfig | None = None, file: str | Path | None = None):
    """One value of ``p`` from the trial (Optuna distributions by kind); a relative range is
    ``low`` .. ``high`` times ``base``'s value at ``p.path`` (``file``: the spec, named in errors)."""
    if p.kind == "categorical":
        return trial.suggest_categorical(p.path, p.choices)
    if p.kind == "int":
        return trial.suggest_int(p.path, int(p.low), int(p.high), log=p.log)
    low, high = p.low, p.high
    if p.relative:
        ref = None if base is None else value_at(base, p.path)
        if not isinstance(ref, int | float) or isinstance(ref, bool) or ref <= 0:
            raise InputError(file, f"sweep.params[{p.path}].relative", "a path whose resolved value is a number > 0", ref)
        low, high = low * ref, high * ref
    return trial.suggest_float(p.path, low, high, log=p.log)


def nested(path: str, value) -> dict:
    """``("train.lr", 1e-4) -> {"train": {"lr": 1e-4}}``."""
    out: dict = {}
    cur = out
    *head, last = path.split(".")
    for part in head:
        cur = cur.setdefault(part, {})
    cur[last] = value
    return out


def trial_config(base: RunConfig, values: dict) -> RunConfig:
    """``base`` with the sampled values, evaluated on the val episodes (never on test)."""
    data = base.model_dump(mode="json")
    for path, v in values.items():
        data = deep_merge(data, nested(path, v))
    data = deep_merge(data, {"eval": {"episodes": "val-seen" if base.train.zero_shot else "val"}})
    return RunConfig.model_validate(data)


def summarize_study(tracking: Tracking, study, spec: ExperimentSpec) -> None:
    """The study's parent run: best val objective and its parameters (after each invocation)."""
    from .parents import study_parent_id

    parent = study_parent_id(tracking, study, f"{spec.family}-sweep")
    if parent is None:
        return
    done = [t for t in study.trials if t.value is not None]
    metrics = {"n_trials": float(len(study.trials)), "n_complete": float(len(done))}
    if done:
        metrics[f"val_{spec.sweep.objective}_best"] = float(study.best_value)
        tracking.client.set_tag(parent, "akgvp.best_trial", str(study.best_trial.number))
        for k, v in study.best_params.items():
            tracking.client.set_tag(parent, f"akgvp.best.{k}", str(v))
    tracking.tracker(parent).log_metrics(metrics, len(study.trials))
    tracking.client.set_terminated(parent, "FINISHED")


class PruningTracker(RunTracker):
    """A RunTracker that also reports the intermediate metric to the trial and prunes."""

    def __init__(self, uri: str, run_id: str, trial, key: str):
        super().__init__(uri, run_id)
        self.trial, self.key = trial, key
        self.reported: set[int] = set()

    def log_metrics(self, metrics: dict[str, float], step: int = 0) -> None:
        import optuna

        super().log_metrics(metrics, step)
        # the final evaluation (val_SR of the best checkpoint) lands on the last step, already reported
        if self.key in metrics and int(step) not in self.reported:
            self.reported.add(int(step))
            self.trial.report(float(metrics[self.key]), int(step))
            if self.trial.should_prune():
                raise optuna.TrialPruned(f"{self.key}={metrics[self.key]} at step {step}")


def _objective(spec: ExperimentSpec, spec_path: Path, tracking: Tracking, runs_root: Path, backend: Backend | None):
    import optuna

    name = spec.sweep.variant or spec.variants[0].name
    variant = next(v for v in spec.variants if v.name == name)
    base = resolve(spec, spec_path, variant, spec.seeds[0])

    def objective(trial) -> float:
        cfg = trial_config(base, {p.path: suggest(trial, p, base, spec_path) for p in spec.sweep.params})
        d = digest(cfg)
        job = RunJob(f"{spec.family}-sweep", spec.table, f"{name} trial {trial.number}", cfg.seed, cfg, d)
        action, run_id = tracking.claim(job)
        if action == "skip":  # the same configuration already finished: reuse its number
            return final_metric(tracking.client.get_run(run_id).data.metrics, spec.sweep.objective, "val_")
        tracker = PruningTracker(tracking.uri, run_id, trial, spec.sweep.intermediate)
        tracker.start(job)
        tracking.client.set_tag(run_id, "akgvp.optuna_trial", str(trial.number))
        tracking.client.set_tag(run_id, PARENT_TAG, study_parent(tracking, trial.study, job))
        run_dir = runs_root / job.family / slug(name) / d[:12]
        try:
            metrics = run_one(cfg, run_dir, tracker, backend)
        except optuna.TrialPruned:
            tracking.client.set_tag(run_id, "akgvp.pruned", "true")
            tracker.finish("KILLED")
            raise
        except BaseException:
            tracker.finish("FAILED")
            raise
        tracker.finish("FINISHED")
        drop_local_copies(run_dir, tracking.client, run_id, tracking.uri)
        return float(metrics[spec.sweep.objective])

    return objective


def sweep(spec: ExperimentSpec, spec_path: str | Path, trials: int, *, storage: str | None = None,
          study_name: str | None = None, tracking_uri: str | None = None, runs_root: str | Path = "runs",
          backend: Backend | None = None):
    """Run ``trials`` more trials of the spec's sweep; returns the Optuna study."""
    import optuna

    name = spec.sweep.variant or spec.variants[0].name
    study = optuna.create_study(
        study_name=study_name or f"akgvp-{spec.family}-{slug(name)}-{spec.profile}",
        storage=default_storage(storage), direction="maximize", load_if_exists=True,
        sampler=optuna.samplers.TPESampler(seed=spec.seeds[0]),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=0),
    )
    objective = _objective(spec, Path(spec_path), Tracking(tracking_uri), Path(runs_root).resolve(), backend)
    try:
        study.optimize(objective, n_trials=trials, catch=())
    finally:
        summarize_study(Tracking(tracking_uri), study, spec)
    return study
