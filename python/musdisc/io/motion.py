"""Reader and writer of OpenSim motion and storage files (``.mot``, ``.sto``).

The format: a header, ended by a line ``endheader``, then a line of column labels and rows of
numbers::

    subject01_walk1          <- the name (first line, when it is not a key=value line)
    version=1
    nRows=211                <- data rows (nColumns counts the time column too)
    nColumns=24
    inDegrees=yes            <- rotational coordinates in degrees
    any other text           <- kept in header["comments"]
    endheader
    time    pelvis_tilt    pelvis_list ...
    0.5     4.76           0.40        ...

Labels are tab-separated (a label line without tabs is split on white space); numbers on
white space. Columns may come in any order; the ``time`` column is found by name. The old SIMM
header, whose first line is ``name <motion name>`` followed by ``key value`` lines
(``datacolumns 10``, ``datarows 51``, ``range 0 1``), is read too: the name, and every
``key value`` line into ``header`` (``datarows``/``datacolumns`` are checked like
``nRows``/``nColumns``).

A header count that disagrees with the data (``nRows=51`` over 36 rows, as in the shared
``hip_flexion.mot``; OpenSim reads such files) gives an
:class:`~musdisc.io.osim.reader.OpenSimWarning` and the data is used as found. A row with a different
number of values than labels, a non-number or a header without ``endheader`` is a
:class:`~musdisc.errors.MalformedFileError` naming the file and line.
"""

from __future__ import annotations

import difflib
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import MalformedFileError, MissingFileError, OpenSimWarning, UnknownNameError
from musdisc.io.atomic import write_text
from musdisc.io.paths import is_file, read_text

__all__ = ["Motion", "read_motion", "write_sto"]

_KEY_VALUE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_ ]*?)\s*=\s*(.*?)\s*$")
# a state-file label for a coordinate's value, /jointset/<joint>/<coordinate>/value
_STATE_VALUE = re.compile(r"^/jointset/[^/]+/([^/]+)/value$")


