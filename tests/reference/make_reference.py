"""Regenerates the OpenSim 4.6 reference files of the tests (tests/reference/).

What
    OpenSim's numbers for fixed inputs of the shared data, which the tests compare musdisc with
    (read by :mod:`oracles.reference`, so those tests need no ``opensim``):

    gait2392 walking trial (subject01_simbody.osim, subject01_walk1_ik.mot, subject01_walk1_grf.xml
    and its .mot, gait2392_SO_Residual_Actuators.xml), through :mod:`oracles.opensim_runs`:
      gait2392_id_0.5-1.6, gait2392_id_0.4-1.6   InverseDynamicsTool, 6 Hz, muscles excluded
      gait2392_so                StaticOptimization 0.5-1.6 s, 6 Hz, residual actuators, p = 2,
                                 muscle physiology off (_activation.sto, _force.sto)
      gait2392_jr_*              JointReaction from gait2392_so's forces (joints, on, in: the name)
    and through :mod:`oracles.opensim_values` (OpenSim's API):
      gait2392_external_forces   ExternalForce force / point / torque at 9 times
      gait2392_ik_filtered       Storage.pad(n // 2) + lowpassIIR(6 Hz) of the IK file
      gait2392_gcv_splines       GCVSplineSet q, q', q'' (and the AnalyzeTool's u, u') at every 6th
                                 frame of musdisc's prepare_coordinates(0.5, 1.6, 6 Hz)
      gait2392_ik_radians        convertDegreesToRadians of the IK file
      gait2392_model, lhdl_model coordinates, bodies, joints, muscles as OpenSim reads them; body
                                 transforms and muscle lengths at the default + 5 random poses
                                 (seed 2392), path points at the default + 2 (seed 7)
      gait2392_moment_arms, lhdl_moment_arms   body origins, lengths, computeMomentArm of every
                                 muscle x spanned coordinate at musdisc's rom_poses + 2 random poses
      gait2392_dynamics          InverseDynamicsSolver at 4 random states, forward-dynamics
                                 accelerations and joint reactions at 3 (gravity only)
    (lhdl: lhdl_hip/opensim/LHDL_hip_r_v4.osim). The poses and states are stored with the values.

    GC5 walking trial ss1 as shipped (gc5/GC5.osim, gc5/trials/PS_ngait_og_ss1_kinematics.mot,
    _External_Forces.xml and _kinetics.mot), through :mod:`oracles.opensim_runs`, on the inputs
    :func:`oracles.opensim_runs.opensim_trial_inputs` derives (the coordinates in radians, the
    patellae's columns too; the ExternalLoads datafile resolved), 0-1.09 s (the whole trial,
    about one stride), 6 Hz:
      gc5_ss1_id                 InverseDynamicsTool, muscles excluded
      gc5_ss1_so                 StaticOptimization with the model's own CoordinateActuators (GC5
                                 ships no residual actuator file), p = 2, muscle physiology off;
                                 _force.sto keeps the actuators' columns (not the external loads')
      gc5_ss1_jr                 JointReaction of hip, walker_knee and ankle, right and left, on
                                 the child, in ground, from gc5_ss1_so's forces
      gc5_ss1_so_physiology      StaticOptimization as gc5_ss1_so with use_muscle_physiology = true
                                 (activations at every 5th frame, 5 decimals) and the JointReaction
                                 of GC5_JOINTS from its forces as contact-force resultants (N, every
                                 frame, 1 mN): _activation.sto, _contact.sto
    and, on the gait2392 trial:
      gait2392_so_physiology     StaticOptimization as gait2392_so with use_muscle_physiology = true
                                 (activations at every 3rd frame, 5 decimals) and the JointReaction
                                 of hip_r, knee_r, ankle_r on the child from its forces as resultants
                                 (every frame, 1 mN)
    Tool outputs are copied as OpenSim wrote them (8 decimals); API values exactly (``repr``) where
    a test compares to 1e-12 or tighter, else rounded: 12 significant digits for lengths,
    transforms and path points (compared to 1e-9 m), 10 for moment arms (compared to 1e-6 m).

    MANIFEST.json records the OpenSim version and build, the sha256 of every input file (paths
    relative to the shared data), and per entry: what it is, its inputs and their sha256, the
    parameters, its files and their sha256, the wall time of tool runs. A test reading an entry
    fails when a file is missing or an input's sha256 differs (then regenerate), and skips when the
    shared data is absent.

How to run
    With OpenSim 4.6 importable (``pip install opensim==4.6``) and the shared data::

        MUSDISC_SHARED_DATA=/work/shared/data python tests/reference/make_reference.py
        MUSDISC_SHARED_DATA=... python tests/reference/make_reference.py --only gait2392_so --only ...

    Every run is live (OpenSim's result cache, out/opensim_cache, is not used); all entries take
    about 15 s. ``--only`` regenerates the named entries and keeps the others' files and manifest
    entries (regenerating gait2392_so makes the joint reactions made from it stale: regenerate
    those too). Then check with ``pytest -m opensim tests/reference`` (each entry recomputed live
    and compared with the committed file) and commit tests/reference.

OpenSim version
    4.6 (the version and build are recorded in MANIFEST.json; the script refuses another version
    unless ``--any-version``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "tests") not in sys.path:  # the test oracles; musdisc is the installed package
    sys.path.insert(0, str(ROOT / "tests"))

from musdisc.io import shared_data_dir  # noqa: E402
from oracles import opensim_runs as runs  # noqa: E402
from oracles import opensim_values as values  # noqa: E402
from oracles import reference  # noqa: E402

OPENSIM_VERSION = "4.6"

GAIT = "gait2392"
MODEL = f"{GAIT}/subject01_simbody.osim"
IK = f"{GAIT}/subject01_walk1_ik.mot"
GRF_XML = f"{GAIT}/subject01_walk1_grf.xml"
GRF_MOT = f"{GAIT}/subject01_walk1_grf.mot"
ACTUATORS = f"{GAIT}/gait2392_SO_Residual_Actuators.xml"
LHDL = "lhdl_hip/opensim/LHDL_hip_r_v4.osim"
#: the models with wrap objects and couplers (issue: today's OpenSim models, exactly)
WRAPPED = {
    "rajagopal2016": "opensim_models/Rajagopal2016.osim",
    "rlu2023": "opensim_models/RajagopalLaiUhlrich2023.osim",
    "arm26": "opensim_models/arm26.osim",
    "gc5": "gc5/GC5.osim",
}
WRAPPED_POSES, WRAPPED_SEED = 30, 4606
GC5 = "gc5/GC5.osim"
GC5_WINDOW = (0.0, 1.09)
GC5_JOINTS = ["hip_r", "walker_knee_r", "ankle_r", "hip_l", "walker_knee_l", "ankle_l"]


def gc5_trial(trial: str) -> tuple[str, str, str, str]:
    """The shared GC5 files of walking trial ``trial`` (ss1, ss3): model, IK, loads xml and data."""
    base = f"gc5/trials/PS_ngait_og_{trial}"
    return GC5, f"{base}_kinematics.mot", f"{base}_External_Forces.xml", f"{base}_kinetics.mot"
TRIAL = (MODEL, IK, GRF_XML, GRF_MOT)
WINDOW, LOWPASS = (0.5, 1.6), 6.0
LOAD_TIMES = [0.0, 0.0123, 0.5, 0.71234, 1.0, 1.3333, 1.6, 2.2, 2.5]


def shared(rel: str) -> Path:
    return shared_data_dir() / rel


@dataclass
class Made:
    """What an entry's ``make`` returns: file name -> Table (.sto) or JSON-able content (.json)."""

    files: dict[str, object]
    seconds: float | None = None


