"""Figure 3 from the tables' runs: the episode rule, the recorded episodes agree with it, the
stage's command on tiny runs of Table I and Table II."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from PIL import Image

from akgvp.cli import main
from akgvp.harness.figure3_report import FIGURE3_ROWS
from akgvp.harness.recordings import figure3_episodes
from akgvp.harness.tracking import Tracking

ROOT = Path(__file__).resolve().parents[1]


def test_rule_is_the_first_episode_of_each_of_three_room_types():
    # FloorPlan1-30 kitchens, 201-230 living rooms, 301-330 bedrooms, 401-430 bathrooms
    scenes = ["FloorPlan22", "FloorPlan22", "FloorPlan224", "FloorPlan422", "FloorPlan322", "FloorPlan222", "FloorPlan324"]
    assert figure3_episodes(scenes) == (0, 2, 4)
    assert figure3_episodes(["FloorPlan422", "FloorPlan322"]) == (1,)  # a room type the list lacks is skipped


def test_figure3_stage_draws_the_tables_runs_and_logs_their_recordings(tiny_data, tmp_path, capsys):
    """Table I's four navigators on tiny (Table II's figure is the same code on the zero-shot spec)."""
    common = ["--profile", "tiny", "--seeds", "0", "--data-root", str(tiny_data), "--weights", "random-init",
              "--imagenet-weights", "random-init", "--detector", "oracle", "--tracking-uri", f"sqlite:///{tmp_path / 'mlflow.db'}"]
    rows = [a for row in FIGURE3_ROWS for a in ("--variant", row)]
    spec, runs, out = str(ROOT / "experiments" / "main.yaml"), tmp_path / "runs", tmp_path / "reports"
    assert main(["run", spec, *common, *rows, "--executor", "inline", "--runs-root", str(runs), "--no-progress"]) == 0
    figure = ["figure3-report", spec, *common, "--runs-root", str(runs), "--out", str(out), "--dpi", "40"]
    assert main(figure) == 0
    printed = capsys.readouterr().out
    assert "replayed alone took the actions each run's evaluation counted" in printed, printed
    with Image.open(out / "figure3.png") as im:
        assert im.width > im.height > 100  # four columns, three episode rows
    t = Tracking(f"sqlite:///{tmp_path / 'mlflow.db'}")
    ci = t.client.search_runs([t.experiment_id("main")], "tags.`akgvp.variant` = 'AKGVP (CI)' and tags.`akgvp.seed` = '0'")[0]
    # the tiny test list holds 8 episodes per room type: the rule picks 0, 8, 16, which is what every run recorded
    arts = sorted(a.path for a in t.client.list_artifacts(ci.info.run_id, "rerun"))
    assert arts == ["rerun/figure3", "rerun/test-ep0-8-16.rrd"], arts
    assert [a.path for a in t.client.list_artifacts(ci.info.run_id, "rerun/figure3")] == ["rerun/figure3/tiny-main.rrd"]
    assert "rerun " in printed and (runs / "figure3" / "tiny-main.rrd").is_file()
    # a run's counted actions that the replay does not reproduce: the whole list is evaluated instead
    csv = next((runs / "main" / "baseline").glob("seed0-*")) / "eval" / "episodes.csv"
    lines = csv.read_text().splitlines()
    first = lines[1].split(",")
    first[4] = "9 9 9"  # episode 0's actions
    csv.write_text("\n".join([lines[0], ",".join(first), *lines[2:]]) + "\n")
    assert main(figure) == 0
    assert "evaluating the whole list" in capsys.readouterr().out
    # a missing run is named, exit 2
    shutil.rmtree(runs / "main" / "l-stde")
    assert main(figure) == 2
    assert "l-stde" in capsys.readouterr().err


def test_header_names_the_runs_commit_and_the_rule():
    from akgvp.harness.figure3_report import Shown, header
    from akgvp.spec import check, expand, with_overrides

    spec, _ = check(ROOT / "experiments" / "main.yaml")
    spec = with_overrides(spec, profile="tiny", seeds=[0], variants=list(FIGURE3_ROWS))
    shown = [Shown(j, "id", "abc123def") for j in expand(spec, ROOT / "experiments" / "main.yaml")]
    text = header(spec, shown, (0, 8, 16), "general")
    assert "runs' commit abc123def" in text and "first of each room type" in text and "episodes 0, 8, 16" in text


@pytest.mark.parametrize("family", ["main", "zeroshot"])
def test_dvc_stage_declares_both_figures(family):
    import yaml

    stage = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["figure3"]
    assert f"reports/${{profile}}/runs/{family}.json" in stage["deps"]
    outs = [next(iter(o)) for o in stage["outs"]]
    assert {"reports/${profile}/figure3.png", "reports/${profile}/figure3-zeroshot.png"} == set(outs)
