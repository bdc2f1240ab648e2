"""Muscle physiology for static optimisation, as OpenSim 4.6's StaticOptimization defines it with
``use_muscle_physiology = true`` (opensim-core ``StaticOptimizationTarget::prepareToOptimize``).

What OpenSim computes
    At each frame every muscle's strength (the ``_optimalForce`` that multiplies its activation in
    the acceleration constraints) is ``calcInextensibleTendonActiveFiberForce(state, 1.0)``: the
    active fibre force at activation 1 with a rigid tendon at the frame's path length and
    lengthening speed, instead of its ``max_isometric_force``. The muscle's force in the
    constraints is then ``a x strength``: StaticOptimization overrides every actuator's actuation,
    so the passive fibre force (and fibre damping) does not enter the balance at all, and the
    forces reported are ``a x strength``. The objective stays sum a^p (p = 2 here).

    The rigid-tendon fibre state (``MuscleFixedWidthPennationModel``): fibre length along the
    tendon l_AT = L_path - l_s (tendon slack length); the fibre length l = sqrt(h^2 + l_AT^2) with
    the fixed width h = l_opt sin(phi_opt) (when l_AT is below the model's minimum along the
    tendon, l is the minimum fibre length h / sin(phi_max)); pennation phi = asin(h / l) (phi_max
    beyond it; 0 when phi_opt is 0); fibre velocity v = L'_path cos(phi) (the path's lengthening
    speed from the frame's generalised speeds). Normalised: l / l_opt and v / (l_opt v_max).

Per class (the curves read from the .osim, OpenSim's defaults when absent)
    * ``Thelen2003Muscle``: F = F0 f_L f_V cos(phi) with f_L = exp(-(l_N - 1)^2 / KshapeActive)
      and f_V the inverse of Thelen 2003's force-velocity relation (eqs. 6-7, parameters Af,
      Flen, linearly extrapolated below 0 force and beyond fv_linear_extrap_threshold x the
      eccentric asymptote; OpenSim inverts it by Newton's method to 1e-6, here in closed form);
      zero when l is not above the pennation model's minimum fibre length.
    * ``Millard2012EquilibriumMuscle``: F = F0 f_L(l_N) f_V(v_N) cos(phi(l_N)) with the quintic
      Bezier ``ActiveForceLengthCurve`` and ``ForceVelocityCurve``
      (``SmoothSegmentedFunctionFactory``); zero when l <= max(min_norm_active_fiber_length
      l_opt, the pennation model's minimum). As OpenSim's ``extendFinalizeFromProperties``: with a
      rigid tendon or fibre damping (>= 0.001, the default 0.1) the curve's ``minimum_value`` is
      set to 0 and both slopes at v_max to 0; otherwise the minimum is raised to 0.1 and the
      slopes at v_max to at least half the slopes near v_max. OpenSim 4.6's
      ``calcActiveFiberForceAlongTendon`` evaluates the pennation angle of the cosine at the
      *normalised* fibre length l_N (``calcPennationAngle(lceN)``), not at l; musdisc does the
      same, so cos(phi) is about 1 there (the fibre velocity uses the true angle).
    * ``DeGrooteFregly2016Muscle``: F = F0 f_L f_V (the active fibre force along the fibre, no
      cosine: ``mdi.activeFiberForce``), with De Groote et al. 2016's three-Gaussian f_L (width
      scaled by active_force_width_scale) and the log-sinh f_V, l = sqrt(l_AT^2 + h^2).

    Any other muscle class (RigidTendonMuscle, the deprecated classes, ...) is an
    :class:`~musdisc.errors.UnrepresentedComponentError` naming the muscle and its class, and
    curve parameters OpenSim would refuse (or does not know) a
    :class:`~musdisc.errors.MalformedFileError` naming the muscle, the curve and the property,
    before any frame is computed (:func:`muscle_physiology`).

Arrays are float64: lengths in m, speeds in m/s, forces in N; ``(p, m)`` is frames x muscles.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from musdisc.errors import MalformedFileError, UnrepresentedComponentError
from musdisc.multibody.kinematics import KinematicModel

__all__ = [
    "MuscleClass",
    "MusclePhysiology",
    "QuinticBezierCurve",
    "active_force_length_curve",
    "degroote_active_force_length",
    "degroote_force_velocity",
    "fiber_capacities",
    "force_velocity_curve",
    "lengths_and_speeds",
    "muscle_physiology",
    "rigid_tendon_fiber",
    "thelen_active_force_length",
    "thelen_force_velocity",
]

_EPS = float(np.finfo(float).eps)
_ROOT_EPS = math.sqrt(_EPS)
_SIGNIFICANT_REAL = _EPS ** (7.0 / 8.0)  # SimTK::SignificantReal
_MAX_PENNATION = math.acos(0.1)  # OpenSim's default maximum_pennation_angle (84.26 deg)


class MuscleClass(str, Enum):
    """The muscle classes whose rigid-tendon active force musdisc computes (the value is the
    OpenSim class name)."""

    THELEN2003 = "Thelen2003Muscle"
    MILLARD2012 = "Millard2012EquilibriumMuscle"
    DEGROOTE2016 = "DeGrooteFregly2016Muscle"

    def __str__(self) -> str:
        return self.value


# ---------------------------------------------------------------------------------------------
# quintic Bezier curves (OpenSim's SmoothSegmentedFunction)
# ---------------------------------------------------------------------------------------------

_BINOMIAL = np.array([1.0, 5.0, 10.0, 10.0, 5.0, 1.0])


def _power(pts: np.ndarray) -> np.ndarray:
    """Power-basis coefficients (..., 6), constant first, of quintic Bezier control points
    (..., 6): B(u) = sum_k c_k u^k."""
    m = np.array(
        [
            [1, 0, 0, 0, 0, 0],
            [-5, 5, 0, 0, 0, 0],
            [10, -20, 10, 0, 0, 0],
            [-10, 30, -30, 10, 0, 0],
            [5, -20, 30, -20, 5, 0],
            [-1, 5, -10, 10, -5, 1],
        ],
        dtype=float,
    )
    return pts @ m.T


def _horner(u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """sum_k c[..., k] u^k (Horner)."""
    y = c[..., 5]
    for k in range(4, -1, -1):
        y = y * u + c[..., k]
    return y


def _horner_du(u: np.ndarray, c: np.ndarray) -> np.ndarray:
    y = 5.0 * c[..., 5]
    for k in range(4, 0, -1):
        y = y * u + k * c[..., k]
    return y


def _solve_u(x: np.ndarray, cx: np.ndarray) -> np.ndarray:
    """u in [0, 1] with x(u) = x for monotone quintic sections of power coefficients cx (..., 6)
    (x's shape + (6,)): Newton's method kept inside a bisection bracket, to machine precision
    (OpenSim: Newton from a spline guess to 100 eps)."""
    a, b = np.zeros_like(x), np.ones_like(x)
    x_first, x_last = cx[..., 0], _horner(np.ones_like(x), cx)
    span = x_last - x_first
    u = np.clip(np.divide(x - x_first, span, out=np.full_like(x, 0.5), where=span > 0), 0.0, 1.0)
    for _ in range(60):
        f = _horner(u, cx) - x
        a = np.where(f < 0, u, a)
        b = np.where(f > 0, u, b)
        df = _horner_du(u, cx)
        with np.errstate(divide="ignore", invalid="ignore"):
            un = u - f / df
        bad = ~np.isfinite(un) | (un <= a) | (un >= b)
        un = np.where(bad, 0.5 * (a + b), un)
        done = (f == 0) | (np.abs(un - u) <= 4 * _EPS)
        u = np.where(f == 0, u, un)
        if done.all():
            break
    return u


def _corner(
    x0: float,
    y0: float,
    dydx0: float,
    x1: float,
    y1: float,
    dydx1: float,
    curviness: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Control points (x (6,), y (6,)) of the quintic Bezier corner from (x0, y0) with slope dydx0
    to (x1, y1) with slope dydx1 (SegmentedQuinticBezierToolkit::calcQuinticBezierCornerControlPoints):
    the two lines' intersection C, the inner points at ``curviness`` of the way to C, each
    doubled. None when the points and slopes make an S, not a C (OpenSim refuses them)."""
    if abs(dydx0 - dydx1) > _ROOT_EPS:
        xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xc = 0.5 * (x1 + x0)
    yc = (xc - x1) * dydx1 + y1
    a = (xc - x0) ** 2 + (yc - y0) ** 2
    b = (xc - x1) ** 2 + (yc - y1) ** 2
    c = (x1 - x0) ** 2 + (y1 - y0) ** 2
    if not (c > a and c > b):
        return None
    x0m, y0m = x0 + curviness * (xc - x0), y0 + curviness * (yc - y0)
    x1m, y1m = x1 + curviness * (xc - x1), y1 + curviness * (yc - y1)
    return np.array([x0, x0m, x0m, x1m, x1m, x1]), np.array([y0, y0m, y0m, y1m, y1m, y1])


@dataclass(frozen=True)
class QuinticBezierCurve:
    """A C2-continuous curve y(x) of quintic Bezier sections (OpenSim's SmoothSegmentedFunction),
    linear outside [x0, x1] with the end values and slopes.

    ctrl_x, ctrl_y : (sections, 6) control points, x increasing along each section
    """

    ctrl_x: np.ndarray
    ctrl_y: np.ndarray
    x0: float
    x1: float
    y0: float
    y1: float
    dydx0: float
    dydx1: float

    def __call__(self, x) -> np.ndarray:
        """y at x (any shape), as OpenSim's calcValue: the section whose [first, last) x holds x
        (the last section includes its end), u solving x(u) = x to machine precision (OpenSim:
        Newton to 100 eps), y(u)."""
        x = np.asarray(x, dtype=float)
        out = np.empty_like(x)
        lo, hi = x < self.x0, x > self.x1
        out[lo] = self.y0 + self.dydx0 * (x[lo] - self.x0)
        out[hi] = self.y1 + self.dydx1 * (x[hi] - self.x1)
        inside = ~(lo | hi)
        xi = x[inside]
        if xi.size:
            out[inside] = _evaluate_sections(xi, self.ctrl_x, self.ctrl_y)
        return out


def _evaluate_sections(x: np.ndarray, ctrl_x: np.ndarray, ctrl_y: np.ndarray) -> np.ndarray:
    """y at x (n,) inside [first, last] of sections ctrl_x, ctrl_y (s, 6), or per element when
    they are (n, s, 6): the section whose [first, last) x holds x (the last includes its end)."""
    starts = ctrl_x[..., 0]
    if starts.ndim == 1:
        idx = np.clip(np.searchsorted(starts, x, side="right") - 1, 0, len(starts) - 1)
        px, py = ctrl_x[idx], ctrl_y[idx]
    else:
        idx = np.clip(np.sum(x[:, None] >= starts, axis=1) - 1, 0, starts.shape[1] - 1)
        rows = np.arange(len(x))
        px, py = ctrl_x[rows, idx], ctrl_y[rows, idx]
    u = _solve_u(x, _power(px))
    return _horner(u, _power(py))


@dataclass(frozen=True)
class _CurveStack:
    """k curves of the same number of sections, evaluated together at x (p, k)."""

    ctrl_x: np.ndarray  # (k, s, 6)
    ctrl_y: np.ndarray
    ends: np.ndarray  # (6, k): x0, x1, y0, y1, dydx0, dydx1

    @classmethod
    def of(cls, curves: list[QuinticBezierCurve]) -> _CurveStack:
        return cls(
            np.stack([c.ctrl_x for c in curves]),
            np.stack([c.ctrl_y for c in curves]),
            np.array([[c.x0, c.x1, c.y0, c.y1, c.dydx0, c.dydx1] for c in curves]).T,
        )

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x0, x1, y0, y1, d0, d1 = self.ends
        out = np.where(x < x0, y0 + d0 * (x - x0), y1 + d1 * (x - x1))
        inside = (x >= x0) & (x <= x1)
        if inside.any():
            _, cols = np.nonzero(inside)
            out[inside] = _evaluate_sections(x[inside], self.ctrl_x[cols], self.ctrl_y[cols])
        return out


def _scale_curviness(c: float) -> float:
    return 0.1 + 0.8 * c


def active_force_length_curve(
    min_norm_active_fiber_length: float = 0.47 - 0.0259,
    transition_norm_fiber_length: float = 0.73,
    max_norm_active_fiber_length: float = 1.8123,
    shallow_ascending_slope: float = 0.8616,
    minimum_value: float = 0.1,
) -> QuinticBezierCurve:
    """OpenSim's ActiveForceLengthCurve (defaults as OpenSim's): f_L(l_N) of 5 quintic Bezier
    corners through (x0, ylow), the steep and shallow ascending limbs, the plateau at (1, 1) and
    the descending limb to (x3, ylow), curviness 1 (SmoothSegmentedFunctionFactory::
    createFiberActiveForceLengthCurve). A ValueError says which condition OpenSim would refuse."""
    x0, x1, x2, x3 = (
        float(min_norm_active_fiber_length),
        float(transition_norm_fiber_length),
        1.0,
        float(max_norm_active_fiber_length),
    )
    ylow, dydx = float(minimum_value), float(shallow_ascending_slope)
    if not (x0 >= 0 and x1 > x0 + _ROOT_EPS and x2 > x1 + _ROOT_EPS and x3 > x2 + _ROOT_EPS):
        raise ValueError(
            "0 <= min_norm_active_fiber_length < transition_norm_fiber_length < 1 < "
            f"max_norm_active_fiber_length must hold (got {x0}, {x1}, {x3})"
        )
    if ylow < 0:
        raise ValueError(f"minimum_value must be >= 0 (got {ylow})")
    upper = (1 - ylow) / (x2 - x1)
    if not (0 <= dydx < upper):
        raise ValueError(f"shallow_ascending_slope must be in [0, {upper:.6g}) (got {dydx})")
    c = _scale_curviness(1.0)
    x_delta = 0.05 * x2
    xs = x2 - x_delta
    y0, dydx0 = 0.0, 0.0
    y1 = 1 - dydx * (xs - x1)
    dydx01 = 1.25 * (y1 - y0) / (x1 - x0)
    x01, y01 = x0 + 0.5 * (x1 - x0), y0 + 0.5 * (y1 - y0)
    x1s, y1s = x1 + 0.5 * (xs - x1), y1 + 0.5 * (1 - y1)
    y2, dydx2, y3, dydx3 = 1.0, 0.0, 0.0, 0.0
    x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta))
    y23 = y2 + 0.5 * (y3 - y2)
    dydx23 = (y3 - y2) / ((x3 - x_delta) - (x2 + x_delta))
    corners = [
        (x0, ylow, dydx0, x01, y01, dydx01),
        (x01, y01, dydx01, x1s, y1s, dydx),
        (x1s, y1s, dydx, x2, y2, dydx2),
        (x2, y2, dydx2, x23, y23, dydx23),
        (x23, y23, dydx23, x3, ylow, dydx3),
    ]
    return _curve(corners, [c] * 5, x0, x3, ylow, ylow, 0.0, 0.0, "ActiveForceLengthCurve")


