"""Progress lines for long work: items done of the total, rate and ETA, on stderr; silent when
quiet.

A line reads ``localize: global matching: 120/~480 frames (25 %), 3.1/s, ETA 1:56 (87 anchors)``:
``~`` marks an estimated total (:func:`estimate_frames` from a recording's index), the rate is
over the last :data:`RATE_WINDOW_S` seconds (so a slow start, e.g. loading a model, does not
skew the ETA), and the final line gives the count, the mean rate and the elapsed time.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import TYPE_CHECKING, TextIO, TypeVar

if TYPE_CHECKING:
    from logproc.io.recording import Recording

T = TypeVar("T")

#: The rate behind the ETA is measured over about this many recent seconds.
RATE_WINDOW_S = 30.0
#: Rate samples are kept at most this often (a bounded window at any item rate).
_SAMPLE_S = 0.5


class Progress:
    """Report ``done/total`` with rate and ETA at most every ``interval_s`` seconds
    (default: 1 s on a terminal, 10 s otherwise).

    Usage: ``with Progress("extract", total=n, quiet=q) as p: ... p.advance()``, or
    ``for item in p.wrap(items)``. ``total`` may be given later (:meth:`set_total`) and may be
    an estimate (``estimated=True``: shown as ``~N``; once ``done`` passes it, only the count
    and rate are shown). ``clock`` is for tests. The clock is only used for display: nothing it
    measures is written to outputs.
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
        estimated: bool = False,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.label = label
        self.total = total
        self.estimated = estimated
        self.quiet = quiet
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self._clock = clock
        self._start = clock()
        self._samples: deque[tuple[float, int]] = deque([(self._start, 0)])
        self._t_done = self._start  # when ``done`` last changed
        self._last = -math.inf
        self._closed = False
        self._emitted_done = -1
        self._final_shown = False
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
        return self._clock() - self._start

    def set_total(self, total: int | None, *, estimated: bool = False) -> None:
        """The total, once known (or better estimated)."""
        self.total, self.estimated = total, estimated

    def rate(self) -> float:
        """Items per second over the recent window (the whole run until it is that long)."""
        t_then, n_then = self._samples[0]
        span = self._t_done - t_then
        return (self.done - n_then) / span if span > 0 else 0.0

    def eta_s(self) -> float | None:
        """Seconds left at the recent rate; None without a (still valid) total or a rate."""
        total, rate = self.total, self.rate()
        if total is None or rate <= 0 or self.done >= total:
            return None
        return (total - self.done) / rate

    def _shown_total(self) -> int | None:
        if self.total is not None and self.estimated and self.done > self.total:
            return None  # the estimate was short: a count is all that is left
        return self.total

    def _complete(self) -> bool:
        total = self._shown_total()
        return bool(self.done) and total is not None and self.done >= total

    def line(self) -> str:
        total = self._shown_total()
        if self._complete():
            return self._final_line()
        text = f"{self.label}: {self.done}"
        if total is not None:
            text += f"/{'~' if self.estimated else ''}{total} {self.unit}"
            if total > 0:
                text += f" ({100 * self.done / total:.0f} %)"
        else:
            text += f" {self.unit}"
        text += f", {self.rate():.2f}/s"
        eta = self.eta_s() if total is not None else None
        if eta is not None:
            text += f", ETA {'~' if self.estimated else ''}{_duration(eta)}"
        return text

    def _final_line(self) -> str:
        elapsed = self.elapsed_s
        mean = self.done / elapsed if elapsed > 0 else 0.0
        return f"{self.label}: {self.done} {self.unit} in {_duration(elapsed)} ({mean:.2f}/s)"

    def advance(self, n: int = 1, note: str = "") -> None:
        self.done += n
        now = self._clock()
        self._t_done = now
        samples = self._samples
        if now - samples[-1][0] >= _SAMPLE_S:
            samples.append((now, self.done))
        while len(samples) > 1 and now - samples[1][0] >= RATE_WINDOW_S:
            samples.popleft()
        if self.quiet or (now - self._last < self.interval_s and self.done != self.total):
            return
        self._last = now
        self._emitted_done = self.done
        self._final_shown = self._complete()
        self._emit(self.line() + (f" ({note})" if note else ""), final=False)

    def wrap(self, items: Iterable[T]) -> Iterator[T]:
        """Yield ``items``, advancing once per item; the total is ``len(items)`` when it has one
        and none was given."""
        if self.total is None and hasattr(items, "__len__"):
            self.set_total(len(items))  # type: ignore[arg-type]
        for item in items:
            yield item
            self.advance()

    def close(self) -> None:
        # On a terminal the final line ends the live one; in a log, skip a repeat of it.
        if self._closed:
            return
        self._closed = True
        if self.quiet or not self.done:
            return
        if self._tty or not (self._final_shown and self._emitted_done == self.done):
            self._emit(self._final_line(), final=True)

    def _emit(self, text: str, *, final: bool) -> None:
        if self._tty:
            self.stream.write("\r\x1b[2K" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def estimate_frames(rec: Recording) -> int | None:
    """How many frames ``rec.frames()`` will yield, from the camera topic's message count in
    the index, the time range (pro rata), ``every_nth`` and ``max_rate_hz``; None when there is
    no single camera topic. An estimate (corrupt or duplicate frames are not known up front):
    give it to :class:`Progress` with ``estimated=True``."""
    topic = rec.detected().camera
    info = next((t for t in rec.topics() if t.name == topic), None) if topic else None
    if info is None or info.count == 0:
        return None
    n = float(info.count)
    first, last = info.first_log_time_ns, info.last_log_time_ns
    o = rec.options
    span_s = 0.0
    if first is not None and last is not None:
        lo = max(first, o.start_ns) if o.start_ns is not None else first
        hi = min(last, o.end_ns) if o.end_ns is not None else last
        if last > first and (lo > first or hi < last):
            # (count - 1) intervals over [first, last]; end_ns is exclusive
            last_in = o.end_ns is None or o.end_ns > last
            n = (info.count - 1) * max(0.0, hi - lo) / (last - first) + last_in
        span_s = max(0.0, (hi - lo) / 1e9)
    count = math.ceil(round(n, 6) / max(1, o.every_nth))
    if o.max_rate_hz is not None:
        count = min(count, math.floor(span_s * o.max_rate_hz) + 1)
    return count


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
