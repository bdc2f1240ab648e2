"""The validation report (``musdisc validate``): the hip moment arms of a dataset's lines of
action beside a many-fibre muscle model, the dataset model's bundles and published curves
(:mod:`musdisc.studies.validation`), as ``report.html`` with ``figures/moment_arms.png``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from musdisc.report.figures import figure, save
from musdisc.report.layout import render_page
from musdisc.studies.validation import TARGET_IN_BAND, TARGET_RMSE_MM, Validation, to_json

__all__ = ["SCORE_HEAD", "write_validation_report"]

SCORE_HEAD = [
    "Muscle",
    "Motion",
    "lines (large / reduced)",
    "RMSE large (mm)",
    "RMSE reduced (mm)",
    "RMSE bundles (mm)",
    "in 5-95% band, large",
    "in band, bundles",
    "through bone, large (max %)",
    "e_r hip moment, reduced vs large (max %)",
    "targets met",
]


def _f(x, spec: str = ".1f") -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _figure(v: Validation, path: Path) -> None:
    muscles = list(dict.fromkeys(r.muscle for r in v.results))
    coords = list(dict.fromkeys(r.coordinate for r in v.results))
    with figure(figsize=(4.2 * len(coords), 3.2 * len(muscles)), constrained_layout=True) as fig:
        axes = np.atleast_2d(fig.subplots(len(muscles), len(coords), squeeze=False))
        for r in v.results:
            ax = axes[muscles.index(r.muscle), coords.index(r.coordinate)]
            a = np.degrees(r.angles_rad)
            ax.fill_between(a, 1e3 * r.fibre_p5_m, 1e3 * r.fibre_p95_m, color="0.85", label="fibres 5-95%")
            ax.plot(a, 1e3 * r.fibre_mean_m, color="k", lw=1.6, label="fibres mean")
            ax.plot(a, 1e3 * r.large_m, color="C0", lw=1.6, label=f"musdisc large ({r.n_large})")
            ax.plot(
                a, 1e3 * r.reduced_m, color="C1", lw=1.2, ls="--", label=f"musdisc reduced ({r.n_reduced})"
            )
            if r.bundles_m is not None:
                ax.plot(a, 1e3 * r.bundles_m, color="C2", lw=1.2, ls=":", label="model bundles")
            for c in v.literature:
                if c.muscle == r.muscle and c.coordinate == r.coordinate:
                    ax.plot(
                        np.degrees(c.angles_rad), 1e3 * c.arms_m, color="C3", lw=1, ls="-.", label=c.label
                    )
            ax.set_title(f"{r.muscle}: {r.coordinate}", fontsize=9)
            ax.set_xlabel(f"{r.coordinate} (deg)", fontsize=8)
            ax.set_ylabel("moment arm (mm)", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.axhline(0, color="0.6", lw=0.5)
            ax.legend(fontsize=6)
        save(fig, path)


def write_validation_report(v: Validation, out_dir: Path) -> Path:
    """Writes ``out_dir/report.html`` and ``out_dir/figures/moment_arms.png``."""
    out_dir = Path(out_dir)
    (out_dir / "figures").mkdir(exist_ok=True)
    _figure(v, out_dir / "figures" / "moment_arms.png")
    doc = to_json(v)
    rows, missed, reasons = [], [], []
    labels = {"rmse": "RMSE", "in_band": "band", "no_crossing": "no bone"}
    for s in doc["scores"]:
        met = s["targets_met"]
        ok = all(met.values())
        if not ok:
            missed.append(f"{s['muscle']} ({s['coordinate']})")
            reasons.append(
                (
                    f"{s['muscle']}, {s['coordinate']}",
                    ", ".join(labels[k] for k, v in met.items() if not v),
                    s["why_not"],
                )
            )
        rows.append(
            [
                s["muscle"],
                s["coordinate"],
                f"{s['n_large']} / {s['n_reduced']}",
                _f(s["rmse_large_mm"]),
                _f(s["rmse_reduced_mm"]),
                _f(s["rmse_bundles_mm"]),
                _f(None if s["in_band_large"] is None else 100 * s["in_band_large"], ".0f") + "%",
                _f(None if s["in_band_bundles"] is None else 100 * s["in_band_bundles"], ".0f") + "%",
                _f(s["crossing_large_max_pct"], ".0f"),
                _f(s["e_r_hip_moment_max_pct"], ".1f"),
                "all" if ok else ", ".join(labels[k] for k, v in met.items() if v) or "none",
            ]
        )
    page = render_page(
        "validation.html",
        title=f"musdisc validation: {v.dataset}",
        heading=f"musdisc validation: {v.dataset} ({v.routing} lines)",
        info=[
            ("Fibre model", v.fibre_source),
            ("Routing", v.routing),
            ("Sign convention", doc["sign_convention"]),
        ],
        head=SCORE_HEAD,
        rows=rows,
        missed=missed,
        reasons=reasons,
        target_rmse=TARGET_RMSE_MM,
        target_band=100 * TARGET_IN_BAND,
        literature=sorted({c.label for c in v.literature}),
        notes=v.notes,
        footer=["Fibre model: Modenese L. & Kohout J. (2020), Ann Biomed Eng 48:757-772."],
    )
    path = out_dir / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
