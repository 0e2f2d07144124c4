"""A real ``mlflow server`` on 127.0.0.1 (sqlite backend in tmp) receives a run of the harness."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from akgvp.harness.runner import run_jobs
from akgvp.harness.tracking import Tracking
from akgvp.spec import check

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_harness import FAKE, SPEC  # noqa: E402  (the train/evaluate test double)


def free_port() -> int:
    """A port the kernel just handed out (bind to 0); another process may still take it before
    the server binds it, which :func:`start_server` detects and retries on a new port."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, signal.SIGTERM)  # the server's PID leads its own process group
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def _ready(url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


def start_server(tmp_path: Path, tries: int = 3, timeout: float = 90) -> tuple[subprocess.Popen, str]:
    """Start ``mlflow server`` on a free loopback port; returns once /health answers 200 (polled,
    no fixed sleep). A server that exits before it is ready (e.g. its port was taken meanwhile)
    is retried on a new port, up to ``tries`` times."""
    mlflow = Path(sys.executable).with_name("mlflow")
    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    logs = []
    for attempt in range(tries):
        port = free_port()
        cmd = [str(mlflow), "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
               "--backend-store-uri", f"sqlite:///{tmp_path / 'server.db'}",
               "--artifacts-destination", str(tmp_path / "artifacts")]
        log_path = tmp_path / f"server-{attempt}.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path, start_new_session=True)
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline and not _ready(url):
            time.sleep(0.2)
        if proc.poll() is None and _ready(url):
            return proc, url
        _stop(proc)
        logs.append(log_path.read_text()[-2000:])
    pytest.fail(f"mlflow server not ready after {tries} tries:\n" + "\n---\n".join(logs))


@pytest.fixture
def server(tmp_path: Path):
    proc, url = start_server(tmp_path)
    try:
        yield url, tmp_path
    finally:
        _stop(proc)


@pytest.mark.slow
def test_server_on_loopback_receives_a_run(server, tmp_path: Path):
    url, _ = server
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(SPEC.replace("seeds: [0, 1]", "seeds: [0]"))
    _, jobs = check(spec_path)
    out = run_jobs(jobs[:1], runs_root=tmp_path / "runs", tracking_uri=url, executor="inline",
                   backend=FAKE, show_progress=False)
    assert out[0].status == "finished"
    t = Tracking(url)
    everything = t.client.search_runs([t.experiment_id("main")])
    runs = [r for r in everything if r.data.tags.get("akgvp.role") != "parent"]
    assert [r.info.run_name for r in runs] == ["Table I | Alpha | seed 0"]
    assert runs[0].info.status == "FINISHED" and runs[0].data.metrics["test_SR"] == pytest.approx(0.1)
    parent = [r for r in everything if r.data.tags.get("akgvp.role") == "parent"]
    assert [r.info.run_name for r in parent] == ["Table I | Alpha"]
    assert runs[0].data.tags["mlflow.parentRunId"] == parent[0].info.run_id
    assert {a.path for a in t.client.list_artifacts(runs[0].info.run_id)} == {"checkpoint", "eval"}
    assert list((tmp_path / "artifacts").rglob("episodes.csv"))  # proxied into the server's store
    again = run_jobs(jobs[:1], runs_root=tmp_path / "runs", tracking_uri=url, executor="inline",
                     backend=FAKE, show_progress=False)
    assert again[0].action == "skip"
