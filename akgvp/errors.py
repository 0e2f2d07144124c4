"""One error type for bad input: it names the file, the field and what was expected."""

from __future__ import annotations

import pickle
import re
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


def field_path(loc: tuple, prefix: str = "") -> str:
    """A pydantic error location as a field path: ``("variants", 2, "overrides")`` ->
    ``"variants[2].overrides"`` (after ``prefix``)."""
    path = prefix
    for part in loc:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return path or "(top level)"


def from_validation(file: str | Path | None, e, prefix: str = "", model: type | None = None) -> InputError:
    """The :class:`InputError` of a pydantic ``ValidationError`` ``e`` (its first error): the
    field path (after ``prefix``), what the rule asks for in this project's words
    (:func:`expected`) and the value given. With ``model`` (the validated class), an
    unknown key names the fields that exist where it stands."""
    err = e.errors()[0]
    got = err.get("input")
    want = expected(err)
    if err.get("type") == "extra_forbidden":
        known = _known_fields(model, err["loc"][:-1])
        want = f"no field {err['loc'][-1]!r} here (a typo?{f' fields here: {known}' if known else ''})"
        got = err["loc"][-1]
    return InputError(file, field_path(err["loc"], prefix), want, None if isinstance(got, dict | list) else got)


def expected(err: dict) -> str:
    """What a pydantic error dict's rule asks for, in this project's words (the "expected" slot
    of :class:`InputError`): ``"an integer (true/false is not a number)"``, not
    ``"Input should be a valid integer"``."""
    kind, ctx, got = err.get("type", ""), err.get("ctx") or {}, err.get("input")
    flag = " (true/false is not a number)" if isinstance(got, bool) else ""
    if kind == "float_type" and isinstance(got, str):
        flag = " (YAML reads 1e-4 as text: write 1.0e-4)" if _is_float(got) else " (not text)"
    words = {
        "int_type": f"an integer{flag}", "int_from_float": "an integer", "float_type": f"a number{flag}",
        "finite_number": "a finite number", "bool_type": "true or false", "bool_parsing": "true or false",
        "string_type": "text", "dict_type": "a mapping (key: value)", "list_type": "a list",
        "tuple_type": "a list", "missing": "a value (this field is required)",
        "greater_than_equal": f"a number greater than or equal to {ctx.get('ge')}",
        "greater_than": f"a number greater than {ctx.get('gt')}",
        "less_than_equal": f"a number less than or equal to {ctx.get('le')}",
        "less_than": f"a number less than {ctx.get('lt')}",
        "literal_error": f"one of {ctx.get('expected')}",
        "string_pattern_mismatch": f"text matching {ctx.get('pattern')}",
        "string_too_short": f"text of at least {ctx.get('min_length')} character(s)",
        "too_short": f"at least {ctx.get('min_length')} item(s)",
        "too_long": f"at most {ctx.get('max_length')} item(s)",
    }
    if kind in words:
        return words[kind]
    msg = str(err.get("msg", ""))
    return msg.removeprefix("Value error, ").removeprefix("Input should be ")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _known_fields(model: type | None, loc: tuple) -> list[str]:
    """Field names of the pydantic model found at ``loc`` inside ``model`` (empty if unknown)."""
    import typing

    from pydantic import BaseModel

    for part in loc:
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return []
        if isinstance(part, int) or part not in model.model_fields:
            continue  # a list index / dict key: the item type is looked up below
        ann = model.model_fields[part].annotation
        args = [a for a in typing.get_args(ann) if isinstance(a, type) and issubclass(a, BaseModel)]
        model = args[0] if args else ann
    return sorted(model.model_fields) if isinstance(model, type) and issubclass(model, BaseModel) else []


#: errno values of a full disk or quota.
DISK_FULL = (28, 122)  # ENOSPC, EDQUOT


def disk_full(path: str | Path, need: int | None = None) -> InputError:
    """The :class:`InputError` of a full disk at ``path``: how much it needed and what is free."""
    import shutil

    p = Path(path)
    probe = next((q for q in (p, *p.parents) if q.exists()), Path("."))
    free = shutil.disk_usage(probe).free
    want = f"{need / 1e6:,.1f} MB free on its file system" if need else "free space on its file system"
    return InputError(path, DISK_SPACE, f"{want} (free some space there)", f"no space left on device ({free / 1e6:,.1f} MB free)")


#: The ``field`` of :func:`disk_full`'s error (the command line adds where else it can write).
DISK_SPACE = "disk space"
#: numpy's ``tofile`` / ``np.save`` on a full disk: a short ``fwrite``, an ``OSError`` without errno.
_SHORT_WRITE = re.compile(r"\d+ requested and \d+ written")


def is_disk_full(e: BaseException) -> bool:
    """``e`` is a full disk or quota: errno ENOSPC / EDQUOT, or numpy's short write (no errno)."""
    if not isinstance(e, OSError):
        return False
    return e.errno in DISK_FULL or (e.errno is None and bool(_SHORT_WRITE.search(str(e))))


class Interrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C) or SIGTERM, raised in the main thread so that a command ends its work on
    the way out (``akgvp run`` marks its runs KILLED); ``akgvp`` exits ``128 + signum``."""

    def __init__(self, signum: int):
        import signal

        self.signum = signum
        super().__init__(signal.Signals(signum).name)


def interrupt_on_sigterm() -> None:
    """From now on SIGTERM (``kill``, a job scheduler, ``dvc`` stopping a stage) raises
    :class:`Interrupted` in the main thread, as Ctrl-C raises ``KeyboardInterrupt``, so the work
    in progress is ended on the way out instead of dying mid-step (no-op outside the main thread)."""
    import signal
    import threading

    def handler(signum, _frame):
        raise Interrupted(signum)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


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
