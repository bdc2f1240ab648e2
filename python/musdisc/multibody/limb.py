"""Landmark-built lower-limb models (the thesis's ball-and-socket hip, hinge knee and ankle).

:func:`tlem2_model` builds the TLEM 2.0 right leg from its published tables: segments pelvis,
femur, tibia, patella, talus and foot with the frames of the tables (parallel in the neutral
pose, x anterior, y up, z to the right, as the TLEM segment frames); joints

* hip: ball and socket at the Table A6 hip centre, rotations in the ISB sequence flexion (+z),
  adduction (+x, floating), internal rotation (+y), body-fixed;
* knee: hinge about the Table A6 knee axis (through the epicondyles), flexion negative;
* ankle (talocrural): hinge about the Table A6 axis (through the malleoli), dorsiflexion positive;
* inertia: Table A1 (masses, centres of mass, principal axes and moments);
* wrapping cylinders: Table A5 (``model["wrap_objects"]``, named ``Gluteus_Maximus``,
  ``Iliopsoas``, ``Quadriceps_Femoris``, ``Gastrocnemius``; axis along the cylinder frame's z);
* patella welded to the tibia (the patellar ligament taken as inextensible and the patella's own
  rotation neglected) and the subtalar joint fixed: the 5 DOF of one leg of the thesis's
  7-segment, 10-DOF model (a left leg would mirror it; not built).

Coordinate ranges are the chapter's Table 2. The hip centre is checked against a sphere fitted to
the femoral head surface (:func:`fit_sphere`), with the residual reported in ``notes``.
"""

from __future__ import annotations

import numpy as np

from musdisc.model import Dataset
from musdisc.multibody.kinematics import KinematicModel

__all__ = ["fit_sphere", "hip_centre_from_mesh", "tlem2_model"]


