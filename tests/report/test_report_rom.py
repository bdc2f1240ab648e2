"""The range-of-motion, joint-centre and classification-agreement parts of the report.

The fixtures are the hand-built convergence.json of test_report.py (straight from the Rust core,
with three poses: the reference and two "extreme" poses), completed with the pose information
``run_dataset(..., poses="rom")`` writes, and the real pipeline on the shared LHDL and TLEM 2.0
data (skipped with a reason when those are absent). Every number the tests compare is
recomputed here from convergence.json, not taken from musdisc.report.convergence.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from test_report import PNG_SIGNATURE, fabricate, meshes, muscle_geometry, parse, table

from musdisc.report import convergence as report
from musdisc.report import convergence_figures, geometry_figure
from musdisc.studies import thesis

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
COARSE = tuple(round(0.05 * k, 2) for k in range(1, 21))
POSE_INFO = {
    "reference": {"coordinate": None, "value_deg": None, "note": ""},
    "hip_flexion_max": {"coordinate": "hip_flexion_r", "value_deg": 90.0,
                        "note": "hip_flexion_r 121 deg (Table 2) clipped to the model's range: "
                                "90.0 deg"},
    "hip_abduction_max": {"coordinate": "hip_adduction_r", "value_deg": 26.0, "note": ""},
}


# -- helpers: the quantities, recomputed from convergence.json ------------------------------------
def split(m: dict) -> tuple[dict, list[dict]]:
    ref = next(p for p in m["poses"] if p["pose"] == "reference")
    return ref, [p for p in m["poses"] if p is not ref]


def poses_of(m: dict, which: str) -> list[dict]:
    ref, others = split(m)
    return {"reference": [ref], "others": others, "all": [ref, *others]}[which]


def stacked_moment(conv: dict, p: dict) -> float | None:
    """||M_large|| of the judged moments stacked (what e_r is relative to), N m."""
    if conv["settings"].get("about") == "joint":
        vs = [p["large"]["moments_about"][c][f"{b}_Nm"]
              for c in p["large"]["moments_about"] for b in ("origin_bone", "insertion_bone")
              if p["judged"].get(f"{c}@{b}")]
    else:
        vs = [p["large"][f"moment_{s}_Nm"] for s in ("origin", "insertion") if p["judged"][s]]
    if not vs:
        return None
    return float(np.linalg.norm(np.concatenate([np.asarray(v, float) for v in vs])))


def is_broad(m: dict) -> bool:
    return "plane" in m["origin_shapes"] + m["insertion_shapes"] or \
        (m["longest_mm"] or 0.0) > report.BROAD_LONGEST_MM


def muscle_er(conv: dict, m: dict, which: str) -> float | None:
    """The chapter's per-muscle e_r: the reference pose, or the mean over the other poses; None
    when left out (single line, nothing judged, moment below 0.1 N m)."""
    if m["rank"] == 1:
        return None
    ps = poses_of(m, which)
    ers = [p["e_r_moment_pct"] for p in ps if p["e_r_moment_pct"] is not None]
    ms = [v for p in ps if (v := stacked_moment(conv, p)) is not None]
    if not ers or not ms or np.mean(ms) < thesis.NEGLIGIBLE_MOMENT_NM:
        return None
    return float(np.mean(ers))


def mmm(cell: str) -> tuple[float, float, float]:
    lo, mean, hi = (float(v) for v in cell.split(" / "))
    return lo, mean, hi


def pngs(out: Path, page, prefix: str) -> list[str]:
    srcs = [s for s in page.imgs if s.startswith(f"figures/{prefix}")]
    for s in srcs:
        data = (out / s).read_bytes()
        assert data[:8] == PNG_SIGNATURE, s
        assert len(data) > 5000, f"{s} is only {len(data)} bytes"
    return srcs


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def make_rom(out: Path, *, about: str = "centroid") -> dict:
    """The hand-built fixture as a --poses rom run: pose information, settings, one muscle-pose
    that did not converge."""
    fabricate(out, n_poses=3)
    conv = json.loads((out / "convergence.json").read_text())
    conv["settings"].update({
        "poses": "rom", "about": about, "kinematic_model": "test model <hip only>",
        "kinematics_notes": ["hip centre: sphere fitted to the femoral head, RMS 0.9 mm"],
    })
    for m in conv["muscles"]:
        for p in m["poses"]:
            p.update(POSE_INFO[p["pose"]])
    p = conv["muscles"][1]["poses"][2]
    p["density_converged"], p["n_converged"], p["converged"] = None, None, False
    (out / "convergence.json").write_text(json.dumps(conv, indent=1))
    return conv


def _stub_figure(*args, **kwargs) -> None:
    """Stands in for the slow 3-D / convergence figures where a test does not look at them."""
    Path(args[-1]).write_bytes(PNG_SIGNATURE)


@pytest.fixture
def fast_figs(monkeypatch):
    """The 3-D (Fig. 2) and convergence (Fig. 3) figures stubbed, for tests of other parts."""
    monkeypatch.setattr(geometry_figure, "fig2", _stub_figure)
    monkeypatch.setattr(convergence_figures, "fig3", _stub_figure)


@pytest.fixture(scope="module")
def rom(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("rom")
    conv = make_rom(out)
    report.write_report(out)
    return out, conv


# -- the range-of-motion section ---------------------------------------------------------------------
def test_rom_section_only_with_several_poses(tmp_path, rom):
    fabricate(tmp_path, n_poses=1)
    report.write_report(tmp_path)
    text, page = parse(tmp_path)
    assert "Range of motion" not in text
    assert not [s for s in page.imgs if s.startswith(("figures/fig5_", "figures/fig6_"))]
    assert not [p for p in (tmp_path / "figures").iterdir() if p.name.startswith(("fig5", "fig6"))]

    out, conv = rom
    text, page = parse(out)
    assert "<h2>Range of motion" in text
    assert pngs(out, page, "fig5_") and pngs(out, page, "fig6_")
    assert {f"figures/{p.name}" for p in (out / "figures").iterdir()} == set(page.imgs)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    # the model and its notes are named
    assert "test model &lt;hip only&gt;" in text
    assert "sphere fitted to the femoral head, RMS 0.9 mm" in text


def test_density_table_equals_convergence_json(rom):
    out, conv = rom
    text, page = parse(out)
    rows = {r[0]: r for r in table(page, "Converged line densities")}
    assert len(rows) == 6
    n_checked = 0
    for multi, who in ((False, "all muscles"), (True, "muscles with more than one line")):
        for which, lab in (("all", "all poses"), ("reference", "reference pose"),
                           ("others", "extreme poses")):
            vals = [p["density_converged"] for m in conv["muscles"]
                    if not (multi and m["rank"] == 1) for p in poses_of(m, which)]
            conv_vals = np.array([v for v in vals if v is not None])
            r = rows[f"{who}, {lab}"]
            assert int(r[1]) == len(vals)
            assert int(r[2]) == len(conv_vals)
            assert int(r[5]) == len(vals) - len(conv_vals)
            mean, sd = (float(v) for v in re.findall(r"[\d.]+", r[3]))
            assert mean == pytest.approx(conv_vals.mean(), abs=5.01e-4)
            assert sd == pytest.approx(conv_vals.std(ddof=1), abs=5.01e-4)
            assert float(r[4]) == pytest.approx(conv_vals.max(), abs=5.01e-3)
            if which == "all":
                assert r[6].startswith("0.35 ± 0.17 (max 0.76)")
            n_checked += 1
    assert n_checked == 6
    assert rows["all muscles, extreme poses"][5] == "1"  # the muscle-pose made not to converge


def test_relative_error_table_equals_convergence_json(rom):
    out, conv = rom
    text, page = parse(out)
    # the stacked moment is the norm e_r is relative to
    for m in conv["muscles"]:
        for p in m["poses"]:
            ml = stacked_moment(conv, p)
            if p["e_r_moment_pct"] is not None and ml:
                assert 100 * p["e_a_moment_Nm"] / ml == pytest.approx(p["e_r_moment_pct"], rel=1e-6)
    rows = {r[0]: r for r in table(page, "Relative moment errors")}
    chapter = {
        "reference pose, all muscles": "40% (14-75%)",
        "reference pose, broad muscles": "34% (14-60%)",
        "extreme poses, all muscles": "42% (13-75%)",
        "extreme poses, broad muscles": "36% (13-63%)",
    }
    assert set(rows) == set(chapter)
    for label, ch in chapter.items():
        which = "reference" if label.startswith("reference") else "others"
        broad = label.endswith("broad muscles")
        vals = {m["name"]: v for m in conv["muscles"] if not broad or is_broad(m)
                if (v := muscle_er(conv, m, which)) is not None}
        r = rows[label]
        assert r[4].startswith(ch)
        assert int(r[1]) == len(vals)
        assert vals, "the fixture has muscles with a moment"
        assert float(r[2]) == pytest.approx(np.mean(list(vals.values())), abs=0.051)
        lo, hi, lo_m, hi_m = re.fullmatch(r"([\d.]+)-([\d.]+) \((\S+) - (\S+)\)", r[3]).groups()
        assert float(lo) == pytest.approx(min(vals.values()), abs=0.051)
        assert float(hi) == pytest.approx(max(vals.values()), abs=0.051)
        assert (lo_m, hi_m) == (min(vals, key=vals.get), max(vals, key=vals.get))
        if not broad:  # psoas major: a single line, left out and said so
            assert "single line (rank 1): psoas_major" in r[5]
    assert "below 0.1 N m are left out" in text
    assert f"longest attachment dimension above {report.BROAD_LONGEST_MM:g} mm" in text


def test_pose_table(rom):
    out, conv = rom
    _, page = parse(out)
    rows = table(page, "Poses (cf. Table 2)")
    assert [r[0] for r in rows] == ["reference", "hip_flexion_max", "hip_abduction_max"]
    by = {r[0]: r for r in rows}
    assert by["hip_flexion_max"][1] == "hip_flexion_r" and float(by["hip_flexion_max"][2]) == 90
    assert by["hip_flexion_max"][3].startswith("121 (Hip Extension")  # Table 2's value
    assert "clipped" in by["hip_flexion_max"][4] and "121 deg (Table 2)" in by["hip_flexion_max"][4]
    assert by["hip_abduction_max"][3].startswith("26 (Hip Abduction") and by["hip_abduction_max"][4] == ""
    for r in rows:
        assert int(r[5]) == len(conv["muscles"])
    assert by["hip_abduction_max"][6] == "1" and by["reference"][6] == "0"


def test_per_muscle_table(rom):
    out, conv = rom
    _, page = parse(out)
    rows = table(page, "Per muscle over all poses")
    assert [r[0] for r in rows] == [m["name"] for m in conv["muscles"]]
    for r, m in zip(rows, conv["muscles"], strict=True):
        assert int(r[2]) == len(m["poses"])
        assert (r[1] != "no") == is_broad(m)
        for col, vals in ((3, [stacked_moment(conv, p) for p in m["poses"]]),
                          (4, [p["e_a_moment_Nm"] for p in m["poses"]]),
                          (5, [p["e_r_moment_pct"] for p in m["poses"]])):
            vals = [v for v in vals if v is not None]
            if not vals:
                assert r[col] == "–"
                continue
            for got, want in zip(mmm(r[col]), (min(vals), np.mean(vals), max(vals)), strict=True):
                assert got == pytest.approx(want, rel=6e-3, abs=1e-12)
        n_not = sum(p["density_converged"] is None for p in m["poses"])
        assert int(r[7]) == n_not


def test_fig5_fig6_groups_and_pages(tmp_path, monkeypatch, fast_figs):
    """The bars drawn are the JSON's moment norms, one group per judged attachment; pages."""
    conv = make_rom(tmp_path)
    seen: dict[str, list] = {"fig5": [], "fig6": []}
    for name in seen:
        real = getattr(convergence_figures, name)

        def spy(groups, *args, _real=real, _name=name, **kwargs):
            seen[_name] += groups
            return _real(groups, *args, **kwargs)

        monkeypatch.setattr(convergence_figures, name, spy)
    monkeypatch.setattr(report, "ROM_GROUPS_PER_PAGE", 2)
    report.write_report(tmp_path)
    _, page = parse(tmp_path)
    expected = []
    for m in conv["muscles"]:
        for side, tag in (("origin", "O"), ("insertion", "I")):
            if any(p["judged"][side] for p in m["poses"]):
                expected.append((f"{m['name']} ({tag})", m, side))
    assert [g["label"] for g in seen["fig5"]] == [e[0] for e in expected]
    assert len(expected) == 3  # gluteus maximus O and I, gluteus medius O
    for g, (_, m, side) in zip(seen["fig5"], expected, strict=True):
        ref, others = split(m)

        def norms(p, _side=side):
            lg = np.asarray(p["large"][f"moment_{_side}_Nm"])
            rd = np.asarray(p["reduced"][f"moment_{_side}_Nm"])
            return np.linalg.norm(lg), np.linalg.norm(rd), np.linalg.norm(lg - rd)

        assert g["ref"] == pytest.approx(norms(ref), rel=1e-9)
        assert [tuple(v) for v in g["others"]] == [pytest.approx(norms(p), rel=1e-9) for p in others]
        assert g["ref"][2] == pytest.approx(ref[f"e_a_moment_{side}_Nm"], rel=1e-6)
    assert [g["label"] for g in seen["fig6"]] == [e[0] for e in expected]
    assert len(pngs(tmp_path, page, "fig5_")) == 2 and len(pngs(tmp_path, page, "fig6_")) == 2


