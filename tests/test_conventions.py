"""MLflow / DVC conventions a user of those tools expects, with the fake backend."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_harness import FAKE, SPEC, all_runs, run_sweep, sweep_evaluate, sweep_train  # noqa: F401

from akgvp.harness.runner import run_jobs
from akgvp.harness.tracking import EXPERIMENT_KIND, KIND_TRAINING, Tracking
from akgvp.spec import check

#: The fixture's data (tiny_data): random-init features, graphs from the oracle; the specs default to
#: in-world weights and the learned detector (the demo's), which the tiny fixture does not build.
RANDOM_INIT_WEIGHTS = {"clip-rn50": "random-init", "imagenet-rn50": "random-init"}

os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def empty_db(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("mlflow") / "empty.db"
    Tracking(f"sqlite:///{path}").client.search_experiments()
    return path


@pytest.fixture
def setup(tmp_path: Path, empty_db: Path, monkeypatch):
    """A spec, a fresh database and the run's input data (episode lists, a store, graphs) in cwd."""
    monkeypatch.chdir(tmp_path)
    base = tmp_path / "data" / "synthetic" / "tiny"
    (base / "episodes").mkdir(parents=True)
    for split in ("val", "test"):
        (base / "episodes" / f"{split}.json").write_text(json.dumps({"header": {"split": split}, "episodes": []}))
    for kind in ("features", "graphs"):
        (base / kind / "clip-rn50-tiny@random-init").mkdir(parents=True)
        (base / kind / "clip-rn50-tiny@random-init" / "manifest.json").write_text(json.dumps({"kind": kind}))
    (tmp_path / "spec.yaml").write_text(SPEC)
    shutil.copy(empty_db, tmp_path / "mlflow.db")
    _, jobs = check(tmp_path / "spec.yaml")
    return jobs, f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "runs"


def test_experiment_is_tagged_to_open_on_training_runs(setup):
    jobs, uri, runs_root = setup
    run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    exp = Tracking(uri).client.get_experiment_by_name("akgvp-main")
    assert exp.tags[EXPERIMENT_KIND] == KIND_TRAINING == "custom_model_development"


def ui_bundle() -> str:
    """The installed MLflow UI's JavaScript (skips where the wheel ships none)."""
    import mlflow

    js = sorted((Path(mlflow.__file__).parent / "server" / "js" / "build" / "static" / "js").glob("*.js"))
    if not js:
        pytest.skip("this mlflow has no UI bundle")
    return "".join(f.read_text(errors="replace") for f in js)


def test_the_kind_and_the_view_query_are_values_the_installed_ui_knows():
    """Our tag value is the UI's own training kind, and the URL the docs and `akgvp run` print
    names the UI's training workflow through the parameter the UI reads (docs/harness.md)."""
    from akgvp.harness.tracking import UI_TRAINING_VIEW, ui_url

    js = ui_bundle()
    assert f'CUSTOM_MODEL_DEVELOPMENT="{KIND_TRAINING}"' in js and f'"{EXPERIMENT_KIND}"' in js
    key, value = UI_TRAINING_VIEW.split("=")
    assert f'MACHINE_LEARNING="{value}"' in js and f'.get("{key}")' in js
    assert ui_url("7") == "http://127.0.0.1:5000/#/experiments/7/runs?workflowType=machine_learning&viewStateShareKey=akgvp-table"


