"""A small progress bar on stderr for long simulations (no dependency).

Shown only when the stream is a terminal, or when forced (``fleet sim --progress``); in CI
and in pipes it stays silent. Redraws are throttled (at most every 0.1 s of wall time or
each whole percent), and the bar is erased/finished with a newline on :meth:`close`.

The runner calls the object as ``progress(t_s)`` or ``progress(t_s, total_s)`` with the
simulated time done so far (and the total).
"""
from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Progress of a run in simulated seconds.

    Parameters
    ----------
    total : float
        The amount that means "done" (the mission duration, s).
    label : str
        Text before the bar.
    stream : text stream
        Where to draw (default ``sys.stderr``).
    enabled : bool or None
        ``None``: only when ``stream.isatty()``; True/False force it.
    width : int
        Bar width in characters.
    """

    def __init__(self, total: float, label: str = "", *, stream: TextIO | None = None,
                 enabled: bool | None = None, width: int = 30) -> None:
        self.total = float(total) if total and total > 0 else 1.0
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.width = width
        self.done = 0.0
        self._last_draw = -1.0
        self._last_pct = -1
        self._t0 = time.monotonic()
        self._drawn = False

    def __call__(self, done: float, total: float | None = None) -> None:
        self.update(done, total)

    def update(self, done: float, total: float | None = None) -> None:
        """Record progress (``done`` in the unit of ``total``) and redraw if due."""
        if total is not None and total > 0:
            self.total = float(total)
        self.done = min(max(float(done), 0.0), self.total)
        if not self.enabled:
            return
        pct = int(100.0 * self.done / self.total)
        now = time.monotonic()
        if pct == self._last_pct and now - self._last_draw < 0.1:
            return
        self._last_pct, self._last_draw = pct, now
        self._draw(now)

    def _draw(self, now: float) -> None:
        frac = self.done / self.total
        fill = int(round(frac * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        elapsed = now - self._t0
        eta = (elapsed / frac - elapsed) if frac > 0 else float("nan")
        eta_txt = f"{eta:5.0f} s left" if eta == eta else "   ? s left"
        label = f"{self.label} " if self.label else ""
        self.stream.write(f"\r{label}[{bar}] {100 * frac:5.1f}%  t = {self.done:8.1f} s"
                          f"  {eta_txt}")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """Finish the line (only if something was drawn)."""
        if self.enabled and self._drawn:
            self._draw(time.monotonic())
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
