"""Probabilistic studies (Valente's thesis, Chapters 5 and 6): Latin-hypercube Monte Carlo of
uncertain model inputs over one or more walking trials, on Dask, restartable.

    musdisc montecarlo STUDY.toml --out DIR [--samples N] [--seed S]
                       [--scheduler ADDRESS] [--workers N] [--batch-size B] [--resume]

Two cases (``[study] case``):

* ``"osim"`` (default): an OpenSim model's own muscles (e.g. gait2392) over its own trial(s);
  inputs: the maximum isometric force of named muscles or groups (Chapter 5);
* ``"tlem2"``: the TLEM 2.0 landmark-built leg (:func:`musdisc.multibody.limb.tlem2_model`), its
  55 muscle parts discretised into lines (:mod:`musdisc.discretise`), driven by a volunteer's
  trial(s) through :mod:`musdisc.gait.body_match` (as ``musdisc study`` case tlem2); inputs: the
  maximum isometric force, the joint-centre and joint-axis landmarks (Chapter 6), the positions
  of attachment points or whole attachment areas (digitisation noise, mm; re-fitted and
  re-discretised per sample) and the number of lines per muscle.

The study file (TOML; every key checked before any work, :func:`load_montecarlo`)::

    [study]
    name = "abductor weakness"
    case = "osim"                    # or "tlem2"
    model = "...subject01_simbody.osim"   # osim: the model; tlem2: the volunteer's
    actuators = "...actuators.xml"   # osim; optional; replace_actuators = false
    lowpass = 6                      # Hz; optional
    # tlem2 only:
    tlem = "${MUSDISC_SHARED_DATA}/tlem2"
    muscles = ["gluteus_.*"]         # the parts modelled (regular expressions; default all 55)
    lines = 1                        # lines per part, or a table { gluteus_medius_anterior = 4 }
    scheme = "equal-area"            # or "strips"
    tension_N_per_mm2 = 1.0          # F0 = PCSA x tension
    reserves = 1.0                   # N m: reserve actuators on every coordinate (optional)
    joint_axes = "table"             # hinge axes: Table A6 ("table") or through the landmarks
    [[trial]]                        # one or more
    name = "walk1"
    ik = "...ik.mot"
    external_loads = "...grf.xml"
    window = [0.5, 1.6]              # s
    [outputs]
    joints = ["hip_r", "knee_r", "ankle_r"]
    peaks = { hip_r = 2, knee_r = 2, ankle_r = 1 }   # peaks of the baseline magnitude (default 1)
    muscles = ["glut_med1_r"]        # muscle forces (BW), or { abductors = ["glut_med.*_r"] } sums
    muscle_peaks = { glut_med1_r = 2 }
    on = "child"                     # osim: the reaction on the child (default) or parent body
    frame = "child"                  # osim: in ground, child (default) or parent; tlem2: child
    [sampling]
    samples = 200                    # N >= 2 x number of sampled columns
    seed = 5
    batch_size = 25
    [[inputs]]
    name = "GMedA"
    kind = "max_force"               # the default; fractions of F0
    muscles = ["glut_med1_r"]        # regular expressions (whole names); several muscles = a group
    distribution = "uniform"         # lo, hi; "normal": mean, sd; "truncnormal": mean, sd, lo, hi
    lo = 0.0
    hi = 1.0
    [[inputs]]                       # tlem2: a landmark, mm, one column per component
    name = "LE"
    kind = "landmark"
    landmark = "lateral_epicondyle"  # hip_centre, medial/lateral_epicondyle, medial/lateral_malleolus
    components = ["x", "y"]          # default x, y, z (the pelvis frame: x anterior, y up, z right)
    distribution = "normal"
    mean = 0.0
    sd = 2.0
    [[inputs]]                       # tlem2: attachment points, mm
    name = "GMedA_origin"
    kind = "attachment"
    muscles = ["gluteus_medius_anterior"]
    area = "origin"                  # origin, insertion, via or all (default)
    points = "each"                  # each point on its own (3 columns a point), or "together"
    distribution = "truncnormal"     # (the whole area moved rigidly: 3 columns)
    mean = 0.0
    sd = 1.0
    lo = -3.0
    hi = 3.0
    [[inputs]]                       # tlem2: lines per muscle (an integer column)
    name = "n_GMed"
    kind = "lines"
    muscles = ["gluteus_medius_.*"]
    distribution = "uniform"         # integers lo..hi, each with probability 1 / (hi - lo + 1);
    lo = 1                           # normal / truncnormal draws are rounded
    hi = 8

The single-trial form of the first version, a ``[trial]`` table holding ``model``, ``ik``,
``external_loads``, ``actuators``, ``t0``, ``t1`` and ``lowpass``, is still read.

What a run does:

1. the sample-independent work once (:func:`prepare`): the model, each trial's coordinates as
   OpenSim's AnalyzeTool processes them (:func:`musdisc.gait.inputs.prepare_coordinates`), the
   external loads, the actuators; tlem2: the leg, its muscle parts, their baseline shapes and
   the body-matched trials; the sampled columns and the baseline (every input at its nominal
   value: F0 at 100%, landmarks and points where the data put them, the study's line counts);
2. the Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`, seeded) mapped through each
   input's distribution: ``DIR/samples.csv``, written before any sample is run;
3. per sample (:func:`evaluate`) static optimisation and joint reaction over every trial with
   the sample's inputs, in batches on a Dask cluster (an in-process ``LocalCluster`` of worker
   processes, or ``--scheduler``'s), each finished batch written at once, atomically, as
   ``DIR/batches/batch-XXXXX.parquet``. ``--resume`` keeps the batches on disk and runs the rest:
   every sample is computed from its own inputs alone, so results do not depend on the workers,
   the batch size, the order of completion or interruptions;
4. the statistics (:func:`statistics`) into ``DIR/summary.json`` and ``DIR/outputs.csv``.

tlem2 samples: a landmark moves the joint centre it defines, the segments stay where the data put
them (the joint's offsets in both segments move by the same vector: the frames are parallel in the
neutral pose). The hip centre is its own landmark. A hinge axis passes through its two landmarks
(epicondyles: knee; malleoli: ankle; Chapter 6, after Grood & Suntay and Wu et al.): with
``joint_axes = "table"`` the Table A6 axis is turned by the rotation that takes the mean
landmarks' line onto the sample's and its centre moved with their midpoint (the baseline is the
Table A6 model of ``musdisc study``); with ``"landmarks"`` the axis is the landmarks' line and the
centre their midpoint. Two axis landmarks closer than :data:`MIN_AXIS_LANDMARK_DISTANCE_MM`, or a
line turned by more than :data:`MAX_AXIS_TURN_DEG` from the mean, make the axis degenerate: that
sample's model cannot be built (a :class:`~musdisc.errors.ModelError`). The body-matched moments
follow the sample's leg length (:func:`musdisc.gait.body_match.rescaled`). A moved attachment
point is re-fitted with its area's baseline shape (noise does not turn a line into a plane) and
the muscle re-discretised; a line count that the muscle cannot take (a plane with ``strips`` takes
even counts) is raised to the next admissible one. A muscle at 0 x F0 is left out of the model.

Reproducibility: a sample's numbers depend only on its inputs, and are bit-identical on any
machine and thread count: static optimisation warm-starts frame to frame within chunks of a fixed
number of frames (8), not of a number derived from the threads (``RAYON_NUM_THREADS``).

A sample whose static optimisation leaves frames unsolved is kept, with its frame statuses; its
outputs at an unsolved frame are excluded from that output's statistics (counted), as the thesis
excluded its untracked simulations. A sample that raises (for example a degenerate joint axis)
is recorded with its error and excluded from the statistics (counted).
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import json
import math
import os
import re
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from musdisc.errors import InputError, MalformedFileError, MissingFileError, ModelError
from musdisc.io.run_output import check_outputs

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib  # pyright: ignore[reportMissingImports]

__all__ = [
    "AXIS_LANDMARKS",
    "COMPONENTS",
    "Column",
    "Input",
    "LANDMARKS",
    "MonteCarloConfig",
    "OsimContext",
    "SampleResult",
    "TlemContext",
    "Trial",
    "evaluate",
    "latin_hypercube",
    "load_montecarlo",
    "prepare",
    "read_results",
    "run_montecarlo",
    "sample_table",
    "statistics",
]

#: components of each joint's contact force, BW: three in the output frame, then the magnitude
COMPONENTS = ("Fx", "Fy", "Fz", "F")
#: what a run writes into its --out (the report: report.html and figures/)
MONTECARLO_OUTPUTS = (
    "samples.csv", "run.json", "batches", "summary.json", "outputs.csv", "report.html", "figures"
)
SUMMARY_SCHEMA = "musdisc.montecarlo/2"
KINDS = ("max_force", "landmark", "attachment", "lines")
#: the landmarks of the TLEM leg a ``landmark`` input may move: (segment, Table A2 name); the hip
#: centre is Table A6's
LANDMARKS = {
    "hip_centre": ("pelvis", None),
    "medial_epicondyle": ("femur", "Medial Epicondyle"),
    "lateral_epicondyle": ("femur", "Lateral Epicondyle"),
    "medial_malleolus": ("tibia", "Medial Malleolus"),
    "lateral_malleolus": ("tibia", "Lateral Malleolus"),
}
#: hinge joint -> its (medial, lateral) axis landmarks
AXIS_LANDMARKS = {
    "knee_r": ("medial_epicondyle", "lateral_epicondyle"),
    "ankle_r": ("medial_malleolus", "lateral_malleolus"),
}
MIN_AXIS_LANDMARK_DISTANCE_MM = 10.0
MAX_AXIS_TURN_DEG = 45.0
_AXES = ("x", "y", "z")
#: samples of one run at most: about 6 h at 20 ms a sample on one core (README, Cost)
MAX_SAMPLES = 1_000_000
#: sampled values (samples x columns) at most: the sample table, its ranks and the outputs are held
#: in memory whole (8 bytes a value, a few copies: a few GB at this limit)
MAX_SAMPLE_VALUES = 100_000_000

# ---------------------------------------------------------------------------------------------
# the study file

Number = Annotated[float, Field(allow_inf_nan=False)]


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class StudyTable(_Table):
    name: str | None = None
    description: str | None = None
    case: Literal["osim", "tlem2"] = "osim"
    model: str | None = None
    actuators: str | None = None
    replace_actuators: bool | None = None
    lowpass: Number | None = None
    tlem: str | None = None
    muscles: list[str] | None = None
    lines: int | dict[str, int] | None = None
    scheme: Literal["equal-area", "strips"] | None = None
    tension_N_per_mm2: Number | None = None
    reserves: Number | None = None
    joint_axes: Literal["table", "landmarks"] | None = None


class LegacyTrialTable(_Table):
    model: str
    ik: str
    external_loads: str
    actuators: str | None = None
    replace_actuators: bool = False
    t0: Number
    t1: Number
    lowpass: Number | None = None


class TrialEntry(_Table):
    name: str
    ik: str
    external_loads: str
    window: list[Number]
    cycles: Literal["L", "R"] | None = None


class OutputsTable(_Table):
    joints: list[str]
    peaks: dict[str, int] | None = None
    muscles: list[str] | dict[str, list[str]] | None = None
    muscle_peaks: dict[str, int] | None = None
    on: Literal["child", "parent"] = "child"
    frame: Literal["ground", "child", "parent"] = "child"


class SamplingTable(_Table):
    samples: int = 200
    seed: int = 0
    batch_size: int = 25


class InputTable(_Table):
    name: str
    kind: Literal["max_force", "landmark", "attachment", "lines"] = "max_force"
    muscles: list[str] | None = None
    landmark: str | None = None
    area: Literal["origin", "insertion", "via", "all"] | None = None
    points: Literal["each", "together"] | None = None
    components: list[Literal["x", "y", "z"]] | None = None
    distribution: Literal["uniform", "normal", "truncnormal"] = "uniform"
    lo: Number | None = None
    hi: Number | None = None
    mean: Number | None = None
    sd: Number | None = None


class StudyFileSchema(_Table):
    study: StudyTable | None = None
    trial: list[TrialEntry]
    outputs: OutputsTable
    sampling: SamplingTable = SamplingTable()
    inputs: list[InputTable]


class LegacyStudyFileSchema(_Table):
    """The first version's single-trial form: ``[trial]`` holds the model and the window."""

    study: StudyTable | None = None
    trial: LegacyTrialTable
    outputs: OutputsTable
    sampling: SamplingTable = SamplingTable()
    inputs: list[InputTable]