def force_velocity_curve(
    concentric_slope_at_vmax: float = 0.0,
    concentric_slope_near_vmax: float = 0.25,
    isometric_slope: float = 5.0,
    eccentric_slope_at_vmax: float = 0.0,
    eccentric_slope_near_vmax: float = 0.15,
    max_eccentric_velocity_force_multiplier: float = 1.4,
    concentric_curviness: float = 0.6,
    eccentric_curviness: float = 0.9,
) -> QuinticBezierCurve:
    """OpenSim's ForceVelocityCurve (defaults as OpenSim's): f_V(v_N), v_N in [-1, 1] (shortening
    negative), 4 quintic Bezier corners through (-1, 0), (-0.9, .), (0, 1), (0.9, .), (1, fmaxE)
    (SmoothSegmentedFunctionFactory::createFiberForceVelocityCurve). A ValueError says which
    condition OpenSim would refuse."""
    fmax = float(max_eccentric_velocity_force_multiplier)
    dc, dnc, diso = float(concentric_slope_at_vmax), float(concentric_slope_near_vmax), float(isometric_slope)
    de, dne = float(eccentric_slope_at_vmax), float(eccentric_slope_near_vmax)
    cc, ce = float(concentric_curviness), float(eccentric_curviness)
    checks = [
        (fmax > 1.0, f"max_eccentric_velocity_force_multiplier must be > 1 (got {fmax})"),
        (0.0 <= dc < 1, f"concentric_slope_at_vmax must be in [0, 1) (got {dc})"),
        (dc < dnc <= 1, f"concentric_slope_near_vmax must be in (concentric_slope_at_vmax, 1] (got {dnc})"),
        (diso > 1, f"isometric_slope must be > 1 (got {diso})"),
        (0.0 <= de < fmax - 1, f"eccentric_slope_at_vmax must be in [0, {fmax - 1:.6g}) (got {de})"),
        (
            de <= dne < fmax - 1,
            f"eccentric_slope_near_vmax must be in [eccentric_slope_at_vmax, {fmax - 1:.6g}) (got {dne})",
        ),
        (0 <= cc <= 1, f"concentric_curviness must be in [0, 1] (got {cc})"),
        (0 <= ce <= 1, f"eccentric_curviness must be in [0, 1] (got {ce})"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)
    c_c, c_e = _scale_curviness(cc), _scale_curviness(ce)
    xc, yc, xnc = -1.0, 0.0, -0.9
    ync = yc + 0.5 * dnc * (xnc - xc) + 0.5 * dc * (xnc - xc)
    xiso, yiso, xe, ye, xne = 0.0, 1.0, 1.0, fmax, 0.9
    yne = ye + 0.5 * dne * (xne - xe) + 0.5 * de * (xne - xe)
    corners = [
        (xc, yc, dc, xnc, ync, dnc),
        (xnc, ync, dnc, xiso, yiso, diso),
        (xiso, yiso, diso, xne, yne, dne),
        (xne, yne, dne, xe, ye, de),
    ]
    return _curve(corners, [c_c, c_c, c_e, c_e], xc, xe, yc, ye, dc, de, "ForceVelocityCurve")


def _curve(corners, curviness, x0, x1, y0, y1, dydx0, dydx1, what: str) -> QuinticBezierCurve:
    xs, ys = [], []
    for k, (corner, c) in enumerate(zip(corners, curviness, strict=True)):
        pts = _corner(corner[0], corner[1], corner[2], corner[3], corner[4], corner[5], c)
        if pts is None:
            raise ValueError(
                f"its parameters make section {k + 1} of the {what} an S, not a corner (OpenSim refuses them)"
            )
        xs.append(pts[0])
        ys.append(pts[1])
    return QuinticBezierCurve(np.array(xs), np.array(ys), x0, x1, y0, y1, dydx0, dydx1)


# ---------------------------------------------------------------------------------------------
# Thelen 2003 and De Groote-Fregly 2016 curves (analytic)
# ---------------------------------------------------------------------------------------------


def thelen_active_force_length(norm_length, kshape_active: ArrayLike = 0.45) -> np.ndarray:
    """Thelen2003Muscle's f_L = exp(-(l_N - 1)^2 / KshapeActive)."""
    x = np.asarray(norm_length, dtype=float)
    return np.exp(-((x - 1.0) ** 2) / np.asarray(kshape_active))


def thelen_force_velocity(
    norm_velocity, activation, fal, af: ArrayLike = 0.25, flen: ArrayLike = 1.4, threshold: ArrayLike = 0.95
) -> np.ndarray:
    """Thelen2003Muscle's force-velocity multiplier f_V = F / (a f_L) such that Thelen 2003's
    eqs. 6-7 give the normalised fibre velocity ``norm_velocity`` (v / (l_opt v_max); shortening
    negative) for the force F (OpenSim's calcfvInv, solved exactly): with k = 0.25 + 0.75 a and
    afl = a f_L, concentric (0 < F <= afl) v = k (F - afl) / (afl + F / Af); eccentric (afl < F <
    threshold Flen afl) v = k (F - afl) / b, b = (2 + 2 / Af)(Flen afl - F) / (Flen - 1); linear
    beyond both ends with the end slopes; f_V >= 0. Broadcasts over its arguments."""
    v = np.asarray(norm_velocity, dtype=float)
    a = np.asarray(activation, dtype=float)
    afl = a * np.asarray(fal, dtype=float)
    af_, flen_, thr = (np.asarray(z, dtype=float) for z in (af, flen, threshold))
    with np.errstate(divide="ignore", invalid="ignore"):  # every branch is evaluated
        k = 0.25 + 0.75 * a
        c = (2.0 + 2.0 / af_) / (flen_ - 1.0)
        # concentric branch, v in (-k, 0]
        f_con = afl * (k + v) / (k - v / af_)
        # eccentric branch, v in (0, v_thr)
        f_ecc = afl * (k + v * c * flen_) / (k + v * c)
        fm0 = thr * afl * flen_
        b0 = c * (afl * flen_ - fm0)
        v_thr = k * (fm0 - afl) / b0
        slope_e = k / b0 + k * (fm0 - afl) / b0**2 * c
        f_far_e = fm0 + (v - v_thr) / slope_e
        # below zero force: slope at F = 0 (b = afl)
        slope_c = k / afl * (1.0 + 1.0 / af_)
        f_far_c = (v + k) / slope_c
        fm = np.where(v <= -k, f_far_c, np.where(v <= 0, f_con, np.where(v < v_thr, f_ecc, f_far_e)))
        out = np.maximum(0.0, fm / afl)
    return out


_DG_B = np.array(
    [
        [0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465],
        [0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188],
        [0.1, 1.0, 0.353553390593274, 0.0],
    ]
)
_DG_D = (-0.3211346127989808, -8.149, -0.374, 0.8825327733249912)


def degroote_active_force_length(norm_length, width_scale: ArrayLike = 1.0) -> np.ndarray:
    """DeGrooteFregly2016Muscle's f_L: the sum of three Gaussian-like curves
    b1 exp(-(x - b2)^2 / (2 (b3 + b4 x)^2)) at x = (l_N - 1) / width_scale + 1."""
    x = (np.asarray(norm_length, dtype=float) - 1.0) / np.asarray(width_scale) + 1.0
    out = np.zeros_like(x)
    for b1, b2, b3, b4 in _DG_B:
        out = out + b1 * np.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)
    return out


