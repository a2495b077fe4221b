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
