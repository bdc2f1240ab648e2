"""Chapter 4: discretised models Mod1-Mod5 and their joint contact forces during walking.

``musdisc study STUDY.toml --out DIR`` runs one case end to end:

1. **Optimal discretisation** per muscle: the smallest number of lines for which the moments about
   the centre of every joint the muscle spans converge (tolerance, default 5%) at the reference
   pose (the model's default pose) and at the extreme poses of the walking range of motion (the
   minimum and maximum over the analysed window of each hip, knee and ankle coordinate, one at a
   time); the maximum over poses is the muscle's line count in **Mod5**. **Mod1**: one line per
   muscle (centroid to centroid, via areas kept). **Mod2-Mod4**: 25%, 50% and 75% of the way from
   Mod1 to Mod5 (rounded up to an admissible count, at least one more than the level below where
   Mod5 allows).
2. Every level is written as an OpenSim model (``DIR/Mod<k>.osim``) and run through inverse
   dynamics, static optimisation (ideal force generators) and joint reaction
   (:mod:`musdisc.gait.pipeline`); the hip, knee and ankle contact forces (resultant on the child body) are
   normalised to body weight and % of the analysed window; their peaks (first and second for hip
   and knee) and the relative errors (F_Mod5 - F_Modi) / F_Mod5 at them go to ``study.json``.
   The model's own published discretisation is a further row.

Case ``gait2392``: the model's muscle bundles (``glut_max1_r`` ... ``glut_max3_r``) are merged into
one muscle each, whose origin and insertion areas are the bundles' points and whose via areas are
the bundles' k-th via points (every bundle of a muscle has the same path structure in gait2392);
the muscle's maximum isometric force is the sum of its bundles' (the model's PCSA x tension), shared
over its lines; each line copies its first bundle's properties with the optimal fibre and tendon slack
lengths scaled by the line's length over the bundle's (default pose), so that OpenSim can equilibrate
every line (static optimisation itself uses ideal force generators and does not depend on them).
Single-bundle muscles (one origin and one insertion point: rank(A) = 1) keep their original paths,
with their conditional and moving points, at every level.

Case ``tlem2``: the 55 muscle parts of TLEM 2.0 (:func:`musdisc.io.tlem.load_tlem_dataset`) on the
landmark-built leg (:func:`musdisc.multibody.limb.tlem2_model`, written as ``DIR/tlem2_leg.osim`` by
:mod:`musdisc.io.osim.model_writer`), driven by the volunteer's trial through :mod:`musdisc.gait.body_match`
(joint angles by name; moments and intersegmental forces scaled by mass and leg length; contact
force = scaled intersegmental force + the muscles' joint reaction). Each part's maximum isometric
force is PCSA x ``tension_N_per_mm2`` (default 1), shared over its lines; static optimisation uses
ideal force generators (activations 0 to 1). The lines of the parts Table 1 marks "WS" wrap over
the Table A5 cylinder named for them (:data:`musdisc.studies.tlem_elements.WRAPS`); Mod1 and Mod5 are also
run with straight lines (``study.json`` ``without_wrapping``) so that the report can say what the
wrapping does. Lines keep TLEM's via points on their own segments
(gastrocnemius' tibial vias on the tibia) and the part's mean Table A7 fibre and tendon slack
lengths scaled to the line's length. The published row is TLEM's 166 elements
(:mod:`musdisc.studies.tlem_elements`).

Study file (``[study]``): ``name``, ``case`` ("gait2392" | "tlem2"), ``model`` (the model, or for
tlem2 the volunteer's), ``ik``, ``external_loads``, ``actuators`` (gait2392), ``tlem`` (tlem2),
``t0``/``t1`` (s) and ``cycle`` ("heel-strike": the cycle from the first to the second heel strike
of the studied foot within t0-t1, found from the ground reactions; "window": t0-t1 as given),
``lowpass`` (Hz), ``scheme``, ``tolerance``, ``levels`` (fractions for Mod2-Mod4), ``joints``
(one hip, knee and/or ankle joint of one leg), ``reserves`` (N m), ``tension_N_per_mm2`` (tlem2),
``muscles`` (a subset), and a ``[study.lines]`` table of explicit per-level counts
(``muscle = [1, n2, n3, n4, n5]``; Mod2-Mod5 at least the muscle's minimum, the smallest admissible
n whose A reaches rank(A)). Every check runs before any work; nothing partial is written.
"""

from __future__ import annotations

import contextlib
import json
import re
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from musdisc.errors import InputError, MalformedFileError, MissingFileError, ParameterError
from musdisc.io.atomic import write_text
from musdisc.io.run_output import run_output
from musdisc.model import DEFAULT_SIGMA_PA, Area, Dataset, Muscle
from musdisc.multibody.dynamics import status_counts

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    # a dependency only below 3.11, so absent from a newer interpreter checking the 3.10 branch
    import tomli as tomllib  # pyright: ignore[reportMissingImports]

__all__ = ["StudyConfig", "load_study", "merge_bundles", "level_counts", "find_peaks", "run_study"]

LEG_COORDINATES = re.compile(r"^(hip_(flexion|adduction|rotation)|knee_angle|ankle_angle)_[rl]$")
STUDY_KEYS = (
    "name",
    "case",
    "model",
    "ik",
    "external_loads",
    "actuators",
    "t0",
    "t1",
    "lowpass",
    "scheme",
    "tolerance",
    "levels",
    "joints",
    "sides",
    "reserves",
    "tlem",
    "tension_N_per_mm2",
    "muscles",
    "cycle",
    "lines",
)
CASES = ("gait2392", "tlem2")


