"""The bad-input corpus: a user's mistakes over every subcommand and file type.

Every case asserts exit status 2, a ``musdisc CMD: error: ...`` line and no traceback, a message
naming the file, key, option or line and the fix, and the output location unchanged byte for byte
(a previous result is made there first; the whole tree is hashed before and after). The cases
mutate the repository's valid inputs (data/synthetic/, examples/) as a user would. Most fail
before any heavy work; the few that need OpenSim models use the shared data and skip without it.
"""

from __future__ import annotations

import hashlib
import shutil
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.io import shared_data_dir

ROOT = Path(__file__).resolve().parents[1]
SYNTHETIC = ROOT / "data" / "synthetic"
ARM26 = shared_data_dir() / "opensim_models" / "arm26.osim"
GAIT2392 = shared_data_dir() / "gait2392"


def tree_hash(path: Path) -> str:
    """A hash of a file, or of a folder's whole tree (names, kinds and bytes); '' if absent."""
    if not path.exists() and not path.is_symlink():
        return ""
    h = hashlib.sha256()
    items = [path] + (sorted(path.rglob("*")) if path.is_dir() else [])
    for p in items:
        h.update(str(p.relative_to(path.parent)).encode() + b"\0")
        h.update(b"d" if p.is_dir() else b"f" + p.read_bytes())
    return h.hexdigest()


