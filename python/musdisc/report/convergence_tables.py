"""The rows and numbers of the convergence report's tables and sentences, from convergence.json
(the range-of-motion section's are in :mod:`musdisc.report.rom_tables`): the header, the shapes
next to Table 1, the fits, the sampling schemes, the errors per muscle and pose, the force-error
finding, the comparison with the chapter's e_r, and the classification agreement. Cells are
plain values (the templates escape them) or :class:`~markupsafe.Markup` where a cell carries
markup of its own (a highlighted value, a sub- or superscript)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from markupsafe import Markup

from musdisc import __version__
from musdisc.report.layout import DASH, count, markup, num, number, span
from musdisc.report.moments import combined_moment, stats
from musdisc.report.run_data import (
    about,
    all_joint_centres,
    numbers,
    pose_names,
    reference_pose,
    schemes,
)
from musdisc.studies import thesis

__all__ = [
    "AGREEMENT_HEAD",
    "ERROR_HEAD",
    "FIT_HEAD",
    "SCHEME_HEAD",
    "TABLE1_HEAD",
    "agreement",
    "centres_text",
    "chapter_errors",
    "error_rows",
    "fit_rows",
    "force_finding",
    "header_info",
    "scheme_rows",
    "sweep_summary",
    "table1_rows",
]

Row = list[Any]

TABLE1_HEAD = ["Muscle", "Origin", "Insertion", "Via", "rank(A)", "min lines", "Table 1 row",
               "T1 origin", "T1 insertion", "T1 min elements", "agreement", "note"]
FIT_HEAD = ["Muscle", "Side", "Sub-area", "Shape", "points", "RMS (mm)", "max residual (mm)",
            "extents (mm)", "area / arc length"]
SCHEME_HEAD = ["Muscle", "Scheme", "n_large", "n_reduced", "converged density (lines/mm)",
               "n_converged", "e_a moment (N m)", "e_r moment (%)", "e_r force (%)"]
ERROR_HEAD = ["Muscle", "Pose", *SCHEME_HEAD[2:]]
AGREEMENT_HEAD = ["Muscle", "Side", "points", "extents (mm)", "label", "expected", "musdisc",
                  "exact", "category", "enough points", "note"]


def _shapes_label(shapes: list[str]) -> str:
    return " + ".join(thesis.SHAPE_LABELS.get(s, s) for s in shapes) if shapes else DASH


def _extents(values: list | None) -> str:
    return " \u00d7 ".join(num(v) for v in values or []) or DASH


def centres_text(conv: dict) -> str:
    """The joint centres of the run, for the sentences about about=joint."""
    return ", ".join(all_joint_centres(conv)) or "none stored"


# -- the header --------------------------------------------------------------------------------------
def _densities_text(d: list) -> str:
    a = numbers(d)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return DASH
    if a.size == 1:
        return f"{a[0]:g} lines/mm"
    steps = np.diff(np.sort(a))
    step = f", step {steps[0]:.3g}" if np.allclose(steps, steps[0]) else ""
    return f"{a.size} densities from {a.min():.3g} to {a.max():.3g} lines/mm{step}"


def _poses_text(conv: dict) -> str:
    names = pose_names(conv)
    kind = (conv.get("settings") or {}).get("poses")
    if kind == "rom":
        return (f"{len(names)}: the reference pose and {len(names) - 1} extreme poses of the "
                "range of motion (Table 2), one coordinate at a time")
    if len(names) <= 1:
        return f"1 ({names[0] if names else 'reference'})"
    return f"{len(names)}: {', '.join(names)}"


def _about_text(conv: dict) -> Any:
    if about(conv) == "joint":
        return markup("<b>the joint centres</b> the muscle spans (Chapter 4 style): {}",
                      centres_text(conv))
    return "the attachment centroids (Chapter 3)"


def header_info(conv: dict) -> list[Row]:
    """The rows (label, value) of the table under the title."""
    ds = conv.get("dataset") or {}
    st = conv.get("settings") or {}
    sig = sorted({v for m in conv["muscles"] if math.isfinite(v := number(m.get("sigma_N_per_cm2")))})
    sig_s = ", ".join(f"{v:g}" for v in sig) or DASH
    refs = conv.get("reference_points") or {}
    ref_s = "; ".join(
        f"{k} (on the {v.get('body', '?')}, "
        f"{', '.join(num(1000 * number(c), 4) for c in v.get('point_m', []))} mm)"
        for k, v in refs.items()
    ) or "none"
    info: list[Row] = [
        ["Dataset", ds.get("name", "")],
        ["Source", ds.get("source", "")],
        ["Synthetic", "yes" if ds.get("synthetic") else "no"],
        ["Computed with", f"musdisc {conv.get('musdisc_version', '?')}, {conv.get('created', '')}"],
        ["Report written by", f"musdisc {__version__}"],
        ["Main scheme", st.get("scheme", "")],
        ["Schemes compared", ", ".join(st.get("schemes") or [])],
        ["Tolerance", f"{100 * number(st.get('tolerance')):.3g}% relative moment error"],
        ["Density grid", _densities_text(st.get("densities_per_mm") or [])],
        ["Large representation", f"{num(st.get('large_density_per_mm'))} lines/mm"],
        ["Rank tolerance (rtol)", num(st.get("rank_rtol"))],
        ["Muscle tension sigma", markup("{} N/cm<sup>2</sup>", sig_s)],
        ["Extra moment points", ref_s],
        ["Muscles", str(len(conv["muscles"]))],
        ["Poses", _poses_text(conv)],
        ["Moments and errors about", _about_text(conv)],
    ]
    if st.get("kinematic_model"):
        info.append(["Kinematic model", st.get("kinematic_model")])
    if st.get("routing") == "bone":
        routed = [
            f"{m['name']}: " + ", ".join(f"{1e3 * number(s['radius_m']):.0f} mm {s['kind']} on {s['body']}"
                                         for s in m["routing"]["surfaces"])
            for m in conv["muscles"]
            if (m.get("routing") or {}).get("surfaces")
        ]
        why = {
            "default": " (the default: the manifest has bone meshes and a kinematic model; "
            "--routing straight gives the chapter's straight lines)",
            "manifest": " (the manifest's [kinematics] routing)",
            "argument": " (--routing bone)",
        }.get(st.get("routing_source") or "", "")
        info.append(["Routing", "around bone" + why + ": " + ("; ".join(routed) or "no surface fitted")])
        info.append(["Routed generalised force", st.get("routing_definition") or ""])
    return info


# -- shapes (Table 1) and fits ---------------------------------------------------------------------
def _table1_agreement(ours: tuple[str, str], t1: dict, min_lines: Any) -> Any:
    same_shape = ours == (t1["origin"], t1["insertion"])
    same_n = number(min_lines) == number(t1["min_lines"])
    if same_shape and same_n:
        return span("ok", "same")
    return Markup("; ").join([
        "shapes same" if same_shape else span("bad", "shapes differ"),
        "min lines same" if same_n else span("bad", "min lines differ"),
    ])


def table1_rows(conv: dict) -> list[Row]:
    """Shapes, rank and minimum number of lines per muscle, next to the chapter's Table 1 row."""
    rows = []
    for m in conv["muscles"]:
        t1 = m.get("table1")
        if t1 is None:
            t1 = thesis.table1_row(m["name"])
        vias = m.get("via_shapes") or []
        origin = _shapes_label(m.get("origin_shapes") or [])
        insertion = _shapes_label(m.get("insertion_shapes") or [])
        if t1:
            t1c = [t1["muscle"], t1["origin"], t1["insertion"], count(t1["min_lines"]),
                   _table1_agreement((origin, insertion), t1, m.get("min_lines"))]
        else:
            t1c = ["no row", DASH, DASH, DASH, DASH]
        rows.append([
            m["name"], origin, insertion, _shapes_label(vias) if vias else DASH,
            count(m.get("rank")), count(m.get("min_lines")), *t1c, m.get("rank_note", ""),
        ])
    return rows


