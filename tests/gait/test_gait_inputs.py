"""Inputs of inverse dynamics / static optimisation / joint reaction on the gait2392 walking trial:
external loads (parsing, OpenSim's interpolation), actuator sets, the coordinates processed as
OpenSim's tools process them (pad, IIR low-pass, quintic GCV splines), and the OpenSim reference
runs (inverse dynamics, static optimisation, joint reaction peaks). OpenSim's numbers for the
shared inputs are the committed references (tests/reference, read by oracles.reference; no opensim
needed); the tests marked opensim run it live (results cached in out/opensim_cache): those that
feed it musdisc's numbers or test-written files, and the oracle's own behaviour."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from musdisc.errors import InputError, MalformedFileError, MissingFileError, TimeRangeError, UnknownNameError
from musdisc.gait.inputs import prepare_coordinates
from musdisc.io import shared_data_dir
from musdisc.io.loads import read_actuators, read_external_loads
from musdisc.io.motion import Motion, read_motion
from musdisc.io.osim.reader import read_osim
from musdisc.signal import filter_storage, lowpass_iir, natural_spline, opensim_pad
from oracles import reference
from oracles.opensim_runs import pristine_opensim_defaults, reaction_resultant, run_inverse_dynamics

T0, T1, LOWPASS = 0.5, 1.6, 6.0
BODY_WEIGHT = 72.6 * 9.80665


def gait(name: str):
    p = shared_data_dir() / "gait2392" / name
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    return p


@pytest.fixture(scope="module")
def model():
    return read_osim(gait("subject01_simbody.osim"))


@pytest.fixture(scope="module")
def ik():
    return read_motion(gait("subject01_walk1_ik.mot"))


@pytest.fixture(scope="module")
def loads(model):
    return read_external_loads(gait("subject01_walk1_grf.xml"), model)


def opensim_or_skip():
    return pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")


def loads_copy(tmp_path, replace: dict[str, str]):
    """The gait2392 external loads xml with its data file made absolute and text replaced."""
    xml = gait("subject01_walk1_grf.xml").read_text(encoding="utf-8")
    xml = xml.replace("<datafile> subject01_walk1_grf.mot </datafile>",
                      f"<datafile> {gait('subject01_walk1_grf.mot')} </datafile>")
    for old, new in replace.items():
        assert old in xml, old
        xml = xml.replace(old, new)
    p = tmp_path / "loads.xml"
    p.write_text(xml, encoding="utf-8")
    return p


# --------------------------------------------------------------------------- external loads


def test_external_loads_parsing(loads, model):
    bodies = [b["name"] for b in model["bodies"]]
    assert loads.names() == ["ExternalForce_1", "ExternalForce_2"]
    right, left = loads.forces
    assert bodies[right.applied_to_body] == "calcn_r" and bodies[left.applied_to_body] == "calcn_l"
    assert right.force_expressed_in_body == 0 and right.point_expressed_in_body == 0
    assert right.force_columns == ("ground_force_vx", "ground_force_vy", "ground_force_vz")
    assert right.point_columns == ("ground_force_px", "ground_force_py", "ground_force_pz")
    assert right.torque_columns == ("ground_torque_x", "ground_torque_y", "ground_torque_z")
    # the prefix match does not pick the left foot's 1_ground_force_v* columns for the right foot
    assert left.force_columns == ("1_ground_force_vx", "1_ground_force_vy", "1_ground_force_vz")
    assert loads.datafile.name == "subject01_walk1_grf.mot" and loads.kinematics_file is None
    assert len(loads.time) == 1501 and loads.time[0] == 0.0 and loads.time[-1] == 2.5


def test_external_loads_at_samples_and_between(loads):
    t = loads.time[[100, 700, 1200]]
    s = loads.at(t)
    assert s.force.shape == s.point.shape == s.torque.shape == (2, 3, 3)
    for k, f in enumerate(loads.forces):
        samples = np.column_stack([loads.data.column(c) for c in f.force_columns])
        np.testing.assert_allclose(s.force[k], samples[[100, 700, 1200]], atol=1e-9)
    # OpenSim's natural cubic spline vs linear interpolation between samples: close, not equal
    mid = 0.5 * (loads.time[:-1] + loads.time[1:])[300:900]
    spline, linear = loads.at(mid), loads.at(mid, method="linear")
    d = np.abs(spline.force - linear.force).max()
    assert 1e-3 < d < 1.0  # N, on forces up to 800 N
    assert np.abs(spline.point - linear.point).max() < 2e-4  # m
    assert np.abs(spline.torque - linear.torque).max() < 0.5  # N m


def test_external_loads_equal_opensims_external_force(loads):
    # OpenSim's ExternalForce getForceAtTime / getPointAtTime / getTorqueAtTime at these times
    ref = reference.values("gait2392_external_forces")
    times = np.array([0.0, 0.0123, 0.5, 0.71234, 1.0, 1.3333, 1.6, 2.2, 2.5])
    np.testing.assert_array_equal(ref["times"], times)  # the times OpenSim was asked for
    ours = loads.at(times)
    assert len(ref["forces"]) == len(loads.forces)
    for k, ef in enumerate(ref["forces"]):
        assert ef["name"] == loads.forces[k].name
        for arr, key in ((ours.force, "force"), (ours.point, "point"), (ours.torque, "torque")):
            theirs = np.array(ef[key])
            np.testing.assert_allclose(arr[k], theirs, rtol=1e-12, atol=1e-9)


def test_external_loads_errors(tmp_path, model, loads):
    wrong_body = loads_copy(tmp_path, {"<applied_to_body> calcn_r": "<applied_to_body> calcn_x"})
    with pytest.raises(UnknownNameError, match=r"loads\.xml.*body 'calcn_x' is not a body.*calcn_r"):
        read_external_loads(wrong_body, model)
    with pytest.raises(UnknownNameError, match=r"force identifier 'grf_v' matches no column.*grf_vx, grf_vy"):
        read_external_loads(loads_copy(tmp_path, {"<force_identifier> ground_force_v ":
                                                  "<force_identifier> grf_v "}), model)
    with pytest.raises(UnknownNameError, match=r"matches ground_force_vx.*ground_force_pz"):
        read_external_loads(loads_copy(tmp_path, {"<force_identifier> ground_force_v ":
                                                  "<force_identifier> ground_force_ "}), model)
    with pytest.raises(TimeRangeError, match=r"\[3\.0\] outside the data.*0\.0 to 2\.5"):
        loads.at([1.0, 3.0])
    bad = loads_copy(tmp_path, {"<torque_identifier> ground_torque_ ": "<torque_identifier> ",
                                "<force_identifier> ground_force_v ": "<force_identifier> Unassigned "})
    with pytest.raises(MalformedFileError, match="neither a force nor a torque"):
        read_external_loads(bad, model)
    xml = gait("subject01_walk1_grf.xml").read_text(encoding="utf-8")
    (tmp_path / "nodata.xml").write_text(xml.replace("subject01_walk1_grf.mot", "missing.mot"),
                                         encoding="utf-8")
    with pytest.raises(MissingFileError, match="missing.mot"):
        read_external_loads(tmp_path / "nodata.xml", model)


def test_external_loads_optional_filter(model):
    f = read_external_loads(gait("subject01_walk1_grf.xml"), model, lowpass_Hz=20.0)
    assert f.lowpass_Hz == 20.0 and "OpenSim does not filter" in f.notes[0]
    assert f.time[0] <= 0.0 and f.time[-1] >= 2.5
    raw = read_external_loads(gait("subject01_walk1_grf.xml"), model)
    t = np.linspace(0.2, 2.3, 50)
    d = np.abs(f.at(t).force - raw.at(t).force).max()
    assert 0.01 < d < 50.0  # smoothed, not distorted


# --------------------------------------------------------------------------- actuators


def test_actuators_parsing(model):
    acts = read_actuators(gait("gait2392_SO_Residual_Actuators.xml"), model)
    assert [a["name"] for a in acts] == ["FX", "FY", "FZ", "MX", "MY", "MZ"]
    assert [a["type"] for a in acts] == ["PointActuator"] * 3 + ["TorqueActuator"] * 3
    assert [a["optimal_force"] for a in acts] == [100.0, 200.0, 100.0, 80.0, 80.0, 80.0]
    assert all(a["min_control"] == -1.0 and a["max_control"] == 1.0 and a["enabled"] for a in acts)
    fx, mz = acts[0], acts[5]
    assert fx["body_name"] == "pelvis" and fx["body"] == 1 and fx["point"] == [-0.0724376, 0.0, 0.0]
    assert not fx["point_is_global"] and fx["force_is_global"] and fx["direction"] == [-1.0, 0.0, 0.0]
    assert mz["bodyA_name"] == "pelvis" and mz["bodyB"] == 0 and mz["axis"] == [0.0, 0.0, -1.0]


def actuator_file(tmp_path, objects: str, defaults: str = "") -> str:
    p = tmp_path / "acts.xml"
    p.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<OpenSimDocument Version="40000">\n'
                 f'<ForceSet name="a"><defaults>{defaults}</defaults><objects>{objects}</objects>'
                 '<groups/></ForceSet></OpenSimDocument>\n', encoding="utf-8")
    return str(p)


def test_actuator_defaults_and_coordinate_actuators(tmp_path, model):
    p = actuator_file(
        tmp_path,
        '<CoordinateActuator name="hip"><coordinate>hip_flexion_r</coordinate></CoordinateActuator>'
        '<CoordinateActuator name="knee"><coordinate>knee_angle_r</coordinate>'
        '<optimal_force>250</optimal_force><min_control>-infinity</min_control></CoordinateActuator>'
        '<PointActuator name="p"><body>torso</body><direction>0 2 0</direction></PointActuator>'
        '<TorqueActuator name="t"><bodyA>femur_r</bodyA><bodyB>pelvis</bodyB></TorqueActuator>',
        defaults='<CoordinateActuator name="default"><optimal_force>555</optimal_force>'
                 '<max_control>3</max_control></CoordinateActuator>')
    hip, knee, pa, ta = read_actuators(p, model)
    names = [c["name"] for c in model["coordinates"]]
    assert hip["coordinate"] == names.index("hip_flexion_r") and hip["optimal_force"] == 555.0
    assert hip["max_control"] == 3.0 and hip["min_control"] == -np.inf
    assert knee["optimal_force"] == 250.0 and knee["max_control"] == 3.0
    assert pa["direction"] == [0.0, 1.0, 0.0] and pa["optimal_force"] == 1.0 and not pa["force_is_global"]
    assert ta["axis"] == [0.0, 0.0, 1.0] and ta["torque_is_global"]


_READ_WITH_OPENSIM = """
import json, sys
import opensim as osim
out = []
fs = osim.ForceSet(sys.argv[1])
for i in range(fs.getSize()):
    f = fs.get(i)
    a = getattr(osim, f.getConcreteClassName()).safeDownCast(f)
    d = {"name": f.getName(), "type": f.getConcreteClassName(), "optimal_force": a.getOptimalForce(),
         "min_control": a.getMinControl(), "max_control": a.getMaxControl()}
    if d["type"] == "PointActuator":
        d.update(direction=[a.get_direction().get(k) for k in range(3)],
                 point=[a.get_point().get(k) for k in range(3)], force_is_global=a.get_force_is_global(),
                 point_is_global=a.get_point_is_global())
    if d["type"] == "TorqueActuator":
        d.update(axis=[a.getAxis().get(k) for k in range(3)], torque_is_global=a.getTorqueIsGlobal())
    out.append(d)
