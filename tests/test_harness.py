"""The runner: MLflow logging, idempotent skip, resume of failed and kill -9'd runs, no duplicates.

The train/evaluate calls are replaced by the small double below (passed explicitly as a
``Backend``); the tiny-profile runs of every family with the real ones are in test_families.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from akgvp.harness.identity import identify
from akgvp.harness.runner import Backend, run_jobs
from akgvp.harness.tracking import Tracking, experiment_name
from akgvp.io import atomic_write_json
from akgvp.rl.evaluate import EvalResult
from akgvp.rl.train import TrainResult
from akgvp.spec import check

#: The fixture's data (tiny_data): random-init features, graphs from the oracle; the specs default to
#: in-world weights and the learned detector (the demo's), which the tiny fixture does not build.
RANDOM_INIT_WEIGHTS = {"clip-rn50": "random-init", "imagenet-rn50": "random-init"}

os.environ.setdefault("HF_HUB_OFFLINE", "1")
HERE = Path(__file__).resolve().parent

SPEC = """\
family: main
table: I
title: harness test
profile: tiny
seeds: [0, 1]
budget: {tiny: {train: {total_steps: 40, checkpoint_every: 10, val_every: 20}}}
variants:
  - {name: Alpha, overrides: {navigator: {name: baseline}}}
  - {name: Beta, overrides: {navigator: {name: akgvp-base}}}
"""


def fake_train(cfg, run_dir, log=None, resume=True):
    """Counts steps in chunks of checkpoint_every with a resumable JSON checkpoint; logs curves.
    With ``FAKE_GATE`` set, after its first chunk it writes ``at-gate`` in the run dir and waits
    until the file ``FAKE_GATE`` exists (an event, not a sleep: a test kills it there); a file
    ``fail-once`` in the run dir fails it once midway."""
    run_dir = Path(run_dir)
    ck = run_dir / "checkpoints" / "last.json"
    steps = json.loads(ck.read_text())["steps"] if resume and ck.is_file() else 0
    with open(run_dir / "calls.log", "a") as f:
        f.write(f"{os.getpid()} start {steps}\n")
    while steps < cfg.train.total_steps:
        if steps and os.environ.get("FAKE_GATE"):
            (run_dir / "at-gate").touch()
            assert wait_for(Path(os.environ["FAKE_GATE"]).exists, 120), "gate never opened"
        steps += cfg.train.checkpoint_every
        atomic_write_json(ck, {"steps": steps})
        point = {"train_reward": steps / 100 + cfg.seed}
        if steps % cfg.train.val_every == 0:
            point["val_SR"] = steps / cfg.train.total_steps / 2
        if log:
            log(point, steps)
        if (run_dir / "fail-once").is_file() and steps >= cfg.train.total_steps // 2:
            (run_dir / "fail-once").unlink()
            raise RuntimeError("simulated crash")
    return TrainResult(ck, ck, steps, [])


def fake_metrics(cfg) -> dict[str, float]:
    k = 0.1 if cfg.navigator.name == "baseline" else 0.5
    return {"SR": k + 0.1 * cfg.seed, "SPL": k / 2 + 0.05 * cfg.seed, "DTS": 1.0 - k - 0.1 * cfg.seed,
            "SR_L5": k, "SPL_L5": k / 2, "episodes": 8.0}


def fake_evaluate(checkpoint, cfg, out_dir, record=None):
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "episodes.csv").write_text("episode,success\n0,1\n")
    return EvalResult(fake_metrics(cfg), out_dir / "episodes.csv")


FAKE = Backend(train=fake_train, evaluate=fake_evaluate)


@pytest.fixture(scope="module")
def empty_db(tmp_path_factory) -> Path:
    """An initialised MLflow sqlite database (creating one costs ~10 s of migrations), copied per test."""
    path = tmp_path_factory.mktemp("mlflow") / "empty.db"
    Tracking(f"sqlite:///{path}").experiment_id("main")
    return path


@pytest.fixture
def setup(tmp_path: Path, empty_db: Path):
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(SPEC)
    _, jobs = check(spec_path)
    shutil.copy(empty_db, tmp_path / "mlflow.db")
    return jobs, f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "runs"


def all_runs(uri: str, family: str = "main", parents: bool = False) -> list:
    """The family's runs: the variant x seed runs, or (``parents=True``) the parent runs."""
    t = Tracking(uri)
    runs = t.client.search_runs([t.experiment_id(family)], max_results=1000)
    return [r for r in runs if (r.data.tags.get("akgvp.role") == "parent") == parents]


