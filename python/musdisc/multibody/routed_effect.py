"""The Chapter 3 generalised force Y_n, minimum lines and convergence of lines routed around bone
(``routing = "bone"``, :mod:`musdisc.multibody.routing`).

A routed line is a path of points, each fixed to a body: the origin and via points of the
muscle, the tangent points where it meets a wrap surface (fixed to the surface's body), the
insertion. Its tension acts on the bones as OpenSim's ``GeometryPath::produceForces`` applies
it: along every segment between two points on **different** bodies, pulling each end towards
the other (segments within one body, and the arc over a wrap surface between its two tangent
points, are internal to that body: their forces cancel in force and moment). So with a line of
unit tension:

* ``F_o, M_o`` (the chapter's load on the origin attachment): along the first segment of the
  path, from the origin point towards the next point, **which is the first tangent point** when
  the line wraps straight away; moment about the origin centroid;
* ``F_i, M_i``: along the last segment (from the insertion towards the last tangent point or via
  point), moment about the insertion centroid (moved with the insertion body);
* ``M_o(r), M_i(r)`` (the net load of the muscle on the origin and the insertion bone, moments
  about each extra point r, e.g. a joint centre): the sum over the segments that cross from one
  body to the other of the force at each end (towards the other end) on that end's body. A wrap
  surface's body thus receives the resultant of its two tangent-point forces (the contact force of
  the wrapped arc); without wrap contact there is one crossing segment and this is the straight
  line's definition (:mod:`musdisc.discretise.effect`), to rounding.

For one line, the generalised force of coordinate q is ``Q = M_i(r) . omega_q + F_i,net . v_q(r)``
(``omega_q``, ``v_q(r)``: the insertion body's angular velocity and the velocity of r per unit
qdot, relative to the origin body); about the joint centre ``v_q(r) = 0``, and over one sphere
(whose wrapped path is a geodesic) Q = -T dL/dq = T x OpenSim's moment arm: tested by finite
differences of the routed lengths. Over two surfaces in a row OpenSim's wrapping gives no
shortest path, and OpenSim's length and moment arm use tangent points cached before its last
wrap pass; Y uses the path's final points (``Kinematics.path_points``), so there it equals
neither (2-5 mm of moment arm from -dL/dq on the LHDL iliacus, OpenSim's own 1-12 mm). Over one
WrapCylinder (the LHDL psoas' pelvic cylinder) OpenSim places the tangent points by its own
construction, not the shortest path's, and its moment arm is up to about 1.3 mm from -dL/dq.

Everything is in the dataset frame fixed to the origin body, as the straight sweep: a pose of
the kinematic model moves the insertion body by ``T(q)`` (:meth:`musdisc.multibody.rom.
KinematicLink.transforms`). The sweep itself (densities, the large and reduced representations,
the rank of A, the converged density, e_a and e_r) follows :mod:`musdisc.discretise.convergence`
and the Rust ``discretise::convergence`` exactly, with the routed Y; :class:`RoutedSweep`
returns the same dictionaries as ``Muscle.convergence``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from musdisc import _core
from musdisc.errors import InputError, ParameterError
from musdisc.model import Muscle

__all__ = ["REFERENCE_POSE_TOL", "RoutedSweep", "body_loads", "reference_pose", "routed_counts", "routed_y"]

#: Rust's default rank tolerance (discretise::effect::RANK_RTOL)
RANK_RTOL = 1e-8
#: |T(q) - I| (m, rad) above which the dataset as digitised is not a pose of the model (the LHDL
#: CT pose is 1 um from the model's nearest, its hip centre and the digitised one differing)
REFERENCE_POSE_TOL = 1e-5


def routed_counts(link, m: Muscle, routing, scheme: str, notes: list[str], tolerance: float = 0.05) -> dict:
    """The routed sweep of ``m`` (:class:`RoutedSweep`, the lines over ``routing``'s surfaces or
    through its volume) at the model pose of the dataset as digitised (else the model's default
    pose, said in ``notes``): its convergence dict (``n_large``, ``n_reduced``, ``n_converged``,
    ...): the counts of the routed lines, as ``Muscle.convergence`` gives the straight ones'."""
    try:
        q = reference_pose(link, m)
    except InputError:
        q = np.asarray(link.km.default_pose, float)
        notes.append(
            f"{m.name}: the dataset as digitised is no model pose; its routed counts are the default pose's"
        )
    sweep = RoutedSweep(link, m, routing, q[None])
    return sweep.convergence(m.max_force_N, scheme=scheme, tolerance=tolerance)[0]


