"""Wall time of Chapter 5's Monte Carlo (examples/abductor_weakness.toml: 7 abductor compartments,
gait2392 walk 0.5-1.6 s, 67 frames) for N samples: in this process without Dask, and on an
in-process LocalCluster of worker processes; samples/s, per-sample cost and the per-sample time
measured inside the workers; OpenSim 4.6's estimated cost of the same design from its static
optimisation and joint reaction timed on the same trial in this run (N x their time per trial);
with --tlem, the per-sample cost of the two TLEM examples (landmark_uncertainty.toml,
discretisation_uncertainty.toml) in process. Prints JSON (and writes it with --json PATH).

    python benchmarks/bench_montecarlo.py [--samples 1000] [--workers N] [--batch-size 25]
                                          [--no-opensim] [--tlem 40]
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
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles (OpenSim runs); musdisc is the installed package

from musdisc.io import shared_data_dir  # noqa: E402
from musdisc.studies import montecarlo as mc  # noqa: E402


def _one(cfg: mc.MonteCarloConfig, out: Path, workers: int) -> dict:
    t = time.perf_counter()
    s = mc.run_montecarlo(cfg, out, workers=workers, progress=False)
    wall = time.perf_counter() - t
    r = mc.read_results(out)
    return {
        "mode": s["execution"]["mode"],
        "wall_s": round(wall, 3),
        "samples_run_s": round(s["execution"]["samples_run_s"], 3),
        "samples_per_s": round(cfg.samples / wall, 2),
        "wall_per_sample_ms": round(1e3 * wall / cfg.samples, 3),
        "in_worker_per_sample_ms": {
            "mean": round(1e3 * float(np.mean(r["seconds"])), 3),
            "median": round(1e3 * float(np.median(r["seconds"])), 3),
            "p95": round(1e3 * float(np.percentile(r["seconds"], 95)), 3),
        },
        "samples_with_unsolved_frames": s["samples"]["n_with_infeasible_frames"],
        "failed_samples": s["samples"]["n_failed"],
        "curves": next(iter(r["trials"].values()))["curves_BW"],
    }


def _opensim(cfg: mc.MonteCarloConfig) -> dict | None:
    """OpenSim 4.6's StaticOptimization and JointReaction on the example's trial (fresh runs, no
    cache): seconds per trial and per frame, and the design's estimated cost (N samples)."""
    try:
        import opensim  # noqa: F401
    except ImportError:
        return None
    from oracles.opensim_runs import run_joint_reaction, run_static_optimization

    tr = cfg.trials[0]
    so = run_static_optimization(
        cfg.model,
        tr.ik,
        tr.external_loads,
        cfg.actuators,
        tr.t0,
        tr.t1,
        cfg.lowpass_Hz,
        refresh=True,
        cache=False,
    )
    jr = run_joint_reaction(
        cfg.model,
        tr.ik,
        tr.external_loads,
        so.forces,
        tr.t0,
        tr.t1,
        list(cfg.joints),
        ["child"] * len(cfg.joints),
        ["child"] * len(cfg.joints),
        lowpass=cfg.lowpass_Hz,
        actuators_xml=cfg.actuators,
        refresh=True,
        cache=False,
    )
    frames = len(so.forces.times)
    per_sample = so.seconds + jr.seconds
    return {
        "static_optimization_s_per_trial": round(so.seconds, 3),
        "joint_reaction_s_per_trial": round(jr.seconds, 3),
        "frames": frames,
        "static_optimization_ms_per_frame": round(1e3 * so.seconds / frames, 2),
        "joint_reaction_ms_per_frame": round(1e3 * jr.seconds / frames, 2),
        "estimated_s_per_sample": round(per_sample, 3),
        "estimated_design_s": round(per_sample * cfg.samples, 1),
        "note": "whole tool runs (set-up included) on one core, times N; no parallelism assumed",
    }


