"""What a convergence run wrote, read for the report: ``convergence.json`` and ``geometry.npz``
(:func:`load_run`), and the lookups into them that the figures and the tables share (poses,
schemes, judged moments, joint centres, bone meshes, the stored geometry of a muscle)."""

from __future__ import annotations

import json
import math
import re
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from musdisc.errors import MalformedFileError, MissingFileError
from musdisc.io.paths import is_file, note_read, read_text
from musdisc.report.layout import number

__all__ = [
    "SIDES",
    "about",
    "all_joint_centres",
    "bone_meshes",
    "joint_centres",
    "judged",
    "load_run",
    "muscle_geometry",
    "numbers",
    "others_label",
    "pose_names",
    "reference_pose",
    "rom_poses",
    "schemes",
    "several_poses",
    "single_line",
    "split_poses",
    "vector_norm",
]

SIDES = ("origin", "insertion")


def numbers(x: Any) -> np.ndarray:
    """A JSON list (with nulls) as a float array (NaN for null)."""
    if x is None:
        return np.zeros(0)
    return np.array([number(v) for v in x], dtype=float)


def vector_norm(v: Any) -> float:
    """The norm of a JSON vector; NaN when it is empty or has a null."""
    a = numbers(v)
    return float(np.linalg.norm(a)) if a.size and np.all(np.isfinite(a)) else math.nan


# -- loading -------------------------------------------------------------------------------------
def load_run(out_dir: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(convergence.json, the arrays of geometry.npz) of a run folder."""
    jpath = out_dir / "convergence.json"
    gpath = out_dir / "geometry.npz"
    for p in (jpath, gpath):
        if not is_file(p, "run folder's file"):
            raise MissingFileError(
                f"{p} does not exist; run the convergence study first "
                "(musdisc.discretise.convergence.run_dataset writes it)"
            )
    try:
        conv = json.loads(read_text(jpath, "run folder's file"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MalformedFileError(f"{jpath}: not valid JSON: {exc}") from exc
    if not isinstance(conv, dict) or not isinstance(conv.get("muscles"), list):
        raise MalformedFileError(f"{jpath}: no 'muscles' list at the top level")
    note_read(gpath, "run folder's file")  # an input of the run (musdisc.io.run_output.check_outputs)
    try:
        with np.load(gpath, allow_pickle=False) as z:
            geom = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:  # truncated, not a zip
        raise MalformedFileError(
            f"{gpath}: cannot be read as a .npz archive ({type(exc).__name__}: {exc}); rerun "
            "`musdisc convergence` to write it again"
        ) from exc
    return conv, geom


def muscle_geometry(geom: dict[str, np.ndarray], name: str) -> dict:
    """The arrays of one muscle: lines, points[side][k], fit[side][k][kind]."""
    prefix = f"muscle/{name}/"
    out: dict = {"points": {}, "fit": {}, "lines_large": None, "lines_reduced": None}
    for key, val in geom.items():
        if not key.startswith(prefix):
            continue
        rest = key[len(prefix):].split("/")
        if rest[0] in ("lines_large", "lines_reduced") and len(rest) == 1:
            out[rest[0]] = val
        elif rest[0] == "points" and len(rest) == 3:
            out["points"].setdefault(rest[1], {})[rest[2]] = val
        elif rest[0] == "fit" and len(rest) == 4:
            out["fit"].setdefault(rest[1], {}).setdefault(rest[2], {})[rest[3]] = val
    return out


def bone_meshes(geom: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, vertices, faces) of every triangle mesh stored in geometry.npz."""
    out = []
    for key in sorted(geom):
        m = re.fullmatch(r"mesh/(.+)/vertices", key)
        if m and f"mesh/{m.group(1)}/faces" in geom:
            v = np.asarray(geom[key], dtype=float)
            f = np.asarray(geom[f"mesh/{m.group(1)}/faces"], dtype=np.int64)
            if v.ndim == 2 and v.shape[1] == 3 and f.ndim == 2 and f.shape[1] == 3 and len(f):
                out.append((m.group(1), v, f))
    return out


# -- poses, schemes, judged moments ----------------------------------------------------------------
def reference_pose(muscle: dict) -> dict:
    """The muscle's reference pose (its first pose when none is called so)."""
    poses = muscle.get("poses") or []
    for p in poses:
        if p.get("pose") == "reference":
            return p
    if not poses:
        raise MalformedFileError(f"muscle {muscle.get('name')!r} has no poses")
    return poses[0]


def split_poses(muscle: dict) -> tuple[dict, list[dict]]:
    """(reference pose, the other poses: the extreme poses of a range-of-motion run)."""
    ref = reference_pose(muscle)
    return ref, [p for p in muscle.get("poses") or [] if p is not ref]


def rom_poses(muscle: dict, which: str) -> list[dict]:
    """The muscle's ``"reference"`` pose, its ``"others"`` or ``"all"`` of them, as a list."""
    ref, others = split_poses(muscle)
    return {"reference": [ref], "others": others, "all": [ref, *others]}[which]


def several_poses(conv: dict) -> bool:
    return any(len(m.get("poses") or []) > 1 for m in conv["muscles"])


def others_label(conv: dict) -> str:
    """What the poses other than the reference are called."""
    return "extreme poses" if (conv.get("settings") or {}).get("poses") == "rom" else "other poses"


def pose_names(conv: dict) -> list[str]:
    """Every pose of the run, in the order of the muscles' poses."""
    out: list[str] = []
    for m in conv["muscles"]:
        out += [str(p.get("pose", "")) for p in m.get("poses") or [] if p.get("pose") not in out]
    return out


def judged(pose: dict, side: str) -> bool:
    """Whether the moment at ``side`` (an attachment or ``centre@bone``) is judged in the pose."""
    return bool((pose.get("judged") or {}).get(side, False))


def schemes(conv: dict, muscle: dict) -> list[str]:
    """The sampling schemes stored for a muscle, in the settings' order."""
    listed = list(conv.get("settings", {}).get("schemes") or [])
    present: list[str] = []
    for p in muscle.get("poses") or []:
        for s in p.get("schemes") or {}:
            if s not in present:
                present.append(s)
    order = [s for s in listed if s in present] + [s for s in present if s not in listed]
    return order


def about(conv: dict) -> str:
    """'joint' when the moments and errors are about the joint centres, else 'centroid'."""
    return "joint" if (conv.get("settings") or {}).get("about") == "joint" else "centroid"


def single_line(muscle: dict) -> bool:
    """rank(A) = 1: every line has the same wrench, one line is exact (point-point muscles)."""
    return number(muscle.get("rank")) == 1


def joint_centres(muscle: dict) -> list[str]:
    """The joint centres the muscle's moments are stored about."""
    out: list[str] = []
    for p in muscle.get("poses") or []:
        for r in ((p.get("large") or {}).get("moments_about") or {}):
            if r not in out:
                out.append(r)
    return out


def all_joint_centres(conv: dict) -> list[str]:
    out: list[str] = []
    for m in conv["muscles"]:
        out += [c for c in joint_centres(m) if c not in out]
    return out
