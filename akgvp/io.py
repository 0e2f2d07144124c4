"""Atomic file and folder writes: nothing half-written ever looks complete."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import disk_full, is_disk_full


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


def atomic_write_json(path: str | Path, obj: object) -> None:
    """Write ``obj`` as indented, key-sorted JSON atomically."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode())


def read_json(path: str | Path, what: str, kind: type = dict):
    """Read JSON from ``path``; a missing file, bad JSON or a top level that is not ``kind`` is an
    :class:`~akgvp.errors.InputError` naming the file (``what`` says what the file should be)."""
    from .errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(path, path.name, what, "missing")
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
