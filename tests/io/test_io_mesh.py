"""Mesh readers (legacy VTK, VTK XML, trimesh formats), units checks and mesh volume."""

from __future__ import annotations

import base64
import re
import struct
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from musdisc.errors import InputError, MalformedFileError, MissingFileError, UnitsError
from musdisc.io import check_units, mesh_volume, read_mesh, shared_data_dir
from musdisc.io.mesh.reader import edge_defects, sample_surface
from musdisc.model import Mesh

LHDL = shared_data_dir() / "lhdl_hip"
NMS_DIR = LHDL / "nmsbuilder"
NMS = NMS_DIR / "_LHDL_hip_r_dataset.nms"
FEMUR_VTP = LHDL / "opensim" / "geometry" / "LHDL_femur_r.vtp"
needs_lhdl = pytest.mark.skipif(
    not NMS.is_file(), reason=f"LHDL data not found at {NMS} (set MUSDISC_SHARED_DATA)"
)
needs_vtp = pytest.mark.skipif(
    not FEMUR_VTP.is_file(), reason=f"LHDL OpenSim geometry not found at {FEMUR_VTP}"
)
BONES = ("123", "125", "127", "187", "523", "524", "525")
MUSCLES = ("312", "334", "365", "415")


def _nms_surfaces() -> dict[str, tuple[np.ndarray, float | None]]:
    """URL -> (recorded <Bounds> in mm, SURFACE_MASS in mm^3 or None), read independently."""
    out = {}
    for n in ET.parse(NMS).getroot().iter("Node"):
        if n.get("Type") == "albaVMESurface":
            item = n.find("DataVector/VItem")
            mass = None
            for t in n.iter("TItem"):
                if t.get("Name") == "SURFACE_MASS":
                    mass = float(t.find("TItem/TC").text)
            out[item.findtext("URL")] = (np.array(item.findtext("Bounds").split(), float), mass)
    return out


def _header_counts(path: Path) -> tuple[int, int]:
    head = path.read_bytes()
    n_points = int(re.search(rb"\nPOINTS (\d+) ", head).group(1))
    n_polys = int(re.search(rb"\nPOLYGONS (\d+) (\d+)", head).group(1))
    return n_points, n_polys


# -- legacy VTK: the LHDL files ---------------------------------------------------------------
@needs_lhdl
@pytest.mark.parametrize("num", BONES + MUSCLES)
def test_lhdl_legacy_vtk(num: str):
    path = NMS_DIR / f"_LHDL_hip_r_dataset.{num}.vtk"
    mesh = read_mesh(path, "mm")
    n_points, n_polys = _header_counts(path)
    assert mesh.vertices.shape == (n_points, 3) and mesh.vertices.dtype == np.float64
    assert mesh.faces.shape == (n_polys, 3) and mesh.faces.dtype == np.int64  # all triangles
    assert mesh.faces.min() >= 0 and mesh.faces.max() < n_points
    bounds_mm, mass_mm3 = _nms_surfaces()[path.name]
    got = np.ravel(np.column_stack([mesh.vertices.min(0), mesh.vertices.max(0)]))
    # NMSBuilder did not refresh <Bounds> after smoothing iliacus (365) and psoas (415): ~1 mm
    tol = 1.5e-3 if num in ("365", "415") else 1e-9
    np.testing.assert_allclose(got, bounds_mm * 1e-3, rtol=0, atol=tol)
    volume = mesh_volume(mesh)
    if mass_mm3 is not None:  # NMSBuilder's SURFACE_MASS is the enclosed volume
        assert volume == pytest.approx(mass_mm3 * 1e-9, rel=1e-9)
    if num in MUSCLES:
        assert 50e-6 < volume < 1500e-6  # m^3: 50-1500 cm^3 for these hip muscles


@needs_lhdl
def test_lhdl_non_manifold_but_closed_surfaces_are_accepted():
    # the gluteus medius surface has one edge shared by 4 faces (two sheets touching)
    mesh = read_mesh(NMS_DIR / "_LHDL_hip_r_dataset.334.vtk", "mm")
    assert edge_defects(mesh.faces) == (0, 0)
    assert mesh_volume(mesh) > 0


@needs_lhdl
def test_lhdl_mm_file_declared_as_metres():
    with pytest.raises(UnitsError, match=r"123\.vtk.*units = \"mm\""):
        read_mesh(NMS_DIR / "_LHDL_hip_r_dataset.123.vtk", "m")


