"""The paper's Figure 3 from the runs of the tables (``akgvp figure3-report``, DVC stage ``figure3``).

What it shows, fixed by rule (never picked by hand or by outcome):

- **navigators**: the paper's four, :data:`FIGURE3_ROWS` (AKGVP (CI), AKGVP (Base), L-sTDE,
  Baseline), one column each;
- **runs**: their FINISHED runs at the spec's **first seed**, Table I's (general episodes, the
  ``test`` list) for ``figure3.png`` and Table II's (zero-shot, ``zeroshot-test``) for
  ``figure3-zeroshot.png``, resolved from the same spec, switches and MLflow database as the
  family stages, so the runs are the tables' runs;
- **episodes**: :func:`akgvp.harness.recordings.figure3_episodes`, the first episode of each of
  kitchen, living room and bedroom in that list, one row each — the episodes every evaluated run
  recorded to Rerun and logged to MLflow (``rerun/<list>-ep<i>-<j>-<k>.rrd``).

Each figure's header states the rule, the runs' commit (MLflow tag ``akgvp.git_commit``), the
weights, the detector and the budgets. The side-by-side Rerun recording of the same episodes goes
to ``<runs-root>/figure3/<profile>-<family>.rrd`` and to MLflow, under ``rerun/figure3/`` of the
AKGVP (CI) run shown.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..spec import ExperimentSpec, RunJob
from .recordings import FIGURE3_RULE, record_episodes

#: Table row -> column label, in the figure's column order.
FIGURE3_ROWS: dict[str, str] = {"AKGVP (CI)": "AKGVP-CI", "AKGVP (Base)": "AKGVP-Base", "L-sTDE": "L-sTDE", "Baseline": "Baseline"}
#: Family -> (output file name, what its episodes are).
FIGURES: dict[str, tuple[str, str]] = {"main": ("figure3.png", "general navigation (Table I runs)"),
                                       "zeroshot": ("figure3-zeroshot.png", "zero-shot navigation (Table II runs)")}


@dataclass(frozen=True)
class Shown:
    """One navigator of the figure: its job, MLflow run id and the commit it ran at."""

    job: RunJob
    run_id: str
    commit: str


def shown_runs(spec: ExperimentSpec, jobs: list[RunJob], uri: str) -> list[Shown]:
    """The four navigators' FINISHED runs at the spec's first seed (InputError naming the row when one is missing)."""
    from .identity import TAG
    from .tables import load_runs

    seed = spec.seeds[0]
    wanted = {j.variant: j for j in jobs if j.seed == seed and j.variant in FIGURE3_ROWS}
    runs = load_runs(uri, spec, list(wanted.values()))
    by_digest = {d: r for d, r in zip(runs.get(f"tags.{TAG}digest", []), runs.to_dict("records"), strict=True)}
    out = []
    for row in FIGURE3_ROWS:
        job = wanted.get(row)
        run = by_digest.get(job.digest) if job else None
        if run is None:
            raise InputError(uri, f"Table {spec.table} | {row} | seed {seed}",
                             f"a FINISHED run of family {spec.family} (run its stage: `dvc repro family@{spec.family}`)", "none")
        out.append(Shown(job, run["run_id"], str(run.get(f"tags.{TAG}git_commit") or "?")))
    return out


def run_folder(job: RunJob, runs_root: Path) -> Path:
    """The job's folder, or the folder of the family the runner reused its digest from."""
    own = job.run_dir(runs_root)
    if own.is_dir():
        return own
    return next(iter(sorted(Path(runs_root).glob(f"*/*/{own.name}"))), own)


def _resolve(shown: list[Shown], runs_root: Path):
    from ..rl.checkpoint import resolve_checkpoint
    from ..viz.runs import Run

    runs = []
    for s in shown:
        folder = run_folder(s.job, runs_root)
        if not folder.is_dir():
            raise InputError(folder, "run folder", f"the folder of {s.job.run_name} (is --runs-root the family stage's?)", "missing")
        runs.append(Run(resolve_checkpoint(folder / "checkpoints" / "best.pt"), s.job.cfg, FIGURE3_ROWS[s.job.variant]))
    return runs


def replayed_as_counted(groups, run_dirs: list[Path]) -> bool:
    """Whether every replayed trace took the actions the run's own evaluation counted
    (``<run>/eval/episodes.csv``); False when a CSV is missing."""
    import csv

    counted = {}
    for folder, label in zip(run_dirs, FIGURE3_ROWS.values(), strict=True):
        file = folder / "eval" / "episodes.csv"
        if not file.is_file():
            return False
        with file.open() as f:
            counted[label] = {int(r["episode"]): r["actions"] for r in csv.DictReader(f)}
    return all(" ".join(map(str, tr.actions)) == counted[label].get(g.episode) for g in groups for label, tr in g.traces.items())


def header(spec: ExperimentSpec, shown: list[Shown], episodes: tuple[int, ...], what: str) -> str:
    """The figure's provenance header: what, the rule, episodes, the runs' commit, weights, detector, budgets."""
    from ..rl.context import encoder_tag

    cfg = shown[0].job.cfg
    tags = sorted({encoder_tag(s.job.cfg) for s in shown})
    loud = " — RANDOM-INIT ENCODER WEIGHTS" if any(t.endswith("@random-init") for t in tags) else ""
    commits = ", ".join(sorted({s.commit for s in shown}))
    budget = ", ".join(f"{FIGURE3_ROWS[s.job.variant]} {s.job.cfg.train.total_steps:,}" for s in shown)
    return (f"Figure 3, {what}: world {cfg.world} / {cfg.profile}, list {cfg.eval.episodes}, {FIGURE3_RULE} "
            f"(seed {spec.seeds[0]}; episodes {', '.join(map(str, episodes))})\n"
            f"runs' commit {commits} · encoder {', '.join(tags)}{loud} · detector {cfg.detector} · training steps: {budget}")


def write_family(spec: ExperimentSpec, jobs: list[RunJob], uri: str, runs_root: Path, out_dir: Path, dpi: int = 110) -> list[Path]:
    """``<out_dir>/<figure>.png`` of one family, and its side-by-side ``.rrd`` (local and in MLflow)."""
    from ..viz.cli import _record, collect_groups
    from ..viz.figure3 import write_figure3
    from .tracking import RunTracker

    name, what = FIGURES[spec.family]
    shown = shown_runs(spec, jobs, uri)
    runs = _resolve(shown, runs_root)
    episodes = record_episodes(runs[0].cfg)
    if not episodes:
        raise InputError(runs[0].cfg.eval.episodes, "episodes", "an evaluation list with kitchen, living-room or bedroom episodes", "none")
    groups = collect_groups(runs, list(episodes), None, only=True)  # the chosen episodes alone: seconds, not minutes
    if replayed_as_counted(groups, [run_folder(s.job, runs_root) for s in shown]):
        print(f"{spec.family}: episodes {list(episodes)} replayed alone took the actions each run's evaluation counted")
    else:
        print(f"{spec.family}: a replayed episode differs from its run's episodes.csv: evaluating the whole list")
        groups = collect_groups(runs, list(episodes), None)  # the whole list, exactly as the run's evaluation
    png = write_figure3(out_dir / name, groups, [r.label for r in runs], dpi=dpi, provenance=header(spec, shown, episodes, what))
    rrd = runs_root / "figure3" / f"{spec.profile}-{spec.family}.rrd"
    _record(rrd, groups, 75)
    RunTracker(uri, shown[0].run_id).log_artifact(rrd, "rerun/figure3")
    return [png, rrd]
