"""musdisc next to its fastest peers, in one run: MuJoCo's tendon moment arms on MyoSuite's myoLegs
against musdisc's on gait2392 and Rajagopal2016, and generic QP solvers (DAQP, OSQP) against
musdisc's on musdisc's own static-optimisation problem of each frame of the gait2392 walk. Prints
JSON with every figure, the ratios and the load average.

    python benchmarks/bench_peers.py [--poses 1000] [--repeats 31] [--myolegs myolegs.xml]

The peers are the optional extra ``bench`` (``pip install "musdisc[bench]"``: mujoco, myo-sim,
daqp, osqp); each one that is not installed, or whose model is not found, is skipped with the
reason in its ``skipped`` entry. The shared data (``MUSDISC_SHARED_DATA``) give the OpenSim
models and the walk.

**Moment arms** (the code of ``bench_momentarms.py``): musdisc's sparse output (the spanned
(muscle, coordinate) pairs only) on one and two threads at ``--poses`` poses uniform within 5-95%
of the ranges; MuJoCo's ``mj_kinematics`` + ``mj_comPos`` + ``mj_tendon`` per pose from Python on
myoLegs (found through ``--myolegs``, ``MUSDISC_MYOLEGS``, the installed ``myo_sim`` package or
``~/.cache/musdisc/myo_sim``), meshes dropped. Medians, us per pair and pose, wall and process CPU
time; ``mujoco_over_musdisc`` is MuJoCo's time per pair over musdisc's (> 1: musdisc faster).

**Static optimisation, one frame**: the gait2392 walk (subject01 walk1, 0.5-1.6 s, 67 frames,
92 muscles and the 9 residual actuators, OpenSim's tool settings) as ``bench_gait.py`` prepares
it; musdisc's ``static_optimization_problems`` gives, per frame, the matrix A (the balanced
coordinates x muscles and actuators), the generalised forces tau and the bounds of the QP
min sum a^2 s.t. A a = tau, lb <= a <= ub that its static optimisation solves. Every solver
solves every frame from Python, cold and warm-started from the previous frame's solution where
it can: musdisc's ``_core.qp_min_norm_dual`` (the dual semismooth Newton method of static
optimisation), DAQP (dual active set, H = I; no warm start in its Python interface) and OSQP
(ADMM, eps 1e-9, polished; warm: one solver whose ``update`` between frames starts from the
previous solution). Medians over the frames of the best of ``--repeats``
passes, us per frame; the largest difference of each solver's activations from musdisc's
whole static optimisation, and ``peer_over_musdisc`` ratios (> 1: musdisc faster). musdisc's whole
static optimisation per frame (inverse dynamics, moment arms, actuator columns and the QP, in Rust,
on all threads; wall and CPU time) is given beside it.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# bench_momentarms beside this file (run as a script or as python -m benchmarks.bench_peers), and
# the tests' list of the walk's files (tests/walking_data.py); musdisc is the installed package
_HERE = Path(__file__).resolve().parent
for _path in (str(_HERE), str(_HERE.parent / "tests")):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import bench_momentarms as bma  # noqa: E402
from musdisc import _core  # noqa: E402
from musdisc.io import shared_data_dir  # noqa: E402

#: issue targets: MuJoCo's time per pair over musdisc's (gait2392, one thread); us per frame
TARGET_MUJOCO_RATIO = 2.0
TARGET_SO_US = 30.0


def moment_arms(args) -> dict:
    shared = shared_data_dir()
    out: dict = {"musdisc": []}
    for path in (
        shared / "gait2392" / "subject01_simbody.osim",
        shared / "opensim_models" / "Rajagopal2016.osim",
    ):
        if not path.is_file():
            out["musdisc"].append({"model": path.name, "skipped": f"{path} not found"})
            continue
        res, *_ = bma.bench_musdisc(str(path), args.poses, args.repeats)
        out["musdisc"].append({k: v for k, v in res.items() if not k.startswith("dense")})
    out["mujoco"] = bma.bench_mujoco(args.myolegs, args.poses, args.repeats)
    mj = out["mujoco"]
    if "skipped" not in mj:
        ratios = {}
        for m in out["musdisc"]:
            if "skipped" in m:
                continue
            for key in ("sparse_1_thread", "sparse_2_threads"):
                ratios[f"{m['model']} {key}"] = {
                    "wall": mj["us_per_pair"] / m[key]["us_per_pair"],
                    "cpu": mj["cpu_us_per_pair"] / m[key]["cpu_us_per_pair"],
                }
        out["mujoco_over_musdisc"] = ratios
    return out


def walk_problem():
    """The gait2392 walk's static-optimisation inputs as bench_gait prepares them."""
    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.gait.pipeline import actuator_spec, muscle_control_bounds
    from musdisc.io.loads import read_actuators, read_external_loads
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel
    from walking_data import ACT, GRF, IK, MODEL, WINDOW

    paths = [MODEL, IK, GRF, ACT]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        return None, f"not found: {', '.join(missing)}"
    model_path, ik, grf, act = paths
    model = read_osim(model_path)
    km = KinematicModel(model, source=str(model_path))
    times, q, qd, qdd = prepare_coordinates(read_motion(ik), model, *WINDOW, 6.0, tool="analyze")
    q, qd, qdd = km.couple_states(q, qd, qdd)
    lg, lb = loads_in_ground(km, read_external_loads(grf, model), times, q)
    acts = json.dumps([actuator_spec(a) for a in read_actuators(act, model)])
    dep = set(km.dependent_coordinates)
    rows = [i for i, c in enumerate(model["coordinates"]) if not c.get("locked", False) and i not in dep]
    lower, upper = muscle_control_bounds(model)
    return (km, (q, qd, qdd, acts, rows, lg, lb, lower, upper)), None


