"""Fuzz targets: one per reader, each with its seeds and the reading call.

A target writes its seeds (made at run time from the repository's examples and data/synthetic,
and from trimmed copies of small shared-data files: nothing from the shared data is committed)
into a seed folder, prepares a work folder (the files a fuzzed input may refer to: the synthetic
CSVs beside a manifest, a trimmed motion beside an ExternalLoads file, a small stand-in of the
shared-data folder for ``${MUSDISC_SHARED_DATA}``), and reads one input from a file in that
folder. The runner (``run.py``) counts any exception other than a :class:`musdisc.errors.MusdiscError`
as a crash.

Import this module only after ``atheris.instrument_imports()`` has imported musdisc (run.py does).
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import struct
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
SYNTHETIC = ROOT / "data" / "synthetic"


def shared() -> Path:
    return Path(os.environ.get("MUSDISC_SHARED_DATA") or ROOT.parent / "shared" / "data")


def _test_module(rel: str) -> ModuleType:
    """A test module of the repository by path (its fixtures' data: HAND_MODEL, write_vtp)."""
    path = ROOT / "tests" / rel
    import sys

    if str(ROOT / "tests") not in sys.path:  # the test modules import the oracles by name
        sys.path.insert(0, str(ROOT / "tests"))
    spec = importlib.util.spec_from_file_location(f"_fuzz_seed_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ----------------------------------------------------------------------------- trimming helpers


def trim_motion(src: Path, rows: int = 12, step: int = 1) -> bytes:
    """A motion file's header and labels with ``rows`` data rows (every ``step``-th), nRows fixed."""
    lines = src.read_text(encoding="utf-8", errors="replace").splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    data = [line for line in lines[end + 2 :] if line.strip()][::step][:rows]
    head = [re.sub(r"^(\s*nRows\s*=\s*)\d+", rf"\g<1>{len(data)}", h) for h in lines[: end + 2]]
    head = [re.sub(r"^(\s*datarows\s+)\d+", rf"\g<1>{len(data)}", h) for h in head]
    return ("\n".join(head + data) + "\n").encode()


def trim_osim(src: Path, keep: int = 3) -> bytes:
    """An OpenSim model with only its first ``keep`` forces (the muscles make most of its size)."""
    try:
        tree = ET.parse(src)
    except ET.ParseError:  # OpenSim (and musdisc.io._xml) reads some files ElementTree refuses: keep whole
        return src.read_bytes()
    for objects in tree.getroot().iterfind(".//ForceSet/objects"):
        for child in list(objects)[keep:]:
            objects.remove(child)
    _strip_blank_text(tree.getroot())
    return b'<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(tree.getroot())


def _strip_blank_text(root: ET.Element) -> None:
    """Drop the indentation (whitespace-only text and tails): the readers ignore it, and it is a
    third of a model's bytes, which every execution parses and libFuzzer mutates in vain."""
    for e in root.iter():
        e.tail = None if e.tail is None or not e.tail.strip() else e.tail
        e.text = None if e.text is None or not e.text.strip() else e.text


def trim_nms(src: Path, landmarks: int = 5) -> bytes:
    """An NMSBuilder file whose landmark clouds keep their first ``landmarks`` landmarks."""
    tree = ET.parse(src)
    for node in tree.getroot().iter("Node"):
        if node.get("Type") != "albaVMELandmarkCloud":
            continue
        for children in node.iter("Children"):
            kids = [k for k in children if k.tag == "Node" and k.get("Type") == "albaVMELandmark"]
            for k in kids[landmarks:]:
                children.remove(k)
    for attributes in tree.getroot().iter("Attributes"):  # the editing history: most of the file
        for item in [i for i in attributes if i.get("Type") == "albaAttributeTraceability"]:
            attributes.remove(item)
    _strip_blank_text(tree.getroot())
    return b'<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>' + ET.tostring(tree.getroot())


def legacy_vtk(vertices, faces, *, binary: bool, comment: str = "musdisc fuzz seed") -> bytes:
    """A legacy VTK PolyData file (POINTS float, POLYGONS), BINARY big-endian or ASCII."""
    n, m = len(vertices), len(faces)
    head = f"# vtk DataFile Version 3.0\n{comment}\n{'BINARY' if binary else 'ASCII'}\nDATASET POLYDATA\n"
    out = head.encode() + f"POINTS {n} float\n".encode()
    flat = [float(x) for v in vertices for x in v]
    cells = [int(x) for f in faces for x in (3, *f)]
    if binary:
        out += struct.pack(f">{len(flat)}f", *flat) + b"\n"
        out += f"POLYGONS {m} {4 * m}\n".encode() + struct.pack(f">{len(cells)}i", *cells) + b"\n"
    else:
        out += "\n".join(" ".join(f"{x:.6g}" for x in v) for v in vertices).encode() + b"\n"
        out += f"POLYGONS {m} {4 * m}\n".encode()
        out += "\n".join(" ".join(map(str, (3, *f))) for f in faces).encode() + b"\n"
    return out


def small_sphere(radius_mm: float = 30.0, subdivisions: int = 1):
    import trimesh

    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm)


def real_vtk_patch(src: Path, n_faces: int = 40) -> tuple[Any, Any]:
    """The first faces of a real mesh (vertices re-indexed), in its own units."""
    import numpy as np

    from musdisc.io.mesh.reader import read_mesh_arrays

    v, f = read_mesh_arrays(src)
    f = f[:n_faces]
    used, inv = np.unique(f.ravel(), return_inverse=True)
    return v[used], inv.reshape(f.shape)


# ----------------------------------------------------------------------------- targets


@dataclass
class Target:
    """name, the fuzzed file's suffix, the seeds (file name -> bytes), the work-folder set-up and
    the reading call (path -> anything)."""

    name: str
    suffix: str
    seeds: Callable[[], dict[str, bytes]]
    read: Callable[[Path], object]
    setup: Callable[[Path], None] = lambda work: None
    max_len: int = 1 << 16
    notes: str = ""
    _state: dict = field(default_factory=dict)


def _copy_synthetic_csvs(work: Path) -> None:
    for p in SYNTHETIC.glob("*.csv"):
        shutil.copy(p, work / p.name)
    shutil.copy(SYNTHETIC / "expected.json", work / "expected.json")


def _fake_shared(work: Path) -> Path:
    """A small stand-in for the shared-data folder: lhdl_hip with a trimmed .nms and small meshes
    under the real names, gait2392 with a trimmed model and trimmed motions."""
    root = work / "shared"
    if root.is_dir():
        return root
    src = shared()
    lhdl = root / "lhdl_hip" / "nmsbuilder"
    lhdl.mkdir(parents=True)
    real = src / "lhdl_hip" / "nmsbuilder" / "_LHDL_hip_r_dataset.nms"
    if real.is_file():
        (lhdl / real.name).write_bytes(trim_nms(real))
    sphere = small_sphere()
    for i, p in enumerate(sorted((src / "lhdl_hip" / "nmsbuilder").glob("*.vtk"))):
        (lhdl / p.name).write_bytes(legacy_vtk(sphere.vertices * (1 + 0.2 * i), sphere.faces, binary=True))
    v4 = src / "lhdl_hip" / "opensim" / "LHDL_hip_r_v4.osim"
    if v4.is_file():
        (root / "lhdl_hip" / "opensim").mkdir()
        (root / "lhdl_hip" / "opensim" / v4.name).write_bytes(trim_osim(v4))
    g_src, g = src / "gait2392", root / "gait2392"
    g.mkdir()
    if (g_src / "subject01_simbody.osim").is_file():
        (g / "subject01_simbody.osim").write_bytes(trim_osim(g_src / "subject01_simbody.osim"))
        (g / "subject01_walk1_ik.mot").write_bytes(trim_motion(g_src / "subject01_walk1_ik.mot", 40, 10))
        (g / "subject01_walk1_grf.mot").write_bytes(trim_motion(g_src / "subject01_walk1_grf.mot", 200, 8))
        for name in ("subject01_walk1_grf.xml", "gait2392_SO_Residual_Actuators.xml"):
            shutil.copy(g_src / name, g / name)
    return root


def _manifest_setup(work: Path) -> None:
    _copy_synthetic_csvs(work)
    os.environ["MUSDISC_SHARED_DATA"] = str(_fake_shared(work))


def _manifest_target_setup(work: Path) -> None:
    import musdisc.io.manifest as m

    _manifest_setup(work)
    names = ("read_points_csv", "read_index_csv", "read_mesh", "read_nms")
    _cache_named_files(work, ".toml", [(m, name) for name in names])


def _manifest_seeds() -> dict[str, bytes]:
    out = {"synthetic.toml": (SYNTHETIC / "synthetic.toml").read_bytes()}
    for p in sorted(EXAMPLES.glob("*.toml")):
        if b"[dataset]" in p.read_bytes():
            out[p.name] = p.read_bytes()
    return out


def _read_manifest(path: Path) -> object:
    from musdisc.io import load_dataset

    return load_dataset(path)


def _cache_named_files(work: Path, suffix: str, readers: list[tuple[ModuleType, str]]) -> None:
    """Read each file a fuzzed study file or manifest names once, not at every execution.

    A study file names a model and motions, a manifest points files, meshes and an .nms file
    (fixed files of the work folder, or any file a mutated path reaches); reading them anew at each
    execution was 70-75 % of those targets' time, and their readers have targets of their own. Each
    ``(module, function)`` of ``readers`` is replaced by one that caches by path, size, modification
    time and arguments (deep copies returned, so a caller's changes stay its own); the fuzzed input
    itself and every read that raises are read anew each time.
    """
    import copy

    fuzzed = (work / f"input{suffix}").resolve()
    for module, name in readers:
        real = getattr(module, name)
        cache: dict[tuple, object] = {}

        def read(path, *args, _real=real, _cache=cache, **kw):
            try:
                p = Path(path)
                st = os.stat(p)
                same = p.resolve() == fuzzed
            except (OSError, ValueError, RuntimeError):
                return _real(path, *args, **kw)
            if same:
                return _real(path, *args, **kw)
            key = (str(p), st.st_size, st.st_mtime_ns, args, tuple(sorted(kw.items())))
            if key not in _cache:
                _cache[key] = _real(path, *args, **kw)
            return copy.deepcopy(_cache[key])

        setattr(module, name, read)


def _study_setup(work: Path) -> None:
    import musdisc.io.motion
    import musdisc.io.osim.reader

    _manifest_setup(work)
    readers = [(musdisc.io.osim.reader, "read_osim"), (musdisc.io.motion, "read_motion")]
    _cache_named_files(work, ".toml", readers)


def _study_seeds() -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(EXAMPLES.glob("*.toml")) if b"[study]" in p.read_bytes()}


