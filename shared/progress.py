"""Progress of a long command on stderr: a live bar on a terminal, plain lines anywhere else.

On a terminal (stderr is a TTY) a tqdm bar shows the count, the rate and the time left, redrawn in
place. Off one (a log file, a pipe, a Ray worker's log) the same figures go out as plain lines: one
at the first item, then at most one every :data:`LINE_EVERY_S` seconds, and one at the end, so a
log gets a readable line now and then and never carriage returns.

Every long command (``collect``, ``train``, ``eval``, ``expert``, ``robot sim``, ``dataset export``)
reports through :class:`ProgressMeter` or its iterator form :func:`progress`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar("T")

LINE_EVERY_S = 30.0
"""Seconds between two plain progress lines off a terminal."""


class ProgressMeter:
    """Counts the finished items of one long task (episodes, steps) and shows them on ``stream``.

    ``total`` items in all (``None``: unknown, so no time left is shown), ``initial`` of them done
    before this process started (a resumed run, a collection being completed); the rate counts only
    the items done here. Use it as a context manager, or call :meth:`close` at the end.
    """

    def __init__(
        self,
        desc: str,
        total: int | None,
        unit: str = "items",
        initial: int = 0,
        every_s: float = LINE_EVERY_S,
        stream: TextIO | None = None,
    ) -> None:
        self.desc, self.total, self.unit = desc, total, unit
        self.done = initial
        self._initial = initial
        self._every_s = every_s
        self._stream = stream if stream is not None else sys.stderr
        self._note = ""
        self._started = time.monotonic()
        self._last_line_at: float | None = None
        self._last_line_done: int | None = None
        self._bar = None
        if self._stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, initial=initial, desc=desc, unit=unit, file=self._stream, dynamic_ncols=True
            )

    def advance(self, count: int = 1, note: str | None = None) -> None:
        """``count`` more items are done; ``note`` (e.g. ``"3 passed"``) replaces the shown note."""
        self.done += count
        if note is not None:
            self._note = note
        if self._bar is not None:
            if note is not None:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(count)
            return
        now = time.monotonic()
        finished = self.total is not None and self.done >= self.total
        if finished or self._last_line_at is None or now - self._last_line_at >= self._every_s:
            self._print_line(now)

    def message(self, text: str) -> None:
        """Print ``text`` as its own line (above the bar on a terminal, which keeps drawing below)."""
        if self._bar is not None:
            self._bar.write(text, file=self._stream)
        else:
            print(text, file=self._stream, flush=True)

    def line(self) -> str:
        """The plain progress line: ``desc: done/total unit, note, rate, time left``."""
        elapsed = time.monotonic() - self._started
        count = f"{self.done}/{self.total}" if self.total is not None else str(self.done)
        parts = [f"{self.desc}: {count} {self.unit}"]
        if self._note:
            parts.append(self._note)
        new = self.done - self._initial
        rate = new / elapsed if elapsed > 0 else 0.0
        if new > 0:
            parts.append(f"{rate:.3g} {self.unit}/s" if rate >= 1 else f"{60 * rate:.3g} {self.unit}/min")
        if self.total is not None and self.done >= self.total:
            parts.append(f"done in {_duration(elapsed)}")
        elif self.total is not None and new > 0:
            parts.append(f"~{_duration((self.total - self.done) / rate)} left")
        return ", ".join(parts)

    def close(self) -> None:
        """End the display: close the bar, or print the last count if no line showed it yet."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._last_line_done != self.done:
            self._print_line(time.monotonic())

    def __enter__(self) -> ProgressMeter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _print_line(self, now: float) -> None:
        print(self.line(), file=self._stream, flush=True)
        self._last_line_at, self._last_line_done = now, self.done


def progress(
    items: Iterable[T], total: int | None, desc: str, unit: str = "items", initial: int = 0
) -> Iterator[T]:
    """Iterate ``items``, counting each one done when the loop asks for the next (see :class:`ProgressMeter`)."""
    with ProgressMeter(desc, total, unit, initial) as meter:
        for item in items:
            yield item
            meter.advance()


def _duration(seconds: float) -> str:
    """``42 s``, ``12 min`` or ``1.5 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
