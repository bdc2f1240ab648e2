"""`musdisc gait` on the Grand Challenge patient model GC5 with its trials as shipped (patellae
coupled to the knees by CoordinateCouplerConstraints, the model's own CoordinateActuators,
ExternalLoads naming Windows paths, IK files giving the patellae in degrees) against OpenSim 4.6
on the same trial (the coordinates in radians, the datafile resolved:
oracles.opensim_runs.opensim_trial_inputs), physiology off, 6 Hz, the whole trial (0-1.09 s, about
one stride): inverse dynamics within 1% of each coordinate's peak at every frame, activations
within 0.01, hip, knee and ankle contact-force peaks within 1% at the same frame, right and left.

Trial ss1: the committed references (tests/reference gc5_ss1_*, no opensim needed). Trial ss3:
OpenSim run live through oracles.opensim_runs (marked opensim; its result cache makes reruns quick).
The reserves are the model's own CoordinateActuators (19: pelvis 100, lumbar 10, leg 1-10 N m):
GC5 ships no residual actuator file."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.errors import MissingFileError, OpenSimWarning
from musdisc.io import shared_data_dir
from musdisc.io.motion import read_motion, write_sto
from oracles import reference
from oracles.opensim_runs import reaction_resultant

G = shared_data_dir() / "gc5"
MODEL = G / "GC5.osim"
WINDOW = (0.0, 1.09)
SIDES = {
    "r": [("hip_r", "femur_r"), ("walker_knee_r", "tibia_r"), ("ankle_r", "talus_r")],
    "l": [("hip_l", "femur_l"), ("walker_knee_l", "tibia_l"), ("ankle_l", "talus_l")],
}


def trial(name: str):
    """(IK, ExternalLoads xml) of GC5 trial ``name`` as shipped."""
    base = G / "trials" / f"PS_ngait_og_{name}"
    return base.with_name(base.name + "_kinematics.mot"), base.with_name(base.name + "_External_Forces.xml")


def gait_args(out, ik, loads, t0: float, t1: float, *extra: str) -> list[str]:
    return ["gait", str(MODEL), "--ik", str(ik), "--external-loads", str(loads), "--lowpass", "6",
            "--t0", str(t0), "--t1", str(t1), "--no-progress", *extra, "--out", str(out)]


def need_data():
    if not MODEL.is_file():
        pytest.skip(f"{MODEL} not found (set MUSDISC_SHARED_DATA)")


def run_cli(out, name: str, capsys, *extra: str, window=WINDOW):
    """``musdisc gait`` on GC5 trial ``name`` into ``out``; its (stdout, stderr)."""
    ik, loads = trial(name)
    assert main(gait_args(out, ik, loads, *window, *extra)) == 0
    return capsys.readouterr()


@pytest.fixture(scope="module")
def ss1(tmp_path_factory):
    need_data()
    out = tmp_path_factory.mktemp("gc5") / "ss1"
    ik, loads = trial("ss1")
    # the module-scoped fixture cannot use capsys: the warnings are caught here as the CLI sees them
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from musdisc.gait.pipeline import run_gait, write_gait
        from musdisc.io.osim.reader import read_osim

        model = read_osim(MODEL)
        res = run_gait(MODEL, ik, loads, t0=WINDOW[0], t1=WINDOW[1], lowpass=6.0, model=model)
        write_gait(res, out, model)
    return out, res, [str(w.message) for w in caught if issubclass(w.category, OpenSimWarning)]


def test_runs_as_shipped_with_one_warning_each_for_the_datafile_and_the_patellae(ss1, tmp_path, capsys):
    out, res, messages = ss1
    s = json.loads((out / "summary.json").read_text())
    assert s["frames"] == 131 and s["so_status"] == {"solved": 131}
    assert s["unrepresented"] == [] and res.unrepresented == []
    datafile = [m for m in messages if "data file" in m]
    patellae = [m for m in messages if "knee_angle_r_beta" in m]
    assert len(datafile) == 1 and "using PS_ngait_og_ss1_kinetics.mot" in datafile[0]
    assert len(patellae) == 1 and "knee_angle_l_beta" in patellae[0] and "in degrees" in patellae[0]
    assert len(messages) == 2, messages
    # the model's 19 CoordinateActuators join the 80 muscles
    act = read_motion(out / "so_activation.sto")
    assert act.data.shape == (131, 80 + 19) and "pelvis_ty_coordAct" in act.columns
    # the CLI says the same, once each, and prints the walker knees' peaks too
    cli = run_cli(tmp_path / "cli", "ss1", capsys, window=(0.4, 0.5))
    assert cli.err.count("data file") == 1 and cli.err.count("knee_angle_r_beta") == 1
    assert "walker_knee_l peak" in cli.out and "ankle_r" in cli.out


def test_inverse_dynamics_equals_opensim(ss1):
    out, _, _ = ss1
    ref = reference.inverse_dynamics("gc5_ss1_id")  # OpenSim's InverseDynamicsTool, WINDOW, 6 Hz
    mine = read_motion(out / "inverse_dynamics.sto")
    np.testing.assert_allclose(mine.time, ref.times, atol=1e-6)
    assert sorted(mine.columns) == sorted(ref.columns)  # knee_angle_r_beta_force: a Coupled coordinate
    for c in ref.columns:
        r = ref.data[:, ref.columns.index(c)]
        assert np.abs(mine.column(c) - r).max() < 0.01 * np.abs(r).max(), c


def test_activations_equal_opensim(ss1):
    out, _, _ = ss1
    ref = reference.static_optimization("gc5_ss1_so").activations  # the model's actuators, physiology off
    mine = read_motion(out / "so_activation.sto")
    assert sorted(mine.columns) == sorted(ref.columns)
    for c in mine.columns:
        assert np.abs(mine.column(c) - ref.column(c)).max() < 0.01, c


@pytest.mark.parametrize("side", ["r", "l"])
def test_joint_contact_peaks_equal_opensim(ss1, side):
    out, _, _ = ss1
    ref = reference.joint_reaction("gc5_ss1_jr").table  # from gc5_ss1_so's forces, child, ground
    mine = read_motion(out / "joint_reaction.sto")
    for j, b in SIDES[side]:
        r = reaction_resultant(ref, j, b)
        m = np.linalg.norm([mine.column(f"{j}_on_{b}_in_ground_f{k}") for k in "xyz"], axis=0)
        assert m.max() == pytest.approx(r.max(), rel=0.01), j
        assert int(np.argmax(m)) == int(np.argmax(r)), j


def test_joint_reactions_from_opensims_forces(ss1):
    """The joint reaction alone: musdisc's from OpenSim's static-optimisation forces (the model's
    CoordinateActuators acting inside their joints, the patellae's coupler forces inside the knees)."""
    from musdisc.gait.inputs import loads_in_ground, prepare_coordinates
    from musdisc.gait.pipeline import actuator_spec, model_actuators
    from musdisc.io.loads import read_external_loads
    from musdisc.multibody.dynamics import joint_reactions
    from musdisc.multibody.kinematics import KinematicModel

    _, res, _ = ss1
    ik, xml = trial("ss1")
    km = KinematicModel.from_osim(MODEL)
    model = km.model
    times, q, qd, qdd = prepare_coordinates(read_motion(ik), model, *WINDOW, 6.0, tool="analyze")
    q, qd, qdd = km.couple_states(q, qd, qdd)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OpenSimWarning)
        lg, lb = loads_in_ground(km, read_external_loads(xml, model), times, q)
    acts = model_actuators(model)
    so = reference.static_optimization("gc5_ss1_so").forces
    f = np.stack([so.column(n) for n in res.actuator_names], axis=1)
    names = [j["name"] for j in model["joints"]]
    joints = [j for pair in SIDES.values() for j, _ in pair]
    nm = len(km.muscle_names)
    mine = joint_reactions(km, q, qd, qdd, [names.index(j) for j in joints], f[:, :nm],
                           [actuator_spec(a) for a in acts], f[:, nm:], lg, lb)
    ref = reference.joint_reaction("gc5_ss1_jr").table
    bodies = [b for pair in SIDES.values() for _, b in pair]
    for k, (j, b) in enumerate(zip(joints, bodies, strict=True)):
        r = np.stack([ref.column(f"{j}_on_{b}_in_ground_{c}") for c in ("fx", "fy", "fz", "mx", "my", "mz")],
                     axis=1)
        peak = np.linalg.norm(r[:, :3], axis=1).max()
        assert np.abs(mine[:, k, :3] - r[:, :3]).max() < 1e-3 * peak, j
        assert np.abs(mine[:, k, 3:] - r[:, 3:]).max() < 0.01 * np.abs(r[:, 3:]).max() + 0.1, j


