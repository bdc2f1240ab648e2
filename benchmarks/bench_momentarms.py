"""Moment arms of every (muscle, spanned coordinate) pair at 1,000 poses: musdisc's Rust core (sparse
and dense output, one and two threads) next to OpenSim's ``Muscle.computeMomentArm`` and, when
installed, MuJoCo's tendon Jacobian on MyoSuite's myoLegs, all timed in the same run. Prints JSON.

    python benchmarks/bench_momentarms.py [--poses 1000] [--opensim-poses 5] [--repeats 21]
        [--model M.osim ...] [--myolegs myolegs.xml]

Default models: gait2392 (no wrap objects) and Rajagopal2016 (wrap cylinders, one-sided ones and
ranges, coupled patellae) from the shared data. A model with wrap objects is timed a second time
with every path's wraps removed (the same paths and poses, "<model> (wraps removed)"), so that the
cost of wrapping per pair is measured on the same model as well as against gait2392. Poses are
uniform within 5-95% of each coordinate's range (seeded), locked coordinates at their defaults,
couplers applied.

Figures are medians over ``--repeats`` runs, per (muscle, spanned coordinate) pair and pose, in
wall time and in process CPU time (less sensitive to other jobs on a shared machine); the 1-minute
load average before and after is in ``machine``. No figure is asserted: ``targets`` says which are
met.

MuJoCo (``pip install mujoco``): the myoLegs model of MyoSuite's myo_sim
(``myo_sim/leg/myolegs.xml``) is found through ``--myolegs``, the ``MUSDISC_MYOLEGS`` environment
variable or ``~/.cache/musdisc/myo_sim/leg/myolegs.xml``, else it is the "myolegs" fragment of the
installed myo-sim package (``pip install myo-sim``); its mesh geometry is dropped on loading
(meshes do not enter tendon paths; bodies get unit inertias). Per pose: ``mj_kinematics``,
``mj_comPos``, ``mj_tendon`` (the tendon lengths and their Jacobian ``ten_J``, the moment arms up to
sign), called from Python; its pairs are the (tendon, dof) entries that are non-zero at some pose,
the root's free joint excluded. One thread. Skipped with a reason when mujoco or the model is
missing.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import importlib
import json
import os
import platform
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from musdisc.io import shared_data_dir
from musdisc.multibody.kinematics import KinematicModel

#: issue targets, us per (muscle, spanned coordinate) pair and pose
TARGET_ONE_THREAD_US = 0.045
TARGET_TWO_THREADS_US = 0.025
TARGET_WRAPPED_OVER_UNWRAPPED = 2.0
TARGET_OPENSIM_RATIO = 1000.0


def poses(km: KinematicModel, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = km.ranges[:, 0], km.ranges[:, 1]
    q = lo + (hi - lo) * rng.uniform(0.05, 0.95, (n, len(lo)))
    locked = [i for i, c in enumerate(km.model["coordinates"]) if c["locked"]]
    q[:, locked] = km.default_pose[locked]  # OpenSim does not move locked coordinates
    return np.asarray(km.core.couple(np.ascontiguousarray(q)))


def timed(f, repeats: int) -> dict:
    f()  # warm up
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        f()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"wall_s": statistics.median(wall), "cpu_s": statistics.median(cpu), "best_wall_s": min(wall)}


@contextlib.contextmanager
def stdout_to_stderr():
    """OpenSim's log goes to file descriptor 1: keep it out of the JSON."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def without_wraps(km: KinematicModel) -> KinematicModel:
    """The same model with every path's wraps removed (same bodies, coordinates, path points)."""
    model = copy.deepcopy(km.model)
    for m in model["muscles"]:
        m["wraps"] = []
    return KinematicModel(model, source=km.source)


