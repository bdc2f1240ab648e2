"""Lines routed around bone (musdisc.multibody.routing): the fitted surfaces, the geodesic arcs,
the routed lines' moment arms against -dL/dq, the no-crossing check over the range of motion,
the manifest key, and the export that OpenSim 4.6 loads with the same moment arms."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.discretise.crossing import bone_meshes, crossings
from musdisc.multibody.routing import (
    CLEARANCE_M,
    WrapSurface,
    _arc,
    attachment_cylinder,
    bone_transforms_ground,
    fit_surface,
    line_specs,
    padded,
    paths_in_pose,
    probe_poses,
    route_muscle,
    routed_model,
    sample_wrap_arcs,
    sample_wrap_arcs_many,
)
from oracles.finite_differences import minus_dl_dq


def _sphere_points(c, r, n=400, seed=1):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    u = u[u[:, 2] > 0.3]  # a cap, as a bone region is
    return c + r * u


def test_a_sphere_is_fitted_to_a_rounded_region_and_encloses_it():
    c, r = np.array([0.1, 0.2, -0.4]), 0.024
    v = _sphere_points(c, r)
    s = fit_surface("w", "femur", v, np.empty((0, 3)))
    assert s.kind == "sphere"
    np.testing.assert_allclose(s.centre, c, atol=1e-9)
    assert s.radius == pytest.approx(r + CLEARANCE_M, abs=1e-9)
    assert s.contains(v).all()  # every region vertex inside


def test_attachment_points_stay_outside_the_surface():
    c, r = np.array([0.0, 0.0, 0.0]), 0.03
    keep = np.array([[0.0, 0.0, 0.025]])  # an attachment inside the region's sphere
    s = fit_surface("w", "femur", _sphere_points(c, r), keep)
    assert s.radius == pytest.approx(0.025 - CLEARANCE_M, abs=1e-9) and not s.contains(keep).any()


def test_an_attachment_cylinder_encloses_a_long_region_and_leaves_the_nearest_attachment_out():
    """A long bone region (a condyle-like bulge on a 15 mm shaft, 120 mm along z) whose sphere
    would be far too large, and an attachment 10 mm beyond its end just outside the bulge's
    radius: the cylinder encloses every region vertex by the clearance, keeps the attachment
    (and a via point) outside by at least as much, runs along the region; a farther attachment
    inside its radius does not count (its lines pass unwrapped), one as close as the bulge does."""
    rng = np.random.default_rng(2)
    z = rng.uniform(0.0, 0.12, 3000)
    phi = rng.uniform(0, 2 * np.pi, 3000)
    r = 0.015 + 0.02 * np.clip((z - 0.08) / 0.04, 0, 1) * (np.cos(phi) > 0)  # a lateral bulge
    v = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    near = np.array([[0.042, 0.0, 0.13], [0.041, 0.003, 0.131]])
    far = np.array([[0.005, 0.0, -0.3]])  # the other end's attachment, inside any such cylinder
    via = np.array([[0.0, -0.045, 0.06]])
    s = attachment_cylinder("c", "femur", v, [(far, False), (near, False), (via, True)])
    assert s is not None and s.kind == "cylinder" and s.axis is not None
    assert s.contains(v).all()
    assert not s.contains(np.vstack([near, via]), margin=CLEARANCE_M).any()
    assert abs(s.axis @ [0.0, 0.0, 1.0]) > np.cos(np.radians(15))
    assert s.length > 0.12
    # an attachment inside the bulge leaves no margin: no cylinder
    assert attachment_cylinder("c", "femur", v, [(np.array([[0.03, 0.0, 0.11]]), False)]) is None


def test_a_cylinder_frame_has_its_axis_as_z():
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    s = WrapSurface("c", "b", "cylinder", np.zeros(3), 0.01, axis, 0.1)
    a, b, c = s.orientation()
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    np.testing.assert_allclose((rx @ ry @ rz)[:, 2], axis, atol=1e-12)


def test_the_arc_between_tangent_points_is_the_great_circle():
    s = WrapSurface("s", "b", "sphere", np.array([0.01, 0.0, 0.0]), 0.02)
    t1 = s.centre + 0.02 * np.array([1.0, 0.0, 0.0])
    t2 = s.centre + 0.02 * np.array([0.0, 1.0, 0.0])
    path = np.array([[0.05, -0.05, 0.0], t1, t2, [-0.05, 0.05, 0.0]])
    out = sample_wrap_arcs(path, [0, 1, 1, 0], np.stack([np.eye(4), np.eye(4)]), [s], {"b": 1}, 0.001)
    inner = out[2:-2]
    assert len(inner) > 20
    np.testing.assert_allclose(np.linalg.norm(inner - s.centre, axis=1), 0.02, atol=1e-12)
    assert np.allclose(inner[:, 2], 0.0)  # in the plane of the two tangent points and the centre


def test_arcs_of_many_paths_at_once_are_each_paths_own():
    """Sampling many paths together (a sphere on body 1, a cylinder on body 2, paths with and
    without tangent points on them) gives every path the samples it gets alone, each sample on its
    surface, and leaves the paths' own points in place."""
    sph = WrapSurface("s", "b1", "sphere", np.array([0.01, 0.0, 0.0]), 0.02)
    ax = np.array([0.0, 0.6, 0.8])
    cyl = WrapSurface("c", "b2", "cylinder", np.array([0.0, 0.1, 0.0]), 0.015, ax, 0.2)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    x = np.stack([np.eye(4)] * 3)
    x[2, :3, :3], x[2, :3, 3] = rot, [0.02, -0.01, 0.03]  # body 2 moved: arcs in its frame

    def on_cyl(phi, h):
        e1 = np.cross(ax, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ax, e1)
        local = cyl.centre + 0.015 * (np.cos(phi) * e1 + np.sin(phi) * e2) + h * ax
        return rot @ local + x[2, :3, 3]

    t1, t2 = sph.centre + 0.02 * np.array([1.0, 0.0, 0.0]), sph.centre + 0.02 * np.array([0.0, 0.6, 0.8])
    paths = [
        ([0, 1, 1, 0], np.array([[0.05, -0.05, 0.0], t1, t2, [-0.05, 0.05, 0.0]])),
        ([0, 0], np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])),
        ([0, 2, 2, 1, 1, 0], np.array([[0.2, 0, 0], on_cyl(0.1, 0), on_cyl(2.0, 0.03), t2, t1, [0, 0, 0.1]])),
        ([1, 1], np.array([t1, [0.3, 0.0, 0.0]])),  # one end on the sphere only: no arc
    ]
    many = sample_wrap_arcs_many(paths, x, [sph, cyl], {"b1": 1, "b2": 2}, 0.001)
    for (b, p), got in zip(paths, many, strict=True):
        alone = sample_wrap_arcs(p, b, x, [sph, cyl], {"b1": 1, "b2": 2}, 0.001)
        np.testing.assert_array_equal(got, alone)
        assert all(any(np.allclose(q, g) for g in got) for q in p)  # the path's points kept
    assert len(many[1]) == 2 and len(many[3]) == 2 and len(many[0]) > 20
    arc_s = many[0][2:-2]
    np.testing.assert_allclose(np.linalg.norm(arc_s - sph.centre, axis=1), 0.02, atol=1e-12)
    np.testing.assert_allclose(arc_s, _arc(sph, t1, t2, 0.001), atol=1e-15)  # one arc at a time
    # the cylinder's samples of path 2, back in body 2's frame, lie on the cylinder
    g = many[2][1:-1]
    local = (g[np.abs(np.linalg.norm(g - sph.centre, axis=1) - 0.02) > 1e-9] - x[2, :3, 3]) @ rot
    d = local - cyl.centre
    r = np.linalg.norm(d - np.outer(d @ ax, ax), axis=1)
    assert len(local) > 20
    np.testing.assert_allclose(r, 0.015, atol=1e-12)


