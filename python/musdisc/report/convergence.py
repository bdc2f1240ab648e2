"""HTML report of a convergence run: tables and figures after Chapter 3 of the thesis.

:func:`write_report` reads ``out_dir/convergence.json`` and ``out_dir/geometry.npz`` (written by
:func:`musdisc.discretise.convergence.run_dataset`) and writes ``out_dir/report.html`` and PNG figures in
``out_dir/figures/``:

* the attachment shapes and minimum numbers of lines next to the chapter's Table 1;
* the quality of the fits of the attachment areas;
* Fig. 3 analogues: ||M_n||, ||M_large - M_n|| and the force vs line density, both schemes;
* the comparison of the two sampling schemes;
* a Fig. 4 analogue: ||M_large||, ||M_reduced|| and e_a per muscle and attachment, in the
  reference pose;
* the large-vs-reduced errors per muscle and pose, with the force errors checked against the
  chapter's e_r,f < 1%;
* with several poses (``--poses rom``), a range-of-motion section: Fig. 5 and Fig. 6 analogues
  (moments and absolute errors in the extreme poses next to the reference pose), the converged
  densities and the relative moment errors over muscles and poses next to the chapter's
  numbers, the poses (Table 2 values, clipping) and min/mean/max per muscle over the poses;
* with ``classification_agreement`` (TLEM 2.0), the automatic shapes against the expert labels;
* with ``settings.about == "joint"``, moments and errors about the joint centres (Chapter 4
  style) instead of the attachment centroids, said in the header and in "How to read this".
* Fig. 2 analogues: the fitted areas, the attachment points and the lines on the bones.

Nothing is left half-written: the figures are drawn into a temporary folder and the page into a
temporary file, and both are moved into place only when everything has been drawn.
"""

from __future__ import annotations

import contextlib
import html
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from musdisc import __version__  # noqa: E402
from musdisc.errors import MalformedFileError, MissingFileError  # noqa: E402
from musdisc.studies import thesis  # noqa: E402

__all__ = ["write_report"]

#: Line styles of the sampling schemes in the convergence figures.
SCHEME_STYLE = {"strips": "--", "equal-area": "-"}
#: At most this many large lines are drawn in a 3-D figure.
MAX_LARGE_LINES_DRAWN = 60
#: At most this many mesh faces are drawn in a 3-D figure.
MAX_MESH_FACES = 4000
#: Bars per Fig. 4 page.
FIG4_GROUPS_PER_PAGE = 30
#: Muscle-attachment groups per Fig. 5 / Fig. 6 page.
ROM_GROUPS_PER_PAGE = 20
#: A muscle counts as broad when it has a plane attachment or when its longest attachment
#: dimension (``longest_mm``) is above this, millimetres.
BROAD_LONGEST_MM = 60.0
DPI = 110
_SIDE_COLOR = {"origin": "#c0392b", "insertion": "#2c6fbb", "via": "#2e8b57"}
_ATT_COLOR = {"origin": "C0", "insertion": "C1"}
_FIGURE_PREFIXES = ("fig2_", "fig3_", "fig4_", "fig5_", "fig6_")
SIDES = ("origin", "insertion")


# -- small helpers -----------------------------------------------------------------------------
def _f(x: Any) -> float:
    """A JSON number (or null) as a float (NaN for null)."""
    if x is None:
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _arr(x: Any) -> np.ndarray:
    """A JSON list (with nulls) as a float array (NaN for null)."""
    if x is None:
        return np.zeros(0)
    return np.array([_f(v) for v in x], dtype=float)


def _norm(v: Any) -> float:
    a = _arr(v)
    return float(np.linalg.norm(a)) if a.size and np.all(np.isfinite(a)) else math.nan


def _fmt(x: Any, sig: int = 3) -> str:
    """A number for a table, to `sig` significant digits; a dash when missing."""
    v = _f(x)
    if not math.isfinite(v):
        return "&ndash;"
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1e6 or a < 1e-3:
        return f"{v:.{sig - 1}e}"
    if a >= 10**sig:
        return f"{v:.0f}"
    return f"{v:.{sig}g}"


def _int(x: Any) -> str:
    v = _f(x)
    return str(int(v)) if math.isfinite(v) else "&ndash;"


def _e(s: Any) -> str:
    return html.escape(str(s), quote=True)


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")
    return s[:60] or "muscle"


def _stats(values: list[float]) -> tuple[float, float, float, float, int]:
    """(mean, sd, min, max, count) of the finite values (NaNs when there are none)."""
    a = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return (math.nan, math.nan, math.nan, math.nan, 0)
    sd = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return (float(a.mean()), sd, float(a.min()), float(a.max()), int(a.size))


def _shape_label(shape: str) -> str:
    return thesis.SHAPE_LABELS.get(shape, shape)


def _shapes_label(shapes: list[str]) -> str:
    return " + ".join(_shape_label(s) for s in shapes) if shapes else "&ndash;"


def _reference_pose(muscle: dict) -> dict:
    poses = muscle.get("poses") or []
    for p in poses:
        if p.get("pose") == "reference":
            return p
    if not poses:
        raise MalformedFileError(f"muscle {muscle.get('name')!r} has no poses")
    return poses[0]


def _judged(pose: dict, side: str) -> bool:
    return bool((pose.get("judged") or {}).get(side, False))


def _schemes(conv: dict, muscle: dict) -> list[str]:
    listed = list(conv.get("settings", {}).get("schemes") or [])
    present: list[str] = []
    for p in muscle.get("poses") or []:
        for s in p.get("schemes") or {}:
            if s not in present:
                present.append(s)
    order = [s for s in listed if s in present] + [s for s in present if s not in listed]
    return order


@contextlib.contextmanager
def _figure(**kwargs: Any) -> Iterator[plt.Figure]:
    """A new figure, closed on leaving the block, also when drawing fails."""
    fig = plt.figure(**kwargs)
    try:
        yield fig
    finally:
        plt.close(fig)


def _save(fig: plt.Figure, path: Path) -> None:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")


# -- loading -------------------------------------------------------------------------------------
def _load(out_dir: Path) -> tuple[dict, dict[str, np.ndarray]]:
    jpath = out_dir / "convergence.json"
    gpath = out_dir / "geometry.npz"
    for p in (jpath, gpath):
        if not p.is_file():
            raise MissingFileError(
                f"{p} does not exist; run the convergence study first "
                "(musdisc.discretise.convergence.run_dataset writes it)"
            )
    try:
        conv = json.loads(jpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MalformedFileError(f"{jpath}: not valid JSON: {exc}") from exc
    if not isinstance(conv, dict) or not isinstance(conv.get("muscles"), list):
        raise MalformedFileError(f"{jpath}: no 'muscles' list at the top level")
    try:
        with np.load(gpath, allow_pickle=False) as z:
            geom = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError) as exc:
        raise MalformedFileError(f"{gpath}: cannot be read as a .npz archive: {exc}") from exc
    return conv, geom


def _muscle_geometry(geom: dict[str, np.ndarray], name: str) -> dict:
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


