"""The HTML report (musdisc.report.convergence) and the chapter's reference numbers (musdisc.studies.thesis).

Two fixtures feed the report: the real pipeline (musdisc.discretise.convergence.run_dataset on a small
in-memory dataset; skipped with a reason if that module cannot be imported) and a hand-built
convergence.json / geometry.npz made directly from musdisc._core.Muscle, following the schema,
with two poses so that the over-poses error bars are drawn too.
"""

from __future__ import annotations

import html
import json
import math
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from musdisc import _core
from musdisc.discretise.convergence import _sweep  # the sweep tables exactly as the pipeline writes them
from musdisc.errors import MalformedFileError, MissingFileError
from musdisc.report import convergence as report
from musdisc.report import convergence_figures, geometry_figure
from musdisc.studies import thesis
from musdisc.studies.thesis import table1_match, table1_row

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SCHEMES = ("strips", "equal-area")
DENSITIES = tuple(round(0.05 * k, 2) for k in range(1, 21))
HJC = np.array([0.0, 0.0, -0.02])
PROVENANCE = "Made by tests/test_report.py: analytic patches & lines <not anatomy>."
LICENCE = 'CC0 1.0 (public domain), "generated" data.'


# -- geometry shared by both fixtures --------------------------------------------------------
def _plane(centre, u, v, nu, nv, bulge=0.0) -> np.ndarray:
    a, b = np.meshgrid(np.linspace(-0.5, 0.5, nu), np.linspace(-0.5, 0.5, nv))
    u, v = np.asarray(u, float), np.asarray(v, float)
    n = np.cross(u, v)
    n /= np.linalg.norm(n)
    pts = centre + a.ravel()[:, None] * u + b.ravel()[:, None] * v
    return pts + bulge * (a.ravel() ** 2)[:, None] * n


def _curve(p0, p1, bend, k=15) -> np.ndarray:
    t = np.linspace(0, 1, k)[:, None]
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return p0 * (1 - t) + p1 * t + np.asarray(bend, float) * (t * (1 - t) * (t - 0.3))


def _blob(centre, r, k=6) -> np.ndarray:
    ang = 2 * np.pi * np.arange(k) / k
    return np.asarray(centre, float) + r * np.stack([np.cos(ang), np.sin(ang), 0.3 * ang], 1)


def muscle_geometry() -> dict[str, dict]:
    """Three muscles, metres: a plane-line (gluteus maximus), a plane-point (gluteus medius)
    and a point-point (psoas major, no Table 1 row; no judged moment)."""
    return {
        "gluteus_maximus": {
            "origin": [
                (_plane([-0.05, 0.06, 0.09], [0.08, 0.0, 0.01], [0.0, 0.02, 0.045], 9, 5, 0.004), "plane")
            ],
            "insertion": [(_curve([0.015, 0.01, -0.07], [0.02, 0.015, -0.11], [0.0, 0.03, 0.0]), "line3")],
            "pcsa_cm2": 30.0,
        },
        "gluteus_medius": {
            "origin": [(_plane([0.02, 0.0, 0.12], [0.06, 0.0, 0.0], [0.0, 0.035, 0.01], 7, 5), "plane")],
            "insertion": [(_blob([0.04, 0.0, -0.03], 0.002), "point")],
            "pcsa_cm2": 25.0,
        },
        "psoas_major": {
            "origin": [(_blob([0.0, 0.05, 0.2], 0.002), "point")],
            "insertion": [(_blob([0.01, 0.02, -0.05], 0.002), "point")],
            "pcsa_cm2": 10.0,
        },
    }


