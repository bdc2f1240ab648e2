"""Readers of OpenSim external loads (``ExternalLoads`` .xml + its data file) and actuator sets.

    model = read_osim("subject01_simbody.osim")
    loads = read_external_loads("subject01_walk1_grf.xml", model)
    sample = loads.at(times)            # sample.force[k], .point[k], .torque[k]: (n_times, 3)
    actuators = read_actuators("gait2392_SO_Residual_Actuators.xml", model)

External loads
--------------
Every enabled ``<ExternalForce>`` of the file becomes an :class:`ExternalForceSpec`: the body it is
applied to, the bodies its force and point are expressed in (body indices into ``model["bodies"]``,
0 = ground; an empty name means ground, as in OpenSim), and its force, point and torque columns.
The data file is the ``<datafile>``, relative to the xml's folder (OpenSim changes into that folder
to read it). A datafile that does not exist (an absolute path from the authors' machine, as in the
Grand Challenge files) is looked for by its file name in the xml's folder, with an
:class:`~musdisc.errors.OpenSimWarning` naming the file used (and a note); several files of that
name (differing in case only) are a MissingFileError, never a guess. Columns are found as
OpenSim's ``Storage::getColumnIndicesForIdentifier`` finds them: every column whose label *starts
with* the identifier, in file order, and there must be exactly three (``ground_force_v`` ->
``ground_force_vx``, ``_vy``, ``_vz``; ``ground_torque_`` -> ``ground_torque_x``, ...). An
identifier that is empty or ``Unassigned`` means "none": a force without a point acts at the
applied body's origin; a force needs a force or a torque, and a point
makes no sense without a force (OpenSim's rules, the same errors).

Interpolation, as OpenSim's ``ExternalForce`` does it
    With 4 rows or more OpenSim fits each column with ``GCVSpline(3, ...)`` at zero error variance:
    the interpolating *natural cubic* spline through every sample (no smoothing); 2-3 rows are
    interpolated linearly, 1 row is a constant. :meth:`ExternalLoads.at` does the same
    (``method="opensim"``, the default; it equals ``ExternalForce.getForceAtTime`` /
    ``getPointAtTime`` / ``getTorqueAtTime`` to 1e-12 N on gait2392). ``method="linear"`` is
    plain linear interpolation; on gait2392's 600 Hz ground reactions it differs from OpenSim's by
    up to 0.27 N (force), 0.1 mm (point) and 0.14 N m (torque) between samples, and not at all at the
    samples. Times outside the data are a :class:`TimeRangeError` (OpenSim would extrapolate),
    except within a thousandth of a sample step of its ends (taken at the ends).

Filtering
    OpenSim never filters the ground-reaction data itself. ``lowpass_cutoff_frequency_for_load_kinematics``
    belongs to the *load kinematics* file (``external_loads_model_kinematics_file``), which
    OpenSim 3 used to re-express points given in ground in the applied bodies' frames; OpenSim 4.6
    ignores it ("not supported anymore") and so does musdisc (a note in
    :attr:`ExternalLoads.notes`; the file need not exist), reporting the two properties.
    ``read_external_loads(..., lowpass_Hz=f)`` optionally filters every data column with
    OpenSim's coordinate filter (pad, resample when needed, 3rd-order Butterworth forward and
    backward, see
    :mod:`musdisc.gait.inputs`) before interpolation: a musdisc option, not OpenSim behaviour.

Actuators
---------
:func:`read_actuators` reads a ``ForceSet`` file of CoordinateActuator, PointActuator and
TorqueActuator objects into plain dicts (``name``, ``type``, ``enabled``, ``optimal_force``,
``min_control``, ``max_control`` and the type's own fields, body and coordinate names resolved
to indices). Properties missing from an object take the values of the file's ``<defaults>``
object of that type, else OpenSim 4.6's defaults (as OpenSim does): optimal force 1, controls
-inf..inf, PointActuator point 0, point_is_global false, direction (1, 0, 0), force_is_global
false, TorqueActuator axis (0, 0, 1), torque_is_global true. Directions and axes are normalised
(OpenSim applies them as unit vectors). Any other type in the set is a MalformedFileError naming
them all.

A quirk of OpenSim: it registers a file's ``<defaults>`` objects as the process-wide defaults of
their types, so after reading gait2392_SO_Residual_Actuators.xml (defaults: optimal_force 1000)
every actuator read later *in the same process* without an optimal_force gets 1000, not 1.
musdisc applies each file's own defaults only, which is what OpenSim does in a fresh process.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from musdisc.errors import (
    MalformedFileError,
    MissingFileError,
    OpenSimWarning,
    TimeRangeError,
    UnknownNameError,
)
from musdisc.io._xml import Node, child_text, find, floats, load_xml, malformed, xml_bool
from musdisc.io.motion import Motion, read_motion
from musdisc.io.paths import is_dir, is_file, path_error

__all__ = [
    "ACTUATOR_TYPES",
    "actuator_defaults",
    "actuator_from_node",
    "ExternalForceSpec",
    "ExternalLoads",
    "LoadSample",
    "read_actuators",
    "read_external_loads",
]

#: the actuator classes :func:`read_actuators` understands
ACTUATOR_TYPES = ("CoordinateActuator", "PointActuator", "TorqueActuator")


# --------------------------------------------------------------------------- helpers


def _body_index(model: dict, name: str, where: str, role: str) -> int:
    """Body index of an OpenSim body name ('ground', 'pelvis', '/bodyset/pelvis', '/ground')."""
    raw = name.strip()
    key = raw.rsplit("/", 1)[-1] if raw.startswith("/") else raw
    names = [b["name"] for b in model["bodies"]]
    if key in names:
        return names.index(key)
    raise UnknownNameError(
        f"{where}: {role} {raw!r} is not a body of model {model.get('name', '')!r} "
        f"({model.get('source', '')}); its bodies are: {', '.join(names)}"
    )


def _assigned(identifier: str) -> bool:
    return bool(identifier.strip()) and identifier != "Unassigned"


# --------------------------------------------------------------------------- external loads


@dataclass(frozen=True)
class ExternalForceSpec:
    """One OpenSim ExternalForce.

    applied_to_body, force_expressed_in_body : body indices into ``model["bodies"]`` (0 = ground);
    point_expressed_in_body : body index, or None without a point; force_columns, point_columns,
    torque_columns : the three data columns (x, y, z in file order) or None. The point is in metres
    in ``point_expressed_in_body``; the torque is expressed in ``force_expressed_in_body``.
    """

    name: str
    applied_to_body: int
    applied_to_body_name: str
    force_expressed_in_body: int
    point_expressed_in_body: int | None
    force_identifier: str
    point_identifier: str
    torque_identifier: str
    force_columns: tuple[str, str, str] | None
    point_columns: tuple[str, str, str] | None
    torque_columns: tuple[str, str, str] | None

    @property
    def applies_force(self) -> bool:
        return self.force_columns is not None

    @property
    def specifies_point(self) -> bool:
        return self.point_columns is not None

    @property
    def applies_torque(self) -> bool:
        return self.torque_columns is not None


@dataclass(frozen=True, eq=False)
class LoadSample:
    """External loads at given times: ``force``, ``point``, ``torque`` (n_forces, n_times, 3), N,
    m, N m, in the order of :attr:`ExternalLoads.forces` (``force[k]`` is force k's (n_times, 3)).
    A force without a point has point 0 (the applied body's origin, in that body); absent forces
    or torques are zeros."""

    times: np.ndarray
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True, eq=False)
class ExternalLoads:
    """An OpenSim ExternalLoads file with its data (see the module docstring)."""

    name: str
    path: Path
    datafile: Path
    data: Motion
    forces: list[ExternalForceSpec]
    kinematics_file: str | None = None
    kinematics_lowpass_hz: float | None = None
    lowpass_Hz: float | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def time(self) -> np.ndarray:
        return self.data.time

    def names(self) -> list[str]:
        return [f.name for f in self.forces]

    def _columns(self, cols: tuple[str, str, str]) -> np.ndarray:
        return np.column_stack([self.data.column(c) for c in cols])

    def at(self, times, method: str = "opensim") -> LoadSample:
        """Forces, points and torques at ``times`` (s), interpolated as OpenSim's ExternalForce
        does (``method="opensim"``: natural cubic spline through every sample with >= 4 rows,
        linear with 2-3, constant with 1) or linearly (``method="linear"``). TimeRangeError for
        times outside the data."""
        if method not in ("opensim", "linear"):
            raise ValueError(f"method must be 'opensim' or 'linear', not {method!r}")
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if t.ndim != 1:
            raise ValueError(f"times must be 1-D, got shape {t.shape}")
        lo, hi = float(self.time[0]), float(self.time[-1])
        # times a thousandth of a sample step beyond the ends count as the ends (a coordinate
        # storage resampled by OpenSim's filter starts a fraction of a microsecond early)
        step = float(np.min(np.diff(self.time))) if len(self.time) > 1 else 0.0
        tol = max(1e-9 * max(1.0, abs(lo), abs(hi)), 1e-3 * step)
        if len(t) and (not np.all(np.isfinite(t)) or t.min() < lo - tol or t.max() > hi + tol):
            bad = t[~np.isfinite(t) | (t < lo - tol) | (t > hi + tol)]
            raise TimeRangeError(
                f"{self.path}: time(s) {bad[:5].tolist()} outside the data of {self.datafile} "
                f"({lo} to {hi} s); ask for times inside the data"
            )
        t = np.clip(t, lo, hi)
        nf = len(self.forces)
        out = {k: np.zeros((nf, len(t), 3)) for k in ("force", "point", "torque")}
        n = len(self.time)
        for k, f in enumerate(self.forces):
            for key, cols in (("force", f.force_columns), ("point", f.point_columns),
                              ("torque", f.torque_columns)):
                if cols is None:
                    continue
                y = self._columns(cols)
                if n == 1:
                    out[key][k] = y[0]
                elif method == "linear" or n < 4:
                    out[key][k] = np.column_stack([np.interp(t, self.time, y[:, j]) for j in range(3)])
                else:
                    out[key][k] = CubicSpline(self.time, y, bc_type="natural")(t)
        return LoadSample(times=t, force=out["force"], point=out["point"], torque=out["torque"])


def _identifier_columns(loads_path: Path, data: Motion, force: str, kind: str,
                        identifier: str) -> tuple[str, str, str]:
    found = [c for c in data.columns if c.startswith(identifier)]
    if len(found) != 3:
        expected = ", ".join(identifier + a for a in ("x", "y", "z"))
        got = f"matches {', '.join(found)}" if found else "matches no column"
        raise UnknownNameError(
            f"{loads_path}: ExternalForce {force!r}: {kind} identifier {identifier!r} {got} of "
            f"{data.where}; OpenSim needs exactly 3 columns starting with it (e.g. {expected}). "
            f"The file's columns: {', '.join(data.columns)}"
        )
    return (found[0], found[1], found[2])


def _resolve_datafile(path: Path, text: str, notes: list[str]) -> Path:
    """The ExternalLoads file's data file: as given (relative to the xml's folder), else the file
    of the same name in the xml's folder (real files often carry an absolute path from another
    machine, e.g. ``D:\\data\\walk_grf.mot``), with a warning; never one of several."""
    given = Path(text)
    datafile = given if given.is_absolute() else path.parent / given
    what = f"{path}: <datafile>"
    if is_file(datafile, what):
        return datafile
    name = re.split(r"[\\/]", text.strip())[-1]
    folder = path.parent
    found: list[Path] = []
    if name and is_dir(folder, f"{path}: the ExternalLoads file's folder"):
        exact = folder / name
        if is_file(exact, what):
            found = [exact]
        else:  # a path written on a case-insensitive file system
            try:
                names = sorted(p for p in folder.iterdir() if p.name.lower() == name.lower())
            except OSError as exc:
                raise path_error(folder, f"{path}: the ExternalLoads file's folder", exc) from None
            found = [p for p in names if is_file(p, what)]
    if len(found) > 1:
        raise MissingFileError(
            f"{path}: data file {text!r} does not exist and its name matches several files in "
            f"{folder}: {', '.join(p.name for p in found)}; give the datafile's path in the xml"
        )
    if not found:
        raise MissingFileError(f"{path}: data file {text!r} ({datafile}) does not exist, nor does a file "
                               f"{name!r} in {folder}; the datafile is relative to the xml's folder")
    message = (f"{path}: data file {text!r} does not exist; using {found[0].name} in the ExternalLoads "
               "file's folder")
    warnings.warn(message, OpenSimWarning, stacklevel=3)
    notes.append(message)
    return found[0]


def read_external_loads(xml_path: str | Path, model: dict, lowpass_Hz: float | None = None) -> ExternalLoads:
    """Read an OpenSim ExternalLoads .xml and its data file (module docstring).

    ``model`` is a :func:`musdisc.io.osim.reader.read_osim` dict (bodies are resolved to its indices).
    ``lowpass_Hz``: optionally filter every data column with OpenSim's coordinate filter (not
    something OpenSim does to loads). Errors: MissingFileError (xml or data file),
    MalformedFileError (no ExternalLoads, bad values, a force with neither force nor torque),
    UnknownNameError (a body the model lacks, an identifier without exactly 3 columns).
    """
    path = Path(xml_path)
    root = load_xml(path, "external loads")
    el = find(root, "ExternalLoads")
    if el is None:
        raise MalformedFileError(
            f"{path}: no <ExternalLoads> element; is this an OpenSim external loads file?")
    datafile_text = child_text(el, "datafile")
    if not datafile_text:
        raise MalformedFileError(f"{path} line {el.line}: <ExternalLoads> has no <datafile>; name the "
                                 "ground reaction .mot/.sto file there")
    notes: list[str] = []
    datafile = _resolve_datafile(path, datafile_text, notes)
    data = read_motion(datafile)
    if lowpass_Hz is not None and lowpass_Hz >= 0:
        from musdisc.signal import filter_storage

        ft, fd = filter_storage(data.time, data.data, lowpass_Hz)
        # keep the grid from the last time <= the first sample to the first time >= the last one
        i0 = max(int(np.searchsorted(ft, data.time[0], side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(ft, data.time[-1], side="left")), len(ft) - 1)
        keep = slice(i0, i1 + 1)
        data = Motion(name=data.name, time=ft[keep], columns=list(data.columns), data=fd[keep],
                      in_degrees=data.in_degrees, header=dict(data.header), path=data.path)
        notes.append(f"every column of {datafile.name} low-pass filtered at {lowpass_Hz} Hz "
                     "(musdisc option; OpenSim does not filter ground reactions)")
    kin = child_text(el, "external_loads_model_kinematics_file") or None
    kin_lp_el = el.child("lowpass_cutoff_frequency_for_load_kinematics")
    kin_lp = None
    if kin_lp_el is not None and kin_lp_el.text:
        try:
            kin_lp = float(kin_lp_el.text)
        except ValueError:
            raise malformed(path, kin_lp_el, f"not a number: {kin_lp_el.text!r}") from None
    if kin:
        notes.append(
            f"external_loads_model_kinematics_file {kin!r} (and its low-pass {kin_lp} Hz) ignored, as "
            "OpenSim 4.6 ignores it ('not supported anymore'): points stay in the body they are "
            "expressed in"
        )
    forces: list[ExternalForceSpec] = []
    objects = el.child("objects")
    nodes = [] if objects is None else list(objects.children)
    others = [n for n in nodes if n.tag != "ExternalForce"]
    if others:
        raise MalformedFileError(
            f"{path}: ExternalLoads may only hold ExternalForce objects; found "
            + ", ".join(f"<{n.tag} name={n.name!r}> (line {n.line})" for n in others)
        )
    for node in nodes:
        where = f"{path} line {node.line}: ExternalForce {node.name!r}"
        disabled = xml_bool(path, node, "isDisabled", False) or not xml_bool(path, node, "appliesForce", True)
        if disabled:
            notes.append(f"ExternalForce {node.name!r} is disabled and left out")
            continue
        applied = child_text(node, "applied_to_body")
        if not applied:
            raise malformed(path, node, "has no <applied_to_body>; name the body the force acts on")
        fid, pid, tid = (child_text(node, k + "_identifier") for k in ("force", "point", "torque"))
        has_f, has_p, has_t = _assigned(fid), _assigned(pid), _assigned(tid)
        if not has_f and not has_t:
            raise malformed(path, node, "applies neither a force nor a torque (force_identifier and "
                       "torque_identifier are empty)")
        if has_p and not has_f:
            raise malformed(path, node, "specifies a point but no force")
        applied_i = _body_index(model, applied, where, "applied_to_body")
        f_in = child_text(node, "force_expressed_in_body") or "ground"
        p_in = child_text(node, "point_expressed_in_body") or "ground"
        p_index = _body_index(model, p_in, where, "point_expressed_in_body") if has_p else None
        forces.append(ExternalForceSpec(
            name=node.name,
            applied_to_body=applied_i,
            applied_to_body_name=model["bodies"][applied_i]["name"],
            force_expressed_in_body=_body_index(model, f_in, where, "force_expressed_in_body"),
            point_expressed_in_body=p_index,
            force_identifier=fid,
            point_identifier=pid,
            torque_identifier=tid,
            force_columns=_identifier_columns(path, data, node.name, "force", fid) if has_f else None,
            point_columns=_identifier_columns(path, data, node.name, "point", pid) if has_p else None,
            torque_columns=_identifier_columns(path, data, node.name, "torque", tid) if has_t else None,
        ))
    if not forces:
        raise MalformedFileError(f"{path}: no enabled ExternalForce in <ExternalLoads>")
    return ExternalLoads(name=el.name, path=path, datafile=datafile, data=data, forces=forces,
                         kinematics_file=kin, kinematics_lowpass_hz=kin_lp,
                         lowpass_Hz=lowpass_Hz if lowpass_Hz is not None and lowpass_Hz >= 0 else None,
                         notes=notes)


# --------------------------------------------------------------------------- actuators

_COMMON = {"optimal_force": 1.0, "min_control": -math.inf, "max_control": math.inf}
_CLASS_DEFAULTS: dict[str, dict] = {
    "CoordinateActuator": {"coordinate": ""},
    "PointActuator": {"body": "", "point": [0.0, 0.0, 0.0], "point_is_global": False,
                      "direction": [1.0, 0.0, 0.0], "force_is_global": False},
    "TorqueActuator": {"bodyA": "", "bodyB": "", "axis": [0.0, 0.0, 1.0], "torque_is_global": True},
}
_VECTORS = {"point", "direction", "axis"}
_BOOLS = {"point_is_global", "force_is_global", "torque_is_global"}
_SCALARS = {"optimal_force", "min_control", "max_control"}
_STRINGS = {"coordinate", "body", "bodyA", "bodyB"}


def _properties(path: Path, node: Node, base: dict) -> dict:
    props = dict(base)
    for key in props:
        c = node.child(key)
        if c is None or (not c.text and key not in _STRINGS):
            continue
        if key in _VECTORS:
            props[key] = floats(path, c, 3)
        elif key in _BOOLS:
            props[key] = xml_bool(path, node, key, props[key])
        elif key in _SCALARS:
            props[key] = floats(path, c, 1)[0]
        else:
            props[key] = c.text
    return props


def _unit(path: Path, node: Node, v: list[float], what: str) -> list[float]:
    n = math.sqrt(sum(x * x for x in v))
    if n == 0 or not math.isfinite(n):
        raise malformed(path, node, f"{what} {v} is not a direction (zero or not finite)")
    return [x / n for x in v]


def actuator_defaults(path: Path, defaults: Node | None) -> dict[str, dict]:
    """The properties an actuator of each type takes when its element lacks them: OpenSim 4.6's
    defaults, overridden by the objects of a ``<defaults>`` element (a set file's or a model's)."""
    out: dict[str, dict] = {t: {**_COMMON, **d} for t, d in _CLASS_DEFAULTS.items()}
    if defaults is not None:
        for d in defaults.children:
            if d.tag in out:
                out[d.tag] = _properties(path, d, out[d.tag])
    return out


def actuator_from_node(path: Path, node: Node, model: dict, defaults: dict[str, dict] | None = None) -> dict:
    """One CoordinateActuator, PointActuator or TorqueActuator element (of a set file or a
    model's ForceSet) as :func:`read_actuators` describes it; ``defaults`` from
    :func:`actuator_defaults` (OpenSim's own when None)."""
    if node.tag not in ACTUATOR_TYPES:
        raise MalformedFileError(f"{path} line {node.line}: <{node.tag} name={node.name!r}> is not an "
                                 f"actuator musdisc reads ({', '.join(ACTUATOR_TYPES)})")
    defaults = defaults if defaults is not None else actuator_defaults(path, None)
    coord_names = [c["name"] for c in model["coordinates"]]
    where = f"{path} line {node.line}: {node.tag} {node.name!r}"
    p = _properties(path, node, defaults[node.tag])
    enabled = not xml_bool(path, node, "isDisabled", False) and xml_bool(path, node, "appliesForce", True)
    a = {"name": node.name, "type": node.tag, "enabled": enabled, "optimal_force": p["optimal_force"],
         "min_control": p["min_control"], "max_control": p["max_control"]}
    if a["min_control"] > a["max_control"]:
        raise malformed(path, node, f"min_control {a['min_control']} > max_control {a['max_control']}")
    if node.tag == "CoordinateActuator":
        name = p["coordinate"]
        if name not in coord_names:
            raise UnknownNameError(
                f"{where}: coordinate {name!r} is not in model {model.get('name', '')!r}; its "
                f"coordinates are: {', '.join(coord_names)}"
            )
        a.update(coordinate=coord_names.index(name), coordinate_name=name)
    elif node.tag == "PointActuator":
        b = _body_index(model, p["body"] or "", where, "body")
        a.update(body=b, body_name=model["bodies"][b]["name"], point=p["point"],
                 point_is_global=p["point_is_global"],
                 direction=_unit(path, node, p["direction"], "direction"),
                 force_is_global=p["force_is_global"])
    else:
        ba = _body_index(model, p["bodyA"] or "", where, "bodyA")
        bb = _body_index(model, p["bodyB"] or "", where, "bodyB")
        a.update(bodyA=ba, bodyB=bb, bodyA_name=model["bodies"][ba]["name"],
                 bodyB_name=model["bodies"][bb]["name"], axis=_unit(path, node, p["axis"], "axis"),
                 torque_is_global=p["torque_is_global"])
    return a


def read_actuators(xml_path: str | Path, model: dict) -> list[dict]:
    """Read an OpenSim actuator set (a ``ForceSet`` file such as gait2392_SO_Residual_Actuators.xml).

    Returns one dict per object, in file order::

        common: {"name", "type", "enabled", "optimal_force", "min_control", "max_control"}
        CoordinateActuator: + {"coordinate": index into model["coordinates"], "coordinate_name"}
        PointActuator: + {"body": body index, "body_name", "point": [3] m (in the body, or ground
                          if point_is_global), "point_is_global", "direction": unit [3] (in ground
                          if force_is_global, else in the body), "force_is_global"}
        TorqueActuator: + {"bodyA", "bodyB": body indices, "bodyA_name", "bodyB_name", "axis": unit
                          [3] (in ground if torque_is_global, else in bodyA), "torque_is_global"}

    The force of a PointActuator is control x optimal_force along direction; a TorqueActuator
    applies control x optimal_force about axis to bodyA and the opposite to bodyB.
    MalformedFileError for unknown actuator types (all named) or bad values; UnknownNameError
    for a body or coordinate the model lacks. (A model's own actuators are read by
    :func:`musdisc.io.osim.reader.read_osim` with :func:`actuator_from_node`.)
    """
    path = Path(xml_path)
    root = load_xml(path, "actuator set")
    fs = find(root, "ForceSet")
    if fs is None:
        raise MalformedFileError(
            f"{path}: no <ForceSet> element; is this an OpenSim actuator (force set) file?")
    defaults = actuator_defaults(path, fs.child("defaults"))
    objects = fs.child("objects")
    nodes = [] if objects is None else list(objects.children)
    unknown = [n for n in nodes if n.tag not in ACTUATOR_TYPES]
    if unknown:
        raise MalformedFileError(
            f"{path}: unsupported actuator type(s): "
            + ", ".join(f"<{n.tag} name={n.name!r}> (line {n.line})" for n in unknown)
            + f"; musdisc reads {', '.join(ACTUATOR_TYPES)}"
        )
    return [actuator_from_node(path, node, model, defaults) for node in nodes]
