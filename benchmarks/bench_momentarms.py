"""Moment arms of every (muscle, spanned coordinate, pose) of a model at 1,000 poses: musdisc's
Rust core next to OpenSim's ``Muscle.computeMomentArm``, timed in the same run. Prints JSON.

    python benchmarks/bench_momentarms.py [--poses 1000] [--opensim-poses 5] [--model M.osim]

gait2392 by default (no wrap objects); ``--model .../opensim_models/Rajagopal2016.osim`` times
a model with wrap cylinders (one-sided ones and ranges) and coupled patellae. Poses are uniform
within 5-95% of each coordinate's range, couplers applied.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles; musdisc is the installed package

from musdisc.io import shared_data_dir  # noqa: E402
from musdisc.multibody.kinematics import KinematicModel  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--opensim-poses", type=int, default=5)
    ap.add_argument("--model", default=str(shared_data_dir() / "gait2392" / "subject01_simbody.osim"))
    args = ap.parse_args(argv)
    km = KinematicModel.from_osim(args.model)
    rng = np.random.default_rng(0)
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    q = lo + (hi - lo) * rng.uniform(0.05, 0.95, (args.poses, len(lo)))
    locked = [i for i, c in enumerate(km.model["coordinates"]) if c["locked"]]
    q[:, locked] = km.default_pose[locked]  # OpenSim does not move locked coordinates
    q = km.core.couple(q)
    pairs = sum(len(km.spanned(m)) for m in range(len(km.muscle_names)))
    km.lengths_and_moment_arms(q[:10])  # warm up
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        _, ma = km.lengths_and_moment_arms(q)
        best = min(best, time.perf_counter() - t0)
    evals = pairs * args.poses
    out = {
        "model": Path(args.model).name,
        "wrap_objects": sum(len(m.get("wraps", [])) for m in km.model["muscles"]),
        "couplers": len(km.model.get("couplers", [])),
        "muscles": len(km.muscle_names),
        "muscle_coordinate_pairs": pairs,
        "poses": args.poses,
        "musdisc": {
            "seconds": best,
            "evaluations_per_s": evals / best,
            "us_per_evaluation": 1e6 * best / evals,
        },
    }
    try:
        import opensim as osim
    except ImportError:
        out["opensim"] = None
    else:
        cwd = os.getcwd()
        with tempfile.TemporaryDirectory() as tmp:
            os.chdir(tmp)  # opensim.log
            try:
                model = osim.Model(args.model)
                state = model.initSystem()
                coords = model.getCoordinateSet()
                muscles = model.getMuscles()
                objs = [
                    (muscles.get(k), km.muscle_index(muscles.get(k).getName()))
                    for k in range(muscles.getSize())
                ]
                cobj = [coords.get(n) for n in km.coordinate_names]
                n_os, worst = 0, 0.0
                t0 = time.perf_counter()
                for p in range(args.opensim_poses):
                    for i, c in enumerate(cobj):
                        c.setValue(state, float(q[p, i]), False)
                    model.realizePosition(state)
                    for mu, m in objs:
                        for c in km.spanned(m):
                            r = mu.computeMomentArm(state, cobj[c])
                            worst = max(worst, abs(r - ma[p, m, c]))
                            n_os += 1
                t_os = time.perf_counter() - t0
            finally:
                os.chdir(cwd)
        out["opensim"] = {
            "poses": args.opensim_poses,
            "evaluations": n_os,
            "seconds": t_os,
            "evaluations_per_s": n_os / t_os,
            "us_per_evaluation": 1e6 * t_os / n_os,
            "max_abs_difference_m": worst,
        }
        out["ratio"] = out["musdisc"]["evaluations_per_s"] / out["opensim"]["evaluations_per_s"]
        out["target_ratio"] = 1000
        out["meets_target"] = out["ratio"] >= 1000
    out["threads"] = os.cpu_count()
    out["machine"] = f"{platform.machine()} {platform.processor() or ''}".strip()
    out["load_average"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
