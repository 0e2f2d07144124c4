"""``akgvp viz`` (Rerun recordings of chosen episodes, one run or several side by side) and
``akgvp figure3`` (the paper's Figure 3 as a PNG)."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError
from ..fields import Index, Positive, arg
from ..io import expect_path

if TYPE_CHECKING:  # rerun, matplotlib and torch load only when a command runs
    from .compare import EpisodeGroup
    from .runs import Run

SPLITS = ("test", "val", "zeroshot-test", "val-seen")


def _unique_labels(runs: list[Run]) -> list[Run]:
    """Make labels distinct (``hoz``, ``hoz-2``) so every run gets its own entity root / column."""
    from .runs import Run

    seen: dict[str, int] = {}
    out = []
    for r in runs:
        n = seen[r.label] = seen.get(r.label, 0) + 1
        out.append(r if n == 1 else Run(r.checkpoint, r.cfg, f"{r.label}-{n}"))
    return out


def _resolve(paths: list[str], labels: list[str] | None, config: str | None) -> list[Run]:
    if labels and len(labels) != len(paths):
        raise InputError(None, "--labels", f"{len(paths)} labels, one per run", len(labels))
    from .runs import resolve_run

    runs = [resolve_run(p, config if i == 0 else None, labels[i] if labels else None) for i, p in enumerate(paths)]
    return _unique_labels(runs)


def _check_episodes(episodes: list[int]) -> list[int]:
    if not episodes or min(episodes) < 0:
        raise InputError(None, "--episodes", "one or more episode indices >= 0", episodes)
    return list(dict.fromkeys(episodes))


def collect_groups(runs: list[Run], episodes: list[int], split: str | None, only: bool = False) -> list[EpisodeGroup]:
    """Evaluate every run (progress bar; ``only``: on the chosen episodes alone) and group the
    chosen episodes' traces per episode."""
    from rich.progress import Progress

    from .compare import EpisodeGroup
    from .runs import episode_contexts, run_traces, run_zones

    per_run = {}
    with Progress(transient=True) as bar, tempfile.TemporaryDirectory(prefix="akgvp-viz-") as tmp:
        task = bar.add_task("evaluating runs", total=len(runs))
        for r in runs:
            bar.update(task, description=f"evaluating {r.label}")
            per_run[r.label] = run_traces(r, episodes, Path(tmp) / r.label, split, only)
            bar.advance(task)
    first = per_run[runs[0].label]
    contexts = episode_contexts(runs[0].cfg, [first[e].scene for e in episodes])
    zones = run_zones(runs, contexts)
    return [EpisodeGroup(e, contexts[first[e].scene], {r.label: per_run[r.label][e] for r in runs}, zones[first[e].scene])
            for e in episodes]


def _record(out: Path, groups: list[EpisodeGroup], quality: int):
    """Write the side-by-side recording with a progress bar over the traces."""
    from rich.progress import Progress

    from .compare import write_comparison

    with Progress(transient=True) as bar:
        task = bar.add_task(f"recording {out.name}", total=sum(len(g.traces) for g in groups))
        return write_comparison(out, groups, jpeg_quality=quality, progress=lambda _item: bar.advance(task))


def _default_rrd(run_path: Path, split: str, episodes: list[int]) -> Path:
    base = run_path if run_path.is_dir() else run_path.parent
    if base.name == "checkpoints":  # <run>/checkpoints/best.pt -> <run>
        base = base.parent
    return base / "eval" / "rerun" / f"{split}-ep{'-'.join(map(str, episodes))}.rrd"


def _log_mlflow(path: Path, run_id: str | None, uri: str | None) -> None:
    if run_id:
        from ..harness.tracking import RunTracker, default_tracking_uri

        RunTracker(default_tracking_uri(uri), run_id).log_artifact(path, "rerun")


def _check_quality(q: int) -> int:
    if not 1 <= q <= 95:
        raise InputError(None, "--jpeg-quality", "an integer in 1..95", q)
    return q


