"""Fixtures of OpenSim 4.6's WrapEllipsoid and WrapTorus for the Rust core's wrap module.

Writes ``wrap_ellipsoid.json`` and ``wrap_torus.json`` next to this script; the Rust test
``rust/musdisc-core/tests/wrap_opensim_ellipsoid_torus.rs`` replays them.

For every configuration (an ellipsoid with each PathWrap method and each quadrant; a torus with
each quadrant) the script builds a small OpenSim model: ground, one body welded to ground at an
arbitrary pose, the wrap object on the body with a translation and an xyz body rotation, and a
PathSpring whose 2-point path goes from a ground point to a body point with one PathWrap over
the object (method set for the ellipsoid). For a few hundred seeded random placements of the two
end points -- chosen in the wrap object's frame by kind (segments through the object, passing
by, stopping short, an end point inside, an end point on the surface; for the torus through
the hole, across the tube's inner or outer half, outside it, in its plane, from inside it) -- it moves the path points, resets the PathWrap's previous
wrap (``PathWrap.resetPreviousWrap()`` before every evaluation, so that each result depends on
that placement only and the fixtures are deterministic), realizes the position stage and
records, in the wrap object's frame:

* ``p1``, ``p2``: the end points as ``WrapObject::wrapPathSegment`` passes them to ``wrapLine``
  (through OpenSim's own frame transforms);
* ``wrapped``: whether OpenSim inserted the two PathWrapPoints into the path;
* ``length``: the path's length; when wrapped it is |p1 - r1| + wrap_path_length + |r2 - p2|;
* ``r1``, ``r2``, ``wrap_length`` (when wrapped): the PathWrapPoints' locations converted to
  the wrap object's frame, and the second one's wrap length (OpenSim's wrap_path_length).

Numbers are written with 10 significant digits, NaN as null. Run with OpenSim 4.6's Python bindings:
``python rust/musdisc-core/tests/data/make_wrap_fixtures_ellipsoid_torus.py``.
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import opensim as osim

HERE = Path(__file__).resolve().parent
QUADRANTS = ["all", "+x", "-x", "+y", "-y", "+z", "-z"]
METHODS = ["hybrid", "midpoint", "axial"]


def g10(x: float) -> float | None:
    """10 significant digits; NaN (OpenSim does produce some) as null."""
    return None if math.isnan(x) else float(f"{x:.10g}")


def vec(v) -> list[float]:
    return [g10(v.get(i)) for i in range(3)]


def unit(rng: random.Random) -> list[float]:
    while True:
        v = [rng.gauss(0.0, 1.0) for _ in range(3)]
        n = math.sqrt(sum(c * c for c in v))
        if n > 1e-3:
            return [c / n for c in v]


def add(a, b, s=1.0):
    return [a[i] + s * b[i] for i in range(3)]


def copy_transform(x) -> osim.Transform:
    return osim.Transform(osim.Rotation(x.R()), osim.Vec3(x.p()))


class Rig:
    """A model with one wrap object on a welded body and a 2-point path over it."""

    def __init__(self, wrap: osim.WrapObject, method: str, rng: random.Random):
        m = osim.Model()
        body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(0.01, 0.01, 0.01))
        m.addBody(body)
        loc = osim.Vec3(*[rng.uniform(-0.05, 0.05) for _ in range(3)])
        ori = osim.Vec3(*[rng.uniform(-1.0, 1.0) for _ in range(3)])
        joint = osim.WeldJoint("j", m.getGround(), loc, ori, body, osim.Vec3(0), osim.Vec3(0))
        m.addJoint(joint)
        wrap.set_translation(osim.Vec3(*[rng.uniform(-0.03, 0.03) for _ in range(3)]))
        wrap.set_xyz_body_rotation(osim.Vec3(*[rng.uniform(-1.5, 1.5) for _ in range(3)]))
        body.addWrapObject(wrap)
        spring = osim.PathSpring("sp", 0.1, 10.0, 0.0)
        path = spring.updGeometryPath()
        path.appendNewPathPoint("p1", m.getGround(), osim.Vec3(-0.1, 0, 0))
        path.appendNewPathPoint("p2", body, osim.Vec3(0.1, 0, 0))
        m.addForce(spring)
        path.addPathWrap(wrap)
        pw = path.getWrapSet().get(0)
        pw.setMethod(
            {"hybrid": osim.PathWrap.hybrid, "midpoint": osim.PathWrap.midpoint,
             "axial": osim.PathWrap.axial}[method]
        )
        self.model, self.body, self.wrap, self.path, self.pw = m, body, wrap, path, pw
        self.state = m.initSystem()
        assert self.pw.getMethodName() == method
        pps = path.getPathPointSet()
        self.pp1 = osim.PathPoint.safeDownCast(pps.get(0))
        self.pp2 = osim.PathPoint.safeDownCast(pps.get(1))
        # copies: SWIG hands out references into the object and into the state's cache
        self.pose = copy_transform(self.wrap.getTransform())
        self.x_gb = copy_transform(self.body.getTransformInGround(self.state))

    def evaluate(self, p1w, p2w) -> dict:
        """Wrap the segment with end points p1w, p2w given in the wrap object's frame."""
        p1_body = self.pose.shiftFrameStationToBase(osim.Vec3(*p1w))
        p1_ground = self.x_gb.shiftFrameStationToBase(p1_body)
        p2_body = self.pose.shiftFrameStationToBase(osim.Vec3(*p2w))
        self.pp1.set_location(p1_ground)
        self.pp2.set_location(p2_body)
        self.pw.resetPreviousWrap()
        # a new system and state (invalidating the position stage of the old state does not
        # recompute the path's cached length)
        s = self.model.initSystem()
        ground = self.model.getGround()
        p1 = self.pose.shiftBaseStationToFrame(
            ground.findStationLocationInAnotherFrame(s, p1_ground, self.body)
        )
        p2 = self.pose.shiftBaseStationToFrame(p2_body)
        out = {"p1": vec(p1), "p2": vec(p2)}
        current = self.path.getCurrentPath(s)
        n = current.getSize()
        assert n in (2, 4), n
        out["wrapped"] = n == 4
        out["length"] = g10(self.path.getLength(s))
        if n == 4:
            w1 = osim.PathWrapPoint.safeDownCast(current.get(1))
            w2 = osim.PathWrapPoint.safeDownCast(current.get(2))
            assert w1 is not None and w2 is not None
            out["r1"] = vec(self.pose.shiftBaseStationToFrame(w1.getLocation(s)))
            out["r2"] = vec(self.pose.shiftBaseStationToFrame(w2.getLocation(s)))
            out["wrap_length"] = g10(w2.getWrapLength(s))
        return out


