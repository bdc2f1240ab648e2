"""The tables of the convergence report's range-of-motion section (runs with several poses), from
convergence.json: the poses next to the chapter's Table 2, the converged densities and the
relative moment errors over muscles and poses next to the chapter's numbers, and min / mean / max
per muscle over the poses."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from markupsafe import Markup

from musdisc.report.layout import DASH, markup, num, number, span
from musdisc.report.moments import broad_reason, combined_moment, muscle_er, stats
from musdisc.report.run_data import others_label, pose_names, rom_poses, single_line
from musdisc.studies import thesis

__all__ = [
    "DENSITY_HEAD",
    "ER_HEAD",
    "PER_MUSCLE_HEAD",
    "POSE_HEAD",
    "density_rows",
    "er_rows",
    "per_muscle_rows",
    "pose_rows",
]

Row = list[Any]

# Table 2 rows by the coordinate names of the kinematic models (OpenSim and TLEM names).
_TABLE2_KEYS = (("hip_flex", 0), ("hip_add", 1), ("hip_rot", 2), ("knee", 3), ("ankle", 4))

POSE_HEAD = ["Pose", "Coordinate", "value (deg)", "Table 2 (deg)", "note", "muscles",
             "not converged", "mean converged density (lines/mm)",
             Markup("mean e<sub>r</sub> moment (%) (muscles)")]
DENSITY_HEAD = ["Muscle-poses", "count", "converged", "mean \u00b1 SD (lines/mm)",
                "max (lines/mm)", "not converged", "chapter (lines/mm)"]
ER_HEAD = ["Poses, muscles", "muscles", Markup("mean e<sub>r</sub> (%)"),
           "range of the muscle values (%) (min - max muscle)", "chapter", "left out (why)"]
PER_MUSCLE_HEAD = ["Muscle", "broad", "poses", "||M_large|| (N m) min / mean / max",
                   Markup("e<sub>a</sub> moment (N m) min / mean / max"),
                   Markup("e<sub>r</sub> moment (%) min / mean / max"),
                   "converged density (lines/mm) min / mean / max", "not converged"]


def _table2_text(pose_name: str, coordinate: str | None) -> str:
    """The chapter's Table 2 value of an extreme pose, from the coordinate's name."""
    c = (coordinate or "").lower()
    end = "min" if pose_name.endswith("_min") else "max" if pose_name.endswith("_max") else ""
    for key, k in _TABLE2_KEYS:
        if key in c and end:
            row = thesis.TABLE2[k]
            return f"{row[end + '_deg']:g} ({row['joint']} {row['dof']})"
    return DASH


def pose_rows(conv: dict) -> list[Row]:
    """Per pose: its coordinate and value, Table 2's value, clipping, and the muscles in it."""
    rows = []
    for name in pose_names(conv):
        found = [(m, p) for m in conv["muscles"] for p in m.get("poses") or []
                 if p.get("pose") == name]
        p0 = found[0][1]
        dens = [number(p.get("density_converged")) for _, p in found]
        md, _, _, _, cnt = stats(dens)
        ers = []
        for m, p in found:
            ml = combined_moment(conv, p)
            er = number(p.get("e_r_moment_pct"))
            if not single_line(m) and math.isfinite(er) and math.isfinite(ml) \
                    and ml >= thesis.NEGLIGIBLE_MOMENT_NM:
                ers.append(er)
        me, _, _, _, ecnt = stats(ers)
        note = str(p0.get("note") or "")
        rows.append([
            name,
            p0.get("coordinate") or ("all at their reference value" if name == "reference"
                                     else "") or DASH,
            num(p0.get("value_deg"), 4) if p0.get("value_deg") is not None else DASH,
            _table2_text(name, p0.get("coordinate")),
            markup("{}: {}", span("bad", "clipped"), note) if note else "",
            str(len(found)),
            str(len(found) - cnt),
            f"{md:.3f}" if cnt else DASH,
            f"{me:.1f} ({ecnt})" if ecnt else DASH,
        ])
    return rows


def _density_values(conv: dict, which: str, multi_only: bool) -> list[float]:
    return [
        number(p.get("density_converged"))
        for m in conv["muscles"]
        if not (multi_only and single_line(m))
        for p in rom_poses(m, which)
    ]


