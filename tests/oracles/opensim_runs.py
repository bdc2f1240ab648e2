"""Reference runs of OpenSim 4.6: inverse dynamics, static optimisation and joint reactions.

Used by the tests marked ``opensim`` and by the benchmarks. Each function writes its own setup XML
from Python objects (``opensim.InverseDynamicsTool``, ``opensim.AnalyzeTool`` with a
``StaticOptimization`` or ``JointReaction`` analysis) into a temporary folder, changes into it (so
that ``opensim.log`` and the results land there), runs OpenSim and returns numpy arrays plus the
wall time of the run. ``opensim`` is imported only when a run is needed.

    times, columns, data, seconds = run_inverse_dynamics(model, ik, grf_xml, 0.5, 1.6, 6.0)
    so = run_static_optimization(model, ik, grf_xml, actuators_xml, 0.5, 1.6, 6.0)
    jr = run_joint_reaction(model, ik, grf_xml, so_forces_sto, 0.5, 1.6, ["hip_r"], ["child"],
                            ["ground"], lowpass=6.0, actuators_xml=actuators_xml)

Caching
    Results are written as ``.sto`` files (plus a ``.json`` with the inputs and the wall time) to
    a cache folder, keyed by a SHA-256 of the run's kind, OpenSim's version, the *contents* of every
    input file (the external loads' data file included) and the parameters; a later call with the
    same inputs reads them back instead of running OpenSim (``seconds`` is then the wall time of
    the original run). The folder is ``cache`` when given, else ``$MUSDISC_OPENSIM_CACHE``, else
    ``out/opensim_cache/`` under the project root (git-ignored), else ``./out/opensim_cache``.
    ``cache=False`` disables it; ``refresh=True`` reruns and overwrites. Where cached files exist,
    OpenSim need not be installed. :func:`opensim_cache_dir` tells where the cache is.

Timing
    ``seconds`` covers constructing the tool from its setup file (which loads the model) and
    ``run()`` (model initialisation, reading the loads and coordinates, filtering, the analysis and
    writing results), not importing opensim. On the 2-core development machine, gait2392 walking,
    0.5-1.6 s (67 frames): inverse dynamics 0.3 s (about 0.2 s of set-up, 1.5-2 ms a frame),
    static optimisation 5-6 s (0.8 s of set-up, 60-80 ms a frame), joint reaction 0.4-0.6 s
    (0.3 s of set-up, 2-5 ms a frame); the numbers vary by +-30% between runs.

OpenSim state
    The runs happen in this process. OpenSim keeps global state that would leak into later code:
    every ``<defaults>`` object of a file it reads becomes the process-wide default of its type
    (gait2392's subject01_walk1_grf.xml carries defaults for Thelen2003Muscle with
    max_isometric_force 546, so a model read afterwards whose muscles omit it gets 546, not 1000;
    its PointActuator default makes optimal forces 1000). After each run the types named in the
    input files' ``<defaults>`` are registered again with pristine instances
    (:func:`pristine_opensim_defaults`, usable around any OpenSim code) and the log level is
    restored.

What OpenSim does to the coordinates before these analyses: :mod:`musdisc.gait.inputs`.

Trials as shipped (GC5)
    :func:`opensim_trial_inputs` writes the inputs OpenSim must be given to compute what musdisc
    computes from a trial as shipped: the coordinates in radians, a coupler's dependent column
    converted like its independent coordinate (OpenSim does not convert a Coupled coordinate from
    degrees, so it would read the Grand Challenge patellae's degrees as radians), and the
    ExternalLoads file with its datafile as musdisc resolves it (the shipped absolute Windows
    path would not load) and no external_loads_model_kinematics_file (OpenSim 4.6 ignores it).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from musdisc.errors import InputError, MissingFileError
from musdisc.io.atomic import write_text
from musdisc.io.motion import read_motion, write_sto
from musdisc.io.paths import project_root

__all__ = [
    "CACHE_ENV",
    "opensim_trial_inputs",
    "IDResult",
    "JRResult",
    "SOResult",
    "Table",
    "opensim_cache_dir",
    "pristine_opensim_defaults",
    "reaction_resultant",
    "run_inverse_dynamics",
    "run_joint_reaction",
    "run_static_optimization",
]

#: environment variable naming the cache folder
CACHE_ENV = "MUSDISC_OPENSIM_CACHE"
_CACHE_FORMAT = 1


class Table(NamedTuple):
    """An OpenSim result table: times (n,) s, the column labels (OpenSim's), data (n, m)."""

    times: np.ndarray
    columns: list[str]
    data: np.ndarray

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)].copy()
        except ValueError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns[:12])} ...") from None


