"""The study report's figures, from ``study.json`` (:func:`study_figures` draws them all into
``figures/``): ``contact_forces.png`` (hip, knee and ankle contact force of every model level and
their mean +/- SD over Mod1-Mod5, BW vs % gait cycle), ``peak_errors.png`` (the chapter's Fig. 3;
SD error bars across trials), ``trial_curves.png`` (with several trials: each trial's Mod1 and
Mod5 curves and their mean +/- SD across trials), ``lines_per_muscle.png`` (the chapter's Fig. 2:
lines of action of the major muscles per level),
``lines_3d.png`` (Mod1 and Mod5 lines of the muscles with the most lines, reference pose) and
``hip_plausibility.png`` (hip peaks against OrthoLoad's in-vivo walking loads and OpenSim's
gait2392 result)."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np
from mpl_toolkits.mplot3d import Axes3D

from musdisc.report.figures import figure, save_atomic

__all__ = ["MAJOR", "OPENSIM_GAIT2392_HIP_BW", "mod_levels", "study_figures"]

#: OpenSim's gait2392 hip contact peak for this trial (BW), as the issue quotes it
OPENSIM_GAIT2392_HIP_BW = 3.56
#: how many muscles the lines-per-muscle figure shows (those with the most Mod5 lines)
MAJOR = 16
#: resolution of the study's figures (dots per inch)
_DPI = 100


def mod_levels(res: dict) -> list[dict]:
    """The levels Mod1-Mod5 of the study (without the published model)."""
    return [r for r in res["levels"] if r["level"].startswith("Mod")]


def study_figures(res: dict, out: Path) -> list[str]:
    """Draws the figures into ``out/figures``; returns the names (without ``.png``) drawn."""
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    made = []
    for name, draw in (
        ("contact_forces", _contact_forces),
        ("peak_errors", _peak_errors),
        ("trial_curves", _trial_curves),
        ("lines_per_muscle", _lines_per_muscle),
        ("lines_3d", _lines_3d),
        ("hip_plausibility", _hip_plausibility),
    ):
        if draw(res, figs / f"{name}.png"):
            made.append(name)
    return made


def _contact_forces(res: dict, path: Path) -> bool:
    pct = np.array(res["percent"])
    t0, t1 = res["window_s"]
    mods = [n for n in res["curves_BW"] if n.startswith("Mod")]
    n = len(res["joints"])
    with figure(figsize=(4.2 * n, 3.6), constrained_layout=True) as fig:
        axes = fig.subplots(1, n, squeeze=False)
        for jk, (ax, j) in enumerate(zip(axes[0], res["joints"], strict=True)):
            stack = np.array([np.array(res["curves_BW"][m])[:, jk] for m in mods])
            mean, sd = stack.mean(axis=0), stack.std(axis=0)
            ax.fill_between(pct, mean - sd, mean + sd, color="0.8", label="Mod1-Mod5 mean +/- SD")
            for name, c in res["curves_BW"].items():
                lab = name if name.startswith("Mod") else "published"
                ls = "-" if name.startswith("Mod") else ":"
                ax.plot(pct, np.array(c)[:, jk], ls, label=lab, lw=2.0 if name == "Mod5" else 1.0)
            ax.plot(pct, mean, "k--", lw=1.2, label="mean")
            ax.set_title(j)
            ax.set_xlabel(f"% gait cycle ({t0:.3f}-{t1:.3f} s)")
            ax.set_ylabel("contact force (BW)")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7)
        save_atomic(fig, path, _DPI)
    return True


def _trial_curves(res: dict, path: Path) -> bool:
    """Several trial cycles: per joint, each trial's Mod1 and Mod5 curves (thin) and their mean
    +/- SD band across the trials (on 0-100% of the cycle)."""
    trials = res.get("trials", [])
    if len(trials) < 2:
        return False
    grid = np.array(res["percent_grid"])
    mods = [n for n in res["mean_curves_BW"] if n.startswith("Mod")]
    shown = (mods[0], mods[-1])
    n = len(res["joints"])
    with figure(figsize=(4.2 * n, 3.6), constrained_layout=True) as fig:
        axes = fig.subplots(1, n, squeeze=False)
        for jk, (ax, j) in enumerate(zip(axes[0], res["joints"], strict=True)):
            for name, colour in zip(shown, ("tab:orange", "tab:blue"), strict=True):
                mean = np.array(res["mean_curves_BW"][name])[:, jk]
                sd = np.array(res["sd_curves_BW"][name])[:, jk]
                ax.fill_between(grid, mean - sd, mean + sd, color=colour, alpha=0.2, lw=0)
                ax.plot(grid, mean, color=colour, lw=2, label=f"{name} mean +/- SD")
                for t in trials:
                    ax.plot(
                        t["percent"], np.array(t["curves_BW"][name])[:, jk], color=colour, lw=0.6, alpha=0.7
                    )
            ax.set_title(f"{j}: {len(trials)} trial cycles")
            ax.set_xlabel("% gait cycle")
            ax.set_ylabel("contact force (BW)")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7)
        save_atomic(fig, path, _DPI)
    return True


def _peak_errors(res: dict, path: Path) -> bool:
    with figure(figsize=(7, 3.6), constrained_layout=True) as fig:
        ax = fig.subplots()
        kinds = [
            f"{kind} {k + 1}" for kind, peaks in res["levels"][0]["joints"].items() for k in range(len(peaks))
        ]
        rows = [r for r in res["levels"] if r["level"] != "Mod5"]
        width = 0.8 / len(rows)
        for li, r in enumerate(rows):
            ys = [p["rel_error_pct"] for peaks in r["joints"].values() for p in peaks]
            # the spread across trials: SD error bars (none for one trial)
            sd = [p.get("rel_error_pct_sd", 0.0) for peaks in r["joints"].values() for p in peaks]
            ax.bar(
                np.arange(len(kinds)) + li * width,
                ys,
                width,
                yerr=sd if any(sd) else None,
                capsize=2,
                label=r["level"][:24],
            )
        ax.set_xticks(np.arange(len(kinds)) + 0.4 - width / 2, kinds)
        ax.set_ylabel("(F_Mod5 - F_Modi) / F_Mod5 (%)")
        ax.axhline(0, color="k", lw=0.6)
        ax.legend(fontsize=7)
        ax.set_title("relative errors at the peaks (the chapter's Fig. 3)")
        save_atomic(fig, path, _DPI)
    return True


def _lines_per_muscle(res: dict, path: Path) -> bool:
    muscles = sorted(res["muscles"], key=lambda m: -res["muscles"][m]["levels"][-1])[:MAJOR]
    with figure(figsize=(max(6, 0.6 * len(muscles)), 3.8), constrained_layout=True) as fig:
        ax = fig.subplots()
        ml = mod_levels(res)
        width = 0.8 / max(len(ml), 1)
        for li, r in enumerate(ml):
            ax.bar(
                np.arange(len(muscles)) + li * width,
                [r["lines_per_muscle"][m] for m in muscles],
                width,
                label=r["level"],
            )
        ax.set_xticks(np.arange(len(muscles)) + 0.4 - width / 2, muscles, rotation=35, ha="right", fontsize=7)
        ax.set_ylabel("lines of action")
        shown = (
            "all" if len(muscles) == len(res["muscles"]) else f"the {len(muscles)} with the most Mod5 lines"
        )
        ax.set_title(f"lines of action per muscle and level ({shown}; the chapter's Fig. 2)", fontsize=9)
        ax.legend(fontsize=7, ncol=len(ml))
        save_atomic(fig, path, _DPI)
    return True


def _lines_3d(res: dict, path: Path) -> bool:
    fl = res.get("figure_lines")
    if not (fl and fl["muscles"]):
        return False
    with figure(figsize=(10, 5), constrained_layout=True) as fig:
        for pi, level in enumerate(("Mod1", "Mod5")):
            ax = cast(Axes3D, fig.add_subplot(1, 2, pi + 1, projection="3d"))
            allp = []
            for ci, (m, d) in enumerate(fl["muscles"].items()):
                lines = np.array(d[level])
                allp.append(lines.reshape(-1, 3))
                for k, line in enumerate(lines):
                    # dataset frame: x anterior, y up, z right -> plot (z, x, y) with y vertical
                    ax.plot(
                        line[:, 2],
                        line[:, 0],
                        line[:, 1],
                        color=f"C{ci}",
                        lw=0.8,
                        label=f"{m} ({len(lines)})" if k == 0 else None,
                    )
            for name, c in fl["joint_centres"].items():
                # mplot3d's stub types zs as a scalar; a list of one point is what it takes
                ax.scatter([c[2]], [c[0]], [c[1]], color="k", s=14)  # pyright: ignore[reportArgumentType]
                ax.text(c[2], c[0], c[1], f" {name}", fontsize=6)
            p = np.vstack(allp)
            mid, half = (p.max(0) + p.min(0)) / 2, (p.max(0) - p.min(0)).max() / 2
            ax.set_xlim(mid[2] - half, mid[2] + half)
            ax.set_ylim(mid[0] - half, mid[0] + half)
            ax.set_zlim(mid[1] - half, mid[1] + half)
            ax.set_xlabel("z (m, right)", fontsize=7)
            ax.set_ylabel("x (m, anterior)", fontsize=7)
            ax.set_zlabel("y (m, up)", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.set_title(f"{level}: lines of action, reference pose", fontsize=9)
            ax.legend(fontsize=6, loc="upper left")
        save_atomic(fig, path, _DPI)
    return True


def _hip_plausibility(res: dict, path: Path) -> bool:
    ol = res.get("orthoload_hip_pct_BW")
    hip = [j for j in res["joints"] if j.startswith("hip")]
    if not (ol and hip):
        return False
    with figure(figsize=(6.5, 3.4), constrained_layout=True) as fig:
        ax = fig.subplots()
        lv = [r["level"][:14] for r in res["levels"]]
        peaks = [100 * max(p["peak_BW"] for p in r["joints"]["hip"]) for r in res["levels"]]
        ax.bar(lv, peaks, color="tab:blue", label="musdisc hip peak")
        ax.axhspan(
            ol["mean"] - ol["sd"],
            ol["mean"] + ol["sd"],
            color="tab:green",
            alpha=0.25,
            label=f"OrthoLoad walking {ol['mean']:.0f} +/- {ol['sd']:.0f} %BW",
        )
        ax.axhline(
            100 * OPENSIM_GAIT2392_HIP_BW,
            color="k",
            ls="--",
            lw=1,
            label=f"OpenSim gait2392 ({100 * OPENSIM_GAIT2392_HIP_BW:.0f} %BW)",
        )
        ax.set_ylabel("hip contact force peak (%BW)")
        ax.tick_params(axis="x", labelsize=7)
        ax.legend(fontsize=7)
        save_atomic(fig, path, _DPI)
    return True