@dataclass
class Entry:
    """A reference: what it is, its shared-data inputs, how OpenSim makes it, how it is stored and
    how closely a live run must reproduce the committed file (``rtol``, ``atol``)."""

    name: str
    what: str
    inputs: tuple[str, ...]
    make: Callable[[], Made]
    params: dict = field(default_factory=dict)
    rounding: dict[str, int] = field(default_factory=dict)  # JSON key: significant digits of its numbers
    made_from: tuple[str, ...] = ()
    rtol: float = 1e-12
    atol: float = 1e-12


# --------------------------------------------------------------------------- the tool runs


def _id(t0: float, t1: float) -> Callable[[], Made]:
    def make() -> Made:
        r = runs.run_inverse_dynamics(shared(MODEL), shared(IK), shared(GRF_XML), t0, t1, LOWPASS,
                                      cache=False)
        return Made({f"gait2392_id_{t0}-{t1}.sto": runs.Table(r.times, r.columns, r.data)}, r.seconds)

    return make


def _so() -> Made:
    r = runs.run_static_optimization(shared(MODEL), shared(IK), shared(GRF_XML), shared(ACTUATORS), *WINDOW,
                                     LOWPASS, p=2.0, use_muscle_physiology=False, cache=False)
    return Made({"gait2392_so_activation.sto": r.activations, "gait2392_so_force.sto": r.forces}, r.seconds)


