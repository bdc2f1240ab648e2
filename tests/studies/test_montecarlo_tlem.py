"""Monte Carlo on the TLEM 2.0 landmark-built leg (musdisc.studies.montecarlo, case tlem2):
the leg rebuilt from moved landmarks (analytic checks of the joint centres and hinge axes), the
attachment points moved and the parts re-discretised, the integer line-count column, a sample
whose joint axis is degenerate recorded and excluded, and the two examples
(landmark_uncertainty.toml, discretisation_uncertainty.toml) from one command each, through a
scheduler address and in process, with the same numbers."""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.errors import ModelError
from musdisc.multibody.kinematics import KinematicModel
from musdisc.studies import montecarlo as mc

ROOT = Path(__file__).resolve().parents[2]
LANDMARKS = ROOT / "examples" / "landmark_uncertainty.toml"
DISCRETISATION = ROOT / "examples" / "discretisation_uncertainty.toml"


@pytest.fixture(scope="module")
def data(shared) -> Path:
    for rel in ("tlem2/tables_csv", "gait2392/subject01_simbody.osim", "gait2392/subject01_walk1_ik.mot"):
        if not (shared / rel).exists():
            pytest.skip(f"{rel} not in the shared data")
    os.environ.setdefault("MUSDISC_SHARED_DATA", str(shared))
    return shared


@pytest.fixture(scope="module")
def ctx(data) -> mc.TlemContext:
    c = mc.prepare(mc.load_montecarlo(LANDMARKS))
    assert isinstance(c, mc.TlemContext)
    return c


def _x(ctx: mc.TlemContext, **mm) -> list[float]:
    """A sample at the nominal values except the named columns (mm)."""
    names = [c.name for c in ctx.columns]
    x = [c.nominal for c in ctx.columns]
    for k, v in mm.items():
        x[names.index(k)] = v
    return x


def _joint(leg: dict, name: str) -> dict:
    return next(j for j in leg["joints"] if j["name"] == name)


def _fixed_on_both(km: KinematicModel, joint: str, point: np.ndarray, q: np.ndarray) -> float:
    """|a - b| (m) at pose q for the ground point ``point`` (neutral pose) carried by the joint's
    parent (a) and by its child (b): 0 for a point on the joint's axis (or its ball's centre)."""
    j = next(j for j in km.model["joints"] if j["name"] == joint)
    x0 = km.body_transforms(km.default_pose)[0]
    x = km.body_transforms(q)[0]
    out = []
    for b in (j["parent"], j["child"]):
        local = np.linalg.solve(x0[b], np.append(point, 1.0))
        out.append((x[b] @ local)[:3])
    return float(np.linalg.norm(out[0] - out[1]))


def test_the_nominal_sample_is_the_table_a6_leg(ctx):
    leg = mc.leg_for_sample(ctx, _x(ctx))
    for a, b in zip(leg["joints"], ctx.leg["joints"], strict=True):
        assert a["parent_offset"]["translation"] == pytest.approx(
            b["parent_offset"]["translation"], abs=1e-15
        )
        assert a["child_offset"]["translation"] == pytest.approx(b["child_offset"]["translation"], abs=1e-15)
        for ax, bx in zip(a["axes"], b["axes"], strict=True):
            assert ax["axis"] == pytest.approx(bx["axis"], abs=1e-15)


def test_a_moved_hip_centre_moves_the_ball_not_the_bones(ctx):
    d = np.array([0.3, -0.2, 0.4])  # mm
    leg = mc.leg_for_sample(ctx, _x(ctx, HC_x_mm=d[0], HC_y_mm=d[1], HC_z_mm=d[2]))
    km, km0 = KinematicModel(leg), KinematicModel(ctx.leg)
    # the segments stay where the data put them in the neutral pose
    assert np.allclose(km.body_transforms(km.default_pose), km0.body_transforms(km0.default_pose), atol=1e-15)
    q = km.default_pose.copy()
    q[:3] = np.radians([40.0, -15.0, 20.0])  # hip flexion, adduction, rotation
    new = ctx.landmarks_m["hip_centre"] + 1e-3 * d
    assert _fixed_on_both(km, "hip_r", new, q) < 1e-12  # the femur turns about the moved centre
    assert _fixed_on_both(km, "hip_r", ctx.landmarks_m["hip_centre"], q) > 1e-4