#: the parameters each distribution takes (in the input's unit: fractions of F0, mm, lines)
DISTRIBUTION_KEYS = {
    "uniform": ("lo", "hi"),
    "normal": ("mean", "sd"),
    "truncnormal": ("mean", "sd", "lo", "hi"),
}
#: the unit of each kind's columns (the suffix of their names)
UNITS = {"max_force": "F0_fraction", "landmark": "mm", "attachment": "mm", "lines": "lines"}


@dataclass(frozen=True)
class Input:
    """An uncertain input: ``kind`` (max_force: a fraction of the F0 of the muscles matching
    ``patterns``; landmark: the displacement (mm) of ``landmark`` along ``components``;
    attachment: the displacement (mm) of the points of the matched muscles' ``area``, each point
    on its own or the area together; lines: the number of lines of the matched muscles), drawn
    from ``distribution`` with ``params``."""

    name: str
    patterns: tuple[str, ...]
    distribution: str
    params: dict[str, float]
    kind: str = "max_force"
    landmark: str | None = None
    area: str = "all"
    points: str = "each"
    components: tuple[str, ...] = _AXES

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """The input's values at the probabilities ``u`` (the inverse CDF); ``lines``: integers
        (uniform: lo..hi equally likely; normal, truncnormal: rounded)."""
        from scipy import stats

        p = self.params
        if self.distribution == "uniform":
            if self.kind == "lines":
                lo, hi = round(p["lo"]), round(p["hi"])
                return np.minimum(lo + np.floor(u * (hi - lo + 1)), hi).astype(float)
            return p["lo"] + u * (p["hi"] - p["lo"])
        if self.distribution == "normal":
            v = np.asarray(stats.norm.ppf(u, loc=p["mean"], scale=p["sd"]), float)
        else:
            a, b = (p["lo"] - p["mean"]) / p["sd"], (p["hi"] - p["mean"]) / p["sd"]
            v = np.asarray(stats.truncnorm.ppf(u, a, b, loc=p["mean"], scale=p["sd"]), float)
        return np.round(v) if self.kind == "lines" else v

    @property
    def unit(self) -> str:
        return UNITS[self.kind]


@dataclass(frozen=True)
class Trial:
    """One walking trial: joint angles, external loads and the analysed window (s)."""

    name: str
    ik: Path
    external_loads: Path
    t0: float
    t1: float
    cycles: str | None = None


@dataclass(frozen=True)
class MonteCarloConfig:
    path: Path
    name: str
    case: str
    model: Path
    actuators: Path | None
    replace_actuators: bool
    lowpass_Hz: float | None
    trials: tuple[Trial, ...]
    joints: tuple[str, ...]
    peaks: dict[str, int]
    muscle_outputs: tuple[tuple[str, tuple[str, ...]], ...]
    muscle_peaks: dict[str, int]
    on: str
    frame: str
    samples: int
    seed: int
    batch_size: int
    inputs: tuple[Input, ...]
    # case tlem2
    tlem: Path | None = None
    muscles: tuple[str, ...] | None = None
    lines: int = 1
    lines_per_muscle: dict[str, int] = field(default_factory=dict)
    scheme: str = "equal-area"
    tension_Pa: float = 1.0e6
    reserves: float | None = None
    joint_axes: str = "table"
    #: where N came from, for messages: "[sampling] samples" or "--samples"
    samples_key: str = "[sampling] samples"

    def fingerprint(self) -> str:
        """What makes a run's numbers: the model, trials, outputs, inputs, N and the seed (not the
        batch size, workers or scheduler)."""
        d = {
            "case": [
                self.case,
                str(self.model),
                str(self.actuators),
                self.replace_actuators,
                self.lowpass_Hz,
            ],
            "trials": [[t.name, str(t.ik), str(t.external_loads), t.t0, t.t1, t.cycles] for t in self.trials],
            "tlem": [
                str(self.tlem),
                self.muscles,
                self.lines,
                self.lines_per_muscle,
                self.scheme,
                self.tension_Pa,
                self.reserves,
                self.joint_axes,
            ],
            "outputs": [
                list(self.joints),
                self.peaks,
                [[n, list(p)] for n, p in self.muscle_outputs],
                self.muscle_peaks,
                self.on,
                self.frame,
            ],
            "inputs": [
                [
                    i.name,
                    i.kind,
                    list(i.patterns),
                    i.distribution,
                    i.params,
                    i.landmark,
                    i.area,
                    i.points,
                    list(i.components),
                ]
                for i in self.inputs
            ],
            "samples": self.samples,
            "seed": self.seed,
        }
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _where(loc: tuple[Any, ...], doc: dict) -> str:
    """The key of a pydantic location as the file spells it: ``[study] lowpass``, ``[[inputs]] 2
    ('GMedA') lo``, ``[[trial]] 0 ('walk1') window``."""
    loc = tuple(p for p in loc if p not in ("str", "int", "float", "bool"))
    if not loc:
        return "the top level"
    first = loc[0]
    arrays = ("inputs", "trial")
    if first in arrays and len(loc) > 1 and isinstance(loc[1], int):
        items = doc.get(first)
        name = (
            items[loc[1]].get("name") if isinstance(items, list) and isinstance(items[loc[1]], dict) else None
        )
        head = f"[[{first}]] {loc[1]}" + (f" ({name!r})" if isinstance(name, str) else "")
        rest = loc[2:]
    elif len(loc) > 1:
        head, rest = f"[{loc[0]}]", loc[1:]
    else:
        return f"[[{first}]]" if first in arrays and isinstance(doc.get(first), list) else f"[{first}]"
    rest = tuple(
        p for p in rest if not (isinstance(p, str) and (p.startswith("list[") or p.startswith("dict[")))
    )
    return head + ("" if not rest else " " + ".".join(str(p) for p in rest))


_EXPECTED = {
    "string_type": "a string",
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "true or false",
    "list_type": "a list ([...])",
    "dict_type": "a table",
    "model_type": "a table",
    "finite_number": "a finite number",
    "literal_error": "one of",
}


def _schema_error(err: dict, doc: dict, path: Path, schema: type[BaseModel]) -> InputError:
    import difflib
    import typing

    loc = tuple(err["loc"])
    kind = err["type"]
    if kind == "extra_forbidden":
        parent, key = loc[:-1], str(loc[-1])
        cls: Any = schema
        for p in parent:
            if isinstance(p, int) or p not in getattr(cls, "model_fields", {}):
                continue
            ann = cls.model_fields[p].annotation
            got: tuple[Any, ...] = typing.get_args(ann) or (ann,)
            args = [a for a in got if a is not type(None)]
            inner = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            if not inner:
                inner = [
                    a2
                    for a in args
                    for a2 in typing.get_args(a)
                    if isinstance(a2, type) and issubclass(a2, BaseModel)
                ]
            cls = inner[0] if inner else cls
        allowed = tuple(cls.model_fields)
        near = difflib.get_close_matches(key, allowed, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(map(repr, near))}?" if near else ""
        table = _where(parent, doc) if parent else "the top level"
        return InputError(f"{path}: unknown key {key!r} in {table}{hint} (allowed: {', '.join(allowed)})")
    if kind == "missing":
        return InputError(f"{path}: {_where(loc, doc)} is missing; see musdisc.studies.montecarlo")
    expected = _EXPECTED.get(kind, err.get("msg", "another value"))
    if kind == "literal_error":
        expected = f"one of {err.get('ctx', {}).get('expected', '')}"
    return InputError(f"{path}: {_where(loc, doc)} must be {expected}, not {err.get('input')!r:.80}")


def _file(path: Path, table: dict, key: str, where: str, optional: bool = False) -> Path | None:
    from musdisc.io.paths import exists, expand_vars, user_path

    if table.get(key) is None:
        if optional:
            return None
        raise InputError(f'{path}: {where} needs {key} = "..."')
    at = f"{path} {where} {key}"
    p = user_path(expand_vars(str(table[key]), at), at)
    p = p if p.is_absolute() else path.parent / p
    if not exists(p, at):
        raise MissingFileError(f"{path}: {where} {key} = {table[key]!r}: {p} does not exist")
    return p


def _counted_peaks(path: Path, names: Sequence[str], given: dict[str, int] | None, key: str, of: str):
    peaks = {j: 1 for j in names}
    for j, k in (given or {}).items():
        if j not in peaks:
            raise InputError(f"{path}: [outputs] {key}.{j}: {j!r} is not in [outputs] {of} {list(names)}")
        if not 1 <= k <= 5:
            raise InputError(f"{path}: [outputs] {key}.{j} = {k} must be 1 to 5")
        peaks[j] = k
    return peaks


def _check_patterns(where: str, patterns: Sequence[str], what: str = "muscles") -> None:
    if not patterns:
        raise InputError(f"{where} {what} is empty; give regular expressions of muscle names")
    for p in patterns:
        try:
            re.compile(p)
        except re.error as e:
            raise InputError(f"{where} {what}: {p!r} is not a regular expression ({e})") from None


