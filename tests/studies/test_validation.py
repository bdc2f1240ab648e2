"""The validation against the LHDL fibre model: the moment arms of musdisc's lines are -dL/dq of
their own lengths, the bundles' curves are OpenSim's (the shipped muscle-analysis output), the
fibre files' sign is turned into OpenSim's, the scores follow their definitions, and the command
writes its files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.studies.validation import (
    MotionResult,
    read_fibre_models,
    read_literature,
    run_validation,
)


@pytest.fixture(scope="module")
def fibre_dir(shared):
    d = shared / "lhdl_hip" / "reference" / "fibre_models"
    if not d.is_dir():
        pytest.skip(f"LHDL fibre models not found at {d}")
    return d


@pytest.fixture(scope="module")
def validation(lhdl_manifest, fibre_dir):
    import musdisc

    # the chapter's straight lines (the LHDL default is routed; the routed validation: below)
    return run_validation(musdisc.load_dataset(lhdl_manifest), fibre_dir, routing="straight")


def test_fibre_files_are_read_in_opensims_sign(fibre_dir):
    f = read_fibre_models(fibre_dir)
    assert {c for _, c in f} == {"hip_flexion_r", "hip_adduction_r", "hip_rotation_r"}
    gmax, psoas = f[("gluteus_maximus", "hip_flexion_r")], f[("psoas", "hip_flexion_r")]
    assert gmax.arms_m.shape[1] == 100
    # anatomy: gluteus maximus extends the hip (negative flexion arm), psoas flexes it
    assert (gmax.mean_m < 0).all() and (psoas.mean_m > 0).all()
    # the rows sit at the midpoints of the file's angle grid: -10..60 deg
    a = np.degrees(gmax.angles_rad)
    assert a[0] > -10 and a[-1] < 60 and np.allclose(np.diff(a), np.diff(a)[0])
    lit = read_literature(fibre_dir.parent / "literature")
    assert {c.muscle for c in lit} == {"gluteus_maximus", "gluteus_medius", "psoas"}
    nem = next(c for c in lit if c.muscle == "gluteus_maximus")
    assert (nem.arms_m < 0).all() and np.abs(nem.arms_m).max() < 0.1  # mm, extension: negated


def test_the_lines_moment_arms_are_minus_dl_dq(lhdl_manifest, tmp_path):
    """The exported straight lines' moment arms (the Rust kinematics, OpenSim's definition)
    against central differences of the same lines' lengths."""
    import musdisc
    from musdisc.multibody.export import build_osim
    from musdisc.multibody.kinematics import KinematicModel

    ds = musdisc.load_dataset(lhdl_manifest)
    osim = tmp_path / "lines.osim"
    build_osim(ds, osim, lines=6)
    km = KinematicModel.from_osim(osim)
    rng = np.random.default_rng(5)
    h = 1e-6
    for coord in ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r"):
        c = km.coordinate_index(coord)
        q = np.tile(km.default_pose, (5, 1))
        q[:, 6:9] = rng.uniform(-0.5, 0.5, (5, 3))
        qp, qm = q.copy(), q.copy()
        qp[:, c] += h
        qm[:, c] -= h
        _, r = km.lengths_and_moment_arms(q)
        fd = -(km.lengths_and_moment_arms(qp)[0] - km.lengths_and_moment_arms(qm)[0]) / (2 * h)
        lines = [k for k, n in enumerate(km.muscle_names) if "_" in n and n.rsplit("_", 1)[1].isdigit()]
        assert len(lines) >= 20
        np.testing.assert_allclose(r[:, lines, c], fd[:, lines], atol=1e-8)


