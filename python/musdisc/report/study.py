"""The study's tables, figures and ``report.html`` (:func:`write_study_report`), made from
``study.json`` alone (so a report can be re-made from a finished study).

Tables: ``peaks.csv`` (level, joint, peak, BW, % gait cycle, relative error) and
``lines_per_muscle.csv``. Figures (``figures/``): ``contact_forces.png`` (hip, knee and ankle
contact force of every model level and their mean +/- SD over Mod1-Mod5, BW vs % gait cycle),
``peak_errors.png`` (the chapter's Fig. 3), ``lines_per_muscle.png`` (the chapter's Fig. 2: lines
of action of the major muscles per level), ``lines_3d.png`` (Mod1 and Mod5 lines of the muscles
with the most lines, reference pose) and ``hip_plausibility.png`` (hip peaks against OrthoLoad's
in-vivo walking loads and OpenSim's gait2392 result). The report sets the results beside the
thesis's numbers and discusses each difference from the study's own figures.
"""

from __future__ import annotations

import csv
import html
import io
from pathlib import Path

import numpy as np

from musdisc.io.atomic import atomic_path, write_text

__all__ = ["write_study_report", "thesis_comparison"]

#: OpenSim's gait2392 hip contact peak for this trial (BW), as the issue quotes it
OPENSIM_GAIT2392_HIP_BW = 3.56
#: how many muscles the lines-per-muscle figure shows (those with the most Mod5 lines)
MAJOR = 16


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


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)


def _mods(res: dict) -> list[dict]:
    return [r for r in res["levels"] if r["level"].startswith("Mod")]


def _figures(res: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    made = []
    pct = np.array(res["percent"])
    t0, t1 = res["window_s"]
    mods = [n for n in res["curves_BW"] if n.startswith("Mod")]
    fig, axes = plt.subplots(
        1, len(res["joints"]), figsize=(4.2 * len(res["joints"]), 3.6), constrained_layout=True, squeeze=False
    )
    for jk, (ax, j) in enumerate(zip(axes[0], res["joints"], strict=True)):
        stack = np.array([np.array(res["curves_BW"][n])[:, jk] for n in mods])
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
    _save(fig, figs / "contact_forces.png")
    made.append("contact_forces")

    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    kinds = [
        f"{kind} {k + 1}" for kind, peaks in res["levels"][0]["joints"].items() for k in range(len(peaks))
    ]
    rows = [r for r in res["levels"] if r["level"] != "Mod5"]
    width = 0.8 / len(rows)
    for li, r in enumerate(rows):
        ys = [p["rel_error_pct"] for peaks in r["joints"].values() for p in peaks]
        ax.bar(np.arange(len(kinds)) + li * width, ys, width, label=r["level"][:24])
    ax.set_xticks(np.arange(len(kinds)) + 0.4 - width / 2, kinds)
    ax.set_ylabel("(F_Mod5 - F_Modi) / F_Mod5 (%)")
    ax.axhline(0, color="k", lw=0.6)
    ax.legend(fontsize=7)
    ax.set_title("relative errors at the peaks (the chapter's Fig. 3)")
    _save(fig, figs / "peak_errors.png")
    made.append("peak_errors")

    muscles = sorted(res["muscles"], key=lambda m: -res["muscles"][m]["levels"][-1])[:MAJOR]
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(muscles)), 3.8), constrained_layout=True)
    ml = _mods(res)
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
    shown = "all" if len(muscles) == len(res["muscles"]) else f"the {len(muscles)} with the most Mod5 lines"
    ax.set_title(f"lines of action per muscle and level ({shown}; the chapter's Fig. 2)", fontsize=9)
    ax.legend(fontsize=7, ncol=len(ml))
    _save(fig, figs / "lines_per_muscle.png")
    made.append("lines_per_muscle")

    fl = res.get("figure_lines")
    if fl and fl["muscles"]:
        fig = plt.figure(figsize=(10, 5), constrained_layout=True)
        for pi, level in enumerate(("Mod1", "Mod5")):
            ax = fig.add_subplot(1, 2, pi + 1, projection="3d")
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
                ax.scatter([c[2]], [c[0]], [c[1]], color="k", s=14)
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
        _save(fig, figs / "lines_3d.png")
        made.append("lines_3d")

    ol = res.get("orthoload_hip_pct_BW")
    hip = [j for j in res["joints"] if j.startswith("hip")]
    if ol and hip:
        fig, ax = plt.subplots(figsize=(6.5, 3.4), constrained_layout=True)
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
        _save(fig, figs / "hip_plausibility.png")
        made.append("hip_plausibility")
    return made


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
    mods = _mods(res)
    coarse = mods[:-1]
    tlem = res["case"] == "tlem2"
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


