"""Which of the paper's claims the tables support: ``claims.md`` and ``claims.json`` from the table CSVs.

Read from ``table<N>-<family>.csv`` (what ``akgvp tables`` writes: ``# key: value`` provenance lines,
then one row per navigator with ``SR ours`` / ``SPL ours`` cells ``"mean ± std"`` in %, ``"mean (n=1)"``
or ``"—"``). Nothing is typed by hand: every number comes from a CSV or from
``akgvp/harness/paper_tables.json`` (the paper's, printed as ``paper_reference``, never as ours).

Definitions (the rules every claim below is judged by):

- **navigation rows** of a table: its rows except the diagnostic ones (name ending in
  ``" [diagnostic, ours]"``: "Random walk + Done gate", "AKGVP (CI), oracle detector", ...), the
  ``(paper only)`` rows (navigators we do not run) and ``Random`` (the uniform floor, which
  navigates by definition no better than chance).
- **best** of a table: strictly the highest mean among the table's **paper rows**, the navigation
  rows the paper's table also has (a key in ``paper_tables.json``), plus Random where the paper has
  it; our extra rows (EmbCLIP and "AKGVP (released code)" in Table I) are not in the paper's
  comparison and are left out of it. A tie is not "best".
- **A > B**: A's mean over seeds is strictly above B's. "loses less from Table I to Table II":
  SR(I) − SR(II) of the row is smaller, its std sqrt(std_I² + std_II²) (independent seeds).
  "far below": below **half** of the other row's SR. "bounds": ≥.
- **holds**: every comparison of the claim is true on our means; ``null`` (with ``reason``) when a
  row is missing from its table (e.g. tables written before the row existed) or has no finished run.
- **spreads overlap**: some comparison's two intervals mean ± std (sample std over seeds) overlap,
  i.e. the seeds do not separate the claim; ``null`` when a std is unknown (one seed).
- **paper_holds**: the same rule on the paper's numbers (``null`` where the paper has no such rows).
"""

from __future__ import annotations

import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..errors import InputError
from ..io import atomic_write_bytes
from .tables import DIAGNOSTIC_MARK, paper_tables

#: The table CSVs, by the paper's table number.
TABLE_FILES: dict[str, str] = {"I": "tableI-main.csv", "II": "tableII-zeroshot.csv",
                               "III": "tableIII-pretraining.csv", "IV": "tableIV-components.csv"}
#: Table IV's rows are named by their inputs in the paper's JSON (the specs' ``reference``).
PAPER_KEYS: dict[str, dict[str, str]] = {"IV": {"f_obj only": "obj", "f_img only": "img", "f_img + f_obj": "img+obj",
                                               "f_img + f_obj + f_gra": "img+obj+gra", "all four": "img+obj+gra+act"}}
WALKER, ORACLE, CI, BASE = "Random walk + Done gate", "AKGVP (CI), oracle detector", "AKGVP (CI)", "AKGVP (Base)"
CEILING = "Shortest path + Done gate"
#: Share of the ceiling's SR that a navigator of the paper must reach (ours, a diagnostic claim).
CEILING_SHARE = 0.6
_CELL = re.compile(r"^\s*(-?\d+(?:\.\d+)?)\s*(?:±\s*(-?\d+(?:\.\d+)?)|\(n=1\))\s*$")


@dataclass(frozen=True)
class Stat:
    """One row's metric over seeds, in % (``mean`` None: no finished run; ``std`` None: one seed)."""

    mean: float | None
    std: float | None
    n: int


@dataclass
class TableData:
    """A parsed table CSV: provenance header, per-row SR / SPL, and which rows are diagnostic."""

    path: Path
    provenance: dict[str, str]
    rows: dict[str, dict[str, Stat]]
    diagnostic: set[str]


def _cell(path: Path, row: str, col: str, text) -> Stat:
    text = "" if text is None or (isinstance(text, float) and math.isnan(text)) else str(text)
    if text.strip() in ("", "—"):
        return Stat(None, None, 0)
    m = _CELL.match(text)
    if not m:
        raise InputError(path, f"row {row!r}: {col}", "a cell 'mean ± std', 'mean (n=1)' or '—'", text)
    return Stat(float(m[1]), None if m[2] is None else float(m[2]), 1 if m[2] is None else 2)