@pytest.fixture(scope="module")
def lhdl(lhdl_manifest):
    import musdisc
    from musdisc.multibody.rom import link_dataset

    ds = musdisc.load_dataset(lhdl_manifest)
    return ds, link_dataset(ds), bone_meshes(ds)


def _crossing(link, bones, km, n, surf, shares, q):
    paths = padded(paths_in_pose(km, list(range(n)), q, [surf] * n))
    return crossings(paths, bones, bone_transforms_ground(link, bones, q), shares).force_share


def test_routing_takes_the_iliacus_lines_off_the_bones(lhdl):
    """Straight, every iliacus line passes through the femur in most poses; routed, no line crosses
    bone at any probe pose of the range of motion: the lines tunnelling through the ilium between
    the iliac fossa and the brim via point go over a pelvic sphere (found by the routing's try with
    spheres up to LARGE_RADIUS_M while fitting), the hip-centred and femoral spheres take the
    rest."""

    ds, link, bones = lhdl
    m = ds.muscle("iliacus")
    r = route_muscle(ds, link, m, bones=bones)
    assert r.surfaces and all(s.kind == "sphere" for s in r.surfaces)
    qs = probe_poses(link)
    n = 20
    straight, shares = line_specs(link, m, None, n)
    routed, _ = line_specs(link, m, r, n)
    ks, kr = routed_model(link, straight), routed_model(link, routed)
    before = np.array([_crossing(link, bones, ks, n, [], shares, q) for q in qs])
    after = np.array([_crossing(link, bones, kr, n, r.surfaces, shares, q) for q in qs])
    assert before.max() == pytest.approx(1.0) and after.max() == 0.0 and r.crossing_pct == 0.0
    (pelvic,) = [s for s in r.surfaces if s.body == "pelvis"]
    assert any("spheres up to" in n for n in r.notes) and pelvic.kind == "sphere"


