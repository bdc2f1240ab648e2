"""Compares the results of two runs of scripts/run-examples, number by number.

    python scripts/compare_outputs.py OLD NEW [--rtol 1e-9] [--atol 1e-12]

Every JSON, CSV and STO file present in OLD must be in NEW with the same structure and the same
numbers (within rtol/atol); strings must be equal except in keys that depend on the run itself
(time stamps, timing, versions, paths of the output folders). Exits 1 and lists the differences
otherwise. Figures and HTML are not compared (their content is checked by the tests).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

#: keys whose values depend on the run (clock, machine, output location), not on the method
VOLATILE = {"created", "timing_s", "per_frame_ms", "musdisc_version", "timing", "wall_s", "source",
            "actuators", "model_files", "models", "kinematic_model"}


def _num(s: str) -> float | None:
    try:
        return float(s)
    except ValueError:
        return None


def _close(a: float, b: float, rtol: float, atol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    return math.isclose(a, b, rel_tol=rtol, abs_tol=atol)


def compare(a, b, where: str, rtol: float, atol: float, out: list[str], old_root: str, new_root: str) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in VOLATILE:
                continue
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'new' if k in b else 'old'}")
                continue
            compare(a[k], b[k], f"{where}.{k}", rtol, atol, out, old_root, new_root)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} -> {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            compare(x, y, f"{where}[{i}]", rtol, atol, out, old_root, new_root)
    elif isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        if a != b:
            out.append(f"{where}: {a!r} -> {b!r}")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if not _close(float(a), float(b), rtol, atol):
            out.append(f"{where}: {a!r} -> {b!r}")
    elif isinstance(a, str) and isinstance(b, str):
        x, y = _num(a), _num(b)
        if x is not None and y is not None:
            if not _close(x, y, rtol, atol):
                out.append(f"{where}: {a} -> {b}")
        elif a.replace(old_root, "<OUT>") != b.replace(new_root, "<OUT>"):
            out.append(f"{where}: {a[:80]!r} -> {b[:80]!r}")
    elif a != b:
        out.append(f"{where}: {a!r} -> {b!r}")


def _table(path: Path) -> list[list[str]]:
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".sto":  # skip the header down to endheader
        text = text.split("endheader", 1)[1]
        return [line.split("\t") for line in text.strip().splitlines()]
    return [row for row in csv.reader(text.splitlines())]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path)
    p.add_argument("new", type=Path)
    p.add_argument("--rtol", type=float, default=1e-9)
    p.add_argument("--atol", type=float, default=1e-12)
    a = p.parse_args(argv)
    diffs: list[str] = []
    files = sorted(f for f in a.old.rglob("*") if f.suffix in (".json", ".csv", ".sto"))
    for f in files:
        rel = f.relative_to(a.old)
        g = a.new / rel
        if not g.is_file():
            diffs.append(f"{rel}: missing in {a.new}")
            continue
        if f.suffix == ".json":
            x, y = json.loads(f.read_text()), json.loads(g.read_text())
        else:
            x, y = _table(f), _table(g)
        compare(x, y, str(rel), a.rtol, a.atol, diffs, str(a.old), str(a.new))
    for d in diffs[:200]:
        print(d)
    print(f"{len(files)} files compared, {len(diffs)} differences")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
