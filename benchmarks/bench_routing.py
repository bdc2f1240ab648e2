"""Benchmark: the convergence study on the LHDL hip routed around bone against the same study with
the chapter's straight lines (issue 15: routing adds at most 10x to the study's wall time).

Workload: ``musdisc convergence examples/lhdl_hip.toml --routing straight|bone`` over the pose
sets named, each run in a fresh process (so the routed run pays for its imports and fits as a
user's run does), alternating straight and routed; the figures are the medians of the repeats:
wall time and CPU time (user + sys of the child process). One JSON object is printed to stdout;
the straight run is the peer. Needs the shared LHDL data (``MUSDISC_SHARED_DATA``).

    python benchmarks/bench_routing.py              # reference, rom and rom --about joint, 3 repeats
    python benchmarks/bench_routing.py --quick      # reference only, 1 repeat
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_RATIO = 10.0
ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "examples" / "lhdl_hip.toml"
POSES = {
    "reference": ["--poses", "reference"],
    "rom": ["--poses", "rom"],
    "rom-about-joint": ["--poses", "rom", "--about", "joint"],
}


def _run(routing: str, extra: list[str]) -> tuple[float, float]:
    """One convergence run in a fresh process: (wall s, CPU s of the child)."""
    with tempfile.TemporaryDirectory() as out:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        cmd = [
            sys.executable,
            "-m",
            "musdisc",
            "convergence",
            str(MANIFEST),
            "--routing",
            routing,
            "--out",
            str(Path(out) / "c"),
            "--no-progress",
            *extra,
        ]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reference poses only, one repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    shared = Path(os.environ.get("MUSDISC_SHARED_DATA", ROOT.parent / "shared" / "data"))
    if not (shared / "lhdl_hip").is_dir():
        print(json.dumps({"skipped": f"no LHDL data under {shared} (set MUSDISC_SHARED_DATA)"}))
        return 0
    sets = ["reference"] if args.quick else list(POSES)
    repeats = 1 if args.quick else args.repeats
    result: dict = {
        "benchmark": "routing",
        "workload": f"musdisc convergence {MANIFEST.relative_to(ROOT)} --routing straight|bone",
        "target_ratio_max": TARGET_RATIO,
        "repeats": repeats,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]},
        "poses": {},
    }
    for name in sets:
        runs: dict[str, list[tuple[float, float]]] = {"straight": [], "bone": []}
        for _ in range(repeats):
            for routing in ("straight", "bone"):
                runs[routing].append(_run(routing, POSES[name]))
        med = {
            r: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
            for r, v in runs.items()
        }
        ratio = med["bone"][0] / med["straight"][0]
        result["poses"][name] = {
            "musdisc_routed_wall_s": round(med["bone"][0], 2),
            "musdisc_routed_cpu_s": round(med["bone"][1], 2),
            "peer_straight_wall_s": round(med["straight"][0], 2),
            "peer_straight_cpu_s": round(med["straight"][1], 2),
            "ratio_wall": round(ratio, 2),
            "ratio_cpu": round(med["bone"][1] / med["straight"][1], 2),
            "target_met": ratio <= TARGET_RATIO,
        }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
