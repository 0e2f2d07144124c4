"""``akgvp run --executor ray`` against a Ray cluster this test starts with ``--node-ip-address
127.0.0.1`` (its own temp dir and ports; stopped by its process group, never ``ray stop``). The
Ray akgvp starts itself without ``--address`` is tests/test_runner_reliability.py's."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

HERE = Path(__file__).resolve().parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    """``ray start --head --block`` on loopback; workers see tests/ (for the fake backend)."""
    port = _free_port()
    tmp = Path(f"/tmp/ray-akgvp-{os.getpid()}")  # short: Ray's socket paths must fit 107 bytes
    ray = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    import secrets

    token = secrets.token_hex(32)  # Ray 2.61 refuses a cluster without an auth token; the driver reads it too
    previous = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = token
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
           "RAY_USAGE_STATS_ENABLED": "0"}
    log = open(tmp_path_factory.mktemp("ray") / "head.log", "w")  # noqa: SIM115
    proc = subprocess.Popen([ray, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port),
                             "--num-cpus", "2", "--include-dashboard", "false", "--temp-dir", str(tmp),
                             "--disable-usage-stats"], env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            ok = subprocess.run([ray, "status", "--address", address], env=env, capture_output=True).returncode == 0
            if ok:
                break
            assert proc.poll() is None, Path(log.name).read_text()[-2000:]
            time.sleep(2)
        else:
            pytest.fail("Ray head did not come up in 120 s")
        yield address
    finally:
        import ray as ray_mod

        ray_mod.shutdown()
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)
        if previous is None:
            os.environ.pop("RAY_AUTH_TOKEN", None)
        else:
            os.environ["RAY_AUTH_TOKEN"] = previous


@pytest.mark.slow
def test_runs_on_a_ray_cluster_on_loopback(ray_head, tmp_path: Path):
    from test_harness import FAKE, SPEC

    from akgvp.harness.runner import run_jobs
    from akgvp.harness.tracking import Tracking
    from akgvp.spec import check

    (tmp_path / "spec.yaml").write_text(SPEC)
    _, jobs = check(tmp_path / "spec.yaml")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    out = run_jobs(jobs, runs_root=tmp_path / "runs", tracking_uri=uri, executor="ray", address=ray_head,
                   backend=FAKE, show_progress=False)
    assert [o.status for o in out] == ["finished"] * 4, [o.error for o in out]
    pids = {line.split()[0] for f in (tmp_path / "runs").glob("*/*/*/calls.log") for line in f.read_text().splitlines()}
    assert str(os.getpid()) not in pids  # the work ran in Ray's worker processes, not here
    t = Tracking(uri)
    runs = [r for r in t.client.search_runs([t.experiment_id("main")]) if r.data.tags.get("akgvp.role") != "parent"]
    assert len(runs) == 4 and {r.info.status for r in runs} == {"FINISHED"}
    assert sorted(r.data.metrics["test_SR"] for r in runs) == pytest.approx([0.1, 0.2, 0.5, 0.6])
    again = run_jobs(jobs, runs_root=tmp_path / "runs", tracking_uri=uri, executor="ray", address=ray_head,
                     backend=FAKE, show_progress=False)
    assert [o.action for o in again] == ["skip"] * 4
