"""Is each row's training budget at the plateau of its learning curve? Read from the family's own runs.

``table<N>-<family>-budget.json`` and ``-budget.png``: per trained row and seed, the validation
curve (val SR at every validation, from MLflow), and the rule: a budget is at the plateau when, on
every seed, the last two validations agree within :data:`PLATEAU` (3 points of SR) on at least
:data:`MIN_EPISODES` validation episodes. The validation list only ever selects checkpoints; no
test episode is read here. ``benchmarks/learning_check/budget.sh`` applies the same rule to longer
trial runs when a budget is chosen.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..io import atomic_write_bytes, read_json
from ..spec import ExperimentSpec, RunJob
from .identity import TAG
from .tables import load_runs, provenance, save_fig

#: The last two validations of a seed agree within this much SR (a fraction) at the plateau.
PLATEAU: float = 0.03
#: Fewer validation episodes than this cannot tell 3 points from noise.
MIN_EPISODES: int = 400


def val_episodes(job: RunJob) -> int | None:
    """How many episodes the run's validation list holds (None: the list is not on this machine)."""
    from ..envs.episodes import SPLIT_FILES
    from ..rl.context import run_paths, validation_split

    path = Path(run_paths(job.cfg).episodes) / SPLIT_FILES[validation_split(job.cfg)]
    return len(read_json(path, "an episode list").get("episodes", [])) if path.is_file() else None


def seed_verdict(curve: list[tuple[float, float]]) -> dict:
    """One seed's curve ``[(step, val_SR), ...]``: its points and whether the last two agree."""
    steps, sr = [int(s) for s, _ in curve], [float(v) for _, v in curve]
    flat = len(sr) >= 2 and abs(sr[-1] - sr[-2]) <= PLATEAU + 1e-12
    return {"steps": steps, "val_SR": sr, "last_two_within": bool(flat)}


def report(spec: ExperimentSpec, jobs: list[RunJob], uri: str) -> dict:
    """The budget report of one family (module docstring), as JSON-ready data."""
    from mlflow.tracking import MlflowClient

    from ..policy.base import navigator_class

    runs, client = load_runs(uri, spec, jobs), MlflowClient(uri)
    prov = provenance(spec, jobs, runs)
    trained = [j for j in jobs if not getattr(navigator_class(j.cfg.navigator.name), "sampled_only", False)]
    rows: dict[str, dict] = {}
    for j in trained:
        row = rows.setdefault(j.variant, {"steps": j.cfg.train.total_steps, "val_every": j.cfg.train.val_every,
                                          "val_episodes": val_episodes(j), "seeds": {}})
        sub = runs[(runs[f"tags.{TAG}variant"] == j.variant) & (runs.get(f"tags.{TAG}seed") == str(j.seed))] if len(runs) else runs
        for run_id in sub.get("run_id", []):
            curve = sorted((m.step, m.value) for m in client.get_metric_history(run_id, "val_SR"))
            row["seeds"][str(j.seed)] = seed_verdict(curve)
    for row in rows.values():
        seeds = row["seeds"].values()
        enough = row["val_episodes"] is not None and row["val_episodes"] >= MIN_EPISODES
        row["at_plateau"] = bool(seeds) and enough and all(s["last_two_within"] for s in seeds)
    return {"family": spec.family, "table": spec.table, "profile": spec.profile,
            "provenance": {k: prov[k] for k in ("world", "weights", "detector", "budget", "seeds", "commit", "runs", "compute", "departures")},
            "rule": f"on every seed the last two validations agree within {PLATEAU * 100:.0f} points of SR, "
                    f"on >= {MIN_EPISODES} validation episodes", "rows": rows}


def plot(data: dict, path: Path) -> None:
    """Val SR against env steps, one panel per trained row, one line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    rows, prov = data["rows"], data.get("provenance", {})
    n = max(1, len(rows))
    fig, axes = plt.subplots(1, n, figsize=(max(6.4, 3.2 * n), 3.0), squeeze=False, sharey=True)
    for ax, (name, row) in zip(axes[0], rows.items(), strict=False):
        for seed, s in row["seeds"].items():
            ax.plot(s["steps"], [100 * v for v in s["val_SR"]], marker=".", lw=1, label=f"seed {seed}")
        ax.set_title(f"{name}: {'at the plateau' if row['at_plateau'] else 'NOT at the plateau'}", fontsize=8)
        ax.set_xlabel("env steps", fontsize=7)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("val SR (%)", fontsize=8)
    if axes[0][0].get_legend_handles_labels()[0]:
        axes[0][0].legend(fontsize=6)
    detector = str(prov.get("detector", "?")).split(" (")[0]
    steps = " / ".join(f"{n:,}" for n in sorted({r["steps"] for r in rows.values()}))
    fig.suptitle(f"Table {data['table']} ({data['family']}, {data['profile']}) - budget at the plateau? {data['rule']}\n"
                 f"detector {detector}; {steps} steps per run; commit {str(prov.get('commit', '?'))[:12]}",
                 fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    save_fig(fig, path)
    plt.close(fig)


def write(spec: ExperimentSpec, jobs: list[RunJob], uri: str, out_dir: str | Path) -> list[Path]:
    """Write ``table<N>-<family>-budget.json`` and ``-budget.png`` under ``out_dir``."""
    data = report(spec, jobs, uri)
    stem = Path(out_dir) / f"table{spec.table}-{spec.family}-budget"
    atomic_write_bytes(stem.with_suffix(".json"), (json.dumps(data, indent=1) + "\n").encode())
    png = stem.parent / f"{stem.name}.png"
    plot(data, png)
    return [stem.with_suffix(".json"), png]
