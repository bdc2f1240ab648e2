"""Discretised muscles written into OpenSim 4 models (musdisc.io.osim.writer): the LHDL hip with its
three gluteus medius bundles replaced by 1, 7 and 40 lines, checked against OpenSim 4.6 (loads,
names, forces, template properties, moment arms) and against musdisc's own kinematics of the base
model; references to replaced muscles; bad input leaves no file; a gait2392 round trip."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from musdisc.errors import (
    MalformedFileError,
    MissingFileError,
    UnitsError,
    UnknownNameError,
    ZeroLengthLineError,
)
from musdisc.io import shared_data_dir
from musdisc.io.osim.reader import read_osim
from musdisc.io.osim.writer import (
    DiscretisedMuscle,
    DiscretisedMuscleError,
    OsimWriterWarning,
    write_discretised_osim,
)
from musdisc.multibody.kinematics import KinematicModel, rom_poses

GMED = ("glut_med1_r", "glut_med2_r", "glut_med3_r")
GMAX = ("glut_max1_r", "glut_max2_r", "glut_max3_r")
TOTAL_GMED = 2045.0
COUNTS = (1, 7, 40)


def _data(*parts: str) -> Path:
    p = shared_data_dir().joinpath(*parts)
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    return p


@pytest.fixture(scope="module")
def lhdl() -> Path:
    return _data("lhdl_hip", "opensim", "LHDL_hip_r_v4.osim")


@pytest.fixture(scope="module")
def lhdl_v3() -> Path:
    return _data("lhdl_hip", "opensim", "LHDL_hip_r.osim")


@pytest.fixture(scope="module")
def gait() -> Path:
    return _data("gait2392", "subject01_simbody.osim")


@pytest.fixture(scope="module")
def base_km(lhdl) -> KinematicModel:
    return KinematicModel.from_osim(lhdl)


def _muscles(model: dict) -> dict[str, dict]:
    return {m["name"]: m for m in model["muscles"]}


def _to_frame(km: KinematicModel, q: np.ndarray, p: np.ndarray, src: str, dst: str) -> np.ndarray:
    """Point p fixed in body ``src`` expressed in body ``dst`` at pose q."""
    x = km.body_transforms(q)[0]
    xs, xd = x[km.body_names.index(src)], x[km.body_names.index(dst)]
    return (np.linalg.inv(xd) @ xs @ np.append(p, 1.0))[:3]


def gmed_spec(n: int, base_km: KinematicModel) -> DiscretisedMuscle:
    """n lines of a 'gluteus_medius' between points mixed from the three bundles' origins (pelvis
    frame) and insertions (femur frame); n = 7 goes through a via point in the pelvis frame."""
    mus = _muscles(base_km.model)
    origins = np.array([mus[m]["points"][0]["location"] for m in GMED])
    inserts = np.array([mus[m]["points"][-1]["location"] for m in GMED])
    rng = np.random.default_rng(n)
    w = np.full((1, 3), 1.0 / 3.0) if n == 1 else rng.dirichlet(np.ones(3), n)
    a = w @ origins + (0.0 if n == 1 else rng.normal(0.0, 0.002, (n, 3)))
    b = w @ inserts + (0.0 if n == 1 else rng.normal(0.0, 0.002, (n, 3)))
    if n == 7:
        q0 = base_km.default_pose
        b_in_pelvis = np.array([_to_frame(base_km, q0, bk, "femur_r", "pelvis") for bk in b])
        via = a + 0.35 * (b_in_pelvis - a) + np.array([0.01, 0.0, 0.0])
        shares = np.linspace(0.4, 1.6, n)
        return DiscretisedMuscle(
            "gluteus_medius", np.stack([a, via, b], axis=1), ("pelvis", "pelvis", "femur_r"), TOTAL_GMED,
            shares=shares / shares.mean(), template="glut_med1_r",
            properties={"optimal_fiber_length": 0.0712}, replaces=GMED,
        )
    shares = None
    if n == 40:
        s = rng.uniform(0.5, 2.0, n)
        shares = s / s.mean()
    return DiscretisedMuscle(
        "gluteus_medius", np.stack([a, b], axis=1), ("pelvis", "femur_r"), TOTAL_GMED, shares=shares,
        template="glut_med2_r", replaces=GMED,
    )


@pytest.fixture(scope="module")
def written(lhdl, base_km, tmp_path_factory) -> dict[int, tuple[Path, DiscretisedMuscle]]:
    d = tmp_path_factory.mktemp("osim_writer")
    out = {}
    for n in COUNTS:
        spec = gmed_spec(n, base_km)
        out[n] = (write_discretised_osim(lhdl, d / f"lhdl_gmed{n}.osim", [spec], notes=f"n = {n}"), spec)
    return out


@pytest.fixture(scope="module")
def opensim_models(written, tmp_path_factory):
    """{n: (opensim.Model, initialised state)}; OpenSim writes opensim.log into the working dir."""
    osim = pytest.importorskip("opensim", reason="opensim (4.6) is not importable")
    models = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path_factory.mktemp("opensim_cwd"))
        for n, (path, _) in written.items():
            model = osim.Model(str(path))
            models[n] = (model, model.initSystem())
    return models


def _line_names(n: int) -> list[str]:
    return [f"gluteus_medius_{k}" for k in range(1, n + 1)]


# --------------------------------------------------------------------------- the file itself


@pytest.mark.parametrize("n", COUNTS)
def test_names_forces_and_other_muscles_in_the_file(written, lhdl, n):
    path, spec = written[n]
    base = read_osim(lhdl)
    out = read_osim(path)
    base_m, out_m = _muscles(base), _muscles(out)
    others = [m for m in base_m if m not in GMED]
    assert list(out_m) == others[:3] + _line_names(n) + others[3:]  # lines where glut_med1_r was
    for m in others:  # other muscles untouched (paths, parameters)
        assert out_m[m] == base_m[m], m
    for key in ("bodies", "joints", "coordinates", "gravity"):
        assert out[key] == base[key], key
    forces = np.array([out_m[k]["max_isometric_force"] for k in _line_names(n)])
    np.testing.assert_allclose(forces, TOTAL_GMED * spec.shares / n, rtol=1e-15)
    assert forces.sum() == pytest.approx(TOTAL_GMED, rel=1e-12)
    assert (np.ptp(forces) > 1.0) == (n in (7, 40))  # unequal shares where given
    for k, name in enumerate(_line_names(n)):
        pts = out_m[name]["points"]
        assert [p["name"] for p in pts] == [f"{name}-P{j}" for j in range(1, len(spec.bodies) + 1)]
        assert [out["bodies"][p["body"]]["name"] for p in pts] == list(spec.bodies)
        assert all(p["type"] == "fixed" and p["frame_offset"] is None for p in pts)
        np.testing.assert_array_equal([p["location"] for p in pts], spec.lines[k])  # exact round trip
    root = ET.parse(path).getroot()
    assert root.tag == "OpenSimDocument" and root.get("Version") == "40600"
    text = path.read_text(encoding="utf-8")
    assert "Written by musdisc" in text and str(lhdl) in text and f"n = {n}" in text
    assert "Université Libre de Bruxelles" in text  # the Latin-1 credits survive, now as UTF-8
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # no temporary files


def test_template_properties_are_copied(written, lhdl):
    base_m = _muscles(read_osim(lhdl))
    for n, (path, spec) in written.items():
        out_m = _muscles(read_osim(path))
        tmpl = base_m[spec.template]
        for name in _line_names(n):
            m = out_m[name]
            assert m["class"] == tmpl["class"]
            assert m["properties"] == tmpl["properties"]
            for key in ("tendon_slack_length", "pennation_angle", "max_contraction_velocity"):
                assert m[key] == tmpl[key], key
            expect = spec.properties.get("optimal_fiber_length", tmpl["optimal_fiber_length"])
            assert m["optimal_fiber_length"] == expect


def test_moment_arms_equal_those_of_the_line_geometry(written, base_km):
    """(f) musdisc's model of the written file against -dL/dq of the lines computed directly from the
    base model's body transforms (central differences)."""
    poses = [p.q for p in rom_poses(base_km)]
    nc = len(base_km.coordinate_names)
    h = 1e-6
    for n, (path, spec) in written.items():
        km = KinematicModel.from_osim(path)
        idx = [km.muscle_index(name) for name in _line_names(n)]
        body = [base_km.body_names.index(b) for b in spec.bodies]
        pts = np.concatenate([spec.lines, np.ones((*spec.lines.shape[:2], 1))], axis=2)  # (n, L, 4)

        def length(q: np.ndarray, body=body, pts=pts) -> np.ndarray:
            x = base_km.body_transforms(q)  # (p, bodies, 4, 4)
            g = np.einsum("plij,klj->pkli", x[:, body], pts)[..., :3]  # (p, n, L, 3) in ground
            return np.linalg.norm(np.diff(g, axis=2), axis=3).sum(axis=2)  # (p, n)

        for q in poses:
            lengths, ma = km.lengths_and_moment_arms(q)
            np.testing.assert_allclose(lengths[0, idx], length(q)[0], rtol=0, atol=1e-12)
            qs = np.repeat(q[None], 2 * nc, axis=0)
            qs[np.arange(nc), np.arange(nc)] += h
            qs[nc + np.arange(nc), np.arange(nc)] -= h
            ell = length(qs)
            fd = -(ell[:nc] - ell[nc:]).T / (2 * h)  # (n, coordinates)
            np.testing.assert_allclose(ma[0][idx], fd, rtol=0, atol=1e-8)
        # the hip coordinates are spanned and moved by the lines; the pelvis' 6 are not
        spanned = {base_km.coordinate_names[c] for c in km.spanned(idx[0])}
        assert spanned == {"hip_flexion_r", "hip_adduction_r", "hip_rotation_r"}


