"""Tables from MLflow runs: mean ± sample std against hand-computed values, reference column,
provenance header, the three formats and the plots."""

from __future__ import annotations

import io
import math
import os
import shutil
from pathlib import Path

import pandas as pd
import pytest

from akgvp.harness import tables as T
from akgvp.harness.identity import identify
from akgvp.harness.tracking import Tracking
from akgvp.spec import check, expand, with_overrides

os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]

# Hand-computed: SR 0.70/0.74/0.78 -> mean 74.00 %, sample std sqrt((16+0+16)/2) = 4.00 %
# (population std would be 3.27); SPL 0.30/0.31/0.35 -> 32.00 %, sqrt((4+1+9)/2) = 2.65 %;
# DTS 0.5/0.4/0.6 -> 0.50 m, std 0.10 m.
CI = {0: {"SR": 0.70, "SPL": 0.30, "DTS": 0.5}, 1: {"SR": 0.74, "SPL": 0.31, "DTS": 0.4},
      2: {"SR": 0.78, "SPL": 0.35, "DTS": 0.6}}
# The argmax reading and the behaviour summary of the same runs: SR_argmax 0.20/0.30/0.40 ->
# 30.00 ± 10.00 %; mean length 20/30/40 -> 30.00 ± 10.00 actions; SR_far = SR_L5 = SR - 0.2.
for _s, _m in CI.items():
    _m.update({"SR_argmax": 0.2 + 0.1 * _s, "SPL_argmax": 0.1, "SR_L5": _m["SR"] - 0.2, "SR_far": _m["SR"] - 0.2,
               "SR_near": 0.9, "mean_length": 20.0 + 10 * _s, "done_without_target": 0.1, "step_limit": 0.2,
               **{f"action_{i}": 1 / 6 for i in range(6)}})


def test_mean_std_is_sample_std():
    m, s = T.mean_std([0.70, 0.74, 0.78])
    assert m == pytest.approx(0.74) and s == pytest.approx(0.04)
    assert math.isnan(T.mean_std([0.5])[1])
    assert T.cell(0.74, 0.04, "SR", 3) == "74.00 ± 4.00"
    assert T.cell(0.5, 0.1, "DTS", 3) == "0.50 ± 0.10"
    assert T.cell(0.5, math.nan, "SR", 1) == "50.00 (n=1)"
    assert T.cell(math.nan, math.nan, "SR", 0) == "—"


def test_paper_numbers_are_the_papers():
    p = T.paper_tables()
    assert "akgvp-icra2024.tex" in p["source"]
    assert p["tables"]["I"]["AKGVP (CI)"]["SR"] == [76.78, 0.51]
    assert p["tables"]["II"]["EmbCLIP"]["SPL"] == [15.76, 0.21]
    assert p["tables"]["III"]["CLIP, trained"]["SPL"] == [40.97, None]
    assert p["tables"]["IV"]["img"]["DTS"] == [1.37, None]
    assert len(p["tables"]["I"]) == 12


def _log(tracking: Tracking, job, metrics: dict[str, float] | None, status: str = "FINISHED") -> None:
    job = identify(job)  # as the runner logs it: the digest covers the data read
    _, run_id = tracking.claim(job)
    tr = tracking.tracker(run_id)
    tr.start(job)
    if metrics:
        tr.log_metrics({**metrics, "train_steps": job.cfg.train.total_steps}, job.cfg.train.total_steps)
        for step in (100, 200, 300):
            tr.log_metrics({"val_SR": metrics["SR"] * step / 300, "train_reward": step / 100}, step)
    tr.finish(status)


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    uri = f"sqlite:///{tmp_path_factory.mktemp('tables') / 'mlflow.db'}"
    spec, _ = check(ROOT / "experiments/main.yaml")
    spec = with_overrides(spec, profile="tiny", weights={"clip-rn50": "random-init", "imagenet-rn50": "random-init"})
    jobs = expand(spec, ROOT / "experiments/main.yaml")
    tracking = Tracking(uri)
    by = {(j.variant, j.seed): j for j in jobs}
    for seed, m in CI.items():
        _log(tracking, by[("AKGVP (CI)", seed)], m)
    _log(tracking, by[("Random", 0)], {"SR": 0.05, "SPL": 0.02, "DTS": 1.4})
    _log(tracking, by[("HOZ", 0)], {"SR": 0.99, "SPL": 0.99, "DTS": 0.0}, status="KILLED")  # unfinished
    demo = expand(with_overrides(spec, profile="demo"), ROOT / "experiments/main.yaml")
    _log(tracking, next(j for j in demo if j.variant == "AKGVP (CI)"), {"SR": 0.0, "SPL": 0.0, "DTS": 9.0})
    return spec, jobs, uri