def _input(path: Path, i: int, it: InputTable, case: str) -> Input:
    where = f"{path}: [[inputs]] {i} ({it.name!r})"
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", it.name):
        raise InputError(f"{where} name must be an identifier (letters, digits, _): it names CSV columns")
    kind = it.kind
    if kind != "max_force" and case != "tlem2":
        raise InputError(
            f'{where} kind = "{kind}" needs [study] case = "tlem2" (a landmark-built, discretised leg); '
            'an OpenSim model\'s own muscles take kind = "max_force" only'
        )
    allowed = {
        "max_force": {"muscles"},
        "lines": {"muscles"},
        "landmark": {"landmark", "components"},
        "attachment": {"muscles", "area", "points", "components"},
    }[kind]
    for key in ("muscles", "landmark", "area", "points", "components"):
        if getattr(it, key) is not None and key not in allowed:
            raise InputError(
                f"{where} {key}: not a key of kind {kind!r} (it takes {', '.join(sorted(allowed))})"
            )
    if kind == "landmark":
        if it.landmark is None:
            raise InputError(f'{where} needs landmark = "..." (one of {", ".join(LANDMARKS)})')
        if it.landmark not in LANDMARKS:
            import difflib

            near = difflib.get_close_matches(it.landmark, LANDMARKS, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise InputError(
                f"{where} landmark = {it.landmark!r} is not a landmark of the TLEM leg{hint} "
                f"(one of {', '.join(LANDMARKS)})"
            )
    else:
        _check_patterns(where, it.muscles or [])
    comps = tuple(it.components) if it.components is not None else _AXES
    if len(set(comps)) != len(comps) or not comps:
        raise InputError(f"{where} components = {list(comps)} must name each of x, y, z at most once")
    keys = DISTRIBUTION_KEYS[it.distribution]
    given = {k: getattr(it, k) for k in ("lo", "hi", "mean", "sd") if getattr(it, k) is not None}
    extra = sorted(set(given) - set(keys))
    if extra:
        raise InputError(
            f"{where} {extra[0]}: not a parameter of distribution {it.distribution!r} "
            f"(it takes {', '.join(keys)})"
        )
    missing = [k for k in keys if k not in given]
    if missing:
        raise InputError(f"{where} {missing[0]}: distribution {it.distribution!r} needs {', '.join(keys)}")
    if "lo" in given:
        if kind == "max_force" and given["lo"] < 0:
            raise InputError(f"{where} lo = {given['lo']} is negative; a fraction of F0 is >= 0")
        if kind == "lines" and given["lo"] < 1:
            raise InputError(f"{where} lo = {given['lo']} must be at least 1 line")
        if given["lo"] >= given["hi"]:
            raise InputError(f"{where} lo = {given['lo']} must be below hi = {given['hi']}")
    if kind == "lines":
        if it.distribution == "normal":
            raise InputError(f'{where}: a line count needs distribution "uniform" or "truncnormal" (lo >= 1)')
        for k in ("lo", "hi"):
            if k in given and given[k] != round(given[k]):
                raise InputError(f"{where} {k} = {given[k]} must be a whole number of lines")
        if given.get("hi", 0) > 1000:
            raise InputError(f"{where} hi = {given['hi']} lines is beyond 1000 (1 line/mm is about 200)")
    if "sd" in given and given["sd"] <= 0:
        raise InputError(f"{where} sd = {given['sd']} must be positive")
    return Input(
        it.name,
        tuple(it.muscles or ()),
        it.distribution,
        {k: float(v) for k, v in given.items()},
        kind=kind,
        landmark=it.landmark,
        area=it.area or "all",
        points=it.points or "each",
        components=comps,
    )


def known_columns(inputs: Sequence[Input]) -> int:
    """The number of sampled columns the inputs make, counting an attachment input of separate
    points as one point (their number is known once the data are read)."""
    n = 0
    for i in inputs:
        n += len(i.components) if i.kind in ("landmark", "attachment") else 1
    return n


def _check_samples(path: Path, n: int, columns: int, tables: int, key: str) -> None:
    if n > MAX_SAMPLES:
        raise InputError(
            f"{path}: {key} = {n} is more than {MAX_SAMPLES:,} samples (at about 20 ms a sample, "
            f"{MAX_SAMPLES:,} take some 6 h on one core, and every sample is held in memory for the "
            "statistics); give fewer"
        )
    if n * columns > MAX_SAMPLE_VALUES:
        raise InputError(
            f"{path}: {key} = {n} samples x {columns} sampled columns is {n * columns:,} values, more "
            f"than the {MAX_SAMPLE_VALUES:,} held in memory at most (8 bytes each, several copies); "
            "give fewer samples, or move attachment points together (points = \"together\")"
        )
    if n < 2 * columns:
        what = f"2 x {columns} inputs" + (
            f" (the sampled columns of {tables} [[inputs]])" if columns != tables else ""
        )
        raise InputError(
            f"{path}: {key} = {n} is fewer than {what}; give at least {2 * columns} "
            "(the rank correlations need more samples than inputs)"
        )


def load_montecarlo(
    path: str | Path, *, samples: int | None = None, seed: int | None = None, batch_size: int | None = None
) -> MonteCarloConfig:
    """Reads and checks a Monte Carlo study file; ``samples``, ``seed`` and ``batch_size``
    override the file's [sampling]. Every problem is an InputError naming the file and the key,
    raised before any work (the model's muscle, joint and landmark names are checked by
    :func:`prepare`, still before any sample)."""
    from musdisc.io.paths import is_file, read_text

    path = Path(path)
    if not is_file(path, "study file"):
        raise MissingFileError(f"study file {path} does not exist")
    try:
        doc = tomllib.loads(read_text(path, "study file"))
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise MalformedFileError(f"{path}: not a UTF-8 text file ({e}); save it as UTF-8") from None
    except RecursionError:
        raise MalformedFileError(f"{path}: TOML nested too deeply to read") from None
    legacy = isinstance(doc.get("trial"), dict)
    schema: type[BaseModel] = LegacyStudyFileSchema if legacy else StudyFileSchema
    try:
        s: Any = schema.model_validate(doc)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        first = min(errors, key=lambda e: (e["type"] != "extra_forbidden", -len(e["loc"])))
        raise _schema_error(dict(first), doc, path, schema) from None
    st = s.study or StudyTable()
    case = st.case
    if legacy:
        t = s.trial
        for key in ("model", "actuators", "lowpass", "replace_actuators"):
            if getattr(st, key) is not None:
                raise InputError(
                    f"{path}: [study] {key} and a single [trial] table holding the model: give the "
                    "model in [study] with [[trial]] tables (name, ik, external_loads, window), or "
                    "everything in [trial]"
                )
        model = _file(path, doc["trial"], "model", "[trial]")
        actuators = _file(path, doc["trial"], "actuators", "[trial]", optional=True)
        replace_actuators, lowpass = t.replace_actuators, t.lowpass
        if t.t1 <= t.t0:
            raise InputError(f"{path}: [trial] t0 = {t.t0} must be before t1 = {t.t1}")
        trials = (
            Trial(
                "walk",
                _file(path, doc["trial"], "ik", "[trial]"),  # type: ignore[arg-type]
                _file(path, doc["trial"], "external_loads", "[trial]"),  # type: ignore[arg-type]
                float(t.t0),
                float(t.t1),
            ),
        )
        if case != "osim":
            raise InputError(f'{path}: case = "{case}" needs [[trial]] tables and [study] model')
    else:
        study_doc = doc.get("study", {})
        model = _file(path, study_doc, "model", "[study]")
        actuators = _file(path, study_doc, "actuators", "[study]", optional=True)
        replace_actuators, lowpass = bool(st.replace_actuators), st.lowpass
        if not s.trial:
            raise InputError(f"{path}: needs at least one [[trial]] table (name, ik, external_loads, window)")
        trials_l: list[Trial] = []
        for k, tr in enumerate(s.trial):
            where = f"[[trial]] {k} ({tr.name!r})"
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", tr.name):
                raise InputError(
                    f"{path}: {where} name must be an identifier (letters, digits, _): it names columns"
                )
            if tr.name in {x.name for x in trials_l}:
                raise InputError(f"{path}: {where} name: {tr.name!r} is used by another trial")
            if len(tr.window) != 2 or tr.window[1] <= tr.window[0]:
                raise InputError(f"{path}: {where} window = {tr.window} must be [t0, t1] with t0 < t1 (s)")
            raw = doc["trial"][k]
            trials_l.append(
                Trial(
                    tr.name,
                    _file(path, raw, "ik", where),  # type: ignore[arg-type]
                    _file(path, raw, "external_loads", where),  # type: ignore[arg-type]
                    float(tr.window[0]),
                    float(tr.window[1]),
                    tr.cycles,
                )
            )
        trials = tuple(trials_l)
    if lowpass is not None and lowpass <= 0:
        raise InputError(f"{path}: [study] lowpass = {lowpass} must be positive (Hz); omit it for no filter")
    tlem_keys = ("tlem", "muscles", "lines", "scheme", "tension_N_per_mm2", "reserves", "joint_axes")
    if case == "osim":
        for key in tlem_keys:
            if getattr(st, key) is not None:
                raise InputError(f'{path}: [study] {key} applies to case = "tlem2" only')
        tlem = None
    else:
        if actuators is not None or replace_actuators:
            raise InputError(
                f'{path}: [study] actuators: case = "tlem2" takes reserves = N m (reserve actuators on '
                "every coordinate of the leg), not an actuator file"
            )
        tlem = _file(path, doc.get("study", {}), "tlem", "[study]")
        if st.muscles is not None:
            _check_patterns(f"{path}: [study]", st.muscles)
        if st.tension_N_per_mm2 is not None and st.tension_N_per_mm2 <= 0:
            raise InputError(f"{path}: [study] tension_N_per_mm2 = {st.tension_N_per_mm2} must be positive")
        if st.reserves is not None and st.reserves <= 0:
            raise InputError(
                f"{path}: [study] reserves = {st.reserves} must be positive (N m); omit it for none"
            )
    lines_default, lines_per = 1, {}
    if isinstance(st.lines, int):
        lines_default = st.lines
    elif isinstance(st.lines, dict):
        lines_per = dict(st.lines)
    for k, v in [("lines", lines_default)] + [(f"lines.{m}", n) for m, n in lines_per.items()]:
        if not 1 <= v <= 1000:
            raise InputError(f"{path}: [study] {k} = {v} must be 1 to 1000 lines")
    o = s.outputs
    if not o.joints:
        raise InputError(f'{path}: [outputs] joints is empty; name joints, e.g. joints = ["hip_r"]')
    peaks = _counted_peaks(path, o.joints, o.peaks, "peaks", "joints")
    if isinstance(o.muscles, dict):
        outs = tuple((n, tuple(p)) for n, p in o.muscles.items())
    else:
        outs = tuple((n, (re.escape(n),)) for n in (o.muscles or []))
    for n, pats in outs:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", n):
            raise InputError(
                f"{path}: [outputs] muscles: {n!r} must be a name (letters, digits, _): it names columns"
            )
        _check_patterns(f"{path}: [outputs] muscles.{n}:", pats, "patterns")
    if len({n for n, _ in outs}) != len(outs):
        raise InputError(f"{path}: [outputs] muscles names an output twice")
    muscle_peaks = _counted_peaks(path, [n for n, _ in outs], o.muscle_peaks, "muscle_peaks", "muscles")
    if case == "tlem2" and (o.on, o.frame) != ("child", "child"):
        raise InputError(
            f'{path}: [outputs] on = "{o.on}", frame = "{o.frame}": the body-matched leg gives the contact '
            'force on the child segment in its frame (on = "child", frame = "child")'
        )
    if not s.inputs:
        raise InputError(f"{path}: needs at least one [[inputs]] table")
    inputs = []
    for i, it in enumerate(s.inputs):
        inp = _input(path, i, it, case)
        if inp.name in {x.name for x in inputs}:
            raise InputError(
                f"{path}: [[inputs]] {i} ({it.name!r}) name: {it.name!r} is used by another input"
            )
        if inp.kind == "landmark":
            for x in inputs:
                both = set(x.components) & set(inp.components)
                if x.kind == "landmark" and x.landmark == inp.landmark and both:
                    raise InputError(
                        f"{path}: [[inputs]] {i} ({it.name!r}): {inp.landmark} {sorted(both)[0]} is also "
                        f"moved by {x.name!r}; each landmark component may belong to one input"
                    )
        inputs.append(inp)
    n = s.sampling.samples if samples is None else samples
    key = "[sampling] samples" if samples is None else "--samples"
    _check_samples(path, n, known_columns(inputs), len(inputs), key)
    b = s.sampling.batch_size if batch_size is None else batch_size
    b_key = "[sampling] batch_size" if batch_size is None else "--batch-size"
    if b < 1:
        raise InputError(f"{path}: {b_key} = {b} must be at least 1")
    seed_v = s.sampling.seed if seed is None else seed
    seed_key = "[sampling] seed" if seed is None else "--seed"
    if seed_v < 0:
        raise InputError(f"{path}: {seed_key} = {seed_v} must be >= 0")
    return MonteCarloConfig(
        path=path,
        name=(st.name if st.name else path.stem),
        case=case,
        model=model,  # type: ignore[arg-type]
        actuators=actuators,
        replace_actuators=replace_actuators,
        lowpass_Hz=None if lowpass is None else float(lowpass),
        trials=trials,
        joints=tuple(o.joints),
        peaks=peaks,
        muscle_outputs=outs,
        muscle_peaks=muscle_peaks,
        on=o.on,
        frame=o.frame,
        samples=int(n),
        seed=int(seed_v),
        batch_size=int(b),
        inputs=tuple(inputs),
        tlem=tlem,
        muscles=tuple(st.muscles) if st.muscles is not None else None,
        lines=int(lines_default),
        lines_per_muscle=lines_per,
        scheme=st.scheme or "equal-area",
        tension_Pa=float(st.tension_N_per_mm2 or 1.0) * 1e6,
        reserves=None if st.reserves is None else float(st.reserves),
        joint_axes=st.joint_axes or "table",
        samples_key=key,
    )


# ---------------------------------------------------------------------------------------------
# the sampled columns, the sample-independent work, and one sample


@dataclass(frozen=True)
class Column:
    """One sampled column (one dimension of the Latin hypercube): input ``input``'s value, or its
    ``component`` (0, 1, 2: x, y, z) of its ``point`` (an attachment input's k-th point moved on
    its own); ``nominal`` is the baseline's value (NaN: the study's line count)."""

    name: str
    input: int
    unit: str
    component: int | None = None
    point: int | None = None
    nominal: float = 1.0


@dataclass
class OsimTrial:
    """One trial of an OpenSim model, prepared: times (p,) s; q, qd, qdd (p, n_coordinates) rad,
    m (AnalyzeTool's states); loads (p, k, 9) in ground; rotations (p, joints, 3, 3): the output
    frame of each joint in ground."""

    name: str
    times: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    loads: np.ndarray | None
    load_bodies: list[int]
    rotations: np.ndarray


@dataclass
class OsimContext:
    """Everything a sample of case osim needs that does not depend on it (picklable, ~100 kB a
    trial for gait2392)."""

    columns: list[Column]
    inputs: list[Input]
    model: dict
    actuators_json: str
    actuator_names: list[str]
    rows: list[int]
    lower: list[float]
    upper: list[float]
    joints: list[int]
    joint_names: list[str]
    sign: float  # +1 on the child, -1 on the parent
    body_weight_N: float
    input_muscles: list[list[int]]  # model muscle indices per input
    base_F0_N: np.ndarray  # (n_muscles,)
    muscle_outputs: list[tuple[str, list[int]]]  # output name, model muscle indices
    trials: list[OsimTrial]
    windows: list[tuple[float, float]]  # per trial, s: the window, or the gait cycle found in it
    notes: list[str] = field(default_factory=list)
    case: str = "osim"
    model_key: str = ""  # sha256 of the model dict: the key of the built model in each process

    @property
    def times(self) -> list[np.ndarray]:
        return [t.times for t in self.trials]


@dataclass
class TlemContext:
    """Everything a sample of case tlem2 needs that does not depend on it: the leg's model dict
    (no muscles), the dataset frame of its bodies (x_db, (4, 4) each), the muscle parts with their
    areas' baseline shapes and line counts, the landmarks in the dataset frame (m), the
    body-matched trials (picklable)."""

    columns: list[Column]
    inputs: list[Input]
    leg: dict
    body_map: dict[str, str]
    x_db: dict[str, np.ndarray]
    muscles: list[Any]  # musdisc.model.Muscle
    shapes: list[dict[tuple[str, int], str]]
    counts: list[int]
    facts: list[Any]  # musdisc.studies.tlem_elements.PartFacts
    tension_Pa: float
    reserves: float | None
    scheme: str
    joint_axes: str
    landmarks_m: dict[str, np.ndarray]
    centres_m: dict[str, np.ndarray]
    base_axes: dict[str, np.ndarray]
    input_muscles: list[list[int]]
    input_points: list[list[tuple[int, str, int, int]]]  # (muscle, side, area, point) per input
    joint_names: list[str]
    muscle_outputs: list[tuple[str, list[int]]]
    trial_names: list[str]
    matches: list[Any]  # musdisc.gait.body_match.BodyMatch per trial
    body_weight_N: float
    windows: list[tuple[float, float]]
    notes: list[str] = field(default_factory=list)
    case: str = "tlem2"

    @property
    def times(self) -> list[np.ndarray]:
        return [m.times for m in self.matches]


Context = OsimContext | TlemContext


def _match(patterns: Sequence[str], names: Sequence[str], where: str, source: str) -> list[int]:
    """Indices of ``names`` matching any of ``patterns`` (whole names), in pattern order; an
    InputError names a pattern matching nothing."""
    idx: list[int] = []
    for p in patterns:
        rx = re.compile(p)
        hit = [i for i, m in enumerate(names) if rx.fullmatch(m)]
        if not hit:
            near = [m for m in names if rx.search(m)][:5]
            hint = f" (it is found inside {', '.join(near)}: patterns match whole names)" if near else ""
            raise InputError(
                f"{where}: {p!r} matches no muscle of {source}{hint}; its muscles are "
                f"{', '.join(names[:8])}, ..."
            )
        idx += [i for i in hit if i not in idx]
    return idx


def _input_muscles(
    cfg: MonteCarloConfig, names: Sequence[str], source: str, kinds: Sequence[str]
) -> list[list[int]]:
    """Per input: the muscles it acts on (max_force, lines, attachment; landmark: none); a muscle
    may belong to one max_force and one lines input."""
    out: list[list[int]] = []
    owner: dict[tuple[str, int], str] = {}
    for k, inp in enumerate(cfg.inputs):
        if inp.kind not in kinds:
            out.append([])
            continue
        idx = _match(inp.patterns, names, f"{cfg.path}: [[inputs]] {k} ({inp.name!r}) muscles", source)
        if inp.kind in ("max_force", "lines"):
            for i in idx:
                if (inp.kind, i) in owner:
                    raise InputError(
                        f"{cfg.path}: [[inputs]] {k} ({inp.name!r}) muscles: {names[i]!r} is also "
                        f"an input of {owner[(inp.kind, i)]!r}; each muscle may belong to one "
                        f"{inp.kind} input"
                    )
                owner[(inp.kind, i)] = inp.name
        out.append(idx)
    return out


def _muscle_outputs(cfg: MonteCarloConfig, names: Sequence[str], source: str) -> list[tuple[str, list[int]]]:
    return [
        (n, _match(p, names, f"{cfg.path}: [outputs] muscles ({n!r})", source)) for n, p in cfg.muscle_outputs
    ]


def _scalar_columns(cfg: MonteCarloConfig, points: Sequence[Sequence[Any]] | None = None) -> list[Column]:
    cols: list[Column] = []
    for k, inp in enumerate(cfg.inputs):
        if inp.kind == "max_force":
            cols.append(Column(f"{inp.name}_F0_fraction", k, "F0_fraction", nominal=1.0))
        elif inp.kind == "lines":
            cols.append(Column(f"{inp.name}_lines", k, "lines", nominal=float("nan")))
        elif inp.kind == "landmark" or inp.points == "together":
            for c in inp.components:
                cols.append(Column(f"{inp.name}_{c}_mm", k, "mm", component=_AXES.index(c), nominal=0.0))
        else:
            for p in range(len(points[k]) if points is not None else 1):
                for c in inp.components:
                    cols.append(
                        Column(
                            f"{inp.name}_p{p + 1}_{c}_mm",
                            k,
                            "mm",
                            component=_AXES.index(c),
                            point=p,
                            nominal=0.0,
                        )
                    )
    return cols


def _window(cfg: MonteCarloConfig, k: int, loads) -> tuple[float, float]:
    """Trial k's analysed window (s): its ``window``, or with ``cycles`` the first gait cycle of
    that side (heel strike to heel strike, :mod:`musdisc.gait.cycles`) within it."""
    from musdisc.gait.cycles import cycles_or_error

    tr = cfg.trials[k]
    if tr.cycles is None:
        return tr.t0, tr.t1
    where = f"{cfg.path}: [[trial]] {k} ({tr.name!r}) cycles"
    c = cycles_or_error(loads, tr.cycles, where=where, t0=tr.t0, t1=tr.t1)[0]
    return float(c.t_start), float(c.t_end)


def prepare(cfg: MonteCarloConfig) -> Context:
    """Reads the model(s), trials and actuators once; resolves the inputs' and outputs' muscle
    patterns (an InputError names a pattern that matches no muscle, or a muscle two inputs of one
    kind claim), the joints and the sampled columns; checks N >= 2 x columns."""
    ctx = _prepare_osim(cfg) if cfg.case == "osim" else _prepare_tlem(cfg)
    _check_samples(cfg.path, cfg.samples, len(ctx.columns), len(cfg.inputs), cfg.samples_key)
    return ctx


def _prepare_osim(cfg: MonteCarloConfig) -> OsimContext:
    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.gait.pipeline import actuator_spec, model_actuators, muscle_control_bounds
    from musdisc.io.loads import read_actuators, read_external_loads
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel

    model = read_osim(cfg.model)
    others = [f for f in model.get("other_forces", []) if "actuator" not in f]
    if others:
        raise InputError(
            f"{cfg.model}: {len(others)} force(s) other than muscles and actuators "
            f"({', '.join(f['name'] for f in others[:4])}); the walking analyses do not represent them"
        )
    muscles = [m["name"] for m in model["muscles"]]
    input_muscles = _input_muscles(cfg, muscles, str(cfg.model), ("max_force",))
    outputs = _muscle_outputs(cfg, muscles, str(cfg.model))
    jnames = [j["name"] for j in model["joints"]]
    for j in cfg.joints:
        if j not in jnames:
            raise InputError(
                f"{cfg.path}: [outputs] joints: {j!r} is not a joint of {cfg.model} ({', '.join(jnames)})"
            )
    km = KinematicModel(model, source=str(cfg.model))
    if km.muscle_names != muscles:
        raise InputError(f"{cfg.model}: the core orders the muscles differently from the file")
    own = [] if cfg.replace_actuators else [a for a in model_actuators(model) if a.get("enabled", True)]
    extra = read_actuators(cfg.actuators, model) if cfg.actuators is not None else []
    acts = own + [a for a in extra if a.get("enabled", True)]
    dependent = set(km.dependent_coordinates)
    rows = [
        i for i, c in enumerate(model["coordinates"]) if not c.get("locked", False) and i not in dependent
    ]
    lower, upper = muscle_control_bounds(model)
    sel = [jnames.index(j) for j in cfg.joints]
    trials, notes, windows = [], [], []
    for k, tr in enumerate(cfg.trials):
        motion = read_motion(tr.ik)
        loads = read_external_loads(tr.external_loads, model)
        windows.append(_window(cfg, k, loads))
        t0, t1 = windows[-1]
        times, q, qd, qdd = prepare_coordinates(motion, model, t0, t1, cfg.lowpass_Hz, tool="analyze")
        q, qd, qdd = km.couple_states(q, qd, qdd)
        lg, lb = loads_in_ground(km, loads, times, q)
        x = km.body_transforms(q)
        if cfg.frame == "ground":
            rot = np.broadcast_to(np.eye(3), (len(times), len(sel), 3, 3)).copy()
        else:
            side = "child" if cfg.frame == "child" else "parent"
            bodies = [model["joints"][j][side] for j in sel]
            rot = np.ascontiguousarray(x[:, bodies, :3, :3])
        trials.append(OsimTrial(tr.name, np.asarray(times, float), q, qd, qdd, lg, list(lb), rot))
        notes += [f"{tr.name}: {n}" if len(cfg.trials) > 1 else n for n in loads.notes]
    mass = sum(b["mass"] for b in model["bodies"])
    g = float(np.linalg.norm(model.get("gravity") or [0, -9.80665, 0]))
    return OsimContext(
        columns=_scalar_columns(cfg),
        inputs=list(cfg.inputs),
        model=model,
        actuators_json=json.dumps([actuator_spec(a) for a in acts]),
        actuator_names=[a["name"] for a in acts],
        rows=rows,
        lower=list(lower),
        upper=list(upper),
        joints=sel,
        joint_names=list(cfg.joints),
        sign=1.0 if cfg.on == "child" else -1.0,
        body_weight_N=float(mass * g),
        input_muscles=input_muscles,
        base_F0_N=np.array([m["max_isometric_force"] for m in model["muscles"]], float),
        muscle_outputs=outputs,
        trials=trials,
        windows=windows,
        notes=notes,
        model_key=hashlib.sha256(json.dumps(model, sort_keys=True, default=str).encode()).hexdigest(),
    )


def _prepare_tlem(cfg: MonteCarloConfig) -> TlemContext:
    from dataclasses import replace

    from musdisc.discretise.lines import build
    from musdisc.gait.body_match import match_gait
    from musdisc.io.tlem import load_tlem_dataset, read_tlem, reference_pose
    from musdisc.multibody.rom import link_dataset
    from musdisc.studies.tlem_elements import part_facts

    assert cfg.tlem is not None  # load_montecarlo requires it for case tlem2
    tables = read_tlem(cfg.tlem)
    ds = load_tlem_dataset(cfg.tlem, meshes=False)
    ds = replace(ds, kinematics={"build": "tlem2", "tlem": str(cfg.tlem), "frames": "ground"})
    names_all = [m.name for m in ds.muscles]
    if cfg.muscles is not None:
        keep = set(_match(cfg.muscles, names_all, f"{cfg.path}: [study] muscles", f"TLEM 2.0 ({cfg.tlem})"))
        ds = replace(ds, muscles=tuple(m for i, m in enumerate(ds.muscles) if i in keep))
    muscles = list(ds.muscles)
    names = [m.name for m in muscles]
    source = "the study's TLEM 2.0 muscle parts ([study] muscles)"
    for m in cfg.lines_per_muscle:
        if m not in names:
            raise InputError(
                f"{cfg.path}: [study] lines.{m}: {m!r} is not one of {source}: {', '.join(names[:6])}, ..."
            )
    link = link_dataset(ds)
    if link is None:  # the dataset was given its kinematics above
        raise InputError(f"{cfg.path}: the TLEM dataset has no kinematic model")
    km = link.km
    jnames = [j["name"] for j in km.model["joints"]]
    for j in cfg.joints:
        if j not in jnames:
            raise InputError(
                f"{cfg.path}: [outputs] joints: {j!r} is not a joint of the TLEM leg ({', '.join(jnames)})"
            )
    x0 = km.body_transforms(km.default_pose)[0]
    if not np.allclose(x0[:, :3, :3], np.eye(3), atol=1e-12):
        raise InputError(f"{cfg.tlem}: the leg's segment frames are not parallel in the neutral pose")
    ji = {n: k for k, n in enumerate(jnames)}
    centres = km.joint_origins(km.default_pose, [ji[j] for j in ("hip_r", "knee_r", "ankle_r")])[0]
    centres_m = {
        j: np.asarray(c, float) for j, c in zip(("hip_r", "knee_r", "ankle_r"), centres, strict=True)
    }
    origins = reference_pose(tables)
    a2 = {(lm.segment, lm.name): lm for lm in tables.landmarks}
    landmarks_m = {}
    for name, (seg, label) in LANDMARKS.items():
        if label is None:
            landmarks_m[name] = centres_m["hip_r"].copy()
        else:
            landmarks_m[name] = np.asarray(origins[seg] + a2[(seg, label)].position, float)
    base_axes = {j: np.asarray(km.model["joints"][ji[j]]["axes"][0]["axis"], float) for j in AXIS_LANDMARKS}
    shapes = [{(f["side"], int(f["index"])): f["shape"] for f in build(m).fits} for m in muscles]
    input_muscles = _input_muscles(cfg, names, source, ("max_force", "lines", "attachment"))
    points: list[list[tuple[int, str, int, int]]] = []
    for k, inp in enumerate(cfg.inputs):
        pts: list[tuple[int, str, int, int]] = []
        if inp.kind == "attachment":
            sides = ("origin", "insertion", "via") if inp.area == "all" else (inp.area,)
            for mi in input_muscles[k]:
                m = muscles[mi]
                for side in sides:
                    areas = {"origin": m.origins, "insertion": m.insertions, "via": m.vias}[side]
                    for ai, a in enumerate(areas):
                        pts += [(mi, side, ai, p) for p in range(len(a.points))]
            if not pts:
                raise InputError(
                    f"{cfg.path}: [[inputs]] {k} ({inp.name!r}): the muscles it names have no {inp.area} area"
                )
        points.append(pts)
    windows = [(tr.t0, tr.t1) for tr in cfg.trials]
    if any(tr.cycles is not None for tr in cfg.trials):
        from musdisc.io.loads import read_external_loads
        from musdisc.io.osim.reader import read_osim

        volunteer = read_osim(cfg.model)
        windows = [
            _window(cfg, k, read_external_loads(tr.external_loads, volunteer)) if tr.cycles else windows[k]
            for k, tr in enumerate(cfg.trials)
        ]
    matches = [
        match_gait(
            cfg.model,
            tr.ik,
            tr.external_loads,
            km,
            t0=w[0],
            t1=w[1],
            lowpass=cfg.lowpass_Hz,
            joints=tuple(cfg.joints),
        )
        for tr, w in zip(cfg.trials, windows, strict=True)
    ]
    facts_all = part_facts(tables)
    notes = list(matches[0].notes) + [n for n in link.notes]
    return TlemContext(
        columns=_scalar_columns(cfg, points),
        inputs=list(cfg.inputs),
        leg=copy.deepcopy(km.model),
        body_map=dict(link.body_map),
        x_db={k: np.asarray(v, float) for k, v in link.x_db.items()},
        muscles=muscles,
        shapes=shapes,
        counts=[int(cfg.lines_per_muscle.get(n, cfg.lines)) for n in names],
        facts=[facts_all[n] for n in names],
        tension_Pa=cfg.tension_Pa,
        reserves=cfg.reserves,
        scheme=cfg.scheme,
        joint_axes=cfg.joint_axes,
        landmarks_m=landmarks_m,
        centres_m=centres_m,
        base_axes=base_axes,
        input_muscles=input_muscles,
        input_points=points,
        joint_names=list(cfg.joints),
        muscle_outputs=_muscle_outputs(cfg, names, source),
        trial_names=[t.name for t in cfg.trials],
        matches=matches,
        body_weight_N=float(matches[0].body_weight_N),
        windows=windows,
        notes=notes,
    )


@dataclass
class SampleResult:
    """One sample's outcome, per trial: curves_BW (joints, p, 4): Fx, Fy, Fz in the output frame
    and |F|, BW; muscles_BW (muscle outputs, p) BW; solved (p,) bool: static optimisation solved
    the frame. ``lines``: the model's lines of action (tlem2; osim: its muscles)."""

    curves_BW: list[np.ndarray]
    muscles_BW: list[np.ndarray]
    solved: list[np.ndarray]
    status_counts: dict[str, int]
    max_residual: float
    lines: int = 0


def evaluate(ctx: Context, x: Sequence[float]) -> SampleResult:
    """Static optimisation and joint reaction over every trial with the sample's column values
    ``x`` (as ``ctx.columns``)."""
    if isinstance(ctx, TlemContext):
        return _evaluate_tlem(ctx, x)
    return _evaluate_osim(ctx, x)


def _add_counts(total: dict[str, int], more: dict[str, int]) -> None:
    for k, v in more.items():
        total[k] = total.get(k, 0) + int(v)


# the built model of each context, per process (a Dask worker keeps it from batch to batch: the
# context arrives unpickled with every batch, its key says it is the same model)
_MODELS: dict[str, Any] = {}
_MODELS_KEPT = 4


def _kinematic_model(ctx: OsimContext):
    from musdisc.multibody.kinematics import KinematicModel

    if not ctx.model_key:
        return KinematicModel(ctx.model)
    km = _MODELS.get(ctx.model_key)
    if km is None:
        while len(_MODELS) >= _MODELS_KEPT:
            _MODELS.pop(next(iter(_MODELS)))
        km = _MODELS[ctx.model_key] = KinematicModel(ctx.model)
    return km


def _evaluate_osim(ctx: OsimContext, x: Sequence[float]) -> SampleResult:
    from musdisc.multibody.dynamics import SolverStatus, joint_reactions, static_optimization, status_counts

    f0 = ctx.base_F0_N.copy()
    for col, v in zip(ctx.columns, x, strict=True):
        idx = ctx.input_muscles[col.input]
        f0[idx] = ctx.base_F0_N[idx] * float(v)
    # the model is built once per process (building it cost about a quarter of a sample: the
    # model's JSON); the sample's F0 go to static optimisation as each muscle's force at
    # activation 1, exactly (only static optimisation reads F0, as this strength; a re-built
    # model's F0 passed through JSON, which moved some by an ulp: solved frames then agreed to
    # 5e-14 BW, frames left unsolved, excluded from the statistics, ended elsewhere)
    km = _kinematic_model(ctx)
    nm = len(ctx.model["muscles"])
    out = SampleResult([], [], [], {}, 0.0, nm)
    for tr in ctx.trials:
        so = static_optimization(
            km,
            tr.q,
            tr.qd,
            tr.qdd,
            ctx.actuators_json,
            ctx.rows,
            tr.loads,
            tr.load_bodies,
            ctx.lower,
            ctx.upper,
            muscle_strength=np.broadcast_to(f0, (len(tr.times), nm)),
        )
        reac = joint_reactions(
            km,
            tr.q,
            tr.qd,
            tr.qdd,
            ctx.joints,
            so.forces[:, :nm],
            ctx.actuators_json,
            so.forces[:, nm:],
            tr.loads,
            tr.load_bodies,
        )
        f = ctx.sign * np.asarray(reac)[:, :, :3]  # (p, joints, 3) in ground
        local = np.einsum("pjik,pji->pjk", tr.rotations, f)  # R^T f
        mag = np.linalg.norm(f, axis=2, keepdims=True)
        out.curves_BW.append(
            np.ascontiguousarray(np.concatenate([local, mag], axis=2).transpose(1, 0, 2) / ctx.body_weight_N)
        )
        forces = np.asarray(so.forces)[:, :nm]
        out.muscles_BW.append(
            np.array([forces[:, idx].sum(axis=1) for _, idx in ctx.muscle_outputs]).reshape(-1, len(tr.times))
            / ctx.body_weight_N
        )
        out.solved.append(np.array([s == SolverStatus.SOLVED for s in so.status], bool))
        _add_counts(out.status_counts, status_counts(so.status))
        out.max_residual = max(out.max_residual, float(np.max(so.residual)) if len(so.residual) else 0.0)
    return out


def _rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3): the smallest rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-15:
        return np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k * ((1 - c) / s**2)