@dataclass
class StudyConfig:
    name: str
    case: str
    model: Path
    ik: Path
    external_loads: Path
    actuators: Path | None
    t0: float
    t1: float
    lowpass: float | None
    scheme: str = "equal-area"
    tolerance: float = 0.05
    levels: tuple[float, ...] = (0.25, 0.5, 0.75)
    joints: tuple[str, ...] = ("hip_r", "knee_r", "ankle_r")
    sides: tuple[str, ...] = ("r", "l")
    source: str = ""
    #: optimal force (N m) of reserve coordinate actuators added on every unlocked joint
    #: coordinate but the pelvis's (None: none), so that coarse models stay feasible
    reserves: float | None = None
    #: case tlem2: the TLEM 2.0 folder (``model`` is then the volunteer's model)
    tlem: Path | None = None
    #: case tlem2: maximum isometric stress, Pa (PCSA x tension = maximum isometric force)
    tension_Pa: float = 1e6
    #: the muscles to re-discretise (None: all); the others keep one line (gait2392) or are
    #: left out (tlem2)
    muscles: tuple[str, ...] | None = None
    #: "heel-strike": the analysed cycle runs from the first to the second heel strike of the
    #: studied leg within t0-t1; "window": t0-t1 is taken as one cycle
    cycle: str = "heel-strike"
    #: (start, end) s of the gait cycle the curves are normalised to
    cycle_s: tuple[float, float] | None = None
    #: toe-off of the studied foot within the cycle, s (None: not found)
    toe_off_s: float | None = None
    #: explicit line counts per level (Mod1 .. Mod5) for some muscles, instead of the
    #: convergence-derived ones ([study.lines] muscle = [1, 2, 4, 6, 8])
    lines: dict[str, tuple[int, ...]] | None = None


def load_study(path: str | Path) -> StudyConfig:
    """Reads and checks a study file (every error before any work starts)."""
    from musdisc.io.paths import expand_vars, is_file, read_text, user_path

    path = Path(path)
    if not is_file(path, "study file"):
        raise MissingFileError(f"study file {path} does not exist")
    try:
        doc = tomllib.loads(read_text(path, "study file"))
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise MalformedFileError(f"{path}: not a UTF-8 text file ({e}); save it as UTF-8") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise MalformedFileError(f"{path}: arrays or inline tables nested too deeply to parse") from None
    t = doc.get("study")
    if not isinstance(t, dict):
        raise InputError(f"{path}: needs a [study] table (keys: {', '.join(STUDY_KEYS)})")
    from musdisc.io.schema import check_study

    check_study(doc, path)  # the declared schema: every key's type, unknown keys
    unknown = sorted(set(t) - set(STUDY_KEYS))
    if unknown:
        raise InputError(
            f"{path}: unknown key(s) {', '.join(unknown)} in [study]; allowed: {', '.join(STUDY_KEYS)}"
        )

    def optional_file(key: str) -> Path | None:
        if key not in t:
            return None
        where = f"{path} [study] {key}"
        p = user_path(expand_vars(str(t[key]), where), where)
        p = p if p.is_absolute() else path.parent / p
        if not is_file(p, where):
            raise MissingFileError(f"{path}: [study] {key} = {t[key]!r}: {p} does not exist")
        return p

    def file(key: str) -> Path:
        p = optional_file(key)
        if p is None:
            raise InputError(f'{path}: [study] needs {key} = "..."')
        return p

    case = t.get("case", "gait2392")
    if case not in CASES:
        raise InputError(
            f'{path}: case {case!r} is not known; use case = "gait2392" (the model re-discretised on its '
            'own trial) or case = "tlem2" (TLEM 2.0 driven by the trial, body-matched)'
        )
    tlem = None
    if case == "tlem2":
        from musdisc.io.paths import expand_vars
        from musdisc.io.tlem import is_tlem_folder

        if "tlem" not in t:
            raise InputError(f'{path}: case "tlem2" needs tlem = "path/to/tlem2" (the TLEM 2.0 folder)')
        tlem = user_path(expand_vars(str(t["tlem"]), f"{path} [study] tlem"), f"{path} [study] tlem")
        tlem = tlem if tlem.is_absolute() else path.parent / tlem
        if not is_tlem_folder(tlem):
            raise MissingFileError(
                f"{path}: [study] tlem = {t['tlem']!r}: {tlem} is not a TLEM 2.0 folder (tables_csv/ with "
                "Table_1_Muscle_list.csv ...)"
            )
    elif "tlem" in t or "tension_N_per_mm2" in t:
        raise InputError(
            f'{path}: tlem and tension_N_per_mm2 apply to case = "tlem2" only (gait2392\'s maximum isometric '
            "forces are its own; a merged muscle's is the sum of its bundles')"
        )
    cfg = StudyConfig(
        name=str(t.get("name", path.stem)),
        case=case,
        model=file("model"),
        ik=file("ik"),
        external_loads=file("external_loads"),
        actuators=optional_file("actuators"),
        t0=float(t.get("t0", np.nan)),
        t1=float(t.get("t1", np.nan)),
        lowpass=None if t.get("lowpass") is None else float(t["lowpass"]),
        scheme=str(t.get("scheme", "equal-area")),
        tolerance=float(t.get("tolerance", 0.05)),
        levels=tuple(float(x) for x in t.get("levels", (0.25, 0.5, 0.75))),
        joints=tuple(t.get("joints", ("hip_r", "knee_r", "ankle_r"))),
        sides=tuple(t.get("sides", ("r", "l"))),
        source=str(path),
        reserves=None if t.get("reserves") is None else float(t["reserves"]),
        tlem=tlem,
        tension_Pa=1e6 * float(t.get("tension_N_per_mm2", 1.0)),
        muscles=None if t.get("muscles") is None else tuple(str(m) for m in t["muscles"]),
        cycle=str(t.get("cycle", "heel-strike")),
    )
    if cfg.cycle not in ("heel-strike", "window"):
        raise InputError(f'{path}: cycle must be "heel-strike" or "window", got {cfg.cycle!r}')
    if not (0.05e6 <= cfg.tension_Pa <= 5e6):
        raise ParameterError(
            f"{path}: tension_N_per_mm2 = {cfg.tension_Pa / 1e6:g} is not a plausible maximum muscle stress "
            "(0.05 to 5 N/mm^2; the chapter uses 1 N/mm^2, often quoted 0.3-0.6); is it in N/cm^2?"
        )
    if cfg.reserves is not None and not cfg.reserves > 0:
        raise ParameterError(f"{path}: reserves must be a positive optimal force (N m), got {cfg.reserves}")
    if not (0 < cfg.tolerance < 1):
        raise ParameterError(f"{path}: tolerance must be a fraction in (0, 1), got {cfg.tolerance}")
    if list(cfg.levels) != sorted(cfg.levels) or not all(0 < f < 1 for f in cfg.levels):
        raise ParameterError(f"{path}: levels must be increasing fractions in (0, 1), got {cfg.levels}")
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim

    motion = read_motion(cfg.ik)
    lo, hi = float(motion.time[0]), float(motion.time[-1])
    if np.isnan(cfg.t0):
        cfg.t0 = lo
    if np.isnan(cfg.t1):
        cfg.t1 = hi
    if not (lo - 1e-9 <= cfg.t0 < cfg.t1 <= hi + 1e-9):
        raise InputError(
            f"{path}: the window {cfg.t0}-{cfg.t1} s is not inside the motion's {lo}-{hi} s ({cfg.ik}); "
            "a gait cycle needs a window within the data"
        )
    kinds = [_joint_kind(j) for j in cfg.joints]
    if None in kinds or len(set(kinds)) != len(kinds) or not kinds:
        raise InputError(
            f"{path}: joints = {list(cfg.joints)}: give one hip, one knee and/or one ankle joint (names "
            "starting "
            "with hip, knee or ankle, e.g. hip_r, knee_r, ankle_r), each at most once"
        )
    model = read_osim(cfg.model)
    joints = {j["name"] for j in model["joints"]}
    missing = [j for j in cfg.joints if j not in joints]
    if missing:
        raise InputError(
            f"{path}: joints {', '.join(missing)} are not in {cfg.model}; it has {', '.join(sorted(joints))}"
        )
    sides = {j.rsplit("_", 1)[-1] for j in cfg.joints}
    if len(sides) != 1 or not sides <= {"r", "l"}:
        raise InputError(f"{path}: joints {list(cfg.joints)} must all be of one leg (_r or _l)")
    side = sides.pop()
    if cfg.cycle == "heel-strike":
        from musdisc.gait.inputs import foot_contacts
        from musdisc.io.loads import read_external_loads

        loads = read_external_loads(cfg.external_loads, model)
        ankle = next((j for j in model["joints"] if j["name"] == f"ankle_{side}"), None)
        if ankle is None:
            raise InputError(
                f"{path}: {cfg.model} has no joint ankle_{side}, whose child bodies make the foot"
            )
        from musdisc.multibody.kinematics import subtree_bodies

        foot = {model["bodies"][b]["name"] for b in subtree_bodies(model, ankle["child"])}
        hs, offs = foot_contacts(loads, model, foot)
        inside = [h for h in hs if cfg.t0 - 1e-9 <= h <= cfg.t1 + 1e-9]
        if len(inside) < 2:
            raise InputError(
                f"{path}: the window {cfg.t0}-{cfg.t1} s holds {len(inside)} heel strike(s) of the {side} "
                "foot; a gait "
                f"cycle needs two (heel strikes in {cfg.external_loads.name}: "
                f'{", ".join(f"{h:.3f}" for h in hs) or "none"} s); widen t0-t1 or set cycle = "window"'
            )
        cfg.cycle_s = (float(inside[0]), float(inside[1]))
        cfg.t0, cfg.t1 = cfg.cycle_s
        off = [o for o in offs if cfg.t0 < o < cfg.t1]
        cfg.toe_off_s = float(off[0]) if off else None
    else:
        cfg.cycle_s = (cfg.t0, cfg.t1)
    ds, _ = study_dataset(cfg, model)
    if cfg.case == "tlem2":
        from musdisc.multibody.limb import tlem2_model

        tj = {j["name"] for j in tlem2_model(folder=cfg.tlem).model["joints"]}
        missing = [j for j in cfg.joints if j not in tj]
        if missing:
            raise InputError(
                f"{path}: joints {', '.join(missing)} are not in the TLEM 2.0 leg model; it has "
                f"{', '.join(sorted(tj))}"
            )
    _check_lines(cfg, t.get("lines"), ds, path)
    if cfg.muscles is not None:
        names = [m.name for m in ds.muscles]
        absent = [m for m in cfg.muscles if m not in names]
        if absent:
            what = "merged muscles of " + str(cfg.model) if cfg.case == "gait2392" else f"parts of {cfg.tlem}"
            raise InputError(
                f"{path}: muscles {', '.join(absent)} are not among the {len(names)} {what}: "
                f"{', '.join(names)}"
            )
        if not cfg.muscles:
            raise InputError(f"{path}: muscles = [] selects no muscle; leave it out to take all")
    return cfg


