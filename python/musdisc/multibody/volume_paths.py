"""Lines of action through the muscle's own volume: each line's path as the segmented muscle holds it.

A muscle whose manifest gives its volume as a closed surface (``volume_mesh``) has, at the pose
as digitised, a shape the chapter's straight lines ignore: gluteus maximus runs round the
greater trochanter, over gluteus medius, to the iliotibial tract, so its straight lines run
through the pelvis and femur and pass medial to the hip instead of lateral to it. This module
gives every line a path through that volume and, on it, via points fixed to the two bones:

1. **The field** (:class:`MuscleVolume`): the surface is voxelised (:data:`PITCH_M`) and a
   harmonic field solved in it (Laplace's equation, 0 on the voxels nearest the origin areas, 1
   on those nearest the insertion areas, no flux through the muscle's surface): the standard
   construction of fibre directions in a muscle volume (Choi & Blemker 2013, PLoS ONE 8:e77576).
   Its streamlines fill the volume from origin to insertion and keep the muscle's spread.
2. **A line's path** (:meth:`MuscleVolume.paths`): the streamline from the line's origin and the
   one (backwards) from its insertion, both sampled at the same :data:`LEVELS` values of the
   field and blended (the origin's near the origin, the insertion's near the insertion, a
   smoothstep in between), ends at the line's own attachment points. A streamline starts at the
   voxel nearest its attachment point, or, where the chord to that voxel passes through the
   attachment's bone (an attachment digitised on a bone face the segmented muscle does not
   cover), at the nearest voxel its chord reaches without crossing the bone (:data:`REACH_M`).
3. **Its via points** (:meth:`MuscleVolume.vias`): the path passes from the origin bone to the
   insertion bone where the nearer bone surface changes (bone meshes of the two bodies). The
   tissue over each bone moves with it; across the joint the muscle slides, so a free span of
   ``gap`` metres (:data:`GAP_M`) centred there has no via point. On each side of the span the
   path is pulled straight (string pulling): from the attachment, the farthest point of the
   path whose chord meets that side's bones no more often than the path itself does, and so on
   to the span's end; those corners are the via points, fixed to that side's body. Every line of
   the muscle gets the same number of points on each side (the most any line needs, at least
   :data:`VIAS_PER_SIDE`; a line with fewer corners gets extra points on its longest chords,
   which leaves its path as it is), an ordinary OpenSim path.

Segments within one bone's body never move relative to it, and at the pose as digitised they
lie inside the muscle, outside the bones; only the free span changes with the joint's angles,
and the wrap surfaces of :mod:`musdisc.multibody.routing` take it round the bone where it would
cut through. The routing tries the volume paths where the chapter's lines leave force through
bone, and keeps them if they leave no more.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from musdisc import _core
from musdisc.discretise.crossing import END_MARGIN_M, hierarchy
from musdisc.errors import InputError
from musdisc.model import Mesh, Muscle

__all__ = ["GAP_M", "LEVELS", "PITCH_M", "VIAS_PER_SIDE", "MuscleVolume", "VolumePathError"]

#: voxel size of the muscle volume (m)
PITCH_M = 0.002
#: field values at which each path is sampled (0 at the origin, 1 at the insertion)
LEVELS = 120
#: via points per line on each bone, at least (the free span's end among them)
VIAS_PER_SIDE = 1
#: the free span across the joint (m), centred where the path passes from one bone to the other
#: (README, "Volume paths": gluteus maximus' and medius' moment arms for 60-140 mm)
GAP_M = 0.10
#: the harmonic field's conjugate-gradient tolerance (relative residual; 1e-6 moves the LHDL via
#: points by under 3 um from 1e-10's)
FIELD_RTOL = 1e-6
#: which bone a voxel is nearer is decided from the bone vertices within this much (m) of the
#: muscle's bounding box (exact wherever either bone is nearer than that)
NEAR_BONE_M = 0.06
#: streamline step (m) and the most steps (a path of 2 m)
STEP_M = 0.002
MAX_STEPS = 1000
#: the field's ends: a streamline stops once it reaches them
END_U = 0.005
#: an attachment's path enters the muscle at a voxel at most this much (m) farther than the
#: nearest one, the nearest of the :data:`MAX_STARTS` nearest whose chord keeps off the bone
REACH_M = 0.03
MAX_STARTS = 400
#: candidate starts tested at a time (the search stops at the first block with a clear chord)
START_BLOCK = 40


class VolumePathError(InputError):
    """A muscle's volume cannot give its lines paths (no voxels, attachments not joined)."""