def test_the_header_names_the_detector_file_and_its_threshold_rule():
    runs = pd.DataFrame({f"tags.{T.TAG}detector_stamp": ["learned detector demo-det64px, 800 steps, sha 1f235e9c0c30"] * 2,
                         f"tags.{T.TAG}detector_thresholds": ["max F0.5 on the corpus's held-out scenes"] * 2})
    assert T._detector_files(runs) == ("; file: learned detector demo-det64px, 800 steps, sha 1f235e9c0c30; "
                                       "thresholds: max F0.5 on the corpus's held-out scenes")
    assert T._detector_files(pd.DataFrame({"x": [1]})) == ""  # oracle / none: no file


def test_table_cells_from_runs(logged):
    spec, jobs, uri = logged
    t = T.build(spec, jobs, uri)
    rows = t.frame.set_index("Navigator")
    ci = rows.loc["AKGVP (CI)"]
    assert (ci["SR ours"], ci["SPL ours"], ci["DTS ours"]) == ("74.00 ± 4.00", "32.00 ± 2.65", "0.50 ± 0.10")
    assert ci["Seeds"] == "3" and ci["Steps"] == "300"
    assert (ci["SR paper"], ci["DTS paper"]) == ("76.78 ± 0.51", "0.35 ± 0.01")
    assert rows.loc["Random", "SR ours"] == "5.00 (n=1)"
    assert rows.loc["HOZ", "SR ours"] == "—" and rows.loc["HOZ", "Seeds"] == "0"  # KILLED run left out
    assert rows.loc["EmbCLIP", "SR paper"] == ""  # no published number
    assert rows.loc["VTNet (paper only)", "SR paper"] == "70.10 ± 1.00"
    assert rows.loc["VTNet (paper only)", "SR ours"] == ""
    assert t.provenance["runs"] == "4 finished of 33 expected"  # the demo-profile run is not ours
    # the header names the detector most rows read, and the upper-bound row that reads the oracle
    assert t.provenance["detector"].startswith("learned (pre-trained in-world")
    assert "; the oracle (ground truth) in 'AKGVP (CI), oracle detector'; file: unreadable: " in t.provenance["detector"]
    walker = rows.loc["Random walk + Done gate [diagnostic, ours]"]  # labelled as ours, no reference
    assert walker["SR paper"] == "" and "Random walk + Done gate" in t.provenance["diagnostics"]
    assert "RANDOM-INIT" in t.provenance["weights"] and t.provenance["profile"] == "tiny"


