"""Regressions of the readers' fuzz targets (tests/fuzz, scripts/fuzz): each input, minimised from a
crasher the fuzzer found (or made by hand beside it, as said), once raised an exception outside
musdisc.errors; each must now give a clean MusdiscError (MalformedFileError, or InputError for a path
the operating system refuses) naming the file."""

from __future__ import annotations

import base64
import struct
from pathlib import Path

import pytest

from musdisc.errors import MalformedFileError
from musdisc.io.loads import read_external_loads
from musdisc.io.mesh.reader import read_mesh
from musdisc.io.nms import read_nms
from musdisc.io.osim.reader import read_osim


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode()


def _vtp(points_array: str, appended: bytes = b"", header: str = "UInt32", compressed: bool = False) -> bytes:
    comp = b' compressor="vtkZLibDataCompressor"' if compressed else b""
    return (
        b'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" '
        + f'header_type="{header}"'.encode()
        + comp
        + b'><PolyData><Piece NumberOfPoints="1" NumberOfPolys="0"><Points>'
        + points_array.encode()
        + b"</Points></Piece></PolyData>"
        + appended
        + b"</VTKFile>\n"
    )


_VTK_HEAD = (
    b"# vtk DataFile Version 3.0\nfuzz\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 10 0 0 0 10 0\n"
)

# (name, file name, content, what the message says)
MESH_CASES = [
    # a negative point count in a cell sent the cell walk backwards (IndexError)
    (
        "vtk-negative-cell-count",
        "m.vtk",
        _VTK_HEAD + b"POLYGONS 2 8\n-300 0 1 2\n3 0 1 2\n",
        "negative point count",
    ),
    # binary data whose byte count is not a whole number of Float64 values (ValueError from frombuffer)
    (
        "vtp-ragged-binary",
        "m.vtp",
        _vtp(
            '<DataArray type="Float64" NumberOfComponents="3" format="binary">'
            + _b64(struct.pack("<I", 5))
            + _b64(b"12345")
            + "</DataArray>"
        ),
        "not a whole number of 8-byte values",
    ),
    # a zlib block count beyond int64 in a UInt64 header (IndexError on the short block header)
    (
        "vtp-uint64-block-count",
        "m.vtp",
        _vtp(
            '<DataArray type="Float64" NumberOfComponents="3" format="binary">'
            + _b64(struct.pack("<Q", 2**64 - 3))
            + "</DataArray>",
            header="UInt64",
            compressed=True,
        ),
        "implausible size",
    ),
    # an AppendedData encoding attribute that is not UTF-8 (UnicodeDecodeError)
    (
        "vtp-appended-encoding-bytes",
        "m.vtp",
        _vtp(
            '<DataArray type="Float64" NumberOfComponents="3" format="appended" offset="0"/>',
            b'<AppendedData encoding="\xc3(">_</AppendedData>',
        ),
        "unknown AppendedData encoding",
    ),
    # an XML declaration naming an unknown encoding (LookupError)
    ("vtp-unknown-encoding", "m.vtp", b'<?xml version="1.0" encoding="UTF-4"?><VTKFile/>', "encoding"),
]


@pytest.mark.parametrize(("name", "file", "content", "says"), MESH_CASES, ids=[c[0] for c in MESH_CASES])
def test_mesh_crashers_are_malformed_file_errors(tmp_path: Path, name, file, content, says):
    p = tmp_path / file
    p.write_bytes(content)
    with pytest.raises(MalformedFileError) as err:
        read_mesh(p, "mm")
    assert str(p) in str(err.value) and says in str(err.value), str(err.value)


def test_vtk_zero_cells_is_a_mesh_without_triangles(tmp_path: Path):
    # a cell section of no cells once raised ValueError (an empty concatenate); a mesh without
    # triangles is read as such, and what needs triangles (mesh_volume) says so
    from musdisc.errors import InputError
    from musdisc.io.mesh.reader import mesh_volume

    p = tmp_path / "m.vtk"
    p.write_bytes(_VTK_HEAD + b"POLYGONS 0 0\n")
    mesh = read_mesh(p, "mm")
    assert mesh.vertices.shape == (3, 3) and mesh.faces.shape[0] == 0
    with pytest.raises(InputError, match="no triangles"):
        mesh_volume(mesh)