def test_routed_moment_arms_are_minus_dl_dq(lhdl, monkeypatch):
    """Over one sphere (a geodesic), OpenSim's moment arm of each routed line is -dL/dq (gluteus
    medius' chapter lines over their trochanter sphere: the volume paths off)."""
    import musdisc.multibody.routing as routing

    monkeypatch.setattr(routing, "VOLUME_PATHS", False)
    ds, link, bones = lhdl
    m = ds.muscle("gluteus_medius")
    r = route_muscle(ds, link, m, bones=bones)
    assert len(r.surfaces) == 1
    specs, _ = line_specs(link, m, r, 12)
    km = routed_model(link, specs)
    rng = np.random.default_rng(2)
    q = np.tile(km.default_pose, (6, 1))
    q[:, 6:9] = rng.uniform(-0.6, 0.6, (6, 3))
    _assert_minus_dl_dq_and_wrapped(km, q, len(specs[0][1]))


def _assert_minus_dl_dq_and_wrapped(km, q: np.ndarray, points: int, atol: float = 2e-7) -> None:
    """The hip moment arms of every line of ``km`` at poses ``q`` are -dL/dq (central differences,
    h = 1e-7 rad) to ``atol`` metres, and some line wraps in some pose (more than its ``points``
    path points: the check is not of straight lines only)."""
    _, arms = km.lengths_and_moment_arms(q)
    fd = minus_dl_dq(km, q, (6, 7, 8))
    np.testing.assert_allclose(arms[:, :, 6:9], fd, atol=atol)
    assert np.abs(fd).max(axis=(0, 1)).min() > 0.01  # moment arms of centimetres
    n = len(km.muscle_names)
    n_pts = [len(km.core.path_points(k, [float(v) for v in qq])[0]) for k in range(n) for qq in q]
    assert max(n_pts) > points


@pytest.fixture(scope="module")
def gluteus_maximus(lhdl):
    ds, link, bones = lhdl
    m = ds.muscle("gluteus_maximus")
    return m, route_muscle(ds, link, m, bones=bones)


def test_gluteus_maximus_goes_through_its_volume_and_off_the_bones(lhdl, gluteus_maximus):
    """Gluteus maximus (its segmented volume in the manifest): the routing keeps the volume paths,
    which leave no force through bone at any probe pose (the chapter's lines over fitted surfaces
    leave about two thirds in the worst one); at the pose as digitised none of 137 lines (the
    large representation) crosses a bone, where a third of the straight lines do; the notes say
    that the iliotibial insertion lies far outside the segmented volume."""
    from musdisc.discretise.lines import build
    from musdisc.multibody.routing import routed_lines, routed_muscle

    ds, link, bones = lhdl
    m, r = gluteus_maximus
    assert r.volume is not None and r.crossing_pct == 0.0 and r.mean_crossing_pct == 0.0
    tried = [n for n in r.notes if n.startswith("joint surface tried")]
    assert tried and "sphere 0.0%" in tried[0]
    assert not [v for v in routed_muscle(m, r.volume)[0].vias]
    # the segmented volume ends at the thigh, the iliotibial insertion 0.3 m below it: said
    far = [n for n in r.notes if n.startswith("insertion points lie up to")]
    assert far and r.volume.reach_m[1] > 0.25 and r.volume.reach_m[0] < 0.03
    core = build(routed_muscle(m, r.volume)[0])
    lines = np.asarray(core.lines(137, "equal-area"))
    shares = np.asarray(core.line_shares(137, "equal-area"))
    pts, sides = r.volume.vias(lines)
    assert crossings(pts, bones, shares=shares).force_share == 0.0
    straight = np.asarray(build(m).lines(137, "equal-area"))
    assert crossings(straight, bones).force_share > 0.25
    local, bodies = routed_lines(link, routed_muscle(m, r.volume)[0], lines, r.volume)
    o, i = link.muscle_bodies(m)
    assert bodies == [o if sd == "origin" else i for sd in sides] and local.shape == pts.shape


def test_volume_routed_moment_arms_are_minus_dl_dq(lhdl, gluteus_maximus):
    """Gluteus maximus' volume paths over their spheres: each line's moment arm is -dL/dq (finite
    differences of the routed length) in the probe poses and random hip poses, and lines do wrap."""
    ds, link, bones = lhdl
    m, r = gluteus_maximus
    specs, _ = line_specs(link, m, r, 12)
    km = routed_model(link, specs)
    rng = np.random.default_rng(5)
    q = np.tile(km.default_pose, (8, 1))
    q[:, 6:9] = rng.uniform(-0.6, 0.6, (8, 3))
    q = np.vstack([probe_poses(link), q])
    _assert_minus_dl_dq_and_wrapped(km, q, len(specs[0][1]))


