"""What the study scripts share: finishing and writing a one-axes figure."""

from __future__ import annotations

from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.figure import Figure


def finish_and_save(fig: Figure, ax: Axes, out: Path) -> int:
    """Grid and legend on ``ax``, tight layout, the PNG written (its folder made); exit code 0."""
    ax.grid(alpha=0.3)
    ax.legend()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}")
    return 0
