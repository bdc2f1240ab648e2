"""Volume paths (musdisc.multibody.volume_paths): the harmonic field, the paths through the muscle
and their via points, checked on analytic volumes (a straight cylinder, a U round a bone) and on
the LHDL gluteus maximus against the bone meshes."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.discretise.crossing import Bone, crossings, hierarchy
from musdisc.model import Area, Mesh, Muscle
from musdisc.multibody.volume_paths import LEVELS, MuscleVolume, VolumePathError, levels

PITCH = 0.002


def _box(lo, hi, name: str, body: str) -> Mesh:
    """A closed box bone from corner ``lo`` to ``hi`` (m), its faces subdivided to ~4 mm (the
    volume's nearer-bone test uses vertices)."""
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    v, f = trimesh.remesh.subdivide_to_size(np.asarray(b.vertices), np.asarray(b.faces), 0.004)
    return Mesh(name, np.asarray(v) + 0.5 * (lo + hi), np.asarray(f, dtype=np.int64), body=body)


def _bone(mesh: Mesh) -> Bone:
    return Bone(mesh.name, mesh.body, hierarchy(mesh))


def _muscle(origins: np.ndarray, insertions: np.ndarray) -> Muscle:
    return Muscle(
        "m",
        (Area("o", np.asarray(origins, float), "a"),),
        (Area("i", np.asarray(insertions, float), "b"),),
        pcsa_m2=1e-3,
    )


def _grid(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The voxel centres of a box of voxels covering ``lo``..``hi`` (m): (shape, corner)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    shape = np.ceil((hi - lo) / PITCH).astype(int) + 1
    return shape, lo


def _u_volume():
    """An inverted U of muscle (x in +-60 mm, legs 30 mm wide from y = -10 mm, the bar from
    y = 30 to 50 mm, z in +-20 mm) over two box bones side by side (x in -25..0 mm on body "a",
    0..25 mm on body "b", y and z in +-20 mm): the straight lines from the left leg's foot to the
    right leg's cut through both bones; the muscle goes over them."""
    shape, corner = _grid((-0.06, -0.01, -0.02), (0.06, 0.05, 0.02))
    c = corner + PITCH * np.stack(np.meshgrid(*[np.arange(k) for k in shape], indexing="ij"), -1)
    x, y = c[..., 0], c[..., 1]
    inside = (np.abs(x) >= 0.03) | (y >= 0.03)
    bones = (_box((-0.025, -0.02, -0.02), (0.0, 0.02, 0.02), "A", "a"),
             _box((0.0, -0.02, -0.02), (0.025, 0.02, 0.02), "B", "b"))
    g = np.linspace(-0.01, 0.01, 3)
    zz, xx = np.meshgrid(g, g)
    origins = np.column_stack([-0.045 + xx.ravel(), np.full(9, -0.006), zz.ravel()])
    inserts = np.column_stack([0.045 + xx.ravel(), np.full(9, -0.006), zz.ravel()])
    return inside, corner, bones, _muscle(origins, inserts), origins, inserts


def test_the_field_in_a_straight_cylinder_is_linear_and_its_paths_are_straight():
    """A cylinder of muscle (radius 15 mm, 100 mm along z) with its attachment areas the end
    caps: the harmonic field is u = (z - z0) / (z1 - z0) to a voxel's accuracy, and the path of a
    line from a point on one cap to the point opposite on the other is that straight segment."""
    import trimesh

    cyl = trimesh.creation.cylinder(radius=0.015, height=0.1, sections=48)
    mesh = Mesh("vol", np.asarray(cyl.vertices), np.asarray(cyl.faces, dtype=np.int64), source="cylinder")
    g = np.arange(-0.014, 0.0141, 0.002)
    cap = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    cap = cap[np.linalg.norm(cap, axis=1) < 0.0145]  # the whole cap: the field's ends
    o = np.column_stack([cap, np.full(len(cap), -0.05)])
    i = np.column_stack([cap, np.full(len(cap), 0.05)])
    bones = [_box((-0.02, -0.02, -0.08), (0.02, 0.02, -0.052), "A", "a")], [
        _box((-0.02, -0.02, 0.052), (0.02, 0.02, 0.08), "B", "b")
    ]
    vol = MuscleVolume.build(mesh, _muscle(o, i), *bones, gap=0.04)
    assert max(vol.reach_m) < PITCH  # the caps' points are on the volume
    idx = np.argwhere(vol.inside)
    z = (vol.corner + PITCH * idx)[:, 2]
    u = vol.u[tuple(idx.T)]
    assert u.min() == 0.0 and u.max() == 1.0
    lo, hi = z[u == 0].max(), z[u == 1].min()
    mid = (z > lo + 2 * PITCH) & (z < hi - 2 * PITCH)
    np.testing.assert_allclose(u[mid], (z[mid] - lo) / (hi - lo), atol=0.02)
    lines = np.stack([o, i], axis=1)[np.linalg.norm(cap, axis=1) < 0.011]
    o, i = lines[:, 0], lines[:, -1]
    p = vol.paths(lines)
    assert p.shape == (len(o), LEVELS, 3) and len(levels()) == LEVELS
    # off the axis of each straight segment by less than a voxel
    d = p[:, :, :2] - o[:, None, :2]
    assert np.abs(d).max() < PITCH
    pts, sides = vol.vias(lines)
    assert pts.shape[1] == len(sides) >= 4 and sides[0] == "origin" and sides[-1] == "insertion"
    np.testing.assert_array_equal(pts[:, 0], o)
    np.testing.assert_array_equal(pts[:, -1], i)


def test_lines_go_over_the_bones_through_the_u_shaped_muscle():
    """The U over two bones: every straight line crosses both bones; every line's volume path,
    via points included, crosses neither (the check of musdisc.discretise.crossing at the pose as
    digitised), stays in the muscle (within a voxel), and keeps the lines' spread across z (the
    paths do not funnel through one point); the points before the span are on the origin's side
    (x < 0), those after it on the insertion's."""
    inside, corner, bones, m, o, i = _u_volume()
    vol = MuscleVolume.from_voxels(inside, corner, PITCH, m, [bones[0]], [bones[1]], gap=0.03)
    lines = np.stack([o, i], axis=1)
    hier = tuple(_bone(b) for b in bones)
    assert crossings(lines, hier).crosses.all()
    p = vol.paths(lines)
    k = vol._index(p[:, 1:-1].reshape(-1, 3))
    near = np.asarray(vol._tree.query(p[:, 1:-1].reshape(-1, 3))[0])  # type: ignore[attr-defined]
    assert near.max() < PITCH
    assert inside[tuple(k.T)].mean() > 0.95
    pts, sides = vol.vias(lines)
    c = crossings(pts, hier)
    assert not c.crosses.any() and c.force_share == 0.0
    top = pts[:, len(sides) // 2 - 1 : len(sides) // 2 + 1]
    assert top[..., 1].min() > 0.02  # the free span runs over the bones
    assert np.ptp(top[:, 0, 2]) > 0.015  # spread across z as the attachments are (20 mm)
    ko = [j for j, s in enumerate(sides) if s == "origin"]
    ki = [j for j, s in enumerate(sides) if s == "insertion"]
    assert (pts[:, ko[1:], 0] < 0).all() and (pts[:, ki[:-1], 0] > 0).all()


def test_an_attachment_behind_its_bone_reaches_the_muscle_round_it():
    """An origin point 3 mm under the left bone's lower face, a muscle (a wide U: legs at
    |x| >= 60 mm down to y = -30 mm, the bar from y = 24 mm) whose nearest voxel is straight
    above it, through the bone: the path enters the muscle instead at a leg's voxel, whose chord
    from the point keeps off the bone."""
    shape, corner = _grid((-0.08, -0.03, -0.02), (0.08, 0.05, 0.02))
    c = corner + PITCH * np.stack(np.meshgrid(*[np.arange(k) for k in shape], indexing="ij"), -1)
    inside = (np.abs(c[..., 0]) >= 0.06) | (c[..., 1] >= 0.024)
    _, _, bones, _, _, i = _u_volume()
    o = np.array([[-0.0125, -0.023, 0.0]])
    m = _muscle(np.vstack([o, o + [0, 0, 0.002]]), i[:2] + [0.03, 0.0, 0.0])
    vol = MuscleVolume.from_voxels(inside, corner, PITCH, m, [bones[0]], [bones[1]], gap=0.03)
    hier = (_bone(bones[0]),)
    _, nearest = vol._tree.query(o)  # type: ignore[attr-defined]
    chord = np.stack([o[0], vol._centres[int(nearest[0])]])[None]
    assert crossings(chord, hier).crosses.all()
    start = vol._start(o, tuple(b.mesh for b in hier))
    chord = np.stack([o[0], vol._centres[int(start[0])]])[None]
    assert not crossings(chord, hier).crosses.any()
    assert vol._centres[int(start[0])][0] <= -0.06  # a leg's voxel


def test_bad_volumes_are_errors_naming_the_muscle():
    """A surface holding no voxels, and attachment areas both nearest the same voxels, are
    VolumePathErrors (InputErrors) naming the muscle."""
    from musdisc.errors import InputError

    inside, corner, bones, m, o, i = _u_volume()
    with pytest.raises(VolumePathError, match="'m'.*holds 0 voxels"):
        MuscleVolume.from_voxels(np.zeros((4, 4, 4), bool), corner, PITCH, m, [bones[0]], [bones[1]])
    same = _muscle(o, o + [0.0, 0.0, 0.001])
    with pytest.raises(InputError, match="overlap"):
        MuscleVolume.from_voxels(inside, corner, PITCH, same, [bones[0]], [bones[1]])
    with pytest.raises(VolumePathError, match="bone meshes of both"):
        MuscleVolume.from_voxels(inside, corner, PITCH, m, [], [bones[1]])
    split = inside.copy()
    split[split.shape[0] // 2 - 2 : split.shape[0] // 2 + 2] = False
    with pytest.raises(VolumePathError, match="not joined"):
        MuscleVolume.from_voxels(split, corner, PITCH, m, [bones[0]], [bones[1]])


def test_the_core_streamlines_and_pulling_match_the_numpy_oracle():
    """The Rust core's streamlines (VoxelField.trace, both directions) and string pulling
    (pull_straight) against the straightforward numpy implementation of their definitions
    (tests/oracles/numpy_volume_paths.py), on the U over two bones, where the streamlines snap
    back into the muscle at its corners and the pulled chords must keep off both bones."""
    from scipy import ndimage
    from tests.oracles import numpy_volume_paths as oracle

    from musdisc import _core
    from musdisc.discretise.crossing import END_MARGIN_M
    from musdisc.multibody import volume_paths as vp

    inside, corner, bones, m, o, i = _u_volume()
    vol = MuscleVolume.from_voxels(inside, corner, PITCH, m, [bones[0]], [bones[1]], gap=0.03)
    values = np.concatenate([vol.u[..., None], np.moveaxis(vol.grad, 0, -1)], -1)
    near = np.asarray(ndimage.distance_transform_edt(~inside, return_indices=True)[1])  # type: ignore[index]
    starts = vol._centres[vol._start(o, vol._bones[0])]
    kw = dict(step_m=vp.STEP_M, max_steps=vp.MAX_STEPS, end_u=vp.END_U, levels=vp.LEVELS)
    snaps: list[int] = []
    for sign, s in ((1.0, starts), (-1.0, vol._centres[vol._start(i, vol._bones[1])])):
        got = vol._trace(s, sign)
        want = oracle.trace(values, inside, near, corner, PITCH, s, sign, snaps=snaps, **kw)  # type: ignore[arg-type]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # the streamlines leave the U's voxels and are snapped back: the comparison covers it
    assert sum(snaps) > 0
    # pulling: each line's path on the origin's side, against the origin's bones, and the whole
    # path against both bones (a polyline that meets them too)
    paths = list(vol.paths(np.stack([o, i], axis=1)))
    hier = [vol._bones[0][0], vol._bones[1][0]]
    for bones_k in ([hier[0]], hier):
        got = _core.pull_straight([np.ascontiguousarray(p) for p in paths], bones_k, margin_m=END_MARGIN_M)
        want = [oracle.pulled(p, bones_k, END_MARGIN_M) for p in paths]
        assert got == want
        assert all(len(k) >= 3 for k in got)  # round the bones, not straight through
    # and a straight polyline over nothing keeps only its ends
    line = np.linspace([0.0, 0.1, 0.0], [0.1, 0.1, 0.0], 30)
    assert _core.pull_straight([line], hier, margin_m=END_MARGIN_M) == [[0, 29]]
