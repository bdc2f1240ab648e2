"""Reader of legacy VTK PolyData files (``.vtk``, "# vtk DataFile Version x.y").

BINARY (big-endian, as VTK writes it) and ASCII; POINTS of any numeric type; POLYGONS (fan
triangulated) and TRIANGLE_STRIPS become triangles; VERTICES and LINES are skipped; both the
classic cell layout (count, ids...) and the version 5 OFFSETS/CONNECTIVITY layout are read.
Point and cell attributes (POINT_DATA, CELL_DATA) are ignored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from musdisc.errors import MalformedFileError
from musdisc.io.paths import read_bytes

_TYPES = {
    "unsigned_char": "u1",
    "char": "i1",
    "unsigned_short": "u2",
    "short": "i2",
    "unsigned_int": "u4",
    "int": "i4",
    "unsigned_long": "u8",
    "long": "i8",
    "float": "f4",
    "double": "f8",
    "vtktypeint64": "i8",
    "vtktypeuint64": "u8",
    "vtktypeint32": "i4",
    "vtkidtype": "i8",
}
_CELL_SECTIONS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")


class _Cursor:
    """A position in the file's bytes; reads header lines and (binary or ASCII) arrays."""

    def __init__(self, data: bytes, path: Path) -> None:
        self.data = data
        self.pos = 0
        self.path = path
        self.binary = False

    def lineno(self) -> int:
        return self.data.count(b"\n", 0, self.pos) + 1

    def fail(self, what: str) -> MalformedFileError:
        if self.binary:
            where = f"{self.path} (byte {self.pos})"
        else:
            where = f"{self.path}: line {self.lineno()}"
        return MalformedFileError(f"{where}: {what}; is this a legacy VTK PolyData file?")

    def raw_line(self) -> str | None:
        if self.pos >= len(self.data):
            return None
        end = self.data.find(b"\n", self.pos)
        end = len(self.data) if end < 0 else end
        line = self.data[self.pos : end]
        self.pos = end + 1
        return line.decode("latin-1").strip()

    def line(self) -> str | None:
        """The next non-blank line, stripped; None at the end of the file."""
        while True:
            line = self.raw_line()
            if line is None or line:
                return line

    def array(self, n: int, vtk_type: str) -> np.ndarray:
        code = _TYPES.get(vtk_type.lower())
        if code is None:
            raise self.fail(f"unsupported data type {vtk_type!r}")
        if n < 0:
            raise self.fail(f"negative count {n}")
        if self.binary:
            dtype = np.dtype(">" + code)
            nbytes = n * dtype.itemsize
            if self.pos + nbytes > len(self.data):
                raise self.fail(
                    f"file ends inside a binary array of {n} {vtk_type} values (truncated)"
                )
            out = np.frombuffer(self.data, dtype=dtype, count=n, offset=self.pos)
            self.pos += nbytes
            return out.astype(np.dtype(code).newbyteorder("="))
        parts = self.data[self.pos :].split(maxsplit=n)
        if len(parts) < n:
            self.pos = len(self.data)
            raise self.fail(f"file ends after {len(parts)} of {n} {vtk_type} values")
        rest = parts[n] if len(parts) > n else b""
        start_line = self.lineno()
        self.pos = len(self.data) - len(rest)
        try:
            values = np.array(parts[:n]).astype(np.float64)
        except ValueError as exc:
            raise MalformedFileError(
                f"{self.path}: lines {start_line}-{self.lineno()}: a {vtk_type} value is not a "
                f"number ({exc})"
            ) from None
        if code[0] in "iu":
            if not np.all(np.isfinite(values)) or np.any(np.abs(values) > 2**62):
                raise MalformedFileError(
                    f"{self.path}: lines {start_line}-{self.lineno()}: an {vtk_type} value is not a "
                    "whole number in range"
                )
            return values.astype(np.int64)
        return values

    def skip_metadata(self) -> None:
        """Skip a METADATA block (ends at a blank line)."""
        while True:
            line = self.raw_line()
            if line is None or line == "":
                return


