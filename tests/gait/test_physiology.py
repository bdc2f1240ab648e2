"""`musdisc gait --physiology on` (static optimisation with muscle physiology, OpenSim's
use_muscle_physiology = true) against OpenSim 4.6 on the same inputs: activations within 0.01 at
every compared frame, hip, knee and ankle contact-force peaks within 1% and at the same frame,
every frame solved (OpenSim's optimiser converged at every frame of these trials: its log has no
"OPTIMIZATION FAILED").

gait2392 subject01 walk (0.5-1.6 s, 6 Hz, the residual actuators; Thelen2003 muscles) and GC5
trial ss1 as shipped (0-1.09 s, 6 Hz, the model's CoordinateActuators; Millard2012 muscles):
committed references (tests/reference gait2392_so_physiology, gc5_ss1_so_physiology: OpenSim's
activations at every 3rd / 5th frame, its JointReaction's contact resultants at every frame). GC5
trial ss3: OpenSim run live (marked opensim; its result cache makes reruns quick)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.errors import OpenSimWarning, UnrepresentedComponentError
from musdisc.io import shared_data_dir
from musdisc.io.motion import read_motion
from oracles import reference
from walking_data import ACT, GRF, IK, MODEL
from walking_data import GAIT2392 as G

GC5 = shared_data_dir() / "gc5"
GC5_MODEL = GC5 / "GC5.osim"
GC5_JOINTS = [
    ("hip_r", "femur_r"),
    ("walker_knee_r", "tibia_r"),
    ("ankle_r", "talus_r"),
    ("hip_l", "femur_l"),
    ("walker_knee_l", "tibia_l"),
    ("ankle_l", "talus_l"),
]


def _need(path):
    if not path.is_file():
        pytest.skip(f"{path} not found (set MUSDISC_SHARED_DATA)")


def _trial(name: str):
    base = GC5 / "trials" / f"PS_ngait_og_{name}"
    return base.with_name(base.name + "_kinematics.mot"), base.with_name(base.name + "_External_Forces.xml")


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    _need(MODEL)
    out = tmp_path_factory.mktemp("physiology") / "walk"
    args = [
        "gait",
        str(MODEL),
        "--ik",
        str(IK),
        "--external-loads",
        str(GRF),
        "--actuators",
        str(ACT),
        "--t0",
        "0.5",
        "--t1",
        "1.6",
        "--lowpass",
        "6",
        "--physiology",
        "on",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    return out


def _gc5_run(out, name: str, window):
    ik, loads = _trial(name)
    args = [
        "gait",
        str(GC5_MODEL),
        "--ik",
        str(ik),
        "--external-loads",
        str(loads),
        "--lowpass",
        "6",
        "--t0",
        str(window[0]),
        "--t1",
        str(window[1]),
        "--physiology",
        "on",
        "--no-progress",
        "--out",
        str(out),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OpenSimWarning)  # the datafile and the patellae: test_gc5's
        assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def ss1(tmp_path_factory):
    _need(GC5_MODEL)
    return _gc5_run(tmp_path_factory.mktemp("physiology") / "ss1", "ss1", (0.0, 1.09))


def _contact(out, joints) -> np.ndarray:
    jr = read_motion(out / "joint_reaction.sto")
    return np.stack(
        [np.linalg.norm([jr.column(f"{j}_on_{b}_in_ground_f{k}") for k in "xyz"], axis=0) for j, b in joints],
        axis=1,
    )


def _compare(out, activations, contact, joints):
    """Activations within 0.01 at the reference's frames; each joint's contact peak within 1% of
    OpenSim's, at the same frame."""
    mine = read_motion(out / "so_activation.sto")
    rows = [int(np.argmin(np.abs(mine.time - t))) for t in activations.times]
    np.testing.assert_allclose(mine.time[rows], activations.times, atol=1e-6)
    assert sorted(mine.columns) == sorted(activations.columns)
    worst = {c: float(np.abs(mine.column(c)[rows] - activations.column(c)).max()) for c in mine.columns}
    assert max(worst.values()) < 0.01, sorted(worst.items(), key=lambda kv: -kv[1])[:5]
    m = _contact(out, joints)
    np.testing.assert_allclose(read_motion(out / "joint_reaction.sto").time, contact.times, atol=1e-6)
    for k, (j, b) in enumerate(joints):
        r = contact.column(f"{j}_on_{b}") if hasattr(contact, "column") else contact.data[:, k]
        assert m[:, k].max() == pytest.approx(r.max(), rel=0.01), j
        assert int(np.argmax(m[:, k])) == int(np.argmax(r)), j


