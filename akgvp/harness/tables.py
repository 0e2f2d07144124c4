"""The paper's Tables I-IV from the MLflow runs: Markdown, CSV and LaTeX, with plots beside them.

A table's rows are the spec's variants; its runs are the FINISHED MLflow runs whose digest is one
of the spec's expanded runs (so tiny, demo and paper runs in one database never mix). Each cell is
mean ± std over seeds, std the SAMPLE standard deviation (ddof = 1; the paper does not say which;
a single seed has no std and prints "n=1"). SR and SPL are printed in %, DTS in metres, like the
paper; the paper's published numbers stand in a labelled reference column, never in place of ours.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from ..io import atomic_write_bytes
from ..spec import ExperimentSpec, RunJob
from .identity import RANDOM_INIT_WARNING, TAG
from .metrics import mean_std
from .tracking import experiment_name

METRICS: tuple[str, ...] = ("SR", "SPL", "DTS")
#: Our further columns: SR on far episodes (the released "L* >= 5" bucket) and the argmax
#: reading of the policy (``EvalConfig.readings``; Random, the walker and the ceiling have none).
EXTRA: tuple[str, ...] = ("SR_L5", "SR_argmax", "SPL_argmax")
#: How each run ended and what it did (``akgvp.envs.metrics.behaviour``), for the behaviour summary.
BEHAVIOUR: tuple[str, ...] = ("SR_near", "SR_far", "mean_length", "done_without_target", "step_limit",
                              *(f"action_{i}" for i in range(6)))
PERCENT: frozenset[str] = frozenset({"SR", "SPL", *EXTRA, *(b for b in BEHAVIOUR if b != "mean_length")})
FINAL_KEYS: frozenset[str] = frozenset({"SR", "SPL", "DTS", "SR_L5", "SPL_L5", "train_steps", "episodes"}
                                       | {f"test_{m}" for m in ("SR", "SPL", "DTS", "SR_L5", "SPL_L5", "episodes")})


def paper_tables() -> dict:
    """The paper's published numbers (akgvp/harness/paper_tables.json, source inside)."""
    return json.loads(resources.files("akgvp.harness").joinpath("paper_tables.json").read_text())



def cell(mean: float, std: float, metric: str, n: int) -> str:
    """``"73.63 ± 0.56"`` (SR/SPL as % from fractions, DTS in m); ``"—"`` without runs."""
    if n == 0 or math.isnan(mean):
        return "—"
    k = 100.0 if metric in PERCENT else 1.0
    return f"{mean * k:.2f} ± {std * k:.2f}" if n > 1 else f"{mean * k:.2f} (n=1)"


def ref_cell(ref: list | None) -> str:
    if not ref:
        return ""
    return f"{ref[0]:.2f}" if ref[1] is None else f"{ref[0]:.2f} ± {ref[1]:.2f}"


def load_runs(uri: str, spec: ExperimentSpec, jobs: list[RunJob]) -> pd.DataFrame:
    """FINISHED runs whose digest (data included, :func:`akgvp.harness.identity.identify`) is one of
    ``jobs``: the spec's family first, then a run of another family with the same digest (the
    runner reused it; column ``reused_from`` names that family)."""
    import mlflow

    from ..spec import FAMILIES
    from .identity import identify

    mlflow.set_tracking_uri(uri)
    col = f"tags.{TAG}digest"
    digests = {identify(j).digest: j for j in jobs}
    frames = []
    client = mlflow.MlflowClient(uri)
    for fam in [spec.family, *(f for f in FAMILIES if f != spec.family)]:
        exp = client.get_experiment_by_name(experiment_name(fam))
        if exp is None:  # a family that never ran (search_runs would log a warning per name)
            continue
        df = mlflow.search_runs(experiment_ids=[exp.experiment_id], filter_string="attributes.status = 'FINISHED'",
                                output_format="pandas")
        if not df.empty and col in df:
            df = df[df[col].isin(digests)].copy()
            df["reused_from"] = "" if fam == spec.family else fam
            frames.append(df)
    if not frames:
        return pd.DataFrame(columns=["run_id", col, "reused_from"])
    df = pd.concat(frames, ignore_index=True).drop_duplicates(col)
    df[f"tags.{TAG}variant"] = [digests[d].variant for d in df[col]]  # this table's row, also for reused runs
    return df


@dataclass
class Table:
    """One assembled table: the frame of printed cells plus the numbers behind them."""

    spec: ExperimentSpec
    frame: pd.DataFrame
    stats: pd.DataFrame
    provenance: dict[str, str]


