"""Reader of point files: CSV of x, y, z coordinates.

Format: one point a line, three numbers separated by commas (or by spaces/tabs); an optional
header row ``x,y,z``; blank lines and lines starting with ``#`` are skipped; an optional
comment ``# units: mm`` (or ``m``) states the file's units and must agree with the units the
caller declares.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from musdisc.errors import MalformedFileError, MissingFileError, UnitsError
from musdisc.io.paths import is_file, read_text
from musdisc.io.units import check_coordinates, check_point_units, units_scale

_UNITS_COMMENT = re.compile(r"^#\s*units?\s*[:=]\s*(\S+)\s*$", re.IGNORECASE)


def _fields(line: str) -> list[str]:
    if "," in line:
        return [f.strip() for f in line.split(",")]
    return line.split()


def read_points_csv(path: str | Path, units: str) -> np.ndarray:
    """Read a points CSV file.

    units : the file's length units, "mm" or "m" (required).
    Returns points : (n, 3) float64, metres.
    Raises :class:`MissingFileError`, :class:`MalformedFileError` (with the line number) or
    :class:`UnitsError` (a ``# units:`` comment that disagrees with ``units``).
    """
    path = Path(path)
    if not is_file(path, "points file"):
        raise MissingFileError(f"points file {path} does not exist; check the path")
    scale = units_scale(units, str(path))
    try:
        text = read_text(path, "points file", "utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MalformedFileError(f"{path}: not a UTF-8 text file ({exc})") from None
    rows: list[list[float]] = []
    seen_data = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            m = _UNITS_COMMENT.match(line)
            if m:
                stated = m.group(1).strip("\"'").lower()
                if stated not in ("mm", "m"):
                    raise UnitsError(
                        f"{path}: line {lineno}: unknown units {m.group(1)!r} in the comment; "
                        "write '# units: mm' or '# units: m'"
                    )
                if stated != units:
                    raise UnitsError(
                        f"{path}: line {lineno}: the file says '# units: {stated}' but it is "
                        f'declared as {units!r}; declare units = "{stated}" (or fix the comment)'
                    )
            continue
        fields = _fields(line)
        if not seen_data and [f.strip("\"'").lower() for f in fields] == ["x", "y", "z"]:
            seen_data = True
            continue
        seen_data = True
        if len(fields) != 3:
            raise MalformedFileError(
                f"{path}: line {lineno}: expected 3 values (x, y, z), got {len(fields)}: "
                f"{raw.strip()[:80]!r}"
            )
        try:
            row = [float(f) for f in fields]
        except ValueError:
            raise MalformedFileError(
                f"{path}: line {lineno}: not a number in {raw.strip()[:80]!r}; write three "
                "numbers x, y, z per line"
            ) from None
        if not all(np.isfinite(row)):
            raise MalformedFileError(
                f"{path}: line {lineno}: NaN or infinite coordinate in {raw.strip()[:80]!r}"
            )
        rows.append(row)
    if not rows:
        raise MalformedFileError(f"{path}: no points (only blank, comment or header lines)")
    points = np.array(rows, dtype=np.float64) * scale
    check_coordinates(points, str(path), units)
    check_point_units(points, str(path), units)
    return points


def read_index_csv(path: str | Path, what: str = "face index") -> np.ndarray:
    """Read non-negative integers (e.g. face indices, 0-based), separated by commas, spaces or
    new lines; ``#`` comment lines and a non-numeric header row are skipped.

    Returns (k,) int64. Raises :class:`MalformedFileError` with the line number.
    """
    path = Path(path)
    if not is_file(path, f"{what} file"):
        raise MissingFileError(f"{what} file {path} does not exist; check the path")
    out: list[int] = []
    first = True
    for lineno, raw in enumerate(read_text(path, f"{what} file", "utf-8-sig").splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in re.split(r"[,\s]+", line) if f]
        try:
            values = [int(f) for f in fields]
        except ValueError:
            if first and not any(ch.isdigit() for ch in line):
                first = False
                continue  # header row
            raise MalformedFileError(
                f"{path}: line {lineno}: expected integer {what}es, got {line[:80]!r}"
            ) from None
        first = False
        if any(x < 0 for x in values):
            raise MalformedFileError(f"{path}: line {lineno}: negative {what} in {line[:80]!r}")
        out.extend(values)
    if not out:
        raise MalformedFileError(f"{path}: no {what}es in the file")
    return np.array(out, dtype=np.int64)
