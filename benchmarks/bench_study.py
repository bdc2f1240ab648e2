"""Wall time of the Chapter 4 study and its parts: the discretisation (fits, convergence over
the walking poses) and the five gait runs; and the Mod5 static optimisation per frame, for
gait2392 next to OpenSim's on the same exported Mod5 model. Prints JSON.

    python benchmarks/bench_study.py [--no-opensim] [--study examples/tlem2_walking.toml]

For the TLEM 2.0 case (body-matched) the Mod5 static optimisation is timed on the matched trial;
OpenSim cannot run that case as it stands (the TLEM leg has no ground reactions of its own: the
moments come scaled from the volunteer), so no OpenSim figure is given for it.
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
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles; musdisc is the installed package

from musdisc.studies.chapter4 import load_study, run_study  # noqa: E402


def _mod5_gait2392(cfg, res, mod5: Path, opensim: bool) -> dict:
    from musdisc.gait.pipeline import run_gait

    t = time.perf_counter()
    r = run_gait(
        mod5,
        cfg.ik,
        cfg.external_loads,
        actuators_xml=res["actuators"],
        t0=cfg.t0,
        t1=cfg.t1,
        lowpass=cfg.lowpass,
    )
    n = len(r.times)
    out = {
        "mod5_gait_run_s": time.perf_counter() - t,
        "mod5_frames": n,
        "mod5_static_optimization_ms_per_frame": 1e3 * r.timing_s["static_optimization_s"] / n,
    }
    if not opensim:
        return out
    try:
        import opensim as _  # noqa: F401
    except ImportError:
        out["opensim"] = None
        return out
    from oracles.opensim_runs import run_static_optimization

    so = run_static_optimization(
        mod5,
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
        out["opensim_mod5_static_optimization_ms_per_frame"] / out["mod5_static_optimization_ms_per_frame"]
    )
    return out


def _mod5_tlem(cfg, mod5: Path) -> dict:
    from musdisc.gait.body_match import match_gait, run_matched
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel.from_osim(mod5)
    match = match_gait(cfg.model, cfg.ik, cfg.external_loads, km, t0=cfg.t0, t1=cfg.t1, lowpass=cfg.lowpass)
    t = time.perf_counter()
    r = run_matched(mod5, match, reserves=cfg.reserves, lower_activation=0.0)
    n = len(r.times)
    return {
        "mod5_gait_run_s": time.perf_counter() - t,
        "mod5_frames": n,
        "mod5_lines": len(r.muscle_names),
        "mod5_static_optimization_ms_per_frame": 1e3 * r.timing_s["static_optimization_s"] / n,
        "opensim": "not applicable (body-matched moments)",
    }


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
            "case": cfg.case,
            "wall_s": total,
            "parts_s": res.get("timing_s", {}),
            "levels": [{"level": r["level"], "total_lines": r["total_lines"]} for r in res["levels"]],
        }
        mod5 = Path(tmp) / "Mod5.osim"
        out.update(
            _mod5_tlem(cfg, mod5)
            if cfg.case == "tlem2"
            else _mod5_gait2392(cfg, res, mod5, not args.no_opensim)
        )
    out["threads"] = os.cpu_count()
    out["load_average"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
