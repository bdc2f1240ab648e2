"""Monte Carlo study files (musdisc.studies.montecarlo): several [[trial]] tables (each trial's
numbers those of a study of that trial alone), the first version's single [trial] table still
read, and the new inputs' bad values refused before any work."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.studies import montecarlo as mc

ROOT = Path(__file__).resolve().parents[2]
ABDUCTORS = ROOT / "examples" / "abductor_weakness.toml"
LANDMARKS = ROOT / "examples" / "landmark_uncertainty.toml"
DISCRETISATION = ROOT / "examples" / "discretisation_uncertainty.toml"


@pytest.fixture(scope="module")
def data(shared) -> Path:
    for rel in ("tlem2/tables_csv", "gait2392/subject01_simbody.osim", "gait2392/subject01_walk1_ik.mot"):
        if not (shared / rel).exists():
            pytest.skip(f"{rel} not in the shared data")
    os.environ.setdefault("MUSDISC_SHARED_DATA", str(shared))
    return shared


def _write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


TRIALS = """
[[trial]]
name = "early"
ik = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_ik.mot"
external_loads = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_grf.xml"
window = [0.5, 1.0]

[[trial]]
name = "late"
ik = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_ik.mot"
external_loads = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_grf.xml"
window = [1.0, 1.6]
"""


def _abductors(trials: str) -> str:
    src = ABDUCTORS.read_text()
    i, j = src.index("[[trial]]"), src.index("[outputs]")
    src = src[:i] + trials.strip() + "\n\n" + src[j:]
    return re.sub(r"muscle_peaks = .*\n", "", src)


def test_several_trials_give_each_trial_its_own_outputs(data, tmp_path):
    """Two windows of the walk as two trials: every output and curve per trial (names prefixed),
    each trial's numbers equal to a study of that trial alone, the samples shared."""
    cfg = mc.load_montecarlo(_write(tmp_path, _abductors(TRIALS)), samples=14, batch_size=7)
    assert [(t.name, t.t0, t.t1) for t in cfg.trials] == [("early", 0.5, 1.0), ("late", 1.0, 1.6)]
    s = mc.run_montecarlo(cfg, tmp_path / "both", workers=0, progress=False)
    names = [o["name"] for o in s["outputs"]]
    assert "early_hip_r_peak1_F_BW" in names and "late_knee_r_peak2_Fx_BW" in names
    assert "late_glut_med1_r_peak1_BW" in names and set(s["curves"]) == {"early", "late"}
    both = mc.read_results(tmp_path / "both")
    late = _abductors(TRIALS[TRIALS.index('[[trial]]\nname = "late"') :])
    alone = mc.run_montecarlo(
        mc.load_montecarlo(_write(tmp_path, late, "late.toml"), samples=14, batch_size=14),
        tmp_path / "late",
        workers=0,
        progress=False,
    )
    one = mc.read_results(tmp_path / "late")
    assert np.array_equal(both["x"], one["x"])
    for key in ("solved", "curves_BW", "muscles_BW"):
        assert np.array_equal(both["trials"]["late"][key], one["trials"]["late"][key], equal_nan=True), key
    ours = {o["name"].removeprefix("late_"): o for o in s["outputs"] if o["trial"] == "late"}
    for o in alone["outputs"]:
        assert ours[o["name"]]["mean_BW"] == o["mean_BW"] and ours[o["name"]]["frame"] == o["frame"]
    assert s["samples"]["infeasible_frames_total"] == int(both["infeasible_frames"].sum())
    assert len(s["trials"][0]["times_s"]) + len(s["trials"][1]["times_s"]) == sum(
        len(v["solved"][0]) for v in both["trials"].values()
    )


def test_the_single_trial_table_of_the_first_version_is_still_read(data, tmp_path):
    src = ABDUCTORS.read_text()
    i, j = src.index("[study]"), src.index("[outputs]")
    legacy = (
        src[:i]
        + (
            '[study]\nname = "legacy"\n\n[trial]\n'
            'model = "${MUSDISC_SHARED_DATA}/gait2392/subject01_simbody.osim"\n'
            'ik = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_ik.mot"\n'
            'external_loads = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_grf.xml"\n'
            'actuators = "${MUSDISC_SHARED_DATA}/gait2392/gait2392_SO_Residual_Actuators.xml"\n'
            "t0 = 0.5\nt1 = 1.6\nlowpass = 6\n\n"
        )
        + src[j:]
    )
    old = mc.load_montecarlo(_write(tmp_path, legacy))
    new = mc.load_montecarlo(ABDUCTORS)
    assert old.trials[0].t0 == 0.5 and old.trials[0].t1 == 1.6 and old.model == new.model
    assert (old.actuators, old.lowpass_Hz, old.inputs) == (new.actuators, new.lowpass_Hz, new.inputs)
    both = legacy.replace('name = "legacy"', 'name = "legacy"\nlowpass = 6')
    assert main(["montecarlo", str(_write(tmp_path, both, "b.toml")), "--out", str(tmp_path / "o")]) == 2


