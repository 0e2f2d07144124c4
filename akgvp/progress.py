"""Progress that reads well in a terminal and in a log file.

In a terminal (stderr is a TTY) the bars are tqdm / rich. Anywhere else (``dvc repro > log``, a
cluster's job log, CI) carriage-return bars turn into one endless line, so there the same
progress is printed as plain lines, one every ``$AKGVP_PROGRESS_EVERY`` seconds (default 30) and
one at the end::

    [train akgvp-ci] 1,200/5,000 steps (24%)  85 steps/s  ETA 0:00:44  reward=0.12 sr=0.25
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from datetime import timedelta
from typing import TextIO, TypeVar

T = TypeVar("T")

DEFAULT_EVERY_S = 30.0


def interactive(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default stderr) is a terminal."""
    stream = stream or sys.stderr
    return bool(getattr(stream, "isatty", lambda: False)())


def every_s() -> float:
    """Seconds between plain progress lines (``$AKGVP_PROGRESS_EVERY``, default 30)."""
    try:
        return max(0.0, float(os.environ.get("AKGVP_PROGRESS_EVERY", DEFAULT_EVERY_S)))
    except ValueError:
        return DEFAULT_EVERY_S


def eta(remaining: float, rate: float) -> str:
    """``H:MM:SS`` to go at ``rate`` units/s (``?`` without a rate)."""
    return str(timedelta(seconds=round(remaining / rate))) if rate > 0 and remaining >= 0 else "?"


class PlainProgress:
    """The part of tqdm's interface the trainer uses (``update``, ``set_postfix``, ``close``),
    printing a plain line every :func:`every_s` seconds instead of redrawing one, and the last
    state when closed."""

    def __init__(self, total: int, initial: int = 0, desc: str = "", unit: str = "step", stream: TextIO | None = None,
                 every: float | None = None):
        self.total, self.n, self.desc, self.unit = int(total), int(initial), desc, unit
        self.stream, self.every = stream or sys.stderr, every_s() if every is None else every
        self.start_n, self.start_t = self.n, time.monotonic()
        self.last_t = -float("inf")
        self.postfix = ""
        self.printed: tuple[int, str] | None = None

    def line(self) -> str:
        elapsed = time.monotonic() - self.start_t
        rate = (self.n - self.start_n) / elapsed if elapsed > 0 else 0.0
        pct = f" ({100 * self.n / self.total:.0f}%)" if self.total else ""
        return (f"[{self.desc}] {self.n:,}/{self.total:,} {self.unit}s{pct}  {rate:,.1f} {self.unit}s/s  "
                f"ETA {eta(self.total - self.n, rate)}" + (f"  {self.postfix}" if self.postfix else ""))

    def _maybe_print(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self.last_t >= self.every:
            self.last_t, self.printed = now, (self.n, self.postfix)
            print(self.line(), file=self.stream, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        self._maybe_print()

    def set_postfix(self, **kw) -> None:
        self.postfix = " ".join(f"{k}={v}" for k, v in kw.items())

    def write(self, message: str) -> None:
        """A message between progress lines (tqdm's ``write``)."""
        print(message, file=self.stream, flush=True)

    def close(self) -> None:
        """The last state, unless it is the line printed last."""
        if self.printed != (self.n, self.postfix):
            self._maybe_print(force=True)


def step_bar(total: int, initial: int = 0, desc: str = "", unit: str = "step"):
    """A tqdm bar in a terminal, else :class:`PlainProgress` (same calls)."""
    if interactive():
        from tqdm import tqdm

        return tqdm(total=total, initial=initial, unit=unit, desc=desc, dynamic_ncols=True, leave=False)
    return PlainProgress(total, initial, desc, unit)


def track(items: Iterable[T], desc: str, unit: str = "item", total: int | None = None, enabled: bool = True) -> Iterator[T]:
    """Iterate ``items`` behind a :func:`step_bar` (tqdm in a terminal, plain lines in a log);
    ``enabled=False``: no progress at all."""
    items = list(items) if total is None else items
    bar = step_bar(len(items) if total is None else total, 0, desc, unit) if enabled else None
    try:
        for x in items:
            yield x
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