class IDResult(NamedTuple):
    """InverseDynamicsTool output: generalised forces (N m, N) labelled ``<coordinate>_moment`` or
    ``<coordinate>_force``, in OpenSim's multibody-tree order of the coordinates."""

    times: np.ndarray
    columns: list[str]
    data: np.ndarray
    seconds: float


class SOResult(NamedTuple):
    """StaticOptimization output: activations (controls of every actuator, muscles then the
    actuator set's) and forces (OpenSim's ForceReporter: actuator forces in N or N m, then the
    external forces' Fx, Fy, Fz, px, py, pz, Tx, Ty, Tz columns)."""

    activations: Table
    forces: Table
    seconds: float


class JRResult(NamedTuple):
    """JointReaction output: for each joint, ``<joint>_on_<body>_in_<frame>_`` + fx, fy, fz (N),
    mx, my, mz (N m), px, py, pz (m, the point: the joint frame's origin on that body)."""

    table: Table
    seconds: float


# --------------------------------------------------------------------------- cache


def opensim_cache_dir(cache: str | os.PathLike | bool | None = None) -> Path | None:
    """The cache folder for ``cache`` (see the module docstring); None when caching is off."""
    if cache is False:
        return None
    if cache not in (None, True):
        return Path(cache)
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    root = project_root()
    return (root if root is not None else Path.cwd()) / "out" / "opensim_cache"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _loads_datafile(xml: Path) -> Path | None:
    from musdisc.io._xml import child_text, find, load_xml

    el = find(load_xml(xml, "external loads"), "ExternalLoads")
    text = child_text(el, "datafile") if el is not None else ""
    if not text:
        return None
    p = Path(text)
    return p if p.is_absolute() else xml.parent / p


def _opensim_version() -> str:
    try:
        from importlib.metadata import version

        return version("opensim")
    except Exception:  # not installed: the key still works for reading a cache made with 4.6
        return "4.6"


def _key(kind: str, files: dict[str, Path | None], params: dict) -> tuple[str, dict]:
    inputs = {}
    for role, p in files.items():
        if p is None:
            inputs[role] = None
            continue
        if not p.is_file():
            raise MissingFileError(f"{role} file {p} does not exist; check the path")
        inputs[role] = {"path": str(p), "sha256": _sha(p)}
    meta = {"format": _CACHE_FORMAT, "kind": kind, "opensim": _opensim_version(),
            "inputs": {k: (v["sha256"] if v else None) for k, v in inputs.items()}, "params": params}
    digest = hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:20]
    return f"{kind}_{digest}", {**meta, "files": inputs}


def _cached(folder: Path | None, key: str, parts: Sequence[str]) -> tuple[list[Table], float] | None:
    if folder is None:
        return None
    meta_path = folder / f"{key}.json"
    stos = [folder / f"{key}_{p}.sto" for p in parts]
    if not meta_path.is_file() or not all(s.is_file() for s in stos):
        return None
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        tables = []
        for s in stos:
            m = read_motion(s)
            tables.append(Table(m.time, list(m.columns), m.data))
    except (OSError, ValueError, InputError):
        return None  # a damaged cache entry is rerun
    return tables, float(meta["seconds"])


def _store(folder: Path | None, key: str, meta: dict, tables: dict[str, Table], seconds: float) -> None:
    if folder is None:
        return
    folder.mkdir(parents=True, exist_ok=True)
    for part, t in tables.items():
        write_sto(folder / f"{key}_{part}.sto", t.times, t.columns, t.data, name=f"{key}_{part}")
    write_text(folder / f"{key}.json", json.dumps({**meta, "seconds": seconds}, indent=1, sort_keys=True))


# --------------------------------------------------------------------------- running OpenSim