def test_the_shared_view_is_one_the_installed_ui_reads_and_shows_the_tables_numbers(setup):
    """The URL's view key names an experiment tag the UI loads as the page's state (its own
    'Share' format), whose columns are the UI's canonical keys of our metrics."""
    from akgvp.harness.tracking import SHARED_VIEW_KEY, SHARED_VIEW_PARAM, SHARED_VIEW_TAG

    js = ui_bundle()
    assert f'"{SHARED_VIEW_PARAM}"' in js and f'"{SHARED_VIEW_TAG}"' in js and '"selectedColumns"' in js
    assert 'I=(e,t)=>e+".`"+t+"`"' in js  # the UI's column key: metrics.`test_SR`
    jobs, uri, runs_root = setup
    run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    exp = Tracking(uri).client.get_experiment_by_name("akgvp-main")
    view = json.loads(exp.tags[SHARED_VIEW_TAG + SHARED_VIEW_KEY])
    shown = {c.split("`")[1] for c in view["selectedColumns"] if c.startswith("metrics.")}
    logged = {k for r in all_runs(uri) + all_runs(uri, parents=True) for k in r.data.metrics}
    assert {"test_SR", "test_SPL", "test_DTS", "test_SR_mean", "test_SR_std"} <= shown <= logged


def test_an_experiment_made_without_the_kind_gets_it(setup):
    _, uri, _ = setup
    t = Tracking(uri)
    t.client.create_experiment("akgvp-main")
    t.experiment_id("main")
    assert t.client.get_experiment_by_name("akgvp-main").tags[EXPERIMENT_KIND] == KIND_TRAINING


def test_standard_source_tags_and_the_dvc_experiment(setup, monkeypatch):
    jobs, uri, runs_root = setup
    monkeypatch.setenv("DVC_EXP_NAME", "tiny-exp")
    monkeypatch.setenv("DVC_EXP_BASELINE_REV", "a" * 40)
    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # a git checkout
    run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    tags = all_runs(uri)[0].data.tags
    assert len(tags["mlflow.source.git.commit"]) == 40 and "+" not in tags["mlflow.source.git.commit"]
    assert tags["mlflow.source.type"] == "LOCAL" and tags["mlflow.source.name"].startswith("akgvp run")
    assert tags["mlflow.user"]
    assert tags["akgvp.dvc.exp_name"] == "tiny-exp" and tags["akgvp.dvc.exp_baseline_rev"] == "a" * 40


def test_inputs_are_logged_as_datasets_with_digests(setup):
    jobs, uri, runs_root = setup
    run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    run = all_runs(uri)[0]
    got = {d.tags[0].value: d.dataset for d in run.inputs.dataset_inputs}
    assert set(got) == {"train_val", "test", "features", "graphs"}
    assert got["features"].name == "synthetic/tiny/features/clip-rn50-tiny@random-init"
    assert got["test"].name == "synthetic/tiny/episodes/test.json"
    assert len({d.digest for d in got.values()}) == 4 and all(d.digest for d in got.values())
    # a rerun of a resumed run logs them again: still one of each
    Tracking(uri).tracker(run.info.run_id).start(jobs[0])
    again = Tracking(uri).client.get_run(run.info.run_id)
    assert len(again.inputs.dataset_inputs) == 4


def test_parent_per_variant_holds_mean_and_std_of_its_nested_seeds(setup):
    jobs, uri, runs_root = setup
    run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    parents = {r.info.run_name: r for r in all_runs(uri, parents=True)}
    assert set(parents) == {"Table I | Alpha", "Table I | Beta"}
    beta = parents["Table I | Beta"]
    assert beta.info.status == "FINISHED"
    children = [r for r in all_runs(uri) if r.data.tags["akgvp.variant"] == "Beta"]
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {beta.info.run_id}
    assert beta.data.metrics["test_SR_mean"] == pytest.approx(0.55)  # seeds 0 and 1: 0.5, 0.6
    assert beta.data.metrics["test_SR_std"] == pytest.approx(0.0707107, rel=1e-5)
    assert beta.data.metrics["n_seeds"] == 2
    # a rerun that skips every run finds the same parents and keeps their numbers
    run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    again = {r.info.run_name: r for r in all_runs(uri, parents=True)}
    assert len(all_runs(uri, parents=True)) == 2
    assert again["Table I | Beta"].info.run_id == beta.info.run_id
    assert again["Table I | Beta"].data.metrics["test_SR_mean"] == pytest.approx(0.55)