print(json.dumps(out))
"""


@pytest.mark.opensim
def test_actuators_equal_opensims_reading(tmp_path, model):
    """Against OpenSim in a fresh process: OpenSim registers a file's <defaults> globally, so in a
    process that has read gait2392_SO_Residual_Actuators.xml (whose defaults say optimal_force
    1000) every later actuator without an optimal_force gets 1000 instead of 1."""
    opensim_or_skip()
    p = actuator_file(
        tmp_path,
        '<CoordinateActuator name="hip"><coordinate>hip_flexion_r</coordinate></CoordinateActuator>'
        '<PointActuator name="p"><body>torso</body></PointActuator>'
        '<TorqueActuator name="t"><bodyA>femur_r</bodyA><bodyB>pelvis</bodyB></TorqueActuator>',
        defaults='<CoordinateActuator name="default"><optimal_force>555</optimal_force></CoordinateActuator>')
    for path in (p, str(gait("gait2392_SO_Residual_Actuators.xml"))):
        run = subprocess.run([sys.executable, "-c", _READ_WITH_OPENSIM, path], cwd=tmp_path,
                             capture_output=True, text=True, check=True)
        theirs = json.loads(run.stdout.strip().splitlines()[-1])
        ours = read_actuators(path, model)
        assert [a["name"] for a in ours] == [t["name"] for t in theirs]
        for a, t in zip(ours, theirs, strict=True):
            for k, v in t.items():
                assert a[k] == pytest.approx(v, abs=1e-15), (path, a["name"], k)


def test_actuator_errors(tmp_path, model):
    with pytest.raises(MalformedFileError, match=r"unsupported actuator.*Thelen2003Muscle name='m'.*<Foo"):
        read_actuators(actuator_file(tmp_path, '<Thelen2003Muscle name="m"/><Foo name="f"/>'), model)
    with pytest.raises(UnknownNameError, match="body 'spine'.*torso"):
        read_actuators(actuator_file(tmp_path, '<PointActuator name="p"><body>spine</body></PointActuator>'),
                       model)
    with pytest.raises(UnknownNameError, match="coordinate 'hip'.*hip_flexion_r"):
        read_actuators(actuator_file(tmp_path, '<CoordinateActuator name="c"><coordinate>hip</coordinate>'
                                     '</CoordinateActuator>'), model)


# --------------------------------------------------------------------------- the coordinate processing


def test_pad_filter_and_splines_basics():
    a = np.array([1.0, 2.0, 4.0, 7.0, 11.0])
    np.testing.assert_array_equal(opensim_pad(a, 2), [-2.0, 0.0, 1, 2, 4, 7, 11, 15.0, 18.0])
    # forward-backward 3rd-order Butterworth: gain 1/2 at the cut-off, ~1 well below, zero phase
    dt, fc = 0.005, 6.0
    t = np.arange(0, 20, dt)
    for f, gain in ((fc, 0.5), (1.0, 1.0), (30.0, 0.0)):
        y = lowpass_iir(np.sin(2 * np.pi * f * t), dt, fc)
        mid = slice(len(t) // 4, 3 * len(t) // 4)
        amp = np.sqrt(2 * np.mean(y[mid] ** 2))
        assert abs(amp - gain) < 2e-3, (f, amp)
    # the natural quintic spline reproduces quadratics exactly (its end conditions f''' = f'''' = 0),
    # inside the data (points no closer than 3 cm: with random points 3.6 mm apart, and evaluated
    # beyond the last one, f'' carried the BLAS kernel's rounding, 6e-5 on one CPU and < 1e-8 on another)
    x = np.linspace(0, 2, 17) + np.random.default_rng(1).uniform(-0.03, 0.03, 17)
    s = natural_spline(x, 3 * x**2 - x + 2, 5)
    xx = np.linspace(x[0], x[-1], 41)
    np.testing.assert_allclose(s(xx, 2), 6.0, atol=1e-8)
    np.testing.assert_allclose(s(xx), 3 * xx**2 - xx + 2, atol=1e-10)


def test_prepare_coordinates_window_and_units(ik, model):
    times, q, qdot, qddot = prepare_coordinates(ik, model, T0, T1, LOWPASS)
    # OpenSim's resampled grid (min step of the 8-digit IK times): 67 frames from 0.4999993 s
    assert len(times) == 67 and q.shape == qdot.shape == qddot.shape == (67, len(model["coordinates"]))
    assert 0.5 - 1 / 60 < times[0] <= 0.5 and times[-1] <= 1.6
    np.testing.assert_allclose(np.diff(times), 0.01666666, atol=2e-12)
    names = [c["name"] for c in model["coordinates"]]
    knee = names.index("knee_angle_r")
    raw = ik.coordinates(model)
    assert np.abs(q[:, knee]).max() < 1.3
    assert np.abs(q[:, knee] - np.interp(times, ik.time, raw[:, knee])).max() < 0.02  # 6 Hz: little change
    # qdot and qddot are the derivatives of q (central differences on the 60 Hz grid)
    dq = (q[2:] - q[:-2]) / (times[2:] - times[:-2])[:, None]
    assert np.abs(dq - qdot[1:-1]).max() < 0.02 * np.abs(qdot).max()
    # without filtering: the IK file's own times
    times_raw, q_raw, _, _ = prepare_coordinates(ik, model, T0, T1, None)
    assert times_raw[0] == 0.5 and len(times_raw) == 67
    np.testing.assert_allclose(q_raw, raw[(ik.time >= 0.5) & (ik.time <= 1.6 + 1e-9)], atol=1e-12)
    # the AnalyzeTool variant: same q and qdot, qddot from a spline of the sampled speeds
    _, q2, qdot2, qddot2 = prepare_coordinates(ik, model, T0, T1, LOWPASS, tool="analyze")
    np.testing.assert_allclose(q2, q, atol=1e-14)
    np.testing.assert_allclose(qdot2, qdot, atol=1e-12)
    assert 0 < np.abs(qddot2 - qddot).max() < 1e-3 * np.abs(qddot).max()


def test_prepare_coordinates_bad_input(ik, model):
    with pytest.raises(TimeRangeError, match=r"\[0\.2, 1\.0\] s is outside the data \(0\.5 to 4\.0 s\)"):
        prepare_coordinates(ik, model, 0.2, 1.0, LOWPASS)
    with pytest.raises(TimeRangeError, match="outside the data"):
        prepare_coordinates(ik, model, 3.0, 4.5, LOWPASS)
    with pytest.raises(TimeRangeError, match="empty"):
        prepare_coordinates(ik, model, 1.0, 1.0, LOWPASS)
    cut = Motion(name="cut", time=ik.time, columns=ik.columns[1:], data=ik.data[:, 1:], in_degrees=True)
    with pytest.raises(UnknownNameError, match="pelvis_tilt"):
        prepare_coordinates(cut, model, T0, T1, LOWPASS)
    with pytest.raises(ValueError, match="tool must be one of"):
        prepare_coordinates(ik, model, T0, T1, LOWPASS, tool="cmc")
    short = Motion(name="short", time=ik.time[:5], columns=ik.columns, data=ik.data[:5], in_degrees=True)
    with pytest.raises(InputError, match="at least 6"):
        prepare_coordinates(short, model, 0.5, 0.55, LOWPASS)


def test_filter_equals_opensims_storage(ik, model):
    st = reference.table("gait2392_ik_filtered")  # opensim.Storage(ik): pad(getSize() // 2), lowpassIIR(6)
    times, data = filter_storage(ik.time, ik.data, LOWPASS)
    np.testing.assert_array_equal(times, st.times)
    for j, name in enumerate(ik.columns):
        np.testing.assert_allclose(data[:, j], st.column(name), rtol=0, atol=1e-12, err_msg=name)


def test_derivatives_equal_opensims_gcv_splines(ik, model):
    """q, qdot, qddot against opensim.GCVSplineSet on OpenSim's own padded, filtered storage: the
    inverse dynamics tool's q'' and the AnalyzeTool's spline of the sampled speeds."""
    # q_spl = GCVSplineSet(5, the padded, filtered storage in radians), u_spl = GCVSplineSet(5,
    # q_spl.constructStorage(1)): "inverse_dynamics" q, q', q'' of q_spl; "analyze" q, then u, u'
    # of u_spl; at every 6th frame of prepare_coordinates
    ref = reference.values("gait2392_gcv_splines")
    names = [c["name"] for c in model["coordinates"]]
    for tool in ("inverse_dynamics", "analyze"):
        times, q, qdot, qddot = prepare_coordinates(ik, model, T0, T1, LOWPASS, tool=tool)
        at = ref[tool]
        # the frames OpenSim's splines were evaluated at (if prepare_coordinates' frames moved,
        # regenerate the references: python tests/reference/make_reference.py)
        np.testing.assert_array_equal(times[::6], at["times"])
        for i, k in enumerate(range(0, len(times), 6)):
            theirs_q = [at["q"][n][i] for n in names]
            theirs_u = [at["u"][n][i] for n in names]
            theirs_a = [at["a"][n][i] for n in names]
            np.testing.assert_allclose(q[k], theirs_q, rtol=0, atol=1e-12)
            np.testing.assert_allclose(qdot[k], theirs_u, rtol=0, atol=1e-11)
            np.testing.assert_allclose(qddot[k], theirs_a, rtol=0, atol=1e-9)  # rad/s^2, of ~100


# --------------------------------------------------------------------------- OpenSim reference runs


def inputs():
    return (gait("subject01_simbody.osim"), gait("subject01_walk1_ik.mot"), gait("subject01_walk1_grf.xml"))


@pytest.mark.opensim
def test_inverse_dynamics_from_our_kinematics_equals_opensims_tool(ik, model, tmp_path, monkeypatch):
    """OpenSim's InverseDynamicsSolver fed with prepare_coordinates' q, qdot, qddot (and OpenSim's
    own external loads) gives the InverseDynamicsTool's moments to its 8-digit output."""
    osim = opensim_or_skip()
    model_path, ik_path, grf = inputs()
    times_id, columns, data, seconds = run_inverse_dynamics(model_path, ik_path, grf, T0, T1, LOWPASS)
    assert seconds > 0 and data.shape == (67, 23)
    times, q, qdot, qddot = prepare_coordinates(ik, model, T0, T1, LOWPASS)
    np.testing.assert_allclose(times, times_id, atol=1e-7)  # the tool writes 8 digits
    monkeypatch.chdir(tmp_path)
    with pristine_opensim_defaults(grf):
        om = osim.Model(str(model_path))
        om.addModelComponent(osim.ExternalLoads(str(grf), True))
    muscles = om.getMuscles()
    for i in range(muscles.getSize()):
        muscles.get(i).set_appliesForce(False)
    s = om.initSystem()
    names = [c["name"] for c in model["coordinates"]]
    tree = [names.index(re.sub(r"_(moment|force)$", "", c)) for c in columns]  # u order = the tool's
    solver = osim.InverseDynamicsSolver(om)
    coords = om.getCoordinateSet()
    for k in range(0, len(times), 5):
        s.setTime(float(times[k]))
        for j, n in enumerate(names):
            coords.get(n).setValue(s, float(q[k, j]), False)
            coords.get(n).setSpeedValue(s, float(qdot[k, j]))
        om.realizeVelocity(s)
        udot = osim.Vector(len(tree), 0.0)
        for i, j in enumerate(tree):
            udot.set(i, float(qddot[k, j]))
        tau = solver.solve(s, udot)
        np.testing.assert_allclose([tau.get(i) for i in range(tau.size())], data[k], rtol=0, atol=1e-6)