def _read_study(path: Path) -> object:
    from musdisc.studies.chapter4 import load_study

    return load_study(path)


def _points_seeds() -> dict[str, bytes]:
    out = {p.name: p.read_bytes() for p in sorted(SYNTHETIC.glob("*.csv"))}
    out["spaces.csv"] = b"x y z\n0.010 0.020 0.030\n\t0.011\t0.021\t0.031\n\n# c\n0.012 0.022 0.033\n"
    return out


def _read_points(path: Path) -> object:
    from musdisc.io.points import read_points_csv

    return read_points_csv(path, "m")


def _nms_seeds() -> dict[str, bytes]:
    real = shared() / "lhdl_hip" / "nmsbuilder" / "_LHDL_hip_r_dataset.nms"
    if not real.is_file():
        return {}
    whole = trim_nms(real, 3)
    # a small one too: the pelvis and one muscle's group (gluteus medius) only
    root = ET.fromstring(whole)
    for children in root.iter("Children"):
        for node in [n for n in children if n.tag == "Node" and n.get("Type") == "albaVMEGroup"]:
            if node.get("Name") in ("Right_Leg", "R_Glut_Max", "R_Iliacus", "R_Psoas_maj"):
                children.remove(node)
    return {"lhdl_trimmed.nms": whole, "lhdl_glut_med.nms": b"<?xml version='1.0'?>" + ET.tostring(root)}


