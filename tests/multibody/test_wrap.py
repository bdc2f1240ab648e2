"""Wrapping over cylinders (musdisc_core::wrap, read from and written to OpenSim WrapCylinders):
the wrapped length is the shortest path around the cylinder (against a numerical minimisation
over the tangent points), moment arms are -dL/dq (central differences) across the motion,
including where the path starts to wrap, and OpenSim 4.6 reads the same wrap (its spiral path is
at most 0.4% longer, never shorter)."""

from __future__ import annotations

import numpy as np
import pytest

from musdisc.multibody.kinematics import KinematicModel

R = 0.03


def _model(theta_axis=(0.0, 0.0, 1.0), tilt=0.0) -> dict:
    """Ground and a link on a pin (z) at the origin; a cylinder of radius R fixed to ground at
    (0, 0.05, 0) (axis z, tilted by ``tilt`` about x); a muscle from a ground point above the
    cylinder to a point on the link below it, which wraps when the link swings."""
    return {
        "name": "wrap_test",
        "gravity": [0, -9.81, 0],
        "wrapping": "geodesic",
        "bodies": [
            {"name": "ground", "mass": 0.0, "com": [0, 0, 0], "inertia": [0] * 6},
            {"name": "link", "mass": 1.0, "com": [0, -0.2, 0], "inertia": [0.01, 0.01, 0.01, 0, 0, 0]},
        ],
        "coordinates": [
            {
                "name": "q",
                "joint": 0,
                "default": 0.0,
                "range": [-1.5, 1.5],
                "locked": False,
                "clamped": True,
                "motion_type": "rotational",
            },
        ],
        "joints": [
            {
                "name": "pin",
                "type": "CustomJoint",
                "parent": 0,
                "child": 1,
                "parent_offset": {"translation": [0, 0, 0], "orientation": [0, 0, 0]},
                "child_offset": {"translation": [0, 0, 0], "orientation": [0, 0, 0]},
                "axes": [
                    {
                        "kind": "rotation",
                        "axis": list(theta_axis),
                        "coordinates": [0],
                        "function": {"type": "Linear", "slope": 1.0, "intercept": 0.0},
                    }
                ],
            }
        ],
        "muscles": [
            {
                "name": "m",
                "class": "Thelen2003Muscle",
                "max_isometric_force": 100.0,
                "optimal_fiber_length": 0.1,
                "tendon_slack_length": 0.1,
                "pennation_angle": 0.0,
                "points": [
                    {"name": "o", "type": "fixed", "body": 0, "location": [0.004, 0.16, 0.01]},
                    {"name": "i", "type": "fixed", "body": 1, "location": [0.01, -0.12, -0.02]},
                ],
                "wraps": [
                    {
                        "name": "cyl",
                        "body": 0,
                        "radius": R,
                        "length": 0.5,
                        "offset": {"translation": [0.0, 0.05, 0.0], "orientation": [tilt, 0.0, 0.0]},
                    }
                ],
            }
        ],
        "wrap_objects": [
            {
                "name": "cyl",
                "body": 0,
                "radius": R,
                "length": 0.5,
                "offset": {"translation": [0.0, 0.05, 0.0], "orientation": [tilt, 0.0, 0.0]},
            }
        ],
    }


def _shortest(p, s, c, axis_rot, r):
    """Numerical shortest path P -> surface -> surface -> S over the cylinder (centre c,
    rotation axis_rot whose z is the axis), both sides tried: min over (theta1, z1, theta2, z2)."""
    from scipy.optimize import minimize

    pl, sl = axis_rot.T @ (p - c), axis_rot.T @ (s - c)
    best = np.inf
    for side in (1.0, -1.0):

        def length(x, side=side):
            t1, z1, t2, z2 = x
            a = np.array([r * np.cos(t1), r * np.sin(t1), z1])
            b = np.array([r * np.cos(t2), r * np.sin(t2), z2])
            dth = (side * (t2 - t1)) % (2 * np.pi)
            # the straight parts may not cut through the cylinder (penalised)
            cut = sum(max(0.0, r - _distance_to_axis(u, v)) for u, v in ((pl, a), (b, sl)))
            return np.linalg.norm(a - pl) + np.hypot(r * dth, z2 - z1) + np.linalg.norm(sl - b) + 1e3 * cut

        for start in np.linspace(0, 2 * np.pi, 8, endpoint=False):
            x0 = [start, pl[2], start + side * 1.0, sl[2]]
            res = minimize(
                length, x0, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-14, "maxiter": 20000}
            )
            best = min(best, res.fun)
    straight = np.linalg.norm(s - p)
    return best, straight