def _ints(words: list[str], n: int, cur: _Cursor, what: str) -> list[int]:
    if len(words) < n + 1:
        raise cur.fail(f"{what}: expected {n} numbers after {words[0] if words else what!r}")
    try:
        return [int(w) for w in words[1 : n + 1]]
    except ValueError:
        raise cur.fail(f"{what}: expected integers in {' '.join(words)!r}") from None


def _read_cells(cur: _Cursor, words: list[str], version: float) -> tuple[np.ndarray, np.ndarray]:
    """One cell section -> (offsets (ncells+1,), connectivity) as int64."""
    n_a, n_b = _ints(words, 2, cur, words[0])
    if n_a < 0 or n_b < 0:
        raise cur.fail(f"{words[0]}: negative count in {' '.join(words)!r}")
    if max(n_a, n_b) > len(cur.data):  # every value takes at least a byte: no allocation for it
        raise cur.fail(
            f"{words[0]}: the counts in {' '.join(words)!r} exceed the file's {len(cur.data)} bytes"
        )
    if version < 5.0 and n_a > n_b:
        raise cur.fail(
            f"{words[0]}: {n_a} cells cannot fit in {n_b} numbers (each cell takes its count first)"
        )
    if version >= 5.0:
        # n_a = number of offsets (ncells + 1), n_b = connectivity size
        got: dict[str, np.ndarray] = {}
        for key, n in (("OFFSETS", n_a), ("CONNECTIVITY", n_b)):
            line = cur.line()
            w = (line or "").split()
            if len(w) != 2 or w[0] != key:
                raise cur.fail(f"expected '{key} <type>' in the {words[0]} section, got {line!r}")
            got[key] = cur.array(n, w[1]).astype(np.int64)
        offsets, conn = got["OFFSETS"], got["CONNECTIVITY"]
        if len(offsets) == 0:
            offsets = np.zeros(1, dtype=np.int64)
    else:
        ncells, size = n_a, n_b
        flat = cur.array(size, "int").astype(np.int64)
        if ncells and size == 4 * ncells and np.all(flat[::4] == 3):
            offsets = np.arange(0, 3 * ncells + 1, 3, dtype=np.int64)
            conn = flat.reshape(ncells, 4)[:, 1:].ravel()
        else:
            counts = np.empty(ncells, dtype=np.int64)
            starts = np.empty(ncells, dtype=np.int64)
            p = 0
            for i in range(ncells):
                if p >= size:
                    raise cur.fail(f"{words[0]}: cell {i} lies past the declared size {size}")
                if flat[p] < 0:
                    raise cur.fail(f"{words[0]}: cell {i} has a negative point count {int(flat[p])}")
                counts[i] = flat[p]
                starts[i] = p + 1
                p += int(flat[p]) + 1
            if p != size:
                raise cur.fail(f"{words[0]}: cells use {p} numbers, the header says {size}")
            offsets = np.concatenate([[0], np.cumsum(counts)])
            ranges = [np.arange(s, s + c) for s, c in zip(starts, counts, strict=True)]
            idx = np.concatenate(ranges) if ranges else np.zeros(0, dtype=np.int64)
            conn = flat[idx] if len(idx) else np.zeros(0, dtype=np.int64)
    if np.any(np.diff(offsets) < 0) or offsets[0] != 0 or offsets[-1] != len(conn):
        raise cur.fail(f"{words[0]}: inconsistent cell offsets")
    return offsets, conn