# --------------------------------------------------------------------------- against OpenSim 4.6


@pytest.mark.opensim
@pytest.mark.parametrize("n", COUNTS)
def test_opensim_loads_names_forces_and_template(opensim_models, written, n):
    osim = pytest.importorskip("opensim", reason="opensim (4.6) is not importable")
    model, _ = opensim_models[n]
    _, spec = written[n]
    muscles = model.getMuscles()
    names = [muscles.get(i).getName() for i in range(muscles.getSize())]
    assert names == ["glut_max1_r", "glut_max2_r", "glut_max3_r", *_line_names(n), "psoas_r", "iliacus_r"]
    assert not set(GMED) & set(names)
    forces = np.array([muscles.get(name).getMaxIsometricForce() for name in _line_names(n)])
    np.testing.assert_allclose(forces, TOTAL_GMED * spec.shares / n, rtol=1e-15)
    assert forces.sum() == pytest.approx(TOTAL_GMED, rel=1e-12)
    for name in _line_names(n):
        mu = muscles.get(name)
        assert mu.getConcreteClassName() == "Thelen2003Muscle"
        assert osim.Thelen2003Muscle.safeDownCast(mu) is not None
        assert mu.getOptimalFiberLength() == (0.0712 if n == 7 else 0.1)
        assert mu.getTendonSlackLength() == 0.2
        assert mu.getPennationAngleAtOptimalFiberLength() == 0.0
        assert mu.getGeometryPath().getPathPointSet().getSize() == len(spec.bodies)
        assert mu.getGeometryPath().getWrapSet().getSize() == 0