def test_the_knee_axis_turns_with_its_landmarks_line(ctx):
    me, le = ctx.landmarks_m["medial_epicondyle"], ctx.landmarks_m["lateral_epicondyle"]
    dx = 4.0  # mm, the lateral epicondyle anterior
    leg = mc.leg_for_sample(ctx, _x(ctx, LE_ap_x_mm=dx))
    d0 = (le - me) / np.linalg.norm(le - me)
    le1 = le + [1e-3 * dx, 0, 0]
    d1 = (le1 - me) / np.linalg.norm(le1 - me)
    axis0 = np.asarray(_joint(ctx.leg, "knee_r")["axes"][0]["axis"])
    axis1 = np.asarray(_joint(leg, "knee_r")["axes"][0]["axis"])
    # the Table A6 axis turned by the rotation taking the landmarks' line onto the new one: its
    # angle to the line and its component along the rotation's axis are kept
    k = np.cross(d0, d1) / np.linalg.norm(np.cross(d0, d1))
    assert axis1 @ d1 == pytest.approx(axis0 @ d0, abs=1e-12)
    assert axis1 @ k == pytest.approx(axis0 @ k, abs=1e-12)
    assert np.linalg.norm(axis1) == pytest.approx(1.0) and 1e-3 < np.linalg.norm(axis1 - axis0) < 0.1
    # the axis passes through the moved centre: that point stays on both bones under flexion
    km = KinematicModel(leg)
    q = km.default_pose.copy()
    q[km.coordinate_index("knee_angle_r")] = math.radians(-60)
    centre = ctx.centres_m["knee_r"] + (le1 - le) / 2
    for s in (-0.05, 0.05):
        assert _fixed_on_both(km, "knee_r", centre + s * axis1, q) < 1e-12
    assert _fixed_on_both(km, "knee_r", ctx.centres_m["knee_r"], q) > 1e-4
    # the hip and ankle did not move
    for j in ("hip_r", "ankle_r"):
        assert _joint(leg, j) == _joint(ctx.leg, j)


def test_landmark_axes_pass_through_the_landmarks(ctx):
    from dataclasses import replace

    c2 = replace(ctx, joint_axes="landmarks")
    leg = mc.leg_for_sample(c2, _x(c2, MM_cc_y_mm=1.0))
    mm = ctx.landmarks_m["medial_malleolus"] + [0, 1e-3, 0]
    lm = ctx.landmarks_m["lateral_malleolus"]
    km = KinematicModel(leg)
    q = km.default_pose.copy()
    q[km.coordinate_index("ankle_angle_r")] = math.radians(15)
    for p in (mm, lm, (mm + lm) / 2):
        assert _fixed_on_both(km, "ankle_r", p, q) < 1e-12


@pytest.mark.parametrize(
    ("dz", "message"),
    [(-80.0, "are 8.8 mm apart (< 10 mm)"), (-76.0, "turned 51 deg (> 45)")],
)
def test_a_degenerate_knee_axis_cannot_be_built(ctx, dz, message):
    from dataclasses import replace

    inp = mc.Input(
        "LE_ml",
        (),
        "uniform",
        {"lo": -100.0, "hi": 0.0},
        kind="landmark",
        landmark="lateral_epicondyle",
        components=("z",),
    )
    c2 = replace(ctx, inputs=[inp], columns=[mc.Column("LE_ml_z_mm", 0, "mm", component=2, nominal=0.0)])
    with pytest.raises(ModelError, match="knee_r axis is degenerate") as e:
        mc.leg_for_sample(c2, [dz])
    assert message in str(e.value)


def _study(tmp_path: Path, src: Path, edit) -> Path:
    text = edit(src.read_text())
    p = tmp_path / src.name
    p.write_text(text)
    return p


def test_a_degenerate_sample_is_recorded_and_excluded_from_the_statistics(data, tmp_path):
    """The lateral epicondyle moved medially by 55-95 mm: the samples beyond 73 mm make the knee
    axis degenerate; each is recorded with its error and counted, the others make the statistics."""
    text = LANDMARKS.read_text().split("[[inputs]]")[0]
    head = text[: text.index("# Chapter 6, Table 1")] + text[text.index("[sampling]") :]

    def edit(_: str) -> str:
        return (
            head.replace("samples = 200", "samples = 12").replace(
                "lines = 1\n",
                'lines = 1\nmuscles = ["gluteus_.*", "iliacus_.*", "psoas_major", "vastus_.*", "soleus_.*",'
                ' "gastrocnemius_.*"]\n',
            )
            + '[[inputs]]\nname = "LE_ml"\nkind = "landmark"\nlandmark = "lateral_epicondyle"\n'
            'components = ["z"]\ndistribution = "uniform"\nlo = -95.0\nhi = -55.0\n'
        )

    study = _study(tmp_path, LANDMARKS, edit)
    cfg = mc.load_montecarlo(study, batch_size=4)
    out = tmp_path / "out"
    s = mc.run_montecarlo(cfg, out, workers=0, progress=False)
    dz = np.array([float(r.split(",")[1]) for r in (out / "samples.csv").read_text().splitlines()[1:]])
    ctx = mc.prepare(cfg)
    assert isinstance(ctx, mc.TlemContext)
    me, le = ctx.landmarks_m["medial_epicondyle"], ctx.landmarks_m["lateral_epicondyle"]
    d0 = (le - me) / np.linalg.norm(le - me)
    bad = []
    for v in dz:
        d = le + [0, 0, 1e-3 * v] - me
        turn = math.degrees(math.acos(np.clip(d0 @ d / np.linalg.norm(d), -1, 1)))
        bad.append(1e3 * np.linalg.norm(d) < mc.MIN_AXIS_LANDMARK_DISTANCE_MM or turn > mc.MAX_AXIS_TURN_DEG)
    bad = np.array(bad)
    assert 0 < bad.sum() < len(bad)
    r = mc.read_results(out)
    assert np.array_equal(~r["ok"], bad)
    assert s["samples"]["n_failed"] == bad.sum() and s["samples"]["failed_by_error"] == {
        "ModelError": bad.sum()
    }
    assert all("knee_r axis is degenerate" in f["error"] for f in s["samples"]["failures"])
    for o in s["outputs"]:
        assert o["n_samples"] + o["n_excluded_unsolved_frame"] == (~bad).sum()
    rows = (out / "outputs.csv").read_text().splitlines()[1:]
    assert [("ModelError" in row) for row in rows] == list(bad)