def _jr(name: str, joints: list[str], on: list[str], frame: list[str]) -> Callable[[], Made]:
    def make() -> Made:
        forces = reference.read_table(reference.REFERENCE_DIR / "gait2392_so_force.sto")
        r = runs.run_joint_reaction(shared(MODEL), shared(IK), shared(GRF_XML), forces, *WINDOW, joints, on,
                                    frame, lowpass=LOWPASS, actuators_xml=shared(ACTUATORS), cache=False)
        return Made({f"{name}.sto": r.table}, r.seconds)

    return make


# OpenSim's StaticOptimization stops where its optimiser meets convergence = 1e-4, so the last of
# its 8 printed digits depend on the CPU's floating-point kernels: a live run on another machine
# moved one GC5 activation by 3e-8 (0.87090787 for 0.87090790, so that muscle's force by 1.8e-5 N
# of 14.64 N: relative 1.2e-6), at one frame of 131. The live check of its outputs is kept at 1e-5
# relative, 1e-6 absolute: far below what the tests ask of musdisc against them (activations within
# 0.0073)
SO_RTOL, SO_ATOL = 1e-5, 1e-6


def _jr_entry(name: str, what: str, joints: list[str], on: list[str], frame: list[str]) -> Entry:
    return Entry(name, what, (*TRIAL, ACTUATORS), _jr(name, joints, on, frame),
                 {"t0": WINDOW[0], "t1": WINDOW[1], "lowpass": LOWPASS, "joints": joints, "on_body": on,
                  "in_frame": frame, "forces": "gait2392_so_force.sto"}, made_from=("gait2392_so",),
                 rtol=1e-9, atol=2e-8)


def _gc5(kind: str, trial: str) -> Callable[[], Made]:
    """OpenSim's ID, SO or JR on GC5 trial ``trial`` as shipped (see the module docstring)."""

    def make() -> Made:
        import tempfile

        model, ik, xml, _ = (shared(rel) for rel in gc5_trial(trial))
        name = f"gc5_{trial}_{kind}"
        with tempfile.TemporaryDirectory(prefix="musdisc-gc5-") as tmp:
            coords, loads = runs.opensim_trial_inputs(model, ik, xml, tmp)
            if kind == "id":
                r = runs.run_inverse_dynamics(model, coords, loads, *GC5_WINDOW, LOWPASS, cache=False)
                return Made({f"{name}.sto": runs.Table(r.times, r.columns, r.data)}, r.seconds)
            if kind == "so":
                so = runs.run_static_optimization(model, coords, loads, None, *GC5_WINDOW, LOWPASS, p=2.0,
                                                  use_muscle_physiology=False, cache=False)
                keep = [so.forces.columns.index(c) for c in so.activations.columns]
                forces = runs.Table(so.forces.times, so.activations.columns, so.forces.data[:, keep])
                return Made({f"{name}_activation.sto": so.activations, f"{name}_force.sto": forces},
                            so.seconds)
            forces = reference.read_table(reference.REFERENCE_DIR / f"gc5_{trial}_so_force.sto")
            jr = runs.run_joint_reaction(model, coords, loads, forces, *GC5_WINDOW, GC5_JOINTS, ["child"],
                                         ["ground"], lowpass=LOWPASS, cache=False)
            return Made({f"{name}.sto": jr.table}, jr.seconds)

    return make


