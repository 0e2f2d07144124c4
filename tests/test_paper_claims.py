"""The claims report: claims recomputed from hand-made table CSVs, missing rows, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from akgvp.cli import main
from akgvp.errors import InputError
from akgvp.harness import paper_claims as C
from akgvp.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
D = " [diagnostic, ours]"

# Table I by hand (SR, SPL in %): CI 70 ± 4 is the best SR of the paper's rows, ahead of L-sTDE
# 66 ± 1 (intervals 66..74 and 65..67 meet at 66: the spreads overlap); Base has the best SPL.
ROWS_I = {"Random": ("5.00 ± 1.00", "2.00 ± 1.00"), f"Random walk + Done gate{D}": ("30.00 ± 2.00", "10.00 ± 1.00"),
          "Baseline": ("50.00 ± 2.00", "20.00 ± 1.00"), "EmbCLIP": ("90.00 ± 1.00", "1.00 ± 1.00"),
          "HOZ": ("60.00 ± 2.00", "25.00 ± 1.00"), "L-sTDE": ("66.00 ± 1.00", "28.00 ± 1.00"),
          "AKGVP (Base)": ("64.00 ± 3.00", "31.00 ± 1.00"), "AKGVP (CI)": ("70.00 ± 4.00", "30.00 ± 1.00")}
# Table II: CI drops 70 - 65 = 5, Baseline 50 - 20 = 30, L-sTDE 66 - 40 = 26.
ROWS_II = {"Baseline": ("20.00 ± 1.00", "5.00 ± 1.00"), "HOZ": ("30.00 ± 1.00", "9.00 ± 1.00"),
           "L-sTDE": ("40.00 ± 1.00", "12.00 ± 1.00"), "AKGVP (Base)": ("45.00 ± 1.00", "15.00 ± 1.00"),
           "AKGVP (CI)": ("65.00 ± 2.00", "20.00 ± 1.00")}
ROWS_III = {"ImageNet, frozen": ("60.00 ± 1.00", "1.00 ± 1.00"), "CLIP, frozen": ("70.00 ± 4.00", "1.00 ± 1.00"),
            "ImageNet, trained": ("50.00 ± 1.00", "1.00 ± 1.00"), "CLIP, trained": ("55.00 ± 1.00", "1.00 ± 1.00")}
ROWS_IV = {"f_obj only": ("20.00 ± 1.00", "1.00 ± 1.00"), "f_img only": ("30.00 ± 1.00", "1.00 ± 1.00"),
           "f_img + f_obj": ("50.00 ± 1.00", "1.00 ± 1.00"), "f_img + f_obj + f_gra": ("60.00 ± 1.00", "1.00 ± 1.00"),
           "all four": ("70.00 ± 4.00", "1.00 ± 1.00"), f"Random walk + Done gate{D}": ("10.00 (n=1)", "1.00 (n=1)")}


def _csv(rows: dict[str, tuple[str, str]], extra: str = "") -> str:
    head = "# table: hand-made\n# commit: abc123\n# weights: test\n"
    lines = ["Navigator,Seeds,Steps,SR ours,SPL ours,DTS ours,SR paper,SPL paper,DTS paper"]
    lines += [f'"{name}",{1 if "n=1" in sr else 3},"30",{sr},{spl},0.50 ± 0.01,,,' for name, (sr, spl) in rows.items()]
    return head + "\n".join(lines) + "\n" + extra


def _write(folder: Path, **over) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for t, rows in {"I": ROWS_I, "II": ROWS_II, "III": ROWS_III, "IV": ROWS_IV}.items():
        (folder / C.TABLE_FILES[t]).write_text(_csv(over.get(t, rows)))
    return folder


def _item(items: list[dict], cid: str) -> dict:
    return next(i for i in items if i["id"] == cid)


def test_claims_recomputed_from_hand_made_csvs(tmp_path):
    items = C.report(_write(tmp_path / "t"))
    best = _item(items, "I.ci-best-sr")
    assert best["holds"] is True and best["spreads_overlap"] is True  # 70-4 = 66 = 66+0... meets L-sTDE's 67
    assert {r["row"] for r in best["rows_compared"]} == {"Random", "Baseline", "HOZ", "L-sTDE", "AKGVP (Base)", "AKGVP (CI)"}
    assert _item(items, "I.base-best-spl")["holds"] is True
    drop = _item(items, "II.ci-loses-least")
    assert drop["holds"] is True
    assert [c["left_value"] for c in drop["comparisons"]] == [5.0, 5.0]
    assert [c["right_value"] for c in drop["comparisons"]] == [30.0, 26.0]
    assert drop["comparisons"][0]["spreads_overlap"] is False  # 5 ± sqrt(16+4) vs 30 ± sqrt(4+1)
    far = _item(items, "IV.obj-only-far-below")
    assert far["holds"] is True and far["comparisons"][0]["right_value"] == 35.0  # half of 70
    walker = _item(items, "I.every-row-beats-walker")  # EmbCLIP and released code count; Random does not
    assert walker["holds"] is True and "Random" not in [r["row"] for r in walker["rows_compared"]]
    assert _item(items, "IV.every-row-beats-walker")["spreads_overlap"] is None  # the walker's one seed has no std
    assert all(i["paper_holds"] in (True, None) for i in items)
    # L-sTDE now ahead of CI: the best-SR claim and "CI beats L-sTDE" fail
    items = C.report(_write(tmp_path / "u", I={**ROWS_I, "L-sTDE": ("71.00 ± 1.00", "28.00 ± 1.00")}))
    assert _item(items, "I.ci-best-sr")["holds"] is False
    assert _item(items, "I.ci-beats-lstde")["holds"] is False
    assert _item(items, "II.ci-loses-least")["holds"] is True  # its drop, 71 - 40 = 31, is still larger


def test_a_missing_row_gives_null_with_the_reason(tmp_path):
    folder = _write(tmp_path / "t")
    items = C.report(folder)
    oracle = _item(items, "I.oracle-bounds-learned")
    assert oracle["holds"] is None and oracle["spreads_overlap"] is None
    assert "AKGVP (CI), oracle detector" in oracle["reason"] and "tableI-main.csv" in oracle["reason"]
    rows = {**ROWS_I, "HOZ": ("—", "—")}
    hoz = _item(C.report(_write(tmp_path / "u", I=rows)), "I.hoz-baseline-random")
    assert hoz["holds"] is None and "no finished run" in hoz["reason"]


def test_cli_writes_both_files_and_bad_input_is_exit_2(tmp_path, capsys):
    folder, out = _write(tmp_path / "t"), tmp_path / "out"
    assert main(["paper-claims", "--tables", str(folder), "--out", str(out)]) == 0
    items = json.loads((out / "claims.json").read_text())
    assert isinstance(items, list) and {"claim", "table", "rows_compared", "holds", "spreads_overlap"} <= set(items[0])
    assert "AKGVP (CI) has the best SR of Table I" in (out / "claims.md").read_text()
    bad = tmp_path / "bad"
    _write(bad, III={**ROWS_III, "CLIP, trained": ("fifty", "1.00 ± 1.00")})
    assert main(["paper-claims", "--tables", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "tableIII-pretraining.csv" in err and "CLIP, trained" in err and "fifty" in err
    assert not (tmp_path / "o2").exists()  # nothing half-written
    (bad / C.TABLE_FILES["II"]).unlink()
    with pytest.raises(InputError, match="tableII-zeroshot.csv"):
        C.report(bad)
    (bad / C.TABLE_FILES["II"]).write_text("# only a header\nfoo,bar\n1,2\n")
    with pytest.raises(InputError, match="tableII-zeroshot.csv: columns"):
        C.report(bad)


def test_every_claim_holds_on_the_papers_own_numbers():
    """The rules read the paper's tables as the paper does (a mis-stated claim fails here)."""
    items = C.report(ROOT / "reports" / "demo" / "tables")
    paper = [i for i in items if i["paper_holds"] is not None]
    assert len(paper) >= 14 and all(i["paper_holds"] for i in paper), [i["id"] for i in paper if not i["paper_holds"]]