def _read_nms(path: Path) -> object:
    from musdisc.io.nms import read_nms

    nms = read_nms(path)
    for name in list(nms.clouds)[:3]:
        nms.cloud(name)
    return nms


def _vtk_seeds() -> dict[str, bytes]:
    s = small_sphere(subdivisions=0)
    out = {
        "sphere_binary.vtk": legacy_vtk(s.vertices, s.faces, binary=True),
        "sphere_ascii.vtk": legacy_vtk(s.vertices, s.faces, binary=False),
    }
    real = shared() / "lhdl_hip" / "nmsbuilder" / "_LHDL_hip_r_dataset.187.vtk"
    if real.is_file():
        v, f = real_vtk_patch(real)
        header = real.read_bytes().split(b"\n", 2)[1].decode("latin-1")
        out["lhdl_patch_binary.vtk"] = legacy_vtk(v, f, binary=True, comment=header)
    # version 5 layout (OFFSETS/CONNECTIVITY) and triangle strips
    out["v5_ascii.vtk"] = (
        b"# vtk DataFile Version 5.1\nv5\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n"
        b"0 0 0 10 0 0 0 10 0 0 0 10\nPOLYGONS 5 12\nOFFSETS vtktypeint64\n0 3 6 9 12\n"
        b"CONNECTIVITY vtktypeint64\n0 1 2 0 1 3 0 2 3 1 2 3\n"
    )
    out["strips_ascii.vtk"] = (
        b"# vtk DataFile Version 3.0\nstrips\nASCII\nDATASET POLYDATA\nPOINTS 4 double\n"
        b"0 0 0 10 0 0 0 10 0 10 10 0\nTRIANGLE_STRIPS 1 5\n4 0 1 2 3\nPOINT_DATA 4\n"
        b"SCALARS s float 1\nLOOKUP_TABLE default\n1 2 3 4\n"
    )
    return out


