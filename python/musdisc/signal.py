"""Signal processing as OpenSim 4.6's tools do it: padding, the zero-phase IIR low-pass, the
resampling of non-uniform storages and the interpolating natural splines (GCVSpline without
smoothing). Arrays are float64, time in seconds, values in whatever units they came in.

The steps, and how close each is to OpenSim's own objects, are described in
:mod:`musdisc.gait.inputs`, which applies them to inverse-kinematics coordinates.
"""

from __future__ import annotations

import warnings
from typing import cast

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.signal import butter, lfilter, lfiltic

from musdisc.errors import FilterWarning, InputError

__all__ = ["filter_storage", "lowpass_iir", "natural_spline", "opensim_pad"]

_EPS = float(np.finfo(float).eps)  # SimTK::Eps
_MAX_RESAMPLE_SIZE = 100000  # OpenSim::Storage::MAX_RESAMPLE_SIZE


def opensim_pad(a: np.ndarray, n_pad: int) -> np.ndarray:
    """OpenSim's ``Signal::Pad`` along axis 0: ``n_pad`` rows prepended and appended, reflected
    and negated about the end values (``2 a[0] - a[k]``), so value and slope stay continuous."""
    a = np.asarray(a, dtype=np.float64)
    n = len(a)
    if n_pad == 0:
        return a.copy()
    if n_pad < 0 or n_pad > n - 1:
        raise ValueError(f"pad size {n_pad} must be between 0 and {n - 1} (the number of rows - 1)")
    pre = 2.0 * a[0] - a[n_pad:0:-1]
    post = 2.0 * a[-1] - a[n - 2 : n - 2 - n_pad : -1] if n_pad < n - 1 else 2.0 * a[-1] - a[n - 2 :: -1]
    return np.concatenate([pre, a, post])


def _butter3(dt: float, fc: float) -> tuple[np.ndarray, np.ndarray]:
    # OpenSim's 3rd-order Butterworth: bilinear transform with the cut-off pre-warped
    # (wa = tan(pi fc dt)), which is exactly scipy's digital design
    # scipy is unannotated, so pyright infers butter's result over every output mode; "ba" (the
    # default) returns the (b, a) pair
    b, a = cast("tuple[np.ndarray, np.ndarray]", butter(3, fc, btype="low", fs=1.0 / dt))
    return b, a


def _one_pass(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    # OpenSim: y[0..2] = x[0..2], then the recursion from i = 3
    y = np.empty_like(x)
    y[:3] = x[:3]
    zi = lfiltic(b, a, y=x[2::-1], x=x[2::-1])
    y[3:], _ = lfilter(b, a, x[3:], zi=zi)
    return y


def lowpass_iir(signal: np.ndarray, dt: float, fc: float) -> np.ndarray:
    """OpenSim's ``Signal::LowpassIIR`` on each column of ``signal`` ((n,) or (n, m)): a 3rd-order
    Butterworth low-pass with cut-off ``fc`` Hz at sample interval ``dt`` s, forward then backward.
    A cut-off >= half the sampling rate becomes 0.49 / dt, with a :class:`FilterWarning`."""
    x = np.asarray(signal, dtype=np.float64)
    if dt <= 0 or not np.isfinite(dt):
        raise ValueError(f"sample interval {dt} must be positive")
    if len(x) < 4:
        raise ValueError(f"{len(x)} samples: the IIR filter needs at least 4")
    fs = 1.0 / dt
    if fc >= 0.5 * fs:
        warnings.warn(
            f"cut-off {fc} Hz is not below half the sampling rate ({0.5 * fs:.4g} Hz); "
            f"using {0.49 * fs:.4g} Hz as OpenSim does",
            FilterWarning,
            stacklevel=2,
        )
        fc = 0.49 * fs
    b, a = _butter3(dt, fc)
    cols = x.reshape(len(x), -1)
    out = np.empty_like(cols)
    for j in range(cols.shape[1]):
        f = _one_pass(b, a, cols[:, j])
        out[:, j] = _one_pass(b, a, f[::-1].copy())[::-1]
    return out.reshape(x.shape)


def natural_spline(x: np.ndarray, y: np.ndarray, degree: int = 5) -> BSpline:
    """The interpolating natural spline of odd ``degree`` (1, 3, 5, 7) through (x, y) along axis 0:
    OpenSim's ``GCVSpline(degree, ...)`` with zero error variance (Woltring's GCVSPL then fits the
    data exactly). Derivatives of order (degree + 1) / 2 ... degree - 1 vanish at both ends."""
    if degree not in (1, 3, 5, 7):
        raise ValueError(f"degree {degree}: OpenSim's GCVSpline supports 1, 3, 5 and 7")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    m = (degree + 1) // 2
    if len(x) < 2 * m:
        raise ValueError(f"{len(x)} points: a degree-{degree} GCVSpline needs at least {2 * m}")
    if degree == 1:
        return make_interp_spline(x, y, k=1)
    z = np.zeros(y.shape[1:])
    bc = [(k, z) for k in range(m, degree)]
    return make_interp_spline(x, y, k=degree, bc_type=(bc, bc))


def _resample_grid(first: float, last: float, dt: float) -> np.ndarray:
    # GCVSplineSet::constructStorage(0, dt): x accumulated, while x <= last
    xs = []
    x = first
    while x <= last:
        xs.append(x)
        if x < last:
            x += dt
        else:
            break
    return np.array(xs)


def filter_storage(
    time: np.ndarray, data: np.ndarray, lowpass_Hz: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """OpenSim's ``Storage.pad(n // 2)`` then ``Storage.lowpassIIR(lowpass_Hz)`` (with its
    resampling when the time steps are not uniform). Returns the new (times, data), data in the
    same units as given. ``lowpass_Hz`` None or negative: returned unchanged (copies)."""
    t = np.asarray(time, dtype=np.float64)
    d = np.asarray(data, dtype=np.float64)
    if lowpass_Hz is None or lowpass_Hz < 0:
        return t.copy(), d.copy()
    n_pad = len(t) // 2
    t = opensim_pad(t, n_pad)
    d = opensim_pad(d, n_pad)
    dtmin = float(np.min(np.diff(t)))
    avg = (t[-1] - t[0]) / (len(t) - 1)
    if dtmin < _EPS:
        raise InputError("the time column has repeated or decreasing times: it cannot be resampled")
    if avg - dtmin > _EPS:
        if (t[-1] - t[0]) / dtmin > _MAX_RESAMPLE_SIZE:
            dtmin = (t[-1] - t[0]) / _MAX_RESAMPLE_SIZE
        grid = _resample_grid(t[0], t[-1], dtmin)
        d = natural_spline(t, d, 5)(grid)
        t = grid
    return t, lowpass_iir(d, dtmin, float(lowpass_Hz))