def fit_sphere(points) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through ``points : (n, 3) float64, metres``: (centre, radius, RMS of
    the radial residuals), algebraic fit |p|^2 = 2 c.p + (r^2 - |c|^2)."""
    p = np.asarray(points, dtype=float)
    a = np.hstack([2 * p, np.ones((len(p), 1))])
    b = (p**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:3]
    r = float(np.sqrt(sol[3] + c @ c))
    rms = float(np.sqrt(np.mean((np.linalg.norm(p - c, axis=1) - r) ** 2)))
    return c, r, rms


def hip_centre_from_mesh(vertices, guess, within: float = 0.025) -> tuple[np.ndarray, float, float]:
    """Sphere fit to the femoral-head vertices within ``within`` m of ``guess`` (refined once on
    the vertices within 1.15 radii of the first centre): (centre, radius, RMS)."""
    v = np.asarray(vertices, dtype=float)
    sel = v[np.linalg.norm(v - guess, axis=1) < within]
    c, r, _ = fit_sphere(sel)
    sel = v[np.abs(np.linalg.norm(v - c, axis=1) - r) < 0.15 * r]
    sel = sel[np.linalg.norm(sel - c, axis=1) < 1.15 * r]
    return fit_sphere(sel)


def _inertia(s) -> list[float]:
    """[Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (kg m^2, about the centre of mass, segment frame) from the
    A1 principal axes and moments; a moment the table gives only as an upper bound ("< 10e-4",
    patella and talus) is taken as 0 (a point mass: negligible for those 25-46 g bones)."""
    if s is None:
        return [0.0] * 6
    i = sum(
        ((p or 0.0) * np.outer(a, a) / (a @ a)
         for a, p in zip(np.asarray(s.principal_axes, float), s.principal_moments, strict=True)),
        np.zeros((3, 3)),
    )
    return [float(i[0, 0]), float(i[1, 1]), float(i[2, 2]), float(i[0, 1]), float(i[0, 2]), float(i[1, 2])]


def _lin(coord: int) -> dict:
    return {"type": "Linear", "slope": 1.0, "intercept": 0.0}


def _towards_z(axis) -> list[float]:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return list(a if a[2] >= 0 else -a)


def _offset(t) -> dict:
    return {"translation": [float(x) for x in t], "orientation": [0.0, 0.0, 0.0]}


def tlem2_model(dataset: Dataset | None = None, folder=None) -> KinematicModel:
    """The landmark-built TLEM 2.0 right-leg model (see the module docstring)."""
    from musdisc.io import shared_data_dir
    from musdisc.io.tlem import read_tlem, reference_pose

    if folder is None:
        folder = (
            dataset.kinematics.get("tlem") if dataset is not None else None
        ) or shared_data_dir() / "tlem2"
    t = read_tlem(folder)
    origins = reference_pose(t)
    names = ["ground", "pelvis", "femur", "tibia", "patella", "talus", "foot"]
    inertia = {s.segment: s for s in t.inertia}
    bodies = []
    for n in names:
        s = inertia.get(n)
        com = s.centre_of_mass.tolist() if s is not None else [0.0, 0.0, 0.0]
        bodies.append(
            {
                "name": n,
                "mass": float(s.mass_kg) if s is not None else 0.0,
                "com": com,
                "inertia": _inertia(s),
            }
        )
    b = {n: i for i, n in enumerate(names)}
    deg = np.radians
    coords = [
        ("hip_flexion_r", 1, -12, 121),
        ("hip_adduction_r", 1, -40, 26),
        ("hip_rotation_r", 1, -44, 44),
        ("knee_angle_r", 2, -141, 0),
        ("ankle_angle_r", 4, -54, 12),
    ]
    coordinates = [
        {
            "name": n,
            "joint": j,
            "default": 0.0,
            "range": [float(deg(lo)), float(deg(hi))],
            "locked": False,
            "clamped": True,
            "motion_type": "rotational",
        }
        for n, j, lo, hi in coords
    ]
    hip, knee, pat, ank, sub = (t.joint(n) for n in ("hip", "knee", "patella", "talocrural", "subtalar"))

    def rot(axis, c):
        return {"kind": "rotation", "axis": [float(x) for x in axis], "coordinates": [c], "function": _lin(c)}

    joints = [
        {
            "name": "ground_pelvis",
            "type": "WeldJoint",
            "parent": 0,
            "child": b["pelvis"],
            "parent_offset": _offset([0, 0, 0]),
            "child_offset": _offset([0, 0, 0]),
            "axes": [],
        },
        {
            "name": "hip_r",
            "type": "BallJoint (ISB sequence)",
            "parent": b["pelvis"],
            "child": b["femur"],
            "parent_offset": _offset(hip.centre_in_parent),
            "child_offset": _offset(hip.centre_in_child),
            "axes": [rot([0, 0, 1], 0), rot([1, 0, 0], 1), rot([0, 1, 0], 2)],
        },
        {
            "name": "knee_r",
            "type": "PinJoint (epicondylar axis)",
            "parent": b["femur"],
            "child": b["tibia"],
            "parent_offset": _offset(knee.centre_in_parent),
            "child_offset": _offset(knee.centre_in_child),
            "axes": [rot(_towards_z(knee.axis), 3)],
        },
        {
            "name": "patella_r",
            "type": "WeldJoint (patella on tibia)",
            "parent": b["tibia"],
            "child": b["patella"],
            "parent_offset": _offset(origins["patella"] - origins["tibia"]),
            "child_offset": _offset([0, 0, 0]),
            "axes": [],
        },
        {
            "name": "ankle_r",
            "type": "PinJoint (malleolar axis)",
            "parent": b["tibia"],
            "child": b["talus"],
            "parent_offset": _offset(ank.centre_in_parent),
            "child_offset": _offset(ank.centre_in_child),
            "axes": [rot(_towards_z(ank.axis), 4)],
        },
        {
            "name": "subtalar_r",
            "type": "WeldJoint (subtalar fixed)",
            "parent": b["talus"],
            "child": b["foot"],
            "parent_offset": _offset(sub.centre_in_parent),
            "child_offset": _offset(sub.centre_in_child),
            "axes": [],
        },
    ]
    notes = []
    if dataset is not None:
        femur = [m for m in dataset.meshes if m.body == "femur" or "femur" in m.name.lower()]
        if femur:
            c, r, rms = hip_centre_from_mesh(femur[0].vertices, origins["pelvis"] + hip.centre_in_parent)
            d = np.linalg.norm(c - (origins["pelvis"] + hip.centre_in_parent))
            notes.append(
                f"hip centre: sphere fitted to the femoral head ({femur[0].name}): radius {1e3 * r:.1f} mm, "
                f"RMS residual {1e3 * rms:.2f} mm, {1e3 * d:.1f} mm from the Table A6 hip centre (used)"
            )
    wraps = []
    for cyl in t.cylinders:
        ax = np.asarray(cyl.axis, float) / np.linalg.norm(cyl.axis)
        # body-fixed X-Y-Z angles (a, b, 0) whose rotation takes z onto the axis:
        # Rx(a) Ry(b) e_z = (sin b, -sin a cos b, cos a cos b)
        b_ = float(np.arcsin(np.clip(ax[0], -1.0, 1.0)))
        a_ = float(np.arctan2(-ax[1], ax[2]))
        wraps.append(
            {
                "name": cyl.name.replace(" ", "_"),
                "body": b[cyl.segment],
                "offset": {"translation": [float(x) for x in cyl.centre], "orientation": [a_, b_, 0.0]},
                "radius": float(cyl.radius_m),
                # TLEM gives no length: long enough to act as the infinite cylinder musdisc wraps over
                "length": 0.5,
            }
        )
    model = {
        "name": "TLEM 2.0 right leg (landmark-built)",
        "source": str(folder),
        "gravity": [0, -9.80665, 0],
        "bodies": bodies,
        "coordinates": coordinates,
        "joints": joints,
        "muscles": [],
        "wrap_objects": wraps,
        # the thesis's TLEM cylinders are infinite: musdisc's exact shortest path over them, as
        # validated for this model (OpenSim's WrapCylinder on the written file is <= 0.4% longer)
        "wrapping": "geodesic",
        "notes": notes,
    }
    return KinematicModel(model, source=f"TLEM 2.0 landmark-built model ({folder})")