def _vtp_seeds() -> dict[str, bytes]:
    import tempfile

    mesh_tests = _test_module("io/test_io_mesh.py")
    s = small_sphere(subdivisions=0)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in mesh_tests.VTP_VARIANTS.items():
            p = Path(tmp) / f"{name}.vtp"
            mesh_tests.write_vtp(p, s, **kw)
            out[p.name] = p.read_bytes()
    return out


def _stl_seeds() -> dict[str, bytes]:
    import trimesh.exchange.stl as stl

    s = small_sphere(subdivisions=0)
    return {"sphere_binary.stl": stl.export_stl(s), "sphere_ascii.stl": stl.export_stl_ascii(s).encode()}


def _read_mesh(path: Path) -> object:
    from musdisc.io.mesh.reader import read_mesh

    return read_mesh(path, "mm")


def _osim_seeds() -> dict[str, bytes]:
    reader_tests = _test_module("io/test_osim_reader.py")
    hand = reader_tests.HAND_MODEL
    out = {
        "handmade.osim": hand.encode(),
        # the same with a <defaults> block (muscles and coordinates that omit properties take it)
        "handmade_defaults.osim": hand.replace(
            '<Model name="handmade">', '<Model name="handmade">\n' + reader_tests._DEFAULTS_BLOCK, 1
        ).encode(),
    }
    for rel in (
        "gait2392/subject01_simbody.osim",
        "opensim_models/arm26.osim",
        "lhdl_hip/opensim/LHDL_hip_r_v4.osim",
    ):
        p = shared() / rel
        if p.is_file():
            out[p.name] = trim_osim(p)
    return out