def test_runs_are_logged_and_a_rerun_skips_them(setup, capsys):
    jobs, uri, runs_root = setup
    out = run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert [o.status for o in out] == ["finished"] * 4
    runs = all_runs(uri)
    assert len(runs) == 4
    by_name = {r.info.run_name: r for r in runs}
    r = by_name["Table I | Beta | seed 1"]
    assert r.info.status == "FINISHED"
    assert r.data.params["train.total_steps"] == "40" and r.data.params["variant"] == "Beta"
    assert r.data.tags["akgvp.digest"] == identify(jobs[3]).digest and r.data.tags["akgvp.profile"] == "tiny"
    assert "RANDOM-INIT" in r.data.tags["akgvp.warning"]
    assert r.data.tags["akgvp.weights_stamp"] == "clip-rn50-tiny@random-init"
    assert r.data.tags["akgvp.git_commit"] != ""
    assert r.data.metrics["test_SR"] == pytest.approx(0.6) and r.data.metrics["train_steps"] == 40
    assert "SR" not in r.data.metrics  # SR alone never names a number (test_ / val_)
    hist = Tracking(uri).client.get_metric_history(r.info.run_id, "train_reward")
    assert [m.step for m in sorted(hist, key=lambda m: m.step)] == [10, 20, 30, 40]
    arts = {a.path for a in Tracking(uri).client.list_artifacts(r.info.run_id)}
    assert arts == {"checkpoint", "eval"}
    calls = sorted(runs_root.glob("*/*/*/calls.log"))
    before = [c.read_text() for c in calls]

    out = run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert [o.action for o in out] == ["skip"] * 4
    assert len(all_runs(uri)) == 4
    assert [c.read_text() for c in calls] == before  # train was not called again


def test_a_failed_run_is_resumed_in_the_same_mlflow_run(setup):
    jobs, uri, runs_root = setup
    d = identify(jobs[1]).run_dir(runs_root)  # the runner names folders by the full identity
    d.mkdir(parents=True)
    (d / "fail-once").touch()
    out = run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert [o.status for o in out] == ["finished", "failed", "finished", "finished"]
    failed_id = out[1].run_id
    assert Tracking(uri).client.get_run(failed_id).info.status == "FAILED"
    assert "simulated crash" in Tracking(uri).client.get_run(failed_id).data.tags["akgvp.error"]

    out = run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert [o.action for o in out] == ["skip", "resume", "skip", "skip"]
    assert out[1].run_id == failed_id and out[1].status == "finished"
    runs = all_runs(uri)
    assert len(runs) == 4 and {r.info.status for r in runs} == {"FINISHED"}
    starts = [line.split()[2] for line in (d / "calls.log").read_text().splitlines()]
    assert starts == ["0", "20"]  # continued from its checkpoint, not restarted
    assert "akgvp.error" not in Tracking(uri).client.get_run(failed_id).data.tags  # FINISHED now: no stale error