def test_a_chapter4_level_takes_the_volume_paths(lhdl, gluteus_maximus):
    """A Chapter 4 level of a muscle routed through its volume (``_level_muscles``): every line has
    the volume paths' points on the origin body, then the insertion body, in those bodies' frames
    (mapped back to the dataset frame, MuscleVolume.vias' points), its fibre and tendon slack
    lengths scale with the length of that path, and it wraps the muscle's fitted surfaces."""
    from types import SimpleNamespace

    from musdisc.discretise.lines import build
    from musdisc.multibody.routing import routed_muscle
    from musdisc.studies.chapter4 import StudyMuscle, _level_muscles

    ds, link, _ = lhdl
    m, r = gluteus_maximus
    core = build(routed_muscle(m, r.volume)[0])
    tpl = {"length": 0.2, "optimal_fiber_length": 0.15, "tendon_slack_length": 0.05}
    s = StudyMuscle(m, None, link, 1000.0, template=tpl, dataset=ds, routing=r)  # type: ignore[arg-type]
    (dm,) = _level_muscles(SimpleNamespace(scheme="equal-area"), s, core, 12)  # type: ignore[arg-type]
    pts, sides = r.volume.vias(np.asarray(core.lines(12, "equal-area")))
    o, i = link.muscle_bodies(m)
    assert dm.bodies == tuple(o if sd == "origin" else i for sd in sides)
    x = [link.x_db[b] for b in dm.bodies]
    back = np.stack([dm.lines[:, j] @ x[j][:3, :3].T + x[j][:3, 3] for j in range(len(x))], axis=1)
    np.testing.assert_allclose(back, pts, atol=1e-12)
    length = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    lopt = [p["optimal_fiber_length"] for p in dm.line_properties]
    np.testing.assert_allclose(lopt, 0.15 * length / 0.2, rtol=1e-12)
    assert dm.wraps == tuple(w.name for w in r.surfaces) and dm.wraps


def test_path_points_of_many_lines_and_poses_in_one_call_are_path_points(lhdl, monkeypatch):
    """The batch entry point (path_points_many) gives, line by line and pose by pose, the bodies
    and points of Kinematics.path_points (gluteus medius' chapter lines over their trochanter
    sphere: the volume paths off)."""
    import musdisc.multibody.routing as routing
    from musdisc import _core

    monkeypatch.setattr(routing, "VOLUME_PATHS", False)
    ds, link, bones = lhdl
    m = ds.muscle("gluteus_medius")
    r = route_muscle(ds, link, m, bones=bones)
    specs, _ = line_specs(link, m, r, 9)
    km = routed_model(link, specs)
    qs = probe_poses(link)[::3]
    muscles = [4, 0, 8, 2]
    bodies, pts, off = _core.path_points_many(km.core, muscles, qs)
    assert len(off) == len(qs) * len(muscles) + 1
    wrapped = 0
    for i, q in enumerate(qs):
        for j, k in enumerate(muscles):
            b, p = km.core.path_points(k, [float(v) for v in q])
            a, e = off[i * len(muscles) + j], off[i * len(muscles) + j + 1]
            assert list(bodies[a:e]) == list(b)
            np.testing.assert_array_equal(pts[a:e], p)
            wrapped += len(b) > len(specs[k][1])
    assert wrapped > 0


def test_the_joint_axis_is_the_hips_flexion_axis(lhdl):
    """joint_axis: the first rotation of the LHDL hip's CustomJoint, in the pelvis frame, is the
    axis about which hip flexion turns the femur (the femur's angular velocity per unit flexion,
    by finite differences of the body transforms), through the hip centre."""
    from musdisc.multibody.routing import joint_axis

    _, link, _ = lhdl
    ja = joint_axis(link, "hip_r")
    assert ja is not None
    body, centre, axis = ja
    km = link.km
    assert body == "pelvis"
    k = km.coordinate_index("hip_flexion_r")
    q = np.asarray(km.default_pose, float)
    h = 1e-6
    qp, qm = q.copy(), q.copy()
    qp[k] += h
    qm[k] -= h
    ip, ie = km.body_names.index("pelvis"), km.body_names.index("femur_r")
    x = km.body_transforms(np.stack([qp, qm, q]))
    rel = [np.linalg.inv(xx[ip]) @ xx[ie] for xx in x]
    w = (rel[0][:3, :3] - rel[1][:3, :3]) / (2 * h) @ rel[2][:3, :3].T
    omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
    np.testing.assert_allclose(omega / np.linalg.norm(omega), axis, atol=1e-6)
    # the hip centre (femur frame) sits at ``centre`` in the pelvis frame in every flexion angle
    (hjc,) = link.joint_centres(next(m for m in lhdl[0].muscles if m.name == "psoas_major"))
    xi = np.linalg.inv(link.x_db["femur_r"])
    c_femur = xi[:3, :3] @ hjc.point + xi[:3, 3]
    for xx in rel:
        np.testing.assert_allclose(xx[:3, :3] @ c_femur + xx[:3, 3], centre, atol=1e-9)


