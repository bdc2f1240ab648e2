"""Rigid frames of OpenSim models: rotations and offset-frame transforms (numpy, SI units).

``X_AB`` is a (4, 4) homogeneous matrix taking coordinates in frame B to frame A:
``p_A = X_AB @ [p_B, 1]``. An offset frame ``{"translation": t, "orientation": [a, b, c]}``
(as :func:`musdisc.io.osim.reader.read_osim` gives it) is at ``t`` (metres, in its body) with
``R = Rx(a) @ Ry(b) @ Rz(c)`` (radians): OpenSim's body-fixed X-Y-Z sequence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["axis_rotation", "offset_transform", "rotation_xyz"]


def axis_rotation(axis: Sequence[float], angle: float) -> np.ndarray:
    """(3, 3) right-handed rotation by ``angle`` (rad) about ``axis`` (normalised here)."""
    n = np.asarray(axis, dtype=float)
    n = n / np.linalg.norm(n)
    k = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def rotation_xyz(angles: Sequence[float]) -> np.ndarray:
    """(3, 3) ``Rx(a) @ Ry(b) @ Rz(c)`` for ``angles`` (rad): OpenSim's body-fixed X-Y-Z orientation."""
    a, b, c = angles
    return axis_rotation((1, 0, 0), a) @ axis_rotation((0, 1, 0), b) @ axis_rotation((0, 0, 1), c)


def offset_transform(offset: dict | None) -> np.ndarray:
    """(4, 4) X_body,frame of ``{"translation", "orientation"}`` (m, rad); identity for None."""
    x = np.eye(4)
    if offset is not None:
        x[:3, :3] = rotation_xyz(offset["orientation"])
        x[:3, 3] = offset["translation"]
    return x