def _check_lines(cfg: StudyConfig, table, ds: Dataset, path: Path) -> None:
    """[study.lines]: muscle -> one count per level; Mod1 is one line (its definition), the other
    levels at least the muscle's minimum (the smallest admissible n whose A reaches rank(A)),
    admissible for the scheme and non-decreasing."""
    if table is None:
        return
    from musdisc.discretise.lines import build as build_core

    if not isinstance(table, dict):
        raise InputError(f"{path}: [study] lines must be a table: muscle = [n_Mod1, ..., n_Mod5]")
    names = {m.name: m for m in ds.muscles}
    n_levels = len(cfg.levels) + 2
    out = {}
    for name, counts in table.items():
        where = f"{path}: [study.lines] {name}"
        if name not in names:
            raise InputError(f"{where}: no such muscle; the study's muscles are {', '.join(names)}")
        if (
            not isinstance(counts, list)
            or len(counts) != n_levels
            or not all(isinstance(n, int) and not isinstance(n, bool) for n in counts)
        ):
            raise InputError(
                f"{where}: give {n_levels} whole line counts (Mod1 .. Mod{n_levels}), got {counts!r}"
            )
        if counts[0] != 1:
            raise ParameterError(
                f"{where}: Mod1 is one line per muscle (centroid to centroid), got {counts[0]}"
            )
        if counts != sorted(counts):
            raise ParameterError(f"{where}: the counts must not decrease from level to level, got {counts}")
        core = build_core(names[name])
        rank, minimum = core.min_lines(cfg.scheme)
        for k, n in enumerate(counts[1:], start=2):
            if n < minimum:
                raise ParameterError(
                    f"{where}: Mod{k} asks for {n} line(s), fewer than the muscle's minimum of {minimum} "
                    f"(rank(A) = {rank}: fewer lines cannot reproduce its resultant force and moments); "
                    f"use at least {minimum}"
                )
            if not core.admissible(n, cfg.scheme):
                raise ParameterError(
                    f"{where}: {n} lines are not admissible for this muscle with the {cfg.scheme} scheme; "
                    f"the next admissible count is {core.next_admissible(n, cfg.scheme)}"
                )
        out[name] = tuple(counts)
    cfg.lines = out