@pytest.mark.opensim
@pytest.mark.parametrize("n", COUNTS)
def test_moment_arms_equal_opensim(opensim_models, written, n):
    """(e) every line x spanned coordinate, default pose and the ROM extremes, within 1e-9 m."""
    model, state = opensim_models[n]
    path, _ = written[n]
    km = KinematicModel.from_osim(path)
    coords = model.getCoordinateSet()
    muscles = model.getMuscles()
    checked = 0
    worst = 0.0
    for pose in rom_poses(km):
        for i, name in enumerate(km.coordinate_names):
            coords.get(name).setValue(state, float(pose.q[i]), False)
        model.realizePosition(state)
        lengths, ma = km.lengths_and_moment_arms(pose.q)
        for name in _line_names(n):
            m = km.muscle_index(name)
            mu = muscles.get(name)
            assert abs(mu.getLength(state) - lengths[0, m]) < 1e-12
            for c in km.spanned(m):
                r = mu.computeMomentArm(state, coords.get(km.coordinate_names[c]))
                worst = max(worst, abs(r - ma[0, m, c]))
                checked += 1
    assert checked == n * 3 * len(rom_poses(km))
    assert worst < 1e-9, worst


@pytest.mark.opensim
def test_new_thelen_muscle_without_template(lhdl, base_km, tmp_path, monkeypatch):
    osim = pytest.importorskip("opensim", reason="opensim (4.6) is not importable")
    spec = gmed_spec(40, base_km)
    extra = DiscretisedMuscle(
        "extra", spec.lines[:3], spec.bodies, 300.0,
        properties={"optimal_fiber_length": 0.08, "tendon_slack_length": 0.05,
                    "pennation_angle_at_optimal": 0.1, "appliesForce": False},
    )
    out = write_discretised_osim(lhdl, tmp_path / "out" / "extra.osim", [extra], model_name="with_extra")
    monkeypatch.chdir(tmp_path)
    model = osim.Model(str(out))
    model.initSystem()
    assert model.getName() == "with_extra"
    assert model.getMuscles().getSize() == 8 + 3
    mu = model.getMuscles().get("extra_2")
    assert mu.getConcreteClassName() == "Thelen2003Muscle"
    assert mu.getMaxIsometricForce() == 100.0
    assert (mu.getOptimalFiberLength(), mu.getTendonSlackLength()) == (0.08, 0.05)
    assert mu.get_appliesForce() is False


