"""TLEM 2.0 (Carbone et al. 2015, J Biomech 48:734; TLEMsafe): the published tables of a whole
right lower limb, and a :class:`~musdisc.model.Dataset` built from them.

:func:`read_tlem` parses the CSV copies of the tables in ``<tlem2>/tables_csv/`` into typed
dataclasses (:class:`TlemTables`), SI units, every point with the segment it belongs to:

* Table 1 (:class:`MusclePart`): the 55 muscle parts, their number of muscle-tendon elements, the
  line type (S straight, VP via points, WS wrapping surface), the authors' attachment-shape labels
  (``Point``, ``Line (k)``, ``Area``, ``LineArea (k)``; :class:`ShapeLabel`), mass and volume;
* Table A3 (:class:`Element`, :class:`PathPoint`): origin, via and insertion points of the 166
  elements, metres, in the local frame of their segment;
* Table A6 (:class:`Joint`): joint centres (in both segments' frames) and axes;
* Table A1 (:class:`SegmentInertia`), A2 (:class:`Landmark`), A5 (:class:`WrapCylinder`),
  A7 (:class:`Architecture`: fibre length, tendon slack length, pennation, PCSA per element).

Format of the CSV files: the first rows are headers; blank lines (or rows of empty fields)
separate blocks; a muscle part's (and an element's) name is given once and the following rows
belong to it. Every parse error is a :class:`MalformedFileError` (or :class:`MissingFileError`)
naming the file and line.

Reading choices (checked against the ``tables_xlsx/`` originals, where needed by hand)
------------------------------------------------------------------------------------
* Table 1: a blank Origin or Insertion cell continues the label above it: these are merged cells
  in the xlsx (E10:E11, E24:E26, E28:E30, E31:E32, E35:E36, E50:E51, D55:D56, E55:E56), i.e.
  one label given to the joint attachment of several parts (the three gluteus minimus parts
  share the insertion label "LineArea (2)"). :attr:`MusclePart.origin_shared` /
  :attr:`MusclePart.insertion_shared` name the parts sharing the cell. ``"-"`` (psoas major's
  origin) is no label. Spelling variants "Line(1)" and "Line 2" are read as "Line (1)", "Line (2)".
* Table A3: the psoas major origins are on segment "Spine*" with "-" coordinates (the lumbar
  spine is not part of TLEM 2.0): kept as points without a position (``position is None``).
  Element "Tibialis Posterior Medialis 3" has no insertion row (neither has the xlsx): it is kept
  without one and reported in :attr:`TlemTables.notes`.
* Table A7 names elements without spaces ("AdductorBrevisDistal1"); they are matched to the A3
  elements by name ignoring case and separators. The two rectus femoris elements are called
  "RectusFemorisLateralis1" and "RectusFemorisMedialis1" in A7 but "Rectus Femoris 1/2" in A3:
  they are matched in table order (their fibre length and PCSA are equal, only the tendon slack
  length differs) and the match is reported in the notes. A7 is per element: the part's PCSA is
  the sum over its elements (for example gluteus maximus inferior: 6 x 3.29 cm^2 = 19.7 cm^2 =
  Table 1 volume 316 ml / fibre length 16.0 cm).
* Frames: the pelvis points (A2, A3, A5, A6) are relative to the right hip centre; the pelvis
  and sacrum meshes' origin is the mid-point between the ASIS, at :data:`PELVIS_MESH_ORIGIN_M`
  in the hip-centred frame (the mid-point of the A2 ASIS; a mesh vertex v maps to
  v + PELVIS_MESH_ORIGIN_M). A1's pelvis centre of mass is given relative to the ASIS mid-point
  (the table's footnote); :class:`SegmentInertia` converts it to the hip-centred frame.
  A1 principal moments printed as "< 10e-4" are kept as None with their bound.

The reference pose (:func:`reference_pose`) and the dataset (:func:`load_tlem_dataset`)
----------------------------------------------------------------------------------------
All segment frames are taken as parallel in the neutral (reference) pose, and each child
segment's origin is placed so that the joint centre given in both frames (A6) coincides:
``origin(child) = origin(parent) + c_parent - c_child``, chain pelvis -> femur (hip) -> tibia
(knee), femur -> patella (patellofemoral), tibia -> talus (talocrural) -> foot (subtalar). The
common frame is the pelvis frame: origin at the right hip centre, x anterior, y superior, z to
the right (lateral). Evidence that the tables imply parallel frames: (1) A6 gives each hinge
axis with the same components in both segments' frames, which is what parallel frames (or a
rotation about that axis) give; (2) placed this way the bones fit together: the patella lies
2.6 mm in front of the femoral trochlea without interpenetrating it, the talus sits on the
calcaneus (0.5 mm), the tibial condyle landmarks are 9 mm below the femoral condyles, the foot
landmarks (heel, metatarsal heads) are all 0.049 m below the foot origin, a flat sole, and the
femoral head mesh's sphere centre is within 4 mm of the A6 hip centre; (3) the A3 attachment
points lie on (near) their bone meshes. The femur (hip to knee centre) is then 0.352 m long and
the tibia (knee to talocrural centre) 0.382 m.

Each Table 1 muscle part becomes one :class:`~musdisc.model.Muscle` (named in snake case,
``gluteus_maximus_inferior``): its origin area is the set of its elements' origin points, its
insertion area the set of their insertion points, and via area k the k-th via point of every
element; identical points (TLEM often gives several elements the same insertion) are merged,
since an attachment is a set of distinct points. Shapes are left automatic. musdisc muscles span
two bodies (origin and insertion); a via point on a third segment (gastrocnemius' tibial vias,
sartorius' femoral vias) is assigned to the nearer of the two in the segment tree (ties: the
insertion body) and the muscle's notes say so; in the reference pose this changes nothing.
Psoas major has no origin in TLEM 2.0: its pelvic-brim via point is used as its origin (only
the part distal to the brim is modelled), as the notes say.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import InputError, MalformedFileError, MissingFileError, UnknownNameError
from musdisc.io.paths import is_dir, is_file, read_bytes
from musdisc.model import Area, Dataset, Mesh, Muscle

__all__ = [
    "LICENCE",
    "PELVIS_MESH_ORIGIN_M",
    "PROVENANCE",
    "SEGMENTS",
    "TABLE_FILES",
    "Architecture",
    "Element",
    "Joint",
    "Landmark",
    "MusclePart",
    "PathPoint",
    "SegmentInertia",
    "ShapeLabel",
    "TlemTables",
    "WrapCylinder",
    "is_tlem_folder",
    "load_tlem_dataset",
    "muscle_name",
    "read_tlem",
    "reference_pose",
]

#: The CSV file of each table, in ``<tlem2>/tables_csv/``.
TABLE_FILES: dict[str, str] = {
    "1": "Table_1_Muscle_list.csv",
    "A1": "Table_A1_Inertial_Parameters.csv",
    "A2": "Table_A2_Bony_landmarks.csv",
    "A3": "Table_A3_Muscle_tendon_lines_of_action.csv",
    "A5": "Table_A5_Wrapping_Surfaces.csv",
    "A6": "Table_A6_Joint_Center_and_Axes.csv",
    "A7": "Table_A7_Muscle_tendon_architecture.csv",
}
#: The segments of TLEM 2.0 (the pelvis includes the sacrum; the tibia includes the fibula).
SEGMENTS = ("pelvis", "femur", "tibia", "patella", "talus", "foot")
#: Each segment's parent and the A6 joint joining them.
PARENT: dict[str, tuple[str, str]] = {
    "femur": ("pelvis", "hip"),
    "tibia": ("femur", "knee"),
    "patella": ("femur", "patella"),
    "talus": ("tibia", "talocrural"),
    "foot": ("talus", "subtalar"),
}
#: The pelvis (and sacrum) mesh origin, the mid-point between the ASIS, in the hip-centred
#: pelvis frame, metres (shared/README: offset -(0.0338, 0.0807, -0.0843) m).
PELVIS_MESH_ORIGIN_M = np.array([0.0338, 0.0807, -0.0843])
#: Dataset reference points: name -> A6 joint; each is fixed to the joint's child segment.
REFERENCE_JOINTS = {
    "hip": "hip",
    "knee": "knee",
    "patellofemoral": "patella",
    "ankle": "talocrural",
    "subtalar": "subtalar",
}
#: Bone meshes in ``bones_stl/`` (millimetres, local frames): file stem suffix -> (name, segment).
MESH_FILES = {
    "Pelvis Right and Left (origin as midpoint between RASI and LASI)": ("pelvis", "pelvis"),
    "Sacrum (origin as midpoint between RASI and LASI)": ("sacrum", "pelvis"),
    "Femur Right": ("femur", "femur"),
    "Patella Right": ("patella", "patella"),
    "Talus Right": ("talus", "talus"),
    "Foot straight Right": ("foot", "foot"),
}
MESH_PREFIX = "TLEM 2.0 - Bones - Local Reference Frame - "

PROVENANCE = "TLEM 2.0, Carbone et al. 2015, J Biomech 48:734 (TLEMsafe); research use"
LICENCE = "research use; cite Carbone et al. 2015 (TLEMsafe dataset)"

#: Points closer than this (m) are the same point when an attachment's points are merged.
MERGE_TOL_M = 1e-6


# -- dataclasses ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ShapeLabel:
    """An attachment-shape label of Table 1 as printed (``text``), and parsed: ``kind`` is one of
    "point", "line", "area", "linearea"; ``order`` the polynomial order k of Line (k) and
    LineArea (k), else None."""

    text: str
    kind: str
    order: int | None = None


@dataclass(frozen=True)
class MusclePart:
    """One row of Table 1. ``origin_label``/``insertion_label`` are None where the table gives
    "-"; ``origin_shared``/``insertion_shared`` name the parts whose label is the same merged
    cell (this part included; one name when the cell is not shared). mass_kg, volume_m3: None
    where the table gives "-". ``line``: the row's line in the CSV file."""

    name: str
    n_elements: int
    line_type: str
    origin_label: ShapeLabel | None
    insertion_label: ShapeLabel | None
    origin_shared: tuple[str, ...]
    insertion_shared: tuple[str, ...]
    mass_kg: float | None
    volume_m3: float | None
    line: int