def test_claim_rows_are_the_specs_rows_and_references():
    specs = {"I": "experiments/main.yaml", "II": "experiments/zeroshot.yaml", "III": "ablations/pretraining.yaml",
             "IV": "ablations/components.yaml"}
    variants = {t: {v.name: v for v in load_spec(ROOT / p).variants} for t, p in specs.items()}
    tables = {t: C.TableData(Path(n), {}, {v: {} for v in variants[t]}, {v for v, x in variants[t].items() if x.diagnostic})
              for t, n in C.TABLE_FILES.items()}
    for claim in C.claims(tables):
        for t, row in claim.rows:
            assert row in variants[t], (claim.id, t, row)
            ref = variants[t][row].reference
            assert ref is None or C.PAPER_KEYS.get(t, {}).get(row, row) == ref, (claim.id, row, ref)
    assert math.isclose(C._paper_stat("IV", "f_obj only", "SR").mean, 9.47)


def _csv_with_readings(rows: dict[str, tuple[str, str, str, str]]) -> str:
    """Table I with our further columns: (SR, SR_L5, SR argmax) per row, SPL fixed."""
    head = "# table: hand-made\n"
    lines = ["Navigator,Seeds,Steps,SR ours,SPL ours,DTS ours,SR_L5 ours,SR ours argmax,SPL ours argmax,SR paper,SPL paper,DTS paper"]
    lines += [f'"{n}",3,"30",{sr},10.00 ± 1.00,0.50 ± 0.01,{far},{am},5.00 ± 1.00,,,' for n, (sr, far, am, _) in rows.items()]
    return head + "\n".join(lines) + "\n"


