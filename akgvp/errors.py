"""One error type for bad input: it names the file, the field and what was expected."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad user input (a file, a spec, a flag). The CLI prints it and exits with status 2.

    ``str(err)`` reads ``"<file>: <field>: expected <expected>, got <got>"``.
    """

    def __init__(self, file: str | Path | None, field: str, expected: str, got: object = None):
        self.file = str(file) if file is not None else None
        self.field = field
        self.expected = expected
        self.got = got
        where = f"{self.file}: " if self.file else ""
        tail = f", got {got!r}" if got is not None else ""
        super().__init__(f"{where}{field}: expected {expected}{tail}")
