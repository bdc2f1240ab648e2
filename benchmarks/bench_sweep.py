"""Benchmark: the Rust batch sweep (``musdisc._core.sweep``) against a plain numpy sweep.

Workload: seeded random lower-limb-like muscles with straight-line origins (fitted as "line1")
and either straight-line or small point-cloud insertions ("line1" / "point"), rigid poses of the
insertion body about a hip-like centre, n = 1..300 lines, scheme "equal-area". Both
implementations compute Y (m, len(ns), p, 12) from the same attachments; the results are
compared and one JSON object is printed to stdout.

    python benchmarks/bench_sweep.py            # full workload (about a minute)
    python benchmarks/bench_sweep.py --quick    # CI smoke run (seconds)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# the numpy oracle lives with the tests (tests/oracles); musdisc is the installed package
_TESTS = str(Path(__file__).resolve().parents[1] / "tests")
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

from oracles.numpy_effect import sweep_segments  # noqa: E402

HIP = np.zeros(3)
TARGET_RATIO = 30.0


@dataclass
class Workload:
    """Attachment data and their exact straight-segment descriptions."""

    origin_points: list[np.ndarray]  # per muscle (k, 3), evenly spaced along the segment
    insertion_points: list[np.ndarray]  # per muscle: segment samples or a small cloud
    insertion_is_point: np.ndarray  # (m,) bool
    origin_ends: np.ndarray  # (m, 2, 3)
    insertion_ends: np.ndarray  # (m, 2, 3); both ends = the cloud mean for a point insertion
    forces: np.ndarray  # (m,) N
    poses: np.ndarray  # (p, 4, 4)
    ns: list[int]
    seed: int

    @property
    def line_evaluations(self) -> int:
        """One line in one pose: sum over muscles, n and poses of n."""
        return len(self.forces) * len(self.poses) * int(sum(self.ns))


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def hip_poses(rng: np.random.Generator, count: int, max_deg: float = 60.0) -> np.ndarray:
    """``count`` rigid poses: the identity, then rotations about HIP of up to +/- max_deg."""
    poses = np.tile(np.eye(4), (count, 1, 1))
    for p in range(1, count):
        rot = rotation(rng.normal(size=3), np.deg2rad(rng.uniform(-max_deg, max_deg)))
        poses[p, :3, :3] = rot
        poses[p, :3, 3] = HIP - rot @ HIP
    return poses


def _segment(rng: np.random.Generator, centre: np.ndarray, lo: float, hi: float) -> np.ndarray:
    direction = rng.normal(size=3)
    half = 0.5 * rng.uniform(lo, hi) * direction / np.linalg.norm(direction)
    return np.stack([centre - half, centre + half])


def make_workload(
    muscles: int = 120,
    ns: list[int] | None = None,
    n_poses: int = 10,
    seed: int = 20240601,
    point_fraction: float = 0.35,
) -> Workload:
    """A seeded random workload (metres, newtons).

    Origins: straight segments 30-150 mm long, 11-40 evenly spaced data points (both ends
    included, so the data mean is the midpoint), centred 20-100 mm from the hip centre.
    Insertions: straight segments 10-60 mm (11-40 points) or point clouds of 3-8 points within
    3 mm, 0.1-0.4 m from the origin and at least 30 mm farther from the hip than the origin, so
    that no line degenerates in any pose (rotations about the hip keep distances to it).
    """
    rng = np.random.default_rng(seed)
    ns = list(range(1, 301)) if ns is None else list(ns)
    o_pts, i_pts, o_ends, i_ends = [], [], [], []
    is_point = rng.random(muscles) < point_fraction
    for j in range(muscles):
        while True:
            d = rng.normal(size=3)
            c_o = HIP + rng.uniform(0.02, 0.10) * d / np.linalg.norm(d)
            oe = _segment(rng, c_o, 0.030, 0.150)
            d = rng.normal(size=3) + np.array([0.0, 0.0, -1.5])  # mostly distal
            c_i = c_o + rng.uniform(0.10, 0.40) * d / np.linalg.norm(d)
            ie = np.stack([c_i, c_i]) if is_point[j] else _segment(rng, c_i, 0.010, 0.060)
            r_o = np.linalg.norm(oe - HIP, axis=1).max()
            r_i = np.linalg.norm(ie - HIP, axis=1).min()
            if r_i - r_o > 0.030:
                break
        s = np.linspace(0.0, 1.0, int(rng.integers(11, 41)))[:, None]
        o_pts.append(oe[0] + s * (oe[1] - oe[0]))
        if is_point[j]:
            cloud = c_i + rng.uniform(-0.003, 0.003, size=(int(rng.integers(3, 9)), 3))
            i_pts.append(cloud)
            ie = np.stack([cloud.mean(axis=0)] * 2)
        else:
            s = np.linspace(0.0, 1.0, int(rng.integers(11, 41)))[:, None]
            i_pts.append(ie[0] + s * (ie[1] - ie[0]))
        o_ends.append(oe)
        i_ends.append(ie)
    forces = rng.uniform(2.0, 30.0, muscles) * 61.0  # PCSA (cm^2) * sigma (61 N/cm^2)
    return Workload(
        origin_points=o_pts,
        insertion_points=i_pts,
        insertion_is_point=is_point,
        origin_ends=np.array(o_ends),
        insertion_ends=np.array(i_ends),
        forces=forces,
        poses=hip_poses(rng, n_poses),
        ns=ns,
        seed=seed,
    )


def build_muscles(w: Workload) -> list:
    """Rust models of the workload, shapes forced to "line1" (segments) and "point" (clouds)."""
    from musdisc import _core

    return [
        _core.Muscle(
            origins=[(o, "line1", False)],
            insertions=[(i, "point" if pt else "line1", False)],
        )
        for o, i, pt in zip(w.origin_points, w.insertion_points, w.insertion_is_point, strict=True)
    ]


def run_rust(muscles: list, w: Workload) -> np.ndarray:
    from musdisc import _core

    return _core.sweep(muscles, w.forces, w.ns, w.poses, "equal-area")


def run_numpy(w: Workload) -> np.ndarray:
    return sweep_segments(w.origin_ends, w.insertion_ends, w.forces, w.ns, w.poses)


def max_rel_diff(a: np.ndarray, b: np.ndarray, w: Workload) -> tuple[float, float]:
    """(max relative, max absolute) difference of two (m, k, p, 12) sweeps.

    Forces are scaled by F and moments by F * l, l = max(centroid distance, longest attachment)
    of the muscle (entries such as M_o for n = 1 are exactly zero, so entry-wise relative
    differences would be meaningless).
    """
    c_o = w.origin_ends.mean(axis=1)
    c_i = w.insertion_ends.mean(axis=1)
    longest = np.maximum(
        np.linalg.norm(np.diff(w.origin_ends, axis=1)[:, 0], axis=1),
        np.linalg.norm(np.diff(w.insertion_ends, axis=1)[:, 0], axis=1),
    )
    length = np.maximum(np.linalg.norm(c_o - c_i, axis=1), longest)
    col = np.tile(np.repeat([0.0, 1.0], 3), 2)  # 0: force entry, 1: moment entry
    scale = w.forces[:, None] * np.where(col[None] == 1.0, length[:, None], 1.0)  # (m, 12)
    d = np.abs(a - b)
    if np.isnan(d).any():
        return float("inf"), float("inf")
    return float((d / scale[:, None, None, :]).max()), float(d.max())


def time_best(fn, runs: int, budget_s: float | None = None) -> tuple[float, object, int]:
    """Best of up to ``runs`` wall times (perf_counter); stop early once ``budget_s`` is spent."""
    best, out, done, spent = float("inf"), None, 0, 0.0
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best, done, spent = min(best, dt), done + 1, spent + dt
        if budget_s is not None and spent > budget_s:
            break
    return best, out, done


def machine() -> dict:
    info = {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small workload for CI smoke runs")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument(
        "--threads",
        type=int,
        default=None,
        help="rayon threads for the Rust sweep (sets RAYON_NUM_THREADS; default: all cores)",
    )
    args = ap.parse_args(argv)
    if args.threads is not None:  # read by rayon when its pool starts, at the first sweep
        os.environ["RAYON_NUM_THREADS"] = str(args.threads)
    threads = int(os.environ.get("RAYON_NUM_THREADS") or 0) or os.cpu_count()
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else None

    if args.quick:
        w = make_workload(muscles=20, ns=list(range(1, 41)), seed=args.seed)
        numpy_runs, numpy_budget = 1, None
    else:
        w = make_workload(muscles=120, ns=list(range(1, 301)), seed=args.seed)
        numpy_runs, numpy_budget = 3, 40.0

    t0 = time.perf_counter()
    muscles = build_muscles(w)
    build_s = time.perf_counter() - t0
    run_rust(muscles, w)  # warm-up
    rust_s, y_rust, rust_runs = time_best(lambda: run_rust(muscles, w), 3)
    numpy_s, y_numpy, np_runs = time_best(lambda: run_numpy(w), numpy_runs, numpy_budget)
    rel, absd = max_rel_diff(y_rust, y_numpy, w)

    evals = w.line_evaluations
    ratio = numpy_s / rust_s
    report = {
        "workload": {
            "muscles": len(w.forces),
            "line_insertions": int((~w.insertion_is_point).sum()),
            "point_insertions": int(w.insertion_is_point.sum()),
            "origin_data_points": [min(map(len, w.origin_points)), max(map(len, w.origin_points))],
            "ns": f"{min(w.ns)}..{max(w.ns)}",
            "n_count": len(w.ns),
            "poses": len(w.poses),
            "max_rotation_deg": 60,
            "scheme": "equal-area",
            "shapes": "origin line1; insertion line1 or point",
            "line_evaluations": evals,
            "seed": w.seed,
            "quick": args.quick,
            "rust_model_build_seconds": build_s,
        },
        "rust": {
            "seconds": rust_s,
            "line_evaluations_per_s": evals / rust_s,
            "runs": rust_runs,
            "timing": "best of runs after one warm-up; lines + Y, muscles pre-fitted",
        },
        "numpy": {
            "seconds": numpy_s,
            "line_evaluations_per_s": evals / numpy_s,
            "runs": np_runs,
            "timing": "best of runs; sampling + Y from segment ends",
        },
        "ratio": ratio,
        "target_ratio": TARGET_RATIO,
        "meets_target": bool(ratio >= TARGET_RATIO),
        "max_rel_diff": rel,
        "max_abs_diff": absd,
        "threads": threads,
        "machine": {**machine(), "load_average_1min_before": load_before},
    }
    print(json.dumps(report, indent=2))
    return 0 if rel < 1e-9 else 1


if __name__ == "__main__":
    raise SystemExit(main())