def meshes():
    """A finely tessellated 'pelvis' (more faces than the report may draw) and a 'femur'."""
    trimesh = pytest.importorskip("trimesh")
    pelvis = trimesh.creation.icosphere(subdivisions=5, radius=0.09)
    pelvis.apply_translation([0.0, 0.02, 0.12])
    femur = trimesh.creation.cylinder(radius=0.015, height=0.25, sections=24)
    femur.apply_translation([0.02, 0.0, -0.1])
    return {
        "pelvis": (np.asarray(pelvis.vertices), np.asarray(pelvis.faces, dtype=np.int64)),
        "femur": (np.asarray(femur.vertices), np.asarray(femur.faces, dtype=np.int64)),
    }


def _poses(n_poses: int) -> tuple[list[str], np.ndarray]:
    names = ["reference", "hip_flexion_max", "hip_abduction_max"][:n_poses]
    out = []
    for k in range(n_poses):
        a = np.radians([0.0, 35.0, -25.0][k])
        r = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        t = np.eye(4)
        t[:3, :3] = r
        t[:3, 3] = HJC - r @ HJC  # rotation of the insertion body about the hip centre
        out.append(t)
    return names, np.array(out)


# -- the hand-built fixture ------------------------------------------------------------------
def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _vectors(y, n) -> dict:
    y = np.asarray(y)
    return {
        "n": int(n),
        "force_N": y[0:3],
        "moment_origin_Nm": y[3:6],
        "force_insertion_N": y[6:9],
        "moment_insertion_Nm": y[9:12],
        "moments_about": {"HJC": {"origin_bone_Nm": y[12:15], "insertion_bone_Nm": y[15:18]}},
    }