# --------------------------------------------------------------------------- references


def _with_references(lhdl: Path, tmp_path: Path) -> Path:
    """The LHDL model with a prescribed controller of glut_med1_r and psoas_r, a probe of both,
    a force group of the gluteus medius bundles and psoas, and a controller of glut_med2_r only."""
    text = lhdl.read_bytes().decode("latin-1")
    controllers = """<ControllerSet name="controllerset">
			<objects>
				<PrescribedController name="pc">
					<socket_actuators>/forceset/glut_med1_r /forceset/psoas_r</socket_actuators>
					<FunctionSet name="ControlFunctions">
						<objects>
							<Constant><value>0.3</value></Constant>
							<Constant><value>0.5</value></Constant>
						</objects>
						<groups />
					</FunctionSet>
				</PrescribedController>
				<PrescribedController name="only_gmed2">
					<socket_actuators>/forceset/glut_med2_r</socket_actuators>
					<FunctionSet name="ControlFunctions">
						<objects><Constant><value>0.1</value></Constant></objects>
						<groups />
					</FunctionSet>
				</PrescribedController>
			</objects>"""
    probes = """<ProbeSet name="probeset">
			<objects>
				<ActuatorPowerProbe name="pp">
					<actuator_names>glut_med1_r psoas_r</actuator_names>
				</ActuatorPowerProbe>
			</objects>"""
    group = """</objects>
			<groups>
				<ObjectGroup name="abductors">
					<members>glut_med1_r glut_med2_r psoas_r glut_med3_r</members>
				</ObjectGroup>
			</groups>
		</ForceSet>"""
    for old, new in (
        ('<ControllerSet name="controllerset">\n\t\t\t<objects />', controllers),
        ('<ProbeSet name="probeset">\n\t\t\t<objects />', probes),
        ("</objects>\n\t\t\t<groups />\n\t\t</ForceSet>", group),
    ):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    p = tmp_path / "with_references.osim"
    p.write_bytes(text.encode("latin-1"))
    return p