def test_metric(runs: pd.DataFrame, m: str) -> pd.Series:
    """The runs' test ``m`` (logged as ``test_<m>``; runs logged before that rule have ``<m>``)."""
    empty = pd.Series(index=runs.index, dtype=float)
    return runs.get(f"metrics.test_{m}", empty).combine_first(runs.get(f"metrics.{m}", empty))


def aggregate(spec: ExperimentSpec, runs: pd.DataFrame) -> pd.DataFrame:
    """Per variant: n seeds, steps, mean and sample std of each metric (fractions / metres)."""
    rows = []
    for v in spec.variants:
        sub = runs[runs.get(f"tags.{TAG}variant", pd.Series(dtype=str)) == v.name] if len(runs) else runs
        row: dict = {"variant": v.name, "n": len(sub)}
        steps = sub.get("metrics.train_steps", pd.Series(dtype=float)).dropna()
        row["steps"] = int(steps.mean()) if len(steps) else None
        for m in (*METRICS, *EXTRA, *BEHAVIOUR):
            row[f"{m}_mean"], row[f"{m}_std"] = mean_std(test_metric(sub, m).dropna().to_numpy())
        rows.append(row)
    return pd.DataFrame(rows)


#: Suffix of a diagnostic row's printed name (``Variant.diagnostic``).
DIAGNOSTIC_MARK = " [diagnostic, ours]"


def row_label(v) -> str:
    """The printed row name: ``v.name``, marked when the row is one of our diagnostics."""
    return v.name + (DIAGNOSTIC_MARK if v.diagnostic else "")


def extra_column(metric: str) -> str:
    """The printed column of one of :data:`EXTRA`: ``"SR_L5 ours"``, ``"SR ours argmax"``."""
    return f"{metric.removesuffix('_argmax')} ours argmax" if metric.endswith("_argmax") else f"{metric} ours"


def _frame(spec: ExperimentSpec, stats: pd.DataFrame) -> pd.DataFrame:
    paper = paper_tables()["tables"][spec.table]
    out = []
    for v, (_, s) in zip(spec.variants, stats.iterrows(), strict=True):
        row = {"Navigator": row_label(v), **{c: v.columns.get(c, "") for c in spec.columns}, "Seeds": str(s["n"]),
               "Steps": "" if s["steps"] is None or pd.isna(s["steps"]) else f"{int(s['steps']):,}"}
        row.update({f"{m} ours": cell(s[f"{m}_mean"], s[f"{m}_std"], m, s["n"]) for m in METRICS})
        row.update({extra_column(m): cell(s[f"{m}_mean"], s[f"{m}_std"], m, s["n"]) for m in EXTRA})
        ref = paper.get(v.reference, {}) if v.reference else {}
        row.update({f"{m} paper": ref_cell(ref.get(m)) for m in METRICS})
        out.append(row)
    used = {v.reference for v in spec.variants}
    for name, ref in paper.items():
        if name not in used and ref.get("paper_only"):
            row = {"Navigator": f"{name} (paper only)", **{c: "" for c in spec.columns}, "Seeds": "", "Steps": ""}
            row.update({f"{m} ours": "" for m in METRICS} | {extra_column(m): "" for m in EXTRA}
                       | {f"{m} paper": ref_cell(ref.get(m)) for m in METRICS})
            out.append(row)
    return pd.DataFrame(out)


#: How the header words ``RunConfig.detector``.
DETECTOR_NOTE = {
    "oracle": "ground-truth visibility (an oracle, stronger than the papers' detectors), read by every row but Random and EmbCLIP",
    "none": "none: every row sees only encoder features, the target and the previous action",
    "learned": "learned (pre-trained in-world on the corpus, `akgvp pretrain detector`), read by every row but Random and EmbCLIP",
}


def _distinct(runs: pd.DataFrame, tag: str) -> str:
    col = f"tags.{TAG}{tag}"
    if col not in runs or runs.empty:
        return "—"
    return ", ".join(sorted({str(x) for x in runs[col].dropna()}))


def _reused(runs: pd.DataFrame) -> str:
    if "reused_from" not in runs or not (runs["reused_from"] != "").any():
        return ""
    sub = runs[runs["reused_from"] != ""]
    fams = ", ".join(sorted(set(sub["reused_from"])))
    rows = ", ".join(sorted(set(sub[f"tags.{TAG}variant"])))
    return f"; {len(sub)} reused from family {fams} (same RunConfig x seed and data: {rows})"