def _gc5_entries(trial: str) -> list[Entry]:
    inputs = gc5_trial(trial)
    window = {"t0": GC5_WINDOW[0], "t1": GC5_WINDOW[1], "lowpass": LOWPASS,
              "inputs": "opensim_runs.opensim_trial_inputs"}
    return [
        Entry(f"gc5_{trial}_id", f"InverseDynamicsTool, GC5 {trial} as shipped (coordinates in radians), "
              "0-1.09 s, 6 Hz, muscles excluded", inputs, _gc5("id", trial),
              {**window, "exclude": ["muscles"]}, rtol=1e-9, atol=2e-8),
        Entry(f"gc5_{trial}_so", f"StaticOptimization, GC5 {trial} as shipped, the model's actuators, "
              "0-1.09 s, 6 Hz, p = 2, physiology off: activations and the actuators' forces", inputs,
              _gc5("so", trial), {**window, "p": 2.0, "use_muscle_physiology": False, "convergence": 1e-4,
                                  "max_iterations": 100}, rtol=SO_RTOL, atol=SO_ATOL),
        Entry(f"gc5_{trial}_jr", f"JointReaction of {', '.join(GC5_JOINTS)} on the child, in ground, GC5 "
              f"{trial} from gc5_{trial}_so's forces", inputs, _gc5("jr", trial),
              {**window, "joints": GC5_JOINTS, "on_body": ["child"], "in_frame": ["ground"],
               "forces": f"gc5_{trial}_so_force.sto"}, made_from=(f"gc5_{trial}_so",), rtol=1e-9, atol=2e-8),
    ]


def _physiology(activations: runs.Table, jr: runs.Table, joints: list[tuple[str, str]], every: int,
                name: str) -> dict[str, runs.Table]:
    """The small files of a static optimisation with muscle physiology: its activations at every
    ``every``-th frame to 5 decimals, and the resultant contact force (N, to 1 mN) of each (joint,
    child) of ``jr`` at every frame (columns ``<joint>_on_<child>``)."""
    a = runs.Table(activations.times[::every], activations.columns, np.round(activations.data[::every], 5))
    contact = np.stack([runs.reaction_resultant(jr, j, b) for j, b in joints], axis=1)
    c = runs.Table(jr.times, [f"{j}_on_{b}" for j, b in joints], np.round(contact, 3))
    return {f"{name}_activation.sto": a, f"{name}_contact.sto": c}


def _gait2392_physiology() -> Made:
    so = runs.run_static_optimization(shared(MODEL), shared(IK), shared(GRF_XML), shared(ACTUATORS), *WINDOW,
                                      LOWPASS, p=2.0, use_muscle_physiology=True, cache=False)
    joints = [("hip_r", "femur_r"), ("knee_r", "tibia_r"), ("ankle_r", "talus_r")]
    jr = runs.run_joint_reaction(shared(MODEL), shared(IK), shared(GRF_XML), so.forces, *WINDOW,
                                 [j for j, _ in joints], ["child"], ["ground"], lowpass=LOWPASS,
                                 actuators_xml=shared(ACTUATORS), cache=False)
    return Made(_physiology(so.activations, jr.table, joints, 3, "gait2392_so_physiology"), so.seconds)


GC5_CHILDREN = ["femur_r", "tibia_r", "talus_r", "femur_l", "tibia_l", "talus_l"]


def _gc5_physiology(trial: str) -> Callable[[], Made]:
    def make() -> Made:
        import tempfile

        model, ik, xml, _ = (shared(rel) for rel in gc5_trial(trial))
        with tempfile.TemporaryDirectory(prefix="musdisc-gc5-") as tmp:
            coords, loads = runs.opensim_trial_inputs(model, ik, xml, tmp)
            so = runs.run_static_optimization(model, coords, loads, None, *GC5_WINDOW, LOWPASS, p=2.0,
                                              use_muscle_physiology=True, cache=False)
            jr = runs.run_joint_reaction(model, coords, loads, so.forces, *GC5_WINDOW, GC5_JOINTS, ["child"],
                                         ["ground"], lowpass=LOWPASS, cache=False)
        joints = list(zip(GC5_JOINTS, GC5_CHILDREN, strict=True))
        files = _physiology(so.activations, jr.table, joints, 5, f"gc5_{trial}_so_physiology")
        return Made(files, so.seconds)

    return make


# --------------------------------------------------------------------------- the API values


def _external_forces() -> Made:
    forces = values.external_forces_at(shared(MODEL), shared(GRF_XML), LOAD_TIMES)
    return Made({"gait2392_external_forces.json": {"times": LOAD_TIMES, "forces": forces}})


def _ik_filtered() -> Made:
    return Made({"gait2392_ik_filtered.sto": values.filtered_storage(shared(IK), LOWPASS)})


