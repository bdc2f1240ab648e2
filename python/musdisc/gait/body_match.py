"""Body-matched gait: a cadaver model driven by a volunteer's walking trial (the thesis's approach
for its LHDL cadaver; here TLEM 2.0 driven by OpenSim's gait2392 subject01).

The cadaver has bones and muscles but no gait data; the volunteer has gait data and a scaled
model. :func:`match_gait` maps the volunteer's trial onto the cadaver model:

* **Joint angles**: each cadaver coordinate takes the volunteer coordinate of the same name
  (``hip_flexion_r``, ``hip_adduction_r``, ``hip_rotation_r``, ``knee_angle_r``,
  ``ankle_angle_r``), processed as OpenSim's AnalyzeTool does (:mod:`musdisc.gait.inputs`). Both
  models define them alike: the hip rotations body-fixed about z (flexion), x (adduction), y
  (internal rotation) of frames that are parallel in the neutral pose, knee flexion negative,
  ankle dorsiflexion positive. The cadaver's knee and ankle axes are its own (Table A6 epicondylar
  and malleolar axes; gait2392: z of the knee frame with coupled translations, the inclined ankle
  axis), so an angle means a rotation about the cadaver's own axis.
* **Net joint moments** (the volunteer's inverse dynamics, gait2392's residual-free generalised
  forces of those coordinates) are scaled by ``mass ratio x length ratio``; **intersegmental
  forces** (the joint reaction of the volunteer with no muscle force: what the joint transmits
  for the external loads and the segments' inertia) by the mass ratio, expressed in the child
  segment's frame (femur, tibia, talus: x anterior, y along the segment, z to the right in both
  models) and carried over in that frame.
* **Mass ratio**: the cadaver leg's mass (Table A1: femur, patella, tibia, talus, foot) over the
  volunteer's right-leg mass (femur_r, tibia_r, talus_r, calcn_r, toes_r); the cadaver's body
  mass is the volunteer's times this ratio (TLEM 2.0 does not give the donor's body mass).
  **Length ratio**: the cadaver's leg length (hip to knee to ankle centre) over the volunteer's,
  one isotropic scale for all three joints (the thigh and shank ratios are reported beside it).

:func:`run_matched` then solves static optimisation on the cadaver's muscles (the model's own
muscle lines, e.g. a discretised model written by :mod:`musdisc.io.osim.writer`) against the scaled
moments, with optional reserve actuators (CoordinateActuators of unbounded control) on every unlocked
coordinate, and gives each joint's contact
force = scaled intersegmental force + the muscles' contribution (the joint reaction of the
cadaver model with its masses set to zero and only the muscle and actuator forces applied), both
in the child segment's frame, normalised by the cadaver's body weight.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from musdisc.errors import InputError
from musdisc.multibody.dynamics import SolverStatus, inverse_dynamics, joint_reactions, static_optimization
from musdisc.multibody.kinematics import KinematicModel, subtree_bodies

__all__ = ["BodyMatch", "MatchedGait", "match_gait", "rescaled", "run_matched"]


@dataclass
class BodyMatch:
    """The volunteer's trial mapped onto the cadaver model (see the module docstring).

    times (p,) s; q, qd, qdd (p, nc) rad, rad/s, rad/s^2 in the cadaver's coordinate order;
    tau (p, nc) N m (scaled); interseg (p, J, 3) N, scaled, on the child body of each of
    ``joints`` in the child's frame; volunteer_tau (p, nc) N m and volunteer_interseg (p, J, 3)
    N unscaled."""

    times: np.ndarray
    coordinates: list[str]
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    interseg: np.ndarray
    joints: list[str]
    volunteer_tau: np.ndarray
    volunteer_interseg: np.ndarray
    volunteer_mass_kg: float
    body_mass_kg: float
    body_weight_N: float
    scale: dict
    notes: list[str] = field(default_factory=list)


@dataclass
class MatchedGait:
    """Static optimisation and contact forces of the cadaver model over the matched trial.

    forces (p, m + k) N (muscles, then the reserves, N m); status (p,) str; residual (p,) N m;
    contact (p, J, 3) N in the child frames; contact_BW (p, J) resultant / body weight."""

    times: np.ndarray
    muscle_names: list[str]
    actuator_names: list[str]
    forces: np.ndarray
    status: list[SolverStatus]
    residual: np.ndarray
    contact: np.ndarray
    contact_BW: np.ndarray
    timing_s: dict = field(default_factory=dict)


def _subtree_mass(model: dict, root_body: int) -> float:
    return sum(float(model["bodies"][b]["mass"]) for b in subtree_bodies(model, root_body))


def _joint(model: dict, name: str, where: str) -> dict:
    for j in model["joints"]:
        if j["name"] == name:
            return j
    raise InputError(f"{where}: no joint {name!r}; it has {', '.join(j['name'] for j in model['joints'])}")


def _centres(km: KinematicModel, names: list[str], where: str) -> np.ndarray:
    """(J, 3) joint centres (origin of the joint frame in the child) in ground, default pose."""
    joints = km.model["joints"]
    return km.joint_origins(km.default_pose, [joints.index(_joint(km.model, n, where)) for n in names])[0]


def match_gait(
    volunteer_model: str | Path,
    ik: str | Path,
    loads_xml: str | Path,
    target: KinematicModel,
    *,
    t0: float,
    t1: float,
    lowpass: float | None,
    joints: tuple[str, ...] = ("hip_r", "knee_r", "ankle_r"),
    leg: tuple[str, str, str] = ("hip_r", "knee_r", "ankle_r"),
) -> BodyMatch:
    """Maps the volunteer's trial onto ``target`` (see the module docstring). ``leg`` names the
    hip, knee and ankle joints (in both models) whose centres give the leg length."""
    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.io.loads import read_external_loads
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim

    vm = read_osim(volunteer_model)
    vkm = KinematicModel(vm, source=str(volunteer_model))
    missing = [c for c in target.coordinate_names if c not in vkm.coordinate_names]
    if missing:
        raise InputError(
            f"{volunteer_model}: the volunteer model has no coordinate {', '.join(missing)} of the cadaver "
            f"model {target.source}; the body-matched study maps coordinates by name"
        )
    times, q, qd, qdd = prepare_coordinates(read_motion(ik), vm, t0, t1, lowpass, tool="analyze")
    loads = read_external_loads(loads_xml, vm)
    lg, lb = loads_in_ground(vkm, loads, times, q)
    tau_v = inverse_dynamics(vkm, q, qd, qdd, lg, lb)
    jidx = [
        [j["name"] for j in vm["joints"]].index(_joint(vm, n, str(volunteer_model))["name"]) for n in joints
    ]
    nm = len(vkm.muscle_names)
    p = len(times)
    reac = joint_reactions(vkm, q, qd, qdd, jidx, np.zeros((p, nm)), "[]", np.zeros((p, 0)), lg, lb)
    xv = vkm.body_transforms(q)
    inter_v = np.stack(
        [
            np.einsum("pji,pj->pi", xv[:, vm["joints"][j]["child"], :3, :3], reac[:, k, :3])
            for k, j in enumerate(jidx)
        ],
        axis=1,
    )
    cols = [vkm.coordinate_names.index(c) for c in target.coordinate_names]
    # scales
    tm = target.model
    hip_v, hip_t = _joint(vm, leg[0], str(volunteer_model)), _joint(tm, leg[0], target.source)
    m_v, m_t = _subtree_mass(vm, hip_v["child"]), _subtree_mass(tm, hip_t["child"])
    cv, ct = _centres(vkm, list(leg), str(volunteer_model)), _centres(target, list(leg), target.source)
    thigh_v, shank_v = np.linalg.norm(cv[1] - cv[0]), np.linalg.norm(cv[2] - cv[1])
    thigh_t, shank_t = np.linalg.norm(ct[1] - ct[0]), np.linalg.norm(ct[2] - ct[1])
    mass_ratio = m_t / m_v
    length_ratio = (thigh_t + shank_t) / (thigh_v + shank_v)
    vmass = sum(float(b["mass"]) for b in vm["bodies"])
    g = float(np.linalg.norm(vm.get("gravity") or [0, -9.80665, 0]))
    body_mass = vmass * mass_ratio
    scale = {
        "mass_ratio": float(mass_ratio),
        "length_ratio": float(length_ratio),
        "moment_scale": float(mass_ratio * length_ratio),
        "force_scale": float(mass_ratio),
        "volunteer_leg_mass_kg": float(m_v),
        "cadaver_leg_mass_kg": float(m_t),
        "volunteer_thigh_m": float(thigh_v),
        "volunteer_shank_m": float(shank_v),
        "cadaver_thigh_m": float(thigh_t),
        "cadaver_shank_m": float(shank_t),
        "thigh_ratio": float(thigh_t / thigh_v),
        "shank_ratio": float(shank_t / shank_v),
    }
    notes = [
        f"joint angles: {', '.join(target.coordinate_names)} taken from {Path(ik).name} by name",
        f"mass ratio {mass_ratio:.3f} (cadaver leg {m_t:.2f} kg / volunteer right leg {m_v:.2f} kg): "
        "cadaver body "
        f"mass {body_mass:.1f} kg from the volunteer's {vmass:.1f} kg",
        f"length ratio {length_ratio:.3f} (leg hip-knee-ankle {thigh_t + shank_t:.3f} m / "
        f"{thigh_v + shank_v:.3f} m; "
        f"thigh {thigh_t / thigh_v:.3f}, shank {shank_t / shank_v:.3f})",
        f"net joint moments x {mass_ratio * length_ratio:.3f}, intersegmental forces x {mass_ratio:.3f} "
        "(in the child segment's frame)",
    ]
    return BodyMatch(
        times=times,
        coordinates=list(target.coordinate_names),
        q=q[:, cols],
        qd=qd[:, cols],
        qdd=qdd[:, cols],
        tau=tau_v[:, cols] * mass_ratio * length_ratio,
        interseg=inter_v * mass_ratio,
        joints=list(joints),
        volunteer_tau=tau_v[:, cols],
        volunteer_interseg=inter_v,
        volunteer_mass_kg=float(vmass),
        body_mass_kg=float(body_mass),
        body_weight_N=float(body_mass * g),
        scale=scale,
        notes=notes,
    )


def rescaled(
    match: BodyMatch, target: KinematicModel, leg: tuple[str, str, str] = ("hip_r", "knee_r", "ankle_r")
) -> BodyMatch:
    """``match`` carried over to ``target``: the same cadaver model with its joint centres moved
    (a Monte Carlo sample of the landmarks that define them). The length ratio and the scaled
    moments are recomputed from ``target``'s leg length (hip to knee to ankle centre); the mass
    ratio and the intersegmental forces stay (an InputError if ``target``'s leg mass differs)."""
    tm = target.model
    m_t = _subtree_mass(tm, _joint(tm, leg[0], target.source)["child"])
    if abs(m_t - match.scale["cadaver_leg_mass_kg"]) > 1e-9 * max(1.0, m_t):
        raise InputError(
            f"{target.source}: leg mass {m_t:.4f} kg differs from the matched model's "
            f"{match.scale['cadaver_leg_mass_kg']:.4f} kg; match the trial again (match_gait)"
        )
    ct = _centres(target, list(leg), target.source)
    thigh_t, shank_t = float(np.linalg.norm(ct[1] - ct[0])), float(np.linalg.norm(ct[2] - ct[1]))
    s = match.scale
    length_ratio = (thigh_t + shank_t) / (s["volunteer_thigh_m"] + s["volunteer_shank_m"])
    scale = {
        **s,
        "length_ratio": length_ratio,
        "moment_scale": s["mass_ratio"] * length_ratio,
        "cadaver_thigh_m": thigh_t,
        "cadaver_shank_m": shank_t,
        "thigh_ratio": thigh_t / s["volunteer_thigh_m"],
        "shank_ratio": shank_t / s["volunteer_shank_m"],
    }
    return replace(
        match,
        tau=match.volunteer_tau * s["mass_ratio"] * length_ratio,
        scale=scale,
        notes=[*match.notes, f"length ratio {length_ratio:.4f} for {target.source}"],
    )


def run_matched(
    model: str | Path | dict,
    match: BodyMatch,
    *,
    reserves: float | None = None,
    lower_activation: float | None = None,
    wrapping: str | None = None,
) -> MatchedGait:
    """Static optimisation and contact forces of the cadaver ``model`` (a .osim path or a read
    model dict with the same coordinates as ``match``) over the matched trial. Muscle activations
    are bounded as OpenSim bounds them (:func:`musdisc.gait.pipeline.muscle_control_bounds`: 0.01 for a
    Thelen or Millard muscle), or from ``lower_activation`` (e.g. 0: ideal force generators) to 1.
    ``wrapping`` ("opensim" or "geodesic") overrides the model's wrapping algorithm."""
    import time

    from musdisc.gait.pipeline import muscle_control_bounds
    from musdisc.io.osim.reader import read_osim

    md = read_osim(model) if not isinstance(model, dict) else model
    if wrapping is not None:
        md = {**md, "wrapping": wrapping}
    km = KinematicModel(md, source=str(model) if not isinstance(model, dict) else md.get("source", ""))
    if km.coordinate_names != match.coordinates:
        raise InputError(
            f"{km.source}: coordinates {km.coordinate_names} differ from the matched trial's "
            f"{match.coordinates}"
        )
    acts = []
    if reserves is not None:
        acts = [
            {
                "type": "CoordinateActuator",
                "name": f"reserve_{c['name']}",
                "optimal_force": float(reserves),
                "min_control": -1e12,
                "max_control": 1e12,
                "coordinate": k,
            }
            for k, c in enumerate(md["coordinates"])
            if not c.get("locked", False)
        ]
    acts_json = json.dumps(acts)
    lower, upper = muscle_control_bounds(md)
    if lower_activation is not None:
        lower, upper = [float(lower_activation)] * len(lower), [1.0] * len(upper)
    rows = [i for i, c in enumerate(md["coordinates"]) if not c.get("locked", False)]
    t = time.perf_counter()
    so = static_optimization(
        km, match.q, match.qd, match.qdd, acts_json, rows, None, None, lower, upper, match.tau
    )
    t_so = time.perf_counter() - t
    forces = so.forces
    nm = len(km.muscle_names)
    massless = copy.deepcopy(md)
    for b in massless["bodies"]:
        b["mass"] = 0.0
        b["inertia"] = [0.0] * 6
    km0 = KinematicModel(massless, source=km.source)
    jnames = [j["name"] for j in md["joints"]]
    missing = [j for j in match.joints if j not in jnames]
    if missing:
        raise InputError(f"{km.source}: no joint {', '.join(missing)}; it has {', '.join(jnames)}")
    sel = [jnames.index(j) for j in match.joints]
    t = time.perf_counter()
    reac = joint_reactions(km0, match.q, match.qd, match.qdd, sel, forces[:, :nm], acts_json, forces[:, nm:])
    t_jr = time.perf_counter() - t
    x = km.body_transforms(match.q)
    muscle = np.stack(
        [
            np.einsum("pji,pj->pi", x[:, md["joints"][j]["child"], :3, :3], reac[:, k, :3])
            for k, j in enumerate(sel)
        ],
        axis=1,
    )
    contact = match.interseg + muscle
    return MatchedGait(
        times=match.times,
        muscle_names=list(km.muscle_names),
        actuator_names=[a["name"] for a in acts],
        forces=forces,
        status=list(so.status),
        residual=so.residual,
        contact=contact,
        contact_BW=np.linalg.norm(contact, axis=2) / match.body_weight_N,
        timing_s={"static_optimization_s": t_so, "joint_reaction_s": t_jr},
    )
