"""The runner as a hostile or unlucky user meets it: interrupted runs end KILLED and resume, a full
disk in a worker names its path, a stale error tag goes, nonsense in the tracking URI, the Ray
switch, --jobs and wall-time is a clear exit 2, and the commit recorded is this code's. The
train/evaluate calls are test_harness's double."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from test_harness import FAKE, HERE, SPEC, all_runs, empty_db, setup, wait_for  # noqa: F401  (fixtures)

from akgvp.errors import InputError
from akgvp.harness.runner import Backend, run_jobs
from akgvp.harness.tracking import Tracking

os.environ.setdefault("HF_HUB_OFFLINE", "1")

RUNNER = """
import sys
sys.path.insert(0, {here!r})
from akgvp.spec import check
from akgvp.harness.runner import run_jobs
from test_harness import FAKE
_, jobs = check({spec!r})
try:
    out = run_jobs(jobs[:1], runs_root={runs!r}, tracking_uri={uri!r}, parallel=1, backend=FAKE, show_progress=False)
except KeyboardInterrupt as e:
    sys.exit(128 + getattr(e, "signum", 2))
for o in out:
    print(o.job.variant, o.job.seed, o.action, o.status, o.run_id, flush=True)
"""


def _as_a_foreground_job() -> None:
    """SIGINT back to its default in the runner, as a terminal's foreground job has it: a shell
    without job control (CI, ``cmd &`` in a script) starts the suite with SIGINT ignored, every
    child inherits that, and Python then keeps ignoring Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _runner(tmp_path: Path, uri: str, runs_root: Path, env: dict) -> subprocess.Popen:
    script = RUNNER.format(here=str(HERE), spec=str(tmp_path / "spec.yaml"), runs=str(runs_root), uri=uri)
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], env={**os.environ, **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_as_a_foreground_job)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_an_interrupted_run_ends_killed_with_its_parent_and_resumes(setup, tmp_path, how):  # noqa: F811
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) or SIGTERM (to the
    runner only, as ``kill`` does): no run is left RUNNING, the seed run is KILLED saying why, its
    parent is written; the next invocation resumes the same run and ends it FINISHED, its error
    tag gone."""
    jobs, uri, runs_root = setup
    gate = tmp_path / "gate"
    proc = _runner(tmp_path, uri, runs_root, {"FAKE_GATE": str(gate), "PYTHONFAULTHANDLER": "1"})
    at_gate = lambda: bool(list(runs_root.glob("*/*/*/at-gate")))  # noqa: E731
    assert wait_for(at_gate, 120), proc.communicate(timeout=30)[1][-2000:]
    if how == "ctrl-c":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:  # say where it waits: faulthandler dumps every thread on SIGABRT
        os.kill(proc.pid, signal.SIGABRT)
        raise AssertionError("the runner did not exit after the signal; its threads:\n" + proc.communicate(timeout=30)[1][-6000:]) from None
    assert proc.returncode == 128 + (signal.SIGINT if how == "ctrl-c" else signal.SIGTERM), err[-2000:]
    runs, parents = all_runs(uri), all_runs(uri, parents=True)
    why = f"interrupted ({'SIGINT' if how == 'ctrl-c' else 'SIGTERM'})"  # a bare Ctrl-C's message is empty
    assert [r.info.status for r in runs] == ["KILLED"] and why in runs[0].data.tags["akgvp.error"], runs[0].data.tags["akgvp.error"]
    assert [p.info.status for p in parents] == ["KILLED"] and runs[0].data.tags["mlflow.parentRunId"] == parents[0].info.run_id
    gate.touch()
    again = _runner(tmp_path, uri, runs_root, {})
    out, err = again.communicate(timeout=240)
    assert again.returncode == 0, err[-2000:]
    assert out.split()[2:5] == ["resume", "finished", runs[0].info.run_id]
    run = Tracking(uri).client.get_run(runs[0].info.run_id)
    assert run.info.status == "FINISHED" and "akgvp.error" not in run.data.tags


def test_a_full_disk_in_a_worker_names_the_runs_folder(setup):  # noqa: F811
    jobs, uri, runs_root = setup

    def full(cfg, run_dir, log=None, resume=True):
        raise OSError(28, "No space left on device")  # e.g. from a library that names no file

    out = run_jobs(jobs[:1], runs_root=runs_root, tracking_uri=uri, executor="inline",
                   backend=Backend(full, FAKE.evaluate), show_progress=False)
    assert out[0].status == "failed" and out[0].error.startswith(f"InputError: {out[0].job.run_dir(runs_root.resolve())}: disk space")
    assert "disk space" in Tracking(uri).client.get_run(out[0].run_id).data.tags["akgvp.error"]


LOCAL_RAY = """
import json, sys
import psutil
from akgvp.spec import check
from akgvp.harness import executors
from akgvp.harness.runner import run_jobs
from test_harness import FAKE

seen = set()
start = executors.RayExecutor.start