def study_dataset(cfg: StudyConfig, model: dict | None = None) -> tuple[Dataset, dict[str, list[str]]]:
    """The muscles the study discretises, as a Dataset linked to the study's kinematic model, and
    for gait2392 the bundles of each merged muscle (tlem2: the part's elements count)."""
    if cfg.case == "tlem2":
        from dataclasses import replace

        from musdisc.io.tlem import load_tlem_dataset

        if cfg.tlem is None:
            raise ParameterError(f'study {cfg.name!r}: case "tlem2" needs cfg.tlem (the TLEM 2.0 folder)')
        ds = load_tlem_dataset(cfg.tlem, meshes=False)
        ds = replace(ds, kinematics={"build": "tlem2", "tlem": str(cfg.tlem), "frames": "ground"})
        groups: dict[str, list[str]] = {}
    else:
        from musdisc.io.osim.reader import read_osim

        ds, groups = merge_bundles(model if model is not None else read_osim(cfg.model), cfg.model, cfg.sides)
    if cfg.muscles is not None:
        from dataclasses import replace

        keep = set(cfg.muscles)
        ds = replace(ds, muscles=tuple(m for m in ds.muscles if m.name in keep))
        groups = {g: v for g, v in groups.items() if g in keep}
    return ds, groups


_BUNDLE = re.compile(r"^(.*?)(\d+)_([rl])$")


def merge_bundles(
    model: dict, model_path: str | Path, sides=("r", "l")
) -> tuple[Dataset, dict[str, list[str]]]:
    """The model's multi-bundle muscles merged into one muscle each, as a Dataset in the model's
    ground frame at its default pose, with the [kinematics] link to the model; and the bundles of
    each merged muscle."""
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel(model, source=str(model_path))
    x = km.body_transforms(km.default_pose)[0]
    names = km.body_names
    groups: dict[str, list[dict]] = {}
    for mu in model["muscles"]:
        m = _BUNDLE.match(mu["name"])
        if m and m.group(3) in sides:
            groups.setdefault(f"{m.group(1)}_{m.group(3)}", []).append(mu)
    groups = {k: v for k, v in groups.items() if len(v) > 1}
    muscles = []
    for g, bundles in groups.items():
        structure = {tuple(p["body"] for p in b["points"]) for b in bundles}
        kinds = {p["type"] for b in bundles for p in b["points"]}
        if len(structure) != 1 or kinds != {"fixed"}:
            raise InputError(
                f"{model_path}: the bundles of {g} ({', '.join(b['name'] for b in bundles)}) do not share "
                "one path structure of fixed points; merge them by hand in a dataset manifest"
            )
        bodies = next(iter(structure))

        def ground(b: dict, j: int) -> np.ndarray:
            p = b["points"][j]
            off = p.get("frame_offset")
            loc = np.append(np.asarray(p["location"], float), 1.0)
            if off:
                from musdisc.multibody.frames import offset_transform

                loc = offset_transform(off) @ loc
            return (x[p["body"]] @ loc)[:3]

        def area(j: int, label: str, bundles=bundles, bodies=bodies) -> Area:
            pts = np.array([ground(b, j) for b in bundles])
            return Area(
                name=label,
                points=pts,
                body=names[bodies[j]],
                source=f"{Path(model_path).name}: {', '.join(b['name'] for b in bundles)} point {j + 1}",
            )

        last = len(bodies) - 1
        f0 = sum(b["max_isometric_force"] for b in bundles)
        muscles.append(
            Muscle(
                name=g,
                origins=(area(0, "origin"),),
                insertions=(area(last, "insertion"),),
                vias=tuple(area(j, f"via{j}") for j in range(1, last)),
                pcsa_m2=f0 / DEFAULT_SIGMA_PA,
                notes=f"merged from {', '.join(b['name'] for b in bundles)}; F0 = {f0:.0f} N (their sum)",
            )
        )
    ds = Dataset(
        name=f"{model.get('name', '')} bundles merged",
        muscles=tuple(muscles),
        source=str(model_path),
        provenance=f"muscle bundles of {model_path} merged by musdisc.studies.chapter4",
        kinematics={
            "model": str(model_path),
            "frames": "ground",
            "muscles": {g: [b["name"] for b in v] for g, v in groups.items()},
        },
    )
    return ds, {g: [b["name"] for b in v] for g, v in groups.items()}


def level_counts(core, n1: int, n5: int, fractions, scheme: str) -> list[int]:
    """Line counts of Mod1 .. Mod5 for one muscle."""
    counts = [n1]
    for f in fractions:
        n = max(round(n1 + f * (n5 - n1)), counts[-1] + 1 if counts[-1] < n5 else counts[-1])
        n = min(core.next_admissible(n, scheme), n5)
        counts.append(max(n, counts[-1]))
    counts.append(n5)
    return counts