ACTUATORS = "${MUSDISC_SHARED_DATA}/gait2392/gait2392_SO_Residual_Actuators.xml"
LANDMARK_INPUT = (
    '[[inputs]]\nname = "X"\nkind = "landmark"\nlandmark = "lateral_epicondyle"\n'
    'distribution = "normal"\nmean = 0.0\nsd = 1.0\n'
)


@pytest.mark.parametrize(
    ("example", "old", "new", "args", "message"),
    [
        (
            ABDUCTORS,
            "[[inputs]]",
            LANDMARK_INPUT + "\n[[inputs]]",
            [],
            'kind = "landmark" needs [study] case = "tlem2"',
        ),
        (LANDMARKS, 'landmark = "hip_centre"', 'landmark = "hip_center"', [], "did you mean 'hip_centre'?"),
        (
            LANDMARKS,
            'components = ["x"]',
            'components = ["x", "x"]',
            [],
            "must name each of x, y, z at most once",
        ),
        (
            LANDMARKS,
            'landmark = "lateral_epicondyle"\ncomponents = ["y"]',
            'landmark = "lateral_epicondyle"\ncomponents = ["x"]',
            [],
            "lateral_epicondyle x is also moved by 'LE_ap'",
        ),
        (
            LANDMARKS,
            "[outputs]\n",
            '[outputs]\non = "parent"\n',
            [],
            'on = "parent", frame = "child": the body-matched leg',
        ),
        (
            LANDMARKS,
            "tension_N_per_mm2 = 1.0",
            f"tension_N_per_mm2 = 1.0\nactuators = {ACTUATORS!r}",
            [],
            "takes reserves",
        ),
        (LANDMARKS, "[outputs]", "[outputs]\nfoo = 1", [], "unknown key 'foo' in [outputs]"),
        (
            LANDMARKS,
            "samples = 200",
            "samples = 21",
            [],
            "[sampling] samples = 21 is fewer than 2 x 11 inputs",
        ),
        (
            DISCRETISATION,
            'muscles = ["gluteus_medius_anterior"]\narea = "origin"',
            'muscles = ["gluteus_medius_anterio"]\narea = "origin"',
            [],
            "[[inputs]] 0 ('GMedA_origin') muscles: 'gluteus_medius_anterio' matches no muscle",
        ),
        (DISCRETISATION, "lo = 1\nhi = 10", "lo = 0\nhi = 10", [], "lo = 0.0 must be at least 1 line"),
        (DISCRETISATION, "lo = 1\nhi = 10", "lo = 1\nhi = 10.5", [], "hi = 10.5 must be a whole number"),
        (DISCRETISATION, "lo = 1\nhi = 10", "lo = 9\nhi = 2", [], "lo = 9.0 must be below hi = 2.0"),
        (
            DISCRETISATION,
            "gluteus_minimus_mid = 2",
            "gluteus_minimus_middle = 2",
            [],
            "lines.gluteus_minimus_middle",
        ),
        (
            DISCRETISATION,
            'points = "each"',
            'points = "all"',
            [],
            "points must be one of 'each' or 'together', not 'all'",
        ),
        # 23 sampled columns: the 18 of the origin's points count once the data are read
        (
            DISCRETISATION,
            "samples = 200",
            "samples = 200",
            ["--samples", "40"],
            "--samples = 40 is fewer than 2 x 23",
        ),
        (DISCRETISATION, 'cycles = "R"', 'cycles = "S"', [], "cycles must be one of 'L' or 'R', not 'S'"),
        (
            DISCRETISATION,
            "window = [0.5, 2.0]",
            "window = [1.0, 1.5]",
            [],
            "holds no full gait cycle of side R",
        ),
    ],
)
def test_a_bad_study_file_is_refused_before_any_work(
    data, tmp_path, capsys, example, old, new, args, message
):
    text = example.read_text()
    assert old in text
    bad = _write(tmp_path, text.replace(old, new, 1), example.name)
    out = tmp_path / "out"
    assert main(["montecarlo", str(bad), "--out", str(out), "--workers", "0", "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err and not out.exists()