def start_and_look(self, key, item):  # every Ray process is up once the first run is handed over
    start(self, key, item)
    self.ray.get(self.ray.remote(lambda: 0).remote())
    for p in [psutil.Process(), *psutil.Process().children(recursive=True)]:
        try:
            seen.update(f"{{c.laddr.ip}} {{p.name()}}" for c in p.net_connections("tcp") if c.status == psutil.CONN_LISTEN)
        except psutil.Error:
            pass

executors.RayExecutor.start = start_and_look
_, jobs = check({spec!r})
out = run_jobs(jobs[:1], runs_root={runs!r}, tracking_uri={uri!r}, executor="ray", backend=FAKE, show_progress=False)
print(json.dumps({{"status": [o.status for o in out], "listening": sorted(seen)}}))
"""


@pytest.mark.slow
def test_a_local_ray_listens_on_loopback_only(setup):  # noqa: F811
    """``--executor ray`` without ``--address`` starts a Ray of this machine: its GCS, raylet,
    dashboard agent, workers and the driver listen on 127.0.0.1 (Ray's default is every
    interface), and the run finishes on it."""
    import ipaddress
    import json

    jobs, uri, runs_root = setup
    script = LOCAL_RAY.format(spec=str(runs_root.parent / "spec.yaml"), runs=str(runs_root), uri=uri)
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")}
    env |= {"PYTHONPATH": os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")]), "RAY_USAGE_STATS_ENABLED": "0"}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["status"] == ["finished"]
    names = {s.split(" ", 1)[1] for s in out["listening"]}
    assert {"gcs_server", "raylet"} <= names, out["listening"]
    outside = [s for s in out["listening"] if not ipaddress.ip_address(s.split(" ")[0].removeprefix("::ffff:")).is_loopback]
    assert not outside, outside


@pytest.mark.parametrize("uri,expected", [
    ("foo://bar", "a tracking URI MLflow reads"),
    ("sqlite:///{tmp}/nope/mlflow.db", "a tracking store in an existing folder"),
    ("file://{tmp}/nope/mlruns", "a tracking store in an existing folder"),
])
def test_a_tracking_uri_mlflow_cannot_use_or_a_missing_folder_is_refused(tmp_path, uri, expected):
    uri = uri.format(tmp=tmp_path)
    with pytest.raises(InputError) as e:
        Tracking(uri)
    assert e.value.field == "--tracking-uri" and expected in e.value.expected
    assert not (tmp_path / "nope").exists()  # no empty store was made


@pytest.mark.parametrize("argv,flag", [
    (["run", "x.yaml", "--jobs", "0"], "--jobs/-j"), (["run", "x.yaml", "-j", "-3"], "--jobs/-j"),
    (["run", "x.yaml", "--seeds", "-1"], "--seeds"), (["wall-time", "--since", "1e20", "--out", "w.json"], "--since"),
    (["wall-time", "--since", "-5", "--out", "w.json"], "--since"),
])
def test_nonsense_numbers_for_the_harness_are_usage_errors(argv, flag, capsys):
    from akgvp.cli import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and f"argument {flag}: expected " in capsys.readouterr().err


def test_wall_time_from_the_future_is_refused(tmp_path, capsys):
    import time

    from akgvp.cli import main

    assert main(["wall-time", "--since", str(time.time() + 3600), "--out", str(tmp_path / "w.json")]) == 2
    assert "--since: expected a start in the past" in capsys.readouterr().err and not (tmp_path / "w.json").exists()


def test_an_untracked_copy_inside_another_repository_records_no_commit(tmp_path, monkeypatch):
    """The outer repository's HEAD says nothing about this code (nor is it "clean")."""
    import shutil

    from akgvp.harness import identity

    outer = tmp_path / "outer"
    outer.mkdir()
    git = lambda *a: subprocess.run(["git", *a], cwd=outer, check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    (outer / "README").write_text("another project\n")
    git("add", "README")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    copy = shutil.copytree(Path(identity.__file__).parents[2] / "akgvp", outer / "vendored" / "akgvp")
    monkeypatch.setattr(identity, "__file__", str(copy / "harness" / "identity.py"))
    assert identity.git_commit() == "unknown"
    assert identity.git_commit(copy.parent) == "unknown"
    monkeypatch.undo()
    assert len(identity.git_commit().split("+")[0]) == 40  # this checkout still names its HEAD


def test_a_local_worker_leaves_ctrl_c_to_the_runner():
    """A local worker ignores SIGINT (the runner ends it and marks its run), so Ctrl-C to the
    process group is acted on once, by the runner, not raced by each worker."""
    from akgvp.harness.executors import LocalExecutor

    out = []
    ex = LocalExecutor(signal.getsignal, 1)  # the worker reports its own SIGINT disposition
    try:
        ex.start("k", signal.SIGINT)
        assert wait_for(lambda: bool(out.extend(ex.poll()) or out), 120)
    finally:
        ex.close()
    assert out[0].error is None and out[0].result == signal.SIG_IGN