def write_actuators_with_reserves(base: Path | None, model: dict, optimal_force: float, out: Path) -> Path:
    """An actuator set file: ``base``'s actuators plus a reserve CoordinateActuator (unbounded
    control, ``optimal_force`` N m) on every unlocked coordinate of the model but the pelvis's."""
    import xml.etree.ElementTree as ET

    if base is not None:
        tree = ET.parse(base)
        root = tree.getroot()
        objects = root.find("./*/objects")  # the set's own objects (not one inside <defaults>)
        if objects is None:
            raise InputError(f"{base}: no <objects> in its actuator set")
    else:
        root = ET.Element("OpenSimDocument", {"Version": "40000"})
        fs = ET.SubElement(root, "ForceSet", {"name": "reserves"})
        objects = ET.SubElement(fs, "objects")
        tree = ET.ElementTree(root)
    for c in model["coordinates"]:
        if c.get("locked") or c["name"].startswith("pelvis_"):
            continue
        a = ET.SubElement(objects, "CoordinateActuator", {"name": f"reserve_{c['name']}"})
        ET.SubElement(a, "coordinate").text = c["name"]
        ET.SubElement(a, "optimal_force").text = repr(float(optimal_force))
        ET.SubElement(a, "min_control").text = "-infinity"
        ET.SubElement(a, "max_control").text = "infinity"
    with open(out, "wb") as fh:
        tree.write(fh, encoding="UTF-8", xml_declaration=True)
    return out


def find_peaks(curve: np.ndarray, pct: np.ndarray, count: int, separation_pct: float = 20.0) -> list[int]:
    """Indices of the ``count`` largest local maxima at least ``separation_pct`` apart, by time."""
    c = np.asarray(curve)
    cand = [
        i for i in range(len(c)) if (i == 0 or c[i] >= c[i - 1]) and (i == len(c) - 1 or c[i] >= c[i + 1])
    ]
    cand.sort(key=lambda i: -c[i])
    out: list[int] = []
    for i in cand:
        if all(abs(pct[i] - pct[j]) >= separation_pct for j in out):
            out.append(i)
        if len(out) == count:
            break
    return sorted(out)


def _walking_poses(km, q: np.ndarray) -> list:
    from musdisc.multibody.kinematics import RomPose

    q0 = km.default_pose
    poses = [RomPose("reference", q0.copy(), None, None)]
    for c, name in enumerate(km.coordinate_names):
        if not LEG_COORDINATES.match(name):
            continue
        for tag, v in (("min", q[:, c].min()), ("max", q[:, c].max())):
            p = q0.copy()
            p[c] = v
            poses.append(RomPose(f"{name}_{tag}", p, name, float(np.degrees(v))))
    return poses


def _discretise(cfg: StudyConfig, ds: Dataset, link, poses, bar, groups: dict) -> tuple[dict, dict]:
    """Per muscle: convergence of the moments about the centres of the (movable) joints it spans
    at every pose; its level counts. Returns (per_muscle facts, cores)."""
    from musdisc.discretise.lines import build as build_core

    qs = np.array([p.q for p in poses])
    jtype = {j["name"]: j.get("type", "") for j in link.km.model["joints"]}
    per_muscle, cores = {}, {}
    for m in ds.muscles:
        bar.set_postfix_str(m.name)
        core = build_core(m)
        cores[m.name] = core
        # a weld (TLEM's patella on the tibia, the fixed subtalar joint) is not a joint a muscle moves
        centres = [c for c in link.joint_centres(m) if not jtype.get(c.name, "").startswith("Weld")]
        force = m.pcsa * cfg.tension_Pa if cfg.case == "tlem2" else m.max_force_N
        res = core.convergence(
            force,
            poses=link.transforms(m, qs),
            refs=np.array([c.point for c in centres]).reshape(-1, 3),
            ref_bodies=[c.side for c in centres],
            tolerance=cfg.tolerance,
            scheme=cfg.scheme,
            about_refs=bool(centres),
        )
        conv = [r["n_converged"] if r["n_converged"] is not None else r["n_large"] for r in res]
        n5 = max(conv)
        per_muscle[m.name] = {
            **({"bundles": groups[m.name]} if m.name in groups else {}),
            "max_isometric_force_N": float(force),
            "n_large": res[0]["n_large"],
            "rank": res[0]["rank"],
            "n_converged_per_pose": dict(zip([p.name for p in poses], conv, strict=True)),
            "not_converged": [p.name for p, r in zip(poses, res, strict=True) if r["n_converged"] is None],
            "levels": list(cfg.lines[m.name])
            if cfg.lines and m.name in cfg.lines
            else level_counts(core, 1, n5, cfg.levels, cfg.scheme),
            "levels_from": "study file" if cfg.lines and m.name in cfg.lines else "convergence",
            "joint_centres": [c.name for c in centres],
        }
        bar.update(1)
    return per_muscle, cores