@pytest.mark.parametrize("encoding", ["UTF-4", "utf-7"])
def test_xml_declaration_encoding_osim(tmp_path: Path, encoding):
    # UTF-4 is unknown to Python (LookupError), utf-7 is multi-byte for expat (ValueError)
    p = tmp_path / "m.osim"
    p.write_bytes(f'<?xml version="1.0" encoding="{encoding}"?><OpenSimDocument/>'.encode())
    with pytest.raises(MalformedFileError, match="encoding cannot be read") as err:
        read_osim(p)
    assert str(p) in str(err.value)


def test_xml_declaration_encoding_external_loads(tmp_path: Path):
    p = tmp_path / "grf.xml"
    xml = b'<?xml version="1.0" encoding="utf-7"?>\n<OpenSimDocument><ExternalLoads/></OpenSimDocument>'
    p.write_bytes(xml)
    with pytest.raises(MalformedFileError, match="encoding cannot be read"):
        read_external_loads(p, {"bodies": [], "joints": []})


@pytest.mark.parametrize("encoding", ["UTF-4", "utf-7"])
def test_xml_declaration_encoding_nms(tmp_path: Path, encoding):
    p = tmp_path / "d.nms"
    p.write_bytes(f'<?xml version="1.0" encoding="{encoding}"?><MSF/>'.encode())
    with pytest.raises(MalformedFileError, match="encoding"):
        read_nms(p)


def test_deeply_nested_xml_is_refused(tmp_path: Path):
    # made by hand beside the fuzzer (mutation rarely nests thousands deep): 5000 nested elements
    # once overflowed the osim reader's recursive walk of frames (RecursionError)
    p = tmp_path / "deep.osim"
    deep = "<a>" * 5000 + "</a>" * 5000
    p.write_text(f"<OpenSimDocument><Model>{deep}</Model></OpenSimDocument>", encoding="utf-8")
    with pytest.raises(MalformedFileError, match="nested 201 elements deep") as err:
        read_osim(p)
    assert str(p) in str(err.value)


@pytest.mark.parametrize("value", ["[" * 3000 + "]" * 3000, "{b=" * 3000 + "1" + "}" * 3000])
def test_deeply_nested_toml_is_refused(tmp_path: Path, value: str):
    # made by hand beside the fuzzer: tomllib parses nested arrays and inline tables recursively
    # (RecursionError) in a manifest and in a study file
    from musdisc.io import load_dataset
    from musdisc.studies.chapter4 import load_study

    p = tmp_path / "deep.toml"
    p.write_text(f"a = {value}\n", encoding="utf-8")
    for read in (load_dataset, load_study):
        with pytest.raises(MalformedFileError, match="nested too deeply") as err:
            read(p)
        assert str(p) in str(err.value)


def test_vtk_field_without_count(tmp_path: Path):
    # "FIELD" alone on its line: the error message itself indexed the empty word list (IndexError)
    p = tmp_path / "m.vtk"
    p.write_bytes(_VTK_HEAD + b"POLYGONS 1 4\n3 0 1 2\nFIELD\n")
    with pytest.raises(MalformedFileError, match="FIELD: expected 1 numbers") as err:
        read_mesh(p, "mm")
    assert str(p) in str(err.value)


def test_unknown_home_folder_in_a_path(tmp_path: Path):
    # "~user/..." for a user without a home folder: pathlib's expanduser raised RuntimeError, in a
    # manifest's paths and in a study file's
    from musdisc.errors import InputError
    from musdisc.io import load_dataset
    from musdisc.studies.chapter4 import load_study

    user = "~musdisc_no_such_user_4711"
    manifest = tmp_path / "m.toml"
    manifest.write_text(f'[dataset]\nunits = "mm"\n[nms]\nfile = "{user}/x.nms"\n', encoding="utf-8")
    with pytest.raises(InputError, match="home folder is unknown") as err:
        load_dataset(manifest)
    assert user in str(err.value)
    study = tmp_path / "s.toml"
    study.write_text(f'[study]\nmodel = "{user}/m.osim"\n', encoding="utf-8")
    with pytest.raises(InputError, match="home folder is unknown") as err:
        load_study(study)
    assert "[study] model" in str(err.value)


