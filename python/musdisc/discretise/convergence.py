"""Convergence of one muscle's discretisation: fits, density sweeps under both schemes,
converged densities, minimum lines, and the errors between the large (1 line/mm) and the
reduced (rank(A)) representations. :func:`musdisc.studies.chapter3.run_dataset` runs it on every
muscle of a dataset and writes the results.
"""

from __future__ import annotations

import math

import numpy as np

from musdisc.discretise.lines import SCHEMES, build
from musdisc.model import Dataset, Muscle

__all__ = ["DEFAULT_DENSITIES", "analyse_muscle", "rank_note"]

#: default density sweep, lines per mm of the longest attachment dimension
DEFAULT_DENSITIES = tuple(round(0.01 * k, 2) for k in range(1, 101))
MAX_MESH_FACES = 4000


def _vectors(y: np.ndarray, n: int, ref_names: list[str]) -> dict:
    return {
        "n": int(n),
        "force_N": y[0:3],
        "moment_origin_Nm": y[3:6],
        "force_insertion_N": y[6:9],
        "moment_insertion_Nm": y[9:12],
        "moments_about": {
            name: {
                "origin_bone_Nm": y[12 + 6 * r : 15 + 6 * r],
                "insertion_bone_Nm": y[15 + 6 * r : 18 + 6 * r],
            }
            for r, name in enumerate(ref_names)
        },
    }


def _slot_names(ref_names: list[str]) -> list[str]:
    names = ["origin", "insertion"]
    for r in ref_names:
        names += [f"{r}@origin_bone", f"{r}@insertion_bone"]
    return names


def _sweep(pc: dict) -> dict:
    y = np.asarray(pc["y"])
    yl = np.asarray(pc["y_large"])
    rel = np.asarray(pc["rel_err"], dtype=float)
    # the largest judged relative error per row (NaN: a reference moment that is not judged)
    rel_max = np.array([max([v for v in row if math.isfinite(v)], default=0.0) for row in rel])
    return {
        "density": pc["density"],
        "n": pc["n"],
        "moment_origin_norm_Nm": np.linalg.norm(y[:, 3:6], axis=1),
        "moment_insertion_norm_Nm": np.linalg.norm(y[:, 9:12], axis=1),
        "force_norm_N": np.linalg.norm(y[:, 0:3], axis=1),
        "err_moment_origin_Nm": np.linalg.norm(y[:, 3:6] - yl[3:6], axis=1),
        "err_moment_insertion_Nm": np.linalg.norm(y[:, 9:12] - yl[9:12], axis=1),
        "err_force_N": np.linalg.norm(y[:, 0:3] - yl[0:3], axis=1),
        "rel_err_max": rel_max,
    }


def rank_note(origin_shapes: list[str], insertion_shapes: list[str], rank: int, table1: dict | None) -> str:
    """Why the computed rank(A) is what it is, and how it compares with the chapter's Table 1."""
    one_point = (len(origin_shapes) == 1 and origin_shapes[0] == "point") or (
        len(insertion_shapes) == 1 and insertion_shapes[0] == "point"
    )
    parts = [f"rank(A) = {rank} (numerical, SVD)"]
    if one_point:
        parts.append(
            "every line passes through the point-like attachment, so the moments about that point "
            "vanish and the wrenches span at most the 3 force directions"
        )
    if all(s == "point" for s in origin_shapes + insertion_shapes):
        parts.append("point-point muscles are a single line")
    if table1 is not None:
        t = table1.get("min_lines")
        if t is not None and t != rank:
            parts.append(
                f"the chapter's Table 1 gives {t} for {table1.get('origin')} - "
                f"{table1.get('insertion')}; the chapter counts the degrees of freedom the muscle "
                "can influence from the attachment shapes, while rank(A) counts the independent "
                "wrenches the generated lines actually produce"
            )
        elif t == rank:
            parts.append("agrees with the chapter's Table 1")
    return "; ".join(parts) + "."


