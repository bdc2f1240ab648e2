"""Inverse dynamics, static optimisation and joint reaction over a motion (the Rust core), as
OpenSim's tools define them, with OpenSim's coordinate processing (:mod:`musdisc.gait.inputs`).

    musdisc gait MODEL.osim --ik IK.mot --external-loads LOADS.xml [--actuators ACT.xml
                 [--replace-actuators]] [--t0 T --t1 T] [--lowpass HZ] [--physiology on] --out DIR

writes ``inverse_dynamics.sto`` (``<coordinate>_moment`` for a rotational coordinate, else
``_force``, as OpenSim labels them; N m or N), ``so_activation.sto`` and ``so_force.sto`` (muscles,
then the actuators), ``joint_reaction.sto`` (``<joint>_on_<child>_in_ground_fx ... _mz`` and
``_px .. _pz``, the reaction on the joint's child body at the origin of the joint frame in the
child, as OpenSim's JointReaction reports it) and ``summary.json`` (per joint the peak resultant
contact force in N and body weights and its time, the per-frame solver statuses, timing,
``physiology`` "on"/"off" and the ``muscle_model``, the gait ``cycles`` per side
(:func:`gait_cycles`), notes);
:mod:`musdisc.report.gait` adds ``figures/joint_contact.png`` and ``gait.html``.

Static optimisation minimises sum a^2 over muscles and the actuators (within their control
limits), matching the inverse-dynamics generalised force of every unconstrained coordinate; a frame
the actuators cannot balance comes back with status "infeasible" and its residual (N m), not as an
error. Muscles are ideal force generators F = a F0 (``physiology=False``, OpenSim's
``use_muscle_physiology = false``) or, with ``physiology=True`` (OpenSim's
``use_muscle_physiology = true``), F = a x strength where each muscle's strength at a frame is its
active fibre force at activation 1 with a rigid tendon at the frame's path length and lengthening
speed (force-length, force-velocity, pennation; Thelen2003, Millard2012 and DeGrooteFregly2016
muscles with the curves read from the model: :mod:`musdisc.multibody.muscles`); passive fibre
force does not enter, as in OpenSim, whose static optimisation overrides every actuator's force. A
muscle of another class is an error before any work. The path speeds are those of the speeds the
AnalyzeTool gives its analyses (the second spline, as the accelerations).

The actuators are, as OpenSim's AnalyzeTool with ``replace_force_set = false`` has them, the
model's own CoordinateActuators, PointActuators and TorqueActuators (enabled ones, with their
optimal forces and control limits) followed by those of ``--actuators``; ``--replace-actuators``
uses the file's only (the muscles stay; OpenSim's replace_force_set would drop them too). A name
in both is an error. Any other force of the model that is not a muscle (springs, ligaments,
CoordinateLimitForces, ...) is refused by name unless ``--allow-unrepresented``.

Coupled coordinates (CoordinateCouplerConstraints, e.g. the patellae of Rajagopal's models and of
the Grand Challenge model GC5), as OpenSim's tools treat them (opensim-core 4.6):

* InverseDynamicsTool: ``InverseDynamicsSolver`` calls Simbody's
  ``calcResidualForceIgnoringConstraints``: the generalised force of every coordinate with its own
  q, q', q'', the dependent ones included (``knee_angle_r_beta_force``, labelled ``_force``
  because a Coupled coordinate is not Rotational); the constraint plays no part.
* StaticOptimization: its acceleration constraints are the coordinates that are not
  ``isConstrained`` (neither locked, prescribed, nor a coupler's dependent one); the accelerations
  come from forward dynamics with the constraints, so the coupler's force is eliminated: musdisc
  balances the generalised forces projected onto the independent coordinates (tau_i + s f' tau_d;
  a muscle's moment arm about the knee includes its patellar share, as computeMomentArm's).
* JointReaction: Simbody's mobilizer reactions after forward dynamics include the constraint
  forces; the coupler's are mobility forces inside the coupled joints (inside a reported joint,
  part of its reaction; inside a subtree, cancelling), which the subtree resultant musdisc computes
  from the coupled motion includes.

musdisc computes the dependent coordinates, speeds and accelerations from the couplers (f''
included) and does not read their columns; a column that disagrees is said in one warning (the GC5
IK files give the patellae in degrees, which OpenSim, not converting a Coupled coordinate, would
read as radians). Simbody's velocity terms of a CustomJoint whose one coordinate turns several
rotations (the walker knee) are reproduced (:mod:`musdisc.multibody.dynamics` in the core).
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import InputError, OpenSimWarning, ParameterError, UnrepresentedComponentError
from musdisc.io.atomic import write_text
from musdisc.multibody.dynamics import (
    SolverStatus,
    inverse_dynamics,
    joint_reactions,
    static_optimization,
    status_counts,
)
from musdisc.multibody.kinematics import KinematicModel
from musdisc.multibody.muscles import MusclePhysiology, muscle_physiology

__all__ = [
    "GaitResult",
    "actuator_spec",
    "gait_cycles",
    "model_actuators",
    "muscle_control_bounds",
    "run_gait",
    "write_gait",
]


@dataclass
class GaitResult:
    times: np.ndarray
    coordinate_names: list[str]
    tau: np.ndarray
    actuator_names: list[str]
    controls: np.ndarray
    forces: np.ndarray
    status: list[SolverStatus]
    residual: np.ndarray
    joint_names: list[str]
    child_names: list[str]
    reactions: np.ndarray  # (p, joints, 6): force N, moment N m, in ground, on child
    reaction_points: np.ndarray  # (p, joints, 3) m, ground
    body_weight_N: float
    timing_s: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    n_muscles: int = 0
    parent_names: list[str] = field(default_factory=list)
    body_rotations: np.ndarray | None = None  # (p, bodies, 3, 3) in ground
    parent_points: np.ndarray | None = None  # (p, joints, 3): the joint frame's origin in the parent
    joint_bodies: list[tuple[int, int]] = field(default_factory=list)  # (child, parent) indices
    #: model components the results do not represent (allowed by the caller); empty normally
    unrepresented: list[str] = field(default_factory=list)
    #: static optimisation with muscle physiology (OpenSim's use_muscle_physiology)
    physiology: bool = False
    #: the muscle model static optimisation used, in words (summary.json's "muscle_model")
    muscle_model: str = "ideal force generators F = a max_isometric_force"
    #: (p, m) N each muscle's strength (force at activation 1) per frame with physiology, else None
    muscle_strength: np.ndarray | None = None
    #: per side ("L", "R"): the gait cycles (heel strike to heel strike) within the analysed
    #: window and the contact events of the whole record, from the ground reactions
    #: (:func:`gait_cycles`); summary.json's "cycles"
    cycles: dict = field(default_factory=dict)

    def reaction(
        self, k: int, on: str = "child", frame: str = "ground"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(force, moment, point) (p, 3) of joint k on the ``child`` (at the joint frame's origin in
        the child) or the ``parent`` (equal and opposite, at the origin in the parent), expressed in
        ``ground``, ``child`` or ``parent``."""
        f, m, pc = self.reactions[:, k, :3], self.reactions[:, k, 3:], self.reaction_points[:, k]
        if on == "parent":
            if self.parent_points is None:
                raise ParameterError("this result has no parent points; run it with run_gait")
            pp = self.parent_points[:, k]
            m = -(m + np.cross(pc - pp, f))
            f, pc = -f, pp
        elif on != "child":
            raise ParameterError(f"reaction on must be 'child' or 'parent', got {on!r}")
        if frame != "ground":
            if frame not in ("child", "parent"):
                raise ParameterError(f"reaction frame must be 'ground', 'child' or 'parent', got {frame!r}")
            if self.body_rotations is None:
                raise ParameterError("this result has no body rotations; run it with run_gait")
            b = self.joint_bodies[k][0 if frame == "child" else 1]
            rt = np.transpose(self.body_rotations[:, b], (0, 2, 1))
            f, m = np.einsum("pij,pj->pi", rt, f), np.einsum("pij,pj->pi", rt, m)
        return f, m, pc