def _distance_to_axis(u, v):
    """Smallest distance to the z axis of the segment u -> v (projected on xy)."""
    d = v[:2] - u[:2]
    t = np.clip(-(u[:2] @ d) / (d @ d), 0.0, 1.0) if d @ d > 0 else 0.0
    return float(np.linalg.norm(u[:2] + t * d))


def _rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


@pytest.mark.parametrize("tilt", [0.0, 0.4])
def test_wrapped_length_is_the_shortest_path(tilt):
    km = KinematicModel(_model(tilt=tilt))
    qs = np.array([[-0.6], [-0.3], [0.0], [0.3], [0.6], [1.0]])
    lengths, _ = km.lengths_and_moment_arms(qs)
    x = km.body_transforms(qs)
    m = km.model["muscles"][0]
    c, rot = np.array([0.0, 0.05, 0.0]), _rx(tilt)
    wrapped = 0
    for k, q in enumerate(qs):
        p = np.asarray(m["points"][0]["location"], float)
        s = (x[k, 1] @ np.append(m["points"][1]["location"], 1.0))[:3]
        best, straight = _shortest(p, s, c, rot, R)
        # does the straight segment pass through the cylinder?
        pl, sl = rot.T @ (p - c), rot.T @ (s - c)
        d = sl[:2] - pl[:2]
        t = np.clip(-(pl[:2] @ d) / (d @ d), 0, 1)
        crosses = np.linalg.norm(pl[:2] + t * d) < R
        want = best if crosses else straight
        wrapped += crosses
        assert lengths[k, 0] == pytest.approx(want, abs=1e-9), (q, crosses)
        assert lengths[k, 0] >= straight - 1e-12
    assert 0 < wrapped < len(qs)  # the test sees both states


@pytest.mark.parametrize("tilt", [0.0, 0.4])
def test_wrapped_moment_arm_is_minus_dl_dq(tilt):
    km = KinematicModel(_model(tilt=tilt))
    q = np.linspace(-1.2, 1.2, 49)[:, None]
    _, arms = km.lengths_and_moment_arms(q)
    h = 1e-6
    lp, _ = km.lengths_and_moment_arms(q + h)
    lm, _ = km.lengths_and_moment_arms(q - h)
    fd = -(lp - lm) / (2 * h)
    assert np.allclose(arms[:, 0, 0], fd[:, 0], atol=1e-7)
    assert np.ptp(arms[:, 0, 0]) > 0.01  # it varies: not a trivial case


def test_wraps_round_trip_through_osim_files(tmp_path):
    from musdisc.io.osim.model_writer import write_model_osim
    from musdisc.io.osim.reader import read_osim
    from musdisc.io.osim.writer import DiscretisedMuscle, write_discretised_osim

    md = _model(tilt=0.4)
    base = write_model_osim(md, tmp_path / "base.osim")
    m = md["muscles"][0]
    line = np.array([[m["points"][0]["location"], m["points"][1]["location"]]])
    write_discretised_osim(
        base, tmp_path / "m.osim", [DiscretisedMuscle("m", line, ("ground", "link"), 100.0, wraps=("cyl",))]
    )
    back = read_osim(tmp_path / "m.osim")
    assert [w["name"] for w in back["muscles"][0]["wraps"]] == ["cyl"]
    assert back["wrapping"] == "opensim"  # a file's default; the geodesic is an option
    back["wrapping"] = "geodesic"
    q = np.linspace(-1.2, 1.2, 13)[:, None]
    a, ra = KinematicModel(md).lengths_and_moment_arms(q)
    b, rb = KinematicModel(back).lengths_and_moment_arms(q)
    assert np.allclose(a, b, atol=1e-12) and np.allclose(ra, rb, atol=1e-12)
    from musdisc.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="wrap object 'nope'"):
        write_discretised_osim(
            base,
            tmp_path / "x.osim",
            [DiscretisedMuscle("m", line, ("ground", "link"), 100.0, wraps=("nope",))],
        )
    assert not (tmp_path / "x.osim").exists()