def test_references_to_replaced_muscles(lhdl, base_km, tmp_path):
    src = _with_references(lhdl, tmp_path)
    spec = gmed_spec(7, base_km)
    with pytest.warns(OsimWriterWarning, match="only_gmed2") as rec:
        out = write_discretised_osim(src, tmp_path / "out.osim", [spec])
    msg = str(rec[0].message)
    assert "glut_med1_r from <socket_actuators>" in msg and "actuator_names" in msg
    model = ET.parse(out).getroot().find("Model")
    pcs = model.findall("ControllerSet/objects/PrescribedController")
    assert [pc.get("name") for pc in pcs] == ["pc"]  # only_gmed2 controlled nothing left
    assert pcs[0].findtext("socket_actuators") == "/forceset/psoas_r"
    assert [c.findtext("value") for c in pcs[0].findall("FunctionSet/objects/Constant")] == ["0.5"]
    assert model.findtext("ProbeSet/objects/ActuatorPowerProbe/actuator_names") == "psoas_r"
    members = model.findtext("ForceSet/groups/ObjectGroup/members").split()
    assert members == _line_names(7) + ["psoas_r"]
    text = out.read_text(encoding="utf-8")
    assert "References removed" in text and "Groups updated" in text
    after_note = text.split("-->", 1)[1]
    for m in GMED:
        assert m not in after_note


@pytest.mark.opensim
def test_opensim_loads_the_model_with_fixed_references(lhdl, base_km, tmp_path, monkeypatch):
    osim = pytest.importorskip("opensim", reason="opensim (4.6) is not importable")
    src = _with_references(lhdl, tmp_path)
    with pytest.warns(OsimWriterWarning):
        out = write_discretised_osim(src, tmp_path / "out.osim", [gmed_spec(7, base_km)])
    monkeypatch.chdir(tmp_path)
    model = osim.Model(str(out))
    model.initSystem()
    assert model.getControllerSet().getSize() == 1
    group = model.getForceSet().getGroup("abductors")
    assert group.getMembers().getSize() == 8


# --------------------------------------------------------------------------- bad input


def _bad(spec_kwargs: dict, base_km) -> DiscretisedMuscle:
    good = gmed_spec(40, base_km)
    kw = {"name": "gluteus_medius", "lines": good.lines, "bodies": good.bodies, "max_isometric_force": 1000.0,
          "template": "glut_med1_r", "replaces": GMED}
    kw.update(spec_kwargs)
    return DiscretisedMuscle(**kw)


@pytest.mark.parametrize(
    ("kwargs", "named", "listed"),
    [
        ({"template": "glut_med4_r"}, "glut_med4_r", "psoas_r"),
        ({"bodies": ("pelvis", "femur_l")}, "femur_l", "femur_r"),
        ({"replaces": ("glut_med1_r", "gluteus_minimus_r")}, "gluteus_minimus_r", "iliacus_r"),
    ],
)
def test_unknown_names_leave_no_file(lhdl, base_km, tmp_path, kwargs, named, listed):
    out = tmp_path / "out.osim"
    with pytest.raises(UnknownNameError) as e:
        write_discretised_osim(lhdl, out, [_bad(kwargs, base_km)])
    assert named in str(e.value) and listed in str(e.value) and str(lhdl) in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_errors_keep_an_existing_output(lhdl, base_km, tmp_path):
    out = tmp_path / "out.osim"
    out.write_text("old", encoding="utf-8")
    with pytest.raises(UnknownNameError):
        write_discretised_osim(lhdl, out, [_bad({"template": "nope"}, base_km)])
    assert out.read_text(encoding="utf-8") == "old"
    assert sorted(os.listdir(tmp_path)) == ["out.osim"]