def test_moving_a_whole_area_translates_its_lines(ctx):
    """An area moved rigidly is re-fitted to the same shape moved: the lines' ends on it move by
    the same vector and the other ends stay (the fits are invariant under rigid motion)."""
    from dataclasses import replace

    from musdisc.multibody.rom import KinematicLink

    k = next(i for i, m in enumerate(ctx.muscles) if m.name == "gluteus_medius_anterior")
    inp = mc.Input(
        "GMedA_o",
        ("gluteus_medius_anterior",),
        "normal",
        {"mean": 0.0, "sd": 1.0},
        kind="attachment",
        area="origin",
        points="together",
    )
    cols = [mc.Column(f"GMedA_o_{c}_mm", 0, "mm", component=i, nominal=0.0) for i, c in enumerate("xyz")]
    pts = [(k, "origin", 0, p) for p in range(len(ctx.muscles[k].origins[0].points))]
    c2 = replace(
        ctx,
        inputs=[inp],
        columns=cols,
        input_points=[pts],
        input_muscles=[[k]],
        counts=[5 if i == k else n for i, n in enumerate(ctx.counts)],
    )
    link = KinematicLink(KinematicModel(ctx.leg), ctx.body_map, ctx.x_db)
    base, which = mc.muscles_for_sample(c2, [0.0, 0.0, 0.0], link)
    moved, _ = mc.muscles_for_sample(c2, [1.0, -2.0, 0.5], link)
    i = which.index(k)
    assert base[i].n == moved[i].n == 5
    # the pelvis frame is parallel to the dataset frame: the origins moved by (1, -2, 0.5) mm
    assert np.allclose(moved[i].lines[:, 0] - base[i].lines[:, 0], [1e-3, -2e-3, 0.5e-3], atol=1e-12)
    assert np.allclose(moved[i].lines[:, -1], base[i].lines[:, -1], atol=1e-12)
    for j in range(len(base)):  # every other part as it was
        if j != i:
            assert np.array_equal(moved[j].lines, base[j].lines)


@pytest.fixture(scope="module")
def scheduler(data):
    """A running Dask cluster of 2 worker processes: its scheduler's address."""
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.CRITICAL,
    ) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def discretisation(scheduler, tmp_path_factory) -> tuple[Path, dict]:
    """The discretisation example from one command, through the scheduler address."""
    out = tmp_path_factory.mktemp("mcd") / "remote"
    args = [
        "montecarlo",
        str(DISCRETISATION),
        "--out",
        str(out),
        "--samples",
        "46",
        "--batch-size",
        "12",
        "--scheduler",
        scheduler,
        "--no-progress",
    ]
    assert main(args) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_the_discretisation_example_samples_points_and_integer_line_counts(discretisation):
    out, s = discretisation
    assert s["execution"]["mode"].endswith("(2 workers)") and s["samples"]["n_failed"] == 0
    names = [c["name"] for c in s["columns"]]
    # 6 origin points x 3 components each, the posterior origin's 3, and the two line counts
    assert len(names) == 18 + 3 + 2 and names[0] == "GMedA_origin_p1_x_mm" and names[-1] == "n_GMin_lines"
    r = mc.read_results(out)
    n_med, n_min = r["x"][:, names.index("n_GMed_lines")], r["x"][:, names.index("n_GMin_lines")]
    # integers lo..hi, stratified: with 46 samples each of 1..10 appears 3 to 6 times
    assert set(n_med) == set(range(1, 11)) and set(np.bincount(n_med.astype(int))[1:]) <= {3, 4, 5, 6}
    assert set(n_min) == set(range(1, 7))
    # every part but the 5 sampled ones keeps its one line (equal-area admits every count)
    assert np.array_equal(r["lines"], 50 + 2 * n_med.astype(int) + 3 * n_min.astype(int))
    assert s["baseline_lines"] == 50 + 5 + 3 + 3 * 2
    noise = r["x"][:, : 18 + 3]
    assert np.all(np.abs(noise) <= 4.5) and 1.0 < noise.std() < 2.0  # truncated normal, SD 1.5 mm
    # the abductors' force at its peak follows the line counts first
    top = {o["name"]: o["sensitivity"][0]["input"] for o in s["outputs"] if o["sensitivity"]}
    assert top["gluteus_minimus_peak1_BW"] == "n_GMin_lines"
    assert (out / "report.html").is_file() and (out / "figures" / "muscle_curves_walk1.png").is_file()