def fit_rows(conv: dict) -> list[Row]:
    """One row per fitted sub-area: shape, residuals, extents and size."""
    rows = []
    for m in conv["muscles"]:
        for f in m.get("fits") or []:
            area = number(f.get("area_mm2"))
            arc = number(f.get("arc_length_mm"))
            size: Any = (
                markup("{} mm<sup>2</sup>", num(area)) if math.isfinite(area)
                else f"{num(arc)} mm (arc)" if math.isfinite(arc) else DASH
            )
            rows.append([
                m["name"],
                f.get("side", ""),
                markup("{}<br><span class='small'>{}</span>", f.get("name", ""), f.get("source", "")),
                thesis.SHAPE_LABELS.get(str(f.get("shape", "")), str(f.get("shape", ""))),
                count(f.get("n_points")),
                num(f.get("rms_mm")),
                num(f.get("max_residual_mm")),
                _extents(f.get("extents_mm")),
                size,
            ])
    return rows


# -- convergence and errors ---------------------------------------------------------------------------
def sweep_summary(conv: dict) -> dict:
    """The converged densities over all muscle-pose pairs: mean, sd, max, count, not converged."""
    dens = [number(p.get("density_converged")) for m in conv["muscles"] for p in m.get("poses") or []]
    mean, sd, _, dmax, cnt = stats(dens)
    return {"mean": mean, "sd": sd, "max": dmax, "count": cnt,
            "not_converged": sum(1 for v in dens if not math.isfinite(v))}


