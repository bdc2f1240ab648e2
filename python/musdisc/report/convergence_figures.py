"""The convergence report's figures from convergence.json: Fig. 3 analogues (the sweeps of one
muscle over the line density, both sampling schemes) and Figs. 4-6 analogues (bars of the moment
norms and errors of large and reduced representation, reference pose and extreme poses). Each
``figN`` draws one PNG; the page module chooses the groups and the file names."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from musdisc.report.figures import figure, save
from musdisc.report.layout import count, number
from musdisc.report.moments import stats
from musdisc.report.run_data import judged, numbers, reference_pose, schemes, vector_norm

__all__ = ["fig3", "fig4", "fig5", "fig6"]

#: Line styles of the sampling schemes in the convergence figures.
SCHEME_STYLE = {"strips": "--", "equal-area": "-"}
_ATT_COLOR = {"origin": "C0", "insertion": "C1"}


# -- Fig. 3 analogue: convergence --------------------------------------------------------------
def fig3(conv: dict, muscle: dict, path: Path) -> None:
    """One muscle's sweeps over the line density in the reference pose, both schemes: moments,
    moment errors, the convergence criterion, force and force error."""
    with figure(figsize=(12.5, 8.6)) as fig:
        _draw_fig3(fig, conv, muscle)
        save(fig, path)


def _draw_fig3(fig: Figure, conv: dict, muscle: dict) -> None:
    pose = reference_pose(muscle)
    tol = number(conv.get("settings", {}).get("tolerance", 0.05))
    main = conv.get("settings", {}).get("scheme", "equal-area")
    scheme_names = schemes(conv, muscle)
    (ax_m, ax_e), (ax_r, ax_f) = fig.subplots(2, 2)
    large = pose.get("large") or {}
    m_large = {
        "origin": vector_norm(large.get("moment_origin_Nm")),
        "insertion": vector_norm(large.get("moment_insertion_Nm")),
    }
    sides = [s for s in ("origin", "insertion") if judged(pose, s)]
    all_d: list[float] = []
    for scheme in scheme_names:
        sp = pose["schemes"][scheme]
        sw = sp.get("sweep") or {}
        d = numbers(sw.get("density"))
        if d.size == 0:
            continue
        all_d += [float(d.min()), float(d.max())]
        ls = SCHEME_STYLE.get(scheme, ":")
        for side in sides:
            c = _ATT_COLOR[side]
            ax_m.plot(d, numbers(sw.get(f"moment_{side}_norm_Nm")), ls=ls, color=c, lw=1.4,
                      label=f"||M_n|| {side} ({scheme})")
            ax_e.plot(d, numbers(sw.get(f"err_moment_{side}_Nm")), ls=ls, color=c, lw=1.4,
                      label=f"||M_large - M_n|| {side} ({scheme})")
        rel = 100.0 * numbers(sw.get("rel_err_max"))
        rel = np.where(rel > 0, rel, np.nan)
        ax_r.plot(d, rel, ls=ls, color="k", lw=1.4, label=f"max relative error ({scheme})")
        ax_f.plot(d, numbers(sw.get("force_norm_N")), ls=ls, color="C2", lw=1.4,
                  label=f"||F_n|| ({scheme})")
        dc = number(sp.get("density_converged"))
        for ax in (ax_m, ax_e, ax_r, ax_f):
            if math.isfinite(dc):
                ax.axvline(dc, color="0.35", ls=ls, lw=0.9)
        if math.isfinite(dc):
            ax_r.plot([], [], color="0.35", ls=ls, lw=0.9,
                      label=f"converged ({scheme}): {dc:.2f}/mm, n={count(sp.get('n_converged'))}")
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
    for scheme in scheme_names:
        sw = pose["schemes"][scheme].get("sweep") or {}
        d = numbers(sw.get("density"))
        if d.size:
            ax_fe.plot(d, numbers(sw.get("err_force_N")), ls=SCHEME_STYLE.get(scheme, ":"),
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
        for s in scheme_names
        for v in 100.0 * numbers((pose["schemes"][s].get("sweep") or {}).get("rel_err_max"))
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


# -- Fig. 4 analogue: large vs reduced moments ---------------------------------------------------
def _moments_about_text(about: str) -> str:
    if about == "joint":
        return ("about the joint centres (O bone / I bone: the moment on the origin / insertion "
                "bone, where they differ)")
    return "about the attachment centroids, O = origin, I = insertion"


def _bar_width(k: int) -> float:
    """Figure width (inches) for k groups of bars."""
    return max(6.0, 0.62 * k + 2.0)


def fig4(groups: list[dict], path: Path, page: str, *, about: str = "centroid",
         pose_text: str = "") -> None:
    """Bars of ||M_large|| and ||M_reduced|| per group with e_a above each pair (one page)."""
    with figure(figsize=(_bar_width(len(groups)), 5.6)) as fig:
        _draw_fig4(fig.add_subplot(), groups, page, about=about, pose_text=pose_text)
        save(fig, path)


def _group_axis(ax: Axes, groups: list[dict], ymax: float) -> None:
    """y from 0 to ``ymax``; one labelled tick per muscle group."""
    ax.set_ylim(0, ymax)
    ax.set_xticks(np.arange(len(groups), dtype=float))
    ax.set_xticklabels([g["label"] for g in groups], rotation=40, ha="right", fontsize=8)
    ax.set_xlim(-0.7, len(groups) - 0.3)


def _draw_fig4(ax: Axes, groups: list[dict], page: str, *, about: str = "centroid",
               pose_text: str = "") -> None:
    k = len(groups)
    x = np.arange(k, dtype=float)
    w = 0.38
    top = 0.0
    for off, key, color, lab in (
        (-w / 2, "large", "#4c72b0", "large representation ||M_large||"),
        (w / 2, "reduced", "#dd8452", "reduced representation ||M_reduced||"),
    ):
        st = [stats(g[key]) for g in groups]
        mean = np.array([s_[0] if s_[4] else 0.0 for s_ in st])
        ax.bar(x + off, mean, w, color=color, label=lab)
        top = max(top, float(np.max(mean)))
    top = top if top > 0 else 1.0
    for xi, g in zip(x, groups, strict=True):
        mean, _, _, _, cnt = stats(g["e_a"])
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
    st = [stats(v) for v in values]
    has = np.array([s_[4] > 0 for s_ in st])
    mean = np.array([s_[0] if s_[4] else 0.0 for s_ in st])
    lo = np.array([max(s_[0] - s_[2], 0.0) if s_[4] else 0.0 for s_ in st])
    hi = np.array([max(s_[3] - s_[0], 0.0) if s_[4] else 0.0 for s_ in st])
    return mean, lo, hi, has


def fig5(groups: list[dict], path: Path, page: str, *, about: str, others: str,
         n_others: int) -> None:
    """Moments over the other poses (mean, min-max) next to the reference pose (one page)."""
    with figure(figsize=(_bar_width(len(groups)), 6.0)) as fig:
        _draw_fig5(fig.add_subplot(), groups, page, about=about, others=others, n_others=n_others)
        save(fig, path)


def _draw_fig5(ax: Axes, groups: list[dict], page: str, *, about: str, others: str,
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


def fig6(groups: list[dict], path: Path, page: str, *, about: str, others: str,
         n_others: int) -> None:
    """e_a in the reference pose next to its mean and min-max over the other poses (one page)."""
    with figure(figsize=(_bar_width(len(groups)), 6.0)) as fig:
        _draw_fig6(fig.add_subplot(), groups, page, about=about, others=others, n_others=n_others)
        save(fig, path)


def _draw_fig6(ax: Axes, groups: list[dict], page: str, *, about: str, others: str,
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


