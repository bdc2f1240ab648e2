"""The generalised force of lines routed around bone (musdisc.multibody.routed_effect) and the
convergence study over routed lines: straight lines through the model give the straight sweep's
numbers; a routed line's moment about the hip centre is -dL/dq times its tension (finite
differences of its routed length); the study routes a dataset with routing = "bone" and its
crossing check sees the routed paths (the Chapter 4 study over routed paths:
tests/studies/test_study.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from musdisc.discretise.crossing import bone_meshes


@pytest.fixture(scope="module")
def lhdl(lhdl_manifest):
    import musdisc
    from musdisc.multibody.rom import link_dataset

    ds = musdisc.load_dataset(lhdl_manifest)
    return ds, link_dataset(ds), bone_meshes(ds)


def _routed_manifest(tmp_path, lhdl_manifest):
    p = tmp_path / "routed.toml"
    text = lhdl_manifest.read_text()
    assert 'frames = "body"' in text
    p.write_text(text.replace('frames = "body"', 'frames = "body"\nrouting = "bone"'))
    return p


@pytest.mark.parametrize("name", ["iliacus", "gluteus_maximus"])
def test_straight_lines_through_the_model_give_the_straight_sweep(lhdl, name):
    """Without wrap surfaces, the routed sweep (paths from the kinematic model, Y from the segments
    between bodies) is the Rust straight sweep: the same counts, ranks and converged densities, Y
    to rounding, in every ROM pose, with moments about the hip centre judged."""
    from musdisc.discretise.lines import build
    from musdisc.multibody.routed_effect import RoutedSweep

    ds, link, _ = lhdl
    m = ds.muscle(name)
    qs = np.array([p.q for p in link.poses()])
    centres = link.joint_centres(m)
    refs, sides = np.array([c.point for c in centres]), [c.side for c in centres]
    kw: dict = dict(
        refs=refs, ref_bodies=sides, densities=np.array([0.02, 0.05, 0.1, 0.2]), large_density=0.4
    )
    routed = RoutedSweep(link, m, None, qs).convergence(m.max_force_N, about_refs=True, **kw)
    straight = build(m).convergence(m.max_force_N, poses=link.transforms(m, qs), about_refs=True, **kw)
    assert len(routed) == len(straight) == len(qs)
    for a, b in zip(routed, straight, strict=True):
        for key in ("n_large", "n_reduced", "rank", "density_converged", "n_converged", "judged", "n"):
            assert a[key] == b[key], key
        scale = np.abs(b["y_large"]).max()
        np.testing.assert_allclose(a["y"], b["y"], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(a["y_large"], b["y_large"], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(a["y_reduced"], b["y_reduced"], rtol=0, atol=1e-12 * scale)
        for key, v in b["errors"].items():
            # percentages: where the two agree to rounding (iliacus' origin moments, ~1e-12 %),
            # the rounding itself differs between machines (BLAS), hence abs 1e-9 %
            assert a["errors"][key] == pytest.approx(v, rel=1e-9, abs=1e-9), key


def _relative_twists(link, m, q: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Per coordinate c: the insertion body's angular velocity omega_c (3,) relative to the origin
    body per unit qdot_c, and T(q) (central differences of T(q))."""
    t0 = link.transforms(m, q[None])[0]
    om = np.zeros((len(q), 3))
    for c in range(len(q)):
        qp, qm = q.copy(), q.copy()
        qp[c] += h
        qm[c] -= h
        tp, tm = link.transforms(m, np.stack([qp, qm]))
        w = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ t0[:3, :3].T
        om[c] = [w[2, 1], w[0, 2], w[1, 0]]
    return om, t0