def leg_for_sample(ctx: TlemContext, x: Sequence[float]) -> dict:
    """The leg's model dict with the sample's landmarks (module docstring); a ModelError for a
    degenerate joint axis."""
    pos = {k: v.copy() for k, v in ctx.landmarks_m.items()}
    for col, v in zip(ctx.columns, x, strict=True):
        inp = ctx.inputs[col.input]
        if inp.kind == "landmark" and col.component is not None:
            pos[inp.landmark or ""][col.component] += 1e-3 * float(v)
    leg = copy.deepcopy(ctx.leg)
    joints = {j["name"]: j for j in leg["joints"]}

    def shift(j: dict, d: np.ndarray) -> None:
        for side in ("parent_offset", "child_offset"):
            j[side]["translation"] = [float(t) for t in np.asarray(j[side]["translation"], float) + d]

    shift(joints["hip_r"], pos["hip_centre"] - ctx.landmarks_m["hip_centre"])
    for jn, (med, lat) in AXIS_LANDMARKS.items():
        a0, b0, a1, b1 = ctx.landmarks_m[med], ctx.landmarks_m[lat], pos[med], pos[lat]
        dist_mm = 1e3 * float(np.linalg.norm(b1 - a1))
        if dist_mm < MIN_AXIS_LANDMARK_DISTANCE_MM:
            raise ModelError(
                f"the {jn} axis is degenerate: its landmarks {med} and {lat} are {dist_mm:.1f} mm apart "
                f"(< {MIN_AXIS_LANDMARK_DISTANCE_MM:g} mm); the model cannot be built"
            )
        d0 = (b0 - a0) / np.linalg.norm(b0 - a0)
        d1 = (b1 - a1) / np.linalg.norm(b1 - a1)
        turn = math.degrees(math.acos(float(np.clip(d0 @ d1, -1.0, 1.0))))
        if turn > MAX_AXIS_TURN_DEG:
            raise ModelError(
                f"the {jn} axis is degenerate: the line through {med} and {lat} turned {turn:.0f} deg "
                f"(> {MAX_AXIS_TURN_DEG:g}) from the mean landmarks'; the model cannot be built"
            )
        mid0, mid1 = (a0 + b0) / 2, (a1 + b1) / 2
        if ctx.joint_axes == "table":
            axis = _rotation(d0, d1) @ ctx.base_axes[jn]
            shift(joints[jn], mid1 - mid0)
        else:
            axis = d1
            shift(joints[jn], mid1 - ctx.centres_m[jn])
        axis = axis / np.linalg.norm(axis)
        joints[jn]["axes"][0]["axis"] = [float(v) for v in (axis if axis[2] >= 0 else -axis)]
    return leg