def test_the_nesting_check_finds_a_loose_a_misplaced_and_a_doubled_parent(setup):
    """nesting_problems: nothing on what the runner nests; each way a seed run can show outside
    exactly one parent of its own experiment is named."""
    from akgvp.harness.parents import PARENT_TAG, nesting_problems

    jobs, uri, runs_root = setup
    run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    t = Tracking(uri)
    assert nesting_problems(t) == []
    seeds = all_runs(uri)
    other = t.client.create_run(t.experiment_id("zeroshot"), run_name="elsewhere", tags={"akgvp.role": "parent"})
    t.client.set_tag(seeds[0].info.run_id, PARENT_TAG, other.info.run_id)  # a parent in another experiment
    t.client.delete_tag(seeds[1].info.run_id, PARENT_TAG)  # loose
    t.client.set_tag(seeds[2].info.run_id, PARENT_TAG, seeds[3].info.run_id)  # under a seed run
    t.client.create_run(t.experiment_id("main"), run_name="Table I | Beta", tags={"akgvp.role": "parent"})  # twice
    problems = nesting_problems(t)
    assert [p for p in problems if seeds[0].info.run_id in p and "not a run of this experiment" in p]
    assert [p for p in problems if seeds[1].info.run_id in p and "has no parent" in p]
    assert [p for p in problems if seeds[2].info.run_id in p and "is not a parent run" in p]
    assert "akgvp-main: 'Table I | Beta' is 2 parents" in problems
    assert any("parent elsewhere" in p and "has no runs" in p for p in problems)

def duplicates(run_dir: Path, client, run_id: str) -> set[str]:
    """Files of ``run_dir`` whose bytes are also a file of the run's (local) MLflow artifact store."""
    from urllib.parse import unquote, urlparse

    from akgvp.rl.checkpoint import sha256

    root = Path(unquote(urlparse(client.get_run(run_id).info.artifact_uri).path))
    logged = {sha256(f) for f in root.rglob("*") if f.is_file()}
    assert logged, f"nothing logged under {root}"
    return {f.relative_to(run_dir).as_posix() for f in run_dir.rglob("*") if f.is_file() and f.stat().st_size and sha256(f) in logged}


def test_a_finished_run_keeps_one_copy_of_what_mlflow_holds_and_viz_finds_its_checkpoint(setup):
    from akgvp.harness.artifacts import KEPT
    from akgvp.rl.cli import _checkpoint
    from akgvp.viz.runs import resolve_run

    jobs, uri, runs_root = setup
    (out,) = run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    run_dir, client = out.job.run_dir(runs_root), Tracking(uri).client
    assert out.status == "finished"
    assert duplicates(run_dir, client, out.run_id) <= set(KEPT)  # the checkpoint only in MLflow
    assert not (run_dir / "checkpoints" / "last.json").exists()
    ptr = json.loads((run_dir / "checkpoints" / "last.json.mlflow.json").read_text())
    assert ptr["run_id"] == out.run_id and ptr["artifact_path"] == "checkpoint/last.json"
    found = _checkpoint(run_dir, str(run_dir / "checkpoints" / "last.json"))  # akgvp evaluate --checkpoint PATH
    assert json.loads(found.read_text()) == {"steps": 40} and "mlartifacts" in found.parts
    (run_dir / "config.json").write_text(out.job.cfg.model_dump_json())
    assert resolve_run(run_dir / "checkpoints" / "last.json").checkpoint == found  # akgvp viz RUN/checkpoints/...
    found.write_text("{}")  # an artifact that changed under the pointer is refused, naming it
    with pytest.raises(Exception, match="sha256"):
        _checkpoint(run_dir, str(run_dir / "checkpoints" / "last.json"))