def scheme_rows(conv: dict) -> list[Row]:
    """Both sampling schemes per muscle, reference pose."""
    main = (conv.get("settings") or {}).get("scheme", "equal-area")
    rows = []
    for m in conv["muscles"]:
        p = reference_pose(m)
        for s in schemes(conv, m):
            sp = p["schemes"][s]
            rows.append([
                m["name"], s + (" (main)" if s == main else ""),
                count(sp.get("n_large")), count(sp.get("n_reduced")),
                num(sp.get("density_converged")), count(sp.get("n_converged")),
                num(sp.get("e_a_moment_Nm")), num(sp.get("e_r_moment_pct")),
                num(sp.get("e_r_force_pct")),
            ])
    return rows


def error_rows(conv: dict) -> list[Row]:
    """Large vs reduced per muscle and pose; force errors at or above the chapter's bound and
    pairs that did not converge are marked."""
    rows = []
    for m in conv["muscles"]:
        for p in m.get("poses") or []:
            erf = number(p.get("e_r_force_pct"))
            erf_s: Any = num(erf)
            if math.isfinite(erf) and erf >= thesis.FORCE_ERROR_BOUND_PCT:
                erf_s = span("bad", erf_s)
            dens: Any = num(p.get("density_converged"))
            if not p.get("converged", True):
                dens = markup("{} {}", dens, span("bad", "(not converged)"))
            rows.append([
                m["name"], p.get("pose", ""),
                count(p.get("n_large")), count(p.get("n_reduced")),
                dens, count(p.get("n_converged")),
                num(p.get("e_a_moment_Nm")), num(p.get("e_r_moment_pct")),
                erf_s,
            ])
    return rows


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


def force_finding(conv: dict, mgs: dict[str, dict]) -> dict:
    """The relative force errors against the chapter's e_r,f < 1%: the largest, and per muscle
    with errors at or above it the poses and the spread of its large lines (the reason)."""
    rows = [
        (m["name"], p.get("pose", "?"), number(p.get("e_r_force_pct")), p, m)
        for m in conv["muscles"]
        for p in m.get("poses") or []
    ]
    finite = [r for r in rows if math.isfinite(r[2])]
    out: dict = {"bound": thesis.FORCE_ERROR_BOUND_PCT, "n_finite": len(finite)}
    if not finite:
        return out
    worst = max(finite, key=lambda r: r[2])
    above = [r for r in finite if r[2] >= thesis.FORCE_ERROR_BOUND_PCT]
    by_muscle: dict[str, list] = {}
    for r in above:
        by_muscle.setdefault(r[0], []).append(r)
    muscles = []
    for name, rs in by_muscle.items():
        ang, spread, dist = _line_spread(mgs.get(name) or {})
        muscles.append({
            "name": name,
            "poses": ", ".join(f"{r[1]}: {r[2]:.3g}%" for r in rs),
            "n_large": count(rs[0][3].get("n_large")),
            "n_reduced": count(rs[0][3].get("n_reduced")),
            "explained": math.isfinite(ang), "angle": ang, "spread": spread, "dist": dist,
            "via": bool(rs[0][4].get("via_shapes")),
        })
    out.update(worst={"value": worst[2], "muscle": worst[0], "pose": worst[1]},
               n_above=len(above), muscles=muscles)
    return out


