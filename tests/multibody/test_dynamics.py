"""Inverse dynamics and joint reactions of the Rust core against OpenSim 4.6 on gait2392, at
random states: OpenSim's InverseDynamicsSolver and Simbody's mobilizer reaction forces."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.io import shared_data_dir
from musdisc.multibody.kinematics import KinematicModel

OPENSIM = pytest.mark.opensim


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    osim = pytest.importorskip("opensim")
    path = shared_data_dir() / "gait2392" / "subject01_simbody.osim"
    if not path.is_file():
        pytest.skip(f"{path} not found (set MUSDISC_SHARED_DATA)")
    import os

    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("osim"))  # opensim.log
    try:
        model = osim.Model(str(path))
        forces = model.updForceSet()
        for i in range(forces.getSize()):  # inverse dynamics without muscles, as OpenSim's tool
            forces.get(i).set_appliesForce(False)
        state = model.initSystem()
    finally:
        os.chdir(cwd)
    return osim, model, state, KinematicModel.from_osim(path)


def random_state(km, rng):
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    return lo + (hi - lo) * rng.uniform(0.2, 0.8, len(lo)), rng.normal(size=len(lo)), rng.normal(size=len(lo))


def set_state(model, state, km, q, qd):
    cs = model.getCoordinateSet()
    for i, n in enumerate(km.coordinate_names):
        cs.get(n).setValue(state, float(q[i]), False)
        cs.get(n).setSpeedValue(state, float(qd[i]))


@OPENSIM
def test_inverse_dynamics_equals_opensims_solver(setup):
    osim, model, state, km = setup
    cs = model.getCoordinateSet()
    order = sorted(
        km.coordinate_names, key=lambda n: (cs.get(n).getBodyIndex(), cs.get(n).getMobilizerQIndex())
    )
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(4):
        q, qd, qdd = random_state(km, rng)
        set_state(model, state, km, q, qd)
        model.realizeVelocity(state)
        udot = osim.Vector(len(order), 0.0)
        for k, n in enumerate(order):
            udot.set(k, float(qdd[km.coordinate_index(n)]))
        tau = osim.InverseDynamicsSolver(model).solve(state, udot)
        mine = km.core.inverse_dynamics(q[None], qd[None], qdd[None])[0]
        for k, n in enumerate(order):
            worst = max(worst, abs(tau.get(k) - mine[km.coordinate_index(n)]))
    assert worst < 1e-6, worst


@OPENSIM
def test_external_load_is_minus_j_transpose_f(setup):
    """A force on the calcaneus: tau(with) - tau(without) = -J_P^T F (finite differences of the
    point's position over each coordinate)."""
    _, _, _, km = setup
    rng = np.random.default_rng(4)
    q, qd, qdd = random_state(km, rng)
    b = km.body_names.index("calcn_r")
    x = km.body_transforms(q)[0, b]
    local = np.array([0.05, -0.02, 0.01, 1.0])
    point = (x @ local)[:3]
    f = np.array([30.0, 700.0, -20.0])
    loads = np.concatenate([f, point, np.zeros(3)])[None, None]
    d = (
        km.core.inverse_dynamics(q[None], qd[None], qdd[None], loads, [b])[0]
        - km.core.inverse_dynamics(q[None], qd[None], qdd[None])[0]
    )
    for j in range(len(q)):
        h = 1e-6
        qp, qm = q.copy(), q.copy()
        qp[j] += h
        qm[j] -= h
        dp = (km.body_transforms(qp)[0, b] @ local - km.body_transforms(qm)[0, b] @ local)[:3] / (2 * h)
        assert d[j] == pytest.approx(-(f @ dp), abs=1e-5)


@OPENSIM
def test_joint_reactions_equal_simbodys(setup):
    """No applied forces but gravity: the state's accelerations from forward dynamics and the
    reactions OpenSim computes from them, against musdisc's subtree Newton-Euler."""
    _, model, state, km = setup
    rng = np.random.default_rng(2)
    names = [j["name"] for j in km.model["joints"]]
    sel = [names.index(n) for n in ("hip_r", "knee_r", "ankle_r", "hip_l", "back")]
    cs = model.getCoordinateSet()
    for _ in range(3):
        q, qd, _ = random_state(km, rng)
        set_state(model, state, km, q, 0.5 * qd)
        model.realizeAcceleration(state)
        qdd = np.array([cs.get(n).getAccelerationValue(state) for n in km.coordinate_names])
        r = km.core.joint_reactions(
            q[None],
            0.5 * qd[None],
            qdd[None],
            sel,
            np.zeros((1, len(km.muscle_names))),
            "[]",
            np.zeros((1, 0)),
        )[0]
        for k, j in enumerate(sel):
            sv = model.getJointSet().get(names[j]).calcReactionOnChildExpressedInGround(state)
            m = np.array([sv.get(0).get(i) for i in range(3)])
            f = np.array([sv.get(1).get(i) for i in range(3)])
            np.testing.assert_allclose(r[k, :3], f, atol=1e-8)
            np.testing.assert_allclose(r[k, 3:], m, atol=1e-8)


def test_mismatched_frames_are_typed_errors():
    from musdisc import errors

    path = shared_data_dir() / "lhdl_hip" / "opensim" / "LHDL_hip_r_v4.osim"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    km = KinematicModel.from_osim(path)
    q = np.zeros((3, len(km.coordinate_names)))
    with pytest.raises(errors.ShapeMismatchError, match="qd and qdd"):
        km.core.inverse_dynamics(q, q[:2], q)
    with pytest.raises(errors.ShapeMismatchError, match="forces"):
        km.core.joint_reactions(q, q, q, [1], np.zeros((2, len(km.muscle_names))), "[]", np.zeros((3, 0)))
    with pytest.raises(errors.ShapeMismatchError):
        km.core.inverse_dynamics(q[:, :4], q[:, :4], q[:, :4])
