"""Muscle physiology for static optimisation (musdisc.multibody.muscles): the curves and each
muscle's strength (OpenSim's calcInextensibleTendonActiveFiberForce at activation 1) against
their definitions (analytic properties, Thelen 2003's equations, the Bezier construction's end
conditions) and against OpenSim 4.6 through its Python API (marked opensim: ActiveForceLengthCurve
and ForceVelocityCurve calcValue over their domains; every muscle of gait2392 (Thelen2003Muscle)
and GC5 (Millard2012EquilibriumMuscle) at states of their walking trials); the typed errors for a
muscle class or curve musdisc does not represent; the Rust core's strengths equal these."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from musdisc.errors import MalformedFileError, UnrepresentedComponentError
from musdisc.io import shared_data_dir
from musdisc.multibody import muscles as mu

GAIT2392 = shared_data_dir() / "gait2392"
GC5 = shared_data_dir() / "gc5"


def _need(path):
    if not path.is_file():
        pytest.skip(f"{path} not found (set MUSDISC_SHARED_DATA)")


# ---- definitions ----------------------------------------------------------------------------


def test_active_force_length_curve_definition():
    c = mu.active_force_length_curve()  # OpenSim's defaults
    x0, x3, ylow = 0.47 - 0.0259, 1.8123, 0.1
    assert c(1.0) == pytest.approx(1.0, abs=1e-14)
    assert c(x0) == pytest.approx(ylow, abs=1e-14) and c(x3) == pytest.approx(ylow, abs=1e-14)
    # flat (slope 0) outside the domain at the minimum value, the peak at l_N = 1
    assert np.allclose(c([0.0, 0.2, x0 - 1e-9, 2.5, 5.0]), ylow)
    x = np.linspace(0, 2.5, 5001)
    y = c(x)
    assert x[np.argmax(y)] == pytest.approx(1.0, abs=1e-3) and y.max() <= 1 + 1e-12
    # continuous with a continuous slope where the Bezier corners meet
    h = 1e-7
    for b in c.ctrl_x[:-1, 5]:
        left, right = (c(b) - c(b - h)) / h, (c(b + h) - c(b)) / h
        assert c(b + 1e-12) == pytest.approx(c(b - 1e-12), abs=1e-10)
        assert right == pytest.approx(left, abs=1e-4)
    # monotone on either side of the peak
    assert (np.diff(y[(x > x0) & (x < 1)]) >= -1e-12).all() and (
        np.diff(y[(x > 1) & (x < x3)]) <= 1e-12
    ).all()


def test_force_velocity_curve_definition():
    c = mu.force_velocity_curve()
    assert c(0.0) == pytest.approx(1.0, abs=1e-14)
    assert c(-1.0) == pytest.approx(0.0, abs=1e-14) and c(1.0) == pytest.approx(1.4, abs=1e-14)
    v = np.linspace(-1.5, 1.5, 3001)
    y = c(v)
    assert (np.diff(y) >= -1e-14).all()  # monotone
    # the isometric slope and the linear extrapolation beyond v_max with the end slopes (0)
    h = 1e-6
    assert (c(h) - c(-h)) / (2 * h) == pytest.approx(5.0, rel=1e-6)
    assert np.allclose(c([-3.0, -1.2]), 0.0) and np.allclose(c([1.2, 3.0]), 1.4)
    c2 = mu.force_velocity_curve(0.1, 0.3, 4.0, 0.05, 0.2, 1.6, 0.3, 0.7)
    assert c2(-2.0) == pytest.approx(-0.1, abs=1e-13) and c2(2.0) == pytest.approx(1.6 + 0.05, abs=1e-13)


def test_curve_parameters_opensim_refuses_are_value_errors():
    with pytest.raises(ValueError, match="min_norm_active_fiber_length"):
        mu.active_force_length_curve(min_norm_active_fiber_length=0.8)
    with pytest.raises(ValueError, match="shallow_ascending_slope"):
        mu.active_force_length_curve(shallow_ascending_slope=5.0)
    with pytest.raises(ValueError, match="max_eccentric_velocity_force_multiplier"):
        mu.force_velocity_curve(max_eccentric_velocity_force_multiplier=0.9)
    with pytest.raises(ValueError, match="isometric_slope"):
        mu.force_velocity_curve(isometric_slope=0.5)


def _thelen_dlce(a, fal, fm, af, flen, thr):
    """Thelen2003Muscle::calcdlceN (normalised fibre velocity for the active force fm), written
    from OpenSim's description: eqs. 6-7 of Thelen 2003, extrapolated linearly beyond."""
    afl, k = a * fal, 0.25 + 0.75 * a
    asy_e = afl * flen

    def b_of(f):
        return (
            (afl + f / af, 1 / af)
            if f <= afl
            else ((2 + 2 / af) * (afl * flen - f) / (flen - 1), -(2 + 2 / af) / (flen - 1))
        )

    if 0 < fm < asy_e * thr:
        b, _ = b_of(fm)
        return k * (fm - afl) / b
    f0 = 0.0 if fm <= 0 else thr * asy_e
    b, db = b_of(f0)
    return k * (f0 - afl) / b + (k / b - k * (f0 - afl) / b**2 * db) * (fm - f0)


