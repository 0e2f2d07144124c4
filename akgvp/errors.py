"""One error type for bad input: it names the file, the field and what was expected."""

from __future__ import annotations

import pickle
from pathlib import Path


class InputError(Exception):
    """Bad user input (a file, a spec, a flag). The CLI prints it and exits with status 2.

    ``str(err)`` reads ``"<file>: <field>: expected <expected>, got <got>"``. Picklable
    (``__reduce__``), so it crosses a process boundary (pool workers, Ray) intact.
    """

    def __init__(self, file: str | Path | None, field: str, expected: str, got: object = None):
        self.file = str(file) if file is not None else None
        self.field = field
        self.expected = expected
        self.got = got
        where = f"{self.file}: " if self.file else ""
        tail = f", got {got!r}" if got is not None else ""
        super().__init__(f"{where}{field}: expected {expected}{tail}")

    def __reduce__(self):
        got = self.got
        try:
            pickle.dumps(got)
        except Exception:  # an unpicklable value travels as its repr
            got = repr(got)
        return (type(self), (self.file, self.field, self.expected, got))


#: errno values of a full disk or quota.
DISK_FULL = (28, 122)  # ENOSPC, EDQUOT


def disk_full(path: str | Path, need: int | None = None) -> InputError:
    """The :class:`InputError` of a full disk at ``path``: how much it needed and what is free."""
    import shutil

    p = Path(path)
    probe = next((q for q in (p, *p.parents) if q.exists()), Path("."))
    free = shutil.disk_usage(probe).free
    want = f"{need / 1e6:,.1f} MB free on its file system" if need else "free space on its file system"
    return InputError(path, "disk space", f"{want} (free some space or pass another --data-root / --runs-root)",
                      f"no space left on device ({free / 1e6:,.1f} MB free)")


def is_disk_full(e: BaseException) -> bool:
    return isinstance(e, OSError) and e.errno in DISK_FULL


class RemoteError(RuntimeError):
    """An exception raised in another process that could not itself be pickled: its type name,
    message and traceback text travel instead (:func:`portable`)."""

    def __init__(self, kind: str, message: str, trace: str = ""):
        self.kind, self.message, self.trace = kind, message, trace
        super().__init__(f"{kind}: {message}")

    def __reduce__(self):
        return (type(self), (self.kind, self.message, self.trace))


def portable(e: BaseException) -> BaseException:
    """``e`` itself if it survives a pickle round trip, else a :class:`RemoteError` with its
    type, message and traceback (what a worker sends back to its parent)."""
    try:
        pickle.loads(pickle.dumps(e))
        return e
    except Exception:
        import traceback

        trace = "".join(traceback.format_exception(type(e), e, e.__traceback__))
        return RemoteError(type(e).__name__, str(e), trace)