def evaluate_then_fail_once(checkpoint, cfg, out_dir, record=None):
    """The fake evaluation; the first time, it names an artifact that does not exist, so the
    run fails after its checkpoint was logged to MLflow."""
    from test_harness import fake_evaluate

    ev = fake_evaluate(checkpoint, cfg, out_dir, record)
    flag = Path(out_dir).parent / "fail-after-logging"
    if flag.is_file():
        flag.unlink()
        ev.artifacts = [Path(out_dir) / "missing.png"]
    return ev


def test_a_run_that_failed_after_logging_keeps_its_checkpoint_and_resumes(setup):
    from akgvp.harness.identity import identify
    from akgvp.harness.runner import Backend

    jobs, uri, runs_root = setup
    run_dir = identify(jobs[0]).run_dir(runs_root)
    run_dir.mkdir(parents=True)
    (run_dir / "fail-after-logging").touch()
    backend = Backend(FAKE.train, evaluate_then_fail_once)
    (out,) = run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=backend, show_progress=False)
    assert out.status == "failed"
    client = Tracking(uri).client
    assert [a.path for a in client.list_artifacts(out.run_id, "checkpoint")] == ["checkpoint/last.json"]
    assert json.loads((run_dir / "checkpoints" / "last.json").read_text())["steps"] == 40  # still local
    (out,) = run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=backend, show_progress=False)
    assert out.status == "finished" and "start 40" in (run_dir / "calls.log").read_text()  # resumed, not restarted
    assert not (run_dir / "checkpoints" / "last.json").exists()


def test_sweep_is_a_parent_run_with_its_trials_nested(setup, tmp_path: Path):
    _, uri, runs_root = setup
    study = run_sweep(setup, tmp_path, 3)
    parents = all_runs(uri, "main-sweep", parents=True)
    assert len(parents) == 1 and parents[0].data.tags["akgvp.optuna_study"] == study.study_name
    trials = all_runs(uri, "main-sweep")
    assert len(trials) == 3 and {r.data.tags["mlflow.parentRunId"] for r in trials} == {parents[0].info.run_id}
    assert parents[0].data.metrics["val_SR_best"] == pytest.approx(study.best_value)
    client = Tracking(uri).client
    for r in trials:
        assert "SR" not in r.data.metrics and "test_SR" not in r.data.metrics  # validation only
        if r.info.status == "FINISHED":  # a trial keeps one copy of its logged files too
            (run_dir,) = runs_root.glob(f"main-sweep/*/{r.data.tags['akgvp.digest'][:12]}")
            assert duplicates(run_dir, client, r.info.run_id) <= {"eval/episodes.csv"}


