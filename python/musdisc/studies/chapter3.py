"""The Chapter 3 study of a dataset: every muscle's fits, density sweeps, converged densities,
minimum lines, and the errors between the large (1 line/mm) and the reduced (rank(A))
representations, at the reference pose or over the range of motion.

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
from typing import Any, overload

import numpy as np

from musdisc import __version__
from musdisc.discretise.convergence import DEFAULT_DENSITIES, analyse_muscle
from musdisc.discretise.crossing import END_MARGIN_M
from musdisc.discretise.lines import SCHEMES, named
from musdisc.io.atomic import write_text
from musdisc.io.run_output import run_output
from musdisc.model import Dataset
from musdisc.studies.thesis import table1_row

__all__ = ["MAX_MESH_FACES", "run_dataset"]

MAX_MESH_FACES = 4000


@overload
def _clean(x: dict) -> dict[str, Any]: ...
@overload
def _clean(x: object) -> object: ...
def _clean(x: object) -> object:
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


def _cluster(v: np.ndarray, f: np.ndarray, lo: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(cluster of each vertex in a grid of ``cell`` from ``lo``, the distinct faces between
    three different clusters)."""
    key = np.floor((v - lo) / cell).astype(np.int64)
    _, cluster = np.unique(key, axis=0, return_inverse=True)
    cluster = cluster.ravel()
    g = cluster[f]
    keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
    g = np.unique(np.sort(g[keep], axis=1), axis=0) if keep.any() else g[:0]
    return cluster, g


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
    cluster, g = _cluster(v, f, lo, cell)
    for _ in range(29):
        if len(g) <= max_faces:
            break
        cell *= 1.15
        cluster, g = _cluster(v, f, lo, cell)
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
    from musdisc.discretise.classification import agreement_summary, agreement_table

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


#: what the crossing columns count (convergence.json settings.crossing.definition)
CROSSING_DEFINITION = (
    "share of the muscle's force on lines that enter and leave a bone mesh away from their ends "
    "(two or more surface meetings beyond the end margins); touching: any meeting beyond the "
    "margins, which also counts lines ending inside a bone"
)


#: how Y is defined for routed lines (convergence.json settings.routing_definition)
ROUTED_Y_DEFINITION = (
    "each line's tension acts along every path segment between points on different bodies (tangent "
    "points belong to their wrap surface's body), as OpenSim applies a path's force: F_o, F_i along "
    "the first and last segments (to the first and from the last tangent or via point), the moments "
    "about the reference points of the net load on each bone (the wrap surface's body receives the "
    "resultant of its two tangent-point forces)"
)


def _routed(dataset: Dataset, link, m, bones, scheme: str, probe, rom, notes: list[str]) -> dict:
    """The analyse_muscle arguments of a routed muscle: its wrap surfaces fitted over the probe
    poses, the RoutedSweep over the study's poses (the ROM poses, or the model pose of the
    dataset as digitised), and the bone poses there."""
    from musdisc.discretise.crossing import bone_transforms
    from musdisc.multibody.routed_effect import RoutedSweep, reference_pose
    from musdisc.multibody.routing import route_muscle, routing_summary

    r = route_muscle(dataset, link, m, bones=bones, scheme=scheme, poses=probe)
    info = routing_summary(r)
    if not r.reroutes:
        info["notes"].append("no line crosses bone at any probe pose: the straight sweep is kept")
        return {"routing": info}
    from musdisc.errors import InputError

    try:
        q_ref = reference_pose(link, m)
    except InputError:
        if rom is None:
            raise
        q_ref = None  # the report draws the straight lines as digitised
        info["notes"].append("the dataset as digitised is no pose of the model: its straight lines are drawn")
    qs = np.array([p.q for p in rom]) if rom is not None else np.asarray(q_ref)[None]
    out: dict = {"routing": info, "routed": RoutedSweep(link, m, r, qs, q_reference=q_ref)}
    if rom is None and bones:
        out["bone_poses"] = bone_transforms(link, m, bones, qs, notes)
    return out