def ellipsoid_cases(dims, rng: random.Random, n: int):
    """End points in the ellipsoid's frame: (kind, p1, p2)."""
    big = max(dims)

    def on(u, rho):  # the point rho * u of the unit sphere mapped onto the ellipsoid
        return [dims[i] * rho * u[i] for i in range(3)]

    def exit_distance(c, d):  # distance from the inner point c along d to the surface
        a = sum((d[i] / dims[i]) ** 2 for i in range(3))
        b = 2 * sum(c[i] * d[i] / dims[i] ** 2 for i in range(3))
        cc = sum((c[i] / dims[i]) ** 2 for i in range(3)) - 1
        return (-b + math.sqrt(b * b - 4 * a * cc)) / (2 * a)

    kinds = (["through"] * 11 + ["miss"] * 3 + ["short"] * 2 + ["inside"] * 2
             + ["surface"] * 2)
    for k in range(n):
        kind = kinds[k % len(kinds)]
        d = unit(rng)
        if kind in ("through", "short"):
            c = on(unit(rng), rng.uniform(0.0, 0.95))
            s1 = exit_distance(c, [-x for x in d]) + big * rng.uniform(0.1, 3.0)
            s2 = exit_distance(c, d) + big * rng.uniform(0.1, 3.0)
            if kind == "through":
                yield kind, add(c, d, -s1), add(c, d, s2)
            else:  # both ends beyond the same side
                yield kind, add(c, d, s2 + big * rng.uniform(0.5, 2.0)), add(c, d, s2)
        elif kind == "miss":
            c = on(unit(rng), rng.uniform(1.02, 1.5))
            s = big * rng.uniform(0.5, 3.0)
            yield kind, add(c, d, -s), add(c, d, s * rng.uniform(0.3, 1.5))
        elif kind == "inside":
            c = on(unit(rng), rng.uniform(0.0, 0.97))
            far = add(c, d, exit_distance(c, d) + big * rng.uniform(0.2, 2.0))
            yield (kind, c, far) if k % 2 else (kind, far, c)
        else:  # an end point within 1e-4 of the surface function, the other through the body
            u = unit(rng)
            e = rng.choice([1.0, -1.0]) * rng.uniform(1e-5, 8e-5)
            q = on(u, math.sqrt(1.0 + e))
            inward = [-x for x in add(u, unit(rng), 0.4)]
            nrm = math.sqrt(sum(x * x for x in inward))
            inward = [x / nrm for x in inward]
            q_far = add(q, inward, exit_distance(on(u, 0.999), inward) + big * rng.uniform(0.3, 2))
            yield (kind, q, q_far) if k % 2 else (kind, q_far, q)


