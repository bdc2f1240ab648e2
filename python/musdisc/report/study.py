"""The study's tables, figures and ``report.html`` (:func:`write_study_report`), made from
``study.json`` alone (so a report can be re-made from a finished study).

Tables: ``peaks.csv`` (level, joint, peak, BW, % gait cycle, relative error) and
``lines_per_muscle.csv``. Figures (``figures/``): see :mod:`musdisc.report.study_figures`. The
page (``templates/study.html``) sets the results beside the thesis's numbers
(:func:`thesis_comparison`) and discusses each difference from the study's own figures.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from musdisc.io.atomic import write_text
from musdisc.report.layout import render_page
from musdisc.report.study_figures import OPENSIM_GAIT2392_HIP_BW, mod_levels, study_figures

__all__ = ["write_study_report", "thesis_comparison"]


def _tables(res: dict, out: Path) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["level", "total_lines", "joint", "peak", "peak_BW", "t_percent", "rel_error_pct"])
    for row in res["levels"]:
        for kind, peaks in row["joints"].items():
            for k, p in enumerate(peaks):
                w.writerow(
                    [
                        row["level"],
                        row["total_lines"],
                        kind,
                        k + 1,
                        f"{p['peak_BW']:.4f}",
                        f"{p['t_percent']:.1f}",
                        f"{p['rel_error_pct']:.3f}",
                    ]
                )
    write_text(out / "peaks.csv", buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["muscle", *[r["level"] for r in res["levels"]]])
    for m in res["levels"][0]["lines_per_muscle"]:
        w.writerow([m, *[r["lines_per_muscle"].get(m, "") for r in res["levels"]]])
    write_text(out / "lines_per_muscle.csv", buf.getvalue())


def _max_err(row: dict, kinds) -> float:
    return max((abs(p["rel_error_pct"]) for k in kinds for p in row["joints"].get(k, [])), default=0.0)


def _no_wrap_text(res: dict) -> str:
    nw = res.get("without_wrapping")
    if not nw:
        return ""
    mods = [k for k in nw if k.startswith("Mod")]
    m1, m5 = nw[mods[0]], nw[mods[-1]]
    arms = nw.get("hip_flexor_moment_arms_mm", {})
    il = [a[0] for m, a in arms.items() if m.startswith("iliacus")]
    hip5 = max(p["peak_BW"] for p in m5.get("hip", [{"peak_BW": float("nan")}]))
    err = max((abs(p["rel_error_pct"]) for k in ("hip", "knee") for p in m1.get(k, [])), default=0.0)
    return (
        "Run again with straight lines (no cylinders), "
        + (f"the iliacus lines' arm is {il[0]:.0f} mm at neutral, " if il else "")
        + f"Mod5's hip peak {hip5:.2f} BW and Mod1's largest hip/knee error {err:.0f}%: "
        + (
            "the wrapping changes the result more than the number of lines."
            if err > 15
            else "a smaller effect."
        )
    )


def thesis_comparison(res: dict) -> list[tuple[str, str, str, str]]:
    """Rows (quantity, thesis, this study, discussion) setting the study beside the chapter."""
    th = res["thesis"]
    mods = mod_levels(res)
    coarse = mods[:-1]
    tlem = "body_match" in res
    n_mus = len(mods[0]["lines_per_muscle"])
    redisc = len(res["muscles"])
    rows = []
    what = (
        f"TLEM 2.0 has {n_mus} muscle parts on one leg (Table 1), each one line in Mod1"
        if tlem
        else f"gait2392 has {n_mus} muscles (both legs); {redisc} merged multi-bundle muscles are "
        "re-discretised, the other single-bundle muscles keep their one line at every level"
    )
    rows.append(
        (
            "Mod1 lines",
            str(th["Mod1_lines"]),
            str(mods[0]["total_lines"]),
            f"Mod1 is one line per muscle, so it counts the model's muscles: {what}; the thesis's LHDL "
            f"model had {th['Mod1_lines']} muscles.",
        )
    )
    top = sorted(res["muscles"], key=lambda m: -res["muscles"][m]["levels"][-1])[:3]
    one = sum(1 for v in res["muscles"].values() if v["levels"][-1] == 1)
    rows.append(
        (
            "Mod5 lines",
            str(th["Mod5_lines"]),
            str(mods[-1]["total_lines"]),
            f"The converged count depends on the attachment areas' extent and on the tolerance "
            f"({100 * res['tolerance']:.0f}%): here {one} of {redisc} re-discretised muscles converge with "
            "one line "
            "and the most lines go to "
            + ", ".join(f"{m} ({res['muscles'][m]['levels'][-1]})" for m in top)
            + (
                "; TLEM's attachment areas are 1 to 6 digitised points per part (coarse), against the dense "
                "LHDL surfaces of the thesis, and a part is a portion of a muscle, so one muscle's lines are "
                "spread over its parts"
                if tlem
                else ""
            )
            + (
                "; as in the thesis (gluteals and vastus medialis need the most lines), a gluteal muscle "
                + ("leads" if top and top[0].startswith("glut") else "is among the three with the most lines")
                + "."
                if any(m.startswith("glut") for m in top)
                else "; the thesis found the gluteals and vastus medialis needing the most lines."
            ),
        )
    )
    hk = _max_err(max(coarse, key=lambda r: _max_err(r, ("hip", "knee"))), ("hip", "knee")) if coarse else 0.0
    worst = max(coarse, key=lambda r: _max_err(r, ("hip", "knee")))["level"] if coarse else "-"
    signs = [p["rel_error_pct"] for r in coarse for k in ("hip", "knee") for p in r["joints"].get(k, [])]
    worst_peak = "-"
    if coarse:
        cands = [
            (abs(p["rel_error_pct"]), f"{r['level']} {k} peak {i + 1} ({p['t_percent']:.0f}% of the cycle)")
            for r in coarse
            for k in ("hip", "knee")
            for i, p in enumerate(r["joints"].get(k, []))
        ]
        worst_peak = max(cands)[1] if cands else "-"
    under = sum(1 for e in signs if e > 0)
    rows.append(
        (
            "largest |error| at hip and knee peaks (Mod1-Mod4)",
            f"up to {th['max_error_hip_knee_pct']}%, decreasing with the level; coarse models underestimate",
            f"{hk:.1f}% ({worst}); {under} of {len(signs)} errors positive (coarser model lower)",
            "Same measure, (F_Mod5 - F_Modi)/F_Mod5 at each level's own peaks; "
            + (
                "close to"
                if abs(hk - th["max_error_hip_knee_pct"]) <= 3
                else ("below" if hk < 14 else "above")
            )
            + f" the thesis's {th['max_error_hip_knee_pct']}%, the largest at {worst_peak}; "
            + (
                "the coarser models mostly underestimate, as in the thesis. "
                if under > len(signs) / 2
                else "the coarser models do not mostly underestimate (the thesis found they did). "
            )
            + (
                "The lines of the parts Table 1 marks WS wrap over the Table A5 cylinder named for them "
                "(gluteus maximus, iliopsoas, quadriceps, gastrocnemius); hip-flexion moment arms of the "
                "Mod1 lines: "
                + ", ".join(
                    f"{m.rsplit('_', 1)[0]} {a[0]:.0f}/{a[1]:.0f} mm"
                    for m, a in sorted(res.get("hip_flexor_moment_arms_mm", {}).items())
                )
                + " (neutral / 20 deg extension). "
                + _no_wrap_text(res)
                if tlem
                else f"Only the {redisc} merged muscles change between levels here ("
                + ", ".join(sorted(res["muscles"]))
                + "): the broad-attachment hip and thigh muscles the thesis found most sensitive."
            ),
        )
    )
    ank = max((_max_err(r, ("ankle",)) for r in coarse), default=0.0)
    ankle_lines = sorted(
        {
            v["levels"][-1]
            for v in res["muscles"].values()
            if any(j.startswith("ankle") for j in v["joint_centres"])
        }
    )
    rows.append(
        (
            "largest |error| at the ankle peak",
            f"below {th['ankle_error_pct']}% (every ankle muscle needed one line)",
            f"{ank:.1f}%",
            (
                f"Ankle-spanning muscles need {', '.join(map(str, ankle_lines))} lines in Mod5 here"
                if ankle_lines
                else "No re-discretised muscle spans the ankle here (gait2392's ankle muscles are "
                "single-bundle and keep one line at every level)"
            )
            + (
                " (TLEM's plantarflexor parts have several insertion and origin points), so the ankle "
                "force depends on the level "
                + ("a little more than" if ank < 2 * th["ankle_error_pct"] else "clearly more than")
                + " in the thesis, where every ankle muscle needed one line."
                if ankle_lines and max(ankle_lines) > 1 and ank >= th["ankle_error_pct"]
                else "; as in the thesis the ankle force hardly depends on the level."
            ),
        )
    )

    def shift(r: dict) -> float:
        ps = [p for k in ("hip", "knee", "ankle") for p in r["joints"].get(k, [])]
        return max((abs(p["t_percent"] - p["ref_t_percent"]) for p in ps), default=0.0)

    later = max((shift(r) for r in mods[1:-1]), default=0.0)
    toe = res.get("toe_off_percent")
    phases = ""
    if toe is not None:
        phases = (
            "; Mod5's peaks: "
            + ", ".join(
                f"{k} {i + 1} at {p['t_percent']:.0f}% ({'stance' if p['t_percent'] < toe else 'swing'})"
                for k in ("hip", "knee", "ankle")
                for i, p in enumerate(mods[-1]["joints"].get(k, []))
            )
            + f", toe-off at {toe:.0f}%"
        )
    rows.append(
        (
            "peak timing",
            "Mod2-Mod5 peak at the same instant, Mod1 differs",
            f"Mod1's peaks up to {shift(mods[0]):.1f}% of the cycle from Mod5's, Mod2-Mod4 up to "
            f"{later:.1f}%",
            "Each level's own peaks (the largest local maxima at least 20% of the cycle apart) are paired "
            "with "
            "Mod5's in time order" + phases + ".",
        )
    )
    ol = res.get("orthoload_hip_pct_BW")
    hip5 = max((p["peak_BW"] for p in mods[-1]["joints"].get("hip", [])), default=float("nan"))
    if ol:
        inside = abs(100 * hip5 - ol["mean"]) <= 2 * ol["sd"]
        rows.append(
            (
                "hip peak vs in-vivo (OrthoLoad walking)",
                f"{ol['mean']:.0f} +/- {ol['sd']:.0f} %BW (10 patients)",
                f"{100 * hip5:.0f} %BW (Mod5)",
                (
                    "Within two SD of the instrumented-implant loads."
                    if inside
                    else "Above the in-vivo loads, as static-optimisation predictions of line-of-action "
                    "models commonly are (OpenSim's own gait2392 result, "
                    f"{OPENSIM_GAIT2392_HIP_BW:.2f} BW, is too); the "
                    "OrthoLoad patients (total hip implants, older, walking more slowly) are not the "
                    "volunteer."
                ),
            )
        )
    rows.append(
        (
            "hip peak vs OpenSim gait2392",
            f"{OPENSIM_GAIT2392_HIP_BW:.2f} BW",
            f"{hip5:.2f} BW (Mod5)",
            "OpenSim's value is for the gait2392 model itself (its published 43 lines per leg); "
            + (
                "TLEM is another body with other muscle geometry, driven by the scaled trial."
                if tlem
                else "the published row of the table above is musdisc's run of that same model, which the "
                "OpenSim cross-check (tests) matches within 1%."
            ),
        )
    )
    return rows


def _peak_rows(res: dict) -> list[list]:
    """Per level: lines, each peak in BW with its error against Mod5, the solver statuses and
    (where the study has them) the largest reserve actuator moment."""
    rows = []
    many = res.get("n_trials", 1) > 1
    for r in res["levels"]:
        row = [r["level"], r["total_lines"]]
        row += [
            f"{p['peak_BW']:.2f} ({p['rel_error_pct']:+.1f}%)"
            + (
                f" +/- {p['peak_BW_sd']:.2f} [{p['peak_BW_min']:.2f}-{p['peak_BW_max']:.2f}]"
                f" (error +/- {p['rel_error_pct_sd']:.1f}%)"
                if many
                else ""
            )
            for kind in ("hip", "knee", "ankle")
            for p in r["joints"].get(kind, [])
        ]
        row.append(str(r["status"]))
        if "reserve_peak_N_m" in r:
            row.append(f"{r['reserve_peak_N_m']:.2f}")
        rows.append(row)
    return rows


def _trial_rows(res: dict) -> tuple[list[str], list[list]]:
    """Per trial cycle: its window, toe-off, and per peak Mod1 and Mod5 (BW) with Mod1's error."""
    trials = res.get("trials", [])
    if len(trials) < 2:
        return [], []
    mods = mod_levels(res)
    first, last = mods[0]["level"], mods[-1]["level"]
    kinds = [(kind, k) for kind, peaks in mods[0]["joints"].items() for k in range(len(peaks))]
    head = ["trial", "cycle (s)", "toe-off (%)"] + [
        f"{kind} {k + 1}: Mod1 / Mod5 (error)" for kind, k in kinds
    ]
    rows = []
    for t in trials:
        lv = t["levels"]
        toe = t.get("toe_off_percent")
        row = [
            t["label"],
            f"{t['window_s'][0]:.3f}-{t['window_s'][1]:.3f}",
            "" if toe is None else f"{toe:.0f}",
        ]
        for kind, k in kinds:
            p1, p5 = lv[first]["joints"][kind][k], lv[last]["joints"][kind][k]
            row.append(f"{p1['peak_BW']:.2f} / {p5['peak_BW']:.2f} ({p1['rel_error_pct']:+.1f}%)")
        rows.append(row)
    return head, rows


