"""Inverse dynamics, static optimisation and joint reactions of a :class:`KinematicModel` (the
Rust core), with typed results. Arrays are float64: poses ``q`` (p, n_coordinates) in rad and m,
speeds and accelerations per second and per second squared; forces in N, moments in N m.

Static optimisation's outcome per frame is a :class:`SolverStatus` with the frame's residual, not
an exception: a frame that no activation pattern can balance is reported, never hidden.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from musdisc.multibody.kinematics import KinematicModel
from musdisc.multibody.muscles import MusclePhysiology

__all__ = [
    "SolverStatus",
    "StaticOptimization",
    "inverse_dynamics",
    "joint_reactions",
    "static_optimization",
    "status_counts",
]


class SolverStatus(str, Enum):
    """How static optimisation ended on a frame (the value is the text written to JSON)."""

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration limit"
    NUMERICAL_FAILURE = "numerical failure"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class StaticOptimization:
    """Static optimisation over p frames of m muscles then k actuators.

    controls : (p, m + k) activations (muscles) and controls (actuators)
    forces : (p, m + k) muscle forces N, actuator forces N or N m (control x optimal force)
    tau : (p, n_coordinates) the generalised forces balanced, N or N m
    status : (p,) :class:`SolverStatus` per frame
    residual : (p,) ||A a - tau|| per frame, in the units of tau
    iterations : (p,) Newton iterations per frame
    strength : (p, m) each muscle's force at activation 1 per frame, N (F0, or with muscle
        physiology its rigid-tendon active fibre force)
    """

    controls: np.ndarray
    forces: np.ndarray
    tau: np.ndarray
    status: tuple[SolverStatus, ...]
    residual: np.ndarray
    iterations: np.ndarray
    strength: np.ndarray

    def status_counts(self) -> dict[str, int]:
        """Frames per status, e.g. ``{"solved": 67}`` (sorted by status text)."""
        return status_counts(self.status)


def status_counts(status: Sequence[SolverStatus]) -> dict[str, int]:
    """Frames per status text, e.g. ``{"solved": 67}``, sorted."""
    return dict(sorted(Counter(SolverStatus(s).value for s in status).items()))


def _actuators_json(actuators: str | Sequence[dict]) -> str:
    return actuators if isinstance(actuators, str) else json.dumps(list(actuators))


def inverse_dynamics(
    km: KinematicModel, q, qd, qdd, loads: np.ndarray | None = None, load_bodies: Sequence[int] | None = None
) -> np.ndarray:
    """(p, n_coordinates) generalised forces (N m or N) for the motion, with external ``loads``
    (p, k, 9: force N, point m, torque N m in ground) applied to ``load_bodies`` (k,): every
    coordinate's, ignoring the couplers' constraints (as OpenSim's InverseDynamicsTool), the
    dependent coordinates' states following their couplers."""
    bodies = None if load_bodies is None else list(load_bodies)
    return np.asarray(km.core.inverse_dynamics(q, qd, qdd, loads, bodies))


def static_optimization(
    km: KinematicModel,
    q,
    qd,
    qdd,
    actuators: str | Sequence[dict],
    rows: Sequence[int],
    loads: np.ndarray | None = None,
    load_bodies: Sequence[int] | None = None,
    muscle_lower: Sequence[float] | None = None,
    muscle_upper: Sequence[float] | None = None,
    tau: np.ndarray | None = None,
    muscle_strength: np.ndarray | None = None,
    physiology: MusclePhysiology | None = None,
) -> StaticOptimization:
    """Minimises the sum of squared activations and controls matching the generalised forces of the
    coordinates ``rows`` at every frame (the inverse dynamics of the motion, or ``tau`` (p,
    n_coordinates) when given); ``actuators`` as :func:`musdisc.gait.pipeline.actuator_spec`
    describes them. Muscles are ideal force generators (F = a F0) unless ``muscle_strength``
    (p, m) N gives each muscle's force at activation 1 per frame, or ``physiology``
    (:func:`musdisc.multibody.muscles.muscle_physiology`) has the core compute it at each frame
    from the path length and lengthening speed (OpenSim's use_muscle_physiology = true; equal to
    :func:`musdisc.multibody.muscles.fiber_capacities` of
    :func:`musdisc.multibody.muscles.lengths_and_speeds`); then F = a x strength."""
    so = km.core.static_optimization(
        q,
        qd,
        qdd,
        _actuators_json(actuators),
        list(rows),
        loads,
        None if load_bodies is None else list(load_bodies),
        None if muscle_lower is None else list(muscle_lower),
        None if muscle_upper is None else list(muscle_upper),
        tau,
        None if muscle_strength is None else np.ascontiguousarray(muscle_strength, dtype=np.float64),
        None if physiology is None else physiology.core_json(),
    )
    return StaticOptimization(
        controls=np.asarray(so["controls"]),
        forces=np.asarray(so["forces"]),
        tau=np.asarray(so["tau"]),
        status=tuple(SolverStatus(s) for s in so["status"]),
        residual=np.asarray(so["residual"], dtype=np.float64),
        iterations=np.asarray(so["iterations"]),
        strength=np.asarray(so["strength"]),
    )


def joint_reactions(
    km: KinematicModel,
    q,
    qd,
    qdd,
    joints: Sequence[int],
    muscle_forces: np.ndarray,
    actuators: str | Sequence[dict],
    actuator_forces: np.ndarray,
    loads: np.ndarray | None = None,
    load_bodies: Sequence[int] | None = None,
) -> np.ndarray:
    """(p, len(joints), 6) force (N) and moment (N m) each joint transmits to its child body at the
    joint frame's origin, in ground, with the given muscle (p, m) and actuator (p, k) forces."""
    return np.asarray(
        km.core.joint_reactions(
            q,
            qd,
            qdd,
            list(joints),
            muscle_forces,
            _actuators_json(actuators),
            actuator_forces,
            loads,
            None if load_bodies is None else list(load_bodies),
        )
    )
