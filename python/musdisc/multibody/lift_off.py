"""Lift-off points: a via point per line, fixed to the bone a routed line still cuts, that takes
the line around that bone (:data:`musdisc.multibody.routing.LIFT_OFF`).

The wrap surfaces and volume paths of :mod:`musdisc.multibody.routing` are fitted to a muscle's
probe lines; a few lines of the full representation can still cut a bone where no surface can be
put without enclosing an attachment (LHDL gluteus medius: four of its 114 lines cut the greater
trochanter 3-16 mm before their insertion on it). For each such line (:meth:`LiftOff.points`):

1. its routed path is checked at every lift-off pose (the ROM study's poses and
   :data:`~musdisc.multibody.routing.LIFT_ANGLES` angles across each of its coordinates' range in
   the model, :func:`~musdisc.multibody.routing.probe_poses`) for segments that enter and leave a bone
   (:mod:`musdisc.discretise.crossing`); each crossing is assigned to the path segment (between
   two of the line's own points, wrap arcs included) nearest the middle of its inside stretch;
2. a via point fixed to the crossed bone's body is put into that segment: at the bone vertex
   nearest the crossings' mean middle point (in the bone's frame), moved out along the bone's
   outward vertex normal (:func:`vertex_normals`) by the first clearance of :data:`CLEARANCES_M`
   that leaves the line off every bone in every lift-off pose (else the one leaving it in the
   fewest poses, said in the notes); all clearances are checked in one batch;
3. every other line of the muscle gets a point in the same place of its path (the lines of one
   muscle share their bodies point by point), :data:`NEUTRAL_M` from the segment's end on that
   body along the segment as digitised: its path moves by less than that;
4. the lifted lines are checked again with every slot's point, and those that still cut bone
   get points where they do (:data:`ROUNDS`).

The check samples the poses: a contact narrower than their spacing can slip through.

A via point fixed to one bone is an ordinary OpenSim PathPoint, so the lifted lines export as
they are computed. Lines are remembered by their points, so the same lines are lifted once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from musdisc.discretise.crossing import END_MARGIN_M, Bone, trimmed_segments

__all__ = ["CLEARANCES_M", "NEUTRAL_M", "LiftOff", "vertex_normals"]

#: clearances (m) tried, in this order, between the bone vertex nearest a crossing and the point
CLEARANCES_M = (0.002, 0.004, 0.008, 0.016)
#: the wrap arcs' sampling step (m) in the check, the crossing check's (a coarser one, 4 mm, left
#: a line grazing the LHDL femur where the 2 mm check finds it)
ARC_STEP_M = 0.002
#: rounds of checking the lines with their points and lifting those that still cut bone
ROUNDS = 3
#: a line that needs no lift-off point gets its slot's point this far (m) from the segment's end
#: (1 micrometre: 0.1 mm moved a grazing gluteus medius line onto the LHDL femur)
NEUTRAL_M = 1e-6


@dataclass
class LiftOff:
    """The lift-off points of one routed muscle (see the module docstring).

    link : the dataset's :class:`~musdisc.multibody.rom.DatasetLink`; muscle : the routed muscle
    (:func:`~musdisc.multibody.routing.routed_muscle`); surfaces : its wrap surfaces in path
    order; bones : the dataset's bone meshes, ``vertices`` their vertices (dataset frame, m) and
    ``faces`` their triangles; poses : (p, dof) the poses checked, radians / metres."""

    link: Any
    muscle: Any
    surfaces: list
    bones: tuple[Bone, ...]
    vertices: tuple[np.ndarray, ...]
    poses: np.ndarray
    #: the bones' triangles (as ``vertices``; their outward vertex normals are computed where
    #: a point is placed, :func:`vertex_normals`)
    faces: tuple[np.ndarray, ...] = ()
    #: each line's lift-off points by its points' bytes: ({(segment, side): point (3,)}, whether
    #: it still cuts bone)
    _memo: dict = field(default_factory=dict, repr=False)
    #: what the lifting found, one line each (the routing's notes take them)
    notes: list[str] = field(default_factory=list)
    _frames: tuple | None = field(default=None, repr=False)
    _normals: dict = field(default_factory=dict, repr=False)

    def points(self, lines: np.ndarray, sides: list[str] | None) -> tuple[np.ndarray, list[str] | None]:
        """The lines (n, L, 3), dataset frame, metres, with ``sides`` (each point's "origin" or
        "insertion", or None: from the muscle's areas) with a point in every slot some line
        needs: (n, L + s, 3) and their sides. Without any slot, the lines and sides as given.
        Lines are remembered by their points: the same lines keep their points in later calls."""
        lines = np.asarray(lines, dtype=np.float64)
        given = sides
        sides, found = self._found(lines, sides)
        lifts = [lift for lift, _ in found]
        slots = _slots(lifts)
        if not slots:
            return lines, given
        return _with_slots(lines, sides, slots, lifts)

    def still_crossing(self, lines: np.ndarray, sides: list[str] | None) -> np.ndarray:
        """(n,) bool: the lines (as :meth:`points` takes them) that cut bone in some lift-off pose
        even with their lift-off points (or without any: those that need none cut no bone)."""
        return np.array([still for _, still in self._found(np.asarray(lines, dtype=np.float64), sides)[1]])

    def _found(self, lines: np.ndarray, sides: list[str] | None) -> tuple[list[str], list[tuple[dict, bool]]]:
        """The sides (the muscle's when None) and each line's (lift-off points, still crossing),
        worked out once per line."""
        from musdisc.discretise.lines import via_bodies

        sides = list(sides) if sides is not None else ["origin", *via_bodies(self.muscle), "insertion"]
        keys = [ln.tobytes() + "/".join(sides).encode() for ln in lines]
        new = sorted({j for j, key in enumerate(keys) if key not in self._memo})
        if new:
            lifts, left = self._lifted(lines[new], sides)
            for j, (k, lift) in zip(new, enumerate(lifts), strict=True):
                self._memo[keys[j]] = (lift, k in left)
        return sides, [self._memo[key] for key in keys]

    # -----------------------------------------------------------------------------------------

    def _model(self, lines: np.ndarray, sides: list[str]):
        from musdisc.multibody.routing import routed_model

        local, bodies = self.link.lines_in_body_frames(self.muscle, lines, sides)
        specs = [(f"lift_{k}", local[k], list(bodies), self.surfaces) for k in range(len(lines))]
        return routed_model(self.link, specs), local, bodies

    def _crossings(self, lines: np.ndarray, sides: list[str]) -> list[list[tuple[int, int, int, np.ndarray]]]:
        """For each line, its crossings over the probe poses: (pose, crossed bone's index,
        segment, middle point in that bone's frame). All poses in one batch: the paths of every
        line at every pose (wrap arcs sampled), each bone's meetings in one call."""
        from musdisc import _core
        from musdisc.multibody.routing import padded, sample_wrap_arcs_many

        km, local, bodies = self._model(lines, sides)
        n, p = len(lines), len(self.poses)
        qs = np.asarray(self.poses, dtype=np.float64)
        xb = km.body_transforms(qs)  # (p, B, 4, 4)
        b_of, pts, off = _core.path_points_many(km.core, list(range(n)), qs)
        pts = np.asarray(pts)
        index = {b: k for k, b in enumerate(km.body_names)}
        # every pose's paths (pose after pose, line after line) sampled in one call
        raw: list[tuple[Sequence[int] | np.ndarray, np.ndarray]] = [
            (b_of[off[g] : off[g + 1]], pts[off[g] : off[g + 1]]) for g in range(p * n)
        ]
        pose_of = np.repeat(np.arange(p), n)
        paths = sample_wrap_arcs_many(raw, xb, self.surfaces, index, step_m=ARC_STEP_M, pose_of=pose_of)
        # (p * n, S, 3), each path repeating its last point
        a, b = trimmed_segments(padded(paths), END_MARGIN_M)
        seg_n = a.shape[1]
        # only the segments of some length go to the test (the padding and the end margins do not)
        live = np.flatnonzero(np.any(a != b, axis=2).reshape(-1))
        xs, inverse = self._bone_frames()
        bi = [index[x] for x in bodies]
        out: list[list] = [[] for _ in range(n)]
        for k, bone in enumerate(self.bones):
            xi, xg = inverse[k], xs[k]  # (p, 4, 4) each, or None: the bone's body is not the model's
            if xi is None or xg is None:
                continue
            # ground -> the bone's frame, pose by pose: (p, n * S', 3)
            rt = xi[:, :3, :3].transpose(0, 2, 1)
            la = a.reshape(p, -1, 3) @ rt + xi[:, None, :3, 3]
            lb = b.reshape(p, -1, 3) @ rt + xi[:, None, :3, 3]
            la, lb = la.reshape(-1, 3), lb.reshape(-1, 3)
            live_counts, t = bone.mesh.segment_hits(
                np.ascontiguousarray(la[live]), np.ascontiguousarray(lb[live])
            )
            counts = np.zeros(len(la), dtype=np.int64)
            counts[live] = np.asarray(live_counts, dtype=np.int64)
            t = np.asarray(t)
            hits_off = np.concatenate([[0], np.cumsum(counts)])
            per_path = counts.reshape(p * n, seg_n).sum(axis=1)
            for path in np.flatnonzero(per_path >= 2):
                i, j = divmod(int(path), n)
                hits = []
                for g in range(path * seg_n, (path + 1) * seg_n):
                    for tau in sorted(t[hits_off[g] : hits_off[g + 1]]):
                        hits.append(la[g] + tau * (lb[g] - la[g]))
                x = xb[i]
                # the line's own points in ground at this pose
                own = np.array([x[bi[c]][:3, :3] @ local[j, c] + x[bi[c]][:3, 3] for c in range(len(bi))])
                xk = xg[i]
                for h0, h1 in zip(hits[0::2], hits[1::2], strict=False):
                    mid = 0.5 * (h0 + h1)
                    out[j].append((i, k, _nearest_segment(own, xk[:3, :3] @ mid + xk[:3, 3]), mid))
        return out

    def _bone_frames(self) -> tuple[list[np.ndarray | None], list[np.ndarray | None]]:
        """Each bone's transform into ground at every pose (p, 4, 4) and its inverse (None for a
        bone whose body the model does not move), computed once."""
        if self._frames is None:
            from musdisc.multibody.routing import bone_transforms_ground

            per_pose = [bone_transforms_ground(self.link, self.bones, q) for q in self.poses]
            xs: list[np.ndarray | None] = []
            for k in range(len(self.bones)):
                xk = [x[k] for x in per_pose]
                xs.append(None if any(x is None for x in xk) else np.stack([np.asarray(x) for x in xk]))
            self._frames = (xs, [None if x is None else np.linalg.inv(x) for x in xs])
        return self._frames

    def _lifted(self, lines: np.ndarray, sides: list[str]) -> tuple[list[dict], set[int]]:
        """Each line's lift-off points {(segment, side): point} (see the module docstring) and the
        lines that still cut bone with them. Rounds: the lifted lines are checked as they will be
        (with the other slots' neutral points), and those that still cut bone get points in the
        slots where they do, up to :data:`ROUNDS`. The lines without points of their own are
        taken as the first check found them: their neutral points move them by NEUTRAL_M."""
        lifts: list[dict] = [{} for _ in lines]
        # the first round's crossings are of the lines without slots
        found = self._crossings(lines, sides)
        given: set[int] = set()
        left: set[int] = set()
        for _ in range(ROUNDS):
            todo = {j: g for j, cs in enumerate(found) if (g := self._groups(cs, sides))}
            if not todo:
                break
            given |= set(todo)
            self._place_all(lines, sides, todo, lifts)
            slots = _slots(lifts)
            mine = sorted(given)
            pts, sd = _with_slots(lines[mine], sides, slots, [lifts[j] for j in mine])
            # each crossing's segment in the lines without slots
            back = _own_index(len(sides), slots)
            again = dict(zip(mine, self._crossings(pts, sd), strict=True))
            found = [
                [(q, k, int(back[g]), mid) for q, k, g, mid in again.get(j, [])] for j in range(len(lines))
            ]
            left = {j for j, cs in enumerate(found) if cs}
            if not left:
                break
        if not given:
            return lifts, set()
        self.notes.append(
            f"{len(given)} of {len(lines)} lines cut bone in some of {len(self.poses)} poses over the "
            "fitted surfaces: each got a lift-off point"
        )
        if left:
            self.notes.append(
                f"{len(left)} of {len(lines)} lines still cut bone in some lift-off pose with lift-off "
                f"points up to {1e3 * CLEARANCES_M[-1]:.0f} mm off the bone (lines "
                f"{', '.join(str(j + 1) for j in sorted(left))})"
            )
        return lifts, left

    def _groups(self, cs: list, sides: list[str]) -> dict:
        """A line's crossings grouped by slot (segment, side): {slot: (mean middle, bone)}, the
        slot on the crossed bone's side of its segment (crossings of other bodies' bones left)."""
        o, i = self.link.muscle_bodies(self.muscle)
        groups: dict[tuple[int, str], list[np.ndarray]] = {}
        bone_of: dict[tuple[int, str], int] = {}
        for _, k, seg, mid in cs:
            body = self.link.body_map.get(self.bones[k].body, self.bones[k].body)
            side = "origin" if body == o else "insertion" if body == i else None
            if side is None or (side == "origin" and sides[seg] != "origin"):
                continue
            if side == "insertion" and sides[seg + 1] != "insertion":
                continue
            groups.setdefault((seg, side), []).append(mid)
            bone_of[(seg, side)] = k
        return {s: (np.mean(v, axis=0), bone_of[s]) for s, v in groups.items()}

    def _place_all(self, lines: np.ndarray, sides: list[str], todo: dict, lifts: list[dict]) -> None:
        """Each line of ``todo`` ({line: {slot: (centre, bone)}}) gets its points at every clearance,
        all checked at once (with the slots the other lines have); the first clearance leaving the
        line off bone in every pose is kept in ``lifts``, else the one leaving it in the fewest."""
        trials = [(j, d) for j in sorted(todo) for d in CLEARANCES_M]
        anchors = {j: {s: self._anchor(c, k) for s, (c, k) in todo[j].items()} for j in todo}
        placed = [
            {**lifts[j], **{s: v + d * u for s, (v, u) in anchors[j].items()}} for j, d in trials
        ]
        slots = _slots(lifts + placed)
        pts, sd = _with_slots(lines[[j for j, _ in trials]], sides, slots, placed)
        best: dict[int, tuple[int, dict]] = {}
        for (j, _), lift, cs in zip(trials, placed, self._crossings(pts, sd), strict=True):
            poses = len({q for q, *_ in cs})
            if j not in best or poses < best[j][0]:
                best[j] = (poses, lift)
        for j, (_, lift) in best.items():
            lifts[j] = lift

    def _anchor(self, centre: np.ndarray, bone: int) -> tuple[np.ndarray, np.ndarray]:
        """The vertex of bone ``bone`` nearest ``centre`` (a crossing's middle, inside the bone)
        and the bone's outward unit normal there: a lift-off point lies a clearance along it."""
        v = self.vertices[bone]
        j = int(np.argmin(np.einsum("ij,ij->i", v - centre, v - centre)))
        if bone not in self._normals:
            self._normals[bone] = vertex_normals(v, self.faces[bone])
        return v[j], self._normals[bone][j]


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The outward unit normal at each vertex (k, 3): the area-weighted mean of its triangles'
    normals, turned outward for a surface wound inward (negative enclosed volume)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # twice the area, unnormalised
    volume = np.einsum("ij,ij->i", v[f[:, 0]], fn).sum() / 6.0
    out = np.zeros_like(v)
    for c in range(3):
        np.add.at(out, f[:, c], fn)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    out = out / np.where(norm > 0, norm, 1.0)
    return -out if volume < 0 else out


def _nearest_segment(points: np.ndarray, p: np.ndarray) -> int:
    """The index j of the segment points[j] - points[j + 1] nearest ``p``."""
    a, b = points[:-1], points[1:]
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    r = a + t[:, None] * d - p
    return int(np.argmin(np.einsum("ij,ij->i", r, r)))


def _slots(lifts: list[dict]) -> list[tuple[int, str]]:
    """Every slot some line has a point in, in path order (origin side first in a segment)."""
    return sorted({s for lift in lifts for s in lift}, key=lambda s: (s[0], s[1] != "origin"))


def _own_index(length: int, slots: list[tuple[int, str]]) -> np.ndarray:
    """For each point of a line with ``slots`` (laid out as :func:`_with_slots` lays them), the
    index among the line's own ``length`` points of the last one at or before it: segment s of
    the line with slots lies in segment ``_own_index(...)[s]`` of the line without them."""
    per = np.bincount([j for j, _ in slots], minlength=length)
    return np.repeat(np.arange(length), 1 + per[:length])


def _with_slots(
    lines: np.ndarray, sides: list[str], slots: list[tuple[int, str]], lifts: list[dict]
) -> tuple[np.ndarray, list[str]]:
    """The lines with one point in every slot (segment j, side): a line's own lift-off point, or
    :data:`NEUTRAL_M` from the segment's end on that side along the segment."""
    n, length, _ = lines.shape
    cols: list[np.ndarray] = []
    out_sides: list[str] = []
    by_seg: dict[int, list[str]] = {}
    for seg, side in slots:
        by_seg.setdefault(seg, []).append(side)
    for j in range(length):
        cols.append(lines[:, j])
        out_sides.append(sides[j])
        for side in by_seg.get(j, []):
            a, b = lines[:, j], lines[:, j + 1]
            if side == "origin":
                end, other = a, b
            else:
                end, other = b, a
            d = other - end
            d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
            col = end + NEUTRAL_M * d
            for k, lift in enumerate(lifts):
                if (j, side) in lift:
                    col[k] = lift[(j, side)]
            cols.append(col)
            out_sides.append(side)
    return np.stack(cols, axis=1), out_sides
