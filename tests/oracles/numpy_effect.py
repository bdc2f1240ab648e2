"""An independent, straightforward numpy implementation of the generalised force vector Y.

This is the oracle the Rust core (``musdisc._core``) is tested and benchmarked against. It is
written from the definition, not from the Rust code:

With u = F / n on each of the n lines of action (F = PCSA * sigma, N),

* ``F_o = sum_k u e_o,k``, ``e_o,k`` the unit vector from the origin point of line k towards its
  next path point;
* ``M_o = sum_k (p_o,k - c_o) x u e_o,k`` about the origin centroid ``c_o``;
* ``F_i``, ``M_i`` the same at the insertion end: ``e_i,k`` from the insertion point towards the
  previous path point, moments about the insertion centroid ``c_i``.

A pose is a rigid transform (4 x 4) of the insertion body: it moves every point fixed to the
insertion body (insertion points, insertion centroid, via points on that body); the origin body
is fixed. ``Y = [F_o, M_o, F_i, M_i]`` (12 entries), then, for each extra reference point r,
the moments about r of the origin-bone and insertion-bone forces (6 more entries).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["generalised_force", "rigid", "segment_lines", "sweep_segments"]


def rigid(poses: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(R (p, 3, 3), t (p, 3)) of poses (p, 4, 4); the identity pose when ``poses`` is None."""
    if poses is None:
        return np.eye(3)[None], np.zeros((1, 3))
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or poses.shape[0] == 0:
        raise ValueError(f"poses: expected shape (p, 4, 4) with p >= 1, got {poses.shape}")
    return poses[:, :3, :3], poses[:, :3, 3]


