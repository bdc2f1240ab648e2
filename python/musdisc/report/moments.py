"""The moment numbers that the convergence report's figures and tables share, recomputed from
convergence.json: the judged moments of a muscle ("slots": an attachment centroid, or a joint
centre on one bone), their norms and errors per pose (:func:`moment_groups`, Figs. 4-6), the
stacked moment e_r is relative to (:func:`combined_moment`), broad muscles, the chapter's
per-muscle e_r (:func:`muscle_er`) and summary statistics (:func:`stats`)."""

from __future__ import annotations

import math

import numpy as np

from musdisc.report.layout import number
from musdisc.report.run_data import (
    SIDES,
    about,
    joint_centres,
    judged,
    numbers,
    rom_poses,
    single_line,
    split_poses,
    vector_norm,
)
from musdisc.studies import thesis

__all__ = [
    "BROAD_LONGEST_MM",
    "broad_reason",
    "combined_moment",
    "moment_groups",
    "muscle_er",
    "reference_groups",
    "stats",
]

#: A muscle counts as broad when it has a plane attachment or when its longest attachment
#: dimension (``longest_mm``) is above this, millimetres.
BROAD_LONGEST_MM = 60.0


def stats(values: list[float]) -> tuple[float, float, float, float, int]:
    """(mean, sd, min, max, count) of the finite values (NaNs when there are none)."""
    a = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return (math.nan, math.nan, math.nan, math.nan, 0)
    sd = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return (float(a.mean()), sd, float(a.min()), float(a.max()), int(a.size))


# -- slots: one judged moment of a muscle --------------------------------------------------------
def _slot_key(slot: tuple) -> str:
    return slot[1] if slot[0] == "centroid" else f"{slot[1]}@{slot[2]}"


def _slot_vector(pose: dict, which: str, slot: tuple) -> np.ndarray:
    """The moment vector (N m) of the large or reduced representation at a slot:
    ("centroid", side) or ("joint", centre, "origin_bone" | "insertion_bone")."""
    v = pose.get(which) or {}
    if slot[0] == "centroid":
        return numbers(v.get(f"moment_{slot[1]}_Nm"))
    return numbers(((v.get("moments_about") or {}).get(slot[1]) or {}).get(f"{slot[2]}_Nm"))


def _slot_values(pose: dict, slot: tuple) -> tuple[float, float, float]:
    """(||M_large||, ||M_reduced||, e_a = ||M_large - M_reduced||) at a slot; NaNs when the slot
    is not judged in this pose."""
    if not judged(pose, _slot_key(slot)):
        return (math.nan, math.nan, math.nan)
    a, b = _slot_vector(pose, "large", slot), _slot_vector(pose, "reduced", slot)
    la, lb = vector_norm(a), vector_norm(b)
    ea = vector_norm(a - b) if a.shape == b.shape else math.nan
    return (la, lb, ea)


def _same_both_bones(poses: list[dict], centre: str) -> bool:
    """True when the moments about a joint centre on the origin and on the insertion bone have
    the same norms and errors in every pose (straight lines: equal and opposite)."""
    for p in poses:
        o = _slot_values(p, ("joint", centre, "origin_bone"))
        i = _slot_values(p, ("joint", centre, "insertion_bone"))
        for a, b in zip(o, i, strict=True):
            if math.isfinite(a) != math.isfinite(b):
                return False
            if math.isfinite(a) and abs(a - b) > 1e-6 * max(abs(a), abs(b), 1e-9):
                return False
    return True