def _meshes(geom: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    out = []
    for key in sorted(geom):
        m = re.fullmatch(r"mesh/(.+)/vertices", key)
        if m and f"mesh/{m.group(1)}/faces" in geom:
            v = np.asarray(geom[key], dtype=float)
            f = np.asarray(geom[f"mesh/{m.group(1)}/faces"], dtype=np.int64)
            if v.ndim == 2 and v.shape[1] == 3 and f.ndim == 2 and f.shape[1] == 3 and len(f):
                out.append((m.group(1), v, f))
    return out


# -- Fig. 3 analogue: convergence --------------------------------------------------------------
def _fig3(conv: dict, muscle: dict, path: Path) -> None:
    with _figure(figsize=(12.5, 8.6)) as fig:
        _draw_fig3(fig, conv, muscle)
        _save(fig, path)


def _draw_fig3(fig: plt.Figure, conv: dict, muscle: dict) -> None:
    pose = _reference_pose(muscle)
    tol = _f(conv.get("settings", {}).get("tolerance", 0.05))
    main = conv.get("settings", {}).get("scheme", "equal-area")
    schemes = _schemes(conv, muscle)
    (ax_m, ax_e), (ax_r, ax_f) = fig.subplots(2, 2)
    large = pose.get("large") or {}
    m_large = {
        "origin": _norm(large.get("moment_origin_Nm")),
        "insertion": _norm(large.get("moment_insertion_Nm")),
    }
    sides = [s for s in ("origin", "insertion") if _judged(pose, s)]
    all_d: list[float] = []
    for scheme in schemes:
        sp = pose["schemes"][scheme]
        sw = sp.get("sweep") or {}
        d = _arr(sw.get("density"))
        if d.size == 0:
            continue
        all_d += [float(d.min()), float(d.max())]
        ls = SCHEME_STYLE.get(scheme, ":")
        for side in sides:
            c = _ATT_COLOR[side]
            ax_m.plot(d, _arr(sw.get(f"moment_{side}_norm_Nm")), ls=ls, color=c, lw=1.4,
                      label=f"||M_n|| {side} ({scheme})")
            ax_e.plot(d, _arr(sw.get(f"err_moment_{side}_Nm")), ls=ls, color=c, lw=1.4,
                      label=f"||M_large - M_n|| {side} ({scheme})")
        rel = 100.0 * _arr(sw.get("rel_err_max"))
        rel = np.where(rel > 0, rel, np.nan)
        ax_r.plot(d, rel, ls=ls, color="k", lw=1.4, label=f"max relative error ({scheme})")
        ax_f.plot(d, _arr(sw.get("force_norm_N")), ls=ls, color="C2", lw=1.4,
                  label=f"||F_n|| ({scheme})")
        dc = _f(sp.get("density_converged"))
        for ax in (ax_m, ax_e, ax_r, ax_f):
            if math.isfinite(dc):
                ax.axvline(dc, color="0.35", ls=ls, lw=0.9)
        if math.isfinite(dc):
            ax_r.plot([], [], color="0.35", ls=ls, lw=0.9,
                      label=f"converged ({scheme}): {dc:.2f}/mm, n={_int(sp.get('n_converged'))}")
        else:
            ax_r.plot([], [], color="0.35", ls=ls, lw=0.9, label=f"not converged ({scheme})")
    # tolerance bands
    for side in sides:
        ml = m_large[side]
        if math.isfinite(ml):
            ax_m.axhspan(ml * (1 - tol), ml * (1 + tol), color=_ATT_COLOR[side], alpha=0.12,
                         label=f"||M_large|| {side} ({main}) +/- {100 * tol:.0f}%")
            ax_e.axhline(tol * ml, color=_ATT_COLOR[side], lw=0.9, ls=":",
                         label=f"tolerance {100 * tol:.0f}% of ||M_large|| {side}")
    ax_r.axhline(100 * tol, color="C3", lw=1.0, ls=":", label=f"tolerance {100 * tol:.0f}%")
    # force error on a twin axis
    ax_fe = ax_f.twinx()
    for scheme in schemes:
        sw = pose["schemes"][scheme].get("sweep") or {}
        d = _arr(sw.get("density"))
        if d.size:
            ax_fe.plot(d, _arr(sw.get("err_force_N")), ls=SCHEME_STYLE.get(scheme, ":"),
                       color="C4", lw=1.2, label=f"||F_large - F_n|| ({scheme})")
    ax_fe.set_ylabel("force error ||F_large - F_n|| (N)", color="C4")
    if not sides:
        for ax in (ax_m, ax_e):
            ax.text(0.5, 0.5, "no moment judged: the moments about both attachment\n"
                    "centroids are negligible (point attachments)",
                    ha="center", va="center", transform=ax.transAxes, fontsize=9)
    ax_m.set_ylabel("moment norm ||M_n|| (N m)")
    ax_e.set_ylabel("moment error ||M_large - M_n|| (N m)")
    ax_r.set_ylabel("max relative moment error (%)")
    ax_f.set_ylabel("force norm ||F_n|| (N)", color="C2")
    finite_rel = [
        v
        for s in schemes
        for v in 100.0 * _arr((pose["schemes"][s].get("sweep") or {}).get("rel_err_max"))
        if math.isfinite(v) and v > 0
    ]
    if finite_rel:
        ax_r.set_yscale("log")
    titles = ("(a) moments", "(b) moment errors", "(c) convergence criterion", "(d) force")
    for ax, t in zip((ax_m, ax_e, ax_r, ax_f), titles, strict=True):
        ax.set_xlabel("line density (lines/mm)")
        ax.set_title(t, fontsize=10, loc="left")
        ax.grid(alpha=0.3)
        if len(all_d) and max(all_d) > min(all_d):
            ax.set_xlim(0, max(all_d) * 1.02)
    for ax in (ax_m, ax_e, ax_r):
        h, lab = ax.get_legend_handles_labels()
        if h:
            ax.legend(h, lab, fontsize=7, loc="best")
    h1, l1 = ax_f.get_legend_handles_labels()
    h2, l2 = ax_fe.get_legend_handles_labels()
    if h1 or h2:
        ax_f.legend(h1 + h2, l1 + l2, fontsize=7, loc="center right")
    fig.suptitle(
        f"{muscle['name']}: convergence in the {pose.get('pose', 'reference')} pose "
        "(strips dashed, equal-area solid)",
        fontsize=11,
    )
    fig.subplots_adjust(hspace=0.32, wspace=0.32)


# -- moments per attachment (centroid) or per joint centre ---------------------------------------
def _about(conv: dict) -> str:
    """'joint' when the moments and errors are about the joint centres, else 'centroid'."""
    return "joint" if (conv.get("settings") or {}).get("about") == "joint" else "centroid"


def _split_poses(muscle: dict) -> tuple[dict, list[dict]]:
    """(reference pose, the other poses: the extreme poses of a range-of-motion run)."""
    ref = _reference_pose(muscle)
    return ref, [p for p in muscle.get("poses") or [] if p is not ref]


def _several_poses(conv: dict) -> bool:
    return any(len(m.get("poses") or []) > 1 for m in conv["muscles"])


def _others_label(conv: dict) -> str:
    """What the poses other than the reference are called."""
    return "extreme poses" if (conv.get("settings") or {}).get("poses") == "rom" else "other poses"


def _slot_key(slot: tuple) -> str:
    return slot[1] if slot[0] == "centroid" else f"{slot[1]}@{slot[2]}"


def _slot_vector(pose: dict, which: str, slot: tuple) -> np.ndarray:
    """The moment vector (N m) of the large or reduced representation at a slot:
    ("centroid", side) or ("joint", centre, "origin_bone" | "insertion_bone")."""
    v = pose.get(which) or {}
    if slot[0] == "centroid":
        return _arr(v.get(f"moment_{slot[1]}_Nm"))
    return _arr(((v.get("moments_about") or {}).get(slot[1]) or {}).get(f"{slot[2]}_Nm"))


def _slot_values(pose: dict, slot: tuple) -> tuple[float, float, float]:
    """(||M_large||, ||M_reduced||, e_a = ||M_large - M_reduced||) at a slot; NaNs when the slot
    is not judged in this pose."""
    if not _judged(pose, _slot_key(slot)):
        return (math.nan, math.nan, math.nan)
    a, b = _slot_vector(pose, "large", slot), _slot_vector(pose, "reduced", slot)
    la, lb = _norm(a), _norm(b)
    ea = _norm(a - b) if a.shape == b.shape else math.nan
    return (la, lb, ea)


def _joint_centres(muscle: dict) -> list[str]:
    out: list[str] = []
    for p in muscle.get("poses") or []:
        for r in ((p.get("large") or {}).get("moments_about") or {}):
            if r not in out:
                out.append(r)
    return out


def _same_both_bones(poses: list[dict], centre: str) -> bool:
    """True when the moments about a joint centre on the origin and on the insertion bone have
    the same norms and errors in every pose (straight lines: equal and opposite)."""
    for p in poses:
        o = _slot_values(p, ("joint", centre, "origin_bone"))
        i = _slot_values(p, ("joint", centre, "insertion_bone"))
        for a, b in zip(o, i, strict=True):
            if math.isfinite(a) != math.isfinite(b):
                return False
            if math.isfinite(a) and abs(a - b) > 1e-6 * max(abs(a), abs(b), 1e-9):
                return False
    return True


def _muscle_slots(conv: dict, muscle: dict) -> list[tuple[str, tuple]]:
    """(tag, slot) of every moment of a muscle that is judged in some pose: the origin (O) and
    insertion (I) centroids, or with about=joint each joint centre (one group when both bones
    carry the same moment about it, else one per bone)."""
    poses = muscle.get("poses") or []
    if _about(conv) == "centroid":
        return [
            (tag, ("centroid", side))
            for side, tag in (("origin", "O"), ("insertion", "I"))
            if any(_judged(p, side) for p in poses)
        ]
    out: list[tuple[str, tuple]] = []
    for c in _joint_centres(muscle):
        bones = [b for b in ("origin_bone", "insertion_bone")
                 if any(_judged(p, f"{c}@{b}") for p in poses)]
        if len(bones) == 2 and _same_both_bones(poses, c):
            out.append((c, ("joint", c, "origin_bone")))
        else:
            out += [(f"{c}, {'O' if b == 'origin_bone' else 'I'} bone", ("joint", c, b))
                    for b in bones]
    return out


def _moment_groups(conv: dict) -> list[dict]:
    """One group per muscle and judged moment: label, muscle, and (||M_large||, ||M_reduced||,
    e_a) in the reference pose ("ref") and in each other pose ("others")."""
    groups = []
    for m in conv["muscles"]:
        ref, others = _split_poses(m)
        for tag, slot in _muscle_slots(conv, m):
            groups.append(
                {
                    "label": f"{m['name']} ({tag})",
                    "muscle": m["name"],
                    "single_line": _f(m.get("rank")) == 1,
                    "ref": _slot_values(ref, slot),
                    "others": [_slot_values(p, slot) for p in others],
                }
            )
    return groups


def _combined_moment(conv: dict, pose: dict) -> float:
    """||M_large|| of all the judged moments of a pose stacked, N m: [M_o, M_i] about the
    attachment centroids, or with about=joint both bones about every joint centre (the norm
    e_r is relative to); NaN when nothing is judged."""
    if _about(conv) == "centroid":
        slots = [("centroid", s) for s in SIDES]
    else:
        centres = ((pose.get("large") or {}).get("moments_about") or {})
        slots = [("joint", c, b) for c in centres for b in ("origin_bone", "insertion_bone")]
    vals = [_norm(_slot_vector(pose, "large", s)) for s in slots if _judged(pose, _slot_key(s))]
    if not vals:
        return math.nan
    return float(math.sqrt(sum(v * v for v in vals)))


# -- Fig. 4 analogue: large vs reduced moments ---------------------------------------------------
def _fig4_groups(conv: dict) -> list[dict]:
    """Fig. 4 is the reference pose (the other poses are in Fig. 5 and 6)."""
    return [
        {"label": g["label"], "large": [g["ref"][0]], "reduced": [g["ref"][1]],
         "e_a": [g["ref"][2]]}
        for g in _moment_groups(conv)
    ]


def _moments_about_text(about: str) -> str:
    if about == "joint":
        return ("about the joint centres (O bone / I bone: the moment on the origin / insertion "
                "bone, where they differ)")
    return "about the attachment centroids, O = origin, I = insertion"


def _bar_width(k: int) -> float:
    """Figure width (inches) for k groups of bars."""
    return max(6.0, 0.62 * k + 2.0)


def _fig4(groups: list[dict], path: Path, page: str, *, about: str = "centroid",
          pose_text: str = "") -> None:
    with _figure(figsize=(_bar_width(len(groups)), 5.6)) as fig:
        _draw_fig4(fig.add_subplot(), groups, page, about=about, pose_text=pose_text)
        _save(fig, path)


def _group_axis(ax: plt.Axes, groups: list[dict], ymax: float) -> None:
    """y from 0 to ``ymax``; one labelled tick per muscle group."""
    ax.set_ylim(0, ymax)
    ax.set_xticks(np.arange(len(groups), dtype=float))
    ax.set_xticklabels([g["label"] for g in groups], rotation=40, ha="right", fontsize=8)
    ax.set_xlim(-0.7, len(groups) - 0.3)


def _draw_fig4(ax: plt.Axes, groups: list[dict], page: str, *, about: str = "centroid",
               pose_text: str = "") -> None:
    k = len(groups)
    x = np.arange(k, dtype=float)
    w = 0.38
    top = 0.0
    for off, key, color, lab in (
        (-w / 2, "large", "#4c72b0", "large representation ||M_large||"),
        (w / 2, "reduced", "#dd8452", "reduced representation ||M_reduced||"),
    ):
        st = [_stats(g[key]) for g in groups]
        mean = np.array([s_[0] if s_[4] else 0.0 for s_ in st])
        ax.bar(x + off, mean, w, color=color, label=lab)
        top = max(top, float(np.max(mean)))
    top = top if top > 0 else 1.0
    for xi, g in zip(x, groups, strict=True):
        mean, _, _, _, cnt = _stats(g["e_a"])
        hgt = max([v for v in g["large"] + g["reduced"] if math.isfinite(v)] or [0.0])
        txt = f"e_a {mean:.2g}" if cnt else "e_a n/a"
        ax.text(xi, hgt + 0.03 * top, txt, ha="center", va="bottom", fontsize=7)
    _group_axis(ax, groups, top * 1.25)
    ax.set_ylabel("muscle moment (N m)")
    ax.set_title(
        "Muscle moments, large vs reduced representation" + (f", {pose_text}" if pose_text else "")
        + f"\n{_moments_about_text(about)}{page}",
        fontsize=10,
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")


# -- Fig. 5 and Fig. 6 analogues: the extreme poses ----------------------------------------------
def _whiskers(values: list[list[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(mean, mean - min, max - mean, has values) per group, zeros where a group has none."""
    st = [_stats(v) for v in values]
    has = np.array([s_[4] > 0 for s_ in st])
    mean = np.array([s_[0] if s_[4] else 0.0 for s_ in st])
    lo = np.array([max(s_[0] - s_[2], 0.0) if s_[4] else 0.0 for s_ in st])
    hi = np.array([max(s_[3] - s_[0], 0.0) if s_[4] else 0.0 for s_ in st])
    return mean, lo, hi, has


def _fig5(groups: list[dict], path: Path, page: str, *, about: str, others: str,
          n_others: int) -> None:
    with _figure(figsize=(_bar_width(len(groups)), 6.0)) as fig:
        _draw_fig5(fig.add_subplot(), groups, page, about=about, others=others, n_others=n_others)
        _save(fig, path)


def _draw_fig5(ax: plt.Axes, groups: list[dict], page: str, *, about: str, others: str,
               n_others: int) -> None:
    k = len(groups)
    x = np.arange(k, dtype=float)
    w = 0.38
    top = 0.0
    for j, (off, color, lab) in enumerate((
        (-w / 2, "#4c72b0", "large"),
        (w / 2, "#dd8452", "reduced"),
    )):
        mean, lo, hi, _ = _whiskers([[v[j] for v in g["others"]] for g in groups])
        ax.bar(x + off, mean, w, color=color, label=f"{lab}, {others}: mean, min-max",
               yerr=np.vstack([lo, hi]), capsize=3, error_kw={"lw": 0.9, "ecolor": "0.15"})
        ref = np.array([g["ref"][j] for g in groups])
        ax.scatter(x + off, np.where(np.isfinite(ref), ref, np.nan), marker="D", s=26,
                   facecolor="white" if j else "k", edgecolor="k", zorder=3, lw=1.0,
                   label=f"{lab}, reference pose")
        fin = np.concatenate([mean + hi, ref[np.isfinite(ref)]])
        top = max(top, float(np.max(fin)) if fin.size else 0.0)
    top = top if top > 0 else 1.0
    _group_axis(ax, groups, top * 1.12)
    ax.set_ylabel("muscle moment (N m)")
    ax.set_title(
        f"Muscle moments in the {others} ({n_others} poses) vs the reference pose (cf. Fig. 5)"
        f"\n{_moments_about_text(about)}{page}",
        fontsize=10, pad=40,
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)


def _fig6(groups: list[dict], path: Path, page: str, *, about: str, others: str,
          n_others: int) -> None:
    with _figure(figsize=(_bar_width(len(groups)), 6.0)) as fig:
        _draw_fig6(fig.add_subplot(), groups, page, about=about, others=others, n_others=n_others)
        _save(fig, path)


def _draw_fig6(ax: plt.Axes, groups: list[dict], page: str, *, about: str, others: str,
               n_others: int) -> None:
    k = len(groups)
    x = np.arange(k, dtype=float)
    w = 0.38
    ref = np.array([g["ref"][2] for g in groups])
    ref_h = np.where(np.isfinite(ref), ref, 0.0)
    ax.bar(x - w / 2, ref_h, w, color="#8c8c8c", label="reference pose")
    mean, lo, hi, _ = _whiskers([[v[2] for v in g["others"]] for g in groups])
    ax.bar(x + w / 2, mean, w, color="#c44e52", label=f"{others} ({n_others}): mean, min-max",
           yerr=np.vstack([lo, hi]), capsize=3, error_kw={"lw": 0.9, "ecolor": "0.15"})
    top = max(float(np.max(ref_h)), float(np.max(mean + hi)))
    top = top if top > 0 else 1.0
    _group_axis(ax, groups, top * 1.12)
    ax.set_ylabel("absolute moment error e_a = ||M_large - M_reduced|| (N m)")
    ax.set_title(
        f"Absolute moment errors, reference pose vs {others} (cf. Fig. 6)"
        f"\n{_moments_about_text(about)}{page}",
        fontsize=10, pad=26,
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)


# -- Fig. 2 analogue: geometry in 3-D ------------------------------------------------------------
def _subsample_lines(lines: np.ndarray | None, k: int) -> np.ndarray | None:
    if lines is None or lines.ndim != 3 or len(lines) == 0:
        return None
    if len(lines) <= k:
        return lines
    idx = np.unique(np.linspace(0, len(lines) - 1, k).round().astype(int))
    return lines[idx]


def _shaded(tris: np.ndarray, rgb=(0.85, 0.83, 0.78), alpha: float = 0.4) -> np.ndarray:
    """RGBA per triangle, lit from a fixed direction (two-sided), for a readable bone surface."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    light = np.array([0.4, -0.5, 0.77])
    light /= np.linalg.norm(light)
    k = 0.5 + 0.5 * np.abs(n @ light)
    out = np.empty((len(tris), 4))
    out[:, :3] = np.asarray(rgb)[None, :] * k[:, None]
    out[:, 3] = alpha
    return out


def _fig2(muscle: dict, mg: dict, meshes: list, path: Path) -> None:
    with _figure(figsize=(8.4, 7.6)) as fig:
        _draw_fig2(fig.add_subplot(projection="3d"), muscle, mg, meshes)
        _save(fig, path)


def _draw_fig2(ax: Any, muscle: dict, mg: dict, meshes: list) -> None:
    mm = 1000.0
    cloud: list[np.ndarray] = []
    for side in mg["points"].values():
        cloud += [np.asarray(p, float).reshape(-1, 3) for p in side.values()]
    for key in ("lines_large", "lines_reduced"):
        if mg[key] is not None and mg[key].size:
            cloud.append(np.asarray(mg[key], float).reshape(-1, 3))
    for side in mg["fit"].values():
        for f in side.values():
            cloud += [np.asarray(v, float).reshape(-1, 3) for v in f.values()]
    if not cloud:
        ax.text2D(0.5, 0.5, "no geometry stored for this muscle", ha="center",
                  transform=ax.transAxes)
        return
    pts = np.vstack(cloud) * mm
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2
    half = max(float(np.max(hi - lo)) / 2 * 1.12, 5.0)
    # bone meshes: faces near the muscle, at most MAX_MESH_FACES of them
    tris = []
    for _, v, f in meshes:
        f = f[(f >= 0).all(axis=1) & (f < len(v)).all(axis=1)]
        t = v[f] * mm
        c = t.mean(axis=1)
        near = np.all(np.abs(c - centre) <= half * 1.05, axis=1)
        tris.append(t[near])
    tris_all = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
    if len(tris_all) > MAX_MESH_FACES:
        idx = np.random.default_rng(0).choice(len(tris_all), MAX_MESH_FACES, replace=False)
        tris_all = tris_all[np.sort(idx)]
    handles = []
    if len(tris_all):
        ax.add_collection3d(Poly3DCollection(list(tris_all), facecolors=_shaded(tris_all),
                                             edgecolors="none"))
        handles.append(Patch(facecolor="#d9d4c7", alpha=0.7, label="bones"))
    # raw points
    for side, byk in mg["points"].items():
        col = _SIDE_COLOR.get(side, "0.3")
        for p in byk.values():
            p = np.asarray(p, float).reshape(-1, 3) * mm
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=6, color=col, alpha=0.55, depthshade=False)
        handles.append(Line2D([], [], marker="o", ls="", ms=4, color=col,
                              label=f"{side} points"))
    # fits
    drew = set()
    for side, byk in mg["fit"].items():
        col = _SIDE_COLOR.get(side, "0.3")
        for f in byk.values():
            if "polygon" in f and len(f["polygon"]) >= 3:
                ax.add_collection3d(Poly3DCollection([np.asarray(f["polygon"], float) * mm],
                                                     facecolor=col, edgecolor=col, alpha=0.3,
                                                     lw=0.8))
                drew.add("plane")
            if "curve" in f and len(f["curve"]) >= 2:
                c = np.asarray(f["curve"], float) * mm
                ax.plot(c[:, 0], c[:, 1], c[:, 2], color=col, lw=2.6)
                drew.add("line")
            if "centroid" in f:
                c = np.asarray(f["centroid"], float).reshape(3) * mm
                ax.scatter([c[0]], [c[1]], [c[2]], s=46, marker="X", color="k",
                           depthshade=False)
                drew.add("centroid")
    if "plane" in drew:
        handles.append(Patch(facecolor="0.5", alpha=0.4, label="plane fit"))
    if "line" in drew:
        handles.append(Line2D([], [], color="0.4", lw=2.6, label="line fit"))
    if "centroid" in drew:
        handles.append(Line2D([], [], marker="X", ls="", color="k", label="centroids"))
    large = _subsample_lines(mg["lines_large"], MAX_LARGE_LINES_DRAWN)
    if large is not None:
        ax.add_collection3d(Line3DCollection(list(large * mm), colors="#555555", lw=0.5,
                                             alpha=0.6))
        n_all = len(mg["lines_large"])
        handles.append(Line2D([], [], color="#555555", lw=0.6,
                              label=f"large lines ({len(large)} of {n_all} drawn)"))
    red = mg["lines_reduced"]
    if red is not None and red.ndim == 3 and len(red):
        ax.add_collection3d(Line3DCollection(list(red * mm), colors="#8e1b1b", lw=2.6))
        handles.append(Line2D([], [], color="#8e1b1b", lw=2.6,
                              label=f"reduced lines ({len(red)})"))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    # an oblique view: mostly across the muscle's thinnest direction, tilted along its length
    # and width so that plane attachments (across the muscle) show their faces
    view = np.array([1.0, -1.0, 0.6])
    q = pts - pts.mean(axis=0)
    if len(q) >= 3:
        _, sv, vt = np.linalg.svd(q, full_matrices=False)
        if vt.shape[0] == 3 and sv[0] > 0:
            view = 0.75 * vt[2] + 0.55 * vt[0] + 0.35 * vt[1]
    view = view / (np.linalg.norm(view) or 1.0)
    if view[2] < 0:
        view = -view
    ax.view_init(elev=float(np.degrees(np.arcsin(np.clip(view[2], -1, 1)))),
                 azim=float(np.degrees(np.arctan2(view[1], view[0]))))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.tick_params(labelsize=7)
    ax.set_title(f"{muscle['name']}: attachment areas and lines of action (reference pose)",
                 fontsize=10)
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="upper left")


# -- force error explanation ---------------------------------------------------------------------
def _line_spread(mg: dict) -> tuple[float, float, float]:
    """(max angle (deg) of the large lines' first segments from their mean direction,
    longest extent of the line ends (mm), distance between the mean ends (mm))."""
    lines = mg.get("lines_large")
    if lines is None or lines.ndim != 3 or len(lines) < 2 or lines.shape[1] < 2:
        return (math.nan, math.nan, math.nan)
    seg = lines[:, 1, :] - lines[:, 0, :]
    seg = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    mean = seg.mean(axis=0)
    mean /= np.linalg.norm(mean) or 1.0
    ang = float(np.degrees(np.arccos(np.clip(seg @ mean, -1, 1))).max())
    spread = max(np.ptp(lines[:, 0, :], axis=0).max(), np.ptp(lines[:, -1, :], axis=0).max())
    dist = np.linalg.norm(lines[:, -1, :].mean(axis=0) - lines[:, 0, :].mean(axis=0))
    return (ang, float(spread) * 1000.0, float(dist) * 1000.0)


def _force_sentence(conv: dict, mgs: dict[str, dict]) -> str:
    bound = thesis.FORCE_ERROR_BOUND_PCT
    rows = [
        (m["name"], p.get("pose", "?"), _f(p.get("e_r_force_pct")), p, m)
        for m in conv["muscles"]
        for p in m.get("poses") or []
    ]
    finite = [r for r in rows if math.isfinite(r[2])]
    if not finite:
        return "<p>No relative force error could be computed.</p>"
    worst = max(finite, key=lambda r: r[2])
    above = [r for r in finite if r[2] >= bound]
    head = (
        f"The chapter found the force errors between the large and the reduced representation "
        f"small in every case (e<sub>r,f</sub> &lt; {bound:g}%). "
    )
    if not above:
        return (
            f"<p>{head}Here too: every e<sub>r,f</sub> is below {bound:g}% (largest "
            f"{worst[2]:.3g}% for {_e(worst[0])}, {_e(worst[1])} pose).</p>"
        )
    items = []
    by_muscle: dict[str, list] = {}
    for r in above:
        by_muscle.setdefault(r[0], []).append(r)
    for name, rs in by_muscle.items():
        m = rs[0][4]
        ang, spread, dist = _line_spread(mgs.get(name) or {})
        poses = ", ".join(f"{_e(r[1])}: {r[2]:.3g}%" for r in rs)
        n_red = _int(rs[0][3].get("n_reduced"))
        n_large = _int(rs[0][3].get("n_large"))
        why = (
            f"its {n_large} large lines fan out by up to {ang:.0f}&deg; from their mean "
            f"direction (line ends spread over up to {spread:.0f} mm, {dist:.0f} mm between the "
            "mean ends). The force is the sum of equal pulls along these directions, and the "
            f"{n_red} line(s) of the reduced representation, chosen by the rank of A to span the "
            "independent directions of the wrench, sample this fan too coarsely to reproduce "
            f"the sum to {bound:g}%"
            if math.isfinite(ang)
            else "the line geometry needed to explain it is not stored in geometry.npz"
        )
        via = " It has via areas, which bend its lines." if m.get("via_shapes") else ""
        items.append(f"<li><b>{_e(name)}</b> ({poses}): {why}.{via}</li>")
    return (
        f"<p class='warn'>{head}<b>Here {len(above)} of {len(finite)} muscle-pose "
        f"errors are at or above {bound:g}%</b>, unlike the chapter (largest {worst[2]:.3g}% for "
        f"{_e(worst[0])}, {_e(worst[1])} pose):</p><ul>{''.join(items)}</ul>"
    )


# -- HTML ----------------------------------------------------------------------------------------
_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1200px;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;
margin-top:2em}h3{margin-bottom:.3em}
table{border-collapse:collapse;margin:.6em 0 1.2em;font-size:.88em}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f2f2f2}td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.sub td{border-top:none}
.banner{background:#b00020;color:#fff;font-weight:bold;padding:.6em 1em;font-size:1.15em;
border-radius:4px;margin:1em 0}
.warn{background:#fff4e5;border-left:4px solid #e67e22;padding:.4em .8em}
.ok{color:#1e7b34}.bad{color:#b00020;font-weight:bold}
pre.txt{white-space:pre-wrap;background:#fafafa;border:1px solid #eee;padding:.5em;
font-size:.85em}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.85em;color:#555}
.small{font-size:.85em;color:#555}
"""


def _table(head: list[str], rows: list[list[str]], num_from: int = 99) -> str:
    h = "".join(f"<th>{c}</th>" for c in head)
    body = []
    for r in rows:
        cells = "".join(
            f"<td class='num'>{c}</td>" if i >= num_from else f"<td>{c}</td>"
            for i, c in enumerate(r)
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _densities_text(d: list) -> str:
    a = _arr(d)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return "&ndash;"
    if a.size == 1:
        return f"{a[0]:g} lines/mm"
    steps = np.diff(np.sort(a))
    step = f", step {steps[0]:.3g}" if np.allclose(steps, steps[0]) else ""
    return f"{a.size} densities from {a.min():.3g} to {a.max():.3g} lines/mm{step}"


def _header(conv: dict) -> str:
    ds = conv.get("dataset") or {}
    st = conv.get("settings") or {}
    sig = sorted({v for m in conv["muscles"] if math.isfinite(v := _f(m.get("sigma_N_per_cm2")))})
    sig_s = ", ".join(f"{v:g}" for v in sig) or "&ndash;"
    parts = [f"<h1>musdisc report: {_e(ds.get('name', 'unnamed dataset'))}</h1>"]
    if ds.get("synthetic"):
        parts.append(
            "<div class='banner'>SYNTHETIC DATA: this dataset was made up to test the method; "
            "its numbers say nothing about real muscles.</div>"
        )
    refs = conv.get("reference_points") or {}
    ref_s = "; ".join(
        f"{_e(k)} (on the {_e(v.get('body', '?'))}, "
        f"{', '.join(_fmt(1000 * _f(c), 4) for c in v.get('point_m', []))} mm)"
        for k, v in refs.items()
    ) or "none"
    info = [
        ["Dataset", _e(ds.get("name", ""))],
        ["Source", _e(ds.get("source", ""))],
        ["Synthetic", "yes" if ds.get("synthetic") else "no"],
        ["Computed with", f"musdisc {_e(conv.get('musdisc_version', '?'))}, "
                          f"{_e(conv.get('created', ''))}"],
        ["Report written by", f"musdisc {_e(__version__)}"],
        ["Main scheme", _e(st.get("scheme", ""))],
        ["Schemes compared", _e(", ".join(st.get("schemes") or []))],
        ["Tolerance", f"{100 * _f(st.get('tolerance')):.3g}% relative moment error"],
        ["Density grid", _densities_text(st.get("densities_per_mm") or [])],
        ["Large representation", f"{_fmt(st.get('large_density_per_mm'))} lines/mm"],
        ["Rank tolerance (rtol)", _fmt(st.get("rank_rtol"))],
        ["Muscle tension sigma", f"{sig_s} N/cm<sup>2</sup>"],
        ["Extra moment points", ref_s],
        ["Muscles", str(len(conv["muscles"]))],
        ["Poses", _poses_text(conv)],
        ["Moments and errors about", _about_text(conv)],
    ]
    if st.get("kinematic_model"):
        info.append(["Kinematic model", _e(st.get("kinematic_model"))])
    if _about(conv) == "joint":
        parts.append(
            "<p class='warn'><b>Moments about the joint centres.</b> This run was made with "
            "<code>about = joint</code>: every moment, e<sub>a</sub> and e<sub>r</sub> in this "
            f"report is about the centres of the joints each muscle spans ({_e(_centres_text(conv))}"
            "), in the style of Chapter 4, <b>not</b> about the attachment centroids of "
            "Chapter 3. The chapter's numbers quoted below are about the centroids.</p>"
        )
    parts.append(_table(["", ""], info))
    parts.append("<h3>Provenance</h3><pre class='txt'>" + _e(ds.get("provenance", "")) + "</pre>")
    parts.append("<h3>Licence</h3><pre class='txt'>" + _e(ds.get("licence", "")) + "</pre>")
    return "\n".join(parts)


def _all_joint_centres(conv: dict) -> list[str]:
    out: list[str] = []
    for m in conv["muscles"]:
        out += [c for c in _joint_centres(m) if c not in out]
    return out


def _centres_text(conv: dict) -> str:
    return ", ".join(_all_joint_centres(conv)) or "none stored"


def _about_text(conv: dict) -> str:
    if _about(conv) == "joint":
        return ("<b>the joint centres</b> the muscle spans (Chapter 4 style): "
                f"{_e(_centres_text(conv))}")
    return "the attachment centroids (Chapter 3)"


def _pose_names(conv: dict) -> list[str]:
    out: list[str] = []
    for m in conv["muscles"]:
        out += [str(p.get("pose", "")) for p in m.get("poses") or [] if p.get("pose") not in out]
    return out


def _poses_text(conv: dict) -> str:
    names = _pose_names(conv)
    kind = (conv.get("settings") or {}).get("poses")
    if kind == "rom":
        return (f"{len(names)}: the reference pose and {len(names) - 1} extreme poses of the "
                "range of motion (Table 2), one coordinate at a time")
    if len(names) <= 1:
        return f"1 ({_e(names[0] if names else 'reference')})"
    return f"{len(names)}: {_e(', '.join(names))}"


def _how_to_read(conv: dict) -> str:
    tol = 100 * _f((conv.get("settings") or {}).get("tolerance", 0.05))
    return _how_to_read_base(tol) + _how_to_read_extra(conv)


def _how_to_read_extra(conv: dict) -> str:
    parts = []
    if _about(conv) == "joint":
        parts.append(
            "<p><b>This run: moments about the joint centres.</b> Here the moments, "
            "e<sub>a</sub> and e<sub>r</sub> are not about the attachment centroids but about "
            "the centres of the joints each muscle spans (as in Chapter 4 of the thesis: "
            f"{_e(_centres_text(conv))}), on the origin bone and on the insertion bone. The "
            "centroid is the point that gives a muscle its smallest moment (the chapter's "
            "discussion), so moments about a joint centre are larger and their relative errors "
            "usually smaller than the chapter's, whose numbers (about the centroids) are quoted "
            "for orientation only. The "
            "convergence sweeps (Fig. 3 analogues) still plot the centroid moments, which is "
            "what the sweep stores; the convergence criterion includes the joint-centre "
            "moments.</p>"
        )
    if _several_poses(conv):
        parts.append(
            "<p><b>Several poses.</b> Fig. 4 shows the reference pose. The range-of-motion "
            f"section compares it with the {_e(_others_label(conv))}: each pose moves one "
            "joint coordinate to the end of its range (the chapter's Table 2, clipped to the "
            "kinematic model's range where it is narrower), and the insertion bone moves with "
            "it. The chapter gives mean, minimum and maximum over four anatomical samples; this "
            "report has one sample per muscle, so its ranges are over the poses only.</p>"
        )
    return "\n".join(parts)


def _how_to_read_base(tol: float) -> str:
    return f"""
<h2>How to read this</h2>
<p>A muscle pulls on a bone over an area, not at a point. Models replace it by a few straight
lines of action. This report measures what is lost by doing so, after Chapter 3 of the thesis.
Each attachment area was fitted as a <i>point</i> (small areas), a <i>line</i> (long, narrow
areas; straight or curved) or a <i>plane</i> (broad areas). Lines of action were then spread
evenly over the fitted areas, from origin to insertion, and the muscle force (PCSA times
sigma) was shared equally between them. The net pull of all the lines on each bone is a force
and a moment about the centroid of the attachment (the generalised force vector Y).</p>
<p>The <b>large representation</b> uses one line per millimetre of the attachment's longest
dimension and is taken as the truth. The <b>reduced representation</b> uses as few lines as
the number of independent directions the muscle can act in (the rank of the matrix A, the
chapter's minimum number of elements). <b>e<sub>a</sub></b> is the size of the difference
between the two (N m for moments, N for forces) and <b>e<sub>r</sub></b> the same difference as
a percentage of the large one. The <b>convergence</b> plots show how the moments settle as
lines are added: the converged density is the lowest density from which the relative moment
error stays below {tol:.3g}%. Two ways of spreading lines over a plane are compared:
<i>strips</i> (the chapter's: strips along the long axis, two points per strip) and
<i>equal-area</i> cells. Moments about a point attachment's own centroid are zero and are not
judged. Moments and forces are never added in one norm.</p>
"""


def _table1_section(conv: dict) -> str:
    rows = []
    for m in conv["muscles"]:
        t1 = m.get("table1")
        if t1 is None:
            t1 = thesis.table1_row(m["name"])
        vias = m.get("via_shapes") or []
        if t1:
            ours = (
                _shapes_label(m.get("origin_shapes") or []),
                _shapes_label(m.get("insertion_shapes") or []),
            )
            same_shape = ours == (t1["origin"], t1["insertion"])
            same_n = _f(m.get("min_lines")) == _f(t1["min_lines"])
            if same_shape and same_n:
                agree = "<span class='ok'>same</span>"
            else:
                agree = "; ".join(
                    [
                        "shapes same" if same_shape else "<span class='bad'>shapes differ</span>",
                        "min lines same" if same_n
                        else "<span class='bad'>min lines differ</span>",
                    ]
                )
            t1c = [_e(t1["muscle"]), _e(t1["origin"]), _e(t1["insertion"]),
                   _int(t1["min_lines"]), agree]
        else:
            t1c = ["no row", "&ndash;", "&ndash;", "&ndash;", "&ndash;"]
        rows.append(
            [
                _e(m["name"]),
                _shapes_label(m.get("origin_shapes") or []),
                _shapes_label(m.get("insertion_shapes") or []),
                _shapes_label(vias) if vias else "&ndash;",
                _int(m.get("rank")),
                _int(m.get("min_lines")),
                *t1c,
                _e(m.get("rank_note", "")),
            ]
        )
    head = ["Muscle", "Origin", "Insertion", "Via", "rank(A)", "min lines", "Table 1 row",
            "T1 origin", "T1 insertion", "T1 min elements", "agreement", "note"]
    return (
        "<h2>Attachment shapes and minimum number of lines (cf. Table 1)</h2>"
        "<p>Left: the shapes fitted here, the rank of A and the minimum number of lines of "
        "action (the smallest number the sampling scheme admits that is at least the rank). "
        "Right: the chapter's Table 1 for the same muscle (two to four samples per muscle there). "
        "The note explains any difference.</p>" + _table(head, rows)
    )


def _fits_section(conv: dict) -> str:
    rows = []
    for m in conv["muscles"]:
        for f in m.get("fits") or []:
            ext = " &times; ".join(_fmt(v) for v in f.get("extents_mm") or []) or "&ndash;"
            area = _f(f.get("area_mm2"))
            arc = _f(f.get("arc_length_mm"))
            size = (
                f"{_fmt(area)} mm<sup>2</sup>" if math.isfinite(area)
                else f"{_fmt(arc)} mm (arc)" if math.isfinite(arc) else "&ndash;"
            )
            rows.append(
                [
                    _e(m["name"]),
                    _e(f.get("side", "")),
                    f"{_e(f.get('name', ''))}<br><span class='small'>{_e(f.get('source', ''))}"
                    "</span>",
                    _shape_label(str(f.get("shape", ""))),
                    _int(f.get("n_points")),
                    _fmt(f.get("rms_mm")),
                    _fmt(f.get("max_residual_mm")),
                    ext,
                    size,
                ]
            )
    head = ["Muscle", "Side", "Sub-area", "Shape", "points", "RMS (mm)", "max residual (mm)",
            "extents (mm)", "area / arc length"]
    return (
        "<h2>Fit quality</h2><p>How far the digitised points lie from the fitted shape (for a "
        "point: from the centroid; for a line: from the polynomial; for a plane: from the "
        "plane). Extents are the sizes of the sub-area along its principal directions.</p>"
        + _table(head, rows, num_from=4)
    )


def _convergence_section(conv: dict, fig3: dict[str, str]) -> str:
    st = conv.get("settings") or {}
    main = st.get("scheme", "equal-area")
    dens = [
        _f(p.get("density_converged")) for m in conv["muscles"] for p in m.get("poses") or []
    ]
    mean, sd, _, dmax, cnt = _stats(dens)
    n_not = sum(1 for v in dens if not math.isfinite(v))
    if cnt:
        here = (f"Here ({_e(main)} scheme, {cnt} muscle-pose pairs): {mean:.2f} &plusmn; "
                f"{sd:.2f} lines/mm, maximum {dmax:.2f} lines/mm")
    else:
        here = "Here no muscle converged on the density grid"
    if n_not:
        here += f"; {n_not} muscle-pose pair(s) did not converge on the grid"
    ch = thesis.HEADLINE["convergence_density_per_mm"]
    parts = [
        "<h2>Convergence with line density (cf. Fig. 3)</h2>",
        f"<p>The chapter: convergence (relative moment error below "
        f"{100 * ch['tolerance']:.0f}%) at {ch['mean']} &plusmn; {ch['sd']} lines/mm over all "
        f"muscles and poses, at most {ch['max']} lines/mm, so 1 line/mm is a safe large "
        f"representation. {here}.</p>",
    ]
    for m in conv["muscles"]:
        if m["name"] in fig3:
            parts.append(
                f"<figure><img src='{_e(fig3[m['name']])}' alt='convergence of "
                f"{_e(m['name'])}'><figcaption>{_e(m['name'])}: (a) moment norms about the "
                "origin and insertion centroids with the tolerance band around the large "
                f"value of the main scheme ({_e(main)}); (b) their absolute errors against the "
                "large representation; (c) the largest relative moment error over all judged "
                "moments (also those about the extra moment points), the convergence "
                "criterion; (d) the force norm and its error. Vertical lines: converged "
                "densities. Strips dashed, equal-area solid.</figcaption></figure>"
            )
    rows = []
    for m in conv["muscles"]:
        p = _reference_pose(m)
        for s in _schemes(conv, m):
            sp = p["schemes"][s]
            rows.append(
                [
                    _e(m["name"]), _e(s) + (" (main)" if s == main else ""),
                    _int(sp.get("n_large")), _int(sp.get("n_reduced")),
                    _fmt(sp.get("density_converged")), _int(sp.get("n_converged")),
                    _fmt(sp.get("e_a_moment_Nm")), _fmt(sp.get("e_r_moment_pct")),
                    _fmt(sp.get("e_r_force_pct")),
                ]
            )
    head = ["Muscle", "Scheme", "n_large", "n_reduced", "converged density (lines/mm)",
            "n_converged", "e_a moment (N m)", "e_r moment (%)", "e_r force (%)"]
    parts.append(
        "<h3>Sampling schemes compared (reference pose)</h3>"
        "<p>e<sub>r</sub> is taken at each scheme's own reduced representation.</p>"
        + _table(head, rows, num_from=2)
    )
    return "\n".join(parts)


def _errors_section(conv: dict, fig4: list[str], mgs: dict[str, dict]) -> str:
    parts = ["<h2>Large vs reduced representation (cf. Fig. 4)</h2>"]
    if _about(conv) == "joint":
        where = ("about the joint centres the muscle spans (label: muscle (centre); "
                 "\"O bone\" / \"I bone\" where the moments on the origin and insertion bones "
                 "differ, else one bar for both)")
        left_out = "Moments that are not judged are left out."
    else:
        where = "about the centroids of the origin (O) and insertion (I) attachments"
        left_out = ("Attachments whose moment is negligible (point attachments) are left "
                    "out.")
    several = (" Reference pose only; the other poses are in the range-of-motion section "
               "(Fig. 5 and 6 analogues).") if _several_poses(conv) else ""
    if fig4:
        for rel in fig4:
            parts.append(
                f"<figure><img src='{_e(rel)}' alt='large vs reduced moments'><figcaption>Norms "
                f"of the muscle moments {where}, large and reduced representation, with the "
                f"absolute error e<sub>a</sub> (N m) above each pair. {left_out}{several}"
                "</figcaption></figure>"
            )
    else:
        parts.append("<p>No muscle has a judged moment (all attachments are points), so there "
                     "is no moment to compare.</p>")
    rows = []
    for m in conv["muscles"]:
        for p in m.get("poses") or []:
            erf = _f(p.get("e_r_force_pct"))
            erf_s = _fmt(erf)
            if math.isfinite(erf) and erf >= thesis.FORCE_ERROR_BOUND_PCT:
                erf_s = f"<span class='bad'>{erf_s}</span>"
            conv_s = "" if p.get("converged", True) else " <span class='bad'>(not converged)</span>"
            rows.append(
                [
                    _e(m["name"]), _e(p.get("pose", "")),
                    _int(p.get("n_large")), _int(p.get("n_reduced")),
                    _fmt(p.get("density_converged")) + conv_s, _int(p.get("n_converged")),
                    _fmt(p.get("e_a_moment_Nm")), _fmt(p.get("e_r_moment_pct")),
                    erf_s,
                ]
            )
    head = ["Muscle", "Pose", "n_large", "n_reduced", "converged density (lines/mm)",
            "n_converged", "e_a moment (N m)", "e_r moment (%)", "e_r force (%)"]
    parts.append("<h3>Errors per muscle and pose</h3>" + _table(head, rows, num_from=2))
    parts.append(_force_sentence(conv, mgs))
    # moments against the chapter's numbers
    ch = thesis.REFERENCE_POSE["e_r_overall_pct"]
    vals = []
    for m in conv["muscles"]:
        p = _reference_pose(m)
        ml = _combined_moment(conv, p)
        if math.isfinite(ml) and ml >= thesis.NEGLIGIBLE_MOMENT_NM:
            vals.append(_f(p.get("e_r_moment_pct")))
    mean, _, lo, hi, cnt = _stats(vals)
    n_large = [_f(p.get("n_large")) for m in conv["muscles"] for p in m.get("poses") or []]
    _, _, nl_lo, nl_hi, nl_cnt = _stats(n_large)
    here = (
        f"here {mean:.0f}% ({lo:.0f}-{hi:.0f}%) over {cnt} muscle(s) with a moment of at "
        f"least {thesis.NEGLIGIBLE_MOMENT_NM} N m"
        if cnt
        else f"here no muscle has a moment of at least {thesis.NEGLIGIBLE_MOMENT_NM} N m"
    )
    nl = f"{nl_lo:.0f}-{nl_hi:.0f}" if nl_cnt else "&ndash;"
    lo_ch, hi_ch = thesis.LARGE_N_RANGE
    joint = (" Here the errors are about the joint centres, the chapter's about the attachment "
             "centroids: the numbers are not directly comparable." if _about(conv) == "joint"
             else "")
    parts.append(
        f"<p>In the reference pose the chapter found a mean relative moment error of "
        f"{ch['mean']:.0f}% ({ch['min']:.0f}-{ch['max']:.0f}%) over the muscles whose moment "
        f"exceeded {thesis.NEGLIGIBLE_MOMENT_NM} N m, and "
        f"{thesis.REFERENCE_POSE['e_r_broad_pct']['mean']:.0f}% "
        f"({thesis.REFERENCE_POSE['e_r_broad_pct']['min']:.0f}-"
        f"{thesis.REFERENCE_POSE['e_r_broad_pct']['max']:.0f}%) over the broad muscles, with "
        f"mean absolute errors from {thesis.REFERENCE_POSE['e_a_broad_Nm']['min']} N m "
        f"(gluteus maximus) to {thesis.REFERENCE_POSE['e_a_broad_Nm']['max']} N m (vastus "
        f"medialis); {here}. The large representations had {lo_ch}-{hi_ch} lines there and "
        f"{nl} here.{joint}</p>"
    )
    return "\n".join(parts)


# -- range of motion ------------------------------------------------------------------------------
# Table 2 rows by the coordinate names of the kinematic models (OpenSim and TLEM names).
_TABLE2_KEYS = (("hip_flex", 0), ("hip_add", 1), ("hip_rot", 2), ("knee", 3), ("ankle", 4))


def _table2_text(pose_name: str, coordinate: str | None) -> str:
    """The chapter's Table 2 value of an extreme pose, from the coordinate's name."""
    c = (coordinate or "").lower()
    end = "min" if pose_name.endswith("_min") else "max" if pose_name.endswith("_max") else ""
    for key, k in _TABLE2_KEYS:
        if key in c and end:
            row = thesis.TABLE2[k]
            return f"{row[end + '_deg']:g} ({_e(row['joint'])} {_e(row['dof'])})"
    return "&ndash;"


def _broad_reason(muscle: dict) -> str:
    """Why a muscle counts as broad ('' when it does not): a plane attachment, or a longest
    attachment dimension above BROAD_LONGEST_MM."""
    shapes = list(muscle.get("origin_shapes") or []) + list(muscle.get("insertion_shapes") or [])
    if "plane" in shapes:
        return "plane attachment"
    longest = _f(muscle.get("longest_mm"))
    if math.isfinite(longest) and longest > BROAD_LONGEST_MM:
        return f"longest dimension {longest:.0f} mm"
    return ""


def _single_line(muscle: dict) -> bool:
    """rank(A) = 1: every line has the same wrench, one line is exact (point-point muscles)."""
    return _f(muscle.get("rank")) == 1


def _rom_poses(muscle: dict, which: str) -> list[dict]:
    ref, others = _split_poses(muscle)
    return {"reference": [ref], "others": others, "all": [ref, *others]}[which]


def _muscle_er(conv: dict, muscle: dict, which: str) -> tuple[float, float, str]:
    """(e_r in %, ||M_large|| in N m, why excluded or '') of a muscle in the reference pose or
    averaged over the other poses (the chapter's per-muscle means)."""
    poses = _rom_poses(muscle, which)
    if not poses:
        return (math.nan, math.nan, "no pose")
    if _single_line(muscle):
        return (math.nan, math.nan, "single line (rank 1)")
    ers = [v for p in poses if math.isfinite(v := _f(p.get("e_r_moment_pct")))]
    ms = [v for p in poses if math.isfinite(v := _combined_moment(conv, p))]
    if not ers or not ms:
        return (math.nan, math.nan, "no judged moment")
    moment = float(np.mean(ms))
    if moment < thesis.NEGLIGIBLE_MOMENT_NM:
        return (math.nan, moment, f"moment below {thesis.NEGLIGIBLE_MOMENT_NM:g} N m")
    return (float(np.mean(ers)), moment, "")


def _er_row(conv: dict, which: str, broad: bool, label: str, chapter: dict) -> list[str]:
    vals: list[tuple[float, str]] = []
    excluded: dict[str, list[str]] = {}
    for m in conv["muscles"]:
        if broad and not _broad_reason(m):
            continue
        er, _, why = _muscle_er(conv, m, which)
        if why:
            excluded.setdefault(why, []).append(m["name"])
        else:
            vals.append((er, m["name"]))
    if vals:
        mean = float(np.mean([v for v, _ in vals]))
        lo, hi = min(vals), max(vals)
        here = [str(len(vals)), f"{mean:.1f}",
                f"{lo[0]:.1f}-{hi[0]:.1f} ({_e(lo[1])} - {_e(hi[1])})"]
    else:
        here = ["0", "&ndash;", "&ndash;"]
    ch = (f"{chapter['mean']:.0f}% ({chapter['min']:.0f}-{chapter['max']:.0f}%)"
          + (f"; {_e(chapter['min_muscle'])} - {_e(chapter['max_muscle'])}"
             if "min_muscle" in chapter else ""))
    exc = "; ".join(f"{_e(why)}: {_e(', '.join(ms))}" for why, ms in excluded.items()) or "none"
    return [label, *here, ch, f"<span class='small'>{exc}</span>"]


def _density_values(conv: dict, which: str, multi_only: bool) -> list[float]:
    return [
        _f(p.get("density_converged"))
        for m in conv["muscles"]
        if not (multi_only and _single_line(m))
        for p in _rom_poses(m, which)
    ]


def _density_row(label: str, vals: list[float], chapter: str) -> list[str]:
    mean, sd, _, dmax, cnt = _stats(vals)
    n_not = sum(1 for v in vals if not math.isfinite(v))
    ms = f"{mean:.3f} &plusmn; {sd:.3f}" if cnt else "&ndash;"
    mx = f"{dmax:.2f}" if cnt else "&ndash;"
    return [label, str(len(vals)), str(cnt), ms, mx, str(n_not), chapter]


def _pose_table(conv: dict) -> str:
    rows = []
    for name in _pose_names(conv):
        found = [(m, p) for m in conv["muscles"] for p in m.get("poses") or []
                 if p.get("pose") == name]
        p0 = found[0][1]
        dens = [_f(p.get("density_converged")) for _, p in found]
        md, _, _, _, cnt = _stats(dens)
        ers = []
        for m, p in found:
            ml = _combined_moment(conv, p)
            er = _f(p.get("e_r_moment_pct"))
            if not _single_line(m) and math.isfinite(er) and math.isfinite(ml) \
                    and ml >= thesis.NEGLIGIBLE_MOMENT_NM:
                ers.append(er)
        me, _, _, _, ecnt = _stats(ers)
        note = str(p0.get("note") or "")
        rows.append([
            _e(name),
            _e(p0.get("coordinate") or ("all at their reference value" if name == "reference"
                                        else "")) or "&ndash;",
            _fmt(p0.get("value_deg"), 4) if p0.get("value_deg") is not None else "&ndash;",
            _table2_text(name, p0.get("coordinate")),
            f"<span class='bad'>clipped</span>: {_e(note)}" if note else "",
            str(len(found)),
            str(len(found) - cnt),
            f"{md:.3f}" if cnt else "&ndash;",
            f"{me:.1f} ({ecnt})" if ecnt else "&ndash;",
        ])
    head = ["Pose", "Coordinate", "value (deg)", "Table 2 (deg)", "note", "muscles",
            "not converged", "mean converged density (lines/mm)",
            "mean e<sub>r</sub> moment (%) (muscles)"]
    return _table(head, rows, num_from=5)


def _mmm(vals: list[float], sig: int = 3) -> str:
    """'min / mean / max' of the finite values."""
    mean, _, lo, hi, cnt = _stats(vals)
    if not cnt:
        return "&ndash;"
    return f"{_fmt(lo, sig)} / {_fmt(mean, sig)} / {_fmt(hi, sig)}"


def _per_muscle_table(conv: dict) -> str:
    rows = []
    for m in conv["muscles"]:
        poses = m.get("poses") or []
        dens = [_f(p.get("density_converged")) for p in poses]
        rows.append([
            _e(m["name"]),
            _e(_broad_reason(m)) or "no",
            str(len(poses)),
            _mmm([_combined_moment(conv, p) for p in poses]),
            _mmm([_f(p.get("e_a_moment_Nm")) for p in poses]),
            _mmm([_f(p.get("e_r_moment_pct")) for p in poses]),
            _mmm(dens),
            str(sum(1 for v in dens if not math.isfinite(v))),
        ])
    head = ["Muscle", "broad", "poses", "||M_large|| (N m) min / mean / max",
            "e<sub>a</sub> moment (N m) min / mean / max",
            "e<sub>r</sub> moment (%) min / mean / max",
            "converged density (lines/mm) min / mean / max", "not converged"]
    return _table(head, rows, num_from=2)


def _rom_section(conv: dict, fig5: list[str], fig6: list[str]) -> str:
    st = conv.get("settings") or {}
    others = _others_label(conv)
    main = st.get("scheme", "equal-area")
    joint = _about(conv) == "joint"
    names = _pose_names(conv)
    parts = [f"<h2>Range of motion: the reference pose and the {_e(others)} "
             "(cf. Fig. 5, Fig. 6)</h2>"]
    intro = (f"<p>{len(names)} poses: the reference pose and {len(names) - 1} {_e(others)}")
    if st.get("kinematic_model"):
        intro += f", moved by the kinematic model <code>{_e(st['kinematic_model'])}</code>"
    intro += (". The chapter analysed the reference pose and the nine extreme poses of Table 2 "
              f"(one coordinate at a time) on {thesis.N_SAMPLES} samples, "
              f"{thesis.N_SAMPLES * thesis.N_POSES_PER_SAMPLE} poses in all; here there is one "
              "sample, so minima and maxima are over the poses only. Moments and errors are "
              + ("<b>about the joint centres</b> (not the attachment centroids)." if joint
                 else "about the attachment centroids, as in the chapter.") + "</p>")
    parts.append(intro)
    notes = st.get("kinematics_notes") or []
    if notes:
        parts.append("<p>Kinematics notes:</p><ul>"
                     + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>")
    parts.append("<h3>Poses (cf. Table 2)</h3>"
                 "<p>The value each pose gives its coordinate, the chapter's Table 2 value, and "
                 "a note where Table 2 lies outside the model's range and was clipped to it. "
                 "The last columns summarise the muscles in that pose (mean e<sub>r</sub> over "
                 "the muscles counted as in the table of relative errors below).</p>"
                 + _pose_table(conv))
    # converged densities
    ch = thesis.HEADLINE["convergence_density_per_mm"]
    ch_s = (f"{ch['mean']} &plusmn; {ch['sd']} (max {ch['max']}), all muscles in all "
            f"{thesis.N_SAMPLES * thesis.N_POSES_PER_SAMPLE} poses")
    rows = []
    for multi in (False, True):
        who = "muscles with more than one line" if multi else "all muscles"
        for which, lab in (("all", "all poses"), ("reference", "reference pose"),
                           ("others", others)):
            rows.append(_density_row(f"{who}, {lab}", _density_values(conv, which, multi),
                                     ch_s if which == "all" else ""))
    head = ["Muscle-poses", "count", "converged", "mean &plusmn; SD (lines/mm)",
            "max (lines/mm)", "not converged", "chapter (lines/mm)"]
    parts.append(
        f"<h3>Converged line densities over muscles and poses (cf. {ch['mean']} &plusmn; "
        f"{ch['sd']} lines/mm)</h3>"
        f"<p>The smallest density from which the relative moment error stays below "
        f"{100 * ch['tolerance']:.0f}% ({_e(main)} scheme), mean &plusmn; sample SD and maximum "
        "over the muscle-pose pairs that converged on the density grid; \"not converged\" "
        "counts the pairs that did not. Single-line muscles (rank(A) = 1 in the reference pose: "
        "every line has the same wrench, so any n is exact) converge at the first density of "
        "the grid by construction; the lower rows leave them out.</p>"
        + _table(head, rows, num_from=1)
    )
    # relative errors
    rows = [
        _er_row(conv, "reference", False, "reference pose, all muscles",
                thesis.REFERENCE_POSE["e_r_overall_pct"]),
        _er_row(conv, "reference", True, "reference pose, broad muscles",
                thesis.REFERENCE_POSE["e_r_broad_pct"]),
        _er_row(conv, "others", False, f"{others}, all muscles",
                thesis.EXTREME_POSES["e_r_overall_pct"]),
        _er_row(conv, "others", True, f"{others}, broad muscles",
                thesis.EXTREME_POSES["e_r_broad_pct"]),
    ]
    head = ["Poses, muscles", "muscles", "mean e<sub>r</sub> (%)",
            "range of the muscle values (%) (min - max muscle)", "chapter", "left out (why)"]
    broad = [f"{_e(m['name'])} ({_e(r)})" for m in conv["muscles"] if (r := _broad_reason(m))]
    parts.append(
        "<h3>Relative moment errors, reference pose vs the "
        f"{_e(others)} (cf. 40% and 42%)</h3>"
        "<p>e<sub>r</sub> of the moment part of Y between the large and the reduced "
        "representation. Per muscle: e<sub>r</sub> in the reference pose, or its mean over "
        f"the {_e(others)}; then the mean over the muscles and the range of the muscle values, "
        "as the chapter reports them. As in the chapter, muscles whose moment ||M_large|| "
        f"(in the reference pose, or its mean over the {_e(others)}) is below "
        f"{thesis.NEGLIGIBLE_MOMENT_NM:g} N m are left out (the chapter left out Tibialis "
        "Anterior, Tibialis Posterior and Adductor Longus); so are single-line muscles (exact "
        "with one line) and muscles with no judged moment. <b>Broad muscles</b>, by the rule "
        f"used here: a plane attachment, or a longest attachment dimension above "
        f"{BROAD_LONGEST_MM:g} mm. Here: {'; '.join(broad) if broad else 'none'}. The chapter's "
        f"broad muscles: {_e(', '.join(thesis.BROAD_MUSCLES))}."
        + (" The chapter's values are about the attachment centroids, these about the joint "
           "centres." if joint else "") + "</p>"
        + _table(head, rows, num_from=1)
    )
    # figures
    cap_about = ("about the joint centres the muscle spans" if joint
                 else "about the centroids of the origin (O) and insertion (I) attachments")
    parts.append(f"<h3>Muscle moments in the {_e(others)} (cf. Fig. 5)</h3>")
    if fig5:
        for rel in fig5:
            parts.append(
                f"<figure><img src='{_e(rel)}' alt='moments in the {_e(others)}'><figcaption>"
                f"Norms of the muscle moments {cap_about}, large (blue) and reduced (orange) "
                f"representation. Bars: mean over the {_e(others)}; whiskers: min-max over poses "
                "(the reference pose excluded, as in the chapter's Fig. 5); diamonds: the "
                "reference pose (Fig. 4; filled: large, open: reduced).</figcaption></figure>"
            )
    else:
        parts.append("<p>No muscle has a judged moment, so there is no moment to compare.</p>")
    parts.append(f"<h3>Absolute moment errors, reference pose vs {_e(others)} (cf. Fig. 6)</h3>")
    if fig6:
        for rel in fig6:
            parts.append(
                f"<figure><img src='{_e(rel)}' alt='absolute moment errors'><figcaption>"
                f"e<sub>a</sub> = ||M_large - M_reduced|| {cap_about}: grey, the reference pose "
                f"(one sample, one value); red, the mean over the {_e(others)} with min-max "
                "whiskers. Single-line muscles (rank(A) = 1, e<sub>a</sub> = 0 by construction) "
                "are left out.</figcaption></figure>"
            )
    else:
        parts.append("<p>No muscle with more than one line has a judged moment, so there is no "
                     "error to show.</p>")
    parts.append(
        "<h3>Per muscle over all poses</h3>"
        "<p>Minimum / mean / maximum over all poses (reference included) of the stacked moment "
        "||M_large|| that e<sub>r</sub> is relative to, of e<sub>a</sub> and e<sub>r</sub> of "
        "the moments, and of the converged density.</p>" + _per_muscle_table(conv)
    )
    return "\n".join(parts)


# -- classification agreement -----------------------------------------------------------------------
def _yes_no(v: Any) -> str:
    if v is None:
        return "&ndash;"
    return "<span class='ok'>yes</span>" if v else "<span class='bad'>no</span>"


def _pct_text(k: Any, pct: Any, of: Any) -> str:
    p = _f(pct)
    return f"{_int(k)} of {_int(of)} ({p:.1f}%)" if math.isfinite(p) else f"{_int(k)} of {_int(of)}"


def _confusion_table(matrix: dict, row_head: str) -> str:
    cols: list[str] = []
    for r in matrix.values():
        cols += [c for c in r if c not in cols]
    rows = []
    for e, r in matrix.items():
        total = sum(int(r.get(c, 0)) for c in cols)
        rows.append([_e(e), *(str(int(r.get(c, 0))) for c in cols), str(total)])
    totals = [str(sum(int(r.get(c, 0)) for r in matrix.values())) for c in cols]
    rows.append(["<b>total</b>", *totals, str(sum(int(t) for t in totals))])
    return _table([row_head, *(_e(c) for c in cols), "total"], rows, num_from=1)


def _agreement_section(conv: dict) -> str:
    ca = conv.get("classification_agreement")
    if not isinstance(ca, dict):
        return ""
    s = ca.get("summary") or {}
    rows_in = ca.get("rows") or []
    labels = ca.get("labels", "expert labels")
    parts = [f"<h2>Automatic attachment shapes vs {_e(labels)}</h2>",
             "<p>musdisc's automatic classification of every origin and insertion area (all "
             "sub-areas of a side together, with the muscle's threshold overrides) against the "
             "labels given by the dataset's authors. <i>Exact</i>: the same shape and line order "
             "(a line-like area, \"LineArea (k)\", accepts a plane or a line of order k); "
             "<i>category</i>: point / line / plane, line order ignored. A side with fewer "
             "distinct points than its label needs (1 for a point, k + 1 for a line of order k, "
             "3 for an area) cannot be classified as labelled whatever its true shape.</p>"]
    info = [
        ["sides compared (with a label)", _int(s.get("compared"))],
        ["sides without a label", _int(s.get("unlabelled"))],
        ["exact agreement", _pct_text(s.get("agree"), s.get("agree_pct"), s.get("compared"))],
        ["category agreement (point / line / plane)",
         _pct_text(s.get("agree_category"), s.get("agree_category_pct"), s.get("compared"))],
        ["sides with enough points for their label", _int(s.get("enough_points"))],
        ["exact agreement over those",
         _pct_text(s.get("agree_enough"), s.get("agree_enough_pct"), s.get("enough_points"))],
        ["sides with too few points", _int(s.get("too_few_points"))],
        ["shared labels (one label for several parts): the union agrees",
         _pct_text(s.get("groups_agree"), s.get("groups_agree_pct"), s.get("groups"))],
    ]
    parts.append("<h3>Agreement summary</h3>" + _table(["Quantity", "Value"], info))
    few = s.get("too_few_points_rows") or []
    if few:
        parts.append("<p class='small'>Sides with too few points for their label: "
                     + _e(", ".join(str(x) for x in few)) + ".</p>")
    if isinstance(s.get("confusion"), dict):
        parts.append("<h3>Confusion matrix (rows: label as a musdisc class; columns: musdisc's "
                     "shape)</h3>" + _confusion_table(s["confusion"], "label"))
    if isinstance(s.get("confusion_category"), dict):
        parts.append("<h3>Point / line / plane confusion matrix</h3><p class='small'>A "
                     "LineArea label counts as a plane where musdisc says plane, as a line "
                     "otherwise.</p>" + _confusion_table(s["confusion_category"], "label"))
    rows = []
    for r in rows_in:
        ext = " &times; ".join(_fmt(v) for v in r.get("extents_mm") or []) or "&ndash;"
        rows.append([
            _e(r.get("muscle", "")), _e(r.get("side", "")), _int(r.get("n_points")), ext,
            _e(r.get("label") if r.get("label") is not None else "-"),
            _e(r.get("expected") or "-"), _e(r.get("shape", "")),
            _yes_no(r.get("agree")), _yes_no(r.get("agree_category")),
            _yes_no(r.get("enough_points")), _e(r.get("note", "")),
        ])
    head = ["Muscle", "Side", "points", "extents (mm)", "label", "expected", "musdisc", "exact",
            "category", "enough points", "note"]
    parts.append(f"<h3>Per muscle and side</h3><details><summary>{len(rows)} sides (click to "
                 "open)</summary>" + _table(head, rows) + "</details>")
    return "\n".join(parts)


def _geometry_section(conv: dict, fig2: dict[str, str]) -> str:
    parts = [
        "<h2>Attachment areas and lines of action (cf. Fig. 2)</h2>",
        "<p>Digitised attachment points (dots), fitted planes (translucent polygons), fitted "
        "lines (thick curves) and centroids (crosses); the reduced lines of action (thick, dark "
        f"red) and at most {MAX_LARGE_LINES_DRAWN} of the large ones (thin, grey), on the bones "
        "near the muscle (light grey). Millimetres, reference pose.</p>",
    ]
    for m in conv["muscles"]:
        if m["name"] in fig2:
            parts.append(
                f"<figure><img src='{_e(fig2[m['name']])}' alt='geometry of {_e(m['name'])}'>"
                f"<figcaption>{_e(m['name'])}</figcaption></figure>"
            )
    return "\n".join(parts)


def _page(conv: dict, fig2: dict, fig3: dict, fig4: list, mgs: dict,
          fig5: list | None = None, fig6: list | None = None) -> str:
    ds = conv.get("dataset") or {}
    title = f"musdisc report: {_e(ds.get('name', ''))}"
    body = "\n".join(
        [
            _header(conv),
            _how_to_read(conv),
            _table1_section(conv),
            _fits_section(conv),
            _agreement_section(conv),
            _convergence_section(conv, fig3),
            _errors_section(conv, fig4, mgs),
            _rom_section(conv, fig5 or [], fig6 or []) if _several_poses(conv) else "",
            _geometry_section(conv, fig2),
            f"<hr><p class='small'>Method and reference numbers: {_e(thesis.CITATION)}</p>",
        ]
    )
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{title}</title><style>{_CSS}</style></head><body>\n{body}\n</body></html>\n"
    )


# -- entry point ---------------------------------------------------------------------------------
def write_report(out_dir: Path, *, progress: bool = False) -> Path:
    """Write ``out_dir/report.html`` and its figures in ``out_dir/figures/``; return the page.

    Reads ``out_dir/convergence.json`` and ``out_dir/geometry.npz``. The page and figures are
    written to temporary names and moved into place at the end, so a failure leaves neither a
    partial page nor partial figures (an earlier report, if any, is kept intact).
    Raises :class:`~musdisc.errors.MissingFileError` when an input is absent and
    :class:`~musdisc.errors.MalformedFileError` when it cannot be read.
    """
    out_dir = Path(out_dir)
    conv, geom = _load(out_dir)
    tmp_figs = Path(tempfile.mkdtemp(prefix=".report-figures-", dir=out_dir))
    tmp_html: str | None = None
    try:
        try:
            page, names = _render(conv, geom, tmp_figs, progress)
        except (KeyError, TypeError, IndexError) as exc:
            raise MalformedFileError(
                f"{out_dir / 'convergence.json'} does not follow the convergence.json schema "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        fd, tmp_html = tempfile.mkstemp(prefix=".report-", suffix=".html.tmp", dir=out_dir)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(page)
        os.chmod(tmp_html, 0o644)  # mkstemp makes it private; a report is for reading
        figs_dir = out_dir / "figures"
        figs_dir.mkdir(exist_ok=True)
        for old in figs_dir.iterdir():
            if old.name.startswith(_FIGURE_PREFIXES) and old.suffix == ".png" \
                    and old.name not in names:
                old.unlink()
        for name in names:
            os.replace(tmp_figs / name, figs_dir / name)
        target = out_dir / "report.html"
        os.replace(tmp_html, target)
        tmp_html = None
        return target
    finally:
        if tmp_html is not None and os.path.exists(tmp_html):
            os.unlink(tmp_html)
        shutil.rmtree(tmp_figs, ignore_errors=True)


def _render(conv: dict, geom: dict, tmp: Path, progress: bool) -> tuple[str, list[str]]:
    muscles = conv["muscles"]
    meshes = _meshes(geom)
    mgs = {m["name"]: _muscle_geometry(geom, m["name"]) for m in muscles}
    fig2: dict[str, str] = {}
    fig3: dict[str, str] = {}
    names: list[str] = []
    it = list(enumerate(muscles))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="report figures", unit="muscle")
    for i, m in it:
        slug = f"{i:02d}_{_slug(m['name'])}"
        n3 = f"fig3_{slug}.png"
        _fig3(conv, m, tmp / n3)
        fig3[m["name"]] = f"figures/{n3}"
        n2 = f"fig2_{slug}.png"
        _fig2(m, mgs[m["name"]], meshes, tmp / n2)
        fig2[m["name"]] = f"figures/{n2}"
        names += [n3, n2]
    about = _about(conv)
    several = _several_poses(conv)
    groups = _fig4_groups(conv)
    fig4: list[str] = []
    pages = [groups[k:k + FIG4_GROUPS_PER_PAGE]
             for k in range(0, len(groups), FIG4_GROUPS_PER_PAGE)]
    for j, chunk in enumerate(pages):
        n4 = f"fig4_{j + 1:02d}.png"
        label = f", part {j + 1} of {len(pages)}" if len(pages) > 1 else ""
        _fig4(chunk, tmp / n4, label, about=about, pose_text="reference pose" if several else "")
        fig4.append(f"figures/{n4}")
        names.append(n4)
    fig5: list[str] = []
    fig6: list[str] = []
    if several:
        others = _others_label(conv)
        n_others = max(len(_split_poses(m)[1]) for m in muscles)
        rom = _moment_groups(conv)
        # e_a of a single-line muscle is zero by construction: Fig. 6 leaves them out
        for prefix, draw, out, gs in (
            ("fig5", _fig5, fig5, rom),
            ("fig6", _fig6, fig6, [g for g in rom if not g["single_line"]]),
        ):
            pages = [gs[k:k + ROM_GROUPS_PER_PAGE] for k in range(0, len(gs), ROM_GROUPS_PER_PAGE)]
            for j, chunk in enumerate(pages):
                label = f", part {j + 1} of {len(pages)}" if len(pages) > 1 else ""
                name = f"{prefix}_{j + 1:02d}.png"
                draw(chunk, tmp / name, label, about=about, others=others, n_others=n_others)
                out.append(f"figures/{name}")
                names.append(name)
    return _page(conv, fig2, fig3, fig4, mgs, fig5, fig6), names
