"""Progress lines for long work: items done, rate and ETA, on stderr; silent when quiet."""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO


class Progress:
    """Report ``done/total`` with rate and ETA at most every ``interval_s`` seconds
    (default: 1 s on a terminal, 10 s otherwise).

    Usage: ``with Progress("extract", total=n, quiet=q) as p: ... p.advance()``.
    The clock is only used for display: nothing it measures is written to outputs.
    """

    def __init__(
        self,
        label: str,
        total: int | None = None,
        *,
        quiet: bool = False,
        unit: str = "frames",
        interval_s: float | None = None,
        stream: TextIO | None = None,
    ) -> None:
        self.label = label
        self.total = total
        self.quiet = quiet
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self._start = time.perf_counter()
        self._last = -float("inf")
        self._closed = False
        self._emitted_done = -1
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        # A live line on a terminal; in a log file, a line every 10 s is enough.
        self.interval_s = interval_s if interval_s is not None else (1.0 if self._tty else 10.0)

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self._start

    def line(self) -> str:
        elapsed = self.elapsed_s
        rate = self.done / elapsed if elapsed > 0 else 0.0
        text = f"{self.label}: {self.done}"
        if self.total is not None:
            text += f"/{self.total}"
        text += f" {self.unit}, {rate:.2f}/s"
        if self.total is not None and rate > 0 and self.done < self.total:
            eta = (self.total - self.done) / rate
            text += f", ETA {_duration(eta)}"
        elif self.done and (self.total is None or self.done >= self.total):
            text += f", {_duration(elapsed)}"
        return text

    def advance(self, n: int = 1, note: str = "") -> None:
        self.done += n
        now = time.perf_counter()
        if self.quiet or (now - self._last < self.interval_s and self.done != self.total):
            return
        self._last = now
        self._emitted_done = self.done
        self._emit(self.line() + (f" ({note})" if note else ""), final=False)

    def close(self) -> None:
        # On a terminal the final line ends the live one; in a log, skip a repeat of it.
        repeat = not self._tty and self._emitted_done == self.done
        if not self.quiet and self.done and not self._closed and not repeat:
            self._emit(self.line(), final=True)
        elif self._tty and not self.quiet and self.done and not self._closed:
            self.stream.write("\n")
        self._closed = True

    def _emit(self, text: str, *, final: bool) -> None:
        if self._tty:
            self.stream.write("\r\x1b[2K" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
