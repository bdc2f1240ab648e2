"""Short bounded fuzz runs of every reader (tests/fuzz; long runs: scripts/fuzz).

Each target runs in its own process under atheris for at most FUZZ_RUNS inputs or FUZZ_SECONDS
seconds (MUSDISC_FUZZ_RUNS, MUSDISC_FUZZ_SECONDS; two processes at a time, the module about
half a minute). A crash (an exception outside
musdisc.errors, an abort, an input taking over 10 s) fails the test with the fuzzer's traceback
and the crashing input written to the test's temporary folder.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "tests" / "fuzz" / "run.py"
FUZZ_RUNS = int(os.environ.get("MUSDISC_FUZZ_RUNS", "4000"))
FUZZ_SECONDS = int(os.environ.get("MUSDISC_FUZZ_SECONDS", "3"))


def _runner():
    spec = importlib.util.spec_from_file_location("_fuzz_run", RUN)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


TARGETS = _runner().TARGET_NAMES


@pytest.fixture(scope="module")
def atheris_installed() -> None:
    if importlib.util.find_spec("atheris") is None:
        if os.environ.get("CI"):
            pytest.fail("atheris is not installed (it is in the test extra: pip install -e '.[test]')")
        pytest.skip("atheris is not installed (pip install atheris)")


def test_every_target_is_listed():
    sys.path.insert(0, str(RUN.parent))
    try:
        from targets import TARGETS as DEFINED  # type: ignore[import-not-found]
    finally:
        sys.path.remove(str(RUN.parent))
    assert sorted(DEFINED) == sorted(TARGETS)
    fuzz = (ROOT / "scripts" / "fuzz").read_text(encoding="utf-8")
    assert f"all=({' '.join(TARGETS)})" in fuzz


@pytest.fixture(scope="module")
def short_runs(atheris_installed: None, tmp_path_factory) -> dict:
    """Every target's short run, two at a time (CI has two cores)."""
    base = tmp_path_factory.mktemp("fuzz")

    def run(target: str) -> tuple[subprocess.CompletedProcess, Path]:
        d = base / target
        cmd = [
            sys.executable, str(RUN), target, "--runs", str(FUZZ_RUNS), "--max-time", str(FUZZ_SECONDS),
            "--timeout", "10", "--artifacts", str(d / "crashers"), "--workdir", str(d / "work"),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=ROOT)
        return proc, d / "crashers"

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(TARGETS, pool.map(run, TARGETS), strict=True))


@pytest.mark.parametrize("target", TARGETS)
def test_fuzz_target_short_run(target: str, short_runs):
    proc, crashers_dir = short_runs[target]
    out = proc.stdout + proc.stderr
    crashers = sorted(crashers_dir.glob("*"))
    runs = re.findall(r"stat::number_of_executed_units: *(\d+)", out)
    lines = [line for line in out.splitlines() if not line.startswith("INFO: Instrumenting")]
    assert proc.returncode == 0 and not crashers, (
        f"fuzz target {target} crashed (exit {proc.returncode}); crasher(s): {crashers}\n"
        + "\n".join(lines[-60:])
    )
    assert runs and int(runs[-1]) > 0, "\n".join(lines[-30:])


@pytest.mark.parametrize("kind", ["exception", "abort"])
def test_crash_detection_is_real(kind: str, tmp_path: Path, atheris_installed: None):
    # an exception outside musdisc.errors and an abort (os.abort, as a Rust abort would) both fail
    # the run and leave the input in the crashers' folder
    cmd = [
        sys.executable, str(RUN), "points", "--runs", "200", "--max-time", "20", "--self-test", kind,
        "--artifacts", str(tmp_path / "crashers"), "--workdir", str(tmp_path / "work"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    crashers = list((tmp_path / "crashers").glob("crash-*"))
    assert crashers and crashers[0].read_bytes().startswith(b"CRASH")