def _default_types(path: Path) -> set[str]:
    """Tags of the objects in every ``<defaults>`` element of an OpenSim XML file."""
    from musdisc.io._xml import parse_xml

    try:
        root = parse_xml(path.read_bytes(), path)
    except (OSError, InputError):
        return set()
    tags: set[str] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if node.tag == "defaults":
            tags.update(c.tag for c in node.children)
        else:
            stack.extend(node.children)
    return tags


@contextlib.contextmanager
def pristine_opensim_defaults(*files: str | os.PathLike | None) -> Iterator[None]:
    """Around OpenSim code that reads ``files``: afterwards, every object type named in their
    ``<defaults>`` is registered again with a freshly constructed instance, undoing OpenSim's
    process-wide adoption of a file's defaults (module docstring). Needs opensim importable."""
    try:
        yield
    finally:
        import opensim

        tags: set[str] = set()
        for f in files:
            if f is not None and Path(f).is_file():
                tags |= _default_types(Path(f))
        for tag in sorted(tags):
            cls = getattr(opensim, tag, None)
            if cls is None:
                continue
            try:
                opensim.OpenSimObject.registerType(cls())
            except Exception:  # an abstract or unusual type: nothing to restore
                continue


@contextlib.contextmanager
def _opensim_in_tempdir(log_level: str, files: Sequence[Path | None]) -> Iterator[tuple[object, Path]]:
    """Imports opensim, changes into a fresh temporary folder (opensim.log goes there) and sets
    OpenSim's log level; restores the folder, the level and the defaults of ``files``' types."""
    try:
        import opensim
    except ImportError as e:
        raise ImportError("OpenSim 4.6 is needed for this run (pip install opensim==4.6) and no cached "
                          "result was found") from e
    old_cwd = Path.cwd()
    old_level = opensim.Logger.getLevelString()
    with tempfile.TemporaryDirectory(prefix="musdisc-opensim-") as tmp, pristine_opensim_defaults(*files):
        os.chdir(tmp)
        try:
            opensim.Logger.setLevelString(log_level)
            yield opensim, Path(tmp)
        finally:
            opensim.Logger.setLevelString(old_level)
            os.chdir(old_cwd)


def _table(path: Path) -> Table:
    m = read_motion(path)
    return Table(m.time, list(m.columns), m.data)


def _strs(osim, values: Sequence[str]):
    a = osim.ArrayStr()
    for v in values:
        a.append(str(v))
    return a


def _abs(p: str | os.PathLike) -> Path:
    return Path(p).expanduser().resolve()


def _analyze_tool(osim, name: str, model: Path, ik: Path, loads: Path, t0: float, t1: float,
                  lowpass: float | None, actuators: Path | None, results: Path):
    tool = osim.AnalyzeTool()
    tool.setName(name)
    tool.setModelFilename(str(model))
    tool.setCoordinatesFileName(str(ik))
    tool.setLowpassCutoffFrequency(-1.0 if lowpass is None else float(lowpass))
    tool.setExternalLoadsFileName(str(loads))
    tool.setInitialTime(float(t0))
    tool.setFinalTime(float(t1))
    tool.setResultsDir(str(results))
    tool.setReplaceForceSet(False)
    tool.setForceSetFiles(_strs(osim, [str(actuators)] if actuators is not None else []))
    return tool


def _window(t0: float, t1: float) -> None:
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 <= t0:
        from musdisc.errors import TimeRangeError

        raise TimeRangeError(f"time window [{t0}, {t1}] is empty or not finite; give t0 < t1")


