"""`musdisc build`: discretised LHDL models written as OpenSim models, loaded by OpenSim 4.6, with
moment arms equal to musdisc's and muscle moments equal to the Chapter 3 generalised forces."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.discretise.lines import build
from musdisc.io import load_dataset
from musdisc.multibody.kinematics import KinematicModel
from musdisc.multibody.rom import link_dataset


@pytest.fixture(scope="module")
def built(lhdl_manifest, tmp_path_factory):
    out = tmp_path_factory.mktemp("build") / "lhdl_6.osim"
    # the chapter's straight lines (the LHDL default routes them: tests/discretise/test_routing.py)
    args = ["build", str(lhdl_manifest), "--lines", "6", "--routing", "straight"]
    assert main([*args, "--osim", str(out)]) == 0
    return load_dataset(lhdl_manifest), out


def test_lines_forces_and_replaced_muscles(built):
    ds, out = built
    km = KinematicModel.from_osim(out)
    names = km.muscle_names
    for m in ds.muscles:
        lines = [n for n in names if n.startswith(m.name + "_")]
        assert len(lines) == 6
        forces = [km.model["muscles"][names.index(n)]["max_isometric_force"] for n in lines]
        assert sum(forces) == pytest.approx(m.max_force_N, rel=1e-9)
    for old in ("glut_max1_r", "glut_med2_r", "iliacus_r", "psoas_r"):
        assert old not in names


def test_muscle_moment_equals_the_generalised_force(built):
    """sum_k F_k r_k (moment arms of the written lines about hip flexion) equals the flexion
    component of the Chapter 3 moment about the hip centre on the femur, at every ROM pose."""
    ds, out = built
    km = KinematicModel.from_osim(out)
    link = link_dataset(ds)
    c = km.coordinate_index("hip_flexion_r")
    hip = next(j for j in link.km.model["joints"] if j["name"] == "hip_r")
    from oracles.osim_reference import offset_transform

    axis = offset_transform(hip["parent_offset"])[:3, 2]
    for m in ds.muscles:
        core = build(m)
        idx = [km.muscle_names.index(f"{m.name}_{k}") for k in range(1, 7)]
        f = np.array([km.model["muscles"][i]["max_isometric_force"] for i in idx])
        centre = link.joint_centres(m)[0]
        for p in link.poses():
            _, ma = km.lengths_and_moment_arms(p.q)
            t = link.transforms(m, p.q[None])
            y = core.effect(6, m.max_force_N, "equal-area", t, centre.point[None], [centre.side])[0]
            assert f @ ma[0, idx, c] == pytest.approx(y[15:18] @ axis, rel=1e-6, abs=1e-6), (m.name, p.name)


@pytest.mark.opensim
def test_opensim_loads_it_with_the_same_moment_arms(built, tmp_path, monkeypatch):
    osim = pytest.importorskip("opensim")
    ds, out = built
    monkeypatch.chdir(tmp_path)
    model = osim.Model(str(out))
    state = model.initSystem()
    km = KinematicModel.from_osim(out)
    link = link_dataset(ds)
    coords = model.getCoordinateSet()
    worst, n = 0.0, 0
    for p in link.poses():
        for i, name in enumerate(km.coordinate_names):
            coords.get(name).setValue(state, float(p.q[i]), False)
        model.realizePosition(state)
        _, ma = km.lengths_and_moment_arms(p.q)
        for k in range(model.getMuscles().getSize()):
            mu = model.getMuscles().get(k)
            mi = km.muscle_index(mu.getName())
            for c in km.spanned(mi):
                r = mu.computeMomentArm(state, coords.get(km.coordinate_names[c]))
                worst = max(worst, abs(r - ma[0, mi, c]))
                n += 1
    assert n > 100 and worst < 1e-6


@pytest.mark.parametrize("how", [["--density", "0.05"], ["--converged"]])
def test_density_and_converged_line_counts(lhdl_manifest, tmp_path, how, capsys):
    out = tmp_path / "m.osim"
    assert main(["build", str(lhdl_manifest), *how, "--osim", str(out), "--muscle", "iliacus"]) == 0
    text = capsys.readouterr().out
    n = int(text.split()[1])
    km = KinematicModel.from_osim(out)
    assert sum(name.startswith("iliacus_") for name in km.muscle_names) == n
    if how[0] == "--density":
        core = build(load_dataset(lhdl_manifest).muscle("iliacus"))
        assert n == core.next_admissible(round(0.05 * 1e3 * core.longest), "equal-area")


def test_build_needs_a_base_model(tmp_path, capsys):
    from pathlib import Path

    manifest = Path(__file__).resolve().parents[2] / "data" / "synthetic" / "synthetic.toml"
    out = tmp_path / "x.osim"
    assert main(["build", str(manifest), "--lines", "3", "--osim", str(out)]) == 2
    assert "[kinematics]" in capsys.readouterr().err and not out.exists()
