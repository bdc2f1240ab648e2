"""Shared fixtures: the project root, the shared data (skipped with a reason when absent)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from musdisc.io import shared_data_dir

ROOT = Path(__file__).resolve().parents[1]
# the test oracles (tests/oracles) and the benchmarks' workloads are imported by name
for _p in (ROOT / "tests", ROOT):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
EXAMPLES = ROOT / "examples"
SYNTHETIC = ROOT / "data" / "synthetic" / "synthetic.toml"


@pytest.fixture(scope="session")
def shared() -> Path:
    d = shared_data_dir()
    if not d.is_dir():
        pytest.skip(f"shared test data not found at {d} (set MUSDISC_SHARED_DATA)")
    return d


@pytest.fixture(scope="session")
def lhdl_manifest(shared) -> Path:
    nms = shared / "lhdl_hip" / "nmsbuilder" / "_LHDL_hip_r_dataset.nms"
    if not nms.is_file():
        pytest.skip(f"LHDL data not found at {nms} (set MUSDISC_SHARED_DATA)")
    return EXAMPLES / "lhdl_hip.toml"
