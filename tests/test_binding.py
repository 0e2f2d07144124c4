"""Every server the project starts, or tells its users to start, listens on 127.0.0.1 only:
the README's Rerun viewer and MLflow UI commands (Rerun's own default is 0.0.0.0) and the local
Ray that ``akgvp run --executor ray`` starts (tests/test_ray.py checks its sockets)."""

from __future__ import annotations

import ipaddress
import re
import shlex
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_commands(tool: str) -> list[list[str]]:
    """The README's ``.venv/bin/<tool> ...`` command lines, as argument lists (comments cut)."""
    lines = [ln.split("#")[0].strip() for ln in (ROOT / "README.md").read_text().splitlines()]
    return [shlex.split(ln)[1:] for ln in lines if ln.startswith(f".venv/bin/{tool} ")]


def test_the_readmes_server_commands_name_loopback():
    rerun, mlflow = readme_commands("rerun"), readme_commands("mlflow")
    assert rerun and mlflow
    assert all("--bind" in c and c[c.index("--bind") + 1] == "127.0.0.1" for c in rerun), rerun
    assert all("--host" in c and c[c.index("--host") + 1] == "127.0.0.1" for c in mlflow), mlflow


def listening(pid: int) -> set[str]:
    """Addresses the process ``pid`` and its children listen on (TCP)."""
    import psutil

    procs = [psutil.Process(pid)]
    procs += procs[0].children(recursive=True)
    out = set()
    for p in procs:
        try:
            out |= {c.laddr.ip for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN}
        except psutil.Error:
            continue
    return out


def _recording(path: Path) -> Path:
    import rerun as rr

    rec = rr.RecordingStream("akgvp-binding-test")
    rec.save(str(path))
    rec.log("x", rr.Scalars(1.0))
    rec.flush()
    return path


def test_the_readmes_rerun_web_viewer_listens_on_loopback_only(tmp_path):
    """The README's web-viewer command, on free ports (a native viewer needs a display; its gRPC
    server takes the same --bind)."""
    from rerun_cli import __main__ as cli

    cmd = next(c for c in readme_commands("rerun") if "--web-viewer" in c)
    args = [a if not a.endswith(".rrd") else str(_recording(tmp_path / "x.rrd")) for a in cmd]
    args = list(dict.fromkeys(args)) + ["--port", "0", "--web-viewer-port", "0"]
    binary = Path(cli.__file__).with_name("rerun")
    proc = subprocess.Popen([str(binary), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline, seen = time.time() + 60, set()
        while time.time() < deadline and len(seen) < 1 and proc.poll() is None:
            time.sleep(0.2)
            seen = listening(proc.pid)
        time.sleep(0.5)
        seen = listening(proc.pid)
        assert seen, "the viewer never listened"
        assert all(ipaddress.ip_address(a).is_loopback for a in seen), seen
    finally:
        proc.kill()
        out = proc.communicate(timeout=30)[0]
    hosts = re.findall(r"(?:Listening for gRPC connections on|web-viewer at http://)([\d.]+)", out)
    assert hosts and set(hosts) == {"127.0.0.1"}, out[-2000:]
