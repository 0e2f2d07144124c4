"""``akgvp spec check | run | tables | budget | paper-claims | figure3-report | sweep | wall-time``: the harness's commands."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import InputError
from ..fields import Epoch, Positive, Seed, arg
from ..rl.config import DETECTORS, ENCODER_SCALES
from ..spec import ExperimentSpec, RunJob, check, expand, with_overrides

DEFAULT_SPECS = ("experiments/main.yaml", "experiments/zeroshot.yaml", "ablations/pretraining.yaml", "ablations/components.yaml")


def _matrix_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", help="override the spec's profile (tiny | demo | paper-size)")
    p.add_argument("--world", help="override the spec's world (synthetic | thor | savn)")
    p.add_argument("--weights", help="CLIP RN50 weights (inworld | random-init | openai | pretrained | FILE; default: the spec's)")
    p.add_argument("--imagenet-weights", help="ImageNet RN50 weights (inworld | random-init | IMAGENET1K_V2 | pretrained | FILE; default: the spec's)")
    p.add_argument("--encoder-scale", choices=ENCODER_SCALES, help="encoder architecture scale of every run (default: the spec's, i.e. the profile's)")
    p.add_argument("--detector", choices=DETECTORS, help="what fills the detections of the detector-based navigators (RunConfig.detector)")
    p.add_argument("--seeds", type=arg(Seed), nargs="+", help="override the spec's seeds")
    p.add_argument("--variant", action="append", help="only this row (repeatable)")
    p.add_argument("--data-root", help="data root (default $AKGVP_DATA or ./data)")
    p.add_argument("--tracking-uri", help="MLflow tracking URI (default $MLFLOW_TRACKING_URI or sqlite:///mlflow.db)")
    p.add_argument("--deterministic", action="store_true",
                   help="fp32 navigator compute, 1 thread per run, fp32 features required (docs/harness.md, 'Deterministic')")


def load(path: str, args: argparse.Namespace) -> tuple[ExperimentSpec, list[RunJob]]:
    """Check the spec file, apply the command-line switches, expand it into runs."""
    from .identity import identify

    spec, _ = check(path)
    weights = {k: v for k, v in {"clip-rn50": args.weights, "imagenet-rn50": args.imagenet_weights}.items() if v}
    spec = with_overrides(spec, profile=args.profile, world=args.world, weights=weights, seeds=args.seeds,
                          variants=args.variant, data_root=args.data_root,
                          encoder_scale=args.encoder_scale, detector=args.detector, file=path)
    jobs = expand(spec, path)
    if getattr(args, "deterministic", False):
        from .identity import make_deterministic

        jobs = [make_deterministic(j) for j in jobs]
    return spec, [identify(j) for j in jobs]


def cmd_check(args: argparse.Namespace) -> int:
    for path in args.files:
        spec, jobs = check(path)
        print(f"{path}: OK — Table {spec.table} ({spec.family}), {len(spec.variants)} variants x "
              f"{len(spec.seeds)} seeds = {len(jobs)} runs, profile {spec.profile}, world {spec.world}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from .executors import die_with_parent
    from .runner import local_workers, run_jobs, write_summary

    if args.die_with_parent:
        die_with_parent()
    # the local workers first: their imports (torch, MLflow: ~4 s) run beside the specs' checks
    executor = local_workers(args.jobs) if args.executor == "local" else args.executor
    try:
        jobs = [j for f in args.files for j in load(f, args)[1]]
        outcomes = run_jobs(jobs, runs_root=args.runs_root, tracking_uri=args.tracking_uri, parallel=args.jobs,
                            executor=executor, address=args.address, show_progress=not args.no_progress)
    finally:
        if not isinstance(executor, str):
            executor.close()
    if args.summary:
        write_summary(args.summary, outcomes)
    failed = [o for o in outcomes if o.status == "failed"]
    for o in failed:
        print(f"akgvp: run failed: {o.job.run_name} ({o.run_id}): {o.error}", file=sys.stderr)
    counts = {s: sum(o.status == s for o in outcomes) for s in ("finished", "skipped", "failed")}
    reused = sum(o.action == "reuse" for o in outcomes)
    print(f"runs: {counts['finished']} finished, {counts['skipped']} skipped (already FINISHED"
          f"{f'; {reused} of them reused from another family' if reused else ''}), {counts['failed']} failed")
    _print_ui_hint(args.tracking_uri, sorted({j.family for j in jobs}))
    return 1 if failed else 0


def _print_ui_hint(uri: str | None, families: list[str]) -> None:
    """Where the runs are in the MLflow UI (its training-runs view, not the GenAI page)."""
    from .tracking import Tracking, ui_url

    t = Tracking(uri)
    served = t.uri.startswith(("http://", "https://"))
    print("MLflow UI:" if served else f"MLflow UI: mlflow ui --backend-store-uri {t.uri} --host 127.0.0.1, then")
    for family in families:
        print(f"  {ui_url(t.experiment_id(family), t.uri.rstrip('/') if served else 'http://127.0.0.1:5000')}  ({family})")


def cmd_tables(args: argparse.Namespace) -> int:
    from . import behaviour, budget, tables
    from .parents import log_tables_to_parents
    from .tracking import Tracking, default_tracking_uri

    uri = default_tracking_uri(args.tracking_uri)
    for path in args.files or DEFAULT_SPECS:
        spec, jobs = load(path, args)
        out = args.out or Path("reports") / spec.profile / "tables"
        files = tables.write(spec, jobs, uri, out) + tables.write_dvc(spec, jobs, uri, args.metrics_dir, args.plots_dir)
        files += behaviour.write(tables.build(spec, jobs, uri), out) + budget.write(spec, jobs, uri, out)
        for f in files:
            print(f)
        log_tables_to_parents(Tracking(uri), jobs, [f for f in files if f.suffix != ".csv" or f.parent == out])
    return 0


def cmd_budget(args: argparse.Namespace) -> int:
    from . import budget
    from .tracking import default_tracking_uri

    spec, jobs = load(args.file, args)
    for f in budget.write(spec, jobs, default_tracking_uri(args.tracking_uri), args.out):
        print(f)
    return 0


def cmd_paper_claims(args: argparse.Namespace) -> int:
    from . import paper_claims

    tables = args.tables or Path("reports") / args.profile / "tables"
    for f in paper_claims.write(tables, args.out or Path("reports") / args.profile):
        print(f)
    return 0


def cmd_figure3_report(args: argparse.Namespace) -> int:
    from .figure3_report import write_family
    from .tracking import default_tracking_uri

    uri = default_tracking_uri(args.tracking_uri)
    for path in args.files:
        spec, jobs = load(path, args)
        png, rrd = write_family(spec, jobs, uri, args.runs_root, args.out or Path("reports") / spec.profile, dpi=args.dpi)
        print(f"wrote {png}; its episodes side by side: rerun --bind 127.0.0.1 {rrd}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import sweep

    spec, _ = load(args.file, args)
    if not spec.sweep.params:
        raise InputError(args.file, "sweep.params", "at least one searchable hyperparameter", [])
    study = sweep(spec, args.file, args.trials, storage=args.storage, study_name=args.study_name,
                  tracking_uri=args.tracking_uri, runs_root=args.runs_root)
    done = [t for t in study.trials if t.value is not None]
    if done:
        print(f"best val {spec.sweep.objective} = {study.best_value:.4f} with {study.best_params}")
    print(f"trials: {len(study.trials)} in study {study.study_name}")
    _print_ui_hint(args.tracking_uri, [f"{spec.family}-sweep"])
    return 0


def cmd_wall_time(args: argparse.Namespace) -> int:
    from ..io import atomic_write_json
    from .identity import wall_time_record

    if args.since > time.time():
        raise InputError(None, "--since", "a start in the past (epoch seconds, `date +%s` before the command)", args.since)
    rec = wall_time_record(args.since, args.command)
    try:
        atomic_write_json(args.out, rec)
    except OSError as e:
        raise InputError(args.out, "--out", "a file path that can be written", e.strerror or str(e)) from None
    print(f"{args.command}: {rec['wall_min']} min on {rec['cpu']} ({rec['cores']} cores) -> {args.out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("spec", help="experiment specs")
    ss = p.add_subparsers(dest="spec_command", metavar="SPEC_COMMAND", required=True)
    c = ss.add_parser("check", help="validate spec files (errors name file, field path, expectation)")
    c.add_argument("files", nargs="+")
    c.set_defaults(func=cmd_check)

    r = sub.add_parser("run", help="run every variant x seed of specs (skips FINISHED, resumes killed runs)")
    r.add_argument("files", nargs="+")
    _matrix_args(r)
    r.add_argument("--jobs", "-j", type=arg(Positive), default=1, help="parallel runs (process pool size)")
    r.add_argument("--executor", choices=("local", "ray", "inline"), default="local")
    r.add_argument("--address", help="Ray cluster address (with --executor ray), e.g. ray://head:10001 or auto; default $RAY_ADDRESS, else a Ray of this machine on 127.0.0.1")
    r.add_argument("--runs-root", type=Path, default=Path("runs"))
    r.add_argument("--summary", type=Path, help="write a JSON summary of all runs here (atomic)")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--die-with-parent", action="store_true", help="exit when the parent process dies (kill -9 of dvc repro stops the runs too)")
    r.set_defaults(func=cmd_run)

    t = sub.add_parser("tables", help="write Tables I-IV (md, csv, tex, plots) from the MLflow runs")
    t.add_argument("files", nargs="*", help=f"spec files (default: {' '.join(DEFAULT_SPECS)})")
    _matrix_args(t)
    t.add_argument("--out", type=Path, help="table folder (default reports/<profile>/tables: a run at another profile never overwrites the committed demo tables)")
    t.add_argument("--metrics-dir", type=Path, help="also write <dir>/<family>.json: SR/SPL/DTS mean and std per row (DVC metrics)")
    t.add_argument("--plots-dir", type=Path, help="also write <dir>/<family>.csv: each row's validation curve, one line per validation, mean over seeds (DVC plots)")
    t.set_defaults(func=cmd_tables)

    b = sub.add_parser("budget", help="is each trained row's budget at the plateau of its validation curve? (reads validation, never test)")
    b.add_argument("file", help="spec file whose runs to read")
    _matrix_args(b)
    b.add_argument("--out", type=Path, required=True, help="folder of table<N>-<family>-budget.json and .png")
    b.set_defaults(func=cmd_budget)

    c = sub.add_parser("paper-claims", help="which of the paper's claims the tables support: claims.md and claims.json")
    c.add_argument("--profile", default="demo", help="reports/<profile>/ holds the tables and gets the report (default demo)")
    c.add_argument("--tables", type=Path, help="folder of the table CSVs (default reports/<profile>/tables)")
    c.add_argument("--out", type=Path, help="folder for claims.md and claims.json (default reports/<profile>)")
    c.set_defaults(func=cmd_paper_claims)

    f = sub.add_parser("figure3-report", help="the paper's Figure 3 from the tables' runs (four navigators, episodes by a fixed rule)")
    f.add_argument("files", nargs="*", default=["experiments/main.yaml", "experiments/zeroshot.yaml"],
                   help="specs whose runs are drawn (default: Table I's and Table II's)")
    _matrix_args(f)
    f.add_argument("--runs-root", type=Path, default=Path("runs"), help="where `akgvp run` put the run folders (default runs)")
    f.add_argument("--out", type=Path, help="folder of figure3.png / figure3-zeroshot.png (default reports/<profile>)")
    f.add_argument("--dpi", type=arg(Positive), default=110, help="PNG resolution (default 110)")
    f.set_defaults(func=cmd_figure3_report)

    m = sub.add_parser("wall-time", help="record how long a command took (make demo: reports/demo/make-demo.json)")
    m.add_argument("--since", type=arg(Epoch), required=True, help="start, epoch seconds (date +%%s), not in the future")
    m.add_argument("--command", default="make demo", help="what was timed")
    m.add_argument("--out", type=Path, required=True, help="JSON file to write")
    m.set_defaults(func=cmd_wall_time)

    w = sub.add_parser("sweep", help="Optuna over a spec's searchable hyperparameters (val SR)")
    w.add_argument("file")
    _matrix_args(w)
    w.add_argument("--trials", type=arg(Positive), default=10, help="Optuna trials (default 10)")
    w.add_argument("--storage", help="Optuna storage URL (default sqlite:///optuna.db; an RDB URL for many workers)")
    w.add_argument("--study-name")
    w.add_argument("--runs-root", type=Path, default=Path("runs"))
    w.set_defaults(func=cmd_sweep)
