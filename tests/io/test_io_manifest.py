"""The TOML dataset manifest: the LHDL example, a synthetic manifest, and every bad input."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh

from musdisc.errors import (
    InputError,
    MalformedFileError,
    MissingFileError,
    UnitsError,
    UnknownNameError,
)
from musdisc.io import load_dataset, shared_data_dir

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "lhdl_hip.toml"
NMS = shared_data_dir() / "lhdl_hip" / "nmsbuilder" / "_LHDL_hip_r_dataset.nms"
needs_lhdl = pytest.mark.skipif(
    not NMS.is_file(), reason=f"LHDL data not found at {NMS} (set MUSDISC_SHARED_DATA)"
)


# -- the LHDL example --------------------------------------------------------------------------
@needs_lhdl
def test_lhdl_example():
    ds = load_dataset(EXAMPLE)
    assert ds.name == "LHDL right hip" and not ds.synthetic
    assert "Istituto Ortopedico Rizzoli" in ds.licence and "CC BY-NC-SA 2.0 BE" in ds.licence
    assert "Apache-2.0" in ds.licence and "Modenese" in ds.provenance
    names = [m.name for m in ds.muscles]
    assert names == ["gluteus_maximus", "gluteus_medius", "iliacus", "psoas_major"]
    counts = [(len(m.origins), len(m.insertions)) for m in ds.muscles]
    assert counts == [(2, 2), (1, 1), (1, 1), (4, 1)]
    gmax = ds.muscle("gluteus_maximus")
    assert gmax.bundles == ((0, 0, None), (1, 1, None))
    assert [len(a.points) for a in gmax.origins] == [21, 22]
    assert {a.body for a in gmax.origins} == {"pelvis"}
    assert {a.body for a in gmax.insertions} == {"femur"}
    assert gmax.fibre_length_m == pytest.approx(0.1569)
    assert gmax.sarcomere_length_m == pytest.approx(2.71e-6)
    assert gmax.sigma_Pa == pytest.approx(30e4)
    assert "Ward" in gmax.notes
    for m in ds.muscles:
        assert m.volume_m3 is not None and 50e-6 < m.volume_m3 < 1500e-6
        assert 2e-4 < m.pcsa < 60e-4  # m^2: 2-60 cm^2
    for name, via in (
        ("psoas_major", [0.166101, 0.21297, -0.423452]),
        ("iliacus", [0.150421, 0.208639, -0.41599]),
    ):
        m = ds.muscle(name)
        assert len(m.vias) == 1 and m.vias[0].body == "pelvis"
        np.testing.assert_allclose(m.vias[0].points, [via], atol=1e-12)
        assert "OpenSim" in m.notes
    body, hjc = ds.reference_points["HJC"]
    assert body == "femur"
    np.testing.assert_allclose(hjc, [0.143478, 0.243439, -0.4326695])
    assert set(ds.landmarks) == {"HJC", "R_Med_Epi", "R_Lat_Condyle", "Mid_Condyle"}
    bodies = {m.body for m in ds.meshes}
    assert bodies == {"pelvis", "femur", "tibia"} and len(ds.meshes) == 7
    assert ds.source == str(EXAMPLE)


@needs_lhdl
def test_lhdl_example_declared_in_metres(tmp_path: Path):
    # the bone meshes (mm) read as metres are hundreds of metres long
    f = tmp_path / "m.toml"
    f.write_text(EXAMPLE.read_text().replace('units = "mm"\nroot', 'units = "m"\nroot', 1))
    with pytest.raises(UnitsError, match=r"m\.toml: \[\[bodies\]\] 0 \('pelvis'\).*units = \"mm\""):
        load_dataset(f)


@needs_lhdl
def test_lhdl_unknown_cloud_lists_near_matches(tmp_path: Path):
    f = tmp_path / "typo.toml"
    f.write_text(
        EXAMPLE.read_text().replace('"LC_SET_Ori_1_R_M082_Glut_Med"', '"LC_SET_Ori1_R_M082_Glut_Med"')
    )
    with pytest.raises(UnknownNameError) as info:
        load_dataset(f)
    msg = str(info.value)
    assert "typo.toml" in msg and "muscle 'gluteus_medius'" in msg and "origin[0] ('Ori_1')" in msg
    assert "did you mean 'LC_SET_Ori_1_R_M082_Glut_Med'" in msg


# -- a synthetic manifest ----------------------------------------------------------------------
NMS_XML = """<?xml version="1.0"?>
<MSF Version="2.2"><Root Id="-1" Name="root" Type="albaVMERoot"><Children>
<Node Id="1" Name="ref" Type="albaVMELandmarkCloud"><Children>
  <Node Id="2" Name="KJC" Type="albaVMELandmark"><Children/><MatrixVector><Matrix TimeStamp="0">
  1 0 0 0 0 1 0 0 0 0 1 -400 0 0 0 1</Matrix></MatrixVector></Node>