@dataclass
class MuscleVolume:
    """The voxelised volume of one muscle and its harmonic field (see the module docstring).

    ``inside`` (nx, ny, nz) bool, voxel (i, j, k) centred at ``corner + pitch * (i, j, k)``
    (dataset frame, metres); ``u`` the field on the grid (outside the muscle: the nearest inside
    voxel's value); ``grad`` (3, nx, ny, nz) its gradient (1/m). Which bone is nearer is found
    where it is asked for (:meth:`insertion_side_at`; :attr:`insertion_side` on the whole grid).
    The streamlines and the string pulling run in the Rust core (``musdisc._core.VoxelField``,
    ``pull_straight``)."""

    muscle: str
    source: str
    pitch: float
    corner: np.ndarray
    inside: np.ndarray
    u: np.ndarray
    grad: np.ndarray
    gap: float = GAP_M
    #: the farthest origin and insertion points from the muscle's voxels (m)
    reach_m: tuple[float, float] = (0.0, 0.0)
    vias_per_side: int = VIAS_PER_SIDE
    #: the hierarchies of the origin body's and the insertion body's bone meshes
    _bones: tuple = field(default=((), ()), repr=False)
    _centres: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    _tree: object = field(default=None, repr=False)
    _lines: dict = field(default_factory=dict, repr=False)
    _starts: dict = field(default_factory=dict, repr=False)
    _corners: dict = field(default_factory=dict, repr=False)
    #: the field in the Rust core (streamlines)
    _field: _core.VoxelField = field(default=None, repr=False)  # type: ignore[assignment]
    #: (nx * ny * nz,) int: the inside voxel (row of ``_centres``) nearest each grid voxel
    _voxel: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    #: the KD trees of the origin body's and the insertion body's bone vertices near the muscle
    _vertex_trees: tuple = field(default=(), repr=False)
    #: per inside voxel: 1 the insertion body's bones are nearer, 0 the origin's, -1 not yet known
    _side: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def build(
        cls,
        mesh: Mesh,
        muscle: Muscle,
        origin_bones: list[Mesh],
        insertion_bones: list[Mesh],
        *,
        pitch: float = PITCH_M,
        gap: float = GAP_M,
        hierarchies: dict | None = None,
    ) -> MuscleVolume:
        """The field of ``muscle`` in its closed surface ``mesh`` (dataset frame, metres).

        origin_bones, insertion_bones : the bone meshes of the origin and insertion bodies, at
        the pose as digitised (dataset frame, metres); hierarchies : ``id(bone mesh)`` -> its
        ``_core.TriangleMesh``, where already built."""
        import trimesh

        where = f"muscle {muscle.name!r}, volume_mesh {mesh.source or mesh.name}"
        tm = trimesh.Trimesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), process=True)
        grid_vox = tm.voxelized(pitch)
        if grid_vox is None:
            raise VolumePathError(f"{where}: the surface cannot be voxelised; give a closed surface")
        vox = grid_vox.fill()
        inside = np.asarray(vox.matrix, bool).copy()
        corner = np.asarray(vox.transform, float)[:3, 3].copy()
        return cls.from_voxels(
            inside,
            corner,
            pitch,
            muscle,
            origin_bones,
            insertion_bones,
            where=where,
            source=mesh.source or mesh.name,
            gap=gap,
            hierarchies=hierarchies,
        )

    @classmethod
    def from_voxels(
        cls,
        inside: np.ndarray,
        corner: np.ndarray,
        pitch: float,
        muscle: Muscle,
        origin_bones: list[Mesh],
        insertion_bones: list[Mesh],
        *,
        where: str = "",
        source: str = "voxels",
        gap: float = GAP_M,
        hierarchies: dict | None = None,
    ) -> MuscleVolume:
        """The field of ``muscle`` in the voxels ``inside`` (nx, ny, nz) bool, voxel (i, j, k)
        centred at ``corner + pitch * (i, j, k)`` (dataset frame, metres); see :meth:`build`."""
        from scipy import ndimage
        from scipy.spatial import KDTree

        where = where or f"muscle {muscle.name!r}, volume {source}"
        if not origin_bones or not insertion_bones:
            raise VolumePathError(
                f"{where}: volume paths need bone meshes of both the origin and the insertion body"
            )
        inside = np.asarray(inside, bool)
        corner = np.asarray(corner, float)
        idx = np.argwhere(inside)
        if len(idx) < 8:
            raise VolumePathError(
                f"{where}: the surface holds {len(idx)} voxels of {1e3 * pitch:.0f} mm; give the "
                "muscle's closed surface (in the dataset's units)"
            )
        centres = corner + pitch * idx
        tree = KDTree(centres)
        o_pts = np.vstack([np.asarray(a.points, float) for a in muscle.origins])
        i_pts = np.vstack([np.asarray(a.points, float) for a in muscle.insertions])
        z0, z1 = _zone(tree, o_pts, pitch), _zone(tree, i_pts, pitch)
        both = np.intersect1d(z0, z1)
        if len(both):
            raise VolumePathError(
                f"{where}: the voxels nearest the origin and the insertion areas overlap "
                f"({len(both)} voxels); the surface does not reach from one to the other"
            )
        u = _harmonic(inside, idx, z0, z1, where)
        grid = np.full(inside.shape, np.nan)
        grid[tuple(idx.T)] = u
        edt = ndimage.distance_transform_edt(~inside, return_indices=True)
        near = np.asarray(edt[1])  # type: ignore[index]
        filled = grid[tuple(near)]
        grad = np.stack(list(np.gradient(filled, pitch)), axis=0)
        near_flat = np.ravel_multi_index(tuple(near), inside.shape).astype(np.int64)
        values = np.ascontiguousarray(np.concatenate([filled[..., None], np.moveaxis(grad, 0, -1)], -1))
        lin = np.full(inside.size, -1, np.int64)
        lin[np.ravel_multi_index(tuple(idx.T), inside.shape)] = np.arange(len(idx))
        # the bone vertices within NEAR_BONE_M of the muscle's box (all, if none is)
        lo, hi = centres.min(axis=0) - NEAR_BONE_M, centres.max(axis=0) + NEAR_BONE_M

        def vertex_tree(side: list[Mesh]) -> KDTree:
            v = np.vstack([b.vertices for b in side])
            inner = v[((v >= lo) & (v <= hi)).all(axis=1)]
            return KDTree(inner if len(inner) else v)

        built = hierarchies or {}
        hier = tuple(
            tuple(built.get(id(b)) or hierarchy(b) for b in side) for side in (origin_bones, insertion_bones)
        )
        return cls(
            muscle.name,
            source,
            pitch,
            corner,
            inside,
            filled,
            grad,
            gap=gap,
            reach_m=(float(tree.query(o_pts)[0].max()), float(tree.query(i_pts)[0].max())),
            _bones=hier,
            _centres=centres,
            _tree=tree,
            _field=_core.VoxelField(values, inside, near_flat.reshape(inside.shape), corner, pitch),
            _voxel=lin[near_flat.ravel()],
            _vertex_trees=(vertex_tree(origin_bones), vertex_tree(insertion_bones)),
            _side=np.full(len(idx), -1, np.int8),
        )

    # -- sampling ---------------------------------------------------------------------------
    def _index(self, p: np.ndarray) -> np.ndarray:
        i = np.rint((p - self.corner) / self.pitch).astype(np.int64)
        return np.clip(i, 0, np.array(self.inside.shape) - 1)

    def insertion_side_at(self, p: np.ndarray) -> np.ndarray:
        """Whether the insertion body's bones are nearer than the origin body's at points ``p``
        (k, 3), metres (at the nearest voxel; outside the muscle: its nearest inside voxel's,
        from the bone vertices near the muscle): (k,) bool. Found where asked, kept per voxel."""
        k = self._index(np.asarray(p, float).reshape(-1, 3))
        v = self._voxel[np.ravel_multi_index(tuple(k.T), self.inside.shape)]
        todo = np.unique(v[self._side[v] < 0])
        if len(todo):
            c = self._centres[todo]
            d_o = self._vertex_trees[0].query(c, workers=-1)[0]  # type: ignore[attr-defined]
            d_i = self._vertex_trees[1].query(c, workers=-1)[0]  # type: ignore[attr-defined]
            self._side[todo] = d_i < d_o
        return self._side[v] == 1

    @property
    def insertion_side(self) -> np.ndarray:
        """:meth:`insertion_side_at` on the whole grid: (nx, ny, nz) bool."""
        g = self.corner + self.pitch * np.argwhere(np.ones(self.inside.shape, bool))
        return self.insertion_side_at(g).reshape(self.inside.shape)

    def _trace(self, starts: np.ndarray, sign: float) -> np.ndarray:
        """Streamlines from voxel centres ``starts`` (k, 3), up the field (sign 1) or down it
        (-1), sampled at the field values of :func:`levels`: (k, LEVELS, 3) (the Rust core)."""
        return np.asarray(
            self._field.trace(
                np.ascontiguousarray(starts, dtype=np.float64),
                float(sign),
                step_m=STEP_M,
                max_steps=MAX_STEPS,
                end_u=END_U,
                levels=LEVELS,
            )
        )

    def _start(self, ends: np.ndarray, bones: tuple) -> np.ndarray:
        """For each attachment point of ``ends`` (k, 3), the voxel its path enters the muscle at:
        the nearest voxel, or where its chord from the point meets ``bones``, the nearest of the
        :data:`MAX_STARTS` nearest (at most :data:`REACH_M` farther) whose chord meets them least
        often (an attachment on a bone face the segmented muscle does not cover reaches the
        muscle round the bone, not through it)."""
        tree = self._tree
        d, near = tree.query(ends)  # type: ignore[attr-defined]
        out = np.asarray(near, np.int64).copy()
        if not bones:
            return out
        bad = np.flatnonzero(_hits(ends, self._centres[out], bones) > 0)
        if not len(bad):
            return out
        dk, cand = tree.query(ends[bad], k=min(MAX_STARTS, len(self._centres)))  # type: ignore[attr-defined]
        dk, cand = np.atleast_2d(dk), np.atleast_2d(np.asarray(cand, np.int64))
        # the nearest of the fewest meetings, within REACH_M of the nearest (cand is sorted):
        # tested a block of candidates at a time, until a chord that meets no bone is found
        reach = dk <= dk[:, :1] + REACH_M
        hits = np.full(cand.shape, np.iinfo(np.int64).max)
        todo = np.arange(len(bad))
        for c in range(0, cand.shape[1], START_BLOCK):
            cols = slice(c, c + START_BLOCK)
            todo = todo[reach[todo, c]]
            if not len(todo):
                break
            block = cand[todo, cols]
            e = np.repeat(ends[bad][todo], block.shape[1], axis=0)
            h = _hits(e, self._centres[block.ravel()], bones).reshape(block.shape)
            hits[todo, cols] = np.where(reach[todo, cols], h, hits[todo, cols])
            todo = todo[(hits[todo, cols] > 0).all(axis=1)]
        out[bad] = cand[np.arange(len(bad)), np.argmin(hits, axis=1)]
        return out

    def _streamlines(self, ends: np.ndarray, sign: float) -> np.ndarray:
        """The streamline from the voxel each of ``ends`` (k, 3) enters the muscle at
        (:meth:`_start`), cached by voxel."""
        keys = [(sign, e.tobytes()) for e in np.ascontiguousarray(ends, dtype=np.float64)]
        new = [j for j, key in enumerate(keys) if key not in self._starts]
        if new:
            found = self._start(ends[new], self._bones[0 if sign > 0 else 1])
            for j, v in zip(new, found, strict=True):
                self._starts[keys[j]] = int(v)
        k = np.array([self._starts[key] for key in keys], np.int64)
        todo = sorted({int(v) for v in k} - {v for (s, v) in self._lines if s == sign})
        if todo:
            traced = self._trace(self._centres[todo], sign)
            for v, line in zip(todo, traced, strict=True):
                self._lines[(sign, v)] = line
        return np.stack([self._lines[(sign, int(v))] for v in k])

    def paths(self, lines: np.ndarray) -> np.ndarray:
        """Each line's path through the muscle: (n, LEVELS, 3) float64, metres, from the line's
        origin ``lines[:, 0]`` to its insertion ``lines[:, -1]`` (dataset frame)."""
        o, i = lines[:, 0], lines[:, -1]
        a = self._streamlines(o, 1.0)
        b = self._streamlines(i, -1.0)
        t = levels()
        w = (3 * t**2 - 2 * t**3)[None, :, None]
        p = (1 - w) * a + w * b
        p[:, 0], p[:, -1] = o, i
        return p

    def vias(self, lines: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """The lines (n, L, 3), dataset frame, metres (only their first and last points are
        used) with their via points on each bone (see the module docstring): (n, 2 + 2 K, 3),
        and the side of each point ("origin" or "insertion"). K is :attr:`vias_per_side`, or
        more where a line's path on one bone needs more straight chords to stay off it. Each
        line's corners are kept (by its end points) for later calls."""
        lines = np.asarray(lines, dtype=np.float64)
        keys = [(ln[0].tobytes(), ln[-1].tobytes()) for ln in lines]
        new = sorted({j for j, key in enumerate(keys) if key not in self._corners})
        if new:
            found = self._pulled_lines(lines[new])
            for j, a, b in zip(new, *found, strict=True):
                self._corners[keys[j]] = (a, b)
        sides = [[self._corners[key][0] for key in keys], [self._corners[key][1] for key in keys]]
        n = len(lines)
        k = max(self.vias_per_side, *(len(c) - 1 for c in sides[0] + sides[1]))
        out = np.empty((n, 2 + 2 * k, 3))
        for j in range(n):
            out[j, : k + 1] = _padded(sides[0][j], k + 1)
            out[j, k + 1 :] = _padded(sides[1][j], k + 1)
        return out, ["origin"] * (k + 1) + ["insertion"] * (k + 1)

    def _pulled_lines(self, lines: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The corners of each line's path on the origin's side and on the insertion's (see
        :meth:`vias`), each from the attachment to the free span's end, in path order."""
        p = self.paths(lines)
        n, m, _ = p.shape
        seg = np.linalg.norm(np.diff(p, axis=1), axis=2)
        s = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)
        total = s[:, -1]
        ins = self.insertion_side_at(p.reshape(-1, 3)).reshape(n, m)
        ins[:, 0], ins[:, -1] = False, True
        first = np.argmax(ins, axis=1)
        switch = s[np.arange(n), first]
        # the free span's ends, on the path, at least 1 mm from either attachment
        sa = np.clip(switch - self.gap / 2, 1e-3, None)
        sb = np.clip(switch + self.gap / 2, None, total - 1e-3)
        sb = np.maximum(sb, sa)
        dense: list[list[np.ndarray]] = [[], []]
        for j in range(n):
            for side, (lo, hi) in enumerate(((0.0, sa[j]), (sb[j], total[j]))):
                keep = (s[j] > lo) & (s[j] < hi)
                a = np.array([np.interp(lo, s[j], p[j, :, c]) for c in range(3)])
                b = np.array([np.interp(hi, s[j], p[j, :, c]) for c in range(3)])
                d = np.vstack([a, p[j][keep], b])
                if side == 0:
                    d[0] = lines[j, 0]
                    dense[0].append(d)
                else:
                    d[-1] = lines[j, -1]
                    dense[1].append(d[::-1])
        return _pulled(dense[0], self._bones[0]), [q[::-1] for q in _pulled(dense[1], self._bones[1])]