def reference_pose(link, m: Muscle) -> np.ndarray:
    """The model pose q in which the muscle's insertion body is where the dataset has it relative
    to the origin body (T(q) = I, within :data:`REFERENCE_POSE_TOL` m and rad): the dataset as
    digitised, found by least squares over the coordinates that move T from the default pose.
    An :class:`~musdisc.errors.InputError` when no pose reaches it."""
    from scipy.optimize import least_squares

    q0 = np.asarray(link.km.default_pose, dtype=float)

    def res_of(q):
        return (link.transforms(m, q[None])[0] - np.eye(4))[:3].ravel()

    r0 = res_of(q0)
    if np.abs(r0).max() <= 1e-12:
        return q0
    free = []
    for c in range(len(q0)):
        qq = q0.copy()
        qq[c] += 1e-3
        if np.abs(res_of(qq) - r0).max() > 1e-9:
            free.append(c)

    def res(x):
        q = q0.copy()
        q[free] = x
        return res_of(q)

    q = q0.copy()
    if free:
        q[free] = least_squares(res, q0[free], xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    off = float(np.abs(res_of(q)).max())
    if off > REFERENCE_POSE_TOL:
        raise InputError(
            f"{link.source}: muscle {m.name!r}: the dataset as digitised is no pose of the kinematic "
            f"model {link.km.source} (the insertion body is {off:.2g} off T(q) = I at the nearest "
            "pose), so its routed lines cannot be placed there; use --poses rom"
        )
    return q


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


@dataclass
class _Paths:
    """The routed lines of one count in every pose p: their points one after the other,
    ``flat[p]`` (N, 3) m in the dataset frame fixed to the origin body, ``side[p]`` (N,) bool: the
    point is on the insertion body, line k's points at ``off[p][k]:off[p][k + 1]``; the lines'
    force ``shares`` (n,)."""

    flat: list[np.ndarray]
    side: list[np.ndarray]
    off: list[np.ndarray]
    shares: np.ndarray

    def line(self, p: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.off[p][k], self.off[p][k + 1]
        return self.flat[p][a:b], self.side[p][a:b]

    def ends(self, p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(origin points, unit first segments, insertion points, unit last segments), (n, 3) each."""
        x, o = self.flat[p], self.off[p]
        p0, pl = x[o[:-1]], x[o[1:] - 1]
        return p0, _unit(x[o[:-1] + 1] - p0), pl, _unit(x[o[1:] - 2] - pl)

    def crossing_segments(self, p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every segment between two bodies: (start (m, 3), end (m, 3), start on the insertion
        body (m,), line (m,))."""
        x, sd, o = self.flat[p], self.side[p], self.off[p]
        cross = sd[:-1] != sd[1:]
        cross[o[1:-1] - 1] = False  # the last point of a line and the first of the next
        j = np.flatnonzero(cross)
        return x[j], x[j + 1], sd[j], np.searchsorted(o, j, side="right") - 1


def routed_y(
    paths: _Paths,
    p: int,
    u: float,
    c_o: np.ndarray,
    c_i: np.ndarray,
    refs: np.ndarray,
) -> np.ndarray:
    """Y (12 + 6k,) of the routed lines in pose ``p`` with tension ``u`` x share on each line;
    ``c_i`` and ``refs`` (k, 3) already in the pose (see the module docstring)."""
    s = np.asarray(paths.shares, float)[:, None]
    p0, eo, pl, ei = paths.ends(p)
    eo, ei = eo * s, ei * s
    out = [eo.sum(0), np.cross(p0 - c_o, eo).sum(0), ei.sum(0), np.cross(pl - c_i, ei).sum(0)]
    for r in refs:
        loads = body_loads(paths, p, r)
        out += [(loads[:, 1] * s).sum(0), (loads[:, 3] * s).sum(0)]
    return np.concatenate(out) * u


def body_loads(paths: _Paths, p: int, r: np.ndarray) -> np.ndarray:
    """(n, 4, 3): for each line in pose p with unit tension, the force and its moment about r
    (3,) of the line's load on the origin body, then on the insertion body: at each end of every
    segment between the two bodies, towards the other end (the module docstring)."""
    a, b, a_ins, line = paths.crossing_segments(p)
    e = _unit(b - a)
    n = len(paths.shares)
    out = np.zeros((n, 4, 3))
    # the start of a segment pulled towards its end (+e), the end towards its start (-e)
    for point, f, on_ins in ((a, e, a_ins), (b, -e, ~a_ins)):
        m = np.cross(point - np.asarray(r, float), f)
        slot = np.where(on_ins, 2, 0)
        np.add.at(out, (line, slot), f)
        np.add.at(out, (line, slot + 1), m)
    return out


def _matrix_a(paths: _Paths, p: int, c_o: np.ndarray, c_i: np.ndarray) -> np.ndarray:
    """A (12, n) of the routed lines in pose p (unit tension, no shares), as the Rust matrix_a."""
    p0, eo, pl, ei = paths.ends(p)
    return np.hstack([eo, np.cross(p0 - c_o, eo), ei, np.cross(pl - c_i, ei)]).T


def _rank(a: np.ndarray, length_scale: float, rtol: float) -> tuple[int, list[float]]:
    a = a.copy()
    a[[3, 4, 5, 9, 10, 11]] /= length_scale
    s = np.linalg.svd(a, compute_uv=False)
    smax = float(s.max()) if len(s) else 0.0
    return int((s > rtol * smax).sum()), [float(x) for x in s]


def _round(x: float) -> int:
    """Rust's f64::round (half away from zero) for x >= 0."""
    return int(math.floor(x + 0.5))


@dataclass
class RoutedSweep:
    """The routed lines of one muscle at any count, in the model poses ``qs`` (p, n_coordinates).

    ``routing``: the muscle's :class:`~musdisc.multibody.routing.MuscleRouting` (None: straight
    lines through the model, which give the straight sweep's numbers to rounding). Lines are built
    (and their paths computed) once per scheme and count."""

    link: Any
    muscle: Muscle
    routing: Any
    qs: np.ndarray
    #: the model pose of the dataset as digitised (:func:`reference_pose`), for :meth:`drawn_lines`
    q_reference: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        from musdisc.discretise.lines import build
        from musdisc.multibody.routing import routed_muscle

        link = self.link
        self.qs = np.atleast_2d(np.asarray(self.qs, dtype=float))
        self.core = build(routed_muscle(self.muscle, getattr(self.routing, "volume", None))[0])
        o, i = link.muscle_bodies(self.muscle)
        names = link.km.body_names
        self._bo, self._bi = names.index(o), names.index(i)
        x = link.km.body_transforms(self.qs)
        # ground -> the dataset frame fixed to the origin body, per pose
        self._to_d = link.x_db[o] @ np.linalg.inv(x[:, self._bo])
        self._x = x
        self.poses = link.transforms(self.muscle, self.qs)

    # -- paths -----------------------------------------------------------------------------
    def prepare(self, ns, scheme: str, lifted: bool = False) -> None:
        """Computes the paths of every count in ``ns`` not yet computed (one model for them all);
        ``lifted``: with the routing's lift-off points (the sweep's counts without them, the
        bone-crossing check and the drawn lines with them)."""
        from musdisc.multibody.routing import line_specs, routed_model

        done = {k[1] for k in self._cache if len(k) == 3 and k[0] == scheme and k[2] == lifted}
        todo = sorted({int(n) for n in ns} - done)
        if not todo:
            return
        specs, shares, offsets = [], [], [0]
        for n in todo:
            sp, sh = line_specs(
                self.link, self.muscle, self.routing, n, scheme, prefix=f"n{n}", lift=lifted
            )
            specs += sp
            shares.append(sh)
            offsets.append(offsets[-1] + n)
        km = routed_model(self.link, specs)
        # every line's path in every pose in one call (the same numbers as path_points line by line)
        m_all = len(specs)
        bodies_all, pts_all, off_all = _core.path_points_many(km.core, list(range(m_all)), self.qs)
        bodies_all, off_all = np.asarray(bodies_all), np.asarray(off_all)
        if not np.isin(bodies_all, [self._bo, self._bi]).all():
            raise InputError(
                f"{self.muscle.name}: a routed line has a path point on a body other than its "
                "origin and insertion bodies; the generalised force needs both bones only"
            )
        flat, side, offs = [], [], []
        for p in range(len(self.qs)):
            o = off_all[p * m_all : (p + 1) * m_all + 1]
            to_d = self._to_d[p]
            flat.append(np.asarray(pts_all[o[0] : o[-1]]) @ to_d[:3, :3].T + to_d[:3, 3])
            side.append(bodies_all[o[0] : o[-1]] == self._bi)
            offs.append(o - o[0])
        for j, n in enumerate(todo):
            a, b = offsets[j], offsets[j + 1]
            self._cache[(scheme, n, lifted)] = _Paths(
                [x[o[a] : o[b]] for x, o in zip(flat, offs, strict=True)],
                [x[o[a] : o[b]] for x, o in zip(side, offs, strict=True)],
                [o[a : b + 1] - o[a] for o in offs],
                shares[j],
            )

    def paths(self, n: int, scheme: str, lifted: bool = False) -> _Paths:
        if (scheme, n, lifted) not in self._cache:
            self.prepare([n], scheme, lifted)
        return self._cache[(scheme, n, lifted)]

    def sampled_lines(self, n: int, scheme: str, p: int) -> np.ndarray:
        """The n routed lines in pose p with their wrap arcs sampled (padded (n, L, 3), dataset
        frame fixed to the origin body) and their lift-off points, for the bone-crossing check."""
        from musdisc.multibody.routing import padded, sample_wrap_arcs_many

        link = self.link
        index = {b: k for k, b in enumerate(link.km.body_names)}
        surfaces = list(getattr(self.routing, "surfaces", []))
        to_d, to_g = self._to_d[p], np.linalg.inv(self._to_d[p])
        pp = self.paths(n, scheme, lifted=True)
        # the whole pose in ground, every line sampled at once
        g = pp.flat[p] @ to_g[:3, :3].T + to_g[:3, 3]
        bodies = np.where(pp.side[p], self._bi, self._bo)
        o = pp.off[p]
        lines = [(bodies[o[k] : o[k + 1]].tolist(), g[o[k] : o[k + 1]]) for k in range(len(pp.shares))]
        sampled = sample_wrap_arcs_many(lines, self._x[p], surfaces, index)
        return padded([s @ to_d[:3, :3].T + to_d[:3, 3] for s in sampled])

    def drawn_lines(self, n: int, scheme: str) -> np.ndarray | None:
        """The n routed lines, arcs sampled, at the pose of the dataset as digitised (padded
        (n, L, 3)), for drawing beside the attachments; None without ``q_reference``."""
        if self.q_reference is None:
            return None
        key = ("drawn", None)
        if key not in self._cache:
            self._cache[key] = RoutedSweep(self.link, self.muscle, self.routing, self.q_reference[None])
        return self._cache[key].sampled_lines(n, scheme, 0)

    # -- the sweep -------------------------------------------------------------------------
    def convergence(
        self,
        force: float,
        *,
        refs: np.ndarray | None = None,
        ref_bodies: list[str] | None = None,
        densities=None,
        large_density: float = 1.0,
        tolerance: float = 0.05,
        scheme: str = "equal-area",
        rank_rtol: float = RANK_RTOL,
        about_refs: bool = False,
    ) -> list[dict]:
        """``Muscle.convergence`` (the Rust sweep) with the routed lines' Y: one dict per pose."""
        if not (math.isfinite(force) and force > 0):
            raise ParameterError(f"muscle force PCSA*sigma (N) must be positive, got {force}")
        if not 0 < tolerance < 1:
            raise ParameterError(f"tolerance (a fraction in (0, 1)) got {tolerance}")
        if about_refs and refs is None:
            raise ParameterError("about_refs=True needs reference points (refs)")
        core = self.core
        dens_all = [round(0.01 * k, 2) for k in range(1, 101)] if densities is None else list(densities)
        longest_mm = core.longest * 1000.0

        def n_of(d: float) -> int:
            return core.next_admissible(max(_round(d * longest_mm), 1), scheme)

        n_large = n_of(large_density)
        dens = [float(d) for d in dens_all if d <= large_density]
        if not dens:
            raise ParameterError(
                f"no density of the sweep is at or below the large representation's {large_density} lines/mm"
            )
        c_o = np.asarray(core.origin_centroid, float)
        c_i0 = np.asarray(core.insertion_centroid, float)
        l_ref = max(float(np.linalg.norm(c_o - c_i0)), core.longest, 1e-6)
        refs_a = np.empty((0, 3)) if refs is None else np.asarray(refs, float).reshape(-1, 3)
        rb = list(ref_bodies or ["origin"] * len(refs_a))
        ns = sorted({n_of(d) for d in dens} | {n_large})
        self.prepare(ns, scheme)
        poses = self.poses
        np_ = len(poses)

        def in_pose(p: int) -> tuple[np.ndarray, np.ndarray]:
            t = poses[p]
            ci = t[:3, :3] @ c_i0 + t[:3, 3]
            r = np.array(
                [t[:3, :3] @ x + t[:3, 3] if b == "insertion" else x for x, b in zip(refs_a, rb, strict=True)]
            )
            return ci, r.reshape(-1, 3)

        placed = [in_pose(p) for p in range(np_)]
        large = self.paths(n_large, scheme)
        ranks = [_rank(_matrix_a(large, p, c_o, placed[p][0]), l_ref, rank_rtol) for p in range(np_)]
        # the reduced representation: the smallest admissible n >= rank(A) reaching that rank (pose 0)
        rank0 = ranks[0][0]
        n_reduced = core.next_admissible(max(rank0, 1), scheme)
        while n_reduced < n_large:
            if (
                _rank(_matrix_a(self.paths(n_reduced, scheme), 0, c_o, placed[0][0]), l_ref, rank_rtol)[0]
                >= rank0
            ):
                break
            n_reduced = core.next_admissible(n_reduced + 1, scheme)
        n_reduced = min(n_reduced, n_large)
        ys: dict[int, list[np.ndarray]] = {}
        for n in sorted(set(ns) | {n_reduced}):
            pp = self.paths(n, scheme)
            ys[n] = [routed_y(pp, p, force / n, c_o, placed[p][0], placed[p][1]) for p in range(np_)]
        slots = [3, 9] + [s for r in range(len(refs_a)) for s in (12 + 6 * r, 15 + 6 * r)]
        out = []
        for p in range(np_):
            yl = ys[n_large][p]
            f_scale = max(np.linalg.norm(yl[0:3]), np.linalg.norm(yl[6:9]))
            judged = [bool(np.linalg.norm(yl[s : s + 3]) > 1e-9 * f_scale * l_ref) for s in slots]
            rows_n, rows_y, rows_e = [], [], []
            for d in dens:
                n = n_of(d)
                y = ys[n][p]
                rel = [
                    float(np.linalg.norm(yl[s : s + 3] - y[s : s + 3]) / np.linalg.norm(yl[s : s + 3]))
                    if j
                    else math.nan
                    for s, j in zip(slots, judged, strict=True)
                ]
                rows_n.append(n)
                rows_y.append(y)
                rows_e.append(rel)
            worst = [max([e for e in r if not math.isnan(e)], default=0.0) for r in rows_e]
            conv = None
            for k in range(len(dens) - 1, -1, -1):
                if worst[k] < tolerance:
                    conv = k
                else:
                    break
            yr = ys[n_reduced][p]
            if about_refs:
                o_sl = [12 + 6 * r for r in range(len(refs_a))]
                i_sl = [15 + 6 * r for r in range(len(refs_a))]
            else:
                o_sl, i_sl = [3], [9]
            out.append(
                {
                    "n_large": n_large,
                    "y_large": yl,
                    "n_reduced": n_reduced,
                    "y_reduced": yr,
                    "rank": ranks[p][0],
                    "singular_values": ranks[p][1],
                    "density_converged": None if conv is None else dens[conv],
                    "n_converged": None if conv is None else rows_n[conv],
                    "judged": judged,
                    "density": dens,
                    "n": rows_n,
                    "y": np.array(rows_y),
                    "rel_err": np.array(rows_e, dtype=float).reshape(len(dens), len(slots)),
                    "errors": _errors(yl, yr, o_sl, i_sl),
                }
            )
        return out


def _errors(large: np.ndarray, reduced: np.ndarray, o_slots: list[int], i_slots: list[int]) -> dict:
    """The Rust errors_about: moment parts at the given slots, forces [F_o, F_i]."""

    def idx(slots):
        return [k for s in slots for k in range(s, s + 3)]

    def pair(ix):
        e = float(np.linalg.norm(large[ix] - reduced[ix]))
        n = float(np.linalg.norm(large[ix]))
        return e, (100.0 * e / n if n > 0 else math.nan)

    eam, erm = pair(idx(o_slots + i_slots))
    eao, ero = pair(idx(o_slots))
    eai, eri = pair(idx(i_slots))
    eaf, erf = pair(idx([0, 6]))
    return {
        "e_a_moment_Nm": eam,
        "e_r_moment_pct": erm,
        "e_a_moment_origin_Nm": eao,
        "e_a_moment_insertion_Nm": eai,
        "e_r_moment_origin_pct": ero,
        "e_r_moment_insertion_pct": eri,
        "e_a_force_N": eaf,
        "e_r_force_pct": erf,
    }