def _gcv_splines() -> Made:
    """At every 6th frame of musdisc's prepare_coordinates (the frames the test compares)."""
    from musdisc.gait.inputs import prepare_coordinates
    from musdisc.io.motion import read_motion
    from musdisc.io.osim.reader import read_osim

    model, ik = read_osim(shared(MODEL)), read_motion(shared(IK))
    times = {tool: prepare_coordinates(ik, model, *WINDOW, LOWPASS, tool=tool)[0][::6].tolist()
             for tool in ("inverse_dynamics", "analyze")}
    return Made({"gait2392_gcv_splines.json": values.gcv_splines(shared(MODEL), shared(IK), LOWPASS, times)})


def _ik_radians() -> Made:
    return Made({"gait2392_ik_radians.sto": values.coordinates_in_radians(shared(MODEL), shared(IK))})


# what OpenSim computes at the poses (the poses themselves and the model's numbers stay exact):
# transforms, lengths, path points and body origins are compared to 1e-9 m (values up to ~2 m),
# moment arms to 1e-6 m (values below 0.2 m)
MODEL_ROUNDING = {"transforms": 12, "lengths": 12, "paths": 12}
MOMENT_ARM_ROUNDING = {"body_origins": 12, "lengths": 12, "moment_arms": 10}


def _model(key: str, rel: str) -> Callable[[], Made]:
    def make() -> Made:
        facts = values.model_facts(shared(rel), {"kinematics": (5, 2392), "paths": (2, 7)})
        for p in facts["pose_sets"]["kinematics"]:
            del p["paths"]  # the path points are compared at the "paths" poses only
        for p in facts["pose_sets"]["paths"]:
            del p["transforms"], p["lengths"]
        return Made({f"{key}_model.json": facts})

    return make


def _moment_arms(key: str, rel: str) -> Callable[[], Made]:
    """musdisc's rom_poses and two random poses (seed 11), every muscle x spanned coordinate."""

    def make() -> Made:
        from musdisc.multibody.kinematics import KinematicModel, rom_poses

        km = KinematicModel.from_osim(shared(rel))
        rng = np.random.default_rng(11)
        lo, hi = km.ranges[:, 0], km.ranges[:, 1]
        poses = [(p.name, p.q) for p in rom_poses(km)]
        poses += [(f"random_{k}", lo + (hi - lo) * rng.uniform(0.05, 0.95, len(lo))) for k in range(2)]
        pairs = [(m, km.coordinate_names[c]) for i, m in enumerate(km.muscle_names) for c in km.spanned(i)]
        at = values.moment_arms(shared(rel), km.coordinate_names, poses, pairs)
        return Made({f"{key}_moment_arms.json": at})

    return make


def _dynamics() -> Made:
    """Random states as tests/multibody/test_dynamics.py drew them (seeds 1 and 2)."""
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel.from_osim(shared(MODEL))
    names = km.coordinate_names
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]

    def draw(rng):
        q = lo + (hi - lo) * rng.uniform(0.2, 0.8, len(lo))
        return q, rng.normal(size=len(lo)), rng.normal(size=len(lo))

    def named(v) -> dict[str, float]:
        return {n: float(x) for n, x in zip(names, v, strict=True)}

    rng = np.random.default_rng(1)
    id_states = [dict(zip(("q", "qd", "qdd"), map(named, draw(rng)), strict=True)) for _ in range(4)]
    for s, r in zip(id_states, values.inverse_dynamics_at(shared(MODEL), id_states), strict=True):
        s.update(r)
    rng = np.random.default_rng(2)
    joints = ["hip_r", "knee_r", "ankle_r", "hip_l", "back"]
    jr_states = []
    for _ in range(3):
        q, qd, _ = draw(rng)
        jr_states.append({"q": named(q), "qd": named(0.5 * qd)})
    for s, r in zip(jr_states, values.joint_reactions_at(shared(MODEL), jr_states, joints), strict=True):
        s.update(r)
    return Made({"gait2392_dynamics.json": {"inverse_dynamics": id_states, "joint_reactions": jr_states}})


# --------------------------------------------------------------------------- the entries


