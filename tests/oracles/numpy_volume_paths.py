"""A straightforward numpy implementation of the volume paths' streamlines and string pulling.

The oracle the Rust core's ``VoxelField.trace`` and ``pull_straight`` are tested against
(tests/multibody/test_volume_paths.py), written from the definitions of
:mod:`musdisc.multibody.volume_paths`:

* the field and its gradient at a point: trilinear between the eight voxel centres around it
  (``scipy.ndimage.map_coordinates`` of order 1, mode "nearest");
* a streamline: midpoint (RK2) steps of ``step_m`` along the unit gradient (times the sign); a
  step that ends in a voxel outside the muscle goes to that voxel's nearest inside voxel; it
  stops where the gradient vanishes, the step moves under 0.1 mm or the field is within
  ``end_u`` of its end; sampled at evenly spaced field values (``numpy.interp`` in the running
  maximum of the field);
* string pulling: from each kept point the farthest point of the polyline whose chord meets the
  bones no more often than the polyline does between them.
"""

from __future__ import annotations

import numpy as np

_CORNERS = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])


def fields(values: np.ndarray, corner: np.ndarray, pitch: float, p: np.ndarray) -> np.ndarray:
    """``values`` (nx, ny, nz, 4) trilinear at points ``p`` (k, 3): (k, 4)."""
    shape = np.array(values.shape[:3])
    f = values.reshape(-1, 4)
    x = np.clip((p - corner) / pitch, 0, shape - 1)
    i0 = np.clip(np.floor(x).astype(np.int64), 0, np.maximum(shape - 2, 0))
    t = x - i0
    step = np.minimum(i0 + 1, shape - 1) - i0
    flat = (i0[:, 0] * shape[1] + i0[:, 1]) * shape[2] + i0[:, 2]
    d = step * np.array([shape[1] * shape[2], shape[2], 1])
    idx = flat[:, None] + (_CORNERS[None] * d[:, None, :]).sum(-1)
    w = np.prod(np.where(_CORNERS[None], t[:, None, :], 1 - t[:, None, :]), axis=-1)
    return np.einsum("kc,kcf->kf", w, f[idx])


def trace(
    values: np.ndarray,
    inside: np.ndarray,
    near: np.ndarray,
    corner: np.ndarray,
    pitch: float,
    starts: np.ndarray,
    sign: float,
    *,
    step_m: float,
    max_steps: int,
    end_u: float,
    levels: int,
    snaps: list[int] | None = None,
) -> np.ndarray:
    """Streamlines from ``starts`` (k, 3); ``near`` (3, nx, ny, nz) the grid index of each voxel's
    nearest inside voxel: (k, levels, 3). ``snaps`` gets the number of steps snapped back into
    the muscle."""
    shape = np.array(inside.shape)

    def direction(q):
        g = fields(values, corner, pitch, q)[:, 1:] * sign
        n = np.linalg.norm(g, axis=1, keepdims=True)
        return np.where(n > 1e-12, g / np.maximum(n, 1e-300), 0.0)

    p = np.array(starts, float)
    pts, us = [p.copy()], [fields(values, corner, pitch, p)[:, 0]]
    alive = np.ones(len(p), bool)
    for _ in range(max_steps):
        d = direction(p + 0.5 * step_m * direction(p))
        alive &= np.linalg.norm(d, axis=1) > 0
        new = np.where(alive[:, None], p + step_m * d, p)
        k = np.clip(np.rint((new - corner) / pitch).astype(np.int64), 0, shape - 1)
        out = ~inside[tuple(k.T)]
        if snaps is not None:
            snaps.append(int(out.sum()))
        if out.any():
            new[out] = corner + pitch * near[(slice(None), *k[out].T)].T
        alive &= np.linalg.norm(new - p, axis=1) > 1e-4
        p = new
        uu = fields(values, corner, pitch, p)[:, 0]
        pts.append(p.copy())
        us.append(uu)
        alive &= uu < 1 - end_u if sign > 0 else uu > end_u
        if not alive.any():
            break
    P, U = np.stack(pts, axis=1), np.stack(us, axis=1)
    if sign < 0:
        P, U = P[:, ::-1], U[:, ::-1]
    U = np.maximum.accumulate(U, axis=1)
    t = np.linspace(0.0, 1.0, levels)
    return np.stack([np.stack([np.interp(t, U[j], P[j, :, a]) for a in range(3)], -1) for j in range(len(P))])


def _meetings(a: np.ndarray, b: np.ndarray, bones) -> int:
    return sum(len(bone.segment_hits(a[None], b[None])[1]) for bone in bones)


def _trimmed(a: np.ndarray, b: np.ndarray, margin: float) -> np.ndarray:
    d = b - a
    return a + d * min(margin / max(float(np.linalg.norm(d)), 1e-300), 0.5)


def pulled(polyline: np.ndarray, bones, margin_m: float) -> list[int]:
    """The kept indices of ``polyline`` (m, 3) pulled straight against ``bones`` (segment tests of
    ``musdisc._core.TriangleMesh``), the chords from its first point without ``margin_m``."""
    m = len(polyline)

    def start(at: int, q: int) -> np.ndarray:
        return _trimmed(polyline[0], polyline[q], margin_m) if at == 0 else polyline[at]

    cum = [0]
    for t in range(m - 1):
        cum.append(cum[-1] + _meetings(start(t, t + 1), polyline[t + 1], bones))
    kept, at = [0], 0
    while at < m - 1:
        ok = [q for q in range(at + 1, m) if _meetings(start(at, q), polyline[q], bones) <= cum[q] - cum[at]]
        at = max(ok) if ok else at + 1
        kept.append(at)
    return kept