def fabricate(out_dir: Path, *, n_poses: int = 2, only: tuple[str, ...] | None = None) -> dict:
    """convergence.json and geometry.npz for muscle_geometry(), straight from the Rust core."""
    names, poses = _poses(n_poses)
    conv_muscles, geo = [], {}
    slots = ["origin", "insertion", "HJC@origin_bone", "HJC@insertion_bone"]
    for name, g in muscle_geometry().items():
        if only is not None and name not in only:
            continue
        core = _core.Muscle(
            [(p, s, s == "line3") for p, s in g["origin"]],
            [(p, s, s == "line3") for p, s in g["insertion"]],
        )
        force = g["pcsa_cm2"] * 30.0
        res = {
            s: core.convergence(
                force,
                poses=poses,
                refs=HJC[None, :],
                ref_bodies=["insertion"],
                densities=np.array(DENSITIES),
                scheme=s,
            )
            for s in SCHEMES
        }
        main = res["equal-area"]
        pose_entries = []
        for p, pname in enumerate(names):
            pc = main[p]
            e = dict(pc["errors"])
            entry = {
                "pose": pname,
                "n_large": pc["n_large"],
                "density_converged": pc["density_converged"],
                "n_converged": pc["n_converged"],
                "n_reduced": pc["n_reduced"],
                "converged": pc["density_converged"] is not None,
                **e,
                "judged": dict(zip(slots, pc["judged"], strict=True)),
                "large": _vectors(pc["y_large"], pc["n_large"]),
                "reduced": _vectors(pc["y_reduced"], pc["n_reduced"]),
                "schemes": {
                    s: {
                        "n_large": r[p]["n_large"],
                        "n_reduced": r[p]["n_reduced"],
                        "density_converged": r[p]["density_converged"],
                        "n_converged": r[p]["n_converged"],
                        "e_a_moment_Nm": r[p]["errors"]["e_a_moment_Nm"],
                        "e_r_moment_pct": r[p]["errors"]["e_r_moment_pct"],
                        "e_r_force_pct": r[p]["errors"]["e_r_force_pct"],
                        "sweep": _sweep(r[p]),
                    }
                    for s, r in res.items()
                },
            }
            pose_entries.append(entry)
        fits = []
        for f in core.fits:
            pts = g[f["side"]][f["index"]][0]
            fits.append(
                {
                    "side": f["side"],
                    "index": f["index"],
                    "name": f"{f['side']}_{f['index']}",
                    "source": f"test fixture: {name} {f['side']}",
                    "shape": f["shape"],
                    "n_points": len(pts),
                    "rms_mm": 1e3 * f["rms"],
                    "max_residual_mm": 1e3 * f["max_residual"],
                    "extents_mm": [1e3 * v for v in f["extents"]],
                    "area_mm2": 1e6 * f["area"] if "area" in f else None,
                    "arc_length_mm": 1e3 * f["arc_length"] if "arc_length" in f else None,
                }
            )
            base = f"muscle/{name}/fit/{f['side']}/{f['index']}"
            geo[f"muscle/{name}/points/{f['side']}/{f['index']}"] = pts
            geo[f"{base}/centroid"] = np.asarray(f["centroid"])
            for kind in ("curve", "polygon"):
                if kind in f:
                    geo[f"{base}/{kind}"] = np.asarray(f[kind])
        ref0 = main[0]
        geo[f"muscle/{name}/lines_large"] = core.lines(ref0["n_large"], "equal-area")
        geo[f"muscle/{name}/lines_reduced"] = core.lines(ref0["n_reduced"], "equal-area")
        # gluteus medius: table1 left null, so the report must look it up in musdisc.studies.thesis
        t1 = None if name == "gluteus_medius" else table1_row(name)
        conv_muscles.append(
            {
                "name": name,
                "origin_shapes": [f["shape"] for f in core.fits if f["side"] == "origin"],
                "insertion_shapes": [f["shape"] for f in core.fits if f["side"] == "insertion"],
                "via_shapes": [],
                "min_lines": ref0["n_reduced"],
                "rank": ref0["rank"],
                "longest_mm": 1e3 * core.longest,
                "pcsa_cm2": g["pcsa_cm2"],
                "max_force_N": force,
                "sigma_N_per_cm2": 30.0,
                "bundles": [list(b) for b in core.bundles],
                "fits": fits,
                "table1": t1,
                "rank_note": f"rank note of {name}: rank(A) = {ref0['rank']}.",
                "poses": pose_entries,
            }
        )
    for mname, (v, f) in meshes().items():
        geo[f"mesh/{mname}/vertices"] = v
        geo[f"mesh/{mname}/faces"] = f
    conv = _clean(
        {
            "musdisc_version": "0.1.0",
            "created": "2026-01-01T00:00:00+00:00",
            "dataset": {
                "name": "report test fixture",
                "source": "tests/test_report.py",
                "provenance": PROVENANCE,
                "licence": LICENCE,
                "synthetic": True,
            },
            "settings": {
                "scheme": "equal-area",
                "schemes": list(SCHEMES),
                "tolerance": 0.05,
                "densities_per_mm": list(DENSITIES),
                "large_density_per_mm": 1.0,
                "rank_rtol": 1e-8,
            },
            "reference_points": {"HJC": {"body": "femur", "point_m": HJC}},
            "muscles": conv_muscles,
        }
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "convergence.json").write_text(json.dumps(conv, indent=1), encoding="utf-8")
    np.savez_compressed(out_dir / "geometry.npz", **geo)
    return conv


def run_pipeline(out_dir: Path) -> dict:
    """The same muscles through musdisc.discretise.convergence.run_dataset."""
    try:
        from musdisc.model import Area, Dataset, Mesh, Muscle
        from musdisc.studies.chapter3 import run_dataset
    except ImportError as exc:  # pragma: no cover - the module is part of the package
        pytest.skip(f"musdisc.discretise.convergence.run_dataset is not available: {exc}")
    muscles = []
    for name, g in muscle_geometry().items():
        muscles.append(
            Muscle(
                name=name,
                origins=tuple(
                    Area(f"Ori_{k + 1}", p, "pelvis", f"fixture {name}", s, s == "line3")
                    for k, (p, s) in enumerate(g["origin"])
                ),
                insertions=tuple(
                    Area(f"Ins_{k + 1}", p, "femur", f"fixture {name}", s, s == "line3")
                    for k, (p, s) in enumerate(g["insertion"])
                ),
                pcsa_m2=g["pcsa_cm2"] * 1e-4,
            )
        )
    ds = Dataset(
        name="report test fixture (pipeline)",
        muscles=tuple(muscles),
        meshes=tuple(Mesh(n, v, f, body=n) for n, (v, f) in meshes().items()),
        reference_points={"HJC": ("femur", HJC)},
        provenance=PROVENANCE,
        licence=LICENCE,
        source="tests/test_report.py",
        synthetic=False,
    )
    return run_dataset(ds, out_dir, densities=DENSITIES, tolerance=0.05)