def degroote_force_velocity(norm_velocity) -> np.ndarray:
    """DeGrooteFregly2016Muscle's f_V = d1 log(t + sqrt(t^2 + 1)) + d4, t = d2 v_N + d3."""
    d1, d2, d3, d4 = _DG_D
    t = d2 * np.asarray(norm_velocity, dtype=float) + d3
    return d1 * np.log(t + np.sqrt(t * t + 1.0)) + d4


# ---------------------------------------------------------------------------------------------
# a model's muscles
# ---------------------------------------------------------------------------------------------

_THELEN_DEFAULTS = {
    "KshapeActive": 0.45,
    "Af": 0.25,
    "Flen": 1.4,
    "fv_linear_extrap_threshold": 0.95,
    "maximum_pennation_angle": _MAX_PENNATION,
    "minimum_activation": 0.01,
}
_MILLARD_DEFAULTS = {
    "fiber_damping": 0.1,
    "maximum_pennation_angle": _MAX_PENNATION,
    "minimum_activation": 0.01,
}
_DEGROOTE_DEFAULTS = {"active_force_width_scale": 1.0}
_AFL_KEYS = (
    "min_norm_active_fiber_length",
    "transition_norm_fiber_length",
    "max_norm_active_fiber_length",
    "shallow_ascending_slope",
    "minimum_value",
)
_FV_KEYS = (
    "concentric_slope_at_vmax",
    "concentric_slope_near_vmax",
    "isometric_slope",
    "eccentric_slope_at_vmax",
    "eccentric_slope_near_vmax",
    "max_eccentric_velocity_force_multiplier",
    "concentric_curviness",
    "eccentric_curviness",
)


