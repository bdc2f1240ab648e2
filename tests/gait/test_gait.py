"""`musdisc gait` on the gait2392 walking trial against OpenSim 4.6 run on the same inputs:
inverse dynamics within 1% of each moment's peak at every frame, static-optimisation activations
within 0.01, joint-contact peaks within 1% and at the same frame; outputs, statuses, bad input.
OpenSim's results are the committed references (tests/reference, read by oracles.reference):
these tests need no opensim; tests/reference/test_references_are_opensims.py reruns OpenSim."""

from __future__ import annotations

import json

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.io.motion import read_motion
from oracles import reference
from walking_data import ACT, GRF, IK, MODEL, WINDOW
from walking_data import GAIT2392 as G


def _gait_args(out, t0: float, t1: float, *extra: str) -> list[str]:
    """``musdisc gait`` on the gait2392 trial from t0 to t1 with ``extra`` options."""
    return [
        "gait", str(MODEL), "--ik", str(IK), "--external-loads", str(GRF),
        "--t0", str(t0), "--t1", str(t1), *extra, "--out", str(out),
    ]  # fmt: skip


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    if not MODEL.is_file():
        pytest.skip(f"{MODEL} not found (set MUSDISC_SHARED_DATA)")
    d = tmp_path_factory.mktemp("gait") / "walk"
    args = _gait_args(d, *WINDOW, "--actuators", str(ACT), "--lowpass", "6")
    assert main(args) == 0
    return d


def test_outputs(out):
    s = json.loads((out / "summary.json").read_text())
    assert s["frames"] == 67 and s["so_status"] == {"solved": 67}
    assert s["body_weight_N"] == pytest.approx(72.6 * 9.80665, rel=2e-3)
    for j in ("hip_r", "knee_r", "ankle_r"):
        assert s["joints"][j]["peak_BW"] > 2
    ida = read_motion(out / "inverse_dynamics.sto")
    assert "hip_flexion_r_moment" in ida.columns and "pelvis_tx_force" in ida.columns
    act = read_motion(out / "so_activation.sto")
    assert act.data.shape == (67, 92 + 6) and act.data[:, :92].min() >= 0.01 - 1e-9
    jr = read_motion(out / "joint_reaction.sto")
    assert "hip_r_on_femur_r_in_ground_fx" in jr.columns and "knee_r_on_tibia_r_in_ground_pz" in jr.columns
    assert (out / "figures" / "joint_contact.png").stat().st_size > 5000


def test_inverse_dynamics_equals_opensim(out):
    ref = reference.inverse_dynamics("gait2392_id_0.5-1.6")  # OpenSim's InverseDynamicsTool, WINDOW, 6 Hz
    mine = read_motion(out / "inverse_dynamics.sto")
    # the ID tool evaluates the same frames
    np.testing.assert_allclose(mine.time, ref.times, atol=1e-6)
    for c in ref.columns:
        r = ref.data[:, ref.columns.index(c)]
        m = mine.column(c)
        peak = np.abs(r).max()
        if any(k in c for k in ("hip", "knee", "ankle")):
            assert np.abs(m - r).max() < 0.01 * peak, c
        assert np.abs(m - r).max() < 0.01 * peak + 1e-3, c


def opensim_so():
    """OpenSim's StaticOptimization: MODEL, IK, GRF, ACT, WINDOW, 6 Hz, p = 2, physiology off
    (read in the test, so that a missing or stale reference fails the test)."""
    return reference.static_optimization("gait2392_so")


def test_activations_equal_opensim(out):
    mine = read_motion(out / "so_activation.sto")
    ref = opensim_so().activations
    for c in mine.columns:
        assert np.abs(mine.column(c) - ref.column(c)).max() < 0.01, c


def test_joint_contact_peaks_equal_opensim(out):
    from oracles.opensim_runs import reaction_resultant

    joints = ["hip_r", "knee_r", "ankle_r"]
    bodies = ["femur_r", "tibia_r", "talus_r"]
    # OpenSim's JointReaction from opensim_so()'s forces: joints, on the child, in ground
    ref = reference.joint_reaction("gait2392_jr_child_in_ground")
    mine = read_motion(out / "joint_reaction.sto")
    s = json.loads((out / "summary.json").read_text())
    for j, b in zip(joints, bodies, strict=True):
        r = reaction_resultant(ref.table, j, b)
        m = np.linalg.norm([mine.column(f"{j}_on_{b}_in_ground_f{k}") for k in "xyz"], axis=0)
        assert m.max() == pytest.approx(r.max(), rel=0.01), j
        assert int(np.argmax(m)) == int(np.argmax(r)), j
        assert s["joints"][j]["peak_N"] == pytest.approx(m.max())


