"""The embedded synthetic dataset (analytic geometry, :mod:`musdisc.datasets.synthetic`)."""

from __future__ import annotations

import tempfile
from pathlib import Path

__all__ = ["synthetic_manifest"]


def synthetic_manifest() -> Path:
    """The manifest of the synthetic dataset: ``data/synthetic/synthetic.toml`` in a source checkout,
    otherwise (an installed wheel) the same files regenerated into a cache folder."""
    here = Path(__file__).resolve().parents[3] / "data" / "synthetic" / "synthetic.toml"
    if here.exists():
        return here
    from musdisc.datasets.synthetic import write

    return write(Path(tempfile.gettempdir()) / "musdisc-synthetic")