@dataclass(frozen=True)
class MusclePhysiology:
    """The physiology of a model's m muscles (the model's muscle order), ready to evaluate.

    names, classes : (m,) the muscle names and classes
    max_isometric_force, optimal_fiber_length, tendon_slack_length, pennation_angle,
    max_contraction_velocity : (m,) N, m, m, rad, optimal fibre lengths per second
    max_pennation_angle : (m,) rad (Thelen, Millard; pi/2 for De Groote, unused)
    params : per muscle the class's parameters as read (defaults applied): Thelen
        KshapeActive, Af, Flen, fv_linear_extrap_threshold; Millard the adjusted curves
        ``active_force_length``, ``force_velocity`` (:class:`QuinticBezierCurve`) and its
        ``min_fiber_length`` (m); De Groote active_force_width_scale
    """

    names: tuple[str, ...]
    classes: tuple[MuscleClass, ...]
    max_isometric_force: np.ndarray
    optimal_fiber_length: np.ndarray
    tendon_slack_length: np.ndarray
    pennation_angle: np.ndarray
    max_contraction_velocity: np.ndarray
    max_pennation_angle: np.ndarray
    params: tuple[dict, ...]
    #: the Millard muscles' indices and their curves stacked for evaluation together
    millard: tuple[np.ndarray, _CurveStack | None, _CurveStack | None] = (np.zeros(0, dtype=int), None, None)

    def class_counts(self) -> dict[str, int]:
        """Muscles per class, e.g. ``{"Thelen2003Muscle": 92}``."""
        out: dict[str, int] = {}
        for c in self.classes:
            out[c.value] = out.get(c.value, 0) + 1
        return dict(sorted(out.items()))

    def core_json(self) -> str:
        """The muscles as the Rust core's static optimisation takes them (a JSON list, the model's
        order: the common parameters, the class and its parameters, a Millard muscle's adjusted
        curves as control points)."""
        out = []
        for j, c in enumerate(self.classes):
            p = self.params[j]
            d: dict = {
                "max_isometric_force": float(self.max_isometric_force[j]),
                "optimal_fiber_length": float(self.optimal_fiber_length[j]),
                "tendon_slack_length": float(self.tendon_slack_length[j]),
                "pennation_angle": float(self.pennation_angle[j]),
                "max_contraction_velocity": float(self.max_contraction_velocity[j]),
                "max_pennation_angle": float(self.max_pennation_angle[j]),
                "class": c.value,
            }
            if c is MuscleClass.THELEN2003:
                d.update(kshape_active=p["KshapeActive"], af=p["Af"], flen=p["Flen"],
                         fv_linear_extrap_threshold=p["fv_linear_extrap_threshold"],
                         minimum_activation=p["minimum_activation"])
            elif c is MuscleClass.MILLARD2012:
                d.update(active_force_length=_curve_json(p["active_force_length"]),
                         force_velocity=_curve_json(p["force_velocity"]),
                         min_fiber_length=p["min_fiber_length"], minimum_activation=p["minimum_activation"])
            else:
                d.update(active_force_width_scale=p["active_force_width_scale"])
            out.append(d)
        return json.dumps(out)

    def describe(self) -> str:
        """One phrase naming the muscle model(s), e.g. "92 Thelen2003Muscle"."""
        return ", ".join(f"{n} {c}" for c, n in self.class_counts().items())


