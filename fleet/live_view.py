"""The terminal live view of ``fleet run``: the fleet's table redrawn in place (ANSI
cursor movement) under the lines that stay, and a progress bar of mission time."""
from __future__ import annotations

import time
from typing import TextIO

__all__ = ["LiveView"]


class LiveView:
    """A table of the fleet redrawn in place, and a progress bar, on a terminal stream."""

    def __init__(self, stream: TextIO, enabled: bool, total_s: float, label: str,
                 quiet: bool = False) -> None:
        self.stream = stream
        self.quiet = quiet
        self.enabled = enabled
        self.total = total_s
        self.label = label
        self._lines = 0
        self._last = 0.0

    def draw(self, table: str, t_mission: float, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < 0.25:
            return
        self._last = now
        t_mission = min(t_mission, self.total)
        frac = min(1.0, max(0.0, t_mission / self.total)) if self.total > 0 else 1.0
        fill = int(round(frac * 30))
        bar = f"{self.label} [{'#' * fill}{'-' * (30 - fill)}] {100 * frac:5.1f}%  " \
              f"t = {t_mission:7.1f} / {self.total:g} s"
        text = table + "\n" + bar
        out = []
        if self._lines:
            out.append(f"\x1b[{self._lines}F")
        for line in text.split("\n"):
            out.append("\x1b[2K" + line + "\n")
        self.stream.write("".join(out))
        self.stream.flush()
        self._lines = text.count("\n") + 1

    def event(self, text: str) -> None:
        """A line that stays (printed above the table; nothing when ``quiet``)."""
        if self.quiet:
            return
        if self.enabled and self._lines:
            self.stream.write(f"\x1b[{self._lines}F\x1b[J")
            self._lines = 0
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        self._lines = 0