def run_inverse_dynamics(
    model: str | os.PathLike,
    ik: str | os.PathLike,
    loads_xml: str | os.PathLike,
    t0: float,
    t1: float,
    lowpass: float | None,
    *,
    exclude: Sequence[str] = ("muscles",),
    cache: str | os.PathLike | bool | None = None,
    refresh: bool = False,
    log_level: str = "warn",
) -> IDResult:
    """OpenSim's InverseDynamicsTool on ``model`` (.osim), the coordinates ``ik`` (.mot/.sto),
    the external loads ``loads_xml``, over [t0, t1] s, coordinates low-pass filtered at
    ``lowpass`` Hz (None: not filtered); forces in ``exclude`` (names or groups; default the
    muscles, as in OpenSim's gait2392 setup) are left out. Returns (times, columns, data, seconds)."""
    _window(t0, t1)
    model, ik, loads_xml = _abs(model), _abs(ik), _abs(loads_xml)
    params = {"t0": float(t0), "t1": float(t1), "lowpass": None if lowpass is None else float(lowpass),
              "exclude": list(exclude)}
    files = {"model": model, "ik": ik, "loads_xml": loads_xml, "loads_data": _loads_datafile(loads_xml)}
    key, meta = _key("id", files, params)
    folder = opensim_cache_dir(cache)
    hit = None if refresh else _cached(folder, key, ["gen_forces"])
    if hit is not None:
        (t,), seconds = hit
        return IDResult(t.times, t.columns, t.data, seconds)
    with _opensim_in_tempdir(log_level, list(files.values())) as (osim, tmp):
        tool = osim.InverseDynamicsTool()
        tool.setName("id")
        tool.setModelFileName(str(model))
        tool.setCoordinatesFileName(str(ik))
        tool.setExternalLoadsFileName(str(loads_xml))
        tool.setLowpassCutoffFrequency(-1.0 if lowpass is None else float(lowpass))
        tool.setStartTime(float(t0))
        tool.setEndTime(float(t1))
        tool.setExcludedForces(_strs(osim, exclude))
        tool.setResultsDir(str(tmp / "results"))
        tool.setOutputGenForceFileName("inverse_dynamics.sto")
        setup = tmp / "setup_inverse_dynamics.xml"
        tool.printToXML(str(setup))
        start = time.perf_counter()
        runner = osim.InverseDynamicsTool(str(setup))
        ok = runner.run()
        seconds = time.perf_counter() - start
        out = tmp / "results" / "inverse_dynamics.sto"
        if not ok or not out.is_file():
            raise RuntimeError(f"OpenSim's InverseDynamicsTool failed on {model}, {ik}, {loads_xml}")
        table = _table(out)
    _store(folder, key, meta, {"gen_forces": table}, seconds)
    return IDResult(table.times, table.columns, table.data, seconds)


def run_static_optimization(
    model: str | os.PathLike,
    ik: str | os.PathLike,
    loads_xml: str | os.PathLike,
    actuators_xml: str | os.PathLike | None,
    t0: float,
    t1: float,
    lowpass: float | None,
    p: float = 2.0,
    use_muscle_physiology: bool = False,
    *,
    convergence: float = 1e-4,
    max_iterations: int = 100,
    cache: str | os.PathLike | bool | None = None,
    refresh: bool = False,
    log_level: str = "warn",
) -> SOResult:
    """OpenSim's StaticOptimization (in an AnalyzeTool) with the model's force set plus the
    actuators of ``actuators_xml`` (appended, as ``force_set_files`` with replace false), minimising
    the sum of activations to the power ``p``; ``use_muscle_physiology`` False ignores the force-
    length-velocity curves (muscles are ideal force generators of max_isometric_force). The
    coordinates are filtered at ``lowpass`` Hz (None: not) as described in
    :mod:`musdisc.gait.inputs`. Returns (activations, forces, seconds)."""
    _window(t0, t1)
    model, ik, loads_xml = _abs(model), _abs(ik), _abs(loads_xml)
    act = _abs(actuators_xml) if actuators_xml is not None else None
    params = {"t0": float(t0), "t1": float(t1), "lowpass": None if lowpass is None else float(lowpass),
              "p": float(p), "use_muscle_physiology": bool(use_muscle_physiology),
              "convergence": float(convergence), "max_iterations": int(max_iterations)}
    files = {"model": model, "ik": ik, "loads_xml": loads_xml, "loads_data": _loads_datafile(loads_xml),
             "actuators": act}
    key, meta = _key("so", files, params)
    folder = opensim_cache_dir(cache)
    hit = None if refresh else _cached(folder, key, ["activation", "force"])
    if hit is not None:
        (a, f), seconds = hit
        return SOResult(a, f, seconds)
    with _opensim_in_tempdir(log_level, list(files.values())) as (osim, tmp):
        tool = _analyze_tool(osim, "so", model, ik, loads_xml, t0, t1, lowpass, act, tmp / "results")
        so = osim.StaticOptimization()
        so.setName("StaticOptimization")
        so.setStartTime(float(t0))
        so.setEndTime(float(t1))
        so.setStepInterval(1)
        so.setUseModelForceSet(True)
        so.setActivationExponent(float(p))
        so.setUseMusclePhysiology(bool(use_muscle_physiology))
        so.setConvergenceCriterion(float(convergence))
        so.setMaxIterations(int(max_iterations))
        tool.getAnalysisSet().cloneAndAppend(so)
        setup = tmp / "setup_static_optimization.xml"
        tool.printToXML(str(setup))
        start = time.perf_counter()
        runner = osim.AnalyzeTool(str(setup))
        runner.run()
        seconds = time.perf_counter() - start
        res = tmp / "results"
        a_path, f_path = res / "so_StaticOptimization_activation.sto", res / "so_StaticOptimization_force.sto"
        if not a_path.is_file() or not f_path.is_file():
            raise RuntimeError(f"OpenSim's StaticOptimization wrote no results for {model}, {ik}")
        activations, forces = _table(a_path), _table(f_path)
    _store(folder, key, meta, {"activation": activations, "force": forces}, seconds)
    return SOResult(activations, forces, seconds)


