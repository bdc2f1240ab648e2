"""Attachment fits against analytic shapes, and their bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc import errors
from musdisc.discretise.fit import classify, fit_area, fit_line, fit_plane, fit_point

rng = np.random.default_rng(7)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def test_point_is_the_mean():
    pts = rng.normal(scale=0.003, size=(9, 3)) + [0.1, 0.2, 0.3]
    f = fit_point(pts)
    np.testing.assert_allclose(f["centroid"], pts.mean(axis=0), atol=1e-15)
    d = np.linalg.norm(pts - pts.mean(axis=0), axis=1)
    assert f["rms"] == pytest.approx(np.sqrt(np.mean(d**2)))
    assert f["max_residual"] == pytest.approx(d.max())


@pytest.mark.parametrize("order", [1, 2, 3])
def test_line_fit_is_exact_for_a_polynomial_in_chord_length(order):
    # points on a straight line, unevenly spaced, then bent by an order-k polynomial of the
    # normalised chord parameter is not exact in general; a straight line is exact at any order
    t = np.sort(rng.uniform(0, 1, 12))
    t = (t - t[0]) / (t[-1] - t[0])
    p0, d = np.array([0.01, 0.02, 0.03]), np.array([0.03, -0.04, 0.0])
    pts = p0 + t[:, None] * d
    f = fit_line(pts[rng.permutation(12)], order)
    assert f["rms"] < 1e-12 and f["max_residual"] < 1e-12
    assert f["arc_length"] == pytest.approx(np.linalg.norm(d), rel=1e-9)


def test_higher_order_reduces_the_residual_of_an_arc():
    ang = np.linspace(0, np.pi / 2, 25)
    pts = np.stack([0.04 * np.cos(ang), 0.04 * np.sin(ang), np.zeros_like(ang)], axis=1)
    r = [fit_line(pts, k)["rms"] for k in (1, 2, 3)]
    assert r[0] > 3 * r[1] > 0 and r[2] <= r[1]
    # the arc length of the cubic approaches the quarter circle
    assert fit_line(pts, 3)["arc_length"] == pytest.approx(0.04 * np.pi / 2, rel=5e-3)


def test_plane_fit_of_a_rotated_rectangle():
    u, v = np.meshgrid(np.linspace(0, 0.06, 7), np.linspace(0, 0.02, 3))
    flat = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    rot = random_rotation(rng)
    pts = flat @ rot.T + [0.1, -0.2, 0.05]
    f = fit_plane(pts)
    assert f["area"] == pytest.approx(0.06 * 0.02, rel=1e-9)
    np.testing.assert_allclose(sorted(f["extents"]), [0.02, 0.06], rtol=1e-9)
    assert abs(abs(f["normal"] @ rot[:, 2]) - 1) < 1e-12
    assert abs(abs(f["u_axis"] @ rot[:, 0]) - 1) < 1e-12
    assert f["rms"] < 1e-12


def test_plane_residuals_measure_out_of_plane_scatter():
    i, j = np.meshgrid(np.arange(6), np.arange(4))
    u, v = 0.01 * i, 0.01 * j
    z = 0.001 * (-1.0) ** (i + j).ravel()  # a checkerboard: orthogonal to 1, u and v
    pts = np.stack([u.ravel(), v.ravel(), z], axis=1)
    f = fit_plane(pts)
    assert f["rms"] == pytest.approx(0.001, rel=1e-6)
    assert f["max_residual"] == pytest.approx(0.001, rel=1e-6)


def test_outline_polygon_keeps_a_concave_shape():
    # an L-shaped outline: its area is less than its convex hull's
    outline = np.array(
        [[0, 0, 0], [0.04, 0, 0], [0.04, 0.01, 0], [0.01, 0.01, 0], [0.01, 0.03, 0], [0, 0.03, 0]],
        dtype=float,
    )
    assert fit_plane(outline, outline=True)["area"] == pytest.approx(0.04 * 0.01 + 0.01 * 0.02)
    assert fit_plane(outline)["area"] > 0.04 * 0.01 + 0.01 * 0.02


def test_classification_and_forced_shapes():
    blob = rng.normal(scale=0.002, size=(8, 3))
    assert classify(blob)["shape"] == "point"
    s = np.linspace(0, 1, 20)
    strip = np.stack([0.08 * s, 0.002 * np.sin(7 * s), np.zeros_like(s)], axis=1)
    assert classify(strip)["shape"].startswith("line")
    arc = np.stack([0.05 * np.cos(2 * s), 0.05 * np.sin(2 * s), 0.0005 * s], axis=1)
    assert classify(arc)["shape"] in ("line2", "line3")
    u, v = np.meshgrid(np.linspace(0, 0.06, 7), np.linspace(0, 0.04, 5))
    sheet = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    assert classify(sheet)["shape"] == "plane"
    # thresholds are overridable
    assert classify(sheet, point_max_extent_m=0.1)["shape"] == "point"
    assert classify(sheet, line_max_aspect=0.9)["shape"].startswith("line")
    assert fit_area(sheet, "line1")["shape"] == "line1"


@pytest.mark.parametrize(
    "points, call, exc",
    [
        (np.zeros((0, 3)), lambda p: fit_point(p), errors.TooFewPointsError),
        (np.zeros((1, 3)), lambda p: fit_line(p, 1), errors.TooFewPointsError),
        (np.array([[0, 0, 0], [0.01, 0, 0]], float), lambda p: fit_plane(p), errors.TooFewPointsError),
        (
            np.array([[0, 0, 0], [0.01, 0, 0], [0.03, 0, 0]], float),
            lambda p: fit_plane(p),
            errors.CollinearPointsError,
        ),
        (np.array([[0, 0, np.nan], [0.01, 0, 0]]), lambda p: fit_point(p), errors.NonFiniteError),
        (
            np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0, 0]], float),
            lambda p: fit_line(p, 1),
            errors.DuplicatePointsError,
        ),
        (
            np.array([[0, 0, 0], [400.0, 0, 0], [800, 10, 0]]),
            lambda p: fit_line(p, 1),
            errors.ImplausibleSizeError,
        ),
        (
            np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0.001, 0]]),
            lambda p: fit_line(p, 4),
            errors.BadOrderError,
        ),
        (np.ones((4, 2)), lambda p: fit_point(p), errors.ShapeMismatchError),
    ],
)
def test_bad_inputs_raise_typed_errors_that_say_what_to_do(points, call, exc):
    with pytest.raises(exc) as e:
        call(points)
    assert isinstance(e.value, errors.MusdiscError)
    assert len(str(e.value)) > 20


def test_wrong_units_message_suggests_millimetres():
    femur_mm = np.array([[0, 0, 0], [0, 0, 400.0], [1, 0, 200]])
    with pytest.raises(errors.ImplausibleSizeError, match="millimetres"):
        fit_line(femur_mm, 1)
