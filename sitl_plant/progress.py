"""Progress display for long runs (a command-line concern; callbacks take a fraction 0..1)."""

from __future__ import annotations

import sys


def make_progress(label: str):
    """A callback: a live percentage on a terminal, a line per quarter otherwise (logs, CI)."""
    shown = {-1}

    def progress(fraction: float) -> None:
        pct = round(100.0 * fraction)
        if sys.stderr.isatty():
            sys.stderr.write(f"\r  {label} {pct:3d} %" + ("\n" if fraction >= 1.0 else ""))
        elif pct % 25 == 0 and pct not in shown:
            shown.add(pct)
            sys.stderr.write(f"  {label} {pct:3d} %\n")
        sys.stderr.flush()

    return progress


class CountProgress:
    """A bar over a count of items (campaign samples) with the rate and the time remaining:
    redrawn in place on a terminal, a line per tenth otherwise (logs, CI). ``done0`` items were
    finished before (a resumed run): they count toward the bar, not toward the rate."""

    def __init__(self, label: str, total: int, done0: int = 0, unit: str = "samples",
                 stream=None, width: int = 28):
        import time

        self._time = time.monotonic
        self.label, self.total, self.unit, self.width = label, max(total, 1), unit, width
        self.done0 = self.done = done0
        self.stream = stream or sys.stderr
        self.t0 = self._time()
        self._tenth = -1

    def line(self) -> str:
        frac = self.done / self.total
        bar = "#" * int(self.width * frac)
        elapsed = self._time() - self.t0
        new = self.done - self.done0
        rate = new / elapsed if elapsed > 0 and new else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_txt = "--:--" if eta != eta else f"{int(eta // 60):d}:{int(eta % 60):02d}"
        return (f"  {self.label} [{bar:{self.width}s}] {self.done}/{self.total} {self.unit} "
                f"{rate:.2f}/s, {eta_txt} left")

    def advance(self, n: int) -> None:
        self.done = min(self.total, self.done + n)
        tty = getattr(self.stream, "isatty", lambda: False)()
        tenth = int(10 * self.done / self.total)
        if tty:
            self.stream.write("\r" + self.line() + ("\n" if self.done >= self.total else ""))
        elif tenth != self._tenth:
            self._tenth = tenth
            self.stream.write(self.line() + "\n")
        self.stream.flush()