def _crossing(
    core, muscle: Muscle, scheme: str, pc: dict, bones, bone_poses, poses, p: int, routed=None
) -> dict:
    """The bone-crossing check of the large and reduced lines in pose ``p`` (``routed``: their
    routed paths, wrap arcs sampled)."""
    from musdisc.discretise.crossing import crossings, lines_in_pose, summary
    from musdisc.discretise.lines import via_bodies

    sides = ["origin", *via_bodies(muscle), "insertion"]
    if bone_poses is None:
        xs: list[np.ndarray | None] = [np.eye(4)] * len(bones)
    else:
        xs = [None if bp is None else np.asarray(bp)[p] for bp in bone_poses]
    out = {}
    for what in ("large", "reduced"):
        n = pc[f"n_{what}"]
        if routed is not None:
            lines = routed.sampled_lines(n, scheme, p)
        else:
            lines = lines_in_pose(core.lines(n, scheme), sides, None if poses is None else poses[p])
        out[what] = summary(crossings(lines, bones, xs, np.asarray(core.line_shares(n, scheme))))
    return out


def _fit_rows(muscle: Muscle, core) -> list[dict]:
    areas = {"origin": muscle.origins, "insertion": muscle.insertions, "via": muscle.vias}
    rows = []
    for f in core.fits:
        a = areas[f["side"]][f["index"]]
        rows.append(
            {
                "side": f["side"],
                "index": f["index"],
                "name": a.name,
                "source": a.source,
                "shape": f["shape"],
                "n_points": int(len(a.points)),
                "rms_mm": 1e3 * f["rms"],
                "max_residual_mm": 1e3 * f["max_residual"],
                "extents_mm": [1e3 * e for e in f["extents"]],
                "area_mm2": 1e6 * f["area"] if "area" in f else None,
                "arc_length_mm": 1e3 * f["arc_length"] if "arc_length" in f else None,
            }
        )
    return rows


def _reference_points(dataset: Dataset, muscle: Muscle) -> tuple[list[str], np.ndarray | None, list[str]]:
    names, pts, bodies = [], [], []
    ins_bodies = {a.body for a in muscle.insertions}
    for name, (body, p) in dataset.reference_points.items():
        names.append(name)
        pts.append(np.asarray(p, dtype=float))
        bodies.append("insertion" if body in ins_bodies else "origin")
    return names, (np.array(pts) if pts else None), bodies


