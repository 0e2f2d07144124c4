"""Atomic file and folder writes: nothing half-written ever looks complete."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import yaml

from .errors import InputError, disk_full, is_disk_full

#: What :func:`expect_path` checks: an existing file or folder, or a place to write one.
PathKind = Literal["file", "dir", "out-file", "out-dir"]


def _state(path: Path) -> str:
    if path.is_file():
        return "a file"
    if path.is_dir():
        return "a folder"
    return "something else (not a file or folder)" if path.exists() else "missing"


def expect_path(path: str | Path, field: str, kind: PathKind, what: str) -> Path:
    """``path`` if it is what ``kind`` asks for, else an :class:`InputError` naming it, ``field``
    and ``what`` it should be, with what is there: ``"missing"``, ``"a folder"`` (a file was
    expected), ``"a file"`` (a folder was expected). ``out-file`` / ``out-dir``: a file / folder
    to write, existing or not, whose nearest existing parent is a folder."""
    path = Path(path)
    state = _state(path)
    want = {"file": "a file", "dir": "a folder", "out-file": "a file", "out-dir": "a folder"}[kind]
    if kind in ("file", "dir"):
        if state != want:
            raise InputError(path, field, what, state if state == "missing" else f"{state}, not {want}")
        return path
    if state not in (want, "missing"):
        raise InputError(path, field, what, f"{state}, not {want}")
    blocker = next((q for q in path.parents if q.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise InputError(path, field, what, f"{blocker} is a file, not a folder")
    return path


class _DuplicateKey(yaml.constructor.ConstructorError):
    pass


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping (YAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise _DuplicateKey(None, None, f"{key!r} again (YAML would keep only the last)", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def read_yaml(path: str | Path, what: str) -> object:
    """YAML of ``path`` (safe loader; a key given twice is refused); a missing file, text that
    is not UTF-8 or bad YAML is an :class:`InputError` naming the file (``what``: what it should be)."""
    path = expect_path(path, "(file)", "file", what)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(path, f"byte {e.start}", "UTF-8 text", repr(e.object[e.start : e.start + 4])) from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506  (a SafeLoader subclass)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "(yaml)"
        want = "each key once per mapping" if isinstance(e, _DuplicateKey) else "valid YAML"
        raise InputError(path, where, want, str(getattr(e, "problem", e))) from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if is_disk_full(e):
            raise disk_full(path, len(data)) from None
        raise


def atomic_torch_save(path: str | Path, obj: object) -> None:
    """``torch.save(obj)`` written atomically (a killed writer leaves the old file or the new)."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


#: What a file refused by ``torch.load(weights_only=True)`` is, and that nothing of it ran.
REFUSED_PICKLE = ("a file that holds pickled code or is not a torch checkpoint at all: refused by "
                  "torch.load(weights_only=True), nothing in it was run")


def torch_load_problem(e: BaseException) -> str:
    """What a ``torch.load(weights_only=True)`` exception says about the file, in one line: refused
    as pickled code or not a checkpoint (nothing run; the code it names, when torch says), or
    not a torch file at all (truncated, another format)."""
    import re

    text = str(e)
    if "Weights only load failed" in text:
        code = re.search(r"GLOBAL (\S+)", text)
        return REFUSED_PICKLE + (f" (it names {code.group(1)})" if code else "")
    first = text.strip().splitlines()[0] if text.strip() else ""
    return f"not a readable torch file (truncated or another format: {type(e).__name__}: {first[:160]})"


def torch_load(path: str | Path, field: str, what: str) -> object:
    """``torch.load(path, weights_only=True)`` on the CPU; a missing, foreign, truncated or
    code-holding file is an :class:`InputError` naming ``path`` and saying which."""
    import warnings

    import torch

    expect_path(path, field, "file", what)
    try:
        with warnings.catch_warnings():  # torch's pickle-protocol warning for foreign files
            warnings.simplefilter("ignore", UserWarning)
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise InputError(path, field, what, torch_load_problem(e)) from None


def atomic_write_json(path: str | Path, obj: object) -> None:
    """Write ``obj`` as indented, key-sorted JSON atomically."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode())


def json_or_empty(path: str | Path) -> dict:
    """The JSON object in ``path``, or ``{}`` when the file is missing, unreadable, not JSON or
    not an object (for manifests that may not have been written yet; :func:`read_json` refuses)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def read_json(path: str | Path, what: str, kind: type = dict):
    """Read JSON from ``path``; a missing file, bad JSON or a top level that is not ``kind`` is an
    :class:`~akgvp.errors.InputError` naming the file (``what`` says what the file should be)."""
    path = Path(path)
    expect_path(path, path.name, "file", what)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(path, f"line {e.lineno}", "valid JSON", e.msg) from None
    if not isinstance(data, kind):
        raise InputError(path, "(top level)", what, type(data).__name__)
    return data


def preallocate(path: str | Path, nbytes: int) -> None:
    """Reserve ``nbytes`` of disk for ``path`` now (``posix_fallocate``), so a memory-mapped write
    into it can never hit a full disk later (that is a ``SIGBUS``, not an error): a full disk is
    an :class:`~akgvp.errors.InputError` naming the file, before anything is written."""
    fd = os.open(path, os.O_RDWR)
    try:
        os.posix_fallocate(fd, 0, int(nbytes))
    except OSError as e:
        if is_disk_full(e):
            raise disk_full(path, nbytes) from None
        if e.errno not in (95, 22):  # EOPNOTSUPP / EINVAL: a file system without fallocate
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``path`` in one rename.

    On error the temporary folder is removed and ``path`` is left as it was; a full disk is an
    :class:`~akgvp.errors.InputError` naming ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    tmp.chmod(0o777 & ~_umask())
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if is_disk_full(e):  # the folder being written, not an unnamed errno 28
            raise disk_full(path) from None
        raise