#: the lower activation bound OpenSim gives a muscle class that has a minimum activation
MINIMUM_ACTIVATION = {"Thelen2003Muscle": 0.01, "Millard2012EquilibriumMuscle": 0.01}


def muscle_control_bounds(model: dict) -> tuple[list[float], list[float]]:
    """Activation bounds of every muscle as OpenSim's static optimisation uses them: the muscle's
    min_control / max_control, where a Thelen or Millard muscle's minimum activation (default
    0.01) is the lower bound."""
    lower, upper = [], []
    for m in model["muscles"]:
        props = m.get("properties", {})
        lo = float(props.get("min_control", 0.0))
        lo = max(lo, float(props.get("minimum_activation", MINIMUM_ACTIVATION.get(m.get("class", ""), 0.0))))
        lower.append(lo)
        upper.append(float(props.get("max_control", 1.0)))
    return lower, upper


def _finite(v: float | None, unbounded: float) -> float:
    """Unbounded controls (OpenSim's -infinity / infinity; None in a model dict) as large finite
    numbers for JSON."""
    return unbounded if v is None else float(np.clip(float(v), -1e12, 1e12))


def actuator_spec(a: dict) -> dict:
    """The Rust core's description of an actuator read by :func:`musdisc.io.loads.read_actuators`
    or of a model's own (:func:`model_actuators`): bodies and coordinates by index, unbounded
    controls as +-1e12."""
    t = a["type"]
    common = {
        "type": t,
        "name": a.get("name", ""),
        "optimal_force": float(a["optimal_force"]),
        "min_control": _finite(a["min_control"], -1e12),
        "max_control": _finite(a["max_control"], 1e12),
    }
    if t == "CoordinateActuator":
        return {**common, "coordinate": int(a["coordinate"])}
    if t == "PointActuator":
        return {
            **common,
            "body": int(a["body"]),
            "point": list(a["point"]),
            "point_is_global": bool(a["point_is_global"]),
            "direction": list(a["direction"]),
            "force_is_global": bool(a["force_is_global"]),
        }
    if t == "TorqueActuator":
        return {
            **common,
            "body_a": int(a["bodyA"]),
            "body_b": int(a["bodyB"]),
            "axis": list(a["axis"]),
            "torque_is_global": bool(a["torque_is_global"]),
        }
    raise ParameterError(f"actuator {a.get('name')!r}: type {t!r} is not supported")