def wait_for(condition, timeout: float, poll: float = 0.05) -> bool:
    """Poll ``condition()`` until it holds (True) or ``timeout`` seconds pass (False)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll)
    return True


KILL_SCRIPT = """
import sys
sys.path.insert(0, {here!r})
from akgvp.spec import check
from akgvp.harness.runner import run_jobs
from test_harness import FAKE
_, jobs = check({spec!r})
run_jobs(jobs, runs_root={runs!r}, tracking_uri={uri!r}, parallel=2, backend=FAKE, show_progress=False)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.is_file() and stat.read_text().split(")")[-1].split()[0] == "Z")


@pytest.mark.slow
def test_kill_9_midway_then_rerun_no_duplicate_no_loss(setup, tmp_path: Path):
    _, uri, runs_root = setup
    (tmp_path / "spec.yaml").write_text(SPEC.replace("seeds: [0, 1]", "seeds: [0]"))
    _, jobs = check(tmp_path / "spec.yaml")
    script = KILL_SCRIPT.format(here=str(HERE), spec=str(tmp_path / "spec.yaml"), runs=str(runs_root), uri=uri)
    env = {**os.environ, "FAKE_GATE": str(tmp_path / "never")}  # both workers stop after chunk 1
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], env=env, start_new_session=True)
    at_gate = lambda: len(list(runs_root.glob("*/*/*/at-gate"))) == 2  # noqa: E731
    assert wait_for(at_gate, 120), "workers never reached the middle of their runs"
    os.kill(proc.pid, signal.SIGKILL)  # the runner itself, as kill -9 of `dvc repro`'s child would
    proc.wait(10)
    workers = {int(line.split()[0]) for f in runs_root.glob("*/*/*/calls.log") for line in f.read_text().splitlines()}
    assert wait_for(lambda: not any(_alive(p) for p in workers), 30), "workers outlived the killed runner"
    interrupted = {r.info.run_id for r in all_runs(uri) if r.info.status == "RUNNING"}
    assert interrupted, "nothing was running when killed"

    out = run_jobs(jobs, runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert all(o.status in ("finished", "skipped") for o in out)
    runs = all_runs(uri)
    assert len(runs) == len(jobs)  # none duplicated, none lost
    assert {r.info.status for r in runs} == {"FINISHED"}
    assert sorted(r.data.tags["akgvp.digest"] for r in runs) == sorted(identify(j).digest for j in jobs)
    assert interrupted <= {o.run_id for o in out if o.action == "resume"}
    for r in runs:  # resumed runs continue their curves: every chunk once at least, the last at 40
        steps = {m.step for m in Tracking(uri).client.get_metric_history(r.info.run_id, "train_reward")}
        assert steps == {10, 20, 30, 40}


def test_experiment_per_family_and_run_names(setup):
    jobs, uri, runs_root = setup
    run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    t = Tracking(uri)
    assert t.client.get_experiment_by_name(experiment_name("main")) is not None
    assert [r.info.run_name for r in all_runs(uri)] == ["Table I | Alpha | seed 0"]


def _score_of(lr: float) -> float:
    """The sweep double's val SR: best at lr = 1e-4, worse a decade away either side."""
    import math

    return max(0.0, 1.0 - abs(math.log10(lr) + 4.0) / 2.0)


def _score(cfg) -> float:
    return _score_of(cfg.train.lr)


def sweep_train(cfg, run_dir, log=None, resume=True):
    for steps in (10, 20, 30, 40):
        if log:
            log({"val_SR": _score(cfg) * steps / 40, "train_reward": 0.0}, steps)
    ck = Path(run_dir) / "ck.json"
    atomic_write_json(ck, {"steps": 40})
    return TrainResult(ck, ck, 40, [])


def sweep_evaluate(checkpoint, cfg, out_dir, record=None):
    assert cfg.eval.episodes == "val"  # a sweep never looks at the test episodes
    return EvalResult({"SR": _score(cfg), "SPL": 0.0, "DTS": 1.0}, None)


SWEEP = """
sweep:
  objective: SR
  intermediate: val_SR
  params:
    - {path: train.lr, kind: float, low: 1.0e-6, high: 1.0e-2, log: true}
    - {path: train.rollout, kind: int, low: 4, high: 12}
"""


def run_sweep(setup, tmp_path: Path, trials: int):
    """The SPEC + SWEEP study with the fake backend: ``trials`` trials, an Optuna sqlite storage."""
    from akgvp.harness.sweep import sweep
    from akgvp.spec import load_spec

    _, uri, runs_root = setup
    (tmp_path / "sweep.yaml").write_text(SPEC + SWEEP)
    spec = load_spec(tmp_path / "sweep.yaml")
    return sweep(spec, tmp_path / "sweep.yaml", trials, storage=f"sqlite:///{tmp_path / 'optuna.db'}",
                 tracking_uri=uri, runs_root=runs_root, backend=Backend(sweep_train, sweep_evaluate))


def test_sweep_trials_are_mlflow_runs_and_prune(setup, tmp_path: Path):
    import optuna

    _, uri, runs_root = setup
    study = run_sweep(setup, tmp_path, 6)
    assert len(study.trials) == 6
    assert set(study.best_params) == {"train.lr", "train.rollout"}
    assert study.best_value == pytest.approx(_score_of(study.best_params["train.lr"]))
    runs = {r.data.tags["akgvp.optuna_trial"]: r for r in all_runs(uri, "main-sweep")}
    assert len(runs) == 6
    for t in study.trials:
        r = runs[str(t.number)]
        assert r.data.params["eval.episodes"] == "val"
        assert float(r.data.params["train.lr"]) == pytest.approx(t.params["train.lr"])
        if t.state == optuna.trial.TrialState.PRUNED:
            assert r.info.status == "KILLED" and r.data.tags["akgvp.pruned"] == "true"
        else:
            assert t.state == optuna.trial.TrialState.COMPLETE and r.info.status == "FINISHED"
            assert r.data.metrics["val_SR_best"] == pytest.approx(t.value) and "test_SR" not in r.data.metrics
            steps = [m.step for m in Tracking(uri).client.get_metric_history(r.info.run_id, "val_SR")]
            assert len(steps) == len(set(steps))  # the curve's val_SR, once per step
    # the same study continues from its storage: two more trials, six kept
    again = run_sweep(setup, tmp_path, 2)  # the spec file is rewritten identically
    assert len(again.trials) == 8


def test_cli_sweep_without_params_is_an_input_error(setup, tmp_path: Path, capsys):
    from akgvp.cli import main

    (tmp_path / "s.yaml").write_text(SPEC)
    assert main(["sweep", str(tmp_path / "s.yaml"), "--trials", "1", "--tracking-uri", setup[1]]) == 2
    assert "sweep.params: expected at least one searchable hyperparameter" in capsys.readouterr().err



def test_a_relative_range_is_searched_around_the_profiles_own_value(setup, tmp_path: Path):
    """``relative: true``: low / high are factors of the resolved value (SPEC's tiny budget keeps
    the RunConfig's lr 1e-4, so 0.5x .. 2x is 5e-5 .. 2e-4); an int or a path without a number is
    refused, naming the field."""
    from akgvp.errors import InputError
    from akgvp.harness.sweep import sweep
    from akgvp.spec import load_spec

    _, uri, runs_root = setup
    rel = SWEEP.replace("low: 1.0e-6, high: 1.0e-2, log: true}", "low: 0.5, high: 2.0, log: true, relative: true}")
    (tmp_path / "rel.yaml").write_text(SPEC + rel)
    study = sweep(load_spec(tmp_path / "rel.yaml"), tmp_path / "rel.yaml", 4, storage=f"sqlite:///{tmp_path / 'optuna.db'}",
                  tracking_uri=uri, runs_root=runs_root, backend=Backend(sweep_train, sweep_evaluate))
    lrs = [t.params["train.lr"] for t in study.trials]
    assert len(set(lrs)) == 4 and all(5e-5 <= lr <= 2e-4 for lr in lrs), lrs
    with pytest.raises(Exception, match="factors 0 < .low. < .high. for a relative parameter"):
        (tmp_path / "bad.yaml").write_text(SPEC + SWEEP.replace("high: 12}", "high: 12, relative: true}"))
        load_spec(tmp_path / "bad.yaml")
    (tmp_path / "nopath.yaml").write_text(SPEC + rel.replace("path: train.lr,", "path: train.nothing,"))
    with pytest.raises(InputError, match=r"sweep.params\[train.nothing\].relative"):
        sweep(load_spec(tmp_path / "nopath.yaml"), tmp_path / "nopath.yaml", 1, storage=f"sqlite:///{tmp_path / 'o2.db'}",
              tracking_uri=uri, runs_root=runs_root, backend=Backend(sweep_train, sweep_evaluate))

TINY_ROWS = {"experiments/main.yaml": "AKGVP (CI)", "experiments/zeroshot.yaml": "AKGVP (Base)",
             "ablations/pretraining.yaml": "CLIP, frozen", "ablations/components.yaml": "f_img + f_obj"}


@pytest.mark.slow
def test_tiny_profile_run_of_each_family(tiny_data, tmp_path: Path, empty_db: Path):
    """One row of each paper family, one seed, the real train/evaluate, two at a time; then tables."""
    import torch

    from akgvp.cli import main
    from akgvp.spec import expand, with_overrides

    torch.set_num_threads(1)
    root = Path(__file__).resolve().parents[1]
    shutil.copy(empty_db, tmp_path / "mlflow.db")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    jobs = []
    for rel, row in TINY_ROWS.items():
        spec, _ = check(root / rel)
        spec = with_overrides(spec, profile="tiny", seeds=[0], variants=[row], data_root=tiny_data,
                              weights=RANDOM_INIT_WEIGHTS, detector="oracle")
        jobs += expand(spec, root / rel)
    out = run_jobs(jobs, runs_root=tmp_path / "runs", tracking_uri=uri, parallel=2, show_progress=False)
    # Table III "CLIP, frozen" is Table I "AKGVP (CI)" (same RunConfig x seed, same data): reused, not retrained
    assert [o.status for o in out] == ["finished", "finished", "skipped", "finished"], [o.error for o in out]
    assert out[2].action == "reuse" and out[2].run_id == out[0].run_id
    t = Tracking(uri)
    for o in out:
        run = t.client.get_run(o.run_id)
        assert run.info.status == "FINISHED"
        assert 0.0 <= run.data.metrics["test_SR"] <= 1.0 and run.data.metrics["test_DTS"] >= 0.0
        assert run.data.metrics["train_steps"] >= o.job.cfg.train.total_steps
        assert t.client.get_metric_history(o.run_id, "val_SR")
        assert {a.path for a in t.client.list_artifacts(o.run_id)} >= {"checkpoint", "eval"}
    assert out[1].job.cfg.train.zero_shot and out[1].job.cfg.eval.episodes == "zeroshot-test"
    ci = t.client.get_run(out[0].run_id)  # AKGVP (CI): the per-step TDE scale is logged
    assert -0.001 <= ci.data.metrics["test_tde_scale_mean"] <= 0.8 and ci.data.metrics["test_tde_steps"] > 0
    assert {a.path for a in t.client.list_artifacts(out[0].run_id, "eval")} >= {"eval/tde_scale.json", "eval/tde_scale.png"}
    again = run_jobs(jobs, runs_root=tmp_path / "runs", tracking_uri=uri, parallel=2, show_progress=False)
    assert [o.action for o in again] == ["skip", "skip", "reuse", "skip"]
    # every seed run has exactly one parent, in its own experiment; the reusing parent refers to it
    for o in out:
        run = t.client.get_run(o.run_id)
        parent = t.client.get_run(run.data.tags["mlflow.parentRunId"])
        assert parent.info.experiment_id == run.info.experiment_id and parent.data.tags["akgvp.role"] == "parent"
    (reusing,) = all_runs(uri, "pretraining", parents=True)
    assert reusing.data.tags["akgvp.reused_runs"] == out[0].run_id and out[0].run_id in reusing.data.tags["mlflow.note.content"]
    assert reusing.data.metrics["test_SR_mean"] == pytest.approx(t.client.get_run(out[0].run_id).data.metrics["test_SR"])
    assert reusing.data.tags["mlflow.source.git.commit"] and reusing.info.status == "FINISHED"

    reports = tmp_path / "reports"
    args = ["--profile", "tiny", "--seeds", "0", "--data-root", tiny_data, "--tracking-uri", uri, "--out", str(reports),
            "--weights", "random-init", "--imagenet-weights", "random-init", "--detector", "oracle"]
    assert main(["tables", *(str(root / r) for r in TINY_ROWS), *args]) == 0
    md = (reports / "tableIV-components.md").read_text()
    # "all four" writes Table I's AKGVP (CI) defaults out: the same run, reused (one identity rule)
    assert "2 finished of 7 expected; 1 reused from family main" in md and "(n=1)" in md
    tables = ["tableI-main", "tableII-zeroshot", "tableIII-pretraining", "tableIV-components"]
    assert {p.name for p in reports.glob("*.png")} == {f"{t}-{kind}.png" for t in tables for kind in ("bars", "curves", "budget")}


def test_dvc_hashes_of_the_runs_inputs_become_valid_tag_keys_and_outputs_are_not_tagged(tmp_path: Path, monkeypatch):
    from akgvp.harness.identity import dvc_hashes, provenance_tags

    feats = "data/synthetic/tiny/features/clip-rn50-tiny@random-init"
    (tmp_path / "dvc.lock").write_text(
        "schema: '2.0'\nstages:\n  features-clip:\n    cmd: x\n    outs:\n"
        f"    - path: {feats}\n      md5: abc123.dir\n"
        "    - path: data/synthetic/demo/features/clip-rn50@random-init\n      md5: other.dir\n"
        "  family@main:\n    cmd: y\n    outs:\n    - path: reports/demo/tables/tableI-main.md\n      md5: out1\n")
    monkeypatch.chdir(tmp_path)
    assert dvc_hashes()[feats] == "abc123.dir"
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    tags = provenance_tags(check(spec)[1][0])
    assert tags["akgvp.dvc.data/synthetic/tiny/features/clip-rn50-tiny_random-init"] == "abc123.dir"
    # only the run's inputs: not another profile's data, never the md5 of an output table
    assert [k for k in tags if k.startswith("akgvp.dvc.")] == ["akgvp.dvc.data/synthetic/tiny/features/clip-rn50-tiny_random-init"]


def test_a_run_busy_in_another_process_is_left_alone(setup):
    from akgvp.harness.runner import RunBusy, WorkItem, _lock, execute

    jobs, uri, runs_root = setup
    _, run_id = Tracking(uri).claim(jobs[0])
    held = _lock(jobs[0].run_dir(runs_root))  # as a live runner elsewhere would hold it
    try:
        with pytest.raises(RunBusy):
            execute(WorkItem(jobs[0], run_id, jobs[0].run_dir(runs_root), uri, FAKE))
        assert Tracking(uri).client.get_run(run_id).info.status == "RUNNING"  # not marked FAILED
    finally:
        held.close()
    assert execute(WorkItem(jobs[0], run_id, jobs[0].run_dir(runs_root), uri, FAKE))["SR"] == pytest.approx(0.1)


def test_git_commit_is_dirty_for_code_changes_but_not_for_pipeline_outputs(tmp_path):
    import subprocess

    from akgvp.harness.identity import git_commit

    def git(*a):
        subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "reports").mkdir()
    for name in ("code.py", "dvc.lock", "reports/t.md"):
        (tmp_path / name).write_text("a\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = git_commit(tmp_path)
    assert len(clean) == 40
    (tmp_path / "dvc.lock").write_text("b\n")
    (tmp_path / "reports/t.md").write_text("b\n")
    assert git_commit(tmp_path) == clean
    (tmp_path / "code.py").write_text("b\n")
    assert git_commit(tmp_path) == clean + "+dirty"


# ------------------------------------------------------------------------------- oracles


def two_checkpoint_train(cfg, run_dir, log=None, resume=True):
    """Writes distinct best.json and last.json (different content), as a real run whose best
    validation was not its last one does."""
    ck = Path(run_dir) / "checkpoints"
    atomic_write_json(ck / "best.json", {"which": "best", "steps": 20})
    atomic_write_json(ck / "last.json", {"which": "last", "steps": 40})
    if log:
        log({"val_SR": 0.5}, 20)
        log({"val_SR": 0.1}, 40)
    return TrainResult(ck / "best.json", ck / "last.json", 40, [])


def which_checkpoint_evaluate(checkpoint, cfg, out_dir, record=None):
    """The SR says which checkpoint was evaluated: 0.9 for best, 0.1 for anything else."""
    which = json.loads(Path(checkpoint).read_text())["which"]
    return EvalResult({"SR": 0.9 if which == "best" else 0.1, "SPL": 0.0, "DTS": 1.0}, None)


def test_the_runner_evaluates_and_logs_the_best_checkpoint_not_the_last(setup):
    jobs, uri, runs_root = setup
    out = run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline",
                   backend=Backend(two_checkpoint_train, which_checkpoint_evaluate), show_progress=False)
    assert out[0].status == "finished"
    t = Tracking(uri)
    run = t.client.get_run(out[0].run_id)
    assert run.data.metrics["test_SR"] == pytest.approx(0.9)  # the best-on-val checkpoint was evaluated
    assert [a.path for a in t.client.list_artifacts(out[0].run_id, "checkpoint")] == ["checkpoint/best.json"]