def test_psoas_wraps_a_pelvic_cylinder_and_crosses_no_bone(lhdl):
    """Psoas major: the hip-centred sphere cannot both leave its pelvic-brim via point outside and
    clear the iliopubic bone beyond it; the routing keeps the cylinder about the hip's flexion axis
    fixed to the pelvis (the via point outside it), and with it no routed line (arcs sampled)
    crosses a bone at any probe pose, where every straight line does in most poses. Over the
    cylinder OpenSim's moment arm (as musdisc computes it) is -dL/dq (finite differences of the
    routed length) only to about a millimetre: a path with one WrapCylinder gets OpenSim's
    unadjusted tangent points, which are not those of the shortest path (a sphere's are)."""
    from musdisc.multibody.routing import joint_axis

    ds, link, bones = lhdl
    m = ds.muscle("psoas_major")
    r = route_muscle(ds, link, m, bones=bones)
    assert [(s.kind, s.body) for s in r.surfaces] == [("cylinder", "pelvis")], r.notes
    (s,) = r.surfaces
    ja = joint_axis(link, "hip_r")
    assert ja is not None and s.axis is not None
    _, centre, axis = ja
    np.testing.assert_allclose(s.centre, centre)
    np.testing.assert_allclose(s.axis, axis)
    xi = np.linalg.inv(link.x_db["pelvis"])  # the via point (dataset frame, m) in the pelvis frame
    d = xi[:3, :3] @ np.asarray(m.vias[0].points[0], float) + xi[:3, 3] - s.centre
    assert np.linalg.norm(d - (d @ s.axis) * s.axis) > s.radius
    assert r.crossing_pct == 0.0
    qs = probe_poses(link)
    n = 20
    straight, shares = line_specs(link, m, None, n)
    routed, _ = line_specs(link, m, r, n)
    ks, kr = routed_model(link, straight), routed_model(link, routed)
    before = np.array([_crossing(link, bones, ks, n, [], shares, q) for q in qs])
    after = np.array([_crossing(link, bones, kr, n, r.surfaces, shares, q) for q in qs])
    assert (before > 1.0 - 1e-9).mean() > 0.5
    assert after.max() == 0.0
    rng = np.random.default_rng(3)
    q = np.tile(kr.default_pose, (6, 1))
    q[:, 6:9] = rng.uniform(-0.6, 0.6, (6, 3))
    q = np.vstack([[p.q for p in link.poses()], q])
    _, arms = kr.lengths_and_moment_arms(q)
    fd = minus_dl_dq(kr, q, (6, 7, 8))
    np.testing.assert_allclose(arms[:, :, 6:9], fd, atol=1.5e-3)
    assert np.abs(fd).max(axis=(0, 1)).min() > 0.01  # moment arms of centimetres, so 1.5 mm is a test
    n_pts = [len(kr.core.path_points(k, [float(v) for v in qq])[0]) for k in range(n) for qq in q]
    assert max(n_pts) == len(routed[0][1]) + 2  # lines do wrap the cylinder


def test_the_manifest_routing_key(tmp_path, lhdl_manifest):
    import musdisc
    from musdisc.errors import InputError
    from musdisc.multibody.routing import routing_of

    """Without the key the routing is "bone" where the manifest has bone meshes and a [kinematics]
    model (LHDL), "straight" where it has no meshes (the synthetic shapes) or no model to move
    them with; the key overrides the default both ways and a bad value is an error."""
    from musdisc.datasets import synthetic_manifest

    text = lhdl_manifest.read_text()
    assert routing_of(musdisc.load_dataset(lhdl_manifest)) == "bone"
    assert routing_of(musdisc.load_dataset(synthetic_manifest())) == "straight"
    for value, want in (('"bone"', "bone"), ('"straight"', "straight"), ('"around"', None)):
        p = tmp_path / f"m{want}.toml"
        p.write_text(text.replace('frames = "body"', f'frames = "body"\nrouting = {value}'))
        if want:
            assert routing_of(musdisc.load_dataset(p)) == want
        else:
            with pytest.raises(InputError, match='routing must be "straight"'):
                musdisc.load_dataset(p)
    # bone meshes but no [kinematics] table (no model): straight
    start = text.index("[kinematics]")
    end = text.find("\n[", start + 1)
    p = tmp_path / "no_model.toml"
    p.write_text(text[:start] + (text[end:] if end > 0 else ""))
    ds = musdisc.load_dataset(p)
    assert ds.meshes and "model" not in ds.kinematics
    assert routing_of(ds) == "straight"
    # convergence, build and validate say so when they route by default
    from argparse import Namespace

    from musdisc.cli import _routed_by_default

    lhdl = musdisc.load_dataset(lhdl_manifest)
    assert _routed_by_default(Namespace(routing=None), lhdl)
    assert not _routed_by_default(Namespace(routing="bone"), lhdl)
    assert not _routed_by_default(Namespace(routing=None), musdisc.load_dataset(tmp_path / "mbone.toml"))
    assert not _routed_by_default(Namespace(routing=None), ds)