@pytest.fixture(scope="module", params=["pipeline", "fabricated"])
def built(request, tmp_path_factory) -> tuple[Path, dict]:
    """(out_dir, convergence.json) with the report written."""
    out = tmp_path_factory.mktemp(request.param)
    conv = run_pipeline(out) if request.param == "pipeline" else fabricate(out)
    conv = json.loads((out / "convergence.json").read_text(encoding="utf-8"))
    report.write_report(out)
    return out, conv


# -- parsing the page --------------------------------------------------------------------------
class _Page(HTMLParser):
    """Headings, tables (rows of cell texts) and image sources of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.heading = ""
        self.tables: list[tuple[str, list[list[str]]]] = []
        self.imgs: list[str] = []
        self._in_h = False
        self._cell: list[str] | None = None
        self._row: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag in ("h2", "h3"):
            self._in_h, self.heading = True, ""
        elif tag == "table":
            self.tables.append((self.heading, []))
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.imgs.append(dict(attrs)["src"])

    def handle_endtag(self, tag):
        if tag in ("h2", "h3"):
            self._in_h = False
        elif tag in ("td", "th") and self._row is not None and self._cell is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[-1][1].append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._in_h:
            self.heading += data
        if self._cell is not None:
            self._cell.append(data)


def parse(out: Path) -> tuple[str, _Page]:
    text = (out / "report.html").read_text(encoding="utf-8")
    page = _Page()
    page.feed(text)
    return text, page


def table(page: _Page, heading_part: str) -> list[list[str]]:
    """Body rows (header row dropped) of the first table under a heading containing the text."""
    for head, rows in page.tables:
        if heading_part in head:
            return rows[1:]
    raise AssertionError(f"no table under a heading with {heading_part!r}")


# -- thesis.py ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, row",
    [
        ("gluteus_maximus", "Gluteus Max"),
        ("R_M081_Glut_Max", "Gluteus Max"),
        ("glut_max", "Gluteus Max"),
        ("glut_max2_r", "Gluteus Max"),
        ("GluteusMaximus", "Gluteus Max"),
        ("R_M082_Glut_Med", "Gluteus Med"),
        ("glut_min1", "Gluteus Min"),
        ("iliacus", "Iliacus (prox)"),
        ("iliacus_dist", "Iliacus (dist)"),
        ("add_mag3", "Adductor Magn"),
        ("bifemsh_r", "Biceps Fem CB"),
        ("bifemlh_r", "Biceps Fem CL"),
        ("vastus_medialis", "Vastus Med"),
        ("tib_ant", "Tibialis Ant (prox)"),
        ("piriformis", "Pyriform"),
        ("peri", "Pyriform"),
        ("tensor_fasciae_latae", "Tensor Fasc Lat"),
        ("psoas_major", None),
        ("R_M090_Psoas_maj", None),
        ("quadriceps_femoris", None),
        ("obturator_internus", None),
        ("", None),
    ],
)
def test_table1_match(name, row):
    assert table1_match(name) == row


def test_table1_row_is_the_printed_row_and_a_copy():
    r = table1_row("gluteus_maximus")
    assert r == {"muscle": "Gluteus Max", "origin": "Plane", "insertion": "Line (3)", "min_lines": 6}
    r["min_lines"] = 99
    assert table1_row("glut_max")["min_lines"] == 6
    assert table1_row("psoas_major") is None
    assert table1_row("vas_med") == {
        "muscle": "Vastus Med",
        "origin": "Line (3)",
        "insertion": "Point",
        "min_lines": 3,
    }


def test_table1_as_printed():
    assert len(thesis.TABLE1) == 31
    labels = [r["muscle"] for r in thesis.TABLE1]
    assert len(set(labels)) == 31
    assert "Iliacus (prox)" in labels and not any(m.startswith("lliacus") for m in labels)
    shapes = {"Point", "Line (1)", "Line (3)", "Plane"}
    assert all(r["origin"] in shapes and r["insertion"] in shapes for r in thesis.TABLE1)
    assert max(r["min_lines"] for r in thesis.TABLE1) == 6
    # point-point muscles are single lines (chapter: "represented by a single line of action")
    assert all(r["min_lines"] == 1 for r in thesis.TABLE1 if r["origin"] == r["insertion"] == "Point")
    assert thesis.TABLE1_SAMPLES["Gluteus Max"] == 2 and thesis.TABLE1_SAMPLES["Pyriform"] == 3
    assert thesis.TABLE1_SAMPLES["Gluteus Med"] == 4
    # every row is reachable by its own label
    assert all(table1_match(m) == m for m in labels)


def test_headline_numbers():
    h = thesis.HEADLINE
    assert h["convergence_density_per_mm"] == {"mean": 0.35, "sd": 0.17, "max": 0.76, "tolerance": 0.05}
    assert h["large_n_range"] == (41, 293)
    assert h["force_error_bound_pct"] == 1.0
    rp = thesis.REFERENCE_POSE
    assert (rp["e_r_broad_pct"]["mean"], rp["e_r_broad_pct"]["min"], rp["e_r_broad_pct"]["max"]) == (
        34.0,
        14.0,
        60.0,
    )
    assert (rp["e_r_overall_pct"]["mean"], rp["e_r_overall_pct"]["min"], rp["e_r_overall_pct"]["max"]) == (
        40.0,
        14.0,
        75.0,
    )
    assert (rp["e_a_broad_Nm"]["min"], rp["e_a_broad_Nm"]["max"]) == (0.4, 3.4)
    rom = {(r["joint"], r["dof"][:4]): (r["min_deg"], r["max_deg"]) for r in thesis.TABLE2}
    assert rom[("Hip", "Exte")] == (-12.0, 121.0)
    assert rom[("Knee", "Flex")] == (-141.0, 0.0)
    assert rom[("Ankle", "Plan")] == (-54.0, 12.0)
    assert "Chapter 3" in thesis.__doc__


# -- the report -----------------------------------------------------------------------------------
def test_report_has_every_muscle_and_table_row(built):
    out, conv = built
    text, page = parse(out)
    ds = conv["dataset"]
    assert ds["name"] in html.unescape(text)
    assert html.escape(ds["provenance"]) in text and html.escape(ds["licence"]) in text
    assert ("SYNTHETIC DATA" in text) == bool(ds["synthetic"])
    for m in conv["muscles"]:
        assert m["name"] in text
    names = [m["name"] for m in conv["muscles"]]

    t1 = table(page, "Table 1")
    assert [r[0] for r in t1] == names
    by = {r[0]: r for r in t1}
    assert by["gluteus_maximus"][6:10] == ["Gluteus Max", "Plane", "Line (3)", "6"]
    assert by["gluteus_medius"][6:10] == ["Gluteus Med", "Plane", "Point", "4"]
    assert by["psoas_major"][6] == "no row"
    for m in conv["muscles"]:
        assert by[m["name"]][4] == str(m["rank"]) and by[m["name"]][5] == str(m["min_lines"])
        assert " ".join(m["rank_note"].split()) in by[m["name"]][-1]

    fits = table(page, "Fit quality")
    assert len(fits) == sum(len(m["fits"]) for m in conv["muscles"])
    assert {r[3] for r in fits} >= {"Plane", "Point", "Line (3)"}

    schemes = table(page, "Sampling schemes")
    assert len(schemes) == len(names) * 2
    assert {r[1].split()[0] for r in schemes} == {"strips", "equal-area"}

    errs = table(page, "Errors per muscle and pose")
    expected = [
        (m["name"], p["pose"], str(p["n_large"]), str(p["n_reduced"]))
        for m in conv["muscles"]
        for p in m["poses"]
    ]
    assert [tuple(r[:4]) for r in errs] == expected
    for r, p in zip(errs, [p for m in conv["muscles"] for p in m["poses"]], strict=True):
        assert float(r[8]) == pytest.approx(p["e_r_force_pct"], rel=5e-3, abs=1e-12)
        if p["n_converged"] is not None:
            assert r[5] == str(p["n_converged"])
    assert "How to read this" in text
    assert "0.35 &plusmn; 0.17" in text  # the chapter's convergence numbers are quoted


def test_report_figures_exist_and_are_real_pngs(built):
    out, conv = built
    _, page = parse(out)
    assert page.imgs, "no figure referenced"
    for src in page.imgs:
        assert not Path(src).is_absolute() and src.startswith("figures/")
        data = (out / src).read_bytes()
        assert data[:8] == PNG_SIGNATURE, src
        assert len(data) > 5000, f"{src} is only {len(data)} bytes"
    n = len(conv["muscles"])
    assert sum(s.startswith("figures/fig3_") for s in page.imgs) == n
    assert sum(s.startswith("figures/fig2_") for s in page.imgs) == n
    assert sum(s.startswith("figures/fig4_") for s in page.imgs) == 1
    on_disk = {f"figures/{p.name}" for p in (out / "figures").iterdir()}
    assert on_disk == set(page.imgs)  # nothing stray, nothing missing
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries


def test_force_error_sentence(built):
    out, conv = built
    text, _ = parse(out)
    worst = max(p["e_r_force_pct"] for m in conv["muscles"] for p in m["poses"])
    if worst >= 1.0:
        assert "at or above 1%" in text
    else:
        assert "every e<sub>r,f</sub> is below 1%" in text


def test_force_error_above_one_percent_is_stated(tmp_path):
    fabricate(tmp_path, n_poses=1)
    conv = json.loads((tmp_path / "convergence.json").read_text())
    conv["muscles"][1]["poses"][0]["e_r_force_pct"] = 2.5
    for m in (conv["muscles"][0], conv["muscles"][2]):
        m["poses"][0]["e_r_force_pct"] = 0.2
    (tmp_path / "convergence.json").write_text(json.dumps(conv))
    report.write_report(tmp_path)
    text = (tmp_path / "report.html").read_text()
    assert "1 of 3 muscle-pose errors are at or above 1%" in text
    assert "<b>gluteus_medius</b> (reference: 2.5%)" in text
    assert "fan out by up to" in text  # the reason, from the stored lines


def test_several_poses_give_error_bars_and_one_row_per_pose(tmp_path):
    conv = fabricate(tmp_path, n_poses=3)
    report.write_report(tmp_path)
    _, page = parse(tmp_path)
    errs = table(page, "Errors per muscle and pose")
    assert len(errs) == 3 * len(conv["muscles"])
    assert {r[1] for r in errs} == {"reference", "hip_flexion_max", "hip_abduction_max"}
    assert "min-max over poses" in (tmp_path / "report.html").read_text()


def test_single_point_muscle(tmp_path):
    """One point-point muscle: no moment is judged, so there is no Fig. 4, and it says so."""
    fabricate(tmp_path, n_poses=1, only=("psoas_major",))
    report.write_report(tmp_path)
    text, page = parse(tmp_path)
    assert "psoas_major" in text
    assert not any(s.startswith("figures/fig4_") for s in page.imgs)
    assert "no moment to compare" in text
    assert len(page.imgs) == 2
    for src in page.imgs:
        assert (tmp_path / src).read_bytes()[:8] == PNG_SIGNATURE


def test_fig4_pages(tmp_path, monkeypatch):
    fabricate(tmp_path, n_poses=1)
    monkeypatch.setattr(report, "FIG4_GROUPS_PER_PAGE", 1)
    report.write_report(tmp_path)
    _, page = parse(tmp_path)
    fig4 = [s for s in page.imgs if s.startswith("figures/fig4_")]
    # judged: gluteus maximus origin and insertion, gluteus medius origin
    assert len(fig4) == 3
    assert all((tmp_path / s).stat().st_size > 5000 for s in fig4)


def test_meshes_are_subsampled(tmp_path, monkeypatch):
    fabricate(tmp_path, n_poses=1, only=("gluteus_medius",))
    sizes = []
    real = geometry_figure.Poly3DCollection

    def spy(verts, *args, **kwargs):
        sizes.append(len(verts))
        return real(verts, *args, **kwargs)

    monkeypatch.setattr(geometry_figure, "Poly3DCollection", spy)
    report.write_report(tmp_path)
    assert max(meshes()["pelvis"][1].shape[0], 0) > report.MAX_MESH_FACES
    assert sizes and max(sizes) == report.MAX_MESH_FACES  # the pelvis is dense near the muscle


@pytest.mark.parametrize("where", ["fig2", "Line3DCollection"])
def test_failure_leaves_no_partial_output(tmp_path, monkeypatch, where):
    """Drawing fails for the second muscle (after the first muscle's figures were saved; for
    Line3DCollection, in the middle of a 3-D figure): no page, no figures, no temporaries."""
    import matplotlib.pyplot as plt

    fabricate(tmp_path, n_poses=1)
    open_before = plt.get_fignums()
    calls = []
    real = getattr(geometry_figure, where)

    def boom(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:  # Line3DCollection: large and reduced lines of muscle 1, then this
            raise RuntimeError("drawing failed")
        if where == "fig2" and len(calls) == 2:
            raise RuntimeError("drawing failed")
        return real(*args, **kwargs)

    monkeypatch.setattr(geometry_figure, where, boom)
    with pytest.raises(RuntimeError, match="drawing failed"):
        report.write_report(tmp_path)
    assert not (tmp_path / "report.html").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert not (tmp_path / "figures").exists() or not any((tmp_path / "figures").iterdir())
    assert plt.get_fignums() == open_before  # every figure closed, also on failure


def test_failure_keeps_the_previous_report(tmp_path, monkeypatch):
    fabricate(tmp_path, n_poses=1)
    report.write_report(tmp_path)
    before = (tmp_path / "report.html").read_bytes()
    figs = sorted(p.name for p in (tmp_path / "figures").iterdir())

    def boom(*args, **kwargs):
        raise RuntimeError("fig4 failed")

    monkeypatch.setattr(convergence_figures, "fig4", boom)
    with pytest.raises(RuntimeError):
        report.write_report(tmp_path)
    assert (tmp_path / "report.html").read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == figs
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_missing_and_malformed_inputs(tmp_path):
    with pytest.raises(MissingFileError, match="convergence.json"):
        report.write_report(tmp_path)
    fabricate(tmp_path, n_poses=1, only=("psoas_major",))
    (tmp_path / "geometry.npz").unlink()
    with pytest.raises(MissingFileError, match="geometry.npz"):
        report.write_report(tmp_path)
    fabricate(tmp_path, n_poses=1, only=("psoas_major",))
    (tmp_path / "convergence.json").write_text("{not json")
    with pytest.raises(MalformedFileError, match="not valid JSON"):
        report.write_report(tmp_path)
    (tmp_path / "convergence.json").write_text(json.dumps({"muscles": [{"name": "x"}]}))
    with pytest.raises(MalformedFileError):
        report.write_report(tmp_path)
    assert not (tmp_path / "report.html").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
