"""Lines of action that cross a bone: the check that lines go around bone, not through it.

A line *crosses* a bone when its path, without the first and last :data:`END_MARGIN_M` (2 mm) of
its length at the attachments, meets the bone's surface mesh at least twice: it enters the bone
and leaves it again away from its ends (segment-triangle intersection in the Rust core,
:class:`musdisc._core.TriangleMesh`, a bounding-volume hierarchy). A single meeting is a line
that ends (or starts) inside a bone: an attachment digitised a little below the bone surface,
approached at a grazing angle; such lines *touch* the bone and are counted separately (the
stricter figure). The margins keep an attachment on its own bone's surface from counting at all.
The share of the force on crossing lines is the sum of their forces (each line's share of PCSA x
sigma) over the muscle's force.

Each bone mesh is fixed to a body; in a pose of the range of motion it moves with its body (a
rigid transform from the dataset frame as digitised), or is not checked where its body's motion
is unknown (``None``: the caller says so in its notes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from musdisc import _core
from musdisc.model import Dataset, Mesh, Muscle

__all__ = [
    "END_MARGIN_M",
    "Bone",
    "Crossings",
    "bone_meshes",
    "bone_transforms",
    "crossings",
    "hierarchy",
    "lines_in_pose",
    "summary",
    "trimmed_segments",
]

#: path length at each end of a line not checked (the attachment on its own bone), metres
END_MARGIN_M = 0.002


@dataclass(frozen=True)
class Bone:
    """A bone surface: its mesh ``name``, the ``body`` it is fixed to and its triangles."""

    name: str
    body: str
    mesh: _core.TriangleMesh


@dataclass(frozen=True)
class Crossings:
    """Which of n lines cross a bone in one pose.

    crosses : (n,) bool, the line enters and leaves a bone away from its ends; bones : for each
    line, the names of the meshes it crosses; force_share : fraction (0-1) of the muscle's force
    on crossing lines; by_bone : mesh name -> fraction of the force on lines crossing that mesh;
    touches : (n,) bool, the line meets a bone surface at all beyond the end margins (crossing,
    or ending inside a bone); touch_share : the force fraction on touching lines;
    unchecked : names of the meshes not checked in this pose (their body's motion is unknown).
    """

    crosses: np.ndarray
    bones: tuple[tuple[str, ...], ...]
    force_share: float
    by_bone: dict[str, float]
    touches: np.ndarray
    touch_share: float
    unchecked: tuple[str, ...] = ()

    @property
    def share_pct(self) -> float:
        return 100.0 * self.force_share


def bone_meshes(dataset: Dataset) -> tuple[Bone, ...]:
    """The dataset's bone meshes (the meshes of its bodies), each in a hierarchy for the check."""
    return tuple(Bone(m.name, m.body, hierarchy(m)) for m in dataset.meshes)


def hierarchy(mesh: Mesh) -> _core.TriangleMesh:
    """The triangles of ``mesh`` in a bounding-volume hierarchy (segment tests in the Rust core)."""
    return _core.TriangleMesh(
        np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        np.ascontiguousarray(mesh.faces, dtype=np.int64),
    )


def trimmed_segments(paths: np.ndarray, margin_m: float = END_MARGIN_M) -> tuple[np.ndarray, np.ndarray]:
    """The segments of ``paths : (n, L, 3)`` metres without ``margin_m`` of path length at each
    end: (a, b), each (n, L - 1, 3); a segment entirely within a margin has a == b."""
    p = np.asarray(paths, dtype=np.float64)
    seg = np.diff(p, axis=1)
    ln = np.linalg.norm(seg, axis=2)
    s0 = np.concatenate([np.zeros((len(p), 1)), np.cumsum(ln, axis=1)[:, :-1]], axis=1)
    total = s0[:, -1:] + ln[:, -1:]
    lo = np.clip(margin_m, None, total / 2)
    hi = np.clip(total - margin_m, total / 2, None)
    safe = np.where(ln > 0, ln, 1.0)
    t0 = np.clip((lo - s0) / safe, 0.0, 1.0)
    t1 = np.clip((hi - s0) / safe, 0.0, 1.0)
    t1 = np.maximum(t1, t0)
    a = p[:, :-1] + t0[..., None] * seg
    b = p[:, :-1] + t1[..., None] * seg
    return a, b


def crossings(
    paths: np.ndarray,
    bones: tuple[Bone, ...] | list[Bone],
    transforms: list[np.ndarray | None] | None = None,
    shares: np.ndarray | None = None,
    margin_m: float = END_MARGIN_M,
) -> Crossings:
    """Which lines cross a bone.

    paths : (n, L, 3) metres, the lines' path points in the pose (dataset frame);
    transforms : for each bone, the (4, 4) rigid transform taking it from the dataset as digitised
    into the pose, or None not to check it (default: every bone as digitised);
    shares : (n,) each line's force factor (``Muscle.line_shares``; default equal).
    """
    p = np.asarray(paths, dtype=np.float64)
    n = len(p)
    w = np.ones(n) if shares is None else np.asarray(shares, dtype=np.float64)
    w = w / w.sum() if w.sum() > 0 else w
    a, b = trimmed_segments(p, margin_m)
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    per_line = (p.shape[1] - 1) if p.ndim == 3 else 0
    xs: list[np.ndarray | None] = list(transforms) if transforms is not None else [np.eye(4)] * len(bones)
    crossed: list[list[str]] = [[] for _ in range(n)]
    touches = np.zeros(n, dtype=bool)
    by_bone, unchecked = {}, []
    for bone, x in zip(bones, xs, strict=True):
        if x is None:
            unchecked.append(bone.name)
            continue
        xi = np.linalg.inv(np.asarray(x, dtype=np.float64))
        la = np.ascontiguousarray(a @ xi[:3, :3].T + xi[:3, 3])
        lb = np.ascontiguousarray(b @ xi[:3, :3].T + xi[:3, 3])
        counts, _ = bone.mesh.segment_hits(la, lb)
        h = np.asarray(counts, dtype=np.int64).reshape(n, per_line).sum(axis=1)
        touches |= h >= 1
        hit = h >= 2
        for k in np.flatnonzero(hit):
            crossed[k].append(bone.name)
        by_bone[bone.name] = float(w[hit].sum())
    crosses = np.array([bool(c) for c in crossed], dtype=bool)
    return Crossings(
        crosses=crosses,
        bones=tuple(tuple(c) for c in crossed),
        force_share=float(w[crosses].sum()),
        by_bone=by_bone,
        touches=touches,
        touch_share=float(w[touches].sum()),
        unchecked=tuple(unchecked),
    )


def lines_in_pose(lines: np.ndarray, sides: list[str], pose: np.ndarray | None) -> np.ndarray:
    """``lines : (n, L, 3)`` metres as digitised, with the path points on the insertion side
    (``sides[j] == "insertion"``) moved by the rigid transform ``pose : (4, 4)`` (None: as they are)."""
    p = np.array(lines, dtype=np.float64)
    if pose is None:
        return p
    x = np.asarray(pose, dtype=np.float64)
    for j, side in enumerate(sides):
        if side == "insertion":
            p[:, j] = p[:, j] @ x[:3, :3].T + x[:3, 3]
    return p


def summary(c: Crossings) -> dict:
    """The JSON-ready figures of one check: percentages of the muscle's force."""
    return {
        "pct": round(c.share_pct, 9),
        "touch_pct": round(100.0 * c.touch_share, 9),
        "by_bone_pct": {k: round(100.0 * v, 9) for k, v in c.by_bone.items()},
        "unchecked": list(c.unchecked),
    }


def bone_transforms(
    link, m: Muscle, bones, qs: np.ndarray, notes: list[str] | None = None
) -> list[np.ndarray | None]:
    """For each bone, its (p, 4, 4) transforms into the model poses ``qs`` (p, n_coordinates) in
    the frame of the muscle's origin body (the dataset frame), or None when its body is not in
    the kinematic model (noted once in ``notes``). ``link``: a
    :class:`musdisc.multibody.rom.KinematicLink`."""
    o, _ = link.muscle_bodies(m)
    names = link.km.body_names
    x = link.km.body_transforms(np.atleast_2d(qs))
    x_o = x[:, names.index(o)]
    out: list[np.ndarray | None] = []
    for b in bones:
        mb = link.body_map.get(b.body, b.body)
        if mb not in names:
            note = (
                f"bone mesh {b.name} (body {b.body}): the body is not in the kinematic model "
                f"{link.km.source}, so it is not checked over the range of motion"
            )
            if notes is not None and note not in notes:
                notes.append(note)
            out.append(None)
            continue
        x_ob = np.linalg.inv(x_o) @ x[:, names.index(mb)]
        out.append(link.x_db[o] @ x_ob @ np.linalg.inv(link.x_db[mb]))
    return out