def run_study(
    cfg: StudyConfig,
    out_dir: str | Path,
    *,
    progress: bool = False,
    report: Callable[[dict, Path], object] | None = None,
) -> dict:
    """Runs the study (see the module docstring); writes DIR/study.json and Mod1..Mod5.osim, and
    calls ``report(result, folder)`` (for example :func:`musdisc.report.study.write_study_report`,
    as ``musdisc study`` does) to add the tables, figures and report.html to the same run; returns
    study.json's content. Nothing reaches DIR unless everything, the report included, succeeds."""
    import time

    from tqdm.auto import tqdm

    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.rom import link_dataset

    t_start = time.perf_counter()
    model = read_osim(cfg.model)
    ds, groups = study_dataset(cfg, model)
    link = link_dataset(ds)
    if link is None:  # study_dataset links every dataset it returns
        raise InputError(f"study {cfg.name!r}: the study's dataset has no kinematic model")
    km = link.km
    n_models = len(cfg.levels) + 3
    if cfg.case == "tlem2":
        from musdisc.gait.body_match import match_gait

        match = match_gait(
            cfg.model,
            cfg.ik,
            cfg.external_loads,
            km,
            t0=cfg.t0,
            t1=cfg.t1,
            lowpass=cfg.lowpass,
            joints=tuple(cfg.joints),
        )
        q = match.q
    else:
        from musdisc.gait.inputs import prepare_coordinates
        from musdisc.io.motion import read_motion

        match = None
        _, q, _, _ = prepare_coordinates(
            read_motion(cfg.ik), model, cfg.t0, cfg.t1, cfg.lowpass, tool="analyze"
        )
    poses = _walking_poses(km, q)
    bar = tqdm(total=len(ds.muscles) + n_models, desc="study", unit="step", disable=not progress)
    per_muscle, cores = _discretise(cfg, ds, link, poses, bar, groups)
    t_disc = time.perf_counter() - t_start
    out = Path(out_dir)
    actuators = cfg.actuators
    # everything is made in a temporary folder beside DIR and swapped in at the end: a failure
    # leaves DIR as it was (musdisc.io.run_output)
    with run_output(out) as tmp_models, _restored_on_error(cfg, actuators):
        if cfg.case == "tlem2":
            rows, curves, models, pct, extra = _tlem_levels(
                cfg, tmp_models, ds, link, cores, per_muscle, match, bar
            )
        else:
            if cfg.reserves is not None:
                cfg.actuators = write_actuators_with_reserves(
                    cfg.actuators, model, cfg.reserves, tmp_models / "study_actuators.xml"
                )
            rows, curves, models, pct, extra = _gait2392_levels(
                cfg, tmp_models, model, ds, groups, link, cores, per_muscle, bar
            )
        bar.close()
        result = _result(cfg, rows, curves, models, pct, poses, per_muscle)
        result.update(extra)
        result["figure_lines"] = _figure_lines(cfg, per_muscle, cores, link)
        if cfg.case == "gait2392" and cfg.reserves is not None:
            result["actuators"] = str(out / "study_actuators.xml")
        result["timing_s"] = {
            "discretisation": t_disc,
            "models_and_gait_runs": time.perf_counter() - t_start - t_disc,
            **result.pop("timing_parts_s", {}),
        }
        write_text(tmp_models / "study.json", json.dumps(result, indent=1))
        if report is not None:
            report(result, tmp_models)
    if result["actuators"] is not None and cfg.case == "gait2392" and cfg.reserves is not None:
        cfg.actuators = out / "study_actuators.xml"
    return result


@contextlib.contextmanager
def _restored_on_error(cfg, actuators):
    """A failed run leaves ``cfg.actuators`` as it was (not the deleted temporary file)."""
    try:
        yield
    except BaseException:
        cfg.actuators = actuators
        raise


def _figure_lines(cfg, per_muscle, cores, link, count: int = 6) -> dict:
    """For the report's 3-D figure: the Mod1 and Mod5 lines ((n, L, 3) m, reference pose, the
    study's dataset frame) of the ``count`` muscles with the most Mod5 lines, and the centres of
    the study's joints in that frame."""
    major = sorted(
        per_muscle, key=lambda m: (-per_muscle[m]["levels"][-1], -per_muscle[m]["max_isometric_force_N"])
    )[:count]
    km = link.km
    sel = [k for k, j in enumerate(km.model["joints"]) if j["name"] in cfg.joints]
    origins = km.joint_origins(km.default_pose, sel)[0]
    centres = {km.model["joints"][k]["name"]: o.tolist() for k, o in zip(sel, origins, strict=True)}
    return {
        "muscles": {
            m: {
                "Mod1": cores[m].lines(1, cfg.scheme).tolist(),
                "Mod5": cores[m].lines(per_muscle[m]["levels"][-1], cfg.scheme).tolist(),
            }
            for m in major
        },
        "joint_centres": centres,
    }


def _level_muscle(cfg, m, core, n, link, facts=None, template=None, bundles=()):
    """One muscle of one level as a DiscretisedMuscle."""
    from musdisc.io.osim.writer import DiscretisedMuscle

    pts = core.lines(n, cfg.scheme)
    local, body_names = link.lines_in_body_frames(m, pts)
    length = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    if facts is not None:
        # TLEM: a via on a third segment (gastrocnemius' tibial vias) goes back on that segment
        for k, seg in enumerate(facts.via_segments):
            j = k + 1
            if body_names[j] != seg:
                x = np.linalg.inv(link.x_db[seg])
                local[:, j] = pts[:, j] @ x[:3, :3].T + x[:3, 3]
                body_names[j] = seg
        ratios = length / facts.element_length_m
        props = {"pennation_angle_at_optimal": facts.pennation_rad}
        wraps = facts.wraps
        base = (facts.fibre_length_m, facts.tendon_slack_length_m)
        force = m.pcsa * cfg.tension_Pa
    else:
        if template is None:
            raise ParameterError(f"muscle {m.name!r}: a level muscle needs TLEM facts or a template muscle")
        ratios = length / template["length"]
        props = {}
        wraps = ()
        base = (template["optimal_fiber_length"], template["tendon_slack_length"])
        force = m.max_force_N
    return DiscretisedMuscle(
        name=m.name,
        lines=local,
        bodies=tuple(body_names),
        max_isometric_force=force,
        shares=np.asarray(core.line_shares(n, cfg.scheme)),
        template=bundles[0] if bundles else None,
        replaces=tuple(bundles),
        properties=props,
        wraps=wraps,
        # every line keeps the template's fibre-to-tendon proportions: its optimal fibre and
        # tendon slack lengths scale with its length over the template's
        line_properties=tuple(
            {"optimal_fiber_length": base[0] * r, "tendon_slack_length": base[1] * r} for r in ratios
        ),
    )