</Children><MatrixVector NumberOfItems="0"/></Node>
<Node Id="3" Name="LC_SET_Ori_1_R_M001_Test" Type="albaVMELandmarkCloud"><Children>
  <Node Id="4" Name="1" Type="albaVMELandmark"><Children/><MatrixVector><Matrix TimeStamp="0">
  1 0 0 10 0 1 0 0 0 0 1 0 0 0 0 1</Matrix></MatrixVector></Node>
  <Node Id="5" Name="2" Type="albaVMELandmark"><Children/><MatrixVector><Matrix TimeStamp="0">
  1 0 0 20 0 1 0 0 0 0 1 0 0 0 0 1</Matrix></MatrixVector></Node>
</Children><MatrixVector NumberOfItems="0"/></Node>
</Children></Root></MSF>
"""


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "t.nms").write_text(NMS_XML)
    (tmp_path / "data" / "ins.csv").write_text("# units: mm\nx,y,z\n0,0,-300\n5,0,-300\n0,5,-301\n")
    trimesh.creation.box(extents=(40.0, 40.0, 40.0)).export(tmp_path / "data" / "cube.stl")
    (tmp_path / "data" / "faces.csv").write_text("0, 2\n")
    return tmp_path


GOOD = """
[dataset]
name = "synthetic"
units = "mm"
root = "data"
synthetic = true
sigma_N_per_cm2 = 25

[nms]
file = "t.nms"

[[bodies]]
name = "pelvis"
meshes = ["cube.stl"]

[[bodies]]
name = "femur"

[reference_points]
KJC = { body = "femur", landmark = "KJC" }
P = { body = "pelvis", point = [1, 2, 3] }
Q = { body = "pelvis", point = [0.1, 0.2, 0.3], units = "m" }

[[muscles]]
name = "a"
pcsa_cm2 = 12.5
sigma_N_per_cm2 = 40
bundles = [[0, 0, 2.0], [1, 0]]
classify = { point_max_extent_mm = 15, line_max_aspect = 0.35, line_rms_tol_mm = 1.0, line_gain = 1.5 }
notes = "test"
  [[muscles.origin]]
  body = "pelvis"
  nms_cloud = "LC_SET_Ori_1_R_M001_Test"
  shape = "line1"
  ordered = true
  [[muscles.origin]]
  name = "patch"
  body = "pelvis"
  mesh_patch = { mesh = "cube.stl", faces = "faces.csv", samples = 50 }
  [[muscles.insertion]]
  body = "femur"
  csv = "ins.csv"

[[muscles]]
name = "b"
volume_cm3 = 100
fibre_length_mm = 50
sarcomere_length_um = 2.7
  [[muscles.origin]]
  body = "pelvis"
  points = [[0.01, 0, 0], [0.02, 0, 0], [0.01, 0.01, 0]]
  units = "m"
  [[muscles.via]]
  body = "pelvis"
  mesh_patch = { mesh = "cube.stl", within_mm = 12, around = [[20, 0, 0]], samples = 30, seed = 7 }
  [[muscles.insertion]]
  body = "femur"
  points = [[0, 0, -300]]

[[muscles]]
name = "c"
volume_mesh = "cube.stl"
fibre_length_cm = 2
  [[muscles.origin]]
  body = "pelvis"
  points = [[0, 0, 0]]
  [[muscles.insertion]]
  body = "femur"
  points = [[0, 0, -300]]