def _pulled(dense: list[np.ndarray], bones: tuple) -> list[np.ndarray]:
    """Each polyline of ``dense`` ((m_j, 3) each) from its first point (an attachment) to its last,
    pulled straight: from each kept point the farthest point of the polyline whose chord meets
    the bones no more often than the polyline does between them (the chord stays off a bone the
    path keeps off; chords from the attachment without its end margin). (g_j, 3) each, the
    polyline's first and last points among them (the Rust core, in parallel)."""
    if not dense:
        return []
    polylines = [np.ascontiguousarray(d, dtype=np.float64) for d in dense]
    kept = _core.pull_straight(polylines, list(bones), margin_m=END_MARGIN_M)
    return [d[k] for d, k in zip(dense, kept, strict=True)]


def _meetings(a: np.ndarray, b: np.ndarray, bones: tuple) -> np.ndarray:
    """How often each segment ``a`` (k, 3) -> ``b`` (k, 3) meets ``bones``: (k,) int."""
    start = np.ascontiguousarray(a, dtype=np.float64)
    end = np.ascontiguousarray(b, dtype=np.float64)
    hits = np.zeros(len(a), np.int64)
    for bone in bones:
        h, _ = bone.segment_hits(start, end)
        hits += np.asarray(h, np.int64)
    return hits