def per_frame_best(solve, frames: int, repeats: int) -> float:
    """Median over frames of the best of `repeats` passes (seconds per frame)."""
    best = np.full(frames, np.inf)
    for _ in range(repeats):
        for p, dt in enumerate(solve()):
            best[p] = min(best[p], dt)
    return float(statistics.median(best))


def static_optimisation(args) -> dict:
    got, why = walk_problem()
    if got is None:
        return {"skipped": why}
    km, (q, qd, qdd, acts, rows, lg, lb, lower, upper) = got
    n = len(q)
    out: dict = {"trial": "gait2392 subject01 walk1, 0.5-1.6 s", "frames": n}

    so_args = (q, qd, qdd, acts, rows, lg, lb, lower, upper)
    t = bma.timed(lambda: km.core.static_optimization(*so_args), args.repeats)
    out["musdisc_static_optimization"] = {
        "us_per_frame": 1e6 * t["wall_s"] / n,
        "cpu_us_per_frame": 1e6 * t["cpu_s"] / n,
        "threads": os.cpu_count(),
        "note": "the whole static optimisation in Rust: inverse dynamics, moment arms, actuator "
        "columns and the QP, warm-started within chunks of 8 frames; medians of the runs",
    }
    so = km.core.static_optimization(*so_args)
    pr = km.core.static_optimization_problems(*so_args)
    a_mat, rhs = np.asarray(pr["matrix"]), np.asarray(pr["rhs"])
    lo, hi = np.asarray(pr["lower"]), np.asarray(pr["upper"])
    ref = np.asarray(so["controls"])
    out["qp"] = {"rows": a_mat.shape[1], "variables": a_mat.shape[2], "statuses": sorted(set(so["status"]))}
    solvers: dict = {}

    def musdisc_pass(warm: bool, keep: list):
        lam, times = None, []
        keep.clear()
        for p in range(n):
            t = time.perf_counter()
            x, _, _, _, dual = _core.qp_min_norm_dual(a_mat[p], rhs[p], lo, hi, lam if warm else None)
            times.append(time.perf_counter() - t)
            lam = dual
            keep.append(x)
        return times

    for warm in (False, True):
        keep: list = []
        s = per_frame_best(lambda w=warm, k=keep: musdisc_pass(w, k), n, args.repeats)
        solvers[f"musdisc_{'warm' if warm else 'cold'}"] = {
            "us_per_frame": 1e6 * s,
            "max_abs_difference": float(np.max(np.abs(np.asarray(keep) - ref))),
        }
    solvers["daqp"] = _daqp(a_mat, rhs, lo, hi, ref, args.repeats)
    solvers["osqp"] = _osqp(a_mat, rhs, lo, hi, ref, args.repeats)
    out["solvers"] = solvers
    base = solvers["musdisc_warm"]["us_per_frame"]
    out["peer_over_musdisc_warm"] = {
        k: v["us_per_frame"] / base for k, v in solvers.items() if "us_per_frame" in v and k != "musdisc_warm"
    }
    return out


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _daqp(a_mat, rhs, lo, hi, ref, repeats) -> dict:
    try:
        daqp = importlib.import_module("daqp")  # optional peer
    except ImportError:
        return {"skipped": "daqp is not installed (pip install daqp)"}
    from ctypes import c_int

    n, r, nv = a_mat.shape
    h = np.eye(nv)
    f = np.zeros(nv)
    # constraints: the nv simple bounds, then the r equalities (sense 5: active and immutable)
    sense = np.concatenate([np.zeros(nv), np.full(r, 5)]).astype(c_int)
    keep: list = []

    def one_pass():
        times = []
        keep.clear()
        for p in range(n):
            bu = np.concatenate([hi, rhs[p]])
            bl = np.concatenate([lo, rhs[p]])
            t = time.perf_counter()
            x, _, flag, _ = daqp.solve(h, f, a_mat[p], bu, bl, sense)
            times.append(time.perf_counter() - t)
            keep.append(x if flag > 0 else np.full(nv, np.nan))
        return times

    s = per_frame_best(one_pass, n, repeats)
    return {
        "version": _version("daqp"),
        "us_per_frame": 1e6 * s,
        "warm_start": False,
        "max_abs_difference": float(np.nanmax(np.abs(np.asarray(keep) - ref))),
        "unsolved_frames": int(np.isnan(np.asarray(keep)).any(axis=1).sum()),
    }