def _move(rot: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x (..., 3) in every pose: (p, ..., 3) = R x + t."""
    moved = np.einsum("pij,...j->p...i", rot, x)
    return moved + t.reshape((t.shape[0],) + (1,) * (x.ndim - 1) + (3,))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def generalised_force(
    lines: np.ndarray,
    force: float,
    c_o: np.ndarray,
    c_i: np.ndarray,
    poses: np.ndarray | None = None,
    bodies: Sequence[int] | np.ndarray | None = None,
    refs: np.ndarray | None = None,
    ref_bodies: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """Y of given lines of action in each pose: (p, 12 + 6k) float64.

    lines : (n, L, 3) metres, in the reference pose; each line runs origin -> (vias) -> insertion.
    force : total force F (N), shared evenly: u = F / n per line.
    c_o, c_i : (3,) origin and insertion centroids (reference pose).
    poses : (p, 4, 4) rigid transforms of the insertion body; None = the reference pose only.
    bodies : (L,) 0 = fixed to the origin body, 1 = to the insertion body, for each path point;
        default: the last point on the insertion body, all others on the origin body.
    refs : (k, 3) extra moment points (reference pose), fixed to ``ref_bodies`` (k,) (0/1,
        default 0). Columns 12 + 6r .. 15 + 6r and 15 + 6r .. 18 + 6r are the moments about
        point r of the net loads on the origin bone and on the insertion bone, computed directly
        as sum_k (p_k - r) x f_k: the tension along each line's segment that crosses from the
        last origin-body point to the first insertion-body point (via points on a bone pass it
        on within the bone), applied at that segment's ends.
    """
    lines = np.asarray(lines, dtype=float)
    if lines.ndim != 3 or lines.shape[2] != 3 or lines.shape[1] < 2 or lines.shape[0] < 1:
        raise ValueError(f"lines: expected shape (n >= 1, L >= 2, 3), got {lines.shape}")
    n, path_len, _ = lines.shape
    if bodies is None:
        bodies = [0] * (path_len - 1) + [1]
    on_ins = np.asarray(bodies, dtype=int) == 1
    if on_ins.shape != (path_len,):
        raise ValueError(f"bodies: expected {path_len} entries, got {on_ins.shape}")
    rot, t = rigid(poses)
    n_poses = rot.shape[0]
    u = float(force) / n

    # every path point in every pose: (p, n, L, 3)
    moved = np.where(on_ins[None, None, :, None], _move(rot, t, lines), lines[None])
    c_o = np.asarray(c_o, dtype=float)
    c_i_moved = _move(rot, t, np.asarray(c_i, dtype=float))  # (p, 3)

    p_o, p_i = moved[:, :, 0], moved[:, :, -1]  # (p, n, 3)
    e_o = _unit(moved[:, :, 1] - p_o)
    e_i = _unit(moved[:, :, -2] - p_i)
    f_o = u * e_o.sum(axis=1)
    m_o = u * np.cross(p_o - c_o, e_o).sum(axis=1)
    f_i = u * e_i.sum(axis=1)
    m_i = u * np.cross(p_i - c_i_moved[:, None], e_i).sum(axis=1)
    cols = [f_o, m_o, f_i, m_i]

    if refs is not None:
        refs = np.asarray(refs, dtype=float).reshape(-1, 3)
        rb = np.zeros(len(refs), dtype=int) if ref_bodies is None else np.asarray(ref_bodies)
        if rb.shape != (len(refs),):
            raise ValueError(f"ref_bodies: expected {len(refs)} entries, got {rb.shape}")
        kc = max(j for j in range(path_len - 1) if not on_ins[j] and on_ins[j + 1])
        a_c, b_c = moved[:, :, kc], moved[:, :, kc + 1]
        e_c = _unit(b_c - a_c)
        for r, body in zip(refs, rb, strict=True):
            x = _move(rot, t, r) if body == 1 else np.broadcast_to(r, (n_poses, 3))
            cols.append(u * np.cross(a_c - x[:, None], e_c).sum(axis=1))
            cols.append(u * np.cross(b_c - x[:, None], -e_c).sum(axis=1))
    return np.concatenate(cols, axis=1)


def segment_lines(
    origin_end: np.ndarray,
    insertion_end: np.ndarray,
    n: int,
    c_o: np.ndarray | None = None,
    c_i: np.ndarray | None = None,
) -> np.ndarray:
    """n lines (n, 2, 3) between two straight-segment attachments (each (2, 3): its two ends).

    The k-th point of each segment is at arc-length fraction (k + 0.5) / n (a midpoint rule: the
    equal-area scheme on a straight line); n = 1 joins the centroids (default: the midpoints).
    A point attachment is a segment with both ends equal. The k-th origin point is joined to the
    k-th insertion point, the insertion points taken in the given order or reversed, whichever
    gives the smaller total squared length (ties keep the given order). For straight segments
    this choice does not depend on n: with x_k = s_k - 1/2 (symmetric about 0), reversed minus
    as-is costs 4 (sum_k x_k^2) (b - a).(d - c), so deciding it at every n (here) or once per
    muscle (Rust, at 64 samples) is the same map.
    """
    a, b = np.asarray(origin_end, dtype=float)
    c, d = np.asarray(insertion_end, dtype=float)
    if n == 1:
        c_o = 0.5 * (a + b) if c_o is None else np.asarray(c_o, dtype=float)
        c_i = 0.5 * (c + d) if c_i is None else np.asarray(c_i, dtype=float)
        return np.stack([c_o, c_i])[None]
    s = ((np.arange(n) + 0.5) / n)[:, None]
    p_o = a + s * (b - a)
    p_i = c + s * (d - c)
    p_rev = p_i[::-1]
    cost = np.sum((p_o - p_i) ** 2)
    if np.sum((p_o - p_rev) ** 2) < cost - 1e-12 * max(cost, 1e-300):
        p_i = p_rev
    return np.stack([p_o, p_i], axis=1)


def sweep_segments(
    origin_ends: np.ndarray,
    insertion_ends: np.ndarray,
    forces: np.ndarray,
    ns: Sequence[int],
    poses: np.ndarray | None = None,
    origin_centroids: np.ndarray | None = None,
    insertion_centroids: np.ndarray | None = None,
) -> np.ndarray:
    """Y of every muscle x line count x pose for straight-segment attachments: (m, len(ns), p, 12).

    origin_ends : (m, 2, 3) the two ends of each origin segment, metres.
    insertion_ends : (m, 2, 3) the same for the insertions; a point insertion (e.g. the centroid
        of a small point cloud fitted as a "point") has both ends equal. (m, 3) = all points.
    forces : (m,) F = PCSA * sigma (N); ns : line counts (n < 1 gives NaN, as in ``_core.sweep``);
    poses : (p, 4, 4) rigid transforms of the insertion body.
    origin_centroids, insertion_centroids : (m, 3) the means of the data points, about which the
        moments are taken and which the n = 1 line joins; default the segment midpoints (which is
        the mean of data points evenly spaced along the segment, both ends included).
    """
    oe = np.asarray(origin_ends, dtype=float)
    ie = np.asarray(insertion_ends, dtype=float)
    if ie.ndim == 2:
        ie = np.repeat(ie[:, None], 2, axis=1)
    m = len(oe)
    if oe.shape != (m, 2, 3) or ie.shape != (m, 2, 3):
        raise ValueError(f"ends: expected (m, 2, 3), got {oe.shape} and {ie.shape}")
    forces = np.asarray(forces, dtype=float)
    if forces.shape != (m,):
        raise ValueError(f"forces: expected ({m},), got {forces.shape}")
    co = oe.mean(axis=1) if origin_centroids is None else np.asarray(origin_centroids, float)
    ci = ie.mean(axis=1) if insertion_centroids is None else np.asarray(insertion_centroids, float)
    n_poses = rigid(poses)[0].shape[0]
    out = np.full((m, len(ns), n_poses, 12), np.nan)
    for j in range(m):
        for q, n in enumerate(ns):
            if n < 1:
                continue
            lines = segment_lines(oe[j], ie[j], int(n), co[j], ci[j])
            out[j, q] = generalised_force(lines, forces[j], co[j], ci[j], poses)
    return out
