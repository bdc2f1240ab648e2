"""The embedded synthetic dataset: Y of the large representation against closed-form integrals,
and convergence orders of the two schemes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from musdisc.datasets import synthetic
from musdisc.discretise.effect import effect
from musdisc.discretise.lines import build
from musdisc.io import load_dataset

SYNTHETIC = Path(__file__).resolve().parents[1] / "data" / "synthetic" / "synthetic.toml"


def closed_form(name: str) -> np.ndarray:
    e = synthetic.expected()[name]
    return np.concatenate(
        [e["force_N"], e["moment_origin_Nm"], e["force_insertion_N"], e["moment_insertion_Nm"]]
    )


def test_embedded_data_is_what_the_script_makes(tmp_path):
    synthetic.write(tmp_path)
    for f in tmp_path.iterdir():
        assert (SYNTHETIC.parent / f.name).read_text() == f.read_text(), f.name
    ds = load_dataset(SYNTHETIC)
    assert ds.synthetic and "Synthetic" in ds.provenance
    assert set(ds.expected) == {"segment_to_point", "disc_to_point", "twisted_segments"}


def test_closed_forms_against_direct_quadrature():
    # an independent check of the formulas: fine midpoint quadrature with numpy
    a, b, h = synthetic.SEG["a"], synthetic.SEG["b"], synthetic.SEG["h"]
    x = a + (np.arange(200000) + 0.5) * (b - a) / 200000
    d = np.stack([-x, 0 * x, h + 0 * x], axis=1)
    e = d / np.linalg.norm(d, axis=1)[:, None]
    f = synthetic.P * e.mean(axis=0)
    r = np.stack([x - (a + b) / 2, 0 * x, 0 * x], axis=1)
    m = synthetic.P * np.cross(r, e).mean(axis=0)
    y = closed_form("segment_to_point")
    np.testing.assert_allclose(f, y[0:3], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(m, y[3:6], rtol=1e-9, atol=1e-9)
    L, h, th = synthetic.TWIST["L"], synthetic.TWIST["h"], math.radians(synthetic.TWIST["theta_deg"])
    s = (np.arange(200000) + 0.5) / 200000 - 0.5
    p = np.stack([L * s, 0 * s, 0 * s], axis=1)
    q = np.stack([L * s * math.cos(th), L * s * math.sin(th), h + 0 * s], axis=1)
    e = (q - p) / np.linalg.norm(q - p, axis=1)[:, None]
    y = closed_form("twisted_segments")
    np.testing.assert_allclose(synthetic.P * e.mean(axis=0), y[0:3], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(synthetic.P * np.cross(p, e).mean(axis=0), y[3:6], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["segment_to_point", "disc_to_point", "twisted_segments"])
def test_large_representation_matches_the_closed_form(name):
    ds = load_dataset(SYNTHETIC)
    m = ds.muscle(name)
    assert m.max_force_N == pytest.approx(synthetic.P)
    core = build(m)
    y_ref = closed_form(name)
    scale_f = np.linalg.norm(y_ref[0:3])
    scale_m = 0.05 * scale_f  # moments of a 5 cm lever
    errs = {}
    for scheme in ("strips", "equal-area"):
        n = core.next_admissible(400, scheme)
        y = effect(m, n, scheme=scheme)[0]
        errs[scheme] = (
            np.abs(y[[0, 1, 2, 6, 7, 8]] - y_ref[[0, 1, 2, 6, 7, 8]]).max() / scale_f,
            np.abs(y[[3, 4, 5, 9, 10, 11]] - y_ref[[3, 4, 5, 9, 10, 11]]).max() / scale_m,
        )
    # equal-area is a midpoint quadrature: accurate to ~1e-4 at n = 400 (the disc's polygon
    # is an inscribed 720-gon, area error ~1e-5)
    assert max(errs["equal-area"]) < 2e-4, errs
    assert max(errs["strips"]) < 5e-3, errs


def test_equal_area_converges_at_second_order_strips_at_first_on_lines():
    ds = load_dataset(SYNTHETIC)
    m = ds.muscle("twisted_segments")
    y_ref = closed_form("twisted_segments")
    rates = {}
    for scheme in ("strips", "equal-area"):
        err = [np.linalg.norm(effect(m, n, scheme=scheme)[0] - y_ref) for n in (20, 40, 80)]
        rates[scheme] = np.log2(err[0] / err[1]), np.log2(err[1] / err[2])
    assert all(1.8 < r < 2.2 for r in rates["equal-area"]), rates
    assert all(0.8 < r < 1.2 for r in rates["strips"]), rates


def test_expected_json_is_consistent(tmp_path):
    data = json.loads((SYNTHETIC.parent / "expected.json").read_text())
    for name, e in data.items():
        np.testing.assert_allclose(np.array(e["force_N"]), -np.array(e["force_insertion_N"]))
        assert name in synthetic.SHAPES