def model_actuators(model: dict) -> list[dict]:
    """The model's own CoordinateActuators, PointActuators and TorqueActuators (enabled or not),
    as :func:`musdisc.io.osim.reader.read_osim` reads them (``other_forces`` entries with an
    ``"actuator"``), in ForceSet order."""
    return [f["actuator"] for f in model.get("other_forces", []) if "actuator" in f]


def _check_dynamics_components(model: dict, where: str, allowed: bool) -> None:
    """What inverse dynamics, static optimisation and joint reaction do not represent: the
    model's own forces other than muscles and actuators (springs, ligaments, limit forces, ...:
    OpenSim's tools would apply them)."""
    forces = [f for f in model.get("other_forces", []) if "actuator" not in f]
    if not forces:
        return
    names = ", ".join(f"{f['type']} {f['name']!r}" for f in forces[:6])
    names += ", ..." if len(forces) > 6 else ""
    message = (f"{where}: the walking analyses do not represent {len(forces)} force(s) other than muscles "
               f"and actuators ({names}) that OpenSim's tools would apply")
    if not allowed:
        raise UnrepresentedComponentError(
            message + ". Their results would be wrong; pass --allow-unrepresented to run without them "
            "(the summary marks it)"
        )
    model.setdefault("unrepresented", []).append(message)
    warnings.warn(message + " (allowed: the summary marks it)", OpenSimWarning, stacklevel=3)