def run_joint_reaction(
    model: str | os.PathLike,
    ik: str | os.PathLike,
    loads_xml: str | os.PathLike,
    forces_sto: str | os.PathLike | Table,
    t0: float,
    t1: float,
    joints: Sequence[str],
    on_body: Sequence[str],
    in_frame: Sequence[str],
    *,
    lowpass: float | None = None,
    actuators_xml: str | os.PathLike | None = None,
    cache: str | os.PathLike | bool | None = None,
    refresh: bool = False,
    log_level: str = "error",
) -> JRResult:
    """OpenSim's JointReaction analysis (in an AnalyzeTool) with the actuator forces of
    ``forces_sto`` (StaticOptimization's ``_force.sto``, or the ``forces`` :class:`Table` of
    :func:`run_static_optimization`; its external-force columns are ignored by OpenSim, which
    warns, so the default log level here is "error"), for ``joints`` (names, or
    ["All"]), each reaction on the "child" or "parent" body of ``on_body`` and expressed in the
    "ground", "parent" or "child" frame of ``in_frame`` (one entry applies to all joints).

    Give the same ``lowpass`` (Hz) and ``actuators_xml`` as the static optimisation that made
    ``forces_sto``: the kinematics must be processed the same way, and residual actuators in the
    forces file act only if they are in the model. Returns (table, seconds)."""
    _window(t0, t1)
    joints, on_body, in_frame = ([str(v) for v in x] for x in (joints, on_body, in_frame))
    if not joints:
        raise ValueError("no joints given; name them or give ['All']")
    for name, values, allowed in (("on_body", on_body, ("child", "parent")),
                                  ("in_frame", in_frame, ("ground", "parent", "child"))):
        bad = [v for v in values if v not in allowed]
        if bad:
            raise ValueError(f"{name} entries must be one of {allowed}; got {bad}")
        if len(values) not in (1, len(joints)):
            raise ValueError(f"{name} has {len(values)} entries for {len(joints)} joints: give 1 or one "
                             "per joint")
    if isinstance(forces_sto, Table):
        with tempfile.TemporaryDirectory(prefix="musdisc-forces-") as tmp:
            path = write_sto(Path(tmp) / "forces.sto", forces_sto.times, forces_sto.columns, forces_sto.data,
                             name="forces")
            return run_joint_reaction(model, ik, loads_xml, path, t0, t1, joints, on_body, in_frame,
                                      lowpass=lowpass, actuators_xml=actuators_xml, cache=cache,
                                      refresh=refresh, log_level=log_level)
    model, ik, loads_xml, forces = _abs(model), _abs(ik), _abs(loads_xml), _abs(forces_sto)
    act = _abs(actuators_xml) if actuators_xml is not None else None
    params = {"t0": float(t0), "t1": float(t1), "lowpass": None if lowpass is None else float(lowpass),
              "joints": joints, "on_body": on_body, "in_frame": in_frame}
    files = {"model": model, "ik": ik, "loads_xml": loads_xml, "loads_data": _loads_datafile(loads_xml),
             "forces": forces, "actuators": act}
    key, meta = _key("jr", files, params)
    folder = opensim_cache_dir(cache)
    hit = None if refresh else _cached(folder, key, ["reaction_loads"])
    if hit is not None:
        (t,), seconds = hit
        return JRResult(t, seconds)
    with _opensim_in_tempdir(log_level, list(files.values())) as (osim, tmp):
        tool = _analyze_tool(osim, "jr", model, ik, loads_xml, t0, t1, lowpass, act, tmp / "results")
        jr = osim.JointReaction()
        jr.setName("JointReaction")
        jr.setStartTime(float(t0))
        jr.setEndTime(float(t1))
        jr.setStepInterval(1)
        jr.setInDegrees(False)
        jr.setForcesFileName(str(forces))
        jr.setJointNames(_strs(osim, joints))
        jr.setOnBody(_strs(osim, on_body))
        jr.setInFrame(_strs(osim, in_frame))
        tool.getAnalysisSet().cloneAndAppend(jr)
        setup = tmp / "setup_joint_reaction.xml"
        tool.printToXML(str(setup))
        start = time.perf_counter()
        runner = osim.AnalyzeTool(str(setup))
        runner.run()
        seconds = time.perf_counter() - start
        out = tmp / "results" / "jr_JointReaction_ReactionLoads.sto"
        if not out.is_file():
            raise RuntimeError(f"OpenSim's JointReaction wrote no results for {model}, {forces}")
        table = _table(out)
    _store(folder, key, meta, {"reaction_loads": table}, seconds)
    return JRResult(table, seconds)


