"""The static-optimisation QP (min sum a^2, A a = tau, bounds) against scipy on small cases with
known answers, and infeasible frames as outcomes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize

from musdisc import _core


@pytest.mark.parametrize("seed", range(8))
def test_qp_against_scipy(seed):
    rng = np.random.default_rng(seed)
    m, n = rng.integers(2, 5), rng.integers(6, 14)
    a = rng.normal(size=(m, n))
    a_true = rng.uniform(0, 1, n)
    tau = a @ a_true  # feasible within [0, 1]
    lb, ub = np.zeros(n), np.ones(n)
    x, status, residual, _ = _core.qp_min_norm(a, tau, lb, ub)
    assert status == "solved" and residual < 1e-9
    ref = minimize(
        lambda v: v @ v,
        a_true,
        jac=lambda v: 2 * v,
        method="SLSQP",
        bounds=list(zip(lb, ub, strict=True)),
        constraints=[{"type": "eq", "fun": lambda v: a @ v - tau, "jac": lambda v: a}],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert ref.success
    assert x @ x <= ref.fun + 1e-8  # at least as good as scipy's
    np.testing.assert_allclose(x, ref.x, atol=1e-5)
    assert np.all(x >= -1e-12) and np.all(x <= 1 + 1e-12)


def test_known_answers_and_infeasible_frames():
    a = np.array([[2.0, 1.0]])
    x, status, _, _ = _core.qp_min_norm(a, np.array([1.0]), np.zeros(2), np.ones(2))
    np.testing.assert_allclose(x, [0.4, 0.2], atol=1e-12)  # minimum norm: proportional to the arms
    x, status, _, _ = _core.qp_min_norm(a, np.array([2.6]), np.zeros(2), np.ones(2))
    np.testing.assert_allclose(x, [1.0, 0.6], atol=1e-12)  # the first saturates
    x, status, residual, _ = _core.qp_min_norm(a, np.array([-1.0]), np.zeros(2), np.ones(2))
    assert status == "infeasible" and residual == pytest.approx(1.0)  # muscles cannot push
    x, status, residual, _ = _core.qp_min_norm(a, np.array([4.0]), np.zeros(2), np.ones(2))
    assert status == "infeasible" and residual == pytest.approx(1.0)  # 3 is the most they give


def test_problems_are_the_ones_static_optimization_solves():
    """static_optimization_problems (for benchmarks/bench_peers.py) gives each frame's QP: its muscle
    columns are the moment arms times max_isometric_force on the balanced rows, and solving it (cold,
    or warm-started from the previous frame's duals) gives static optimisation's controls."""
    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.gait.pipeline import actuator_spec, muscle_control_bounds
    from musdisc.io.loads import read_actuators, read_external_loads
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel
    from walking_data import ACT as act
    from walking_data import GRF as grf
    from walking_data import IK as ik
    from walking_data import MODEL as model_path

    if not model_path.is_file():
        pytest.skip(f"{model_path} not found (set MUSDISC_SHARED_DATA)")
    model = read_osim(model_path)
    km = KinematicModel(model)
    times, q, qd, qdd = prepare_coordinates(read_motion(ik), model, 0.5, 0.8, 6.0, tool="analyze")
    lg, lb = loads_in_ground(km, read_external_loads(grf, model), times, q)
    acts = json.dumps([actuator_spec(a) for a in read_actuators(act, model)])
    rows = [i for i, c in enumerate(model["coordinates"]) if not c.get("locked", False)]
    lower, upper = muscle_control_bounds(model)
    args = (q, qd, qdd, acts, rows, lg, lb, lower, upper)
    so = km.core.static_optimization(*args)
    pr = km.core.static_optimization_problems(*args)
    a, rhs = np.asarray(pr["matrix"]), np.asarray(pr["rhs"])
    nm = len(km.muscle_names)
    assert a.shape == (len(q), len(rows), nm + len(json.loads(acts)))
    _, arms = km.lengths_and_moment_arms(q)
    f0 = np.array([m["max_isometric_force"] for m in model["muscles"]])
    np.testing.assert_allclose(a[:, :, :nm], arms[:, :, rows].transpose(0, 2, 1) * f0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rhs, np.asarray(so["tau"])[:, rows], rtol=0, atol=1e-9)
    controls = np.asarray(so["controls"])
    dual = None
    for p in range(len(q)):
        x, status, residual, _, dual = _core.qp_min_norm_dual(a[p], rhs[p], pr["lower"], pr["upper"], dual)
        assert status == so["status"][p] == "solved"
        np.testing.assert_allclose(x, controls[p], rtol=0, atol=1e-8)
        x, *_ = _core.qp_min_norm_dual(a[p], rhs[p], pr["lower"], pr["upper"])
        np.testing.assert_allclose(x, controls[p], rtol=0, atol=1e-8)
