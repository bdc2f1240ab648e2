"""Static optimisation gives the same numbers, bit for bit, on any number of threads: frames are
warm-started within chunks of a fixed length (rust gait::SO_CHUNK_FRAMES), not of a length derived
from the thread count (a warm start moves an iterate, so chunking by threads made the results of a
run depend on the machine, and a Monte Carlo study on a mixed cluster depend on its workers)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from walking_data import ACT, GRF, IK, MODEL

_SCRIPT = """
import sys, numpy as np
from musdisc.gait.pipeline import run_gait
r = run_gait(sys.argv[1], sys.argv[2], sys.argv[3], actuators_xml=sys.argv[5], t0=0.5, t1=1.6, lowpass=6.0)
np.savez(sys.argv[4], controls=r.controls, reactions=r.reactions, status=np.array([str(s) for s in r.status]))
"""


def _run(out, threads: int) -> dict:
    """run_gait in a fresh process with ``threads`` threads in the core; its arrays, full precision."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    # with the residual actuators every frame is solved and warm-starts the next one of its chunk
    args = [sys.executable, "-c", _SCRIPT, str(MODEL), str(IK), str(GRF), str(out), str(ACT)]
    r = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def test_static_optimization_is_the_same_on_one_and_three_threads(tmp_path):
    if not MODEL.is_file():
        pytest.skip(f"{MODEL} not found (set MUSDISC_SHARED_DATA)")
    one = _run(tmp_path / "one.npz", 1)
    three = _run(tmp_path / "three.npz", 3)
    for k in one:
        assert np.array_equal(one[k], three[k]), k