def bench_musdisc(
    path: str, n_poses: int, repeats: int, km: KinematicModel | None = None, name: str | None = None
) -> tuple[dict, KinematicModel, np.ndarray, np.ndarray]:
    km = km or KinematicModel.from_osim(path)
    q = poses(km, n_poses)
    pairs = len(km.spanned_pairs.muscle)
    evals = pairs * n_poses
    out: dict = {
        "model": name or Path(path).name,
        "wrap_objects": sum(len(m.get("wraps", [])) for m in km.model["muscles"]),
        "couplers": len(km.model.get("couplers", [])),
        "muscles": len(km.muscle_names),
        "coordinates": len(km.coordinate_names),
        "muscle_coordinate_pairs": pairs,
        "poses": n_poses,
    }
    for threads in (1, 2):
        for kind in ("sparse", "dense"):
            f = km.spanned_moment_arms if kind == "sparse" else km.lengths_and_moment_arms
            t = timed(lambda f=f, n=threads: f(q, threads=n), repeats)
            out[f"{kind}_{threads}_thread{'s' if threads > 1 else ''}"] = {
                **t,
                "us_per_pair": 1e6 * t["wall_s"] / evals,
                "cpu_us_per_pair": 1e6 * t["cpu_s"] / evals,
            }
    _, dense = km.lengths_and_moment_arms(q)
    sp = km.spanned_moment_arms(q)
    out["sparse_equals_dense"] = bool(np.array_equal(sp.dense(len(km.coordinate_names)), dense))
    return out, km, q, dense


def bench_opensim(path: str, km: KinematicModel, q: np.ndarray, ma: np.ndarray, n: int) -> dict | None:
    try:
        import opensim as osim
    except ImportError:
        return None
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp, stdout_to_stderr():
        os.chdir(tmp)  # opensim.log
        try:
            model = osim.Model(path)
            state = model.initSystem()
            coords = model.getCoordinateSet()
            muscles = model.getMuscles()
            objs = [
                (muscles.get(k), km.muscle_index(muscles.get(k).getName())) for k in range(muscles.getSize())
            ]
            cobj = [coords.get(name) for name in km.coordinate_names]
            n_os, worst = 0, 0.0
            t0 = time.perf_counter()
            for p in range(n):
                for i, c in enumerate(cobj):
                    c.setValue(state, float(q[p, i]), False)
                model.realizePosition(state)
                for mu, m in objs:
                    for c in km.spanned(m):
                        r = mu.computeMomentArm(state, cobj[c])
                        worst = max(worst, abs(r - ma[p, m, c]))
                        n_os += 1
            t_os = time.perf_counter() - t0
        finally:
            os.chdir(cwd)
    return {
        "poses": n,
        "evaluations": n_os,
        "seconds": t_os,
        "us_per_pair": 1e6 * t_os / n_os,
        "max_abs_difference_m": worst,
    }


def myolegs_path(arg: str | None) -> Path | None:
    for cand in (arg, os.environ.get("MUSDISC_MYOLEGS"), "~/.cache/musdisc/myo_sim/leg/myolegs.xml"):
        if cand and Path(cand).expanduser().is_file():
            return Path(cand).expanduser()
    return None


def load_without_meshes(mujoco, xml: Path, np):
    """The model with its mesh assets and mesh geoms removed (includes resolved relative to their
    file), so that it compiles without the STL files; every body gets an explicit unit inertia in
    place of its meshes' (inertia does not enter kinematics); tendons, sites and wrap geoms stay."""
    return strip_meshes(mujoco, mujoco.MjSpec.from_file(str(xml))).compile()


