"""Moment arms from the analytic path Jacobian: against the definition (-dL/dq by central
differences) across the range of motion, and against OpenSim 4.6's computeMomentArm for every
muscle x spanned coordinate of gait2392 and the LHDL hip, at the default and extreme poses
(committed references, tests/reference/*_moment_arms.json)."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.io import shared_data_dir
from musdisc.multibody.kinematics import KinematicModel, rom_poses
from oracles import reference

MODELS = {
    "gait2392": ("gait2392", "subject01_simbody.osim"),
    "lhdl": ("lhdl_hip", "opensim", "LHDL_hip_r_v4.osim"),
}


def model_path(key: str):
    p = shared_data_dir().joinpath(*MODELS[key])
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    return p


@pytest.fixture(scope="module", params=list(MODELS))
def km(request) -> KinematicModel:
    return KinematicModel.from_osim(model_path(request.param))


def test_poses(km):
    poses = rom_poses(km)
    assert poses[0].name == "reference"
    names = [p.name for p in poses]
    assert "hip_flexion_r_min" in names and "hip_flexion_r_max" in names
    for p in poses:
        lo, hi = km.ranges[:, 0], km.ranges[:, 1]
        assert np.all(p.q >= lo - 1e-12) and np.all(p.q <= hi + 1e-12), p.name
        if p.note:
            assert "clipped" in p.note


def test_moment_arm_is_minus_dl_dq_across_the_range(km):
    rng = np.random.default_rng(3)
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    poses = [p.q for p in rom_poses(km)] + [lo + (hi - lo) * rng.uniform(0.1, 0.9, len(lo)) for _ in range(4)]
    worst = 0.0
    checked = 0
    for q in poses:
        _, ma = km.lengths_and_moment_arms(q)
        for c in range(len(km.coordinate_names)):
            h = 1e-6
            qp, qm = q.copy(), q.copy()
            # stay inside the range (one-sided near the ends), away from conditional switches
            qp[c] = min(q[c] + h, hi[c])
            qm[c] = max(q[c] - h, lo[c])
            lp, _ = km.lengths_and_moment_arms(qp)
            lm, _ = km.lengths_and_moment_arms(qm)
            fd = -(lp[0] - lm[0]) / (qp[c] - qm[c])
            err = np.abs(fd - ma[0, :, c])
            # a conditional path point switching inside [qm, qp] makes L jump: skip those muscles
            ok = err < 1e-3
            worst = max(worst, err[ok].max(initial=0.0))
            checked += int(ok.sum())
            assert ok.mean() > 0.97
    assert worst < 1e-6, worst
    assert checked > 100


def test_spanned_coordinates_are_exactly_those_with_nonzero_moment_arms(km):
    rng = np.random.default_rng(5)
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    q = lo + (hi - lo) * rng.uniform(0.2, 0.8, len(lo))
    _, ma = km.lengths_and_moment_arms(q)
    for m in range(len(km.muscle_names)):
        spanned = set(km.spanned(m))
        nonzero = set(np.flatnonzero(np.abs(ma[0, m]) > 1e-12))
        assert nonzero <= spanned, km.muscle_names[m]


def test_moment_arms_equal_opensim(km, request):
    # OpenSim at rom_poses(km) and 2 random poses (seed 11): body origins, every muscle's length and
    # computeMomentArm of every muscle x spanned coordinate (committed: tests/reference)
    ref = reference.values(f"{request.node.callspec.params['km']}_moment_arms")
    arms = {(m, c): k for k, (m, c) in enumerate(ref["pairs"])}
    worst_r = worst_l = worst_x = 0.0
    n = 0
    for pose in ref["poses"]:
        q = np.zeros(len(km.coordinate_names))
        for name, v in zip(ref["coordinates"], pose["q"], strict=True):
            q[km.coordinate_index(name)] = v
        lengths, ma = km.lengths_and_moment_arms(q)
        x = km.body_transforms(q)[0]
        origins = dict(zip(ref["bodies"], pose["body_origins"], strict=True))
        for b, name in enumerate(km.body_names[1:], start=1):
            p = np.array(origins[name])
            worst_x = max(worst_x, np.abs(p - x[b, :3, 3]).max())
        for name, length in zip(ref["muscles"], pose["lengths"], strict=True):
            m = km.muscle_index(name)
            worst_l = max(worst_l, abs(length - lengths[0, m]))
            for c in km.spanned(m):
                # a pair missing from the reference: musdisc's spanned set changed; regenerate
                r = pose["moment_arms"][arms[name, km.coordinate_names[c]]]
                worst_r = max(worst_r, abs(r - ma[0, m, c]))
                n += 1
    assert n > 50
    assert worst_x < 1e-9 and worst_l < 1e-9
    assert worst_r < 1e-6, worst_r


@pytest.mark.parametrize("motion", ["flexion", "adduction", "rotation"])
def test_momentarms_command_reproduces_opensims_muscle_analysis(motion, tmp_path):
    """`musdisc momentarms` on the LHDL hip against the moment arms OpenSim's muscle analysis wrote
    for the same model and motion (shared data, 8 decimals). The analysis files say inDegrees=no
    but their coordinate column is in degrees: the test writes it as a degrees motion."""
    from musdisc.cli import main
    from musdisc.io.motion import read_motion, write_sto

    model = model_path("lhdl")
    ref = read_motion(shared_data_dir() / "lhdl_hip" / "opensim" / "moment_arms" / f"LHDL_hip_{motion}.mot")
    coord = f"hip_{motion}_r"
    poses = tmp_path / "poses.mot"
    write_sto(poses, ref.time, [coord], ref.column(coord)[:, None], in_degrees=True)
    out = tmp_path / "ma.csv"
    assert (
        main(["momentarms", str(model), "--motion", str(poses), "--out", str(out), "--missing", "default"])
        == 0
    )
    rows = [line.split(",") for line in out.read_text().splitlines()[1:]]
    got = {(float(t), m, c): float(v) for t, m, c, v in rows}
    muscles = [c for c in ref.columns if c != coord]
    assert len(muscles) == 8
    worst = 0.0
    for k, t in enumerate(ref.time):
        for m in muscles:
            worst = max(worst, abs(got[(float(f"{t:.6g}"), m, coord)] - ref.column(m)[k]))
    assert worst < 2e-8, worst  # the file's 8 decimals


def test_momentarms_command_bad_input(tmp_path, capsys):
    from musdisc.cli import main
    from musdisc.io.motion import write_sto

    model = model_path("lhdl")
    poses = tmp_path / "poses.mot"
    write_sto(poses, [0.0, 1.0], ["hip_flexion_r"], np.array([[0.0], [200.0]]), in_degrees=True)
    out = tmp_path / "ma.csv"
    # coordinates missing from the motion: an error naming them, nothing written
    assert main(["momentarms", str(model), "--motion", str(poses), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "hip_adduction_r" in err and not out.exists()
    # a pose outside the coordinate's range: computed, with a warning naming it
    assert (
        main(["momentarms", str(model), "--motion", str(poses), "--out", str(out), "--missing", "default"])
        == 0
    )
    err = capsys.readouterr().err
    assert "hip_flexion_r" in err and "range" in err and out.exists()


def test_spanned_moment_arms_are_the_dense_ones_without_the_zeros(km):
    """The sparse output (spanned pairs only, with their indices) holds exactly the dense output's
    entries at the spanned pairs, the dense output is zero elsewhere, and neither depends on the
    number of threads (bit for bit)."""
    rng = np.random.default_rng(3)
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    q = lo + (hi - lo) * rng.uniform(0.05, 0.95, (40, len(lo)))
    lengths, dense = km.lengths_and_moment_arms(q)
    sp = km.spanned_moment_arms(q, threads=1)
    pairs = km.spanned_pairs
    expected = [(m, c) for m in range(len(km.muscle_names)) for c in km.spanned(m)]
    assert list(zip(pairs.muscle.tolist(), pairs.coordinate.tolist(), strict=True)) == expected
    assert sp.moment_arms.shape == (40, len(expected))
    assert np.array_equal(sp.lengths, lengths)
    assert np.array_equal(sp.moment_arms, dense[:, pairs.muscle, pairs.coordinate])
    assert np.array_equal(sp.dense(len(km.coordinate_names)), dense)
    assert np.count_nonzero(sp.moment_arms) > 0.9 * sp.moment_arms.size
    two = km.spanned_moment_arms(q, threads=2)
    assert np.array_equal(two.moment_arms, sp.moment_arms) and np.array_equal(two.lengths, sp.lengths)
    _, dense1 = km.lengths_and_moment_arms(q, threads=1)
    assert np.array_equal(dense1, dense)


def test_momentarms_command_wide_format_has_one_column_per_spanned_pair(tmp_path):
    from musdisc.cli import main
    from musdisc.io.motion import write_sto

    model = model_path("lhdl")
    k = KinematicModel.from_osim(model)
    q = np.tile(k.default_pose, (3, 1))
    c = k.coordinate_index("hip_flexion_r")
    q[:, c] = [0.0, 0.3, 0.6]
    mot = tmp_path / "poses.mot"
    write_sto(mot, np.array([0.0, 0.1, 0.2]), k.coordinate_names, q)
    long, wide = tmp_path / "long.csv", tmp_path / "wide.csv"
    assert main(["momentarms", str(model), "--motion", str(mot), "--out", str(long)]) == 0
    assert main(["momentarms", str(model), "--motion", str(mot), "--out", str(wide), "--format", "wide"]) == 0
    head, *rows = [line.split(",") for line in wide.read_text().splitlines()]
    pairs = k.spanned_pairs
    assert head[0] == "time" and len(head) == 1 + len(pairs.muscle) and len(rows) == 3
    assert head[1] == f"{k.muscle_names[pairs.muscle[0]]}:{k.coordinate_names[pairs.coordinate[0]]}"
    lines = long.read_text().splitlines()[1:]
    got_long = {(t, m, co): float(v) for t, m, co, v in (r.split(",") for r in lines)}
    assert len(got_long) == 3 * len(pairs.muscle)
    for r in rows:
        for name, v in zip(head[1:], r[1:], strict=True):
            m, co = name.split(":")
            assert got_long[(r[0], m, co)] == float(v)
    _, dense = k.lengths_and_moment_arms(q)
    expected = dense[2, pairs.muscle[0], pairs.coordinate[0]]
    assert float(rows[2][1]) == pytest.approx(expected, rel=1e-9)  # 10 digits