@pytest.mark.parametrize("a", [0.01, 0.3, 1.0])
def test_thelen_force_velocity_inverts_thelens_equations(a):
    af, flen, thr, fal = 0.3, 1.8, 0.95, 0.8
    fv = np.linspace(-0.2, 1.9, 401)  # below 0 and beyond the threshold: the extrapolations
    v = np.array([_thelen_dlce(a, fal, f * a * fal, af, flen, thr) for f in fv])
    back = mu.thelen_force_velocity(v, a, fal, af, flen, thr)
    assert np.allclose(back, np.maximum(fv, 0.0), atol=1e-12)
    assert mu.thelen_force_velocity(0.0, a, fal, af, flen, thr) == pytest.approx(1.0)


def test_thelen_and_degroote_length_curves():
    assert mu.thelen_active_force_length(1.0, 0.5) == 1.0
    assert mu.thelen_active_force_length(1.5, 0.5) == pytest.approx(math.exp(-0.5))
    assert mu.degroote_active_force_length(1.0) == pytest.approx(1.0, abs=1e-12)
    assert mu.degroote_force_velocity(0.0) == pytest.approx(1.0, abs=1e-12)
    assert mu.degroote_force_velocity(-1.0) == pytest.approx(0.0, abs=1e-12)
    # a wider curve: the same value at a proportionally larger stretch
    assert mu.degroote_active_force_length(1.4, 2.0) == pytest.approx(mu.degroote_active_force_length(1.2))


def _muscle(cls: str, **extra) -> dict:
    m = {
        "name": "m1",
        "class": cls,
        "max_isometric_force": 1000.0,
        "optimal_fiber_length": 0.1,
        "tendon_slack_length": 0.2,
        "pennation_angle": 0.3,
        "max_contraction_velocity": 10.0,
        "properties": {},
        "curves": {},
        "points": [],
    }
    m.update(extra)
    return m


@pytest.mark.parametrize(
    "cls", ["Thelen2003Muscle", "Millard2012EquilibriumMuscle", "DeGrooteFregly2016Muscle"]
)
def test_rigid_tendon_fibre_geometry_and_isometric_strength(cls):
    phys = mu.muscle_physiology({"muscles": [_muscle(cls)]}, "test.osim")
    h = 0.1 * math.sin(0.3)
    # the fibre at its optimal length along the pennated direction, at rest
    lat = 0.1 * math.cos(0.3)
    fiber, phi, v = mu.rigid_tendon_fiber(phys, [[0.2 + lat]], [[0.05]])
    assert fiber[0, 0] == pytest.approx(0.1) and phi[0, 0] == pytest.approx(0.3)
    assert fiber[0, 0] * math.sin(phi[0, 0]) == pytest.approx(h) and v[0, 0] == pytest.approx(
        0.05 * math.cos(0.3)
    )
    f = mu.fiber_capacities(phys, [[0.2 + lat]], [[0.0]])[0, 0]
    # isometric at the optimal length: F0 (x cos(phi) for Thelen; Millard takes the angle at
    # l_N = 1, i.e. asin(h / 1); De Groote reports the force along the fibre)
    expected = {
        "Thelen2003Muscle": 1000 * math.cos(0.3),
        "Millard2012EquilibriumMuscle": 1000 * math.cos(math.asin(h)),
        "DeGrooteFregly2016Muscle": 1000.0,
    }[cls]
    assert f == pytest.approx(expected, rel=1e-9)
    # shortening lowers it, lengthening raises it; a fibre shorter than its minimum gives nothing
    slow, fast = mu.fiber_capacities(phys, [[0.2 + lat]] * 2, [[-0.2], [0.2]])[:, 0]
    assert slow < f < fast
    if cls != "DeGrooteFregly2016Muscle":
        assert mu.fiber_capacities(phys, [[0.2 + 0.1 * h]], [[0.0]])[0, 0] == 0.0


