"""The walking report: the joint contact forces of a :func:`musdisc.gait.pipeline.run_gait` result
as a figure and a page (``gait.html``, from ``templates/gait.html``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from musdisc.gait.pipeline import GaitResult
from musdisc.io.atomic import write_text
from musdisc.report.figures import figure, save_atomic
from musdisc.report.layout import render_page

__all__ = ["write_gait_report"]

#: The joints the page shows (their names contain one of these).
_JOINTS = ("hip", "knee", "ankle")


def write_gait_report(r: GaitResult, out_dir: str | Path) -> Path:
    """Writes ``figures/joint_contact.png`` (hip, knee and ankle contact force resultants in body
    weights over the analysed window) and ``gait.html`` into ``out_dir``; returns the page's path."""
    out = Path(out_dir)
    resultant = np.linalg.norm(r.reactions[:, :, :3], axis=2)
    shown = [(k, j) for k, j in enumerate(r.joint_names) if any(s in j for s in _JOINTS)]
    _joint_contact_figure(r, resultant, shown, out / "figures" / "joint_contact.png")
    rows = [
        [j, f"{np.max(resultant[:, k]) / r.body_weight_N:.2f}",
         f"{r.times[int(np.argmax(resultant[:, k]))]:.3f}"]
        for k, j in shown
    ]
    page = render_page(
        "gait.html",
        title="musdisc gait",
        heading="Joint contact forces",
        body_weight=f"{r.body_weight_N:.1f}",
        figure="figures/joint_contact.png",
        rows=rows,
    )
    return write_text(out / "gait.html", page)


def _joint_contact_figure(r: GaitResult, resultant: np.ndarray, shown: list[tuple[int, str]],
                          path: Path) -> None:
    pct = 100 * (r.times - r.times[0]) / (r.times[-1] - r.times[0])
    with figure(figsize=(7, 4), constrained_layout=True) as fig:
        ax = fig.subplots()
        for k, j in shown:
            ax.plot(pct, resultant[:, k] / r.body_weight_N, label=j)
        ax.set_xlabel("% of the analysed window (gait cycle)")
        ax.set_ylabel("joint contact force (body weights)")
        ax.set_title("joint reaction on the child body, resultant (musdisc)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        path.parent.mkdir(exist_ok=True)
        save_atomic(fig, path, 110)