# -- VTK XML: the LHDL OpenSim geometry (zlib compressed) ------------------------------------
@needs_vtp
@needs_lhdl
def test_lhdl_vtp_femur_matches_the_nms_femur():
    vtp = read_mesh(FEMUR_VTP, "mm")  # OpenSim scales these files by 0.001: they are in mm
    vtk = read_mesh(NMS_DIR / "_LHDL_hip_r_dataset.123.vtk", "mm")
    assert vtp.vertices.shape == (42502, 3) and vtp.faces.shape == (84998, 3)
    bounds_mm, _ = _nms_surfaces()["_LHDL_hip_r_dataset.123.vtk"]
    got = np.ravel(np.column_stack([vtp.vertices.min(0), vtp.vertices.max(0)]))
    np.testing.assert_allclose(got, bounds_mm * 1e-3, rtol=0, atol=1e-9)
    np.testing.assert_allclose(vtp.vertices, vtk.vertices, rtol=0, atol=1e-9)
    assert mesh_volume(vtp) == pytest.approx(mesh_volume(vtk), rel=1e-9)
    with pytest.raises(UnitsError, match="declare units"):
        read_mesh(FEMUR_VTP, "m")


# -- synthetic VTK files ------------------------------------------------------------------------
def box(a=0.01, b=0.02, c=0.03) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(a, b, c))


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def _encode(arr: np.ndarray, order: str, header: str, compress: bool, block: int, joint: bool):
    """One DataArray's bytes as VTK writes them: (header bytes, data bytes)."""
    raw = arr.astype(arr.dtype.newbyteorder(order)).tobytes()
    hdt = np.dtype(order + ("u4" if header == "UInt32" else "u8"))
    if not compress:
        return np.array([len(raw)], hdt).tobytes(), raw
    chunks = [raw[i : i + block] for i in range(0, len(raw), block)]
    comp = [zlib.compress(c) for c in chunks]
    last = len(chunks[-1]) if len(chunks[-1]) < block else 0
    head = np.array([len(chunks), block, last, *map(len, comp)], hdt).tobytes()
    return head, b"".join(comp)


def write_vtp(
    path: Path,
    mesh: trimesh.Trimesh,
    fmt: str = "binary",
    *,
    compress: bool = False,
    header: str = "UInt32",
    order: str = "<",
    encoding: str = "raw",
    block: int = 64,
    joint: bool = False,
    strips: bool = False,
) -> None:
    pts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    arrays: list[tuple[str, str, np.ndarray, int]] = [("Points", "", pts.ravel(), 3)]
    conn, offs = faces.ravel(), np.arange(3, 3 * len(faces) + 1, 3)
    section = "Strips" if strips else "Polys"
    arrays += [(section, "connectivity", conn, 1), (section, "offsets", offs, 1)]
    types = {"f8": "Float64", "i8": "Int64"}
    appended = b""
    body = {}
    for sec, name, arr, ncomp in arrays:
        t = types[arr.dtype.str[1:]]
        attrs = f'type="{t}" Name="{name}" NumberOfComponents="{ncomp}"'
        if fmt == "ascii":
            text = " ".join(repr(x) for x in arr.tolist())
            body.setdefault(sec, []).append(f'<DataArray {attrs} format="ascii">{text}</DataArray>')
            continue
        head, data = _encode(arr, order, header, compress, block, joint)
        if fmt == "binary":
            text = _b64(head + data) if joint else _b64(head) + _b64(data)
            body.setdefault(sec, []).append(f'<DataArray {attrs} format="binary">{text}</DataArray>')
        else:
            off = len(appended)
            chunk = (head + data) if encoding == "raw" else (_b64(head) + _b64(data)).encode()
            appended += chunk
            body.setdefault(sec, []).append(f'<DataArray {attrs} format="appended" offset="{off}"/>')
    comp = ' compressor="vtkZLibDataCompressor"' if compress else ""
    bo = "LittleEndian" if order == "<" else "BigEndian"
    n_strips = len(faces) if strips else 0
    xml = (
        f'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" byte_order="{bo}" '
        f'header_type="{header}"{comp}>\n<PolyData>\n<Piece NumberOfPoints="{len(pts)}" '
        f'NumberOfPolys="{len(faces) - n_strips}" NumberOfStrips="{n_strips}">\n'
        + "".join(f"<{sec}>\n{''.join(v)}\n</{sec}>\n" for sec, v in body.items())
        + "</Piece>\n</PolyData>\n"
    )
    data = xml.encode()
    if fmt == "appended":
        data += f'<AppendedData encoding="{encoding}">\n_'.encode() + appended
        data += b"\n</AppendedData>\n"
    data += b"</VTKFile>\n"
    path.write_bytes(data)