def torus_cases(r_in, r_out, rng: random.Random, n: int):
    """End points in the torus's frame (about z): (kind, p1, p2)."""
    kinds = (["hole"] * 2 + ["tube_inner"] * 4 + ["tube_outer"] * 2 + ["outside"] * 2
             + ["inside"] + ["plane"])
    for k in range(n):
        kind = kinds[k % len(kinds)]
        phi = rng.uniform(-math.pi, math.pi)
        radial = [math.cos(phi), math.sin(phi), 0.0]
        if kind == "hole":  # crossing z = 0 inside the hole
            rho = rng.uniform(0.0, 1.0) * (r_out - r_in)
            c = [rho * radial[0], rho * radial[1], 0.0]
        elif kind == "tube_inner":  # crossing z = 0 through the tube's inner half
            rho = r_out - rng.uniform(0.0, 1.0) * r_in
            c = [rho * radial[0], rho * radial[1], 0.0]
        elif kind == "tube_outer":  # crossing z = 0 through the tube's outer half
            rho = r_out + rng.uniform(0.0, 1.0) * r_in
            c = [rho * radial[0], rho * radial[1], 0.0]
        elif kind == "outside":
            rho = r_out + r_in * rng.uniform(1.1, 3.0)
            c = [rho * radial[0], rho * radial[1], 0.0]
        elif kind == "inside":  # one end point inside the tube
            rho = r_out + rng.uniform(-0.8, 0.8) * r_in
            c = [rho * radial[0], rho * radial[1], rng.uniform(-0.8, 0.8) * r_in * 0.5]
            d = unit(rng)
            d[2] = abs(d[2]) + 0.5
            far = add(c, d, (r_out + r_in) * rng.uniform(0.5, 2.0))
            yield (kind, c, far) if k % 2 else (kind, far, c)
            continue
        else:  # nearly in the torus's plane
            rho = rng.uniform(0.0, r_out + 2 * r_in)
            c = [rho * radial[0], rho * radial[1], rng.uniform(-1, 1) * r_in * 0.3]
        d = unit(rng)
        if kind != "plane":
            d[2] = math.copysign(abs(d[2]) + rng.uniform(0.3, 2.0), d[2])
        nrm = math.sqrt(sum(x * x for x in d))
        d = [x / nrm for x in d]
        s1 = (r_in + r_out) * rng.uniform(0.3, 2.5)
        s2 = (r_in + r_out) * rng.uniform(0.3, 2.5)
        yield kind, add(c, d, -s1), add(c, d, s2)


def run_ellipsoid(rng: random.Random) -> dict:
    objects = []
    for method in METHODS:
        for quadrant in QUADRANTS:
            dims = [rng.uniform(0.012, 0.06) for _ in range(3)]
            if rng.random() < 0.15:  # a sphere-like ellipsoid now and then
                dims = [dims[0]] * 3
            w = osim.WrapEllipsoid()
            w.setName("ell")
            w.set_dimensions(osim.Vec3(*dims))
            w.set_quadrant(quadrant)
            rig = Rig(w, method, rng)
            cases = []
            for i, (kind, p1, p2) in enumerate(ellipsoid_cases(dims, rng, 30)):
                out = rig.evaluate(p1, p2)
                if i < 3:  # deterministic: the same placement again gives the same
                    assert rig.evaluate(p1, p2) == out
                cases.append({"kind": kind, **out})
            objects.append({"dimensions": [g10(x) for x in dims], "quadrant": quadrant,
                            "method": method, "cases": cases})
    return {"opensim": osim.GetVersion(), "object": "WrapEllipsoid", "objects": objects}


def run_torus(rng: random.Random) -> dict:
    objects = []
    for quadrant in QUADRANTS:
        for _ in range(2):
            r_in = rng.uniform(0.005, 0.03)
            r_out = r_in + rng.uniform(0.015, 0.06)
            w = osim.WrapTorus()
            w.setName("tor")
            w.set_inner_radius(r_in)
            w.set_outer_radius(r_out)
            w.set_quadrant(quadrant)
            rig = Rig(w, "hybrid", rng)
            cases = []
            for i, (kind, p1, p2) in enumerate(torus_cases(r_in, r_out, rng, 30)):
                out = rig.evaluate(p1, p2)
                if i < 3:  # deterministic: the same placement again gives the same
                    assert rig.evaluate(p1, p2) == out
                cases.append({"kind": kind, **out})
            objects.append({"inner_radius": g10(r_in), "outer_radius": g10(r_out),
                            "quadrant": quadrant, "cases": cases})
    return {"opensim": osim.GetVersion(), "object": "WrapTorus", "objects": objects}


def main() -> None:
    for name, run, seed in [("wrap_ellipsoid.json", run_ellipsoid, 4601),
                            ("wrap_torus.json", run_torus, 4602)]:
        data = run(random.Random(seed))
        text = json.dumps(data, separators=(",", ":"))
        (HERE / name).write_text(text + "\n")
        cases = [c for o in data["objects"] for c in o["cases"]]
        wrapped = sum(c["wrapped"] for c in cases)
        print(f"{name}: {len(cases)} cases, {wrapped} wrapped, {len(text) / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
