"""Moment arms by their definition: r = -dL/dq, central differences of a model's path lengths."""

from __future__ import annotations

import numpy as np


def minus_dl_dq(km, q: np.ndarray, coordinates, h: float = 1e-7) -> np.ndarray:
    """-dL/dq of every muscle of ``km`` (a KinematicModel) at poses ``q`` (p, n_coordinates) for
    each coordinate index in ``coordinates``: (p, muscles, len(coordinates)), metres per radian."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    out = []
    for c in coordinates:
        qp, qm = q.copy(), q.copy()
        qp[:, c] += h
        qm[:, c] -= h
        out.append(-(km.lengths_and_moment_arms(qp)[0] - km.lengths_and_moment_arms(qm)[0]) / (2 * h))
    return np.stack(out, axis=2)