def test_progress_outside_a_terminal_is_plain_lines(setup, capsys, monkeypatch):
    import re

    from akgvp.progress import PlainProgress, step_bar

    monkeypatch.setenv("AKGVP_PROGRESS_EVERY", "0")
    bar = step_bar(100, 0, "train x")
    assert isinstance(bar, PlainProgress)  # capsys' stderr is no TTY
    for _ in range(4):
        bar.update(25)
        bar.set_postfix(reward="0.10")
    bar.close()
    jobs, uri, runs_root = setup
    run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=True)
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b[" not in err  # no carriage returns, no terminal escapes
    lines = err.strip().splitlines()
    assert re.fullmatch(r"\[train x\] 100/100 steps \(100%\)  [\d,.]+ steps/s  ETA \S+  reward=0.10", lines[3])
    board = [ln for ln in lines if ln.startswith("[runs]")]
    assert board and re.fullmatch(r"\[runs\] 4/4 ended: 4 finished, 0 running, 0 failed, 0 skipped  "
                                  r"[\d,]+/160 steps  [\d,]+ steps/s  ETA \S+", board[-1])
    assert max(len(ln) for ln in lines) < 200


def test_scenes_build_in_a_log_prints_plain_lines(tmp_path: Path, capsys, monkeypatch):
    """``dvc repro > log``: the world build's progress is lines, never tqdm's carriage returns."""
    from akgvp.scenes.synthetic.build import build_world

    monkeypatch.setenv("AKGVP_PROGRESS_EVERY", "0")
    build_world("tiny", tmp_path, names=["FloorPlan1", "FloorPlan2"])
    err = capsys.readouterr().err
    assert "\r" not in err and "[scenes (tiny)] 2/2 scenes (100%)" in err, err


def test_dvc_metrics_and_plots_files_from_mlflow_and_skipped_runs_keep_their_numbers(setup, tmp_path: Path):
    import pandas as pd

    from akgvp.harness import tables
    from akgvp.harness.runner import write_summary
    from akgvp.spec import load_spec

    jobs, uri, runs_root = setup
    run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    again = run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert [o.action for o in again] == ["skip"] * 4
    write_summary(tmp_path / "summary.json", again)
    summary = json.loads((tmp_path / "summary.json").read_text())["runs"]
    assert [r["metrics"]["SR"] for r in summary] == pytest.approx([0.1, 0.2, 0.5, 0.6])

    spec = load_spec(tmp_path / "spec.yaml")
    files = tables.write_dvc(spec, jobs, uri, tmp_path / "metrics", tmp_path / "plots")
    m = json.loads((tmp_path / "metrics" / "main.json").read_text())
    assert set(m) == {"Alpha", "Beta"}
    assert m["Beta"]["SR"] == pytest.approx(0.55) and m["Beta"]["SR_std"] == pytest.approx(0.0707107, rel=1e-5)
    assert m["Alpha"]["SPL"] == pytest.approx(0.075) and m["Alpha"]["DTS"] == pytest.approx(0.85) and m["Alpha"]["n"] == 2
    curve = pd.read_csv(tmp_path / "plots" / "main.csv")  # one file per family, one line per validation
    assert list(curve.columns[:3]) == ["row", "step", "seeds"] and not curve.isna().any().any()  # no empty cell
    beta = curve[curve["row"] == "Beta"]
    assert list(beta["step"]) == [20, 40] and list(beta["seeds"]) == [2, 2]
    assert beta["val_SR"].tolist() == pytest.approx([0.25, 0.5])  # mean of seeds 0 and 1
    assert list(dict.fromkeys(curve["row"])) == ["Alpha", "Beta"]  # the spec's order
    assert len(files) == 2
    # the CLI: default table folder per profile, and the parents get the family's table files
    from akgvp.cli import main

    assert main(["tables", str(tmp_path / "spec.yaml"), "--tracking-uri", uri, "--metrics-dir", str(tmp_path / "m2")]) == 0
    assert (tmp_path / "reports" / "tiny" / "tables" / "tableI-main.md").is_file()
    t = Tracking(uri)
    for parent in all_runs(uri, parents=True):
        arts = {Path(a.path).name for a in t.client.list_artifacts(parent.info.run_id, "tables")}
        assert {"tableI-main.md", "tableI-main.csv", "tableI-main.tex", "main.json"} <= arts


def left_start(scene, start: int, actions: str) -> bool:
    """Whether ``actions`` (an episodes.csv cell) take the agent off its start cell."""
    state = int(start)
    for a in map(int, str(actions).split()):
        state = int(scene.transitions[state, a]) if a < scene.transitions.shape[1] else state
        if state // 16 != int(start) // 16:
            return True
    return False


@pytest.mark.slow
def test_the_smoke_pipelines_rows_differ_its_agents_move_its_sweep_trials_differ_and_runs_nest_once(tiny_pipeline_data, tmp_path: Path,
                                                                                                    empty_db: Path):
    """Table I at seed 0 as `dvc exp run -S profile=tiny` runs it (params.yaml's weights, scale and
    detector; the specs' tiny budget), the real train/evaluate: no two rows take the same actions
    on every episode (the tiny profile once left the policies near uniform, so rows had
    byte-identical episodes.csv), at least one of Figure 3's navigators leaves its start cell in
    Figure 3's episodes (once all twelve panels stayed there), and each FINISHED run keeps no
    local copy of what MLflow holds; its weights-only best checkpoint is found through the pointer.
    Then two trials of Table I's sweep on the same defaults: their validation curves (SR, SPL, DTS
    at each validation) differ (once two trials drew identical curves), and every seed and trial
    run is nested under exactly one parent of its own experiment."""
    import itertools

    import pandas as pd
    import torch

    from akgvp.harness.artifacts import KEPT
    from akgvp.harness.figure3_report import FIGURE3_ROWS
    from akgvp.harness.parents import nesting_problems
    from akgvp.harness.recordings import record_episodes
    from akgvp.harness.sweep import sweep
    from akgvp.rl.checkpoint import load_checkpoint, resolve_checkpoint
    from akgvp.rl.context import run_paths
    from akgvp.scenes.world import World
    from akgvp.spec import expand, with_overrides

    root, params = tiny_pipeline_data
    torch.set_num_threads(1)
    rel = Path(__file__).resolve().parents[1] / "experiments" / "main.yaml"
    spec, _ = check(rel)
    spec = with_overrides(spec, profile="tiny", seeds=[0], data_root=root, encoder_scale=params["encoder_scale"],
                          weights={"clip-rn50": params["weights"], "imagenet-rn50": params["imagenet_weights"]},
                          detector=params["detector"])
    jobs = expand(spec, rel)
    assert len(jobs) == len(spec.variants) >= 10
    shutil.copy(empty_db, tmp_path / "mlflow.db")
    out = run_jobs(jobs, runs_root=tmp_path / "runs", tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}",
                   executor="inline", show_progress=False)
    assert [o.status for o in out] == ["finished"] * len(jobs), [o.error for o in out]
    evals = {o.job.variant: pd.read_csv(o.job.run_dir(tmp_path / "runs") / "eval" / "episodes.csv") for o in out}
    same = [(a, b) for a, b in itertools.combinations(evals, 2) if list(evals[a]["actions"]) == list(evals[b]["actions"])]
    assert all(list(e["episode"]) == list(evals["Random"]["episode"]) for e in evals.values())  # the same fixed episodes
    assert not same, f"rows with identical actions on every episode: {same}"
    episodes = list(record_episodes(jobs[0].cfg))
    first = evals["Random"].iloc[episodes]
    scenes = {s.name: s for s in World.open(run_paths(jobs[0].cfg).scenes, sorted(set(first["scene"]))).scenes}
    moved = {row: [left_start(scenes[r["scene"]], r["start"], r["actions"]) for _, r in evals[row].iloc[episodes].iterrows()]
             for row in FIGURE3_ROWS}
    assert any(any(m) for m in moved.values()), f"no Figure 3 agent leaves its start cell: {moved}"
    t = Tracking(f"sqlite:///{tmp_path / 'mlflow.db'}")
    for o in out:
        run_dir = o.job.run_dir(tmp_path / "runs")
        assert duplicates(run_dir, t.client, o.run_id) <= set(KEPT)
        assert not (run_dir / "checkpoints" / "last.pt").exists()  # dropped once FINISHED
        best = load_checkpoint(resolve_checkpoint(run_dir / "checkpoints" / "best.pt"))
        assert best["optimizer"] is None and best["model"]  # weights only; last.pt kept the optimiser
        # every evaluated run logs the recording of Figure 3's episodes of its list
        arts = [a.path for a in t.client.list_artifacts(o.run_id, "rerun")]
        assert arts == ["rerun/test-ep0-8-16.rrd"], arts  # Figure 3's rule: the first of 3 room types, 8 per type
    rrd = t.client.download_artifacts(out[-1].run_id, "rerun/test-ep0-8-16.rrd", str(tmp_path))
    printed = subprocess.run([shutil.which("rerun") or str(Path(sys.executable).with_name("rerun")), "rrd", "print", rrd],
                             capture_output=True, text=True, check=True).stdout
    assert all(f"ep{e:04d}/" in printed for e in (0, 8, 16)), printed[:500]
    sweep(spec, rel, 2, storage=f"sqlite:///{tmp_path / 'optuna.db'}", tracking_uri=t.uri, runs_root=tmp_path / "runs")
    trials = [r for r in t.client.search_runs([t.experiment_id("main-sweep")]) if r.data.tags.get("akgvp.role") != "parent"]
    curves = [[[(m.step, m.value) for m in t.client.get_metric_history(r.info.run_id, k)] for k in ("val_SR", "val_SPL", "val_DTS")]
              for r in trials]
    assert len(trials) == 2 and all(len(c[0]) == 2 for c in curves), curves  # validations at 150 and 300 steps
    assert curves[0] != curves[1], f"two sweep trials with identical validation curves: {curves[0]}"
    assert not nesting_problems(t), nesting_problems(t)