def _coupled_paths(key: str, rel: str) -> Callable[[], Made]:
    """The default pose and WRAPPED_POSES random poses (independent, unlocked coordinates uniform
    within 5-95% of their ranges, seed WRAPPED_SEED), every muscle x spanned coordinate."""

    def make() -> Made:
        from musdisc.multibody.kinematics import KinematicModel

        km = KinematicModel.from_osim(shared(rel))
        dependent = {c["dependent"] for c in km.model.get("couplers", [])}
        free = [i for i, c in enumerate(km.model["coordinates"]) if not c["locked"] and i not in dependent]
        rng = np.random.default_rng(WRAPPED_SEED)
        lo, hi = km.ranges[:, 0], km.ranges[:, 1]
        poses: list[dict[str, float]] = [{}]
        for _ in range(WRAPPED_POSES):
            u = rng.uniform(0.05, 0.95, len(lo))
            poses.append({km.coordinate_names[i]: float(lo[i] + (hi[i] - lo[i]) * u[i]) for i in free})
        pairs = [(m, km.coordinate_names[c]) for i, m in enumerate(km.muscle_names) for c in km.spanned(i)]
        return Made({f"{key}_paths.json": values.coupled_paths(shared(rel), poses, pairs)})

    return make


ENTRIES: dict[str, Entry] = {e.name: e for e in [
    Entry("gait2392_id_0.5-1.6", "InverseDynamicsTool, gait2392 walking 0.5-1.6 s, 6 Hz, muscles excluded",
          TRIAL, _id(0.5, 1.6), {"t0": 0.5, "t1": 1.6, "lowpass": LOWPASS, "exclude": ["muscles"]},
          rtol=1e-9, atol=2e-8),
    Entry("gait2392_id_0.4-1.6", "InverseDynamicsTool, gait2392 walking 0.4-1.6 s, 6 Hz, muscles excluded",
          TRIAL, _id(0.4, 1.6), {"t0": 0.4, "t1": 1.6, "lowpass": LOWPASS, "exclude": ["muscles"]},
          rtol=1e-9, atol=2e-8),
    Entry("gait2392_so", "StaticOptimization 0.5-1.6 s, 6 Hz, residual actuators, p = 2, physiology off: "
          "activations and forces", (*TRIAL, ACTUATORS), _so,
          {"t0": WINDOW[0], "t1": WINDOW[1], "lowpass": LOWPASS, "p": 2.0, "use_muscle_physiology": False,
           "convergence": 1e-4, "max_iterations": 100}, rtol=SO_RTOL, atol=SO_ATOL),
    _jr_entry("gait2392_jr_child_parent_in_ground", "JointReaction of hip_r, knee_r, ankle_r on the child "
              "then on the parent, in ground", ["hip_r", "knee_r", "ankle_r"] * 2,
              ["child"] * 3 + ["parent"] * 3, ["ground"]),
    _jr_entry("gait2392_jr_child_in_ground", "JointReaction of hip_r, knee_r, ankle_r on the child, "
              "in ground",
              ["hip_r", "knee_r", "ankle_r"], ["child"] * 3, ["ground"] * 3),
    _jr_entry("gait2392_jr_parent_in_child", "JointReaction of hip_r, knee_r on the parent, in the child",
              ["hip_r", "knee_r"], ["parent"] * 2, ["child"] * 2),
    _jr_entry("gait2392_jr_child_in_parent", "JointReaction of hip_r, knee_r on the child, in the parent",
              ["hip_r", "knee_r"], ["child"] * 2, ["parent"] * 2),
    _jr_entry("gait2392_jr_parent_in_ground", "JointReaction of hip_r, knee_r on the parent, in ground",
              ["hip_r", "knee_r"], ["parent"] * 2, ["ground"] * 2),
    Entry("gait2392_external_forces", "ExternalForce force, point, torque of subject01_walk1_grf.xml at "
          "times",
          (MODEL, GRF_XML, GRF_MOT), _external_forces, {"times": LOAD_TIMES}),
    Entry("gait2392_ik_filtered", "Storage of the IK file padded by n // 2 rows and lowpassIIR(6 Hz), "
          "degrees",
          (IK,), _ik_filtered, {"pad": "getSize() // 2", "lowpass": LOWPASS}),
    Entry("gait2392_gcv_splines", "GCVSplineSet(5) of the padded, filtered IK storage in radians: q, q', q'' "
          "(inverse dynamics) and q, u, u' (analyze) at every 6th frame of prepare_coordinates(0.5, 1.6, "
          "6 Hz)",
          (MODEL, IK), _gcv_splines, {"t0": WINDOW[0], "t1": WINDOW[1], "lowpass": LOWPASS, "every": 6}),
    Entry("gait2392_ik_radians", "convertDegreesToRadians of the IK file's storage, the model's coordinates",
          (MODEL, IK), _ik_radians, rtol=1e-15, atol=0.0),
    Entry("gait2392_model", "gait2392 as OpenSim reads it; transforms and lengths at 6 poses, path points "
          "at 3",
          (MODEL,), _model("gait2392", MODEL), {"kinematics": [5, 2392], "paths": [2, 7]},
          rounding=MODEL_ROUNDING, rtol=1e-11, atol=1e-14),
    Entry("lhdl_model", "LHDL hip as OpenSim reads it; transforms and lengths at 6 poses, path points at 3",
          (LHDL,), _model("lhdl", LHDL), {"kinematics": [5, 2392], "paths": [2, 7]},
          rounding=MODEL_ROUNDING, rtol=1e-11, atol=1e-14),
    Entry("gait2392_moment_arms", "gait2392 body origins, muscle lengths and moment arms at rom_poses + 2",
          (MODEL,), _moment_arms("gait2392", MODEL), {"random_poses": 2, "seed": 11},
          rounding=MOMENT_ARM_ROUNDING, rtol=1e-9, atol=1e-14),
    Entry("lhdl_moment_arms", "LHDL hip body origins, muscle lengths and moment arms at rom_poses + 2",
          (LHDL,), _moment_arms("lhdl", LHDL), {"random_poses": 2, "seed": 11},
          rounding=MOMENT_ARM_ROUNDING, rtol=1e-9, atol=1e-14),
    *[Entry(f"{key}_paths", f"{rel}: muscle lengths and computeMomentArm of every muscle x spanned "
            f"coordinate at the default + {WRAPPED_POSES} random poses, couplers applied",
            (rel,), _coupled_paths(key, rel), {"random_poses": WRAPPED_POSES, "seed": WRAPPED_SEED},
            rounding={"lengths": 12, "moment_arms": 10}, rtol=1e-9, atol=1e-12)
      for key, rel in WRAPPED.items()],
    Entry("gait2392_dynamics", "InverseDynamicsSolver at 4 random states; accelerations and reactions of "
          "hip_r, knee_r, ankle_r, hip_l, back at 3 (every force disabled)", (MODEL,), _dynamics,
          {"id_seed": 1, "jr_seed": 2}, rtol=1e-10, atol=1e-10),
    *_gc5_entries("ss1"),
    Entry("gait2392_so_physiology", "StaticOptimization 0.5-1.6 s, 6 Hz, residual actuators, p = 2, muscle "
          "physiology on: activations at every 3rd frame (5 decimals); JointReaction of hip_r, knee_r, "
          "ankle_r on the child from its forces: contact resultants (N, 1 mN)", (*TRIAL, ACTUATORS),
          _gait2392_physiology,
          {"t0": WINDOW[0], "t1": WINDOW[1], "lowpass": LOWPASS, "p": 2.0, "use_muscle_physiology": True,
           "convergence": 1e-4, "max_iterations": 100, "activations_every": 3}, rtol=1e-6, atol=2e-5),
    Entry("gc5_ss1_so_physiology", "StaticOptimization, GC5 ss1 as shipped, the model's actuators, 0-1.09 s, "
          "6 Hz, p = 2, muscle physiology on: activations at every 5th frame (5 decimals); JointReaction of "
          f"{', '.join(GC5_JOINTS)} on the child from its forces: contact resultants (N, 1 mN)",
          gc5_trial("ss1"), _gc5_physiology("ss1"),
          {"t0": GC5_WINDOW[0], "t1": GC5_WINDOW[1], "lowpass": LOWPASS,
           "inputs": "opensim_runs.opensim_trial_inputs", "p": 2.0, "use_muscle_physiology": True,
           "convergence": 1e-4, "max_iterations": 100, "activations_every": 5}, rtol=1e-6, atol=2e-5),
]}


