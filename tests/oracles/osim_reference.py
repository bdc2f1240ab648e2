"""Pure-numpy reference kinematics of a model description from :func:`musdisc.io.osim.reader.read_osim`.

Forward kinematics of every body, path points in ground and muscle path lengths, written for
clarity, not speed. ``tests/test_osim_reader.py`` checks it against OpenSim 4.6 to 1e-9 m / rad on
gait2392, the LHDL hip and a hand-made model with every supported joint and function type; the
Rust kinematics engine is tested against it.

Conventions (each verified against OpenSim 4.6 in the tests)
------------------------------------------------------------
Transforms
    ``X_AB`` is a 4x4 homogeneous matrix taking coordinates in frame B to frame A:
    ``p_A = X_AB @ [p_B, 1]``; ``X_AC = X_AB @ X_BC``.

Offset frames
    ``{"translation": t, "orientation": [a, b, c]}`` is the frame's pose in its body:
    ``R = Rx(a) @ Ry(b) @ Rz(c)`` (body-fixed X-Y-Z sequence: rotate about x, then about the new
    y, then about the newest z), origin at ``t`` (expressed in the body).

Joints
    ``X_G,child = X_G,parent @ X_parent,F @ X_FM(q) @ inv(X_child,M)`` where F is the parent
    offset frame and M the child offset frame. X_FM(q):

    * rotation: ``R_FM = R(n1, f1(q)) @ R(n2, f2(q)) @ R(n3, f3(q))`` over the joint's rotation
      axes in list order, where ``R(n, angle)`` is the right-handed rotation about the unit axis
      n. This is a body-fixed sequence (each axis is carried by the rotations before it), NOT a
      space-fixed one.
    * translation: ``p_FM = sum_k f_k(q) * n_k`` over the translation axes, expressed in F
      (not rotated by R_FM): the origin of M is at p_FM in F.
    * each axis's function is evaluated at its coordinate's value (no clamping, even for a
      clamped coordinate), or at 0 for an axis without a coordinate.

    A PinJoint is one rotation about z, a SliderJoint one translation along x, a Ball/Gimbal
    joint rotations about x, y, z (Euler angles, body-fixed), a FreeJoint those and translations
    along x, y, z of F; all these are just the same rule with Linear(1, 0) functions.

Functions (``eval_function``), as OpenSim 4.6 computes them
    * Constant: ``value``. Linear: ``slope * x + intercept``.
    * Polynomial: coefficients HIGHEST power first: [c0, c1, ..., cn] is
      ``c0 x^n + c1 x^(n-1) + ... + cn`` (``PolynomialFunction([1, 2, 3])(2) == 11``).
    * Multiplier: ``scale * function(x)``.
    * SimmSpline and NaturalCubicSpline (OpenSim 4.6 reads the latter as a SimmSpline): the
      Forsythe-Malcolm-Moler cubic spline ("Computer Methods for Mathematical Computations",
      routine SPLINE) with end conditions matching the third derivative at each end to that of
      the cubic through the four end knots (divided differences; with 3 knots this gives the
      parabola through them, with 2 knots the straight line). NOT a natural spline (zero second
      derivative at the ends), whatever the name NaturalCubicSpline says. Every knot spacing is
      taken as ``max(1e-7, x[i+1] - x[i])`` as OpenSim does. Outside [x0, xn] the spline is
      extended LINEARLY with its end slope (``y0 + b0 (x - x0)``), not by the end cubics.
    * PiecewiseLinear: linear between knots, and outside extended linearly with the slope of
      the first / last segment.

Path points
    A point's frame is its body (``frame_offset`` null) or an offset frame fixed in the body.
    * fixed: ``location`` in the frame.
    * conditional: on the path only when ``range[0] - 1e-5 <= q <= range[1] + 1e-5``
      (OpenSim's tolerance); otherwise left out of the path.
    * moving: its location in the frame is ``(x(qx), y(qy), z(qz))`` where each q is the
      coordinate's value CLAMPED to the coordinate's range (OpenSim clamps here, whether or not
      the coordinate is clamped). ``location`` is not used.
    The muscle path length is the sum of the distances between consecutive active points.

Coordinates
    ``q`` is a 1-D array in the model's coordinate order (``default_q`` gives the default
    pose). Locked coordinates are not special here: in OpenSim a locked coordinate keeps the
    value it has in the state (initially ``default``): ``Coordinate.setValue`` refuses to change
    it (with a warning) and the lock constraint holds its speed at zero, but the kinematics at a
    given q are those of the same q. Clamping is not applied to q either (OpenSim clamps a
    clamped coordinate only in ``setValue(..., enforceConstraints=True)``); so callers set locked
    coordinates to their default and keep clamped ones in range, as OpenSim would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "axis_rotation",
    "body_transforms",
    "default_q",
    "eval_function",
    "joint_transform",
    "muscle_length",
    "muscle_path",
    "offset_transform",
    "point_active",
    "point_in_ground",
    "rotation_xyz",
    "spline_coefficients",
]

#: OpenSim's TINY_NUMBER (smallest knot spacing) and ROUNDOFF_ERROR (end-knot match)
TINY = 1e-7
ROUNDOFF = 2e-13
#: tolerance of ConditionalPathPoint ranges
CONDITIONAL_TOLERANCE = 1e-5


# --------------------------------------------------------------------------- rotations


def axis_rotation(axis: Sequence[float], angle: float) -> np.ndarray:
    """(3, 3) right-handed rotation by ``angle`` (rad) about ``axis`` (normalised here)."""
    n = np.asarray(axis, dtype=float)
    n = n / np.linalg.norm(n)
    k = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def rotation_xyz(angles: Sequence[float]) -> np.ndarray:
    """(3, 3) ``Rx(a) @ Ry(b) @ Rz(c)``: OpenSim's body-fixed X-Y-Z orientation."""
    a, b, c = angles
    return axis_rotation((1, 0, 0), a) @ axis_rotation((0, 1, 0), b) @ axis_rotation((0, 0, 1), c)