def test_far_argmax_and_ceiling_claims_read_their_own_columns_and_say_the_reading(tmp_path):
    folder = _write(tmp_path / "t")
    w, cap = f"Random walk + Done gate{D}", f"Shortest path + Done gate{D}"
    rows = {"Random": ("5.00 ± 1.00", "1.00 ± 1.00", "—", ""), w: ("30.00 ± 1.00", "10.00 ± 1.00", "—", ""),
            cap: ("90.00 ± 1.00", "88.00 ± 1.00", "—", ""), "Baseline": ("40.00 ± 1.00", "20.00 ± 1.00", "25.00 ± 1.00", ""),
            "AKGVP (Base)": ("60.00 ± 1.00", "40.00 ± 1.00", "35.00 ± 1.00", ""),
            "AKGVP (CI)": ("50.00 ± 1.00", "9.00 ± 1.00", "29.00 ± 1.00", "")}
    (folder / C.TABLE_FILES["I"]).write_text(_csv_with_readings(rows))
    items = C.report(folder)
    far = _item(items, "I.every-row-beats-walker-far")
    assert far["holds"] is False and far["metric"] == "SR_L5" and far["reading"] == "sampled"  # CI's 9 < 10
    arg = _item(items, "I.akgvp-argmax-beats-walker")
    assert arg["holds"] is False and arg["reading"] == "argmax, sampled"  # CI's 29 < the walker's 30
    assert [c["left_value"] for c in arg["comparisons"]] == [35.0, 29.0]
    near = _item(items, "I.akgvp-near-ceiling")  # 60 % of 90 = 54: Base 60 reaches it, CI 50 does not
    assert near["holds"] is False and [c["right_value"] for c in near["comparisons"]] == [54.0, 54.0]
    assert "| reading |" in C.to_markdown(items, C.read_tables(folder))