@pytest.mark.parametrize("where", ["fig5", "fig6"])
def test_rom_failure_leaves_no_partial_output(tmp_path, monkeypatch, fast_figs, where):
    make_rom(tmp_path)
    report.write_report(tmp_path)
    before = (tmp_path / "report.html").read_bytes()
    figs = sorted((p.name, p.read_bytes()) for p in (tmp_path / "figures").iterdir())

    def boom(*args, **kwargs):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(convergence_figures, where, boom)
    conv = json.loads((tmp_path / "convergence.json").read_text())
    conv["dataset"]["name"] = "changed"
    (tmp_path / "convergence.json").write_text(json.dumps(conv))
    with pytest.raises(RuntimeError, match="drawing failed"):
        report.write_report(tmp_path)
    assert (tmp_path / "report.html").read_bytes() == before
    assert sorted((p.name, p.read_bytes()) for p in (tmp_path / "figures").iterdir()) == figs
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # and with no earlier report: nothing at all
    (tmp_path / "report.html").unlink()
    for p in (tmp_path / "figures").iterdir():
        p.unlink()
    with pytest.raises(RuntimeError, match="drawing failed"):
        report.write_report(tmp_path)
    assert not (tmp_path / "report.html").exists()
    assert not any((tmp_path / "figures").iterdir())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# -- about = joint ----------------------------------------------------------------------------------