@pytest.mark.opensim
def test_opensim_loads_the_routed_lines_with_the_same_moment_arms(lhdl_manifest, tmp_path, monkeypatch):
    """All four muscles, gluteus maximus' volume paths included: OpenSim 4.6 loads the routed
    model and its moment arms are musdisc's (to 1e-6 m; they agree to about 1e-15 m), in poses
    where the lines wrap (the test counts tangent points on gluteus maximus' spheres and on
    psoas' pelvic cylinder)."""
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from musdisc.cli import main
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.routing import _xyz_rotation

    out = tmp_path / "routed.osim"
    args = ["build", str(lhdl_manifest), "--lines", "6", "--routing", "bone", "--osim", str(out)]
    assert main(args) == 0
    assert "WrapSphere" in out.read_text() and "WrapCylinder" in out.read_text()  # psoas: the pelvic cylinder
    monkeypatch.chdir(tmp_path)
    model = osim.Model(str(out))
    state = model.initSystem()
    km = KinematicModel.from_osim(out)
    assert {km.muscle_names[k].rsplit("_", 1)[0] for k in range(len(km.muscle_names))} >= {
        "gluteus_maximus", "gluteus_medius", "iliacus", "psoas_major"
    }
    coords = model.getCoordinateSet()
    rng = np.random.default_rng(4)
    worst, n, wrapped = 0.0, 0, 0
    on_surface: dict[str, int] = {}
    for j in range(11):
        q = km.default_pose.copy()
        q[6:9] = rng.uniform(-0.5, 0.5, 3)
        if j >= 8:  # deep flexion, where gluteus maximus wraps its spheres
            q[6:9] = [1.0 + 0.25 * (j - 8), *rng.uniform(-0.2, 0.2, 2)]
        for i, name in enumerate(km.coordinate_names):
            coords.get(name).setValue(state, float(q[i]), False)
        model.realizePosition(state)
        _, ma = km.lengths_and_moment_arms(q)
        x = km.body_transforms(q)[0]
        for k in range(model.getMuscles().getSize()):
            mu = model.getMuscles().get(k)
            mi = km.muscle_index(mu.getName())
            _, pts = km.core.path_points(mi, [float(v) for v in q])
            wrapped += len(pts) > 3
            for w in km.model["muscles"][mi].get("wraps", []):
                xi = np.linalg.inv(x[w["body"]])
                d = np.asarray(pts) @ xi[:3, :3].T + xi[:3, 3] - np.asarray(w["offset"]["translation"])
                if w["type"] == "WrapCylinder":
                    ax = _xyz_rotation(*w["offset"]["orientation"])[:, 2]
                    d = d - np.outer(d @ ax, ax)
                if w["type"] == "WrapEllipsoid":
                    # |x / dims| in the ellipsoid's frame; OpenSim's tangent points meet it to ~4e-5
                    e = d @ _xyz_rotation(*w["offset"]["orientation"]) / np.asarray(w["dimensions"])
                    hits = int((np.abs(np.linalg.norm(e, axis=1) - 1.0) < 1e-4).sum())
                else:
                    hits = int((np.abs(np.linalg.norm(d, axis=1) - w["radius"]) < 1e-9).sum())
                on_surface[w["name"]] = on_surface.get(w["name"], 0) + hits
            for c in km.spanned(mi):
                r = mu.computeMomentArm(state, coords.get(km.coordinate_names[c]))
                worst = max(worst, abs(r - ma[0, mi, c]))
                n += 1
    assert n > 200 and wrapped > 0 and worst < 1e-6
    kinds = {w["name"]: w["type"] for mu in km.model["muscles"] for w in mu.get("wraps", [])}
    assert kinds["psoas_major_wrap_joint"] == "WrapCylinder"
    assert on_surface.get("psoas_major_wrap_joint", 0) > 0, on_surface
    # gluteus maximus through its volume: more path points than the chapter's lines, its spheres met
    gmax = [k for k in range(len(km.muscle_names)) if km.muscle_names[k].startswith("gluteus_maximus")]
    assert min(len(km.model["muscles"][k]["points"]) for k in gmax) >= 4
    assert sum(v for k, v in on_surface.items() if k.startswith("gluteus_maximus")) > 0, on_surface