def _trim(a: np.ndarray, b: np.ndarray, margin: float = END_MARGIN_M) -> np.ndarray:
    """``a`` (k, 3) moved ``margin`` metres towards ``b`` (k, 3) (the attachment's end margin of
    the check in :mod:`musdisc.discretise.crossing`), at most half way."""
    d = b - a
    ln = np.linalg.norm(d, axis=-1, keepdims=True)
    return a + d * np.minimum(margin / np.maximum(ln, 1e-300), 0.5)


def _hits(a: np.ndarray, b: np.ndarray, bones: tuple) -> np.ndarray:
    """How often each chord from attachment points ``a`` (k, 3) to ``b`` (k, 3) meets ``bones``,
    without the attachment's end margin: (k,) int."""
    return _meetings(_trim(a, b), b, bones)


def _padded(pts: np.ndarray, count: int) -> np.ndarray:
    """The polyline ``pts`` (g, 3) with points added on its longest chords (which leaves its
    shape as it is) until it has ``count`` points."""
    if len(pts) >= count:
        return np.asarray(pts)
    p = [q for q in pts]
    ln = [float(np.linalg.norm(p[t + 1] - p[t])) for t in range(len(p) - 1)]
    while len(p) < count:
        t = int(np.argmax(ln))
        p.insert(t + 1, 0.5 * (p[t] + p[t + 1]))
        ln[t : t + 1] = [float(np.linalg.norm(p[t + 1] - p[t])), float(np.linalg.norm(p[t + 2] - p[t + 1]))]
    return np.asarray(p)


