"""Probabilistic studies: Latin-hypercube Monte Carlo of muscle strength over a walking trial
(Valente's thesis, Chapter 5: the hip abductors' maximum isometric forces sampled uniformly and
the lower-limb joint contact forces they give), on Dask, restartable.

    musdisc montecarlo examples/abductor_weakness.toml --out DIR [--samples N] [--seed S]
                       [--scheduler ADDRESS] [--workers N] [--batch-size B] [--resume]

The study file (TOML; every key checked before any work, :func:`load_montecarlo`)::

    [study]
    name = "abductor weakness"
    [trial]                      # the walking trial, as ``musdisc gait`` takes it
    model = "${MUSDISC_SHARED_DATA}/gait2392/subject01_simbody.osim"
    ik = "...ik.mot"
    external_loads = "...grf.xml"
    actuators = "...actuators.xml"   # optional; replace_actuators = false
    t0 = 0.5
    t1 = 1.6
    lowpass = 6                     # Hz; optional
    [outputs]
    joints = ["hip_r", "knee_r", "ankle_r"]
    peaks = { hip_r = 2, knee_r = 2, ankle_r = 1 }   # peaks of the baseline magnitude (default 1)
    on = "child"                    # the reaction on the joint's child (default) or parent body
    frame = "child"                 # its components in ground, child (default) or parent
    [sampling]
    samples = 200                   # N >= 2 x number of inputs
    seed = 5
    batch_size = 25
    [[inputs]]
    name = "GMedA"
    muscles = ["glut_med1_r"]       # regular expressions (whole names); several muscles = a group
    distribution = "uniform"        # lo, hi: fractions of F0
    lo = 0.0
    hi = 1.0
    # distribution = "normal" (mean, sd) or "truncnormal" (mean, sd, lo, hi), fractions of F0

What a run does:

1. the sample-independent work once (:func:`prepare`): the model, the trial's coordinates as
   OpenSim's AnalyzeTool processes them (:func:`musdisc.gait.inputs.prepare_coordinates`), the
   external loads in ground, the actuators, the body rotations and the baseline (every F0 at 100%);
2. the Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`, seeded) mapped through each
   input's distribution: ``DIR/samples.csv``, written before any sample is run;
3. per sample, static optimisation and joint reaction with the muscles' F0 scaled
   (:func:`evaluate`), in batches on a Dask cluster (an in-process ``LocalCluster`` of worker
   processes, or ``--scheduler``'s), each finished batch written at once, atomically, as
   ``DIR/batches/batch-XXXXX.parquet``. ``--resume`` keeps the batches on disk and runs the rest:
   every sample is computed from its own F0 alone, so results do not depend on the workers, the
   batch size, the order of completion or interruptions;
4. the statistics (:func:`statistics`) into ``DIR/summary.json`` and ``DIR/outputs.csv``.

A sample whose static optimisation leaves frames unsolved is kept, with its frame statuses; its
outputs at an unsolved frame are excluded from that output's statistics (counted), as the thesis
excluded its untracked simulations. A sample that raises is recorded with its error and excluded
from the statistics (counted).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import io
import json
import math
import os
import re
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from musdisc.errors import InputError, MalformedFileError, MissingFileError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib  # pyright: ignore[reportMissingImports]

__all__ = [
    "COMPONENTS",
    "Context",
    "MonteCarloConfig",
    "evaluate",
    "load_montecarlo",
    "prepare",
    "read_results",
    "run_montecarlo",
    "sample_table",
    "statistics",
]

#: components of each joint's contact force, BW: three in the output frame, then the magnitude
COMPONENTS = ("Fx", "Fy", "Fz", "F")
SUMMARY_SCHEMA = "musdisc.montecarlo/1"

# ---------------------------------------------------------------------------------------------
# the study file

Number = Annotated[float, Field(allow_inf_nan=False)]


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class StudyTable(_Table):
    name: str | None = None
    description: str | None = None


class TrialTable(_Table):
    model: str
    ik: str
    external_loads: str
    actuators: str | None = None
    replace_actuators: bool = False
    t0: Number
    t1: Number
    lowpass: Number | None = None


class OutputsTable(_Table):
    joints: list[str]
    peaks: dict[str, int] | None = None
    on: Literal["child", "parent"] = "child"
    frame: Literal["ground", "child", "parent"] = "child"


class SamplingTable(_Table):
    samples: int = 200
    seed: int = 0
    batch_size: int = 25


class InputTable(_Table):
    name: str
    muscles: list[str]
    distribution: Literal["uniform", "normal", "truncnormal"] = "uniform"
    lo: Number | None = None
    hi: Number | None = None
    mean: Number | None = None
    sd: Number | None = None


class StudyFileSchema(_Table):
    study: StudyTable | None = None
    trial: TrialTable
    outputs: OutputsTable
    sampling: SamplingTable = SamplingTable()
    inputs: list[InputTable]


#: the parameters each distribution takes (fractions of the muscle's F0)
DISTRIBUTION_KEYS = {
    "uniform": ("lo", "hi"),
    "normal": ("mean", "sd"),
    "truncnormal": ("mean", "sd", "lo", "hi"),
}


@dataclass(frozen=True)
class Input:
    """An uncertain input: the maximum isometric force of the muscles matching ``patterns``,
    as a fraction of their F0 drawn from ``distribution``."""

    name: str
    patterns: tuple[str, ...]
    distribution: str
    params: dict[str, float]

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """The fractions of F0 at the probabilities ``u`` (the inverse CDF)."""
        from scipy import stats

        p = self.params
        if self.distribution == "uniform":
            return p["lo"] + u * (p["hi"] - p["lo"])
        if self.distribution == "normal":
            return np.asarray(stats.norm.ppf(u, loc=p["mean"], scale=p["sd"]), float)
        a, b = (p["lo"] - p["mean"]) / p["sd"], (p["hi"] - p["mean"]) / p["sd"]
        return np.asarray(stats.truncnorm.ppf(u, a, b, loc=p["mean"], scale=p["sd"]), float)


@dataclass(frozen=True)
class MonteCarloConfig:
    path: Path
    name: str
    model: Path
    ik: Path
    external_loads: Path
    actuators: Path | None
    replace_actuators: bool
    t0: float
    t1: float
    lowpass_Hz: float | None
    joints: tuple[str, ...]
    peaks: dict[str, int]
    on: str
    frame: str
    samples: int
    seed: int
    batch_size: int
    inputs: tuple[Input, ...]

    def fingerprint(self) -> str:
        """What makes a run's numbers: the trial, outputs, inputs, N and the seed (not the batch
        size, workers or scheduler)."""
        d = {
            "trial": [
                str(self.model),
                str(self.ik),
                str(self.external_loads),
                str(self.actuators),
                self.replace_actuators,
                self.t0,
                self.t1,
                self.lowpass_Hz,
            ],
            "outputs": [list(self.joints), self.peaks, self.on, self.frame],
            "inputs": [[i.name, list(i.patterns), i.distribution, i.params] for i in self.inputs],
            "samples": self.samples,
            "seed": self.seed,
        }
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _where(loc: tuple[Any, ...], doc: dict) -> str:
    """The key of a pydantic location as the file spells it: ``[trial] t0``, ``[[inputs]] 2
    ('GMedA') lo``."""
    loc = tuple(p for p in loc if p not in ("str", "int", "float", "bool"))
    if not loc:
        return "the top level"
    first = loc[0]
    if first == "inputs" and len(loc) > 1 and isinstance(loc[1], int):
        name = doc.get("inputs", [{}])[loc[1]].get("name") if isinstance(doc.get("inputs"), list) else None
        head = f"[[inputs]] {loc[1]}" + (f" ({name!r})" if isinstance(name, str) else "")
        rest = loc[2:]
    elif len(loc) > 1:
        head, rest = f"[{loc[0]}]", loc[1:]
    else:
        return "[[inputs]]" if first == "inputs" else f"[{first}]"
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


def _schema_error(err: dict, doc: dict, path: Path) -> InputError:
    import difflib

    loc = tuple(err["loc"])
    kind = err["type"]
    if kind == "extra_forbidden":
        parent, key = loc[:-1], str(loc[-1])
        cls: Any = StudyFileSchema
        for p in parent:
            if isinstance(p, int):
                continue
            ann = cls.model_fields[p].annotation
            import typing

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


def _file(path: Path, table: dict, key: str, optional: bool = False) -> Path | None:
    from musdisc.io.paths import expand_vars, is_file, user_path

    if table.get(key) is None:
        if optional:
            return None
        raise InputError(f'{path}: [trial] needs {key} = "..."')
    where = f"{path} [trial] {key}"
    p = user_path(expand_vars(str(table[key]), where), where)
    p = p if p.is_absolute() else path.parent / p
    if not is_file(p, where):
        raise MissingFileError(f"{path}: [trial] {key} = {table[key]!r}: {p} does not exist")
    return p


def load_montecarlo(
    path: str | Path, *, samples: int | None = None, seed: int | None = None, batch_size: int | None = None
) -> MonteCarloConfig:
    """Reads and checks a Monte Carlo study file; ``samples``, ``seed`` and ``batch_size``
    override the file's [sampling]. Every problem is an InputError naming the file and the key,
    raised before any work (the model's muscle names are checked by :func:`prepare`)."""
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
    try:
        s = StudyFileSchema.model_validate(doc)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        first = min(errors, key=lambda e: (e["type"] != "extra_forbidden", -len(e["loc"])))
        raise _schema_error(dict(first), doc, path) from None
    t = s.trial
    if t.t1 <= t.t0:
        raise InputError(f"{path}: [trial] t0 = {t.t0} must be before t1 = {t.t1}")
    if t.lowpass is not None and t.lowpass <= 0:
        raise InputError(
            f"{path}: [trial] lowpass = {t.lowpass} must be positive (Hz); omit it for no filter"
        )
    o = s.outputs
    if not o.joints:
        raise InputError(f'{path}: [outputs] joints is empty; name joints, e.g. joints = ["hip_r"]')
    peaks = {j: 1 for j in o.joints}
    for j, k in (o.peaks or {}).items():
        if j not in peaks:
            raise InputError(
                f"{path}: [outputs] peaks.{j}: {j!r} is not in [outputs] joints {list(o.joints)}"
            )
        if not 1 <= k <= 5:
            raise InputError(f"{path}: [outputs] peaks.{j} = {k} must be 1 to 5")
        peaks[j] = k
    inputs = []
    names: set[str] = set()
    if not s.inputs:
        raise InputError(f"{path}: needs at least one [[inputs]] table")
    for i, it in enumerate(s.inputs):
        where = f"{path}: [[inputs]] {i} ({it.name!r})"
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", it.name):
            raise InputError(f"{where} name must be an identifier (letters, digits, _): it names CSV columns")
        if it.name in names:
            raise InputError(f"{where} name: {it.name!r} is used by another input")
        names.add(it.name)
        if not it.muscles:
            raise InputError(f"{where} muscles is empty; give regular expressions of muscle names")
        for p in it.muscles:
            try:
                re.compile(p)
            except re.error as e:
                raise InputError(f"{where} muscles: {p!r} is not a regular expression ({e})") from None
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
            raise InputError(
                f"{where} {missing[0]}: distribution {it.distribution!r} needs {', '.join(keys)}"
            )
        if "lo" in given:
            if given["lo"] < 0:
                raise InputError(f"{where} lo = {given['lo']} is negative; a fraction of F0 is >= 0")
            if given["lo"] >= given["hi"]:
                raise InputError(f"{where} lo = {given['lo']} must be below hi = {given['hi']}")
        if "sd" in given and given["sd"] <= 0:
            raise InputError(f"{where} sd = {given['sd']} must be positive")
        inputs.append(
            Input(it.name, tuple(it.muscles), it.distribution, {k: float(v) for k, v in given.items()})
        )
    n = s.sampling.samples if samples is None else samples
    key = "[sampling] samples" if samples is None else "--samples"
    if n < 2 * len(inputs):
        raise InputError(
            f"{path}: {key} = {n} is fewer than 2 x {len(inputs)} inputs; give at least "
            f"{2 * len(inputs)} (the rank correlations need more samples than inputs)"
        )
    b = s.sampling.batch_size if batch_size is None else batch_size
    if b < 1:
        raise InputError(f"{path}: [sampling] batch_size = {b} must be at least 1")
    seed_v = s.sampling.seed if seed is None else seed
    if seed_v < 0:
        raise InputError(f"{path}: [sampling] seed = {seed_v} must be >= 0")
    return MonteCarloConfig(
        path=path,
        name=(s.study.name if s.study and s.study.name else path.stem),
        model=_file(path, doc["trial"], "model"),  # type: ignore[arg-type]
        ik=_file(path, doc["trial"], "ik"),  # type: ignore[arg-type]
        external_loads=_file(path, doc["trial"], "external_loads"),  # type: ignore[arg-type]
        actuators=_file(path, doc["trial"], "actuators", optional=True),
        replace_actuators=t.replace_actuators,
        t0=float(t.t0),
        t1=float(t.t1),
        lowpass_Hz=None if t.lowpass is None else float(t.lowpass),
        joints=tuple(o.joints),
        peaks=peaks,
        on=o.on,
        frame=o.frame,
        samples=int(n),
        seed=int(seed_v),
        batch_size=int(b),
        inputs=tuple(inputs),
    )


# ---------------------------------------------------------------------------------------------
# the sample-independent work, and one sample


@dataclass
class Context:
    """Everything a sample needs that does not depend on it (picklable, ~100 kB for gait2392)."""

    model: dict
    times: np.ndarray  # (p,) s
    q: np.ndarray  # (p, n_coordinates) rad, m (AnalyzeTool's states)
    qd: np.ndarray
    qdd: np.ndarray
    loads: np.ndarray | None  # (p, k, 9) in ground
    load_bodies: list[int]
    actuators_json: str
    actuator_names: list[str]
    rows: list[int]
    lower: list[float]
    upper: list[float]
    joints: list[int]
    joint_names: list[str]
    rotations: np.ndarray  # (p, joints, 3, 3): the output frame of each joint in ground
    sign: float  # +1 on the child, -1 on the parent
    body_weight_N: float
    input_muscles: list[list[int]]  # model muscle indices per input
    base_F0_N: np.ndarray  # (n_muscles,)
    notes: list[str] = field(default_factory=list)


def prepare(cfg: MonteCarloConfig) -> Context:
    """Reads the model, trial and actuators once; resolves the inputs' muscle patterns (an
    InputError names a pattern that matches no muscle, or a muscle two inputs claim)."""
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
    input_muscles: list[list[int]] = []
    owner: dict[int, str] = {}
    for k, inp in enumerate(cfg.inputs):
        idx: list[int] = []
        for p in inp.patterns:
            rx = re.compile(p)
            hit = [i for i, m in enumerate(muscles) if rx.fullmatch(m)]
            if not hit:
                near = [m for m in muscles if rx.search(m)][:5]
                hint = f" (it is found inside {', '.join(near)}: patterns match whole names)" if near else ""
                raise InputError(
                    f"{cfg.path}: [[inputs]] {k} ({inp.name!r}) muscles: {p!r} matches no muscle "
                    f"of {cfg.model}{hint}; its muscles are {', '.join(muscles[:8])}, ..."
                )
            idx += [i for i in hit if i not in idx]
        for i in idx:
            if i in owner:
                raise InputError(
                    f"{cfg.path}: [[inputs]] {k} ({inp.name!r}) muscles: {muscles[i]!r} is also "
                    f"an input of {owner[i]!r}; each muscle may belong to one input"
                )
            owner[i] = inp.name
        input_muscles.append(idx)
    jnames = [j["name"] for j in model["joints"]]
    for j in cfg.joints:
        if j not in jnames:
            raise InputError(
                f"{cfg.path}: [outputs] joints: {j!r} is not a joint of {cfg.model} ({', '.join(jnames)})"
            )
    km = KinematicModel(model, source=str(cfg.model))
    if km.muscle_names != muscles:
        raise InputError(f"{cfg.model}: the core orders the muscles differently from the file")
    motion = read_motion(cfg.ik)
    loads = read_external_loads(cfg.external_loads, model)
    own = [] if cfg.replace_actuators else [a for a in model_actuators(model) if a.get("enabled", True)]
    extra = read_actuators(cfg.actuators, model) if cfg.actuators is not None else []
    acts = own + [a for a in extra if a.get("enabled", True)]
    times, q, qd, qdd = prepare_coordinates(motion, model, cfg.t0, cfg.t1, cfg.lowpass_Hz, tool="analyze")
    q, qd, qdd = km.couple_states(q, qd, qdd)
    lg, lb = loads_in_ground(km, loads, times, q)
    dependent = set(km.dependent_coordinates)
    rows = [
        i for i, c in enumerate(model["coordinates"]) if not c.get("locked", False) and i not in dependent
    ]
    lower, upper = muscle_control_bounds(model)
    sel = [jnames.index(j) for j in cfg.joints]
    x = km.body_transforms(q)
    if cfg.frame == "ground":
        rot = np.broadcast_to(np.eye(3), (len(times), len(sel), 3, 3)).copy()
    else:
        side = "child" if cfg.frame == "child" else "parent"
        bodies = [model["joints"][j][side] for j in sel]
        rot = np.ascontiguousarray(x[:, bodies, :3, :3])
    mass = sum(b["mass"] for b in model["bodies"])
    g = float(np.linalg.norm(model.get("gravity") or [0, -9.80665, 0]))
    return Context(
        model=model,
        times=np.asarray(times, float),
        q=q,
        qd=qd,
        qdd=qdd,
        loads=lg,
        load_bodies=list(lb),
        actuators_json=json.dumps([actuator_spec(a) for a in acts]),
        actuator_names=[a["name"] for a in acts],
        rows=rows,
        lower=list(lower),
        upper=list(upper),
        joints=sel,
        joint_names=list(cfg.joints),
        rotations=rot,
        sign=1.0 if cfg.on == "child" else -1.0,
        body_weight_N=float(mass * g),
        input_muscles=input_muscles,
        base_F0_N=np.array([m["max_isometric_force"] for m in model["muscles"]], float),
        notes=list(loads.notes),
    )


@dataclass
class SampleResult:
    curves_BW: np.ndarray  # (joints, p, 4): Fx, Fy, Fz in the output frame and |F|, BW
    solved: np.ndarray  # (p,) bool: static optimisation solved the frame
    status_counts: dict[str, int]
    max_residual: float


def evaluate(ctx: Context, fractions: Sequence[float]) -> SampleResult:
    """Static optimisation and joint reaction with input k's muscles at ``fractions[k]`` x F0."""
    from musdisc.multibody.dynamics import SolverStatus, joint_reactions, static_optimization, status_counts
    from musdisc.multibody.kinematics import KinematicModel

    f0 = ctx.base_F0_N.copy()
    for idx, fr in zip(ctx.input_muscles, fractions, strict=True):
        f0[idx] = ctx.base_F0_N[idx] * float(fr)
    model = copy.copy(ctx.model)
    model["muscles"] = [
        dict(m, max_isometric_force=float(f)) for m, f in zip(ctx.model["muscles"], f0, strict=True)
    ]
    km = KinematicModel(model)
    so = static_optimization(
        km,
        ctx.q,
        ctx.qd,
        ctx.qdd,
        ctx.actuators_json,
        ctx.rows,
        ctx.loads,
        ctx.load_bodies,
        ctx.lower,
        ctx.upper,
    )
    nm = len(model["muscles"])
    reac = joint_reactions(
        km,
        ctx.q,
        ctx.qd,
        ctx.qdd,
        ctx.joints,
        so.forces[:, :nm],
        ctx.actuators_json,
        so.forces[:, nm:],
        ctx.loads,
        ctx.load_bodies,
    )
    f = ctx.sign * np.asarray(reac)[:, :, :3]  # (p, joints, 3) in ground
    local = np.einsum("pjik,pji->pjk", ctx.rotations, f)  # R^T f
    mag = np.linalg.norm(f, axis=2, keepdims=True)
    curves = np.concatenate([local, mag], axis=2).transpose(1, 0, 2) / ctx.body_weight_N
    solved = np.array([s == SolverStatus.SOLVED for s in so.status], bool)
    return SampleResult(
        np.ascontiguousarray(curves),
        solved,
        status_counts(so.status),
        float(np.max(so.residual)) if len(so.residual) else 0.0,
    )


def run_batch(ctx: Context, sample_ids: Sequence[int], fractions: np.ndarray) -> dict[str, Any]:
    """The columns of one batch: every sample's outcome, never an exception (a sample that raises
    is recorded with its error). Runs on a Dask worker."""
    n, p, nj = len(sample_ids), len(ctx.times), len(ctx.joints)
    curves = np.full((n, nj, p, 4), np.nan)
    solved = np.zeros((n, p), bool)
    ok = np.zeros(n, bool)
    errors, counts = [""] * n, ["{}"] * n
    residual = np.full(n, np.nan)
    seconds = np.zeros(n)
    for k in range(n):
        t = time.perf_counter()
        try:
            r = evaluate(ctx, fractions[k])
        except Exception as e:  # recorded, excluded from the statistics with a count
            errors[k] = f"{type(e).__name__}: {e}"
        else:
            curves[k], solved[k], ok[k], residual[k] = r.curves_BW, r.solved, True, r.max_residual
            counts[k] = json.dumps(r.status_counts)
        seconds[k] = time.perf_counter() - t
    return {
        "sample": np.asarray(sample_ids, np.int64),
        "fractions": np.asarray(fractions, float),
        "ok": ok,
        "error": errors,
        "status_counts": counts,
        "solved": solved,
        "max_residual": residual,
        "curves_BW": curves,
        "seconds": seconds,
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


def sample_table(cfg: MonteCarloConfig) -> np.ndarray:
    """(N, inputs) fractions of F0, the Latin hypercube through each input's distribution."""
    u = latin_hypercube(len(cfg.inputs), cfg.samples, cfg.seed)
    x = np.column_stack([inp.ppf(u[:, k]) for k, inp in enumerate(cfg.inputs)])
    bad = np.argwhere(~np.isfinite(x) | (x < 0))
    if len(bad):
        i, k = bad[0]
        raise InputError(
            f"{cfg.path}: [[inputs]] {k} ({cfg.inputs[k].name!r}): sample {i} is {x[i, k]:.4g} "
            'x F0 (negative); use distribution = "truncnormal" with lo = 0'
        )
    return x


def _samples_csv(cfg: MonteCarloConfig, x: np.ndarray) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["sample", *[f"{i.name}_F0_fraction" for i in cfg.inputs]])
    for i, row in enumerate(x):
        w.writerow([i, *[repr(float(v)) for v in row]])
    return buf.getvalue()


def _read_samples_csv(path: Path, cfg: MonteCarloConfig) -> np.ndarray:
    rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    head = ["sample", *[f"{i.name}_F0_fraction" for i in cfg.inputs]]
    if not rows or rows[0] != head or len(rows) != cfg.samples + 1:
        raise InputError(
            f"{path}: not this study's sample table ({cfg.samples} rows of {', '.join(head)}); "
            "choose another --out or run without --resume into an empty folder"
        )
    return np.array([[float(v) for v in r[1:]] for r in rows[1:]], float)


def _batch_path(out: Path, b: int) -> Path:
    return out / "batches" / f"batch-{b:05d}.parquet"


def _write_batch(path: Path, res: dict[str, Any], cfg: MonteCarloConfig, ctx_joints: Sequence[str]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from musdisc.io.atomic import atomic_path

    cols: dict[str, Any] = {
        "sample": pa.array(res["sample"], pa.int64()),
        "ok": pa.array(res["ok"], pa.bool_()),
        "error": pa.array(res["error"], pa.string()),
        "status_counts": pa.array(res["status_counts"], pa.string()),
        "infeasible_frames": pa.array((~res["solved"]).sum(axis=1).astype(np.int32) * res["ok"], pa.int32()),
        "solved": pa.array([list(map(bool, s)) for s in res["solved"]], pa.list_(pa.bool_())),
        "max_residual": pa.array(res["max_residual"], pa.float64()),
        "seconds": pa.array(res["seconds"], pa.float64()),
    }
    for k, inp in enumerate(cfg.inputs):
        cols[f"{inp.name}_F0_fraction"] = pa.array(res["fractions"][:, k], pa.float64())
    for j, name in enumerate(ctx_joints):
        for c, comp in enumerate(COMPONENTS):
            cols[f"{name}_{comp}_BW"] = pa.array(
                [list(v) for v in res["curves_BW"][:, j, :, c]], pa.list_(pa.float64())
            )
    table = pa.table(cols)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_results(out_dir: str | Path) -> dict[str, Any]:
    """Every batch of a run folder, in sample order: ``sample`` (n,), ``ok``, ``error``,
    ``infeasible_frames``, ``solved`` (n, p), ``fractions`` (n, inputs), ``curves_BW``
    (n, joints, p, 4) and the run's ``meta`` (run.json)."""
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
    p = len(meta["times_s"])
    n = t.num_rows

    def lists(name: str, dtype) -> np.ndarray:
        flat = np.asarray(t.column(name).combine_chunks().flatten(), dtype)
        return flat.reshape(n, p)

    curves = (
        np.stack(
            [np.stack([lists(f"{j}_{c}_BW", float) for c in COMPONENTS], axis=-1) for j in meta["joints"]],
            axis=1,
        )
        if n
        else np.zeros((0, len(meta["joints"]), p, 4))
    )
    return {
        "meta": meta,
        "sample": np.asarray(t.column("sample"), np.int64),
        "ok": np.asarray(t.column("ok"), bool),
        "error": t.column("error").to_pylist(),
        "status_counts": [json.loads(s) for s in t.column("status_counts").to_pylist()],
        "infeasible_frames": np.asarray(t.column("infeasible_frames"), np.int64),
        "solved": lists("solved", bool),
        "max_residual": np.asarray(t.column("max_residual"), float),
        "seconds": np.asarray(t.column("seconds"), float),
        "fractions": np.column_stack(
            [np.asarray(t.column(f"{i}_F0_fraction"), float) for i in meta["inputs"]]
        ),
        "curves_BW": curves,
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


def _f(x: float) -> float | None:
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


def statistics(res: dict[str, Any], baseline: SampleResult, input_names: Sequence[str]) -> dict[str, Any]:
    """Chapter 5's statistics at the peaks of the baseline curves (summary.json's ``outputs``),
    the curves' mean and SD per frame, and the counts of excluded samples."""
    from scipy import stats

    meta = res["meta"]
    times = np.asarray(meta["times_s"])
    ok = res["ok"]
    x_all = res["fractions"]
    outputs = []
    for j, joint in enumerate(meta["joints"]):
        frames = _peak_frames(baseline.curves_BW[j, :, 3], int(meta["peaks"][joint]))
        for k, fr in enumerate(frames):
            for c, comp in enumerate(COMPONENTS):
                use = ok & res["solved"][:, fr]
                v = res["curves_BW"][use, j, fr, c]
                b = float(baseline.curves_BW[j, fr, c])
                mean = float(np.mean(v)) if len(v) else float("nan")
                sd = float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")
                row: dict[str, Any] = {
                    "name": f"{joint}_peak{k + 1}_{comp}_BW",
                    "joint": joint,
                    "peak": k + 1,
                    "component": comp,
                    "frame": fr,
                    "time_s": float(times[fr]),
                    "baseline_BW": b,
                    "n_samples": int(len(v)),
                    "n_excluded_unsolved_frame": int(np.sum(ok & ~res["solved"][:, fr])),
                    "mean_BW": _f(mean),
                    "sd_BW": _f(sd),
                    "cv_pct": _f(100 * sd / abs(mean)) if len(v) > 1 and mean != 0 else None,
                    "min_BW": _f(float(np.min(v))) if len(v) else None,
                    "max_BW": _f(float(np.max(v))) if len(v) else None,
                    "mean_difference_from_baseline_pct": _f(float(np.mean((v - b) / abs(b)) * 100))
                    if len(v) and abs(b) >= 0.1
                    else None,
                }
                xs = x_all[use]
                sens = []
                if len(v) > len(input_names) + 2 and np.ptp(v) > 0:
                    pr, pp = _prcc(xs, v)
                    for i, name in enumerate(input_names):
                        if np.ptp(xs[:, i]) > 0:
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
                row["sensitivity"] = sens
                row["convergence"] = _convergence(v)
                outputs.append(row)
    curves = {}
    for j, joint in enumerate(meta["joints"]):
        curves[joint] = {}
        for c, comp in enumerate(COMPONENTS):
            cv = np.where(res["solved"][ok], res["curves_BW"][ok, j, :, c], np.nan)
            with np.errstate(all="ignore"):
                n_f = np.sum(np.isfinite(cv), axis=0)
                mean = np.where(n_f > 0, np.nansum(cv, axis=0) / np.maximum(n_f, 1), np.nan)
                dev = np.where(np.isfinite(cv), cv - mean, 0.0)
                sd = np.where(n_f > 1, np.sqrt(np.sum(dev**2, axis=0) / np.maximum(n_f - 1, 1)), np.nan)
            curves[joint][comp] = {
                "baseline_BW": [float(v) for v in baseline.curves_BW[j, :, c]],
                "mean_BW": [_f(v) for v in mean],
                "sd_BW": [_f(v) for v in sd],
            }
    errors = [e for e, o in zip(res["error"], ok, strict=True) if not o]
    total_status: dict[str, int] = {}
    for sc in res["status_counts"]:
        for k2, v2 in sc.items():
            total_status[k2] = total_status.get(k2, 0) + int(v2)
    return {
        "outputs": outputs,
        "curves": curves,
        "samples": {
            "n": int(len(ok)),
            "n_ok": int(ok.sum()),
            "n_failed": int((~ok).sum()),
            "failures": [
                {"sample": int(s), "error": e}
                for s, e, o in zip(res["sample"], res["error"], ok, strict=True)
                if not o
            ][:20],
            "n_with_infeasible_frames": int(np.sum(ok & (res["infeasible_frames"] > 0))),
            "infeasible_frames_total": int(res["infeasible_frames"][ok].sum()),
            "so_status_frames": dict(sorted(total_status.items())),
            "first_errors": sorted(set(errors))[:5],
            "mean_seconds_per_sample": _f(float(np.mean(res["seconds"]))) if len(ok) else None,
        },
    }


# ---------------------------------------------------------------------------------------------
# the run


def _batches(n: int, size: int) -> list[list[int]]:
    return [list(range(s, min(n, s + size))) for s in range(0, n, size)]


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int | None):
    import logging

    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # no dashboard (None: typed as str in distributed's signature), worker logs above ERROR only
    quiet: dict[str, Any] = {"dashboard_address": None, "silence_logs": logging.ERROR}
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, **quiet)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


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
    from musdisc.io.atomic import write_text

    out = Path(out_dir)
    if workers is not None and workers < 0:
        raise InputError(
            f"--workers {workers}: give a number of worker processes >= 1, or 0 to run without Dask"
        )
    fingerprint = cfg.fingerprint()
    run_json = out / "run.json"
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
    ctx = prepare(cfg)
    x = sample_table(cfg)
    t_start = time.perf_counter()
    baseline = evaluate(ctx, [1.0] * len(cfg.inputs))
    meta = {
        "schema": SUMMARY_SCHEMA,
        "study": cfg.name,
        "study_file": str(cfg.path),
        "fingerprint": fingerprint,
        "samples": cfg.samples,
        "seed": cfg.seed,
        "batch_size": cfg.batch_size,
        "inputs": [i.name for i in cfg.inputs],
        "input_muscles": {
            i.name: [ctx.model["muscles"][m]["name"] for m in idx]
            for i, idx in zip(cfg.inputs, ctx.input_muscles, strict=True)
        },
        "input_distributions": {i.name: {"distribution": i.distribution, **i.params} for i in cfg.inputs},
        "joints": list(cfg.joints),
        "peaks": cfg.peaks,
        "on": cfg.on,
        "frame": cfg.frame,
        "times_s": [float(t) for t in ctx.times],
        "body_weight_N": ctx.body_weight_N,
    }
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        x = _read_samples_csv(out / "samples.csv", cfg)
    else:
        write_text(out / "samples.csv", _samples_csv(cfg, x))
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
    mode = "in-process" if workers == 0 and scheduler is None else (scheduler or "LocalCluster")
    t_run = time.perf_counter()
    try:
        if not todo:
            mode = "resumed (nothing left to run)"
        elif workers == 0 and scheduler is None:
            for b in todo:
                res = run_batch(ctx, batches[b], x[batches[b]])
                _write_batch(_batch_path(out, b), res, cfg, ctx.joint_names)
                bar.update(len(batches[b]))
                if on_batch is not None:
                    on_batch(b, _batch_path(out, b))
        else:
            from dask.distributed import as_completed

            with _dask_client(scheduler, workers) as client:
                n_workers = len(client.scheduler_info().get("workers", {}))
                mode = f"{mode} ({n_workers} workers)"
                token = uuid.uuid4().hex[:8]
                # the context goes with every batch (~100 kB), not scattered: a lost worker then
                # loses no data that its batches need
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
                        _write_batch(_batch_path(out, b), res, cfg, ctx.joint_names)
                        bar.update(len(batches[b]))
                        if on_batch is not None:
                            on_batch(b, _batch_path(out, b))
                finally:
                    if futures:
                        client.cancel(list(futures))
    finally:
        bar.close()
    run_s = time.perf_counter() - t_run
    res = read_results(out)
    if len(res["sample"]) != cfg.samples or not np.array_equal(res["sample"], np.arange(cfg.samples)):
        raise InputError(
            f"{out}/batches: holds {len(res['sample'])} samples, not each of 0..{cfg.samples - 1} "
            "once; delete the folder and run again"
        )
    summary = {**meta, **statistics(res, baseline, [i.name for i in cfg.inputs])}
    summary["execution"] = {
        "mode": mode,
        "batches": len(batches),
        "batches_run": len(todo),
        "batches_resumed": len(batches) - len(todo),
        "wall_s": time.perf_counter() - t_start,
        "samples_run_s": run_s,
        "samples_per_s": (sum(len(batches[b]) for b in todo) / run_s) if todo and run_s > 0 else None,
    }
    summary["notes"] = ctx.notes
    write_text(out / "summary.json", json.dumps(summary, indent=1, allow_nan=False))
    write_text(out / "outputs.csv", _outputs_csv(res, summary))
    if report is not None:
        report(out, summary)
    return summary


def _outputs_csv(res: dict[str, Any], summary: dict) -> str:
    """One row per sample: its inputs (fractions of F0), status and every output at the baseline
    peaks (BW; empty where the sample failed or the frame was not solved)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    outs = summary["outputs"]
    jidx = {j: k for k, j in enumerate(summary["joints"])}
    w.writerow(
        [
            "sample",
            *[f"{i}_F0_fraction" for i in summary["inputs"]],
            "ok",
            "infeasible_frames",
            *[o["name"] for o in outs],
            "error",
        ]
    )
    for n in range(len(res["sample"])):
        vals = []
        for o in outs:
            ok = res["ok"][n] and res["solved"][n, o["frame"]]
            v = res["curves_BW"][n, jidx[o["joint"]], o["frame"], COMPONENTS.index(o["component"])]
            vals.append(f"{v:.6g}" if ok else "")
        w.writerow(
            [
                int(res["sample"][n]),
                *[f"{v:.6g}" for v in res["fractions"][n]],
                int(res["ok"][n]),
                int(res["infeasible_frames"][n]),
                *vals,
                res["error"][n],
            ]
        )
    return buf.getvalue()