def _density_row(label: str, vals: list[float], chapter: str) -> Row:
    mean, sd, _, dmax, cnt = stats(vals)
    n_not = sum(1 for v in vals if not math.isfinite(v))
    ms = f"{mean:.3f} \u00b1 {sd:.3f}" if cnt else DASH
    mx = f"{dmax:.2f}" if cnt else DASH
    return [label, str(len(vals)), str(cnt), ms, mx, str(n_not), chapter]


def density_rows(conv: dict) -> list[Row]:
    """Converged densities over all muscles and over the multi-line ones, in all poses, the
    reference pose and the other poses, next to the chapter's."""
    ch = thesis.HEADLINE["convergence_density_per_mm"]
    ch_s = (f"{ch['mean']} \u00b1 {ch['sd']} (max {ch['max']}), all muscles in all "
            f"{thesis.N_SAMPLES * thesis.N_POSES_PER_SAMPLE} poses")
    rows = []
    for multi in (False, True):
        who = "muscles with more than one line" if multi else "all muscles"
        for which, lab in (("all", "all poses"), ("reference", "reference pose"),
                           ("others", others_label(conv))):
            rows.append(_density_row(f"{who}, {lab}", _density_values(conv, which, multi),
                                     ch_s if which == "all" else ""))
    return rows


def _er_row(conv: dict, which: str, broad: bool, label: str, chapter: dict) -> Row:
    vals: list[tuple[float, str]] = []
    excluded: dict[str, list[str]] = {}
    for m in conv["muscles"]:
        if broad and not broad_reason(m):
            continue
        er, _, why = muscle_er(conv, m, which)
        if why:
            excluded.setdefault(why, []).append(m["name"])
        else:
            vals.append((er, m["name"]))
    if vals:
        mean = float(np.mean([v for v, _ in vals]))
        lo, hi = min(vals), max(vals)
        here = [str(len(vals)), f"{mean:.1f}", f"{lo[0]:.1f}-{hi[0]:.1f} ({lo[1]} - {hi[1]})"]
    else:
        here = ["0", DASH, DASH]
    ch = (f"{chapter['mean']:.0f}% ({chapter['min']:.0f}-{chapter['max']:.0f}%)"
          + (f"; {chapter['min_muscle']} - {chapter['max_muscle']}" if "min_muscle" in chapter else ""))
    exc = "; ".join(f"{why}: {', '.join(ms)}" for why, ms in excluded.items()) or "none"
    return [label, *here, ch, span("small", exc)]


def er_rows(conv: dict) -> list[Row]:
    """Mean and range of the per-muscle e_r, reference pose and other poses, all and broad
    muscles, next to the chapter's; who is left out and why."""
    others = others_label(conv)
    return [
        _er_row(conv, "reference", False, "reference pose, all muscles",
                thesis.REFERENCE_POSE["e_r_overall_pct"]),
        _er_row(conv, "reference", True, "reference pose, broad muscles",
                thesis.REFERENCE_POSE["e_r_broad_pct"]),
        _er_row(conv, "others", False, f"{others}, all muscles",
                thesis.EXTREME_POSES["e_r_overall_pct"]),
        _er_row(conv, "others", True, f"{others}, broad muscles",
                thesis.EXTREME_POSES["e_r_broad_pct"]),
    ]


def _mmm(vals: list[float], sig: int = 3) -> str:
    """'min / mean / max' of the finite values."""
    mean, _, lo, hi, cnt = stats(vals)
    if not cnt:
        return DASH
    return f"{num(lo, sig)} / {num(mean, sig)} / {num(hi, sig)}"


def per_muscle_rows(conv: dict) -> list[Row]:
    """Min / mean / max over all poses per muscle: stacked moment, e_a, e_r, converged density."""
    rows = []
    for m in conv["muscles"]:
        poses = m.get("poses") or []
        dens = [number(p.get("density_converged")) for p in poses]
        rows.append([
            m["name"],
            broad_reason(m) or "no",
            str(len(poses)),
            _mmm([combined_moment(conv, p) for p in poses]),
            _mmm([number(p.get("e_a_moment_Nm")) for p in poses]),
            _mmm([number(p.get("e_r_moment_pct")) for p in poses]),
            _mmm(dens),
            str(sum(1 for v in dens if not math.isfinite(v))),
        ])
    return rows
