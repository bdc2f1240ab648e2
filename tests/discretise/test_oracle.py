"""The Rust generalised forces against the independent numpy oracle (benchmarks/numpy_effect.py).

(a) ``Muscle.effect`` = ``generalised_force(Muscle.lines(...))`` for every shape combination;
(b) ``_core.sweep`` = ``sweep_segments`` on straight-line / point attachments;
(c) properties: rigid motion of all data and permutation of the data within each area;
(d) moments about arbitrary points (``refs``).

Forces are compared with tolerances relative to F (N), moments relative to F * l, l the muscle's
natural length (centroid distance or longest attachment), because single entries can be exactly
zero (e.g. M_o for n = 1, or M_i when the insertion is a point).
"""

from __future__ import annotations

import itertools
import zlib

import numpy as np
import pytest
from benchmarks.bench_sweep import build_muscles, hip_poses, make_workload, max_rel_diff
from hypothesis import given, settings
from hypothesis import strategies as st

from musdisc import _core
from oracles.numpy_effect import generalised_force, sweep_segments

SHAPES = ["point", "line1", "line3", "plane"]
SCHEMES = ["strips", "equal-area"]
NS = [1, 2, 3, 4, 7, 16, 33]
FORCE = 850.0


# ---------------------------------------------------------------------------------------------
# random, well-conditioned attachment areas (metres)