def offset_transform(offset: dict | None) -> np.ndarray:
    """(4, 4) X_body,frame of ``{"translation", "orientation"}``; identity for None."""
    x = np.eye(4)
    if offset is not None:
        x[:3, :3] = rotation_xyz(offset["orientation"])
        x[:3, 3] = offset["translation"]
    return x


def _inverse(x: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = x[:3, :3].T
    inv[:3, 3] = -x[:3, :3].T @ x[:3, 3]
    return inv


# --------------------------------------------------------------------------- functions


def spline_coefficients(x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(b, c, d) of OpenSim's SimmSpline: on [x_i, x_i+1], y_i + b_i t + c_i t^2 + d_i t^3.

    A line-by-line transcription of ``SimmSpline::calcCoefficients`` (the FMM SPLINE routine).
    """
    x = [float(v) for v in x]
    y = [float(v) for v in y]
    n = len(x)
    b = [0.0] * n
    c = [0.0] * n
    d = [0.0] * n
    if n < 2:
        raise ValueError("a spline needs at least 2 knots")
    if n == 2:
        t = max(TINY, x[1] - x[0])
        b[0] = b[1] = (y[1] - y[0]) / t
        return np.array(b), np.array(c), np.array(d)
    nm1, nm2 = n - 1, n - 2
    # tridiagonal system: b = diagonal, d = off-diagonal, c = right-hand side
    d[0] = max(TINY, x[1] - x[0])
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, nm1):
        d[i] = max(TINY, x[i + 1] - x[i])
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    # end conditions: third derivatives at x[0] and x[n-1] from divided differences
    b[0] = -d[0]
    b[nm1] = -d[nm2]
    c[0] = 0.0
    c[nm1] = 0.0
    if n > 3:
        d31 = max(TINY, x[3] - x[1])
        d20 = max(TINY, x[2] - x[0])
        d1 = max(TINY, x[nm1] - x[n - 3])
        d2 = max(TINY, x[nm2] - x[n - 4])
        d30 = max(TINY, x[3] - x[0])
        d3 = max(TINY, x[nm1] - x[n - 4])
        c[0] = c[2] / d31 - c[1] / d20
        c[nm1] = c[nm2] / d1 - c[n - 3] / d2
        c[0] = c[0] * d[0] * d[0] / d30
        c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3
    # forward elimination
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    # back substitution
    c[nm1] /= b[nm1]
    for j in range(nm1):
        i = nm2 - j
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    # polynomial coefficients
    b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1])
    for i in range(nm1):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[nm1] *= 3.0
    d[nm1] = d[nm2]
    return np.array(b), np.array(c), np.array(d)


def _interval(x: Sequence[float], v: float) -> int:
    """OpenSim's binary search: k with x[k] <= v <= x[k+1] (v strictly inside [x0, xn])."""
    n = len(x)
    if n < 3:
        return 0
    i, j = 0, n
    while True:
        k = (i + j) // 2
        if v < x[k]:
            j = k
        elif v > x[k + 1]:
            i = k
        else:
            return k


def _eval_spline(f: dict, v: float) -> float:
    x, y = f["x"], f["y"]
    b, c, d = spline_coefficients(x, y)
    n = len(x)
    if v < x[0]:
        return y[0] + (v - x[0]) * b[0]
    if v > x[n - 1]:
        return y[n - 1] + (v - x[n - 1]) * b[n - 1]
    if abs(v - x[0]) <= ROUNDOFF:
        return float(y[0])
    if abs(v - x[n - 1]) <= ROUNDOFF:
        return float(y[n - 1])
    k = _interval(x, v)
    dx = v - x[k]
    return float(y[k] + dx * (b[k] + dx * (c[k] + dx * d[k])))


def _eval_piecewise_linear(f: dict, v: float) -> float:
    x, y = f["x"], f["y"]
    n = len(x)
    slopes = [(y[i + 1] - y[i]) / max(TINY, x[i + 1] - x[i]) for i in range(n - 1)]
    slopes.append(slopes[-1])
    if v < x[0]:
        return y[0] + (v - x[0]) * slopes[0]
    if v > x[n - 1]:
        return y[n - 1] + (v - x[n - 1]) * slopes[n - 1]
    if abs(v - x[0]) <= ROUNDOFF:
        return float(y[0])
    if abs(v - x[n - 1]) <= ROUNDOFF:
        return float(y[n - 1])
    k = _interval(x, v)
    return float(y[k] + (v - x[k]) * slopes[k])


def eval_function(f: dict, v: float) -> float:
    """Value of a function dict (see the module docstring) at ``v``, as OpenSim computes it."""
    kind = f["type"]
    v = float(v)
    if kind == "Constant":
        return float(f["value"])
    if kind == "Linear":
        return f["slope"] * v + f["intercept"]
    if kind == "Polynomial":
        out = 0.0
        for c in f["coefficients"]:  # Horner, highest power first
            out = out * v + c
        return out
    if kind == "Multiplier":
        return f["scale"] * eval_function(f["function"], v)
    if kind in ("SimmSpline", "NaturalCubicSpline"):
        return _eval_spline(f, v)
    if kind == "PiecewiseLinear":
        return _eval_piecewise_linear(f, v)
    raise ValueError(f"unknown function type {kind!r}")


# --------------------------------------------------------------------------- kinematics


def default_q(model: dict) -> np.ndarray:
    """(ncoords,) the default values of the coordinates (rad or m)."""
    return np.array([c["default"] for c in model["coordinates"]], dtype=float)


def _axis_value(axis: dict, q: np.ndarray) -> float:
    coords = axis["coordinates"]
    return eval_function(axis["function"], q[coords[0]] if coords else 0.0)


def joint_transform(joint: dict, q: np.ndarray) -> np.ndarray:
    """(4, 4) X_FM(q) of a joint: from its parent offset frame F to its child offset frame M."""
    r = np.eye(3)
    p = np.zeros(3)
    for axis in joint["axes"]:
        value = _axis_value(axis, q)
        n = np.asarray(axis["axis"], dtype=float)
        if axis["kind"] == "rotation":
            r = r @ axis_rotation(n, value)  # body-fixed: about the axis as already rotated
        else:
            p = p + value * n  # expressed in F
    x = np.eye(4)
    x[:3, :3] = r
    x[:3, 3] = p
    return x


def body_transforms(model: dict, q: Sequence[float] | None = None) -> np.ndarray:
    """(nbodies, 4, 4) X_G,body of every body (index 0 is ground, the identity) at ``q``
    (default pose when None)."""
    q = default_q(model) if q is None else np.asarray(q, dtype=float)
    if q.shape != (len(model["coordinates"]),):
        raise ValueError(f"q must have shape ({len(model['coordinates'])},), got {q.shape}")
    nb = len(model["bodies"])
    x = [None] * nb
    x[0] = np.eye(4)
    pending = list(model["joints"])
    while pending:
        rest = []
        for j in pending:
            if x[j["parent"]] is None:
                rest.append(j)
                continue
            x[j["child"]] = (
                x[j["parent"]]
                @ offset_transform(j["parent_offset"])
                @ joint_transform(j, q)
                @ _inverse(offset_transform(j["child_offset"]))
            )
        if len(rest) == len(pending):
            names = [j["name"] for j in rest]
            raise ValueError(f"joints {names} are not connected to ground")
        pending = rest
    missing = [model["bodies"][i]["name"] for i in range(nb) if x[i] is None]
    if missing:
        raise ValueError(f"bodies {missing} are not moved by any joint")
    return np.array(x)


def _point_location(model: dict, point: dict, q: np.ndarray) -> np.ndarray:
    """(3,) the point in its frame."""
    if point["type"] != "moving":
        return np.asarray(point["location"], dtype=float)
    out = np.zeros(3)
    for i, axis in enumerate("xyz"):
        c = point[f"{axis}_coordinate"]
        lo, hi = model["coordinates"][c]["range"]
        v = min(max(q[c], lo), hi)  # OpenSim clamps to the coordinate's range here
        out[i] = eval_function(point[axis], v)
    return out


def point_active(point: dict, q: np.ndarray) -> bool:
    """Whether a path point is on the path at q (only conditional points can be off)."""
    if point["type"] != "conditional":
        return True
    lo, hi = point["range"]
    v = q[point["coordinate"]]
    return lo - CONDITIONAL_TOLERANCE <= v <= hi + CONDITIONAL_TOLERANCE


def point_in_ground(model: dict, point: dict, q: Sequence[float], x_bodies: np.ndarray | None = None):
    """(3,) a path point's position in ground at q (``x_bodies`` from body_transforms, optional)."""
    q = np.asarray(q, dtype=float)
    if x_bodies is None:
        x_bodies = body_transforms(model, q)
    x = x_bodies[point["body"]] @ offset_transform(point["frame_offset"])
    return x[:3, :3] @ _point_location(model, point, q) + x[:3, 3]


def muscle_path(model: dict, muscle: dict, q: Sequence[float] | None = None) -> np.ndarray:
    """(k, 3) the active path points of ``muscle`` (a dict of model["muscles"]) in ground."""
    q = default_q(model) if q is None else np.asarray(q, dtype=float)
    xb = body_transforms(model, q)
    return np.array([point_in_ground(model, p, q, xb) for p in muscle["points"] if point_active(p, q)])


def muscle_length(model: dict, muscle: dict, q: Sequence[float] | None = None) -> float:
    """Path length (m): the sum of the distances between consecutive active points."""
    pts = muscle_path(model, muscle, q)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