@dataclass(frozen=True)
class PathPoint:
    """One point of an element's path. kind: "origin", "via" or "insertion"; segment: one of
    :data:`SEGMENTS` (or "spine", not modelled); position: (3,) float64, metres, in the segment's
    local frame, or None when the table gives none ("-"); line: its line in the CSV file."""

    kind: str
    segment: str
    position: np.ndarray | None
    line: int


@dataclass(frozen=True)
class Element:
    """A muscle-tendon element of Table A3 ("Adductor Longus 3": part "Adductor Longus", index 3)
    with its path: the origin, the via points in order, the insertion (None when missing)."""

    name: str
    part: str
    index: int
    points: tuple[PathPoint, ...]
    line: int

    @property
    def origin(self) -> PathPoint | None:
        return next((p for p in self.points if p.kind == "origin"), None)

    @property
    def insertion(self) -> PathPoint | None:
        return next((p for p in self.points if p.kind == "insertion"), None)

    @property
    def vias(self) -> tuple[PathPoint, ...]:
        return tuple(p for p in self.points if p.kind == "via")


@dataclass(frozen=True)
class Architecture:
    """One row of Table A7, SI: fibre and tendon slack lengths in m, pennation in rad, PCSA in
    m^2 (per element). ``element`` is the A3 element it belongs to; ``matched_by`` is "name" or
    "order" (see the module docstring)."""

    name: str
    element: str
    fibre_length_m: float
    tendon_slack_length_m: float
    pennation_rad: float
    pcsa_m2: float
    matched_by: str
    line: int