def read_table(path: str | Path) -> TableData:
    """Parse one table CSV (InputError naming the file when it is missing or not a table)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "(file)", "a table CSV written by `akgvp tables` (run the family's stage)", "missing")
    text = path.read_text(encoding="utf-8", errors="replace")
    head = [ln[2:].split(": ", 1) for ln in text.splitlines() if ln.startswith("# ")]
    body = "\n".join(ln for ln in text.splitlines() if not ln.startswith("#"))
    try:
        df = pd.read_csv(io.StringIO(body), dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise InputError(path, "(file)", "a CSV table", str(e).splitlines()[0] if str(e) else "empty") from None
    missing = [c for c in ("Navigator", "Seeds", "SR ours", "SPL ours") if c not in df.columns]
    if missing:
        raise InputError(path, "columns", "Navigator, Seeds, SR ours, SPL ours", f"no {missing}")
    rows, diag = {}, set()
    for _, r in df.iterrows():
        name = r["Navigator"]
        if name.endswith("(paper only)"):
            continue
        if name.endswith(DIAGNOSTIC_MARK):
            name = name.removesuffix(DIAGNOSTIC_MARK)
            diag.add(name)
        n = int(r["Seeds"]) if r["Seeds"].strip().isdigit() else 0
        stats = {m: _cell(path, name, col, r[col]) for col, m in _metric_columns(df.columns).items()}
        rows[name] = {m: Stat(s.mean, s.std, n if s.mean is not None else 0) for m, s in stats.items()}
    return TableData(path, dict(h for h in head if len(h) == 2), rows, diag)


def _metric_columns(columns) -> dict[str, str]:
    """Our percentage columns and the metric each holds: ``"SR ours" -> SR``, ``"SR_L5 ours" ->
    SR_L5``, ``"SR ours argmax" -> SR_argmax`` (the argmax reading); DTS (metres) is not read."""
    out = {}
    for c in columns:
        if c.endswith(" ours argmax"):
            out[c] = c.removesuffix(" ours argmax") + "_argmax"
        elif c.endswith(" ours") and not c.startswith("DTS"):
            out[c] = c.removesuffix(" ours")
    return out


def reading(metric: str) -> str:
    """Which reading of the policy a metric is of: ``argmax`` for ``*_argmax``, else ``sampled``."""
    return "argmax" if metric.endswith("_argmax") else "sampled"


def navigation_rows(t: TableData) -> list[str]:
    """The table's rows that navigate: not diagnostic, not Random (see the module docstring)."""
    return [r for r in t.rows if r not in t.diagnostic and r != "Random"]


def paper_rows(t: TableData, table: str) -> list[str]:
    """Rows of ours that the paper's table has too (where "best" is decided)."""
    ref = paper_tables()["tables"][table]
    return [r for r in t.rows if r not in t.diagnostic and PAPER_KEYS.get(table, {}).get(r, r) in ref]


# ------------------------------------------------------------------------------- the comparisons

@dataclass(frozen=True)
class Term:
    """A linear combination of rows' metric (one row, a drop I - II, half a row): ``(coef, table, row)``."""

    parts: tuple[tuple[float, str, str], ...]
    metric: str = "SR"

    @classmethod
    def row(cls, table: str, row: str, metric: str = "SR", coef: float = 1.0) -> Term:
        return cls(((coef, table, row),), metric)

    @property
    def label(self) -> str:
        if len(self.parts) == 1:
            c, t, r = self.parts[0]
            return f"{'' if c == 1 else f'{c:g} × '}{self.metric}({r}, Table {t})"
        return " − ".join(f"{self.metric}({r}, Table {t})" for _, t, r in self.parts)


@dataclass(frozen=True)
class Comparison:
    left: Term
    op: str  # ">", "<" or ">="
    right: Term


def _combine(term: Term, get) -> tuple[float | None, float | None]:
    vals = [(c, get(t, r, term.metric)) for c, t, r in term.parts]
    if any(s is None or s.mean is None for _, s in vals):
        return None, None
    mean = sum(c * s.mean for c, s in vals)
    std = None if any(s.std is None for _, s in vals) else math.sqrt(sum((c * s.std) ** 2 for c, s in vals))
    return mean, std


def _compare(a: float, op: str, b: float) -> bool:
    return {">": a > b, "<": a < b, ">=": a >= b}[op]


