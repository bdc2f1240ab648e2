"""Per-frame time of static optimisation WITH muscle physiology (OpenSim's use_muscle_physiology =
true) on the Grand Challenge patient's walking trial ss1 as shipped (GC5.osim, 80 Millard2012
muscles over wrap objects, the model's 19 CoordinateActuators, 0-1.09 s, 131 frames, 6 Hz):
musdisc's Rust core next to OpenSim 4.6 timed in the same run on the same inputs
(oracles.opensim_runs.opensim_trial_inputs: the coordinates in radians, the datafile resolved),
and the same for physiology off. Prints JSON; the target is >= 500x OpenSim per frame.

    python benchmarks/bench_physiology.py [--no-opensim] [--cached-opensim] [--trial ss1]

musdisc: the best of 5 runs of the pipeline's static optimisation (the strengths of every muscle
from its rigid-tendon physiology at every frame, the moment arms, the QP of every frame), on the
prepared inputs. OpenSim: the whole StaticOptimization run divided by the frames (loading the model
and its set-up included, as benchmarks/bench_gait.py); ``--cached-opensim`` reads the time of an
earlier identical run from the result cache instead of running OpenSim again.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles; musdisc is the installed package

from musdisc.errors import OpenSimWarning  # noqa: E402
from musdisc.gait.pipeline import run_gait  # noqa: E402
from musdisc.io import shared_data_dir  # noqa: E402
from musdisc.io.osim.reader import read_osim  # noqa: E402

WINDOWS = {"ss1": (0.0, 1.09), "ss3": (0.0, 1.07)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-opensim", action="store_true")
    ap.add_argument("--cached-opensim", action="store_true", help="OpenSim's time from its result cache")
    ap.add_argument("--trial", choices=sorted(WINDOWS), default="ss1")
    args = ap.parse_args(argv)
    gc5 = shared_data_dir() / "gc5"
    model_path = gc5 / "GC5.osim"
    base = gc5 / "trials" / f"PS_ngait_og_{args.trial}"
    ik, xml = Path(f"{base}_kinematics.mot"), Path(f"{base}_External_Forces.xml")
    window = WINDOWS[args.trial]
    model = read_osim(model_path)
    musdisc = {}
    n = 0
    for physiology in (True, False):
        best = float("inf")
        for _ in range(5):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OpenSimWarning)  # the shipped datafile and patellae
                r = run_gait(
                    model_path,
                    ik,
                    xml,
                    t0=window[0],
                    t1=window[1],
                    lowpass=6.0,
                    model=model,
                    physiology=physiology,
                )
            best = min(best, r.timing_s["static_optimization_s"])
            n = len(r.times)
        key = "physiology_on" if physiology else "physiology_off"
        musdisc[key] = {
            "ms_per_frame": 1e3 * best / n,
            "statuses": {s.value: [x.value for x in r.status].count(s.value) for s in set(r.status)},
        }
    out = {
        "trial": f"GC5 {args.trial} as shipped, {window[0]}-{window[1]} s, 6 Hz, the model's actuators",
        "frames": n,
        "musdisc": musdisc,
    }
    if not args.no_opensim:
        try:
            import opensim  # noqa: F401
        except ImportError:
            out["opensim"] = None
        else:
            from oracles import opensim_runs as runs

            with tempfile.TemporaryDirectory(prefix="musdisc-bench-") as tmp:
                coords, loads = runs.opensim_trial_inputs(model_path, ik, xml, tmp)
                kw = {} if args.cached_opensim else {"refresh": True, "cache": False}
                os_ms = {}
                for physiology in (True, False):
                    so = runs.run_static_optimization(
                        model_path,
                        coords,
                        loads,
                        None,
                        *window,
                        6.0,
                        p=2.0,
                        use_muscle_physiology=physiology,
                        log_level="error",  # OpenSim's missing-mesh warnings would go to stdout
                        **kw,
                    )
                    os_ms["physiology_on" if physiology else "physiology_off"] = 1e3 * so.seconds / n
            out["opensim"] = {k: {"ms_per_frame": v} for k, v in os_ms.items()}
            out["ratio"] = {k: os_ms[k] / musdisc[k]["ms_per_frame"] for k in os_ms}
            out["target_ratio_physiology_on"] = 500
            out["meets_target"] = out["ratio"]["physiology_on"] >= 500
            out["opensim_timing"] = "cached (an earlier identical run)" if args.cached_opensim else "this run"
            out["note"] = (
                "OpenSim times are whole tool runs divided by the frames (set-up included); "
                "musdisc times are the static optimisation on prepared inputs"
            )
    out["threads"] = os.cpu_count()
    out["machine"] = platform.machine()
    out["load_average"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
