"""TLEM 2.0 (Carbone et al. 2015): table parsing, the common-frame reference pose, the dataset,
the agreement of musdisc's shapes with the authors' Table 1 labels, and the convergence study
from the command line. Tests needing the shared data skip with a reason when it is absent."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from musdisc.discretise.classification import (
    EXPECTED,
    agreement_summary,
    agreement_table,
    expected_shape,
    format_agreement,
)
from musdisc.discretise.lines import build
from musdisc.errors import InputError, MalformedFileError, MissingFileError, UnitsError
from musdisc.io import load_dataset
from musdisc.io.tlem import (
    PELVIS_MESH_ORIGIN_M,
    SEGMENTS,
    TABLE_FILES,
    load_tlem_dataset,
    muscle_name,
    read_tlem,
    reference_pose,
)
from musdisc.model import SHAPES

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "tlem2_leg.toml"


@pytest.fixture(scope="module")
def tlem_dir(shared) -> Path:
    d = shared / "tlem2"
    if not (d / "tables_csv" / TABLE_FILES["A3"]).is_file():
        pytest.skip(f"TLEM 2.0 tables not found in {d} (set MUSDISC_SHARED_DATA)")
    return d


@pytest.fixture(scope="module")
def tables(tlem_dir):
    return read_tlem(tlem_dir)


@pytest.fixture(scope="module")
def dataset(tlem_dir):
    return load_tlem_dataset(tlem_dir)


# -- tables ---------------------------------------------------------------------------------------
def test_parts_and_elements(tables):
    assert len(tables.parts) == 55
    assert len(tables.elements) == 166
    counts = {p.name: len(tables.elements_of(p.name)) for p in tables.parts}
    assert sum(counts.values()) == 166
    for p in tables.parts:
        assert counts[p.name] == p.n_elements, p.name
        assert [e.index for e in tables.elements_of(p.name)] == list(range(1, p.n_elements + 1))
        assert p.line_type in ("S", "VP", "WS")
    assert sum(p.n_elements for p in tables.parts) == 166
    # every element has an origin row; one (Tibialis Posterior Medialis 3) has no insertion row
    assert all(e.origin is not None for e in tables.elements)
    assert [e.name for e in tables.elements if e.insertion is None] == ["Tibialis Posterior Medialis 3"]
    assert any("Tibialis Posterior Medialis 3" in n for n in tables.notes)


def test_labels_and_merged_cells(tables):
    p = tables.part("Gluteus Minimus Mid")
    assert p.origin_label.text == "Area"
    assert p.insertion_label.kind == "linearea" and p.insertion_label.order == 2
    assert p.insertion_shared == (
        "Gluteus Minimus Anterior",
        "Gluteus Minimus Mid",
        "Gluteus Minimus Posterior",
    )
    vm = tables.part("Vastus Medialis Mid")  # both cells merged with Vastus Medialis Inferior
    assert (vm.origin_label.text, vm.insertion_label.text) == ("Line (3)", "Line (3)")
    assert vm.origin_shared == ("Vastus Medialis Inferior", "Vastus Medialis Mid")
    assert tables.part("Psoas Major").origin_label is None  # "-"
    assert tables.part("Quadratus Femoris").origin_label.order == 1  # written "Line(1)"
    assert tables.part("Vastus Medialis Superior").origin_label.order == 2  # written "Line 2"
    kinds = {
        (lab.kind, lab.order) for p in tables.parts for lab in (p.origin_label, p.insertion_label) if lab
    }
    assert kinds <= {("point", None), ("area", None)} | {
        (k, o) for k in ("line", "linearea") for o in (1, 2, 3)
    }


def test_points_are_metres_near_their_segment_origin(tables):
    n = 0
    for e in tables.elements:
        for pp in e.points:
            assert pp.segment in SEGMENTS or pp.segment == "spine"
            if pp.position is None:
                assert pp.segment == "spine" and e.part == "Psoas Major"
                continue
            assert pp.position.shape == (3,)
            assert np.linalg.norm(pp.position) < 1.0, (e.name, pp)
            n += 1
    assert n > 400
    # the femoral points span the femur (metres, not millimetres)
    femur = np.array([pp.position for e in tables.elements for pp in e.points if pp.segment == "femur"])
    assert 0.3 < np.ptp(femur[:, 1]) < 0.5


def test_architecture(tables):
    assert set(tables.architecture) == {e.name for e in tables.elements}
    for a in tables.architecture.values():
        assert 0.1e-4 <= a.pcsa_m2 <= 100e-4, a
        assert 0.01 < a.fibre_length_m < 0.4
        assert 0.0 <= a.pennation_rad < 0.8
    rf = [tables.architecture[f"Rectus Femoris {k}"] for k in (1, 2)]
    assert [a.matched_by for a in rf] == ["order", "order"]
    for p in tables.parts:
        assert 0.1e-4 <= tables.pcsa_m2(p.name) <= 100e-4, p.name
        # A7 is per element: the part's PCSA is the sum, = Table 1 volume / fibre length
        if p.volume_m3 is not None:
            fl = tables.architecture[tables.elements_of(p.name)[0].name].fibre_length_m
            assert tables.pcsa_m2(p.name) == pytest.approx(p.volume_m3 / fl, rel=0.03), p.name


def test_joints_landmarks_inertia_cylinders(tables):
    assert [j.name for j in tables.joints] == ["hip", "knee", "patella", "talocrural", "subtalar"]
    assert tables.joint("hip").axis is None
    for j in tables.joints[1:]:
        assert np.linalg.norm(j.axis) == pytest.approx(1.0)
    lm = {x.name: x for x in tables.landmarks}
    assert len(lm) == 22 and lm["Lateral Epicondyle"].segment == "femur"
    # the pelvis mesh offset is the A2 ASIS mid-point (both relative to the hip centre)
    mid = 0.5 * (
        lm["Right Anterior Superior Iliac Spine"].position + lm["Left Anterior Superior Iliac Spine"].position
    )
    np.testing.assert_allclose(mid, PELVIS_MESH_ORIGIN_M, atol=1e-4)
    inertia = {s.segment: s for s in tables.inertia}
    assert set(inertia) == set(SEGMENTS)
    assert 5.0 < inertia["pelvis"].mass_kg < 15.0 and 3.0 < inertia["femur"].mass_kg < 10.0
    # the pelvis centre of mass (given from the ASIS mid-point) lies on the mid-sagittal plane
    assert inertia["pelvis"].centre_of_mass[2] == pytest.approx(PELVIS_MESH_ORIGIN_M[2])
    assert inertia["patella"].principal_moments == (None, None, None)
    assert [c.segment for c in tables.cylinders] == ["pelvis", "femur", "femur", "femur"]


def test_parse_errors_name_file_and_line(tlem_dir, tmp_path):
    def copy() -> Path:
        d = tmp_path / f"t{len(list(tmp_path.iterdir()))}" / "tlem2"
        shutil.copytree(tlem_dir / "tables_csv", d / "tables_csv")
        return d

    d = copy()
    a3 = d / "tables_csv" / TABLE_FILES["A3"]
    lines = a3.read_text(encoding="utf-8").splitlines()
    lines[4] = lines[4].replace("2.2120000000000001E-2", "2.2.12E-2")
    a3.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(MalformedFileError, match=rf"{TABLE_FILES['A3']}: line 5: .*number"):
        read_tlem(d)

    d = copy()
    t1 = d / "tables_csv" / TABLE_FILES["1"]
    text = t1.read_text(encoding="utf-8").replace("Adductor Longus,6,", "Adductor Longus,5,")
    t1.write_text(text, encoding="utf-8")
    with pytest.raises(MalformedFileError, match=rf"{TABLE_FILES['1']}: line 6: .*5 elements.*6"):
        read_tlem(d)

    d = copy()
    t1 = d / "tables_csv" / TABLE_FILES["1"]
    t1.write_text(
        t1.read_text(encoding="utf-8").replace("Line (2),Line (1)", "Curve,Line (1)", 1), encoding="utf-8"
    )
    with pytest.raises(MalformedFileError, match=rf"{TABLE_FILES['1']}: line 3: .*'Curve'"):
        read_tlem(d)

    d = copy()
    (d / "tables_csv" / TABLE_FILES["A6"]).unlink()
    with pytest.raises(MissingFileError, match=TABLE_FILES["A6"]):
        read_tlem(d)
    with pytest.raises(MissingFileError, match="not a TLEM 2.0 folder"):
        read_tlem(tmp_path)


# -- reference pose -------------------------------------------------------------------------------
def test_reference_pose_is_a_standing_leg(tables, dataset):
    o = reference_pose(tables)
    assert set(o) == set(SEGMENTS)
    refs = {k: p for k, (_, p) in dataset.reference_points.items()}
    assert set(refs) == {"hip", "knee", "patellofemoral", "ankle", "subtalar"}
    hip, knee, ankle = refs["hip"], refs["knee"], refs["ankle"]
    np.testing.assert_allclose(hip, 0.0)
    femur, tibia = np.linalg.norm(hip - knee), np.linalg.norm(knee - ankle)
    assert 0.35 < femur < 0.55 and 0.3 < tibia < 0.5
    # nearly a vertical line: horizontal offsets of a few centimetres at most
    assert np.linalg.norm((hip - knee)[[0, 2]]) < 0.03 and np.linalg.norm((knee - ankle)[[0, 2]]) < 0.03
    assert hip[1] > knee[1] > ankle[1] > refs["subtalar"][1]
    lm = dataset.landmarks
    # femoral epicondyles and tibial condyles either side of the knee (z lateral for a right leg)
    assert lm["Medial Epicondyle"][2] < knee[2] < lm["Lateral Epicondyle"][2]
    assert abs(lm["Medial Epicondyle"][1] - knee[1]) < 0.02
    assert lm["Medial Condyle"][2] < knee[2] < lm["Lateral Condyle"][2]
    assert -0.06 < lm["Medial Condyle"][1] - knee[1] < 0.0  # the tibial plateau just below the knee
    assert lm["Medial Malleolus"][2] < ankle[2] < lm["Lateral Malleolus"][2]
    # the pelvis above the hip, the right ASIS lateral to the left one; greater trochanter lateral
    assert lm["Right Anterior Superior Iliac Spine"][1] > 0.05
    assert lm["Right Anterior Superior Iliac Spine"][2] > lm["Left Anterior Superior Iliac Spine"][2]
    assert lm["Greater Trochanter"][2] > 0.04
    # a flat foot on the ground: the contact landmarks at one height, heel behind, toe in front
    contacts = [lm[k] for k in ("Heel Contact", "First Metatarsal Contact", "Fifth Metatarsal Contact")]
    assert np.ptp([c[1] for c in contacts]) < 1e-9 and contacts[0][1] < ankle[1] - 0.04
    assert lm["Heel Contact"][0] < ankle[0] < lm["Big Toe"][0]


def test_bones_fit_together_in_the_common_frame(tables, dataset):
    mesh = {m.name: m for m in dataset.meshes}
    assert set(mesh) == {"pelvis", "sacrum", "femur", "patella", "talus", "foot"}
    assert "tibia" in dataset.provenance and "not available" in dataset.provenance
    lm = dataset.landmarks
    pelvis = cKDTree(mesh["pelvis"].vertices)
    for k in ("Right Anterior Superior Iliac Spine", "Left Anterior Superior Iliac Spine"):
        assert pelvis.query(lm[k])[0] < 0.003
    femur = mesh["femur"].vertices
    for k in ("Medial Epicondyle", "Lateral Epicondyle", "Greater Trochanter"):
        assert cKDTree(femur).query(lm[k])[0] < 0.003
    # femoral head: sphere fitted to the vertices near the A6 hip centre
    head = femur[np.linalg.norm(femur, axis=1) < 0.03]
    a = np.c_[2 * head, np.ones(len(head))]
    centre = np.linalg.lstsq(a, (head**2).sum(axis=1), rcond=None)[0][:3]
    assert np.linalg.norm(centre) < 0.006
    # patella in front of the trochlea without touching it; talus resting on the calcaneus
    d = cKDTree(femur).query(mesh["patella"].vertices)[0].min()
    assert 0.0005 < d < 0.01
    assert cKDTree(mesh["foot"].vertices).query(mesh["talus"].vertices)[0].min() < 0.003
    # the attachment points of Table A3 lie on their bones (vias may sit in soft tissue)
    trees = {
        "pelvis": cKDTree(np.vstack([mesh["pelvis"].vertices, mesh["sacrum"].vertices])),
        **{s: cKDTree(mesh[s].vertices) for s in ("femur", "patella", "talus", "foot")},
    }
    o = reference_pose(tables)
    dist = [
        trees[pp.segment].query(o[pp.segment] + pp.position)[0]
        for e in tables.elements
        for pp in (e.origin, e.insertion)
        if pp is not None and pp.position is not None and pp.segment in trees
    ]
    assert len(dist) > 200 and max(dist) < 0.015 and np.median(dist) < 0.004


# -- dataset --------------------------------------------------------------------------------------
def test_dataset_muscles(tables, dataset):
    assert len(dataset.muscles) == 55
    assert [m.name for m in dataset.muscles] == [muscle_name(p.name) for p in tables.parts]
    assert "Carbone et al. 2015" in dataset.provenance and "research use" in dataset.licence
    bodies = set(SEGMENTS)
    for m in dataset.muscles:
        assert len(m.origins) == 1 and len(m.insertions) == 1
        for a in (*m.origins, *m.insertions, *m.vias):
            assert a.body in bodies and a.shape is None
            assert a.source.startswith("tlem2/tables_csv/Table_A3_Muscle_tendon_lines_of_action.csv: ")
            assert len(np.unique(a.points, axis=0)) == len(a.points)  # distinct points
            assert np.all(np.abs(a.points) < 1.0)
        assert 0.1e-4 <= m.pcsa <= 100e-4
    gmax = dataset.muscle("gluteus_maximus_inferior")
    assert gmax.origins[0].body == "pelvis" and gmax.insertions[0].body == "femur"
    assert len(gmax.origins[0].points) == 6 and len(gmax.insertions[0].points) == 3
    assert "elements 1-6" in gmax.origins[0].source
    assert gmax.pcsa == pytest.approx(tables.pcsa_m2("Gluteus Maximus Inferior"))
    edl = dataset.muscle("extensor_digitorum_longus")
    assert [v.body for v in edl.vias] == ["tibia"] * 4 + ["foot"] * 2
    gm = dataset.muscle("gastrocnemius_medialis")  # tibial vias of a femur-to-foot muscle
    assert "vias 2-7 lie on the tibia" in gm.notes and "tibia" in gm.vias[1].source
    psoas = dataset.muscle("psoas_major")
    assert psoas.origins[0].body == "pelvis" and not psoas.vias and "spine" in psoas.notes
    assert "no insertion" in dataset.muscle("tibialis_posterior_medialis").notes


def test_every_muscle_builds(dataset):
    for m in dataset.muscles:
        core = build(m)
        assert [f["side"] for f in core.fits][:2] == ["origin", "insertion"]
        assert all(f["shape"] in SHAPES for f in core.fits)
        lines = core.lines(core.next_admissible(6, "equal-area"), "equal-area")
        assert np.all(np.isfinite(lines)) and lines.shape[1] == 2 + len(m.vias)


def test_load_dataset_folder_and_manifest(tlem_dir, tmp_path, monkeypatch):
    assert len(load_dataset(tlem_dir).muscles) == 55
    monkeypatch.setenv("MUSDISC_SHARED_DATA", str(tlem_dir.parent))
    ds = load_dataset(EXAMPLE)
    assert ds.name == "TLEM 2.0 right lower limb" and len(ds.muscles) == 55
    assert ds.source == str(EXAMPLE) and ds.muscles[0].sigma_Pa == pytest.approx(30e4)
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[dataset]\ntlem = "{tlem_dir}"\nunits = "mm"\n', encoding="utf-8")
    with pytest.raises(UnitsError, match="metres"):
        load_dataset(bad)
    bad.write_text(f'[dataset]\ntlem = "{tlem_dir}"\n[[muscles]]\nname = "x"\n', encoding="utf-8")
    with pytest.raises(InputError, match="only the \\[dataset\\] table"):
        load_dataset(bad)
    bad.write_text(f'[dataset]\ntlem = "{tlem_dir}"\nsynthetic = true\n', encoding="utf-8")
    with pytest.raises(InputError, match="unknown key 'synthetic'"):
        load_dataset(bad)
    with pytest.raises(InputError, match="not a TLEM 2.0 folder"):
        load_dataset(tmp_path)


# -- agreement with the authors' labels -----------------------------------------------------------
def test_expected_shape_mapping():
    assert expected_shape("Point") == "point"
    assert expected_shape("Line (3)") == "line3"
    assert expected_shape("Line(1)") == "line1"
    assert expected_shape("Area") == "plane"
    assert expected_shape("LineArea (2)") == "plane-or-line2"
    assert expected_shape("-") is None and expected_shape(None) is None
    with pytest.raises(ValueError):
        expected_shape("Curve")


def test_agreement_table(tables):
    ds = load_tlem_dataset(tables.folder, meshes=False)
    rows = agreement_table(ds, tables)
    assert len(rows) == 110
    s = agreement_summary(rows)
    lab = [r for r in rows if r["expected"] is not None]
    assert s["compared"] == len(lab) == 109 and s["unlabelled"] == 1  # psoas major origin: "-"
    assert s["agree"] == sum(r["agree"] for r in lab)
    assert s["agree_pct"] == pytest.approx(100 * s["agree"] / s["compared"], abs=0.05)
    assert s["agree"] <= s["agree_category"] <= s["compared"]
    assert sum(sum(v.values()) for v in s["confusion"].values()) == s["compared"]
    assert sum(sum(v.values()) for v in s["confusion_category"].values()) == s["compared"]
    assert set(s["confusion"]) == set(EXPECTED)
    # exact agreement on the diagonal (and plane or line k for LineArea (k))
    diag = sum(s["confusion"][e][e] for e in ("point", "line1", "line2", "line3", "plane"))
    diag += sum(s["confusion"][f"plane-or-line{k}"][x] for k in (1, 2, 3) for x in ("plane", f"line{k}"))
    assert diag == s["agree"]
    few = [r for r in lab if not r["enough_points"]]
    assert s["too_few_points"] == len(few) > 0 and s["enough_points"] + len(few) == s["compared"]
    assert all("fewer than" in r["note"] for r in few)
    assert all(r["n_points"] < r["needed_points"] for r in few)
    by = {(r["muscle"], r["side"]): r for r in rows}
    # a 2-point "Area" cannot be a plane; the three gluteus minimus insertions share one point label
    r = by[("gluteus_minimus_mid", "origin")]
    assert r["expected"] == "plane" and r["n_points"] == 2 and r["enough_points"] is False
    r = by[("gluteus_minimus_mid", "insertion")]
    assert len(r["shared_with"]) == 3 and r["group_shape"] in SHAPES
    assert by[("gluteus_maximus_inferior", "origin")]["agree"] is True  # Area, six points: plane
    text = format_agreement(rows, s)
    assert "exact agreement" in text and "gluteus_medius_anterior" in text


# -- the study from the command line --------------------------------------------------------------
def test_convergence_cli(tlem_dir, tmp_path, monkeypatch, capsys):
    from musdisc.cli import main

    monkeypatch.setenv("MUSDISC_SHARED_DATA", str(tlem_dir.parent))
    out = tmp_path / "tlem"
    t0 = time.perf_counter()
    assert main(["convergence", str(EXAMPLE), "--out", str(out), "--no-progress"]) == 0
    elapsed = time.perf_counter() - t0
    assert elapsed < 120, f"the TLEM 2.0 convergence study took {elapsed:.0f} s"
    res = json.loads((out / "convergence.json").read_text(encoding="utf-8"))
    assert len(res["muscles"]) == 55
    assert "Carbone" in res["dataset"]["provenance"]
    assert set(res["reference_points"]) == {"hip", "knee", "patellofemoral", "ankle", "subtalar"}
    for m in res["muscles"]:
        p = m["poses"][0]
        assert 1 <= m["rank"] <= p["n_reduced"] <= p["n_large"]
        if p["e_r_force_pct"] is not None:
            assert p["e_r_force_pct"] < 5.0
    printed = capsys.readouterr().out
    assert "gluteus_maximus_inferior" in printed and "e_r moment n/a" in printed  # point-point muscles
    for f in ("muscles.csv", "sweep.csv", "geometry.npz"):
        assert (out / f).is_file()