def run(argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's errors
        code = e.code if isinstance(e.code, int) else 2
    return code, capsys.readouterr().err


@dataclass
class Case:
    """argv with {m} (the mutated synthetic manifest), {dir} (the work folder), {out} (the output
    location, a previous result), {syn} (the synthetic folder), {model}/{motion} (momentarms)."""

    argv: str
    expect: tuple[str, ...]
    #: (file name in the work folder, text or bytes) written before the run
    files: dict = field(default_factory=dict)
    #: (old, new) replacements of the synthetic manifest
    manifest: tuple = ()
    #: "folder" (a previous run folder), "file" (a previous output file) or "" (no output)
    out: str = "folder"
    needs: Path | None = None


def good_motion(
    rows=((0.0, 0.0, 10.0), (0.1, 5.0, 20.0), (0.2, 10.0, 30.0)),
    labels=("time", "r_shoulder_elev", "r_elbow_flex"),
) -> str:
    head = f"arm\nversion=1\nnRows={len(rows)}\nnColumns={len(labels)}\ninDegrees=yes\nendheader\n"
    return head + "\t".join(labels) + "\n" + "".join("\t".join(map(str, r)) + "\n" for r in rows)


MESH_BODIES = """
[[bodies]]
name = "base"
meshes = ["bone.vtk"]
[[bodies]]
name = "moving"
"""

BOX_VTK = """# vtk DataFile Version 3.0
box
ASCII
DATASET POLYDATA
POINTS 8 float
0 0 0  0.01 0 0  0.01 0.02 0  0 0.02 0
0 0 0.03  0.01 0 0.03  0.01 0.02 0.03  0 0.02 0.03
POLYGONS 6 30
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 2 3 7 6
4 1 2 6 5
4 3 0 4 7
"""


def mesh_case(old: str, new: str, expect: tuple[str, ...], name="bone.vtk", text=BOX_VTK) -> Case:
    return Case(
        "convergence {m} --out {out} --no-progress",
        expect,
        files={name: text.replace(old, new) if isinstance(text, str) else text},
        manifest=(
            ("synthetic = true\n", "synthetic = true\n"),
            ("[[muscles]]", MESH_BODIES.replace("bone.vtk", name) + "\n[[muscles]]", 1),
        ),
    )


def vtp_text(n_points: str = "8") -> str:
    pts = " ".join(
        str(x)
        for x in np.asarray(
            [
                [0, 0, 0],
                [0.01, 0, 0],
                [0.01, 0.02, 0],
                [0, 0.02, 0],
                [0, 0, 0.03],
                [0.01, 0, 0.03],
                [0.01, 0.02, 0.03],
                [0, 0.02, 0.03],
            ]
        ).ravel()
    )
    return (
        '<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian">\n'
        f'<PolyData><Piece NumberOfPoints="{n_points}" NumberOfPolys="1">\n'
        f'<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">{pts}</DataArray>'
        '</Points>\n<Polys><DataArray type="Int64" Name="connectivity" format="ascii">0 1 2</DataArray>'
        '<DataArray type="Int64" Name="offsets" format="ascii">3</DataArray></Polys>\n'
        "</Piece></PolyData></VTKFile>\n"
    )


LINES = "lines {m} --muscle disc_to_point --out {out}"
CONV = "convergence {m} --out {out} --no-progress"
BUILD = "build {m} --osim {out}"
EFFECT = "effect {m} --muscle disc_to_point"

CASES: dict[str, Case] = {}

# -- numeric options --------------------------------------------------------------------------
for v, why in [
    ("-5", "at least 1"),
    ("0", "at least 1"),
    ("1.5", "whole number"),
    ("abc", "a number"),
    ("1e9", "at most 100000 lines"),
    ("nan", "finite"),
    ("inf", "finite"),
    ("1000001", "at most 100000 lines"),
]:
    CASES[f"lines -n {v}"] = Case(LINES + f" -n {v}", ("-n", why), out="file")
    CASES[f"effect -n {v}"] = Case(EFFECT + f" -n {v}", ("-n", why), out="")
for v, why in [("0", "at least 1"), ("-1", "at least 1"), ("1e9", "at most 100000"), ("x", "a number")]:
    CASES[f"build --lines {v}"] = Case(BUILD + f" --lines {v}", ("--lines", why), out="file")
for v, why in [
    ("-1", "above 0"),
    ("0", "above 0"),
    ("1e9", "at most 10"),
    ("nan", "finite"),
    ("x", "number"),
]:
    CASES[f"build --density {v}"] = Case(BUILD + f" --density {v}", ("--density", why), out="file")
for v, why in [
    ("0:1:0", "step"),
    ("1:0:0.1", "start <= stop"),
    ("nan", "finite"),
    ("a,b", "number"),
    ("0.1:1", "start:stop:step"),
    ("0:1:1e-9", "at most 10000"),
    ("-0.1,0.2", "above 0"),
    ("0,0.1", "above 0"),
    (",", "comma list"),
    ("0.1:inf:0.1", "finite"),
    ("0.5,20", "at most 10"),
]:
    CASES[f"convergence --densities {v}"] = Case(CONV + f" --densities={v}", ("--densities", why))
for v, why in [("0", "above 0"), ("1", "below 1"), ("-0.1", "above 0"), ("nan", "finite"), ("5%", "number")]:
    CASES[f"convergence --tolerance {v}"] = Case(CONV + f" --tolerance={v}", ("--tolerance", why))
for opt, v, why in [
    ("--t0", "nan", "finite"),
    ("--t1", "abc", "number"),
    ("--lowpass", "0", "above 0"),
    ("--lowpass", "-6", "above 0"),
    ("--lowpass", "inf", "finite"),
]:
    CASES[f"gait {opt} {v}"] = Case(
        f"gait {{dir}}/none.osim --ik x.mot --external-loads y.xml --out {{out}} {opt}={v}", (opt, why)
    )

# -- output locations -------------------------------------------------------------------------
FILE = {"taken": "previous results of something else\n"}
CASES["convergence --out is a file"] = Case(
    "convergence {m} --out {dir}/taken", ("taken is an existing file", "move the file away"), FILE, out=""
)
CASES["convergence --out under a file"] = Case(
    "convergence {m} --out {dir}/taken/run", ("taken is a file", "no folder can be made"), FILE, out=""
)
CASES["demo --out is a file"] = Case("demo --out {dir}/taken", ("existing file",), FILE, out="")
CASES["demo --out under a file"] = Case("demo --out {dir}/taken/x/y", ("is a file",), FILE, out="")
CASES["study --out is a file"] = Case(
    "study {dir}/s.toml --out {dir}/taken", ("existing file",), FILE, out=""
)
CASES["gait --out under a file"] = Case(
    "gait a.osim --ik b.mot --external-loads c.xml --out {dir}/taken/o", ("is a file",), FILE, out=""
)
CASES["lines --out is a folder"] = Case(
    "lines {m} --muscle disc_to_point -n 3 --out {out}", ("is a folder, not a file", "lines.csv")
)
CASES["lines --out under a file"] = Case(
    "lines {m} --muscle disc_to_point -n 3 --out {dir}/taken/l.csv", ("taken is a file",), FILE, out=""
)
CASES["lines --out trailing slash"] = Case(
    "lines {m} --muscle disc_to_point -n 3 --out {dir}/new/", ("is a folder, not a file",), out=""
)
CASES["build --osim is a folder"] = Case(
    BUILD.replace("{out}", "{dir}") + " --lines 3", ("model.osim",), out=""
)
CASES["build --osim under a file"] = Case(
    "build {m} --lines 3 --osim {dir}/taken/m.osim", ("taken is a file",), FILE, out=""
)
CASES["momentarms --out is a folder"] = Case(
    "momentarms a.osim --motion b.mot --out {out}", ("is a folder", "moment_arms.csv")
)
CASES["momentarms --out under a file"] = Case(
    "momentarms a.osim --motion b.mot --out {dir}/taken/ma.csv", ("taken is a file",), FILE, out=""
)
CASES["report DIR is a file"] = Case(
    "report {dir}/taken", ("taken is a file, not a folder", "convergence run"), FILE, out=""
)

# -- manifests --------------------------------------------------------------------------------
M = {
    'units = [""]': (('units = "m"', 'units = [""]'), ("units must be a string", "[dataset]")),
    'units = "cm"': (('units = "m"', 'units = "cm"'), ("'cm'", 'units must be "mm" or "m"')),
    "units missing": (('units = "m"\n', ""), ("units", "nothing is guessed")),
    "unknown [dataset] key": (('units = "m"', 'unts = "m"\nunits = "m"'), ("'unts'", "did you mean 'units'")),
    "unknown top-level table": (
        ("[[muscles]]", "[muscle]\nx = 1\n[[muscles]]", 1),
        ("'muscle'", "did you mean"),
    ),
    "pcsa as text": (
        ("pcsa_cm2 = 10.0", 'pcsa_cm2 = "10"', 1),
        ("pcsa_cm2 must be a number", "segment_to_point"),
    ),
    "pcsa negative": (
        ("pcsa_cm2 = 10.0", "pcsa_cm2 = -10.0", 1),
        ("pcsa_cm2 must be a positive", "segment_to"),
    ),
    "pcsa nan": (("pcsa_cm2 = 10.0", "pcsa_cm2 = nan", 1), ("pcsa_cm2 must be a finite number",)),
    "name a number": (('name = "segment_to_point"', "name = 5"), ("name must be a string",)),
    "shape unknown": (('shape = "line1"', 'shape = "curve"', 1), ("shape must be one of", "'curve'")),
    "shape a list": (('shape = "line1"', 'shape = ["line1"]', 1), ("shape must be a string",)),
    "ordered text": (
        ('shape = "line1"', 'shape = "line1"\n  ordered = "yes"', 1),
        ("ordered must be true or false",),
    ),
    "synthetic text": (("synthetic = true", 'synthetic = "yes"'), ("synthetic must be true or false",)),
    "sigma text": (
        ("sigma_N_per_cm2 = 30.0", 'sigma_N_per_cm2 = "30"'),
        ("sigma_N_per_cm2 must be a number",),
    ),
    "csv missing": (
        ('csv = "segment_to_point_origin.csv"', 'csv = "gone.csv"'),
        ("gone.csv", "does not exist"),
    ),
    "csv a list": (('csv = "segment_to_point_origin.csv"', 'csv = ["a.csv"]'), ("csv must be a string",)),
    "two sources": (
        (
            'csv = "segment_to_point_origin.csv"',
            'csv = "segment_to_point_origin.csv"\n  points = [[0, 0, 0]]',
        ),
        ("exactly one source",),
    ),
    "no source": (('  csv = "segment_to_point_origin.csv"\n', ""), ("exactly one source",)),
    "inline points nan": (
        ('csv = "segment_to_point_origin.csv"', "points = [[0, 0, 0], [0.1, 0, nan]]"),
        ("points[1][2] must be a finite number",),
    ),
    "inline points 1e305": (
        ('csv = "segment_to_point_origin.csv"', "points = [[0, 0, 0], [1e305, 0, 0]]"),
        ("1e+305 m from the frame's origin", "plausible"),
    ),
    "inline points not triples": (
        ('csv = "segment_to_point_origin.csv"', "points = [[0, 0], [1, 0]]"),
        ("[x, y, z] number triples",),
    ),
    "inline points text": (
        ('csv = "segment_to_point_origin.csv"', 'points = [[0, 0, "a"]]'),
        ("points[0][2] must be a number",),
    ),
    "origin a table": (("  [[muscles.origin]]", "  [muscles.origin]", 1), ("array of tables",)),
    "bundles malformed": (("pcsa_cm2 = 10.0", "pcsa_cm2 = 10.0\nbundles = [0, 0]", 1), ("bundle 0 is 0",)),
    "bundles out of range": (
        ("pcsa_cm2 = 10.0", "pcsa_cm2 = 10.0\nbundles = [[0, 3]]", 1),
        ("missing sub-area",),
    ),
    "classify typo": (
        ("pcsa_cm2 = 10.0", "pcsa_cm2 = 10.0\nclassify = { line_gian = 2 }", 1),
        ("did you mean 'line_gain'",),
    ),
    "duplicate muscle": (('name = "disc_to_point"', 'name = "segment_to_point"'), ("second muscle",)),
    "body missing": (('  body = "base"\n', "", 1), ("missing required key 'body'",)),
    "body a number": (('body = "base"', "body = 1", 1), ("body must be a string",)),
    "expected missing": (('expected = "expected.json"', 'expected = "nope.json"'), ("nope.json",)),
    "kinematics model a number": (
        ("[[muscles]]", "[kinematics]\nmodel = 3\n[[muscles]]", 1),
        ("[kinematics]", "model must be a string"),
    ),
    "kinematics pose text": (
        ("[[muscles]]", '[kinematics]\npose = { hip = "x" }\n[[muscles]]', 1),
        ("pose.hip must be a number",),
    ),
    "not TOML": (("[dataset]", "[dataset"), ("not valid TOML",)),
    "zero-length line": (
        (
            'csv = "segment_to_point_origin.csv"\n  shape = "line1"',
            'points = [[0, 0, 0.12]]\n  shape = "point"',
        ),
        ("muscle 'segment_to_point'", "zero length", "from"),
    ),
}
for name, (rep, expect) in M.items():
    CASES[f"manifest: {name}"] = Case(CONV, expect, manifest=(rep,))
CASES["manifest: not UTF-8"] = Case(CONV, ("not a UTF-8",), manifest=(("name = ", "name = \xe9", 1),))
CASES["manifest: empty file"] = Case(CONV, ("[dataset]",), manifest=("EMPTY",))
CASES["manifest: missing"] = Case("convergence {dir}/none.toml --out {out}", ("none.toml", "does not exist"))
CASES["manifest: unknown suffix"] = Case("fit {dir}/data.yaml", ("'.yaml'",), {"data.yaml": "a: 1\n"}, out="")
CASES["fit: unknown muscle"] = Case(
    "fit {m} --muscle disk_to_point", ("disk_to_point", "disc_to_point"), out=""
)
CASES["lines: unknown muscle"] = Case(
    "lines {m} --muscle gluteus -n 3 --out {out}", ("gluteus", "disc_to_point"), out="file"
)
CASES["build: no [kinematics]"] = Case(BUILD + " --lines 3", ("[kinematics]",), out="file")
CASES["convergence --poses rom without [kinematics]"] = Case(CONV + " --poses rom", ("[kinematics]",))

# points CSV files
P = "segment_to_point_origin.csv"
for name, text, expect in [
    ("nan", "0,0,0\n0.1,0,nan\n", ("line 2", "NaN")),
    ("ragged", "0,0,0\n0.1,0\n", ("line 2", "expected 3 values")),
    ("text", "0,0,0\nx,0,0\n", ("line 2", "not a number")),
    ("empty", "# nothing\n", ("no points",)),
    ("not UTF-8", b"0,0,0\n0.1,0,0 \xff\n", ("not a UTF-8",)),
    ("units comment disagrees", "# units: mm\n0,0,0\n100,0,0\n", ("line 1", "units")),
    ("1e305", "0,0,0\n1e305,0,0\n", ("plausible",)),
    ("millimetres declared metres", "0,0,0\n100,0,0\n200,0,0\n", ("0.5 m", 'units = "mm"')),
]:
    CASES[f"points csv: {name}"] = Case(CONV, (P, *expect), files={P: text})
CASES["points csv: metres declared mm"] = Case(
    CONV,
    (P, "within", 'declare units = "m"'),
    files={P: "0.0,0,0.0003\n0.0001,0,0.0003\n0.0002,0,0.0003\n"},
    manifest=(
        ('csv = "segment_to_point_origin.csv"', 'csv = "segment_to_point_origin.csv"\n  units = "mm"'),
    ),
)
CASES["expected json: not UTF-8"] = Case(
    CONV, ("expected.json", "not a UTF-8"), files={"expected.json": b"{\xff}"}
)
CASES["expected json: bad JSON"] = Case(CONV, ("expected.json", "line 1"), files={"expected.json": "{,}"})

# meshes
for old, new, expect in [
    ("POINTS 8 float", "POINTS -8 float", ("bone.vtk", "POINTS")),
    ("POINTS 8 float", "POINTS x float", ("bone.vtk", "integers")),
    ("POINTS 8 float", "POINTS  float", ("bone.vtk", "POINTS")),
    ("POINTS 8 float", "POINTS 99999999999 float", ("bone.vtk", "larger than the file")),
    ("POLYGONS 6 30", "POLYGONS -6 30", ("bone.vtk", "negative count")),
    ("POLYGONS 6 30", "POLYGONS 99999999999 30", ("bone.vtk", "exceed the file")),
    ("POLYGONS 6 30", "POLYGONS 7 30", ("bone.vtk", "POLYGONS")),
    ("POLYGONS 6 30", "POLYGONS 6 29", ("bone.vtk", "POLYGONS")),
    ("4 3 0 4 7", "4 3 0 4 1e400", ("bone.vtk", "whole number")),
    ("4 3 0 4 7", "4 3 0 4 99", ("bone.vtk", "only 8 points")),
    ("0 0 0  0.01", "0 0 nan  0.01", ("bone.vtk", "NaN")),
    ("DATASET POLYDATA", "DATASET UNSTRUCTURED_GRID", ("bone.vtk", "POLYDATA")),
    ("0.03", "30", ("bone.vtk", "3 m", 'units = "mm"')),
]:
    CASES[f"mesh vtk: {new}"] = mesh_case(old, new, expect)
CASES["mesh vtk: truncated"] = mesh_case("", "", ("bone.vtk",), text=BOX_VTK[:120])
CASES["mesh vtk: not UTF-8 header"] = mesh_case("", "", ("bone.vtk",), text=b"\xff\xfe garbage\n")
for n, expect in [
    ("-1", "negative"),
    ("", "whole number"),
    ("x", "whole number"),
    ("1e3", "whole number"),
    ("99999999999", "NumberOfPoints says"),
    ("9", "NumberOfPoints says"),
]:
    CASES[f"mesh vtp: NumberOfPoints={n!r}"] = mesh_case(
        "", "", ("bone.vtp", expect), "bone.vtp", vtp_text(n)
    )
CASES["mesh vtp: truncated"] = mesh_case("", "", ("bone.vtp",), "bone.vtp", vtp_text()[:200])
CASES["mesh: unknown format"] = mesh_case("", "", ("bone.xyz", "unknown mesh format"), "bone.xyz", "x")

# NMSBuilder files
NMS_HEAD = (
    '<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>\n<MSF Version="2.2">\n<Root Crypting="0" '
    'Id="-1" Name="root" Type="albaVMERoot"><Children NumberOfItems="1">'
)
NMS_TAIL = '</Children><Transform TimeStamp="0">1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</Transform></Root></MSF>\n'


def nms_landmark(nid, x) -> str:
    return (
        f'<Node Crypting="0" Id="{nid}" Name="{nid}" Type="albaVMELandmark"><Attributes NumberOfItems="0"/>'
        '<Children NumberOfItems="0"></Children><MatrixVector NumberOfItems="1"><Matrix TimeStamp="0">'
        f"1 0 0 {x}\n0 1 0 0\n0 0 1 0\n0 0 0 1\n</Matrix></MatrixVector></Node>"
    )


def nms_text(x: str) -> str:
    cloud = (
        '<Node Crypting="0" Id="5" Name="LC_SET_Ori_1_R_M001_Test" Type="albaVMELandmarkCloud">'
        '<Attributes NumberOfItems="0"/><Children NumberOfItems="3">'
        + nms_landmark(51, 0)
        + nms_landmark(52, x)
        + nms_landmark(53, 5)
        + '</Children><MatrixVector NumberOfItems="0" /></Node>'
    )
    return NMS_HEAD + cloud + NMS_TAIL


CASES["nms: a 1e305 coordinate"] = Case(
    "fit {dir}/d.nms", ("d.nms", "1e+305", "plausible"), {"d.nms": nms_text("1e305")}, out=""
)
CASES["nms: a nan coordinate"] = Case(
    "fit {dir}/d.nms", ("d.nms", "finite"), {"d.nms": nms_text("nan")}, out=""
)
CASES["nms: not XML"] = Case("fit {dir}/d.nms", ("d.nms", "line 1"), {"d.nms": "<MSF><Root>"}, out="")

# study files
STUDY = (ROOT / "examples" / "gait2392_walking.toml").read_text()
for name, (old, new, expect) in {
    'window of text': (
        "window = [0.5, 2.0]",
        'window = [0.5, "abc"]',
        ("[[trial]] 1 ('walk1')", "window[1] must be a number", "'abc'"),
    ),
    "levels = 5": ("levels = [0.25, 0.5, 0.75]", "levels = 5", ("levels must be a list",)),
    "levels of text": ("levels = [0.25, 0.5, 0.75]", 'levels = ["a"]', ("levels[0] must be a number",)),
    "joints a string": (
        'joints = ["hip_r", "knee_r", "ankle_r"]',
        'joints = "hip_r"',
        ("joints must be a list",),
    ),
    "unknown key": (
        "lowpass = 6",
        "lowpass = 6\ntolerence = 0.1",
        ("'tolerence'", "did you mean 'tolerance'"),
    ),
    "unknown table": ("[study]", "[extra]\na = 1\n[study]", ("'extra'", "allowed: study")),
    "no [study]": ("[study]", "[sturdy]", ("[study]",)),
    "reserves text": ("reserves = 1.0", 'reserves = "1"', ("reserves must be a number",)),
    "lowpass nan": ("lowpass = 6", "lowpass = nan", ("lowpass must be a finite number",)),
    "model a number": (
        'model = "${MUSDISC_SHARED_DATA}/gait2392/subject01_simbody.osim"',
        "model = 1",
        ("model must be a string",),
    ),
    "not TOML": ("[study]", "[study", ("not valid TOML",)),
    "model missing": ("subject01_simbody.osim", "nope.osim", ("nope.osim", "does not exist")),
    "case, the old format": (
        'side = "R"',
        'case = "gait2392"',
        ("unknown key 'case'", "allowed: name, model"),
    ),
}.items():
    CASES[f"study: {name}"] = Case(
        "study {dir}/s.toml --out {out} --no-progress", expect, {"s.toml": STUDY.replace(old, new, 1)}
    )
CASES["study: not UTF-8"] = Case(
    "study {dir}/s.toml --out {out}",
    ("s.toml", "not a UTF-8"),
    {"s.toml": STUDY.encode().replace(b"walking", b"walk\xff", 1)},
)
CASES["study: missing"] = Case("study {dir}/none.toml --out {out}", ("none.toml", "does not exist"))

# motions (momentarms)
MA = "momentarms {model} --motion {dir}/m.mot --out {out}"
for name, text, expect in [
    (
        "nan value",
        good_motion(((0, 0, 10), (0.1, "nan", 20), (0.2, 10, 30))),
        ("m.mot", "r_shoulder_elev", "t = 0.1", "fill the gap"),
    ),
    (
        "time backwards",
        good_motion(((0, 0, 10), (0.2, 5, 20), (0.1, 10, 30))),
        ("m.mot", "goes backwards", "row 3"),
    ),
    ("time repeated", good_motion(((0, 0, 10), (0.1, 5, 20), (0.1, 10, 30))), ("m.mot", "repeats")),
    ("empty motion", good_motion(()), ("m.mot", "empty motion")),
    ("ragged row", good_motion().replace("0.1\t5.0\t20.0", "0.1\t5.0"), ("m.mot", "ragged")),
    ("text value", good_motion().replace("0.1\t5.0", "0.1\tfive"), ("m.mot", "'five'")),
    ("no endheader", good_motion().replace("endheader\n", ""), ("m.mot", "endheader")),
    ("no time column", good_motion(labels=("t", "r_shoulder_elev", "r_elbow_flex")), ("m.mot", "time")),
    ("nan time", good_motion(((0, 0, 10), ("nan", 5, 20))), ("m.mot", "non-finite")),
    ("missing coordinate", good_motion(labels=("time", "r_shoulder_elev", "elbow")), ("r_elbow_flex",)),
]:
    CASES[f"motion: {name}"] = Case(MA, expect, {"m.mot": text}, out="file", needs=ARM26)
CASES["motion: --missing default, no coordinate"] = Case(
    MA + " --missing default",
    ("none of the model's", "coordinates", "default pose"),
    {"m.mot": good_motion(labels=("time", "a", "b"))},
    out="file",
    needs=ARM26,
)
CASES["momentarms: model missing"] = Case(
    "momentarms {dir}/no.osim --motion {dir}/m.mot --out {out}",
    ("no.osim",),
    {"m.mot": good_motion()},
    out="file",
)


def _make_previous(out: Path, kind: str) -> None:
    if kind == "folder":
        out.mkdir()
        (out / "convergence.json").write_text('{"previous": true}\n')
        (out / "figures").mkdir()
        (out / "figures" / "fig.png").write_bytes(b"\x89PNG previous")
    elif kind == "file":
        out.write_text("previous,result\n1,2\n")


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input(name, tmp_path, capsys, monkeypatch):
    case = CASES[name]
    if case.needs is not None and not case.needs.exists():
        pytest.skip(f"shared data not found: {case.needs}")
    work = tmp_path / "work"
    shutil.copytree(SYNTHETIC, work)
    manifest = work / "synthetic.toml"
    text = manifest.read_text()
    for rep in case.manifest:
        if rep == "EMPTY":
            text = ""
            continue
        assert rep[0] in text, rep
        text = text.replace(*rep)
    manifest.write_bytes(text.encode("latin-1") if "\xe9" in text else text.encode())
    for fname, content in case.files.items():
        (work / fname).parent.mkdir(parents=True, exist_ok=True)
        (work / fname).write_bytes(content if isinstance(content, bytes) else content.encode())
    out = work / ("prev.csv" if case.out == "file" else "prev")
    _make_previous(out, case.out or "folder")
    before = tree_hash(work)
    monkeypatch.setenv("MUSDISC_SHARED_DATA", str(shared_data_dir()))
    argv = case.argv.format(m=manifest, dir=work, out=out, syn=SYNTHETIC, model=ARM26).split()
    code, err = run(argv, capsys)
    assert code == 2, err
    assert "Traceback" not in err
    command = argv[0]
    assert f"musdisc {command}: error: " in err, err
    for word in case.expect:
        assert word in err, (word, err)
    assert tree_hash(work) == before, "the output location or an input changed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]  # no temporaries beside it


def test_the_corpus_is_large():
    assert len(CASES) >= 100


# -- whole-run atomicity --------------------------------------------------------------------------
def _previous_run(out: Path) -> str:
    _make_previous(out, "folder")
    (out / "report.html").write_text("<p>previous report</p>")
    return tree_hash(out)


def test_a_failing_report_leaves_the_previous_demo_whole(tmp_path, capsys, monkeypatch):
    """The demo's convergence files are written, then the report fails: nothing of the run lands."""
    from musdisc.errors import MalformedFileError
    from musdisc.report import convergence

    out = tmp_path / "demo"
    before = _previous_run(out)

    def boom(*args, **kwargs):
        raise MalformedFileError("report failed")

    monkeypatch.setattr(convergence, "write_report", boom)
    code, err = run(["demo", "--out", str(out), "--no-progress"], capsys)
    assert code == 2 and "report failed" in err
    assert tree_hash(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]


def test_a_failing_later_output_leaves_the_previous_convergence_whole(tmp_path, capsys, monkeypatch):
    from musdisc.studies import chapter3

    out = tmp_path / "run"
    before = _previous_run(out)
    calls = []
    real = chapter3.write_text

    def write_text(path, text):
        calls.append(path)
        if len(calls) == 3:  # muscles.csv and sweep.csv are written, then convergence.json fails
            raise OSError(28, "No space left on device", str(path))
        return real(path, text)

    monkeypatch.setattr(chapter3, "write_text", write_text)
    code, err = run(
        [
            "convergence",
            str(SYNTHETIC / "synthetic.toml"),
            "--out",
            str(out),
            "--no-progress",
            "--densities",
            "0.1,0.5",
        ],
        capsys,
    )
    assert code == 2 and "No space left on device" in err and "Traceback" not in err
    assert tree_hash(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_successful_run_is_a_complete_set(tmp_path, capsys):
    out = tmp_path / "run"
    _previous_run(out)
    (out / "my_notes.txt").write_text("kept")
    code, err = run(
        [
            "convergence",
            str(SYNTHETIC / "synthetic.toml"),
            "--out",
            str(out),
            "--no-progress",
            "--densities",
            "0.1,0.5",
        ],
        capsys,
    )
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    # the run's four files are new; files it does not write (another command's, the user's) stay
    assert {"convergence.json", "geometry.npz", "muscles.csv", "sweep.csv"} <= set(names)
    assert (out / "convergence.json").read_text() != '{"previous": true}\n'
    assert (out / "my_notes.txt").read_text() == "kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.fixture(scope="module")
def convergence_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("conv") / "run"
    assert (
        main(
            [
                "convergence",
                str(SYNTHETIC / "synthetic.toml"),
                "--out",
                str(out),
                "--no-progress",
                "--densities",
                "0.1,0.5",
                "--muscle",
                "segment_to_point",
            ]
        )
        == 0
    )
    return out


@pytest.mark.parametrize(
    "name, damage, expect",
    [
        (
            "truncated npz",
            lambda d: (d / "geometry.npz").write_bytes((d / "geometry.npz").read_bytes()[:100]),
            ("geometry.npz", "rerun"),
        ),
        ("npz not a zip", lambda d: (d / "geometry.npz").write_text("hello"), ("geometry.npz",)),
        (
            "json not UTF-8",
            lambda d: (d / "convergence.json").write_bytes(b'{"muscles": "\xff"}'),
            ("convergence.json",),
        ),
        (
            "json malformed",
            lambda d: (d / "convergence.json").write_text("{"),
            ("convergence.json", "not valid JSON"),
        ),
        (
            "json schema",
            lambda d: (d / "convergence.json").write_text('{"muscles": [{"name": "x"}]}'),
            ("convergence.json", "schema"),
        ),
        (
            "json no muscles",
            lambda d: (d / "convergence.json").write_text("[]"),
            ("convergence.json", "muscles"),
        ),
        ("no geometry", lambda d: (d / "geometry.npz").unlink(), ("geometry.npz", "does not exist")),
    ],
)
def test_bad_run_folder_for_report(convergence_run, tmp_path, capsys, name, damage, expect):
    run_dir = tmp_path / "run"
    shutil.copytree(convergence_run, run_dir)
    (run_dir / "report.html").write_text("previous report")
    damage(run_dir)
    before = tree_hash(run_dir)
    code, err = run(["report", str(run_dir), "--no-progress"], capsys)
    assert code == 2 and "Traceback" not in err and "musdisc report: error: " in err
    for word in expect:
        assert word in err, (word, err)
    assert tree_hash(run_dir) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_gait_failure_leaves_the_previous_results(tmp_path, capsys):
    if not GAIT2392.exists():
        pytest.skip("shared gait2392 data not found")
    out = tmp_path / "walk"
    before = _previous_run(out)
    mot = tmp_path / "ik.mot"
    mot.write_text(textwrap.dedent(good_motion(((0, 0, 10), (0.1, 5, 20), (0.1, 10, 30)))))
    code, err = run(
        [
            "gait",
            str(GAIT2392 / "subject01_simbody.osim"),
            "--ik",
            str(mot),
            "--external-loads",
            str(GAIT2392 / "subject01_walk1_grf.xml"),
            "--out",
            str(out),
            "--no-progress",
        ],
        capsys,
    )
    assert code == 2 and "Traceback" not in err and "ik.mot" in err
    assert tree_hash(out) == before


# -- paths the operating system refuses (musdisc.io.paths): a name too long for the file system --
LONG = "n" * 300  # a name over the 255 bytes of most file systems: stat() gives ENAMETOOLONG
NEAR = "n" * 245  # a name that fits, but not with the temporary written beside it first
GRF_LONG_DATAFILE = (
    '<?xml version="1.0" encoding="UTF-8"?>\n<OpenSimDocument Version="40000"><ExternalLoads name="x">'
    "<objects/><groups/>" f"<datafile>{LONG}.mot</datafile></ExternalLoads></OpenSimDocument>\n"
)
PATH_CASES: dict[str, Case] = {
    "gait --ik name too long": Case(
        f"gait {{dir}}/none.osim --ik {{dir}}/{LONG}.mot --external-loads {{dir}}/y.xml --out {{out}}",
        ("argument --ik", "too long for the file system", "shorten the name"),
    ),
    "gait --external-loads name too long": Case(
        f"gait {{dir}}/none.osim --ik {{dir}}/x.mot --external-loads {{dir}}/{LONG}.xml --out {{out}}",
        ("argument --external-loads", "too long for the file system"),
    ),
    "lines dataset name too long": Case(
        f"lines {{dir}}/{LONG}.toml --muscle disc_to_point -n 3 --out {{out}}",
        ("argument dataset", "too long for the file system"),
        out="file",
    ),
    "convergence --out name too long": Case(
        f"convergence {{m}} --out {{dir}}/{LONG} --no-progress", ("argument --out", "too long"), out=""
    ),
    "lines --out name too long with the temporary": Case(
        f"lines {{m}} --muscle disc_to_point -n 3 --out {{dir}}/{NEAR}.csv",
        ("argument --out", "temporary", "give a shorter name"),
        out="",
    ),
    "manifest: points csv name too long": Case(
        CONV,
        ("synthetic.toml", "too long for the file system", "shorten the name"),
        manifest=(('csv = "disc_to_point_origin.csv"', f'csv = "{LONG}.csv"'),),
    ),
    "study: model name too long": Case(
        "study {dir}/s.toml --out {out}",
        ("[study] model", "too long for the file system"),
        {"s.toml": f'[study]\nname = "x"\nmodel = "{LONG}.osim"\n'},
    ),
    "gait: ExternalLoads datafile name too long": Case(
        f"gait {GAIT2392}/subject01_simbody.osim --ik {GAIT2392}/subject01_walk1_ik.mot "
        "--external-loads {dir}/grf.xml --out {out} --no-progress",
        ("grf.xml: <datafile>", "too long for the file system"),
        {"grf.xml": GRF_LONG_DATAFILE},
        needs=GAIT2392 / "subject01_simbody.osim",
    ),
}
CASES.update(PATH_CASES)  # after test_bad_input's parametrisation: these run in test_bad_path


@pytest.mark.parametrize("name", sorted(PATH_CASES))
def test_bad_path(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


# the generic study file (issue 12): refused before any work, naming the study file's table and key
_MERGE = 'muscles = ["glut_max[1-3]_l"]'
_LHDL = ROOT / "examples" / "lhdl_hip.toml"
_LHDL_GROUP = f'\n[[group]]\nname = "lhdl"\nsource = "manifest"\nmanifest = "{_LHDL}"\nframes = "ground"\n'
_SHORT_IK = (
    "walk\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\ntime\tpelvis_tilt\thip_flexion_r\n"
    "0.5\t0\t0\n2.0\t0\t0\n"
)


def _study_case(old: str, new: str, expect: tuple[str, ...], extra: dict | None = None, needs=None) -> Case:
    assert old in STUDY, old
    return Case(
        "study {dir}/s.toml --out {out} --no-progress",
        expect,
        {"s.toml": STUDY.replace(old, new, 1), **(extra or {})},
        needs=needs or GAIT2392 / "subject01_simbody.osim",
    )


STUDY_CASES: dict[str, Case] = {
    "study: a trial lacks the model's coordinates": _study_case(
        'ik = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_ik.mot"',
        'ik = "short.mot"',
        ("[[trial]] 1 ('walk1') ik = 'short.mot'", "lacks", "coordinates", "pelvis_list"),
        {"short.mot": _SHORT_IK},
    ),
    "study: a merge pattern matches no muscle": _study_case(
        _MERGE,
        'muscles = ["glmax[1-3]_l"]',
        ("[[group]] 8 ('glut_max_l') muscles", "'glmax[1-3]_l'", "matches no"),
    ),
    "study: merged bundles on different bodies": _study_case(
        _MERGE,
        'muscles = ["glut_max1_l", "vas_med_l"]',
        ("[[group]] 8 ('glut_max_l')", "glut_max1_l, vas_med_l", "different bodies", "pelvis to femur_l"),
    ),
    "study: a muscle in two groups": _study_case(
        _MERGE,
        'muscles = ["glut_max[1-3]_l", "glut_med2_l"]',
        ("[[group]] 8 ('glut_max_l') takes 'glut_med2_l'", "[[group]] 5 ('glut_med_l') takes already"),
    ),
    "study: a window without a full cycle": _study_case(
        "window = [0.5, 2.0]",
        "window = [0.5, 1.5]",
        ("[[trial]] 1 ('walk1') cycles = 'R'", "no full gait cycle of side R within 0.5-1.5 s", "0.618"),
    ),
    "study: a window outside the motion": _study_case(
        "window = [0.5, 2.0]", "window = [0.5, 9.0]", ("[[trial]] 1 ('walk1') window", "outside the motion")
    ),
    "study: cycles of no side": _study_case('cycles = "R"', 'cycles = "middle"', ("cycles", "not a side")),
    "study: a trial without window or cycles": _study_case(
        'window = [0.5, 2.0]\ncycles = "R"\n', "", ("[[trial]] 1 ('walk1') needs window",)
    ),
    "study: an unknown source": _study_case(
        'source = "merge"', 'source = "mearge"', ("[[group]] 1 ('glut_med_r') source = 'mearge'", "'merge'")
    ),
    "study: a manifest body the model lacks": _study_case(
        "reserves = 1.0\n",
        "reserves = 1.0\n",
        ("[[group]] 9 ('lhdl') bodies", "'femur'", "lacks", "bodies = { femur"),
        needs=shared_data_dir() / "lhdl_hip",
    ),
    "study: landmarks missing for the fit": _study_case(
        "reserves = 1.0\n",
        "reserves = 1.0\n",
        ("[[group]] 9 ('lhdl') landmarks.pelvis", "NOPE", "not among the landmarks"),
        needs=shared_data_dir() / "lhdl_hip",
    ),
    "study: too few landmarks for the fit": _study_case(
        "reserves = 1.0\n",
        "reserves = 1.0\n",
        ("[[group]] 9 ('lhdl') landmarks.femur", "at least 3 landmarks"),
        needs=shared_data_dir() / "lhdl_hip",
    ),
    "study: a manifest routed around bone mapped onto the model": _study_case(
        "reserves = 1.0\n",
        "reserves = 1.0\n",
        ("[[group]] 9 ('lhdl')", 'lhdl_bone.toml sets [kinematics] routing = "bone"', "frames = 'ground'",
         'use frames = "manifest"', 'routing = "straight"'),
        {"lhdl_bone.toml": _LHDL.read_text().replace('frames = "body"', 'frames = "body"\nrouting = "bone"')},
        needs=shared_data_dir() / "lhdl_hip",
    ),
    "study: body_match with a merge group": _study_case(
        "reserves = 1.0\n",
        "reserves = 1.0\nbody_match = true\n",
        ("body_match = true", "exactly one [[group]]"),
    ),
}
# the manifest cases append their group to the example (its last table is a [[group]])
_ILIACUS_MAPPED = 'muscles = ["iliacus"]\nbodies = { pelvis = "pelvis", femur = "femur_r" }\n'
_BONE = "lhdl_bone.toml"
_GROUPS = {
    "study: a manifest body the model lacks": _LHDL_GROUP + 'bodies = { pelvis = "pelvis" }\n',
    "study: landmarks missing for the fit": _LHDL_GROUP
    + 'bodies = { femur = "femur_r" }\n'
    + "landmarks = { pelvis = { NOPE = [0, 0, 0], A = [0, 1, 0], B = [1, 0, 0] } }\n",
    "study: too few landmarks for the fit": _LHDL_GROUP
    + 'bodies = { femur = "femur_r" }\nlandmarks = { femur = { HJC = [0, 0, 0] } }\n',
    "study: a manifest routed around bone mapped onto the model": _LHDL_GROUP.replace(str(_LHDL), _BONE)
    + _ILIACUS_MAPPED,
}
for _name, _text in _GROUPS.items():
    STUDY_CASES[_name].files["s.toml"] += _text
CASES.update(STUDY_CASES)


@pytest.mark.parametrize("name", sorted(STUDY_CASES))
def test_bad_generic_study(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


def test_a_manifest_routed_by_default_keeps_straight_lines_when_mapped(tmp_path, monkeypatch):
    """The LHDL manifest sets no routing, so it is routed around bone by default (bone meshes and a
    [kinematics] model); a study group that maps it onto the study's model (frames = "ground")
    cannot fit the surfaces there, so that group keeps the chapter's straight lines and says so
    (study.json groups[].routing_note), while a group with the manifest's own frames is routed."""
    if not (shared_data_dir() / "lhdl_hip").is_dir() or not (GAIT2392 / "subject01_simbody.osim").is_file():
        pytest.skip(f"shared data not found: {shared_data_dir() / 'lhdl_hip'}, {GAIT2392}")
    from musdisc.studies.chapter4 import load_study

    monkeypatch.setenv("MUSDISC_SHARED_DATA", str(shared_data_dir()))
    study = tmp_path / "s.toml"
    study.write_text(STUDY + _LHDL_GROUP + _ILIACUS_MAPPED)
    g = next(g for g in load_study(study).groups if g.name == "lhdl")
    assert g.routing == "straight" and g.members == ("iliacus",)
    assert "routed around bone by default" in g.routing_note and "frames = 'ground'" in g.routing_note


# -- a huge count in a manifest: a mesh patch's samples (the issue's ``samples = 2e9``) -------------
HUGE_CASES: dict[str, Case] = {
    f"manifest: mesh_patch samples = {n}": Case(
        CONV,
        ("muscle 'disc_to_point'", expect),
        {"bone.vtk": BOX_VTK},
        manifest=(
            (
                'csv = "disc_to_point_origin.csv"',
                f'mesh_patch = {{ mesh = "bone.vtk", faces = [0, 1], samples = {n} }}',
            ),
        ),
    )
    for n, expect in (("2000000000", "more than 1000000 points"), ("2e9", "samples must be an integer"))
}
CASES.update(HUGE_CASES)


@pytest.mark.parametrize("name", sorted(HUGE_CASES))
def test_huge_manifest_count(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


# -- Monte Carlo: sample counts, seeds, batches and workers from the command line or the file ------
MC_STUDY = (ROOT / "examples" / "abductor_weakness.toml").read_text()
MC = "montecarlo {dir}/mc.toml --out {out} --workers 0 --no-progress"


def _mc_case(extra: str, expect: tuple[str, ...], old: str = "", new: str = "") -> Case:
    assert old in MC_STUDY, old
    files = {"mc.toml": MC_STUDY.replace(old, new, 1)}
    return Case(MC + extra, expect, files, needs=GAIT2392 / "subject01_simbody.osim")


MC_CASES: dict[str, Case] = {
    "montecarlo --samples 1e11": _mc_case(" --samples 100000000000", ("--samples", "more than 1,000,000")),
    "montecarlo [sampling] samples = 1e11": _mc_case(
        "",
        ("mc.toml", "[sampling] samples", "more than 1,000,000"),
        "samples = 200",
        "samples = 100000000000",
    ),
    "montecarlo --samples 5": _mc_case(" --samples 5", ("--samples = 5", "fewer than", "at least 14")),
    "montecarlo --samples -5": _mc_case(" --samples -5", ("--samples = -5", "at least 14")),
    "montecarlo --samples 1e3": _mc_case(" --samples 1e3", ("--samples", "'1e3'")),
    "montecarlo [sampling] samples text": _mc_case(
        "", ("mc.toml", "samples"), "samples = 200", 'samples = "many"'
    ),
    "montecarlo --seed -1": _mc_case(" --seed -1", ("mc.toml", "--seed = -1", ">= 0")),
    "montecarlo [sampling] seed = -1": _mc_case(
        "", ("[sampling] seed = -1", ">= 0"), "seed = 5", "seed = -1"
    ),
    "montecarlo --batch-size 0": _mc_case(" --batch-size 0", ("--batch-size = 0", "at least 1")),
    "montecarlo --workers -2": _mc_case(" --workers -2", ("--workers", "'-2'", "0 to run without Dask")),
    "montecarlo --workers 1.5": _mc_case(" --workers 1.5", ("--workers", "'1.5'", "whole number")),
    "montecarlo --workers 100000": _mc_case(
        " --workers 100000", ("--workers", "'100000'", "per core", "--scheduler")
    ),
    "montecarlo --resume without a run": _mc_case(" --resume", ("--resume", "no run.json")),
    "montecarlo --out is a file": Case(
        "montecarlo {dir}/mc.toml --out {dir}/taken", ("taken is an existing file",), FILE, out=""
    ),
}
CASES.update(MC_CASES)


@pytest.mark.parametrize("name", sorted(MC_CASES))
def test_bad_montecarlo(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


def test_montecarlo_values_held_in_memory_are_bounded():
    from musdisc.errors import InputError
    from musdisc.studies.montecarlo import MAX_SAMPLE_VALUES, _check_samples

    n, columns = 200_000, MAX_SAMPLE_VALUES // 200_000 + 1  # many attachment points moved each
    with pytest.raises(InputError, match=r"mc.toml: --samples = 200000 samples x \d+ sampled columns"):
        _check_samples(Path("mc.toml"), n, columns, 1, "--samples")
    _check_samples(Path("mc.toml"), n, MAX_SAMPLE_VALUES // n, 1, "--samples")  # at the limit: fine


# -- an output file that is one of the command's inputs: refused, the input left as it was ---------
INPUT_AS_OUTPUT: dict[str, Case] = {
    "lines --out is the manifest": Case(
        "lines {m} --muscle disc_to_point -n 3 --out {m}",
        ("--out", "is the dataset", "another file name"),
        out="",
    ),
    "lines --out is a points file": Case(
        "lines {m} --muscle disc_to_point -n 3 --out {dir}/disc_to_point_origin.csv",
        ("--out", "the points file of muscle 'disc_to_point'", "another file name"),
        out="",
    ),
    "momentarms --out is the motion": Case(
        "momentarms {model} --motion {dir}/m.mot --out {dir}/m.mot",
        ("--out", "is the motion", "another file name"),
        {"m.mot": good_motion()},
        out="",
        needs=ARM26,
    ),
    "momentarms --out is the model": Case(
        "momentarms {dir}/arm26.osim --motion {dir}/m.mot --out {dir}/arm26.osim",
        ("--out", "is the model", "another file name"),
        {"m.mot": good_motion(), "arm26.osim": ARM26.read_bytes() if ARM26.exists() else b""},
        out="",
        needs=ARM26,
    ),
}
CASES.update(INPUT_AS_OUTPUT)


@pytest.mark.parametrize("name", sorted(INPUT_AS_OUTPUT))
def test_an_output_that_is_an_input(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


def test_build_refuses_to_write_over_its_base_model(tmp_path, capsys, monkeypatch):
    model = shared_data_dir() / "lhdl_hip" / "opensim" / "LHDL_hip_r_v4.osim"
    if not model.exists():
        pytest.skip(f"shared data not found: {model}")
    base = tmp_path / "base.osim"
    shutil.copyfile(model, base)
    text = _LHDL.read_text()
    assert 'model = "opensim/LHDL_hip_r_v4.osim"' in text
    manifest = tmp_path / "lhdl.toml"
    manifest.write_text(text.replace('model = "opensim/LHDL_hip_r_v4.osim"', f'model = "{base}"'))
    before = tree_hash(tmp_path)
    monkeypatch.setenv("MUSDISC_SHARED_DATA", str(shared_data_dir()))
    code, err = run(["build", str(manifest), "--lines", "3", "--osim", str(base)], capsys)
    assert code == 2 and "Traceback" not in err
    assert f"--osim {base} is the [kinematics] model" in err and "another file name" in err, err
    assert tree_hash(tmp_path) == before


# -- a folder given for an input file, a file for an input folder: refused at parsing ---------------
DIRS = {"d.osim/keep": "", "d.mot/keep": "", "d.toml/keep": "", "d.xml/keep": ""}
KIND_CASES: dict[str, Case] = {
    "gait model is a folder": Case(
        "gait {dir}/d.osim --ik {dir}/d.mot --external-loads {dir}/d.xml --out {out}",
        ("argument model", "d.osim is a folder, not a file", "the OpenSim model file"),
        DIRS,
    ),
    "gait --ik is a folder": Case(
        "gait {model} --ik {dir}/d.mot --external-loads {dir}/d.xml --out {out}",
        ("argument --ik", "d.mot is a folder", "the motion file"),
        DIRS,
        needs=ARM26,
    ),
    "gait --external-loads is a folder": Case(
        "gait {model} --ik {model} --external-loads {dir}/d.xml --out {out}",
        ("argument --external-loads", "d.xml is a folder", "ExternalLoads .xml"),
        DIRS,
        needs=ARM26,
    ),
    "gait --actuators is a folder": Case(
        "gait {model} --ik {model} --external-loads {model} --actuators {dir}/d.xml --out {out}",
        ("argument --actuators", "d.xml is a folder", "actuator set"),
        DIRS,
        needs=ARM26,
    ),
    "momentarms --motion is a folder": Case(
        "momentarms {model} --motion {dir}/d.mot --out {out}",
        ("argument --motion", "d.mot is a folder", "the motion file"),
        DIRS,
        out="file",
        needs=ARM26,
    ),
    "study file is a folder": Case(
        "study {dir}/d.toml --out {out}", ("argument study", "d.toml is a folder", "the study file"), DIRS
    ),
    "montecarlo study file is a folder": Case(
        "montecarlo {dir}/d.toml --out {out}",
        ("argument study", "d.toml is a folder", "the study file"),
        DIRS,
    ),
    "validate --fibres is a file": Case(
        "validate {m} --fibres {m} --out {out}",
        ("argument --fibres", "is a file, not a folder", "Results_*.mat"),
    ),
    "validate --literature is a file": Case(
        "validate {m} --fibres {dir} --literature {m} --out {out}",
        ("argument --literature", "is a file, not a folder", "published curves"),
    ),
}
CASES.update(KIND_CASES)


@pytest.mark.parametrize("name", sorted(KIND_CASES))
def test_a_folder_for_a_file_or_a_file_for_a_folder(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


def test_a_closed_output_pipe_is_no_traceback_and_no_error(tmp_path):
    """``musdisc fit --json | head -1``: the reader closing the pipe ends the command quietly with
    128 + SIGPIPE (it printed 'musdisc fit: error: Broken pipe', or Python's 'Exception ignored')."""
    import os
    import subprocess
    import sys

    from musdisc.cli import EXIT_BROKEN_PIPE

    r, w = os.pipe()
    os.close(r)  # nobody reads: the first write fails with EPIPE
    try:
        p = subprocess.run(
            [sys.executable, "-m", "musdisc", "fit", str(SYNTHETIC / "synthetic.toml"), "--json"],
            stdout=w,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
        )
    finally:
        os.close(w)
    assert p.returncode == EXIT_BROKEN_PIPE, p.stderr
    assert "Traceback" not in p.stderr and "error" not in p.stderr.lower(), p.stderr
    assert "Exception ignored" not in p.stderr, p.stderr


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_killed_run_leaves_the_previous_results_and_no_temporaries(tmp_path, sig):
    """``kill`` (or ``timeout``) and Ctrl-C during ``musdisc demo``: the temporary run folder is
    deleted, the previous results stay byte for byte, the status is 128 + the signal, no traceback."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from musdisc.cli import EXIT_INTERRUPTED, EXIT_TERMINATED

    out = tmp_path / "demo"
    before = _previous_run(out)
    p = subprocess.Popen(
        [sys.executable, "-m", "musdisc", "demo", "--out", str(out), "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # wait until the run writes into its temporary folder (a wait, not a timed assertion)
        deadline = time.monotonic() + 600
        while not any(q.name.endswith(".tmp") for q in tmp_path.iterdir()):
            assert p.poll() is None, p.stderr.read() if p.stderr else ""
            assert time.monotonic() < deadline, "the demo never started writing"
            time.sleep(0.05)
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
    expected = EXIT_TERMINATED if sig == "SIGTERM" else EXIT_INTERRUPTED
    # after Ctrl-C the process exits with 130; once in a CI run of many (a loaded machine) it ended
    # killed by SIGINT (-2) after its clean-up and message: to a shell both are status 130
    assert p.returncode == expected or (sig == "SIGINT" and p.returncode == -signal.SIGINT), err
    assert "Traceback" not in err and "the output location is as it was" in err, err
    assert tree_hash(out) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["demo"], os.listdir(tmp_path)


def test_a_run_killed_by_sigkill_is_cleaned_up_by_the_next_run(tmp_path, capsys):
    """``kill -9`` (or the out-of-memory killer) during ``musdisc demo`` leaves the run's temporary
    folder beside the output (nothing can clean up); the next run into the same output removes it,
    says so, and writes a complete set."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from musdisc.io.run_output import MARKER

    out = tmp_path / "demo"
    before = _previous_run(out)
    p = subprocess.Popen(
        [sys.executable, "-m", "musdisc", "demo", "--out", str(out), "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # wait until the run writes into its temporary folder (a wait, not a timed assertion),
        # then freeze it there and kill it
        deadline = time.monotonic() + 600
        while not [q for q in tmp_path.iterdir() if q.name.endswith(".tmp") and (q / MARKER).exists()]:
            assert p.poll() is None, "the demo ended before it could be killed"
            assert time.monotonic() < deadline, "the demo never started writing"
            time.sleep(0.05)
        p.send_signal(signal.SIGSTOP)
        stale = [q for q in tmp_path.iterdir() if q.name.endswith(".tmp")]
        assert p.poll() is None and len(stale) == 1, os.listdir(tmp_path)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == -signal.SIGKILL
    assert stale[0].is_dir()  # what a SIGKILL leaves
    assert tree_hash(out) == before  # the previous results are as they were
    code, err = run(["demo", "--out", str(out), "--no-progress"], capsys)
    assert code == 0, err
    assert f"removed {stale[0]}" in err and "killed before it could clean up" in err, err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["demo"], os.listdir(tmp_path)
    names = {"convergence.json", "figures", "geometry.npz", "muscles.csv", "report.html", "sweep.csv"}
    assert names <= {q.name for q in out.iterdir()} and MARKER not in os.listdir(out)
    assert "previous report" not in (out / "report.html").read_text()
    assert any((out / "figures").iterdir())


# -- a folder output whose entry would replace an input: refused, inputs and output unchanged -------
_SWEEP_AS_POINTS = (('csv = "disc_to_point_origin.csv"', 'csv = "sweep.csv"'),)
FOLDER_OUTPUT_INPUTS: dict[str, Case] = {
    "convergence --out holds a points file named like an output": Case(
        "convergence {m} --muscle disc_to_point --out {dir}",
        ("--out", "this run writes sweep.csv there", "is the points file of muscle", "another folder"),
        {"sweep.csv": (SYNTHETIC / "disc_to_point_origin.csv").read_text()},
        manifest=_SWEEP_AS_POINTS,
    ),
}
CASES.update(FOLDER_OUTPUT_INPUTS)


@pytest.mark.parametrize("name", sorted(FOLDER_OUTPUT_INPUTS))
def test_a_folder_output_that_would_replace_an_input(name, tmp_path, capsys, monkeypatch):
    test_bad_input(name, tmp_path, capsys, monkeypatch)


def test_the_swap_refuses_an_entry_that_would_replace_an_input(tmp_path, capsys, monkeypatch):
    """The names checked before the run miss one (here: none is known): the run's entries are
    checked against the files it read before anything is renamed; exit 2, nothing changed."""
    from musdisc import cli

    monkeypatch.setattr(cli, "CONVERGENCE_OUTPUTS", ())
    work = tmp_path / "work"
    shutil.copytree(SYNTHETIC, work)
    manifest = work / "synthetic.toml"
    old, new = _SWEEP_AS_POINTS[0]
    manifest.write_text(manifest.read_text().replace(old, new))
    shutil.copyfile(work / "disc_to_point_origin.csv", work / "sweep.csv")
    before = tree_hash(work)
    code, err = run(["convergence", str(manifest), "--muscle", "disc_to_point", "--out", str(work)], capsys)
    assert code == 2 and "Traceback" not in err, err
    said = f"--out {work}: this run writes sweep.csv there, and {work / 'sweep.csv'} is the points file"
    assert said in err, err
    assert tree_hash(work) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]


def test_gait_refuses_to_replace_the_loads_datafile_in_its_output_folder(tmp_path, capsys):
    """``musdisc gait ... --out DIR`` where DIR holds the ExternalLoads' datafile under the name of
    one of gait's results (joint_reaction.sto): read through the xml, so found at the swap."""
    from walking_data import ACT, GRF, IK, MODEL

    for f in (MODEL, IK, GRF, ACT):
        if not f.exists():
            pytest.skip(f"shared data not found: {f}")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for f in (MODEL, IK, ACT):
        shutil.copyfile(f, run_dir / f.name)
    shutil.copyfile(GRF.with_suffix(".mot"), run_dir / "joint_reaction.sto")
    xml = GRF.read_text()
    assert "<datafile> subject01_walk1_grf.mot </datafile>" in xml
    (run_dir / GRF.name).write_text(xml.replace("subject01_walk1_grf.mot", "joint_reaction.sto"))
    before = tree_hash(run_dir)
    argv = [
        "gait", str(run_dir / MODEL.name), "--ik", str(run_dir / IK.name),
        "--external-loads", str(run_dir / GRF.name), "--actuators", str(run_dir / ACT.name),
        "--t0", "0.5", "--t1", "0.6", "--out", str(run_dir), "--no-progress",
    ]  # fmt: skip
    code, err = run(argv, capsys)
    assert code == 2 and "Traceback" not in err, err
    assert "this run writes joint_reaction.sto there" in err and "is the motion file it reads" in err, err
    assert tree_hash(run_dir) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_study_refuses_to_replace_its_actuator_set_in_its_output_folder(tmp_path, capsys, monkeypatch):
    """A study given the study_actuators.xml of an earlier run in its --out folder (the run writes
    that name, with the reserves): refused before the work, the folder unchanged."""
    from walking_data import ACT

    study = ROOT / "examples" / "gait2392_walking.toml"
    if not ACT.exists():
        pytest.skip(f"shared data not found: {ACT}")
    monkeypatch.setenv("MUSDISC_SHARED_DATA", str(shared_data_dir()))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copyfile(ACT, run_dir / "study_actuators.xml")
    old = 'actuators = "${MUSDISC_SHARED_DATA}/gait2392/gait2392_SO_Residual_Actuators.xml"'
    text = study.read_text()
    assert old in text and "reserves = 1.0" in text
    p = tmp_path / "study.toml"
    p.write_text(text.replace(old, f'actuators = "{run_dir / "study_actuators.xml"}"'))
    before = tree_hash(run_dir)
    code, err = run(["study", str(p), "--out", str(run_dir), "--no-progress"], capsys)
    assert code == 2 and "Traceback" not in err, err
    assert "this run writes study_actuators.xml there" in err and "is the actuator set it reads" in err, err
    assert tree_hash(run_dir) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run", "study.toml"]
