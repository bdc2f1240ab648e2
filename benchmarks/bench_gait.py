"""Per-frame time of inverse dynamics, static optimisation and joint reaction on the gait2392
walking trial (0.5-1.6 s, 67 frames): musdisc's Rust core next to OpenSim 4.6 timed in the same
run, and static optimisation for the same model with every muscle split into 11 lines
(1,012 lines of action). Prints JSON.

    python benchmarks/bench_gait.py [--no-opensim] [--lines-per-muscle 11]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles; musdisc is the installed package

from musdisc.gait.pipeline import muscle_control_bounds, run_gait  # noqa: E402
from musdisc.io.osim.reader import read_osim  # noqa: E402
from musdisc.multibody.kinematics import KinematicModel  # noqa: E402
from walking_data import ACT, GRF, IK, MODEL, WINDOW  # noqa: E402


def split_muscles(model: dict, k: int) -> dict:
    """Every muscle as k copies of its path with F0 / k (k * 92 lines of action)."""
    m = copy.deepcopy(model)
    out = []
    for mu in model["muscles"]:
        for i in range(k):
            c = copy.deepcopy(mu)
            c["name"] = f"{mu['name']}_{i + 1}"
            c["max_isometric_force"] = mu["max_isometric_force"] / k
            out.append(c)
    m["muscles"] = out
    return m


def best_of(f, n=5):
    best = np.inf
    for _ in range(n):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-opensim", action="store_true")
    ap.add_argument("--lines-per-muscle", type=int, default=11)
    args = ap.parse_args(argv)
    model_path, ik, grf, act = MODEL, IK, GRF, ACT
    model = read_osim(model_path)
    t0, t1 = WINDOW
    kw = dict(actuators_xml=act, t0=t0, t1=t1, lowpass=6.0, model=model)
    r = run_gait(model_path, ik, grf, **kw)
    n = len(r.times)
    # musdisc: best of 5 runs of each analysis on the prepared inputs
    times = {k: [] for k in ("inverse_dynamics_s", "static_optimization_s", "joint_reaction_s")}
    for _ in range(5):
        rr = run_gait(model_path, ik, grf, **kw)
        for k in times:
            times[k].append(rr.timing_s[k])
    musdisc = {k.replace("_s", "_ms_per_frame"): 1e3 * min(v) / n for k, v in times.items()}
    out = {"trial": "gait2392 subject01 walk1, 0.5-1.6 s", "frames": n, "musdisc": musdisc}

    # static optimisation with ~1,000 lines of action
    big = split_muscles(model, args.lines_per_muscle)
    km = KinematicModel(big)
    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.gait.pipeline import actuator_spec
    from musdisc.io.loads import read_actuators, read_external_loads
    from musdisc.io.motion import read_motion

    _, q, qd, qdd = prepare_coordinates(read_motion(ik), big, t0, t1, 6.0, tool="analyze")
    loads = read_external_loads(grf, big)
    lg, lb = loads_in_ground(km, loads, r.times, q)
    acts = json.dumps([actuator_spec(a) for a in read_actuators(act, big)])
    rows = list(range(len(km.coordinate_names)))
    lo, hi = muscle_control_bounds(big)
    res = {}

    def so_big():
        res["so"] = km.core.static_optimization(q, qd, qdd, acts, rows, lg, lb, lo, hi)

    t_big = best_of(so_big, 3)
    out["static_optimization_1000_lines"] = {
        "lines_of_action": len(big["muscles"]),
        "ms_per_frame": 1e3 * t_big / n,
        "target_ms_per_frame": 5.0,
        "meets_target": 1e3 * t_big / n < 5.0,
        "statuses": {s: res["so"]["status"].count(s) for s in set(res["so"]["status"])},
    }
    if not args.no_opensim:
        try:
            import opensim  # noqa: F401
        except ImportError:
            out["opensim"] = None
        else:
            from oracles.opensim_runs import run_inverse_dynamics, run_joint_reaction, run_static_optimization

            idr = run_inverse_dynamics(model_path, ik, grf, t0, t1, 6.0, refresh=True, cache=False)
            so = run_static_optimization(model_path, ik, grf, act, t0, t1, 6.0, refresh=True, cache=False)
            jr = run_joint_reaction(
                model_path,
                ik,
                grf,
                so.forces,
                t0,
                t1,
                ["hip_r", "knee_r", "ankle_r"],
                ["child"] * 3,
                ["ground"] * 3,
                lowpass=6.0,
                actuators_xml=act,
                refresh=True,
                cache=False,
            )
            os_ms = {
                "inverse_dynamics_ms_per_frame": 1e3 * idr.seconds / n,
                "static_optimization_ms_per_frame": 1e3 * so.seconds / n,
                "joint_reaction_ms_per_frame": 1e3 * jr.seconds / n,
            }
            out["opensim"] = os_ms
            out["ratio"] = {k.replace("_ms_per_frame", ""): os_ms[k] / musdisc[k] for k in os_ms}
            out["targets"] = {"static_optimization_ratio": 500}
            out["meets_targets"] = out["ratio"]["static_optimization"] >= 500
            out["note"] = (
                "OpenSim times are whole tool runs divided by the frames (set-up included); "
                "musdisc times are the analyses on prepared inputs"
            )
    out["threads"] = os.cpu_count()
    out["machine"] = platform.machine()
    out["load_average"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