JOINT_HEADER = "Moments about the joint centres."
JOINT_HOW_TO = "This run: moments about the joint centres."


def test_joint_wording_only_for_about_joint(tmp_path, rom, fast_figs):
    out, _ = rom
    text, _ = parse(out)
    assert JOINT_HEADER not in text and JOINT_HOW_TO not in text
    assert "the attachment centroids (Chapter 3)" in text
    make_rom(tmp_path, about="joint")
    report.write_report(tmp_path)
    text, page = parse(tmp_path)
    head, how = text.split("<h2>How to read this</h2>", 1)
    how = how.split("<h2>", 1)[0]
    assert JOINT_HEADER in head and "<b>not</b> about the attachment centroids" in head
    assert "the joint centres</b> the muscle spans (Chapter 4 style): HJC" in head
    assert JOINT_HOW_TO in how and "not about the attachment centroids" in how
    assert "about the joint centres" in text.split("<h2>Range of motion", 1)[1]


@pytest.fixture(scope="module")
def lhdl_joint(lhdl_manifest, tmp_path_factory) -> tuple[Path, dict]:
    from musdisc.io import load_dataset
    from musdisc.studies.chapter3 import run_dataset

    out = tmp_path_factory.mktemp("lhdl_joint")
    run_dataset(load_dataset(lhdl_manifest), out, poses="rom", about="joint", densities=COARSE)
    conv = json.loads((out / "convergence.json").read_text())
    report.write_report(out)
    return out, conv