VTP_VARIANTS = {
    "ascii": dict(fmt="ascii"),
    "binary": dict(fmt="binary"),
    "binary-joint-base64": dict(fmt="binary", joint=True),
    "binary-uint64": dict(fmt="binary", header="UInt64"),
    "binary-bigendian": dict(fmt="binary", order=">"),
    "zlib": dict(fmt="binary", compress=True),
    "zlib-uint64-1block": dict(fmt="binary", compress=True, header="UInt64", block=1 << 16),
    "zlib-joint": dict(fmt="binary", compress=True, joint=True),
    "appended-raw": dict(fmt="appended"),
    "appended-raw-zlib": dict(fmt="appended", compress=True),
    "appended-base64-zlib": dict(fmt="appended", compress=True, encoding="base64"),
    "appended-base64": dict(fmt="appended", encoding="base64", header="UInt64"),
}


@pytest.mark.parametrize("variant", sorted(VTP_VARIANTS))
def test_vtp_variants(tmp_path: Path, variant: str):
    ref = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    path = tmp_path / f"{variant}.vtp"
    write_vtp(path, ref, **VTP_VARIANTS[variant])
    mesh = read_mesh(path, "m")
    np.testing.assert_array_equal(mesh.vertices, ref.vertices)
    np.testing.assert_array_equal(mesh.faces, ref.faces)
    assert mesh_volume(mesh) == pytest.approx(ref.volume, rel=1e-12)


def test_vtp_strips_are_triangulated(tmp_path: Path):
    # a strip of 3 points is one triangle, so faces written as strips come back unchanged
    ref = box()
    write_vtp(tmp_path / "s.vtp", ref, strips=True)
    mesh = read_mesh(tmp_path / "s.vtp", "m")
    np.testing.assert_array_equal(mesh.faces, ref.faces)


def test_vtp_errors(tmp_path: Path):
    f = tmp_path / "bad.vtp"
    f.write_text('<?xml version="1.0"?>\n<VTKFile type="PolyData">\n<PolyData>\n</VTKFile>\n')
    with pytest.raises(MalformedFileError, match=r"bad\.vtp: line 4"):
        read_mesh(f, "m")
    f.write_text('<VTKFile type="UnstructuredGrid"><UnstructuredGrid/></VTKFile>')
    with pytest.raises(MalformedFileError, match="PolyData"):
        read_mesh(f, "m")
    write_vtp(f, box(), compress=True)
    f.write_bytes(f.read_bytes().replace(b"vtkZLibDataCompressor", b"vtkLZ4DataCompressor"))
    with pytest.raises(MalformedFileError, match="not supported"):
        read_mesh(f, "m")


ASCII_BOX = """# vtk DataFile Version 3.0
box 10 x 20 x 30 mm, quads

ASCII
DATASET POLYDATA
FIELD FieldData 1
TIME 1 1 double
0.0
POINTS 8 float
0 0 0  10 0 0  10 20 0  0 20 0
0 0 30  10 0 30  10 20 30  0 20 30
VERTICES 1 2
1 0
POLYGONS 6 30
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 2 3 7 6
4 1 2 6 5
4 3 0 4 7
POINT_DATA 8
SCALARS s float 1
LOOKUP_TABLE default
0 1 2 3 4 5 6 7
"""


def test_legacy_ascii_quads(tmp_path: Path):
    f = tmp_path / "box.vtk"
    f.write_text(ASCII_BOX)
    mesh = read_mesh(f, "mm")
    assert mesh.vertices.shape == (8, 3) and mesh.faces.shape == (12, 3)
    np.testing.assert_allclose(mesh.vertices.max(0), [0.01, 0.02, 0.03])
    assert mesh_volume(mesh) == pytest.approx(6e-6)
    assert mesh.name == "box" and mesh.source == str(f)


