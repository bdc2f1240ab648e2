"""Lines of action routed around bone (``routing = "bone"`` in a manifest's ``[kinematics]``, the
default where it has bone meshes and a ``model``: :func:`default_routing`):
wrap surfaces fitted automatically to the bone meshes where a muscle's straight lines pass
through them, computed as OpenSim computes wrapping, so the routed lines export to OpenSim.

For each muscle (:func:`route_muscle`):

1. probe lines (the muscle's lines at a probe count; via areas that are a single point, which
   funnel every line through one point, are dropped: the wrap surfaces take their place) are
   moved over the range of motion (the ROM study's poses and intermediate angles of each
   coordinate) with their current wrap surfaces;
2. wherever a line crosses a bone (:mod:`musdisc.discretise.crossing`: it enters and leaves a
   bone mesh away from its ends), the points of the crossing are added to the region of that
   bone's body;
3. each body's region (the bone vertices within :data:`REGION_RADIUS_M` of the crossing points)
   gets one wrap surface fixed to the body: a **sphere** (least-squares fit, grown to enclose
   the region with :data:`CLEARANCE_M` to spare) or, for an elongated region (principal extents
   ratio above :data:`CYLINDER_ASPECT`), a **cylinder** about the region's long axis (circle fit
   across it, grown likewise); a surface is shrunk to leave every attachment point of the
   muscle outside it (OpenSim does not wrap a path whose end lies inside the surface); crossing
   points near the centre of the joint the muscle spans get one joint surface instead, tried both
   ways (:data:`JOINT_SURFACES`, the one leaving less force through bone kept): a sphere about the
   centre fixed to the insertion body, or a cylinder about the joint's first rotation axis (the
   hip's flexion axis) fixed to its parent body (the pelvis), its radius the largest leaving every
   attachment and via point outside (their distance from the axis), as OpenSim models wrap psoas
   over the pelvic brim and femoral head;
   a body's region whose sphere exceeds :data:`MAX_RADIUS_M` is split into parts, each a sphere or
   an attachment cylinder (:func:`attachment_cylinder`); with :data:`ELLIPSOIDS` (off), where
   neither fits, an **ellipsoid** about the part's principal axes (:func:`fit_ellipsoid`, OpenSim's
   WrapEllipsoid), or else the part is cut into slabs along its long axis
   (:data:`ELLIPSOID_SLAB_M`), each a sphere or an ellipsoid;
4. repeated until no probe line crosses a bone or :data:`MAX_ITERATIONS` is reached.

Where the chapter's lines leave force through bone, the manifest gives the muscle's segmented
volume (``volume_mesh``) and both its bodies have bone meshes (:func:`muscle_volume`), the fit is
made again for lines whose path points come from that volume (:mod:`musdisc.multibody.
volume_paths`: via points on each bone, the muscle's via areas dropped; :data:`VOLUME_PATHS`),
and they are kept if they leave no more force through bone in the worst probe pose. With
:data:`LIFT_OFF` the lines kept get lift-off points where they still cut bone
(:mod:`musdisc.multibody.lift_off`).

A sphere is the wrap object whose OpenSim path is the shortest path (a geodesic), so a line over
one sphere has OpenSim's moment arm equal to -dL/dq; over a WrapCylinder OpenSim's tangent points
are not the shortest path's, and the two differ by up to about a millimetre. Every line of the
muscle wraps over the muscle's surfaces in path order (origin body first): the lines keep their
own attachments and spread, and go around the same bone as the muscle does.

The routed paths in a pose come from the Rust kinematics (:class:`~musdisc.multibody.kinematics.
KinematicModel` of the dataset's model with the lines as muscles and the fitted wrap objects);
between the two tangent points of a wrap the path follows the surface's geodesic (great-circle
arc, helix), sampled by :func:`sample_wrap_arcs` for the bone-crossing check.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from musdisc.discretise.crossing import END_MARGIN_M, Bone, bone_meshes, trimmed_segments
from musdisc.discretise.lines import build
from musdisc.model import Dataset, Muscle
from musdisc.multibody.volume_paths import MuscleVolume

if TYPE_CHECKING:
    from musdisc.multibody.lift_off import LiftOff

__all__ = [
    "CLEARANCE_M",
    "CYLINDER_ASPECT",
    "JOINT_SURFACES",
    "LIFT_OFF",
    "LARGE_RADIUS_M",
    "MAX_ITERATIONS",
    "MAX_RADIUS_M",
    "REGION_RADIUS_M",
    "VOLUME_PATHS",
    "MuscleRouting",
    "WrapSurface",
    "base_with_surfaces",
    "build_routed_osim",
    "bone_transforms_ground",
    "fit_ellipsoid",
    "joint_axis",
    "line_specs",
    "muscle_volume",
    "padded",
    "paths_in_pose",
    "route_dataset",
    "write_routed_osim",
    "routed_lines",
    "routed_model",
    "routed_muscle",
    "route_muscle",
    "routing_of",
    "routing_source",
    "default_routing",
    "routing_summary",
    "sample_wrap_arcs",
    "sample_wrap_arcs_many",
]

#: bone vertices within this distance of a crossing point make up the region a surface is fitted to
REGION_RADIUS_M = 0.010
#: the surface encloses its region's vertices with this much to spare
CLEARANCE_M = 0.001
#: a region whose first principal extent exceeds this multiple of the second gets a cylinder
CYLINDER_ASPECT = 2.5
#: refits before giving up (the routing's notes say when lines still cross)
MAX_ITERATIONS = 6
#: a surface fitted to a bone region larger than this is no wrap surface of that bone (not used)
MAX_RADIUS_M = 0.04
#: where lines still cross with MAX_RADIUS_M by the same share in every probe pose (segments
#: within one body, which no joint angle moves), the fit is tried once more allowing spheres up
#: to this radius (a gently curved bone region: the LHDL ilium between the iliac fossa and the
#: brim fits a 74 mm sphere to 0.6 mm), kept only if it leaves less force through bone
LARGE_RADIUS_M = 0.08
#: crossing points closer than this to the centre of the joint the muscle spans get the joint sphere
JOINT_REGION_M = 0.045
#: lines per muscle used to find and fit the surfaces
PROBE_LINES = 40
#: intermediate angles of each ROM coordinate (beside the ROM study's extremes)
PROBE_ANGLES = 7
#: the same for the lift-off points' check (:mod:`musdisc.multibody.lift_off`), across the
#: model's ranges: 1.7 degrees or less apart over the LHDL hip's (41, 2 degrees apart in
#: adduction, left one gluteus medius line grazing the trochanter at 27.6 degrees abduction)
LIFT_ANGLES = 61

ROUTINGS = ("straight", "bone")
#: whether lines that still cut bone after the fit get lift-off points of their own
#: (:mod:`musdisc.multibody.lift_off`)
LIFT_OFF = True
#: whether elongated regions get cylinders (off: spheres only)
CYLINDERS = False
#: whether a region whose sphere exceeds the largest radius gets a cylinder about its long axis
#: instead, kept clear of the attachment area nearest it (:func:`attachment_cylinder`)
ATTACHMENT_CYLINDERS = True
#: the largest tilt (deg) of such a cylinder's axis from the region's long axis, and offset (m)
CYLINDER_TILT_DEG = 10.0
CYLINDER_OFFSET_M = 0.03
#: whether a region part that neither a sphere nor an attachment cylinder fits gets an ellipsoid
#: about its principal axes (:func:`fit_ellipsoid`), or slabs of it spheres or ellipsoids (off: on
#: LHDL it took gluteus maximus' worst probe pose from 67.0% to 60.5% through bone but its flexion
#: moment-arm RMSE from 11.5 to 21.2 mm and the force through bone over the motions from 71% to
#: 73%; see the README)
ELLIPSOIDS = False
#: the ellipsoid's centre is searched this far (m) from the region's box centre along each axis
ELLIPSOID_OFFSET_M = 0.02
ELLIPSOID_OFFSET_STEP_M = 0.005
#: a part no ellipsoid fits is cut into slabs this thick (m) along its long axis, each fitted
#: with a sphere or an ellipsoid (0: not cut)
ELLIPSOID_SLAB_M = 0.04
#: a path point lies on an ellipsoid when |x / dims| is within this of 1 (OpenSim's tangent
#: points over a WrapEllipsoid meet it to about 4e-5)
ELLIPSOID_ON_SURFACE = 1e-4
#: the least share of the region's vertices an ellipsoid must enclose to be kept
ELLIPSOID_MIN_ENCLOSED = 0.5
#: whether single-point via areas are dropped (off: the manifest's via points are kept)
DROP_POINT_VIAS = False
#: the surfaces tried for the crossing regions near the spanned joint's centre, the one leaving the
#: least force through bone in the worst probe pose kept (ties: the first): a sphere about the centre
#: fixed to the insertion body, or a cylinder about the joint's first rotation axis (the hip's
#: flexion axis) through the centre fixed to the joint's parent body, as OpenSim models wrap the
#: psoas over the pelvic brim and femoral head (PS_at_brim: Rajagopal et al. 2016)
JOINT_SURFACES = ("sphere", "cylinder")
#: muscles whose chapter lines leave force through bone and whose manifest gives their closed
#: surface (``volume_mesh``) are fitted again with their lines through that volume
#: (:mod:`musdisc.multibody.volume_paths`), kept if they leave no more force through bone
VOLUME_PATHS = True
#: attachment points farther than this (m) from the muscle's volume are named in the notes
FAR_FROM_VOLUME_M = 0.03


#: the OpenSim wrap object of each kind of surface
_OSIM_TYPE = {"sphere": "WrapSphere", "cylinder": "WrapCylinder", "ellipsoid": "WrapEllipsoid"}


@dataclass(frozen=True)
class WrapSurface:
    """A wrap surface fixed to model body ``body``: a sphere (``centre``, ``radius``), a
    cylinder (``centre`` on its axis, unit ``axis``, ``radius``, ``length``) or an ellipsoid
    (``centre``, semi-axes ``dims`` along the columns of ``frame``), metres, in the body's
    frame. ``region`` counts the bone vertices it was fitted to; ``rms_m`` the fit's residual."""

    name: str
    body: str
    kind: str
    centre: np.ndarray
    radius: float
    axis: np.ndarray | None = None
    length: float = 0.0
    region: int = 0
    rms_m: float = 0.0
    #: an ellipsoid's semi-axes (3,) m along the columns of ``frame`` (3, 3), its axes in the
    #: body frame (a rotation); ``radius`` is then its largest semi-axis
    dims: np.ndarray | None = None
    frame: np.ndarray | None = None

    def orientation(self) -> list[float]:
        """Body-fixed X-Y-Z angles (rad) of the frame whose z is the cylinder's axis (an
        ellipsoid's: its own axes)."""
        if self.frame is not None:
            r = np.asarray(self.frame, dtype=float)
        elif self.axis is None:
            return [0.0, 0.0, 0.0]
        else:
            z = self.axis / np.linalg.norm(self.axis)
            x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
            x /= np.linalg.norm(x)
            y = np.cross(z, x)
            r = np.column_stack([x, y, z])
        # R = Rx(a) Ry(b) Rz(c)
        b = np.arcsin(np.clip(r[0, 2], -1.0, 1.0))
        a = np.arctan2(-r[1, 2], r[2, 2])
        c = np.arctan2(-r[0, 1], r[0, 0])
        return [float(a), float(b), float(c)]

    def model_dict(self, body_index: int) -> dict:
        """The wrap object as :func:`musdisc.io.osim.reader.read_osim` describes one."""
        d = {
            "name": self.name,
            "type": _OSIM_TYPE[self.kind],
            "body": int(body_index),
            "offset": {"translation": [float(v) for v in self.centre], "orientation": self.orientation()},
            "quadrant": "all",
            "active": True,
            "radius": float(self.radius),
            "method": "hybrid",
            "range": [-1, -1],
        }
        if self.kind == "cylinder":
            d["length"] = float(self.length)
        if self.kind == "ellipsoid":
            assert self.dims is not None
            d["dimensions"] = [float(v) for v in self.dims]
            del d["radius"]
        return d

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points ``p`` (k, 3) in the body frame lie inside the surface grown by ``margin``
        (an ellipsoid: each semi-axis grown by ``margin``)."""
        if self.kind == "ellipsoid":
            return _ellipsoid_norm(self, p, margin) < 1.0
        d = np.asarray(p, dtype=float) - self.centre
        if self.kind == "cylinder":
            assert self.axis is not None
            d = d - np.outer(d @ self.axis, self.axis)
        return np.linalg.norm(d, axis=-1) < self.radius + margin


@dataclass
class MuscleRouting:
    """The wrap surfaces of one muscle, the via areas dropped, and how the fit went."""

    muscle: str
    surfaces: list[WrapSurface]
    dropped_vias: list[str]
    iterations: int
    crossing_pct: float
    notes: list[str] = field(default_factory=list)
    #: the share of the force through bone averaged over the probe poses (percent)
    mean_crossing_pct: float = 0.0
    #: the lines' paths through the muscle's volume (their via points), or None: the chapter's
    #: lines (:mod:`musdisc.multibody.volume_paths`)
    volume: MuscleVolume | None = None
    #: the lift-off points of lines that still cut bone (:mod:`musdisc.multibody.lift_off`), or
    #: None (:data:`LIFT_OFF` off, or nothing rerouted)
    lift: LiftOff | None = None
    #: the share of the probe lines' force (percent) that cuts bone in some lift-off pose even with
    #: their lift-off points; None without them
    lifted_crossing_pct: float | None = None

    @property
    def reroutes(self) -> bool:
        """The routed lines differ from the straight ones: surfaces to wrap, or volume paths."""
        return bool(self.surfaces) or self.volume is not None


def routing_of(dataset: Dataset) -> str:
    """The manifest's ``[kinematics] routing`` ("straight" or "bone"); without the key, "bone"
    where the dataset can be routed (bone meshes and a ``[kinematics] model`` to move them with:
    :func:`default_routing`), else "straight"."""
    r = dataset.kinematics.get("routing", default_routing(dataset))
    if r not in ROUTINGS:
        from musdisc.errors import InputError

        raise InputError(f'{dataset.source}: [kinematics] routing must be "straight" or "bone", got {r!r}')
    return r


def routing_source(dataset: Dataset, routing: str | None = None) -> str:
    """Where a run's routing comes from: "argument" (``routing`` given, e.g. ``--routing``),
    "manifest" (its ``[kinematics] routing``) or "default" (:func:`default_routing`)."""
    if routing is not None:
        return "argument"
    return "manifest" if "routing" in dataset.kinematics else "default"


def default_routing(dataset: Dataset) -> str:
    """The routing of a manifest without a ``routing`` key: "bone" where it has bone meshes and a
    ``[kinematics] model`` (the lines go round the bones it has), "straight" where not (the
    chapter's lines: nothing to route them round, or no motion to fit the surfaces over)."""
    return "bone" if dataset.meshes and "model" in dataset.kinematics else "straight"


def routing_summary(r: MuscleRouting) -> dict:
    """The routing of one muscle as JSON (``convergence.json`` and ``study.json`` per muscle)."""
    return {
        "routing": "bone",
        "surfaces": [
            {
                "name": s.name,
                "body": s.body,
                "kind": s.kind,
                "centre_m": [float(v) for v in s.centre],
                "radius_m": float(s.radius),
                "region_vertices": int(s.region),
                **(
                    {"axis": [float(v) for v in s.axis], "length_m": float(s.length)}
                    if s.axis is not None
                    else {}
                ),
                **(
                    {
                        "semi_axes_m": [float(v) for v in s.dims],
                        "axes": np.asarray(s.frame, float).T.tolist(),
                    }
                    if s.dims is not None and s.frame is not None
                    else {}
                ),
            }
            for s in r.surfaces
        ],
        "dropped_vias": list(r.dropped_vias),
        "fits": r.iterations,
        "probe_crossing_pct": float(r.crossing_pct),
        "probe_crossing_lifted_pct": None if r.lifted_crossing_pct is None else float(r.lifted_crossing_pct),
        "notes": list(r.notes),
    }


def routed_muscle(m: Muscle, volume: MuscleVolume | None = None) -> tuple[Muscle, list[str]]:
    """The muscle without its single-point via areas (the wrap surfaces replace them); with
    volume paths, without any via area (the paths through the volume replace them)."""
    keep = tuple(
        v
        for v in m.vias
        if volume is None and (not DROP_POINT_VIAS or len(np.unique(np.round(v.points, 9), axis=0)) > 1)
    )
    dropped = [v.name for v in m.vias if v not in keep]
    return dataclasses.replace(m, vias=keep), dropped


def routed_points(
    lines: np.ndarray, volume: MuscleVolume | None, lift: LiftOff | None = None
) -> tuple[np.ndarray, list[str] | None]:
    """The lines (n, L, 3) (dataset frame, metres) with their via points through the muscle's
    volume when ``volume`` is given and their lift-off points when ``lift`` is, and the side of
    each point ("origin" or "insertion"); with neither, the lines as they are and None (each
    point's side from the muscle's areas)."""
    pts, sides = (lines, None) if volume is None else volume.vias(lines)
    return (pts, sides) if lift is None else lift.points(pts, sides)


def routed_lines(
    link, m: Muscle, lines: np.ndarray, volume: MuscleVolume | None, lift: LiftOff | None = None
) -> tuple[np.ndarray, list[str]]:
    """The lines (n, L, 3) of ``m`` (as :func:`routed_muscle` leaves it; dataset frame, metres)
    as model-body coordinates, with their via points through the muscle's volume when
    ``volume`` is given and their lift-off points when ``lift`` is (:func:`routed_points`):
    (n, L', 3) and the model body of each point (L',)."""
    return link.lines_in_body_frames(m, *routed_points(lines, volume, lift))


def muscle_volume(dataset: Dataset, m: Muscle, bones: tuple[Bone, ...] = ()) -> MuscleVolume | None:
    """The volume paths of ``m`` (:class:`~musdisc.multibody.volume_paths.MuscleVolume`) when the
    manifest gives the muscle's closed surface and both its bodies have bone meshes, else None.
    ``bones``: the dataset's :func:`~musdisc.discretise.crossing.bone_meshes`, if already built
    (their hierarchies are reused)."""
    mesh = dataset.muscle_volumes.get(m.name)
    if mesh is None:
        return None
    o = {a.body for a in m.origins}
    i = {a.body for a in m.insertions}
    vo = [x for x in dataset.meshes if x.body in o]
    vi = [x for x in dataset.meshes if x.body in i]
    if not vo or not vi:
        return None
    # the hierarchies of bone_meshes(dataset), built in the order of dataset.meshes
    built = {}
    if len(bones) == len(dataset.meshes):
        pairs = zip(bones, dataset.meshes, strict=True)
        built = {id(x): b.mesh for b, x in pairs if (b.name, b.body) == (x.name, x.body)}
    return MuscleVolume.build(mesh, m, vo, vi, hierarchies=built)


# ---------------------------------------------------------------------------------------------
# fitting


def _fit_sphere(v: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through points v (k, 3): centre, radius, RMS residual."""
    a = np.column_stack([2 * v, np.ones(len(v))])
    b = (v**2).sum(axis=1)
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = x[:3]
    r = float(np.sqrt(max(x[3] + c @ c, 0.0)))
    rms = float(np.sqrt(np.mean((np.linalg.norm(v - c, axis=1) - r) ** 2)))
    return c, r, rms


def _fit_circle(v2: np.ndarray) -> tuple[np.ndarray, float]:
    a = np.column_stack([2 * v2, np.ones(len(v2))])
    b = (v2**2).sum(axis=1)
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    return x[:2], float(np.sqrt(max(x[2] + x[:2] @ x[:2], 0.0)))


def fit_surface(name: str, body: str, v: np.ndarray, keep_out: np.ndarray) -> WrapSurface:
    """A sphere or a cylinder enclosing the region vertices ``v`` (k, 3) m, with every point of
    ``keep_out`` (j, 3) outside it (see the module docstring)."""
    mean = v.mean(axis=0)
    _, s, vt = np.linalg.svd(v - mean, full_matrices=False)
    ext = np.ptp((v - mean) @ vt.T, axis=0)
    if CYLINDERS and ext[0] > CYLINDER_ASPECT * max(ext[1], 1e-9):
        axis = vt[0]
        e1, e2 = vt[1], vt[2]
        c2, _ = _fit_circle(np.column_stack([(v - mean) @ e1, (v - mean) @ e2]))
        centre = mean + c2[0] * e1 + c2[1] * e2
        surf = WrapSurface(name, body, "cylinder", centre, 0.0, axis, float(ext[0]) + 0.04, len(v))
    else:
        c, r, rms = _fit_sphere(v)
        if not np.isfinite(r) or r > 2.0 * ext[0] or r <= 0:
            c, r, rms = mean, 0.5 * float(ext[0]), 0.0
        surf = WrapSurface(name, body, "sphere", c, r, None, 0.0, len(v), rms)
    # grow to enclose the region, shrink to leave the attachments outside
    probe = dataclasses.replace(surf, radius=0.0)
    d = _distances(probe, v)
    radius = float(d.max()) + CLEARANCE_M
    if len(keep_out):
        radius = min(radius, float(_distances(probe, keep_out).min()) - CLEARANCE_M)
    rms = surf.rms_m
    if surf.kind == "cylinder":
        rms = float(np.sqrt(np.mean((d - d.mean()) ** 2)))
    return dataclasses.replace(surf, radius=max(radius, 1e-3), rms_m=rms)


def _ellipsoid_norm(s: WrapSurface, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """|x / (dims + margin)| of points ``p`` (k, 3) (body frame) in ellipsoid ``s``'s axes: below 1
    inside the ellipsoid with each semi-axis grown by ``margin``, 1 on it."""
    assert s.dims is not None and s.frame is not None
    y = (np.asarray(p, dtype=float).reshape(-1, 3) - s.centre) @ np.asarray(s.frame, float)
    return np.linalg.norm(y / (np.asarray(s.dims, float) + margin), axis=1)


def _distances(s: WrapSurface, p: np.ndarray) -> np.ndarray:
    """Distances of points ``p`` from a sphere's centre or a cylinder's axis; for an ellipsoid its
    radius times :func:`_ellipsoid_norm` (``radius`` on the surface)."""
    if s.kind == "ellipsoid":
        return s.radius * _ellipsoid_norm(s, p)
    d = np.asarray(p, dtype=float) - s.centre
    if s.kind == "cylinder":
        assert s.axis is not None
        d = d - np.outer(d @ s.axis, s.axis)
    return np.linalg.norm(d, axis=1)


# ---------------------------------------------------------------------------------------------
# paths


#: muscle properties of the routed lines of a model without muscles (they do not enter the paths)
_PATH_TEMPLATE = {
    "class": "Thelen2003Muscle",
    "max_isometric_force": 1.0,
    "optimal_fiber_length": 0.1,
    "tendon_slack_length": 0.1,
    "pennation_angle": 0.0,
    "max_contraction_velocity": 10.0,
    "properties": {},
    "curves": {},
}


def routed_model(link, specs: list[tuple[str, np.ndarray, list[str], list[WrapSurface]]], base=None):
    """A :class:`~musdisc.multibody.kinematics.KinematicModel`: the link's model with its muscles
    replaced by ``specs`` (name, points (L, 3) m in the model body frames, their model bodies,
    wrap surfaces in path order)."""
    from musdisc.multibody.kinematics import KinematicModel

    src = base if base is not None else link.km.model
    # the base model without its muscles (replaced below), copied so the new model shares nothing
    # with it
    model = copy.deepcopy({k: v for k, v in src.items() if k != "muscles"})
    names = link.km.body_names
    # the lines' muscle properties do not enter their paths: the model's first muscle's, or a
    # placeholder for a model without muscles (the landmark-built TLEM leg)
    template = copy.deepcopy(
        {k: v for k, v in src["muscles"][0].items() if k not in ("points", "wraps", "name")}
        if src["muscles"]
        else dict(_PATH_TEMPLATE)
    )
    # each surface's wrap object once (the lines share them; the model is only read)
    wraps: dict[int, dict] = {}
    muscles = []
    for name, pts, bodies, surfaces in specs:
        mu: dict = dict(template, name=name)
        index = [names.index(b) for b in bodies]
        mu["points"] = [
            {
                "name": f"{name}-P{j + 1}",
                "type": "fixed",
                "body": index[j],
                "frame_offset": None,
                "location": p,
            }
            for j, p in enumerate(np.asarray(pts, dtype=float).tolist())
        ]
        if len(index) != len(mu["points"]):
            raise ValueError(f"{name}: {len(mu['points'])} points but {len(index)} bodies")
        if surfaces:
            for sf in surfaces:
                if id(sf) not in wraps:
                    wraps[id(sf)] = sf.model_dict(names.index(sf.body))
            mu["wraps"] = [wraps[id(sf)] for sf in surfaces]
        muscles.append(mu)
    model["muscles"] = muscles
    return KinematicModel(model, source=link.km.source)


def sample_wrap_arcs(
    points: np.ndarray,
    bodies: list[int],
    x_bodies: np.ndarray,
    surfaces: list[WrapSurface],
    body_index: dict[str, int],
    step_m: float = 0.002,
) -> np.ndarray:
    """The path ``points`` (k, 3) in ground with the geodesic between each pair of consecutive
    tangent points on one wrap surface sampled every ``step_m`` (great-circle arc on a sphere,
    helix on a cylinder); ``x_bodies`` (n_bodies, 4, 4) the body transforms of the pose."""
    return sample_wrap_arcs_many([(list(bodies), points)], x_bodies, surfaces, body_index, step_m)[0]


def sample_wrap_arcs_many(
    paths: list[tuple[Sequence[int] | np.ndarray, np.ndarray]],
    x_bodies: np.ndarray,
    surfaces: list[WrapSurface],
    body_index: dict[str, int],
    step_m: float = 0.002,
    pose_of: np.ndarray | None = None,
) -> list[np.ndarray]:
    """:func:`sample_wrap_arcs` of several paths (each (its points' bodies, points (k, 3) in
    ground)) over the same ``surfaces``, all at once: each segment whose two ends lie on one
    surface (within 1e-6 m of its radius in its body's frame, the first such surface in the
    list; an ellipsoid: within :data:`ELLIPSOID_ON_SURFACE` of it, scaled) gets the interior samples
    of that surface's geodesic between them (an ellipsoid: the plane section OpenSim follows).
    ``x_bodies``: the bodies' transforms (B, 4, 4) in the paths' pose; or (p, B, 4, 4) in p poses
    with ``pose_of`` (one index per path) saying each path's."""
    if not paths:
        return []
    pts = np.vstack([np.asarray(p, dtype=float).reshape(-1, 3) for _, p in paths])
    bod = np.concatenate([np.asarray(b, dtype=np.int64).reshape(-1) for b, _ in paths])
    lens = np.array([len(b) for b, _ in paths])
    if len(bod) != len(pts) or (lens < 1).any():
        raise ValueError("sample_wrap_arcs: every path needs one body per point and at least one point")
    off = np.concatenate([[0], np.cumsum(lens)])
    n = len(pts)
    x_bodies = np.asarray(x_bodies, dtype=np.float64)
    if x_bodies.ndim == 4:
        if pose_of is None or len(pose_of) != len(paths):
            raise ValueError("sample_wrap_arcs: x_bodies of several poses needs one pose index per path")
        at = np.repeat(np.asarray(pose_of, dtype=np.int64), lens)  # each point's pose
    else:
        x_bodies, at = x_bodies[None], None

    def to_local(b: int, p: np.ndarray) -> np.ndarray:
        """Ground -> body ``b``'s frame, each point in its own pose."""
        xi = np.linalg.inv(x_bodies[:, b])
        if at is None:
            return p @ xi[0, :3, :3].T + xi[0, :3, 3]
        return np.einsum("kij,kj->ki", xi[at, :3, :3], p) + xi[at, :3, 3]

    def to_ground(b: int, p: np.ndarray, where: np.ndarray) -> np.ndarray:
        """Body ``b``'s frame -> ground, in the poses ``where`` of the points (or the one pose)."""
        x = x_bodies[:, b]
        if at is None:
            return p @ x[0, :3, :3].T + x[0, :3, 3]
        return np.einsum("kij,kj->ki", x[where, :3, :3], p) + x[where, :3, 3]

    # segment g joins points g and g + 1 of one path
    inner = np.ones(max(n - 1, 0), dtype=bool)
    inner[off[1:-1] - 1] = False
    which = np.full(max(n - 1, 0), -1)
    local: list[np.ndarray | None] = []
    for j, sf in enumerate(surfaces):
        on_body = bod == body_index[sf.body]
        both = inner & on_body[:-1] & on_body[1:] & (which < 0)
        if not both.any():
            local.append(None)
            continue
        lp = to_local(body_index[sf.body], pts)
        if sf.kind == "ellipsoid":
            # OpenSim's ellipsoid tangent points meet the surface to its solver's tolerance
            on = np.abs(_ellipsoid_norm(sf, lp) - 1.0) <= ELLIPSOID_ON_SURFACE
        else:
            on = np.abs(_distances(sf, lp) - sf.radius) <= 1e-6
        which[both & on[:-1] & on[1:]] = j
        local.append(lp)
    cnt = np.zeros(n, dtype=np.int64)  # samples inserted before each point
    samples: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (segments, their counts, points)
    for j, sf in enumerate(surfaces):
        seg = np.flatnonzero(which == j)
        if not len(seg):
            continue
        lp = local[j]
        assert lp is not None
        if sf.kind == "ellipsoid":
            # OpenSim's path over an ellipsoid lies in the plane of its tangent points and the
            # path point before them (the segment into the wrap is tangent in that plane)
            before = np.where(np.isin(seg, off[:-1]), seg, seg - 1)
            k, arc = _ellipsoid_arcs(sf, lp[seg], lp[seg + 1], lp[before], step_m)
        else:
            k, arc = _arcs(sf, lp[seg], lp[seg + 1], step_m)
        cnt[seg + 1] = k
        where = at[np.repeat(seg, k)] if at is not None else np.zeros(0, dtype=np.int64)
        samples.append((seg, k, to_ground(body_index[sf.body], arc, where)))
    if not samples:
        return [pts[a:b].copy() for a, b in zip(off[:-1], off[1:], strict=True)]
    pos = np.arange(n) + np.cumsum(cnt)  # each point's place in the output
    out = np.empty((n + int(cnt.sum()), 3))
    out[pos] = pts
    for seg, k, arc in samples:
        start = np.repeat(pos[seg + 1] - k, k)
        within = _ragged(k)[1]
        out[start + within] = arc
    return [out[pos[a] : pos[b - 1] + 1] for a, b in zip(off[:-1], off[1:], strict=True)]


def _ragged(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For counts ``k`` (m,) of items per owner, laid out owner after owner: each item's owner
    (sum(k),) and its place among its owner's items (0 .. k[owner] - 1)."""
    owner = np.repeat(np.arange(len(k)), k)
    return owner, np.arange(len(owner)) - np.repeat(np.cumsum(k) - k, k)


def _sample_fractions(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The k[i] interior samples of each arc i, arc after arc: the arc of each sample and its
    fraction (j + 1) / (k[i] + 1) of the way along it."""
    i, j = _ragged(k)
    return i, (j + 1) / (k[i] + 1)


def _arcs(s: WrapSurface, a: np.ndarray, b: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Interior samples of the geodesics from a[i] to b[i] (m, 3) on surface s (body frame): how
    many for each (m,) and all of them in order ((sum, 3)); as :func:`_arc` one by one."""
    if s.kind == "sphere":
        u, w = (a - s.centre) / s.radius, (b - s.centre) / s.radius
        ang = np.arccos(np.clip(np.einsum("ij,ij->i", u, w), -1, 1))
        k = np.maximum((ang * s.radius / step).astype(np.int64), 1) - 1
        k[ang < 1e-9] = 0
        i, t = _sample_fractions(k)
        ai = ang[i]
        pts = (np.sin((1 - t) * ai)[:, None] * u[i] + np.sin(t * ai)[:, None] * w[i]) / np.sin(ai)[:, None]
        return k, s.centre + s.radius * pts
    assert s.axis is not None
    ax = s.axis
    ra, rb = a - s.centre, b - s.centre
    ha, hb = ra @ ax, rb @ ax
    pa, pb = ra - ha[:, None] * ax, rb - hb[:, None] * ax
    e1 = pa / np.linalg.norm(pa, axis=1)[:, None]
    e2 = np.cross(ax, e1)
    phi = np.arctan2(np.einsum("ij,ij->i", pb, e2), np.einsum("ij,ij->i", pb, e1))
    k = np.maximum((np.hypot(phi * s.radius, hb - ha) / step).astype(np.int64), 1) - 1
    i, t = _sample_fractions(k)
    ang = t * phi[i]
    return k, (
        s.centre
        + s.radius * (np.cos(ang)[:, None] * e1[i] + np.sin(ang)[:, None] * e2[i])
        + (ha[i] + t * (hb[i] - ha[i]))[:, None] * ax
    )


def _ellipsoid_arcs(
    s: WrapSurface, a: np.ndarray, b: np.ndarray, p: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Interior samples of the arcs from a[i] to b[i] (m, 3) on ellipsoid s (body frame) along the
    section of the plane through a[i], b[i] and the path point p[i] before a[i] (OpenSim's
    ``CalcDistanceOnEllipsoid`` follows that section), in the direction the segment p -> a enters
    it: how many for each and all of them in order. In the ellipsoid's scaled coordinates (x /
    dims) the section is a circle of the unit sphere; the samples are equally spaced on it."""
    assert s.dims is not None and s.frame is not None
    dims, fr = np.asarray(s.dims, float), np.asarray(s.frame, float)
    ua, ub, up = ((x - s.centre) @ fr / dims for x in (a, b, p))
    n = np.cross(ub - ua, up - ua)
    nn = np.linalg.norm(n, axis=1)
    # p on the line a-b (or a = p): the plane through the centre
    flat = nn < 1e-12
    n[flat] = np.cross(ua[flat], ub[flat]) if flat.any() else n[flat]
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    c = np.einsum("ij,ij->i", n, ua)[:, None] * n
    e1 = ua - c
    rho = np.linalg.norm(e1, axis=1)
    e1 /= np.maximum(rho, 1e-300)[:, None]
    e2 = np.cross(n, e1)
    # the direction of travel at a: that of p -> a
    sign = np.where(np.einsum("ij,ij->i", e2, ua - up) < 0, -1.0, 1.0)
    e2 *= sign[:, None]
    wb = ub - c
    phi = np.mod(np.arctan2(np.einsum("ij,ij->i", wb, e2), np.einsum("ij,ij->i", wb, e1)), 2 * np.pi)
    k = np.maximum((phi * rho * dims.max() / step).astype(np.int64), 1) - 1
    k[phi < 1e-9] = 0
    i, t = _sample_fractions(k)
    ang = t * phi[i]
    u = c[i] + rho[i, None] * (np.cos(ang)[:, None] * e1[i] + np.sin(ang)[:, None] * e2[i])
    return k, s.centre + (u * dims) @ fr.T


def _arc(s: WrapSurface, a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Interior samples of the geodesic from a to b on surface s (body frame)."""
    if s.kind == "sphere":
        u, w = (a - s.centre) / s.radius, (b - s.centre) / s.radius
        ang = float(np.arccos(np.clip(u @ w, -1, 1)))
        k = max(int(ang * s.radius / step), 1)
        if ang < 1e-9:
            return np.empty((0, 3))
        t = np.linspace(0, 1, k + 1)[1:-1]
        pts = (np.sin((1 - t) * ang)[:, None] * u + np.sin(t * ang)[:, None] * w) / np.sin(ang)
        return s.centre + s.radius * pts
    assert s.axis is not None
    ax = s.axis
    ra, rb = a - s.centre, b - s.centre
    ha, hb = ra @ ax, rb @ ax
    pa, pb = ra - ha * ax, rb - hb * ax
    e1 = pa / np.linalg.norm(pa)
    e2 = np.cross(ax, e1)
    phi = float(np.arctan2(pb @ e2, pb @ e1))
    k = max(int(np.hypot(phi * s.radius, hb - ha) / step), 1)
    t = np.linspace(0, 1, k + 1)[1:-1]
    ang = t * phi
    return (
        s.centre
        + s.radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
        + (ha + t * (hb - ha))[:, None] * ax
    )


def paths_in_pose(
    km, muscles: list[int], q: np.ndarray, surfaces: list[list[WrapSurface]]
) -> list[np.ndarray]:
    """The routed paths (ground, m) of model muscles ``muscles`` at pose ``q``, wrap arcs sampled."""
    x = km.body_transforms(q)[0]
    index = {b: k for k, b in enumerate(km.body_names)}
    from musdisc import _core

    bodies, pts, off = _core.path_points_many(
        km.core, [int(m) for m in muscles], np.asarray(q, dtype=float).reshape(1, -1)
    )
    pts = np.asarray(pts)
    raw = [(bodies[a:b], pts[a:b]) for a, b in zip(off[:-1], off[1:], strict=True)]
    # the lines over the same surfaces sampled together
    groups: dict[tuple[int, ...], list[int]] = {}
    for j, surf in enumerate(surfaces):
        groups.setdefault(tuple(id(sf) for sf in surf), []).append(j)
    out: list[np.ndarray] = [np.empty((0, 3))] * len(muscles)
    for js in groups.values():
        sampled = sample_wrap_arcs_many([raw[j] for j in js], x, surfaces[js[0]], index)
        for j, p in zip(js, sampled, strict=True):
            out[j] = p
    return out


def padded(paths: list[np.ndarray]) -> np.ndarray:
    """Paths of different lengths as one (n, L, 3) array, each repeating its last point."""
    lens = np.array([len(p) for p in paths])
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    take = np.minimum(np.arange(lens.max())[None], lens[:, None] - 1) + starts[:, None]
    return np.concatenate(paths).reshape(-1, 3)[take]


def probe_poses(link, angles: int = PROBE_ANGLES, *, model_range: bool = False) -> np.ndarray:
    """The ROM study's poses and ``angles`` angles across each ROM coordinate's extremes (with
    ``model_range``, across the model's range of that coordinate, which holds them: the LHDL
    model's hip adduction reaches 40 deg, Table 2's 26)."""
    rom = link.poses()
    qs = [p.q for p in rom]
    by = {}
    for p in rom:
        if p.coordinate is not None:
            by.setdefault(p.coordinate, []).append(p.q[link.km.coordinate_index(p.coordinate)])
    q0 = rom[0].q
    for c, vals in by.items():
        k = link.km.coordinate_index(c)
        lo, hi = link.km.ranges[k] if model_range else (min(vals), max(vals))
        for a in np.linspace(lo, hi, angles):
            q = q0.copy()
            q[k] = a
            qs.append(q)
    return np.array(qs)


def bone_transforms_ground(link, bones: tuple[Bone, ...], q: np.ndarray) -> list[np.ndarray | None]:
    """Each bone's transform from the dataset as digitised into ground at pose ``q``."""
    x = link.km.body_transforms(q)[0]
    out: list[np.ndarray | None] = []
    for b in bones:
        mb = link.body_map.get(b.body, b.body)
        if mb not in link.km.body_names:
            out.append(None)
            continue
        out.append(x[link.km.body_names.index(mb)] @ np.linalg.inv(link.x_db[mb]))
    return out


def _crossing_points(
    paths: np.ndarray, bones, xs, shares: np.ndarray
) -> tuple[float, dict[int, list[np.ndarray]]]:
    """The share (%) of the force (line ``shares``) on lines crossing a bone, as
    :func:`musdisc.discretise.crossing.crossings` counts it, and the points (in each bone's
    digitised frame) where lines cross bone ``k``: the meetings and the middle of each inside
    stretch."""
    a, b = trimmed_segments(paths, END_MARGIN_M)
    n, s = a.shape[:2]
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    w = np.asarray(shares, dtype=np.float64)
    w = w / w.sum() if w.sum() > 0 else w
    crosses = np.zeros(n, dtype=bool)
    out: dict[int, list[np.ndarray]] = {}
    for k, (bone, x) in enumerate(zip(bones, xs, strict=True)):
        if x is None:
            continue
        xi = np.linalg.inv(np.asarray(x, dtype=np.float64))
        la = np.ascontiguousarray(a @ xi[:3, :3].T + xi[:3, 3])
        lb = np.ascontiguousarray(b @ xi[:3, :3].T + xi[:3, 3])
        counts, t = bone.mesh.segment_hits(la, lb)
        counts = np.asarray(counts, dtype=np.int64)
        per_line = counts.reshape(n, s).sum(axis=1)
        crosses |= per_line >= 2
        off = np.concatenate([[0], np.cumsum(counts)])
        for j in np.flatnonzero(counts):
            if per_line[j // s] < 2:
                continue  # a line ending inside the bone touches it, it does not cross it
            tt = t[off[j] : off[j + 1]]
            d = lb[j] - la[j]
            pts = [la[j] + tau * d for tau in tt]
            pts += [la[j] + 0.5 * (tt[i] + tt[i + 1]) * d for i in range(len(tt) - 1)]
            out.setdefault(k, []).extend(pts)
    return 100.0 * float(w[crosses].sum()), out


def _region_vertices(dataset, link, bones, verts, body: str, pts: np.ndarray, frame: str) -> np.ndarray:
    """Vertices (in model body ``frame``'s coordinates) of the bones of ``body`` within
    REGION_RADIUS_M of ``pts`` (given in ``body``'s frame)."""
    from scipy.spatial import KDTree

    xdb = np.linalg.inv(link.x_db[body])
    to_frame = np.linalg.inv(link.x_db[frame]) @ link.x_db[body]
    pts = np.asarray(pts, dtype=float)
    tree = KDTree(pts)
    # only the vertices inside the points' bounding box grown by the radius can be that near
    lo, hi = pts.min(axis=0) - REGION_RADIUS_M, pts.max(axis=0) + REGION_RADIUS_M
    out = []
    for k in verts.get(body, []):
        mesh = next(me for me in dataset.meshes if me.name == bones[k].name)
        vv = mesh.vertices @ xdb[:3, :3].T + xdb[:3, 3]
        box = np.flatnonzero(((vv >= lo) & (vv <= hi)).all(axis=1))
        near = np.zeros(len(vv), dtype=bool)
        near[box] = tree.query(vv[box], distance_upper_bound=REGION_RADIUS_M)[0] < np.inf
        out.append(vv[near] @ to_frame[:3, :3].T + to_frame[:3, 3])
    return np.vstack(out) if out else np.empty((0, 3))


def _joint_sphere(dataset, link, m, bones, verts, near, keep_out, centre, body) -> WrapSurface | None:
    """The sphere about joint centre ``centre`` (model frame of ``body``, the insertion body)
    enclosing the bone regions near it (``near``: body -> crossing points), with every attachment
    point outside."""
    v = [_region_vertices(dataset, link, bones, verts, b, np.asarray(p), body) for b, p in near.items() if p]
    v = [x for x in v if len(x)]
    if not v:
        return None
    d = np.linalg.norm(np.vstack(v) - centre, axis=1)
    radius = float(d.max()) + CLEARANCE_M
    ko = np.vstack([k for k in keep_out.values()]) if keep_out else np.empty((0, 3))
    if len(ko):
        radius = min(radius, float(np.linalg.norm(ko - centre, axis=1).min()) - CLEARANCE_M)
    if radius < 0.005:
        return None
    return WrapSurface(
        f"{m.name}_wrap_joint",
        body,
        "sphere",
        np.asarray(centre, float),
        radius,
        None,
        0.0,
        int(sum(len(x) for x in v)),
        0.0,
    )


def _xyz_rotation(a: float, b: float, c: float) -> np.ndarray:
    """OpenSim's body-fixed X-Y-Z rotation: Rx(a) Ry(b) Rz(c)."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


def joint_axis(link, joint: str) -> tuple[str, np.ndarray, np.ndarray] | None:
    """The first rotation axis of model joint ``joint`` (a CustomJoint's first rotational axis of
    its SpatialTransform, which OpenSim expresses in the joint's parent frame; the hip's flexion
    axis): its parent body, the joint centre and the unit axis in that body's model frame; None
    for a joint without a rotation."""
    j = next((j for j in link.km.model["joints"] if j["name"] == joint), None)
    if j is None:
        return None
    rot = next((a for a in j.get("axes", []) if a.get("kind") == "rotation"), None)
    if rot is None:
        return None
    po = j["parent_offset"]
    r = _xyz_rotation(*po.get("orientation", [0.0, 0.0, 0.0]))
    axis = r @ np.asarray(rot["axis"], float)
    return link.km.body_names[j["parent"]], np.asarray(po["translation"], float), axis / np.linalg.norm(axis)


def _joint_cylinder(dataset, link, m, bones, verts, near, keep_out, joint: str) -> WrapSurface | None:
    """The cylinder about the first rotation axis of ``joint`` through its centre, fixed to the
    joint's parent body, enclosing the bone regions near the centre (``near``: body -> crossing
    points) with every attachment and via point of the muscle (``keep_out``: body -> points, the
    pose as digitised) farther than its radius from the (infinite) axis, as OpenSim requires."""
    ja = joint_axis(link, joint)
    if ja is None:
        return None
    body, c, ax = ja
    v = [_region_vertices(dataset, link, bones, verts, b, np.asarray(p), body) for b, p in near.items() if p]
    v = [x for x in v if len(x)]
    if not v:
        return None
    probe = WrapSurface(f"{m.name}_wrap_joint", body, "cylinder", c, 0.0, ax)
    vv = np.vstack(v)
    radius = float(_distances(probe, vv).max()) + CLEARANCE_M
    ko = []
    for b, k in keep_out.items():
        xb = np.linalg.inv(link.x_db[body]) @ link.x_db[b]
        ko.append(k @ xb[:3, :3].T + xb[:3, 3])
    if ko:
        radius = min(radius, float(_distances(probe, np.vstack(ko)).min()) - CLEARANCE_M)
    if radius < 0.005:
        return None
    h = np.abs((vv - c) @ ax)
    return dataclasses.replace(probe, radius=radius, length=2.0 * float(h.max()) + 0.04, region=len(vv))


def _fit_regions(
    dataset,
    link,
    m,
    bones,
    verts,
    regions,
    keep_out,
    order,
    previous=None,
    joint_kind="sphere",
    max_radius=MAX_RADIUS_M,
) -> dict[str, WrapSurface]:
    """One surface per body region; two that overlap become one, fitted to both regions and fixed
    to the insertion body. Crossing points near the spanned joint's centre go to the joint sphere,
    unless they lie on or beyond the joint sphere of the previous fit (``previous``): a path over
    the joint sphere that still cuts a bone needs a surface of that bone."""
    surfaces: dict[str, WrapSurface] = {}
    o, i = order
    centres = [c for c in link.joint_centres(m)]
    if centres:
        c = centres[0]
        # the joint centre in the insertion body's model frame
        src = o if c.side == "origin" else i
        x = np.linalg.inv(link.x_db[i]) @ link.x_db[src] if src != i else np.linalg.inv(link.x_db[i])
        ci = x[:3, :3] @ np.asarray(c.point) + x[:3, 3]
        near, far = {}, {}
        for body, pts in regions.items():
            p = np.asarray(pts)
            xb = np.linalg.inv(link.x_db[i]) @ link.x_db[body]
            dist = np.linalg.norm(p @ xb[:3, :3].T + xb[:3, 3] - ci, axis=1)
            limit = JOINT_REGION_M
            if previous and "joint" in previous:
                limit = min(limit, previous["joint"].radius - CLEARANCE_M)
            near[body] = list(p[dist < limit])
            far[body] = list(p[dist >= limit])
        # the attachment points in the insertion body's frame (the CT pose)
        ko = {}
        for b, k in keep_out.items():
            xb = np.linalg.inv(link.x_db[i]) @ link.x_db[b]
            ko[b] = k @ xb[:3, :3].T + xb[:3, 3]
        if joint_kind == "cylinder":
            kb = {b: k for b, k in keep_out.items()}
            js = _joint_cylinder(dataset, link, m, bones, verts, near, kb, c.name)
        else:
            js = _joint_sphere(dataset, link, m, bones, verts, near, ko, ci, i)
        if js is not None:
            surfaces["joint"] = js
        regions = {b: p for b, p in far.items() if p}
    for body, pts in regions.items():
        v = _region_vertices(dataset, link, bones, verts, body, np.asarray(pts), body)
        if len(v) >= 10:
            sf = fit_surface(f"{m.name}_wrap_{body}", body, v, keep_out.get(body, np.empty((0, 3))))
            if sf.radius <= max_radius:
                surfaces[body] = sf
            elif ATTACHMENT_CYLINDERS:
                areas = [(k, via) for b, k, via in attachment_areas(link, m) if b == body]
                for j, part in enumerate(_clusters(np.asarray(pts))):
                    vp = _region_vertices(dataset, link, bones, verts, body, part, body)
                    if len(vp) < 10:
                        continue
                    label = body if j == 0 else f"{body}:{j}"
                    sp = fit_surface(f"{m.name}_wrap_{label}", body, vp, keep_out.get(body, np.empty((0, 3))))
                    if sp.radius > max_radius:
                        sp = attachment_cylinder(f"{m.name}_wrap_{label}", body, vp, areas)
                        if sp is None and ELLIPSOIDS:
                            ko = np.vstack([keep_out.get(body, np.empty((0, 3))), *[k for k, _ in areas]])
                            sp = fit_ellipsoid(f"{m.name}_wrap_{label}", body, vp, ko)
                            if sp is None and ELLIPSOID_SLAB_M > 0:
                                for jj, piece in enumerate(_slabs(np.asarray(part), ELLIPSOID_SLAB_M)):
                                    vq = _region_vertices(dataset, link, bones, verts, body, piece, body)
                                    if len(vq) < 10:
                                        continue
                                    lq = f"{label}:s{jj}"
                                    sq = fit_surface(
                                        f"{m.name}_wrap_{lq}", body, vq, keep_out.get(body, np.empty((0, 3)))
                                    )
                                    if sq.radius > max_radius:
                                        sq = fit_ellipsoid(f"{m.name}_wrap_{lq}", body, vq, ko)
                                    if sq is not None:
                                        surfaces[lq] = sq
                    if sp is not None:
                        surfaces[label] = sp
    if o in surfaces and i in surfaces:
        so, si = surfaces[o], surfaces[i]
        # both in the insertion body's frame as digitised (the CT pose)
        x = np.linalg.inv(link.x_db[i]) @ link.x_db[o]
        co = x[:3, :3] @ so.centre + x[:3, 3]
        if np.linalg.norm(co - si.centre) < so.radius + si.radius + CLEARANCE_M:
            v = np.vstack(
                [_region_vertices(dataset, link, bones, verts, b, np.asarray(regions[b]), i) for b in (o, i)]
            )
            ko = [keep_out.get(i, np.empty((0, 3)))]
            if o in keep_out:
                ko.append(keep_out[o] @ x[:3, :3].T + x[:3, 3])
            surfaces = {i: fit_surface(f"{m.name}_wrap_{i}", i, v, np.vstack(ko))}
    return surfaces


def attachment_areas(link, m: Muscle) -> list[tuple[str, np.ndarray, bool]]:
    """Each attachment and via area of ``m`` as (model body, its points (k, 3) in that body's model
    frame, the pose as digitised; whether it is a via area)."""
    out = []
    for a in (*m.origins, *m.insertions, *m.vias):
        body = link.body_map.get(a.body, a.body)
        x = np.linalg.inv(link.x_db[body])
        out.append((body, np.asarray(a.points, float) @ x[:3, :3].T + x[:3, 3], a in m.vias))
    return out


def attachment_cylinder(
    name: str,
    body: str,
    v: np.ndarray,
    areas: list[tuple[np.ndarray, bool]],
    max_radius: float = LARGE_RADIUS_M,
) -> WrapSurface | None:
    """A cylinder about a bone region ``v`` (k, 3) (body frame) whose sphere is too large: lines
    running along the bone to an attachment beside it (the LHDL gluteus maximus' iliotibial lines
    past the lateral femoral condyle). Its axis is searched about the region's long axis (tilts up
    to :data:`CYLINDER_TILT_DEG`, offsets up to :data:`CYLINDER_OFFSET_M` across it) for the largest
    margin between the region, which it encloses by CLEARANCE_M, and the points of the
    attachment area nearest the region and of every via area on the body (``areas``: the body's
    areas, each with whether it is a via area), which stay outside by CLEARANCE_M (OpenSim wraps
    no path whose end lies within the radius of the infinite axis; lines to areas farther away
    that lie inside it pass unwrapped);
    None when no axis leaves that margin or the radius would exceed ``max_radius``."""
    from scipy.spatial import ConvexHull

    if not areas:
        return None
    mean = v.mean(axis=0)
    _, _, vt = np.linalg.svd(v - mean, full_matrices=False)
    axis0, e1, e2 = vt[0], vt[1], vt[2]
    ends = [a for a, via in areas if not via]
    if not ends:
        return None
    nearest = min(ends, key=lambda a: float(np.min(np.linalg.norm(a[:, None] - v[None], axis=2))))
    keep = np.vstack([nearest, *[a for a, via in areas if via]])
    # the search on at most 800 of the region's vertices, the radius from all of them
    vs = v[:: max(1, len(v) // 800)]

    def search(pairs, grid):
        """The best (margin, tilts, offset, axis, centre) over the axes of the tilt ``pairs``
        (rad about e1, e2) through the cross-section offsets ``grid`` (g, 2) m."""
        out = None
        for t1, t2 in pairs:
            a = axis0 + np.tan(t1) * e1 + np.tan(t2) * e2
            a /= np.linalg.norm(a)
            f1 = e1 - (e1 @ a) * a
            f1 /= np.linalg.norm(f1)
            f2 = np.cross(a, f1)
            pv = np.column_stack([(vs - mean) @ f1, (vs - mean) @ f2])
            pk = np.column_stack([(keep - mean) @ f1, (keep - mean) @ f2])
            # the farthest region point from any offset is a vertex of the region's convex hull
            # (the same maximum from far fewer points); squared distances, one square root after
            # the maximum and minimum (the same numbers: the square root is monotonic)
            pv = pv[ConvexHull(pv).vertices]
            rv = np.sqrt(_sq_dist(grid, pv).max(axis=1))
            rk = np.sqrt(_sq_dist(grid, pk).min(axis=1))
            j = int(np.argmax(rk - rv))
            if out is None or rk[j] - rv[j] > out[0]:
                out = (float(rk[j] - rv[j]), (t1, t2), grid[j], a, mean + grid[j, 0] * f1 + grid[j, 1] * f2)
        assert out is not None
        return out

    # coarse (5 deg, 5 mm), then fine (1.25 deg, 1 mm) about the best coarse axis
    tilts = np.radians(np.arange(-CYLINDER_TILT_DEG, CYLINDER_TILT_DEG + 1e-9, 5.0))
    coarse = _offset_grid(np.zeros(2), CYLINDER_OFFSET_M, 0.005)
    _, (t1, t2), g, _, _ = search([(x, y) for x in tilts for y in tilts], coarse)
    fine = np.radians(np.arange(-2, 3) * 1.25)
    lim = np.radians(CYLINDER_TILT_DEG)
    pairs = {(float(np.clip(t1 + x, -lim, lim)), float(np.clip(t2 + y, -lim, lim)))
             for x in fine for y in fine}
    best = search(sorted(pairs), _offset_grid(g, 0.005, 0.001))
    _, _, _, a, c = best
    d = v - c
    rv = np.linalg.norm(d - np.outer(d @ a, a), axis=1)
    dk = keep - c
    margin = float(np.linalg.norm(dk - np.outer(dk @ a, a), axis=1).min() - rv.max())
    radius = float(rv.max()) + CLEARANCE_M
    if margin < 2 * CLEARANCE_M or radius > max_radius:
        return None
    h = d @ a
    c = c + 0.5 * (h.max() + h.min()) * a
    rms = float(np.std(rv))
    return WrapSurface(name, body, "cylinder", c, radius, a, float(np.ptp(h)) + 0.04, len(v), rms)


def fit_ellipsoid(
    name: str,
    body: str,
    v: np.ndarray,
    keep_out: np.ndarray,
    max_semi_axis: float = LARGE_RADIUS_M,
) -> WrapSurface | None:
    """An ellipsoid about a bone region ``v`` (k, 3) (body frame) whose sphere is too large and that
    no attachment cylinder fits (an elongated, flattish bone patch: the LHDL posterior ilium under
    gluteus maximus). Its axes are the region's principal axes, its semi-axes in the ratio of the
    region's half extents along them (at least 5 mm); its centre is searched over offsets up to
    :data:`ELLIPSOID_OFFSET_M` along each axis from the region's bounding-box centre, and at each the
    ellipsoid is grown to enclose the region with each semi-axis CLEARANCE_M to spare, or shrunk
    until every point of ``keep_out`` (the muscle's attachment and via points on the body) lies
    outside it grown by CLEARANCE_M (OpenSim wraps no path whose end lies inside); the offset whose
    ellipsoid encloses the most region vertices is kept (ties: the smaller ellipsoid). None when
    it encloses less than :data:`ELLIPSOID_MIN_ENCLOSED` of them or a semi-axis exceeds
    ``max_semi_axis``."""
    from scipy.spatial import ConvexHull, QhullError

    v = np.asarray(v, dtype=float)
    mean = v.mean(axis=0)
    _, _, vt = np.linalg.svd(v - mean, full_matrices=False)
    frame = vt.T.copy()
    if np.linalg.det(frame) < 0:
        frame[:, 2] *= -1.0
    y = (v - mean) @ frame
    lo, hi = y.min(axis=0), y.max(axis=0)
    shape = np.maximum(0.5 * (hi - lo), 0.005)
    box = 0.5 * (lo + hi)
    # the largest |x / shape| over the region is reached at a vertex of its convex hull
    try:
        hull = y[ConvexHull(y).vertices]
    except QhullError:  # a flat region (coplanar points): all of them
        hull = y
    yk = (np.asarray(keep_out, float).reshape(-1, 3) - mean) @ frame
    sub = y[:: max(1, len(y) // 2000)]

    def norms(p: np.ndarray, c: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """|(p - c) / scale| for every centre c (m, 3) and point p (k, 3): (m, k)."""
        return np.sqrt((((p[None] - c[:, None]) / scale[:, None]) ** 2).sum(axis=2))

    def search(cs: np.ndarray):
        """The best (centre, semi-axes) over the centres ``cs`` (m, 3), or None."""
        ks, inside = [], []
        for c in np.array_split(cs, max(1, len(cs) // 32)):
            one = np.broadcast_to(shape, c.shape)
            k = norms(hull, c, one).max(axis=1)
            if len(yk):
                # the largest scale leaving every keep-out point outside by CLEARANCE_M
                # (dims = k shape + CLEARANCE_M <= (k + CLEARANCE_M / min(shape)) shape)
                k = np.minimum(k, norms(yk, c, one).min(axis=1) - 2.0 * CLEARANCE_M / shape.min())
            ks.append(k)
            inside.append((norms(sub, c, np.maximum(k, 1e-9)[:, None] * shape) <= 1.0 + 1e-9).mean(axis=1))
        k, enclosed = np.concatenate(ks), np.concatenate(inside)
        dims = k[:, None] * shape + CLEARANCE_M
        ok = (dims.max(axis=1) <= max_semi_axis) & (dims.min(axis=1) >= 0.003) & (k > 0)
        ok &= enclosed >= ELLIPSOID_MIN_ENCLOSED
        if not ok.any():
            return None
        # the most region vertices enclosed (to 0.1%), then the smallest
        j = np.flatnonzero(ok)[np.lexsort((np.prod(dims[ok], axis=1), -np.round(enclosed[ok], 3)))[0]]
        return cs[j], dims[j]

    # coarse (twice the step over the whole offset range), then the step about the best coarse centre
    best = search(_offset_grid(box, ELLIPSOID_OFFSET_M, 2.0 * ELLIPSOID_OFFSET_STEP_M))
    if best is None:
        return None
    fine = search(_offset_grid(best[0], 2.0 * ELLIPSOID_OFFSET_STEP_M, ELLIPSOID_OFFSET_STEP_M))
    best = fine if fine is not None else best
    c, dims = best
    centre = mean + frame @ c
    d = np.linalg.norm((y - c) / dims, axis=1)
    rms = float(np.std(d) * dims.mean())
    return WrapSurface(name, body, "ellipsoid", centre, float(dims.max()),
                       region=len(v), rms_m=rms, dims=dims, frame=frame)


def _slabs(p: np.ndarray, width: float) -> list[np.ndarray]:
    """Points ``p`` (k, 3) cut into slabs ``width`` thick along their first principal axis."""
    if len(p) < 2:
        return [p]
    mean = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - mean, full_matrices=False)
    h = (p - mean) @ vt[0]
    n = max(1, int(np.ceil(np.ptp(h) / width)))
    edges = np.linspace(h.min(), h.max(), n + 1)
    lab = np.clip(np.searchsorted(edges, h, side="right") - 1, 0, n - 1)
    return [p[lab == k] for k in range(n) if (lab == k).any()]


def _offset_grid(centre: np.ndarray, half: float, step: float) -> np.ndarray:
    """``centre`` (d,) plus every offset of the grid from -half to half in steps of ``step`` along
    each of its d axes: (n^d, d), the first axis varying slowest."""
    centre = np.asarray(centre, dtype=float)
    x = np.arange(-half, half + 1e-12, step)
    d = len(centre)
    return centre + np.stack(np.meshgrid(*[x] * d, indexing="ij"), -1).reshape(-1, d)


def _sq_dist(g: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(len(g), len(p)) squared distances between 2D points g and p."""
    return (p[None, :, 0] - g[:, None, 0]) ** 2 + (p[None, :, 1] - g[:, None, 1]) ** 2


def _clusters(p: np.ndarray, gap: float = 0.02) -> list[np.ndarray]:
    """Crossing points ``p`` (k, 3) split where no point lies within ``gap`` of another (single
    linkage), the largest group first."""
    from scipy.cluster.hierarchy import fcluster, linkage

    if len(p) < 2:
        return [p]
    sel = p[:: max(1, len(p) // 2000)]
    lab = fcluster(linkage(sel, "single"), gap, criterion="distance")
    groups = [sel[lab == k] for k in np.unique(lab)]
    return sorted(groups, key=len, reverse=True)


def _key(s: WrapSurface) -> tuple:
    """What makes a surface the surface it is (kind, body, centre, axis, size; the name too, which
    its path points' names carry)."""
    ax = () if s.axis is None else tuple(np.asarray(s.axis, float).tolist())
    if s.frame is not None and s.dims is not None:
        ax = (*np.asarray(s.frame, float).ravel().tolist(), *np.asarray(s.dims, float).tolist())
    return (s.kind, s.body, tuple(np.asarray(s.centre, float).tolist()), ax, s.radius, s.length, s.name)


def _same(a: list[WrapSurface], b: list[WrapSurface]) -> bool:
    """Whether two lists of surfaces are the same surfaces (kind, body, centre, axis, size)."""
    return [_key(s)[:6] for s in a] == [_key(s)[:6] for s in b]


def _ordered(surfaces: dict[str, WrapSurface], order) -> list[WrapSurface]:
    """Path order: the origin body's surfaces, the joint sphere, the insertion body's."""

    def of(body: str) -> list[str]:
        keys = [k for k in surfaces if k == body or k.startswith(f"{body}:")]
        return sorted(keys, key=lambda k: (k != body, k))

    return [surfaces[k] for k in (*of(order[0]), "joint", *of(order[1])) if k in surfaces]


def route_muscle(
    dataset: Dataset,
    link,
    m: Muscle,
    *,
    bones: tuple[Bone, ...] | None = None,
    scheme: str = "equal-area",
    poses: np.ndarray | None = None,
) -> MuscleRouting:
    """Fits the wrap surfaces of muscle ``m`` (see the module docstring) for its chapter lines,
    once for each kind of joint surface in :data:`JOINT_SURFACES` (:func:`_route_kinds`: the fit
    leaving the least force through bone in the worst probe pose kept, to 0.1%; ties: the first
    kind, the sphere: on LHDL the cylinder ties for gluteus maximus, with a better flexion moment
    arm but a reduced representation whose hip moment jumps as lines start and stop wrapping, see
    the README). Where those leave force through bone and the manifest gives the muscle's volume,
    the same for its lines through the volume (:data:`VOLUME_PATHS`), kept if they leave no more
    (ties: the volume paths); with :data:`LIFT_OFF`, the kept lines get their lift-off points
    (and ``lifted_crossing_pct``, what the probe lines leave through bone with them)."""
    bones = bone_meshes(dataset) if bones is None else bones
    qs = probe_poses(link) if poses is None else poses
    tried: list[str] = []
    # the probe lines' crossings over each set of surfaces met (_route_once), per kind of line
    memos: dict = {}
    best = _route_kinds(dataset, link, m, bones, scheme, qs, None, memos, tried)
    if VOLUME_PATHS and best.crossing_pct > 0:
        # the chapter's lines leave force through bone: the lines through the muscle's volume,
        # where the manifest gives it, kept if they leave no more (ties: the volume paths). Not
        # on what they leave with their lift-off points: both leave none on LHDL, and gluteus
        # medius' volume paths, kept on that tie, leave its reduced representation 62% off the
        # large one's moments (9.7% with the chapter's lines; the README)
        volume = muscle_volume(dataset, m, bones)
        if volume is not None:
            r = _route_kinds(dataset, link, m, bones, scheme, qs, volume, memos, tried)
            if round(r.crossing_pct, 1) <= round(best.crossing_pct, 1):
                best = r
    lift_poses = probe_poses(link, LIFT_ANGLES, model_range=True) if LIFT_OFF else None
    _lift(dataset, link, m, best, bones, lift_poses, scheme)
    if len(tried) > 1:
        best.notes.append("joint surface tried (force through bone, worst probe pose): " + ", ".join(tried))
    if best.lift is not None and lift_poses is not None:
        best.notes.append(
            f"lines that still cut bone over these surfaces get lift-off points (checked at "
            f"{len(lift_poses)} poses across the model's ranges)"
        )
    return best


def _lift(dataset, link, m: Muscle, r: MuscleRouting, bones, poses, scheme: str) -> None:
    """Gives ``r`` its lift-off points (:mod:`musdisc.multibody.lift_off`) when ``poses`` are
    given and it reroutes, and the share of its probe lines' force that still cuts bone with them
    (``lifted_crossing_pct``)."""
    if poses is None or not r.reroutes:
        return
    from musdisc.multibody.lift_off import LiftOff

    meshes = {(x.name, x.body): x for x in dataset.meshes}
    of = [meshes[(b.name, b.body)] for b in bones]
    mr = routed_muscle(m, r.volume)[0]
    r.lift = LiftOff(
        link,
        mr,
        r.surfaces,
        bones,
        tuple(np.asarray(x.vertices, dtype=np.float64) for x in of),
        poses,
        tuple(np.asarray(x.faces, dtype=np.int64) for x in of),
    )
    if r.crossing_pct == 0:
        r.lifted_crossing_pct = 0.0  # no probe line cuts bone: none needs lifting
        return
    core = build(mr)
    n = core.next_admissible(PROBE_LINES, scheme)
    shares = np.asarray(core.line_shares(n, scheme), dtype=np.float64)
    pts, sides = routed_points(core.lines(n, scheme), r.volume)
    still = r.lift.still_crossing(pts, sides)
    r.lifted_crossing_pct = 100.0 * float(shares[still].sum() / shares.sum())


def _route_kinds(dataset, link, m: Muscle, bones, scheme: str, qs, volume, memos: dict, tried: list[str]):
    """The fit of each kind of joint surface (:data:`JOINT_SURFACES`) for the lines of ``m``
    (through ``volume`` when given), the one leaving the least force through bone in the worst
    probe pose kept (to 0.1%; ties: the first kind); where lines still cross by the same share
    in every probe pose, the kept kind once more with spheres up to :data:`LARGE_RADIUS_M`, kept
    if it leaves less. Each try is noted in ``tried``."""
    memo = memos.setdefault(volume is None, {})
    label = "volume paths, " if volume is not None else ""
    best: MuscleRouting | None = None
    best_kind = JOINT_SURFACES[0]
    for kind in JOINT_SURFACES:
        r = _route_once(dataset, link, m, bones, scheme, qs, kind, memo=memo, volume=volume)
        tried.append(f"{label}{kind} {r.crossing_pct:.1f}% (mean {r.mean_crossing_pct:.1f}%)")
        if best is None or round(r.crossing_pct, 1) < round(best.crossing_pct, 1):
            best, best_kind = r, kind
    assert best is not None
    if best.crossing_pct > 0 and best.crossing_pct - best.mean_crossing_pct < 0.05:
        # the same share through bone in every probe pose: lines crossing within one body (between
        # two points of one bone), which no joint angle changes, so a larger surface of that bone
        # holds in every pose
        r = _route_once(
            dataset, link, m, bones, scheme, qs, best_kind, max_radius=LARGE_RADIUS_M, memo=memo,
            volume=volume,
        )
        tried.append(
            f"{label}{best_kind} with spheres up to {1e3 * LARGE_RADIUS_M:.0f} mm {r.crossing_pct:.1f}% "
            f"(mean {r.mean_crossing_pct:.1f}%)"
        )
        if round(r.crossing_pct, 1) < round(best.crossing_pct, 1):
            best = r
    return best


def _route_once(
    dataset,
    link,
    m: Muscle,
    bones,
    scheme: str,
    qs: np.ndarray,
    joint_kind: str,
    max_radius: float = MAX_RADIUS_M,
    memo: dict | None = None,
    volume: MuscleVolume | None = None,
) -> MuscleRouting:
    """The surfaces of ``m`` with a joint surface of kind ``joint_kind`` (see route_muscle), its
    lines through ``volume`` when given."""
    mr, dropped = routed_muscle(m, volume)
    core = build(mr)
    n = core.next_admissible(PROBE_LINES, scheme)
    lines = core.lines(n, scheme)
    shares = np.asarray(core.line_shares(n, scheme))
    local, bodies = routed_lines(link, mr, lines, volume)
    o, i = link.muscle_bodies(mr)
    # attachment points in each model body's frame, kept outside the surfaces
    keep: dict[str, list[np.ndarray]] = {}
    for j, b in enumerate(bodies):
        keep.setdefault(b, []).append(local[:, j])
    keep_out = {b: np.vstack(v) for b, v in keep.items()}
    verts = {}
    for k, bone in enumerate(bones):
        verts.setdefault(link.body_map.get(bone.body, bone.body), []).append(k)
    regions: dict[str, list[np.ndarray]] = {}
    surfaces: dict[str, WrapSurface] = {}
    notes: list[str] = []
    order = [o, i]
    share, mean = 100.0, 100.0
    it = 0
    xs_all = [bone_transforms_ground(link, bones, q) for q in qs]
    memo = {} if memo is None else memo
    for it in range(1, MAX_ITERATIONS + 1):
        surf = _ordered(surfaces, order)
        key = tuple(_key(s) for s in surf)
        if key not in memo:
            # the probe lines over these surfaces in every probe pose (the same surfaces give the
            # same paths: fits of other joint kinds reach them too, from the straight lines on)
            km = routed_model(link, [(f"{m.name}_{k + 1}", local[k], list(bodies), surf) for k in range(n)])
            found: dict[int, list[np.ndarray]] = {}
            worst, total = 0.0, 0.0
            for q, xs in zip(qs, xs_all, strict=True):
                paths = padded(paths_in_pose(km, list(range(n)), q, [surf] * n))
                pct, points = _crossing_points(paths, bones, xs, shares)
                worst, total = max(worst, pct), total + pct
                for k, pts in points.items():
                    found.setdefault(k, []).extend(pts)
            memo[key] = (found, worst, total / len(qs))
        found, share, mean = memo[key]
        if not found:
            break
        if it == MAX_ITERATIONS:
            break
        for k, pts in found.items():
            body = link.body_map.get(bones[k].body, bones[k].body)
            if body not in (o, i):
                notes.append(
                    f"lines cross {bones[k].name} of body {bones[k].body}, which is neither the "
                    "origin nor the insertion body; no surface is fitted there"
                )
                continue
            xdb = np.linalg.inv(link.x_db[body])
            regions.setdefault(body, []).extend(np.asarray(pts) @ xdb[:3, :3].T + xdb[:3, 3])
        surfaces = _fit_regions(
            dataset,
            link,
            m,
            bones,
            verts,
            regions,
            keep_out,
            (o, i),
            surfaces,
            joint_kind=joint_kind,
            max_radius=max_radius,
        )
        if _same(_ordered(surfaces, order), surf):
            # a fixed point: the same surfaces give the same crossings, the same regions and so
            # the same fit again (the share found this round is the final one)
            break
    if share > 0:
        notes.append(f"after {it} fits, {share:.1f}% of the force still runs through bone in some probe pose")
    if volume is not None:
        notes.append(
            f"lines through the muscle's volume ({volume.source}): via points on each bone where "
            f"the path turns, a free span of {1e3 * volume.gap:.0f} mm across the joint"
        )
        for side, d in zip(("origin", "insertion"), volume.reach_m, strict=True):
            if d > FAR_FROM_VOLUME_M:
                notes.append(
                    f"{side} points lie up to {1e3 * d:.0f} mm outside the muscle's volume: their "
                    "lines run straight from the volume's edge (a volume that ends short of the "
                    "attachment, or one of another subject or in other units)"
                )
    return MuscleRouting(m.name, _ordered(surfaces, order), dropped, it, share, notes, mean, volume)


def route_dataset(
    dataset: Dataset,
    link,
    *,
    scheme: str = "equal-area",
    muscles: list[str] | None = None,
    progress: bool = False,
) -> dict[str, MuscleRouting]:
    """Every (or the named) muscle's wrap surfaces, fitted over the range of motion."""
    bones = bone_meshes(dataset)
    selected = [dataset.muscle(n) for n in muscles] if muscles else list(dataset.muscles)
    qs = probe_poses(link)
    return {m.name: route_muscle(dataset, link, m, bones=bones, scheme=scheme, poses=qs) for m in selected}


def line_specs(
    link,
    m: Muscle,
    routing: MuscleRouting | None,
    n: int,
    scheme: str = "equal-area",
    prefix: str | None = None,
    *,
    lift: bool = True,
) -> tuple[list[tuple[str, np.ndarray, list[str], list[WrapSurface]]], np.ndarray]:
    """The n lines of ``m`` as model muscles ``<prefix>_<k>`` (k = 1..n): (name, points in the
    model body frames, their bodies, wrap surfaces) each, and the lines' force shares (n,).
    ``lift``: with the routing's lift-off points (:mod:`musdisc.multibody.lift_off`), if any."""
    local, bodies, shares = _routed_local(link, m, routing, n, scheme, lift=lift)
    surf = routing.surfaces if routing is not None else []
    name = prefix or m.name
    return [(f"{name}_{k + 1}", local[k], list(bodies), surf) for k in range(n)], shares


def _routed_local(
    link, m: Muscle, routing: MuscleRouting | None, n: int, scheme: str, *, lift: bool = True
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The n lines of ``m`` as ``routing`` makes them (straight without one; ``lift``: with its
    lift-off points): their points in the model body frames (n, L, 3), those bodies (L,) and the
    lines' force shares (n,)."""
    volume = routing.volume if routing is not None else None
    mr = routed_muscle(m, volume)[0] if routing is not None else m
    core = build(mr)
    lifted = routing.lift if routing is not None and lift else None
    local, bodies = routed_lines(link, mr, core.lines(n, scheme), volume, lifted)
    return local, bodies, np.asarray(core.line_shares(n, scheme))


def base_with_surfaces(base, out, surfaces: list[WrapSurface]):
    """Writes ``base`` (an OpenSim 4 file) with ``surfaces`` as WrapSphere / WrapCylinder /
    WrapEllipsoid objects of their bodies' ``<WrapObjectSet>`` to ``out``."""
    import xml.etree.ElementTree as ET
    from pathlib import Path

    from musdisc.io.atomic import write_text

    raw = Path(base).read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    text = text.replace('encoding="UTF-8"', "").replace("encoding='UTF-8'", "")
    root = ET.fromstring(text)
    bodies = {b.get("name"): b for b in root.iter("Body")}
    for s in surfaces:
        body = bodies[s.body]
        wos = body.find("WrapObjectSet")
        if wos is None:
            wos = ET.SubElement(body, "WrapObjectSet", {"name": "wrapobjectset"})
        objects = wos.find("objects")
        if objects is None:
            objects = ET.SubElement(wos, "objects")
        el = ET.SubElement(objects, _OSIM_TYPE[s.kind], {"name": s.name})
        ET.SubElement(el, "xyz_body_rotation").text = " ".join(repr(float(v)) for v in s.orientation())
        ET.SubElement(el, "translation").text = " ".join(repr(float(v)) for v in s.centre)
        ET.SubElement(el, "quadrant").text = "all"
        if s.kind == "ellipsoid":
            assert s.dims is not None
            ET.SubElement(el, "dimensions").text = " ".join(repr(float(v)) for v in s.dims)
        else:
            ET.SubElement(el, "radius").text = repr(float(s.radius))
        if s.kind == "cylinder":
            ET.SubElement(el, "length").text = repr(float(s.length))
        if wos.find("groups") is None:
            ET.SubElement(wos, "groups")
    write_text(out, '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding="unicode"))
    return out


def write_routed_osim(
    dataset: Dataset,
    link,
    routings: dict[str, MuscleRouting],
    counts: dict[str, int],
    out,
    *,
    scheme: str = "equal-area",
    notes: str = "",
):
    """The dataset's routed lines (``counts``: muscle -> n) written into its ``[kinematics]``
    model with their wrap surfaces, as ``musdisc build`` writes straight lines."""
    import tempfile
    from pathlib import Path

    from musdisc.io.osim.writer import DiscretisedMuscle, write_discretised_osim

    mapping = dict(dataset.kinematics.get("muscles", {}))
    specs, surfaces = [], []
    for name, n in counts.items():
        m = dataset.muscle(name)
        r = routings.get(name)
        local, bodies, shares = _routed_local(link, m, r, n, scheme)
        replaces = tuple(mapping.get(name, ()))
        wraps = tuple(s.name for s in r.surfaces) if r is not None else ()
        surfaces += list(r.surfaces) if r is not None else []
        specs.append(
            DiscretisedMuscle(
                name=name,
                lines=local,
                bodies=tuple(bodies),
                max_isometric_force=m.max_force_N,
                shares=shares,
                template=replaces[0] if replaces else None,
                replaces=replaces,
                wraps=wraps,
            )
        )
    with tempfile.TemporaryDirectory(prefix="musdisc-routed-") as tmp:
        base = base_with_surfaces(dataset.kinematics["model"], Path(tmp) / "base.osim", surfaces)
        return write_discretised_osim(base, out, specs, notes=notes)


def build_routed_osim(dataset: Dataset, out, *, lines: int | None = None, density: float | None = None,
                      converged: bool = False, scheme: str = "equal-area",
                      muscles: list[str] | None = None) -> tuple[dict[str, int], dict[str, MuscleRouting]]:
    """``musdisc build`` with ``routing = "bone"``: every (or the named) muscle's lines with their
    fitted wrap surfaces in the ``[kinematics]`` model; returns the line counts and the routings.
    ``converged``: a routed muscle's count is the routed sweep's converged count at the pose as
    digitised (:func:`musdisc.multibody.routed_effect.routed_counts`), not the straight lines'."""
    from musdisc.errors import InputError
    from musdisc.multibody.export import line_count
    from musdisc.multibody.rom import link_dataset

    link = link_dataset(dataset)
    if link is None or "model" not in dataset.kinematics:
        raise InputError(f'{dataset.source}: routing = "bone" needs [kinematics] model = "base.osim"')
    if not dataset.meshes:
        raise InputError(f'{dataset.source}: routing = "bone" needs bone meshes ([[bodies]] meshes)')
    selected = [dataset.muscle(n) for n in muscles] if muscles else list(dataset.muscles)
    routings = route_dataset(dataset, link, scheme=scheme, muscles=[m.name for m in selected])
    from musdisc.multibody.routed_effect import routed_counts

    counts = {}
    for m in selected:
        r = routings[m.name]
        if converged and lines is None and density is None and r.reroutes:
            res = routed_counts(link, m, r, scheme, r.notes)
            counts[m.name] = int(res["n_converged"] if res["n_converged"] is not None else res["n_large"])
        else:
            core = build(routed_muscle(m, r.volume)[0])
            counts[m.name] = line_count(
                core, m, lines=lines, density=density, converged=converged, scheme=scheme
            )
    write_routed_osim(dataset, link, routings, counts, out, scheme=scheme,
                      notes=f"written by musdisc from {dataset.source} ({scheme} scheme, routing bone): "
                      + ", ".join(f"{k} {v} lines" for k, v in counts.items()))
    return counts, routings