def test_lhdl_about_joint_pipeline(lhdl_joint):
    out, conv = lhdl_joint
    assert conv["settings"]["about"] == "joint" and conv["settings"]["poses"] == "rom"
    # the LHDL manifest sets no routing: routed by default, which the report says
    assert conv["settings"]["routing"] == "bone" and conv["settings"]["routing_source"] == "default"
    text, page = parse(out)
    assert "around bone (the default: the manifest has bone meshes" in text
    assert JOINT_HEADER in text.split("<h2>How to read this</h2>", 1)[0]
    # e_r is relative to the stacked moments about the joint centres
    for m in conv["muscles"]:
        for p in m["poses"]:
            ml = stacked_moment(conv, p)
            assert ml is not None and ml > 1.0  # moments about the hip centre are not small
            if p["e_r_moment_pct"]:
                assert 100 * p["e_a_moment_Nm"] / ml == pytest.approx(p["e_r_moment_pct"], rel=1e-6)
    rows = table(page, "Per muscle over all poses")
    for r, m in zip(rows, conv["muscles"], strict=True):
        vals = [stacked_moment(conv, p) for p in m["poses"]]
        assert mmm(r[3])[1] == pytest.approx(np.mean(vals), rel=6e-3)
    # the model's range clips Table 2 (hip flexion 121 deg -> 90 deg in this model)
    poses = {r[0]: r for r in table(page, "Poses (cf. Table 2)")}
    assert len(poses) == 7
    assert "clipped" in poses["hip_flexion_r_max"][4]
    assert len(pngs(out, page, "fig5_")) == 1 and len(pngs(out, page, "fig6_")) == 1


