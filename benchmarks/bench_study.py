"""Wall time of a Chapter 4 study and its parts: loading and checking the study file, the
discretisation (fits, convergence over the walking poses), writing the level models and the gait
runs of every level on every trial; and the Mod5 static optimisation per frame on the first
trial, next to OpenSim 4.6's on the same exported Mod5 model and inputs (the peer's figure from
the same run). Prints JSON.

    python benchmarks/bench_study.py [--no-opensim] [--study examples/gc5_walking.toml]

With ``body_match`` (examples/tlem2_walking.toml) the Mod5 static optimisation is timed on the
matched trial; OpenSim cannot run that case as it stands (the TLEM leg has no ground reactions of
its own: the moments come scaled from the volunteer), so no OpenSim figure is given for it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles; musdisc is the installed package

from musdisc.studies.chapter4 import load_study, run_study  # noqa: E402


def _mod5_gait(cfg, res, mod5: Path, opensim: bool, tmp: Path) -> dict:
    from musdisc.gait.pipeline import run_gait

    a = cfg.analyses[0]
    t = time.perf_counter()
    r = run_gait(
        mod5, a.ik, a.external_loads, actuators_xml=res["actuators"], t0=a.t0, t1=a.t1, lowpass=cfg.lowpass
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
    from oracles.opensim_runs import opensim_trial_inputs, run_static_optimization

    # the coordinates in radians and the ExternalLoads datafile resolved, as musdisc reads them
    ik, grf = opensim_trial_inputs(mod5, a.ik, a.external_loads, tmp / "opensim_inputs")
    so = run_static_optimization(
        mod5, ik, grf, res["actuators"], a.t0, a.t1, cfg.lowpass, cache=False, refresh=True
    )
    out["opensim_mod5_static_optimization_ms_per_frame"] = 1e3 * so.seconds / n
    out["ratio"] = (
        out["opensim_mod5_static_optimization_ms_per_frame"] / out["mod5_static_optimization_ms_per_frame"]
    )
    return out


def _mod5_matched(cfg, mod5: Path) -> dict:
    from musdisc.gait.body_match import match_gait, run_matched
    from musdisc.multibody.kinematics import KinematicModel

    a = cfg.analyses[0]
    km = KinematicModel.from_osim(mod5)
    match = match_gait(cfg.model, a.ik, a.external_loads, km, t0=a.t0, t1=a.t1, lowpass=cfg.lowpass)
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
    ap.add_argument("--study", default=str(ROOT / "examples" / "gc5_walking.toml"))
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # the shipped GC5 files' one-line warnings, printed by the CLI
    t = time.perf_counter()
    cfg = load_study(args.study)
    load_s = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        res = run_study(cfg, Path(tmp) / "study")
        total = time.perf_counter() - t
        parts = res.get("timing_s", {})
        out = {
            "study": cfg.name,
            "trials": [a.label for a in cfg.analyses],
            "frames_per_trial": [len(tr["percent"]) for tr in res["trials"]],
            "load_and_check_s": load_s,
            "wall_s": total,
            "parts_s": parts,
            "gait_runs": len(res["levels"]) * len(cfg.analyses),
            "gait_run_mean_s": sum(v for k, v in parts.items() if k.startswith("gait_"))
            / (len(res["levels"]) * len(cfg.analyses)),
            "levels": [{"level": r["level"], "total_lines": r["total_lines"]} for r in res["levels"]],
        }
        mod5 = Path(tmp) / "study" / "Mod5.osim"
        out.update(
            _mod5_matched(cfg, mod5)
            if cfg.body_match
            else _mod5_gait(cfg, res, mod5, not args.no_opensim, Path(tmp))
        )
    out["threads"] = os.cpu_count()
    out["load_average"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
