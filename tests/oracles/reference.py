"""The committed OpenSim 4.6 reference files (tests/reference/) and their checks.

Tests that compare musdisc with OpenSim's numbers for fixed inputs of the shared data read them
here instead of running OpenSim, so they run without ``opensim`` installed:

    ref = reference.inverse_dynamics("gait2392_id_0.5-1.6")     # IDResult, as opensim_runs gives
    so = reference.static_optimization("gait2392_so")           # SOResult
    jr = reference.joint_reaction("gait2392_jr_child_in_ground")   # JRResult
    t = reference.table("gait2392_ik_filtered")                 # Table of a .sto
    v = reference.values("gait2392_model")                      # the dict of a .json

Every read checks ``tests/reference/MANIFEST.json`` (written by ``make_reference.py`` with the
files): the entry and its files must exist and have the recorded sha256, and each input file
(relative to the shared data, ``$MUSDISC_SHARED_DATA``) must have the sha256 OpenSim was run on,
else the test *fails*, asking to regenerate; an input that is absent (no shared data) *skips*
the test with a reason, as the tests that read the shared data themselves do. An entry made from
another entry's files (joint reactions from the static optimisation's forces) records their
sha256 too.

The files: ``.sto`` (an OpenSim storage: a header ending in ``endheader``, tab-separated labels
starting with ``time``, rows of numbers written with ``repr``, so they read back exactly) and
``.json``. :func:`write_table`, :func:`write_values` and :func:`rounded` are the generator's;
:func:`assert_same` compares a live OpenSim run with a committed file (the live cross-checks).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from musdisc.io import shared_data_dir
from oracles.opensim_runs import IDResult, JRResult, SOResult, Table

__all__ = [
    "MANIFEST",
    "REFERENCE_DIR",
    "REGENERATE",
    "assert_same",
    "check",
    "entry",
    "inverse_dynamics",
    "joint_reaction",
    "manifest",
    "read_table",
    "rounded",
    "sha256",
    "static_optimization",
    "table",
    "values",
    "write_table",
    "write_values",
]

REFERENCE_DIR = Path(__file__).resolve().parents[1] / "reference"
MANIFEST = REFERENCE_DIR / "MANIFEST.json"
REGENERATE = "python tests/reference/make_reference.py"


# --------------------------------------------------------------------------- checks


@functools.lru_cache(maxsize=64)
def _sha_cached(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes (cached per path, size and modification time)."""
    st = Path(path).stat()
    return _sha_cached(str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


def manifest() -> dict:
    """MANIFEST.json (the test fails when it is missing or damaged)."""
    try:
        return json.loads(MANIFEST.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        pytest.fail(f"the reference manifest {MANIFEST} cannot be read ({e}); regenerate with {REGENERATE}")


def entry(name: str) -> dict:
    """The manifest's entry ``name``, its files present and unchanged (else the test fails)."""
    entries = manifest().get("entries", {})
    if name not in entries:
        pytest.fail(f"no reference {name!r} in {MANIFEST} (it has {', '.join(sorted(entries))}); "
                    f"regenerate with {REGENERATE}")
    e = entries[name]
    for file, digest in e["files"].items():
        p = REFERENCE_DIR / file
        if not p.is_file():
            pytest.fail(f"reference file {p} is missing; regenerate with {REGENERATE} --only {name}")
        if sha256(p) != digest:
            pytest.fail(f"reference file {p} is not the one {MANIFEST.name} records (edited by hand?); "
                        f"regenerate with {REGENERATE} --only {name}")
    return e


def check(name: str) -> dict:
    """:func:`entry`, and its inputs: skips when an input is absent (no shared data), fails when
    one is not the file the reference was made from, or when a reference it was made from changed."""
    e = entry(name)
    root = shared_data_dir()
    for rel, digest in e["inputs"].items():
        p = root / rel
        if not p.is_file():
            pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA); the OpenSim reference {name!r} needs it")
        if sha256(p) != digest:
            pytest.fail(f"{p} is not the file the OpenSim reference {name!r} was made from (sha256 "
                        f"{sha256(p)[:12]}..., recorded {digest[:12]}...); regenerate with {REGENERATE}")
    for other, files in e.get("made_from", {}).items():
        mine = entry(other)["files"]
        if any(mine.get(f) != digest for f, digest in files.items()):
            pytest.fail(f"reference {name!r} was made from other files of {other!r} than the committed "
                        f"ones; regenerate with {REGENERATE}")
    return e


def _file(e: dict, suffix: str = "") -> Path:
    names = [f for f in e["files"] if f.endswith(suffix)]
    if len(names) != 1:
        raise ValueError(f"reference entry has files {list(e['files'])}; expected one ending {suffix!r}")
    return REFERENCE_DIR / names[0]


# --------------------------------------------------------------------------- reading


def read_table(path: str | Path) -> Table:
    """A .sto written by :func:`write_table` (or any OpenSim storage with tab-separated labels)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader") + 1
    except StopIteration:
        raise ValueError(f"{path}: no endheader line") from None
    labels = lines[start].split("\t")
    if labels[0] != "time":
        raise ValueError(f"{path}: the first label is {labels[0]!r}, not time")
    rows = [[float(v) for v in line.split("\t")] for line in lines[start + 1:] if line.strip()]
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(labels))
    return Table(data[:, 0].copy(), labels[1:], data[:, 1:].copy())


def table(name: str) -> Table:
    """The table of the one-file reference ``name`` (checked)."""
    return read_table(_file(check(name), ".sto"))


def values(name: str):
    """The JSON content of the reference ``name`` (checked)."""
    return json.loads(_file(check(name), ".json").read_text(encoding="utf-8"))


def inverse_dynamics(name: str) -> IDResult:
    """A committed InverseDynamicsTool run (``seconds``: the recorded wall time of the run)."""
    e = check(name)
    t = read_table(_file(e, ".sto"))
    return IDResult(t.times, t.columns, t.data, float(e["seconds"]))


def static_optimization(name: str) -> SOResult:
    """A committed StaticOptimization run: its ``_activation`` and ``_force`` tables."""
    e = check(name)
    return SOResult(read_table(_file(e, "_activation.sto")), read_table(_file(e, "_force.sto")),
                    float(e["seconds"]))


def joint_reaction(name: str) -> JRResult:
    """A committed JointReaction run."""
    e = check(name)
    return JRResult(read_table(_file(e, ".sto")), float(e["seconds"]))


# --------------------------------------------------------------------------- writing


def rounded(x, digits: int | None):
    """``x`` (a number, array, or nested lists / dicts of them) with every float rounded to
    ``digits`` significant digits (None: unchanged); arrays become lists."""
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, Mapping):
        return {k: rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [rounded(v, digits) for v in x]
    if isinstance(x, bool | int | str) or x is None:
        return x
    v = float(x)
    if digits is None or not math.isfinite(v):
        return v
    return float(f"{v:.{digits}g}")


def _num(v: float) -> str:
    v = float(v)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Inf" if v > 0 else "-Inf"
    return repr(v)


def write_table(path: str | Path, t: Table, name: str, digits: int | None = None) -> Path:
    """A .sto (OpenSim storage) of ``t``; numbers rounded to ``digits`` significant digits (None:
    exactly, by ``repr``)."""
    data = np.asarray(t.data, dtype=np.float64)
    lines = [name, "version=1", f"nRows={len(t.times)}", f"nColumns={len(t.columns) + 1}", "inDegrees=no",
             "endheader", "\t".join(["time", *t.columns])]
    for i, time in enumerate(t.times):
        lines.append("\t".join(_num(rounded(v, digits)) for v in (time, *data[i])))
    p = Path(path)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


_FLAT_LIST = re.compile(r"\[\s*([^\[\]{}]*?)\s*\]")


def write_values(path: str | Path, content, digits: int | None = None) -> Path:
    """A .json of ``content`` (dicts indented one space a level, lists of numbers or strings on one line),
    floats rounded to ``digits`` significant digits (None: exactly)."""
    text = json.dumps(rounded(content, digits), indent=1, allow_nan=False)
    text = _FLAT_LIST.sub(lambda m: "[" + re.sub(r"\s*\n\s*", " ", m.group(1)) + "]", text)
    p = Path(path)
    p.write_text(text + "\n", encoding="utf-8")
    return p


# --------------------------------------------------------------------------- live cross-checks


def assert_same(live, committed, rtol: float, atol: float, where: str = "") -> None:
    """``live`` (a fresh OpenSim result: Table, or JSON-able values) equals ``committed``: the same
    labels, keys, strings and integers; floats within ``atol + rtol * |committed|``."""
    if isinstance(committed, Table):
        assert isinstance(live, Table), where
        assert list(live.columns) == list(committed.columns), where
        np.testing.assert_allclose(live.times, committed.times, rtol=rtol, atol=atol, err_msg=where + " time")
        np.testing.assert_allclose(live.data, committed.data, rtol=rtol, atol=atol, err_msg=where)
        return
    live = rounded(live, None)
    if isinstance(committed, dict):
        assert isinstance(live, dict) and list(live) == list(committed), (where, list(live)[:5])
        for k in committed:
            assert_same(live[k], committed[k], rtol, atol, f"{where}/{k}")
    elif isinstance(committed, list):
        assert isinstance(live, list) and len(live) == len(committed), (where, len(live), len(committed))
        for i, (a, b) in enumerate(zip(live, committed, strict=True)):
            assert_same(a, b, rtol, atol, f"{where}[{i}]")
    elif isinstance(committed, float):
        assert isinstance(live, float) and abs(live - committed) <= atol + rtol * abs(committed), (
            where, live, committed)
    else:
        assert live == committed, (where, live, committed)