def write_study_report(res: dict, out: Path) -> None:
    """Writes the tables, the figures and report.html into ``out`` (see the module docstring)."""
    out = Path(out)
    _tables(res, out)
    made = _figures(res, out)
    esc = html.escape
    trs = "".join(
        f"<tr><td>{esc(r['level'])}</td><td>{r['total_lines']}</td>"
        + "".join(
            f"<td>{p['peak_BW']:.2f} ({p['rel_error_pct']:+.1f}%)</td>"
            for kind in ("hip", "knee", "ankle")
            for p in r["joints"].get(kind, [])
        )
        + f"<td>{esc(str(r['status']))}</td>"
        + (f"<td>{r['reserve_peak_N_m']:.2f}</td>" if "reserve_peak_N_m" in r else "")
        + "</tr>"
        for r in res["levels"]
    )
    reserve_head = "<th>largest reserve (N m)</th>" if "reserve_peak_N_m" in res["levels"][0] else ""
    cmp_rows = "".join(
        f"<tr><td>{esc(a)}</td><td>{esc(b)}</td><td>{esc(c)}</td><td>{esc(d)}</td></tr>"
        for a, b, c, d in thesis_comparison(res)
    )
    mods = _mods(res)
    if res["case"] == "tlem2":
        bm = res["body_match"]
        intro = (
            f"Case tlem2: the {len(res['muscles'])} muscle parts of TLEM 2.0 re-discretised (scheme "
            f"{esc(res['scheme'])}, moments about the centres of the hip, knee and ankle each part spans "
            "converged "
            f"within {100 * res['tolerance']:.0f}% over {len(res['poses'])} poses of the walking range of "
            "motion), "
            "on the landmark-built TLEM leg (tlem2_leg.osim) driven by the gait2392 subject01 walk, "
            "body-matched "
            f"(the thesis's approach). Maximum isometric force = PCSA x {res['tension_N_per_mm2']:g} "
            "N/mm^2, shared "
            "over each part's lines; static optimisation with ideal force generators (activations 0 to 1) "
            "and "
            f"reserve actuators of {res['reserves_N_m']} N m on the five coordinates."
        )
        mapping = (
            "<h2>Body matching (every mapping choice)</h2><table>"
            + "".join(
                f"<tr><td>{esc(k)}</td><td>{v:.4g}</td></tr>" for k, v in bm.items() if isinstance(v, float)
            )
            + "</table><ul>"
            + "".join(f"<li>{esc(n)}</li>" for n in bm["notes"])
            + "<li>contact force = scaled intersegmental force + the muscles' joint reaction on the "
            "massless TLEM "
            "leg, added in the child segment's frame (femur, tibia, talus; x anterior, y along the segment, "
            "z right "
            "in both models), normalised by the cadaver's body weight; the TLEM knee and ankle rotate about "
            "their "
            "own Table A6 axes</li>"
            "<li>lines of the parts Table 1 marks WS wrap over their Table A5 cylinder (frictionless: the "
            "shortest path around the infinite cylinder, on the shorter side; OpenSim's WrapCylinder spiral, "
            "on the same files, is up to 0.4% longer); the discretisation itself (moments about the joint "
            "centres) uses the straight lines through the attachment and via points, as the chapter</li>"
            "<li>the Mod*.osim files write every line as a Thelen2003Muscle (the part's mean Table A7 fibre "
            "and "
            "tendon slack lengths scaled to the line's length, its pennation); OpenSim bounds such a "
            "muscle's "
            "activation below by 0.01, musdisc's static optimisation here by 0 (ideal force generators)</li>"
            "</ul>"
        )
    else:
        intro = (
            f"Case gait2392: muscle bundles merged and re-discretised (scheme {esc(res['scheme'])}, "
            "tolerance "
            f"{100 * res['tolerance']:.0f}% on the moments about the joint centres, over "
            f"{len(res['poses'])} poses "
            "of the walking range of motion); every level run through inverse dynamics, static optimisation "
            "and "
            "joint reaction on the model's own trial."
        )
        mapping = ""
    ol = res.get("orthoload_hip_pct_BW")
    ol_text = (
        f"In-vivo hip contact forces in walking (OrthoLoad, {ol['patients']} patients): "
        f"{ol['mean']:.0f} +/- {ol['sd']:.0f} %BW ({ol['min']:.0f}-{ol['max']:.0f})."
        if ol
        else "(OrthoLoad data not found.)"
    )
    img = {f: f'<img src="figures/{f}.png" alt="{f}" style="max-width:100%">' for f in made}
    write_text(
        out / "report.html",
        f"""<!doctype html><html><head><meta charset="utf-8">
<title>musdisc study: {esc(res["study"])}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}td,th{{padding:2px 8px;
border-bottom:1px solid #ddd;vertical-align:top}}</style></head><body>
<h1>Discretised models and joint contact forces: {esc(res["study"])}</h1>
<p>{intro} Mod1 has {mods[0]["total_lines"]} lines, Mod5 {mods[-1]["total_lines"]}. Frames that are not
solved are reported, not hidden (statuses per model below).</p>
{mapping}
<h2>Peaks (BW) and relative errors against Mod5</h2>
<table><tr><th>model</th><th>lines</th><th>hip 1</th><th>hip 2</th><th>knee 1</th><th>knee 2</th>
<th>ankle</th><th>SO statuses</th>{reserve_head}</tr>
{trs}</table>
{img.get("contact_forces", "")}
{img.get("peak_errors", "")}
<h2>Beside the thesis</h2>
<table><tr><th>quantity</th><th>thesis (Chapter 4)</th><th>this study</th><th>discussion</th></tr>
{cmp_rows}</table>
<h2>Lines of action per muscle</h2>
{img.get("lines_per_muscle", "")}
{img.get("lines_3d", "")}
<p>All counts are in lines_per_muscle.csv; the converged counts per pose are in study.json.</p>
<h2>Plausibility of the hip peaks</h2>
<p>{ol_text}</p>
{img.get("hip_plausibility", "")}
</body></html>
""",
    )