@dataclass(frozen=True, eq=False)
class Motion:
    """A motion or storage file.

    name : the name on the first line ("" if none); time : (n,) float64, s;
    columns : the m labels other than time, in file order; data : (n, m) float64, in the file's
    units (degrees for rotational coordinates when ``in_degrees``); in_degrees : the header's
    ``inDegrees``; header : every header entry as text (keys as in the file, e.g. ``version``,
    ``nRows``, ``nColumns``, ``inDegrees``; other text lines under ``"comments"``, joined by
    newlines); path : the file read (None for a Motion built in memory).
    """

    name: str
    time: np.ndarray
    columns: list[str]
    data: np.ndarray
    in_degrees: bool
    header: dict = field(default_factory=dict)
    path: Path | None = None

    @property
    def where(self) -> str:
        return str(self.path) if self.path is not None else f"motion {self.name!r}"

    def column(self, name: str) -> np.ndarray:
        """(n,) the column called ``name`` (the first if several have it; ``"time"`` is
        the time). UnknownNameError, with close matches, if there is none."""
        if name == "time":
            return self.time.copy()
        try:
            return self.data[:, self.columns.index(name)].copy()
        except ValueError:
            close = difflib.get_close_matches(name, self.columns, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UnknownNameError(
                f"{self.where}: no column {name!r}{hint} (it has {len(self.columns)} columns: "
                f"{', '.join(self.columns[:12])}{', ...' if len(self.columns) > 12 else ''})"
            ) from None

    def coordinates(self, model: dict, missing: str = "error", optional: Sequence[str] = ()) -> np.ndarray:
        """(n, ncoords) the model's coordinates in the model's order, radians and metres.

        ``model`` is a :func:`musdisc.io.osim.reader.read_osim` dict. A coordinate's column is the one
        labelled with its name, or ``/jointset/<joint>/<name>/value`` (OpenSim states files).
        When the file is ``inDegrees=yes``, "rotational" coordinates are converted to radians
        (as OpenSim does, coupled coordinates are left as they are: gait2392's pelvis_tx is
        "coupled" and in metres). Columns that are not coordinates are ignored. Coordinates
        without a column: ``missing="error"`` raises UnknownNameError listing them all;
        ``missing="default"`` fills them with the coordinate's default value. Coordinates named in
        ``optional`` (a coupler's dependent coordinates, which are computed) take their default
        value when absent either way.
        """
        if missing not in ("error", "default"):
            raise ValueError(f"missing must be 'error' or 'default', not {missing!r}")
        index: dict[str, int] = {}
        for j, label in enumerate(self.columns):
            m = _STATE_VALUE.match(label)
            key = m.group(1) if m else label
            index.setdefault(key, j)
        coords = model["coordinates"]
        absent = [c["name"] for c in coords if c["name"] not in index and c["name"] not in optional]
        if absent and missing == "error":
            raise UnknownNameError(
                f"{self.where}: no column for the model's coordinate(s) {', '.join(absent)} "
                f"(model {model.get('name', '')!r}); pass missing='default' to use their default values"
            )
        present = [c["name"] for c in coords if c["name"] in index]
        if coords and not present:
            raise UnknownNameError(
                f"{self.where}: none of the model's {len(coords)} coordinates has a column (model "
                f"{model.get('name', '')!r}; the file's columns: {', '.join(self.columns[:8])}"
                f"{', ...' if len(self.columns) > 8 else ''}); every pose would be the default pose: "
                "give the motion of this model"
            )
        out = np.empty((len(self.time), len(coords)))
        for i, c in enumerate(coords):
            j = index.get(c["name"])
            if j is None:
                out[:, i] = c["default"]
                continue
            values = self.data[:, j]
            bad = ~np.isfinite(values)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise MalformedFileError(
                    f"{self.where}: column {self.columns[j]!r} (coordinate {c['name']!r}) is "
                    f"{values[k]} at t = {self.time[k]:g} s (data row {k + 1}); fill the gap (e.g. "
                    "interpolate) or cut the motion"
                )
            if self.in_degrees and c["motion_type"] == "rotational":
                values = np.deg2rad(values)
            out[:, i] = values
        return out


def _bad(path: Path, line: int, what: str) -> MalformedFileError:
    return MalformedFileError(f"{path} line {line}: {what}")


def read_motion(path: str | Path) -> Motion:
    """Read an OpenSim ``.mot`` or ``.sto`` file (see the module docstring)."""
    path = Path(path)
    if not is_file(path, "motion file"):
        raise MissingFileError(f"motion file {path} does not exist; check the path")
    try:
        text = read_text(path, "motion file", "utf-8")
    except UnicodeDecodeError:
        text = read_text(path, "motion file", "latin-1")
    lines = text.splitlines()

    name = ""
    header: dict[str, str] = {}
    header_line: dict[str, int] = {}
    comments: list[str] = []
    end = None
    first = next((ln.strip() for ln in lines if ln.strip()), "")
    simm = first.lower().startswith("name ")  # old SIMM header: "name x", "datacolumns 10", ...
    for i, raw in enumerate(lines):
        line = raw.strip()
        if line.lower() == "endheader":
            end = i
            break
        if not line:
            continue
        kv = _KEY_VALUE.match(line)
        if kv:
            header[kv.group(1)] = kv.group(2)
            header_line[kv.group(1)] = i + 1
            continue
        word, _, rest = line.partition(" ")
        if simm and word.lower() == "name" and not name:
            name = rest.strip()
        elif simm and re.fullmatch(r"[A-Za-z_]+", word):
            header[word] = rest.strip()
            header_line[word] = i + 1
        elif not simm and line == first and not name:
            name = line
        else:
            comments.append(line)
    if end is None:
        raise _bad(path, len(lines), "no 'endheader' line: not an OpenSim .mot/.sto file (or truncated)")
    if comments:
        header["comments"] = "\n".join(comments)

    label_line = end + 1
    while label_line < len(lines) and not lines[label_line].strip():
        label_line += 1
    if label_line >= len(lines):
        raise _bad(path, len(lines), "no column labels after 'endheader'")
    raw_labels = lines[label_line].strip("\r\n ")
    labels = [s.strip() for s in raw_labels.strip().split("\t")] if "\t" in raw_labels else raw_labels.split()
    while labels and labels[-1] == "":
        labels.pop()
    if "" in labels:
        raise _bad(path, label_line + 1, "an empty column label")
    lower = [s.lower() for s in labels]
    if "time" not in lower:
        raise _bad(path, label_line + 1, f"no 'time' column among the labels {labels[:8]}")
    t_col = lower.index("time")

    rows: list[list[float]] = []
    for k in range(label_line + 1, len(lines)):
        line = lines[k].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != len(labels):
            raise _bad(path, k + 1, f"{len(parts)} values where the labels (line {label_line + 1}) give "
                       f"{len(labels)} columns: a ragged row")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise _bad(path, k + 1, f"{bad!r} is not a number") from None
    if not rows:
        raise _bad(path, label_line + 1, "no data rows after the column labels: an empty motion")
    table = np.array(rows, dtype=np.float64).reshape(len(rows), len(labels))
    time = table[:, t_col].copy()
    if not np.all(np.isfinite(time)):
        raise MalformedFileError(f"{path}: the time column holds non-finite values")
    step = np.diff(time)
    if np.any(step <= 0):
        k = int(np.flatnonzero(step <= 0)[0])
        how = "repeats" if step[k] == 0 else "goes backwards"
        raise MalformedFileError(
            f"{path}: time {how} at data row {k + 2} ({time[k]:g} s, then {time[k + 1]:g} s); rows must "
            "be in increasing time, each time once"
        )
    keep = [j for j in range(len(labels)) if j != t_col]

    n_rows = _header_int(path, header, header_line, ("nRows", "datarows"))
    n_cols = _header_int(path, header, header_line, ("nColumns", "datacolumns"))
    if n_rows is not None and n_rows != len(rows):
        warnings.warn(f"{path}: the header says nRows={n_rows} but the file has {len(rows)} rows; "
                      f"reading the {len(rows)} rows", OpenSimWarning, stacklevel=2)
    if n_cols is not None and n_cols != len(labels):
        warnings.warn(f"{path}: the header says nColumns={n_cols} but the file has {len(labels)} "
                      "labelled columns (with time); reading those", OpenSimWarning, stacklevel=2)
    deg = header.get("inDegrees", "no").strip().lower()
    if deg not in ("yes", "no", "true", "false"):
        raise _bad(path, header_line["inDegrees"], f"inDegrees={deg!r}; expected yes or no")
    return Motion(
        name=name,
        time=time,
        columns=[labels[j] for j in keep],
        data=np.ascontiguousarray(table[:, keep]),
        in_degrees=deg in ("yes", "true"),
        header=header,
        path=path,
    )


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _header_int(path: Path, header: dict, lines: dict, keys: Sequence[str]) -> int | None:
    for k in keys:
        if k in header:
            try:
                return int(header[k])
            except ValueError:
                raise _bad(path, lines[k], f"header {k}={header[k]!r} is not an integer") from None
    return None


def write_sto(
    path: str | Path,
    time: Sequence[float] | np.ndarray,
    columns: Sequence[str],
    data: np.ndarray,
    name: str = "musdisc",
    in_degrees: bool = False,
) -> Path:
    """Write an OpenSim storage file (readable by ``opensim.Storage`` and ``TimeSeriesTable``).

    time : (n,) s; columns : the m labels (without time and without white space, which
    ``opensim.Storage`` would split on); data : (n, m). The header has the
    name, ``version=1``, ``nRows``, ``nColumns`` (m + 1, counting time), ``inDegrees`` and
    ``endheader``; labels are tab-separated and numbers are written with full precision
    (``repr``; they read back exactly). Written atomically (temporary file, then renamed).
    """
    t = np.asarray(time, dtype=np.float64)
    d = np.asarray(data, dtype=np.float64)
    cols = [str(c) for c in columns]
    if t.ndim != 1:
        raise ValueError(f"time must be 1-D, got shape {t.shape}")
    if d.ndim == 1 and len(cols) == 1:
        d = d[:, None]
    if d.shape != (len(t), len(cols)):
        raise ValueError(f"data must have shape ({len(t)}, {len(cols)}) (time x columns), got {d.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time must be finite")
    for c in cols:
        if not c or any(ch.isspace() for ch in c):
            raise ValueError(f"column label {c!r} is empty or has white space (opensim.Storage splits "
                             "labels on white space)")
    if "time" in (c.lower() for c in cols):
        raise ValueError("'time' is written from the time argument; do not pass it as a column")
    if "\n" in name or "=" in name or not name.strip() or name.strip().lower() == "endheader":
        raise ValueError(f"bad name {name!r} for the first header line")
    out = [
        name.strip(),
        "version=1",
        f"nRows={len(t)}",
        f"nColumns={len(cols) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        "endheader",
        "\t".join(["time", *cols]),
    ]
    for i in range(len(t)):
        out.append("\t".join(_num(v) for v in (t[i], *d[i])))
    return write_text(path, "\n".join(out) + "\n")


def _num(v: float) -> str:
    v = float(v)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Inf" if v > 0 else "-Inf"
    return repr(v)