def levels() -> np.ndarray:
    """The field values at which every path is sampled: (LEVELS,) from 0 to 1."""
    return np.linspace(0.0, 1.0, LEVELS)


def _zone(tree, pts: np.ndarray, pitch: float) -> np.ndarray:
    """The voxels nearest each attachment point (within 0.75 voxel of the nearest)."""
    d, _ = tree.query(pts)
    found: set[int] = set()
    for p, dm in zip(pts, d, strict=True):
        found.update(tree.query_ball_point(p, dm + 0.75 * pitch))
    return np.array(sorted(found), dtype=np.int64)


def _harmonic(inside: np.ndarray, idx: np.ndarray, z0: np.ndarray, z1: np.ndarray, where: str) -> np.ndarray:
    """Laplace's equation on the voxels (6-neighbour graph Laplacian), 0 on z0, 1 on z1."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl
    from scipy.sparse import csgraph

    n = len(idx)
    lin = -np.ones(inside.shape, np.int64)
    lin[tuple(idx.T)] = np.arange(n)
    rows, cols = [], []
    shape = np.array(inside.shape)
    for axis in range(3):
        for step in (-1, 1):
            nb = idx.copy()
            nb[:, axis] += step
            ok = ((nb >= 0) & (nb < shape)).all(axis=1)
            j = np.full(n, -1, np.int64)
            j[ok] = lin[tuple(nb[ok].T)]
            rows.append(np.flatnonzero(j >= 0))
            cols.append(j[j >= 0])
    r, c = np.concatenate(rows), np.concatenate(cols)
    adj = sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(n, n))
    # voxels joined to neither end get no field; the two ends must be joined
    _, label = csgraph.connected_components(adj, directed=False)
    if not np.isin(label[z0], label[z1]).any():
        raise VolumePathError(
            f"{where}: the voxels nearest the origin areas and those nearest the insertion areas "
            "are not joined inside the surface; give a closed surface of the whole muscle"
        )
    fixed = np.full(n, np.nan)
    fixed[z0], fixed[z1] = 0.0, 1.0
    keep = np.isin(label, label[z1]) & np.isin(label, label[z0])
    free = np.isnan(fixed) & keep
    lap = sp.csr_matrix(sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj)
    lff = lap[free][:, free]
    known = ~np.isnan(fixed)
    rhs = -(lap[free][:, known] @ fixed[known])
    # a start from the shortest-path ratio of the two ends, then conjugate gradients
    w = adj.multiply(1.0)
    d0 = csgraph.dijkstra(w, indices=z0, min_only=True)[free]
    d1 = csgraph.dijkstra(w, indices=z1, min_only=True)[free]
    x0 = d0 / np.maximum(d0 + d1, 1e-30)
    pre = sp.diags(1.0 / np.maximum(lff.diagonal(), 1.0))
    sol, info = spl.cg(lff, rhs, x0=x0, M=pre, rtol=FIELD_RTOL, maxiter=20000)
    if info != 0:
        raise VolumePathError(f"{where}: the field did not converge ({info} iterations)")
    u = np.where(np.isnan(fixed), 0.5, fixed)
    u[free] = sol
    return np.clip(u, 0.0, 1.0)