def _overlap(a: tuple, b: tuple) -> bool | None:
    (ma, sa), (mb, sb) = a, b
    if sa is None or sb is None:
        return None
    return ma - sa <= mb + sb and mb - sb <= ma + sa


def _judge(comps: list[Comparison], get) -> dict:
    out, holds, overlaps = [], [], []
    for c in comps:
        left, right = _combine(c.left, get), _combine(c.right, get)
        ok = None if left[0] is None or right[0] is None else _compare(left[0], c.op, right[0])
        ov = None if ok is None else _overlap(left, right)
        out.append({"left": c.left.label, "op": c.op, "right": c.right.label, "left_value": _r(left[0]),
                    "right_value": _r(right[0]), "holds": ok, "spreads_overlap": ov})
        holds.append(ok)
        overlaps.append(ov)
    hold = None if None in holds else all(holds)
    overlap = True if True in overlaps else (None if None in overlaps else False)
    return {"holds": hold, "spreads_overlap": None if hold is None else overlap, "comparisons": out}


def _r(x: float | None) -> float | None:
    return None if x is None else round(x, 4)


# ------------------------------------------------------------------------------- the claims

@dataclass(frozen=True)
class Claim:
    """One claim: its words, the tables it reads, the rows compared, the comparisons."""

    id: str
    text: str
    tables: tuple[str, ...]
    rows: tuple[tuple[str, str], ...]  # (table, row)
    comparisons: tuple[Comparison, ...]
    paper: bool = True  # the paper has these rows (paper_holds is computed)


def _gt(table: str, a: str, b: str, metric: str = "SR", op: str = ">") -> Comparison:
    return Comparison(Term.row(table, a, metric), op, Term.row(table, b, metric))


def _best(cid: str, table: str, row: str, metric: str, others: list[str], text: str) -> Claim:
    rivals = [o for o in others if o != row]
    return Claim(cid, text, (table,), tuple((table, r) for r in [row, *rivals]), tuple(_gt(table, row, o, metric) for o in rivals))


def _drop(row: str) -> Term:
    return Term(((1.0, "I", row), (-1.0, "II", row)))