def _tlem(n: int) -> dict:
    out = {}
    for name in ("landmark_uncertainty", "discretisation_uncertainty"):
        cfg = mc.load_montecarlo(ROOT / "examples" / f"{name}.toml")
        cfg = mc.load_montecarlo(
            ROOT / "examples" / f"{name}.toml", samples=max(n, 2 * len(mc.prepare(cfg).columns))
        )
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            s = mc.run_montecarlo(cfg, Path(tmp) / name, workers=0, progress=False)
            wall = time.perf_counter() - t
            r = mc.read_results(Path(tmp) / name)
        out[name] = {
            "samples": cfg.samples,
            "columns": len(s["columns"]),
            "frames": len(s["trials"][0]["times_s"]),
            "wall_s": round(wall, 2),
            "in_process_per_sample_ms": round(1e3 * float(np.mean(r["seconds"])), 1),
            "lines_of_action": s["samples"]["lines_of_action"],
            "failed_samples": s["samples"]["n_failed"],
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch-size", type=int, default=25)
    ap.add_argument("--json", type=Path, help="also write the JSON here")
    ap.add_argument("--no-opensim", action="store_true", help="do not time OpenSim")
    ap.add_argument("--tlem", type=int, default=0, help="also time the TLEM examples with this many samples")
    a = ap.parse_args(argv)
    os.environ.setdefault("MUSDISC_SHARED_DATA", str(shared_data_dir()))
    cfg = mc.load_montecarlo(
        ROOT / "examples" / "abductor_weakness.toml", samples=a.samples, batch_size=a.batch_size
    )
    t = time.perf_counter()
    mc.prepare(cfg)
    prepare_s = time.perf_counter() - t
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        serial = _one(cfg, Path(tmp) / "serial", workers=0)
        one = _one(cfg, Path(tmp) / "one", workers=1)
        dask = _one(cfg, Path(tmp) / "dask", workers=a.workers)
    load_after = os.getloadavg()
    curves = [r.pop("curves") for r in (serial, one, dask)]
    same = all(bool(np.array_equal(curves[0], c, equal_nan=True)) for c in curves[1:])
    res = {
        "benchmark": "montecarlo abductor weakness (gait2392, 67 frames, 7 inputs)",
        "samples": a.samples,
        "batch_size": a.batch_size,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            # the 1-minute load average before and after the three runs: other processes' share
            # of the cores, which the cluster's speed-up depends on
            "load_average_1min": [round(load_before[0], 2), round(load_after[0], 2)],
        },
        "prepare_once_s": round(prepare_s, 3),
        "in_process": serial,
        "local_cluster_1_worker": one,
        "local_cluster": dask,
        "speedup_local_cluster": round(serial["wall_s"] / dask["wall_s"], 2),
        "identical_results": same,
        "targets": {"local_cluster_wall_s": 60.0, "dask_vs_in_process_max_pct": 20.0},
    }
    # Dask's own overhead: the same samples through a cluster of one worker process (one sample at
    # a time, as in this process) against this process; the N-worker run adds the parallelism
    res["dask_overhead"] = {
        "wall_pct": round(100 * (one["wall_s"] - serial["wall_s"]) / serial["wall_s"], 1),
        "per_sample_in_worker_pct": round(
            100
            * (one["in_worker_per_sample_ms"]["mean"] - serial["in_worker_per_sample_ms"]["mean"])
            / serial["in_worker_per_sample_ms"]["mean"],
            1,
        ),
    }
    res["meets_targets"] = {
        "local_cluster_wall_s": dask["wall_s"] <= 60.0,
        "dask_vs_in_process": abs(one["wall_s"] - serial["wall_s"]) < 0.2 * serial["wall_s"],
    }
    if not a.no_opensim:
        os_ = _opensim(cfg)
        res["opensim"] = os_
        if os_ is not None:
            res["opensim_over_musdisc_per_sample"] = round(
                os_["estimated_s_per_sample"] / (dask["wall_per_sample_ms"] / 1e3), 0
            )
    if a.tlem:
        res["tlem_examples"] = _tlem(a.tlem)
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
