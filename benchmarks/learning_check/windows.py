"""Has a curve stopped rising, or only stopped agreeing with its last point? Prints, per row and
seed of a budget report (``akgvp budget``'s ``table<N>-<family>-budget.json``), the mean val SR of
two windows of K validations (the K ending at validation ``--early-end``, and the last K), the
largest change between consecutive validations from the early window on, and the windows' mean
change: the plateau read from windows, beside the report's last-two rule. Reads validation only.

    python benchmarks/learning_check/windows.py reports/demo/budget-check/200k/tableI-main-budget.json --k 5 --early-end 10
"""

from __future__ import annotations

import argparse
import json
import statistics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", help="a budget report JSON")
    ap.add_argument("--k", type=int, default=5, help="validations per window (default 5)")
    ap.add_argument("--early-end", type=int, default=10, help="the early window ends at this validation, 1-based (default 10)")
    a = ap.parse_args()
    with open(a.report) as f:
        rows = json.load(f)["rows"]
    changes = []
    for row, r in rows.items():
        for seed, s in r["seeds"].items():
            v, steps = s["val_SR"], s["steps"]
            lo = a.early_end - a.k
            if lo < 0 or len(v) < a.early_end + a.k:
                raise SystemExit(f"{a.report}: rows.{row}.seeds.{seed}.val_SR: expected >= {a.early_end + a.k} validations, got {len(v)}")
            early, late = statistics.mean(v[lo:a.early_end]), statistics.mean(v[-a.k:])
            changes.append(late - early)
            jump = max(abs(y - x) for x, y in zip(v[lo:], v[lo + 1:], strict=False))  # from the early window on
            print(f"{row} seed {seed}: validations {steps[lo]}-{steps[a.early_end - 1]} {100 * early:.1f} %, "
                  f"{steps[-a.k]}-{steps[-1]} {100 * late:.1f} %; largest change between consecutive validations from {steps[lo]} "
                  f"{100 * jump:.1f} points")
    print(f"mean change {100 * statistics.mean(changes):+.1f} points over {len(changes)} curves")


if __name__ == "__main__":
    main()