def _plate(semi=(0.05, 0.008, 0.025), centre=(0.0, 0.10, 0.0)):
    """A closed flat bone plate (an icosphere scaled to the semi-axes ``semi``): vertices, faces."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(s.vertices) * np.asarray(semi) + np.asarray(centre), np.asarray(s.faces)


def test_an_ellipsoid_encloses_a_flat_elongated_region_and_leaves_attachments_outside():
    """A flat elongated bone region (100 x 16 x 50 mm) whose sphere is far over the largest radius:
    the ellipsoid has the region's principal axes (its longest along the plate's long axis),
    encloses every vertex by the clearance; with an attachment 5 mm beyond the plate's end (inside
    the enclosing ellipsoid) it is moved and shrunk to leave that point outside by the clearance and
    still encloses most of the region; an attachment at the region's centre leaves no ellipsoid."""
    from musdisc.multibody.routing import ELLIPSOID_MIN_ENCLOSED, MAX_RADIUS_M, fit_ellipsoid

    v, _ = _plate()
    assert fit_surface("w", "ground", v, np.empty((0, 3))).radius > MAX_RADIUS_M
    far = np.array([[0.0, 0.16, 0.0], [0.01, 0.16, 0.01]])
    s = fit_ellipsoid("e", "ground", v, far)
    assert s is not None and s.kind == "ellipsoid" and s.dims is not None and s.frame is not None
    np.testing.assert_allclose(s.frame.T @ s.frame, np.eye(3), atol=1e-12)
    assert abs(s.frame[:, int(np.argmax(s.dims))] @ [1.0, 0.0, 0.0]) > 0.999
    assert abs(s.frame[:, int(np.argmin(s.dims))] @ [0.0, 1.0, 0.0]) > 0.999
    assert s.contains(v).all() and not s.contains(far, margin=CLEARANCE_M).any()
    near = np.vstack([far, [[0.0505, 0.10, 0.0]]])
    assert s.contains(near[-1:], margin=CLEARANCE_M).all()
    t = fit_ellipsoid("e", "ground", v, near)
    assert t is not None and not t.contains(near, margin=CLEARANCE_M).any()
    assert t.contains(v).mean() >= ELLIPSOID_MIN_ENCLOSED
    assert fit_ellipsoid("e", "ground", v, np.array([[0.0, 0.10, 0.0]])) is None


def _plate_lines() -> tuple[np.ndarray, np.ndarray]:
    """Nine lines' origins above the plate (ground) and insertions below it (the link)."""
    g = np.stack(np.meshgrid(np.linspace(-0.01, 0.01, 3), np.linspace(-0.01, 0.01, 3)), -1).reshape(-1, 2)
    origins = np.column_stack([g[:, 0] + 0.003, np.full(len(g), 0.16), g[:, 1] + 0.002])
    return origins, np.column_stack([g[:, 0], np.full(len(g), -0.05), g[:, 1]])


def _plate_model(origins, inserts, s, wraps: bool):
    """Ground and a link on a pin (z) at the origin, one muscle per line from ``origins`` (ground)
    to ``inserts`` (link), over wrap surface ``s`` (fixed to ground) if ``wraps``."""
    from musdisc.multibody.kinematics import KinematicModel

    base = {
        "name": "plate",
        "gravity": [0, -9.81, 0],
        "bodies": [
            {"name": "ground", "mass": 0.0, "com": [0, 0, 0], "inertia": [0] * 6},
            {"name": "link", "mass": 1.0, "com": [0, -0.2, 0], "inertia": [0.01, 0.01, 0.01, 0, 0, 0]},
        ],
        "coordinates": [
            {"name": "q", "joint": 0, "default": 0.0, "range": [-1.5, 1.5], "locked": False,
             "clamped": True, "motion_type": "rotational"},
        ],
        "joints": [
            {
                "name": "pin", "type": "CustomJoint", "parent": 0, "child": 1,
                "parent_offset": {"translation": [0, 0, 0], "orientation": [0, 0, 0]},
                "child_offset": {"translation": [0, 0, 0], "orientation": [0, 0, 0]},
                "axes": [{"kind": "rotation", "axis": [0.0, 0.0, 1.0], "coordinates": [0],
                          "function": {"type": "Linear", "slope": 1.0, "intercept": 0.0}}],
            }
        ],
    }
    base["muscles"] = [
        {
            "class": "Thelen2003Muscle", "max_isometric_force": 100.0, "optimal_fiber_length": 0.1,
            "tendon_slack_length": 0.1, "pennation_angle": 0.0,
            "name": f"m{k}",
            "points": [
                {"name": "o", "type": "fixed", "body": 0, "location": list(map(float, o))},
                {"name": "i", "type": "fixed", "body": 1, "location": list(map(float, i))},
            ],
            **({"wraps": [s.model_dict(0)]} if wraps else {}),
        }
        for k, (o, i) in enumerate(zip(origins, inserts, strict=True))
    ]
    return KinematicModel(base)


def test_lines_over_the_fitted_ellipsoid_no_longer_cross_the_plate():
    """Straight lines from points above a flat bone plate (fixed to ground) to a link swinging
    below it all pass through the plate; over the ellipsoid fitted to it (a WrapEllipsoid computed
    as OpenSim does, its arcs sampled along the plane section OpenSim's path follows) none does,
    at any pose, and the sampled arcs lie on the ellipsoid."""
    from musdisc import _core
    from musdisc.discretise.crossing import Bone
    from musdisc.multibody.routing import _ellipsoid_norm, fit_ellipsoid

    v, f = _plate()
    origins, inserts = _plate_lines()
    s = fit_ellipsoid("plate_wrap", "ground", v, origins)
    assert s is not None and s.contains(v).all()
    bone = (Bone("plate", "ground", _core.TriangleMesh(np.ascontiguousarray(v), np.ascontiguousarray(f))),)

    straight, routed = _plate_model(origins, inserts, s, False), _plate_model(origins, inserts, s, True)
    n = len(origins)
    for q in np.linspace(-0.3, 0.3, 5):
        qq = np.array([q])
        p0 = padded(paths_in_pose(straight, list(range(n)), qq, [[]] * n))
        assert crossings(p0, bone, [np.eye(4)], np.ones(n)).share_pct == pytest.approx(100.0)
        paths = paths_in_pose(routed, list(range(n)), qq, [[s]] * n)
        assert all(len(p) > 4 for p in paths)  # every line wraps, its arc sampled
        assert crossings(padded(paths), bone, [np.eye(4)], np.ones(n)).share_pct == 0.0
        for p in paths:
            np.testing.assert_allclose(_ellipsoid_norm(s, p[1:-1]), 1.0, atol=1e-4)


