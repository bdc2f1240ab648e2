"""A small synthetic dataset whose generalised force vectors are known in closed form.

It is analytic geometry, not anatomy: it exists so that ``musdisc demo`` runs anywhere and so
that the numerics can be checked against exact integrals. With a uniform force density over the
attachment (total P = PCSA * sigma), the large-n limit of Y_n is an integral that has a closed
form for these three muscles:

* ``segment_to_point``: origin the straight segment x in [a, b] on the x axis, insertion the
  point (0, 0, h);
* ``disc_to_point``: origin a disc of radius R in z = 0 centred on the origin (sampled finely
  enough that its convex hull has the disc's area to 1e-4), insertion (0, 0, h);
* ``twisted_segments``: origin the segment (L s, 0, 0), insertion (L s cos t, L s sin t, h),
  s in [-1/2, 1/2], matched at equal s (a hyperbolic-paraboloid ruled surface).

A fourth muscle, ``rectangle_to_arc`` (a plane origin and a curved line insertion), has no
closed form; it is there to exercise the plane-line bundle map and the rank of a muscle with no
point attachment.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

#: total muscle force of every synthetic muscle: PCSA 10 cm^2 x 30 N/cm^2, newtons
PCSA_CM2 = 10.0
SIGMA_N_PER_CM2 = 30.0
P = PCSA_CM2 * SIGMA_N_PER_CM2

SEG = {"a": 0.02, "b": 0.08, "h": 0.12}
DISC = {"R": 0.04, "h": 0.10}
TWIST = {"L": 0.06, "h": 0.15, "theta_deg": 60.0}


def segment_to_point(a: float, b: float, h: float, p: float = P) -> dict:
    """Closed-form Y of a uniform segment x in [a, b] pulling towards (0, 0, h)."""
    length = b - a
    c = 0.5 * (a + b)
    s_ab = math.hypot(b, h) - math.hypot(a, h)
    as_ab = math.asinh(b / h) - math.asinh(a / h)
    fx = -(p / length) * s_ab
    fz = (p * h / length) * as_ab
    my = -(p * h / length) * (s_ab - c * as_ab)
    return {
        "force_N": [fx, 0.0, fz],
        "moment_origin_Nm": [0.0, my, 0.0],
        "force_insertion_N": [-fx, 0.0, -fz],
        "moment_insertion_Nm": [0.0, 0.0, 0.0],
    }


def disc_to_point(radius: float, h: float, p: float = P) -> dict:
    """Closed-form Y of a uniform disc of radius R in z = 0 pulling towards (0, 0, h)."""
    fz = p * (2.0 * h / radius**2) * (math.hypot(radius, h) - h)
    return {
        "force_N": [0.0, 0.0, fz],
        "moment_origin_Nm": [0.0, 0.0, 0.0],
        "force_insertion_N": [0.0, 0.0, -fz],
        "moment_insertion_Nm": [0.0, 0.0, 0.0],
    }


def twisted_segments(length: float, h: float, theta: float, p: float = P) -> dict:
    """Closed-form Y of lines from (L s, 0, 0) to (L s cos t, L s sin t, h), s in [-1/2, 1/2]."""
    a = 2.0 * length**2 * (1.0 - math.cos(theta))
    ra = math.sqrt(a)
    fz = p * h * (2.0 / ra) * math.asinh(ra / (2.0 * h))
    s = 0.5
    j = s * math.sqrt(a * s * s + h * h) / (2 * a) - h * h / (2 * a**1.5) * math.asinh(s * ra / h)
    mz = p * length**2 * math.sin(theta) * 2.0 * j
    return {
        "force_N": [0.0, 0.0, fz],
        "moment_origin_Nm": [0.0, 0.0, mz],
        "force_insertion_N": [0.0, 0.0, -fz],
        "moment_insertion_Nm": [0.0, 0.0, -mz],
    }


def _segment(p0, p1, n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(p0, float) * (1 - t) + np.asarray(p1, float) * t


def _disc(radius: float, rings: int = 12, boundary: int = 720) -> np.ndarray:
    pts = [np.zeros(3)]
    for k in range(1, rings + 1):
        r = radius * k / rings
        m = boundary if k == rings else 8 * k
        ang = 2 * math.pi * np.arange(m) / m
        pts.append(np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros(m)], axis=1))
    return np.vstack([np.atleast_2d(p) for p in pts])


def geometry() -> dict[str, dict[str, np.ndarray]]:
    """The attachment points (metres) of every synthetic muscle."""
    th = math.radians(TWIST["theta_deg"])
    L, h = TWIST["L"], TWIST["h"]
    u, v = np.meshgrid(np.linspace(-0.03, 0.03, 7), np.linspace(-0.01, 0.01, 3))
    rect = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    s = np.linspace(-0.5, 0.5, 15)
    arc = np.stack([0.025 * s * 2, 0.004 * np.cos(math.pi * s), 0.11 + 0.006 * s**2], axis=1)
    return {
        "segment_to_point": {
            "origin": _segment([SEG["a"], 0, 0], [SEG["b"], 0, 0], 31),
            "insertion": np.array([[0.0, 0.0, SEG["h"]]]),
        },
        "disc_to_point": {"origin": _disc(DISC["R"]), "insertion": np.array([[0.0, 0.0, DISC["h"]]])},
        "twisted_segments": {
            "origin": _segment([-L / 2, 0, 0], [L / 2, 0, 0], 25),
            "insertion": _segment(
                [-L / 2 * math.cos(th), -L / 2 * math.sin(th), h],
                [L / 2 * math.cos(th), L / 2 * math.sin(th), h],
                25,
            ),
        },
        "rectangle_to_arc": {"origin": rect, "insertion": arc},
    }


SHAPES = {
    "segment_to_point": ("line1", "point"),
    "disc_to_point": ("plane", "point"),
    "twisted_segments": ("line1", "line1"),
    "rectangle_to_arc": ("plane", "line3"),
}


def expected() -> dict[str, dict]:
    """Closed-form large-n limits of Y (SI), by muscle."""
    return {
        "segment_to_point": segment_to_point(SEG["a"], SEG["b"], SEG["h"]),
        "disc_to_point": disc_to_point(DISC["R"], DISC["h"]),
        "twisted_segments": twisted_segments(TWIST["L"], TWIST["h"], math.radians(TWIST["theta_deg"])),
    }


def write(folder: str | Path) -> Path:
    """Writes the dataset (manifest, CSV points in metres, expected.json) into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Synthetic dataset made by data/make_synthetic.py (musdisc.datasets.synthetic); do not edit.",
        "# Analytic geometry, not anatomy: closed-form generalised forces are in expected.json.",
        "[dataset]",
        'name = "musdisc synthetic (analytic geometry)"',
        'units = "m"',
        'provenance = "Synthetic: analytic segments, a disc, a rectangle and an arc generated by '
        'musdisc.datasets.synthetic; closed-form generalised force vectors in expected.json."',
        'licence = "Public domain (CC0): generated data."',
        "synthetic = true",
        'expected = "expected.json"',
        f"sigma_N_per_cm2 = {SIGMA_N_PER_CM2}",
        "",
    ]
    for name, g in geometry().items():
        o_shape, i_shape = SHAPES[name]
        lines += ["[[muscles]]", f'name = "{name}"', f"pcsa_cm2 = {PCSA_CM2}", ""]
        for side, shape in (("origin", o_shape), ("insertion", i_shape)):
            fname = f"{name}_{side}.csv"
            np.savetxt(folder / fname, g[side], delimiter=",", header="units: m\nx,y,z", fmt="%.12g")
            body = "base" if side == "origin" else "moving"
            lines += [
                f"  [[muscles.{side}]]",
                f'  name = "{side}"',
                f'  body = "{body}"',
                f'  csv = "{fname}"',
                f'  shape = "{shape}"',
                "",
            ]
    (folder / "synthetic.toml").write_text("\n".join(lines), encoding="utf-8")
    (folder / "expected.json").write_text(json.dumps(expected(), indent=1), encoding="utf-8")
    return folder / "synthetic.toml"
