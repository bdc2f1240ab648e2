"""The command line end to end: help, the demo, the LHDL study, and bad input (exit status 2,
a message that says what and where, and no partial output)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "python"), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "musdisc", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=600,
    )


def test_help_teaches():
    r = run_cli("--help")
    assert r.returncode == 0
    for word in (
        "demo",
        "fit",
        "lines",
        "effect",
        "convergence",
        "report",
        "examples:",
        "MUSDISC_SHARED_DATA",
    ):
        assert word in r.stdout
    r = run_cli("convergence", "--help")
    assert "--densities" in r.stdout and "lines per mm" in r.stdout


def test_demo_writes_the_report(tmp_path):
    out = tmp_path / "demo"
    r = run_cli("demo", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "convergence.json").read_text())
    assert res["dataset"]["synthetic"] is True
    assert {m["name"] for m in res["muscles"]} == {
        "segment_to_point",
        "disc_to_point",
        "twisted_segments",
        "rectangle_to_arc",
    }
    html = (out / "report.html").read_text()
    assert "SYNTHETIC" in html.upper()
    for m in res["muscles"]:
        assert m["name"] in html


def test_fit_lines_effect_commands(tmp_path):
    manifest = ROOT / "data" / "synthetic" / "synthetic.toml"
    r = run_cli("fit", str(manifest), "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert {(x["muscle"], x["side"], x["shape"]) for x in rows} >= {
        ("disc_to_point", "origin", "plane"),
        ("twisted_segments", "insertion", "line1"),
    }
    out = tmp_path / "lines.csv"
    r = run_cli("lines", str(manifest), "--muscle", "disc_to_point", "-n", "7", "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (14, 5)
    np.testing.assert_allclose(data[data[:, 1] == 1, 2:], np.tile([0, 0, 0.1], (7, 1)), atol=1e-12)
    r = run_cli(
        "effect", str(manifest), "--muscle", "disc_to_point", "-n", "7", "--scheme", "strips", "--json"
    )
    assert r.returncode == 0, r.stderr
    y = json.loads(r.stdout)[0]
    assert y["n"] == 8 and y["requested_n"] == 7  # strips on a plane take an even n
    assert np.linalg.norm(y["force_N"]) < 300.0


def bad_manifest(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(textwrap.dedent(body))
    return p


GOOD_HEAD = """
[dataset]
name = "bad"
units = "mm"
"""


def muscle_block(name: str, origin: str, shape: str = "") -> str:
    return f"""
[[muscles]]
name = "{name}"
pcsa_cm2 = 5
  [[muscles.origin]]
  body = "a"
  points = {origin}
  {shape}
  [[muscles.insertion]]
  body = "b"
  points = [[0, 0, 150]]