def _muscle_slots(conv: dict, muscle: dict) -> list[tuple[str, tuple]]:
    """(tag, slot) of every moment of a muscle that is judged in some pose: the origin (O) and
    insertion (I) centroids, or with about=joint each joint centre (one group when both bones
    carry the same moment about it, else one per bone)."""
    poses = muscle.get("poses") or []
    if about(conv) == "centroid":
        return [
            (tag, ("centroid", side))
            for side, tag in (("origin", "O"), ("insertion", "I"))
            if any(judged(p, side) for p in poses)
        ]
    out: list[tuple[str, tuple]] = []
    for c in joint_centres(muscle):
        bones = [b for b in ("origin_bone", "insertion_bone")
                 if any(judged(p, f"{c}@{b}") for p in poses)]
        if len(bones) == 2 and _same_both_bones(poses, c):
            out.append((c, ("joint", c, "origin_bone")))
        else:
            out += [(f"{c}, {'O' if b == 'origin_bone' else 'I'} bone", ("joint", c, b))
                    for b in bones]
    return out


def moment_groups(conv: dict) -> list[dict]:
    """One group per muscle and judged moment: label, muscle, and (||M_large||, ||M_reduced||,
    e_a) in the reference pose ("ref") and in each other pose ("others")."""
    groups = []
    for m in conv["muscles"]:
        ref, others = split_poses(m)
        for tag, slot in _muscle_slots(conv, m):
            groups.append(
                {
                    "label": f"{m['name']} ({tag})",
                    "muscle": m["name"],
                    "single_line": single_line(m),
                    "ref": _slot_values(ref, slot),
                    "others": [_slot_values(p, slot) for p in others],
                }
            )
    return groups


def reference_groups(conv: dict) -> list[dict]:
    """The groups of Fig. 4: the reference pose (the other poses are in Fig. 5 and 6)."""
    return [
        {"label": g["label"], "large": [g["ref"][0]], "reduced": [g["ref"][1]],
         "e_a": [g["ref"][2]]}
        for g in moment_groups(conv)
    ]


def combined_moment(conv: dict, pose: dict) -> float:
    """||M_large|| of all the judged moments of a pose stacked, N m: [M_o, M_i] about the
    attachment centroids, or with about=joint both bones about every joint centre (the norm
    e_r is relative to); NaN when nothing is judged."""
    if about(conv) == "centroid":
        slots = [("centroid", s) for s in SIDES]
    else:
        centres = ((pose.get("large") or {}).get("moments_about") or {})
        slots = [("joint", c, b) for c in centres for b in ("origin_bone", "insertion_bone")]
    vals = [vector_norm(_slot_vector(pose, "large", s)) for s in slots if judged(pose, _slot_key(s))]
    if not vals:
        return math.nan
    return float(math.sqrt(sum(v * v for v in vals)))


# -- the chapter's per-muscle numbers ---------------------------------------------------------------
def broad_reason(muscle: dict) -> str:
    """Why a muscle counts as broad ('' when it does not): a plane attachment, or a longest
    attachment dimension above BROAD_LONGEST_MM."""
    shapes = list(muscle.get("origin_shapes") or []) + list(muscle.get("insertion_shapes") or [])
    if "plane" in shapes:
        return "plane attachment"
    longest = number(muscle.get("longest_mm"))
    if math.isfinite(longest) and longest > BROAD_LONGEST_MM:
        return f"longest dimension {longest:.0f} mm"
    return ""


def muscle_er(conv: dict, muscle: dict, which: str) -> tuple[float, float, str]:
    """(e_r in %, ||M_large|| in N m, why excluded or '') of a muscle in the reference pose or
    averaged over the other poses (the chapter's per-muscle means)."""
    poses = rom_poses(muscle, which)
    if not poses:
        return (math.nan, math.nan, "no pose")
    if single_line(muscle):
        return (math.nan, math.nan, "single line (rank 1)")
    ers = [v for p in poses if math.isfinite(v := number(p.get("e_r_moment_pct")))]
    ms = [v for p in poses if math.isfinite(v := combined_moment(conv, p))]
    if not ers or not ms:
        return (math.nan, math.nan, "no judged moment")
    moment = float(np.mean(ms))
    if moment < thesis.NEGLIGIBLE_MOMENT_NM:
        return (math.nan, moment, f"moment below {thesis.NEGLIGIBLE_MOMENT_NM:g} N m")
    return (float(np.mean(ers)), moment, "")