LONG = "n" * 300  # over the 255 bytes per name of most file systems: stat() gives ENAMETOOLONG


def test_external_loads_datafile_name_too_long(tmp_path: Path):
    # the loads target's crasher: a <datafile> name too long for the file system made Path.is_file()
    # raise OSError (ENAMETOOLONG); musdisc.io.paths turns it into an InputError naming the element
    from musdisc.errors import InputError

    p = tmp_path / "grf.xml"
    p.write_text(
        f'<?xml version="1.0"?><OpenSimDocument><ExternalLoads><objects/><datafile>{LONG}.mot'
        "</datafile></ExternalLoads></OpenSimDocument>",
        encoding="utf-8",
    )
    with pytest.raises(InputError, match="too long for the file system") as err:
        read_external_loads(p, {"bodies": [], "joints": []})
    assert f"{p}: <datafile>" in str(err.value) and "shorten the name" in str(err.value)


def _readers():
    from musdisc.io import load_dataset
    from musdisc.io.motion import read_motion
    from musdisc.io.points import read_points_csv
    from musdisc.studies.chapter4 import load_study
    from musdisc.studies.montecarlo import load_montecarlo

    return [
        ("manifest", ".toml", load_dataset, "dataset"),
        ("nms", ".nms", read_nms, "NMSBuilder file"),
        ("study", ".toml", load_study, "study file"),
        ("montecarlo", ".toml", load_montecarlo, "study file"),
        ("points", ".csv", lambda p: read_points_csv(p, "mm"), "points file"),
        ("vtk", ".vtk", lambda p: read_mesh(p, "mm"), "mesh file"),
        ("vtp", ".vtp", lambda p: read_mesh(p, "mm"), "mesh file"),
        ("stl", ".stl", lambda p: read_mesh(p, "mm"), "mesh file"),
        ("osim", ".osim", read_osim, "OpenSim model"),
        ("motion", ".mot", read_motion, "motion file"),
        ("loads", ".xml", lambda p: read_external_loads(p, {"bodies": []}), "external loads file"),
    ]


@pytest.mark.parametrize("reader", [r[0] for r in _readers()])
def test_every_reader_refuses_a_name_too_long(tmp_path: Path, reader: str):
    # found through the loads target; by hand every reader given such a path raised OSError
    from musdisc.errors import InputError

    _, suffix, read, what = next(r for r in _readers() if r[0] == reader)
    p = tmp_path / f"{LONG}{suffix}"
    with pytest.raises(InputError, match="too long for the file system") as err:
        read(p)
    assert str(err.value).startswith(f"{what} {str(p)[:40]}"), str(err.value)  # shown shortened


@pytest.mark.parametrize("reader", [r[0] for r in _readers()])
def test_every_reader_refuses_a_symlink_loop(tmp_path: Path, reader: str):
    # Path.is_file() is False on a loop of links (ELOOP), then reading it raised OSError
    from musdisc.errors import InputError

    _, suffix, read, what = next(r for r in _readers() if r[0] == reader)
    a, b = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
    a.symlink_to(b)
    b.symlink_to(a)
    with pytest.raises(InputError, match="symbolic links on the path form a loop") as err:
        read(a)
    assert str(a) in str(err.value)


def test_nul_character_in_a_manifest_path(tmp_path: Path):
    # a TOML "\u0000" escape in a file name: os.stat raises ValueError (embedded null byte)
    from musdisc.errors import InputError
    from musdisc.io import load_dataset

    manifest = tmp_path / "m.toml"
    manifest.write_text('[dataset]\nunits = "mm"\n[nms]\nfile = "a\\u0000b.nms"\n', encoding="utf-8")
    with pytest.raises(InputError, match="NUL character") as err:
        load_dataset(manifest)
    assert str(manifest) in str(err.value)
