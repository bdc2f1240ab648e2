"""Fitting attachment areas (Rust core): point, polynomial line of order 1-3, plane.

Each function takes ``points : (n, 3) float64, metres`` and returns a dict with the fitted
parameters and quality measures (``rms`` and ``max_residual``, metres), like trimesh's
``fit_nsphere``:

* :func:`fit_point` - ``centroid`` (3,), ``extents`` (3,) principal ranges;
* :func:`fit_line` - ``coeffs`` (order+1, 3) of x(t), y(t), z(t) in t in [0, 1] (least squares by
  QR; t from the chord length of the points ordered along their principal direction, or in the
  given order with ``ordered=True``), ``arc_length``, ``t`` (n,), ``curve`` (65, 3);
* :func:`fit_plane` - least-squares plane by SVD: ``normal``, ``u_axis`` (long axis), ``v_axis``,
  ``polygon`` (q, 3) the projected area (convex hull, or the outline with ``outline=True``),
  ``area`` (m^2), ``extents`` (2,) along u and v;
* :func:`classify` - the automatic choice (point / line1-3 / plane) with its evidence.

Classification (thresholds overridable per attachment, SI):
``point_max_extent_m`` (0.020): a longest principal extent below it is a point;
``line_max_aspect`` (0.35): second/first extent below it is a line; the order starts at 1 and is
raised while the RMS residual exceeds ``line_rms_tol_m`` (0.001) and the next order divides it by
at least ``line_gain`` (1.5); otherwise a plane.
"""

from __future__ import annotations

import numpy as np

from musdisc import _core

__all__ = ["classify", "fit_area", "fit_line", "fit_plane", "fit_point"]


def _pts(points) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(points, dtype=np.float64))


def fit_point(points) -> dict:
    """Centroid of ``points : (n, 3) float64, metres``."""
    return _core.fit_point(_pts(points))


def fit_line(points, order: int = 1, *, ordered: bool = False) -> dict:
    """Polynomial line of ``order`` 1-3 through ``points : (n, 3) float64, metres``."""
    return _core.fit_line(_pts(points), int(order), ordered)


def fit_plane(points, *, outline: bool = False) -> dict:
    """Least-squares plane and projected area of ``points : (n, 3) float64, metres``."""
    return _core.fit_plane(_pts(points), outline)


def classify(points, *, ordered: bool = False, **thresholds: float) -> dict:
    """Automatic shape of ``points : (n, 3) float64, metres``: dict with ``shape``, ``extents``,
    ``aspect`` and ``line_rms`` (RMS of the order 1, 2, 3 line fits)."""
    return _core.classify(_pts(points), ordered, thresholds or None)


def fit_area(points, shape: str | None = None, *, ordered: bool = False, **thresholds: float) -> dict:
    """Classifies (unless ``shape`` is given) and fits; the dict also has ``shape``."""
    if shape is None:
        shape = classify(points, ordered=ordered, **thresholds)["shape"]
    if shape == "point":
        return fit_point(points)
    if shape == "plane":
        return fit_plane(points, outline=ordered)
    if shape in ("line1", "line2", "line3"):
        return fit_line(points, int(shape[-1]), ordered=ordered)
    from musdisc.errors import ParameterError

    raise ParameterError(f"shape must be point, line1, line2, line3 or plane; got {shape!r}")