def _curve_json(c: QuinticBezierCurve) -> dict:
    return {"ctrl_x": c.ctrl_x.tolist(), "ctrl_y": c.ctrl_y.tolist(), "x0": c.x0, "x1": c.x1, "y0": c.y0,
            "y1": c.y1, "dydx0": c.dydx0, "dydx1": c.dydx1}


def _bool(v, default: bool) -> bool:
    if v is None:
        return default
    if isinstance(v, str):
        return v.strip().lower() == "true"
    return bool(v)


def _number(source: str, muscle: str, where: str, key: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise MalformedFileError(
            f"{source}: muscle {muscle!r}: {where}<{key}> is {value!r}, not a number; give a number "
            "(or remove it for OpenSim's default)"
        ) from None
    if not math.isfinite(x):
        raise MalformedFileError(
            f"{source}: muscle {muscle!r}: {where}<{key}> is {value!r}; give a finite number"
        )
    return x


def _curve_params(source: str, m: dict, curve: str, keys: tuple[str, ...]) -> dict[str, float]:
    """The properties of curve element ``curve`` of muscle dict ``m`` (the reader's
    ``curves``), checked against the keys OpenSim knows."""
    given = (m.get("curves") or {}).get(curve) or {}
    unknown = [k for k in given if k not in keys]
    if unknown:
        k = unknown[0]
        near = difflib.get_close_matches(k, keys, n=1)
        hint = f" (did you mean <{near[0]}>?)" if near else f" (known: {', '.join(keys)})"
        raise MalformedFileError(
            f"{source}: muscle {m['name']!r}: <{curve}> has <{k}>, which OpenSim's {curve} does not "
            f"have{hint}; fix or remove it"
        )
    return {k: _number(source, m["name"], f"<{curve}> ", k, v) for k, v in given.items()}


def _props(source: str, m: dict, defaults: dict[str, float]) -> dict[str, float]:
    p = m.get("properties", {})
    return {k: _number(source, m["name"], "", k, p.get(k, d)) for k, d in defaults.items()}


def _min_fiber_length(lopt: float, penn: float, max_penn: float) -> float:
    """MuscleFixedWidthPennationModel's minimum fibre length h / sin(phi_max)."""
    h = lopt * math.sin(penn)
    return h / math.sin(max_penn) if max_penn > _SIGNIFICANT_REAL else 0.01 * lopt


def _millard(source: str, m: dict) -> dict:
    name = m["name"]
    props = _props(source, m, _MILLARD_DEFAULTS)
    rigid = _bool(m.get("properties", {}).get("ignore_tendon_compliance"), False)
    damped = props["fiber_damping"] >= 0.001
    afl: dict[str, float] = dict(zip(_AFL_KEYS, (0.47 - 0.0259, 0.73, 1.8123, 0.8616, 0.1), strict=True))
    afl.update(_curve_params(source, m, "ActiveForceLengthCurve", _AFL_KEYS))
    fv: dict[str, float] = dict(zip(_FV_KEYS, (0.0, 0.25, 5.0, 0.0, 0.15, 1.4, 0.6, 0.9), strict=True))
    fv.update(_curve_params(source, m, "ForceVelocityCurve", _FV_KEYS))
    # Millard2012EquilibriumMuscle::extendFinalizeFromProperties adjusts the curves to the model
    for key in ("concentric_slope_near_vmax", "eccentric_slope_near_vmax"):
        if fv[key] < _ROOT_EPS:
            raise MalformedFileError(
                f"{source}: muscle {name!r}: <ForceVelocityCurve> <{key}> is {fv[key]}; "
                "OpenSim needs at least 1.49e-8"
            )
    if rigid or damped:
        for curve, key in (
            (afl, "minimum_value"),
            (fv, "concentric_slope_at_vmax"),
            (fv, "eccentric_slope_at_vmax"),
        ):
            if curve[key] > 0:
                curve[key] = 0.0
    else:
        afl["minimum_value"] = max(afl["minimum_value"], 0.1)
        fv["concentric_slope_at_vmax"] = max(
            fv["concentric_slope_at_vmax"], 0.5 * fv["concentric_slope_near_vmax"]
        )
        fv["eccentric_slope_at_vmax"] = max(
            fv["eccentric_slope_at_vmax"], 0.5 * fv["eccentric_slope_near_vmax"]
        )
    curves = {}
    for key, make, params in (
        ("active_force_length", active_force_length_curve, afl),
        ("force_velocity", force_velocity_curve, fv),
    ):
        try:
            curves[key] = make(**params)
        except ValueError as e:
            element = "ActiveForceLengthCurve" if key == "active_force_length" else "ForceVelocityCurve"
            raise MalformedFileError(
                f"{source}: muscle {name!r}: <{element}>: {e}; fix its parameters"
            ) from None
    lopt, penn = m["optimal_fiber_length"], m["pennation_angle"]
    lmin = max(
        _SIGNIFICANT_REAL,
        afl["min_norm_active_fiber_length"] * lopt,
        _min_fiber_length(lopt, penn, props["maximum_pennation_angle"]),
    )
    return {**props, **curves, "min_fiber_length": lmin, "rigid_tendon": rigid, "damped": damped}


def muscle_physiology(model: dict, source: str = "") -> MusclePhysiology:
    """The physiology of every muscle of ``model`` (:func:`musdisc.io.osim.reader.read_osim`'s
    dict), checked before any frame is computed: a muscle whose class is not a
    :class:`MuscleClass` is an UnrepresentedComponentError naming it and its class; a parameter
    OpenSim would refuse (or does not know in a curve) a MalformedFileError naming the muscle,
    the element and the rule."""
    source = source or str(model.get("source", "the model"))
    muscles = model["muscles"]
    known = {c.value: c for c in MuscleClass}
    bad = [(m["name"], m.get("class", "")) for m in muscles if m.get("class", "") not in known]
    if bad:
        listed = ", ".join(f"{n!r} ({c or 'no class'})" for n, c in bad[:5]) + (
            ", ..." if len(bad) > 5 else ""
        )
        raise UnrepresentedComponentError(
            f"{source}: static optimisation with muscle physiology does not represent the muscle class of "
            f"{len(bad)} muscle(s): {listed}; musdisc computes {', '.join(known)}. Use --physiology off "
            "(ideal force generators), or convert the muscles"
        )
    classes, params, max_penn = [], [], []
    for m in muscles:
        c = known[m["class"]]
        classes.append(c)
        for key in ("max_isometric_force", "optimal_fiber_length", "max_contraction_velocity"):
            if not m.get(key, 0) > 0:
                raise MalformedFileError(
                    f"{source}: muscle {m['name']!r}: <{key}> is {m.get(key)}; it must be > 0"
                )
        if not 0 <= m["pennation_angle"] < math.pi / 2:
            raise MalformedFileError(
                f"{source}: muscle {m['name']!r}: <pennation_angle_at_optimal> is "
                f"{m['pennation_angle']}; it must be in [0, pi/2)"
            )
        if c is MuscleClass.THELEN2003:
            p = _props(source, m, _THELEN_DEFAULTS)
            for key in ("KshapeActive", "Af"):
                if not p[key] > 0:
                    raise MalformedFileError(
                        f"{source}: muscle {m['name']!r}: <{key}> is {p[key]}; it must be > 0"
                    )
            if not p["Flen"] > 1:
                raise MalformedFileError(
                    f"{source}: muscle {m['name']!r}: <Flen> is {p['Flen']}; it must be > 1"
                )
            if not p["fv_linear_extrap_threshold"] > 1 / p["Flen"]:
                raise MalformedFileError(
                    f"{source}: muscle {m['name']!r}: <fv_linear_extrap_threshold> must be > 1 / Flen"
                )
            max_penn.append(p["maximum_pennation_angle"])
        elif c is MuscleClass.MILLARD2012:
            p = _millard(source, m)
            max_penn.append(p["maximum_pennation_angle"])
        else:
            p = _props(source, m, _DEGROOTE_DEFAULTS)
            if not p["active_force_width_scale"] >= 1:
                raise MalformedFileError(
                    f"{source}: muscle {m['name']!r}: <active_force_width_scale> is "
                    f"{p['active_force_width_scale']}; it must be >= 1"
                )
            max_penn.append(math.pi / 2)
        if not 0 <= max_penn[-1] <= math.pi / 2:
            raise MalformedFileError(
                f"{source}: muscle {m['name']!r}: <maximum_pennation_angle> is "
                f"{max_penn[-1]}; it must be in [0, pi/2]"
            )
        params.append(p)

    def col(key: str) -> np.ndarray:
        return np.array([float(m[key]) for m in muscles], dtype=float)

    jm = np.array([j for j, c in enumerate(classes) if c is MuscleClass.MILLARD2012], dtype=int)
    millard = (
        (
            jm,
            _CurveStack.of([params[j]["active_force_length"] for j in jm]),
            _CurveStack.of([params[j]["force_velocity"] for j in jm]),
        )
        if len(jm)
        else (jm, None, None)
    )
    return MusclePhysiology(
        millard=millard,
        names=tuple(m["name"] for m in muscles),
        classes=tuple(classes),
        max_isometric_force=col("max_isometric_force"),
        optimal_fiber_length=col("optimal_fiber_length"),
        tendon_slack_length=col("tendon_slack_length"),
        pennation_angle=col("pennation_angle"),
        max_contraction_velocity=col("max_contraction_velocity"),
        max_pennation_angle=np.array(max_penn, dtype=float),
        params=tuple(params),
    )


def rigid_tendon_fiber(phys: MusclePhysiology, lengths, speeds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fibre length m, pennation angle rad, fibre velocity m/s), each (p, m), of a rigid tendon
    at path ``lengths`` (p, m) m and lengthening ``speeds`` (p, m) m/s, as
    MuscleFixedWidthPennationModel's calcFiberLength, calcPennationAngle and calcFiberVelocity
    (De Groote: l = sqrt(l_AT^2 + h^2), cos phi = l_AT / l, without the minimum)."""
    lm, vm = np.asarray(lengths, dtype=float), np.asarray(speeds, dtype=float)
    lopt, penn, max_penn = phys.optimal_fiber_length, phys.pennation_angle, phys.max_pennation_angle
    h = lopt * np.sin(penn)
    sin_max = np.sin(max_penn)
    lmin = np.where(max_penn > _SIGNIFICANT_REAL, h / np.where(sin_max > 0, sin_max, 1.0), 0.01 * lopt)
    lmin_at = lmin * np.cos(max_penn)
    lat = lm - phys.tendon_slack_length
    fiber = np.where(lat >= lmin_at, np.sqrt(h * h + lat * lat), lmin)
    phi = _pennation(fiber, h, penn, lmin, max_penn)
    dg = np.array([c is MuscleClass.DEGROOTE2016 for c in phys.classes])
    if dg.any():
        l_dg = np.sqrt(lat**2 + h**2)
        fiber = np.where(dg, l_dg, fiber)
        phi = np.where(dg, np.arcsin(np.clip(h / l_dg, -1.0, 1.0)), phi)
    return fiber, phi, vm * np.cos(phi)


def _pennation(fiber, h, penn, lmin, max_penn) -> np.ndarray:
    """MuscleFixedWidthPennationModel::calcPennationAngle at ``fiber`` (any length, even the
    normalised one OpenSim's Millard passes)."""
    sin_phi = h / np.where(fiber > 0, fiber, 1.0)
    phi = np.where(sin_phi < np.sin(max_penn), np.arcsin(np.clip(sin_phi, -1.0, 1.0)), max_penn)
    phi = np.where(fiber > lmin, phi, max_penn)
    return np.where(penn > _EPS, phi, 0.0)


def fiber_capacities(phys: MusclePhysiology, lengths, speeds, activation: float = 1.0) -> np.ndarray:
    """(p, m) N: each muscle's ``calcInextensibleTendonActiveFiberForce(state, activation)`` at path
    ``lengths`` (p, m) m and lengthening ``speeds`` (p, m) m/s (see the module docstring); with
    activation 1 its strength in OpenSim's static optimisation with muscle physiology."""
    lm = np.atleast_2d(np.asarray(lengths, dtype=float))
    vm = np.atleast_2d(np.asarray(speeds, dtype=float))
    if lm.shape != vm.shape or lm.shape[-1] != len(phys.names):
        raise ValueError(f"lengths {lm.shape} and speeds {vm.shape} must both be (p, {len(phys.names)})")
    fiber, phi, v = rigid_tendon_fiber(phys, lm, vm)
    lopt, f0 = phys.optimal_fiber_length, phys.max_isometric_force
    ln, vn = fiber / lopt, v / (lopt * phys.max_contraction_velocity)
    out = np.zeros_like(lm)
    h = lopt * np.sin(phys.pennation_angle)
    lmin_pen = np.where(
        phys.max_pennation_angle > _SIGNIFICANT_REAL,
        h / np.maximum(np.sin(phys.max_pennation_angle), 1e-300),
        0.01 * lopt,
    )
    groups: dict[MuscleClass, list[int]] = {}
    for j, c in enumerate(phys.classes):
        groups.setdefault(c, []).append(j)
    for c, idx in groups.items():
        j = np.array(idx)
        if c is MuscleClass.THELEN2003:
            p = {k: np.array([phys.params[i][k] for i in idx]) for k in _THELEN_DEFAULTS}
            a = np.clip(activation, p["minimum_activation"], 1.0)  # the activation model's clamp
            fal = thelen_active_force_length(ln[:, j], p["KshapeActive"])
            fv = thelen_force_velocity(vn[:, j], a, fal, p["Af"], p["Flen"], p["fv_linear_extrap_threshold"])
            f = f0[j] * a * fal * fv * np.cos(phi[:, j])
            out[:, j] = np.where(fiber[:, j] > lmin_pen[j], f, 0.0)
        elif c is MuscleClass.MILLARD2012:
            jm, afl, fvc = phys.millard
            assert afl is not None and fvc is not None
            mins = np.array([phys.params[i]["minimum_activation"] for i in jm])
            a = np.clip(activation, mins, 1.0)
            # OpenSim 4.6 takes the cosine at the pennation angle of the NORMALISED fibre length
            phi_n = _pennation(
                ln[:, jm], h[jm], phys.pennation_angle[jm], lmin_pen[jm], phys.max_pennation_angle[jm]
            )
            f = f0[jm] * a * afl(ln[:, jm]) * fvc(vn[:, jm]) * np.cos(phi_n)
            lmin = np.array([phys.params[i]["min_fiber_length"] for i in jm])
            ok = (fiber[:, jm] > lmin) & np.isfinite(v[:, jm])
            out[:, jm] = np.where(ok, f, 0.0)
        else:
            w = np.array([phys.params[i]["active_force_width_scale"] for i in idx])
            fal = degroote_active_force_length(ln[:, j], w)
            out[:, j] = f0[j] * activation * fal * degroote_force_velocity(vn[:, j])
    return out


def lengths_and_speeds(km: KinematicModel, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """(path lengths (p, m) m, lengthening speeds (p, m) m/s) of every muscle at poses ``q`` with
    speeds ``qd`` (p, n_coordinates; the couplers' dependent coordinates following them): L' =
    -sum of r_c q'_c over the independent coordinates c, r the moment arms (-dL/dq, about an
    independent coordinate its dependents' shares included). This is OpenSim's
    getLengtheningSpeed (the relative velocities of consecutive path points along the segments)
    to rounding, except for a path over two or more wrap objects, where OpenSim takes the segment
    directions at the tangent points' first-seen positions and the velocities at their final ones
    (a few mm/s on GC5's gastrocnemii)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    qd = np.atleast_2d(np.asarray(qd, dtype=float))
    lengths, r = km.lengths_and_moment_arms(q)
    dependent = set(km.dependent_coordinates)
    ind = [c for c in range(q.shape[1]) if c not in dependent]
    return lengths, -np.einsum("pmc,pc->pm", r[:, :, ind], qd[:, ind])