def _frame(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q  # columns: orthonormal directions


def random_area(rng: np.random.Generator, shape: str, centre: np.ndarray) -> np.ndarray:
    """Data points of an area that fits `shape` well, around `centre`, in random orientation."""
    d = _frame(rng)
    if shape == "point":
        return centre + rng.uniform(-0.003, 0.003, size=(int(rng.integers(1, 7)), 3))
    if shape == "line1":
        k, length = int(rng.integers(8, 21)), rng.uniform(0.02, 0.08)
        t = np.sort(rng.uniform(-0.5, 0.5, k))
        noise = rng.normal(scale=2e-4, size=(k, 3))
        return centre + length * t[:, None] * d[:, 0] + noise
    if shape == "line3":
        k, length = int(rng.integers(10, 26)), rng.uniform(0.03, 0.08)
        t = np.sort(rng.uniform(-0.5, 0.5, k))
        bend = rng.uniform(0.1, 0.3) * length
        return (
            centre
            + length * t[:, None] * d[:, 0]
            + bend * (t**2)[:, None] * d[:, 1]
            + 0.5 * bend * (t**3)[:, None] * d[:, 2]
        )
    if shape == "plane":
        k = int(rng.integers(15, 41))
        lu = rng.uniform(0.02, 0.06)
        lv = lu / rng.uniform(1.5, 3.0)
        uv = rng.uniform(-0.5, 0.5, size=(k, 2)) * [lu, lv]
        noise = rng.normal(scale=2e-4, size=k)
        return centre + uv[:, :1] * d[:, 0] + uv[:, 1:] * d[:, 1] + noise[:, None] * d[:, 2]
    raise ValueError(shape)


def random_geometry(rng: np.random.Generator, o_shape: str, i_shape: str, via: str | None) -> dict:
    """Data of one muscle: origin, insertion and a via point cloud fixed to body `via` (or none)."""
    c_o = rng.normal(scale=0.05, size=3)
    d = rng.normal(size=3)
    c_i = c_o + rng.uniform(0.10, 0.30) * d / np.linalg.norm(d)
    geo = {
        "origin": (random_area(rng, o_shape, c_o), o_shape),
        "insertion": (random_area(rng, i_shape, c_i), i_shape),
        "via": None,
    }
    if via:
        side = np.cross(c_i - c_o, rng.normal(size=3))
        c_v = 0.5 * (c_o + c_i) + 0.03 * side / np.linalg.norm(side)
        geo["via"] = (random_area(rng, "point", c_v), "point", via)
    return geo


def muscle_of(geo: dict) -> _core.Muscle:
    pts_o, s_o = geo["origin"]
    pts_i, s_i = geo["insertion"]
    vias = [] if geo["via"] is None else [(geo["via"][0], geo["via"][1], False, geo["via"][2])]
    return _core.Muscle(origins=[(pts_o, s_o, False)], insertions=[(pts_i, s_i, False)], vias=vias)


def moved_geometry(geo: dict, fn) -> dict:
    return {k: None if v is None else (fn(v[0]), *v[1:]) for k, v in geo.items()}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = _frame(rng)
    return q * np.sign(np.linalg.det(q))


def random_poses(rng: np.random.Generator, count: int, centre: np.ndarray) -> np.ndarray:
    """The identity and count - 1 random rotations (up to 60 deg) about `centre` plus a shift."""
    poses = hip_poses(rng, count)
    for p in poses[1:]:
        p[:3, 3] = centre - p[:3, :3] @ centre + rng.normal(scale=0.01, size=3)
    return poses


def natural_length(m: _core.Muscle) -> float:
    return max(float(np.linalg.norm(m.origin_centroid - m.insertion_centroid)), m.longest)


def tolerance_scale(m: _core.Muscle, force: float, cols: int = 12) -> np.ndarray:
    """Per-column magnitude scale of Y: F for force columns, F * l for moment columns."""
    scale = np.full(cols, force * natural_length(m))
    scale[0:3] = scale[6:9] = force
    return scale


def assert_y_close(actual, expected, m, force, rtol=1e-10):
    actual, expected = np.asarray(actual), np.asarray(expected)
    atol = rtol * tolerance_scale(m, force, actual.shape[-1])
    np.testing.assert_array_less(np.abs(actual - expected), atol + rtol * np.abs(expected))


def bodies_of(via: str | None) -> list[int]:
    """Body (0 origin, 1 insertion) of each path point."""
    return [0, 1] if via is None else [0, int(via == "insertion"), 1]


# ---------------------------------------------------------------------------------------------
# (a) Muscle.effect against the numpy oracle on Muscle.lines


@pytest.mark.parametrize("via", [None, "origin", "insertion"], ids=["direct", "via-o", "via-i"])
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize(("o_shape", "i_shape"), list(itertools.product(SHAPES, SHAPES)))
def test_effect_matches_numpy_oracle(o_shape, i_shape, scheme, via):
    seed = zlib.crc32(f"{o_shape}-{i_shape}-{scheme}-{via}".encode())
    rng = np.random.default_rng(seed)
    geo = random_geometry(rng, o_shape, i_shape, via)
    m = muscle_of(geo)
    np.testing.assert_allclose(m.origin_centroid, geo["origin"][0].mean(axis=0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(m.insertion_centroid, geo["insertion"][0].mean(axis=0), rtol=0, atol=1e-15)
    poses = random_poses(rng, 6, m.origin_centroid)
    checked = 0
    for n in NS:
        if not m.admissible(n, scheme):
            assert scheme == "strips" and "plane" in (o_shape, i_shape) and n % 2 == 1
            continue
        lines = m.lines(n, scheme)
        assert lines.shape == (n, 2 if via is None else 3, 3)
        if n == 1:
            np.testing.assert_allclose(lines[0, 0], m.origin_centroid, rtol=0, atol=1e-15)
            np.testing.assert_allclose(lines[0, -1], m.insertion_centroid, rtol=0, atol=1e-15)
        bodies = bodies_of(via)
        c_o, c_i = m.origin_centroid, m.insertion_centroid
        ref = generalised_force(lines, FORCE, c_o, c_i, None, bodies)
        assert_y_close(m.effect(n, FORCE, scheme), ref, m, FORCE)
        assert_y_close(
            m.effect(n, FORCE, scheme, poses=poses),
            generalised_force(lines, FORCE, c_o, c_i, poses, bodies),
            m,
            FORCE,
        )
        # the identity pose is the reference pose, and without vias F_i = -F_o in every pose
        assert_y_close(m.effect(n, FORCE, scheme, poses=poses)[:1], ref, m, FORCE)
        if via is None:
            y = m.effect(n, FORCE, scheme, poses=poses)
            assert_y_close(y[:, 6:9], -y[:, 0:3], m, FORCE)
        checked += 1
    assert checked >= 4


def test_oracle_on_a_hand_computed_line():
    """First principles: one line from (0,0,0) to (0,0,0.1), moments about shifted centroids."""
    lines = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]]])
    y = generalised_force(lines, 10.0, np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.02, 0.1]))
    want = np.zeros(12)
    want[0:3] = [0, 0, 10]
    want[3:6] = np.cross([-0.01, 0, 0], [0, 0, 10])  # (0, 0.1, 0)
    want[6:9] = [0, 0, -10]
    want[9:12] = np.cross([0, -0.02, 0], [0, 0, -10])  # (0.2, 0, 0)
    np.testing.assert_allclose(y[0], want, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# (b) the batch sweep against the numpy segment sweep


def test_sweep_matches_numpy_segment_sweep():
    w = make_workload(muscles=16, ns=[1, 2, 3, 5, 8, 13, 50, 101], n_poses=4, seed=7)
    muscles = build_muscles(w)
    y_rust = _core.sweep(muscles, w.forces, w.ns, w.poses, "equal-area")
    y_np = sweep_segments(w.origin_ends, w.insertion_ends, w.forces, w.ns, w.poses)
    assert y_rust.shape == y_np.shape == (16, 8, 4, 12)
    rel, _ = max_rel_diff(y_rust, y_np, w)
    assert rel < 1e-10
    # and the sweep is Muscle.effect, muscle by muscle
    for m, f, y in zip(muscles, w.forces, y_rust, strict=True):
        for q, n in enumerate(w.ns):
            assert_y_close(y[q], m.effect(n, f, "equal-area", poses=w.poses), m, f, rtol=1e-13)


def test_sweep_marks_inadmissible_line_counts_with_nan():
    rng = np.random.default_rng(3)
    m = muscle_of(random_geometry(rng, "plane", "line1", False))
    ns = [0, 1, 2, 3, 4]
    y = _core.sweep([m], np.array([FORCE]), ns, None, "strips")
    for q, n in enumerate(ns):
        assert np.isnan(y[0, q]).all() == (not m.admissible(n, "strips"))
        if m.admissible(n, "strips"):
            assert_y_close(y[0, q], m.effect(n, FORCE, "strips"), m, FORCE, rtol=1e-13)
    assert np.isnan(y[0, [0, 3]]).all() and not np.isnan(y[0, [1, 2, 4]]).any()


# ---------------------------------------------------------------------------------------------
# (c) property tests

PROPERTY = settings(max_examples=40, deadline=None, database=None)
_unit_interval = st.floats(-1.0, 1.0, allow_nan=False)
rotations = st.tuples(_unit_interval, _unit_interval, _unit_interval, _unit_interval).filter(
    lambda q: sum(x * x for x in q) > 0.05
)
shifts = st.tuples(*[st.floats(-0.5, 0.5, allow_nan=False)] * 3)
cases = st.fixed_dictionaries(
    {
        "o_shape": st.sampled_from(SHAPES),
        "i_shape": st.sampled_from(SHAPES),
        "scheme": st.sampled_from(SCHEMES),
        "n": st.sampled_from([1, 2, 3, 5, 8, 13, 24]),
        "via": st.sampled_from([None, "origin", "insertion"]),
        "seed": st.integers(0, 2**32 - 1),
    }
)


def quaternion_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _setup(case: dict):
    rng = np.random.default_rng(case["seed"])
    geo = random_geometry(rng, case["o_shape"], case["i_shape"], case["via"])
    m = muscle_of(geo)
    n = m.next_admissible(case["n"], case["scheme"])
    return rng, geo, m, n


def _norms(y: np.ndarray) -> np.ndarray:
    return np.linalg.norm(y[..., :12].reshape(*y.shape[:-1], 4, 3), axis=-1)


def _assert_norms_close(a, b, m, rtol=1e-9):
    scale = tolerance_scale(m, FORCE)[::3]  # F, F l, F, F l
    np.testing.assert_array_less(np.abs(a - b), rtol * (np.abs(b) + scale))


@PROPERTY
@given(case=cases, q=rotations, shift=shifts)
def test_rigid_motion_of_all_data_preserves_force_and_moment_magnitudes(case, q, shift):
    _, geo, m, n = _setup(case)
    rot, t = quaternion_matrix(q), np.asarray(shift)
    m2 = muscle_of(moved_geometry(geo, lambda p: p @ rot.T + t))
    assert m2.next_admissible(n, case["scheme"]) == n
    y = m.effect(n, FORCE, case["scheme"])[0]
    y2 = m2.effect(n, FORCE, case["scheme"])[0]
    _assert_norms_close(_norms(y2), _norms(y), m)
    # stronger: the vectors themselves turn with the motion
    scale = tolerance_scale(m, FORCE)
    turned = (y.reshape(4, 3) @ rot.T).ravel()
    np.testing.assert_array_less(np.abs(y2 - turned), 1e-9 * scale)


@PROPERTY
@given(case=cases)
def test_permuting_data_points_within_each_area_changes_nothing(case):
    rng, geo, m, n = _setup(case)
    m2 = muscle_of(moved_geometry(geo, lambda p: p[rng.permutation(len(p))]))
    y = m.effect(n, FORCE, case["scheme"])[0]
    y2 = m2.effect(n, FORCE, case["scheme"])[0]
    _assert_norms_close(_norms(y2), _norms(y), m)
    np.testing.assert_array_less(np.abs(y2 - y), 1e-9 * tolerance_scale(m, FORCE))


# ---------------------------------------------------------------------------------------------
# (d) moments about arbitrary reference points


@pytest.mark.parametrize("ref_body", ["origin", "insertion"])
@pytest.mark.parametrize(
    ("o_shape", "i_shape", "via"),
    [
        ("plane", "line3", None),
        ("line1", "point", "origin"),
        ("point", "plane", None),
        ("line3", "line1", "insertion"),
    ],
)
def test_moment_about_any_point_is_centroid_moment_plus_shift(o_shape, i_shape, via, ref_body):
    rng = np.random.default_rng(11)
    m = muscle_of(random_geometry(rng, o_shape, i_shape, via))
    poses = random_poses(rng, 5, m.origin_centroid)
    c_o = m.origin_centroid
    for r in rng.normal(scale=0.2, size=(4, 3)):
        for n in [1, 6, 25]:
            y = m.effect(n, FORCE, "equal-area", poses=poses, refs=r[None], ref_bodies=[ref_body])
            assert y.shape == (len(poses), 18)
            # r as seen in each pose, and the insertion centroid in each pose
            rot, t = poses[:, :3, :3], poses[:, :3, 3]
            x = rot @ r + t if ref_body == "insertion" else np.broadcast_to(r, (len(poses), 3))
            c_i = rot @ m.insertion_centroid + t
            tol = 1e-10 * FORCE * max(natural_length(m), 1.0)  # |r - c| < 1 m
            if via is None:  # without vias the attachment loads are the net bone loads
                shifted_o = y[:, 3:6] + np.cross(c_o - x, y[:, 0:3])
                shifted_i = y[:, 9:12] + np.cross(c_i - x, y[:, 6:9])
                np.testing.assert_array_less(np.abs(y[:, 12:15] - shifted_o), tol)
                np.testing.assert_array_less(np.abs(y[:, 15:18] - shifted_i), tol)
            # the net loads on the two bones are equal and opposite along the crossing segment,
            # so their moments about one point cancel
            np.testing.assert_array_less(np.abs(y[:, 12:15] + y[:, 15:18]), tol)
            # and directly from the lines: sum_k (p_k - r) x f_k
            direct = generalised_force(
                m.lines(n, "equal-area"),
                FORCE,
                c_o,
                m.insertion_centroid,
                poses,
                bodies_of(via),
                refs=r[None],
                ref_bodies=[1 if ref_body == "insertion" else 0],
            )
            np.testing.assert_array_less(np.abs(y - direct), tol)


def symmetric_rectangle(order: str) -> list[_core.Muscle]:
    """The 60 x 20 mm, 7 x 3 grid of data/synthetic/rectangle_to_arc (zero skewness on both
    in-plane axes) to an arc, in the given data order, as origin and as insertion."""
    grid = np.array([[x, y, 0.0] for y in (-0.01, 0.0, 0.01) for x in np.arange(-3, 4) * 0.01])
    grid = {
        "as-is": grid,
        "reversed": grid[::-1],  # the principal frame turns by 180 deg in its plane
        "rows-swapped": grid.reshape(3, 7, 3)[::-1].reshape(-1, 3),  # the frame is mirrored
    }[order]
    t = np.linspace(0.0, 1.0, 15)[:, None]
    arc = np.hstack([0.03 * np.cos(np.pi * t), 0.01 + 0.03 * np.sin(np.pi * t), 0.12 + 0 * t])
    plane, line = (grid, "plane", False), (arc, "line3", False)
    return [
        _core.Muscle(origins=[plane], insertions=[line]),
        _core.Muscle(origins=[line], insertions=[plane]),
    ]


def _assert_same_effect(a: list, b: list, ns) -> None:
    for m, m2 in zip(a, b, strict=True):
        for n, scheme in itertools.product(ns, SCHEMES):
            if m.admissible(n, scheme):
                y, y2 = m.effect(n, 300.0, scheme)[0], m2.effect(n, 300.0, scheme)[0]
                np.testing.assert_array_less(np.abs(y2 - y), 1e-9 * tolerance_scale(m, 300.0))


def test_symmetric_rectangle_does_not_depend_on_the_sign_of_its_long_axis():
    """Mirror-symmetric equal-area strips: a turned principal frame gives the same lines."""
    _assert_same_effect(symmetric_rectangle("as-is"), symmetric_rectangle("reversed"), range(1, 21))


def test_symmetric_rectangle_does_not_depend_on_the_handedness_of_its_frame():
    """Plane normals point at the muscle's other end, so a mirrored principal frame (data order
    deciding the axis signs of a symmetric area) gives the same lines."""
    _assert_same_effect(symmetric_rectangle("as-is"), symmetric_rectangle("rows-swapped"), range(1, 21))