def analyse_muscle(
    dataset: Dataset,
    muscle: Muscle,
    *,
    scheme: str = "equal-area",
    densities=DEFAULT_DENSITIES,
    tolerance: float = 0.05,
    large_density: float = 1.0,
    poses: np.ndarray | None = None,
    pose_names: list[str] | None = None,
    pose_info: list[dict] | None = None,
    refs: tuple[list[str], np.ndarray | None, list[str]] | None = None,
    about_refs: bool = False,
    table1: dict | None = None,
    bones: tuple | None = None,
    bone_poses: list[np.ndarray | None] | None = None,
    routed=None,
    routing: dict | None = None,
) -> tuple[dict, dict]:
    """Analyses one muscle under both schemes. Returns (JSON entry, geometry arrays).

    poses : (p, 4, 4) rigid transforms of the insertion side (default: the dataset's pose);
    refs : (names, (k, 3) points in metres, bodies 'origin'|'insertion') for extra moments
    (default: the dataset's reference points); about_refs : judge them instead of the centroids;
    bones : :class:`musdisc.discretise.crossing.Bone` meshes to check the large and reduced lines
    against in every pose (each pose entry gets ``crossing``), with ``bone_poses`` for each bone
    its (p, 4, 4) transforms into the poses or None where its motion is unknown (default: fixed);
    routed : the muscle's lines routed around bone in the same poses
    (:class:`musdisc.multibody.routed_effect.RoutedSweep`: its ``convergence`` replaces the
    straight sweep's and its paths the crossing check's; ``routing``, the fitted surfaces, goes
    into the entry).
    """
    core = build(muscle) if routed is None else routed.core
    force = muscle.max_force_N
    ref_names, ref_points, ref_bodies = refs if refs is not None else _reference_points(dataset, muscle)
    pose_names = pose_names or ["reference"]
    if poses is not None:
        poses = np.ascontiguousarray(poses, dtype=np.float64)
    dens = np.asarray(densities, dtype=np.float64)

    def sweep(s: str, **kw):
        if routed is not None:
            kw.pop("poses")
            return routed.convergence(force, **kw)
        return core.convergence(force, **kw)

    by_scheme = {
        s: sweep(
            s,
            poses=poses,
            refs=ref_points,
            ref_bodies=ref_bodies if ref_points is not None else None,
            densities=dens,
            large_density=large_density,
            tolerance=tolerance,
            scheme=s,
            about_refs=about_refs,
        )
        for s in SCHEMES
    }
    main = by_scheme[scheme]
    slot_names = _slot_names(ref_names)
    origin_shapes = [f["shape"] for f in core.fits if f["side"] == "origin"]
    insertion_shapes = [f["shape"] for f in core.fits if f["side"] == "insertion"]
    via_shapes = [f["shape"] for f in core.fits if f["side"] == "via"]
    poses_out = []
    for p, name in enumerate(pose_names):
        pc = main[p]
        e = pc["errors"]
        entry = {
            "pose": name,
            **(pose_info[p] if pose_info else {}),
            "n_large": pc["n_large"],
            "density_converged": pc["density_converged"],
            "n_converged": pc["n_converged"],
            "n_reduced": pc["n_reduced"],
            "rank": pc["rank"],
            "converged": pc["density_converged"] is not None,
            **e,
            "judged": dict(zip(slot_names, pc["judged"], strict=False)),
            "large": _vectors(np.asarray(pc["y_large"]), pc["n_large"], ref_names),
            "reduced": _vectors(np.asarray(pc["y_reduced"]), pc["n_reduced"], ref_names),
            "schemes": {},
        }
        if not about_refs and not pc["judged"][1]:
            entry["e_r_moment_insertion_pct"] = None
        if not about_refs and not pc["judged"][0]:
            entry["e_r_moment_origin_pct"] = None
        for s, res in by_scheme.items():
            q = res[p]
            entry["schemes"][s] = {
                "n_large": q["n_large"],
                "n_reduced": q["n_reduced"],
                "density_converged": q["density_converged"],
                "n_converged": q["n_converged"],
                "e_a_moment_Nm": q["errors"]["e_a_moment_Nm"],
                "e_r_moment_pct": q["errors"]["e_r_moment_pct"],
                "e_r_force_pct": q["errors"]["e_r_force_pct"],
                "sweep": _sweep(q),
            }
        if bones:
            entry["crossing"] = _crossing(core, muscle, scheme, pc, bones, bone_poses, poses, p, routed)
        poses_out.append(entry)
    ref0 = main[0]
    result = {
        "name": muscle.name,
        "origin_shapes": origin_shapes,
        "insertion_shapes": insertion_shapes,
        "via_shapes": via_shapes,
        "min_lines": ref0["n_reduced"],
        "rank": ref0["rank"],
        "longest_mm": 1e3 * core.longest,
        "pcsa_cm2": 1e4 * muscle.pcsa,
        "max_force_N": force,
        "sigma_N_per_cm2": muscle.sigma_Pa * 1e-4,
        "bundles": [list(b) for b in core.bundles],
        "fits": _fit_rows(muscle, core),
        "table1": table1,
        "rank_note": rank_note(origin_shapes, insertion_shapes, ref0["rank"], table1),
        "notes": muscle.notes,
        "routing": routing or {"routing": "straight"},
        "poses": poses_out,
    }
    geo = {
        f"muscle/{muscle.name}/lines_large": core.lines(ref0["n_large"], scheme),
        f"muscle/{muscle.name}/lines_reduced": core.lines(ref0["n_reduced"], scheme),
    }
    if routed is not None:  # the routed paths as digitised, where that is a pose of the model
        for what in ("large", "reduced"):
            drawn = routed.drawn_lines(ref0[f"n_{what}"], scheme)
            if drawn is not None:
                geo[f"muscle/{muscle.name}/lines_{what}"] = drawn
    areas = {"origin": muscle.origins, "insertion": muscle.insertions, "via": muscle.vias}
    for f in core.fits:
        side, k = f["side"], f["index"]
        geo[f"muscle/{muscle.name}/points/{side}/{k}"] = np.asarray(areas[side][k].points)
        base = f"muscle/{muscle.name}/fit/{side}/{k}"
        geo[f"{base}/centroid"] = np.asarray(f["centroid"])
        if "curve" in f:
            geo[f"{base}/curve"] = np.asarray(f["curve"])
        if "polygon" in f:
            geo[f"{base}/polygon"] = np.asarray(f["polygon"])
    return result, geo
