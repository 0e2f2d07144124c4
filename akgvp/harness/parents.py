"""Parent runs, as MLflow users expect them: the seeds of a row nested under one run.

One parent run per family x variant (``Table I | AKGVP (CI)``) with the seeds' runs nested under
it (``mlflow.parentRunId``); it holds ``test_SR_mean`` / ``test_SR_std`` ... over its FINISHED
seeds and the family's table files. A sweep's Optuna study is one parent run with its trials
nested. A seed run has exactly one parent, in its own experiment: a run that another family
reuses (Table III "CLIP, frozen" = Table I "AKGVP (CI)") stays nested under the family that
trained it, and the reusing parent names it by reference (tag ``akgvp.reused_runs``, its note
links each run), its mean ± std including it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..spec import RunJob
from .identity import TAG, source_tags
from .metrics import METRICS, final_metric, mean_std, metric_prefix
from .tracking import store_lock

PARENT_TAG = "mlflow.parentRunId"


def parent_key(jobs: list[RunJob]) -> str:
    """Identity of a family x variant group: the sorted digests of its runs."""
    return hashlib.sha256(json.dumps(sorted(j.digest for j in jobs)).encode()).hexdigest()[:16]


def group_jobs(jobs: list[RunJob]) -> dict[tuple[str, str], list[RunJob]]:
    """Jobs by (family, variant), in order of first appearance."""
    groups: dict[tuple[str, str], list[RunJob]] = {}
    for j in jobs:
        groups.setdefault((j.family, j.variant), []).append(j)
    return groups


def parent_run(tracking, family: str, name: str, key: str, tags: dict[str, str]) -> str:
    """Run id of the parent whose ``akgvp.parent_key`` is ``key`` (created if none). Search and
    create hold the store's ``parents`` lock: two runners ending one family together would
    otherwise both find none and create two."""
    exp = tracking.experiment_id(family)
    with store_lock(tracking.uri, "parents"):
        found = tracking.client.search_runs([exp], filter_string=f"tags.`{TAG}parent_key` = '{key}'", max_results=1)
        if found:
            return found[0].info.run_id
        run = tracking.client.create_run(exp, run_name=name, tags={TAG + "parent_key": key, TAG + "role": "parent", **tags})
        return run.info.run_id


def variant_parents(tracking, jobs: list[RunJob]) -> dict[tuple[str, str], str]:
    """The parent run of every family x variant of ``jobs`` (found or created)."""
    out = {}
    for (family, variant), group in group_jobs(jobs).items():
        j = group[0]
        tags = {TAG + "family": family, TAG + "variant": variant, TAG + "table": j.table, TAG + "profile": j.cfg.profile,
                TAG + "world": j.cfg.world, TAG + "seeds": ",".join(str(g.seed) for g in group), **source_tags(j)}
        out[family, variant] = parent_run(tracking, family, f"Table {j.table} | {variant}", parent_key(group), tags)
    return out


def nest(tracking, run_ids: list[str], parent_id: str) -> None:
    """Nest runs under ``parent_id`` (the tag MLflow's UI groups by)."""
    for rid in run_ids:
        tracking.client.set_tag(rid, PARENT_TAG, parent_id)


def summarize_parent(tracking, parent_id: str, child_ids: list[str]) -> dict[str, float]:
    """Mean and sample std (ddof=1) of the FINISHED children's test metrics onto the parent;
    the parent ends FINISHED when every child did, else stays RUNNING (some seed still to run)."""
    children = [tracking.client.get_run(r) for r in child_ids]
    done = [r for r in children if r.info.status == "FINISHED"]
    agg: dict[str, float] = {"n_seeds": float(len(done))}
    for m in METRICS:
        vals = [v for r in done if (v := final_metric(r.data.metrics, m)) is not None]
        if vals:
            mean, std = mean_std(vals)
            agg[f"test_{m}_mean"] = mean
            if len(vals) > 1:
                agg[f"test_{m}_std"] = std
    tracking.tracker(parent_id).log_metrics(agg, 0)
    if len(done) == len(children):
        tracking.client.set_terminated(parent_id, "FINISHED")
    else:
        tracking.client.update_run(parent_id, status="RUNNING")
    return agg


def fill_skipped_metrics(tracking, outcomes) -> None:
    """A skipped run's outcome gets the evaluation metrics its FINISHED MLflow run holds (so the
    run summary of a rerun that skips everything still states each run's numbers)."""
    for o in outcomes:
        if o.action == "skip" and not o.metrics:
            logged = tracking.client.get_run(o.run_id).data.metrics
            p = metric_prefix(o.job.cfg)
            o.metrics = {m: v for m in (*METRICS, "episodes") if (v := final_metric(logged, m, p)) is not None}


def refer(tracking, parent_id: str, reused: list, seeds: list[int]) -> None:
    """Name the runs a parent reuses from other families (``reused``: their MLflow runs): tag
    ``akgvp.reused_runs`` and a note with a link to each, and on each run ``akgvp.reused_by``."""
    lines = ["Seeds reused from another family (the same RunConfig x seed on the same data), nested there:", ""]
    for run, seed in zip(reused, seeds, strict=True):
        where = f"#/experiments/{run.info.experiment_id}/runs/{run.info.run_id}"
        lines.append(f"- seed {seed}: [{run.info.run_name}]({where})")
        by = {x for x in run.data.tags.get(TAG + "reused_by", "").split(",") if x} | {parent_id}
        tracking.client.set_tag(run.info.run_id, TAG + "reused_by", ",".join(sorted(by)))
    tracking.client.set_tag(parent_id, TAG + "reused_runs", ",".join(r.info.run_id for r in reused))
    tracking.client.set_tag(parent_id, "mlflow.note.content", "\n".join(lines))


def link_and_summarize(tracking, outcomes) -> dict[tuple[str, str], str]:
    """After a matrix: nest every run of a family (skipped ones too) under its family x variant
    parent, refer to the runs reused from other families (never re-parent them) and write the
    parents' mean ± std over both. Returns the parents' run ids."""
    fill_skipped_metrics(tracking, outcomes)
    parents = variant_parents(tracking, [o.job for o in outcomes])
    for key, parent_id in parents.items():
        group = [o for o in outcomes if (o.job.family, o.job.variant) == key and o.run_id]
        nest(tracking, [o.run_id for o in group if o.action != "reuse"], parent_id)
        reused = [o for o in group if o.action == "reuse"]
        if reused:
            refer(tracking, parent_id, [tracking.client.get_run(o.run_id) for o in reused], [o.job.seed for o in reused])
        summarize_parent(tracking, parent_id, [o.run_id for o in group])
    return parents


def study_parent(tracking, study, job: RunJob) -> str:
    """The parent run of an Optuna study (one per study name and storage), created if none."""
    tags = {TAG + "optuna_study": study.study_name, TAG + "profile": job.cfg.profile, TAG + "variant": job.variant.split(" trial ")[0]}
    return parent_run(tracking, job.family, f"Optuna study {study.study_name}", _study_key(study), tags)


def study_parent_id(tracking, study, family: str) -> str | None:
    found = tracking.client.search_runs([tracking.experiment_id(family)],
                                        filter_string=f"tags.`{TAG}parent_key` = '{_study_key(study)}'", max_results=1)
    return found[0].info.run_id if found else None


def _study_key(study) -> str:
    """One parent per study name in the sweep's experiment (a study continued later keeps it)."""
    return hashlib.sha256(f"optuna\0{study.study_name}".encode()).hexdigest()[:16]


def log_tables_to_parents(tracking, jobs: list[RunJob], files: list[Path]) -> int:
    """Log a family's table files (md, csv, tex, png, DVC metrics) to each of its variants'
    parent runs that exist (``tables/``); returns how many parents got them."""
    n = 0
    for (family, _), group in group_jobs(jobs).items():
        found = tracking.client.search_runs([tracking.experiment_id(family)],
                                            filter_string=f"tags.`{TAG}parent_key` = '{parent_key(group)}'", max_results=1)
        if found:
            for f in files:
                if Path(f).is_file():
                    tracking.client.log_artifact(found[0].info.run_id, str(f), "tables")
            n += 1
    return n


def nesting_problems(tracking) -> list[str]:
    """What breaks "one parent per seed run, in its own experiment" in the akgvp experiments of
    ``tracking``'s store: a run that is neither a parent nor nested, a ``mlflow.parentRunId`` that
    names no run, another experiment's run or a run that is not a parent, a parent name that
    appears twice in one experiment, and a parent with no run of its own nor a reused one. Empty
    when every seed and trial shows under exactly one expandable parent in the MLflow UI."""
    from mlflow.entities import ViewType

    problems = []
    for exp in tracking.client.search_experiments(filter_string="name LIKE 'akgvp-%'"):
        runs = tracking.client.search_runs([exp.experiment_id], run_view_type=ViewType.ACTIVE_ONLY, max_results=50000)
        by_id = {r.info.run_id: r for r in runs}
        parents = {rid for rid, r in by_id.items() if r.data.tags.get(TAG + "role") == "parent"}
        children: dict[str, int] = dict.fromkeys(parents, 0)
        for rid, r in by_id.items():
            if rid in parents:
                continue
            up = r.data.tags.get(PARENT_TAG)
            where = f"{exp.name}: run {r.info.run_name} ({rid})"
            if up is None:
                problems.append(f"{where} has no parent")
            elif up not in by_id:
                problems.append(f"{where}: parent {up} is not a run of this experiment")
            elif up not in parents:
                problems.append(f"{where}: parent {up} is not a parent run")
            else:
                children[up] += 1
        names = [by_id[p].info.run_name for p in parents]
        problems += [f"{exp.name}: {n!r} is {names.count(n)} parents" for n in sorted(set(names)) if names.count(n) > 1]
        problems += [f"{exp.name}: parent {by_id[p].info.run_name} ({p}) has no runs" for p, n in children.items()
                     if n == 0 and not by_id[p].data.tags.get(TAG + "reused_runs")]
    return sorted(problems)