def test_the_bundles_curves_are_opensims(validation, shared):
    """The LHDL model's bundles, computed by musdisc, against OpenSim's own muscle analysis of
    the same model (moment_arms/LHDL_hip_<motion>.mot), force-weighted the same way."""
    from musdisc.io.motion import read_motion

    bundles = {"gluteus_maximus": ["glut_max1_r", "glut_max2_r", "glut_max3_r"], "iliacus": ["iliacus_r"]}
    for r in validation.results:
        if r.muscle not in bundles:
            continue
        motion = r.coordinate.removeprefix("hip_").removesuffix("_r")
        mot = read_motion(shared / "lhdl_hip" / "opensim" / "moment_arms" / f"LHDL_hip_{motion}.mot")
        ang = np.asarray(mot.column(r.coordinate), dtype=float)
        ang = np.radians(ang) if np.abs(ang).max() > 3.5 else ang
        ref = np.mean([np.asarray(mot.column(b), dtype=float) for b in bundles[r.muscle]], axis=0)
        expected = np.interp(r.angles_rad, ang, ref)
        inside = (r.angles_rad >= ang.min()) & (r.angles_rad <= ang.max())
        assert r.bundles_m is not None and inside.sum() > 50
        # the .mot rows are 0.7-1 deg apart: linear interpolation is good to ~1e-5 m, except
        # beside iliacus' conditional path point, which switches between two rows (a kink)
        d = np.abs(r.bundles_m[inside] - expected[inside])
        assert np.median(d) < 1e-5 and (d < 5e-5).mean() > 0.97 and d.max() < 5e-4


def test_scores_follow_their_definitions():
    a = np.linspace(-0.5, 0.5, 11)
    z = np.zeros_like(a)
    r = MotionResult(
        "m", "hip_flexion_r", a, z, z - 0.002, z + 0.002, z + 0.003, z + 0.001, None,
        np.full_like(a, math.nan), 10, 2,
    )
    assert r.rmse_mm("large") == pytest.approx(3.0) and r.rmse_mm("reduced") == pytest.approx(1.0)
    assert r.in_band("large") == 0.0 and r.in_band("reduced") == 1.0
    assert r.rmse_mm("bundles") is None