def strip_meshes(mujoco, spec):
    for g in list(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(g)
    for m in list(spec.meshes):
        spec.delete(m)
    for b in spec.bodies:
        if b.name != "world":
            b.explicitinertial = True
            b.mass = 1.0
            b.inertia = [1e-3, 1e-3, 1e-3]
    return spec


def myolegs_model(mujoco, arg: str | None):
    """(compiled model, its name) or (None, why not): the myoLegs XML of --myolegs, MUSDISC_MYOLEGS
    or the cache, else the legs of the installed myo-sim package (``myo_sim``'s "myolegs"
    fragment: the 80 tendons without the torso scaffold)."""
    xml = myolegs_path(arg)
    if xml is not None:
        try:
            return load_without_meshes(mujoco, xml, np), xml.name
        except Exception as e:  # a model this benchmark cannot compile is a skipped peer, not a failure
            return None, f"{xml} did not compile without its meshes: {e}"
    try:
        myo_sim = importlib.import_module("myo_sim")  # optional: pip install myo-sim
    except ImportError:
        return None, (
            "myoLegs not found: pip install myo-sim, pass --myolegs, set MUSDISC_MYOLEGS or put "
            "MyoSuite's myo_sim at ~/.cache/musdisc/myo_sim"
        )
    try:
        spec = myo_sim.FRAGMENT_SPEC_BUILDERS["myolegs"]()
        return strip_meshes(mujoco, spec).compile(), f"myo-sim {myo_sim.__version__} myolegs"
    except Exception as e:  # an incompatible myo-sim is a skipped peer, not a failure
        return None, f"myo-sim's myolegs did not compile: {e}"


def bench_mujoco(arg: str | None, n_poses: int, repeats: int) -> dict:
    try:
        mujoco = importlib.import_module("mujoco")  # optional peer
    except ImportError:
        return {"skipped": "mujoco is not installed (pip install mujoco)"}
    model, name = myolegs_model(mujoco, arg)
    if model is None:
        return {"skipped": name}
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    qs = np.tile(model.qpos0, (n_poses, 1))
    for j in range(model.njnt):
        if model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            a = model.jnt_qposadr[j]
            lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-0.5, 0.5)
            qs[:, a] = lo + (hi - lo) * rng.uniform(0.05, 0.95, n_poses)
    spanned = np.zeros((model.ntendon, model.nv), dtype=bool)

    sparse = data.ten_J.size != model.ntendon * model.nv  # MuJoCo 3.x may store it by rows
    free = np.zeros(model.nv, dtype=bool)  # the root's free joint: not a spanned coordinate
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            free[model.jnt_dofadr[j] : model.jnt_dofadr[j] + 6] = True

    def dense_jacobian() -> np.ndarray:
        if not sparse:
            return data.ten_J.reshape(model.ntendon, model.nv).copy()
        out = np.zeros((model.ntendon, model.nv))
        st = model if hasattr(model, "ten_J_rowadr") else data  # where this version keeps the pattern
        for t in range(model.ntendon):
            a, n = st.ten_J_rowadr[t], st.ten_J_rownnz[t]
            out[t, st.ten_J_colind[a : a + n]] = data.ten_J[a : a + n]
        return out

    def run(record: bool = False):
        for p in range(n_poses):
            data.qpos[:] = qs[p]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_tendon(model, data)
            if record:
                spanned[:] |= (np.abs(dense_jacobian()) > 1e-12) & ~free

    run(record=True)
    pairs = int(spanned.sum())
    t = timed(run, repeats)
    return {
        "model": name,
        "mujoco_version": mujoco.__version__,
        "tendons": int(model.ntendon),
        "dofs": int(model.nv),
        "tendon_dof_pairs": pairs,
        "poses": n_poses,
        **t,
        "us_per_pair": 1e6 * t["wall_s"] / (pairs * n_poses),
        "cpu_us_per_pair": 1e6 * t["cpu_s"] / (pairs * n_poses),
        "threads": 1,
        "jacobian": "sparse" if sparse else "dense",
        "note": "per pose from Python: mj_kinematics, mj_comPos, mj_tendon; pairs without the root's "
        "free joint",
    }