def _gait2392_levels(cfg, tmp_models, model, ds, bundles, link, cores, per_muscle, bar):
    from musdisc.gait.pipeline import run_gait
    from musdisc.io.osim.writer import write_discretised_osim

    level_names = [f"Mod{k + 1}" for k in range(len(cfg.levels) + 2)]
    merged = {b for v in bundles.values() for b in v}
    single = [mu["name"] for mu in model["muscles"] if mu["name"] not in merged]
    lengths, _ = link.km.lengths_and_moment_arms(link.km.default_pose)
    template_props = {
        mu["name"]: {
            "length": float(lengths[0, k]),
            "optimal_fiber_length": mu["optimal_fiber_length"],
            "tendon_slack_length": mu["tendon_slack_length"],
        }
        for k, mu in enumerate(model["muscles"])
    }
    rows, curves = [], {}
    models = [(name, k) for k, name in enumerate(level_names)] + [("published", None)]
    pct = None
    for name, k in models:
        bar.set_postfix_str(name)
        counts = {}
        if k is None:
            path = cfg.model
            counts = {mu["name"]: 1 for mu in model["muscles"]}
        else:
            dm = []
            for m in ds.muscles:
                n = per_muscle[m.name]["levels"][k]
                tpl = template_props[bundles[m.name][0]]
                dm.append(
                    _level_muscle(cfg, m, cores[m.name], n, link, template=tpl, bundles=bundles[m.name])
                )
                counts[m.name] = n
            counts.update({s: 1 for s in single})
            path = tmp_models / f"{name}.osim"
            write_discretised_osim(cfg.model, path, dm, notes=f"musdisc study {cfg.name}: {name}")
        r = run_gait(
            path,
            cfg.ik,
            cfg.external_loads,
            actuators_xml=cfg.actuators,
            t0=cfg.t0,
            t1=cfg.t1,
            lowpass=cfg.lowpass,
            joints=list(cfg.joints),
        )
        pct = _percent(cfg, r.times)
        curves[name] = np.linalg.norm(r.reactions[:, :, :3], axis=2) / r.body_weight_N
        rows.append(
            {
                "level": name if k is not None else "published (gait2392, 43 per leg)",
                "total_lines": int(sum(counts.values())),
                "lines_per_muscle": counts,
                "status": status_counts(r.status),
            }
        )
        bar.update(1)
    assert pct is not None  # models is never empty (the published row)
    return rows, curves, models, pct, {}


def _tlem_levels(cfg, tmp_models, ds, link, cores, per_muscle, match, bar):
    """TLEM 2.0: every level written on the landmark-built leg (DIR/tlem2_leg.osim) and run with
    the body-matched trial (:mod:`musdisc.gait.body_match`); the published row is the 166 elements."""
    import time

    from musdisc.gait.body_match import run_matched
    from musdisc.io.osim.model_writer import write_model_osim
    from musdisc.io.osim.writer import write_discretised_osim
    from musdisc.io.tlem import read_tlem
    from musdisc.studies.tlem_elements import element_lines, part_facts

    tables = read_tlem(cfg.tlem)
    facts = part_facts(tables)
    base = write_model_osim(link.km.model, tmp_models / "tlem2_leg.osim", notes="musdisc study base model")
    level_names = [f"Mod{k + 1}" for k in range(len(cfg.levels) + 2)]
    models = [(name, k) for k, name in enumerate(level_names)] + [("published", None)]
    rows, curves, gait_s = [], {}, {}
    elements, element_notes = element_lines(tables, cfg.tension_Pa)
    selected = {m.name for m in ds.muscles}
    flexor_arms = None
    for name, k in models:
        bar.set_postfix_str(name)
        if k is None:
            dm = [e for e in elements if e.name.rsplit("_e", 1)[0] in selected]
            counts = {m: sum(1 for e in dm if e.name.rsplit("_e", 1)[0] == m) for m in per_muscle}
        else:
            dm, counts = [], {}
            for m in ds.muscles:
                n = per_muscle[m.name]["levels"][k]
                dm.append(_level_muscle(cfg, m, cores[m.name], n, link, facts=facts[m.name]))
                counts[m.name] = n
        path = tmp_models / f"{name}.osim"
        write_discretised_osim(base, path, dm, notes=f"musdisc study {cfg.name}: {name}")
        if k == 0:
            flexor_arms = _hip_flexor_arms(path)
        t = time.perf_counter()
        # ideal force generators from zero activation (the chapter's static optimisation): the
        # 1% minimum activation OpenSim imposes on a Thelen muscle would add 1% of PCSA x 1 N/mm^2
        # on every line (about 1.5 body weights of TLEM's 68 kN in all)
        r = run_matched(path, match, reserves=cfg.reserves, lower_activation=0.0, wrapping="geodesic")
        gait_s[name] = time.perf_counter() - t
        curves[name] = r.contact_BW
        rows.append(
            {
                "level": name if k is not None else f"published (TLEM 2.0, {len(dm)} elements)",
                "total_lines": int(sum(counts.values())),
                "lines_per_muscle": counts,
                "status": status_counts(r.status),
                "max_residual_N_m": float(np.max(r.residual)),
                "reserve_peak_N_m": float(np.abs(r.forces[:, len(r.muscle_names) :]).max())
                if r.actuator_names
                else 0.0,
            }
        )
        bar.update(1)
    assert flexor_arms is not None  # models starts with Mod1 (k == 0)
    pct = _percent(cfg, match.times)
    no_wrap = _without_wraps(cfg, ds, link, cores, per_muscle, facts, base, match, pct, level_names)
    extra = {
        "body_match": {
            **match.scale,
            "volunteer_mass_kg": match.volunteer_mass_kg,
            "cadaver_body_mass_kg": match.body_mass_kg,
            "notes": match.notes + element_notes,
        },
        "timing_parts_s": {f"gait_{k}": v for k, v in gait_s.items()},
        "hip_flexor_moment_arms_mm": flexor_arms,
        "without_wrapping": no_wrap,
        "tension_N_per_mm2": cfg.tension_Pa / 1e6,
    }
    return rows, curves, models, pct, extra


def _without_wraps(cfg, ds, link, cores, per_muscle, facts, base, match, pct, level_names) -> dict:
    """Mod1 and Mod5 run again with straight lines (no Table A5 cylinders): their peaks, Mod1's
    errors against that Mod5, and the Mod1 lines' hip-flexion moment arms, for the report to say
    what the wrapping does."""
    from dataclasses import replace

    from musdisc.gait.body_match import run_matched
    from musdisc.io.osim.writer import write_discretised_osim

    out, curves = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, k in ((level_names[0], 0), (level_names[-1], len(level_names) - 1)):
            dm = [
                replace(
                    _level_muscle(
                        cfg, m, cores[m.name], per_muscle[m.name]["levels"][k], link, facts=facts[m.name]
                    ),
                    wraps=(),
                )
                for m in ds.muscles
            ]
            path = Path(tmp) / f"{name}.osim"
            write_discretised_osim(base, path, dm, notes="no wrapping")
            curves[name] = run_matched(
                path, match, reserves=cfg.reserves, lower_activation=0.0, wrapping="geodesic"
            ).contact_BW
            if k == 0:
                out["hip_flexor_moment_arms_mm"] = _hip_flexor_arms(path)
    out.update(_joint_peaks(cfg.joints, curves, curves[level_names[-1]], pct))
    return out