def muscles_for_sample(ctx: TlemContext, x: Sequence[float], link) -> tuple[list[Any], list[int]]:
    """The sample's muscle parts as DiscretisedMuscles (lines in the link's body frames), and the
    index (into ctx.muscles) of each; a part at 0 x F0 is left out."""
    from dataclasses import replace

    from musdisc.discretise.lines import build
    from musdisc.io.osim.writer import DiscretisedMuscle

    frac = np.ones(len(ctx.muscles))
    counts = list(ctx.counts)
    moved: dict[tuple[int, str, int], np.ndarray] = {}
    for col, v in zip(ctx.columns, x, strict=True):
        inp = ctx.inputs[col.input]
        if inp.kind == "max_force":
            frac[ctx.input_muscles[col.input]] = float(v)
        elif inp.kind == "lines":
            if np.isfinite(v):
                for mi in ctx.input_muscles[col.input]:
                    counts[mi] = int(round(float(v)))
        elif inp.kind == "attachment" and col.component is not None:
            pts = (
                ctx.input_points[col.input] if col.point is None else [ctx.input_points[col.input][col.point]]
            )
            for mi, side, ai, p in pts:
                m = ctx.muscles[mi]
                area = {"origin": m.origins, "insertion": m.insertions, "via": m.vias}[side][ai]
                d = moved.setdefault((mi, side, ai), np.zeros_like(area.points))
                d[p, col.component] += 1e-3 * float(v)
    out, which = [], []
    for mi, m in enumerate(ctx.muscles):
        if frac[mi] == 0.0:
            continue
        if any(key[0] == mi for key in moved):

            def areas(side: str, items, mi=mi):
                return tuple(
                    replace(
                        a,
                        points=a.points + moved.get((mi, side, k), 0.0),
                        shape=ctx.shapes[mi].get((side, k), a.shape),
                    )
                    for k, a in enumerate(items)
                )

            m = replace(
                m,
                origins=areas("origin", m.origins),
                insertions=areas("insertion", m.insertions),
                vias=areas("via", m.vias),
            )
        core = build(m)
        n = (
            counts[mi]
            if core.admissible(counts[mi], ctx.scheme)
            else core.next_admissible(counts[mi], ctx.scheme)
        )
        pts = core.lines(n, ctx.scheme)
        local, bodies = link.lines_in_body_frames(m, pts)
        facts = ctx.facts[mi]
        for k, seg in enumerate(facts.via_segments):
            j = k + 1
            if bodies[j] != seg:  # TLEM: a via on a third segment (gastrocnemius' tibial vias)
                inv = np.linalg.inv(ctx.x_db[seg])
                local[:, j] = pts[:, j] @ inv[:3, :3].T + inv[:3, 3]
                bodies[j] = seg
        ratios = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1) / facts.element_length_m
        out.append(
            DiscretisedMuscle(
                name=m.name,
                lines=local,
                bodies=tuple(bodies),
                max_isometric_force=m.pcsa * ctx.tension_Pa * float(frac[mi]),
                shares=np.asarray(core.line_shares(n, ctx.scheme)),
                properties={"pennation_angle_at_optimal": facts.pennation_rad},
                wraps=facts.wraps,
                line_properties=tuple(
                    {
                        "optimal_fiber_length": facts.fibre_length_m * r,
                        "tendon_slack_length": facts.tendon_slack_length_m * r,
                    }
                    for r in ratios
                ),
            )
        )
        which.append(mi)
    return out, which