def committed(name: str) -> dict[str, object]:
    """The committed files of entry ``name`` (Table for .sto, content for .json)."""
    e = reference.entry(name)
    out: dict[str, object] = {}
    for f in e["files"]:
        path = reference.REFERENCE_DIR / f
        if f.endswith(".sto"):
            out[f] = reference.read_table(path)
        else:
            out[f] = json.loads(path.read_text(encoding="utf-8"))
    return out


def _round_keys(content, rounding: dict[str, int]):
    if isinstance(content, dict):
        return {k: (reference.rounded(v, rounding[k]) if k in rounding else _round_keys(v, rounding))
                for k, v in content.items()}
    if isinstance(content, list):
        return [_round_keys(v, rounding) for v in content]
    return content


def made(entry: Entry) -> Made:
    """Runs OpenSim for ``entry``: its files' contents as they are written (rounded as declared)."""
    m = entry.make()
    files = {f: (c if f.endswith(".sto") else _round_keys(c, entry.rounding)) for f, c in m.files.items()}
    return Made(files, m.seconds)


def _write(result: Made) -> dict:
    files = {}
    for fname, content in result.files.items():
        path = reference.REFERENCE_DIR / fname
        if fname.endswith(".sto"):
            reference.write_table(path, content, fname[:-4])  # tool outputs and exact API values
        else:
            reference.write_values(path, content)
        files[fname] = reference.sha256(path)
    return files