# -- classification agreement ---------------------------------------------------------------------
def test_agreement_section_numbers_match_the_json(tmp_path, fast_figs):
    from musdisc.discretise.classification import agreement_summary, agreement_table
    from musdisc.model import Area, Dataset, Mesh, Muscle

    fabricate(tmp_path, n_poses=1)
    muscles = tuple(
        Muscle(name=name,
               origins=tuple(Area(f"O{k}", p, "pelvis", "fixture", None, s == "line3")
                             for k, (p, s) in enumerate(g["origin"])),
               insertions=tuple(Area(f"I{k}", p, "femur", "fixture", None, s == "line3")
                                for k, (p, s) in enumerate(g["insertion"])),
               pcsa_m2=g["pcsa_cm2"] * 1e-4)
        for name, g in muscle_geometry().items()
    )
    ds = Dataset(name="agreement fixture", muscles=muscles,
                 meshes=tuple(Mesh(n, v, f, body=n) for n, (v, f) in meshes().items()),
                 reference_points={}, provenance="", licence="", source="", synthetic=True)
    labels = {"gluteus_maximus": {"origin": "Area", "insertion": "Line (3)"},
              "gluteus_medius": {"origin": "Area", "insertion": "Line (2)"},
              "psoas_major": {"origin": "Point", "insertion": "-"}}
    rows = agreement_table(ds, labels)
    summary = agreement_summary(rows)
    conv = json.loads((tmp_path / "convergence.json").read_text())
    conv["classification_agreement"] = {"labels": "test labels <Table 1>", "rows": rows,
                                        "summary": summary}
    (tmp_path / "convergence.json").write_text(json.dumps(conv))
    report.write_report(tmp_path)
    text, page = parse(tmp_path)
    s = json.loads((tmp_path / "convergence.json").read_text())["classification_agreement"]["summary"]
    assert "Automatic attachment shapes vs test labels &lt;Table 1&gt;" in text
    check_agreement(page, text, s, len(rows))
    assert s["compared"] == 5 and s["unlabelled"] == 1