def test_dependent_columns_are_computed_not_read(ss1, tmp_path):
    """Without the patellae's columns, or with them in radians, the results are the same and no
    warning is given about them: musdisc computes dependent coordinates from their couplers."""
    from musdisc.gait.inputs import dependent_columns_note
    from musdisc.gait.pipeline import run_gait
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel

    _, res, _ = ss1
    ik, loads = trial("ss1")
    motion = read_motion(ik)
    model = read_osim(MODEL)
    km = KinematicModel(model)
    assert "degrees" in (dependent_columns_note(motion, model, km) or "")
    keep = [i for i, c in enumerate(motion.columns) if not c.endswith("_beta")]
    without = write_sto(tmp_path / "no_patellae.mot", motion.time, [motion.columns[i] for i in keep],
                        motion.data[:, keep], name="Coordinates", in_degrees=True)
    beta = [motion.columns.index(c) for c in ("knee_angle_r_beta", "knee_angle_l_beta")]
    radians = motion.data.copy()
    radians[:, beta] = np.deg2rad(radians[:, beta])
    converted = write_sto(tmp_path / "radian_patellae.mot", motion.time, motion.columns, radians,
                          name="Coordinates", in_degrees=True)
    for path in (without, converted):
        assert dependent_columns_note(read_motion(path), model, km) is None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            other = run_gait(MODEL, path, loads, t0=0.4, t1=0.6, lowpass=6.0, model=read_osim(MODEL))
        assert not any("beta" in str(w.message) for w in caught)
        rows = np.searchsorted(res.times, other.times[0]) + np.arange(len(other.times))
        np.testing.assert_allclose(other.tau, res.tau[rows], rtol=0, atol=1e-9)
    # a disagreeing column in radians is named, without the degrees hint
    radians[:, beta] += 0.01
    shifted = write_sto(tmp_path / "shifted.mot", motion.time, motion.columns, radians, name="Coordinates",
                        in_degrees=True)
    note = dependent_columns_note(read_motion(shifted), model, km)
    assert note is not None and "0.01" in note and "in degrees" not in note


