"""The body-matched gait (musdisc.gait.body_match): the mapping's scales against the tables they come
from, the superposition of intersegmental and muscle forces against the full joint reaction
(the volunteer matched onto itself), and static optimisation's moment balance on the TLEM leg
against moment arms from finite differences of the path lengths."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from musdisc.io import shared_data_dir

G = shared_data_dir() / "gait2392"
T = shared_data_dir() / "tlem2"
WINDOW = {"t0": 0.5, "t1": 1.6, "lowpass": 6.0}


def _need(*paths):
    for p in paths:
        if not p.exists():
            pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")


@pytest.fixture(scope="module")
def volunteer():
    _need(G / "subject01_simbody.osim")
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel

    md = read_osim(G / "subject01_simbody.osim")
    return md, KinematicModel(md, str(G / "subject01_simbody.osim"))


def _match(target):
    from musdisc.gait.body_match import match_gait

    return match_gait(
        G / "subject01_simbody.osim",
        G / "subject01_walk1_ik.mot",
        G / "subject01_walk1_grf.xml",
        target,
        **WINDOW,
    )


def test_volunteer_matched_onto_itself_gives_its_own_joint_reactions(volunteer, tmp_path):
    """Scales 1, and intersegmental force + the muscles' contribution on the massless model ==
    the full joint reaction of the same static optimisation (run_gait), frame by frame."""
    from musdisc.gait.body_match import run_matched
    from musdisc.gait.pipeline import run_gait

    md, km = volunteer
    m = _match(km)
    assert m.scale["mass_ratio"] == pytest.approx(1.0) and m.scale["length_ratio"] == pytest.approx(1.0)
    assert np.allclose(m.tau, m.volunteer_tau)
    r = run_matched(md, m, reserves=1.0)
    root = ET.Element("OpenSimDocument", {"Version": "40000"})
    objects = ET.SubElement(ET.SubElement(root, "ForceSet", {"name": "reserves"}), "objects")
    for c in md["coordinates"]:
        if c.get("locked"):
            continue
        a = ET.SubElement(objects, "CoordinateActuator", {"name": f"reserve_{c['name']}"})
        for tag, text in (
            ("coordinate", c["name"]),
            ("optimal_force", "1.0"),
            ("min_control", "-infinity"),
            ("max_control", "infinity"),
        ):
            ET.SubElement(a, tag).text = text
    act = tmp_path / "reserves.xml"
    ET.ElementTree(root).write(act)
    g = run_gait(
        G / "subject01_simbody.osim",
        G / "subject01_walk1_ik.mot",
        G / "subject01_walk1_grf.xml",
        actuators_xml=act,
        joints=list(m.joints),
        **WINDOW,
    )
    full = np.linalg.norm(g.reactions[:, :, :3], axis=2) / g.body_weight_N
    assert r.status == g.status
    assert np.allclose(r.forces, g.forces, rtol=1e-9, atol=1e-6)
    assert np.allclose(r.contact_BW, full, rtol=1e-9, atol=1e-9)
    # and the intersegmental part alone is the reaction without muscles (a few tenths of BW)
    assert 0.5 < np.linalg.norm(m.interseg, axis=2).max() / g.body_weight_N < 2.0


def test_tlem_scales_follow_the_tables(volunteer):
    _need(T / "tables_csv")
    from musdisc.gait.inputs import prepare_coordinates
    from musdisc.io.motion import read_motion
    from musdisc.io.tlem import read_tlem
    from musdisc.multibody.limb import tlem2_model

    md, vkm = volunteer
    tkm = tlem2_model(folder=T)
    m = _match(tkm)
    tables = read_tlem(T)
    leg_t = sum(s.mass_kg for s in tables.inertia if s.segment != "pelvis")
    leg_v = sum(b["mass"] for b in md["bodies"] if b["name"].endswith("_r"))
    assert m.scale["mass_ratio"] == pytest.approx(leg_t / leg_v)
    assert m.body_mass_kg == pytest.approx(72.6 * leg_t / leg_v)
    knee, ankle = tables.joint("knee"), tables.joint("talocrural")
    thigh = np.linalg.norm(knee.centre_in_parent - tables.joint("hip").centre_in_child)
    shank = np.linalg.norm(ankle.centre_in_parent - knee.centre_in_child)
    assert m.scale["cadaver_thigh_m"] == pytest.approx(thigh) and m.scale["cadaver_shank_m"] == pytest.approx(
        shank
    )
    assert np.allclose(m.tau, m.volunteer_tau * m.scale["mass_ratio"] * m.scale["length_ratio"])
    assert np.allclose(m.interseg, m.volunteer_interseg * m.scale["mass_ratio"])
    # in body weights the intersegmental force is the volunteer's
    bw_v = 72.6 * 9.80665
    assert np.allclose(m.interseg / m.body_weight_N, m.volunteer_interseg / bw_v)
    # joint angles: the volunteer's own, by name
    _, q, _, _ = prepare_coordinates(
        read_motion(G / "subject01_walk1_ik.mot"), md, 0.5, 1.6, 6.0, tool="analyze"
    )
    for k, c in enumerate(tkm.coordinate_names):
        assert np.array_equal(m.q[:, k], q[:, vkm.coordinate_names.index(c)])


def test_static_optimisation_balances_the_scaled_moments(tmp_path):
    """On a TLEM leg with one line per part: sum_i r_i F_i + reserve = tau at every frame, with
    r = -dL/dq by central differences of the path lengths."""
    _need(T / "tables_csv", G / "subject01_simbody.osim")
    from musdisc.gait.body_match import run_matched
    from musdisc.io.osim.model_writer import write_model_osim
    from musdisc.io.osim.reader import read_osim
    from musdisc.io.osim.writer import write_discretised_osim
    from musdisc.io.tlem import read_tlem
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.limb import tlem2_model
    from musdisc.studies.tlem_elements import element_lines

    tkm = tlem2_model(folder=T)
    base = write_model_osim(tkm.model, tmp_path / "leg.osim")
    lines, _ = element_lines(read_tlem(T), 1e6)
    write_discretised_osim(base, tmp_path / "elements.osim", lines)
    md = read_osim(tmp_path / "elements.osim")
    md["wrapping"] = "geodesic"  # TLEM's cylinders, as the study wraps over them
    assert len(md["muscles"]) == 166
    m = _match(tkm)
    r = run_matched(md, m, reserves=1.0, lower_activation=0.0)
    assert set(r.status) == {"solved"}
    km = KinematicModel(md)
    f0 = np.array([mu["max_isometric_force"] for mu in md["muscles"]])
    assert f0.sum() == pytest.approx(1e6 * sum(a.pcsa_m2 for a in read_tlem(T).architecture.values()))
    nm = len(f0)
    assert np.all(r.forces[:, :nm] >= -1e-9) and np.all(r.forces[:, :nm] <= f0 + 1e-6)
    assert (r.forces[:, :nm] < 1e-9).any()  # ideal force generators: the zero bound is reached
    h = 1e-6
    for p in range(0, len(m.times), 11):
        arms = np.empty((5, nm))
        for c in range(5):
            qp, qm = m.q[p].copy(), m.q[p].copy()
            qp[c] += h
            qm[c] -= h
            lp, _ = km.lengths_and_moment_arms(qp[None])
            lm, _ = km.lengths_and_moment_arms(qm[None])
            arms[c] = -(lp[0] - lm[0]) / (2 * h)
        moment = arms @ r.forces[p, :nm] + r.forces[p, nm:]
        assert np.allclose(moment, m.tau[p], atol=1e-3 * np.abs(m.tau[p]).max()), p