@pytest.mark.opensim
def test_opensim_wraps_the_fitted_ellipsoid_as_musdisc_does():
    """The fitted ellipsoid as OpenSim 4.6 builds it from the wrap object musdisc writes (its
    dimensions, translation and xyz_body_rotation): the plate lines' lengths and moment arms over
    it are musdisc's, at poses where every line wraps."""
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from musdisc.multibody.routing import fit_ellipsoid

    v, _ = _plate()
    origins, inserts = _plate_lines()
    s = fit_ellipsoid("plate_wrap", "ground", v, origins)
    assert s is not None
    km = _plate_model(origins, inserts, s, True)
    w = s.model_dict(0)
    model = osim.Model()
    link = osim.Body("link", 1.0, osim.Vec3(0, -0.2, 0), osim.Inertia(0.01, 0.01, 0.01))
    model.addBody(link)
    zero = osim.Vec3(0)
    pin = osim.PinJoint("pin", model.getGround(), zero, zero, link, zero, zero)
    pin.updCoordinate().setName("q")
    model.addJoint(pin)
    ell = osim.WrapEllipsoid()
    ell.setName("plate_wrap")
    ell.set_dimensions(osim.Vec3(*w["dimensions"]))
    ell.set_translation(osim.Vec3(*w["offset"]["translation"]))
    ell.set_xyz_body_rotation(osim.Vec3(*w["offset"]["orientation"]))
    model.updGround().addWrapObject(ell)
    muscles = []
    for k, (o, i) in enumerate(zip(origins, inserts, strict=True)):
        mu = osim.Thelen2003Muscle(f"m{k}", 100.0, 0.1, 0.1, 0.0)
        mu.addNewPathPoint("o", model.getGround(), osim.Vec3(*o))
        mu.addNewPathPoint("i", link, osim.Vec3(*i))
        mu.updGeometryPath().addPathWrap(ell)
        model.addForce(mu)
        muscles.append(mu)
    state = model.initSystem()
    coord = model.getCoordinateSet().get("q")
    worst_l = worst_r = 0.0
    for q in np.linspace(-0.3, 0.3, 5):
        coord.setValue(state, float(q))
        model.realizePosition(state)
        ln, ma = km.lengths_and_moment_arms(np.array([q]))
        for k, mu in enumerate(muscles):
            assert len(km.core.path_points(k, [float(q)])[1]) == 4  # origin, two tangent points, insertion
            worst_l = max(worst_l, abs(mu.getLength(state) - ln[0, k]))
            worst_r = max(worst_r, abs(mu.computeMomentArm(state, coord) - ma[0, k, 0]))
    print(f"OpenSim - musdisc over the ellipsoid: length {worst_l:.1e} m, moment arm {worst_r:.1e} m")
    assert worst_l < 1e-9 and worst_r < 1e-6, (worst_l, worst_r)


def test_build_converged_takes_the_routed_lines_converged_count(lhdl_manifest, tmp_path):
    """musdisc build --converged on a routed dataset (LHDL's default) writes the converged count of
    the routed lines, the one `musdisc convergence` reports at the pose as digitised, not the
    straight lines' (iliacus: its routed sweep converges later)."""
    import json

    from musdisc.cli import main

    common = ["--muscle", "iliacus", "--no-progress"]
    assert main(["convergence", str(lhdl_manifest), "--out", str(tmp_path / "c"), *common]) == 0
    conv = json.loads((tmp_path / "c" / "convergence.json").read_text())
    (m,) = conv["muscles"]
    assert conv["settings"]["routing"] == "bone" and m["routing"]["surfaces"]
    want = m["poses"][0]["n_converged"]
    counts = {}
    for routing in ("bone", "straight"):
        out = tmp_path / f"{routing}.osim"
        args = ["build", str(lhdl_manifest), "--converged", "--muscle", "iliacus", "--routing", routing]
        assert main([*args, "--osim", str(out)]) == 0
        from musdisc.multibody.kinematics import KinematicModel

        names = KinematicModel.from_osim(out).muscle_names
        counts[routing] = sum(1 for n in names if n.startswith("iliacus_"))
    assert counts["bone"] == want
    assert counts["straight"] != want  # the straight lines' own count (12 against 71 on LHDL)