def test_opensim3_and_malformed_bases(lhdl_v3, base_km, tmp_path):
    out = tmp_path / "out.osim"
    with pytest.raises(MalformedFileError, match="OpenSim 3") as e:
        write_discretised_osim(lhdl_v3, out, [gmed_spec(1, base_km)])
    assert "printToXML" in str(e.value) and str(lhdl_v3) in str(e.value)
    broken = tmp_path / "broken.osim"
    broken.write_text('<?xml version="1.0"?>\n<OpenSimDocument Version="40000"><Model>\n</Open', "utf-8")
    with pytest.raises(MalformedFileError, match="line 3"):
        write_discretised_osim(broken, out, [gmed_spec(1, base_km)])
    broken.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument>\n<Model>\n</Open', "utf-8")
    with pytest.raises(MalformedFileError, match="line 4"):
        write_discretised_osim(broken, out, [gmed_spec(1, base_km)])
    other = tmp_path / "other.xml"
    other.write_text("<svg/>", "utf-8")
    with pytest.raises(MalformedFileError, match="OpenSimDocument"):
        write_discretised_osim(other, out, [gmed_spec(1, base_km)])
    with pytest.raises(MissingFileError):
        write_discretised_osim(tmp_path / "nothing.osim", out, [gmed_spec(1, base_km)])
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.osim", "other.xml"]


def test_bad_specifications(lhdl, base_km, written, tmp_path):
    good = gmed_spec(40, base_km)
    with pytest.raises(DiscretisedMuscleError, match="average 1"):
        _bad({"shares": np.full(40, 2.0)}, base_km)
    with pytest.raises(DiscretisedMuscleError, match=r"shape \(40,\)"):
        _bad({"shares": np.ones(39)}, base_km)
    with pytest.raises(DiscretisedMuscleError, match="one model body per path point"):
        _bad({"bodies": ("pelvis",)}, base_km)
    with pytest.raises(DiscretisedMuscleError, match=r"\(n, L, 3\)"):
        _bad({"lines": good.lines[:, :, :2]}, base_km)
    with pytest.raises(DiscretisedMuscleError, match="positive"):
        _bad({"max_isometric_force": -1.0}, base_km)
    with pytest.raises(DiscretisedMuscleError, match="max_isometric_force field"):
        _bad({"properties": {"max_isometric_force": 3.0}}, base_km)
    with pytest.raises(UnitsError, match="millimetres"):
        _bad({"lines": good.lines * 1000.0}, base_km)
    with pytest.raises(ZeroLengthLineError, match="coincide"):
        lines = np.concatenate([good.lines[:, :1], good.lines], axis=1)
        _bad({"lines": lines, "bodies": ("pelvis", "pelvis", "femur_r")}, base_km)
    with pytest.raises(DiscretisedMuscleError, match="name"):
        _bad({"name": "gluteus medius"}, base_km)
    assert good.lines.flags.writeable is False
    # lines named like muscles that stay in the model (a base that already has gluteus_medius_1..7)
    clash = DiscretisedMuscle("gluteus_medius", good.lines[:3], good.bodies, 10.0, template="glut_max1_r")
    with pytest.raises(DiscretisedMuscleError, match="clash with the force 'gluteus_medius_1'"):
        write_discretised_osim(written[7][0], tmp_path / "out.osim", [clash])
    twice = [_bad({}, base_km), _bad({"name": "other", "replaces": ("glut_med1_r",)}, base_km)]
    with pytest.raises(DiscretisedMuscleError, match="replaced by both"):
        write_discretised_osim(lhdl, tmp_path / "out.osim", twice)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- gait2392