def _get(d: dict, *keys: str) -> object:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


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
    routing: str | None = None,
) -> dict:
    """Runs the Chapter 3 study on ``dataset`` and writes the results into ``out_dir``.

    poses : "reference" (the dataset as digitised) or "rom" (the model's default pose and the
    extreme poses of the chapter's Table 2, one coordinate at a time; needs [kinematics]);
    about : "centroid" (moments about the attachment centroids, as Chapter 3) or "joint"
    (about the centres of the joints the muscle spans, as Chapter 4; needs [kinematics]);
    routing : "straight" or "bone" (default: the manifest's ``[kinematics] routing``, else
    :func:`musdisc.multibody.routing.default_routing`: "bone" with bone meshes and a
    ``[kinematics] model``, else "straight"): with "bone" every muscle's lines are routed over
    wrap surfaces fitted to the bone meshes (:func:`musdisc.multibody.routing.route_muscle`) and
    the sweep, the minimum lines and the crossing check use the routed paths in every pose
    (:class:`musdisc.multibody.routed_effect.RoutedSweep`; muscles whose straight lines cross no
    bone keep the straight sweep). Returns the content of ``convergence.json``. Nothing is
    written unless every muscle succeeds; the run's files replace those of a previous run in
    ``out_dir`` all at once
    (:func:`musdisc.io.run_output.run_output`).
    """
    from musdisc.errors import InputError, ParameterError

    if scheme not in SCHEMES:
        raise ParameterError(f"scheme must be one of {', '.join(SCHEMES)}; got {scheme!r}")
    if poses not in ("reference", "rom"):
        raise ParameterError(f"poses must be 'reference' or 'rom'; got {poses!r}")
    if about not in ("centroid", "joint"):
        raise ParameterError(f"about must be 'centroid' or 'joint'; got {about!r}")
    from musdisc.multibody.routing import routing_of, routing_source

    source = routing_source(dataset, routing)
    if routing is None:
        routing = routing_of(dataset)
    if routing not in ("straight", "bone"):
        raise ParameterError(f'routing must be "straight" or "bone"; got {routing!r}')
    link = None
    if routing == "bone":
        from musdisc.multibody.rom import link_dataset

        if "model" not in dataset.kinematics:
            raise InputError(
                f'{dataset.source}: routing = "bone" needs [kinematics] model = "file.osim" (the wrap '
                "surfaces are fitted over the model's range of motion); use routing = \"straight\""
            )
        if not dataset.meshes:
            raise InputError(
                f'{dataset.source}: routing = "bone" needs bone meshes ([[bodies]] meshes = [...]) to route '
                'the lines around; use routing = "straight"'
            )
        link = link_dataset(dataset)
    if link is None and (poses == "rom" or about == "joint"):
        from musdisc.multibody.rom import link_dataset

        link = link_dataset(dataset)
        if link is None:
            raise InputError(
                f"{dataset.source}: --poses rom and --about joint need a [kinematics] table in the "
                "manifest linking the dataset's bodies to a kinematic model (see musdisc.multibody.rom)"
            )
    rom = link.poses() if (link is not None and poses == "rom") else None
    dens = DEFAULT_DENSITIES if densities is None else tuple(float(d) for d in densities)
    selected = [dataset.muscle(m) for m in muscles] if muscles else list(dataset.muscles)
    from tqdm.auto import tqdm

    from musdisc.discretise.crossing import bone_meshes, bone_transforms

    bones = bone_meshes(dataset) if dataset.meshes else ()
    crossing_notes: list[str] = []
    probe = None
    if routing == "bone":
        from musdisc.multibody.routing import probe_poses

        assert link is not None
        probe = probe_poses(link)
    entries, geometry = [], {}
    bar = tqdm(selected, desc="convergence", unit="muscle", disable=not progress, leave=False)
    for m in bar:
        bar.set_postfix_str(m.name)
        kw: dict = {}
        if rom is not None:
            assert link is not None  # rom comes from link
            kw["poses"] = link.transforms(m, np.array([p.q for p in rom]))
            kw["pose_names"] = [p.name for p in rom]
            kw["pose_info"] = [
                {"coordinate": p.coordinate, "value_deg": p.value_deg, "note": p.note} for p in rom
            ]
        if about == "joint":
            assert link is not None  # checked above: about == "joint" needs the link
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
        if bones and rom is not None:
            assert link is not None
            kw["bone_poses"] = bone_transforms(link, m, bones, np.array([p.q for p in rom]), crossing_notes)
        if probe is not None:
            assert link is not None
            kw.update(_routed(dataset, link, m, bones, scheme, probe, rom, crossing_notes))
        with named(m):  # a zero-length line names the muscle, its areas and their files
            entry, geo = analyse_muscle(
                dataset, m, scheme=scheme, densities=dens, tolerance=tolerance,
                large_density=large_density, table1=table1_row(m.name), bones=bones, **kw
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
            "routing": routing,
            # where it came from: "argument" (--routing), "manifest" ([kinematics] routing) or
            # "default" (routing.default_routing: bone meshes and a [kinematics] model, or not)
            "routing_source": source,
            "routing_definition": ROUTED_Y_DEFINITION if routing == "bone" else None,
            "crossing": {
                "bones": [b.name for b in bones],
                "end_margin_mm": 1e3 * END_MARGIN_M,
                "definition": CROSSING_DEFINITION,
                "notes": crossing_notes,
            },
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
                    "crossing_large_pct": _get(p, "crossing", "large", "pct"),
                    "crossing_reduced_pct": _get(p, "crossing", "reduced", "pct"),
                    "touching_large_pct": _get(p, "crossing", "large", "touch_pct"),
                    "routing": "bone" if e["routing"].get("surfaces") else "straight",
                }
            )
            for s, q in p["schemes"].items():
                sw = q["sweep"]
                for k in range(len(sw["density"])):
                    sweep_rows.append(
                        {"muscle": e["name"], "pose": p["pose"], "scheme": s}
                        | {key: sw[key][k] for key in sw}
                    )
    # the whole run is written into a folder beside out_dir and swapped in at the end
    with run_output(out_dir) as out:
        with open(out / "geometry.npz", "wb") as fh:
            np.savez_compressed(fh, **geometry)
        write_text(out / "muscles.csv", _csv(muscle_rows))
        write_text(out / "sweep.csv", _csv(sweep_rows))
        write_text(out / "convergence.json", json.dumps(result, indent=1))
    return result