def test_a_routed_lines_hip_moment_is_minus_dl_dq(lhdl):
    """Gluteus medius over its trochanter sphere and iliacus over its hip-centred and femoral
    spheres, in the ROM poses and random hip poses: for every line with unit tension that wraps at
    most one surface (a geodesic), its load on the femur about the hip centre dotted with the
    femur's rotation per unit coordinate equals -dL/dq by central differences of the routed length,
    and OpenSim's moment arm as musdisc computes it; the loads on the two bones balance (the hip
    centre does not move with the coordinates); the sweep's lines and the lines with their lift-off
    points alike. Lines over two surfaces in a row are no shortest
    path (OpenSim's wrapping over several objects), so there neither equality holds; both kinds
    occur here."""
    from musdisc.multibody.routed_effect import RoutedSweep
    from musdisc.multibody.routing import line_specs, route_muscle, routed_model

    ds, link, bones = lhdl
    rng = np.random.default_rng(7)
    hip = [link.km.coordinate_index(c) for c in ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r")]
    n, wraps_seen, checked = 16, set(), 0
    for name in ("gluteus_medius", "iliacus"):
        m = ds.muscle(name)
        r = route_muscle(ds, link, m, bones=bones)
        assert r.surfaces
        qs = np.tile(link.km.default_pose, (5, 1))
        qs[:, hip] = rng.uniform(-0.6, 0.6, (5, 3))
        qs = np.vstack([[p.q for p in link.poses()], qs])  # the ROM poses and random ones
        sweep = RoutedSweep(link, m, r, qs)
        (centre,) = link.joint_centres(m)
        assert centre.side == "insertion"
        # the sweep's lines, and the lines with their lift-off points (the crossing check's)
        for lifted in (False, True):
            paths = sweep.paths(n, "equal-area", lifted=lifted)
            specs, _ = line_specs(link, m, r, n, lift=lifted)
            km = routed_model(link, specs)
            checked += _check_loads(link, m, qs, paths, km, specs, centre, hip, n, wraps_seen)
    assert checked > 10 and 2 in wraps_seen


def _check_loads(link, m, qs, paths, km, specs, centre, hip, n, wraps_seen) -> int:
    """The loads of :func:`test_a_routed_lines_hip_moment_is_minus_dl_dq` at every pose; the lines
    over one surface checked."""
    from musdisc.multibody.routed_effect import body_loads

    checked = 0
    for p, q in enumerate(qs):
        om, t = _relative_twists(link, m, q)
        c = t[:3, :3] @ centre.point + t[:3, 3]  # the hip centre in the pose
        loads = body_loads(paths, p, c)
        np.testing.assert_allclose(loads[:, 0], -loads[:, 2], atol=1e-12)
        np.testing.assert_allclose(loads[:, 1], -loads[:, 3], atol=1e-12)
        moment = loads[:, 3] @ om[hip].T  # (n, 3): the generalised force of each hip coordinate
        h = 1e-7
        fd = np.zeros((n, 3))
        for j, k in enumerate(hip):
            qp, qm = q.copy(), q.copy()
            qp[k] += h
            qm[k] -= h
            fd[:, j] = -(km.lengths_and_moment_arms(qp)[0][0] - km.lengths_and_moment_arms(qm)[0][0]) / (
                2 * h
            )
        arms = km.lengths_and_moment_arms(q)[1][0][:, hip]
        # the number of surfaces each line wraps: two tangent points each
        wraps = np.array([(len(paths.line(p, k)[0]) - len(specs[0][1])) // 2 for k in range(n)])
        wraps_seen.update(wraps.tolist())
        one = wraps <= 1
        np.testing.assert_allclose(moment[one], fd[one], atol=2e-6)
        np.testing.assert_allclose(moment[one], arms[one], atol=1e-8)
        checked += int((wraps[one] == 1).sum())
    return checked


def test_convergence_routes_the_lines_of_a_routed_dataset(tmp_path, lhdl_manifest, lhdl, capsys):
    """musdisc convergence on the LHDL hip, whose manifest sets no routing: routed by default (it has
    bone meshes and a [kinematics] model): the iliacus lines are routed over fitted spheres, the
    sweep and the crossing check use the routed paths (their share of the force through bone falls
    below the straight lines' in the ROM poses), the routing is recorded in convergence.json and
    muscles.csv; with --routing straight the straight results."""
    from musdisc.cli import main

    p = lhdl_manifest
    assert "routing" not in p.read_text()
    common = [
        "--muscle",
        "iliacus",
        "--poses",
        "rom",
        "--about",
        "joint",
        "--densities",
        "0.05,0.1,0.2",
        "--no-progress",
    ]
    assert main(["convergence", str(p), "--out", str(tmp_path / "bone"), *common]) == 0
    assert "routed around bone by default" in capsys.readouterr().err
    assert (
        main(["convergence", str(p), "--out", str(tmp_path / "straight"), "--routing", "straight", *common])
        == 0
    )
    bone = json.loads((tmp_path / "bone" / "convergence.json").read_text())
    straight = json.loads((tmp_path / "straight" / "convergence.json").read_text())
    assert bone["settings"]["routing"] == "bone" and straight["settings"]["routing"] == "straight"
    sources = bone["settings"]["routing_source"], straight["settings"]["routing_source"]
    assert sources == ("default", "argument")
    assert "routed around bone by default" not in capsys.readouterr().err
    (mb,), (ms,) = bone["muscles"], straight["muscles"]
    assert mb["routing"]["surfaces"] and all(s["kind"] == "sphere" for s in mb["routing"]["surfaces"])
    cross_b = [q["crossing"]["large"]["pct"] for q in mb["poses"]]
    cross_s = [q["crossing"]["large"]["pct"] for q in ms["poses"]]
    assert max(cross_s) == pytest.approx(100.0) and max(cross_b) < 50.0
    # the routed lines' moments about the hip centre differ from the straight ones'
    yb = np.array(mb["poses"][0]["large"]["moments_about"]["hip_r"]["insertion_bone_Nm"])
    ys = np.array(ms["poses"][0]["large"]["moments_about"]["hip_r"]["insertion_bone_Nm"])
    assert np.linalg.norm(yb - ys) > 0.01 * np.linalg.norm(ys)
    # the drawn lines are the routed paths as digitised, wrap arcs sampled
    with (
        np.load(tmp_path / "bone" / "geometry.npz") as gb,
        np.load(tmp_path / "straight" / "geometry.npz") as gs,
    ):
        lb, ls = gb["muscle/iliacus/lines_large"], gs["muscle/iliacus/lines_large"]
    assert ls.shape[1] == 3 and lb.shape[1] > 3 and lb.shape[0] == ls.shape[0]
    np.testing.assert_allclose(lb[:, 0], ls[:, 0], atol=1e-5)  # the origins (within the 1 um pose)
    assert main(["report", str(tmp_path / "bone")]) == 0
    html = (tmp_path / "bone" / "report.html").read_text()
    s0 = mb["routing"]["surfaces"][0]
    expected = f"lines): iliacus: {1e3 * s0['radius_m']:.0f} mm sphere on {s0['body']}"
    assert expected in html and "Routed generalised force" in html
    assert "around bone (the default: the manifest has bone meshes" in html
    rows = (tmp_path / "bone" / "muscles.csv").read_text().splitlines()
    assert rows[0].split(",")[-1] == "routing" and all(r.endswith(",bone") for r in rows[1:])


def test_a_routed_dataset_without_bone_meshes_is_refused(tmp_path, lhdl_manifest, capsys):
    from musdisc.cli import main

    text = _routed_manifest(tmp_path, lhdl_manifest).read_text()
    start, end = text.index("[[bodies]]"), text.index("[reference_points]")
    p = tmp_path / "nomesh.toml"
    p.write_text(text[:start] + text[end:])
    out = tmp_path / "o"
    assert main(["convergence", str(p), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "needs bone meshes" in err and 'routing = "straight"' in err and not out.exists()


def _sphere_mesh(centre: np.ndarray, radius: float, n: int = 600):
    """A closed triangulated sphere (Fibonacci points, their convex hull)."""
    from scipy.spatial import ConvexHull

    k = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    u = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    v = centre + radius * u
    return v, ConvexHull(v).simplices.astype(np.int64)


def test_routed_lines_cross_no_bone_where_a_sphere_fits_it(lhdl):
    """The no-crossing property: a made-up muscle whose straight lines run through a round bone
    (a 25 mm sphere mesh on the femur at the hip centre, the LHDL model moving it) gets a wrap
    sphere about the joint enclosing the bone, and then no line crosses the bone at any probe pose
    of the range of motion (the routed paths with their arcs sampled), for the large and the
    reduced representations of the routed convergence study, while straight lines do."""
    import dataclasses

    from musdisc.discretise.convergence import analyse_muscle
    from musdisc.discretise.crossing import bone_transforms, crossings
    from musdisc.model import Area, Mesh
    from musdisc.multibody.routed_effect import RoutedSweep
    from musdisc.multibody.routing import probe_poses, route_muscle

    ds, link, _ = lhdl
    base = ds.muscle("gluteus_medius")
    (hip,) = link.joint_centres(base)
    c = np.asarray(hip.point)
    g = np.stack(np.meshgrid(np.linspace(-0.006, 0.006, 4), np.linspace(-0.006, 0.006, 4)), -1).reshape(-1, 2)

    def patch(dy: float) -> np.ndarray:
        return c + np.column_stack([g[:, 0], np.full(len(g), dy), g[:, 1]])

    m = dataclasses.replace(
        base,
        name="made_up",
        origins=(Area("o", patch(0.08), "pelvis"),),
        insertions=(Area("i", patch(-0.08), "femur"),),
        vias=(),
        bundles=None,
    )
    v, f = _sphere_mesh(c, 0.025)
    d = dataclasses.replace(ds, muscles=(m,), meshes=(Mesh("head", v, f, "femur"),))
    bones = bone_meshes(d)
    r = route_muscle(d, link, m, bones=bones)
    assert [s.kind for s in r.surfaces] == ["sphere"] and r.crossing_pct == 0.0, r.notes
    assert r.surfaces[0].radius > 0.025
    qs = probe_poses(link)
    xs = bone_transforms(link, m, bones, qs)
    sweep = RoutedSweep(link, m, r, qs)
    straight = RoutedSweep(link, m, None, qs)
    n = 16
    through = 0.0
    for p in range(len(qs)):
        x = [b[p] for b in xs]  # type: ignore[index]
        shares = np.ones(n)
        assert crossings(sweep.sampled_lines(n, "equal-area", p), bones, x, shares).share_pct == 0.0
        through = max(
            through, crossings(straight.sampled_lines(n, "equal-area", p), bones, x, shares).share_pct
        )
    assert through == pytest.approx(100.0)
    entry, _ = analyse_muscle(
        d,
        m,
        densities=np.array([0.1, 0.2]),
        poses=sweep.poses,
        bones=bones,
        bone_poses=xs,
        routed=sweep,
        pose_names=[f"q{k}" for k in range(len(qs))],
    )
    for pose in entry["poses"]:
        assert pose["crossing"]["large"]["pct"] == 0.0 and pose["crossing"]["reduced"]["pct"] == 0.0


def test_the_reference_pose_is_the_dataset_as_digitised(lhdl):
    """reference_pose: the model pose in which the insertion body sits where the dataset has it
    (T(q) = I to 1e-5; only the coordinates that move T change); a dataset whose insertion body
    no pose reaches (moved 5 cm off the hip) is refused with a message naming the muscle."""
    import dataclasses

    from musdisc.errors import InputError
    from musdisc.multibody.routed_effect import REFERENCE_POSE_TOL, reference_pose

    ds, link, _ = lhdl
    m = ds.muscle("iliacus")
    q = reference_pose(link, m)
    assert np.abs(link.transforms(m, q[None])[0] - np.eye(4)).max() <= REFERENCE_POSE_TOL
    assert (
        np.abs(link.transforms(m, link.km.default_pose[None])[0] - np.eye(4)).max() > 100 * REFERENCE_POSE_TOL
    )
    moved = [link.km.coordinate_names[c] for c in np.flatnonzero(q != link.km.default_pose)]
    assert moved and all(c.startswith("hip_") for c in moved)
    x = np.eye(4)
    x[:3, 3] = [0.05, 0.0, 0.0]
    off = dataclasses.replace(link, x_db={**link.x_db, "femur_r": x})
    with pytest.raises(InputError, match="'iliacus'.*no pose of the kinematic model"):
        reference_pose(off, m)
