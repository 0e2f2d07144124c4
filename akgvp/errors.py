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