def claims(tables: dict[str, TableData]) -> list[Claim]:
    """Every claim checked (the paper's, then our diagnostics), rows taken from ``tables``."""
    t1, t2 = tables["I"], tables["II"]
    steps = [("f_obj only", "f_img + f_obj", "f_img"), ("f_img only", "f_img + f_obj", "f_obj"),
             ("f_img + f_obj", "f_img + f_obj + f_gra", "f_gra"), ("f_img + f_obj + f_gra", "all four", "f_act")]
    out = [
        _best("I.ci-best-sr", "I", CI, "SR", paper_rows(t1, "I"), "AKGVP (CI) has the best SR of Table I"),
        Claim("I.ci-beats-lstde", "AKGVP (CI) beats L-sTDE (SR, Table I)", ("I",), (("I", CI), ("I", "L-sTDE")), (_gt("I", CI, "L-sTDE"),)),
        _best("I.base-best-spl", "I", BASE, "SPL", paper_rows(t1, "I"), "AKGVP (Base) has the best SPL of Table I"),
        Claim("I.hoz-baseline-random", "HOZ > Baseline > Random (SR, Table I)", ("I",),
              (("I", "HOZ"), ("I", "Baseline"), ("I", "Random")), (_gt("I", "HOZ", "Baseline"), _gt("I", "Baseline", "Random"))),
        _best("II.ci-best-sr", "II", CI, "SR", paper_rows(t2, "II"), "AKGVP (CI) keeps the best SR in Table II (zero-shot)"),
        Claim("II.ci-loses-least", "AKGVP (CI) loses less SR from Table I to Table II than Baseline and L-sTDE", ("I", "II"),
              tuple((t, r) for r in (CI, "Baseline", "L-sTDE") for t in ("I", "II")),
              (Comparison(_drop(CI), "<", _drop("Baseline")), Comparison(_drop(CI), "<", _drop("L-sTDE")))),
        Claim("III.clip-beats-imagenet-frozen", "CLIP > ImageNet pre-training, frozen encoder (SR, Table III)", ("III",),
              (("III", "CLIP, frozen"), ("III", "ImageNet, frozen")), (_gt("III", "CLIP, frozen", "ImageNet, frozen"),)),
        Claim("III.clip-beats-imagenet-trained", "CLIP > ImageNet pre-training, encoder trained (SR, Table III)", ("III",),
              (("III", "CLIP, trained"), ("III", "ImageNet, trained")), (_gt("III", "CLIP, trained", "ImageNet, trained"),)),
        Claim("III.clip-frozen-beats-trained", "CLIP frozen > CLIP trained (SR, Table III)", ("III",),
              (("III", "CLIP, frozen"), ("III", "CLIP, trained")), (_gt("III", "CLIP, frozen", "CLIP, trained"),)),
        *[Claim(f"IV.adding-{add.removeprefix('f_')}", f"Adding {add} to '{a}' raises SR ('{b}', Table IV)", ("IV",),
                (("IV", b), ("IV", a)), (_gt("IV", b, a),)) for a, b, add in steps],
        Claim("IV.obj-only-far-below", "'f_obj only' is far below 'all four': under half its SR (Table IV)", ("IV",),
              (("IV", "f_obj only"), ("IV", "all four")),
              (Comparison(Term.row("IV", "f_obj only"), "<", Term.row("IV", "all four", coef=0.5)),)),
    ]
    for tid, t in (("I", t1), ("IV", tables["IV"])):
        nav = navigation_rows(t)
        out.append(Claim(f"{tid}.every-row-beats-walker", f"Every navigation row of Table {tid} beats '{WALKER}' (SR)", (tid,),
                         tuple((tid, r) for r in [*nav, WALKER]), tuple(_gt(tid, r, WALKER) for r in nav), paper=False))
    nav1 = navigation_rows(t1)
    out.append(Claim("I.every-row-beats-walker-far", f"Every navigation row of Table I beats '{WALKER}' on far episodes "
                     "(SR_L5: shortest path >= 4 moves, L* >= 5)", ("I",), tuple(("I", r) for r in [*nav1, WALKER]),
                     tuple(_gt("I", r, WALKER, "SR_L5") for r in nav1), paper=False))
    out.append(Claim("I.akgvp-argmax-beats-walker", f"AKGVP (Base) and (CI) beat '{WALKER}' in the released argmax reading "
                     "(SR_argmax against the walker's sampled SR)", ("I",), (("I", BASE), ("I", CI), ("I", WALKER)),
                     tuple(Comparison(Term.row("I", r, "SR_argmax"), ">", Term.row("I", WALKER)) for r in (BASE, CI)), paper=False))
    out.append(Claim("I.akgvp-near-ceiling", f"AKGVP (Base) and (CI) reach {CEILING_SHARE:.0%} of '{CEILING}' (SR)", ("I",),
                     (("I", BASE), ("I", CI), ("I", CEILING)),
                     tuple(Comparison(Term.row("I", r), ">=", Term.row("I", CEILING, coef=CEILING_SHARE)) for r in (BASE, CI)),
                     paper=False))
    out.append(Claim("I.oracle-bounds-learned", f"'{ORACLE}' bounds '{CI}' from above (SR, Table I: ≥)", ("I",),
                     (("I", ORACLE), ("I", CI)), (_gt("I", ORACLE, CI, op=">="),), paper=False))
    return out


def _paper_stat(table: str, row: str, metric: str) -> Stat | None:
    ref = paper_tables()["tables"][table].get(PAPER_KEYS.get(table, {}).get(row, row))
    if not ref or ref.get("paper_only") or metric not in ref:
        return None
    mean, std = ref[metric]
    return Stat(mean, std, 0)


def _missing(c: Claim, tables: dict[str, TableData]) -> str | None:
    why = []
    for t, r in c.rows:
        data = tables[t]
        if r not in data.rows:
            why.append(f"row {r!r} is not in {data.path.name} (a table written before the row existed?)")
        elif data.rows[r]["SR"].mean is None:
            why.append(f"row {r!r} of {data.path.name} has no finished run")
    if c.id.endswith("every-row-beats-walker") and len(c.rows) == 1:
        why.append("the table has no navigation rows")
    return "; ".join(why) or None


