"""musdisc's automatic attachment shapes against an expert classification (TLEM 2.0 Table 1).

:func:`agreement_table` classifies the origin and insertion area of every muscle of a dataset
with :func:`musdisc.discretise.fit.classify` (the same call :func:`musdisc.discretise.lines.build`
makes for an area whose shape is not forced, with the muscle's threshold overrides) on the area's
combined points (all sub-areas of the side together), and compares it with a label per muscle and side.
:func:`agreement_summary` condenses the rows: agreement percentages and confusion matrices.

Labels (TLEM 2.0 Table 1) and what they are compared with:

==================  ===================  =================================================
TLEM label          expected             agrees (exact) when musdisc says
==================  ===================  =================================================
``Point``           ``point``            point
``Line (k)``        ``line<k>``          line<k> (category agreement: any line)
``Area``            ``plane``            plane
``LineArea (k)``    ``plane-or-line<k>`` plane or line<k> (category: plane or any line);
                                         TLEM's "line-like area": a narrow area along a
                                         curve of order k, so either reading is accepted
``-`` / none        (not compared)       -
==================  ===================  =================================================

The *category* agreement compares point / line / plane only (line order ignored).

TLEM attachments are coarse (1 to 6 points per part), so each row also says whether the side
has enough distinct points for its label (``enough_points``; ``needed_points``: 1 for a point,
k + 1 for Line (k), 3 for an area, min(k + 1, 3) for LineArea (k)): a 2-point area cannot be
classified as a plane, whatever its true shape. Where Table 1 gives one label to the joint
attachment of several parts (a merged cell, e.g. the three gluteus minimus insertions), the row
also classifies the union of the group's points (``group_shape``, ``group_agree``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import numpy as np

from musdisc.discretise.fit import classify
from musdisc.model import SHAPES, Dataset, Muscle

__all__ = [
    "CATEGORIES",
    "EXPECTED",
    "agreement_summary",
    "agreement_table",
    "expected_shape",
    "format_agreement",
]

#: The expected-shape classes of the confusion matrix's rows.
EXPECTED = (
    "point",
    "line1",
    "line2",
    "line3",
    "plane",
    "plane-or-line1",
    "plane-or-line2",
    "plane-or-line3",
)
CATEGORIES = ("point", "line", "plane")
MERGE_TOL_M = 1e-6


def expected_shape(label) -> str | None:
    """The musdisc shape class of a label: a :class:`musdisc.io.tlem.ShapeLabel` or its text
    ("Point", "Line (2)", "Area", "LineArea (3)"); None for no label ("-" or None)."""
    if label is None:
        return None
    if isinstance(label, str):
        text = label.strip()
        if text in ("", "-"):
            return None
        m = re.fullmatch(r"(point|area|linearea|line)\s*\(?\s*([123])?\s*\)?", text, re.I)
        if not m:
            raise ValueError(f"unknown attachment label {label!r}")
        kind, order = m.group(1).lower(), int(m.group(2)) if m.group(2) else None
    else:
        kind, order = label.kind, label.order
    if kind == "point":
        return "point"
    if kind == "area":
        return "plane"
    if kind == "line" and order in (1, 2, 3):
        return f"line{order}"
    if kind == "linearea" and order in (1, 2, 3):
        return f"plane-or-line{order}"
    raise ValueError(f"unknown attachment label {label!r}")


def _category(shape: str) -> str:
    return "line" if shape.startswith("line") else shape


def _agrees(expected: str, shape: str) -> tuple[bool, bool]:
    """(exact, category) agreement of a musdisc shape with an expected class."""
    if expected.startswith("plane-or-"):
        line = expected[len("plane-or-") :]
        return shape in ("plane", line), _category(shape) in ("plane", "line")
    return shape == expected, _category(shape) == _category(expected)


def _needed(expected: str) -> int:
    if expected == "point":
        return 1
    if expected == "plane":
        return 3
    k = int(expected[-1])
    return min(k + 1, 3) if expected.startswith("plane-or-") else k + 1


def _distinct(points: np.ndarray) -> np.ndarray:
    out: list[np.ndarray] = []
    for p in np.asarray(points, dtype=np.float64).reshape(-1, 3):
        if not any(np.linalg.norm(p - q) <= MERGE_TOL_M for q in out):
            out.append(p)
    return np.array(out).reshape(-1, 3)


def _side_points(muscle: Muscle, side: str) -> np.ndarray:
    areas = muscle.origins if side == "origin" else muscle.insertions
    return _distinct(np.concatenate([a.points for a in areas]))


def _labels_from(labels) -> dict[str, dict]:
    """muscle name -> {"part", "origin", "insertion", "origin_shared", "insertion_shared",
    "n_elements"} from a TlemTables or a plain mapping."""
    from musdisc.io.tlem import TlemTables, muscle_name

    out: dict[str, dict] = {}
    if isinstance(labels, TlemTables):
        for p in labels.parts:
            out[muscle_name(p.name)] = {
                "part": p.name,
                "origin": p.origin_label,
                "insertion": p.insertion_label,
                "origin_shared": tuple(muscle_name(x) for x in p.origin_shared),
                "insertion_shared": tuple(muscle_name(x) for x in p.insertion_shared),
                "n_elements": p.n_elements,
            }
        return out
    if not isinstance(labels, Mapping):
        raise TypeError("labels must be a TlemTables or a mapping muscle -> {origin, insertion} labels")
    for name, v in labels.items():
        if isinstance(v, Mapping):
            o, i = v.get("origin"), v.get("insertion")
        else:
            o, i = v
        out[name] = {
            "part": name,
            "origin": o,
            "insertion": i,
            "origin_shared": (name,),
            "insertion_shared": (name,),
            "n_elements": None,
        }
    return out


def _label_text(label) -> str | None:
    if label is None:
        return None
    return label if isinstance(label, str) else label.text


def agreement_table(dataset: Dataset, labels) -> list[dict]:
    """One row per muscle and side (origin, insertion) of the dataset muscles that have labels.

    labels : a :class:`musdisc.io.tlem.TlemTables` (Table 1, muscles named by
        :func:`musdisc.io.tlem.muscle_name`), or a mapping muscle name -> {"origin": label,
        "insertion": label} (or an (origin, insertion) pair); labels as in the module docstring.
    Each row: muscle, part, side, n_elements, n_points (distinct), label (as printed),
    expected (class or None), shape (musdisc's), extents_mm (principal ranges), aspect, agree
    and agree_category (None when there is no label), needed_points, enough_points (None when no
    label), shared_with (muscles sharing the label), group_shape / group_agree (None unless
    shared), note.
    """
    by_muscle = _labels_from(labels)
    muscles = {m.name: m for m in dataset.muscles}
    rows = []
    for name, lab in by_muscle.items():
        m = muscles.get(name)
        if m is None:
            continue
        for side in ("origin", "insertion"):
            pts = _side_points(m, side)
            c = classify(pts, ordered=False, **(m.classify or {}))
            shape = c["shape"]
            label = lab[side]
            expected = expected_shape(label)
            shared = tuple(x for x in lab[f"{side}_shared"] if x in muscles)
            row = {
                "muscle": name,
                "part": lab["part"],
                "side": side,
                "n_elements": lab["n_elements"],
                "n_points": int(len(pts)),
                "label": _label_text(label),
                "expected": expected,
                "shape": shape,
                "extents_mm": [round(1e3 * e, 2) for e in c["extents"]],
                "aspect": float(c["aspect"]),
                "agree": None,
                "agree_category": None,
                "needed_points": None,
                "enough_points": None,
                "shared_with": shared if len(shared) > 1 else (),
                "group_shape": None,
                "group_agree": None,
                "note": "",
            }
            notes = []
            if name == "psoas_major" and side == "origin":
                notes.append("TLEM gives no origin (spine); the pelvic-brim via point stands in")
            if expected is not None:
                row["agree"], row["agree_category"] = _agrees(expected, shape)
                row["needed_points"] = _needed(expected)
                row["enough_points"] = len(pts) >= row["needed_points"]
                if not row["enough_points"]:
                    notes.append(
                        f"{len(pts)} distinct point{'s' if len(pts) != 1 else ''}, fewer than the "
                        f"{row['needed_points']} a {row['label']} needs"
                    )
                if shape == "point" and len(pts) > 1 and expected != "point":
                    notes.append(f"longest extent {row['extents_mm'][0]:.1f} mm is below the point threshold")
                if len(shared) > 1:
                    gp = _distinct(np.concatenate([_side_points(muscles[x], side) for x in shared]))
                    gs = classify(gp)["shape"]
                    row["group_shape"] = gs
                    row["group_agree"] = _agrees(expected, gs)[0]
                    notes.append(f"label shared with {', '.join(x for x in shared if x != name)}")
            else:
                notes.append("no label")
            row["note"] = "; ".join(notes)
            rows.append(row)
    return rows


def agreement_summary(rows: list[dict]) -> dict:
    """Agreement of the labelled rows of :func:`agreement_table`.

    Returns compared (rows with a label), unlabelled, agree / agree_pct (exact),
    agree_category / agree_category_pct, the same over the rows with enough points
    (enough_points, agree_enough_pct), too_few_points (their count and the rows' muscle/side),
    groups (shared labels: number, agree, agree_pct, counted once per group),
    confusion[expected][shape] (counts; rows EXPECTED, columns SHAPES) and
    confusion_category[category][category] (point/line/plane; plane-or-line counts as plane
    when musdisc says plane and as line otherwise).
    """
    lab = [r for r in rows if r["expected"] is not None]
    n = len(lab)

    def pct(k: int, d: int) -> float | None:
        return round(100.0 * k / d, 1) if d else None

    agree = sum(1 for r in lab if r["agree"])
    agree_c = sum(1 for r in lab if r["agree_category"])
    enough = [r for r in lab if r["enough_points"]]
    few = [r for r in lab if not r["enough_points"]]
    confusion = {e: {s: 0 for s in SHAPES} for e in EXPECTED}
    confusion_c = {e: {s: 0 for s in CATEGORIES} for e in CATEGORIES}
    for r in lab:
        confusion[r["expected"]][r["shape"]] += 1
        e = r["expected"]
        if e.startswith("plane-or-"):
            e = "plane" if r["shape"] == "plane" else "line"
        confusion_c[_category(e)][_category(r["shape"])] += 1
    groups = {}
    for r in lab:
        if r["shared_with"]:
            groups[(r["side"], r["shared_with"])] = r["group_agree"]
    return {
        "compared": n,
        "unlabelled": len(rows) - n,
        "agree": agree,
        "agree_pct": pct(agree, n),
        "agree_category": agree_c,
        "agree_category_pct": pct(agree_c, n),
        "enough_points": len(enough),
        "agree_enough": sum(1 for r in enough if r["agree"]),
        "agree_enough_pct": pct(sum(1 for r in enough if r["agree"]), len(enough)),
        "too_few_points": len(few),
        "too_few_points_rows": [f"{r['muscle']} {r['side']}" for r in few],
        "groups": len(groups),
        "groups_agree": sum(1 for v in groups.values() if v),
        "groups_agree_pct": pct(sum(1 for v in groups.values() if v), len(groups)),
        "confusion": confusion,
        "confusion_category": confusion_c,
    }


def format_agreement(rows: list[dict], summary: dict | None = None) -> str:
    """A plain-text table of the rows and the summary (for the command line or a report)."""
    s = summary or agreement_summary(rows)
    out = [f"{'muscle':30} {'side':9} {'pts':>3} {'TLEM label':14} {'musdisc':7} agree  note"]
    for r in rows:
        a = "-" if r["agree"] is None else ("yes" if r["agree"] else "no")
        out.append(
            f"{r['muscle'][:30]:30} {r['side']:9} {r['n_points']:3d} {str(r['label'])[:14]:14} "
            f"{r['shape']:7} {a:5}  {r['note']}"
        )
    out.append("")
    out.append(
        f"compared {s['compared']} sides ({s['unlabelled']} without a label): exact agreement "
        f"{s['agree']} ({s['agree_pct']}%), point/line/plane agreement {s['agree_category']} "
        f"({s['agree_category_pct']}%); {s['too_few_points']} sides have fewer points than their "
        f"label needs; over the {s['enough_points']} others: {s['agree_enough_pct']}%"
    )
    out.append("confusion (rows: TLEM label as musdisc class; columns: musdisc shape)")
    out.append(f"{'':16}" + "".join(f"{c:>7}" for c in SHAPES))
    for e, row in s["confusion"].items():
        if any(row.values()):
            out.append(f"{e:16}" + "".join(f"{row[c]:7d}" for c in SHAPES))
    return "\n".join(out)
