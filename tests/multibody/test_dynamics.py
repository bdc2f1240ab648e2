"""Inverse dynamics and joint reactions of the Rust core against OpenSim 4.6 on gait2392, at
random states: OpenSim's InverseDynamicsSolver and Simbody's mobilizer reaction forces (committed
references, tests/reference/gait2392_dynamics.json, with the states they were computed at)."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.io import shared_data_dir
from musdisc.multibody.kinematics import KinematicModel
from oracles import reference


@pytest.fixture(scope="module")
def km():
    path = shared_data_dir() / "gait2392" / "subject01_simbody.osim"
    if not path.is_file():
        pytest.skip(f"{path} not found (set MUSDISC_SHARED_DATA)")
    return KinematicModel.from_osim(path)


def dynamics():
    """OpenSim with every force of the model disabled (inverse dynamics without muscles, as
    OpenSim's tool): "inverse_dynamics", 4 random states {q, qd, qdd, tau}; "joint_reactions",
    3 random states {q, qd, qdd (forward dynamics), reactions on the child in ground}."""
    return reference.values("gait2392_dynamics")


def random_state(km, rng):
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    return lo + (hi - lo) * rng.uniform(0.2, 0.8, len(lo)), rng.normal(size=len(lo)), rng.normal(size=len(lo))


def as_array(km, values: dict) -> np.ndarray:
    return np.array([values[n] for n in km.coordinate_names])


def test_inverse_dynamics_equals_opensims_solver(km):
    worst = 0.0
    for state in dynamics()["inverse_dynamics"]:
        q, qd, qdd = (as_array(km, state[k]) for k in ("q", "qd", "qdd"))
        tau = state["tau"]  # OpenSim's InverseDynamicsSolver, by coordinate
        mine = km.core.inverse_dynamics(q[None], qd[None], qdd[None])[0]
        for n in tau:
            worst = max(worst, abs(tau[n] - mine[km.coordinate_index(n)]))
    assert worst < 1e-6, worst


def test_external_load_is_minus_j_transpose_f(km):
    """A force on the calcaneus: tau(with) - tau(without) = -J_P^T F (finite differences of the
    point's position over each coordinate)."""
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


def test_joint_reactions_equal_simbodys(km):
    """No applied forces but gravity: the state's accelerations from forward dynamics and the
    reactions OpenSim computes from them, against musdisc's subtree Newton-Euler."""
    names = [j["name"] for j in km.model["joints"]]
    for state in dynamics()["joint_reactions"]:
        q, qd, qdd = (as_array(km, state[k]) for k in ("q", "qd", "qdd"))
        sel = [names.index(n) for n in state["reactions"]]  # hip_r, knee_r, ankle_r, hip_l, back
        r = km.core.joint_reactions(
            q[None],
            qd[None],
            qdd[None],
            sel,
            np.zeros((1, len(km.muscle_names))),
            "[]",
            np.zeros((1, 0)),
        )[0]
        for k, j in enumerate(sel):
            sv = state["reactions"][names[j]]  # calcReactionOnChildExpressedInGround
            m = np.array(sv["moment"])
            f = np.array(sv["force"])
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
