"""The Chapter 3 study of a dataset: fits, density sweeps, converged densities, minimum lines,
and the errors between the large (1 line/mm) and the reduced (rank(A)) representations.

:func:`run_dataset` computes everything in memory first and only then writes, each file
atomically, ``convergence.json``, ``muscles.csv``, ``sweep.csv`` and ``geometry.npz`` (lines,
points, fitted shapes and decimated meshes for the report).
"""

from __future__ import annotations

import csv
import io
import json
import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from musdisc import __version__
from musdisc.atomic import atomic_path, write_text
from musdisc.dataset import Dataset, Muscle
from musdisc.lines import SCHEMES, build

__all__ = ["DEFAULT_DENSITIES", "analyse_muscle", "rank_note", "run_dataset"]

#: default density sweep, lines per mm of the longest attachment dimension
DEFAULT_DENSITIES = tuple(round(0.01 * k, 2) for k in range(1, 101))
MAX_MESH_FACES = 4000


def _clean(x):
    """JSON-safe: numpy to lists, NaN/inf to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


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


def _table1(name: str) -> dict | None:
    try:
        from musdisc.thesis import table1_row
    except ImportError:  # pragma: no cover - thesis data is part of the package
        return None
    return table1_row(name)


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
) -> tuple[dict, dict]:
    """Analyses one muscle under both schemes. Returns (JSON entry, geometry arrays).

    poses : (p, 4, 4) rigid transforms of the insertion side (default: the dataset's pose);
    refs : (names, (k, 3) points in metres, bodies 'origin'|'insertion') for extra moments
    (default: the dataset's reference points); about_refs : judge them instead of the centroids.
    """
    core = build(muscle)
    force = muscle.max_force_n
    ref_names, refs, ref_bodies = refs if refs is not None else _reference_points(dataset, muscle)
    pose_names = pose_names or ["reference"]
    if poses is not None:
        poses = np.ascontiguousarray(poses, dtype=np.float64)
    dens = np.asarray(densities, dtype=np.float64)
    by_scheme = {
        s: core.convergence(
            force,
            poses=poses,
            refs=refs,
            ref_bodies=ref_bodies if refs is not None else None,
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
    table1 = _table1(muscle.name)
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
        "sigma_N_per_cm2": muscle.sigma_pa * 1e-4,
        "bundles": [list(b) for b in core.bundles],
        "fits": _fit_rows(muscle, core),
        "table1": table1,
        "rank_note": rank_note(origin_shapes, insertion_shapes, ref0["rank"], table1),
        "notes": muscle.notes,
        "poses": poses_out,
    }
    geo = {
        f"muscle/{muscle.name}/lines_large": core.lines(ref0["n_large"], scheme),
        f"muscle/{muscle.name}/lines_reduced": core.lines(ref0["n_reduced"], scheme),
    }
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


def _decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MAX_MESH_FACES):
    """Vertex clustering: merge the vertices in each cell of a grid, drop collapsed faces; the
    grid is coarsened until at most ``max_faces`` remain. Keeps the surface closed-looking for
    drawing (a figure, not a mesh for computation)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) <= max_faces:
        used, inv = np.unique(f.ravel(), return_inverse=True)
        return v[used], inv.reshape(f.shape)
    lo = v.min(axis=0)
    cell = np.linalg.norm(v.max(axis=0) - lo) / np.sqrt(max_faces)
    for _ in range(30):
        key = np.floor((v - lo) / cell).astype(np.int64)
        _, cluster = np.unique(key, axis=0, return_inverse=True)
        cluster = cluster.ravel()
        g = cluster[f]
        keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
        g = np.unique(np.sort(g[keep], axis=1), axis=0) if keep.any() else g[:0]
        if len(g) <= max_faces:
            break
        cell *= 1.15
    counts = np.bincount(cluster, minlength=cluster.max() + 1).astype(np.float64)
    centres = np.zeros((len(counts), 3))
    np.add.at(centres, cluster, v)
    centres /= np.maximum(counts, 1)[:, None]
    used, inv = np.unique(g.ravel(), return_inverse=True)
    return centres[used], inv.reshape(g.shape)


def _agreement(dataset: Dataset) -> dict | None:
    """The automatic shapes against the authors' own labels, for datasets that have them (TLEM
    2.0 Table 1)."""
    from musdisc.io.tlem import is_tlem_folder, read_tlem

    folder = dataset.kinematics.get("tlem") or dataset.source
    if not folder or not is_tlem_folder(folder):
        import os

        cand = os.path.join(str(folder), "..") if folder else None
        if not (cand and is_tlem_folder(cand)):
            return None
        folder = cand
    from musdisc.classification import agreement_summary, agreement_table

    rows = agreement_table(dataset, read_tlem(folder))
    return {
        "labels": "TLEM 2.0 Table 1 (Carbone et al. 2015)",
        "rows": rows,
        "summary": agreement_summary(rows),
    }


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def run_dataset(
    dataset: Dataset,
    out_dir: str | Path,
    *,
    scheme: str = "equal-area",
    densities=None,
    tolerance: float = 0.05,
    large_density: float = 1.0,
    muscles: list[str] | None = None,
    progress: bool = False,
    poses: str = "reference",
    about: str = "centroid",
) -> dict:
    """Runs the Chapter 3 study on ``dataset`` and writes the results into ``out_dir``.

    poses : "reference" (the dataset as digitised) or "rom" (the model's default pose and the
    extreme poses of the chapter's Table 2, one coordinate at a time; needs [kinematics]);
    about : "centroid" (moments about the attachment centroids, as Chapter 3) or "joint"
    (about the centres of the joints the muscle spans, as Chapter 4; needs [kinematics]).
    Returns the content of ``convergence.json``. Nothing is written unless every muscle succeeds.
    """
    from musdisc.errors import InputError, ParameterError

    if scheme not in SCHEMES:
        raise ParameterError(f"scheme must be one of {', '.join(SCHEMES)}; got {scheme!r}")
    if poses not in ("reference", "rom"):
        raise ParameterError(f"poses must be 'reference' or 'rom'; got {poses!r}")
    if about not in ("centroid", "joint"):
        raise ParameterError(f"about must be 'centroid' or 'joint'; got {about!r}")
    link = None
    if poses == "rom" or about == "joint":
        from musdisc.rom import link_dataset

        link = link_dataset(dataset)
        if link is None:
            raise InputError(
                f"{dataset.source}: --poses rom and --about joint need a [kinematics] table in the "
                "manifest linking the dataset's bodies to a kinematic model (see musdisc.rom)"
            )
    rom = link.poses() if (link is not None and poses == "rom") else None
    dens = DEFAULT_DENSITIES if densities is None else tuple(float(d) for d in densities)
    selected = [dataset.muscle(m) for m in muscles] if muscles else list(dataset.muscles)
    from tqdm.auto import tqdm

    entries, geometry = [], {}
    bar = tqdm(selected, desc="convergence", unit="muscle", disable=not progress, leave=False)
    for m in bar:
        bar.set_postfix_str(m.name)
        kw: dict = {}
        if rom is not None:
            kw["poses"] = link.transforms(m, np.array([p.q for p in rom]))
            kw["pose_names"] = [p.name for p in rom]
            kw["pose_info"] = [
                {"coordinate": p.coordinate, "value_deg": p.value_deg, "note": p.note} for p in rom
            ]
        if about == "joint":
            centres = link.joint_centres(m)
            if not centres:
                raise InputError(
                    f"muscle {m.name!r} spans no joint of the kinematic model between its origin and "
                    "insertion bodies; use --about centroid"
                )
            kw["refs"] = (
                [c.name for c in centres],
                np.array([c.point for c in centres]),
                [c.side for c in centres],
            )
            kw["about_refs"] = True
        entry, geo = analyse_muscle(
            dataset, m, scheme=scheme, densities=dens, tolerance=tolerance, large_density=large_density, **kw
        )
        entries.append(entry)
        geometry.update(geo)
    for mesh in dataset.meshes:
        v, f = _decimate(mesh.vertices, mesh.faces)
        geometry[f"mesh/{mesh.name}/vertices"] = v
        geometry[f"mesh/{mesh.name}/faces"] = f
    result = {
        "musdisc_version": __version__,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "dataset": {
            "name": dataset.name,
            "source": str(dataset.source),
            "provenance": dataset.provenance,
            "licence": dataset.licence,
            "synthetic": bool(dataset.synthetic),
        },
        "settings": {
            "scheme": scheme,
            "schemes": list(SCHEMES),
            "tolerance": tolerance,
            "densities_per_mm": list(dens),
            "large_density_per_mm": large_density,
            "rank_rtol": 1e-8,
            "poses": poses,
            "about": about,
            "kinematic_model": link.km.source if link is not None else None,
            "kinematics_notes": list(link.notes) if link is not None else [],
        },
        "reference_points": {
            name: {"body": body, "point_m": np.asarray(p)}
            for name, (body, p) in dataset.reference_points.items()
        },
        "muscles": entries,
    }
    if dataset.expected:
        result["expected"] = dataset.expected
    agreement = _agreement(dataset)
    if agreement is not None:
        result["classification_agreement"] = agreement
    result = _clean(result)
    muscle_rows, sweep_rows = [], []
    for e in result["muscles"]:
        for p in e["poses"]:
            muscle_rows.append(
                {
                    "muscle": e["name"],
                    "pose": p["pose"],
                    "origin_shapes": " ".join(e["origin_shapes"]),
                    "insertion_shapes": " ".join(e["insertion_shapes"]),
                    "rank": e["rank"],
                    "min_lines": e["min_lines"],
                    "longest_mm": e["longest_mm"],
                    "n_large": p["n_large"],
                    "density_converged_per_mm": p["density_converged"],
                    "n_converged": p["n_converged"],
                    "n_reduced": p["n_reduced"],
                    "e_a_moment_Nm": p["e_a_moment_Nm"],
                    "e_r_moment_pct": p["e_r_moment_pct"],
                    "e_r_force_pct": p["e_r_force_pct"],
                }
            )
            for s, q in p["schemes"].items():
                sw = q["sweep"]
                for k in range(len(sw["density"])):
                    sweep_rows.append(
                        {"muscle": e["name"], "pose": p["pose"], "scheme": s}
                        | {key: sw[key][k] for key in sw}
                    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "geometry.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **geometry)
    write_text(out / "muscles.csv", _csv(muscle_rows))
    write_text(out / "sweep.csv", _csv(sweep_rows))
    write_text(out / "convergence.json", json.dumps(result, indent=1))
    return result
