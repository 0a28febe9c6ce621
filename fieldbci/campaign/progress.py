"""The progress bar of a campaign on stderr: runs done/total, runs per minute, ETA, failures."""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


class Progress:
    """Redrawn in place on a terminal; one line per finished run otherwise (logs, CI)."""

    def __init__(self, total: int, already: int = 0, stream: TextIO | None = None, width: int = 28) -> None:
        self.total = total
        self.done = already
        self.already = already
        self.failed = 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.t0 = time.monotonic()

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        new = self.done - self.already
        rate = new / elapsed * 60.0 if elapsed > 0 and new else 0.0
        left = self.total - self.done
        eta = _hms(left / rate * 60.0) if rate > 0 else "?"
        filled = int(self.width * self.done / self.total) if self.total else self.width
        bar = "#" * filled + "." * (self.width - filled)
        return (f"[{bar}] {self.done}/{self.total} runs, {rate:.1f} runs/min, ETA {eta}, "
                f"{self.failed} failed")

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self._draw()

    def _draw(self) -> None:
        if self.tty:
            self.stream.write("\r" + self.line())
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