def test_write_all_formats_and_plots(logged, tmp_path: Path):
    spec, jobs, uri = logged
    files = T.write(spec, jobs, uri, tmp_path / "reports")
    names = sorted(f.name for f in files)
    assert names == ["tableI-main-bars.png", "tableI-main-curves.png", "tableI-main.csv", "tableI-main.md", "tableI-main.tex"]
    md = (tmp_path / "reports/tableI-main.md").read_text()
    assert md.startswith("# Table I: General navigation performance comparison")
    for key in ("world**: synthetic", "profile**: tiny", "weights**: clip-rn50-tiny@random-init", "seeds**: 0, 1, 2", "commit**", "sample standard deviation"):
        assert key in md
    assert "| AKGVP (CI) |" in md and "74.00 ± 4.00" in md
    csv = (tmp_path / "reports/tableI-main.csv").read_text()
    df = pd.read_csv(io.StringIO(csv), comment="#")
    assert df.set_index("Navigator").loc["AKGVP (CI)", "SPL ours"] == "32.00 ± 2.65"
    tex = (tmp_path / "reports/tableI-main.tex").read_text()
    assert r"74.00 $\pm$ 4.00" in tex and r"\begin{tabular}" in tex and "% world: synthetic" in tex
    for png in ("tableI-main-bars.png", "tableI-main-curves.png"):
        data = (tmp_path / "reports" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert T.curve_keys(["SR", "train_reward", "val_SR", "loss"]) == ["val_SR", "train_reward"]


def test_cli_tables(logged, tmp_path: Path, capsys):
    from akgvp.cli import main

    _, _, uri = logged
    out = tmp_path / "rep"
    assert main(["tables", str(ROOT / "experiments/main.yaml"), "--profile", "tiny", "--tracking-uri", uri, "--out", str(out),
                 "--weights", "random-init", "--imagenet-weights", "random-init"]) == 0
    assert (out / "tableI-main.md").is_file()
    shutil.copytree(out, "/tmp/akgvp-tables-preview", dirs_exist_ok=True) if os.environ.get("AKGVP_PREVIEW") else None


def test_argmax_reading_far_sr_and_departures_are_columns_and_header_lines(logged):
    spec, jobs, uri = logged
    t = T.build(spec, jobs, uri)
    ci = t.frame.set_index("Navigator").loc["AKGVP (CI)"]
    assert (ci["SR ours argmax"], ci["SPL ours argmax"], ci["SR_L5 ours"]) == ("30.00 ± 10.00", "10.00 ± 0.00", "54.00 ± 4.00")
    assert t.frame.set_index("Navigator").loc["Random", "SR ours argmax"] == "—"  # Random only samples
    assert "argmax" in t.provenance["readings"]
    assert "lr 0.01 (released 0.0001) (every trained row)" in t.provenance["departures"]  # the tiny budget's lr


def test_behaviour_summary_is_of_the_tables_runs(logged, tmp_path):
    from akgvp.harness import behaviour

    spec, jobs, uri = logged
    t = T.build(spec, jobs, uri)
    rows = behaviour.frame(t).set_index("Navigator")
    ci = rows.loc["AKGVP (CI)"]
    assert (ci["SR, L* <= 3 moves"], ci["SR, L* >= 4 moves"], ci["mean length"]) == ("90.00 ± 0.00", "54.00 ± 4.00", "30.00 ± 10.00")
    assert ci["Done"] == "16.67 ± 0.00" and rows.loc["HOZ", "mean length"] == "—"
    md, csv = behaviour.write(t, tmp_path)
    assert md.read_text().startswith("# Table I (main): how the test episodes went") and "departures" in csv.read_text()


def test_budget_report_checks_the_plateau_rule_on_every_seed(logged, tmp_path):
    from akgvp.harness import budget

    spec, jobs, uri = logged
    data = budget.report(spec, jobs, uri)
    ci = data["rows"]["AKGVP (CI)"]
    assert sorted(ci["seeds"]) == ["0", "1", "2"] and ci["seeds"]["0"]["steps"] == [100, 200, 300]
    assert not ci["at_plateau"] and not ci["seeds"]["0"]["last_two_within"]  # 2/3 SR -> SR: still climbing
    assert "Random" not in data["rows"] and "Random walk + Done gate" not in data["rows"]  # nothing to learn
    assert budget.seed_verdict([(1, 0.30), (2, 0.40), (3, 0.42)])["last_two_within"]
    assert not budget.seed_verdict([(1, 0.30), (2, 0.34)])["last_two_within"]
    files = budget.write(spec, jobs, uri, tmp_path)
    assert [f.suffix for f in files] == [".json", ".png"] and all(f.stat().st_size for f in files)
    # the file a budget is chosen from says what the curves were measured on
    prov = data["provenance"]
    assert prov["detector"].startswith("learned") and "RANDOM-INIT" in prov["weights"] and prov["runs"].startswith("4 finished")


def test_budget_command_writes_the_report_of_a_specs_runs(logged, tmp_path, monkeypatch):
    import json

    from akgvp.cli import main

    _spec, _jobs, uri = logged
    monkeypatch.chdir(ROOT)
    rc = main(["budget", "experiments/main.yaml", "--profile", "tiny", "--weights", "random-init",
               "--imagenet-weights", "random-init", "--tracking-uri", uri, "--out", str(tmp_path / "b")])
    data = json.loads((tmp_path / "b" / "tableI-main-budget.json").read_text())
    assert rc == 0 and (tmp_path / "b" / "tableI-main-budget.png").stat().st_size
    assert data["rows"]["AKGVP (CI)"]["seeds"]["1"]["val_SR"][-1] == pytest.approx(0.74)