def machine(load_before: tuple[float, float, float]) -> dict:
    """The machine and its load averages before (given) and after (now) a run, for the JSON."""
    return {
        "cpus": os.cpu_count(),
        "processor": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--opensim-poses", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--model", action="append", help="OpenSim model(s); default gait2392 and Rajagopal2016")
    ap.add_argument("--myolegs", help="MyoSuite myo_sim/leg/myolegs.xml (MuJoCo peer)")
    args = ap.parse_args(argv)
    shared = shared_data_dir()
    models = args.model or [
        str(shared / "gait2392" / "subject01_simbody.osim"),
        str(shared / "opensim_models" / "Rajagopal2016.osim"),
    ]
    load_before = os.getloadavg()
    out: dict = {"models": []}
    for path in models:
        if not Path(path).is_file():
            out["models"].append({"model": Path(path).name, "skipped": f"{path} not found"})
            continue
        res, km, q, dense = bench_musdisc(path, args.poses, args.repeats)
        res["opensim"] = bench_opensim(path, km, q, dense, args.opensim_poses)
        if res["opensim"]:
            os_us = res["opensim"]["us_per_pair"]
            res["opensim_ratio_2_threads"] = os_us / res["sparse_2_threads"]["us_per_pair"]
        out["models"].append(res)
        if res["wrap_objects"]:
            # the same model, paths and poses without the wraps: the cost of wrapping itself
            bare, _, q_bare, _ = bench_musdisc(
                path, args.poses, args.repeats, without_wraps(km), f"{res['model']} (wraps removed)"
            )
            bare["same_poses"] = bool(np.array_equal(q, q_bare))
            bare["wraps_removed_from"] = res["model"]
            out["models"].append(bare)
    out["mujoco"] = bench_mujoco(args.myolegs, args.poses, max(3, args.repeats // 3))
    done = [m for m in out["models"] if "skipped" not in m]
    targets: dict = {}
    unwrapped = [m for m in done if m["wrap_objects"] == 0 and "wraps_removed_from" not in m]
    wrapped = [m for m in done if m["wrap_objects"] > 0]
    for bare in (m for m in done if "wraps_removed_from" in m):
        m = next(w for w in wrapped if w["model"] == bare["wraps_removed_from"])
        for key in ("sparse_1_thread", "sparse_2_threads"):
            r = m[key]["cpu_us_per_pair"] / bare[key]["cpu_us_per_pair"]
            name = f"{m['model']} wrapped / wraps removed {key} (CPU)"
            targets[f"{name} <= {TARGET_WRAPPED_OVER_UNWRAPPED}"] = {
                "ratio": r,
                "met": r <= TARGET_WRAPPED_OVER_UNWRAPPED,
            }
    for m in unwrapped:
        if re.search("gait2392|subject01", m["model"]):
            limits = (("sparse_1_thread", TARGET_ONE_THREAD_US), ("sparse_2_threads", TARGET_TWO_THREADS_US))
            for key, lim in limits:
                targets[f"{m['model']} {key} <= {lim} us"] = {
                    "us_per_pair": m[key]["us_per_pair"],
                    "cpu_us_per_pair": m[key]["cpu_us_per_pair"],
                    "met_wall": m[key]["us_per_pair"] <= lim,
                }
    if unwrapped and wrapped:
        base = unwrapped[0]
        for m in wrapped:
            for key in ("sparse_1_thread", "sparse_2_threads"):
                r = m[key]["cpu_us_per_pair"] / base[key]["cpu_us_per_pair"]
                targets[f"{m['model']} / {base['model']} {key} (CPU) <= {TARGET_WRAPPED_OVER_UNWRAPPED}"] = {
                    "ratio": r,
                    "met": r <= TARGET_WRAPPED_OVER_UNWRAPPED,
                }
            if m.get("opensim_ratio_2_threads"):
                targets[f"{m['model']} OpenSim / musdisc >= {TARGET_OPENSIM_RATIO}"] = {
                    "ratio": m["opensim_ratio_2_threads"],
                    "met": m["opensim_ratio_2_threads"] >= TARGET_OPENSIM_RATIO,
                }
    mj = out["mujoco"]
    if "skipped" not in mj and unwrapped:
        for key in ("sparse_1_thread", "sparse_2_threads"):
            ours = unwrapped[0][key]["us_per_pair"]
            out[f"mujoco_over_{unwrapped[0]['model']}_{key}"] = mj["us_per_pair"] / ours
    out["targets"] = targets
    out["machine"] = machine(load_before)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