@dataclass(frozen=True)
class Joint:
    """A joint of Table A6: the centre in the parent's and in the child's frame ((3,), metres) and
    the unit axis of rotation ((3,), the same in both frames), or None for the (spherical) hip."""

    name: str
    parent: str
    child: str
    centre_in_parent: np.ndarray
    centre_in_child: np.ndarray
    axis: np.ndarray | None
    line: int


@dataclass(frozen=True)
class Landmark:
    """A bony landmark of Table A2: position (3,), metres, in its segment's local frame."""

    name: str
    segment: str
    position: np.ndarray
    line: int


@dataclass(frozen=True)
class SegmentInertia:
    """Table A1: mass (kg), centre of mass ((3,), metres, segment frame; the pelvis value is
    converted from the ASIS mid-point to the hip-centred frame), principal axes ((3, 3), rows Ix,
    Iy, Iz as printed) and principal moments (kg m^2; None where the table gives only an upper
    bound, which ``moment_bounds`` then holds)."""

    segment: str
    mass_kg: float
    centre_of_mass: np.ndarray
    principal_axes: np.ndarray
    principal_moments: tuple[float | None, float | None, float | None]
    moment_bounds: tuple[float | None, float | None, float | None]
    line: int


@dataclass(frozen=True)
class WrapCylinder:
    """A wrapping cylinder of Table A5: centre (3,) and unit axis (3,) in the segment's frame,
    radius, metres."""

    name: str
    segment: str
    centre: np.ndarray
    axis: np.ndarray
    radius_m: float
    line: int


@dataclass
class TlemTables:
    """Everything :func:`read_tlem` read. ``notes`` lists the oddities found in the tables."""

    folder: Path
    parts: tuple[MusclePart, ...]
    elements: tuple[Element, ...]
    architecture: dict[str, Architecture]
    joints: tuple[Joint, ...]
    landmarks: tuple[Landmark, ...]
    inertia: tuple[SegmentInertia, ...]
    cylinders: tuple[WrapCylinder, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)

    def part(self, name: str) -> MusclePart:
        for p in self.parts:
            if p.name == name:
                return p
        raise UnknownNameError(f"TLEM 2.0 Table 1 has no muscle part {name!r}")

    def elements_of(self, part: str) -> tuple[Element, ...]:
        return tuple(e for e in self.elements if e.part == part)

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise UnknownNameError(
            f"TLEM 2.0 Table A6 has no joint {name!r}; it has {', '.join(j.name for j in self.joints)}"
        )

    def pcsa_m2(self, part: str) -> float:
        """The part's PCSA, m^2: the sum of its elements' A7 PCSA."""
        return float(sum(self.architecture[e.name].pcsa_m2 for e in self.elements_of(part)))

    def source(self, table: str) -> str:
        """'tlem2/tables_csv/<file>' for messages and Area.source."""
        return f"{self.folder.name}/tables_csv/{TABLE_FILES[table]}"