class Calls:
    n = 0


def first_two_good_train(cfg, run_dir, log=None, resume=True):
    """The first two trials of a study reach val SR 1.0 at every report; every later one 0.0.
    MedianPruner(n_startup_trials=2) must then stop trial 2 onwards at their first report."""
    good = Calls.n < 2
    Calls.n += 1
    for steps in (10, 20, 30, 40):
        if log:
            log({"val_SR": 1.0 if good else 0.0, "train_reward": 0.0}, steps)
    ck = Path(run_dir) / "ck.json"
    atomic_write_json(ck, {"steps": 40, "good": good})
    return TrainResult(ck, ck, 40, [])


def test_sweep_prunes_a_trial_that_falls_below_the_median(setup, tmp_path: Path):
    import optuna

    from akgvp.harness.sweep import sweep
    from akgvp.spec import load_spec

    _, uri, runs_root = setup
    (tmp_path / "sweep.yaml").write_text(SPEC + SWEEP)
    Calls.n = 0
    study = sweep(load_spec(tmp_path / "sweep.yaml"), tmp_path / "sweep.yaml", 4,
                  storage=f"sqlite:///{tmp_path / 'optuna.db'}", tracking_uri=uri, runs_root=runs_root,
                  backend=Backend(first_two_good_train, sweep_evaluate))
    states = [t.state for t in study.trials]
    assert states == [optuna.trial.TrialState.COMPLETE] * 2 + [optuna.trial.TrialState.PRUNED] * 2
    assert [max(t.intermediate_values) for t in study.trials[2:]] == [10, 10]  # stopped at the first report
    runs = {r.data.tags["akgvp.optuna_trial"]: r for r in all_runs(uri, "main-sweep")}
    assert [runs[str(i)].info.status for i in range(4)] == ["FINISHED", "FINISHED", "KILLED", "KILLED"]
    assert runs["2"].data.tags["akgvp.pruned"] == "true" and "akgvp.pruned" not in runs["0"].data.tags


