"""The reference numbers of the chapter musdisc implements, as data.

Source: Chapter 3, "Muscle discretization affects the loading transferred to bones in lower-limb
musculoskeletal models" (G. Valente, S. Martelli, F. Taddei, G. Farinella, M. Viceconti), of the
PhD thesis "Subject-specific musculoskeletal models of the lower limbs for the prediction of
skeletal loads during motion" (G. Valente); the text is ``../shared/seed/000_f6a75b65cac945ba.txt``,
lines 358-560. Chapter 3 follows the shoulder method of its reference [19] (200 lines of
action, up to six in the reduced representation, relative errors <= 15%).

What is here:

* :data:`TABLE1`: Table 1, the attachment shapes (origin, insertion) and the minimum number of
  elements of each muscle, as printed (the OCR of the seed reads "lliacus" for Iliacus; the
  names here are corrected, nothing else is). :data:`TABLE1_SAMPLES` holds the footnote marks
  (``*`` two samples, ``**`` three samples, otherwise four).
* :func:`table1_row`: the Table 1 row of a dataset muscle name ("gluteus_maximus",
  "R_M081_Glut_Max", "glut_max1" -> "Gluteus Max"), or None (psoas major has no row).
* :data:`TABLE2`: Table 2, the extreme values of the active range of motion, degrees.
* the headline numbers of the results and discussion (:data:`HEADLINE` gathers them).
"""

from __future__ import annotations

import re

#: Citation used by reports.
CITATION = (
    "Valente G., Martelli S., Taddei F., Farinella G., Viceconti M.: Muscle discretization "
    "affects the loading transferred to bones in lower-limb musculoskeletal models. Chapter 3 "
    "of G. Valente, Subject-specific musculoskeletal models of the lower limbs for the "
    "prediction of skeletal loads during motion (PhD thesis)."
)

# -- Table 1 -----------------------------------------------------------------------------------
#: Table 1: (muscle, origin shape, insertion shape, minimum number of elements), as printed.
#: Shapes: "Point", "Line (1)" (straight line), "Line (3)" (cubic), "Plane".
_TABLE1_ROWS: tuple[tuple[str, str, str, int], ...] = (
    ("Adductor Brev", "Point", "Line (3)", 3),
    ("Adductor Long", "Point", "Line (1)", 2),
    ("Adductor Magn", "Line (1)", "Line (3)", 5),
    ("Biceps Fem CB", "Line (3)", "Point", 3),
    ("Biceps Fem CL", "Point", "Point", 1),
    ("Gastrocn Lat", "Point", "Point", 1),
    ("Gastrocn Med", "Point", "Point", 1),
    ("Gemellus", "Point", "Point", 1),
    ("Gluteus Max", "Plane", "Line (3)", 6),
    ("Gluteus Med", "Plane", "Point", 4),
    ("Gluteus Min", "Plane", "Point", 4),
    ("Gracilis", "Point", "Point", 1),
    ("Iliacus (dist)", "Line (3)", "Point", 3),
    ("Iliacus (prox)", "Plane", "Line (3)", 6),
    ("Pectineus", "Point", "Point", 1),
    ("Plantaris", "Point", "Point", 1),
    ("Pyriform", "Line (1)", "Point", 2),
    ("Quadratus Fem", "Point", "Point", 1),
    ("Rectus Fem", "Point", "Point", 1),
    ("Sartorius", "Point", "Point", 1),
    ("Semimembr", "Point", "Point", 1),
    ("Semitend", "Point", "Point", 1),
    ("Soleus", "Line (1)", "Point", 2),
    ("Tensor Fasc Lat", "Point", "Point", 1),
    ("Tibialis Ant (dist)", "Point", "Point", 1),
    ("Tibialis Ant (prox)", "Line (1)", "Point", 2),
    ("Tibialis Post (dist)", "Point", "Point", 1),
    ("Tibialis Post (prox)", "Line (1)", "Point", 2),
    ("Vastus Int", "Line (1)", "Point", 2),
    ("Vastus Lat", "Line (3)", "Point", 3),
    ("Vastus Med", "Line (3)", "Point", 3),
)

#: Table 1 as dicts with the keys muscle, origin, insertion, min_lines.
TABLE1: tuple[dict, ...] = tuple(
    {"muscle": m, "origin": o, "insertion": i, "min_lines": n} for m, o, i, n in _TABLE1_ROWS
)