@pytest.mark.opensim
def test_gait2392_round_trip(gait, tmp_path, monkeypatch):
    """glut_max1_r..glut_max3_r (4 points: 2 on the pelvis, 2 on the femur) replaced by 12 lines
    mixed from the three bundles' points; OpenSim loads it and its moment arms equal musdisc's."""
    osim = pytest.importorskip("opensim", reason="opensim (4.6) is not importable")
    base = _muscles(read_osim(gait))
    pts = np.array([[p["location"] for p in base[m]["points"]] for m in GMAX])  # (3, 4, 3)
    w = np.random.default_rng(2392).dirichlet(np.ones(3), 12)
    lines = np.einsum("kb,bjx->kjx", w, pts)
    spec = DiscretisedMuscle("gluteus_maximus", lines, ("pelvis", "pelvis", "femur_r", "femur_r"),
                             sum(base[m]["max_isometric_force"] for m in GMAX), template="glut_max2_r",
                             replaces=GMAX)
    out = write_discretised_osim(gait, tmp_path / "gait_gmax.osim", [spec])
    out_m = _muscles(read_osim(out))
    assert len(out_m) == len(base) - 3 + 12 and not set(GMAX) & set(out_m)
    assert out_m["gluteus_maximus_5"]["properties"] == base["glut_max2_r"]["properties"]
    km = KinematicModel.from_osim(out)
    monkeypatch.chdir(tmp_path)
    model = osim.Model(str(out))
    state = model.initSystem()
    coords, muscles = model.getCoordinateSet(), model.getMuscles()
    assert muscles.getSize() == len(out_m)
    poses = [p for p in rom_poses(km) if p.coordinate is None or p.coordinate.endswith("_r")]
    worst = 0.0
    for pose in poses:
        for i, name in enumerate(km.coordinate_names):
            coords.get(name).setValue(state, float(pose.q[i]), False)
        model.realizePosition(state)
        _, ma = km.lengths_and_moment_arms(pose.q)
        for name in spec.line_names:
            m = km.muscle_index(name)
            assert {km.coordinate_names[c] for c in km.spanned(m)} == {
                "hip_flexion_r", "hip_adduction_r", "hip_rotation_r"}
            for c in km.spanned(m):
                r = muscles.get(name).computeMomentArm(state, coords.get(km.coordinate_names[c]))
                worst = max(worst, abs(r - ma[0, m, c]))
    assert worst < 1e-9, worst


@pytest.mark.parametrize("template", ["glmax1_r", "psoas_r"])
def test_lines_keep_the_template_muscles_wraps(tmp_path, template):
    """Lines written onto a model with wrap objects keep the template muscle's PathWraps (its
    methods, in order; a range of the template's points becomes the whole line), so that they
    wrap as the template did: OpenSim's length of each line equals musdisc's."""
    rajagopal = _data("opensim_models", "Rajagopal2016.osim")
    md = read_osim(rajagopal)
    m = next(m for m in md["muscles"] if m["name"] == template)
    pts = m["points"]
    assert all(p["type"] == "fixed" for p in pts)
    bodies = [md["bodies"][p["body"]]["name"] for p in (pts[0], pts[-1])]
    lines = np.array([[pts[0]["location"], pts[-1]["location"]], [pts[1]["location"], pts[-1]["location"]]])
    if md["bodies"][pts[1]["body"]]["name"] != bodies[0]:
        lines[1, 0] = pts[0]["location"]
    out = write_discretised_osim(
        rajagopal, tmp_path / "lines.osim",
        [DiscretisedMuscle(template, lines, tuple(bodies), m["max_isometric_force"], template=template,
                           replaces=(template,))],
    )
    back = read_osim(out)
    written = [x for x in back["muscles"] if x["name"].startswith(f"{template}_")]
    assert len(written) == 2
    for line in written:
        assert [(w["name"], w["method"], w["range"]) for w in line["wraps"]] == [
            (w["name"], w["method"], [-1, -1]) for w in m["wraps"]
        ]
    km = KinematicModel(back)
    q = km.default_pose.copy()
    hip = km.coordinate_index("hip_flexion_r")
    q[hip] = 1.2  # flexed: the gluteus maximus goes over the back of the pelvis
    lengths, _ = km.lengths_and_moment_arms(q)
    idx = [km.muscle_index(x["name"]) for x in written]
    straight = [np.linalg.norm(np.subtract(*_ground_ends(km, q, i))) for i in idx]
    assert any(lengths[0, i] > s + 1e-4 for i, s in zip(idx, straight, strict=True))  # a line wraps
    osim = pytest.importorskip("opensim")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path)
        model = osim.Model(str(out))
        state = model.initSystem()
        model.getCoordinateSet().get("hip_flexion_r").setValue(state, 1.2)
        for i, x in zip(idx, written, strict=True):
            length = model.getMuscles().get(x["name"]).getLength(state)
            assert length == pytest.approx(lengths[0, i], abs=1e-9)


def _ground_ends(km: KinematicModel, q, muscle: int):
    bodies, pts = km.core.path_points(muscle, list(q))
    return pts[0], pts[-1]