def test_legacy_version5_offsets_and_strips(tmp_path: Path):
    text = """# vtk DataFile Version 5.1
strip
ASCII
DATASET POLYDATA
POINTS 5 double
0 0 0 1 0 0 0 1 0 1 1 0 0 2 0
METADATA
INFORMATION 0

TRIANGLE_STRIPS 2 5
OFFSETS vtktypeint64
0 5
CONNECTIVITY vtktypeint64
0 1 2 3 4
"""
    f = tmp_path / "strip.vtk"
    f.write_text(text)
    mesh = read_mesh(f, "m", check=False)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [2, 1, 3], [2, 3, 4]])
    # consistent orientation: all normals along +z
    v = mesh.vertices
    n = np.cross(v[mesh.faces[:, 1]] - v[mesh.faces[:, 0]], v[mesh.faces[:, 2]] - v[mesh.faces[:, 0]])
    assert np.all(n[:, 2] > 0)


def _binary_vtk(points: np.ndarray, faces: np.ndarray, dtype: str = "double") -> bytes:
    fmt = ">d" if dtype == "double" else ">f"
    out = b"# vtk DataFile Version 3.0\nbinary\nBINARY\nDATASET POLYDATA\n"
    out += f"POINTS {len(points)} {dtype}\n".encode()
    out += b"".join(struct.pack(fmt, x) for x in points.ravel())
    out += f"\nPOLYGONS {len(faces)} {4 * len(faces)}\n".encode()
    cells = np.column_stack([np.full(len(faces), 3), faces]).astype(">i4")
    return out + cells.tobytes() + b"\nCELL_DATA 12\n"


@pytest.mark.parametrize("dtype", ["double", "float"])
def test_legacy_binary(tmp_path: Path, dtype: str):
    ref = box(10.0, 20.0, 30.0)
    f = tmp_path / "b.vtk"
    f.write_bytes(_binary_vtk(np.asarray(ref.vertices), np.asarray(ref.faces), dtype))
    mesh = read_mesh(f, "mm")
    np.testing.assert_allclose(mesh.vertices, ref.vertices * 1e-3)
    np.testing.assert_array_equal(mesh.faces, ref.faces)
    assert mesh_volume(mesh) == pytest.approx(6000e-9)


def test_legacy_errors(tmp_path: Path):
    f = tmp_path / "x.vtk"
    f.write_text("solid x\n")
    with pytest.raises(MalformedFileError, match="vtk DataFile Version"):
        read_mesh(f, "m")
    f.write_text(ASCII_BOX.replace("DATASET POLYDATA", "DATASET UNSTRUCTURED_GRID"))
    with pytest.raises(MalformedFileError, match="POLYDATA"):
        read_mesh(f, "mm")
    f.write_text(ASCII_BOX.replace("10 20 30  0 20 30", "10 20 x  0 20 30"))
    with pytest.raises(MalformedFileError, match=r"x\.vtk: lines? \d+"):
        read_mesh(f, "mm")
    f.write_text(ASCII_BOX.replace("4 3 0 4 7", "4 3 0 4 9"))
    with pytest.raises(MalformedFileError, match="only 8 points"):
        read_mesh(f, "mm")
    ref = box()
    f.write_bytes(_binary_vtk(np.asarray(ref.vertices), np.asarray(ref.faces))[:300])
    with pytest.raises(MalformedFileError, match="truncated"):
        read_mesh(f, "m")


def test_missing_and_unknown_format(tmp_path: Path):
    with pytest.raises(MissingFileError, match="nope.vtk"):
        read_mesh(tmp_path / "nope.vtk", "mm")
    (tmp_path / "a.xyz").write_text("")
    with pytest.raises(InputError, match="unknown mesh format"):
        read_mesh(tmp_path / "a.xyz", "mm")
    (tmp_path / "a.stl").write_text("not an stl at all")
    with pytest.raises(MalformedFileError, match=r"a\.stl"):
        read_mesh(tmp_path / "a.stl", "mm")
    with pytest.raises(UnitsError, match="unknown units 'cm'"):
        read_mesh(tmp_path / "a.stl", "cm")