def _actuator_set(model: dict, model_path, actuators_xml, replace: bool) -> tuple[list[dict], list[str]]:
    """The enabled actuators static optimisation uses, as OpenSim's AnalyzeTool with
    ``replace_force_set = false`` does: the model's own, then those of ``actuators_xml``; with
    ``replace`` the file's only. Notes saying which."""
    from musdisc.io.loads import read_actuators

    own = [] if replace else [a for a in model_actuators(model) if a.get("enabled", True)]
    extra = read_actuators(actuators_xml, model) if actuators_xml is not None else []
    extra = [a for a in extra if a.get("enabled", True)]
    acts = own + extra
    names = [a["name"] for a in acts]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(
            f"{actuators_xml}: actuator name(s) {', '.join(dup)} also name actuators of {model_path}; "
            "rename them, or pass --replace-actuators to use the file's actuators instead of the model's"
        )
    notes = []
    if own:
        notes.append(f"{len(own)} actuator(s) of the model ({', '.join(a['name'] for a in own[:4])}"
                     f"{', ...' if len(own) > 4 else ''}) join static optimisation, as OpenSim's with the "
                     "model's force set")
    elif replace and model_actuators(model):
        notes.append(f"the model's {len(model_actuators(model))} actuator(s) replaced by those of "
                     f"{actuators_xml} (--replace-actuators)")
    return acts, notes


def gait_cycles(loads, t0: float, t1: float, up=(0.0, 1.0, 0.0)) -> dict:
    """Per side ("L", "R") the gait cycles found from the ground reactions
    (:mod:`musdisc.gait.cycles`: heel strike to heel strike, 20 N threshold): ``cycles`` (those
    within t0-t1 s: ``t_start_s``, ``t_end_s``, ``duration_s``, ``toe_off_s``,
    ``stance_fraction``), ``heel_strikes_s`` and ``toe_offs_s`` of the whole record and the
    ``forces`` summed; for a side whose foot carries no force of the file, ``note`` says so."""
    from musdisc.gait.cycles import find_gait_cycles, foot_events

    out = {}
    for side in ("L", "R"):
        try:
            ev = foot_events(loads, side, up=up)
            found = find_gait_cycles(loads, side, t0=t0, t1=t1, up=up)
        except InputError as e:
            out[side] = {"cycles": [], "note": str(e)}
            continue
        out[side] = {
            "cycles": [
                {"t_start_s": c.t_start, "t_end_s": c.t_end, "duration_s": c.duration_s,
                 "toe_off_s": c.toe_off, "stance_fraction": c.stance_fraction}
                for c in found
            ],
            "heel_strikes_s": list(ev.heel_strikes),
            "toe_offs_s": list(ev.toe_offs),
            "forces": list(ev.forces),
        }
    return out