def test_inverse_dynamics_against_the_shipped_reference():
    """The shipped reference/InverseDynamicsOutput.sto (window 0.4-1.6 s) was not made with this
    model file's inertias: pelvis forces agree to 1e-4 N, but moments differ by up to 1.5 N m
    (pelvis, hips, lumbar: replacing the pelvis, femur and torso inertias by the generic gait2392
    values brings that to 0.27 N m)."""
    ours = reference.inverse_dynamics("gait2392_id_0.4-1.6")  # OpenSim's tool on inputs(), 0.4-1.6 s, 6 Hz
    ref = read_motion(gait("reference/InverseDynamicsOutput.sto"))
    np.testing.assert_allclose(ours.times, ref.time, atol=1e-12)
    assert sorted(ours.columns) == sorted(ref.columns)
    worst = 0.0
    for c in ref.columns:
        d = np.abs(ours.data[:, ours.columns.index(c)] - ref.column(c)).max()
        if c.endswith("_force"):
            assert d < 1e-4, c
        else:
            worst = max(worst, d)
            assert d < 2.0, c
    assert worst > 1.0  # the documented disagreement; if this fails the reference was remade


def test_static_optimization_and_joint_reaction_peaks():
    """SO (residual actuators, p = 2, physiology off, 0.5-1.6 s, 6 Hz) then joint reactions: peak
    resultant contact forces 3.56 (hip), 4.29 (knee), 5.69 (ankle) body weights, the same on the
    child and on the parent body."""
    # OpenSim's StaticOptimization on inputs() with gait2392_SO_Residual_Actuators.xml, T0-T1, LOWPASS
    so = reference.static_optimization("gait2392_so")
    assert so.activations.data.shape == (67, 98) and so.activations.columns[-6:] == ["FX", "FY", "FZ", "MX",
                                                                                      "MY", "MZ"]
    muscles = so.activations.data[:, :92]
    assert muscles.min() >= -1e-6 and muscles.max() <= 1.0 + 1e-6
    # OpenSim's JointReaction from so.forces: joints * 2, on ["child"] * 3 + ["parent"] * 3, in ground
    jr = reference.joint_reaction("gait2392_jr_child_parent_in_ground")
    assert jr.seconds > 0 and len(jr.table.times) == 67
    expected = {"hip_r": ("femur_r", "pelvis", 3.56), "knee_r": ("tibia_r", "femur_r", 4.29),
                "ankle_r": ("talus_r", "tibia_r", 5.69)}
    for joint, (child, parent, bw) in expected.items():
        on_child = reaction_resultant(jr.table, joint, child)
        on_parent = reaction_resultant(jr.table, joint, parent)
        np.testing.assert_allclose(on_child, on_parent, rtol=1e-9)
        assert abs(on_child.max() / BODY_WEIGHT - bw) < 0.01, (joint, on_child.max() / BODY_WEIGHT)
        fc = np.column_stack([jr.table.column(f"{joint}_on_{child}_in_ground_f{a}") for a in "xyz"])
        fp = np.column_stack([jr.table.column(f"{joint}_on_{parent}_in_ground_f{a}") for a in "xyz"])
        np.testing.assert_allclose(fc, -fp, atol=1e-6 * np.abs(fc).max())


