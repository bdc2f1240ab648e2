"""The ROM study: poses of Table 2 on the LHDL hip (OpenSim model) and the TLEM 2.0 leg
(landmark-built model), moving insertion sides by the model's kinematics, joint centres, and a
cross-check of the generalised force against the moment-arm definition."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.discretise.lines import build
from musdisc.io import load_dataset
from musdisc.multibody.rom import link_dataset

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def lhdl(lhdl_manifest):
    ds = load_dataset(lhdl_manifest)
    return ds, link_dataset(ds)


@pytest.fixture(scope="module")
def tlem(shared):
    if not (shared / "tlem2" / "tables_csv").is_dir():
        pytest.skip("TLEM 2.0 tables not found")
    ds = load_dataset(EXAMPLES / "tlem2_leg.toml")
    return ds, link_dataset(ds)


def test_lhdl_poses_are_table2_clipped_to_the_model(lhdl):
    _, link = lhdl
    poses = {p.name: p for p in link.poses()}
    assert list(poses)[0] == "reference"
    assert set(poses) == {"reference"} | {
        f"hip_{d}_r_{e}" for d in ("flexion", "adduction", "rotation") for e in ("min", "max")
    }
    # LHDL_hip_r_v4.osim allows hip flexion -10..90 deg: Table 2's 121 is clipped, with a note
    assert poses["hip_flexion_r_max"].value_deg == pytest.approx(90.0)
    assert "clipped" in poses["hip_flexion_r_max"].note
    assert poses["hip_adduction_r_min"].value_deg == pytest.approx(-40.0)
    assert poses["hip_adduction_r_min"].note == ""


def test_lhdl_frames_agree_with_the_nms_landmarks(lhdl):
    ds, link = lhdl
    hip = next(j for j in link.km.model["joints"] if j["name"] == "hip_r")
    # the model's hip centre (in the CT frame of every body) is the digitised HJC landmark
    np.testing.assert_allclose(hip["parent_offset"]["translation"], ds.landmarks["HJC"], atol=1e-3)
    # the femur's long axis (ISB y: from the mid-condyle point to the hip centre) is the y axis of
    # the hip joint frame in the femur, within a few degrees
    from musdisc.multibody.kinematics import KinematicModel  # noqa: F401  (the link's model)
    from oracles.osim_reference import offset_transform

    y_model = offset_transform(hip["child_offset"])[:3, 1]
    y_nms = ds.landmarks["HJC"] - ds.landmarks["Mid_Condyle"]
    cos = y_model @ y_nms / np.linalg.norm(y_nms)
    assert np.degrees(np.arccos(cos)) < 8.0


def test_insertion_side_moves_with_the_model(lhdl):
    ds, link = lhdl
    m = ds.muscle("gluteus_medius")
    poses = link.poses()
    t = link.transforms(m, np.array([p.q for p in poses]))
    km = link.km
    x = km.body_transforms(np.array([p.q for p in poses]))
    o, i = km.body_names.index("pelvis"), km.body_names.index("femur_r")
    p_femur = m.insertions[0].points[0]
    for k in range(len(poses)):
        want = np.linalg.inv(x[k, o]) @ x[k, i] @ np.append(p_femur, 1.0)
        np.testing.assert_allclose(t[k] @ np.append(p_femur, 1.0), want, atol=1e-12)
        assert np.allclose(t[k][:3, :3].T @ t[k][:3, :3], np.eye(3), atol=1e-12)
    # the hip centre is fixed in both bones: T leaves it in place (the model's parent and child
    # joint frames differ by 1 um)
    hjc = link.joint_centres(m)[0].point
    for k in range(len(poses)):
        np.testing.assert_allclose((t[k] @ np.append(hjc, 1.0))[:3], hjc, atol=5e-6)


@pytest.mark.parametrize("fixture", ["lhdl", "tlem"])
def test_moment_about_the_joint_centre_is_force_times_moment_arm(fixture, request):
    """For one line, the flexion component of the muscle's moment about the hip centre on the
    distal bone divided by its force is the moment arm -dL/dq of that line (central differences
    of its length over hip flexion) - the effect module against the definition."""
    ds, link = request.getfixturevalue(fixture)
    km = link.km
    c = km.coordinate_index("hip_flexion_r")
    checked = 0
    for m in ds.muscles:
        o, i = link.muscle_bodies(m)
        if o not in ("pelvis",) or i not in ("femur", "femur_r") or m.vias:
            continue
        core = build(m)
        centre = link.joint_centres(m)[0]
        hip = next(j for j in km.model["joints"] if j["name"] == "hip_r")
        from oracles.osim_reference import offset_transform

        axis = (link.x_db[o] @ offset_transform(hip["parent_offset"]))[:3, 2]  # first rotation axis
        for p in link.poses():
            q = p.q
            t = link.transforms(m, q[None])
            y = core.effect(1, 100.0, "equal-area", t, centre.point[None], [centre.side])[0]
            ma_effect = y[15:18] @ axis / 100.0

            def length(qq, m=m, core=core):
                tt = link.transforms(m, qq[None])[0]
                ci = (tt @ np.append(core.insertion_centroid, 1.0))[:3]
                return np.linalg.norm(ci - core.origin_centroid)

            h = 1e-6
            qp, qm = q.copy(), q.copy()
            qp[c] += h
            qm[c] -= h
            ma_def = -(length(qp) - length(qm)) / (2 * h)
            assert ma_effect == pytest.approx(ma_def, abs=1e-7), (m.name, p.name)
            checked += 1
    assert checked >= 7


def test_convergence_over_the_rom_on_lhdl(tmp_path, lhdl_manifest):
    out = tmp_path / "rom"
    assert (
        main(
            [
                "convergence",
                str(lhdl_manifest),
                "--out",
                str(out),
                "--poses",
                "rom",
                "--about",
                "joint",
                "--routing",
                "straight",
                "--no-progress",
            ]
        )
        == 0
    )
    res = json.loads((out / "convergence.json").read_text())
    assert res["settings"]["poses"] == "rom" and res["settings"]["about"] == "joint"
    for m in res["muscles"]:
        names = [p["pose"] for p in m["poses"]]
        assert names[0] == "reference" and len(names) == 7
        for p in m["poses"]:
            assert set(p["large"]["moments_about"]) == {"hip_r"}
            assert p["e_r_force_pct"] < 1.5
        # the pose changes the moment about the hip centre
        mo = [np.linalg.norm(p["large"]["moments_about"]["hip_r"]["insertion_bone_Nm"]) for p in m["poses"]]
        assert np.ptp(mo) > 0.01 * max(mo)


def test_rom_needs_kinematics(tmp_path, capsys):
    manifest = EXAMPLES.parent / "data" / "synthetic" / "synthetic.toml"
    assert (
        main(["convergence", str(manifest), "--out", str(tmp_path / "x"), "--poses", "rom", "--no-progress"])
        == 2
    )
    assert "[kinematics]" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_tlem_rom_poses_and_joint_centres(tlem):
    ds, link = tlem
    names = [p.name for p in link.poses()]
    assert len(names) == 11  # reference + 5 coordinates x (min, max)
    assert all(p.note == "" for p in link.poses())  # the model's ranges are Table 2's
    rf = ds.muscle("rectus_femoris_1") if any(m.name == "rectus_femoris_1" for m in ds.muscles) else None
    if rf is not None:
        centres = [c.name for c in link.joint_centres(rf)]
        assert "hip_r" in centres
    assert any("sphere" in n for n in link.notes)


def test_a_body_the_model_lacks_is_named(tmp_path, lhdl_manifest, capsys):
    p = tmp_path / "bad_bodies.toml"  # paths in the manifest are relative to its root (shared data)
    p.write_text(lhdl_manifest.read_text().replace('femur = "femur_r"', 'femur = "thigh_r"'))
    out = tmp_path / "o"
    assert main(["convergence", str(p), "--out", str(out), "--poses", "rom", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "thigh_r" in err and "femur_r" in err
    assert not out.exists()