def test_wall_time_record_names_the_cpu_commit_and_duration(tmp_path):
    """What `make demo` writes when it ends (reports/demo/make-demo.json)."""
    from akgvp.cli import main
    from akgvp.harness.identity import wall_time_record
    from akgvp.provenance import cpu_model

    rec = wall_time_record(1_000.0, "make demo", now=1_090.0)
    assert rec["wall_s"] == 90.0 and rec["wall_min"] == 1.5 and rec["cpu"] == cpu_model()
    assert rec["started"].startswith("1970-01-01T00:16:40") and rec["commit"]
    out = tmp_path / "t.json"
    assert main(["wall-time", "--since", "0", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["wall_s"] > 1e9
    (tmp_path / "file").write_text("")
    assert main(["wall-time", "--since", "0", "--out", str(tmp_path / "file" / "t.json")]) == 2  # a file is no folder


def test_wall_time_commit_is_dirty_for_code_changes_not_for_the_pipelines_outputs(tmp_path, monkeypatch):
    from akgvp.harness.identity import wall_time_record

    def git(*a):
        subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *a], cwd=tmp_path, check=True, capture_output=True)

    (tmp_path / "reports").mkdir()
    for f in ("a.py", "dvc.lock", "reports/t.md"):
        (tmp_path / f).write_text("0\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "x")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dvc.lock").write_text("1\n")
    (tmp_path / "reports" / "t.md").write_text("1\n")
    assert not wall_time_record(0.0, "make demo", now=1.0)["commit"].endswith("+dirty")
    (tmp_path / "a.py").write_text("1\n")
    assert wall_time_record(0.0, "make demo", now=1.0)["commit"].endswith("+dirty")


