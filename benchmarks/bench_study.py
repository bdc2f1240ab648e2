"""Wall time of the Chapter 4 study (examples/gait2392_walking.toml) and its parts: the
discretisation (fits, convergence over the walking poses) and the five gait runs; and the Mod5
static optimisation per frame next to OpenSim's on the same exported Mod5 model. Prints JSON.

    python benchmarks/bench_study.py [--no-opensim]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))

from musdisc.study import load_study, run_study  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-opensim", action="store_true")
    ap.add_argument("--study", default=str(ROOT / "examples" / "gait2392_walking.toml"))
    args = ap.parse_args(argv)
    cfg = load_study(args.study)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        res = run_study(cfg, tmp)
        total = time.perf_counter() - t
        out = {
            "study": cfg.name,
            "wall_s": total,
            "parts_s": res.get("timing_s", {}),
            "levels": [{"level": r["level"], "total_lines": r["total_lines"]} for r in res["levels"]],
        }
        from musdisc.gait import run_gait

        t = time.perf_counter()
        r = run_gait(
            Path(tmp) / "Mod5.osim",
            cfg.ik,
            cfg.external_loads,
            actuators_xml=res["actuators"],
            t0=cfg.t0,
            t1=cfg.t1,
            lowpass=cfg.lowpass,
        )
        out["mod5_gait_run_s"] = time.perf_counter() - t
        n = len(r.times)
        out["mod5_static_optimization_ms_per_frame"] = 1e3 * r.timing_s["static_optimization_s"] / n
        if not args.no_opensim:
            try:
                import opensim  # noqa: F401
            except ImportError:
                out["opensim"] = None
            else:
                from musdisc.opensim_runs import run_static_optimization

                so = run_static_optimization(
                    Path(tmp) / "Mod5.osim",
                    cfg.ik,
                    cfg.external_loads,
                    res["actuators"],
                    cfg.t0,
                    cfg.t1,
                    cfg.lowpass,
                    cache=False,
                    refresh=True,
                )
                out["opensim_mod5_static_optimization_ms_per_frame"] = 1e3 * so.seconds / n
                out["ratio"] = (
                    out["opensim_mod5_static_optimization_ms_per_frame"]
                    / out["mod5_static_optimization_ms_per_frame"]
                )
    out["threads"] = os.cpu_count()
    out["load_average"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