def _detector_files(runs: pd.DataFrame) -> str:
    """``; file: <stamp>; thresholds: <rule>`` of the learned detector the runs read (none: '')."""
    stamps, rules = _distinct(runs, "detector_stamp"), _distinct(runs, "detector_thresholds")
    if stamps in ("", "—"):
        return ""
    return f"; file: {stamps}" + ("" if rules in ("", "—") else f"; thresholds: {rules}")


def _environment(runs: pd.DataFrame) -> str:
    """The CPU / ISA / torch / BLAS / dtypes of the runs; MIXED when they differ."""
    keys = ("env.cpu", "env.isa", "env.torch", "env.blas", "env.matmul", "data.features.compute", "env.dtypes")
    cols = [f"tags.{TAG}{k}" for k in keys]
    if runs.empty or not any(c in runs for c in cols):
        return "—"
    combos = {tuple(str(r.get(c, "?")) for c in cols) for _, r in runs.iterrows()}
    text = " | ".join("; ".join(f"{k.split('.')[-1]}: {v}" for k, v in zip(keys, c, strict=True)) for c in sorted(combos))
    return ("** MIXED compute environments (numbers may differ by machine): " + text + " **") if len(combos) > 1 else text


def provenance(spec: ExperimentSpec, jobs: list[RunJob], runs: pd.DataFrame) -> dict[str, str]:
    """What the header states: world, weights, profile, budget, seeds, commit, runs found."""
    weights = _distinct(runs, "weights_stamp")
    budgets = sorted({j.cfg.train.total_steps for j in jobs})
    prov = {
        "table": f"Table {spec.table}: {spec.title}", "world": spec.world, "profile": spec.profile,
        "weights": weights + (f"  ** {RANDOM_INIT_WARNING} **" if "random-init" in weights else ""),
        "budget": " / ".join(f"{b:,}" for b in budgets) + " training env steps per run (per row in 'Steps')",
        "encoder": ", ".join(sorted({f"{j.cfg.encoder.name} ({j.cfg.encoder.resolved_scale(j.cfg.profile)} scale)" for j in jobs})),
        "detector": detector_line(jobs) + _detector_files(runs),
        "seeds": ", ".join(str(s) for s in spec.seeds), "commit": _distinct(runs, "git_commit"),
        "runs": f"{len(runs)} finished of {len(jobs)} expected" + _reused(runs),
        "compute": _environment(runs),
        "std": "± is the sample standard deviation over seeds (ddof=1); the paper does not say which",
        "units": "SR and SPL in %, DTS in m",
        "readings": ("'ours' columns: actions sampled from the policy; 'ours argmax': its most likely action, as the "
                     "released code validates and tests (Random, the walker and the ceiling act in one reading: —); "
                     "SR_L5: SR on the episodes whose shortest path is >= 4 moves (L* >= 5, the released bucket)"),
        "departures": departure_line(jobs),
        "reference": "'paper' columns: published numbers (Xu et al., ICRA 2024), not ours",
    }
    diag = [v.name for v in spec.variants if v.diagnostic]
    if diag:
        prov["diagnostics"] = (f"rows marked{DIAGNOSTIC_MARK} are ours, not rows of the paper ({', '.join(diag)}): "
                               "they show what the shared Done gate and detector give by themselves, or bound a row from above")
    return prov


def departure_line(jobs: list[RunJob]) -> str:
    """The header's departures from the released training (:func:`akgvp.rl.departures.departures`),
    each with the rows it applies to ("every trained row" when it is all of them)."""
    from ..policy.base import navigator_class
    from ..rl.departures import departures

    trained = {j.variant for j in jobs if not getattr(navigator_class(j.cfg.navigator.name), "sampled_only", False)}
    rows: dict[str, list[str]] = {}
    for j in jobs:
        for d in departures(j.cfg):
            if j.variant not in rows.setdefault(d.label, []):
                rows[d.label].append(j.variant)
    if not rows:
        return "none (the released training settings)"
    return "; ".join(f"{label} ({'every trained row' if set(r) == trained else ', '.join(r)})" for label, r in rows.items())


def detector_line(jobs: list[RunJob]) -> str:
    """The header's detector: the one most rows read, and each row that reads another by name."""
    from collections import Counter

    rows: dict[str, set[str]] = {}
    for j in jobs:
        rows.setdefault(j.cfg.detector, set()).add(j.variant)
    if not rows:
        return "–"
    main = Counter({d: len(v) for d, v in rows.items()}).most_common(1)[0][0]
    short = {"oracle": "the oracle (ground truth)", "none": "no detector", "learned": "the learned detector"}
    others = [f"{short[d]} in {', '.join(repr(r) for r in sorted(v))}" for d, v in sorted(rows.items()) if d != main]
    return DETECTOR_NOTE[main] + "".join(f"; {o}" for o in others)