"""


def manifest(folder: Path, text: str = GOOD, name: str = "m.toml") -> Path:
    f = folder / name
    f.write_text(textwrap.dedent(text))
    return f


def test_synthetic_manifest(folder: Path):
    ds = load_dataset(manifest(folder))
    assert ds.name == "synthetic" and ds.synthetic
    a, b, c = ds.muscles
    assert a.pcsa == pytest.approx(12.5e-4) and a.sigma_Pa == pytest.approx(40e4)
    assert a.max_force_N == pytest.approx(12.5 * 40)
    assert a.bundles == ((0, 0, 2.0), (1, 0, None))
    assert a.classify == pytest.approx(
        {"point_max_extent_m": 0.015, "line_max_aspect": 0.35, "line_rms_tol_m": 0.001, "line_gain": 1.5}
    )
    ori, patch = a.origins
    assert ori.name == "Ori_1" and ori.shape == "line1" and ori.ordered
    np.testing.assert_allclose(ori.points, [[0.01, 0, 0], [0.02, 0, 0]])
    assert "LC_SET_Ori_1_R_M001_Test" in ori.source
    # faces 0 and 2 of trimesh's box are one square side: x = -20 mm
    assert patch.points.shape == (50, 3)
    np.testing.assert_allclose(patch.points[:, 0], -0.02)
    assert patch.shape is None and not patch.ordered
    np.testing.assert_allclose(a.insertions[0].points[2], [0, 0.005, -0.301])
    assert b.sigma_Pa == pytest.approx(25e4)
    assert b.pcsa == pytest.approx(100e-6 / 0.05)
    np.testing.assert_allclose(b.origins[0].points[1], [0.02, 0, 0])
    (via,) = b.vias
    assert via.name == "Via_1" and via.points.shape == (30, 3)
    np.testing.assert_allclose(via.points[:, 0], 0.02)  # the face at x = +20 mm
    again = load_dataset(manifest(folder)).muscle("b").vias[0].points
    np.testing.assert_array_equal(via.points, again)  # deterministic
    assert c.volume_m3 == pytest.approx(64e-6)
    assert c.pcsa == pytest.approx(64e-6 / 0.02)
    np.testing.assert_allclose(ds.reference_points["KJC"][1], [0, 0, -0.4])
    np.testing.assert_allclose(ds.reference_points["P"][1], [0.001, 0.002, 0.003])
    np.testing.assert_allclose(ds.reference_points["Q"][1], [0.1, 0.2, 0.3])
    assert set(ds.landmarks) == {"KJC"}
    (cube,) = ds.meshes
    assert cube.body == "pelvis" and np.allclose(cube.vertices.max(0), 0.02)


def test_env_var_in_root(folder: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("MUSDISC_TEST_ROOT", str(folder / "data"))
    f = manifest(folder, GOOD.replace('root = "data"', 'root = "${MUSDISC_TEST_ROOT}"'))
    assert len(load_dataset(f).muscles) == 3
    monkeypatch.delenv("MUSDISC_TEST_ROOT")
    with pytest.raises(InputError, match="MUSDISC_TEST_ROOT.*not set"):
        load_dataset(f)


def test_shared_data_dir_default(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.delenv("MUSDISC_SHARED_DATA", raising=False)
    root = Path(__file__).resolve().parents[2]
    assert shared_data_dir() == (root / ".." / "shared" / "data").resolve()
    monkeypatch.setenv("MUSDISC_SHARED_DATA", "/somewhere/else")
    assert shared_data_dir() == Path("/somewhere/else")


# -- bad inputs --------------------------------------------------------------------------------
def error(folder: Path, text: str, cls: type[Exception] = InputError) -> str:
    with pytest.raises(cls) as info:
        load_dataset(manifest(folder, text))
    msg = str(info.value)
    assert str(folder / "m.toml") in msg, msg
    return msg


def test_missing_manifest(tmp_path: Path):
    with pytest.raises(MissingFileError, match="nope.toml"):
        load_dataset(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="'.yaml'"):
        load_dataset(tmp_path / "x.yaml")


def test_malformed_toml_names_the_line(folder: Path):
    f = manifest(folder, '[dataset]\nunits = "mm"\nname = "x\n')
    with pytest.raises(MalformedFileError, match=r"m\.toml: not valid TOML: .*line 3"):
        load_dataset(f)


def test_units_required(folder: Path):
    msg = error(folder, GOOD.replace('units = "mm"\nroot', "root", 1), UnitsError)
    assert "[dataset]" in msg and "units" in msg and "nothing is guessed" in msg
    msg = error(folder, GOOD.replace('units = "mm"\nroot', 'units = "cm"\nroot', 1), UnitsError)
    assert "'cm'" in msg


@pytest.mark.parametrize(
    ("old", "new", "where", "near"),
    [
        ("[dataset]\n", "[dataset]\nlicense = 'x'\n", "[dataset]", "licence"),
        ("[nms]", "[nmss]", "top level", "nms"),
        ('name = "a"\n', 'name = "a"\npcsa_cm = 3\n', "muscle 'a'", "pcsa_cm2"),
        ('  csv = "ins.csv"', '  cvs = "ins.csv"', "insertion[0] ('Ins_1')", "csv"),
        ("samples = 50", "sample = 50", "mesh_patch", "samples"),
        ("line_gain = 1.5", "line_gains = 1.5", "classify", "line_gain"),
    ],
)
def test_unknown_keys(folder: Path, old: str, new: str, where: str, near: str):
    assert old in GOOD
    msg = error(folder, GOOD.replace(old, new, 1))
    assert "unknown key" in msg and where in msg and f"did you mean {near!r}" in msg
    assert "allowed:" in msg


def test_unknown_cloud_and_landmark(folder: Path):
    msg = error(
        folder,
        GOOD.replace('"LC_SET_Ori_1_R_M001_Test"', '"LC_SET_Ori_1_R_M001_Tset"'),
        UnknownNameError,
    )
    assert "muscle 'a', origin[0] ('Ori_1')" in msg
    assert "did you mean 'LC_SET_Ori_1_R_M001_Test'" in msg
    msg = error(folder, GOOD.replace('landmark = "KJC"', 'landmark = "KJc"'), UnknownNameError)
    assert "reference point 'KJC'" in msg and "did you mean 'KJC'" in msg


def test_undeclared_body(folder: Path):
    msg = error(folder, GOOD.replace('  body = "femur"\n  csv', '  body = "femr"\n  csv'), UnknownNameError)
    assert "insertion[0]" in msg and "did you mean 'femur'" in msg


def test_wrong_units_for_points(folder: Path):
    # inline points in mm, declared as metres
    text = GOOD.replace(
        "[[0.01, 0, 0], [0.02, 0, 0], [0.01, 0.01, 0]]", "[[10, 0, 0], [20, 0, 0], [10, 10, 0]]"
    )
    msg = error(folder, text, UnitsError)
    assert "muscle 'b', origin[0] ('Ori_1')" in msg and 'units = "mm"' in msg
    # a CSV file of mm coordinates in a manifest that says metres (no units comment)
    (folder / "data" / "ins.csv").write_text("0,0,-300\n5,0,-300\n0,5,-301\n")
    text = GOOD.replace('csv = "ins.csv"', 'csv = "ins.csv"\n  units = "m"')
    msg = error(folder, text, UnitsError)
    assert "muscle 'a', insertion[0] ('Ins_1')" in msg and "0.5 m" in msg
    # a single via point in the wrong units is caught by the muscle's extent
    text = GOOD.replace(
        '  points = [[0, 0, -300]]\n\n[[muscles]]\nname = "c"',
        '  points = [[0, 0, -300]]\n  units = "m"\n\n[[muscles]]\nname = "c"',
    )
    msg = error(folder, text, UnitsError)
    assert "muscle 'b'" in msg and "'Ins_1'" in msg


def test_csv_units_comment_disagrees(folder: Path):
    text = GOOD.replace('csv = "ins.csv"', 'csv = "ins.csv"\n  units = "m"')
    msg = error(folder, text, UnitsError)
    assert "muscle 'a', insertion[0] ('Ins_1')" in msg and "ins.csv: line 1" in msg


def test_malformed_csv_names_manifest_muscle_area_and_line(folder: Path):
    (folder / "data" / "ins.csv").write_text("x,y,z\n0,0,-300\n5,0,-300\n0;5;-301\n")
    msg = error(folder, GOOD, MalformedFileError)
    assert "muscle 'a', insertion[0] ('Ins_1')" in msg and "ins.csv: line 4" in msg


def test_missing_files(folder: Path):
    msg = error(folder, GOOD.replace('csv = "ins.csv"', 'csv = "gone.csv"'), MissingFileError)
    assert "muscle 'a', insertion[0]" in msg and "gone.csv" in msg and "root" in msg
    msg = error(folder, GOOD.replace('root = "data"', 'root = "nowhere"'), MissingFileError)
    assert "root folder" in msg
    msg = error(folder, GOOD.replace('file = "t.nms"', 'file = "x.nms"'), MissingFileError)
    assert "[nms]" in msg


def test_malformed_nms_in_manifest(folder: Path):
    (folder / "data" / "t.nms").write_text("<MSF><Root>")
    msg = error(folder, GOOD, MalformedFileError)
    assert "[nms]" in msg and "t.nms: line 1" in msg


def test_open_mesh_for_volume(folder: Path):
    tm = trimesh.creation.box(extents=(40.0, 40.0, 40.0))
    tm.update_faces(np.arange(2, len(tm.faces)))
    tm.export(folder / "data" / "open.stl")
    msg = error(folder, GOOD.replace('volume_mesh = "cube.stl"', 'volume_mesh = "open.stl"'))
    assert "muscle 'c', volume_mesh" in msg and "open.stl" in msg and "4 open edges" in msg


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ('  csv = "ins.csv"', '  csv = "ins.csv"\n  points = [[0, 0, 0]]', "exactly one source"),
        ('  body = "femur"\n  csv = "ins.csv"', '  body = "femur"', "exactly one source"),
        ('shape = "line1"', 'shape = "curve"', "shape must be one of point, line1"),
        ("bundles = [[0, 0, 2.0], [1, 0]]", "bundles = [[0, 1]]", "refers to a missing sub-area"),
        ("bundles = [[0, 0, 2.0], [1, 0]]", "bundles = [[0, 0, -1]]", "weight must be a positive"),
        ("bundles = [[0, 0, 2.0], [1, 0]]", "bundles = [0, 0]", "bundle 0 is 0"),
        ("pcsa_cm2 = 12.5", "pcsa_cm2 = -1", "pcsa_cm2 must be a positive number"),
        ("pcsa_cm2 = 12.5", "pcsa_cm2 = 1\nvolume_cm3 = 3", "either pcsa_cm2 or volume_cm3"),
        ("fibre_length_mm = 50", "fibre_length_mm = 50\nfibre_length_cm = 5", "only one of"),
        ("ordered = true", 'ordered = "yes"', "ordered must be true or false"),
        ('faces = "faces.csv"', "faces = [0, 99]", "face index 99 is out of range"),
        ("within_mm = 12,", "within_mm = 1,", "no face centroid"),
        ("within_mm = 12,", "", "within_mm and around must be given together"),
        ('landmark = "KJC" }', 'landmark = "KJC", point = [0, 0, 0] }', "exactly one of landmark"),
        ('name = "b"', 'name = "a"', "second muscle is called 'a'"),
        ('  [[muscles.insertion]]\n  body = "femur"\n  csv = "ins.csv"\n', "", "no [[muscles.insertion]]"),
        (
            '  nms_cloud = "LC_SET_Ori_1_R_M001_Test"',
            '  nms_cloud = "LC_SET_Ori_1_R_M001_Test"\n  units = "mm"',
            "units is not used with nms_cloud",
        ),
    ],
)
def test_bad_values(folder: Path, old: str, new: str, expect: str):
    assert old in GOOD
    msg = error(folder, GOOD.replace(old, new, 1))
    assert expect in msg, msg


def test_nms_reference_without_nms(folder: Path):
    text = GOOD.replace('[nms]\nfile = "t.nms"\n', "")
    msg = error(folder, text)
    assert "no [nms] file" in msg


def test_muscles_must_be_array_of_tables(folder: Path):
    msg = error(folder, '[dataset]\nunits = "mm"\n[muscles]\nname = "x"\n')
    assert "[[muscles]]" in msg


def test_relative_root_defaults_to_manifest_folder(folder: Path):
    text = GOOD.replace('root = "data"\n', "")
    (folder / "sub").mkdir()
    for name in ("t.nms", "ins.csv", "cube.stl", "faces.csv"):
        (folder / "sub" / name).write_bytes((folder / "data" / name).read_bytes())
    f = folder / "sub" / "m.toml"
    f.write_text(text)
    assert len(load_dataset(f).muscles) == 3
    assert os.path.samefile(f.parent, folder / "sub")


def test_expected_results_file(folder: Path):
    (folder / "data" / "expected.json").write_text('{"a": {"Y": [1, 2, 3]}}')
    text = GOOD.replace("synthetic = true\n", 'synthetic = true\nexpected = "expected.json"\n')
    assert load_dataset(manifest(folder, text)).expected == {"a": {"Y": [1, 2, 3]}}
    (folder / "data" / "expected.json").write_text('{"a": {"Y": [1, 2, 3]}, "zz": {}}')
    msg = error(folder, text)
    assert "[dataset] expected" in msg and "unknown key 'zz'" in msg
    (folder / "data" / "expected.json").write_text('{"a":\n {"Y": [1, 2,, 3]}}')
    msg = error(folder, text, MalformedFileError)
    assert "expected.json: line 2" in msg


def test_repository_synthetic_manifest():
    f = Path(__file__).resolve().parents[2] / "data" / "synthetic" / "synthetic.toml"
    if not f.is_file():
        pytest.skip(f"{f} not generated (run data/make_synthetic.py)")
    ds = load_dataset(f)
    assert ds.synthetic and ds.expected
    for m in ds.muscles:
        assert m.pcsa > 0 and all(a.shape for a in m.origins + m.insertions)
