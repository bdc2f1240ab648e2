"""TLEM 2.0's own discretisation (its 166 muscle-tendon elements of Table A3) as lines of action
of the landmark-built leg (:func:`musdisc.multibody.limb.tlem2_model`, whose body frames are the TLEM
segment frames), and the per-part facts the study needs when it re-discretises a part.

Element k of a part is one line through its Table A3 points in order, each fixed to its own
segment, wrapping over its part's Table A5 cylinder where Table 1 says "WS" (:data:`WRAPS`),
with the element's Table A7 PCSA x tension as maximum isometric force and its fibre length,
tendon slack length and pennation. Two elements lack points: the five psoas major elements
start on the lumbar spine, which TLEM 2.0 does not give (their line starts at the pelvic-brim via
point, as :func:`musdisc.io.tlem.load_tlem_dataset` does), and tibialis posterior medialis 3 has
no insertion row (it ends at the mean of its part's other insertions). Both choices are listed in
the notes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from musdisc.io.tlem import TlemTables, muscle_name, reference_pose

__all__ = ["PartFacts", "WRAPS", "element_lines", "part_facts", "part_wraps"]

#: The Table A5 cylinder each wrapping part (Table 1 line type "WS") goes over, by the start of its
#: muscle name (the cylinders' own names say which muscles they are for).
WRAPS = {
    "gluteus_maximus": "Gluteus_Maximus",
    "iliacus": "Iliopsoas",
    "psoas": "Iliopsoas",
    "rectus_femoris": "Quadriceps_Femoris",
    "vastus": "Quadriceps_Femoris",
    "gastrocnemius": "Gastrocnemius",
    "plantaris": "Gastrocnemius",
}


def part_wraps(part) -> tuple[str, ...]:
    """The wrap-object names (see :data:`WRAPS`) of a Table 1 part: one cylinder for a part whose
    line type is "WS", none otherwise (an InputError names a WS part no cylinder is for)."""
    from musdisc.errors import InputError

    if "WS" not in str(part.line_type):
        return ()
    name = muscle_name(part.name)
    for prefix, cyl in WRAPS.items():
        if name.startswith(prefix):
            return (cyl,)
    raise InputError(f"TLEM part {part.name!r} wraps (line type WS) but no Table A5 cylinder is named for it")


@dataclass(frozen=True)
class PartFacts:
    """For one part: the segment of each via area of the dataset muscle (its k-th via is on
    ``via_segments[k]``, which may differ from the body the two-body dataset assigns it to),
    mean fibre and tendon slack lengths (m) and pennation (rad) of its elements, and the mean
    element length in the reference pose (m); the cylinders its lines wrap over."""

    name: str
    via_segments: tuple[str, ...]
    fibre_length_m: float
    tendon_slack_length_m: float
    pennation_rad: float
    element_length_m: float
    n_elements: int
    wraps: tuple[str, ...] = ()


def _element_points(tables: TlemTables, e, notes: list[str]) -> list[tuple[str, np.ndarray]]:
    pts = [(p.segment, p.position) for p in e.points if p.position is not None and p.segment != "spine"]
    if e.origin is not None and (e.origin.position is None or e.origin.segment == "spine"):
        notes.append(
            f"{e.name}: no origin coordinates (lumbar spine); the line starts at its first via point"
        )
    if e.insertion is None:
        others = [
            (x.insertion.segment, x.insertion.position)
            for x in tables.elements_of(e.part)
            if x.insertion is not None and x.insertion.position is not None
        ]
        seg = others[0][0]
        pts.append((seg, np.mean([position for _, position in others], axis=0)))
        notes.append(
            f"{e.name}: no insertion in Table A3; its line ends at the mean of its part's other "
            f"{len(others)} insertions ({seg})"
        )
    out: list[tuple[str, np.ndarray]] = []
    for seg, p in pts:  # a point repeated on the same segment adds nothing
        if out and out[-1][0] == seg and np.linalg.norm(out[-1][1] - p) < 1e-9:
            continue
        out.append((seg, np.asarray(p, float)))
    return out


def _length(points: list[tuple[str, np.ndarray]], origins: dict[str, np.ndarray]) -> float:
    g = np.array([origins[s] + p for s, p in points])
    return float(np.linalg.norm(np.diff(g, axis=0), axis=1).sum())


def part_facts(tables: TlemTables) -> dict[str, PartFacts]:
    """Facts of every part, keyed by the dataset muscle name (``muscle_name(part)``)."""
    origins = reference_pose(tables)
    out = {}
    for part in tables.parts:
        els = tables.elements_of(part.name)
        vias = [p.segment for p in els[0].vias]
        if all(e.origin is None or e.origin.position is None for e in els) and vias:
            vias = vias[1:]  # the first via serves as the origin (psoas major)
        arch = [tables.architecture[e.name] for e in els]
        scratch: list[str] = []
        out[muscle_name(part.name)] = PartFacts(
            name=muscle_name(part.name),
            via_segments=tuple(vias),
            fibre_length_m=float(np.mean([a.fibre_length_m for a in arch])),
            tendon_slack_length_m=float(np.mean([a.tendon_slack_length_m for a in arch])),
            pennation_rad=float(np.mean([a.pennation_rad for a in arch])),
            element_length_m=float(
                np.mean([_length(_element_points(tables, e, scratch), origins) for e in els])
            ),
            n_elements=len(els),
            wraps=part_wraps(part),
        )
    return out


def element_lines(tables: TlemTables, tension_Pa: float) -> tuple[list, list[str]]:
    """The 166 elements as :class:`~musdisc.io.osim.writer.DiscretisedMuscle` of one line each (named
    ``<part>_e<k>``; path points in the segment frames), and the notes."""
    from musdisc.io.osim.writer import DiscretisedMuscle

    notes: list[str] = []
    out = []
    wraps = {p.name: part_wraps(p) for p in tables.parts}
    for e in tables.elements:
        pts = _element_points(tables, e, notes)
        a = tables.architecture[e.name]
        out.append(
            DiscretisedMuscle(
                name=f"{muscle_name(e.part)}_e{e.index}",
                lines=np.array([[p for _, p in pts]]),
                bodies=tuple(s for s, _ in pts),
                max_isometric_force=a.pcsa_m2 * tension_Pa,
                wraps=wraps[e.part],
                properties={
                    "optimal_fiber_length": a.fibre_length_m,
                    "tendon_slack_length": a.tendon_slack_length_m,
                    "pennation_angle_at_optimal": a.pennation_rad,
                },
            )
        )
    return out, notes