def _reference(name: str):
    e = reference.check(name)
    files = {f: reference.read_table(reference.REFERENCE_DIR / f) for f in e["files"]}
    return files[f"{name}_activation.sto"], files[f"{name}_contact.sto"]


def test_gait2392_equals_opensim(walk):
    activations, contact = _reference("gait2392_so_physiology")
    _compare(
        walk, activations, contact, [("hip_r", "femur_r"), ("knee_r", "tibia_r"), ("ankle_r", "talus_r")]
    )
    s = json.loads((walk / "summary.json").read_text())
    assert s["so_status"] == {"solved": 67}
    assert s["physiology"] == "on" and s["muscle_model"].startswith("92 Thelen2003Muscle")
    # about 3.48 / 4.27 / 5.66 BW (OpenSim 4.6): physiology changes them from the ideal generators'
    assert [round(s["joints"][j]["peak_BW"], 1) for j in ("hip_r", "knee_r", "ankle_r")] == [3.5, 4.3, 5.7]


def test_gait2392_forces_are_activation_times_strength(walk):
    """Each muscle's force is its activation times its strength at the frame, and the strength is
    not the max isometric force (the curves act): gluteus medius 1 is weaker than 819 N somewhere."""
    a, f = read_motion(walk / "so_activation.sto"), read_motion(walk / "so_force.sto")
    strength = f.column("glut_med1_r") / a.column("glut_med1_r")
    assert strength.min() < 0.9 * 819 and np.ptp(strength) > 10


def test_gc5_ss1_equals_opensim(ss1):
    activations, contact = _reference("gc5_ss1_so_physiology")
    _compare(ss1, activations, contact, GC5_JOINTS)
    s = json.loads((ss1 / "summary.json").read_text())
    assert s["so_status"] == {"solved": 131}
    assert s["physiology"] == "on" and s["muscle_model"].startswith("80 Millard2012EquilibriumMuscle")


@pytest.mark.opensim
def test_gc5_ss3_equals_opensim_live(tmp_path):
    pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from oracles import opensim_runs as runs

    _need(GC5_MODEL)
    window = (0.0, 1.07)
    ik, xml = _trial("ss3")
    coords, loads = runs.opensim_trial_inputs(GC5_MODEL, ik, xml, tmp_path / "opensim")
    so = runs.run_static_optimization(
        GC5_MODEL, coords, loads, None, *window, 6.0, p=2.0, use_muscle_physiology=True
    )
    jr = runs.run_joint_reaction(
        GC5_MODEL,
        coords,
        loads,
        so.forces,
        *window,
        [j for j, _ in GC5_JOINTS],
        ["child"],
        ["ground"],
        lowpass=6.0,
    )
    contact = np.stack([runs.reaction_resultant(jr.table, j, b) for j, b in GC5_JOINTS], axis=1)
    out = _gc5_run(tmp_path / "ss3", "ss3", window)
    _compare(
        out,
        so.activations,
        runs.Table(jr.table.times, [f"{j}_on_{b}" for j, b in GC5_JOINTS], contact),
        GC5_JOINTS,
    )
    assert json.loads((out / "summary.json").read_text())["so_status"] == {"solved": 129}


def test_an_unrepresented_muscle_class_is_refused_before_any_work(tmp_path):
    _need(MODEL)
    from musdisc.gait.pipeline import run_gait
    from musdisc.io.osim.reader import read_osim

    model = read_osim(MODEL)
    model["muscles"][3]["class"] = "RigidTendonMuscle"
    with pytest.raises(UnrepresentedComponentError, match=r"RigidTendonMuscle") as e:
        run_gait(MODEL, IK, GRF, actuators_xml=ACT, t0=0.5, t1=0.6, physiology=True, model=model)
    assert repr(model["muscles"][3]["name"]) in str(e.value)
    # physiology off: ideal force generators need no class
    r = run_gait(MODEL, IK, GRF, actuators_xml=ACT, t0=0.5, t1=0.55, physiology=False, model=model)
    assert not r.physiology and r.muscle_model.startswith("ideal force generators")


