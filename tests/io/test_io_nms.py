"""NMSBuilder .nms reader: the real LHDL file and small synthetic files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from musdisc.errors import InputError, MalformedFileError, MissingFileError, UnknownNameError
from musdisc.io import load_dataset, read_nms, shared_data_dir
from musdisc.io.mesh.reader import mesh_volume

NMS = shared_data_dir() / "lhdl_hip" / "nmsbuilder" / "_LHDL_hip_r_dataset.nms"
needs_lhdl = pytest.mark.skipif(
    not NMS.is_file(), reason=f"LHDL data not found at {NMS} (set MUSDISC_SHARED_DATA)"
)

LHDL_CLOUDS = {
    "BL_R_Thigh_Ref_system": 4,
    "LC_SET_Ori_1_R_M081_Glut_Max": 21,
    "LC_SET_Ori_2_R_M081_Glut_Max": 22,
    "LC_SET_Ins_1_R_M081_Glut_Max": 11,
    "LC_SET_Ins_2_R_M081_Glut_Max": 6,
    "LC_SET_Ori_1_R_M082_Glut_Med": 38,
    "LC_SET_Ins_1_R_M082_Glut_Med": 17,
    "LC_SET_Ori_1_R_M091_Iliacus": 40,
    "LC_SET_Ins_1_R_M091_Iliacus": 7,
    "LC_SET_Ori_1_R_M090_Psoas_maj": 5,
    "LC_SET_Ori_2_R_M090_Psoas_maj": 7,
    "LC_SET_Ori_3_R_M090_Psoas_maj": 8,
    "LC_SET_Ori_4_R_M090_Psoas_maj": 6,
    "LC_SET_Ins_1_R_M090_Psoas_maj": 7,
}


# -- synthetic files ---------------------------------------------------------------------------
def _matrix(m: np.ndarray | None) -> str:
    if m is None:
        return '<MatrixVector NumberOfItems="0" />'
    rows = "\n".join(" ".join(repr(float(x)) for x in row) for row in np.asarray(m))
    return f'<MatrixVector NumberOfItems="1"><Matrix TimeStamp="0">{rows}\n</Matrix></MatrixVector>'


def node(nid, name, vtype, matrix=None, children="", extra="") -> str:
    return (
        f'<Node Crypting="0" Id="{nid}" Name="{name}" Type="{vtype}"><Attributes '
        f'NumberOfItems="0"/>{extra}<Children NumberOfItems="0">{children}</Children>'
        f"{_matrix(matrix)}</Node>"
    )


def surface(nid, name, url, matrix=None) -> str:
    data = (
        '<DataVector ItemTypeName="albaVMEItemVTK" NumberOfItems="1"><VItem Type="albaVMEItemVTK">'
        f"<URL>{url}</URL><Id>{nid}</Id><DataType>vtkPolyData</DataType><TimeStamp>0</TimeStamp>"
        "</VItem></DataVector>"
    )
    return node(nid, name, "albaVMESurface", matrix, extra=data)


def msf(children: str) -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>\n<MSF Version="2.2">\n'
        '<Root Crypting="0" Id="-1" Name="root" Type="albaVMERoot">\n'
        f'<Children NumberOfItems="1">\n{children}\n</Children>\n'
        '<Transform TimeStamp="0">1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</Transform>\n</Root>\n</MSF>\n'
    )


def translation(x, y, z) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def landmark(nid, name, x, y, z) -> str:
    return node(nid, name, "albaVMELandmark", translation(x, y, z))


def cloud(nid, name, pts, matrix=None) -> str:
    lms = "".join(landmark(nid * 100 + i, str(i + 1), *p) for i, p in enumerate(pts))
    return node(nid, name, "albaVMELandmarkCloud", matrix, children=lms)


BOX_VTK = """# vtk DataFile Version 3.0
box 10 x 20 x 30 mm
ASCII
DATASET POLYDATA
POINTS 8 float
0 0 0  10 0 0  10 20 0  0 20 0
0 0 30  10 0 30  10 20 30  0 20 30
POLYGONS 6 30
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 2 3 7 6
4 1 2 6 5
4 3 0 4 7
"""


# -- the real file -----------------------------------------------------------------------------
@needs_lhdl
def test_lhdl_clouds_and_landmarks():
    nms = read_nms(NMS)
    assert {k: len(c.points) for k, c in nms.clouds.items()} == LHDL_CLOUDS
    for c in nms.clouds.values():
        assert c.points.shape == (len(c.names), 3) and c.points.dtype == np.float64
    hjc = nms.landmark("HJC")
    np.testing.assert_allclose(hjc, [0.143478, 0.243439, -0.4326695], rtol=0, atol=1e-12)
    ref = nms.clouds["BL_R_Thigh_Ref_system"]
    assert set(ref.names) == {"HJC", "R_Med_Epi", "R_Lat_Condyle", "Mid_Condyle"}
    np.testing.assert_allclose(nms.landmark("BL_R_Thigh_Ref_system/HJC"), hjc)
    np.testing.assert_allclose(
        nms.landmark("R_Med_Epi"), [0.1631337432861328, 0.2798137512207031, -0.8305016479492188]
    )
    # numbered members of attachment clouds are reachable only through their cloud
    assert "40" not in nms.landmarks
    assert "LC_SET_Ori_1_R_M091_Iliacus/40" in nms.landmarks
    # all points in metres: the whole leg is within 1.5 m of the CT origin
    allpts = np.concatenate([c.points for c in nms.clouds.values()])
    assert np.abs(allpts).max() < 1.5


@needs_lhdl
def test_lhdl_groups_and_surfaces():
    nms = read_nms(NMS)
    assert nms.clouds["LC_SET_Ori_1_R_M081_Glut_Max"].group == "R_Muscles/R_Glut_Max"
    assert nms.groups["S032_R_M081_Gluteus-maximus-smooth"] == "R_Muscles/R_Glut_Max"
    assert nms.groups["BL_R_Thigh_Ref_system"] == "Right_Leg/R_thigh"
    assert nms.groups["HJC"] == "Right_Leg/R_thigh/BL_R_Thigh_Ref_system"
    assert len(nms.surfaces) == 11
    femur = nms.surface("S032_R_B000_CTA_Femur")
    assert femur.path.name == "_LHDL_hip_r_dataset.123.vtk" and femur.path.is_file()
    assert femur.group == "Right_Leg/R_thigh"
    np.testing.assert_allclose(femur.matrix, np.eye(4))
    assert femur.bounds_m is not None
    np.testing.assert_allclose(femur.bounds_m[:2], [0.07938030242919922, 0.1675010070800781])
    # NMSBuilder's SURFACE_MASS tag is the enclosed volume (mm^3)
    assert femur.volume_m3 == pytest.approx(530204.5903027169e-9)
    for s in nms.surfaces.values():
        assert s.path.is_file()


@needs_lhdl
def test_lhdl_unknown_names_suggest_near_matches():
    nms = read_nms(NMS)
    with pytest.raises(UnknownNameError, match="did you mean 'LC_SET_Ori_1_R_M081_Glut_Max'"):
        nms.cloud("LC_SET_Ori_1_R_M081_Glut_Mx")
    with pytest.raises(UnknownNameError, match="'HJC'"):
        nms.landmark("HJc")
    with pytest.raises(UnknownNameError, match="no surface"):
        nms.surface("femur")


@needs_lhdl
def test_lhdl_load_dataset_by_naming_convention():
    ds = load_dataset(NMS)
    names = [m.name for m in ds.muscles]
    assert names == ["R_M081_Glut_Max", "R_M082_Glut_Med", "R_M091_Iliacus", "R_M090_Psoas_maj"]
    counts = [(len(m.origins), len(m.insertions)) for m in ds.muscles]
    assert counts == [(2, 2), (1, 1), (1, 1), (4, 1)]
    gmax = ds.muscle("R_M081_Glut_Max")
    assert [a.name for a in gmax.origins] == ["Ori_1", "Ori_2"]
    assert {a.body for a in gmax.origins} == {"origin"}
    assert {a.body for a in gmax.insertions} == {"insertion"}
    assert len(gmax.origins[0].points) == 21
    assert "LC_SET_Ori_1_R_M081_Glut_Max" in gmax.origins[0].source
    for m in ds.muscles:
        # volume from the muscle surface of the group: a few hundred cm^3
        assert m.volume_m3 is not None and 50e-6 < m.volume_m3 < 1500e-6, m.name
        with pytest.raises(InputError, match="no PCSA"):
            _ = m.pcsa
    assert len(ds.meshes) == 11
    assert set(ds.landmarks) == {"HJC", "R_Med_Epi", "R_Lat_Condyle", "Mid_Condyle"}
    femur = next(m for m in ds.meshes if m.name == "S032_R_B000_CTA_Femur")
    assert femur.body == "R_thigh"
    assert np.linalg.norm(femur.vertices.max(0) - femur.vertices.min(0)) < 1.0  # metres


# -- synthetic files ---------------------------------------------------------------------------
def test_transforms_compose_from_the_root(tmp_path: Path):
    rz = np.array([[0.0, -1, 0, 10], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])  # 90 deg about z
    xml = msf(
        node(
            1,
            "G",
            "albaVMEGroup",
            rz,
            children=cloud(2, "C", [(1, 2, 3)], translation(0, 5, 0))
            + landmark(3, "L", 1, 0, 0)
            + node(4, "E", "albaVMEGroup", None, children=landmark(5, "M", 0, 0, 7)),
        )
    )
    f = tmp_path / "t.nms"
    f.write_text(xml)
    nms = read_nms(f)
    # cloud point: rz @ (translate(0,5,0) @ (1,2,3)) = rz @ (1,7,3) = (-7+10, 1, 3) mm
    np.testing.assert_allclose(nms.clouds["C"].points, [[0.003, 0.001, 0.003]], atol=1e-15)
    np.testing.assert_allclose(nms.landmark("L"), [0.010, 0.001, 0.0], atol=1e-15)
    # an empty MatrixVector is the identity
    np.testing.assert_allclose(nms.landmark("M"), [0.010, 0.0, 0.007], atol=1e-15)
    assert nms.groups["M"] == "G/E"
    assert nms.clouds["C"].group == "G"
    assert nms.landmark("C/1") is not None and "1" in nms.landmarks  # unique, not LC_SET_


def test_surface_transform_and_dataset(tmp_path: Path):
    (tmp_path / "box.vtk").write_text(BOX_VTK)
    group = node(
        1,
        "R_Muscles",
        "albaVMEGroup",
        children=node(
            2,
            "R_Test",
            "albaVMEGroup",
            translation(100, 0, 0),
            children=cloud(3, "LC_SET_Ori_1_R_M001_Test", [(0, 0, 0), (5, 0, 0), (0, 5, 0)])
            + cloud(4, "LC_SET_Ins_1_R_M001_Test", [(0, 0, 100), (5, 0, 100)])
            + cloud(5, "LC_SET_Ins_2_R_M001_Test", [(0, 0, 120)])
            + surface(6, "R_Test_surface", "box.vtk"),
        ),
    )
    f = tmp_path / "t.nms"
    f.write_text(msf(group))
    nms = read_nms(f)
    mesh = nms.read_surface("R_Test_surface")
    np.testing.assert_allclose(mesh.vertices.min(0), [0.1, 0, 0])
    np.testing.assert_allclose(mesh.vertices.max(0), [0.11, 0.02, 0.03])
    ds = load_dataset(f)
    (m,) = ds.muscles
    assert m.name == "R_M001_Test"
    assert [a.name for a in m.insertions] == ["Ins_1", "Ins_2"]
    np.testing.assert_allclose(m.origins[0].points[1], [0.105, 0, 0])
    assert m.volume_m3 == pytest.approx(10 * 20 * 30 * 1e-9)
    assert m.volume_m3 == pytest.approx(mesh_volume(mesh))


def test_no_attachment_clouds_is_an_error(tmp_path: Path):
    f = tmp_path / "t.nms"
    f.write_text(msf(cloud(1, "some_cloud", [(0, 0, 0)])))
    with pytest.raises(InputError, match="LC_SET_Ori_<k>_<muscle>"):
        load_dataset(f)
    f.write_text(msf(cloud(1, "LC_SET_Ori_1_X", [(0, 0, 0)])))
    with pytest.raises(InputError, match="'X' has no insertion"):
        load_dataset(f)


def test_missing_file(tmp_path: Path):
    with pytest.raises(MissingFileError, match="nope.nms"):
        read_nms(tmp_path / "nope.nms")
    with pytest.raises(MissingFileError, match="nope.nms"):
        load_dataset(tmp_path / "nope.nms")


def test_malformed_xml_names_the_line(tmp_path: Path):
    f = tmp_path / "bad.nms"
    text = msf(landmark(1, "L", 1, 2, 3)).replace("</Children>\n<Transform", "\n<Transform", 1)
    f.write_text(text)
    with pytest.raises(MalformedFileError, match=r"bad\.nms: line \d+, column \d+"):
        read_nms(f)


def test_not_an_msf_file(tmp_path: Path):
    f = tmp_path / "x.nms"
    f.write_text("<?xml version='1.0'?><VTKFile/>")
    with pytest.raises(MalformedFileError, match="expected <MSF>"):
        read_nms(f)


def test_bad_matrix(tmp_path: Path):
    f = tmp_path / "x.nms"
    bad = node(1, "L", "albaVMELandmark").replace(
        '<MatrixVector NumberOfItems="0" />',
        '<MatrixVector NumberOfItems="1"><Matrix TimeStamp="0">1 0 0 0 1</Matrix></MatrixVector>',
    )
    f.write_text(msf(bad))
    with pytest.raises(MalformedFileError, match="node 'L'.*16 finite numbers"):
        read_nms(f)