def test_unknown_muscle_class_is_an_error_naming_it():
    model = {"muscles": [_muscle("Thelen2003Muscle"), _muscle("RigidTendonMuscle", name="soleus_r")]}
    with pytest.raises(UnrepresentedComponentError, match=r"'soleus_r' \(RigidTendonMuscle\)") as e:
        mu.muscle_physiology(model, "model.osim")
    assert "model.osim" in str(e.value) and "--physiology off" in str(e.value)


def test_bad_curve_parameters_are_errors_naming_muscle_and_property():
    bad = _muscle("Millard2012EquilibriumMuscle", curves={"ForceVelocityCurve": {"isometric_slope": 0.5}})
    with pytest.raises(MalformedFileError, match=r"muscle 'm1': <ForceVelocityCurve>: isometric_slope"):
        mu.muscle_physiology({"muscles": [bad]}, "model.osim")
    typo = _muscle("Millard2012EquilibriumMuscle", curves={"ActiveForceLengthCurve": {"minimum_valu": 0.1}})
    with pytest.raises(MalformedFileError, match=r"did you mean <minimum_value>"):
        mu.muscle_physiology({"muscles": [typo]}, "model.osim")
    text = _muscle("Thelen2003Muscle", properties={"Af": "fast"})
    with pytest.raises(MalformedFileError, match=r"muscle 'm1': <Af> is 'fast', not a number"):
        mu.muscle_physiology({"muscles": [text]}, "model.osim")
    flen = _muscle("Thelen2003Muscle", properties={"Flen": 0.9})
    with pytest.raises(MalformedFileError, match=r"<Flen> is 0.9; it must be > 1"):
        mu.muscle_physiology({"muscles": [flen]}, "model.osim")


def test_millard_curves_adjusted_as_opensim_does():
    # damped (the default fibre damping 0.1) or rigid: minimum value and slopes at v_max to 0
    damped = mu.muscle_physiology(
        {
            "muscles": [
                _muscle(
                    "Millard2012EquilibriumMuscle",
                    curves={
                        "ActiveForceLengthCurve": {"minimum_value": 0.2},
                        "ForceVelocityCurve": {"concentric_slope_at_vmax": 0.1},
                    },
                )
            ]
        }
    )
    p = damped.params[0]
    assert p["active_force_length"](0.0) == pytest.approx(0.0) and p["force_velocity"](-2.0) == pytest.approx(
        0.0
    )
    # elastic and undamped: minimum raised to 0.1, slopes at v_max to half the near slopes
    classic = mu.muscle_physiology(
        {
            "muscles": [
                _muscle(
                    "Millard2012EquilibriumMuscle",
                    properties={"fiber_damping": 0.0, "ignore_tendon_compliance": "false"},
                )
            ]
        }
    )
    p = classic.params[0]
    assert p["active_force_length"](0.0) == pytest.approx(0.1)
    assert p["force_velocity"](-2.0) == pytest.approx(-0.125 * 1.0, abs=1e-12)  # 0 + 0.125 (v + 1)


def test_the_reader_gives_the_curves_as_in_the_file():
    _need(GC5 / "GC5.osim")
    from musdisc.io.osim.reader import read_osim

    m = next(m for m in read_osim(GC5 / "GC5.osim")["muscles"] if m["name"] == "addbrev_r")
    assert m["curves"]["ActiveForceLengthCurve"] == {
        "min_norm_active_fiber_length": 0.25,
        "transition_norm_fiber_length": 0.77,
        "max_norm_active_fiber_length": 1.9,
        "shallow_ascending_slope": 0.75,
        "minimum_value": 0.0,
    }
    assert m["curves"]["ForceVelocityCurve"]["eccentric_slope_near_vmax"] == 0.15
    assert m["curves"]["TendonForceLengthCurve"] == {}
    assert m["properties"]["ignore_tendon_compliance"] == "true" and m["properties"]["fiber_damping"] == 0.01


# ---- against OpenSim 4.6 ----------------------------------------------------------------------