def _osqp(a_mat, rhs, lo, hi, ref, repeats) -> dict:
    try:
        osqp = importlib.import_module("osqp")  # optional peer
    except ImportError:
        return {"skipped": "osqp is not installed (pip install osqp)"}
    from scipy import sparse

    n, r, nv = a_mat.shape
    # one sparsity pattern for every frame (the union of the frames' non-zeros), so that update()
    # can change the values between frames
    pattern = np.vstack([np.any(a_mat != 0, axis=0), np.eye(nv, dtype=bool)])
    rows_, cols_ = np.nonzero(pattern.T)  # column-major order = CSC data order
    cols_, rows_ = rows_, cols_

    def csc(p):
        full = np.vstack([a_mat[p], np.eye(nv)])
        return sparse.csc_matrix((full[rows_, cols_], (rows_, cols_)), shape=full.shape)

    mats = [csc(p) for p in range(n)]
    settings = dict(eps_abs=1e-9, eps_rel=1e-9, polishing=True, verbose=False, max_iter=200000)
    out: dict = {"version": _version("osqp"), "settings": {"eps": 1e-9, "polish": True}}
    for warm in (False, True):
        keep: list = []
        statuses: list = []

        def one_pass(warm=warm, keep=keep, statuses=statuses):
            times = []
            keep.clear()
            statuses.clear()
            solver = None
            for p in range(n):
                lu = np.concatenate([rhs[p], lo]), np.concatenate([rhs[p], hi])
                ax = mats[p].data.copy()  # OSQP may scale the arrays it is given in place
                t = time.perf_counter()
                if solver is None or not warm:
                    solver = osqp.OSQP()
                    solver.setup(P=sparse.identity(nv, format="csc"), q=np.zeros(nv), A=mats[p].copy(),
                                 l=lu[0], u=lu[1], **settings)
                else:
                    solver.update(Ax=ax, l=lu[0], u=lu[1])
                res = solver.solve()
                times.append(time.perf_counter() - t)
                # a copy: res.x is the solver's own buffer, overwritten by the next solve
                keep.append(np.array(res.x) if res.x is not None else np.full(nv, np.nan))
                statuses.append(str(res.info.status))
            return times

        s = per_frame_best(one_pass, n, repeats)
        kind = "warm" if warm else "cold"
        out[f"{kind}_us_per_frame"] = 1e6 * s
        out[f"{kind}_max_abs_difference"] = float(np.nanmax(np.abs(np.asarray(keep) - ref)))
        out[f"{kind}_statuses"] = {st: statuses.count(st) for st in sorted(set(statuses))}
    out["us_per_frame"] = out["warm_us_per_frame"]
    return out


def targets(out: dict) -> dict:
    """The issue's targets that this run measured, met or not (nothing is asserted)."""
    t: dict = {}
    ma = out["moment_arms"]
    g = next((m for m in ma["musdisc"] if "subject01" in m["model"] and "skipped" not in m), None)
    if g is not None:
        for key, lim in (
            ("sparse_1_thread", bma.TARGET_ONE_THREAD_US),
            ("sparse_2_threads", bma.TARGET_TWO_THREADS_US),
        ):
            t[f"gait2392 {key} <= {lim} us per pair"] = {
                "us_per_pair": g[key]["us_per_pair"],
                "cpu_us_per_pair": g[key]["cpu_us_per_pair"],
                "met_wall": g[key]["us_per_pair"] <= lim,
            }
        r = ma.get("mujoco_over_musdisc", {}).get(f"{g['model']} sparse_1_thread")
        if r:
            t[f"MuJoCo myoLegs / musdisc gait2392 one thread >= {TARGET_MUJOCO_RATIO}"] = {
                **r,
                "met_wall": r["wall"] >= TARGET_MUJOCO_RATIO,
            }
    so = out["static_optimisation_one_frame"].get("musdisc_static_optimization")
    if so:
        t[f"static optimisation <= {TARGET_SO_US} us per frame"] = {
            "us_per_frame": so["us_per_frame"],
            "cpu_us_per_frame": so["cpu_us_per_frame"],
            "met_wall": so["us_per_frame"] <= TARGET_SO_US,
        }
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=31)
    ap.add_argument("--myolegs", help="MyoSuite myo_sim/leg/myolegs.xml (MuJoCo peer)")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    out = {"moment_arms": moment_arms(args), "static_optimisation_one_frame": static_optimisation(args)}
    out["targets"] = targets(out)
    out["machine"] = bma.machine(load_before)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