#: Number of muscle samples of each Table 1 row (footnote: * two samples, ** three, else four).
TABLE1_SAMPLES: dict[str, int] = {row["muscle"]: 4 for row in TABLE1} | {
    "Biceps Fem CB": 2,
    "Gastrocn Lat": 2,
    "Gastrocn Med": 2,
    "Gemellus": 2,
    "Gluteus Max": 2,
    "Quadratus Fem": 2,
    "Semitend": 2,
    "Soleus": 2,
    "Pyriform": 3,
}

#: Table 1 shape label of each musdisc shape name.
SHAPE_LABELS: dict[str, str] = {
    "point": "Point",
    "line1": "Line (1)",
    "line2": "Line (2)",
    "line3": "Line (3)",
    "plane": "Plane",
}

#: Muscles the chapter left out because their force is negligible.
EXCLUDED_MUSCLES: tuple[str, ...] = (
    "Extensor Digitorum",
    "Flexor Digitorum",
    "Extensor Hallucis",
    "Flexor Hallucis",
    "Obturator Externus",
    "Obturator Internus",
    "Peroneus Brevis",
    "Peroneus Longus",
    "Peroneus Tertius",
    "Popliteus",
)

# Matching patterns, tried in order on the normalised name (see _normalise); the first match
# wins, so the specific rows (dist) come before the general ones.
_W = r"\w*?\s*"  # the rest of a word, then optional spaces
_PATTERNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Adductor Brev", (rf"\badd{_W}brev",)),
    ("Adductor Long", (rf"\badd{_W}long",)),
    ("Adductor Magn", (rf"\badd{_W}mag",)),
    (
        "Biceps Fem CB",
        (r"\bbifemsh\b", rf"\bbi{_W}fem{_W}(c\s*b\b|s\s*h\b|short|brev|caput\s*brev)"),
    ),
    (
        "Biceps Fem CL",
        (r"\bbifemlh\b", rf"\bbi{_W}fem{_W}(c\s*l\b|l\s*h\b|long|caput\s*long)"),
    ),
    ("Gastrocn Lat", (rf"\bgas{_W}lat", rf"\blat{_W}gas")),
    ("Gastrocn Med", (rf"\bgas{_W}med", rf"\bmed{_W}gas")),
    ("Gemellus", (r"\bgem(ell\w*)?\b",)),
    ("Gluteus Max", (rf"\bglut{_W}max", r"\bgmax\b")),
    ("Gluteus Med", (rf"\bglut{_W}med", r"\bgmed\b")),
    ("Gluteus Min", (rf"\bglut{_W}min", r"\bgmin\b")),
    ("Gracilis", (r"\bgrac(ilis)?\b",)),
    ("Iliacus (dist)", (r"\bili(acus)?\s*dist",)),
    ("Iliacus (prox)", (r"\bili(acus)?\s*prox", r"\biliacus\b", r"\biliac\b")),
    ("Pectineus", (r"\bpect(ineus)?\b",)),
    ("Plantaris", (r"\bplant(aris)?\b",)),
    ("Pyriform", (r"\bp[iy]rif\w*", r"\bperi\b")),
    ("Quadratus Fem", (r"\bquad(ratus)?\s*fem",)),
    ("Rectus Fem", (rf"\brect{_W}fem",)),
    ("Sartorius", (r"\bsar(t|tor|torius)?\b",)),
    ("Semimembr", (r"\bsemi\s*mem\w*",)),
    ("Semitend", (r"\bsemi\s*ten\w*",)),
    ("Soleus", (r"\bsol(eus)?\b",)),
    ("Tensor Fasc Lat", (r"\btfl\b", r"\btensor\b")),
    ("Tibialis Ant (dist)", (rf"\btib{_W}ant{_W}dist",)),
    ("Tibialis Ant (prox)", (rf"\btib{_W}ant",)),
    ("Tibialis Post (dist)", (rf"\btib{_W}post{_W}dist",)),
    ("Tibialis Post (prox)", (rf"\btib{_W}post",)),
    ("Vastus Int", (rf"\bvas{_W}int",)),
    ("Vastus Lat", (rf"\bvas{_W}lat",)),
    ("Vastus Med", (rf"\bvas{_W}med",)),
)
_COMPILED = tuple((row, tuple(re.compile(p) for p in pats)) for row, pats in _PATTERNS)
# side markers and dataset ids that are not part of a muscle's name
_DROP = {"r", "l", "right", "left", "dx", "sx", "rt", "lt"}