def _opensim_build() -> tuple[str, str]:
    import opensim

    from oracles.opensim_runs import _opensim_version

    return _opensim_version(), opensim.GetVersionAndDate()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", choices=sorted(ENTRIES), help="regenerate these entries only")
    ap.add_argument("--any-version", action="store_true", help="allow an OpenSim other than 4.6")
    args = ap.parse_args(argv)
    version, build = _opensim_build()
    if not version.startswith(OPENSIM_VERSION) and not args.any_version:
        print(f"OpenSim {version} is installed; the references are OpenSim {OPENSIM_VERSION}'s "
              "(--any-version to write them anyway)", file=sys.stderr)
        return 2
    root = shared_data_dir()
    for e in ENTRIES.values():
        for rel in e.inputs:
            if not (root / rel).is_file():
                print(f"input {root / rel} not found (set MUSDISC_SHARED_DATA)", file=sys.stderr)
                return 2
    old = json.loads(reference.MANIFEST.read_text(encoding="utf-8")) if reference.MANIFEST.is_file() else {}
    entries = dict(old.get("entries", {})) if args.only else {}
    todo = [n for n in ENTRIES if not args.only or n in args.only]
    reference.REFERENCE_DIR.mkdir(parents=True, exist_ok=True)
    for name in todo:
        e = ENTRIES[name]
        start = time.perf_counter()
        result = made(e)
        files = _write(result)
        made_from = {o: entries[o]["files"] for o in e.made_from}
        entries[name] = {"what": e.what, "inputs": {rel: reference.sha256(root / rel) for rel in e.inputs},
                         "params": e.params, "files": files, "rounding": e.rounding,
                         "live_check": {"rtol": e.rtol, "atol": e.atol}}
        if made_from:
            entries[name]["made_from"] = made_from
        if result.seconds is not None:
            entries[name]["seconds"] = round(result.seconds, 4)
        print(f"{name}: {', '.join(files)} ({time.perf_counter() - start:.1f} s)")
    entries = {n: entries[n] for n in ENTRIES if n in entries}
    inputs = sorted({rel for n in entries for rel in entries[n]["inputs"]})
    manifest = {
        "about": "OpenSim 4.6 reference values for the tests (read by tests/oracles/reference.py); "
                 "regenerate with: python tests/reference/make_reference.py (see its docstring)",
        "opensim": {"version": version, "build": build},
        "shared_data": "paths relative to $MUSDISC_SHARED_DATA",
        "inputs": {rel: reference.sha256(root / rel) for rel in inputs},
        "entries": entries,
    }
    reference.MANIFEST.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    known = {f for n in entries for f in entries[n]["files"]} | {"MANIFEST.json", "make_reference.py"}
    stray = sorted(p.name for p in reference.REFERENCE_DIR.iterdir()
                   if p.is_file() and p.name not in known and not p.name.startswith("test_"))
    total = sum((reference.REFERENCE_DIR / f).stat().st_size for n in entries for f in entries[n]["files"])
    print(f"{len(entries)} entries, {total / 1024:.0f} KiB in {reference.REFERENCE_DIR}")
    if stray:
        print(f"files not in the manifest (remove them): {', '.join(stray)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