def opensim_trial_inputs(model: str | os.PathLike, ik: str | os.PathLike, loads_xml: str | os.PathLike,
                         folder: str | os.PathLike) -> tuple[Path, Path]:
    """(coordinates, external loads) files in ``folder`` that make OpenSim's tools see the trial
    (``ik``, ``loads_xml``) as musdisc does (module docstring): ``coordinates.mot`` in radians
    (inDegrees=no; rotational columns converted, and the couplers' dependent columns whose
    independent coordinate is rotational) and ``external_loads.xml`` naming the resolved data file
    by its absolute path, without a kinematics file. The same inputs give the same files."""
    import re
    import warnings

    from musdisc.io.loads import read_external_loads
    from musdisc.io.osim.reader import read_osim

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    md = read_osim(model)
    motion = read_motion(ik)
    kind = {c["name"]: c["motion_type"] for c in md["coordinates"]}
    names = [c["name"] for c in md["coordinates"]]
    for c in md.get("couplers", []):
        kind[names[c["dependent"]]] = kind[names[c["independent"][0]]]
    data = motion.data.copy()
    if motion.in_degrees:
        for j, label in enumerate(motion.columns):
            if kind.get(label) == "rotational":
                data[:, j] = np.deg2rad(data[:, j])
    coordinates = write_sto(folder / "coordinates.mot", motion.time, motion.columns, data, name="Coordinates",
                            in_degrees=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the datafile found by name: musdisc's warning
        datafile = read_external_loads(loads_xml, md).datafile.resolve()
    text = Path(loads_xml).read_text(encoding="utf-8")
    text = re.sub(r"<datafile>.*?</datafile>", lambda _: f"<datafile>{datafile}</datafile>", text, flags=re.S)
    text = re.sub(r"<external_loads_model_kinematics_file>.*?</external_loads_model_kinematics_file>",
                  "<external_loads_model_kinematics_file />", text, flags=re.S)
    loads = folder / "external_loads.xml"
    write_text(loads, text)
    return coordinates, loads


def reaction_resultant(table: Table, joint: str, on_body: str, in_frame: str = "ground") -> np.ndarray:
    """(n,) N: the magnitude of joint ``joint``'s reaction force on body ``on_body`` (the body's
    name, e.g. femur_r) expressed in ``in_frame`` ("ground" or a body name), from a JointReaction
    table."""
    cols = [f"{joint}_on_{on_body}_in_{in_frame}_f{a}" for a in "xyz"]
    missing = [c for c in cols if c not in table.columns]
    if missing:
        raise KeyError(f"no columns {missing} in the joint reaction table; it has "
                       + ", ".join(c for c in table.columns if c.endswith("_fx")))
    f = np.column_stack([table.column(c) for c in cols])
    return np.linalg.norm(f, axis=1)
