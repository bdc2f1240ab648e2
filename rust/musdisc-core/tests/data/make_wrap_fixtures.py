"""Fixtures of OpenSim 4.6's WrapCylinder and WrapSphere for ``tests/wrap_opensim.rs``.

Run from the repository root (needs the ``opensim`` Python package, 4.6)::

    python rust/musdisc-core/tests/data/make_wrap_fixtures.py

For each scenario (a wrap object kind, its dimensions, a quadrant and whether the path has one
PathWrap or two) the script builds a small model: ground, one body on a FreeJoint in a random
pose, the wrap object on the body with a random translation and ``xyz_body_rotation``, and a
PathActuator whose 2-point path runs from a ground point to a body point over the wrap object.
``visualization`` is the model's ``ModelDisplayHints::isVisualizationEnabled`` (true by
default; false as Moco sets it): OpenSim's cylinder takes its single-wrap shortcut (no sampled
helix, no tangent-point adjustment) only with ``single_wrap`` and visualisation disabled.
With ``single_wrap = false`` a second, *inactive* wrap object is added to the path's PathWrapSet:
it never wraps, but it makes OpenSim's ``WrapResult::singleWrap`` false (the cylinder then
samples its helix and adjusts its tangent points) and GeometryPath iterates its wrap loop.

The end points are drawn in the wrap object's frame (seeded, rounded to 10 significant digits so
that the fixture holds the exact inputs) and placed in the model through OpenSim's own
transforms. Every evaluation uses a fresh state (``initSystem``) and a reset previous wrap
(``PathWrap::resetPreviousWrap``), so the results do not depend on the order of the samples.

Recorded per sample, in the wrap object's frame: ``p1``, ``p2``; ``wrapped`` (the current path
holds the two PathWrapPoints); OpenSim's path ``length``; when wrapped the tangent points ``r1``,
``r2`` (the PathWrapPoints' locations), ``wrap_length`` (PathWrapPoint 2's wrap length; OpenSim's
length is |p1 - r1| + wrap_length + |r2 - p2|), the number of surface points ``n_pts`` and the
second and last of them, ``pt1`` and ``pt_last``. Numbers have 10 significant digits.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import opensim as osim

HERE = Path(__file__).resolve().parent
QUADRANTS = ["all", "+x", "-x", "+y", "-y", "+z", "-z"]


def sig(x: float) -> float:
    """x to 10 significant digits."""
    return float(f"{x:.10g}")


def vec(v) -> list[float]:
    return [sig(float(c)) for c in v]


def transform_matrix(x: osim.Transform) -> np.ndarray:
    m = np.eye(4)
    r = x.R().asMat33()
    for i in range(3):
        for j in range(3):
            m[i, j] = r.get(i, j)
        m[i, 3] = x.p().get(i)
    return m


def apply(m: np.ndarray, p) -> np.ndarray:
    return m[:3, :3] @ np.asarray(p, dtype=float) + m[:3, 3]


def inverse(m: np.ndarray) -> np.ndarray:
    r = m[:3, :3].T
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = -r @ m[:3, 3]
    return out


class Scenario:
    """One model: a wrap object (kind, dimensions, quadrant) on a posed body, one path."""

    def __init__(self, kind: str, dims: dict, quadrant: str, single_wrap: bool,
                 visualization: bool, rng):
        self.kind, self.dims, self.quadrant, self.single_wrap = kind, dims, quadrant, single_wrap
        model = osim.Model()
        if not visualization:
            model.updDisplayHints().disableVisualization()
        body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(0.1))
        model.addBody(body)
        joint = osim.FreeJoint("free", model.getGround(), body)
        model.addJoint(joint)
        if kind == "cylinder":
            wrap = osim.WrapCylinder()
            wrap.set_radius(dims["radius"])
            wrap.set_length(dims["length"])
        else:
            wrap = osim.WrapSphere()
            wrap.set_radius(dims["radius"])
        wrap.setName("w")
        wrap.set_quadrant(quadrant)
        rot = rng.uniform(-math.pi, math.pi, 3)
        trans = rng.uniform(-0.1, 0.1, 3)
        wrap.set_xyz_body_rotation(osim.Vec3(*rot))
        wrap.set_translation(osim.Vec3(*trans))
        body.addWrapObject(wrap)
        act = osim.PathActuator()
        act.setName("a")
        act.addNewPathPoint("p1", model.getGround(), osim.Vec3(0.1, 0, 0))
        act.addNewPathPoint("p2", body, osim.Vec3(-0.1, 0, 0))
        act.updGeometryPath().addPathWrap(wrap)
        act.updGeometryPath().updWrapSet().get(0).setName("pathwrap_w")
        if not single_wrap:
            off = osim.WrapSphere()
            off.setName("off")
            off.set_radius(0.01)
            off.set_translation(osim.Vec3(5, 5, 5))
            off.set_active(False)
            body.addWrapObject(off)
            act.updGeometryPath().addPathWrap(off)
            act.updGeometryPath().updWrapSet().get(1).setName("pathwrap_off")
        model.addForce(act)
        pose = list(rng.uniform(-math.pi, math.pi, 3)) + list(rng.uniform(-0.5, 0.5, 3))
        for k, name in enumerate(["free_coord_0", "free_coord_1", "free_coord_2",
                                  "free_coord_3", "free_coord_4", "free_coord_5"]):
            coord = joint.get_coordinates(k)
            coord.setDefaultValue(pose[k])
        state = model.initSystem()
        assert model.getDisplayHints().isVisualizationEnabled() == visualization
        self.model, self.body, self.wrap, self.act = model, body, wrap, act
        self.x_bw = transform_matrix(wrap.getTransform())
        self.x_gb = transform_matrix(body.getTransformInGround(state))
        self.x_gw = self.x_gb @ self.x_bw
        self.x_wb = inverse(self.x_bw)

    def evaluate(self, p1_w, p2_w) -> dict:
        path = self.act.updGeometryPath()
        points = path.getPathPointSet()
        p1_g = apply(self.x_gw, p1_w)
        p2_b = apply(self.x_bw, p2_w)
        osim.PathPoint.safeDownCast(points.get(0)).setLocation(osim.Vec3(*p1_g))
        osim.PathPoint.safeDownCast(points.get(1)).setLocation(osim.Vec3(*p2_b))
        for k in range(path.getWrapSet().getSize()):
            path.getWrapSet().get(k).resetPreviousWrap()
        state = self.model.initSystem()  # a fresh state
        self.model.realizePosition(state)
        length = path.getLength(state)
        current = path.getCurrentPath(state)
        out = {"p1": list(p1_w), "p2": list(p2_w), "length": sig(length)}
        names = [current.get(i).getName() for i in range(current.getSize())]
        out["wrapped"] = current.getSize() == 4
        if out["wrapped"]:
            assert names[1:3] == ["pwpt1", "pwpt2"], names  # the wrap points of "w"
            r1 = apply(self.x_wb, list(current.get(1).getLocation(state).to_numpy()))
            r2 = apply(self.x_wb, list(current.get(2).getLocation(state).to_numpy()))
            wp = osim.PathWrapPoint.safeDownCast(current.get(2))
            pts = wp.getWrapPath(state)
            out.update(r1=vec(r1), r2=vec(r2), wrap_length=sig(wp.getWrapLength(state)))
            out["n_pts"] = pts.getSize()
            if pts.getSize() > 0:
                out["pt1"] = vec(apply(self.x_wb, pts.get(min(1, pts.getSize() - 1)).to_numpy()))
                out["pt_last"] = vec(apply(self.x_wb, pts.get(pts.getSize() - 1).to_numpy()))
        else:
            assert current.getSize() == 2, names
        return out


def rounded(p) -> list[float]:
    return [sig(float(c)) for c in p]


def unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def cylinder_points(rng, r: float, length: float):
    """End points of one sample in the cylinder frame: mostly across the cylinder (wrapping),
    some at random in a box (misses, far sides), some with a point inside the radius."""
    mode = rng.uniform()
    def at(phi, rho, z):
        return np.array([rho * math.cos(phi), rho * math.sin(phi), z])
    if mode < 0.5:  # across: the projected segment passes near the axis
        phi = rng.uniform(-math.pi, math.pi)
        p1 = at(phi, r * rng.uniform(1.05, 6), length * rng.uniform(-0.7, 0.7))
        p2 = at(phi + math.pi + rng.uniform(-0.7, 0.7), r * rng.uniform(1.05, 6),
                length * rng.uniform(-0.7, 0.7))
    elif mode < 0.62:  # same side: both points near one another
        phi = rng.uniform(-math.pi, math.pi)
        p1 = at(phi, r * rng.uniform(1.1, 4), length * rng.uniform(-0.6, 0.6))
        p2 = at(phi + rng.uniform(-1.5, 1.5), r * rng.uniform(1.1, 4),
                length * rng.uniform(-0.6, 0.6))
    elif mode < 0.67:  # one point inside the radius
        phi = rng.uniform(-math.pi, math.pi)
        p1 = at(phi, r * rng.uniform(0.1, 0.95), length * rng.uniform(-0.5, 0.5))
        p2 = at(phi + math.pi, r * rng.uniform(1.5, 5), length * rng.uniform(-0.5, 0.5))
        if rng.uniform() < 0.5:
            p1, p2 = p2, p1
    else:  # anywhere in a box
        p1 = rng.uniform(-5 * r, 5 * r, 3) * np.array([1, 1, length / (5 * r)])
        p2 = rng.uniform(-5 * r, 5 * r, 3) * np.array([1, 1, length / (5 * r)])
    return rounded(p1), rounded(p2)


def sphere_points(rng, r: float, quadrant: str):
    """End points in the sphere frame: mostly roughly opposite (the segment crosses the sphere),
    some at random, some inside, a few through the centre (OpenSim's degenerate branch) and,
    for a constrained quadrant, some close to the sphere on its inactive side (where OpenSim
    finds far-side wraps)."""
    mode = rng.uniform()
    if quadrant != "all" and mode < 0.15:
        d = unit(rng)
        p1 = d * r * rng.uniform(1.05, 1.8)
        e = -d + 0.8 * unit(rng)
        p2 = e / np.linalg.norm(e) * r * rng.uniform(1.05, 1.8)
        axis, sign = "xyz".index(quadrant[1]), 1.0 if quadrant[0] == "+" else -1.0
        p1[axis] = -sign * abs(p1[axis])
        p2[axis] = -sign * abs(p2[axis])
    elif mode < 0.55:
        d = unit(rng)
        p1 = d * r * rng.uniform(1.05, 6)
        e = -d + 0.6 * unit(rng)
        p2 = e / np.linalg.norm(e) * r * rng.uniform(1.05, 6)
    elif mode < 0.6:
        d = unit(rng)
        p1 = d * r * rng.uniform(0.1, 0.95)
        p2 = -d * r * rng.uniform(1.5, 5)
        if rng.uniform() < 0.5:
            p1, p2 = p2, p1
    elif mode < 0.63:  # through the centre
        d = unit(rng)
        p1 = rounded(d * r * rng.uniform(1.5, 4))
        k = sig(rng.uniform(0.5, 2))
        p2 = [-k * c for c in p1]
    else:
        p1 = rng.uniform(-5 * r, 5 * r, 3)
        p2 = rng.uniform(-5 * r, 5 * r, 3)
    return rounded(p1), rounded(p2)


def make(kind: str, rng, per_scenario: int) -> dict:
    scenarios = []
    # (quadrant, single_wrap, visualization, scale): every quadrant with one PathWrap and with
    # two (the model's default display hints: visualisation enabled); for the cylinder also
    # with one PathWrap and visualisation disabled (as Moco does: the only case where OpenSim
    # takes its single-wrap shortcut); for the sphere a few metre-scale objects (OpenSim
    # compares a distance with 1 m)
    configs = [(q, True, True, 1.0) for q in QUADRANTS]
    configs += [(q, False, True, 1.0) for q in QUADRANTS]
    if kind == "cylinder":
        configs += [(q, True, False, 1.0) for q in QUADRANTS]
    else:
        configs += [(q, True, True, 10.0) for q in ["all", "+x", "-y", "+z"]]
    for quadrant, single, visualization, scale in configs:
        if kind == "cylinder":
            dims = {"radius": sig(scale * rng.uniform(0.02, 0.08)),
                    "length": sig(scale * rng.uniform(0.1, 0.4))}
        else:
            dims = {"radius": sig(scale * rng.uniform(0.02, 0.08))}
        sc = Scenario(kind, dims, quadrant, single, visualization, rng)
        samples = []
        for _ in range(per_scenario):
            if kind == "cylinder":
                p1, p2 = cylinder_points(rng, dims["radius"], dims["length"])
            else:
                p1, p2 = sphere_points(rng, dims["radius"], quadrant)
            samples.append(sc.evaluate(p1, p2))
        scenarios.append({"quadrant": quadrant, "single_wrap": single,
                          "visualization": visualization, **dims,
                          "samples": samples})
    return {
        "opensim": osim.__version__,
        "generator": "rust/musdisc-core/tests/data/make_wrap_fixtures.py",
        "kind": kind,
        "note": "wrap-object frame; fresh state and reset previous wrap per sample; "
                "length = |p1-r1| + wrap_length + |r2-p2| when wrapped",
        "scenarios": scenarios,
    }


def main() -> None:
    for kind, seed, n in [("cylinder", 20240601, 24), ("sphere", 20240602, 30)]:
        data = make(kind, np.random.default_rng(seed), n)
        text = json.dumps(data, separators=(",", ":"))
        out = HERE / f"wrap_{kind}.json"
        out.write_text(text + "\n")
        samples = [s for sc in data["scenarios"] for s in sc["samples"]]
        print(f"{out.name}: {len(samples)} samples, {sum(s['wrapped'] for s in samples)} wrapped,"
              f" {len(text) / 1000:.0f} kB")


if __name__ == "__main__":
    main()