def cmd_viz(args: argparse.Namespace) -> int:
    episodes, _ = _check_episodes(args.episodes), _check_quality(args.jpeg_quality)
    runs = _resolve([args.run, *(args.compare or [])], args.labels, args.config)
    split = args.split or runs[0].cfg.eval.episodes
    out = Path(args.out) if args.out else _default_rrd(Path(args.run), split, episodes)
    expect_path(out, "--out", "out-file", "a .rrd file to write")
    groups = collect_groups(runs, episodes, args.split)
    stats = _record(out, groups, args.jpeg_quality)
    _log_mlflow(out, args.mlflow_run, args.tracking_uri)
    print(f"wrote {out}: {stats.bytes} bytes, {stats.steps} steps, {stats.bytes_per_step:.0f} bytes/step "
          f"(JPEG frames {stats.frame_bytes / max(stats.steps, 1):.0f} bytes/step); open with: rerun --bind 127.0.0.1 {out}")
    return 0


def _provenance(runs: list[Run]) -> str:
    """Header line: world/profile, encoder tags (random-init stamped loudly), budgets, seeds, commit."""
    from ..harness.identity import git_commit
    from ..rl.context import encoder_tag

    cfg = runs[0].cfg
    tags = sorted({encoder_tag(r.cfg) for r in runs})
    loud = " — RANDOM-INIT ENCODER WEIGHTS" if any(t.endswith("@random-init") for t in tags) else ""
    budget = ", ".join(f"{r.label} {r.cfg.train.total_steps:,} steps seed {r.cfg.seed}" for r in runs)
    return (f"world {cfg.world} / {cfg.profile} · encoder {', '.join(tags)}{loud}\n"
            f"training: {budget} · commit {git_commit()[:12]}")


def cmd_figure3(args: argparse.Namespace) -> int:
    episodes, _ = _check_episodes(args.episodes), _check_quality(args.jpeg_quality)
    for flag, path in (("--out", args.out), ("--rrd", args.rrd)):
        if path:
            expect_path(path, flag, "out-file", "a file to write")
    runs = _resolve(args.runs, args.labels, args.config)
    groups = collect_groups(runs, episodes, args.split)
    from .figure3 import write_figure3

    path = write_figure3(args.out, groups, [r.label for r in runs], dpi=args.dpi, provenance=_provenance(runs))
    if args.rrd:
        _record(Path(args.rrd), groups, args.jpeg_quality)
    print(f"wrote {path}" + (f" and {args.rrd}" if args.rrd else ""))
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=arg(Index), nargs="+", required=True, metavar="I", help="indices into the fixed episode list")
    p.add_argument("--split", choices=SPLITS, default=None, help="episode list (default: the run config's eval.episodes)")
    p.add_argument("--labels", nargs="+", default=None, help="display names, one per run (default: navigator names)")
    p.add_argument("--config", default=None, help="run config of the first run when it is not beside the checkpoint")
    p.add_argument("--jpeg-quality", type=arg(Positive), default=75, help="JPEG quality of recorded frames (default 75)")


def register(sub) -> None:
    p = sub.add_parser("viz", help="record chosen episodes of a run (or several side by side) to a Rerun .rrd")
    p.add_argument("run", metavar="RUN_OR_CHECKPOINT")
    _common(p)
    p.add_argument("--compare", nargs="+", metavar="RUN", default=None, help="more runs shown side by side on the same episodes")
    p.add_argument("--out", default=None, help="output .rrd (default <run>/eval/rerun/<split>-ep<i>-....rrd)")
    p.add_argument("--mlflow-run", default=None, help="MLflow run id to log the .rrd to as an artifact (rerun/)")
    p.add_argument("--tracking-uri", default=None, help="MLflow tracking URI (default $MLFLOW_TRACKING_URI or ./mlflow.db)")
    p.set_defaults(func=cmd_viz)
    f = sub.add_parser("figure3", help="the paper's Figure 3: trajectories of several runs on the same test episodes (PNG)")
    f.add_argument("runs", nargs="+", metavar="RUN_OR_CHECKPOINT")
    _common(f)
    f.add_argument("--out", default="figure3.png", help="output PNG (default ./figure3.png; the pipeline's is reports/<profile>/figure3.png, `akgvp figure3-report`)")
    f.add_argument("--rrd", default=None, help="also write the side-by-side Rerun recording here")
    f.add_argument("--dpi", type=arg(Positive), default=150, help="PNG resolution (default 150)")
    f.set_defaults(func=cmd_figure3)
