"""Wall time of Chapter 5's Monte Carlo (examples/abductor_weakness.toml: 7 abductor compartments,
gait2392 walk 0.5-1.6 s, 67 frames) for N samples: in this process without Dask, and on the
default local cluster (worker processes, one per core), --repeat times each, interleaved, with the
medians, their ratio (the issue's Dask-overhead target: within 20%) and the target of 60 s; with
--one-worker also a cluster of one worker process (Dask's own cost without parallelism). Per run:
samples/s, per-sample cost, the per-sample time measured inside the workers, where the time goes
(prepare and baseline, waiting for the first worker, the samples, the statistics; CPU seconds of
this process and of its worker processes) and the 1-minute load average before and after; OpenSim
4.6's estimated cost of the same design from its static optimisation and joint reaction timed on
the same trial in this run (N x their time per trial); with --tlem, the per-sample cost of the two
TLEM examples (landmark_uncertainty.toml, discretisation_uncertainty.toml) in process. Prints JSON
(and writes it with --json PATH).

    python benchmarks/bench_montecarlo.py [--samples 1000] [--workers N] [--batch-size 25]
                                          [--repeat 3] [--one-worker] [--no-opensim] [--tlem 40]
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
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the test oracles (OpenSim runs); musdisc is the installed package

from musdisc.io import shared_data_dir  # noqa: E402
from musdisc.studies import montecarlo as mc  # noqa: E402


def _one(cfg: mc.MonteCarloConfig, out: Path, workers: int) -> dict:
    load = os.getloadavg()[0]
    t, t0 = time.perf_counter(), os.times()
    s = mc.run_montecarlo(cfg, out, workers=workers, progress=False)
    wall = time.perf_counter() - t
    t1 = os.times()
    r = mc.read_results(out)
    e = s["execution"]
    return {
        "mode": e["mode"],
        "wall_s": round(wall, 3),
        "samples_per_s": round(cfg.samples / wall, 2),
        "wall_per_sample_ms": round(1e3 * wall / cfg.samples, 3),
        # where the wall time goes: prepare (model, trials) and the baseline sample before the
        # batches; waiting for the first worker (a local cluster's start not hidden by prepare);
        # the batches; the statistics, the files and the cluster's close after them
        "breakdown_s": {
            "prepare_and_baseline": round(e["prepare_s"], 3),
            "waiting_for_first_worker": round(e["connect_s"], 3),
            "batches": round(e["samples_run_s"] - e["connect_s"], 3),
            "statistics_files_cluster_close": round(wall - e["prepare_s"] - e["samples_run_s"], 3),
        },
        # CPU seconds: this process (driver, scheduler, nannies; in process: the samples too) and
        # its worker processes (ended, so counted as children); with other jobs on the cores the
        # wall time follows the CPU time our processes need, not their parallelism
        "cpu_s": {
            "this_process": round((t1.user - t0.user) + (t1.system - t0.system), 2),
            "worker_processes": round((t1.children_user - t0.children_user)
                                      + (t1.children_system - t0.children_system), 2),
        },
        "in_worker_per_sample_ms": {
            "mean": round(1e3 * float(np.mean(r["seconds"])), 3),
            "median": round(1e3 * float(np.median(r["seconds"])), 3),
            "p95": round(1e3 * float(np.percentile(r["seconds"], 95)), 3),
        },
        "load_average_1min": [round(load, 2), round(os.getloadavg()[0], 2)],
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


def _median(runs: list[dict], *keys: str) -> float:
    def get(r: dict) -> float:
        v: Any = r
        for k in keys:
            v = v[k]
        return float(v)

    return round(float(np.median([get(r) for r in runs])), 3)


def _summary(runs: list[dict]) -> dict:
    """Medians over the repeats, and every run."""
    return {
        "mode": runs[0]["mode"],
        "wall_s_median": _median(runs, "wall_s"),
        "wall_s": [r["wall_s"] for r in runs],
        "samples_per_s_median": _median(runs, "samples_per_s"),
        "wall_per_sample_ms_median": _median(runs, "wall_per_sample_ms"),
        "breakdown_s_median": {k: _median(runs, "breakdown_s", k) for k in runs[0]["breakdown_s"]},
        "cpu_s_median": {k: _median(runs, "cpu_s", k) for k in runs[0]["cpu_s"]},
        "in_worker_per_sample_ms_median": _median(runs, "in_worker_per_sample_ms", "mean"),
        "runs": runs,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=None, help="local cluster's workers (default: as musdisc)")
    ap.add_argument("--batch-size", type=int, default=25)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each mode, interleaved (medians)")
    ap.add_argument("--one-worker", action="store_true", help="also a local cluster of one worker")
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
    modes = {"in_process": 0, "local_cluster": a.workers}
    if a.one_worker:
        modes["local_cluster_1_worker"] = 1
    runs: dict[str, list[dict]] = {m: [] for m in modes}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.repeat):
            for m, w in modes.items():
                runs[m].append(_one(cfg, Path(tmp) / f"{m}-{k}", workers=w))
    load_after = os.getloadavg()
    curves = [r.pop("curves") for rs in runs.values() for r in rs]
    same = all(bool(np.array_equal(curves[0], c, equal_nan=True)) for c in curves[1:])
    res: dict[str, Any] = {
        "benchmark": "montecarlo abductor weakness (gait2392, 67 frames, 7 inputs)",
        "samples": a.samples,
        "batch_size": a.batch_size,
        "repeat": a.repeat,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            # the 1-minute load average before and after all runs (and per run in "runs"): other
            # processes' share of the cores, which both modes' wall time depends on
            "load_average_1min": [round(load_before[0], 2), round(load_after[0], 2)],
        },
        "prepare_once_s": round(prepare_s, 3),
        **{m: _summary(rs) for m, rs in runs.items()},
        "identical_results": same,
        "targets": {"local_cluster_wall_s": 60.0, "dask_vs_in_process_max_pct": 20.0},
    }
    serial, dask = res["in_process"], res["local_cluster"]
    # the Dask-overhead comparison: the local cluster (as musdisc starts it by default)
    # against this process, medians, and run by run (a repeat's two runs are minutes apart at most,
    # so they share the load better than the medians do)
    pairs = zip(runs["in_process"], runs["local_cluster"], strict=True)
    paired = [d["wall_s"] / s_["wall_s"] for s_, d in pairs]
    res["local_cluster_over_in_process"] = {
        "wall_ratio_of_medians": round(dask["wall_s_median"] / serial["wall_s_median"], 3),
        "wall_pct_of_medians": round(100 * (dask["wall_s_median"] / serial["wall_s_median"] - 1), 1),
        "wall_ratio_per_repeat": [round(v, 3) for v in paired],
        "cpu_ratio_of_medians": round(
            sum(dask["cpu_s_median"].values()) / sum(serial["cpu_s_median"].values()), 3
        ),
    }
    if a.one_worker:
        one = res["local_cluster_1_worker"]
        res["local_cluster_1_worker_over_in_process_pct"] = round(
            100 * (one["wall_s_median"] / serial["wall_s_median"] - 1), 1
        )
    res["meets_targets"] = {
        "local_cluster_wall_s": dask["wall_s_median"] <= 60.0,
        "dask_vs_in_process": abs(dask["wall_s_median"] - serial["wall_s_median"])
        < 0.2 * serial["wall_s_median"],
    }
    if not a.no_opensim:
        os_ = _opensim(cfg)
        res["opensim"] = os_
        if os_ is not None:
            res["opensim_over_musdisc_per_sample"] = round(
                os_["estimated_s_per_sample"] / (dask["wall_per_sample_ms_median"] / 1e3), 0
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
