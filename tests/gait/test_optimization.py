"""The static-optimisation QP (min sum a^2, A a = tau, bounds) against scipy on small cases with
known answers, and infeasible frames as outcomes."""

from __future__ import annotations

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
