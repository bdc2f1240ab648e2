"""Today's OpenSim models exactly: Rajagopal 2016, Rajagopal-Lai-Uhlrich 2023, arm26 and the Grand
Challenge patient (GC5), with their WrapCylinders (every quadrant), WrapEllipsoids, PathWraps over
part of a path and CoordinateCouplerConstraints. Path lengths and moment arms of every muscle x
spanned coordinate equal OpenSim 4.6's (getLength, computeMomentArm) at the default pose and 30
random poses (committed references, tests/reference/*_paths.json): to 1e-6 m for paths over
cylinders and spheres, 1e-5 m over ellipsoids and tori (OpenSim iterates there).

OpenSim's computeMomentArm is the generalised force of a unit tension along the path; it equals
-dL/dq of the path length only where the wrapped path is a shortest path (envelope theorem): a
path over one cylinder or sphere. Over an ellipsoid (OpenSim's surface path is not a geodesic)
and over several wrap objects (OpenSim measures the length and the force directions from each
tangent point's first position in the pose's path computation: Point::getLocationInGround is
cached per realisation while the tangent points keep moving) the two differ, by up to 18 mm for
the gastrocnemii of the Rajagopal models at the knee and 4.5 mm for arm26's TRIlong, and over a
one-sided (quadrant) cylinder, which OpenSim wraps on its side even where the straight line would
pass, by up to 4 mm (gluteus maximus 1 about hip rotation; measured).
musdisc computes OpenSim's definition; the definition test below checks -dL/dq where it holds."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.io import shared_data_dir
from musdisc.multibody.kinematics import KinematicModel
from oracles import reference

MODELS = {
    "rajagopal2016": "opensim_models/Rajagopal2016.osim",
    "rlu2023": "opensim_models/RajagopalLaiUhlrich2023.osim",
    "arm26": "opensim_models/arm26.osim",
    "gc5": "gc5/GC5.osim",
}
#: tolerance by the wrap objects a muscle's path goes over (m)
EXACT, ITERATED = 1e-6, 1e-5


def _model(key: str) -> KinematicModel:
    p = shared_data_dir() / MODELS[key]
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    return KinematicModel.from_osim(p)


@pytest.fixture(scope="module", params=list(MODELS))
def case(request):
    key = request.param
    ref = reference.values(f"{key}_paths") if reference.check(f"{key}_paths") else None
    return key, _model(key), ref


def _tolerance(km: KinematicModel, muscle: str) -> float:
    m = km.model["muscles"][km.muscle_index(muscle)]
    iterated = any(w["type"] in ("WrapEllipsoid", "WrapTorus") for w in m.get("wraps", []))
    return ITERATED if iterated else EXACT


def differences(km: KinematicModel, ref: dict) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """|musdisc - OpenSim| of every length and every moment arm of the reference, and a
    description of those beyond their tolerance."""
    index = [km.coordinate_index(n) for n in ref["coordinates"]]
    dl, dr, bad = [], [], []
    pairs = [(km.muscle_index(m), km.coordinate_index(c), m, c) for m, c in ref["pairs"]]
    for p, pose in enumerate(ref["poses"]):
        q = np.zeros(len(km.coordinate_names))
        q[index] = pose["q"]
        lengths, ma = km.lengths_and_moment_arms(q)
        for name, length in zip(ref["muscles"], pose["lengths"], strict=True):
            d = abs(length - lengths[0, km.muscle_index(name)])
            dl.append(d)
            if d > _tolerance(km, name):
                bad.append(f"pose {p} {name} length: {d:.3g} m")
        for (m, c, mn, cn), r in zip(pairs, pose["moment_arms"], strict=True):
            d = abs(r - ma[0, m, c])
            dr.append(d)
            if d > _tolerance(km, mn):
                bad.append(f"pose {p} {mn} about {cn}: {d:.3g} m")
    return np.array(dl), np.array(dr), bad


def test_lengths_and_moment_arms_equal_opensim(case):
    key, km, ref = case
    assert len(ref["poses"]) >= 31
    assert all(p["constraint_error"] < 1e-12 for p in ref["poses"])
    # every muscle x spanned coordinate is in the reference, and nothing else
    spanned = {(m, km.coordinate_names[c]) for i, m in enumerate(km.muscle_names) for c in km.spanned(i)}
    assert spanned == {tuple(p) for p in ref["pairs"]}
    dl, dr, bad = differences(km, ref)
    print(f"{key}: lengths max {dl.max():.2e} p99 {np.percentile(dl, 99):.2e} m; moment arms max "
          f"{dr.max():.2e} p99 {np.percentile(dr, 99):.2e} m over {len(dr)} values")
    assert not bad, f"{len(bad)} beyond tolerance, e.g. " + "; ".join(bad[:8])


def test_couplers_move_the_dependent_coordinates(case):
    key, km, ref = case
    couplers = km.model["couplers"]
    if key == "arm26":
        assert couplers == []
        return
    dependent = {km.coordinate_names[c["dependent"]] for c in couplers}
    assert dependent == {"knee_angle_r_beta", "knee_angle_l_beta"}
    q = km.default_pose.copy()
    knee = km.coordinate_index("knee_angle_r")
    beta = km.coordinate_index("knee_angle_r_beta")
    q[knee], q[beta] = np.radians(-60.0), 0.0  # the motion's own beta is overridden by the coupler
    x0 = km.body_transforms(q)
    q[beta] = 1.234
    x1 = km.body_transforms(q)
    assert np.allclose(x0, x1, atol=1e-15)  # beta follows knee_angle_r whatever is given
    # quadriceps: the knee moment arm includes the patella's share (-dL/dq_knee with beta moving)
    rf = km.muscle_index("recfem_r")
    h = 1e-6
    qp, qm = q.copy(), q.copy()
    qp[knee] += h
    qm[knee] -= h
    lp, _ = km.lengths_and_moment_arms(qp)
    lm, _ = km.lengths_and_moment_arms(qm)
    _, ma = km.lengths_and_moment_arms(q)
    assert ma[0, rf, knee] == pytest.approx(-(lp[0, rf] - lm[0, rf]) / (2 * h), abs=1e-8)
    assert knee in km.spanned(rf)


def test_moment_arm_is_minus_dl_dq(case):
    """The definition, on musdisc's own lengths (central differences, away from wrap on/off
    transitions), for every muscle whose path is straight or wraps over one cylinder: with
    wrapping = "geodesic" (the exact shortest path) to 2e-6 m, and with OpenSim's wrapping over an
    unconstrained cylinder within 2 mm (measured 1.7 mm; OpenSim's spiral is close to, not
    exactly, a shortest path: it does not adjust the tangent points of a single wrap)."""
    key, km, ref = case
    geodesic = KinematicModel({**km.model, "wrapping": "geodesic"}, source=km.source)
    index = [km.coordinate_index(n) for n in ref["coordinates"]]
    h = 1e-7
    for model, tol in ((geodesic, 2e-6), (km, 2e-3)):
        checked, worst = 0, 0.0
        for pose in ref["poses"][:6]:
            q = np.zeros(len(km.coordinate_names))
            q[index] = pose["q"]
            l0, ma = model.lengths_and_moment_arms(q)
            for c in range(len(km.coordinate_names)):
                if any(k["dependent"] == c for k in km.model["couplers"]):
                    continue  # a dependent coordinate does not move on its own
                qp, qm = q.copy(), q.copy()
                qp[c] += h
                qm[c] -= h
                lp, _ = model.lengths_and_moment_arms(qp)
                lm, _ = model.lengths_and_moment_arms(qm)
                for m, spec in enumerate(km.model["muscles"]):
                    wraps = [w for w in spec.get("wraps", []) if w["active"]]
                    if len(wraps) > 1 or any(w["type"] != "WrapCylinder" for w in wraps):
                        continue
                    if model is km and any(w["quadrant"] != "all" for w in wraps):
                        continue
                    if c not in km.spanned(m):
                        continue
                    # a wrap switching on or off inside the step: the one-sided slopes disagree
                    a, b = -(lp[0, m] - l0[0, m]) / h, -(l0[0, m] - lm[0, m]) / h
                    if abs(a - b) > 1e-5:
                        continue
                    worst = max(worst, abs(ma[0, m, c] + (lp[0, m] - lm[0, m]) / (2 * h)))
                    checked += 1
        assert checked > 10, (model.model["wrapping"], checked)
        assert worst < tol, (model.model["wrapping"], worst)