@pytest.mark.opensim
@pytest.mark.parametrize("tilt", [0.0, 0.4])
def test_opensim_reads_the_same_wrap(tmp_path, tilt):
    osim = pytest.importorskip("opensim")
    from musdisc.io.osim.model_writer import write_model_osim
    from musdisc.io.osim.writer import DiscretisedMuscle, write_discretised_osim
    from oracles.opensim_runs import pristine_opensim_defaults

    md = _model(tilt=tilt)
    base = write_model_osim(md, tmp_path / "base.osim")
    m = md["muscles"][0]
    line = np.array([[m["points"][0]["location"], m["points"][1]["location"]]])
    path = write_discretised_osim(
        base, tmp_path / "m.osim", [DiscretisedMuscle("m", line, ("ground", "link"), 100.0, wraps=("cyl",))]
    )
    q = np.linspace(-1.2, 1.2, 25)
    ours, _ = KinematicModel(md).lengths_and_moment_arms(q[:, None])
    with pristine_opensim_defaults(path):
        model = osim.Model(str(path))
        state = model.initSystem()
        theirs = []
        for v in q:
            model.getCoordinateSet().get("q").setValue(state, float(v))
            model.realizePosition(state)
            theirs.append(model.getMuscles().get("m_1").getLength(state))
    theirs = np.array(theirs)
    assert np.all(ours[:, 0] <= theirs + 1e-12)
    assert np.allclose(ours[:, 0], theirs, rtol=4e-3, atol=0)
    straight = np.linalg.norm(np.diff(line[0], axis=0))
    assert (ours[:, 0] > straight + 1e-4).any()  # some poses do wrap


@pytest.mark.parametrize("cyl_on", ["ground", "link"])
def test_joint_reaction_applies_the_wrapped_force_where_it_acts(cyl_on):
    """Massless link, muscle tension T, no other load: the reaction moment about the pin axis is
    -r T with r the moment arm (-dL/dq), whichever body carries the cylinder, so the tangent
    points carry the force; the reaction force is what the muscle pulls the link with."""
    md = _model(tilt=0.4)
    md["bodies"][1]["mass"] = 0.0
    md["bodies"][1]["inertia"] = [0.0] * 6
    if cyl_on == "link":
        for w in md["muscles"][0]["wraps"]:
            w["body"] = 1
            w["offset"]["translation"] = [0.0, -0.04, 0.0]
    km = KinematicModel(md)
    q = np.linspace(-1.2, 1.2, 25)[:, None]
    lengths, arms = km.lengths_and_moment_arms(q)
    zeros = np.zeros_like(q)
    t = 100.0
    reac = np.asarray(
        km.core.joint_reactions(q, zeros, zeros, [0], np.full((len(q), 1), t), "[]", np.zeros((len(q), 0)))
    )
    assert np.allclose(reac[:, 0, 5], -arms[:, 0, 0] * t, atol=1e-9)
    # the force on the link: the one pull of magnitude T when the cylinder is on the ground
    if cyl_on == "ground":
        assert np.allclose(np.linalg.norm(reac[:, 0, :3], axis=1), t)
    # and the case wraps somewhere (against the same model without the cylinder)
    md["muscles"][0]["wraps"] = []
    straight, _ = KinematicModel(md).lengths_and_moment_arms(q)
    assert (lengths[:, 0] > straight[:, 0] + 1e-6).any()