def run_gait(
    model_path: str | Path,
    ik_path: str | Path,
    loads_xml: str | Path,
    *,
    actuators_xml: str | Path | None = None,
    t0: float | None = None,
    t1: float | None = None,
    lowpass: float | None = None,
    physiology: bool = False,
    joints: list[str] | None = None,
    model: dict | None = None,
    allow_unrepresented: bool = False,
    replace_actuators: bool = False,
) -> GaitResult:
    """Runs inverse dynamics, static optimisation and joint reaction (see the module docstring).
    ``model`` may give an already-read model dict for ``model_path``. The model's own actuators
    join static optimisation, then those of ``actuators_xml`` (``replace_actuators``: the
    file's only). A model with forces other than muscles and actuators (springs, ligaments, ...)
    is refused unless ``allow_unrepresented``: the dynamics would need them."""
    from musdisc.gait.inputs import dependent_columns_note, loads_in_ground, prepare_coordinates
    from musdisc.io.loads import read_external_loads
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim

    timing = {}
    t = time.perf_counter()
    model = model if model is not None else read_osim(model_path, allow_unrepresented=allow_unrepresented)
    _check_dynamics_components(model, str(model_path), allow_unrepresented)
    # every muscle's class and curves checked before any work
    phys: MusclePhysiology | None = muscle_physiology(model, str(model_path)) if physiology else None
    km = KinematicModel(model, source=str(model_path))
    motion = read_motion(ik_path)
    known = {c["name"] for c in model["coordinates"]}
    extra = [c for c in motion.columns if c not in known]
    t0 = float(motion.time[0]) if t0 is None else float(t0)
    t1 = float(motion.time[-1]) if t1 is None else float(t1)
    loads = read_external_loads(loads_xml, model)
    acts, act_notes = _actuator_set(model, model_path, actuators_xml, replace_actuators)
    rust_acts = json.dumps([actuator_spec(a) for a in acts])
    coupler_notes = []
    if km.dependent_coordinates:
        names = model["coordinates"]
        coupler_notes.append(
            "coupled coordinates follow their CoordinateCouplerConstraints ("
            + ", ".join(f"{names[c['dependent']]['name']} of {names[c['independent'][0]]['name']}"
                        for c in model["couplers"])
            + "): inverse dynamics reports every coordinate's generalised force ignoring the constraints "
            "(as OpenSim's InverseDynamicsTool), static optimisation balances the independent ones"
        )
        disagreement = dependent_columns_note(motion, model, km)
        if disagreement:
            warnings.warn(disagreement, OpenSimWarning, stacklevel=2)
            coupler_notes.append(disagreement)
    times, q, qd, qdd = prepare_coordinates(motion, model, t0, t1, lowpass, tool="inverse_dynamics")
    times2, q2, qd2, qdd2 = prepare_coordinates(motion, model, t0, t1, lowpass, tool="analyze")
    # dependent coordinates, their speeds and accelerations from their couplers
    q, qd, qdd = km.couple_states(q, qd, qdd)
    q2, qd2, qdd2 = km.couple_states(q2, qd2, qdd2)
    lg, lb = loads_in_ground(km, loads, times, q)
    lg2, _ = loads_in_ground(km, loads, times2, q2)
    timing["inputs_s"] = time.perf_counter() - t

    t = time.perf_counter()
    tau = inverse_dynamics(km, q, qd, qdd, lg, lb)
    timing["inverse_dynamics_s"] = time.perf_counter() - t

    # OpenSim's unconstrained coordinates: neither locked nor dependent on a coupler
    dependent = set(km.dependent_coordinates)
    rows = [
        i for i, c in enumerate(model["coordinates"]) if not c.get("locked", False) and i not in dependent
    ]
    t = time.perf_counter()
    lower, upper = muscle_control_bounds(model)
    so = static_optimization(km, q2, qd2, qdd2, rust_acts, rows, lg2, lb, lower, upper, physiology=phys)
    timing["static_optimization_s"] = time.perf_counter() - t
    if phys is not None:
        muscle_model = (
            f"{phys.describe()}: strength per frame = rigid-tendon active fibre force at activation 1 "
            "(force-length, force-velocity, pennation; OpenSim's use_muscle_physiology = true)"
        )
    else:
        muscle_model = (
            "ideal force generators F = a max_isometric_force (OpenSim's use_muscle_physiology = false)"
        )

    jnames = [j["name"] for j in model["joints"]]
    sel = list(range(len(jnames))) if joints is None else [jnames.index(j) for j in joints]
    nm = len(km.muscle_names)
    forces = so.forces
    t = time.perf_counter()
    reac = joint_reactions(km, q2, qd2, qdd2, sel, forces[:, :nm], rust_acts, forces[:, nm:], lg2, lb)
    timing["joint_reaction_s"] = time.perf_counter() - t
    x = km.body_transforms(q2)
    points = km.joint_origins(q2, sel, "child", transforms=x)
    mass = sum(b["mass"] for b in model["bodies"])
    gravity = np.asarray(model.get("gravity") or [0, -9.80665, 0], dtype=float)
    g = np.linalg.norm(gravity)
    cycles = gait_cycles(loads, float(times2[0]), float(times2[-1]), up=tuple(-gravity / g))
    return GaitResult(
        times=times2,
        coordinate_names=km.coordinate_names,
        tau=tau,
        actuator_names=km.muscle_names + [a["name"] for a in acts],
        controls=so.controls,
        forces=forces,
        status=list(so.status),
        residual=so.residual,
        joint_names=[jnames[j] for j in sel],
        child_names=[km.body_names[model["joints"][j]["child"]] for j in sel],
        reactions=np.asarray(reac),
        reaction_points=points,
        body_weight_N=float(mass * g),
        timing_s=timing,
        notes=list(loads.notes)
        + ([f"{ik_path}: columns not in the model, ignored: {', '.join(extra)}"] if extra else [])
        + act_notes
        + coupler_notes,
        n_muscles=nm,
        parent_names=[km.body_names[model["joints"][j]["parent"]] for j in sel],
        body_rotations=x[:, :, :3, :3],
        parent_points=km.joint_origins(q2, sel, "parent", transforms=x),
        joint_bodies=[(model["joints"][j]["child"], model["joints"][j]["parent"]) for j in sel],
        unrepresented=list(model.get("unrepresented", [])),
        physiology=phys is not None,
        muscle_model=muscle_model,
        muscle_strength=so.strength if phys is not None else None,
        cycles=cycles,
    )