def test_the_model_actuators_and_an_actuator_file(ss1, tmp_path, capsys):
    """--actuators adds to the model's actuators (a name the model has is an error);
    --replace-actuators uses the file's instead: the model's own set, renamed, gives the same."""
    from musdisc.gait.pipeline import model_actuators
    from musdisc.io.osim.reader import read_osim

    need_data()
    _, res, _ = ss1
    acts = model_actuators(read_osim(MODEL))
    coords = [c["name"] for c in read_osim(MODEL)["coordinates"]]

    def actuator_file(path, entries):
        body = "".join(
            f'<CoordinateActuator name="{n}"><coordinate>{c}</coordinate><optimal_force>{f}</optimal_force>'
            "<min_control>-Inf</min_control><max_control>Inf</max_control></CoordinateActuator>"
            for n, c, f in entries)
        path.write_text(f'<OpenSimDocument Version="40000"><ForceSet name="a"><objects>{body}</objects>'
                        "</ForceSet></OpenSimDocument>")
        return str(path)

    same = actuator_file(tmp_path / "same.xml",
                         [(f"my_{a['name']}", coords[a["coordinate"]], a["optimal_force"]) for a in acts])
    window = (0.4, 0.5)
    run_cli(tmp_path / "replaced", "ss1", capsys, "--actuators", same, "--replace-actuators", window=window)
    replaced = read_motion(tmp_path / "replaced" / "so_activation.sto")
    assert replaced.data.shape[1] == 80 + 19 and "my_pelvis_ty_coordAct" in replaced.columns
    rows = np.searchsorted(res.times, replaced.time[0]) + np.arange(len(replaced.time))
    for k, a in enumerate(acts):
        np.testing.assert_allclose(replaced.column(f"my_{a['name']}"), res.controls[rows, 80 + k], atol=1e-6)
    # added: a strong knee actuator takes over the left knee's moment from the weak model one
    extra = actuator_file(tmp_path / "extra.xml", [("extra_knee_l", "knee_angle_l", 100.0)])
    run_cli(tmp_path / "added", "ss1", capsys, "--actuators", extra, window=window)
    added = read_motion(tmp_path / "added" / "so_activation.sto")
    assert added.data.shape[1] == 80 + 19 + 1
    assert np.abs(added.column("extra_knee_l")).max() > 0.01
    knee = res.actuator_names.index("knee_angle_l_coordAct")
    assert np.abs(added.column("knee_angle_l_coordAct")).max() < 0.5 * np.abs(res.controls[rows, knee]).max()
    # a name the model's set already has
    clash = actuator_file(tmp_path / "clash.xml", [("lumbar_ext", "lumbar_extension", 10.0)])
    ik, loads = trial("ss1")
    assert main(gait_args(tmp_path / "clash", ik, loads, *window, "--actuators", clash)) == 2
    assert "--replace-actuators" in capsys.readouterr().err and not (tmp_path / "clash").exists()