"""


@pytest.mark.parametrize(
    "manifest, expect",
    [
        (None, "does not exist"),
        ("[dataset\nname=1", "bad.toml"),
        (
            GOOD_HEAD + muscle_block("m1", "[[0, 0, 0], [10, 0, 0], [20, 0, 0]]", 'shape = "plane"'),
            "collinear",
        ),
        (GOOD_HEAD + muscle_block("m1", "[[0, 0, 0]]", 'shape = "line1"'), "at least 2"),
        (
            GOOD_HEAD + muscle_block("m1", "[[0, 0, 0], [10, 0, 0], [10, 0, 0]]", 'shape = "line1"'),
            "duplicates",
        ),
        (GOOD_HEAD.replace('"mm"', '"m"') + muscle_block("m1", "[[0, 0, 0], [10, 5, 0], [20, 0, 3]]"), "mm"),
        (GOOD_HEAD + muscle_block("m1", "[[0, 0, 0], [10, 5, 0], [nan, 0, 3]]"), "m1"),
    ],
)
def test_bad_input_exits_2_with_a_message_and_no_output(tmp_path, manifest, expect):
    path = tmp_path / "missing.toml" if manifest is None else bad_manifest(tmp_path, manifest)
    out = tmp_path / "out"
    r = run_cli("convergence", str(path), "--out", str(out), "--no-progress")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert expect in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_a_failing_second_muscle_leaves_nothing_behind(tmp_path):
    good = muscle_block("good", "[[0, 0, 0], [10, 0, 0], [20, 0.5, 0], [30, 0, 0]]", 'shape = "line1"')
    bad = muscle_block("broken", "[[0, 0, 0], [10, 0, 0], [20, 0, 0]]", 'shape = "plane"')
    path = bad_manifest(tmp_path, GOOD_HEAD + good + bad)
    out = tmp_path / "out"
    assert main(["convergence", str(path), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists() or not any(out.iterdir())


def test_unknown_muscle_lists_the_known_ones(capsys):
    manifest = ROOT / "data" / "synthetic" / "synthetic.toml"
    assert main(["effect", str(manifest), "--muscle", "gluteus", "-n", "3"]) == 2
    err = capsys.readouterr().err
    assert "gluteus" in err and "disc_to_point" in err


def test_lhdl_convergence_and_report(tmp_path, lhdl_manifest):
    """The chapter's straight lines on LHDL (its default is routed around bone; the routed run:
    tests/multibody/test_routed_effect.py) and their report."""
    out = tmp_path / "lhdl"
    r = run_cli("convergence", str(lhdl_manifest), "--routing", "straight", "--out", str(out),
                "--no-progress")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "convergence.json").read_text())
    names = [m["name"] for m in res["muscles"]]
    assert names == ["gluteus_maximus", "gluteus_medius", "iliacus", "psoas_major"]
    assert "Rizzoli" in res["dataset"]["licence"]
    for m in res["muscles"]:
        for key in ("name", "origin_shapes", "insertion_shapes", "min_lines", "longest_mm", "poses"):
            assert key in m
        assert set(m["origin_shapes"] + m["insertion_shapes"]) <= {
            "point",
            "line1",
            "line2",
            "line3",
            "plane",
        }
        p = m["poses"][0]
        assert p["pose"] == "reference"
        for key in (
            "n_large",
            "density_converged",
            "n_converged",
            "e_a_moment_Nm",
            "e_r_moment_pct",
            "e_r_force_pct",
            "large",
            "reduced",
        ):
            assert key in p
        for key in ("force_N", "moment_origin_Nm", "moment_insertion_Nm"):
            assert len(p["large"][key]) == 3 and len(p["reduced"][key]) == 3
        # the large representation is about 1 line/mm of the longest dimension
        assert abs(p["n_large"] - m["longest_mm"]) <= 2
        assert m["min_lines"] >= m["rank"] >= 1
        # the chapter's finding: the force error of the reduced representation is below 1%
        assert p["e_r_force_pct"] < 1.0, (m["name"], p["e_r_force_pct"])
    by = {m["name"]: m["poses"][0] for m in res["muscles"]}
    # single plane origins: the reduced representation misses the moment (the chapter's point)
    assert by["gluteus_medius"]["e_r_moment_pct"] > 1.0 and by["iliacus"]["e_r_moment_pct"] > 1.0
    # psoas: four point-like slips of equal weight through one via point; one line per slip is
    # exact, so the reduced (4 lines) and large representations agree
    assert by["psoas_major"]["n_reduced"] == 4 and by["psoas_major"]["e_r_moment_pct"] < 1e-9
    r = run_cli("report", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    html = (out / "report.html").read_text()
    for n in names:
        assert n in html
    assert (out / "muscles.csv").read_text().count("\n") == 5


def _caught(messages):
    import warnings

    from musdisc.errors import OpenSimWarning, PoseRangeWarning

    kind = {True: OpenSimWarning, False: PoseRangeWarning}
    return [warnings.WarningMessage(m, kind["wrap" in m], "f.py", 1) for m in messages]


def test_warnings_are_one_line_each_and_grouped_by_kind():
    from musdisc.cli import WARNINGS_SHOWN, warning_lines

    wraps = [f"m.osim: wrap object 'w{k}' on body 'b' is not\n represented" for k in range(41)]
    poses = ["walk.mot: 'hip_flexion_r' is outside its range", "walk.mot: 'knee_r' is outside its range"]
    lines = warning_lines("gait", _caught(wraps + poses))
    assert all("\n" not in line and line.startswith("musdisc gait: warning: ") for line in lines)
    assert lines[0] == (
        "musdisc gait: warning: 41 x m.osim: wrap object '...' on body '...' is not represented: "
        "w0, w1, w2, w3, w4, ...; see --verbose"
    )
    assert lines[1:] == [f"musdisc gait: warning: {m}" for m in poses]  # few of a kind: each shown
    verbose = warning_lines("gait", _caught(wraps), verbose=True)
    assert len(verbose) == 41 > WARNINGS_SHOWN


def test_cli_prints_no_python_warning_form(capsys, tmp_path):
    """A warning raised inside a command reaches the terminal as one musdisc line, not as Python's
    `file:line: Category: message` with the source line."""
    import warnings

    from musdisc import cli
    from musdisc.errors import PoseRangeWarning

    def command(args):
        warnings.warn("walk.mot: 'hip' is outside its range", PoseRangeWarning, stacklevel=2)
        return 0

    p = cli.parser()
    args = p.parse_args(["report", str(tmp_path)])
    args.func = command
    p.parse_args = lambda argv=None: args  # type: ignore[method-assign]
    original = cli.parser
    cli.parser = lambda: p
    try:
        assert cli.main([]) == 0
    finally:
        cli.parser = original
    err = capsys.readouterr().err
    assert err == "musdisc report: warning: walk.mot: 'hip' is outside its range\n"


def test_lines_and_effect_say_they_are_straight_on_a_routed_dataset(lhdl_manifest, tmp_path, capsys):
    """musdisc lines and effect work in the dataset's frame (the chapter's straight lines): on a
    dataset routed around bone (LHDL by default) they say so, on the synthetic shapes not."""
    from musdisc.cli import main
    from musdisc.datasets import synthetic_manifest

    out = str(tmp_path / "l.csv")
    assert main(["lines", str(lhdl_manifest), "--muscle", "iliacus", "-n", "4", "--out", out]) == 0
    assert "musdisc lines: the chapter's straight lines" in capsys.readouterr().err
    assert main(["effect", str(lhdl_manifest), "--muscle", "iliacus", "-n", "4"]) == 0
    assert "musdisc effect: the chapter's straight lines" in capsys.readouterr().err
    assert main(["effect", str(synthetic_manifest()), "--muscle", "disc_to_point", "-n", "7"]) == 0
    assert "straight lines" not in capsys.readouterr().err