def test_validate_writes_the_table_and_the_report(lhdl_manifest, fibre_dir, tmp_path, validation):
    out = tmp_path / "val"
    args = ["validate", str(lhdl_manifest), "--fibres", str(fibre_dir), "--routing", "straight"]
    assert main([*args, "--out", str(out)]) == 0
    doc = json.loads((out / "validation.json").read_text())
    assert doc["routing"] == "straight" and len(doc["scores"]) == 12 and "negated" in doc["sign_convention"]
    assert (out / "report.html").is_file() and (out / "figures" / "moment_arms.png").is_file()
    # the RMSE of the table is that of the curves in moment_arms.csv
    rows = np.genfromtxt(out / "moment_arms.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    s = doc["scores"][0]
    sel = (rows["muscle"] == s["muscle"]) & (rows["coordinate"] == s["coordinate"])
    rmse = 1e3 * np.sqrt(np.mean((rows["large_m"][sel] - rows["fibre_mean_m"][sel]) ** 2))
    assert rmse == pytest.approx(s["rmse_large_mm"], rel=1e-12)
    # the straight lines: psoas and iliacus lines run through the femur in some pose
    through = {s["muscle"]: s["crossing_large_max_pct"] for s in doc["scores"]}
    assert through["psoas_major"] > 50 and through["iliacus"] > 50
    # per bone mesh: a line crossing several meshes counts on each, so no mesh has more than the
    # whole muscle's share, and together they hold at least it
    for s in doc["scores"]:
        by = s["crossing_large_by_bone_max_pct"]
        assert all(0 < v <= s["crossing_large_max_pct"] + 1e-9 for v in by.values())
        total = s["crossing_large_max_pct"]
        assert sum(by.values()) >= total - 1e-9 if total else not by
    psoas = next(s for s in doc["scores"] if s["muscle"] == "psoas_major")
    assert any(k.endswith("(femur)") for k in psoas["crossing_large_by_bone_max_pct"])


def test_validate_without_fibre_files_is_an_error(lhdl_manifest, tmp_path, capsys):
    empty = tmp_path / "nofibres"
    empty.mkdir()
    assert main(["validate", str(lhdl_manifest), "--fibres", str(empty), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no fibre-model files" in err and not (tmp_path / "o").exists()


def test_the_reduced_hip_moment_error_follows_its_definition(validation):
    """Psoas: four point-like slips to one point, so the reduced lines are the large ones' four
    distinct lines with the same force shares: the same hip moments (e_r 0); the broad gluteus
    maximus' reduced lines are not its large ones."""
    by = {(r.muscle, r.coordinate): r for r in validation.results}
    psoas = by[("psoas_major", "hip_flexion_r")]
    assert psoas.e_r_hip_moment_pct is not None and psoas.e_r_hip_moment_pct.max() < 1e-9
    gmax = by[("gluteus_maximus", "hip_flexion_r")].e_r_hip_moment_pct
    assert gmax is not None and gmax.max() > 1e-3


def test_each_row_says_which_targets_it_meets_and_why_not():
    """targets_of on made-up curves: a curve inside the band within the RMSE target meets those
    two; one 10 mm above the fibres misses both, the reasons giving the sign and the size; lines
    through a point-like via are named; straight lines through bone are told to route."""
    from musdisc.studies.validation import TARGET_RMSE_MM, Validation, targets_of

    a = np.linspace(-0.5, 0.5, 13)
    z = np.zeros_like(a)
    cross = np.full_like(a, math.nan)
    cross[::6] = [0.0, 40.0, 0.0]
    band = (z, z - 0.004, z + 0.004)
    good = MotionResult("good", "hip_flexion_r", a, *band, z + 0.001, z, None, z.copy(), 9, 4)
    bad = MotionResult("bad", "hip_flexion_r", a, *band, z + 0.010, z, z + 0.002, cross, 9, 4)
    bad.crossing_by_bone_pct = {"femur.vtk (femur)": 40.0, "pelvis.vtk (pelvis)": 10.0}
    v = Validation("d", "straight", [good, bad], [], "f", funnels={"bad": [("via", "brim")]})
    met, why = targets_of(v, good)
    assert met == {"rmse": True, "in_band": True, "no_crossing": True} and why == []
    met, why = targets_of(v, bad)
    assert met == {"rmse": False, "in_band": False, "no_crossing": False}
    text = " ".join(why)
    assert f"RMSE 10.0 mm > {TARGET_RMSE_MM:g} mm" in text and "larger than the fibres' mean at 100%" in text
    assert "own bundles are at 2.0 mm (within the target" in text
    assert "band at 0%" in text and "6.0 mm outside" in text
    assert "point-like via 'brim'" in text and "40% of the force" in text and "--routing bone" in text
    assert "through femur.vtk (femur) up to 40%, pelvis.vtk (pelvis) up to 10%" in text


def test_the_report_gives_the_reasons_muscle_by_muscle(validation, tmp_path):
    from musdisc.report.validation import write_validation_report
    from musdisc.studies.validation import to_json

    doc = to_json(validation)
    for s in doc["scores"]:
        assert set(s["targets_met"]) == {"rmse", "in_band", "no_crossing"}
        assert s["targets_met"]["rmse"] == (s["rmse_large_mm"] <= 8.0)
        assert bool(s["why_not"]) == (not all(s["targets_met"].values()))
    psoas = next(s for s in doc["scores"] if s["muscle"] == "psoas_major")
    if not (psoas["targets_met"]["rmse"] and psoas["targets_met"]["in_band"]):
        assert any("point-like via 'pelvic_brim'" in w for w in psoas["why_not"])
    assert any("--routing bone" in w for w in psoas["why_not"])  # straight lines through bone
    html = write_validation_report(validation, tmp_path).read_text()
    assert "Why not, muscle by muscle" in html and "<b>psoas_major, hip_flexion_r</b> (missed:" in html


def test_routed_validation_takes_the_routed_reduced_count(lhdl_manifest, fibre_dir):
    """With routing = "bone", the reduced representation is rank(A) of the routed lines (the
    routed sweep at the pose as digitised), which for gluteus maximus is not the straight count."""
    import musdisc
    from musdisc.discretise.lines import build
    from musdisc.multibody.rom import link_dataset
    from musdisc.multibody.routed_effect import RoutedSweep, reference_pose

    ds = musdisc.load_dataset(lhdl_manifest)
    v = run_validation(ds, fibre_dir, muscles=["gluteus_maximus"], routing="bone")
    m, link = ds.muscle("gluteus_maximus"), link_dataset(ds)
    r = v.routings["gluteus_maximus"]
    routed = RoutedSweep(link, m, r, reference_pose(link, m)[None]).convergence(m.max_force_N)[0]
    straight = build(m).convergence(m.max_force_N)[0]
    assert {x.n_reduced for x in v.results} == {routed["n_reduced"]} != {straight["n_reduced"]}