def _normalise(name: str) -> str:
    """'R_M081_Glut_Max' -> 'glut max'; 'GluteusMaximus2_r' -> 'gluteus maximus'."""
    s = re.sub(r"([a-z])([A-Z])", r"\1 \2", name)  # camelCase
    s = re.sub(r"[^A-Za-z0-9]+", " ", s).lower()
    words = []
    for w in s.split():
        if w in _DROP or re.fullmatch(r"m\d+|s\d+|\d+", w):
            continue
        words.append(re.sub(r"\d+$", "", w))  # glut_max1 -> max
    return " ".join(w for w in words if w)


def table1_match(name: str) -> str | None:
    """The Table 1 muscle label for a dataset muscle name, or None when there is no row.

    Matching is tolerant: case, separators, camelCase, side markers (R_, _l, right), LHDL ids
    (M081) and trailing bundle numbers (glut_max1) are ignored, and common abbreviations (the
    OpenSim gait2392 names: add_brev, bifemlh, bifemsh, gem, peri, sar, tfl, vas_med, ...) are
    known. A whole muscle with via points (the chapter split Iliacus, Tibialis Anterior and
    Tibialis Posterior at the via points into a proximal and a distal part) maps to the
    proximal row, which holds its origin area; name the part ("iliacus_dist") for the other.
    """
    norm = _normalise(name)
    if not norm:
        return None
    for row, pats in _COMPILED:
        if any(p.search(norm) for p in pats):
            return row
    return None


def table1_row(name: str) -> dict | None:
    """The Table 1 row of a dataset muscle name as a new dict
    ``{"muscle", "origin", "insertion", "min_lines"}``, or None (e.g. "psoas_major": the chapter
    has no row for it). See :func:`table1_match` for the matching rules.
    """
    label = table1_match(name)
    if label is None:
        return None
    for row in TABLE1:
        if row["muscle"] == label:
            return dict(row)
    return None  # pragma: no cover - every pattern names a row


# -- Table 2 -----------------------------------------------------------------------------------
#: Table 2: extreme values of the active range of motion of the modelled joints, degrees.
#: (joint, degree of freedom with its sign convention, min, max).
TABLE2: tuple[dict, ...] = (
    {"joint": "Hip", "dof": "Extension (-)/Flexion (+)", "min_deg": -12.0, "max_deg": 121.0},
    {"joint": "Hip", "dof": "Abduction (-)/Adduction (+)", "min_deg": -40.0, "max_deg": 26.0},
    {"joint": "Hip", "dof": "Extra (-)/Intra (+) Rotation", "min_deg": -44.0, "max_deg": 44.0},
    {"joint": "Knee", "dof": "Flexion (-)/Extension (+)", "min_deg": -141.0, "max_deg": 0.0},
    {"joint": "Ankle", "dof": "Plantar (-)/Dorsi (+) Flexion", "min_deg": -54.0, "max_deg": 12.0},
)
#: Poses of the study: the reference pose plus the 9 extremes, for 4 samples: 40.
N_POSES_PER_SAMPLE = 10
N_SAMPLES = 4

# -- method --------------------------------------------------------------------------------------
#: Constant muscle tension sigma, N/cm^2 (eq. 2.3).
SIGMA_N_PER_CM2 = 30.0
#: Density of the large representation, lines per mm.
LARGE_DENSITY_PER_MM = 1.0
#: Relative moment error under which the sweep is converged (5%).
CONVERGENCE_TOLERANCE = 0.05
#: Muscles whose absolute moment was below this (N m) were left out of the overall mean e_r.
NEGLIGIBLE_MOMENT_NM = 0.1
#: The broad attachment muscles (Table 1 labels).
BROAD_MUSCLES: tuple[str, ...] = (
    "Gluteus Max",
    "Gluteus Med",
    "Vastus Lat",
    "Vastus Med",
    "Adductor Magn",
)

# -- results -------------------------------------------------------------------------------------
#: Converged line density, mean and SD over all muscles and poses, and maximum, lines/mm.
CONVERGENCE_DENSITY_MEAN_PER_MM = 0.35
CONVERGENCE_DENSITY_SD_PER_MM = 0.17
CONVERGENCE_DENSITY_MAX_PER_MM = 0.76
#: Number of lines of the large representation (1 line/mm), min and max over the muscles.
LARGE_N_RANGE: tuple[int, int] = (41, 293)
#: The relative force error large vs reduced was below this, percent (e_r,f < 1%).
FORCE_ERROR_BOUND_PCT = 1.0
#: Converged numbers of elements of two broad muscles, mean and SD.
CONVERGED_N: dict[str, tuple[int, int]] = {"Adductor Magn": (21, 2), "Vastus Med": (35, 9)}