def test_without_reserves_frames_are_infeasible_not_errors(tmp_path):
    if not MODEL.is_file():
        pytest.skip(f"{MODEL} not found")
    d = tmp_path / "noreserves"
    args = _gait_args(d, 0.5, 0.7, "--lowpass", "6")
    assert main(args) == 0
    s = json.loads((d / "summary.json").read_text())
    assert s["so_status"].get("infeasible", 0) > 0  # muscles cannot hold the pelvis residuals
    bad = [
        r
        for st, r in zip(s["so_status_per_frame"], s["so_residual_per_frame"], strict=True)
        if st == "infeasible"
    ]
    assert min(bad) > 1.0


@pytest.mark.parametrize(
    "change, message",
    [
        (["--t0", "0.1"], "0.1"),
        (["--ik", "missing.mot"], "missing.mot"),
    ],
)
def test_bad_input(tmp_path, change, message, capsys):
    if not MODEL.is_file():
        pytest.skip(f"{MODEL} not found")
    args = _gait_args(tmp_path / "o", 0.5, 0.6)
    for k in range(0, len(change), 2):
        if change[k] in args:
            args[args.index(change[k]) + 1] = change[k + 1]
        else:
            args += change[k : k + 2]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_unknown_load_body(tmp_path, capsys):
    if not MODEL.is_file():
        pytest.skip(f"{MODEL} not found")
    xml = GRF.read_text().replace("calcn_r", "calcaneus_right")
    bad = tmp_path / "grf.xml"
    bad.write_text(xml.replace("subject01_walk1_grf.mot", str(G / "subject01_walk1_grf.mot")))
    args = ["gait", str(MODEL), "--ik", str(IK), "--external-loads", str(bad), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    assert "calcaneus_right" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_reactions_on_parent_and_in_body_frames_equal_opensim(out, tmp_path):
    """--jr-on parent --jr-in child/parent against OpenSim's JointReaction with the same options."""
    from musdisc.gait.pipeline import run_gait, write_gait
    from musdisc.io.osim.reader import read_osim

    model = read_osim(MODEL)
    res = run_gait(MODEL, IK, GRF, actuators_xml=ACT, t0=WINDOW[0], t1=WINDOW[1], lowpass=6.0, model=model)
    # the reactions from OpenSim's own static-optimisation forces isolate the joint reaction
    import json as _json

    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.gait.pipeline import actuator_spec
    from musdisc.io.loads import read_actuators, read_external_loads
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel(model)
    times, q, qd, qdd = prepare_coordinates(read_motion(IK), model, *WINDOW, 6.0, tool="analyze")
    lg, lb = loads_in_ground(km, read_external_loads(GRF, model), times, q)
    acts = read_actuators(ACT, model)
    so_forces = opensim_so().forces
    f_os = np.stack([so_forces.column(n) for n in res.actuator_names], axis=1)
    nm = res.n_muscles
    res.reactions = km.core.joint_reactions(
        q,
        qd,
        qdd,
        list(range(len(model["joints"]))),
        f_os[:, :nm],
        _json.dumps([actuator_spec(a) for a in acts]),
        f_os[:, nm:],
        lg,
        lb,
    )
    for on, frame in (("parent", "child"), ("child", "parent"), ("parent", "ground")):
        d = tmp_path / f"{on}_{frame}"
        write_gait(res, d, model, on=on, frame=frame)
        mine = read_motion(d / "joint_reaction.sto")
        # OpenSim's JointReaction from opensim_so()'s forces: hip_r and knee_r, on `on`, in `frame`
        ref = reference.joint_reaction(f"gait2392_jr_{on}_in_{frame}").table
        for c in ref.columns:
            if c.startswith(("hip_r", "knee_r")) and c[-2] in "fm":
                r = ref.column(c)
                assert np.abs(mine.column(c) - r).max() < 1e-3 * np.abs(r).max() + 1e-4, c