def _joint_kind(joint: str) -> str | None:
    """The kind of a joint named hip..., knee... or ankle... (hip_r ...): "hip", "knee", "ankle" or None."""
    return next((k for k in ("hip", "knee", "ankle") if joint.startswith(k)), None)


def _joint_peaks(joints, curves: dict, ref: np.ndarray, pct: np.ndarray) -> dict:
    """For every curve (p, J) of ``curves``: per joint kind, its peaks paired with those of the
    reference curves ``ref`` (two for hip and knee, one for the ankle) with the relative errors
    (:func:`peak_errors`)."""
    idx = {}
    for jk, j in enumerate(joints):
        kind = _joint_kind(j)
        idx[jk] = (kind, find_peaks(ref[:, jk], pct, 2 if kind in ("hip", "knee") else 1))
    return {
        name: {kind: peak_errors(c[:, jk], ref[:, jk], i, pct) for jk, (kind, i) in idx.items()}
        for name, c in curves.items()
    }


def _percent(cfg, times) -> np.ndarray:
    """% of the gait cycle (cfg.cycle_s) at ``times``."""
    a, b = cfg.cycle_s if cfg.cycle_s is not None else (times[0], times[-1])
    return 100 * (np.asarray(times) - a) / (b - a)


def _hip_flexor_arms(path: Path) -> dict:
    """Hip-flexion moment arms (mm) of the iliacus, psoas and rectus femoris lines of a written
    TLEM model at the neutral pose and at 20 deg of hip extension (late stance): the report
    discusses them (with and without TLEM's wrapping cylinders)."""
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel.from_osim(path, wrapping="geodesic")
    c = km.coordinate_index("hip_flexion_r")
    q = np.zeros((2, len(km.coordinate_names)))
    q[1, c] = np.radians(-20.0)
    _, arms = km.lengths_and_moment_arms(q)
    return {
        n: [float(1e3 * arms[0, k, c]), float(1e3 * arms[1, k, c])]
        for k, n in enumerate(km.muscle_names)
        if n.startswith(("iliacus", "psoas", "rectus_femoris"))
    }


def _result(cfg, rows, curves, models, pct, poses, per_muscle) -> dict:
    """study.json: the peaks of Mod5 (first and second for hip and knee), every level's own local
    maximum near each, and the relative errors against Mod5."""
    level_names = [n for n, k in models if k is not None]
    peaks = _joint_peaks(cfg.joints, curves, curves[level_names[-1]], pct)
    for row, (name, _) in zip(rows, models, strict=True):
        row["joints"] = peaks[name]
    return {
        "study": cfg.name,
        "case": cfg.case,
        "source": cfg.source,
        "scheme": cfg.scheme,
        "tolerance": cfg.tolerance,
        "window_s": [cfg.t0, cfg.t1],
        "cycle": cfg.cycle,
        "cycle_s": list(cfg.cycle_s) if cfg.cycle_s is not None else None,
        "toe_off_percent": None if cfg.toe_off_s is None else float(_percent(cfg, [cfg.toe_off_s])[0]),
        "poses": [p.name for p in poses],
        "muscles": per_muscle,
        "levels": rows,
        "percent": np.asarray(pct).tolist(),
        "curves_BW": {name: np.asarray(curves[name]).tolist() for name, _ in models},
        "joints": list(cfg.joints),
        "actuators": None if cfg.actuators is None else str(cfg.actuators),
        "reserves_N_m": cfg.reserves,
        "thesis": {"Mod1_lines": 68, "Mod5_lines": 344, "max_error_hip_knee_pct": 14, "ankle_error_pct": 1},
        "orthoload_hip_pct_BW": _orthoload(),
    }


def peak_errors(curve, ref, idx, pct, separation_pct: float = 20.0) -> list[dict]:
    """The peaks of ``curve`` paired with the peaks ``idx`` of the reference curve ``ref`` (Mod5),
    with (F_ref - F) / F_ref in % at each. The curve's own peaks are found as the reference's
    (:func:`find_peaks`, as many, by time), so a peak that moved shows its own time
    (``t_percent``); ``ref_t_percent`` is the reference peak's. Where the curve has fewer peaks,
    its maximum within ``separation_pct / 2`` of the reference peak stands for the missing one."""
    own = find_peaks(curve, pct, len(idx), separation_pct)
    if len(own) != len(idx):
        own = []
        for i in idx:
            near = np.flatnonzero(np.abs(pct - pct[i]) <= separation_pct / 2)
            own.append(int(near[np.argmax(curve[near])]))
    out = []
    for i, ii in zip(idx, own, strict=True):
        f, f5 = float(curve[ii]), float(ref[i])
        out.append(
            {
                "peak_BW": f,
                "t_percent": float(pct[ii]),
                "ref_t_percent": float(pct[i]),
                "rel_error_pct": 100 * (f5 - f) / f5,
            }
        )
    return out


def _orthoload() -> dict | None:
    from musdisc.io import shared_data_dir

    d = shared_data_dir() / "orthoload_hip"
    if not d.is_dir():
        return None
    import xml.etree.ElementTree as ET

    mags = []
    for f in sorted(d.glob("*.xml")):
        v = []
        for e in ET.parse(f).getroot().findall("HJF_pBW"):
            if e.text is None:
                raise MalformedFileError(f"{f}: an empty <HJF_pBW> element; expected a number (body weights)")
            v.append(float(e.text))
        mags.append(float(np.linalg.norm(v)))
    return {
        "patients": len(mags),
        "mean": float(np.mean(mags)),
        "sd": float(np.std(mags, ddof=1)),
        "min": float(min(mags)),
        "max": float(max(mags)),
    }