# -- CSV helpers ---------------------------------------------------------------------------------
class _Csv:
    """The rows of one table with their line numbers; errors name the file and line."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if not is_file(path, "TLEM 2.0 table"):
            raise MissingFileError(
                f"TLEM 2.0 table {path} does not exist; give the tlem2 folder (the one holding "
                "tables_csv/), e.g. ${MUSDISC_SHARED_DATA}/tlem2"
            )
        try:
            text = read_bytes(path, "TLEM 2.0 table").decode("utf-8-sig")  # newlines as open(newline="")
            with io.StringIO(text, newline="") as fh:
                reader = csv.reader(fh)
                self.rows: list[tuple[int, list[str]]] = []
                for row in reader:
                    self.rows.append((reader.line_num, [c.strip() for c in row]))
        except (UnicodeDecodeError, csv.Error) as exc:
            raise MalformedFileError(f"{path}: cannot be read as CSV ({exc})") from None

    def error(self, line: int, msg: str) -> MalformedFileError:
        return MalformedFileError(f"{self.path}: line {line}: {msg}")

    def number(self, line: int, text: str, what: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise self.error(line, f"{what} must be a number, not {text!r}") from None
        if not math.isfinite(x):
            raise self.error(line, f"{what} is not finite ({text!r})")
        return x

    def vector(self, line: int, cells: list[str], what: str) -> np.ndarray:
        if len(cells) < 3:
            raise self.error(line, f"{what}: expected 3 coordinates, got {len(cells)}")
        return np.array([self.number(line, c, f"{what} {a}") for c, a in zip(cells, "XYZ", strict=False)])

    def header(self, need: tuple[str, ...], n_rows: int = 1) -> None:
        """Checks that the first ``n_rows`` rows hold the named columns (case-insensitive)."""
        if not self.rows:
            raise self.error(1, "the file is empty")
        text = " ".join(c.lower() for _, row in self.rows[:n_rows] for c in row)
        for word in need:
            if word.lower() not in text:
                raise self.error(
                    self.rows[0][0], f"header does not name the column {word!r}; is this the right table?"
                )

    def data(self, skip: int) -> list[tuple[int, list[str]]]:
        """The rows after the ``skip`` header rows, without blank ones (empty fields only)."""
        return [(n, row) for n, row in self.rows[skip:] if any(c for c in row)]

    def no_extra(self, line: int, row: list[str], width: int) -> None:
        extra = [c for c in row[width:] if c]
        if extra:
            raise self.error(line, f"unexpected values after column {width}: {extra!r}")


def _segment(t: _Csv, line: int, text: str) -> str:
    s = text.strip().rstrip("*").strip().lower()
    if s in SEGMENTS or s == "spine":
        return s
    raise t.error(line, f"unknown segment {text!r}; TLEM 2.0 segments are {', '.join(SEGMENTS)}")


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def muscle_name(part: str) -> str:
    """The dataset muscle name of a TLEM part: 'Gluteus Maximus Inferior' -> 'gluteus_maximus_inferior'."""
    return re.sub(r"[^a-z0-9]+", "_", part.lower()).strip("_")


_LABEL = re.compile(r"^(point|area|linearea|line)\s*(?:\(?\s*([0-9]+)\s*\)?)?$", re.I)


def _label(t: _Csv, line: int, text: str) -> ShapeLabel | None:
    if text in ("-", "–"):
        return None
    m = _LABEL.match(text.strip())
    if not m:
        raise t.error(line, f"attachment label {text!r} is none of Point, Line (k), Area, LineArea (k), '-'")
    kind = m.group(1).lower()
    order = int(m.group(2)) if m.group(2) else None
    if kind in ("line", "linearea") and order not in (1, 2, 3):
        raise t.error(line, f"attachment label {text!r}: {kind} needs an order 1, 2 or 3, e.g. 'Line (2)'")
    if kind in ("point", "area") and order is not None:
        raise t.error(line, f"attachment label {text!r}: {kind} takes no order")
    return ShapeLabel(text=text, kind=kind, order=order)


# -- tables --------------------------------------------------------------------------------------
def _table1(t: _Csv) -> tuple[MusclePart, ...]:
    t.header(("Muscle", "# elements", "Type line", "Origin", "Insertion"))
    rows = t.data(1)
    if not rows:
        raise t.error(t.rows[-1][0], "no muscle rows")
    parsed = []
    last: dict[int, tuple[str, int]] = {}
    for line, row in rows:
        if len(row) < 5:
            raise t.error(
                line,
                f"expected at least 5 columns (muscle, # elements, type, origin, insertion), got {row!r}",
            )
        t.no_extra(line, row, 7)
        name = row[0]
        if not name:
            raise t.error(line, "no muscle name")
        try:
            n = int(row[1])
        except ValueError:
            raise t.error(line, f"# elements must be an integer, not {row[1]!r}") from None
        if n < 1:
            raise t.error(line, f"# elements must be positive, not {n}")
        labels = []
        for col in (3, 4):
            text = row[col]
            if not text:  # a merged cell in the xlsx: the label above continues
                if col not in last:
                    raise t.error(
                        line, f"no {('origin', 'insertion')[col - 3]} label and none above to continue"
                    )
                text, start = last[col]
            else:
                start = len(parsed)
                last[col] = (text, start)
            labels.append((_label(t, line, text), start))
        mass = None if row[5:6] in ([], [""], ["-"]) else t.number(line, row[5], "mass (g)") * 1e-3
        vol = None if row[6:7] in ([], [""], ["-"]) else t.number(line, row[6], "volume (ml)") * 1e-6
        parsed.append((line, name, n, row[2], labels, mass, vol))
    names = [p[1] for p in parsed]
    dup = {x for x in names if names.count(x) > 1}
    if dup:
        raise t.error(parsed[0][0], f"muscle parts named twice: {sorted(dup)}")
    out = []
    for line, name, n, kind, labels, mass, vol in parsed:
        shared = []
        for col, (_lab, start) in enumerate(labels):
            group = [p[1] for j, p in enumerate(parsed) if j >= start and p[4][col][1] == start]
            shared.append(tuple(group) if group else (name,))
        out.append(
            MusclePart(
                name=name,
                n_elements=n,
                line_type=kind,
                origin_label=labels[0][0],
                insertion_label=labels[1][0],
                origin_shared=shared[0],
                insertion_shared=shared[1],
                mass_kg=mass,
                volume_m3=vol,
                line=line,
            )
        )
    return tuple(out)


def _table_a3(t: _Csv, notes: list[str]) -> tuple[Element, ...]:
    t.header(("Muscle part", "Muscle-tendon element", "Type of Point", "Segment", "X", "Y", "Z"))
    part: str | None = None
    current: list | None = None
    elements: list[list] = []
    for line, row in t.data(1):
        row = row + [""] * (7 - len(row))
        t.no_extra(line, row, 7)
        if row[0]:
            part = row[0]
        if row[1]:
            if part is None:
                raise t.error(line, f"element {row[1]!r} before any muscle part name")
            m = re.fullmatch(r"(.*?)\s*(\d+)", row[1])
            if not m or _key(m.group(1)) != _key(part):
                raise t.error(line, f"element {row[1]!r} is not '<part> <k>' of part {part!r}")
            current = [row[1], part, int(m.group(2)), [], line]
            elements.append(current)
        elif row[0]:
            raise t.error(line, f"muscle part {row[0]!r} starts without an element name in column 2")
        if current is None:
            raise t.error(line, "a point before any muscle part and element name")
        kind = row[2].lower()
        if kind not in ("origin", "via", "insertion"):
            raise t.error(line, f"type of point must be Origin, Via or Insertion, not {row[2]!r}")
        seg = _segment(t, line, row[3])
        pts: list[PathPoint] = current[3]
        if all(c == "-" for c in row[4:7]):
            if seg != "spine":
                raise t.error(line, f"no coordinates ('-') for a point on segment {row[3]!r}")
            pos = None
        else:
            pos = t.vector(line, row[4:7], f"{current[0]} {row[2]}")
            if seg == "spine":
                raise t.error(line, "a point on the spine, which TLEM 2.0 does not model, has coordinates")
        if kind == "origin" and pts:
            raise t.error(line, f"element {current[0]!r}: the origin must be its first point")
        if pts and pts[-1].kind == "insertion":
            raise t.error(line, f"element {current[0]!r}: a point after its insertion")
        if not pts and kind != "origin":
            raise t.error(line, f"element {current[0]!r} does not start with its origin")
        pts.append(PathPoint(kind=kind, segment=seg, position=pos, line=line))
    out = []
    for name, p, k, pts, line in elements:
        e = Element(name=name, part=p, index=k, points=tuple(pts), line=line)
        if e.insertion is None:
            notes.append(
                f"{t.path.name}: element {name!r} (line {line}) has no insertion row (the xlsx has none "
                "either); its part's insertion area is made of the other elements' insertions"
            )
        out.append(e)
    spine = [e for e in out if e.origin is not None and e.origin.position is None]
    if spine:
        notes.append(
            f"{t.path.name}: {', '.join(e.name for e in spine)} (lines {spine[0].line}-{spine[-1].line}) "
            "have their origin on segment Spine* without coordinates ('-'): the spine is not in TLEM 2.0"
        )
    names = [e.name for e in out]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise t.error(out[0].line, f"elements named twice: {dup}")
    return tuple(out)


def _table_a7(t: _Csv, elements: tuple[Element, ...], notes: list[str]) -> dict[str, Architecture]:
    t.header(("Muscle part", "fiber length", "Tendon slack", "pennation", "PCSA"))
    rows = []
    for line, row in t.data(1):
        if len(row) < 5:
            raise t.error(line, f"expected 5 columns, got {row!r}")
        t.no_extra(line, row, 5)
        fl, ts, pa, pcsa = (
            t.number(line, row[c], h)
            for c, h in zip(
                range(1, 5),
                ("fibre length (cm)", "tendon slack length (cm)", "pennation (rad)", "PCSA (cm2)"),
                strict=True,
            )
        )
        if fl <= 0 or pcsa <= 0 or ts < 0:
            raise t.error(line, "fibre length and PCSA must be positive, tendon slack length non-negative")
        rows.append((line, row[0], fl * 1e-2, ts * 1e-2, pa, pcsa * 1e-4))
    by_key = {}
    for r in rows:
        if _key(r[1]) in by_key:
            raise t.error(r[0], f"element {r[1]!r} is listed twice")
        by_key[_key(r[1])] = r
    out: dict[str, Architecture] = {}
    used: set[str] = set()
    unmatched: dict[str, list[Element]] = {}
    for e in elements:
        r = by_key.get(_key(e.name))
        if r is None:
            unmatched.setdefault(e.part, []).append(e)
            continue
        used.add(_key(e.name))
        out[e.name] = Architecture(r[1], e.name, r[2], r[3], r[4], r[5], "name", r[0])
    for part, els in unmatched.items():
        cands = [r for r in rows if _key(r[1]) not in used and _key(r[1]).startswith(_key(part))]
        if len(cands) != len(els):
            raise t.error(
                rows[-1][0] if not cands else cands[0][0],
                f"no architecture row for element(s) {', '.join(e.name for e in els)} of Table A3 "
                f"(found {len(cands)} rows starting with {_key(part)!r} for {len(els)} elements)",
            )
        for e, r in zip(els, cands, strict=True):
            used.add(_key(r[1]))
            out[e.name] = Architecture(r[1], e.name, r[2], r[3], r[4], r[5], "order", r[0])
        notes.append(
            f"{t.path.name}: the elements of {part!r} are named differently from Table A3 "
            f"({', '.join(r[1] for r in cands)} for {', '.join(e.name for e in els)}); matched in table order"
        )
    left = [r for r in rows if _key(r[1]) not in used]
    if left:
        raise t.error(left[0][0], f"architecture row {left[0][1]!r} matches no element of Table A3")
    return out


def _table_a6(t: _Csv, notes: list[str]) -> tuple[Joint, ...]:
    t.header(("Joint", "Segment", "Center of Rotation", "Axis of Rotation"), n_rows=1)
    blocks: list[list[tuple[int, list[str]]]] = []
    current: list | None = None
    for line, row in t.rows[2:]:
        if not any(row):
            current = None
            continue
        if current is None:
            current = []
            blocks.append(current)
        current.append((line, row))
    out = []
    for block in blocks:
        if len(block) != 2:
            raise t.error(block[0][0], f"a joint takes two rows (parent, child segment), got {len(block)}")
        (l1, r1), (l2, r2) = block
        for line, row in block:
            row += [""] * (8 - len(row))
            t.no_extra(line, row, 8)
        name = r1[0].lower()
        if r2[0] and r2[0].lower() != name:
            raise t.error(l2, f"joint {r2[0]!r} continues joint {r1[0]!r}")
        parent, child = _segment(t, l1, r1[1]), _segment(t, l2, r2[1])
        c1 = t.vector(l1, r1[2:5], f"{r1[0]} centre in {r1[1]}")
        c2 = t.vector(l2, r2[2:5], f"{r1[0]} centre in {r2[1]}")
        axes = []
        for line, row in block:
            if all(c == "-" for c in row[5:8]):
                axes.append(None)
            else:
                axes.append(t.vector(line, row[5:8], f"{r1[0]} axis"))
        if (axes[0] is None) != (axes[1] is None):
            raise t.error(l2, f"joint {r1[0]!r}: an axis in one segment only")
        axis = None
        if axes[0] is not None:
            if not np.allclose(axes[0], axes[1], atol=1e-9):
                notes.append(f"{t.path.name}: joint {r1[0]!r} has different axes in its two segments")
            norm = float(np.linalg.norm(axes[0]))
            if not 0.99 < norm < 1.01:
                raise t.error(l1, f"joint {r1[0]!r}: the axis is not a unit vector (|a| = {norm:.4g})")
            axis = axes[0] / norm
        out.append(Joint(name, parent, child, c1, c2, axis, l1))
    for child, (parent, jname) in PARENT.items():
        j = next((x for x in out if x.name == jname), None)
        if j is None or (j.parent, j.child) != (parent, child):
            raise t.error(
                t.rows[-1][0],
                f"expected joint {jname!r} between {parent} (first row) and {child} (second row)",
            )
    return tuple(out)


def _table_a2(t: _Csv) -> tuple[Landmark, ...]:
    t.header(("Bony Landmark", "Position"))
    seg: str | None = None
    out = []
    for line, row in t.data(2):
        if row[0].startswith("*"):
            continue  # footnote
        values = [c for c in row[1:] if c]
        if not values:  # a segment heading: PELVIS, FEMUR, ...
            seg = _segment(t, line, row[0])
            continue
        if seg is None:
            raise t.error(line, f"landmark {row[0]!r} before any segment heading (PELVIS, FEMUR, ...)")
        t.no_extra(line, row, 4)
        out.append(Landmark(row[0], seg, t.vector(line, row[1:4], row[0]), line))
    if not out:
        raise t.error(t.rows[-1][0], "no landmarks")
    return tuple(out)


def _table_a1(t: _Csv) -> tuple[SegmentInertia, ...]:
    t.header(("Segment", "Mass", "Center of mass", "Principal axes", "Principal moments"))
    blocks: list[list] = []
    for line, row in t.data(2):
        if row[0].startswith("*"):
            continue  # footnotes
        row = row + [""] * (11 - len(row))
        t.no_extra(line, row, 11)
        if row[0]:
            blocks.append([(line, row)])
        elif not blocks:
            raise t.error(line, "inertia row before any segment")
        else:
            blocks[-1].append((line, row))
    out = []
    for block in blocks:
        line, first = block[0]
        if len(block) != 3:
            raise t.error(line, f"segment {first[0]!r}: expected 3 rows (Ix, Iy, Iz), got {len(block)}")
        seg = _segment(t, line, first[0])
        mass = t.number(line, first[1], "mass (kg)")
        com = t.vector(line, first[2:5], "centre of mass")
        if seg == "pelvis":  # footnote: relative to the mid-point between RASI and LASI
            com = com + PELVIS_MESH_ORIGIN_M
        axes, moments, bounds = [], [], []
        for (ln, row), (ax, px) in zip(block, (("Ix", "Px"), ("Iy", "Py"), ("Iz", "Pz")), strict=True):
            if row[5] != ax or row[9] != px:
                raise t.error(
                    ln, f"expected {ax} in column 6 and {px} in column 10, got {row[5]!r}, {row[9]!r}"
                )
            axes.append(t.vector(ln, row[6:9], f"principal axis {ax}"))
            text = row[10].replace(" ", "")
            if text.startswith("<"):
                moments.append(None)
                bounds.append(t.number(ln, text[1:], f"bound of {px}"))
            else:
                moments.append(t.number(ln, text, px))
                bounds.append(None)
        out.append(
            SegmentInertia(seg, mass, com, np.array(axes), tuple(moments), tuple(bounds), line)  # type: ignore[arg-type]
        )
    return tuple(out)


def _table_a5(t: _Csv) -> tuple[WrapCylinder, ...]:
    t.header(("Cylinder", "Segment", "Center", "Axis", "Radius"))
    out = []
    for line, row in t.data(2):
        row = row + [""] * (9 - len(row))
        t.no_extra(line, row, 9)
        seg = _segment(t, line, row[1])
        c = t.vector(line, row[2:5], f"{row[0]} centre")
        a = t.vector(line, row[5:8], f"{row[0]} axis")
        r = t.number(line, row[8], f"{row[0]} radius")
        n = float(np.linalg.norm(a))
        if not 0.99 < n < 1.01 or r <= 0:
            raise t.error(
                line, f"cylinder {row[0]!r}: the axis must be a unit vector and the radius positive"
            )
        out.append(WrapCylinder(row[0], seg, c, a / n, r, line))
    return tuple(out)


def _tables_dir(folder: str | Path) -> tuple[Path, Path]:
    folder = Path(folder).expanduser()
    if folder.name == "tables_csv":
        folder = folder.parent
    tables = folder / "tables_csv"
    if not is_dir(tables, "TLEM 2.0 folder"):
        raise MissingFileError(
            f"{folder} is not a TLEM 2.0 folder: {tables} does not exist (give the tlem2 folder, "
            "e.g. ${MUSDISC_SHARED_DATA}/tlem2)"
        )
    return folder, tables


def is_tlem_folder(path: str | Path) -> bool:
    """True if ``path`` is a folder holding ``tables_csv/`` with the TLEM 2.0 Table A3."""
    p = Path(path)
    if p.name == "tables_csv":
        p = p.parent
    return is_file(p / "tables_csv" / TABLE_FILES["A3"], "TLEM 2.0 folder")


def read_tlem(folder: str | Path) -> TlemTables:
    """Parse the TLEM 2.0 tables in ``<folder>/tables_csv/`` (see the module docstring).

    Checks: 55 parts in Table 1 whose element counts equal the A3 elements of each part, every A3
    element belongs to a Table 1 part, and every element has its A7 row.
    """
    folder, tables = _tables_dir(folder)
    notes: list[str] = []
    t1 = _Csv(tables / TABLE_FILES["1"])
    parts = _table1(t1)
    t3 = _Csv(tables / TABLE_FILES["A3"])
    elements = _table_a3(t3, notes)
    names = {p.name for p in parts}
    for e in elements:
        if e.part not in names:
            raise t3.error(e.line, f"muscle part {e.part!r} is not in {t1.path.name}")
    for p in parts:
        n = sum(1 for e in elements if e.part == p.name)
        if n != p.n_elements:
            raise t1.error(p.line, f"{p.name!r} has {p.n_elements} elements here but {n} in {t3.path.name}")
        idx = [e.index for e in elements if e.part == p.name]
        if idx != list(range(1, n + 1)):
            raise t3.error(
                next(e.line for e in elements if e.part == p.name),
                f"the elements of {p.name!r} are numbered {idx}, not 1..{n}",
            )
        vias = {tuple(q.segment for q in e.vias) for e in elements if e.part == p.name}
        if len(vias) > 1:
            raise t3.error(
                next(e.line for e in elements if e.part == p.name),
                f"the elements of {p.name!r} have different via points ({sorted(vias)}); "
                "via areas need the same via sequence in every element",
            )
    architecture = _table_a7(_Csv(tables / TABLE_FILES["A7"]), elements, notes)
    joints = _table_a6(_Csv(tables / TABLE_FILES["A6"]), notes)
    t2 = _Csv(tables / TABLE_FILES["A2"])
    landmarks = _table_a2(t2)
    asis = {lm.name: lm for lm in landmarks}
    ra, la = asis.get("Right Anterior Superior Iliac Spine"), asis.get("Left Anterior Superior Iliac Spine")
    if ra is not None and la is not None:
        mid = 0.5 * (ra.position + la.position)
        if not np.allclose(mid, PELVIS_MESH_ORIGIN_M, atol=2e-4):
            notes.append(
                f"{t2.path.name}: the ASIS mid-point {np.round(mid, 4).tolist()} m differs from the "
                f"pelvis mesh offset {PELVIS_MESH_ORIGIN_M.tolist()} m"
            )
    inertia = _table_a1(_Csv(tables / TABLE_FILES["A1"]))
    cylinders = _table_a5(_Csv(tables / TABLE_FILES["A5"]))
    for p in parts:
        for side, lab in (("origin", p.origin_label), ("insertion", p.insertion_label)):
            if lab is not None and not re.fullmatch(r"Point|Area|(Line|LineArea) \([123]\)", lab.text):
                notes.append(f"{t1.path.name}: line {p.line}: {p.name} {side} label written {lab.text!r}")
        if p.origin_label is None:
            notes.append(f"{t1.path.name}: line {p.line}: {p.name} has no origin label ('-')")
    return TlemTables(
        folder=folder,
        parts=parts,
        elements=elements,
        architecture=architecture,
        joints=joints,
        landmarks=landmarks,
        inertia=inertia,
        cylinders=cylinders,
        notes=tuple(notes),
    )


# -- reference pose and dataset ------------------------------------------------------------------
def reference_pose(tables: TlemTables) -> dict[str, np.ndarray]:
    """Each segment's origin (3,), metres, in the common frame (the pelvis frame: origin at the
    right hip centre), all segment frames parallel: origin(child) = origin(parent) + c_parent -
    c_child for the A6 joint between them (the module docstring gives the evidence)."""
    origins = {"pelvis": np.zeros(3)}
    for child, (parent, jname) in PARENT.items():  # parents come first in PARENT
        j = tables.joint(jname)
        origins[child] = origins[parent] + j.centre_in_parent - j.centre_in_child
    return origins


def _tree_distance(a: str, b: str) -> int:
    def chain(s: str) -> list[str]:
        out = [s]
        while out[-1] in PARENT:
            out.append(PARENT[out[-1]][0])
        return out

    ca, cb = chain(a), chain(b)
    common = next(s for s in ca if s in cb)
    return ca.index(common) + cb.index(common)


def _merge(points: list[np.ndarray]) -> np.ndarray:
    """The distinct points (closer than MERGE_TOL_M merged), in first-seen order."""
    out: list[np.ndarray] = []
    for p in points:
        if not any(np.linalg.norm(p - q) <= MERGE_TOL_M for q in out):
            out.append(p)
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def _ranges(idx: list[int]) -> str:
    """[1, 2, 3, 5] -> '1-3, 5'."""
    out: list[str] = []
    start: int | None = None
    prev: int | None = None
    for i in [*idx, None]:
        # prev is the last index of the open run (set whenever start is)
        if start is not None and prev is not None and (i is None or i != prev + 1):
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = None
        if i is not None and start is None:
            start = i
        prev = i
    return ", ".join(out)


def _area(
    tables: TlemTables,
    part: str,
    name: str,
    items: list[tuple[Element, PathPoint]],
    origins: dict[str, np.ndarray],
    body: str,
    what: str,
) -> Area:
    segs = {pp.segment for _, pp in items}
    if len(segs) != 1:
        raise InputError(
            f"{tables.source('A3')}: {part}: the {what} points lie on several segments {sorted(segs)}"
        )
    seg = segs.pop()
    pts = [origins[seg] + pp.position for _, pp in items if pp.position is not None]
    merged = _merge(pts)
    idx = [e.index for e, _ in items]
    label = "element" if len(idx) == 1 else "elements"
    src = f"{tables.source('A3')}: {part}, {label} {_ranges(idx)} ({what}"
    if len(merged) < len(pts):
        src += f"; {len(pts)} points, {len(merged)} distinct"
    src += ")"
    return Area(name=name, points=merged, body=body, source=src)


def _muscle(tables: TlemTables, part: MusclePart, origins: dict[str, np.ndarray]) -> Muscle:
    els = tables.elements_of(part.name)
    notes: list[str] = [f"TLEM 2.0 part {part.name!r}, {len(els)} elements, line type {part.line_type}"]
    ori = [(e, e.origin) for e in els if e.origin is not None and e.origin.position is not None]
    ins = [(e, e.insertion) for e in els if e.insertion is not None]
    n_via = len(els[0].vias)
    via_items = [[(e, e.vias[k]) for e in els] for k in range(n_via)]
    if not ori:
        # psoas major: origin on the spine, not given; start at the first via point instead
        if not via_items:
            raise InputError(f"{tables.source('A3')}: {part.name}: no origin coordinates and no via point")
        ori = via_items.pop(0)
        notes.append(
            "the origin on the lumbar spine is not given in TLEM 2.0 (Spine*, '-'); the first via "
            f"point ({ori[0][1].segment}) is used as the origin, so only the part distal to it is modelled"
        )
    if len(ins) < len(els):
        missing = ", ".join(e.name for e in els if e.insertion is None)
        notes.append(f"{missing} has no insertion in Table A3; the insertion area is the other elements'")
    o_seg = ori[0][1].segment
    i_seg = ins[0][1].segment
    o_what = "origin" if ori[0][1].kind == "origin" else "origin: their via 1 points, spine origin missing"
    origin = _area(tables, part.name, "origin", ori, origins, o_seg, o_what)  # type: ignore[arg-type]
    insertion = _area(tables, part.name, "insertion", ins, origins, i_seg, "insertion")  # type: ignore[arg-type]
    vias = []
    moved: dict[tuple[str, str], list[int]] = {}
    for k, items in enumerate(via_items):
        seg = items[0][1].segment
        body = seg
        if seg not in (o_seg, i_seg):
            body = o_seg if _tree_distance(seg, o_seg) < _tree_distance(seg, i_seg) else i_seg
            moved.setdefault((seg, body), []).append(k + 1)
        vias.append(_area(tables, part.name, f"via_{k + 1}", items, origins, body, f"via {k + 1}, {seg}"))
    for (seg, body), ks in moved.items():
        which = f"via {ks[0]} lies" if len(ks) == 1 else f"vias {_ranges(ks)} lie"
        notes.append(
            f"{which} on the {seg}, neither the origin ({o_seg}) nor the insertion ({i_seg}) body: "
            f"assigned to the {body} (musdisc muscles span two bodies)"
        )
    arch = [tables.architecture[e.name] for e in els]
    pcsa = float(sum(a.pcsa_m2 for a in arch))
    notes.append(f"PCSA {pcsa * 1e4:.3g} cm^2: the sum of the elements' Table A7 PCSA")
    return Muscle(
        name=muscle_name(part.name),
        origins=(origin,),
        insertions=(insertion,),
        vias=tuple(vias),
        pcsa_m2=pcsa,
        volume_m3=part.volume_m3,
        fibre_length_m=float(np.mean([a.fibre_length_m for a in arch])),
        notes="; ".join(notes),
    )


def _meshes(folder: Path, origins: dict[str, np.ndarray]) -> tuple[tuple[Mesh, ...], list[str]]:
    from musdisc.io.mesh.reader import read_mesh, transform_mesh

    stl = folder / "bones_stl"
    out, missing = [], []
    for suffix, (name, seg) in MESH_FILES.items():
        path = stl / f"{MESH_PREFIX}{suffix}.stl"
        if not is_file(path, "TLEM 2.0 mesh"):
            missing.append(name)
            continue
        mesh = read_mesh(path, "mm", name=name, body=seg)
        m = np.eye(4)
        m[:3, 3] = origins[seg] + (PELVIS_MESH_ORIGIN_M if seg == "pelvis" else 0.0)
        out.append(transform_mesh(mesh, m))
    return tuple(out), missing


def load_tlem_dataset(folder: str | Path, *, meshes: bool = True) -> Dataset:
    """The TLEM 2.0 dataset: one Muscle per Table 1 part (55), all points in the common frame of
    :func:`reference_pose` (metres), landmarks (A2), joint centres as reference points ("hip",
    "knee", "patellofemoral", "ankle", "subtalar", each fixed to the joint's child segment) and,
    unless ``meshes`` is False, the bone meshes of ``bones_stl/`` (mm) placed in that frame.
    See the module docstring for the choices made.
    """
    tables = read_tlem(folder)
    origins = reference_pose(tables)
    muscles = tuple(_muscle(tables, p, origins) for p in tables.parts)
    landmarks = {lm.name: origins[lm.segment] + lm.position for lm in tables.landmarks}
    refs = {}
    for rname, jname in REFERENCE_JOINTS.items():
        j = tables.joint(jname)
        refs[rname] = (j.child, origins[j.parent] + j.centre_in_parent)
    mesh_list: tuple[Mesh, ...] = ()
    missing = ["tibia"]
    if meshes:
        mesh_list, lost = _meshes(tables.folder, origins)
        missing += lost
    provenance = (
        f"{PROVENANCE}. Tables {tables.folder.name}/tables_csv (Table 1, A1-A3, A5-A7); reference pose: all "
        "segment frames parallel, segments joined at the Table A6 joint centres, common frame = pelvis "
        "frame (origin at the right hip centre, x anterior, y superior, z right)"
    )
    if meshes:
        provenance += f"; bone meshes from bones_stl/ (mm); no mesh for: {', '.join(missing)} (not available)"
    if tables.notes:
        provenance += "; table notes: " + " | ".join(tables.notes)
    return Dataset(
        name="TLEM 2.0 right lower limb",
        muscles=muscles,
        meshes=mesh_list,
        landmarks=landmarks,
        reference_points=refs,
        provenance=provenance,
        licence=LICENCE,
        source=str(tables.folder),
    )
