"""The training progress line: one line that fits the terminal (80 columns included), with an ETA.

On a terminal the line is redrawn in place; elsewhere (a log file, CI) a line is printed at most once a
minute. Parts are dropped lowest-priority first until the line fits, so it never collapses to "…".
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``"42s"``, ``"3m05s"``, ``"2h07m"``."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


def fit_parts(parts: list[tuple[int, str]], width: int, sep: str = "  ") -> str:
    """Join ``(priority, text)`` parts in their order, dropping the highest priority number first (least
    important) until the line is at most ``width`` characters."""
    kept = list(parts)
    while kept:
        line = sep.join(text for _, text in kept)
        if len(line) <= width:
            return line
        kept.remove(max(kept, key=lambda p: p[0]))
    return ""


def eta_seconds(done_this_session: int, elapsed_this_session: float, remaining: int) -> float | None:
    """Time left at this session's pace (``None`` until an episode was done)."""
    if done_this_session <= 0 or elapsed_this_session <= 0:
        return None
    return elapsed_this_session / done_this_session * remaining


class ProgressLine:
    """Shows ``title  ep N/M  P%  ETA …  elapsed …  <metrics>`` on ``stream`` (default stderr)."""

    def __init__(self, title: str, enabled: bool = True, stream: TextIO | None = None,
                 every_s_without_tty: float = 60.0) -> None:
        self.title = title
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s_without_tty
        self._last_print = -float("inf")
        self._drawn = False
        self._last_line = ""

    def render(self, episode: int, total: int, elapsed_s: float, eta_s: float | None,
               metrics: list[str], width: int | None = None) -> str:
        """The line for these numbers, at most ``width`` (default: the terminal's, less one) characters."""
        width = (width or shutil.get_terminal_size((80, 24)).columns) - 1
        pct = f"{100 * episode / total:.0f}%" if total else ""
        parts = [(0, self.title), (0, f"ep {episode}/{total}"), (3, pct),
                 (1, f"ETA {format_duration(eta_s)}" if eta_s is not None else "ETA ?"),
                 (2, f"elapsed {format_duration(elapsed_s)}")]
        parts += [(4 + i, m) for i, m in enumerate(metrics)]
        return fit_parts([p for p in parts if p[1]], width)

    def update(self, episode: int, total: int, elapsed_s: float, eta_s: float | None, metrics: list[str],
               force: bool = False) -> None:
        if not self.enabled:
            return
        line = self.render(episode, total, elapsed_s, eta_s, metrics)
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
            self._drawn = True
        elif line != self._last_line and (force or time.monotonic() - self._last_print >= self.every_s):
            self.stream.write(line + "\n")
            self._last_print = time.monotonic()
            self._last_line = line
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own (the progress line is redrawn after it)."""
        if self._drawn:
            self.stream.write("\r\x1b[K")
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
        self._drawn = False
