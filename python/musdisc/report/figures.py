"""Matplotlib for the report's figure modules: the Agg backend, figures that are closed also when
drawing fails (:func:`figure`), and saving them as PNG, in place or atomically."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from musdisc.io.atomic import atomic_path  # noqa: E402

__all__ = ["DPI", "figure", "save", "save_atomic"]

#: Resolution of the convergence report's figures (dots per inch).
DPI = 110


@contextlib.contextmanager
def figure(**kwargs: Any) -> Iterator[Figure]:
    """A new figure, closed on leaving the block, also when drawing fails."""
    fig = plt.figure(**kwargs)
    try:
        yield fig
    finally:
        plt.close(fig)


def save(fig: Figure, path: Path) -> None:
    """The convergence report's figures: ``path`` at :data:`DPI`, cropped to what is drawn."""
    fig.savefig(path, dpi=DPI, bbox_inches="tight")


def save_atomic(fig: Figure, path: Path, dpi: int) -> None:
    """``path`` written through a temporary file, so a failure leaves no partial PNG."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
