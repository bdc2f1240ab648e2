"""Fig. 2 analogues of the convergence report: one muscle's digitised attachment points, fitted
areas and centroids, its reduced lines of action and some of its large ones, on the nearby bone
surfaces, in 3-D (millimetres, reference pose)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from musdisc.report.figures import figure, save

__all__ = ["MAX_LARGE_LINES_DRAWN", "MAX_MESH_FACES", "fig2"]

#: At most this many large lines are drawn in a 3-D figure.
MAX_LARGE_LINES_DRAWN = 60
#: At most this many mesh faces are drawn in a 3-D figure.
MAX_MESH_FACES = 4000
_SIDE_COLOR = {"origin": "#c0392b", "insertion": "#2c6fbb", "via": "#2e8b57"}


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


def fig2(muscle: dict, mg: dict, meshes: list, path: Path) -> None:
    """The muscle's stored geometry ``mg`` (:func:`~musdisc.report.run_data.muscle_geometry`) on
    the bone ``meshes`` near it."""
    with figure(figsize=(8.4, 7.6)) as fig:
        _draw_fig2(fig.add_subplot(projection="3d"), muscle, mg, meshes)
        save(fig, path)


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
