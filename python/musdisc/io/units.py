"""Length units of input files, and plausibility checks of sizes.

Only two units are accepted, ``"mm"`` and ``"m"``: every reader is told which one a file uses
(no guessing) and converts to metres once, on input.
"""

from __future__ import annotations

import numpy as np

from musdisc.errors import UnitsError

#: metres per unit
UNIT_SCALE = {"mm": 1.0e-3, "m": 1.0}

#: a body-part mesh whose bounding-box diagonal is outside this range (metres) is implausible
MESH_DIAGONAL_RANGE_M = (1.0e-3, 3.0)


def units_scale(units: object, where: str) -> float:
    """Metres per unit of ``units`` ("mm" -> 1e-3, "m" -> 1); ``where`` names the file."""
    if units not in UNIT_SCALE:
        raise UnitsError(f'{where}: unknown units {units!r}; declare units = "mm" or units = "m"')
    return UNIT_SCALE[units]  # type: ignore[index]


def bbox_diagonal(points: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box of (n, 3) points (0 if n < 2)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 2:
        return 0.0
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def check_units(
    vertices_m: np.ndarray,
    source: str,
    units: str,
    lo_m: float = MESH_DIAGONAL_RANGE_M[0],
    hi_m: float = MESH_DIAGONAL_RANGE_M[1],
) -> None:
    """Reject a mesh or point set whose size is implausible for a body part.

    vertices_m : (n, 3) float64, metres (already converted from ``units``).
    source : the file (and element) the coordinates came from, for the message.
    units : the units the file was declared in ("mm" or "m").
    Raises :class:`UnitsError` if the bounding-box diagonal is > ``hi_m`` or < ``lo_m``, saying
    which file, the size, and which units to declare instead.
    """
    pts = np.asarray(vertices_m, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 2:
        return
    diag = bbox_diagonal(pts)
    if diag > hi_m:
        hint = (
            'the file is probably in millimetres: declare units = "mm"'
            if units == "m"
            else "check the file's units and scale"
        )
        raise UnitsError(
            f"{source}: bounding-box diagonal is {diag:.4g} m when read as {units!r}, larger than "
            f"the plausible {hi_m:g} m; {hint}"
        )
    if diag < lo_m:
        hint = (
            'the file is probably in metres: declare units = "m"'
            if units == "mm"
            else "check the file's units and scale"
        )
        raise UnitsError(
            f"{source}: bounding-box diagonal is {diag:.4g} m when read as {units!r}, smaller than "
            f"the plausible {lo_m:g} m; {hint}"
        )


#: points read in millimetres that all lie closer than this to their frame's origin (metres) are
#: implausible for a body part: metres declared as millimetres (the lower bound of the meshes' check)
MIN_POINT_RADIUS_M = MESH_DIAGONAL_RANGE_M[0]


def check_point_units(points_m: np.ndarray, source: str, units: str) -> None:
    """Reject attachment points in millimetres that all lie within 1 mm of their frame's origin
    (coordinates in metres declared as millimetres): the plausibility check of meshes, for points.

    A cloud of only the origin itself is allowed (a via point at a body's origin)."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if units != "mm" or len(pts) == 0 or not np.all(np.isfinite(pts)):
        return
    radius = float(np.linalg.norm(pts, axis=1).max())
    if 0.0 < radius < MIN_POINT_RADIUS_M:
        raise UnitsError(
            f"{source}: every point lies within {radius * 1e3:.3g} mm of the frame's origin when read "
            f"as 'mm', closer than the plausible {MIN_POINT_RADIUS_M * 1e3:g} mm; the coordinates are "
            'probably in metres: declare units = "m"'
        )


#: no coordinate of a body part lies farther than this from its frame's origin (metres)
MAX_COORDINATE_M = 1000.0


def check_coordinates(points_m: np.ndarray, source: str, units: str) -> None:
    """Reject non-finite coordinates and coordinates farther than :data:`MAX_COORDINATE_M` from
    the frame's origin (a 1e305 typed into a cloud, millimetres of a far frame read as metres),
    before they reach the numerical core."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise UnitsError(f"{source}: point {int(np.flatnonzero(bad)[0])} has a NaN or infinite coordinate")
    far = np.abs(pts).max(axis=1) > MAX_COORDINATE_M
    if far.any():
        k = int(np.flatnonzero(far)[0])
        hint = (
            'the coordinates are probably in millimetres: declare units = "mm"'
            if units == "m"
            else "check the coordinates and their units"
        )
        raise UnitsError(
            f"{source}: point {k} lies {float(np.abs(pts[k]).max()):.4g} m from the frame's origin when "
            f"read as {units!r}, farther than the plausible {MAX_COORDINATE_M:g} m; {hint}"
        )
