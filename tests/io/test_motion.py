"""OpenSim motion / storage files (musdisc.io.motion): the shared LHDL kinematics and moment-arm
files and the gait2392 trial, header variants, the model's coordinates out of a motion (degrees to
radians as OpenSim converts them: its conversion of the gait2392 IK file is a committed reference,
tests/reference), write_sto round trips (read back by musdisc and by OpenSim), and bad input
(missing coordinates, ragged rows, missing files)."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.errors import MalformedFileError, MissingFileError, OpenSimWarning, UnknownNameError
from musdisc.io import shared_data_dir
from musdisc.io.motion import Motion, read_motion, write_sto
from musdisc.io.osim.reader import read_osim
from oracles import reference

HIP_COLUMNS = ["xRotation", "yRotation", "zRotation", "xTranslation", "yTranslation", "zTranslation",
               "hip_flexion_r", "hip_adduction_r", "hip_rotation_r"]
MUSCLES = ["glut_max1_r", "glut_max2_r", "glut_max3_r", "glut_med1_r", "glut_med2_r", "glut_med3_r",
           "iliacus_r", "psoas_r"]


def shared_file(*parts):
    p = shared_data_dir().joinpath(*parts)
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    return p


def tiny_model() -> dict:
    """Just what Motion.coordinates uses of a read_osim dict."""
    def coord(name, motion_type, default=0.0):
        return {"name": name, "joint": 0, "default": default, "range": [-1.0, 1.0], "locked": False,
                "clamped": False, "motion_type": motion_type}

    return {"name": "tiny", "coordinates": [coord("flex", "rotational"), coord("tx", "translational", 0.25),
                                            coord("knee", "coupled")]}


# --------------------------------------------------------------------------- the shared files


@pytest.mark.parametrize("motion, n, last", [("hip_adduction", 41, 40.0), ("hip_flexion", 36, 60.0),
                                             ("hip_rotation", 31, 30.0)])
def test_lhdl_kinematics(motion, n, last):
    path = shared_file("lhdl_hip", "opensim", "kinematics", f"{motion}.mot")
    if motion == "hip_flexion":
        # the file's header says nRows=51 over 36 rows (OpenSim reads it too)
        with pytest.warns(OpenSimWarning, match="nRows=51 but the file has 36 rows"):
            m = read_motion(path)
    else:
        m = read_motion(path)
    assert m.columns == HIP_COLUMNS and m.data.shape == (n, 9)
    assert m.in_degrees and m.header["version"] == "1" and m.header["nColumns"] == "10"
    np.testing.assert_allclose(m.time, np.round(np.arange(n) * 0.01, 10), atol=1e-12)
    dof = {k: k + "_r" for k in ("hip_adduction", "hip_flexion", "hip_rotation")}
    first = {"hip_adduction": -40.0, "hip_flexion": -10.0, "hip_rotation": -30.0}
    col = m.column(dof[motion])
    assert col[0] == first[motion] and col[-1] == last
    assert np.all(np.diff(col) == 2.0)
    for other in set(dof.values()) - {dof[motion]}:
        assert np.all(m.column(other) == 0.0)
    assert "Angles are in degrees." in m.header["comments"]
    # the shared hip_rotation.mot carries the name "hip_adduction" on its first line
    assert m.name == ("hip_adduction" if motion == "hip_rotation" else motion)


def test_lhdl_kinematics_to_model_coordinates():
    model = read_osim(shared_file("lhdl_hip", "opensim", "LHDL_hip_r_v4.osim"))
    m = read_motion(shared_file("lhdl_hip", "opensim", "kinematics", "hip_adduction.mot"))
    with pytest.raises(UnknownNameError) as e:
        m.coordinates(model)  # the pelvis coordinates have other names in the file
    for name in ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz"):
        assert name in str(e.value)
    assert "hip_flexion_r" not in str(e.value) and "missing='default'" in str(e.value)
    q = m.coordinates(model, missing="default")
    names = [c["name"] for c in model["coordinates"]]
    assert q.shape == (41, 9)
    np.testing.assert_allclose(q[:, names.index("hip_adduction_r")], np.deg2rad(np.arange(-40.0, 41.0, 2.0)))
    assert np.all(q[:, names.index("pelvis_ty")] == 0.0)


@pytest.mark.parametrize("motion", ["flexion", "adduction", "rotation"])
def test_lhdl_moment_arms(motion):
    m = read_motion(shared_file("lhdl_hip", "opensim", "moment_arms", f"LHDL_hip_{motion}.mot"))
    assert m.name == "UNKNOWN" and not m.in_degrees
    assert m.columns == [f"hip_{motion}_r", *MUSCLES] and m.data.shape == (100, 9)
    np.testing.assert_array_equal(m.time, np.arange(100.0))
    # the coordinate column is in degrees although the header says inDegrees=no (OpenSim's output);
    # flexion spans the model's whole range (-10..90 deg), not the kinematics file's -10..60
    lo, hi = {"flexion": (-10, 90), "adduction": (-40, 40), "rotation": (-30, 30)}[motion]
    assert m.column(f"hip_{motion}_r")[0] == lo and m.column(f"hip_{motion}_r")[-1] == hi
    assert np.all(np.abs(m.data[:, 1:]) < 0.1)  # moment arms, metres
    if motion == "flexion":
        assert m.column("glut_max1_r")[0] == -0.04815967 and m.column("psoas_r")[1] == 0.01865455


def test_gait2392_ik():
    m = read_motion(shared_file("gait2392", "subject01_walk1_ik.mot"))
    assert m.name == "Coordinates" and m.in_degrees
    assert m.data.shape == (211, 23) and len(m.columns) == 23 and m.header["nColumns"] == "24"
    assert m.time[0] == 0.5 and m.time[-1] == pytest.approx(4.0, abs=1e-6)
    assert m.columns[:4] == ["pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx"]
    assert m.column("pelvis_tilt")[0] == 4.76281529 and m.column("pelvis_ty")[0] == 1.03324624
    assert m.column("hip_flexion_r")[0] == 19.18693645
    with pytest.raises(UnknownNameError, match="hip_flexion_r"):
        m.column("hip_flexion_rr")


def test_gait2392_ik_to_model_coordinates():
    model = read_osim(shared_file("gait2392", "subject01_simbody.osim"))
    m = read_motion(shared_file("gait2392", "subject01_walk1_ik.mot"))
    q = m.coordinates(model)
    assert q.shape == (211, 23)
    names = [c["name"] for c in model["coordinates"]]
    assert q[0, names.index("pelvis_tilt")] == pytest.approx(np.deg2rad(4.76281529), abs=1e-15)
    # pelvis_tx is "coupled" in OpenSim (a MultiplierFunction): metres, not converted
    assert q[0, names.index("pelvis_tx")] == 0.58952689


def test_gait2392_grf_and_inverse_dynamics():
    grf = read_motion(shared_file("gait2392", "subject01_walk1_grf.mot"))
    assert grf.data.shape == (1501, 18) and grf.name == "subject01_walk1_grf.mot"
    assert grf.column("ground_force_vy")[0] == 745.4661142 and grf.time[1] == 0.0017
    ido = read_motion(shared_file("gait2392", "reference", "InverseDynamicsOutput.sto"))
    assert ido.name == "Inverse Dynamics" and not ido.in_degrees and ido.data.shape == (73, 23)
    assert ido.columns[0] == "pelvis_tilt_moment" and ido.column("pelvis_tilt_moment")[0] == 19.87038755


def test_coordinates_convert_degrees_as_opensim_does():
    model_path = shared_file("gait2392", "subject01_simbody.osim")
    motion_path = shared_file("gait2392", "subject01_walk1_ik.mot")
    # opensim.Storage(motion) after model.getSimbodyEngine().convertDegreesToRadians
    storage = reference.table("gait2392_ik_radians")
    ours = read_motion(motion_path).coordinates(read_osim(model_path))
    names = [c["name"] for c in read_osim(model_path)["coordinates"]]
    for i, name in enumerate(names):
        theirs = storage.column(name)
        np.testing.assert_allclose(ours[:, i], theirs, rtol=1e-15, atol=1e-15, err_msg=name)


# --------------------------------------------------------------------------- format variants


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_space_separated_columns_in_any_order(tmp_path):
    p = write(tmp_path, "spaces.mot", "trial\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\n"
              "knee   time  flex\n 10.0  0.0  90\n 20.0  0.1  -45\n")
    m = read_motion(p)
    assert m.name == "trial" and m.columns == ["knee", "flex"]
    np.testing.assert_array_equal(m.time, [0.0, 0.1])
    np.testing.assert_array_equal(m.column("knee"), [10.0, 20.0])
    q = m.coordinates(tiny_model(), missing="default")
    # flex is rotational: radians; knee is coupled: as in the file; tx is missing: its default
    np.testing.assert_allclose(q, [[np.pi / 2, 0.25, 10.0], [-np.pi / 4, 0.25, 20.0]])


def test_old_simm_header(tmp_path):
    p = write(tmp_path, "old.mot", "name walk\ndatacolumns 3\ndatarows 2\nrange 0 1\nendheader\n"
              "time\tflex\ttx\n0\t1\t2\n1\t3\t4\n")
    m = read_motion(p)
    assert m.name == "walk" and m.header["range"] == "0 1" and m.header["datarows"] == "2"
    assert not m.in_degrees and m.columns == ["flex", "tx"]


def test_state_file_labels_name_coordinates(tmp_path):
    p = write(tmp_path, "states.sto", "states\ninDegrees=no\nendheader\n"
              "time\t/jointset/hip/flex/value\t/jointset/hip/flex/speed\n0\t0.5\t9\n")
    q = read_motion(p).coordinates(tiny_model(), missing="default")
    assert q[0, 0] == 0.5


def test_missing_coordinates_are_listed(tmp_path):
    p = write(tmp_path, "few.mot", "few\ninDegrees=no\nendheader\ntime\tflex\n0\t0.1\n")
    with pytest.raises(UnknownNameError) as e:
        read_motion(p).coordinates(tiny_model())
    msg = str(e.value)
    assert "few.mot" in msg and "tx" in msg and "knee" in msg and "flex," not in msg
    q = read_motion(p).coordinates(tiny_model(), missing="default")
    np.testing.assert_array_equal(q, [[0.1, 0.25, 0.0]])
    with pytest.raises(ValueError, match="missing"):
        read_motion(p).coordinates(tiny_model(), missing="zero")


# --------------------------------------------------------------------------- bad input


def test_ragged_row_names_the_line(tmp_path):
    p = write(tmp_path, "ragged.mot", "r\nversion=1\nnRows=3\nnColumns=3\ninDegrees=no\nendheader\n"
              "time\ta\tb\n0\t1\t2\n0.1\t1\n0.2\t1\t2\n")
    with pytest.raises(MalformedFileError, match=r"ragged\.mot line 9: 2 values .* 3 columns"):
        read_motion(p)


def test_non_number_names_the_line(tmp_path):
    p = write(tmp_path, "text.mot", "t\nendheader\ntime\ta\n0\t1\n0.1\tx1\n")
    with pytest.raises(MalformedFileError, match=r"text\.mot line 5: 'x1' is not a number"):
        read_motion(p)


def test_bad_header_values_name_the_line(tmp_path):
    p = write(tmp_path, "deg.mot", "d\nversion=1\ninDegrees=maybe\nendheader\ntime\ta\n0\t1\n")
    with pytest.raises(MalformedFileError, match=r"deg\.mot line 3: inDegrees='maybe'"):
        read_motion(p)
    p = write(tmp_path, "rows.mot", "d\nnRows=two\nendheader\ntime\ta\n0\t1\n")
    with pytest.raises(MalformedFileError, match=r"rows\.mot line 2: header nRows='two'"):
        read_motion(p)


def test_no_endheader(tmp_path):
    p = write(tmp_path, "nohead.mot", "time\ta\n0\t1\n")
    with pytest.raises(MalformedFileError, match="endheader"):
        read_motion(p)


def test_no_time_column(tmp_path):
    p = write(tmp_path, "notime.mot", "t\nendheader\nframe\ta\n0\t1\n")
    with pytest.raises(MalformedFileError, match=r"notime\.mot line 3: no 'time' column"):
        read_motion(p)


def test_missing_file(tmp_path):
    with pytest.raises(MissingFileError, match="nope.mot"):
        read_motion(tmp_path / "nope.mot")


# --------------------------------------------------------------------------- write_sto


def sample():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 1.0, 7)
    data = rng.normal(size=(7, 3)) * np.array([1.0, 1e-6, 1e4])
    return t, ["hip_flexion_r", "knee_angle_r", "psoas_r"], data


def test_write_sto_round_trip(tmp_path):
    t, cols, data = sample()
    p = write_sto(tmp_path / "out" / "x.sto", t, cols, data, name="roundtrip", in_degrees=True)
    m = read_motion(p)
    assert m.name == "roundtrip" and m.in_degrees and m.columns == cols
    np.testing.assert_array_equal(m.time, t)
    np.testing.assert_array_equal(m.data, data)  # repr precision: exact
    assert m.header == {"version": "1", "nRows": "7", "nColumns": "4", "inDegrees": "yes"}
    assert not list((tmp_path / "out").glob(".*.tmp"))  # atomic: no temporary left


def test_write_sto_rejects_bad_shapes(tmp_path):
    t, cols, data = sample()
    with pytest.raises(ValueError, match="shape"):
        write_sto(tmp_path / "a.sto", t, cols[:2], data)
    with pytest.raises(ValueError, match="white space"):
        write_sto(tmp_path / "a.sto", t, ["a\tb", "c", "d"], data)
    with pytest.raises(ValueError, match="white space"):  # opensim.Storage splits labels on spaces
        write_sto(tmp_path / "a.sto", t, ["knee angle", "c", "d"], data)
    with pytest.raises(ValueError, match="time"):
        write_sto(tmp_path / "a.sto", t, ["time", "c", "d"], data)
    assert not (tmp_path / "a.sto").exists()


def test_motion_built_in_memory():
    m = Motion("mem", np.array([0.0]), ["a"], np.array([[1.0]]), False)
    assert m.column("a")[0] == 1.0 and "mem" in m.where


@pytest.mark.opensim
def test_write_sto_is_read_by_opensim(tmp_path, monkeypatch):
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    monkeypatch.chdir(tmp_path)  # opensim.log
    t, cols, data = sample()
    p = write_sto(tmp_path / "x.sto", t, cols, data, name="roundtrip", in_degrees=True)

    table = osim.TimeSeriesTable(str(p))
    assert table.getNumRows() == 7 and list(table.getColumnLabels()) == cols
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    times = table.getIndependentColumn()
    np.testing.assert_array_equal([times[i] for i in range(7)], t)
    np.testing.assert_array_equal(table.getMatrix().to_numpy(), data)

    storage = osim.Storage(str(p))
    assert storage.getSize() == 7 and storage.getName() == "roundtrip" and storage.isInDegrees()
    labels = storage.getColumnLabels()
    assert [labels.get(i) for i in range(labels.getSize())] == ["time", *cols]
    col = osim.ArrayDouble()
    storage.getDataColumn("psoas_r", col)
    np.testing.assert_array_equal([col.get(i) for i in range(7)], data[:, 2])
