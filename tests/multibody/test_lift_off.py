"""Lift-off points (musdisc.multibody.lift_off): the vertex normals they are placed along, the
neutral points of the lines without one, and on the LHDL hip the gluteus medius lines that cut
the femur taken off it at every checked pose, with moment arms -dL/dq and OpenSim's."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.discretise.crossing import bone_meshes, crossings
from musdisc.multibody.lift_off import NEUTRAL_M, _with_slots, vertex_normals
from musdisc.multibody.routing import (
    bone_transforms_ground,
    line_specs,
    padded,
    paths_in_pose,
    route_muscle,
    routed_model,
)
from oracles.finite_differences import minus_dl_dq


def _octahedron(r: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0], [0, 0, r], [0, 0, -r]], dtype=float)
    f = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        dtype=np.int64,
    )
    return v, f


def test_vertex_normals_point_outward_whatever_the_winding():
    """On an octahedron about the origin each vertex normal is the vertex's own direction, also
    for the surface wound the other way round."""
    v, f = _octahedron()
    want = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(vertex_normals(v, f), want, atol=1e-12)
    np.testing.assert_allclose(vertex_normals(v, f[:, ::-1]), want, atol=1e-12)


def test_lines_without_a_lift_off_point_get_one_beside_the_segments_end():
    """A slot on the insertion's side: the lifted line takes its own point, the other lines one
    NEUTRAL_M from their insertion along the segment; on the origin's side, from the origin."""
    lines = np.array([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], [[0.0, 0.1, 0.0], [0.0, 0.1, 0.2]]])
    own = np.array([0.09, 0.01, 0.0])
    slot = (0, "insertion")
    pts, sides = _with_slots(lines, ["origin", "insertion"], [slot], [{slot: own}, {}])
    assert sides == ["origin", "insertion", "insertion"]
    np.testing.assert_allclose(pts[0, 1], own)
    np.testing.assert_allclose(pts[1, 1], [0.0, 0.1, 0.2 - NEUTRAL_M], atol=1e-15)
    pts, sides = _with_slots(lines, ["origin", "insertion"], [(0, "origin")], [{}, {}])
    assert sides == ["origin", "origin", "insertion"]
    np.testing.assert_allclose(pts[:, 1], [[NEUTRAL_M, 0, 0], [0, 0.1, NEUTRAL_M]], atol=1e-15)


@pytest.fixture(scope="module")
def gluteus_medius(lhdl_manifest):
    import musdisc
    from musdisc.multibody.rom import link_dataset

    ds = musdisc.load_dataset(lhdl_manifest)
    link, bones = link_dataset(ds), bone_meshes(ds)
    m = ds.muscle("gluteus_medius")
    return ds, link, bones, m, route_muscle(ds, link, m, bones=bones)


def _crossing_lines(link, bones, km, n, surf, shares, qs) -> set[int]:
    out: set[int] = set()
    for q in qs:
        paths = padded(paths_in_pose(km, list(range(n)), q, [surf] * n))
        c = crossings(paths, bones, bone_transforms_ground(link, bones, q), shares)
        out |= set(np.flatnonzero(c.crosses).tolist())
    return out


def test_gluteus_medius_lines_are_lifted_off_the_trochanter(gluteus_medius):
    """Over its fitted trochanter sphere, lines of the large representation (114) still cut the
    femur in some checked pose (the lift-off poses: the ROM study's and 61 angles
    across each hip coordinate's range); with their lift-off points none does, at those poses and
    at adduction angles between them (0.25 deg apart over -30..-25 deg, where one grazes it).
    Each line gets one point more, on the femur; each lift-off point lies outside it; the other
    lines' extra point lies NEUTRAL_M from their neighbouring point."""
    ds, link, bones, m, r = gluteus_medius
    assert r.lift is not None and r.surfaces
    n = 114
    straight, shares = line_specs(link, m, r, n, lift=False)
    lifted, _ = line_specs(link, m, r, n)
    qs = r.lift.poses
    before = _crossing_lines(link, bones, routed_model(link, straight), n, r.surfaces, shares, qs)
    assert len(before) >= 4
    km = routed_model(link, lifted)
    dense = np.tile(km.default_pose, (21, 1))
    dense[:, km.coordinate_index("hip_adduction_r")] = np.radians(np.linspace(-30, -25, 21))
    assert _crossing_lines(link, bones, km, n, r.surfaces, shares, np.vstack([qs, dense])) == set()
    assert not [x for x in r.lift.notes if "still" in x]
    # one slot: removing its point from each lifted line leaves the line without lift-off points
    length = len(straight[0][1])
    assert len(lifted[0][1]) == length + 1
    pairs = list(zip(lifted, straight, strict=True))

    def without(e: int) -> bool:
        return all(np.allclose(np.delete(a[1], e, axis=0), b[1], atol=1e-15) for a, b in pairs)

    e = next(e for e in range(length + 1) if without(e))
    body = lifted[0][2][e]
    assert body == "femur_r" and np.delete(lifted[0][2], e).tolist() == straight[0][2]
    # the slot's point: NEUTRAL_M from a neighbour, or a line's own lift-off point
    gap = np.array(
        [min(np.linalg.norm(s[1][e] - s[1][j]) for j in (e - 1, e + 1) if 0 <= j <= length) for s in lifted]
    )
    moved = np.flatnonzero(gap > 2 * NEUTRAL_M)
    assert set(before) <= set(moved.tolist()) and len(moved) < n // 4
    np.testing.assert_allclose(gap[gap <= 2 * NEUTRAL_M], NEUTRAL_M, rtol=1e-6)
    # the lift-off points lie outside the femur: a ray from each meets the femur an even number of times
    femur = [b for b in bones if link.body_map.get(b.body, b.body) == body]
    x = link.x_db[body]
    for k in moved:
        p_d = x[:3, :3] @ lifted[k][1][e] + x[:3, 3]
        far = p_d + np.array([0.0, 0.0, 2.0])
        hits = sum(b.mesh.segment_hits(p_d[None], far[None])[0][0] for b in femur)
        assert hits % 2 == 0


def test_lifted_moment_arms_are_minus_dl_dq(gluteus_medius):
    """The lines' hip moment arms with their lift-off points are -dL/dq (the points on the femur
    move with it)."""
    ds, link, bones, m, r = gluteus_medius
    specs, _ = line_specs(link, m, r, 114)
    km = routed_model(link, specs)
    rng = np.random.default_rng(5)
    q = np.tile(km.default_pose, (5, 1))
    q[:, 6:9] = rng.uniform(-0.6, 0.6, (5, 3))
    _, arms = km.lengths_and_moment_arms(q)
    np.testing.assert_allclose(arms[:, :, 6:9], minus_dl_dq(km, q, (6, 7, 8)), atol=2e-7)


@pytest.mark.opensim
def test_opensim_loads_the_lifted_lines_with_the_same_moment_arms(gluteus_medius, tmp_path, monkeypatch):
    """The 114 lifted gluteus medius lines written into the LHDL model: OpenSim 4.6 loads them
    with their lift-off points and gives musdisc's moment arms (to 1e-6 m)."""
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.routing import write_routed_osim

    ds, link, bones, m, r = gluteus_medius
    out = tmp_path / "lifted.osim"
    write_routed_osim(ds, link, {m.name: r}, {m.name: 114}, out)
    monkeypatch.chdir(tmp_path)
    model = osim.Model(str(out))
    state = model.initSystem()
    km = KinematicModel.from_osim(out)
    lines = [k for k, name in enumerate(km.muscle_names) if name.startswith("gluteus_medius_")]
    points = len(line_specs(link, m, r, 114)[0][0][1])
    assert len(lines) == 114 and all(len(km.model["muscles"][k]["points"]) == points for k in lines)
    assert points == len(line_specs(link, m, r, 114, lift=False)[0][0][1]) + 1
    coords = model.getCoordinateSet()
    rng = np.random.default_rng(6)
    worst = 0.0
    for _ in range(4):
        q = km.default_pose.copy()
        q[6:9] = rng.uniform(-0.5, 0.5, 3)
        for i, name in enumerate(km.coordinate_names):
            coords.get(name).setValue(state, float(q[i]), False)
        model.realizePosition(state)
        _, ma = km.lengths_and_moment_arms(q)
        for k in lines:
            mu = model.getMuscles().get(km.muscle_names[k])
            for c in (6, 7, 8):
                rr = mu.computeMomentArm(state, coords.get(km.coordinate_names[c]))
                worst = max(worst, abs(rr - ma[0, k, c]))
    assert worst < 1e-6