def evaluate_claim(c: Claim, tables: dict[str, TableData]) -> dict:
    """The JSON item of one claim (see the module docstring for the fields' rules)."""
    def ours(t, r, m):
        return tables[t].rows.get(r, {}).get(m)

    metrics = sorted({t.metric for cmp in c.comparisons for t in (cmp.left, cmp.right)})
    rows = []
    for t, r in c.rows:
        entry = {"table": t, "row": r}
        for m in metrics:
            s, p = ours(t, r, m), _paper_stat(t, r, m)
            entry[m] = None if s is None else {"mean": s.mean, "std": s.std, "n": s.n}
            entry[f"{m}_paper_reference"] = None if p is None else {"mean": p.mean, "std": p.std}
        rows.append(entry)
    judged = _judge(list(c.comparisons), ours)
    reason = _missing(c, tables)
    paper = _judge(list(c.comparisons), _paper_stat)["holds"] if c.paper else None
    return {"id": c.id, "claim": c.text, "table": ", ".join(c.tables), "metric": ", ".join(metrics),
            "reading": ", ".join(sorted({reading(m) for m in metrics})),
            "rows_compared": rows, "holds": None if reason else judged["holds"],
            "spreads_overlap": None if reason else judged["spreads_overlap"], "paper_holds": paper,
            "reason": reason, "comparisons": judged["comparisons"]}


def read_tables(folder: str | Path) -> dict[str, TableData]:
    return {t: read_table(Path(folder) / name) for t, name in TABLE_FILES.items()}


def report(folder: str | Path) -> list[dict]:
    """Every claim's JSON item, computed from the table CSVs in ``folder``."""
    tables = read_tables(folder)
    return [evaluate_claim(c, tables) for c in claims(tables)]


# ------------------------------------------------------------------------------- writing

def _word(x: bool | None) -> str:
    return {True: "yes", False: "**no**", None: "n/a"}[x]


def _fmt(s: dict | None) -> str:
    if not s or s.get("mean") is None:
        return "—"
    return f"{s['mean']:.2f}" + ("" if s.get("std") is None else f" ± {s['std']:.2f}")


def to_markdown(items: list[dict], tables: dict[str, TableData]) -> str:
    lines = ["# Which of the paper's claims the demo supports", "",
             "Written by `akgvp paper-claims` from the table CSVs below (nothing typed by hand). Ours: mean ± sample std "
             "over seeds, in %; *paper*: the published numbers (reference, not ours). Rules: `akgvp/harness/paper_claims.py`'s "
             "docstring (navigation rows, best, far = under half, spreads overlap = some mean ± std intervals meet).", ""]
    for t, data in tables.items():
        p = data.provenance
        lines.append(f"- **Table {t}** (`{data.path.name}`): weights {p.get('weights', '?')}; detector: {p.get('detector', '?')}; "
                     f"commit {p.get('commit', '?')}; runs: {p.get('runs', '?')}")
    held = sum(i["holds"] is True for i in items)
    lines += ["", f"**{held} of {len(items)} claims hold**; {sum(i['holds'] is False for i in items)} do not; "
              f"{sum(i['holds'] is None for i in items)} cannot be judged (reason given).", "",
              "*reading*: the policy's actions sampled (the tables' 'ours' columns) or its argmax (the released reading, "
              "'ours argmax').", "",
              "| claim | reading | holds | spreads overlap | paper holds | ours | paper (reference) |", "|---|---|---|---|---|---|---|"]
    for i in items:
        ours = "; ".join(f"{r['row']} ({r['table']}) {m} {_fmt(r.get(m))}" for r in i["rows_compared"] for m in i["metric"].split(", ")
                         if r.get(m) is not None)
        ref = "; ".join(f"{r['row']} ({r['table']}) {_fmt(r.get(m + '_paper_reference'))}" for r in i["rows_compared"]
                        for m in i["metric"].split(", "))
        why = f" — {i['reason']}" if i["reason"] else ""
        lines.append(f"| {i['claim']}{why} | {i['reading']} | {_word(i['holds'])} | {_word(i['spreads_overlap'])} | {_word(i['paper_holds'])} "
                     f"| {ours} | {ref} |")
    return "\n".join(lines) + "\n"


def write(tables_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """Write ``<out_dir>/claims.json`` (the list of items) and ``claims.md``; nothing half-written
    (every CSV is read and every claim judged before either file is written)."""
    tables = read_tables(tables_dir)
    items = [evaluate_claim(c, tables) for c in claims(tables)]
    out = Path(out_dir)
    files = {out / "claims.json": json.dumps(items, indent=1, ensure_ascii=False) + "\n", out / "claims.md": to_markdown(items, tables)}
    for path, text in files.items():
        atomic_write_bytes(path, text.encode())
    return list(files)