def write_study_report(res: dict, out: Path) -> None:
    """Writes the tables, the figures and report.html into ``out`` (see the module docstring)."""
    out = Path(out)
    _tables(res, out)
    made = study_figures(res, out)
    mods = mod_levels(res)
    bm = res.get("body_match")
    page = render_page(
        "study.html",
        title=f"musdisc study: {res['study']}",
        heading=f"Discretised models and joint contact forces: {res['study']}",
        res=res,
        mod1_lines=mods[0]["total_lines"],
        mod5_lines=mods[-1]["total_lines"],
        body_match=(
            {"rows": [[k, f"{v:.4g}"] for k, v in bm.items() if isinstance(v, float)], "notes": bm["notes"]}
            if bm is not None
            else None
        ),
        peak_head=["model", "lines", "hip 1", "hip 2", "knee 1", "knee 2", "ankle", "SO statuses"]
        + (["largest reserve (N m)"] if "reserve_peak_N_m" in res["levels"][0] else []),
        peak_rows=_peak_rows(res),
        trial_head=_trial_rows(res)[0],
        trial_rows=_trial_rows(res)[1],
        comparison=thesis_comparison(res),
        orthoload=res.get("orthoload_hip_pct_BW"),
        figures={f: f"figures/{f}.png" for f in made},
    )
    write_text(out / "report.html", page)