def test_other_forces_stay_refused_by_name(tmp_path, capsys):
    need_data()
    text = MODEL.read_text(encoding="utf-8")
    limit = ('<CoordinateLimitForce name="knee_limit_l"><coordinate>knee_angle_l</coordinate>'
             "<upper_stiffness>10</upper_stiffness><upper_limit>100</upper_limit><lower_stiffness>10"
             "</lower_stiffness><lower_limit>0</lower_limit><transition>5</transition></CoordinateLimitForce>")
    marker = '<CoordinateActuator name="lumbar_ext">'
    assert marker in text
    model = tmp_path / "GC5_limit.osim"
    model.write_text(text.replace(marker, limit + marker, 1), encoding="utf-8")
    ik, loads = trial("ss1")
    args = gait_args(tmp_path / "o", ik, loads, 0.4, 0.45)
    args[1] = str(model)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "CoordinateLimitForce 'knee_limit_l'" in err and "--allow-unrepresented" in err
    assert not (tmp_path / "o").exists()
    assert main([*args[:-2], "--allow-unrepresented", "--out", str(tmp_path / "o")]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert len(s["unrepresented"]) == 1 and "knee_limit_l" in s["unrepresented"][0]


def test_datafile_found_by_name_in_the_xml_folder(tmp_path):
    from musdisc.io.loads import read_external_loads
    from musdisc.io.osim.reader import read_osim

    need_data()
    ik, xml = trial("ss1")
    model = read_osim(MODEL)
    data = read_motion(xml.with_name("PS_ngait_og_ss1_kinetics.mot"))
    write_sto(tmp_path / "walk_grf.mot", data.time[:50], data.columns, data.data[:50], name="grf")
    text = xml.read_text(encoding="utf-8")
    start, end = text.index("<datafile>") + len("<datafile>"), text.index("</datafile>")
    windows = text[:start] + "C:\\\\lab\\\\trial 1\\\\walk_grf.mot" + text[end:]
    (tmp_path / "loads.xml").write_text(windows, encoding="utf-8")
    with pytest.warns(OpenSimWarning, match="using walk_grf.mot in the ExternalLoads file's folder"):
        loads = read_external_loads(tmp_path / "loads.xml", model)
    assert loads.datafile == tmp_path / "walk_grf.mot" and len(loads.time) == 50
    assert any("walk_grf.mot" in n for n in loads.notes)
    assert any("external_loads_model_kinematics_file" in n and "ignored" in n for n in loads.notes)
    # two files that the name matches (differing in case): no guess
    write_sto(tmp_path / "WALK_GRF.mot", data.time[:50], data.columns, data.data[:50], name="grf")
    (tmp_path / "walk_grf.mot").rename(tmp_path / "Walk_Grf.mot")
    with pytest.raises(MissingFileError, match="several files") as e:
        read_external_loads(tmp_path / "loads.xml", model)
    assert "WALK_GRF.mot" in str(e.value) and "Walk_Grf.mot" in str(e.value)
    # none
    (tmp_path / "WALK_GRF.mot").unlink()
    (tmp_path / "Walk_Grf.mot").unlink()
    with pytest.raises(MissingFileError, match="nor does a file 'walk_grf.mot'"):
        read_external_loads(tmp_path / "loads.xml", model)


@pytest.mark.opensim
def test_ss3_equals_opensim_live(tmp_path, capsys):
    """Trial ss3 against OpenSim run here (oracles.opensim_runs, cached): ID, activations, peaks."""
    pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from oracles import opensim_runs as runs

    need_data()
    ik, xml = trial("ss3")
    window = (0.0, 1.07)
    coords, loads = runs.opensim_trial_inputs(MODEL, ik, xml, tmp_path / "opensim")
    idr = runs.run_inverse_dynamics(MODEL, coords, loads, *window, 6.0)
    so = runs.run_static_optimization(MODEL, coords, loads, None, *window, 6.0, p=2.0)
    jr = runs.run_joint_reaction(MODEL, coords, loads, so.forces, *window, [j for s in SIDES.values()
                                 for j, _ in s], ["child"], ["ground"], lowpass=6.0)
    err = run_cli(tmp_path / "ss3", "ss3", capsys, window=window).err
    assert err.count("data file") == 1 and err.count("knee_angle_r_beta") == 1
    mine = read_motion(tmp_path / "ss3" / "inverse_dynamics.sto")
    np.testing.assert_allclose(mine.time, idr.times, atol=1e-6)
    for k, c in enumerate(idr.columns):
        assert np.abs(mine.column(c) - idr.data[:, k]).max() < 0.01 * np.abs(idr.data[:, k]).max(), c
    act = read_motion(tmp_path / "ss3" / "so_activation.sto")
    for c in act.columns:
        assert np.abs(act.column(c) - so.activations.column(c)).max() < 0.01, c
    reac = read_motion(tmp_path / "ss3" / "joint_reaction.sto")
    for j, b in (p for s in SIDES.values() for p in s):
        r = reaction_resultant(jr.table, j, b)
        m = np.linalg.norm([reac.column(f"{j}_on_{b}_in_ground_f{k}") for k in "xyz"], axis=0)
        assert m.max() == pytest.approx(r.max(), rel=0.01), j
        assert int(np.argmax(m)) == int(np.argmax(r)), j


def test_the_model_actuators_are_read_with_their_properties():
    from musdisc.io.osim.reader import read_osim

    need_data()
    model = read_osim(MODEL)
    assert len(model["couplers"]) == 2
    acts = [f["actuator"] for f in model["other_forces"]]
    assert len(acts) == 19 and all(a["type"] == "CoordinateActuator" for a in acts)
    lumbar = next(a for a in acts if a["name"] == "lumbar_ext")
    assert lumbar["optimal_force"] == 10.0 and lumbar["min_control"] is None and lumbar["max_control"] is None
    assert lumbar["coordinate_name"] == "lumbar_extension"