#: Reference pose: mean relative moment error (%) and its range, broad muscles and overall, and
#: the range of the mean absolute errors (N m) of the broad muscles.
REFERENCE_POSE: dict = {
    "e_r_broad_pct": {"mean": 34.0, "min": 14.0, "max": 60.0,
                      "min_muscle": "Gluteus Max", "max_muscle": "Vastus Med"},
    "e_r_overall_pct": {"mean": 40.0, "min": 14.0, "max": 75.0,
                        "min_muscle": "Gluteus Max", "max_muscle": "Gluteus Min"},
    "e_a_broad_Nm": {"min": 0.4, "max": 3.4,
                     "min_muscle": "Gluteus Max", "max_muscle": "Vastus Med"},
    "excluded_below_0.1Nm": ("Tibialis Ant", "Tibialis Post", "Adductor Long"),
    "moment_range_over_mean_broad_pct": {"mean": 88.0, "max": 200.0, "max_muscle": "Gluteus Med"},
    "e_a_range_over_mean_broad_pct": {"mean": 66.0, "max": 122.0, "max_muscle": "Adductor Magn"},
}
#: Extreme poses of the range of motion: the same numbers.
EXTREME_POSES: dict = {
    "e_r_broad_pct": {"mean": 36.0, "min": 13.0, "max": 63.0,
                      "min_muscle": "Gluteus Max", "max_muscle": "Vastus Med"},
    "e_r_overall_pct": {"mean": 42.0, "min": 13.0, "max": 75.0},
    "e_a_broad_Nm": {"min": 0.4, "max": 2.1,
                     "min_muscle": "Gluteus Max", "max_muscle": "Vastus Med"},
    "moment_range_over_mean_broad_pct": {"mean": 165.0, "max": 290.0, "max_muscle": "Gluteus Med"},
    "e_a_range_over_mean_broad_pct": {"mean": 145.0, "max": 200.0, "max_muscle": "Adductor Magn"},
}
#: The shoulder study the chapter replicates ([19]): lines of the large representation, the
#: largest reduced representation, and the bound of most relative errors (%).
SHOULDER_REFERENCE: dict = {"n_large": 200, "n_reduced_max": 6, "e_r_max_pct": 15.0}

#: The headline numbers, gathered for reports.
HEADLINE: dict = {
    "convergence_density_per_mm": {
        "mean": CONVERGENCE_DENSITY_MEAN_PER_MM,
        "sd": CONVERGENCE_DENSITY_SD_PER_MM,
        "max": CONVERGENCE_DENSITY_MAX_PER_MM,
        "tolerance": CONVERGENCE_TOLERANCE,
    },
    "large_density_per_mm": LARGE_DENSITY_PER_MM,
    "large_n_range": LARGE_N_RANGE,
    "force_error_bound_pct": FORCE_ERROR_BOUND_PCT,
    "reference_pose": REFERENCE_POSE,
    "extreme_poses": EXTREME_POSES,
    "sigma_N_per_cm2": SIGMA_N_PER_CM2,
}

__all__ = [
    "BROAD_MUSCLES",
    "CITATION",
    "CONVERGED_N",
    "CONVERGENCE_DENSITY_MAX_PER_MM",
    "CONVERGENCE_DENSITY_MEAN_PER_MM",
    "CONVERGENCE_DENSITY_SD_PER_MM",
    "CONVERGENCE_TOLERANCE",
    "EXCLUDED_MUSCLES",
    "EXTREME_POSES",
    "FORCE_ERROR_BOUND_PCT",
    "HEADLINE",
    "LARGE_DENSITY_PER_MM",
    "LARGE_N_RANGE",
    "NEGLIGIBLE_MOMENT_NM",
    "N_POSES_PER_SAMPLE",
    "N_SAMPLES",
    "REFERENCE_POSE",
    "SHAPE_LABELS",
    "SHOULDER_REFERENCE",
    "SIGMA_N_PER_CM2",
    "TABLE1",
    "TABLE1_SAMPLES",
    "TABLE2",
    "table1_match",
    "table1_row",
]