def _sto(path: Path, times, columns, data, name: str) -> None:
    from musdisc.io.motion import write_sto

    write_sto(path, times, columns, np.asarray(data), name=name, in_degrees=False)


def write_gait(
    result: GaitResult,
    out_dir: str | Path,
    model: dict,
    *,
    progress: bool = False,
    on: str = "child",
    frame: str = "ground",
) -> dict:
    """Writes the STO files and summary.json; returns the summary. The joint reactions are
    reported on the joints' ``on`` bodies, expressed in ``frame``. The figure and ``gait.html``
    are :func:`musdisc.report.gait.write_gait_report`'s."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # OpenSim labels a coordinate's generalised force "_moment" when its motion type is rotational,
    # else "_force" (translational and coupled coordinates: gait2392's pelvis_tx, GC5's patellae)
    motion = [c.get("motion_type", "rotational") for c in model["coordinates"]]
    id_cols = [
        f"{n}_{'moment' if motion[i] == 'rotational' else 'force'}"
        for i, n in enumerate(result.coordinate_names)
    ]
    r = result
    jr_cols, jr_data = [], []
    for k, j in enumerate(r.joint_names):
        body = r.child_names[k] if on == "child" else r.parent_names[k]
        in_name = (
            "ground" if frame == "ground" else (r.child_names[k] if frame == "child" else r.parent_names[k])
        )
        f, m, pt = r.reaction(k, on, frame)
        for comp, v in (
            ("fx", f[:, 0]),
            ("fy", f[:, 1]),
            ("fz", f[:, 2]),
            ("mx", m[:, 0]),
            ("my", m[:, 1]),
            ("mz", m[:, 2]),
            ("px", pt[:, 0]),
            ("py", pt[:, 1]),
            ("pz", pt[:, 2]),
        ):
            jr_cols.append(f"{j}_on_{body}_in_{in_name}_{comp}")
            jr_data.append(v)
    resultant = np.linalg.norm(r.reactions[:, :, :3], axis=2)
    joints = {}
    for k, j in enumerate(r.joint_names):
        i = int(np.argmax(resultant[:, k]))
        joints[j] = {
            "child": r.child_names[k],
            "peak_N": float(resultant[i, k]),
            "peak_BW": float(resultant[i, k] / r.body_weight_N),
            "time_s": float(r.times[i]),
            "frame": i,
        }
    n = len(r.times)
    summary = {
        "frames": n,
        "t0": float(r.times[0]),
        "t1": float(r.times[-1]),
        "body_weight_N": r.body_weight_N,
        "joints": joints,
        "so_status": status_counts(r.status),
        "so_status_per_frame": [s.value for s in r.status],
        "so_residual_per_frame": r.residual.tolist(),
        "timing_s": r.timing_s,
        "per_frame_ms": {
            k.replace("_s", ""): 1e3 * v / max(n, 1) for k, v in r.timing_s.items() if k != "inputs_s"
        },
        "cycles": r.cycles,
        "physiology": "on" if r.physiology else "off",
        "muscle_model": r.muscle_model,
        "notes": r.notes,
        "unrepresented": r.unrepresented,
    }
    _sto(out / "inverse_dynamics.sto", r.times, id_cols, r.tau, "Inverse Dynamics")
    _sto(out / "so_activation.sto", r.times, r.actuator_names, r.controls, "Static Optimization activations")
    _sto(out / "so_force.sto", r.times, r.actuator_names, r.forces, "Static Optimization forces")
    _sto(out / "joint_reaction.sto", r.times, jr_cols, np.stack(jr_data, axis=1), "Joint Reaction")
    write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary
