"""The bone-crossing check: segment-mesh intersection on analytic meshes, the end margins, the
force shares, bones moving with their bodies, and the LHDL hip's straight lines."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from musdisc import _core
from musdisc.discretise.crossing import Bone, crossings, lines_in_pose, trimmed_segments


def _bone(mesh: trimesh.Trimesh, name: str = "bone", body: str = "b") -> Bone:
    return Bone(name, body, _core.TriangleMesh(np.ascontiguousarray(mesh.vertices, dtype=np.float64),
                                               np.ascontiguousarray(mesh.faces, dtype=np.int64)))


BOX = trimesh.creation.box(extents=(0.02, 0.02, 0.02))  # [-10, 10] mm cube
SPHERE = trimesh.creation.icosphere(subdivisions=4, radius=0.015)


def test_a_segment_through_a_box_meets_it_twice_at_its_faces():
    m = _bone(BOX).mesh
    counts, t = m.segment_hits(np.array([[-0.03, 0.001, 0.002]]), np.array([[0.03, 0.001, 0.002]]))
    assert counts == [2]
    np.testing.assert_allclose(t, [1 / 3, 2 / 3], atol=1e-12)


def _brute_force_counts(mesh: trimesh.Trimesh, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Segment-triangle meetings by plain numpy: where the segment's line meets each
    triangle's plane (t in [0, 1]), the barycentric coordinates of that point."""
    tri = mesh.triangles
    out = np.zeros(len(a), dtype=int)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    for k in range(len(a)):
        d = b[k] - a[k]
        den = n @ d
        t = np.einsum("ij,ij->i", n, tri[:, 0] - a[k]) / np.where(den == 0, np.nan, den)
        x = a[k] + t[:, None] * d
        bary = trimesh.triangles.points_to_barycentric(tri, x)
        ok = (t >= 0) & (t <= 1) & (bary >= -1e-12).all(axis=1)
        out[k] = int(ok.sum())
    return out


def test_the_hits_agree_with_brute_force_and_the_analytic_sphere():
    rng = np.random.default_rng(3)
    a = rng.uniform(-0.04, 0.04, (200, 3))
    b = rng.uniform(-0.04, 0.04, (200, 3))
    counts, _ = _bone(SPHERE).mesh.segment_hits(a, b)
    d = b - a
    np.testing.assert_array_equal(counts, _brute_force_counts(SPHERE, a, b))
    # and the analytic sphere: a segment meets it twice iff both ends are outside and the line
    # passes within the radius between them (the faceted sphere is within 0.2 mm of the ideal)
    r = 0.015
    t = np.clip(-np.einsum("ij,ij->i", a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    near = np.linalg.norm(a + t[:, None] * d, axis=1)
    outside = (np.linalg.norm(a, axis=1) > r + 1e-3) & (np.linalg.norm(b, axis=1) > r + 1e-3)
    clear = outside & ((near < r - 1e-3) | (near > r + 1e-3))
    np.testing.assert_array_equal(np.asarray(counts)[clear] == 2, near[clear] < r)


def test_lines_through_and_beside_a_box_and_the_force_share():
    through = [[-0.03, 0.0, 0.0], [0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]
    beside = [[-0.03, 0.0105, 0.0], [0.0, 0.0105, 0.0], [0.03, 0.0105, 0.0]]
    bent = [[-0.03, 0.0, 0.0], [0.0, 0.03, 0.0], [0.03, 0.0, 0.0]]  # a via point takes it around
    for paths, crossing in (([through, through], [True, True]), ([beside, beside], [False, False])):
        c = crossings(np.array(paths), [_bone(BOX)])
        assert c.crosses.tolist() == crossing
    c = crossings(np.array([through, bent]), [_bone(BOX, "cube")])
    assert c.crosses.tolist() == [True, False] and c.bones == (("cube",), ())
    assert c.force_share == pytest.approx(0.5)
    # the force shares weigh the lines: 3:1
    c = crossings(np.array([through, bent]), [_bone(BOX)], shares=np.array([1.5, 0.5]))
    assert c.force_share == pytest.approx(0.75) and c.share_pct == pytest.approx(75.0)


def test_a_line_ending_inside_a_bone_touches_it_but_does_not_cross_it():
    into = np.array([[[-0.03, 0.0, 0.0], [-0.007, 0.0, 0.0]]])  # ends 3 mm inside the cube
    c = crossings(into, [_bone(BOX)])
    assert not c.crosses[0] and c.touches[0]
    # 1 mm inside, approached head on: within the 2 mm end margin, it does not even touch
    c = crossings(np.array([[[-0.03, 0.0, 0.0], [-0.009, 0.0, 0.0]]]), [_bone(BOX)])
    assert not c.crosses[0] and not c.touches[0]


def test_the_end_margins_are_path_length():
    p = np.array([[[0.0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0]]])
    a, b = trimmed_segments(p, 0.002)
    np.testing.assert_allclose(a[0], [[0.002, 0, 0], [0.01, 0, 0]])
    np.testing.assert_allclose(b[0], [[0.01, 0, 0], [0.01, 0.008, 0]])
    # a line shorter than both margins is checked nowhere (its segments collapse)
    a, b = trimmed_segments(np.array([[[0.0, 0, 0], [0.003, 0, 0]]]), 0.002)
    np.testing.assert_allclose(a, b)


def test_bones_move_with_their_bodies_and_unknown_motions_are_not_checked():
    line = np.array([[[-0.03, 0.05, 0.0], [0.03, 0.05, 0.0]]])  # 5 cm above the cube
    up = np.eye(4)
    up[1, 3] = 0.05
    assert not crossings(line, [_bone(BOX)]).crosses[0]
    assert crossings(line, [_bone(BOX)], [up]).crosses[0]
    c = crossings(line, [_bone(BOX, "cube")], [None])
    assert not c.crosses[0] and c.unchecked == ("cube",)
    # the insertion side of a line moves with the pose, the origin side stays
    rot = np.eye(4)
    rot[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    path = np.array([[[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]])
    moved = lines_in_pose(path, ["origin", "origin", "insertion"], rot)
    np.testing.assert_allclose(moved[0], [[0, 0, 0], [0.1, 0, 0], [0, 0.2, 0]], atol=1e-15)


def test_the_core_mesh_refuses_bad_faces():
    from musdisc.errors import MusdiscError

    with pytest.raises(MusdiscError, match="vertex indices below 3"):
        _core.TriangleMesh(np.eye(3), np.array([[0, 1, 5]]))


def test_lhdl_straight_lines_cross_the_bones(lhdl_manifest):
    """The issue's finding at the CT pose: every psoas and iliacus line passes through the femur;
    gluteus maximus partly; moving every line 1 m away from the bones crosses nothing."""
    import musdisc
    from musdisc.discretise.crossing import bone_meshes
    from musdisc.discretise.lines import build

    ds = musdisc.load_dataset(lhdl_manifest)
    bones = bone_meshes(ds)
    femur = next(b.name for b in bones if b.name.endswith(".123"))
    share = {}
    for m in ds.muscles:
        core = build(m)
        lines = core.lines(40, "equal-area") if m.name != "psoas_major" else core.lines(44, "equal-area")
        c = crossings(lines, bones, shares=np.asarray(core.line_shares(len(lines), "equal-area")))
        share[m.name] = c
        assert not crossings(lines + [1.0, 0.0, 0.0], bones).crosses.any()
    for name in ("iliacus", "psoas_major"):
        assert share[name].crosses.all() and share[name].by_bone[femur] == pytest.approx(1.0)
    assert 0.2 < share["gluteus_maximus"].force_share < 0.9