def _evaluate_tlem(ctx: TlemContext, x: Sequence[float]) -> SampleResult:
    from musdisc.gait.body_match import rescaled, run_matched
    from musdisc.io.osim.model_writer import write_model_osim
    from musdisc.io.osim.reader import read_osim
    from musdisc.io.osim.writer import write_discretised_osim
    from musdisc.multibody.dynamics import SolverStatus, status_counts
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.rom import KinematicLink

    leg = leg_for_sample(ctx, x)
    km = KinematicModel(leg, source="the sample's TLEM leg")
    link = KinematicLink(km, ctx.body_map, ctx.x_db, source="the sample's TLEM leg")
    dm, which = muscles_for_sample(ctx, x, link)
    with tempfile.TemporaryDirectory(prefix="musdisc-montecarlo-") as tmp:
        base = write_model_osim(leg, Path(tmp) / "leg.osim", notes="musdisc montecarlo sample")
        md = read_osim(
            write_discretised_osim(base, Path(tmp) / "sample.osim", dm, notes="musdisc montecarlo")
        )
    owner = {line: mi for d, mi in zip(dm, which, strict=True) for line in d.line_names}
    line_muscle = np.array([owner[mu["name"]] for mu in md["muscles"]], int)
    out = SampleResult([], [], [], {}, 0.0, len(md["muscles"]))
    for match in ctx.matches:
        r = run_matched(
            md, rescaled(match, km), reserves=ctx.reserves, lower_activation=0.0, wrapping="geodesic"
        )
        bw = match.body_weight_N
        mag = np.linalg.norm(r.contact, axis=2, keepdims=True)
        out.curves_BW.append(
            np.ascontiguousarray(np.concatenate([r.contact, mag], axis=2).transpose(1, 0, 2) / bw)
        )
        forces = np.asarray(r.forces)[:, : len(line_muscle)]
        out.muscles_BW.append(
            np.array(
                [forces[:, np.isin(line_muscle, idx)].sum(axis=1) for _, idx in ctx.muscle_outputs]
            ).reshape(-1, len(match.times))
            / bw
        )
        out.solved.append(np.array([s == SolverStatus.SOLVED for s in r.status], bool))
        _add_counts(out.status_counts, status_counts(r.status))
        out.max_residual = max(out.max_residual, float(np.max(r.residual)) if len(r.residual) else 0.0)
    return out


def run_batch(ctx: Context, sample_ids: Sequence[int], x: np.ndarray) -> dict[str, Any]:
    """The columns of one batch: every sample's outcome, never an exception (a sample that raises
    is recorded with its error). Runs on a Dask worker."""
    n, nj, nmo = len(sample_ids), len(ctx.joint_names), len(ctx.muscle_outputs)
    times = ctx.times
    curves = [np.full((n, nj, len(t), 4), np.nan) for t in times]
    muscles = [np.full((n, nmo, len(t)), np.nan) for t in times]
    solved = [np.zeros((n, len(t)), bool) for t in times]
    ok = np.zeros(n, bool)
    errors, counts = [""] * n, ["{}"] * n
    residual = np.full(n, np.nan)
    seconds = np.zeros(n)
    lines = np.zeros(n, np.int64)
    for k in range(n):
        t = time.perf_counter()
        try:
            r = evaluate(ctx, x[k])
        except Exception as e:  # recorded, excluded from the statistics with a count
            errors[k] = f"{type(e).__name__}: {e}"
        else:
            for i in range(len(times)):
                curves[i][k], muscles[i][k], solved[i][k] = r.curves_BW[i], r.muscles_BW[i], r.solved[i]
            ok[k], residual[k], lines[k] = True, r.max_residual, r.lines
            counts[k] = json.dumps(r.status_counts)
        seconds[k] = time.perf_counter() - t
    return {
        "sample": np.asarray(sample_ids, np.int64),
        "x": np.asarray(x, float),
        "ok": ok,
        "error": errors,
        "status_counts": counts,
        "max_residual": residual,
        "seconds": seconds,
        "lines": lines,
        "trials": [
            {"solved": solved[i], "curves_BW": curves[i], "muscles_BW": muscles[i]} for i in range(len(times))
        ],
    }


# ---------------------------------------------------------------------------------------------
# samples, batches on disk


def latin_hypercube(d: int, n: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1): scipy's LatinHypercube (random within strata), seeded."""
    from scipy.stats import qmc

    try:
        engine = qmc.LatinHypercube(d=d, rng=np.random.default_rng(seed))  # scipy >= 1.15
    except TypeError:  # pragma: no cover - older scipy
        engine = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed))  # type: ignore[call-arg]
    return engine.random(n)


def sample_table(cfg: MonteCarloConfig, columns: Sequence[Column]) -> np.ndarray:
    """(N, columns) the Latin hypercube through each column's input distribution (fractions of
    F0, mm, line counts)."""
    u = latin_hypercube(len(columns), cfg.samples, cfg.seed)
    x = np.column_stack([cfg.inputs[c.input].ppf(u[:, k]) for k, c in enumerate(columns)])
    for k, c in enumerate(columns):
        inp = cfg.inputs[c.input]
        bad = np.flatnonzero(~np.isfinite(x[:, k]) | ((x[:, k] < 0) if inp.kind == "max_force" else False))
        if len(bad):
            raise InputError(
                f"{cfg.path}: [[inputs]] {c.input} ({inp.name!r}): sample {bad[0]} is {x[bad[0], k]:.4g} "
                'x F0 (negative); use distribution = "truncnormal" with lo = 0'
            )
    return x


def _samples_csv(columns: Sequence[Column], x: np.ndarray) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["sample", *[c.name for c in columns]])
    for i, row in enumerate(x):
        w.writerow([i, *[repr(float(v)) for v in row]])
    return buf.getvalue()


def _read_samples_csv(path: Path, cfg: MonteCarloConfig, columns: Sequence[Column]) -> np.ndarray:
    rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    head = ["sample", *[c.name for c in columns]]
    if not rows or rows[0] != head or len(rows) != cfg.samples + 1:
        raise InputError(
            f"{path}: not this study's sample table ({cfg.samples} rows of {', '.join(head[:6])}...); "
            "choose another --out or run without --resume into an empty folder"
        )
    return np.array([[float(v) for v in r[1:]] for r in rows[1:]], float)


def _batch_path(out: Path, b: int) -> Path:
    return out / "batches" / f"batch-{b:05d}.parquet"


