"""``report.html`` of a Monte Carlo run (:mod:`musdisc.studies.montecarlo`), made from its
``summary.json`` alone: the inputs and their distributions; the outputs' statistics at the
baseline peaks (Chapter 5, Table 1: baseline, mean, SD, CV, range); the inputs ranked by partial
rank correlation, with Spearman's rho (a table of every magnitude output against every input);
the convergence of mean and SD with the number of samples; the excluded samples and infeasible
frames. Figures (per trial): ``figures/contact_curves_<trial>.png``, each joint's contact-force
components, mean +/- SD over the samples against the baseline (Chapter 5, Figs. 2 and 5);
``figures/muscle_curves_<trial>.png`` the same for the muscle forces; ``figures/convergence.png``
the running mean and SD of every magnitude output over the samples, relative to their final
values."""

from __future__ import annotations

import json
import re
from html import escape
from pathlib import Path
from typing import Any

from musdisc.io.atomic import write_text
from musdisc.report.figures import figure, save_atomic

__all__ = ["write_montecarlo_report"]


def _n(x: Any, spec: str = ".3f") -> str:
    return "&ndash;" if x is None else format(x, spec)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def _arr(values):
    import numpy as np

    return np.array([np.nan if v is None else v for v in values], float)


def _band(ax, t, cur: dict, label: bool) -> None:
    mean, sd = _arr(cur["mean_BW"]), _arr(cur["sd_BW"])
    ax.fill_between(t, mean - sd, mean + sd, color="0.75", label="mean $\\pm$ SD" if label else None)
    ax.plot(t, mean, color="0.4", lw=1, ls="--", label="mean" if label else None)
    ax.plot(t, cur["baseline_BW"], color="k", lw=1.4, label="baseline" if label else None)


def contact_figure(summary: dict, trial: dict, path: Path) -> None:
    """Per joint, per component: the baseline curve and the samples' mean +/- SD band (BW)."""
    import numpy as np

    t = np.asarray(trial["times_s"])
    joints = summary["joints"]
    curves = summary["curves"][trial["name"]]["joints"]
    comps = ["Fx", "Fy", "Fz", "F"]
    with figure(figsize=(3.2 * len(comps), 2.6 * len(joints))) as fig:
        axes = fig.subplots(len(joints), len(comps), squeeze=False, sharex=True)
        for r, joint in enumerate(joints):
            for c, comp in enumerate(comps):
                ax = axes[r][c]
                _band(ax, t, curves[joint][comp], r == 0 and c == 0)
                for o in summary["outputs"]:
                    if o["trial"] == trial["name"] and o["joint"] == joint and o["component"] == comp:
                        ax.axvline(o["time_s"], color="tab:red", lw=0.6, alpha=0.6)
                ax.set_title(f"{joint} {comp}", fontsize=9)
                if c == 0:
                    ax.set_ylabel("BW")
                if r == len(joints) - 1:
                    ax.set_xlabel("time (s)")
                ax.tick_params(labelsize=8)
        axes[0][0].legend(fontsize=7, loc="best")
        fig.tight_layout()
        save_atomic(fig, path, dpi=100)