def test_the_discretisation_example_in_process_gives_the_same_numbers(discretisation):
    """Samples 0, 17 and 45 run again in this process, alone: the same numbers as on the workers."""
    remote, _ = discretisation
    cfg = mc.load_montecarlo(DISCRETISATION, samples=46)
    ctx = mc.prepare(cfg)
    x = mc.sample_table(cfg, ctx.columns)
    a = mc.read_results(remote)
    assert np.array_equal(a["x"], x)
    ids = [0, 17, 45]
    b = mc.run_batch(ctx, ids, x[ids])
    assert np.array_equal(a["lines"][ids], b["lines"]) and b["ok"].all()
    for key in ("solved", "curves_BW", "muscles_BW"):
        assert np.array_equal(a["trials"]["walk1"][key][ids], b["trials"][0][key]), key


def test_the_landmark_example_through_a_scheduler(scheduler, tmp_path):
    out = tmp_path / "lu"
    args = [
        "montecarlo",
        str(LANDMARKS),
        "--out",
        str(out),
        "--samples",
        "22",
        "--batch-size",
        "6",
        "--scheduler",
        scheduler,
        "--no-progress",
    ]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert len(s["columns"]) == 11 and s["samples"]["n_ok"] == 22
    # the right gait cycle found within the window (heel strike to heel strike, gait.cycles)
    tr = s["trials"][0]
    assert tr["window_s"] == [0.5, 2.0] and tr["cycles"] == "R"
    assert tr["t0_s"] == pytest.approx(0.618, abs=0.005) and tr["t1_s"] == pytest.approx(1.852, abs=0.005)
    assert abs(tr["times_s"][0] - tr["t0_s"]) < 1 / 60 and abs(tr["times_s"][-1] - tr["t1_s"]) < 1 / 60
    names = {o["name"] for o in s["outputs"]}
    assert {"hip_r_peak2_F_BW", "hip_abductors_peak1_BW", "ankle_plantarflexors_peak1_BW"} <= names
    # the knee's contact force at its second peak depends on the epicondyles' AP positions
    knee = next(o for o in s["outputs"] if o["name"] == "knee_r_peak2_F_BW")
    assert knee["sensitivity"][0]["input"] in ("ME_ap_x_mm", "LE_ap_x_mm")
    assert 0 < knee["sd_BW"] < 0.5  # the thesis: joint forces vary by up to 0.30 BW
    assert s["samples"]["lines_of_action"] == {"min": 55, "max": 55, "mean": 55.0}


def test_the_body_match_follows_the_samples_leg_length(ctx):
    """musdisc.gait.body_match.rescaled: the same leg gives the same moments; a moved hip centre
    changes the leg length, hence the length ratio and the moments, not the forces."""
    from musdisc.gait.body_match import rescaled

    m = ctx.matches[0]
    same = rescaled(m, KinematicModel(ctx.leg))
    assert np.allclose(same.tau, m.tau, rtol=1e-12, atol=0) and np.array_equal(same.interseg, m.interseg)
    km = KinematicModel(mc.leg_for_sample(ctx, _x(ctx, HC_y_mm=0.4, HC_x_mm=-0.3)))
    r = rescaled(m, km)
    names = [j["name"] for j in km.model["joints"]]
    c = km.joint_origins(km.default_pose, [names.index(j) for j in ("hip_r", "knee_r", "ankle_r")])[0]
    length = np.linalg.norm(c[1] - c[0]) + np.linalg.norm(c[2] - c[1])
    s = m.scale
    ratio = length / (s["volunteer_thigh_m"] + s["volunteer_shank_m"])
    assert r.scale["length_ratio"] == pytest.approx(ratio, rel=1e-12) and ratio != s["length_ratio"]
    assert np.allclose(r.tau, m.volunteer_tau * s["mass_ratio"] * ratio, rtol=1e-12, atol=0)
    assert np.array_equal(r.interseg, m.interseg) and r.body_weight_N == m.body_weight_N