def _read_osim(path: Path) -> object:
    from musdisc.io.osim.reader import read_osim

    return read_osim(path)


def _motion_seeds() -> dict[str, bytes]:
    out = {}
    for rel in (
        "gait2392/subject01_walk1_ik.mot",
        "gait2392/subject01_walk1_grf.mot",
        "gait2392/reference/InverseDynamicsOutput.sto",
        "lhdl_hip/opensim/kinematics/hip_flexion.mot",
        "gc5/trials/PS_ngait_og_ss1_kinematics.mot",
    ):
        p = shared() / rel
        if p.is_file():
            out[p.name] = trim_motion(p)
    out["simm.mot"] = b"name simm\ndatacolumns 3\ndatarows 2\nrange 0 1\nendheader\ntime a b\n0 1 2\n1 2 3\n"
    return out


def _read_motion(path: Path) -> object:
    from musdisc.io.motion import read_motion

    return read_motion(path)


def _loads_setup(work: Path) -> None:
    from musdisc.io.osim.reader import read_osim

    g = _fake_shared(work) / "gait2392"
    for name in ("subject01_walk1_grf.mot",):
        shutil.copy(g / name, work / name)
    kin = shared() / "gc5" / "trials" / "PS_ngait_og_ss1_kinetics.mot"
    if kin.is_file():
        (work / kin.name).write_bytes(trim_motion(kin, 60, 4))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        LOADS._state["model"] = read_osim(g / "subject01_simbody.osim")


def _loads_seeds() -> dict[str, bytes]:
    out = {}
    p = shared() / "gait2392" / "subject01_walk1_grf.xml"
    if p.is_file():
        out[p.name] = p.read_bytes()
    p = shared() / "gc5" / "trials" / "PS_ngait_og_ss1_External_Forces.xml"
    if p.is_file():  # its datafile is a Windows path: point it at the trimmed copy beside it
        text = re.sub(rb"<datafile>[^<]*</datafile>", b"<datafile>PS_ngait_og_ss1_kinetics.mot</datafile>",
                      p.read_bytes())
        out[p.name] = text
    return out


#: low-pass cut-offs of the loads target, Hz: one input in eight is read with one of these, the others
#: unfiltered. The filter's input is the data file, which the fuzzed xml only chooses among the few
#: in the work folder; filtering it at every execution cost 70 % of the time and found nothing new.
LOADS_LOWPASS_HZ = (6.0, 1.0, 15.0, 50.0)


def _read_loads(path: Path) -> object:
    import zlib

    from musdisc.io.loads import read_external_loads

    h = zlib.crc32(path.read_bytes())  # from the input, so that libFuzzer reaches each choice
    lowpass = LOADS_LOWPASS_HZ[(h >> 3) & 3] if h & 7 == 0 else None
    return read_external_loads(path, LOADS._state["model"], lowpass_Hz=lowpass)


LOADS = Target("loads", ".xml", _loads_seeds, _read_loads, _loads_setup)

TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("manifest", ".toml", _manifest_seeds, _read_manifest, _manifest_target_setup),
        Target("study", ".toml", _study_seeds, _read_study, _study_setup),
        Target("points", ".csv", _points_seeds, _read_points),
        Target("nms", ".nms", _nms_seeds, _read_nms, max_len=1 << 17),
        Target("vtk", ".vtk", _vtk_seeds, _read_mesh),
        Target("vtp", ".vtp", _vtp_seeds, _read_mesh),
        Target("stl", ".stl", _stl_seeds, _read_mesh),
        Target("osim", ".osim", _osim_seeds, _read_osim, max_len=1 << 17),
        Target("motion", ".mot", _motion_seeds, _read_motion),
        LOADS,
    )
}