# -- trimesh formats ---------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".stl", ".ply", ".obj"])
def test_trimesh_round_trip(tmp_path: Path, suffix: str):
    ref = trimesh.creation.icosphere(subdivisions=2, radius=40.0)  # mm
    f = tmp_path / f"sphere{suffix}"
    ref.export(f)
    mesh = read_mesh(f, "mm", body="femur")
    assert mesh.body == "femur" and mesh.name == "sphere"
    assert len(mesh.vertices) == len(ref.vertices) and len(mesh.faces) == len(ref.faces)
    dist, _ = cKDTree(np.asarray(ref.vertices) * 1e-3).query(mesh.vertices)
    assert dist.max() < 1e-8  # metres (STL stores float32)
    assert mesh_volume(mesh) == pytest.approx(ref.volume * 1e-9, rel=1e-5)


# -- volume ------------------------------------------------------------------------------------
def _mesh(tm: trimesh.Trimesh, name: str = "analytic") -> Mesh:
    return Mesh(name, np.asarray(tm.vertices, float), np.asarray(tm.faces, np.int64))


def test_volume_box_and_sphere():
    assert mesh_volume(_mesh(box(0.01, 0.02, 0.03))) == pytest.approx(6e-6, rel=1e-12)
    r = 0.05
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    v = mesh_volume(_mesh(sphere))
    assert v == pytest.approx(sphere.volume, rel=1e-12)
    assert v == pytest.approx(4 / 3 * np.pi * r**3, rel=2e-3)  # inscribed polyhedron
    assert v < 4 / 3 * np.pi * r**3


def test_volume_ignores_orientation_and_position():
    b = _mesh(box())
    flipped = Mesh("f", b.vertices + [5.0, -3.0, 2.0], b.faces[:, ::-1].copy())
    assert mesh_volume(flipped) == pytest.approx(6e-6, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    st.tuples(*[st.floats(0.001, 0.5)] * 3),
    st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1),
)
def test_volume_of_moved_boxes(extents, offset, quat):
    q = np.asarray(quat) / np.linalg.norm(quat)
    tm = box(*extents)
    tm.apply_transform(trimesh.transformations.quaternion_matrix(q))
    tm.apply_translation(offset)
    assert mesh_volume(_mesh(tm)) == pytest.approx(np.prod(extents), rel=1e-9)


def test_open_mesh_volume_is_an_error(tmp_path: Path):
    tm = box(10.0, 20.0, 30.0)
    tm.update_faces(np.arange(1, len(tm.faces)))  # remove one triangle -> 3 open edges
    f = tmp_path / "open.stl"
    tm.export(f)
    mesh = read_mesh(f, "mm")
    assert edge_defects(mesh.faces) == (3, 0)
    with pytest.raises(InputError, match=r"open\.stl: the mesh is not closed: 3 open edges"):
        mesh_volume(mesh)


def test_misoriented_mesh_volume_is_an_error():
    b = _mesh(box())
    faces = b.faces.copy()
    faces[0] = faces[0, ::-1]
    with pytest.raises(InputError, match="not consistently oriented"):
        mesh_volume(Mesh("m", b.vertices, faces, source="m.vtk"))


def test_check_units():
    pts = np.array([[0.0, 0, 0], [400.0, 0, 0]])
    with pytest.raises(UnitsError, match=r"femur\.stl.*400 m.*units = \"mm\""):
        check_units(pts, "femur.stl", "m")
    with pytest.raises(UnitsError, match=r"0\.0004 m.*units = \"m\""):
        check_units(pts * 1e-6, "x.stl", "mm")
    check_units(pts * 1e-3, "ok.stl", "mm")


def test_sample_surface_is_uniform_and_deterministic():
    b = _mesh(box(1.0, 1.0, 1.0))
    top = np.flatnonzero(np.isclose(b.vertices[b.faces].mean(axis=1)[:, 2], 0.5))
    assert len(top) == 2
    p1 = sample_surface(b, top, 400, seed=3)
    p2 = sample_surface(b, top, 400, seed=3)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_allclose(p1[:, 2], 0.5)
    assert np.all(np.abs(p1[:, :2]) <= 0.5 + 1e-12)
    assert len(np.unique(p1, axis=0)) == 400
    # stratified: each quadrant of the square gets about a quarter of the points
    counts = np.histogram2d(p1[:, 0], p1[:, 1], bins=2, range=[[-0.5, 0.5], [-0.5, 0.5]])[0]
    assert counts.min() > 70