def check_agreement(page, text: str, s: dict, n_rows: int) -> None:
    info = {r[0]: r[1] for r in table(page, "Agreement summary")}
    assert info["sides compared (with a label)"] == str(s["compared"])
    assert info["sides without a label"] == str(s["unlabelled"])

    def frac(cell: str, k: int, of: int, pct) -> None:
        m = re.fullmatch(r"(\d+) of (\d+)(?: \(([\d.]+)%\))?", cell)
        assert m, cell
        assert (int(m.group(1)), int(m.group(2))) == (k, of)
        if pct is not None:
            assert float(m.group(3)) == pytest.approx(pct, abs=0.05)

    frac(info["exact agreement"], s["agree"], s["compared"], s["agree_pct"])
    frac(info["category agreement (point / line / plane)"], s["agree_category"], s["compared"],
         s["agree_category_pct"])
    frac(info["exact agreement over those"], s["agree_enough"], s["enough_points"],
         s["agree_enough_pct"])
    assert info["sides with enough points for their label"] == str(s["enough_points"])
    assert info["sides with too few points"] == str(s["too_few_points"])
    conf = table(page, "Confusion matrix")
    shapes = list(next(iter(s["confusion"].values())))
    assert [r[0] for r in conf] == [*s["confusion"], "total"]
    for r in conf[:-1]:
        assert [int(v) for v in r[1:-1]] == [s["confusion"][r[0]][c] for c in shapes]
        assert int(r[-1]) == sum(s["confusion"][r[0]].values())
    assert int(conf[-1][-1]) == s["compared"]
    cat = table(page, "Point / line / plane confusion")
    for r in cat[:-1]:
        assert [int(v) for v in r[1:-1]] == list(s["confusion_category"][r[0]].values())
    assert len(table(page, "Per muscle and side")) == n_rows
    assert "<details>" in text
    for x in s["too_few_points_rows"]:
        assert x in text


def test_tlem_agreement_and_55_muscles(shared, tmp_path, fast_figs):
    """TLEM 2.0 through the real pipeline: the agreement section, and the range-of-motion
    figures for all 55 muscles paginated (the 3-D and convergence figures are stubbed: slow)."""
    if not (shared / "tlem2").is_dir():
        pytest.skip(f"TLEM 2.0 data not found at {shared / 'tlem2'}")
    from musdisc.io import load_dataset
    from musdisc.studies.chapter3 import run_dataset

    run_dataset(load_dataset(EXAMPLES / "tlem2_leg.toml"), tmp_path, poses="rom", densities=COARSE)
    conv = json.loads((tmp_path / "convergence.json").read_text())
    assert len(conv["muscles"]) == 55
    ca = conv["classification_agreement"]

    report.write_report(tmp_path)
    text, page = parse(tmp_path)
    check_agreement(page, text, ca["summary"], len(ca["rows"]))
    n_groups = sum(
        1 for m in conv["muscles"] for s in ("origin", "insertion")
        if any(p["judged"][s] for p in m["poses"])
    )
    fig5 = pngs(tmp_path, page, "fig5_")
    assert len(fig5) == math.ceil(n_groups / report.ROM_GROUPS_PER_PAGE) > 1
    for src in fig5 + pngs(tmp_path, page, "fig6_"):
        w, h = png_size(tmp_path / src)
        # at most ROM_GROUPS_PER_PAGE groups: about 0.62 in per group at DPI, readable when shown
        assert w <= (0.62 * report.ROM_GROUPS_PER_PAGE + 3.5) * report.DPI and 400 < h < 1000
    poses = table(page, "Poses (cf. Table 2)")
    assert len(poses) == 11 and all(r[4] == "" for r in poses)  # TLEM's ranges hold Table 2
    assert "sphere fitted to the femoral head" in text