def build(spec: ExperimentSpec, jobs: list[RunJob], uri: str) -> Table:
    runs = load_runs(uri, spec, jobs)
    stats = aggregate(spec, runs)
    return Table(spec, _frame(spec, stats), stats, provenance(spec, jobs, runs))


def to_markdown(t: Table) -> str:
    head = [f"# Table {t.spec.table}: {t.spec.title}", ""]
    head += [f"- **{k}**: {v}" for k, v in t.provenance.items() if k != "table"] + [""]
    cols = list(t.frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in t.frame.itertuples(index=False)]
    return "\n".join(head + lines) + "\n"


def to_csv(t: Table) -> str:
    head = "".join(f"# {k}: {v}\n" for k, v in t.provenance.items())
    return head + t.frame.to_csv(index=False)


def _tex(s: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"), ("±", r"$\pm$"), ("—", "--")):
        s = s.replace(a, b)
    return s


def to_latex(t: Table) -> str:
    cols = list(t.frame.columns)
    head = "".join(f"% {k}: {v}\n" for k, v in t.provenance.items())
    lines = [r"\begin{table}[t]", r"\centering\footnotesize", rf"\caption{{{_tex(t.spec.title)} (ours vs.\ paper)}}",
             r"\begin{tabular}{l" + "r" * (len(cols) - 1) + "}", r"\toprule",
             " & ".join(_tex(c) for c in cols) + r" \\", r"\midrule"]
    lines += [" & ".join(_tex(str(x)) for x in r) + r" \\" for r in t.frame.itertuples(index=False)]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return head + "\n".join(lines) + "\n"


def save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plot_bars(t: Table, path: Path) -> None:
    """Bars with error bars (sample std) per metric, ours beside the paper's reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paper = paper_tables()["tables"][t.spec.table]
    names = [row_label(v) for v in t.spec.variants]
    x = np.arange(len(names))
    fig, axes = plt.subplots(1, len(METRICS), figsize=(4.2 * len(METRICS), 3.6))
    for ax, m in zip(axes, METRICS, strict=True):
        k = 100.0 if m in PERCENT else 1.0
        mean = t.stats[f"{m}_mean"].to_numpy() * k
        std = np.nan_to_num(t.stats[f"{m}_std"].to_numpy() * k)
        ref = np.array([paper.get(v.reference or "", {}).get(m, [np.nan])[0] for v in t.spec.variants], dtype=float)
        ax.bar(x - 0.2, mean, 0.4, yerr=std, capsize=3, label="ours (mean ± std)")
        ax.bar(x + 0.2, ref, 0.4, color="lightgray", label="paper (reference)")
        ax.set_title(f"{m} ({'%' if m in PERCENT else 'm'})")
        ax.set_xticks(x, names, rotation=40, ha="right", fontsize=8)
    axes[0].legend(fontsize=7)
    w = t.provenance["weights"].split("  **")[0]
    loud = "  — RANDOM-INIT WEIGHTS, not the paper's" if "random-init" in w else ""
    fig.suptitle(f"Table {t.spec.table}: {t.spec.title}  [{t.spec.world}/{t.spec.profile}, {w}{loud}]", fontsize=9)
    save_fig(fig, path)
    plt.close(fig)


def curve_keys(keys: list[str]) -> list[str]:
    """Training-curve metrics to plot: val SR and reward first, else the first two logged."""
    curves = [k for k in keys if k not in FINAL_KEYS]
    preferred = [k for k in curves if "sr" in k.lower() and "val" in k.lower()] + [k for k in curves if "reward" in k.lower()]
    return (list(dict.fromkeys(preferred)) or curves)[:2]


def plot_curves(t: Table, runs: pd.DataFrame, uri: str, path: Path) -> None:
    """Learning curves per variant (one line per seed) of the logged training metrics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mlflow.tracking import MlflowClient

    keys = curve_keys([c.removeprefix("metrics.") for c in runs.columns if c.startswith("metrics.")])
    fig, axes = plt.subplots(1, max(1, len(keys)), figsize=(5.5 * max(1, len(keys)), 3.6), squeeze=False)
    client = MlflowClient(uri)
    for ax, key in zip(axes[0], keys, strict=False):
        for i, v in enumerate(t.spec.variants):
            sub = runs[runs[f"tags.{TAG}variant"] == v.name] if len(runs) else runs
            for j, run_id in enumerate(sub["run_id"]):
                h = sorted((m.step, m.value) for m in client.get_metric_history(run_id, key))
                if h:
                    ax.plot(*zip(*h, strict=True), color=f"C{i % 10}", lw=1, label=row_label(v) if j == 0 else None)
        ax.set_title(key)
        ax.set_xlabel("env steps")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Table {t.spec.table}: learning curves per variant (one line per seed)", fontsize=9)
    save_fig(fig, path)
    plt.close(fig)


def write(spec: ExperimentSpec, jobs: list[RunJob], uri: str, out_dir: str | Path = "reports") -> list[Path]:
    """Write ``table<N>-<family>.{md,csv,tex}`` and its ``-bars.png`` / ``-curves.png``."""
    out_dir = Path(out_dir)
    t = build(spec, jobs, uri)
    stem = out_dir / f"table{spec.table}-{spec.family}"
    files = {stem.with_suffix(".md"): to_markdown(t), stem.with_suffix(".csv"): to_csv(t), stem.with_suffix(".tex"): to_latex(t)}
    for p, text in files.items():
        atomic_write_bytes(p, text.encode())
    bars, curves = out_dir / f"{stem.name}-bars.png", out_dir / f"{stem.name}-curves.png"
    plot_bars(t, bars)
    plot_curves(t, load_runs(uri, spec, jobs), uri, curves)
    return [*files, bars, curves]


# ------------------------------------------------------------------------- DVC metrics and plots

def _num(x) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def dvc_metrics(t: Table) -> dict:
    """Per row: SR / SPL / DTS mean and sample std over seeds (fractions and metres, as logged in
    MLflow; the tables print SR and SPL in %), and the number of seeds found. ``std`` is null for
    fewer than two seeds (JSON has no NaN)."""
    out = {}
    for _, s in t.stats.iterrows():
        row: dict = {"n": int(s["n"])}
        for m in (*METRICS, *EXTRA):
            row[m], row[f"{m}_std"] = _num(s[f"{m}_mean"]), _num(s[f"{m}_std"])
        out[s["variant"]] = row
    return out


#: The validation curve's columns in the DVC plot files (mean over the seeds validated at a step).
CURVE_KEYS: tuple[str, ...] = ("val_SR", "val_SPL", "val_DTS")


def curve_frame(t: Table, runs: pd.DataFrame, uri: str, keys: tuple[str, ...] = CURVE_KEYS) -> pd.DataFrame:
    """The family's validation curves for DVC: one line per row and validation step (columns
    ``row, step, seeds, val_SR, val_SPL, val_DTS``: the mean over the seeds validated at that
    step), rows in the spec's order. Steps without a validation have no line, so no plot draws an
    empty cell as 0."""
    from mlflow.tracking import MlflowClient

    client, points = MlflowClient(uri), []
    for order, v in enumerate(t.spec.variants):
        sub = runs[runs[f"tags.{TAG}variant"] == v.name] if len(runs) else runs
        points += [{"order": order, "row": v.name, "run": run_id, "step": m.step, "key": key, "value": m.value}
                   for run_id in sub.get("run_id", []) for key in keys for m in client.get_metric_history(run_id, key)]
    columns = ["row", "step", "seeds", *keys]
    if not points:
        return pd.DataFrame(columns=columns)
    per_run = pd.DataFrame(points).pivot_table(index=["order", "row", "run", "step"], columns="key", values="value").reset_index()
    per_run = per_run.dropna(subset=[keys[0]])
    frame = per_run.groupby(["order", "row", "step"]).agg(seeds=("run", "nunique"), **{k: (k, "mean") for k in keys if k in per_run})
    return frame.reset_index().sort_values(["order", "step"])[[c for c in columns if c in frame.reset_index()]]


def write_dvc(spec: ExperimentSpec, jobs: list[RunJob], uri: str, metrics_dir: str | Path | None, plots_dir: str | Path | None) -> list[Path]:
    """``<metrics_dir>/<family>.json`` (``metrics:`` of dvc.yaml) and ``<plots_dir>/<family>.csv``
    (the family's chart in dvc.yaml's ``plots:``: :func:`curve_frame`), both from MLflow, so a rerun
    that skips every run keeps them."""
    t, written = build(spec, jobs, uri), []
    if metrics_dir is not None:
        path = Path(metrics_dir) / f"{spec.family}.json"
        atomic_write_bytes(path, (json.dumps(dvc_metrics(t), indent=2) + "\n").encode())
        written.append(path)
    if plots_dir is not None:
        path = Path(plots_dir) / f"{spec.family}.csv"
        frame = curve_frame(t, load_runs(uri, spec, jobs), uri)
        atomic_write_bytes(path, frame.to_csv(index=False, float_format="%.6g").encode())
        written.append(path)
    return written