def _write_batch(path: Path, res: dict[str, Any], meta: dict) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from musdisc.io.atomic import atomic_path

    infeasible = sum((~t["solved"]).sum(axis=1) for t in res["trials"]) * res["ok"]
    cols: dict[str, Any] = {
        "sample": pa.array(res["sample"], pa.int64()),
        "ok": pa.array(res["ok"], pa.bool_()),
        "error": pa.array(res["error"], pa.string()),
        "status_counts": pa.array(res["status_counts"], pa.string()),
        "infeasible_frames": pa.array(np.asarray(infeasible, np.int32), pa.int32()),
        "max_residual": pa.array(res["max_residual"], pa.float64()),
        "seconds": pa.array(res["seconds"], pa.float64()),
        "lines": pa.array(res["lines"], pa.int64()),
    }
    for k, c in enumerate(meta["columns"]):
        cols[c["name"]] = pa.array(res["x"][:, k], pa.float64())
    for tr, t in zip(meta["trials"], res["trials"], strict=True):
        pre = f"{tr['name']}/"
        cols[pre + "solved"] = pa.array([list(map(bool, s)) for s in t["solved"]], pa.list_(pa.bool_()))
        for j, name in enumerate(meta["joints"]):
            for c, comp in enumerate(COMPONENTS):
                cols[f"{pre}{name}_{comp}_BW"] = pa.array(
                    [list(v) for v in t["curves_BW"][:, j, :, c]], pa.list_(pa.float64())
                )
        for m, name in enumerate(meta["muscle_outputs"]):
            cols[f"{pre}muscle/{name}_BW"] = pa.array(
                [list(v) for v in t["muscles_BW"][:, m]], pa.list_(pa.float64())
            )
    table = pa.table(cols)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_results(out_dir: str | Path) -> dict[str, Any]:
    """Every batch of a run folder, in sample order: ``sample`` (n,), ``ok``, ``error``,
    ``infeasible_frames`` (summed over the trials), ``x`` (n, columns), ``lines``, and per trial
    (``trials[name]``) ``solved`` (n, p), ``curves_BW`` (n, joints, p, 4) and ``muscles_BW``
    (n, muscle outputs, p); the run's ``meta`` (run.json)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out_dir)
    meta = json.loads((out / "run.json").read_text(encoding="utf-8"))
    files = sorted((out / "batches").glob("batch-*.parquet"))
    if not files:
        raise InputError(f"{out}: no batches (batches/batch-*.parquet); run musdisc montecarlo first")
    t = pa.concat_tables([pq.read_table(f) for f in files])
    order = np.argsort(np.asarray(t.column("sample")), kind="stable")
    t = t.take(pa.array(order))
    n = t.num_rows

    def lists(name: str, dtype, p: int) -> np.ndarray:
        flat = np.asarray(t.column(name).combine_chunks().flatten(), dtype)
        return flat.reshape(n, p)

    trials = {}
    for tr in meta["trials"]:
        p, pre = len(tr["times_s"]), f"{tr['name']}/"
        curves = (
            np.stack(
                [
                    np.stack([lists(f"{pre}{j}_{c}_BW", float, p) for c in COMPONENTS], axis=-1)
                    for j in meta["joints"]
                ],
                axis=1,
            )
            if n
            else np.zeros((0, len(meta["joints"]), p, 4))
        )
        mus = (
            np.stack([lists(f"{pre}muscle/{m}_BW", float, p) for m in meta["muscle_outputs"]], axis=1)
            if n and meta["muscle_outputs"]
            else np.zeros((n, len(meta["muscle_outputs"]), p))
        )
        trials[tr["name"]] = {
            "solved": lists(pre + "solved", bool, p),
            "curves_BW": curves,
            "muscles_BW": mus,
        }
    return {
        "meta": meta,
        "sample": np.asarray(t.column("sample"), np.int64),
        "ok": np.asarray(t.column("ok"), bool),
        "error": t.column("error").to_pylist(),
        "status_counts": [json.loads(s) for s in t.column("status_counts").to_pylist()],
        "infeasible_frames": np.asarray(t.column("infeasible_frames"), np.int64),
        "max_residual": np.asarray(t.column("max_residual"), float),
        "seconds": np.asarray(t.column("seconds"), float),
        "lines": np.asarray(t.column("lines"), np.int64),
        "x": np.column_stack([np.asarray(t.column(c["name"]), float) for c in meta["columns"]])
        if meta["columns"]
        else np.zeros((n, 0)),
        "trials": trials,
    }


# ---------------------------------------------------------------------------------------------
# statistics


def _peak_frames(curve: np.ndarray, k: int) -> list[int]:
    """The frames of the k most prominent local maxima of ``curve`` (at least a tenth of the
    frames apart; the gait curves' double peaks, not a shoulder beside the highest), in time
    order; filled with the highest remaining frames when the curve has fewer peaks."""
    from scipy.signal import find_peaks

    idx, props = find_peaks(curve, distance=max(1, len(curve) // 10), prominence=0.0)
    order = np.argsort(-props["prominences"], kind="stable")
    idx = [int(idx[i]) for i in order[:k]]
    if len(idx) < k:
        for i in np.argsort(-curve):
            if len(idx) >= k:
                break
            if all(abs(int(i) - j) >= max(1, len(curve) // 10) for j in idx):
                idx.append(int(i))
    return sorted(int(i) for i in idx)


def _f(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def _prcc(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Partial rank correlation coefficients (and p-values) of y with each column of x: the
    correlation of the residuals of rank(x_i) and rank(y) regressed linearly on the other
    inputs' ranks."""
    from scipy import stats

    n, d = x.shape
    rx = np.column_stack([stats.rankdata(x[:, i]) for i in range(d)])
    ry = stats.rankdata(y)
    r = np.full(d, np.nan)
    pv = np.full(d, np.nan)
    dof = n - 2 - (d - 1)
    for i in range(d):
        a = np.column_stack([np.ones(n), np.delete(rx, i, axis=1)])
        ex = rx[:, i] - a @ np.linalg.lstsq(a, rx[:, i], rcond=None)[0]
        ey = ry - a @ np.linalg.lstsq(a, ry, rcond=None)[0]
        den = math.sqrt(float(ex @ ex) * float(ey @ ey))
        if den <= 1e-12 * n or dof < 1:
            continue
        r[i] = float(np.clip(ex @ ey / den, -1.0, 1.0))
        tval = r[i] * math.sqrt(dof / max(1e-300, 1 - r[i] ** 2))
        pv[i] = float(2 * stats.t.sf(abs(tval), dof))
    return r, pv


def _convergence(v: np.ndarray) -> dict[str, Any]:
    """Running mean and SD over the first n samples (n = 2..N, at most ~100 points) and the
    thesis's criterion: relative variation over the last 10% of the samples below 5% of the final
    value."""
    n = len(v)
    if n < 2:
        return {"n": [], "mean_BW": [], "sd_BW": []}
    c1 = np.cumsum(v)
    c2 = np.cumsum(v * v)
    k = np.arange(1, n + 1)
    mean = c1 / k
    var = np.maximum(c2 - k * mean**2, 0.0) / np.maximum(k - 1, 1)
    sd = np.sqrt(var)
    grid = np.unique(np.linspace(1, n - 1, min(n - 1, 100)).round().astype(int))
    tail = slice(max(1, int(math.floor(0.9 * n)) - 1), n)

    def variation(a: np.ndarray) -> float | None:
        final = a[-1]
        return _f(float(np.max(np.abs(a[tail] - final)) / abs(final) * 100)) if final != 0 else None

    vm, vs = variation(mean), variation(sd)
    return {
        "n": [int(i + 1) for i in grid],
        "mean_BW": [float(mean[i]) for i in grid],
        "sd_BW": [float(sd[i]) for i in grid],
        "last_10pct_variation_mean_pct": vm,
        "last_10pct_variation_sd_pct": vs,
        "converged_5pct": bool(vm is not None and vs is not None and vm < 5 and vs < 5),
    }


def _sensitivity(xs: np.ndarray, v: np.ndarray, names: Sequence[str]) -> list[dict[str, Any]]:
    """Spearman's rho and the PRCC of v with each column of xs, ranked by |PRCC|; empty when
    there are too few samples or v does not vary."""
    from scipy import stats

    if len(v) <= xs.shape[1] + 2 or np.ptp(v) <= 0:
        return []
    live = [i for i in range(xs.shape[1]) if np.ptp(xs[:, i]) > 0]
    pr, pp = np.full(len(names), np.nan), np.full(len(names), np.nan)
    if live:
        pr_l, pp_l = _prcc(xs[:, live], v)
        pr[live], pp[live] = pr_l, pp_l
    sens = []
    for i, name in enumerate(names):
        if i in live:
            sr = stats.spearmanr(xs[:, i], v)
            rho, p = float(sr[0]), float(sr[1])  # type: ignore[arg-type]
        else:
            rho, p = float("nan"), float("nan")
        sens.append(
            {
                "input": name,
                "spearman_rho": _f(rho),
                "spearman_p": _f(p),
                "prcc": _f(pr[i]),
                "prcc_p": _f(pp[i]),
            }
        )
    sens.sort(key=lambda s: -abs(s["prcc"] if s["prcc"] is not None else 0.0))
    return sens


def _output_row(
    name: str, v: np.ndarray, b: float, xs: np.ndarray, columns: Sequence[str], n_unsolved: int, **where: Any
) -> dict[str, Any]:
    mean = float(np.mean(v)) if len(v) else float("nan")
    sd = float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")
    return {
        "name": name,
        **where,
        "baseline_BW": b,
        "n_samples": int(len(v)),
        "n_excluded_unsolved_frame": n_unsolved,
        "mean_BW": _f(mean),
        "sd_BW": _f(sd),
        "cv_pct": _f(100 * sd / abs(mean)) if len(v) > 1 and mean != 0 else None,
        "min_BW": _f(float(np.min(v))) if len(v) else None,
        "max_BW": _f(float(np.max(v))) if len(v) else None,
        "mean_difference_from_baseline_pct": _f(float(np.mean((v - b) / abs(b)) * 100))
        if len(v) and abs(b) >= 0.01
        else None,
        "sensitivity": _sensitivity(xs, v, columns),
        "convergence": _convergence(v),
    }


def _band(values: np.ndarray, solved: np.ndarray, baseline: np.ndarray) -> dict[str, list]:
    """Mean and SD per frame over the samples that solved that frame (BW), beside the baseline."""
    cv = np.where(solved, values, np.nan)
    with np.errstate(all="ignore"):
        n_f = np.sum(np.isfinite(cv), axis=0)
        mean = np.where(n_f > 0, np.nansum(cv, axis=0) / np.maximum(n_f, 1), np.nan)
        dev = np.where(np.isfinite(cv), cv - mean, 0.0)
        sd = np.where(n_f > 1, np.sqrt(np.sum(dev**2, axis=0) / np.maximum(n_f - 1, 1)), np.nan)
    return {
        "baseline_BW": [float(v) for v in baseline],
        "mean_BW": [_f(v) for v in mean],
        "sd_BW": [_f(v) for v in sd],
    }


def statistics(res: dict[str, Any], baseline: SampleResult) -> dict[str, Any]:
    """Chapter 5's statistics at the peaks of the baseline curves (summary.json's ``outputs``:
    contact force components and magnitudes per joint, muscle forces; per trial), the curves'
    mean and SD per frame, and the counts of excluded samples."""
    meta = res["meta"]
    ok = res["ok"]
    columns = [c["name"] for c in meta["columns"]]
    x_all = res["x"]
    many = len(meta["trials"]) > 1
    outputs, curves = [], {}
    for ti, tr in enumerate(meta["trials"]):
        tname, times = tr["name"], np.asarray(tr["times_s"])
        r = res["trials"][tname]
        pre = f"{tname}_" if many else ""
        for j, joint in enumerate(meta["joints"]):
            frames = _peak_frames(baseline.curves_BW[ti][j, :, 3], int(meta["peaks"][joint]))
            for k, fr in enumerate(frames):
                use = ok & r["solved"][:, fr]
                for c, comp in enumerate(COMPONENTS):
                    outputs.append(
                        _output_row(
                            f"{pre}{joint}_peak{k + 1}_{comp}_BW",
                            r["curves_BW"][use, j, fr, c],
                            float(baseline.curves_BW[ti][j, fr, c]),
                            x_all[use],
                            columns,
                            int(np.sum(ok & ~r["solved"][:, fr])),
                            kind="contact",
                            trial=tname,
                            joint=joint,
                            muscle=None,
                            peak=k + 1,
                            component=comp,
                            frame=fr,
                            time_s=float(times[fr]),
                        )
                    )
        for m, mname in enumerate(meta["muscle_outputs"]):
            frames = _peak_frames(baseline.muscles_BW[ti][m], int(meta["muscle_peaks"][mname]))
            for k, fr in enumerate(frames):
                use = ok & r["solved"][:, fr]
                outputs.append(
                    _output_row(
                        f"{pre}{mname}_peak{k + 1}_BW",
                        r["muscles_BW"][use, m, fr],
                        float(baseline.muscles_BW[ti][m, fr]),
                        x_all[use],
                        columns,
                        int(np.sum(ok & ~r["solved"][:, fr])),
                        kind="muscle",
                        trial=tname,
                        joint=None,
                        muscle=mname,
                        peak=k + 1,
                        component="F",
                        frame=fr,
                        time_s=float(times[fr]),
                    )
                )
        solved = r["solved"][ok]
        curves[tname] = {
            "joints": {
                joint: {
                    comp: _band(r["curves_BW"][ok, j, :, c], solved, baseline.curves_BW[ti][j, :, c])
                    for c, comp in enumerate(COMPONENTS)
                }
                for j, joint in enumerate(meta["joints"])
            },
            "muscles": {
                mname: _band(r["muscles_BW"][ok, m], solved, baseline.muscles_BW[ti][m])
                for m, mname in enumerate(meta["muscle_outputs"])
            },
        }
    errors = [e for e, o in zip(res["error"], ok, strict=True) if not o]
    total_status: dict[str, int] = {}
    for sc in res["status_counts"]:
        _add_counts(total_status, sc)
    return {
        "outputs": outputs,
        "curves": curves,
        "samples": {
            "n": int(len(ok)),
            "n_ok": int(ok.sum()),
            "n_failed": int((~ok).sum()),
            "failed_by_error": dict(Counter(e.split(":", 1)[0] for e in errors).most_common()),
            "failures": [
                {"sample": int(s), "error": e}
                for s, e, o in zip(res["sample"], res["error"], ok, strict=True)
                if not o
            ][:20],
            "n_with_infeasible_frames": int(np.sum(ok & (res["infeasible_frames"] > 0))),
            "infeasible_frames_total": int(res["infeasible_frames"][ok].sum()),
            "infeasible_frames_per_sample": [int(v) for v in np.where(ok, res["infeasible_frames"], -1)],
            "so_status_frames": dict(sorted(total_status.items())),
            "first_errors": sorted(set(errors))[:5],
            "lines_of_action": {
                "min": int(res["lines"][ok].min()),
                "max": int(res["lines"][ok].max()),
                "mean": float(res["lines"][ok].mean()),
            }
            if ok.any()
            else None,
            "mean_seconds_per_sample": _f(float(np.mean(res["seconds"]))) if len(ok) else None,
        },
    }


# ---------------------------------------------------------------------------------------------
# the run


def _batches(n: int, size: int) -> list[list[int]]:
    return [list(range(s, min(n, s + size))) for s in range(0, n, size)]


# modules a local cluster's workers import as they start (while the driver prepares the study),
# not on their first batch
_WORKER_PRELOAD = ["musdisc.studies.montecarlo", "musdisc.multibody.dynamics", "musdisc.multibody.kinematics"]


# a local cluster's housekeeping, made cheaper (measured idle on this 2-core machine: 0.12 s of CPU
# a second for the scheduler and 2 workers with distributed's defaults, 0.02 s with these, which
# a run's wall time feels when other jobs hold the cores): no statistical profiler in the workers
# (it feeds the dashboard, which is off), the event loops' tick, the system monitor and the
# memory monitor less often, no work stealing (the batches have no dependencies: the scheduler
# queues them and hands each to the next free worker)
_QUIET_CLUSTER: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}


def _worker_threads(n_workers: int) -> int:
    """The Rust core's threads (rayon) in each of a local cluster's ``n_workers`` processes: the
    cores shared out, so that workers x threads = cores (not cores x cores threads)."""
    return max(1, (os.cpu_count() or 1) // max(1, n_workers))


class _Dask:
    """The Dask client of a run. A local cluster's scheduler starts at once and its worker
    processes in the background (spawned, importing musdisc) while the driver prepares the study;
    :meth:`connect` returns the client once a worker is up (and raises if none could start). With
    ``scheduler`` the client connects on :meth:`connect`. :meth:`release` closes the client and
    the local cluster in a thread once the last batch is in (while the driver computes the
    statistics); :meth:`close` waits for that."""

    def __init__(self, scheduler: str | None, workers: int | None):
        self.scheduler = scheduler
        self.n_workers = workers or os.cpu_count() or 1
        self.client: Any = None
        self.cluster: Any = None
        self.closing: threading.Thread | None = None
        if scheduler is None:
            self._start()

    def _start(self) -> None:
        import logging

        import dask.config
        from dask.distributed import LocalCluster

        n = self.n_workers
        # Each worker runs the core on cores / workers threads (RAYON_NUM_THREADS, unless set
        # here already): n workers of as many threads as cores would put n x cores threads on the
        # cores; the numbers do not depend on the thread count (fixed warm-start chunks, module
        # docstring). No dashboard (None: typed as str in distributed's signature), worker logs
        # above ERROR only.
        env = {"RAYON_NUM_THREADS": os.environ.get("RAYON_NUM_THREADS") or str(_worker_threads(n))}
        # (the scheduler's HTTP server, without the dashboard, on a free port: not 8787, which
        # another cluster on the machine may hold, with a warning)
        quiet: dict[str, Any] = {
            "dashboard_address": None,
            "scheduler_kwargs": {"dashboard_address": ":0"},
            "silence_logs": logging.ERROR,
        }
        with dask.config.set(_QUIET_CLUSTER):  # the scheduler's, in this process
            # the scheduler starts here, in the cluster's event loop, while this thread waits (it
            # hooks distributed's GC diagnosis into the gc module: not while this thread collects)
            self.cluster = LocalCluster(
                n_workers=0,
                threads_per_worker=1,
                processes=True,
                env=env,
                preload=_WORKER_PRELOAD,
                # the workers' config: their nannies are made in scale, after this block
                config=copy.deepcopy(dask.config.config),
                **quiet,
            )
        self.cluster.scale(n)  # returns at once; the event loop spawns the worker processes

    def connect(self):
        from dask.distributed import Client

        if self.client is not None:
            return self.client
        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout="30s")
            except (OSError, TimeoutError) as e:
                raise InputError(
                    f"--scheduler {self.scheduler}: no Dask scheduler answers there ({type(e).__name__}: "
                    f"{e}); start one (dask scheduler) or run without --scheduler for a local cluster"
                ) from None
            return self.client
        from distributed.core import Status

        self.client = Client(self.cluster)
        # the batches go out as soon as one worker is up (the others join as they come)
        while not self.cluster.scheduler.workers:
            nannies = list(self.cluster.workers.values())
            if len(nannies) == self.n_workers and all(
                w.status in (Status.failed, Status.closing, Status.closed) for w in nannies
            ):
                raise InputError(
                    f"--workers {self.n_workers}: none of the local Dask cluster's worker processes "
                    "could start (distributed logs why); run with --workers 0 (in this process) or "
                    "--scheduler ADDRESS"
                )
            time.sleep(0.02)
        return self.client

    def _close(self) -> None:
        try:
            if self.client is not None:
                self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()

    def release(self) -> None:
        if self.closing is None:
            self.closing = threading.Thread(target=self._close, name="musdisc-cluster-close", daemon=True)
            self.closing.start()

    def close(self) -> None:
        if self.closing is None:
            self._close()
        else:
            self.closing.join()