def polygons_to_triangles(offsets: np.ndarray, conn: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons given as (offsets, connectivity) -> (m, 3) int64.

    A fan is exact for convex polygons (and triangles); cells of fewer than 3 points are dropped.
    """
    counts = np.diff(offsets)
    out = []
    for k in np.unique(counts):
        if k < 3:
            continue
        starts = offsets[:-1][counts == k]
        cells = conn[starts[:, None] + np.arange(k)]
        j = np.arange(1, k - 1)
        tris = np.stack(
            [np.repeat(cells[:, :1], k - 2, axis=1), cells[:, j], cells[:, j + 1]], axis=2
        )
        out.append(tris.reshape(-1, 3))
    return np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)


def strips_to_triangles(offsets: np.ndarray, conn: np.ndarray) -> np.ndarray:
    """Triangle strips -> (m, 3) int64 triangles, with the strip's alternating orientation."""
    counts = np.diff(offsets)
    out = []
    for k in np.unique(counts):
        if k < 3:
            continue
        starts = offsets[:-1][counts == k]
        cells = conn[starts[:, None] + np.arange(k)]
        j = np.arange(k - 2)
        a, b, c = cells[:, j], cells[:, j + 1], cells[:, j + 2]
        odd = (j % 2 == 1)[None, :]
        tris = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=2)
        out.append(tris.reshape(-1, 3))
    return np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)


def _skip_field(cur: _Cursor, words: list[str]) -> None:
    (n_arrays,) = _ints(words[1:], 1, cur, "FIELD")
    for _ in range(n_arrays):
        line = cur.line()
        w = (line or "").split()
        if len(w) == 4 and w[0] == "NULL_ARRAY":
            continue
        if len(w) != 4:
            raise cur.fail(f"expected 'name components tuples type' in FIELD, got {line!r}")
        comps, tuples = _ints(w, 2, cur, "FIELD array")
        cur.array(comps * tuples, w[3])


def read_legacy_vtk(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a legacy VTK PolyData file.

    Returns vertices : (n, 3) float64 in the file's units, and faces : (m, 3) int64 triangles.
    Raises :class:`MalformedFileError` naming the file (and the line, for ASCII files).
    """
    path = Path(path)
    cur = _Cursor(read_bytes(path, "mesh file"), path)
    first = cur.raw_line() or ""
    if not first.lower().startswith("# vtk datafile version"):
        cur.pos = 0
        raise cur.fail(f"first line is {first[:60]!r}, not '# vtk DataFile Version x.y'")
    try:
        version = float(first.split()[-1])
    except ValueError:
        version = 3.0
    cur.raw_line()  # title
    fmt = (cur.line() or "").upper()
    if fmt not in ("ASCII", "BINARY"):
        raise cur.fail(f"third line is {fmt!r}, expected ASCII or BINARY")
    cur.binary = fmt == "BINARY"
    line = cur.line() or ""
    if line.split()[:2] != ["DATASET", "POLYDATA"] and line.upper() != "DATASET POLYDATA":
        raise cur.fail(f"{line!r}: only 'DATASET POLYDATA' is supported")
    points = None
    tris = []
    while True:
        line = cur.line()
        if line is None:
            break
        words = line.split()
        key = words[0].upper()
        if key in ("POINT_DATA", "CELL_DATA"):
            break  # attributes follow the geometry; not needed
        if key == "POINTS":
            if len(words) != 3:
                raise cur.fail(f"expected 'POINTS n type', got {line!r}")
            (n,) = _ints(words, 1, cur, "POINTS")
            if not 0 <= 3 * n <= len(cur.data):
                raise cur.fail(f"POINTS count {n} is negative or larger than the file can hold")
            points = cur.array(3 * n, words[2]).astype(np.float64).reshape(n, 3)
        elif key in _CELL_SECTIONS:
            offsets, conn = _read_cells(cur, words, version)
            if key == "POLYGONS":
                tris.append(polygons_to_triangles(offsets, conn))
            elif key == "TRIANGLE_STRIPS":
                tris.append(strips_to_triangles(offsets, conn))
        elif key == "FIELD":
            _skip_field(cur, words)
        elif key == "METADATA":
            cur.skip_metadata()
        else:
            raise cur.fail(f"unexpected section {words[0]!r}")
    if points is None:
        raise cur.fail("no POINTS section")
    faces = np.concatenate(tris) if tris else np.zeros((0, 3), dtype=np.int64)
    faces = faces.astype(np.int64)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(points)):
        raise MalformedFileError(
            f"{path}: a cell refers to point {int(faces.max())}, but there are only "
            f"{len(points)} points"
        )
    return points, faces
