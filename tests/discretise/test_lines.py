"""The bundle map for every combination of attachment shapes, the schemes, via areas,
sub-areas, and rank(A) against the analytic number of independent wrenches."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from musdisc import _core, errors
from musdisc.discretise.fit import fit_line, fit_plane

SHAPES = ("point", "line1", "line3", "plane")


def area(shape: str, z: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.array([0.01 * seed % 0.03, -0.005 * seed % 0.02, z])
    if shape == "point":
        return base + rng.normal(scale=0.001, size=(5, 3))
    s = np.linspace(0, 1, 15)
    if shape == "line1":
        d = np.array([0.05, 0.02 * (seed % 3 - 1), 0.01])
        return base + s[:, None] * d
    if shape == "line3":  # a non-planar curve
        k = 1 + seed % 3
        return base + np.stack([0.06 * s, 0.02 * np.sin(k * s), 0.015 * k * s**3 - 0.01 * s**2], axis=1)
    # an elliptical patch (a rectangle would make the strips' quarter points collinear and
    # drop the rank of a plane-plane muscle to 5)
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([0.03 * np.cos(ang), (0.012 + 0.002 * seed) * np.sin(ang)], axis=1)
    uv = np.vstack([ring, 0.5 * ring[::3], [[0.0, 0.0]]])
    tilt = 0.2 if seed % 2 else -0.15
    u, v = uv[:, 0], uv[:, 1]
    return base + np.stack([u, v, tilt * u + 0.1 * v], axis=1)


def muscle(o: str, i: str, vias=()) -> _core.Muscle:
    return _core.Muscle([(area(o, 0.0, 1), o, False)], [(area(i, 0.15, 2), i, False)], list(vias))


# rank of A for generic geometry: lines through a point span 3 (2 if coplanar, 1 if one line);
# lines meeting a fixed straight line span at most 5; a regulus (line1-line1 matched) spans 3.
EXPECTED_RANK = {
    ("point", "point"): 1,
    ("point", "line1"): 2,
    ("line1", "point"): 2,
    ("point", "line3"): 3,
    ("line3", "point"): 3,
    ("point", "plane"): 3,
    ("plane", "point"): 3,
    ("line1", "line1"): 3,
    ("line1", "line3"): 5,
    ("line3", "line1"): 5,
    ("line1", "plane"): 5,
    ("plane", "line1"): 5,
    ("line3", "line3"): 6,
    ("line3", "plane"): 6,
    ("plane", "line3"): 6,
    ("plane", "plane"): 6,
}


@pytest.mark.parametrize("o,i", list(itertools.product(SHAPES, SHAPES)))
@pytest.mark.parametrize("scheme", ["strips", "equal-area"])
def test_every_combination_generates_lines_on_the_areas(o, i, scheme):
    m = muscle(o, i)
    fits = {f["side"]: f for f in m.fits}
    for n in (1, 2, 6, 40, 501):
        if not m.admissible(n, scheme):
            assert scheme == "strips" and "plane" in (o, i) and n % 2 == 1
            with pytest.raises(errors.InadmissibleLineCountError, match="even"):
                m.lines(n, scheme)
            continue
        lines = m.lines(n, scheme)
        assert lines.shape == (n, 2, 3)
        if n == 1:  # centroid to centroid
            np.testing.assert_allclose(lines[0, 0], m.origin_centroid, atol=1e-15)
            np.testing.assert_allclose(lines[0, 1], m.insertion_centroid, atol=1e-15)
            continue
        for end, side in ((0, "origin"), (1, "insertion")):
            f, pts = fits[side], lines[:, end]
            if f["shape"] == "point":
                np.testing.assert_allclose(pts, np.broadcast_to(f["centroid"], pts.shape), atol=1e-15)
            elif f["shape"] == "plane":
                assert np.abs((pts - f["centroid"]) @ f["normal"]).max() < 1e-12
            else:  # on the fitted curve: distance to the densely sampled curve is tiny
                curve = fit_line(
                    area(f["shape"], 0.0 if side == "origin" else 0.15, 1 if side == "origin" else 2),
                    int(f["shape"][-1]),
                )["curve"]
                d = np.linalg.norm(pts[:, None] - curve[None], axis=2).min(axis=1)
                seg = np.linalg.norm(np.diff(curve, axis=0), axis=1).max()
                assert d.max() < seg


@pytest.mark.parametrize("o,i", list(itertools.product(SHAPES, SHAPES)))
def test_rank_per_combination(o, i):
    m = muscle(o, i)
    for scheme in ("strips", "equal-area"):
        r, s = m.rank(m.next_admissible(60, scheme), scheme)
        assert r == EXPECTED_RANK[(o, i)], (o, i, scheme, s)
        # the reduced representation reaches the same rank with as few lines as possible
        r2, n_red = m.min_lines(scheme, 60)
        assert r2 == r and n_red >= r and m.rank(n_red, scheme)[0] == r
        smaller = [k for k in range(r, n_red) if m.admissible(k, scheme)]
        assert all(m.rank(k, scheme)[0] < r for k in smaller)


def test_line_line_does_not_cross_whatever_the_digitising_direction():
    o = area("line1", 0.0, 1)
    i = area("line1", 0.15, 2)
    for ins in (i, i[::-1]):
        m = _core.Muscle([(o, "line1", False)], [(ins, "line1", False)])
        for scheme in ("strips", "equal-area"):
            lines = m.lines(20, scheme)
            as_is = np.sum((lines[:, 1] - lines[:, 0]) ** 2)
            flipped = np.sum((lines[::-1, 1] - lines[:, 0]) ** 2)
            assert as_is <= flipped
            # matching arc-length fraction: origin and insertion points are in the same order
            t_o = (lines[:, 0] - o[0]) @ (o[-1] - o[0])
            t_i = (lines[:, 1] - i[0]) @ (i[-1] - i[0])
            assert np.all(np.sign(np.diff(t_o)) == np.sign(np.diff(t_i)))


def test_plane_line_strips_give_two_plane_points_for_every_line_point():
    m = muscle("plane", "line3")
    lines = m.lines(12, "strips")
    ins = lines[:, 1]
    uniq = np.unique(np.round(ins, 12), axis=0)
    assert len(uniq) == 6
    for p in uniq:
        assert np.sum(np.all(np.isclose(ins, p, atol=1e-12), axis=1)) == 2
    assert len(np.unique(np.round(lines[:, 0], 12), axis=0)) == 12


def test_equal_area_cells_have_equal_area_on_a_rectangle():
    u, v = np.meshgrid(np.linspace(0, 0.08, 9), np.linspace(0, 0.02, 3))
    rect = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    m = _core.Muscle([(rect, "plane", False)], [(np.array([[0.04, 0.01, 0.1]]), "point", False)])
    pts = m.lines(16, "equal-area")[:, 0]  # 8 strips x 2 cells of 10 mm x 10 mm
    xs, ys = np.unique(np.round(pts[:, 0], 9)), np.unique(np.round(pts[:, 1], 9))
    np.testing.assert_allclose(xs, 0.005 + 0.01 * np.arange(8), atol=1e-9)
    np.testing.assert_allclose(ys, [0.005, 0.015], atol=1e-9)


def test_via_points_make_polylines_through_the_via():
    via = np.array([[0.02, 0.0, 0.08]])
    m = muscle("plane", "line3", vias=[(via, "point", False, "origin")])
    lines = m.lines(10, "equal-area")
    assert lines.shape == (10, 3, 3)
    np.testing.assert_allclose(lines[:, 1], np.broadcast_to(via[0], (10, 3)), atol=1e-15)
    y = m.effect(10, 100.0, "equal-area")[0]
    # the force on the origin bone points at the via, the one on the insertion bone too
    e_o = (via[0] - lines[:, 0]) / np.linalg.norm(via[0] - lines[:, 0], axis=1)[:, None]
    np.testing.assert_allclose(y[0:3], 10.0 * e_o.sum(axis=0), rtol=1e-12)
    e_i = (via[0] - lines[:, 2]) / np.linalg.norm(via[0] - lines[:, 2], axis=1)[:, None]
    np.testing.assert_allclose(y[6:9], 10.0 * e_i.sum(axis=0), rtol=1e-12)


def test_sub_areas_share_lines_by_weight_and_default_pairing():
    o1, o2 = area("plane", 0.0, 1), area("line1", 0.0, 3) + [0.1, 0, 0]
    i1, i2 = area("line3", 0.15, 2), area("point", 0.15, 4) + [0.1, 0, 0]
    m = _core.Muscle([(o1, None, False), (o2, None, False)], [(i1, None, False), (i2, None, False)])
    assert [b[:2] for b in m.bundles] == [(0, 0), (1, 1)]
    for n in (2, 10, 101, 300):
        alloc = m.allocation(n, "equal-area")
        assert sum(alloc) == n and min(alloc) >= 1
        w = np.array([b[2] for b in m.bundles])
        assert np.all(np.abs(np.array(alloc) - n * w / w.sum()) <= 1.0 + 1e-9)
    # explicit pairing and weights; a bad index is a typed error
    m2 = _core.Muscle(
        [(o1, None, False), (o2, None, False)], [(i1, None, False)], bundles=[(0, 0, 1.0), (1, 0, 3.0)]
    )
    assert m2.allocation(8, "equal-area") == [2, 6]
    with pytest.raises(errors.BadPairingError, match="insertion"):
        _core.Muscle([(o1, None, False)], [(i1, None, False)], bundles=[(0, 1, None)])
    with pytest.raises(errors.BadPairingError, match="explicit"):
        _core.Muscle(
            [(o1, None, False), (o2, None, False), (o1 + 0.2, None, False)],
            [(i1, None, False), (i2, None, False)],
        )
    with pytest.raises(errors.InadmissibleLineCountError):
        m.lines(0, "equal-area")


def test_plane_fit_polygon_bounds_the_samples():
    pts = area("plane", 0.0, 1)
    f = fit_plane(pts)
    m = _core.Muscle([(pts, "plane", False)], [(area("point", 0.15, 2), "point", False)])
    samples = m.lines(200, "equal-area")[:, 0] - f["centroid"]
    uv = np.stack([samples @ f["u_axis"], samples @ f["v_axis"]], axis=1)
    poly = f["polygon_uv"]
    # every sample is inside the convex polygon (all cross products non-negative)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        cross = (b[0] - a[0]) * (uv[:, 1] - a[1]) - (b[1] - a[1]) * (uv[:, 0] - a[0])
        assert cross.min() > -1e-12


def test_area_errors_carry_their_fields():
    """A fit error of one area names the muscle, the area and its file in the message and carries
    the fields as attributes (no message parsing needed)."""
    import numpy as np

    from musdisc.discretise.lines import build
    from musdisc.errors import TooFewPointsError
    from musdisc.model import Area, Muscle

    good = Area("ori", np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0]]), "pelvis")
    bad = Area("ins", np.array([[0.0, 0.0, 0.3]]), "femur", source="ins.csv", shape="line1")
    with pytest.raises(TooFewPointsError) as info:
        build(Muscle("m", (good,), (bad,), pcsa_m2=1e-3))
    e = info.value
    assert str(e).startswith("muscle 'm', insertion area 'ins' from ins.csv: a line of order 1 fit needs")
    assert (e.side, e.index, e.needed, e.got, e.muscle, e.area, e.source) == (
        "insertion", 0, 2, 1, "m", "ins", "ins.csv"
    )