def _bad_model(tmp_path, source, old: str, new: str, closing: tuple[str, str] | None = None):
    text = source.read_text(encoding="utf-8")
    assert old in text
    i = text.index(old)
    text = text[:i] + new + text[i + len(old) :]
    if closing:  # the element's own closing tag, the first after it
        j = text.index(closing[0], i)
        text = text[:j] + closing[1] + text[j + len(closing[0]) :]
    path = tmp_path / "model.osim"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("case", ["class", "curve"])
def test_cli_refuses_bad_physiology_input_with_exit_2_naming_the_muscle(case, tmp_path, capsys):
    """--physiology on: a muscle class musdisc does not represent, or a curve property OpenSim does
    not know (a typo), is exit 2 with one line naming the model, the muscle and the fix, before any
    work: the previous results stay as they were."""
    if case == "class":
        _need(MODEL)
        model = _bad_model(
            tmp_path,
            MODEL,
            '<Thelen2003Muscle name="glut_med1_r">',
            '<RigidTendonMuscle name="glut_med1_r">',
            ("</Thelen2003Muscle>", "</RigidTendonMuscle>"),
        )
        expect = ["model.osim", "'glut_med1_r' (RigidTendonMuscle)", "--physiology off"]
    else:
        source = G / "gait2392_millard2012muscle.osim"
        _need(source)
        model = _bad_model(
            tmp_path, source, "<minimum_value>0</minimum_value>", "<minimum_valu>0</minimum_valu>"
        )
        expect = [
            "model.osim",
            "muscle 'glut_med1_r'",
            "<ActiveForceLengthCurve> has <minimum_valu>",
            "did you mean <minimum_value>",
        ]
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("previous")
    argv = [
        "gait",
        str(model),
        "--ik",
        str(IK),
        "--external-loads",
        str(GRF),
        "--actuators",
        str(ACT),
        "--t0",
        "0.5",
        "--t1",
        "0.6",
        "--physiology",
        "on",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and all(e in err for e in expect), err
    assert [p.name for p in out.iterdir()] == ["summary.json"] and (
        out / "summary.json"
    ).read_text() == "previous"


def test_summary_gives_the_gait_cycles_per_side(tmp_path):
    """summary.json's "cycles": per side the heel strikes and toe-offs of the whole record
    (musdisc.gait.cycles on the trial's ExternalLoads) and the full cycles within the analysed
    window; a side whose foot carries no force says so (GC5's right foot: its forces act on ground)."""
    _need(MODEL)
    from musdisc.gait.cycles import find_gait_cycles, foot_events
    from musdisc.gait.pipeline import run_gait, write_gait
    from musdisc.io.loads import read_external_loads
    from musdisc.io.osim.reader import read_osim

    model = read_osim(MODEL)
    loads = read_external_loads(GRF, model)
    r = run_gait(MODEL, IK, GRF, actuators_xml=ACT, t0=0.5, t1=1.95, lowpass=6.0, model=model)
    s = write_gait(r, tmp_path / "o", model)
    for side in ("L", "R"):
        ev = foot_events(loads, side)
        assert s["cycles"][side]["heel_strikes_s"] == list(ev.heel_strikes)
        assert s["cycles"][side]["toe_offs_s"] == list(ev.toe_offs)
        want = find_gait_cycles(loads, side, t0=float(r.times[0]), t1=float(r.times[-1]))
        assert [(c["t_start_s"], c["t_end_s"], c["toe_off_s"]) for c in s["cycles"][side]["cycles"]] == [
            (c.t_start, c.t_end, c.toe_off) for c in want
        ]
    right = s["cycles"]["R"]["cycles"]
    assert len(right) == 1 and right[0]["t_start_s"] < right[0]["toe_off_s"] < right[0]["t_end_s"]
    assert 0.5 < right[0]["stance_fraction"] < 0.7
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["cycles"] == s["cycles"]
    if GC5_MODEL.is_file():
        ik, xml = _trial("ss1")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OpenSimWarning)
            g = run_gait(GC5_MODEL, ik, xml, t0=0.0, t1=0.3, lowpass=6.0)
        assert (
            g.cycles["L"]["cycles"] == [] and g.cycles["L"]["heel_strikes_s"] == []
        )  # in contact at the start
        assert (
            g.cycles["R"]["cycles"] == []
            and "no ExternalForce is applied to a body of side R" in g.cycles["R"]["note"]
        )