@pytest.mark.opensim
def test_results_are_cached(tmp_path, monkeypatch):
    """A second call with the same inputs reads the cache and does not need OpenSim at all."""
    opensim_or_skip()
    model_path, ik_path, grf = inputs()
    first = run_inverse_dynamics(model_path, ik_path, grf, 1.0, 1.2, None, cache=tmp_path / "c")
    assert len(list((tmp_path / "c").glob("id_*.sto"))) == 1
    monkeypatch.setitem(sys.modules, "opensim", None)  # importing opensim now fails
    again = run_inverse_dynamics(model_path, ik_path, grf, 1.0, 1.2, None, cache=tmp_path / "c")
    np.testing.assert_array_equal(again.data, first.data)
    assert again.columns == first.columns and again.seconds == first.seconds
    with pytest.raises(ImportError, match="no cached result"):
        run_inverse_dynamics(model_path, ik_path, grf, 1.0, 1.3, None, cache=tmp_path / "c")


@pytest.mark.opensim
def test_runs_leave_opensims_defaults_pristine(tmp_path, monkeypatch):
    """After a run reading the gait2392 loads (whose <defaults> say Thelen2003Muscle
    max_isometric_force 546 and PointActuator optimal_force 1000), objects read from files get
    OpenSim's own defaults again."""
    osim = opensim_or_skip()
    model_path, ik_path, grf = inputs()
    run_inverse_dynamics(model_path, ik_path, grf, 1.0, 1.1, None, cache=False)
    p = actuator_file(tmp_path, '<Thelen2003Muscle name="m"><GeometryPath/></Thelen2003Muscle>'
                                '<PointActuator name="p"><body>torso</body></PointActuator>')
    monkeypatch.chdir(tmp_path)
    fs = osim.ForceSet(p)
    assert osim.Muscle.safeDownCast(fs.get("m")).getMaxIsometricForce() == 1000.0
    assert osim.PointActuator.safeDownCast(fs.get("p")).getOptimalForce() == 1.0
