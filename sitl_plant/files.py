"""The simulator's figure files, written with the one atomic writer
(``autopilot.mavlink.files.write_atomic``, re-exported here for the campaign and the closed
loop): a crash leaves the old file or the new one, never a torn one."""

from __future__ import annotations

from pathlib import Path

from autopilot.mavlink.files import write_atomic

__all__ = ["write_atomic", "save_figure"]


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """A matplotlib figure as PNG at ``path`` (atomically), then closed."""
    import matplotlib.pyplot as plt

    try:
        return write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=dpi))
    finally:
        plt.close(fig)
