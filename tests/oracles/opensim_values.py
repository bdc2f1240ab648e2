"""OpenSim 4.6's values for fixed inputs, read through its Python API (the counterpart of
:mod:`oracles.opensim_runs`, which runs OpenSim's tools).

Each function loads what it needs in a temporary working folder (``opensim.log`` lands there),
restores OpenSim's process-wide defaults of the files it read afterwards
(:func:`oracles.opensim_runs.pristine_opensim_defaults`) and returns plain JSON-able values
(lists, dicts, floats as OpenSim returned them) or a :class:`~oracles.opensim_runs.Table`:

    model_facts(model, pose_sets)            coordinates, bodies, joints, muscles, gravity; body
                                             transforms, muscle lengths, path points at poses
    random_poses(coordinates, n, seed)       the default pose and n random poses within the ranges
    moment_arms(model, coords, poses, pairs)   body origins, lengths, computeMomentArm at poses
    coupled_paths(model, poses, pairs)       lengths and computeMomentArm at poses with the
                                             couplers' dependent coordinates set by OpenSim
    inverse_dynamics_at(model, states)       InverseDynamicsSolver at (q, qdot, qddot) states
    joint_reactions_at(model, states, joints)   forward-dynamics accelerations and the joints'
                                             reactions on the child in ground, gravity only
    external_forces_at(model, loads, times)  ExternalForce force / point / torque at times
    filtered_storage(motion, lowpass)        Storage.pad(n // 2) then lowpassIIR
    gcv_splines(model, motion, lowpass, times)   q, u, u' of GCVSplineSet(5) on the filtered storage
    coordinates_in_radians(model, motion)    convertDegreesToRadians of a motion's storage
    muscle_capacities_at(model, states, a)   path lengths, lengthening speeds and
                                             calcInextensibleTendonActiveFiberForce at states

``opensim`` is imported only when a function is called. Used by ``tests/reference/make_reference.py``
(which writes the committed reference files), by its live cross-check and by the tests that feed
OpenSim files written during the test.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from oracles.opensim_runs import Table, _opensim_in_tempdir, pristine_opensim_defaults

__all__ = [
    "MOTION_TYPES",
    "coordinates_in_radians",
    "coupled_paths",
    "external_forces_at",
    "filtered_storage",
    "gcv_splines",
    "inverse_dynamics_at",
    "joint_reactions_at",
    "model_facts",
    "moment_arms",
    "muscle_capacities_at",
    "random_poses",
]

#: OpenSim's Coordinate::MotionType values
MOTION_TYPES = {1: "rotational", 2: "translational", 3: "coupled"}

PathLike = str | os.PathLike


def _vec(v, n: int) -> list[float]:
    return [float(v.get(i)) for i in range(n)]


def _transform(x) -> list[list[float]]:
    r, p = x.R(), x.p()
    out = np.eye(4)
    for i in range(3):
        for j in range(3):
            out[i, j] = r.get(i, j)
        out[i, 3] = p.get(i)
    return out.tolist()


def _array_double(osim, getter) -> list[float]:
    a = osim.ArrayDouble()
    getter(a)
    return [float(a.get(i)) for i in range(a.getSize())]


def _set_pose(model, state, coordinates: Sequence[dict], q: Sequence[float]) -> list[float]:
    """Sets the unlocked coordinates (OpenSim refuses to move locked ones), realises positions;
    returns the values OpenSim then holds."""
    cs = model.getCoordinateSet()
    for c, v in zip(coordinates, q, strict=True):
        if not c["default_locked"]:
            cs.get(c["name"]).setValue(state, float(v), False)
    model.realizePosition(state)
    return [float(cs.get(c["name"]).getValue(state)) for c in coordinates]


def random_poses(coordinates: Sequence[dict], n: int, seed: int) -> list[list[float]]:
    """The default pose and ``n`` random poses, uniform within each coordinate's range (locked
    coordinates at their default), from ``numpy.random.default_rng(seed)``; ``coordinates`` as in
    :func:`model_facts` (``range``, ``default_value``, ``default_locked``)."""
    rng = np.random.default_rng(seed)
    out = [[c["default_value"] for c in coordinates]]
    for _ in range(n):
        out.append([c["default_value"] if c["default_locked"] else float(rng.uniform(*c["range"]))
                    for c in coordinates])
    return out


def model_facts(model_path: PathLike, pose_sets: Mapping[str, tuple[int, int]] | None = None) -> dict:
    """What OpenSim reads from ``model_path`` and computes at poses.

    ``coordinates`` (name, range, default_value, default_locked, locked (in the initial state),
    default_clamped, motion_type (1 rotational, 2 translational, 3 coupled), joint), ``bodies``
    (name, mass, mass_center, inertia: moments then products about the mass centre), ``joints``
    (name, class, the base frames of the parent and child frames), ``muscles`` (name, class,
    max_isometric_force, optimal_fiber_length, tendon_slack_length, pennation_angle,
    max_contraction_velocity, path_points: the path point set's size), ``gravity``; and for each
    ``pose_sets`` entry ``name: (n, seed)`` the :func:`random_poses` with, at each, ``q``,
    ``q_opensim`` (what OpenSim holds after setting q), and in the order of ``bodies`` and
    ``muscles``: ``transforms`` (4x4 in ground), ``lengths`` (m) and ``paths`` (the current path's
    points in ground)."""
    path = Path(model_path).resolve()
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        model = osim.Model(str(path))
        state = model.initSystem()
        cs, bs, js, ms = model.getCoordinateSet(), model.getBodySet(), model.getJointSet(), model.getMuscles()
        coordinates = []
        for i in range(cs.getSize()):
            c = cs.get(i)
            coordinates.append({
                "name": c.getName(), "range": [c.getRangeMin(), c.getRangeMax()],
                "default_value": c.getDefaultValue(), "default_locked": bool(c.getDefaultLocked()),
                "locked": bool(c.getLocked(state)), "default_clamped": bool(c.getDefaultClamped()),
                "motion_type": int(c.getMotionType()), "joint": c.getJoint().getName(),
            })
        bodies = []
        for i in range(bs.getSize()):
            b = bs.get(i)
            inertia = b.getInertia()
            bodies.append({"name": b.getName(), "mass": b.getMass(),
                           "mass_center": _vec(b.getMassCenter(), 3),
                           "inertia": _vec(inertia.getMoments(), 3) + _vec(inertia.getProducts(), 3)})
        joints = [{"name": j.getName(), "class": j.getConcreteClassName(),
                   "parent_body": j.getParentFrame().findBaseFrame().getName(),
                   "child_body": j.getChildFrame().findBaseFrame().getName()}
                  for j in (js.get(i) for i in range(js.getSize()))]
        muscles = [{"name": m.getName(), "class": m.getConcreteClassName(),
                    "max_isometric_force": m.getMaxIsometricForce(),
                    "optimal_fiber_length": m.getOptimalFiberLength(),
                    "tendon_slack_length": m.getTendonSlackLength(),
                    "pennation_angle": m.getPennationAngleAtOptimalFiberLength(),
                    "max_contraction_velocity": m.getMaxContractionVelocity(),
                    "path_points": int(m.getGeometryPath().getPathPointSet().getSize())}
                   for m in (ms.get(i) for i in range(ms.getSize()))]
        facts = {"model": model.getName(), "coordinates": coordinates, "bodies": bodies, "joints": joints,
                 "muscles": muscles, "gravity": _vec(model.getGravity(), 3), "pose_sets": {}}
        for set_name, (n, seed) in (pose_sets or {}).items():
            poses = []
            for q in random_poses(coordinates, n, seed):
                held = _set_pose(model, state, coordinates, q)
                paths = []
                for m in muscles:
                    cp = ms.get(m["name"]).getGeometryPath().getCurrentPath(state)
                    paths.append([_vec(cp.get(i).getLocationInGround(state), 3) for i in range(cp.getSize())])
                poses.append({"q": q, "q_opensim": held,
                              "transforms": [_transform(bs.get(b["name"]).getTransformInGround(state))
                                             for b in bodies],
                              "lengths": [ms.get(m["name"]).getLength(state) for m in muscles],
                              "paths": paths})
            facts["pose_sets"][set_name] = poses
    return facts


def moment_arms(model_path: PathLike, coordinates: Sequence[str],
                poses: Sequence[tuple[str, Sequence[float]]], pairs: Sequence[tuple[str, str]]) -> dict:
    """At each pose ``(name, q)`` (q: values of ``coordinates``): ``body_origins`` (each body's
    origin in ground), ``lengths`` (each muscle) and ``moment_arms`` (computeMomentArm of each
    (muscle, coordinate) of ``pairs``); bodies and muscles in OpenSim's order, listed first."""
    path = Path(model_path).resolve()
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        model = osim.Model(str(path))
        state = model.initSystem()
        coords, muscles, bs = model.getCoordinateSet(), model.getMuscles(), model.getBodySet()
        bodies = [bs.get(i).getName() for i in range(bs.getSize())]
        names = [muscles.get(k).getName() for k in range(muscles.getSize())]
        out = {"coordinates": list(coordinates), "bodies": bodies, "muscles": names,
               "pairs": [list(p) for p in pairs], "poses": []}
        for name, q in poses:
            for c, v in zip(coordinates, q, strict=True):
                coords.get(c).setValue(state, float(v), False)
            model.realizePosition(state)
            out["poses"].append({
                "name": name, "q": [float(v) for v in q],
                "body_origins": [_vec(bs.get(b).getTransformInGround(state).p(), 3) for b in bodies],
                "lengths": [muscles.get(m).getLength(state) for m in names],
                "moment_arms": [muscles.get(m).computeMomentArm(state, coords.get(c)) for m, c in pairs],
            })
    return out


def _without_forces(osim, path: Path):
    model = osim.Model(str(path))
    forces = model.updForceSet()
    for i in range(forces.getSize()):  # no muscles or other forces: gravity only, as OpenSim's ID tool
        forces.get(i).set_appliesForce(False)
    return model, model.initSystem()


def _set_state(model, state, q: Mapping[str, float], qd: Mapping[str, float]) -> None:
    cs = model.getCoordinateSet()
    for n, v in q.items():
        cs.get(n).setValue(state, float(v), False)
        cs.get(n).setSpeedValue(state, float(qd[n]))


def inverse_dynamics_at(model_path: PathLike,
                        states: Sequence[Mapping[str, Mapping[str, float]]]) -> list[dict]:
    """OpenSim's InverseDynamicsSolver (every force of the model disabled) at states ``{"q", "qd",
    "qdd": {coordinate: value}}``: ``{"tau": {coordinate: generalised force}}`` for each state (the
    solver's u order is the multibody tree's: by body index, then mobilizer q index)."""
    path = Path(model_path).resolve()
    out = []
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        model, state = _without_forces(osim, path)
        cs = model.getCoordinateSet()
        names = [cs.get(i).getName() for i in range(cs.getSize())]
        order = sorted(names, key=lambda n: (cs.get(n).getBodyIndex(), cs.get(n).getMobilizerQIndex()))
        for s in states:
            _set_state(model, state, s["q"], s["qd"])
            model.realizeVelocity(state)
            udot = osim.Vector(len(order), 0.0)
            for k, n in enumerate(order):
                udot.set(k, float(s["qdd"][n]))
            tau = osim.InverseDynamicsSolver(model).solve(state, udot)
            out.append({"tau": {n: tau.get(k) for k, n in enumerate(order)}})
    return out


def joint_reactions_at(model_path: PathLike, states: Sequence[Mapping[str, Mapping[str, float]]],
                       joints: Sequence[str]) -> list[dict]:
    """Every force disabled, at states ``{"q", "qd": {coordinate: value}}``: the forward-dynamics
    accelerations ``qdd`` (coordinate: value; gravity only) and, for each of ``joints``,
    calcReactionOnChildExpressedInGround as ``{"moment": [...], "force": [...]}``."""
    path = Path(model_path).resolve()
    out = []
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        model, state = _without_forces(osim, path)
        cs = model.getCoordinateSet()
        for s in states:
            _set_state(model, state, s["q"], s["qd"])
            model.realizeAcceleration(state)
            qdd = {n: cs.get(n).getAccelerationValue(state) for n in s["q"]}
            reactions = {}
            for j in joints:
                sv = model.getJointSet().get(j).calcReactionOnChildExpressedInGround(state)
                reactions[j] = {"moment": _vec(sv.get(0), 3), "force": _vec(sv.get(1), 3)}
            out.append({"qdd": qdd, "reactions": reactions})
    return out


def external_forces_at(model_path: PathLike, loads_xml: PathLike, times: Sequence[float]) -> list[dict]:
    """The ExternalLoads of ``loads_xml`` added to the model: for each ExternalForce, ``name`` and
    ``force``, ``point``, ``torque`` (len(times) x 3) from getForceAtTime etc."""
    path, xml = Path(model_path).resolve(), Path(loads_xml).resolve()
    out = []
    with _opensim_in_tempdir("warn", [path, xml]) as (osim, _):
        with pristine_opensim_defaults(xml):
            model = osim.Model(str(path))
            el = osim.ExternalLoads(str(xml), True)
        model.addModelComponent(el)
        model.initSystem()
        for k in range(el.getSize()):
            ef = osim.ExternalForce.safeDownCast(el.get(k))
            entry = {"name": ef.getName()}
            for key, get in (("force", ef.getForceAtTime), ("point", ef.getPointAtTime),
                             ("torque", ef.getTorqueAtTime)):
                entry[key] = [_vec(get(float(t)), 3) for t in times]
            out.append(entry)
    return out


def _filtered(osim, motion: Path, lowpass: float):
    st = osim.Storage(str(motion))
    st.pad(st.getSize() // 2)
    st.lowpassIIR(float(lowpass))
    return st


def _storage_table(osim, st) -> Table:
    labels = st.getColumnLabels()
    columns = [labels.get(i) for i in range(1, labels.getSize())]
    times = _array_double(osim, st.getTimeColumn)
    data = np.column_stack([_array_double(osim, lambda a, n=n: st.getDataColumn(st.getStateIndex(n), a))
                            for n in columns])  # by index: by name starts at t = 0
    return Table(np.array(times), columns, data)


def filtered_storage(motion_path: PathLike, lowpass: float) -> Table:
    """``opensim.Storage(motion)``, padded by half its rows (``pad(getSize() // 2)``) and low-pass
    filtered (``lowpassIIR(lowpass)``): times and every column, in the file's units."""
    path = Path(motion_path).resolve()
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        return _storage_table(osim, _filtered(osim, path, lowpass))


def gcv_splines(model_path: PathLike, motion_path: PathLike, lowpass: float,
                times: Mapping[str, Sequence[float]]) -> dict:
    """OpenSim's coordinate processing with its own classes: the motion's storage padded, filtered
    (:func:`filtered_storage`), converted to radians by the model, q_spl = GCVSplineSet(5, storage),
    u_spl = GCVSplineSet(5, q_spl.constructStorage(1)). For each ``times`` entry (``tool: times``):
    ``"inverse_dynamics"``: q, q', q'' of q_spl; ``"analyze"``: q of q_spl, u and u' of u_spl, as
    ``{"times", "q", "u", "a": {coordinate: values}}``."""
    path, motion = Path(model_path).resolve(), Path(motion_path).resolve()
    out = {}
    with _opensim_in_tempdir("warn", [path, motion]) as (osim, _):
        om = osim.Model(str(path))
        om.initSystem()
        cs = om.getCoordinateSet()
        names = [cs.get(i).getName() for i in range(cs.getSize())]
        st = _filtered(osim, motion, lowpass)
        om.getSimbodyEngine().convertDegreesToRadians(st)
        q_spl = osim.GCVSplineSet(5, st)
        u_spl = osim.GCVSplineSet(5, q_spl.constructStorage(1))
        first, second = osim.StdVectorInt([0]), osim.StdVectorInt([0, 0])
        for tool, ts in times.items():
            if tool not in ("inverse_dynamics", "analyze"):
                raise ValueError(f"tool must be inverse_dynamics or analyze, not {tool!r}")
            res = {"times": [float(t) for t in ts], "q": {n: [] for n in names}, "u": {n: [] for n in names},
                   "a": {n: [] for n in names}}
            for t in ts:
                x = osim.Vector(1, float(t))
                for n in names:
                    res["q"][n].append(q_spl.get(n).calcValue(x))
                    if tool == "inverse_dynamics":
                        res["u"][n].append(q_spl.get(n).calcDerivative(first, x))
                        res["a"][n].append(q_spl.get(n).calcDerivative(second, x))
                    else:
                        res["u"][n].append(u_spl.get(n).calcValue(x))
                        res["a"][n].append(u_spl.get(n).calcDerivative(first, x))
            out[tool] = res
    return out


def coordinates_in_radians(model_path: PathLike, motion_path: PathLike) -> Table:
    """``model.getSimbodyEngine().convertDegreesToRadians(opensim.Storage(motion))``: the times and
    the column of each of the model's coordinates."""
    path, motion = Path(model_path).resolve(), Path(motion_path).resolve()
    with _opensim_in_tempdir("warn", [path, motion]) as (osim, _):
        model = osim.Model(str(path))
        model.initSystem()
        storage = osim.Storage(str(motion))
        model.getSimbodyEngine().convertDegreesToRadians(storage)
        cs = model.getCoordinateSet()
        names = [cs.get(i).getName() for i in range(cs.getSize())]
        times = _array_double(osim, storage.getTimeColumn)
        data = np.column_stack([_array_double(osim, lambda a, n=n: storage.getDataColumn(n, a))
                                for n in names])
    return Table(np.array(times), names, data)


def coupled_paths(model_path: PathLike, poses: Sequence[Mapping[str, float]],
                  pairs: Sequence[tuple[str, str]]) -> dict:
    """At each pose (values of the independent coordinates by name; the others at their defaults):
    the dependent coordinates of the model's CoordinateCouplerConstraints set from their coupler
    functions (OpenSim's own functions and scale factors), then ``q`` (every coordinate, in
    OpenSim's order), ``lengths`` (every muscle) and ``moment_arms`` (computeMomentArm of each
    (muscle, coordinate) of ``pairs``). ``constraint_error``: the largest coupler residual held."""
    path = Path(model_path).resolve()
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        model = osim.Model(str(path))
        state = model.initSystem()
        coords, muscles = model.getCoordinateSet(), model.getMuscles()
        names = [coords.get(i).getName() for i in range(coords.getSize())]
        mnames = [muscles.get(k).getName() for k in range(muscles.getSize())]
        couplers = []
        cset = model.getConstraintSet()
        for i in range(cset.getSize()):
            c = osim.CoordinateCouplerConstraint.safeDownCast(cset.get(i))
            if c is None or not c.get_isEnforced():
                continue
            ind = c.getIndependentCoordinateNames()
            couplers.append(([ind.get(k) for k in range(ind.getSize())], c.getDependentCoordinateName(),
                             c.getFunction(), float(c.getPropertyByName("scale_factor").toString())))
        out = {"coordinates": names, "muscles": mnames, "pairs": [list(p) for p in pairs], "poses": []}
        for pose in poses:
            for n in names:
                c = coords.get(n)
                if not c.getDefaultLocked():
                    c.setValue(state, float(pose.get(n, c.getDefaultValue())), False)
            worst = 0.0
            for ind, dep, f, scale in couplers:
                x = osim.Vector(len(ind), 0.0)
                for k, n in enumerate(ind):
                    x.set(k, coords.get(n).getValue(state))
                coords.get(dep).setValue(state, scale * f.calcValue(x), False)
            model.realizePosition(state)
            for ind, dep, f, scale in couplers:
                x = osim.Vector(len(ind), 0.0)
                for k, n in enumerate(ind):
                    x.set(k, coords.get(n).getValue(state))
                worst = max(worst, abs(coords.get(dep).getValue(state) - scale * f.calcValue(x)))
            out["poses"].append({
                "q": [float(coords.get(n).getValue(state)) for n in names],
                "lengths": [muscles.get(m).getLength(state) for m in mnames],
                "moment_arms": [muscles.get(m).computeMomentArm(state, coords.get(c)) for m, c in pairs],
                "constraint_error": worst,
            })
    return out


def muscle_capacities_at(model_path: PathLike, states: Sequence[Mapping[str, Mapping[str, float]]],
                         activation: float = 1.0) -> list[dict]:
    """At states ``{"q", "qd": {coordinate: value}}`` (every coordinate, the couplers' dependent
    ones included, set without enforcing constraints), realized to Velocity: for every muscle
    (the model's order) its ``lengths``, ``speeds`` (getLengtheningSpeed) and ``forces``
    (calcInextensibleTendonActiveFiberForce(state, activation): OpenSim's strength of the muscle
    in static optimisation with muscle physiology at activation 1)."""
    path = Path(model_path).resolve()
    out = []
    with _opensim_in_tempdir("warn", [path]) as (osim, _):
        model = osim.Model(str(path))
        state = model.initSystem()
        muscles = model.getMuscles()
        ms = [muscles.get(k) for k in range(muscles.getSize())]
        for s in states:
            _set_state(model, state, s["q"], s["qd"])
            model.realizeVelocity(state)
            out.append({
                "names": [m.getName() for m in ms],
                "lengths": [m.getLength(state) for m in ms],
                "speeds": [m.getLengtheningSpeed(state) for m in ms],
                "forces": [m.calcInextensibleTendonActiveFiberForce(state, float(activation)) for m in ms],
            })
    return out
