"""``report.html`` of a Monte Carlo run (:mod:`musdisc.studies.montecarlo`), made from its
``summary.json`` alone: the outputs' statistics at the baseline peaks (Chapter 5, Table 1), the
inputs ranked by partial rank correlation, the convergence of mean and SD, the excluded samples,
and ``figures/contact_curves.png``: each joint's contact-force magnitude, mean +/- SD over the
samples against the baseline (Chapter 5, Figure 2)."""

from __future__ import annotations

import json
from html import escape
from pathlib import Path
from typing import Any

from musdisc.io.atomic import write_text
from musdisc.report.figures import figure, save_atomic

__all__ = ["write_montecarlo_report"]


def _n(x: Any, spec: str = ".3f") -> str:
    return "&ndash;" if x is None else format(x, spec)


def contact_figure(summary: dict, path: Path) -> None:
    """Per joint, per component: the baseline curve and the samples' mean +/- SD band (BW)."""
    import numpy as np

    t = np.asarray(summary["times_s"])
    joints = summary["joints"]
    comps = ["Fx", "Fy", "Fz", "F"]
    with figure(figsize=(3.2 * len(comps), 2.6 * len(joints))) as fig:
        axes = fig.subplots(len(joints), len(comps), squeeze=False, sharex=True)
        for r, joint in enumerate(joints):
            for c, comp in enumerate(comps):
                ax = axes[r][c]
                cur = summary["curves"][joint][comp]
                mean = np.array([np.nan if v is None else v for v in cur["mean_BW"]], float)
                sd = np.array([np.nan if v is None else v for v in cur["sd_BW"]], float)
                ax.fill_between(t, mean - sd, mean + sd, color="0.75", label="mean $\\pm$ SD")
                ax.plot(t, mean, color="0.4", lw=1, ls="--", label="mean")
                ax.plot(t, cur["baseline_BW"], color="k", lw=1.4, label="baseline (F0 100%)")
                for o in summary["outputs"]:
                    if o["joint"] == joint and o["component"] == comp:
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


def write_montecarlo_report(out_dir: str | Path, summary: dict | None = None) -> Path:
    """Writes ``out_dir/report.html`` and its figure; ``summary`` defaults to summary.json's."""
    out = Path(out_dir)
    if summary is None:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary is not None
    (out / "figures").mkdir(exist_ok=True)
    contact_figure(summary, out / "figures" / "contact_curves.png")
    s = summary["samples"]
    rows = []
    for o in summary["outputs"]:
        top = ", ".join(f"{escape(x['input'])} {_n(x['prcc'], '+.2f')}" for x in o["sensitivity"][:3])
        rows.append(
            f"<tr><td>{escape(o['name'])}</td><td class=num>{o['time_s']:.3f}</td>"
            f"<td class=num>{_n(o['baseline_BW'])}</td><td class=num>{_n(o['mean_BW'])}</td>"
            f"<td class=num>{_n(o['sd_BW'])}</td><td class=num>{_n(o['cv_pct'], '.1f')}</td>"
            f"<td class=num>{_n(o['min_BW'])}</td><td class=num>{_n(o['max_BW'])}</td>"
            f"<td class=num>{o['n_samples']}</td><td class=num>{o['n_excluded_unsolved_frame']}</td>"
            f"<td class=num>{_n(o['convergence'].get('last_10pct_variation_mean_pct'), '.2f')} / "
            f"{_n(o['convergence'].get('last_10pct_variation_sd_pct'), '.2f')}</td><td>{top}</td></tr>"
        )
    inputs = "".join(
        f"<tr><td>{escape(k)}</td><td>{escape(', '.join(summary['input_muscles'][k]))}</td>"
        f"<td>{escape(json.dumps(v))}</td></tr>"
        for k, v in summary["input_distributions"].items()
    )
    failures = "".join(f"<li>sample {f['sample']}: {escape(f['error'])}</li>" for f in s["failures"])
    ex = summary.get("execution", {})
    html = f"""<!DOCTYPE html>
<html lang='en'><head><meta charset='utf-8'><title>{escape(summary["study"])}: Monte Carlo</title>
<style>body{{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}}
table{{border-collapse:collapse;font-size:.88em;margin:.6em 0 1.2em}}
th,td{{border:1px solid #ccc;padding:.25em .5em;text-align:left}}th{{background:#f2f2f2}}
td.num{{text-align:right;font-variant-numeric:tabular-nums}}img{{max-width:100%}}</style></head><body>
<h1>{escape(summary["study"])}: Latin-hypercube Monte Carlo</h1>
<p>{summary["samples"]} samples (seed {summary["seed"]}), {len(summary["inputs"])} inputs;
{s["n_ok"]} ran, {s["n_failed"]} failed (excluded); {s["n_with_infeasible_frames"]} with frames static
optimisation did not solve ({s["infeasible_frames_total"]} frames; excluded from the outputs at those
frames). Execution: {escape(str(ex.get("mode", "")))}, {_n(ex.get("samples_per_s"), ".1f")} samples/s.</p>
<h2>Inputs (fractions of F0)</h2>
<table><tr><th>input</th><th>muscles</th><th>distribution</th></tr>{inputs}</table>
<h2>Contact forces at the peaks of the baseline curves (BW)</h2>
<table><tr><th>output</th><th>time (s)</th><th>baseline</th><th>mean</th><th>SD</th><th>CV (%)</th>
<th>min</th><th>max</th><th>n</th><th>excluded (unsolved)</th>
<th>last-10% variation of mean / SD (%)</th><th>largest PRCC</th></tr>{"".join(rows)}</table>
<figure><img src='figures/contact_curves.png' alt='contact force curves'>
<figcaption>Joint contact force components on the {escape(summary["on"])} body in the
{escape(summary["frame"])} frame (BW): baseline (black), mean &plusmn; SD over the samples (grey);
red lines: the baseline peaks where the statistics are taken.</figcaption></figure>
{f"<h2>Failed samples</h2><ul>{failures}</ul>" if failures else ""}
<p style='font-size:.85em;color:#555'>summary.json holds every number (Spearman and partial rank
correlations with p-values, running mean and SD); outputs.csv one row per sample.</p>
</body></html>
"""
    return write_text(out / "report.html", html)
