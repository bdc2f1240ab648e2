"""Static optimisation's typed outcome: a status per frame (SolverStatus) with its residual,
never an exception, on gait2392 at its default pose with prescribed generalised forces."""

from __future__ import annotations

import json

import numpy as np
import pytest

from musdisc.io import shared_data_dir
from musdisc.multibody.dynamics import SolverStatus, StaticOptimization, static_optimization
from musdisc.multibody.kinematics import KinematicModel


@pytest.fixture(scope="module")
def km():
    path = shared_data_dir() / "gait2392" / "subject01_simbody.osim"
    if not path.is_file():
        pytest.skip(f"{path} not found (set MUSDISC_SHARED_DATA)")
    return KinematicModel.from_osim(path)


def test_feasible_and_infeasible_frames_are_statuses(km):
    q = np.tile(km.default_pose, (2, 1))
    zeros = np.zeros_like(q)
    knee = km.coordinate_index("knee_angle_r")
    tau = np.zeros_like(q)
    tau[0, knee] = 5.0  # a few N m: the knee muscles balance it
    tau[1, knee] = 1e6  # a million N m: no activation pattern can
    so = static_optimization(km, q, zeros, zeros, [], [knee], tau=tau)
    assert isinstance(so, StaticOptimization)
    assert so.status == (SolverStatus.SOLVED, SolverStatus.INFEASIBLE)
    assert so.residual[0] < 1e-6 and so.residual[1] > 1e5
    assert so.status_counts() == {"infeasible": 1, "solved": 1}
    assert json.dumps([str(s) for s in so.status]) == '["solved", "infeasible"]'
    assert json.dumps(so.status_counts()) == '{"infeasible": 1, "solved": 1}'
    # the balanced frame's muscle forces reproduce the prescribed knee moment through the arms
    _, ma = km.lengths_and_moment_arms(q[:1])
    assert float(ma[0, :, knee] @ so.forces[0, : len(km.muscle_names)]) == pytest.approx(5.0, abs=1e-6)