def run_montecarlo(
    cfg: MonteCarloConfig,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
    on_batch: Callable[[int, Path], None] | None = None,
    report: Callable[[Path, dict], Any] | None = None,
) -> dict[str, Any]:
    """Runs the study into ``out_dir`` (module docstring) and returns summary.json's content.

    ``scheduler``: a Dask scheduler address (``tcp://host:8786``); without it an in-process
    LocalCluster of ``workers`` processes (default: the CPU count); ``workers=0`` runs the
    samples in this process, without Dask. ``resume`` continues a run in ``out_dir`` (same study,
    N and seed), skipping the batches on disk. ``on_batch(b, path)`` is called after batch ``b``
    is written (a hook for tests and tools: an exception from it stops the run, leaving the
    written batches). ``report(out_dir, summary)`` writes the report."""
    out = Path(out_dir)
    if workers is not None and workers < 0:
        raise InputError(
            f"--workers {workers}: give a number of worker processes >= 1, or 0 to run without Dask"
        )
    fingerprint = cfg.fingerprint()
    run_json = out / "run.json"
    # the run writes into out itself (to resume): no entry it writes may replace an input (the
    # study file now, the model and motions once prepare has read them; each file's write checks
    # too, musdisc.io.atomic)
    check_outputs(out, MONTECARLO_OUTPUTS, "--out", [("the study file", cfg.path)])
    if resume:
        if not run_json.is_file():
            raise InputError(
                f"{out}: --resume, but there is no run to continue (no run.json); run without --resume"
            )
        meta_old = json.loads(run_json.read_text(encoding="utf-8"))
        if meta_old.get("fingerprint") != fingerprint:
            raise InputError(
                f"{out}: --resume, but the run there was made with another study file, --samples "
                f"or --seed (fingerprint {meta_old.get('fingerprint')} != {fingerprint}); give the "
                "same ones, or another --out"
            )
        if meta_old.get("batch_size") != cfg.batch_size:
            raise InputError(
                f"{out}: --resume with batch size {cfg.batch_size}, but the run there uses "
                f"{meta_old.get('batch_size')}; give --batch-size {meta_old.get('batch_size')}"
            )
    elif run_json.exists() or (out / "batches").exists():
        raise InputError(
            f"{out}: holds a Monte Carlo run already; pass --resume to continue it, or choose another --out"
        )
    # a local cluster's workers start now, while this process prepares the study (none when the
    # run is in this process, or a resumed run has every batch on disk already)
    n_batches = len(_batches(cfg.samples, cfg.batch_size))
    done = resume and all(_batch_path(out, b).is_file() for b in range(n_batches))
    dask_ = None if (workers == 0 and scheduler is None) or done else _Dask(scheduler, workers)
    try:
        return _run(cfg, out, dask_, scheduler, resume, progress, on_batch, report, fingerprint)
    finally:
        if dask_ is not None:
            dask_.close()


def _run(
    cfg: MonteCarloConfig,
    out: Path,
    dask_: _Dask | None,
    scheduler: str | None,
    resume: bool,
    progress: bool,
    on_batch: Callable[[int, Path], None] | None,
    report: Callable[[Path, dict], Any] | None,
    fingerprint: str,
) -> dict[str, Any]:
    from musdisc.io.atomic import write_text

    run_json = out / "run.json"
    t_prepare = time.perf_counter()
    ctx = prepare(cfg)
    check_outputs(out, MONTECARLO_OUTPUTS, "--out")  # against every file prepare read
    t_start = time.perf_counter()
    x = sample_table(cfg, ctx.columns)
    baseline = evaluate(ctx, [c.nominal for c in ctx.columns])
    bad = [t for t, s in zip(cfg.trials, baseline.solved, strict=True) if not s.any()]
    if bad:
        raise InputError(
            f"{cfg.path}: static optimisation solves no frame of trial {bad[0].name!r} with the baseline "
            f"inputs ({baseline.status_counts}); the baseline peaks cannot be found"
        )
    prepare_s = time.perf_counter() - t_prepare
    meta = {
        "schema": SUMMARY_SCHEMA,
        "study": cfg.name,
        "study_file": str(cfg.path),
        "case": cfg.case,
        "fingerprint": fingerprint,
        "samples": cfg.samples,
        "seed": cfg.seed,
        "batch_size": cfg.batch_size,
        "inputs": [i.name for i in cfg.inputs],
        "columns": [
            {"name": c.name, "input": cfg.inputs[c.input].name, "unit": c.unit, "nominal": _f(c.nominal)}
            for c in ctx.columns
        ],
        "input_targets": _targets(cfg, ctx),
        "input_distributions": {
            i.name: {"kind": i.kind, "unit": i.unit, "distribution": i.distribution, **i.params}
            for i in cfg.inputs
        },
        "joints": list(cfg.joints),
        "peaks": cfg.peaks,
        "muscle_outputs": [n for n, _ in ctx.muscle_outputs],
        "muscle_output_members": {n: _member_names(ctx, idx) for n, idx in ctx.muscle_outputs},
        "muscle_peaks": cfg.muscle_peaks,
        "on": cfg.on,
        "frame": cfg.frame,
        "trials": [
            {
                "name": t.name,
                "ik": str(t.ik),
                "window_s": [t.t0, t.t1],
                "cycles": t.cycles,
                "t0_s": w[0],
                "t1_s": w[1],
                "times_s": [float(v) for v in tm],
            }
            for t, w, tm in zip(cfg.trials, ctx.windows, ctx.times, strict=True)
        ],
        "body_weight_N": ctx.body_weight_N,
        "baseline_lines": baseline.lines,
    }
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        x = _read_samples_csv(out / "samples.csv", cfg, ctx.columns)
    else:
        write_text(out / "samples.csv", _samples_csv(ctx.columns, x))
        write_text(run_json, json.dumps(meta, indent=1))
    (out / "batches").mkdir(exist_ok=True)
    batches = _batches(cfg.samples, cfg.batch_size)
    todo = [b for b in range(len(batches)) if not _batch_path(out, b).is_file()]
    done_before = sum(len(batches[b]) for b in range(len(batches)) if b not in set(todo))
    from tqdm import tqdm

    bar = tqdm(
        total=cfg.samples,
        initial=done_before,
        unit="sample",
        desc="montecarlo",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    mode = "in-process" if dask_ is None else (scheduler or "LocalCluster")
    t_run = time.perf_counter()
    connect_s = 0.0
    try:
        if not todo:
            mode = "resumed (nothing left to run)"
        elif dask_ is None:
            for b in todo:
                res = run_batch(ctx, batches[b], x[batches[b]])
                _write_batch(_batch_path(out, b), res, meta)
                bar.update(len(batches[b]))
                if on_batch is not None:
                    on_batch(b, _batch_path(out, b))
        else:
            from dask.distributed import as_completed

            client = dask_.connect()
            connect_s = time.perf_counter() - t_run
            if scheduler is None:
                n_workers = dask_.n_workers
            else:
                n_workers = len(client.scheduler_info().get("workers", {}))
            mode = f"{mode} ({n_workers} workers)"
            token = uuid.uuid4().hex[:8]
            # the context goes with every batch (~100 kB a trial), not scattered: a lost
            # worker then loses no data that its batches need
            futures = {
                client.submit(
                    run_batch,
                    ctx,
                    batches[b],
                    x[batches[b]],
                    key=f"musdisc-montecarlo-{token}-{b:05d}",
                    retries=2,
                ): b
                for b in todo
            }
            try:
                for fut in as_completed(list(futures)):
                    b = futures.pop(fut)
                    res = fut.result()
                    fut.release()
                    _write_batch(_batch_path(out, b), res, meta)
                    bar.update(len(batches[b]))
                    if on_batch is not None:
                        on_batch(b, _batch_path(out, b))
            finally:
                if futures:
                    client.cancel(list(futures))
            dask_.release()  # every batch is in: the cluster closes while the statistics are made
    finally:
        bar.close()
    run_s = time.perf_counter() - t_run
    res = read_results(out)
    if len(res["sample"]) != cfg.samples or not np.array_equal(res["sample"], np.arange(cfg.samples)):
        raise InputError(
            f"{out}/batches: holds {len(res['sample'])} samples, not each of 0..{cfg.samples - 1} "
            "once; delete the folder and run again"
        )
    summary = {**meta, **statistics(res, baseline)}
    summary["execution"] = {
        "mode": mode,
        "batches": len(batches),
        "batches_run": len(todo),
        "batches_resumed": len(batches) - len(todo),
        "wall_s": time.perf_counter() - t_start,
        "prepare_s": prepare_s,  # prepare and the baseline sample (before wall_s's start: prepare)
        "samples_run_s": run_s,
        # of which waiting for the Dask client (a local cluster's workers start meanwhile)
        "connect_s": connect_s,
        "samples_per_s": (sum(len(batches[b]) for b in todo) / run_s) if todo and run_s > 0 else None,
    }
    summary["notes"] = ctx.notes
    write_text(out / "summary.json", json.dumps(summary, indent=1, allow_nan=False))
    write_text(out / "outputs.csv", _outputs_csv(res, summary))
    if report is not None:
        report(out, summary)
    return summary


def _member_names(ctx: Context, idx: Sequence[int]) -> list[str]:
    if isinstance(ctx, TlemContext):
        return [ctx.muscles[i].name for i in idx]
    return [ctx.model["muscles"][i]["name"] for i in idx]


def _targets(cfg: MonteCarloConfig, ctx: Context) -> dict[str, list[str]]:
    """What each input acts on, for the report: muscles, a landmark, attachment points."""
    out = {}
    for k, inp in enumerate(cfg.inputs):
        if inp.kind == "landmark":
            out[inp.name] = [f"{inp.landmark} ({', '.join(inp.components)})"]
        elif inp.kind == "attachment" and isinstance(ctx, TlemContext):
            where = {(mi, s, a) for mi, s, a, _ in ctx.input_points[k]}
            out[inp.name] = [f"{ctx.muscles[mi].name} {s} {a + 1}" for mi, s, a in sorted(where)] + [
                f"{len(ctx.input_points[k])} points, {inp.points}"
            ]
        else:
            out[inp.name] = _member_names(ctx, ctx.input_muscles[k])
    return out


def _outputs_csv(res: dict[str, Any], summary: dict) -> str:
    """One row per sample: its inputs, status and every output at the baseline peaks (BW; empty
    where the sample failed or the frame was not solved)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    outs = summary["outputs"]
    jidx = {j: k for k, j in enumerate(summary["joints"])}
    midx = {m: k for k, m in enumerate(summary["muscle_outputs"])}
    w.writerow(
        [
            "sample",
            *[c["name"] for c in summary["columns"]],
            "ok",
            "infeasible_frames",
            "lines",
            *[o["name"] for o in outs],
            "error",
        ]
    )
    for n in range(len(res["sample"])):
        vals = []
        for o in outs:
            r = res["trials"][o["trial"]]
            ok = res["ok"][n] and r["solved"][n, o["frame"]]
            if o["kind"] == "contact":
                v = r["curves_BW"][n, jidx[o["joint"]], o["frame"], COMPONENTS.index(o["component"])]
            else:
                v = r["muscles_BW"][n, midx[o["muscle"]], o["frame"]]
            vals.append(f"{v:.6g}" if ok else "")
        w.writerow(
            [
                int(res["sample"][n]),
                *[f"{v:.6g}" for v in res["x"][n]],
                int(res["ok"][n]),
                int(res["infeasible_frames"][n]),
                int(res["lines"][n]),
                *vals,
                res["error"][n],
            ]
        )
    return buf.getvalue()
