"""Errors that reach the user, runs that cannot be claimed twice, inputs checked where
they are read. The runner tests use the train/evaluate double of test_harness."""

from __future__ import annotations

import os
import pickle
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_harness import FAKE, HERE, SPEC, all_runs, fake_evaluate

from akgvp.errors import InputError
from akgvp.harness.identity import identify
from akgvp.harness.runner import Backend, run_jobs
from akgvp.harness.tracking import Tracking
from akgvp.spec import check

os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def blank_db(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("mlflow") / "empty.db"
    Tracking(f"sqlite:///{path}").experiment_id("main")
    return path


@pytest.fixture
def rig(tmp_path: Path, blank_db: Path):
    """test_harness's two-variant, two-seed spec, an initialised MLflow db and a runs root."""
    import shutil

    (tmp_path / "spec.yaml").write_text(SPEC)
    shutil.copy(blank_db, tmp_path / "mlflow.db")
    return check(tmp_path / "spec.yaml")[1], f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "runs"


# ------------------------------------------------------------------ (1) errors cross processes


def test_input_error_survives_pickle():
    e = pickle.loads(pickle.dumps(InputError("f.json", "episodes[0].start", "a state index", 99999)))
    assert isinstance(e, InputError) and e.field == "episodes[0].start" and e.got == 99999
    assert str(e) == "f.json: episodes[0].start: expected a state index, got 99999"


def bad_input_train(cfg, run_dir, log=None, resume=True):
    raise InputError(Path(run_dir) / "features", "manifest.json", "a feature store (run `akgvp features build`)", "missing")


def test_a_workers_input_error_reaches_the_user_and_its_run_stays_failed(rig):
    jobs, uri, runs_root = rig
    out = run_jobs(jobs[:2], runs_root=runs_root, tracking_uri=uri, parallel=2,
                   backend=Backend(bad_input_train, fake_evaluate), show_progress=False)
    assert [o.status for o in out] == ["failed", "failed"]
    for o in out:
        assert o.error.startswith("InputError: ") and "manifest.json: expected a feature store" in o.error
        run = Tracking(uri).client.get_run(o.run_id)
        assert run.info.status == "FAILED"  # not overwritten KILLED
        assert "expected a feature store" in run.data.tags["akgvp.error"]


# ------------------------------------------------------------------ (2) claims


RUNNER = """
import sys
sys.path.insert(0, {here!r})
from akgvp.spec import check
from akgvp.harness.runner import run_jobs
from test_harness import FAKE
_, jobs = check({spec!r})
out = run_jobs(jobs, runs_root={runs!r}, tracking_uri={uri!r}, parallel={parallel}, backend=FAKE, show_progress=False)
for o in out:
    print(o.job.variant, o.job.seed, o.action, o.status, o.error, flush=True)
sys.exit(1 if any(o.status == "failed" for o in out) else 0)
"""


def _failure(stderr: str) -> str:
    """What a failed runner said: the lines of its traceback that name a file or an exception
    (a database error's SQL and parameters can fill any tail), then its last lines."""
    lines = stderr.splitlines()
    named = [ln for ln in lines if ln.lstrip().startswith("File ") or re.match(r"^[\w.]+(Error|Exception)\b", ln)]
    return "\n".join(named[-40:] + ["..."] + [ln[:300] for ln in lines[-5:]])


def _runner(tmp_path: Path, uri: str, runs_root: Path, parallel: int, env: dict | None = None) -> subprocess.Popen:
    script = RUNNER.format(here=str(HERE), spec=str(tmp_path / "spec.yaml"), runs=str(runs_root), uri=uri, parallel=parallel)
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], env={**os.environ, **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_a_write_that_loses_a_race_for_a_row_is_retried_and_nothing_else_is(monkeypatch):
    """MLflow's SQL store reads, then inserts: of two processes writing one row at once the second
    fails on the UNIQUE constraint, and the same call succeeds once the first has committed. Any
    other error is raised at once; reads are the client's own."""
    from mlflow.exceptions import MlflowException

    from akgvp.harness import tracking

    monkeypatch.setattr("time.sleep", lambda s: None)
    calls = []

    def set_tag(run_id, key, value):
        calls.append(key)
        if len(calls) == 1:
            raise MlflowException("(sqlite3.IntegrityError) UNIQUE constraint failed: tags.key, tags.run_uuid")
        return "ok"

    def broken(*a):
        calls.append("broken")
        raise MlflowException("(sqlite3.OperationalError) no such table: runs")

    class Client:
        def get_run(self, run_id):
            calls.append("read")
            raise MlflowException("UNIQUE constraint failed (a read is never retried)")

    client = tracking.SharedStoreClient(Client())
    client._client.set_tag, client._client.set_terminated = set_tag, broken
    assert client.set_tag("r", "mlflow.parentRunId", "p") == "ok" and calls == ["mlflow.parentRunId"] * 2
    calls.clear()
    with pytest.raises(MlflowException, match="no such table"):
        client.set_terminated("r", "FINISHED")
    with pytest.raises(MlflowException):
        client.get_run("r")
    assert calls == ["broken", "read"]


def test_two_runners_ending_one_row_together_make_one_parent(tmp_path: Path):
    """The parent is searched and, if missing, created under the store's lock: two runners that
    end one row at the same moment both search before either creates, without it."""
    import threading
    from types import SimpleNamespace

    from akgvp.harness.parents import parent_run

    made, barrier = [], threading.Barrier(2)

    class Client:
        def search_runs(self, exps, filter_string, max_results):
            found = list(made)
            time.sleep(0.3)  # the window in which the other runner searches too
            return found

        def create_run(self, exp, run_name, tags):
            made.append(SimpleNamespace(info=SimpleNamespace(run_id=f"parent-{len(made)}")))
            return made[-1]

    tracking = SimpleNamespace(uri=f"sqlite:///{tmp_path / 'mlflow.db'}", client=Client(), experiment_id=lambda family: "1")
    ids = []

    def end_row():
        barrier.wait()
        ids.append(parent_run(tracking, "main", "Table I | Random", "key", {}))

    threads = [threading.Thread(target=end_row) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(made) == 1 and ids == ["parent-0", "parent-0"]


@pytest.mark.slow
def test_two_runners_on_one_spec_and_a_new_db_finish_each_digest_exactly_once(tmp_path: Path):
    (tmp_path / "spec.yaml").write_text(SPEC)
    _, jobs = check(tmp_path / "spec.yaml")
    uri, runs_root = f"sqlite:///{tmp_path / 'new.db'}", tmp_path / "runs"  # a brand-new db: both migrate it
    procs = [_runner(tmp_path, uri, runs_root, 1) for _ in range(2)]
    outs = [p.communicate(timeout=240) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [_failure(o[1]) for o in outs]
    runs = all_runs(uri)
    assert sorted(r.data.tags["akgvp.digest"] for r in runs) == sorted(identify(j).digest for j in jobs)  # one per digest
    assert {r.info.status for r in runs} == {"FINISHED"}
    starts = [line for f in runs_root.glob("*/*/*/calls.log") for line in f.read_text().splitlines()]
    assert len(starts) == len(jobs) and all(s.endswith(" start 0") for s in starts)  # each trained once
    trained = [line for o, _ in outs for line in o.splitlines() if " finished" in line]
    assert len(trained) == len(jobs)  # split between the runners, none twice
    parents = [r.info.run_name for r in all_runs(uri, parents=True)]
    assert sorted(parents) == sorted(set(parents)) and parents, parents  # one parent per row, not one per runner


@pytest.mark.slow
def test_kill_9_of_one_worker_ends_only_its_run(rig, tmp_path: Path):
    _, uri, runs_root = rig
    gate = tmp_path / "gate"  # every run waits after its first chunk until this file exists
    proc = _runner(tmp_path, uri, runs_root, 2, {"FAKE_GATE": str(gate)})
    deadline = time.time() + 120
    held = lambda: sorted(runs_root.glob("*/*/*/at-gate"))  # noqa: E731
    while time.time() < deadline and not held():
        time.sleep(0.1)
    assert held(), "no run reached the gate"
    victim_dir = held()[0].parent  # killed mid-run, never between its FINISHED and its report
    os.kill(int((victim_dir / "calls.log").read_text().split()[0]), signal.SIGKILL)
    gate.touch()
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 1, err[-2000:]
    runs = all_runs(uri)
    status = sorted(r.info.status for r in runs)
    assert status == ["FINISHED", "FINISHED", "FINISHED", "KILLED"], out
    killed = next(r for r in runs if r.info.status == "KILLED")
    assert "killed by signal SIGKILL" in killed.data.tags["akgvp.error"]
    assert killed.data.tags["akgvp.digest"][:12] in victim_dir.name
    assert "killed by signal SIGKILL" in out


def test_a_dead_runners_claims_are_reaped_and_queued_runs_are_not_running(rig):
    from akgvp.harness.leases import ClaimTable, Owner, claim, claims_path, reap

    jobs, uri, runs_root = rig
    t = Tracking(uri)
    path = claims_path(uri, runs_root)
    ghost = ClaimTable(path, Owner(Owner.me().host, 2**22 + 7, 1.0))  # a PID that does not exist
    jobs = [identify(j) for j in jobs]
    action, run_id, _ = claim(ghost, t, jobs[0])
    assert action == "new" and t.client.get_run(run_id).info.status == "SCHEDULED"  # queued, not RUNNING
    t.client.update_run(run_id, status="RUNNING")  # as if a worker had started it, then the runner died
    me = ClaimTable(path)
    assert [c.digest for c in reap(me, t)] == [jobs[0].digest]
    run = t.client.get_run(run_id)
    assert run.info.status == "KILLED" and "died" in run.data.tags["akgvp.error"]
    assert claim(me, t, jobs[0])[:2] == ("resume", run_id)
    assert claim(ClaimTable(path, Owner("elsewhere", 1, 1.0)), t, jobs[0])[0] == "busy"


# ------------------------------------------------------------ reuse across families


def test_a_variant_equal_to_a_finished_run_of_another_family_reuses_it(rig, tmp_path: Path):
    jobs, uri, runs_root = rig
    run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    (tmp_path / "other.yaml").write_text(SPEC.replace("family: main\ntable: I", "family: pretraining\ntable: III"))
    _, other = check(tmp_path / "other.yaml")
    assert identify(other[0]).digest == identify(jobs[0]).digest
    out = run_jobs(other[:2], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    assert [o.action for o in out] == ["reuse", "new"]
    assert out[0].run_id == Tracking(uri).runs_with_digest("main", identify(jobs[0]).digest)[0].info.run_id
    assert len(list(runs_root.glob("pretraining/*/*/calls.log"))) == 1  # trained only the new one


# ------------------------------------------------------------------ (3) inputs checked where read


@pytest.fixture(scope="module")
def tiny_built(tiny_data):
    """The session's tiny world with episodes, CLIP features and graphs (conftest ``tiny_data``)."""
    return Path(tiny_data)


def _shadow(src: Path, dst: Path, copy: tuple[str, ...]) -> Path:
    """``dst``: the tiny world of ``src`` with its folders linked, those named in ``copy`` copied."""
    import shutil

    base, out = src / "synthetic" / "tiny", dst / "synthetic" / "tiny"
    out.mkdir(parents=True)
    for d in base.iterdir():
        (shutil.copytree(d, out / d.name) if d.name in copy else (out / d.name).symlink_to(d))
    return dst


def _cfg(root: Path, **kw):
    from akgvp.rl.config import RunConfig

    return RunConfig.model_validate({"profile": "tiny", "data_root": str(root), "encoder": {"weights": "random-init"}, **kw})


@pytest.mark.parametrize("change,field,expected", [
    ({"start": 99999}, "episodes[0].start", "a state index of"),
    ({"start": -1}, "episodes[0].start", "a state index of"),
    ({"start": True}, "episodes[0].start", "an integer"),
    ({"shortest": -6}, "episodes[0].shortest", "the scene's shortest path"),
    ({"scene": "other"}, "episodes[0]", ""),  # filled in below: another scene of the world
])
def test_episode_lists_are_checked_against_the_world_when_evaluation_reads_them(tiny_built, tmp_path, change, field, expected):
    import json

    from akgvp.rl.context import open_episodes

    root = _shadow(tiny_built, tmp_path / "data", ("episodes",))
    file = root / "synthetic" / "tiny" / "episodes" / "test.json"
    data = json.loads(file.read_text())
    ep = data["episodes"][0]
    if "scene" in change:  # moved to another scene of the world that is in the list's header
        change = {"scene": next(n for n in data["header"]["scenes"] if n != ep["scene"])}
    ep.update(change)
    file.write_text(json.dumps(data))
    with pytest.raises(InputError) as e:
        open_episodes(_cfg(root), "test")
    assert e.value.file == str(file) and e.value.field.startswith(field) and expected in e.value.expected


def test_feature_stores_are_verified_on_load(tiny_built, tmp_path):
    import numpy as np

    from akgvp.rl.context import open_builder
    from akgvp.scenes.world import World

    root = _shadow(tiny_built, tmp_path / "data", ("features",))
    store = next((root / "synthetic" / "tiny" / "features").iterdir())
    scene = sorted(d for d in store.iterdir() if d.is_dir())[0]
    world = World.open(root / "synthetic" / "tiny" / "scenes", [scene.name])
    a = np.load(scene / "image.npy", mmap_mode="r+")
    a[0, 0, 0, 0] = np.float16(a[0, 0, 0, 0]) + np.float16(1.0)  # one flipped value
    a.flush()
    del a
    with pytest.raises(InputError, match="sha256"):
        open_builder(_cfg(root), world)


def test_graph_files_carry_a_checksum_and_truncation_is_a_clear_error(tiny_built, tmp_path):
    from akgvp.graph.artifact import load_graphs

    root = _shadow(tiny_built, tmp_path / "data", ("graphs",))
    gdir = next((root / "synthetic" / "tiny" / "graphs").iterdir())
    npz = sorted((gdir / "continuous").glob("*.npz"))[0]
    npz.write_bytes(npz.read_bytes()[:-40])
    with pytest.raises(InputError) as e:
        load_graphs(gdir)
    assert e.value.file == str(npz) and e.value.field == "sha256" and "truncated" in e.value.expected


def test_a_checkpoint_of_another_navigator_is_a_clear_error(tmp_path):
    import torch

    from akgvp.rl.checkpoint import load_checkpoint, load_model_state, save_checkpoint

    path = save_checkpoint(tmp_path / "ck.pt", model=torch.nn.Linear(3, 2), optimizer=None, counters={})
    with pytest.raises(InputError) as e:
        load_model_state(torch.nn.GRU(3, 2), load_checkpoint(path), path, "baseline")
    assert e.value.file == str(path) and e.value.field == "model" and "navigator baseline" in e.value.expected


def test_a_truncated_savn_hdf5_is_a_clear_error_and_writes_no_feature_store(tmp_path):
    import h5py
    import numpy as np

    from akgvp.scenes.savn.features import FEATURE_FILE, write_feature_store

    class World:
        scenes = [type("S", (), {"name": "FloorPlan1", "n_states": 1})()]

    folder = tmp_path / "FloorPlan1"
    folder.mkdir()
    with h5py.File(folder / FEATURE_FILE, "w") as f:
        f["0.00|0.00|0|0"] = np.zeros((1, 2048, 7, 7), dtype=np.float32)
    data = (folder / FEATURE_FILE).read_bytes()
    (folder / FEATURE_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as e:
        write_feature_store(World(), {"FloorPlan1": folder}, None, tmp_path / "store", progress=False)
    assert e.value.file == str(folder / FEATURE_FILE) and "truncated" in e.value.expected
    assert not (tmp_path / "store").exists()


# ------------------------------------------------------------------ (5) provenance, (8) environment


def test_the_run_identity_covers_graph_features_and_episodes(tiny_built, tmp_path):
    import json

    from akgvp.harness.identity import data_identity

    root = _shadow(tiny_built, tmp_path / "data", ("graphs", "features", "episodes"))
    (tmp_path / "spec.yaml").write_text(SPEC.replace("profile: tiny", f"profile: tiny\ndefaults: {{data_root: {root}}}"))
    job = check(tmp_path / "spec.yaml")[1][2]  # Beta: akgvp-base reads graphs
    base = identify(job).digest
    data = data_identity(job.cfg)
    assert data["graph.zones"] == "4" and data["graph.epsilon"] == "0.5" and data["features.compute"] in ("fp32", "bf16")
    tiny = root / "synthetic" / "tiny"
    seen = {base}
    gman = next((tiny / "graphs").iterdir()) / "continuous" / "manifest.json"
    m = json.loads(gman.read_text())
    m["epsilon"] = 0.75  # a rebuilt graph
    gman.write_text(json.dumps(m))
    seen.add(identify(job).digest)
    sman = sorted((next((tiny / "features").iterdir())).glob("*/manifest.json"))[0]
    m = json.loads(sman.read_text())
    m["compute"] = "bf16" if m["compute"] == "fp32" else "fp32"  # the same store in the other compute mode
    sman.write_text(json.dumps(m))
    seen.add(identify(job).digest)
    ep = tiny / "episodes" / "test.json"
    ep.write_text(ep.read_text().replace('"seed": 0', '"seed": 1'))
    seen.add(identify(job).digest)
    assert len(seen) == 4 and identify(identify(job)).digest == identify(job).digest


def test_graph_settings_are_not_a_runconfig_field_that_nobody_reads(tmp_path):
    from akgvp.rl.config import RunConfig

    assert "graph" not in RunConfig.model_fields
    (tmp_path / "s.yaml").write_text(SPEC.replace("variants:", "defaults: {graph: {zones: 8}}\nvariants:"))
    with pytest.raises(InputError, match="defaults"):
        check(tmp_path / "s.yaml")


def test_git_commit_works_outside_the_repository_folder(tmp_path, monkeypatch):
    from akgvp.harness.identity import git_commit

    monkeypatch.chdir(tmp_path)
    head = git_commit()
    assert head != "unknown" and len(head.split("+")[0]) == 40


def test_runs_record_the_compute_environment_and_a_mixed_table_says_so(rig, tmp_path):
    from akgvp.harness import tables as T
    from akgvp.spec import load_spec

    jobs, uri, runs_root = rig
    run_jobs(jobs[:2], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    t = Tracking(uri)
    runs = all_runs(uri)
    tags = runs[0].data.tags
    assert tags["akgvp.env.cpu"] and tags["akgvp.env.torch"] and "akgvp.env.isa" in tags and "fp32" in tags["akgvp.env.dtypes"]
    assert tags["akgvp.env.matmul"] in ("torch", "onednn")  # the library that computed the products
    spec = load_spec(tmp_path / "spec.yaml")
    assert "MIXED" not in T.build(spec, jobs, uri).provenance["compute"]
    t.client.set_tag(runs[0].info.run_id, "akgvp.env.cpu", "Some Other CPU")
    assert "MIXED" in T.build(spec, jobs, uri).provenance["compute"]


def test_a_reused_run_is_named_in_the_table(rig, tmp_path):
    from akgvp.harness import tables as T
    from akgvp.spec import load_spec

    jobs, uri, runs_root = rig
    run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    (tmp_path / "other.yaml").write_text(SPEC.replace("family: main\ntable: I", "family: pretraining\ntable: III"))
    _, other = check(tmp_path / "other.yaml")
    run_jobs(other[:1], runs_root=runs_root, tracking_uri=uri, executor="inline", backend=FAKE, show_progress=False)
    table = T.build(load_spec(tmp_path / "other.yaml"), other, uri)
    assert "1 reused from family main" in table.provenance["runs"] and "Alpha" in table.provenance["runs"]
    assert table.stats.loc[0, "n"] == 1


# ------------------------------------------------------------------ (4) specs


HEAD = "family: main\ntable: I\ntitle: t\n"


@pytest.mark.parametrize("text,field,expected", [
    (HEAD + "title: again\nvariants: [{name: A}]\n", "line 4", "expected each key once per mapping, got \"'title' again"),
    (HEAD + "seeds: [-1]\nvariants: [{name: A}]\n", "seeds[0]", "greater than or equal to 0"),
    (HEAD + "seeds: [9223372036854775808]\nvariants: [{name: A}]\n", "seeds[0]", "less than or equal to 4294967295"),
    (HEAD + "seeds: [true]\nvariants: [{name: A}]\n", "seeds[0]", "expected an integer (true/false is not a number)"),
    (HEAD + "variants: [{name: A, overrides: {encoder: {weights: /nope/w.pt}}}]\n", "variants[0].overrides.encoder.weights", "existing weights file"),
    (HEAD + "weights: {clip-rn50: nope.pt}\nvariants: [{name: A}]\n", "weights.clip-rn50", "existing weights file"),
    (HEAD + "profile: tiny\nbudget: {demo: {train: {total_steps: -5}}}\nvariants: [{name: A}]\n", "budget.demo.train.total_steps", "greater than"),
])
def test_spec_check_refuses_bad_specs_with_exit_2(tmp_path, capsys, text, field, expected):
    from akgvp.cli import main

    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        check(p)
    assert e.value.file == str(p) and field in e.value.field and expected in str(e.value), str(e.value)
    assert main(["spec", "check", str(p)]) == 2
    assert capsys.readouterr().err.startswith(f"akgvp: error: {p}: ")


def test_a_spec_that_is_not_utf8_is_a_clear_error(tmp_path, capsys):
    from akgvp.cli import main

    p = tmp_path / "s.yaml"
    p.write_bytes((HEAD + "variants: [{name: \xc9t\xe9}]\n").encode("latin-1"))
    assert main(["spec", "check", str(p)]) == 2
    assert "expected UTF-8 text" in capsys.readouterr().err


# ------------------------------------------------------------------ (6) disk full


def _enospc(*_a, **_k):
    raise OSError(28, "No space left on device")


def test_a_full_disk_is_an_error_naming_the_path(tmp_path, monkeypatch, capsys):
    import numpy as np

    from akgvp import io as aio
    from akgvp.cli import main

    monkeypatch.setattr(aio.os, "fsync", _enospc)
    with pytest.raises(InputError) as e:  # checkpoints, manifests, progress files
        aio.atomic_write_bytes(tmp_path / "ck.pt", b"x" * 10)
    assert e.value.file == str(tmp_path / "ck.pt") and e.value.field == "disk space" and "no space left" in str(e.value)
    assert not list(tmp_path.iterdir())
    monkeypatch.undo()
    monkeypatch.setattr(aio.os, "posix_fallocate", _enospc)
    np.lib.format.open_memmap(tmp_path / "image.npy.partial", mode="w+", dtype=np.float16, shape=(4, 8))
    with pytest.raises(InputError) as e:  # the features memmap: an error before writing, not SIGBUS
        aio.preallocate(tmp_path / "image.npy.partial", 64)
    assert e.value.file == str(tmp_path / "image.npy.partial")
    monkeypatch.undo()
    with pytest.raises(InputError) as e, aio.atomic_dir(tmp_path / "scene") as d:  # scene / graph folders
        raise OSError(28, "No space left on device", str(d / "frames.npy"))
    assert e.value.file == str(tmp_path / "scene") and not (tmp_path / "scene").exists()
    monkeypatch.setattr("akgvp.harness.cli.cmd_check", lambda args: _enospc())
    assert main(["spec", "check", "x.yaml"]) == 2
    assert "disk space" in capsys.readouterr().err


# ------------------------------------------------------------------ (7) real-data edges


SAVN_FIXTURE = HERE / "fixtures" / "savn" / "FloorPlan1"


@pytest.fixture
def scene_cli(monkeypatch):
    import akgvp.cli
    import akgvp.scenes.cli

    monkeypatch.setattr(akgvp.cli, "COMMAND_MODULES", ("akgvp.scenes.cli",))
    monkeypatch.setattr(akgvp.scenes.cli, "SCENE_COMMAND_MODULES", ("akgvp.scenes.savn.commands", "akgvp.scenes.synthetic.commands"))
    return akgvp.cli.main


def test_a_floorplan_number_beyond_itHOR_is_refused(tmp_path, scene_cli, capsys):
    import shutil

    folder = shutil.copytree(SAVN_FIXTURE, tmp_path / "in" / "FloorPlan999")
    assert scene_cli(["scenes", "import", "--format", "savn", str(folder), "--data-root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "FloorPlan999: room_type: expected an iTHOR FloorPlan number" in err


def test_out_of_profile_folders_are_reported_and_verify_takes_scenes(tmp_path, scene_cli, capsys):
    import shutil

    src = tmp_path / "in"
    shutil.copytree(SAVN_FIXTURE, src / "FloorPlan1")
    shutil.copytree(SAVN_FIXTURE, src / "FloorPlan29")  # not a tiny-profile scene
    assert scene_cli(["scenes", "import", "--format", "savn", str(src), "--data-root", str(tmp_path), "--profile", "tiny"]) == 0
    err = capsys.readouterr().err
    assert "FloorPlan29" in err and "not in profile 'tiny'" in err
    assert scene_cli(["scenes", "import", "--format", "savn", str(src), "--data-root", str(tmp_path), "--profile", "tiny",
                      "--scenes", "FloorPlan29"]) == 0
    capsys.readouterr()
    assert scene_cli(["scenes", "verify", "--world", "savn", "--profile", "tiny", "--data-root", str(tmp_path),
                      "--scenes", "FloorPlan29"]) == 0
    assert "1/1 scenes verified" in capsys.readouterr().out


def test_public_clip_maps_with_a_random_text_tower_warn(tmp_path, scene_cli, capsys):
    import shutil

    src = shutil.copytree(SAVN_FIXTURE, tmp_path / "in" / "FloorPlan1")
    scene_cli(["scenes", "import", "--format", "savn", str(src), "--data-root", str(tmp_path), "--profile", "tiny",
               "--features", "clip_featuremap.hdf5", "--weights", "random-init"])
    assert "RANDOM text tower" in capsys.readouterr().err


def test_deterministic_pins_fp32_and_threads_and_refuses_a_bf16_store(tiny_built, tmp_path):
    import json

    from akgvp.harness.identity import make_deterministic

    root = _shadow(tiny_built, tmp_path / "data", ("features",))
    manifests = sorted(next((root / "synthetic" / "tiny" / "features").iterdir()).glob("*/manifest.json"))
    for f in manifests:  # as `features build --deterministic` writes them (auto may have chosen bf16 here)
        f.write_text(json.dumps({**json.loads(f.read_text()), "compute": "fp32"}))
    text = SPEC.replace("profile: tiny", f"profile: tiny\ndefaults: {{data_root: {root}, train: {{bf16: true, threads: 2}}}}")
    (tmp_path / "spec.yaml").write_text(text)
    job = check(tmp_path / "spec.yaml")[1][0]
    det = make_deterministic(job)
    assert (det.cfg.train.bf16, det.cfg.eval.bf16, det.cfg.train.threads, det.cfg.train.matmul) == (False, False, 1, "torch")
    assert det.digest != job.digest
    manifests[0].write_text(json.dumps({**json.loads(manifests[0].read_text()), "compute": "bf16"}))
    with pytest.raises(InputError, match="fp32 under --deterministic"):
        make_deterministic(job)