@pytest.mark.opensim
def test_curves_equal_opensims_calcvalue():
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    x = np.linspace(-0.2, 2.4, 1301)
    for params in [(), (0.25, 0.77, 1.9, 0.75, 0.0), (0.5, 0.8, 1.6, 0.5, 0.05)]:
        ref = osim.ActiveForceLengthCurve(*params) if params else osim.ActiveForceLengthCurve()
        mine = mu.active_force_length_curve(*params)(x)
        assert np.abs(mine - [ref.calcValue(float(v)) for v in x]).max() < 1e-12, params
    v = np.linspace(-1.4, 1.4, 1401)
    for params in [(), (0.1, 0.3, 4.0, 0.05, 0.2, 1.6, 0.3, 0.7), (0.0, 0.25, 5.0, 0.0, 0.15, 1.4, 0.0, 1.0)]:
        ref = osim.ForceVelocityCurve(*params) if params else osim.ForceVelocityCurve()
        mine = mu.force_velocity_curve(*params)(v)
        assert np.abs(mine - [ref.calcValue(float(z)) for z in v]).max() < 1e-12, params


def _trial_states(model_path, ik, window, every: int):
    """(model dict, KinematicModel, q, qd) at the frames static optimisation sees (6 Hz, the
    AnalyzeTool's speeds), every ``every``-th frame."""
    from musdisc.gait.inputs import prepare_coordinates
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel

    model = read_osim(model_path)
    km = KinematicModel(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # GC5's patellae in degrees: the pipeline's warning
        _, q, qd, qdd = prepare_coordinates(read_motion(ik), model, window[0], window[1], 6.0, tool="analyze")
    q, qd, _ = km.couple_states(q, qd, qdd)
    return model, km, q[::every], qd[::every]


CASES = {
    "gait2392": (GAIT2392 / "subject01_simbody.osim", GAIT2392 / "subject01_walk1_ik.mot", (0.5, 1.6)),
    "gc5": (GC5 / "GC5.osim", GC5 / "trials" / "PS_ngait_og_ss1_kinematics.mot", (0.0, 1.09)),
}


@pytest.mark.opensim
@pytest.mark.parametrize("case", sorted(CASES))
def test_strengths_equal_opensims_inextensible_tendon_active_fiber_force(case):
    """Every muscle at 10 states of the trial: OpenSim's calcInextensibleTendonActiveFiberForce
    (state, 1) against ours from OpenSim's own path lengths and lengthening speeds (the curves,
    pennation and fibre kinematics: to 1e-9 of F0, Thelen's Newton inversion converging to 1e-6
    in velocity), and from ours (the paths too: within 1e-9 of F0 for paths over at most one wrap
    object; GC5's gastrocnemii, over two, within 3% of F0: OpenSim's lengthening speed there,
    see lengths_and_speeds)."""
    pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from oracles.opensim_values import muscle_capacities_at

    path, ik, window = CASES[case]
    _need(path)
    model, km, q, qd = _trial_states(path, ik, window, every=7)
    states = [
        {
            "q": dict(zip(km.coordinate_names, a, strict=True)),
            "qd": dict(zip(km.coordinate_names, b, strict=True)),
        }
        for a, b in zip(q, qd, strict=True)
    ]
    ref = muscle_capacities_at(path, states)
    assert ref[0]["names"] == km.muscle_names
    rl, rv, rf = (np.array([r[k] for r in ref]) for k in ("lengths", "speeds", "forces"))
    phys = mu.muscle_physiology(model, str(path))
    f0 = phys.max_isometric_force
    assert np.abs(mu.fiber_capacities(phys, rl, rv) - rf).max() < 1e-9 * f0.max()
    lengths, speeds = mu.lengths_and_speeds(km, q, qd)
    assert np.abs(lengths - rl).max() < 1e-9
    mine = mu.fiber_capacities(phys, lengths, speeds)
    multi = np.array([len(m.get("wraps", [])) > 1 for m in model["muscles"]])
    assert (np.abs(mine - rf)[:, ~multi] <= 1e-9 * f0[~multi]).all()
    assert (np.abs(mine - rf)[:, multi] <= 0.03 * f0[multi]).all()
    assert (rf > 0).mean() > 0.9  # the muscles are in their working range, not all clamped to 0


@pytest.mark.parametrize("case", [*sorted(CASES), "gait2392-degroote"])
def test_the_cores_strengths_equal_these(case):
    """The Rust core's static optimisation computes each muscle's strength at each frame itself
    (from its path length and the lengthening speed of its moment arms): equal to
    fiber_capacities(lengths_and_speeds(...)) to 1e-9 of F0, and its forces are a x strength
    (gait2392-degroote: every other gait2392 muscle made a DeGrooteFregly2016Muscle)."""
    from musdisc.multibody.dynamics import static_optimization
    from musdisc.multibody.kinematics import KinematicModel

    path, ik, window = CASES[case.split("-")[0]]
    _need(path)
    model, km, q, qd = _trial_states(path, ik, window, every=9)
    if case.endswith("degroote"):
        for m in model["muscles"][::2]:
            m["class"] = "DeGrooteFregly2016Muscle"
            m["properties"] = {"active_force_width_scale": 1.2}
        km = KinematicModel(model)
    phys = mu.muscle_physiology(model, str(path))
    rows = [i for i in range(len(km.coordinate_names)) if i not in set(km.dependent_coordinates)]
    acts = [{"type": "CoordinateActuator", "name": f"r{i}", "coordinate": i, "optimal_force": 1000.0,
             "min_control": -1e12, "max_control": 1e12} for i in rows]
    so = static_optimization(km, q, qd, np.zeros_like(q), acts, rows, physiology=phys)
    expected = mu.fiber_capacities(phys, *mu.lengths_and_speeds(km, q, qd))
    assert np.abs(so.strength - expected).max() < 1e-9 * phys.max_isometric_force.max()
    nm = len(km.muscle_names)
    np.testing.assert_allclose(so.forces[:, :nm], so.controls[:, :nm] * so.strength, rtol=1e-12, atol=1e-9)
    ideal = static_optimization(km, q, qd, np.zeros_like(q), acts, rows)
    f0 = np.broadcast_to(phys.max_isometric_force, ideal.strength.shape)
    np.testing.assert_allclose(ideal.strength, f0)


SINGLE = [
    ("Thelen2003Muscle", {}),
    ("Millard2012EquilibriumMuscle", {}),  # damped: the curves' minimum and end slopes 0
    ("Millard2012EquilibriumMuscle", {"fiber_damping": 0.0}),  # elastic, undamped: raised
    ("DeGrooteFregly2016Muscle", {"active_force_width_scale": 1.5}),
]


@pytest.mark.opensim
@pytest.mark.parametrize("cls, props", SINGLE)
def test_one_pennated_muscle_equals_opensim_over_lengths_and_speeds(cls, props):
    """One muscle (F0 1000 N, l_opt 0.1 m, l_s 0.2 m, 0.3 rad pennation) from ground to a slider
    body built in OpenSim: its strength at 9 path lengths (the fibre from shorter than its minimum
    to 1.6 l_opt) x 5 lengthening speeds (-0.8..1.2 m/s) equals OpenSim's
    calcInextensibleTendonActiveFiberForce(state, 1) to 1e-9 of F0."""
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    model = osim.Model()
    body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(1))
    model.addBody(body)
    joint = osim.SliderJoint("s", model.getGround(), osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0),
                             osim.Vec3(0))
    model.addJoint(joint)
    m = getattr(osim, cls)()
    m.setName("m")
    m.set_max_isometric_force(1000.0)
    m.set_optimal_fiber_length(0.1)
    m.set_tendon_slack_length(0.2)
    m.set_pennation_angle_at_optimal(0.3)
    if cls.startswith("DeGroote"):
        m.set_ignore_tendon_compliance(True)
    for k, v in props.items():
        getattr(m, f"set_{k}")(v)
    m.addNewPathPoint("o", model.getGround(), osim.Vec3(0, 0, 0))
    m.addNewPathPoint("i", body, osim.Vec3(0, 0, 0))
    model.addForce(m)
    state = model.initSystem()
    c = joint.getCoordinate()
    ref = []
    for length in np.linspace(0.2, 0.36, 9):
        for speed in (-0.8, -0.3, 0.0, 0.4, 1.2):
            c.setValue(state, float(length))
            c.setSpeedValue(state, float(speed))
            model.realizeVelocity(state)
            ref.append((m.getLength(state), m.getLengtheningSpeed(state),
                        m.calcInextensibleTendonActiveFiberForce(state, 1.0)))
    ref = np.array(ref)
    properties = dict(props)
    if cls.startswith("Millard") and props:
        properties["ignore_tendon_compliance"] = "false"
    phys = mu.muscle_physiology({"muscles": [_muscle(cls, properties=properties)]}, "slider.osim")
    mine = mu.fiber_capacities(phys, ref[:, :1], ref[:, 1:2])[:, 0]
    assert np.abs(mine - ref[:, 2]).max() < 1e-9 * 1000
    assert (ref[:, 2] == 0).any() or cls.startswith("DeGroote")  # below the minimum fibre length: 0
