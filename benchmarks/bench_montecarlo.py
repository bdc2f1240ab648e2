"""Wall time of Chapter 5's Monte Carlo (examples/abductor_weakness.toml: 7 abductor compartments,
gait2392 walk 0.5-1.6 s, 67 frames) for N samples: in this process without Dask, and on an
in-process LocalCluster of worker processes; samples/s, per-sample cost and the per-sample time
measured inside the workers. Prints JSON (and writes it with --json PATH).

    python benchmarks/bench_montecarlo.py [--samples 1000] [--workers N] [--batch-size 25]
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
        "curves": r["curves_BW"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch-size", type=int, default=25)
    ap.add_argument("--json", type=Path, help="also write the JSON here")
    a = ap.parse_args(argv)
    os.environ.setdefault("MUSDISC_SHARED_DATA", str(shared_data_dir()))
    cfg = mc.load_montecarlo(
        ROOT / "examples" / "abductor_weakness.toml", samples=a.samples, batch_size=a.batch_size
    )
    t = time.perf_counter()
    mc.prepare(cfg)
    prepare_s = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        serial = _one(cfg, Path(tmp) / "serial", workers=0)
        dask = _one(cfg, Path(tmp) / "dask", workers=a.workers)
    same = bool(np.array_equal(serial.pop("curves"), dask.pop("curves"), equal_nan=True))
    res = {
        "benchmark": "montecarlo abductor weakness (gait2392, 67 frames, 7 inputs)",
        "samples": a.samples,
        "batch_size": a.batch_size,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "prepare_once_s": round(prepare_s, 3),
        "in_process": serial,
        "local_cluster": dask,
        "speedup_local_cluster": round(serial["wall_s"] / dask["wall_s"], 2),
        "identical_results": same,
    }
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
