"""The committed demo reports agree with each other: claims.json recomputed from a committed CSV
with its own parsing, not paper_claims', so a wrong rule there cannot agree with itself."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

REPORTS = Path(__file__).resolve().parents[1] / "reports" / "demo"
CELL = re.compile(r"^\s*(-?\d+(?:\.\d+)?)\s*±\s*(\d+(?:\.\d+)?)\s*$")


def _sr_column(path: Path) -> dict[str, float]:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    out = {}
    for row in csv.DictReader(lines):
        m = CELL.match(row["SR ours"])
        if m:
            out[row["Navigator"]] = float(m.group(1))
    return out


def test_hoz_baseline_random_claim_recomputed_from_table_i_csv():
    sr = _sr_column(REPORTS / "tables" / "tableI-main.csv")
    claims = {c["id"]: c for c in json.loads((REPORTS / "claims.json").read_text())}
    claim = claims["I.hoz-baseline-random"]
    assert claim["holds"] is (sr["HOZ"] > sr["Baseline"] > sr["Random"])
    ours = {r["row"]: r["SR"]["mean"] for r in claim["rows_compared"]}
    assert ours == {k: sr[k] for k in ("HOZ", "Baseline", "Random")}


def test_every_table_header_names_inworld_weights_the_learned_detector_and_finished_runs():
    for csv_file in sorted((REPORTS / "tables").glob("table*.csv")):
        head = "\n".join(ln for ln in csv_file.read_text().splitlines() if ln.startswith("#"))
        assert "@inworld" in head and "random-init" not in head.lower(), csv_file.name
        assert re.search(r"^# detector: learned ", head, re.M), csv_file.name
        done, expected = re.search(r"^# runs: (\d+) finished of (\d+) expected", head, re.M).groups()
        assert done == expected, csv_file.name