def _pid_unless_told_to_fail(item):
    if item == "fail":
        raise ValueError("told to fail")
    return os.getpid()


def test_local_workers_take_the_next_run_and_a_failed_run_gets_a_fresh_one():
    """The start-up (interpreter, torch, MLflow) is paid once per worker, not per run; a worker
    whose run raised is not reused."""
    from akgvp.harness.executors import LocalExecutor

    ex = LocalExecutor(_pid_unless_told_to_fail, 1)
    got = {}
    try:
        for key, item in enumerate(["a", "b", "fail", "c"]):
            ex.start(key, item)
            deadline = time.monotonic() + 60
            while key not in got and time.monotonic() < deadline:
                got.update({d.key: d for d in ex.poll()})
                time.sleep(0.05)
    finally:
        ex.close()
    assert got[0].result == got[1].result != got[3].result  # reused; replaced after the failure
    assert isinstance(got[2].error, ValueError) and "told to fail" in str(got[2].error)


def _imported(name):
    import sys

    return name in sys.modules


def test_a_prestarted_worker_imports_before_its_first_run_and_an_unused_one_closes_at_once():
    """``akgvp run`` starts its workers before reading the specs: each imports what a run needs
    (``warm``) before a run arrives, and one that never got a run is terminated, not awaited."""
    from akgvp.harness.executors import LocalExecutor

    ex = LocalExecutor(_imported, 1, warm=("wave",), prestart=1)  # a module nothing else here imports
    got = []
    try:
        assert len(ex.idle) == 1 and ex.idle[0].proc.is_alive()  # spawned before any run
        ex.start("k", "wave")
        assert wait_for(lambda: bool(got.extend(ex.poll()) or got), 120)
    finally:
        ex.close()
    assert got[0].error is None and got[0].result is True

    unused = LocalExecutor(_imported, 2, warm=("torch", "mlflow"), prestart=2)
    procs = [w.proc for w in unused.idle]
    t0 = time.monotonic()
    unused.close()
    assert time.monotonic() - t0 < 2.0 and not any(p.is_alive() for p in procs)