def test_map_labels_do_not_overlap_and_the_target_keeps_its_label():
    import numpy as np

    from akgvp.viz.maplabels import LABEL_CHAR_W, LABEL_H, place_labels

    rng = np.random.default_rng(0)
    anchors = rng.uniform(0, 120, size=(30, 2)).astype(np.float32)  # crowded: 30 labels in 120 px
    texts = [f"Object{i % 7}" for i in range(30)]
    priority = [i == 29 for i in range(30)]
    at = place_labels(anchors, texts, priority=priority)
    assert not np.isnan(at[29]).any() and np.allclose(at[29], anchors[29])  # the target: at its box
    kept = [i for i in range(30) if not np.isnan(at[i, 0])]
    assert len(kept) >= 10
    for a in kept:
        for b in kept:
            if a < b:
                wa, wb = LABEL_CHAR_W * len(texts[a]), LABEL_CHAR_W * len(texts[b])
                apart_u = abs(at[a, 0] - at[b, 0]) >= (wa + wb) / 2 - 1e-3
                apart_v = abs(at[a, 1] - at[b, 1]) >= LABEL_H - 1e-3
                assert apart_u or apart_v, (a, b)


def test_subgoal_marker_is_shown_when_its_zone_has_no_cell_in_the_scene():
    import numpy as np

    from akgvp.viz.record import zone_mark
    from akgvp.viz.zones import ZoneLayout

    centers = np.array([[10.0, 20.0], [np.nan, np.nan]], dtype=np.float32)

    class Ctx:
        zones = ZoneLayout(np.zeros(3, dtype=np.int64), centers, np.ones((2, 2)))

    here, note = zone_mark(Ctx, 0, "subgoal")
    assert np.allclose(here, [10.0, 20.0]) and note == ""
    there, note = zone_mark(Ctx, 1, "subgoal")
    assert np.isfinite(there).all() and "no cell" in note
    assert not np.allclose(zone_mark(Ctx, 1, "current")[0], there)  # Z_C and Z_S do not cover each other


def test_dataset_logging_retries_the_unique_race_of_two_runs_starting_together(monkeypatch):
    """Two runs on a new database insert the same dataset rows; the loser retries (through the
    harness's client for a shared store) and links them."""
    from mlflow.exceptions import MlflowException

    from akgvp.harness import identity
    from akgvp.harness.tracking import SharedStoreClient

    monkeypatch.setattr(identity, "run_datasets", lambda cfg: ["ds"])
    monkeypatch.setattr("time.sleep", lambda s: None)

    class Client:
        calls = 0

        def log_inputs(self, run_id, datasets):
            Client.calls += 1
            if Client.calls == 1:
                raise MlflowException("(sqlite3.IntegrityError) UNIQUE constraint failed: datasets.experiment_id")

    identity.log_run_inputs(SharedStoreClient(Client()), "r", None)
    assert Client.calls == 2

    class Broken:
        def log_inputs(self, run_id, datasets):
            raise MlflowException("no such table: datasets")

    with pytest.raises(MlflowException, match="no such table"):
        identity.log_run_inputs(SharedStoreClient(Broken()), "r", None)