def chapter_errors(conv: dict) -> dict:
    """e_r in the reference pose over the muscles whose moment is not negligible, and the range
    of the large representations' numbers of lines, for the comparison with the chapter."""
    vals = []
    for m in conv["muscles"]:
        p = reference_pose(m)
        ml = combined_moment(conv, p)
        if math.isfinite(ml) and ml >= thesis.NEGLIGIBLE_MOMENT_NM:
            vals.append(number(p.get("e_r_moment_pct")))
    mean, _, lo, hi, cnt = stats(vals)
    n_large = [number(p.get("n_large")) for m in conv["muscles"] for p in m.get("poses") or []]
    _, _, nl_lo, nl_hi, nl_cnt = stats(n_large)
    return {"mean": mean, "min": lo, "max": hi, "count": cnt,
            "n_large": f"{nl_lo:.0f}-{nl_hi:.0f}" if nl_cnt else DASH}


# -- classification agreement ------------------------------------------------------------------------
def _yes_no(v: Any) -> Any:
    if v is None:
        return DASH
    return span("ok", "yes") if v else span("bad", "no")


def _pct_text(k: Any, pct: Any, of: Any) -> str:
    p = number(pct)
    return f"{count(k)} of {count(of)} ({p:.1f}%)" if math.isfinite(p) else f"{count(k)} of {count(of)}"


def _confusion(matrix: dict) -> dict:
    """Heading cells and rows (with totals) of a confusion matrix."""
    cols: list[str] = []
    for r in matrix.values():
        cols += [c for c in r if c not in cols]
    rows: list[Row] = []
    for e, r in matrix.items():
        total = sum(int(r.get(c, 0)) for c in cols)
        rows.append([e, *(str(int(r.get(c, 0))) for c in cols), str(total)])
    totals = [str(sum(int(r.get(c, 0)) for r in matrix.values())) for c in cols]
    rows.append([Markup("<b>total</b>"), *totals, str(sum(int(t) for t in totals))])
    return {"head": ["label", *cols, "total"], "rows": rows}


def agreement(conv: dict) -> dict | None:
    """The automatic shapes against the dataset's labels (None when the run has none)."""
    ca = conv.get("classification_agreement")
    if not isinstance(ca, dict):
        return None
    s = ca.get("summary") or {}
    info = [
        ["sides compared (with a label)", count(s.get("compared"))],
        ["sides without a label", count(s.get("unlabelled"))],
        ["exact agreement", _pct_text(s.get("agree"), s.get("agree_pct"), s.get("compared"))],
        ["category agreement (point / line / plane)",
         _pct_text(s.get("agree_category"), s.get("agree_category_pct"), s.get("compared"))],
        ["sides with enough points for their label", count(s.get("enough_points"))],
        ["exact agreement over those",
         _pct_text(s.get("agree_enough"), s.get("agree_enough_pct"), s.get("enough_points"))],
        ["sides with too few points", count(s.get("too_few_points"))],
        ["shared labels (one label for several parts): the union agrees",
         _pct_text(s.get("groups_agree"), s.get("groups_agree_pct"), s.get("groups"))],
    ]
    rows = [
        [
            r.get("muscle", ""), r.get("side", ""), count(r.get("n_points")),
            _extents(r.get("extents_mm")),
            r.get("label") if r.get("label") is not None else "-",
            r.get("expected") or "-", r.get("shape", ""),
            _yes_no(r.get("agree")), _yes_no(r.get("agree_category")),
            _yes_no(r.get("enough_points")), r.get("note", ""),
        ]
        for r in ca.get("rows") or []
    ]
    conf = s.get("confusion")
    cat = s.get("confusion_category")
    return {
        "labels": ca.get("labels", "expert labels"),
        "head": AGREEMENT_HEAD,
        "info": info,
        "too_few": ", ".join(str(x) for x in s.get("too_few_points_rows") or []),
        "confusion": _confusion(conf) if isinstance(conf, dict) else None,
        "confusion_category": _confusion(cat) if isinstance(cat, dict) else None,
        "rows": rows,
    }