def muscle_figure(summary: dict, trial: dict, path: Path) -> None:
    """Per muscle output: the baseline force and the samples' mean +/- SD band (BW)."""
    import numpy as np

    t = np.asarray(trial["times_s"])
    names = summary["muscle_outputs"]
    curves = summary["curves"][trial["name"]]["muscles"]
    cols = min(4, len(names))
    rows = -(-len(names) // cols)
    with figure(figsize=(3.2 * cols, 2.4 * rows)) as fig:
        axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
        for k, name in enumerate(names):
            ax = axes[k // cols][k % cols]
            _band(ax, t, curves[name], k == 0)
            for o in summary["outputs"]:
                if o["trial"] == trial["name"] and o["muscle"] == name:
                    ax.axvline(o["time_s"], color="tab:red", lw=0.6, alpha=0.6)
            ax.set_title(name, fontsize=9)
            ax.set_ylabel("BW", fontsize=8)
            ax.tick_params(labelsize=8)
        for k in range(len(names), rows * cols):
            axes[k // cols][k % cols].set_visible(False)
        axes[0][0].legend(fontsize=7, loc="best")
        fig.tight_layout()
        save_atomic(fig, path, dpi=100)


def convergence_figure(summary: dict, path: Path) -> None:
    """Running mean and SD of every magnitude output over the first n samples, as a percentage
    of the final value; the thesis's 5% band over the last 10% of the samples."""
    import numpy as np

    outs = [o for o in summary["outputs"] if o["component"] == "F" and o["convergence"].get("n")]
    with figure(figsize=(10, 3.4)) as fig:
        axes = fig.subplots(1, 2, squeeze=False)[0]
        for o in outs:
            c = o["convergence"]
            n = np.asarray(c["n"])
            for ax, key in zip(axes, ("mean_BW", "sd_BW"), strict=True):
                v = np.asarray(c[key], float)
                if v[-1] != 0:
                    ax.plot(n, 100 * v / v[-1], lw=0.8, label=o["name"])
        for ax, what in zip(axes, ("mean", "SD"), strict=True):
            ax.axhspan(95, 105, color="tab:green", alpha=0.12, lw=0)
            ax.set_xlabel("samples")
            ax.set_ylabel(f"running {what} (% of final)")
            ax.set_ylim(50, 150)
            ax.tick_params(labelsize=8)
        if len(outs) <= 12:
            axes[1].legend(fontsize=6, loc="upper right")
        fig.tight_layout()
        save_atomic(fig, path, dpi=100)


def _input_rows(summary: dict) -> str:
    cols: dict[str, list[str]] = {}
    for c in summary["columns"]:
        cols.setdefault(c["input"], []).append(c["name"])
    rows = []
    for name, d in summary["input_distributions"].items():
        params = ", ".join(f"{k} {v:g}" for k, v in d.items() if k not in ("kind", "unit", "distribution"))
        names = cols.get(name, [])
        shown = ", ".join(names[:6]) + (f", ... ({len(names)} columns)" if len(names) > 6 else "")
        rows.append(
            f"<tr><td>{escape(name)}</td><td>{escape(d['kind'])}</td>"
            f"<td>{escape(', '.join(summary['input_targets'].get(name, [])))}</td>"
            f"<td>{escape(d['distribution'])} ({escape(params)}) {escape(d['unit'])}</td>"
            f"<td>{escape(shown)}</td></tr>"
        )
    return "".join(rows)


def _sensitivity_table(summary: dict, top: int = 8) -> str:
    """PRCC (Spearman's rho) of each magnitude output with the inputs most correlated overall."""
    outs = [o for o in summary["outputs"] if o["component"] == "F" and o["sensitivity"]]
    if not outs:
        return "<p>Too few samples (or no spread) for the rank correlations.</p>"
    score: dict[str, float] = {}
    for o in outs:
        for s in o["sensitivity"]:
            score[s["input"]] = max(score.get(s["input"], 0.0), abs(s["prcc"] or 0.0))
    inputs = sorted(score, key=lambda k: -score[k])[:top]
    head = "".join(f"<th>{escape(i)}</th>" for i in inputs)
    rows = []
    for o in outs:
        by = {s["input"]: s for s in o["sensitivity"]}
        cells = []
        for i in inputs:
            s = by.get(i)
            if s is None or s["prcc"] is None:
                cells.append("<td class=num>&ndash;</td>")
                continue
            strong = abs(s["prcc"]) >= 0.5 and (s["prcc_p"] or 1) < 0.05
            val = f"{s['prcc']:+.2f} ({_n(s['spearman_rho'], '+.2f')})"
            cells.append(f"<td class=num>{'<b>' + val + '</b>' if strong else val}</td>")
        rows.append(f"<tr><td>{escape(o['name'])}</td>{''.join(cells)}</tr>")
    return f"<table><tr><th>output</th>{head}</tr>{''.join(rows)}</table>"


def _infeasible_table(per_sample: list[int]) -> str:
    """Samples by the number of frames static optimisation left unsolved (-1: the sample failed)."""
    bins = [("0", 0, 0), ("1", 1, 1), ("2-5", 2, 5), ("6-20", 6, 20), ("&gt; 20", 21, 10**9)]
    cells = [(label, sum(lo <= v <= hi for v in per_sample)) for label, lo, hi in bins]
    cells.append(("failed", sum(v < 0 for v in per_sample)))
    head = "".join(f"<th>{label}</th>" for label, _ in cells)
    row = "".join(f"<td class=num>{n}</td>" for _, n in cells)
    return f"<table><tr><th>unsolved frames</th>{head}</tr><tr><td>samples</td>{row}</tr></table>"


def write_montecarlo_report(out_dir: str | Path, summary: dict | None = None) -> Path:
    """Writes ``out_dir/report.html`` and its figures; ``summary`` defaults to summary.json's."""
    out = Path(out_dir)
    if summary is None:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary is not None
    (out / "figures").mkdir(exist_ok=True)
    figs = []
    for tr in summary["trials"]:
        name = _safe(tr["name"])
        contact_figure(summary, tr, out / "figures" / f"contact_curves_{name}.png")
        figs.append(
            f"<figure><img src='figures/contact_curves_{name}.png' "
            f"alt='contact force curves, {escape(tr['name'])}'>"
            f"<figcaption>Trial {escape(tr['name'])} ({tr['t0_s']:g}-{tr['t1_s']:g} s): joint contact force "
            f"components on the {escape(summary['on'])} body in the {escape(summary['frame'])} frame (BW): "
            "baseline (black), mean &plusmn; SD over the samples (grey); red lines: the baseline peaks "
            "where the statistics are taken.</figcaption></figure>"
        )
        if summary["muscle_outputs"]:
            muscle_figure(summary, tr, out / "figures" / f"muscle_curves_{name}.png")
            figs.append(
                f"<figure><img src='figures/muscle_curves_{name}.png' "
                f"alt='muscle forces, {escape(tr['name'])}'>"
                f"<figcaption>Trial {escape(tr['name'])}: muscle forces (BW; a group is the sum of its "
                "muscles), baseline and mean &plusmn; SD over the samples.</figcaption></figure>"
            )
    convergence_figure(summary, out / "figures" / "convergence.png")
    s = summary["samples"]
    rows = []
    for o in summary["outputs"]:
        top = ", ".join(f"{escape(x['input'])} {_n(x['prcc'], '+.2f')}" for x in o["sensitivity"][:3])
        conv = o["convergence"]
        rows.append(
            f"<tr><td>{escape(o['name'])}</td><td class=num>{o['time_s']:.3f}</td>"
            f"<td class=num>{_n(o['baseline_BW'])}</td><td class=num>{_n(o['mean_BW'])}</td>"
            f"<td class=num>{_n(o['sd_BW'])}</td><td class=num>{_n(o['cv_pct'], '.1f')}</td>"
            f"<td class=num>{_n(o['min_BW'])}</td><td class=num>{_n(o['max_BW'])}</td>"
            f"<td class=num>{o['n_samples']}</td><td class=num>{o['n_excluded_unsolved_frame']}</td>"
            f"<td class=num>{_n(conv.get('last_10pct_variation_mean_pct'), '.2f')} / "
            f"{_n(conv.get('last_10pct_variation_sd_pct'), '.2f')}"
            f"{'' if conv.get('converged_5pct') else ' (not converged)'}</td><td>{top}</td></tr>"
        )
    failures = "".join(f"<li>sample {f['sample']}: {escape(f['error'])}</li>" for f in s["failures"])
    by_error = ", ".join(f"{escape(k)} {v}" for k, v in s.get("failed_by_error", {}).items())
    infeasible = [v for v in s.get("infeasible_frames_per_sample", []) if v > 0]
    most = f", at most {max(infeasible)} in one sample" if infeasible else ""
    ex = summary.get("execution", {})
    lines = s.get("lines_of_action")
    lines_text = (
        f" Lines of action per sample: {lines['min']}-{lines['max']} (mean {lines['mean']:.1f})."
        if lines and summary.get("case") == "tlem2"
        else ""
    )
    html = f"""<!DOCTYPE html>
<html lang='en'><head><meta charset='utf-8'><title>{escape(summary["study"])}: Monte Carlo</title>
<style>body{{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}}
table{{border-collapse:collapse;font-size:.88em;margin:.6em 0 1.2em}}
th,td{{border:1px solid #ccc;padding:.25em .5em;text-align:left}}th{{background:#f2f2f2}}
td.num{{text-align:right;font-variant-numeric:tabular-nums}}img{{max-width:100%}}</style></head><body>
<h1>{escape(summary["study"])}: Latin-hypercube Monte Carlo</h1>
<p>{summary["samples"]} samples (seed {summary["seed"]}) of {len(summary["columns"])} sampled columns
from {len(summary["inputs"])} inputs, over {len(summary["trials"])} trial(s); {s["n_ok"]} ran,
{s["n_failed"]} failed (excluded from every statistic{": " + by_error if by_error else ""});
{s["n_with_infeasible_frames"]} with frames static optimisation did not solve
({s["infeasible_frames_total"]} frames{most}; excluded from the outputs at those frames).{lines_text}
Execution: {escape(str(ex.get("mode", "")))}, {_n(ex.get("samples_per_s"), ".1f")} samples/s.</p>
{_infeasible_table(s.get("infeasible_frames_per_sample", []))}
<h2>Inputs</h2>
<table><tr><th>input</th><th>kind</th><th>acts on</th><th>distribution</th><th>sampled columns</th></tr>
{_input_rows(summary)}</table>
<h2>Outputs at the peaks of the baseline curves (BW)</h2>
<table><tr><th>output</th><th>time (s)</th><th>baseline</th><th>mean</th><th>SD</th><th>CV (%)</th>
<th>min</th><th>max</th><th>n</th><th>excluded (unsolved)</th>
<th>last-10% variation of mean / SD (%)</th><th>largest PRCC</th></tr>{"".join(rows)}</table>
{"".join(figs)}
<h2>Sensitivity: partial rank correlation (Spearman's rho) of each force magnitude</h2>
{_sensitivity_table(summary)}
<p style='font-size:.85em;color:#555'>Bold: |PRCC| &ge; 0.5 with p &lt; 0.05. The columns are the inputs most
correlated with any output; summary.json holds every pair with p-values.</p>
<h2>Convergence with the number of samples</h2>
<figure><img src='figures/convergence.png' alt='convergence of mean and SD'>
<figcaption>Running mean and SD of each force magnitude at its baseline peak over the first n samples,
relative to the value over all samples; green: &plusmn;5%, the thesis's criterion over the last 10% of the
samples (the table's last-10% column).</figcaption></figure>
{f"<h2>Failed samples</h2><ul>{failures}</ul>" if failures else ""}
<p style='font-size:.85em;color:#555'>summary.json holds every number (Spearman and partial rank
correlations with p-values, running mean and SD, the curves' bands); outputs.csv one row per sample.</p>
</body></html>
"""
    return write_text(out / "report.html", html)
