"""The walking report: the joint contact forces of a :func:`musdisc.gait.pipeline.run_gait` result
as a figure and a page (``gait.html``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from musdisc.gait.pipeline import GaitResult
from musdisc.io.atomic import atomic_path, write_text

__all__ = ["write_gait_report"]


def write_gait_report(r: GaitResult, out_dir: str | Path) -> Path:
    """Writes ``figures/joint_contact.png`` (hip, knee and ankle contact force resultants in body
    weights over the analysed window) and ``gait.html`` into ``out_dir``; returns the page's path."""
    out = Path(out_dir)
    resultant = np.linalg.norm(r.reactions[:, :, :3], axis=2)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pct = 100 * (r.times - r.times[0]) / (r.times[-1] - r.times[0])
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    try:
        for k, j in enumerate(r.joint_names):
            if any(s in j for s in ("hip", "knee", "ankle")):
                ax.plot(pct, resultant[:, k] / r.body_weight_N, label=j)
        ax.set_xlabel("% of the analysed window (gait cycle)")
        ax.set_ylabel("joint contact force (body weights)")
        ax.set_title("joint reaction on the child body, resultant (musdisc)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        (out / "figures").mkdir(exist_ok=True)
        with atomic_path(out / "figures" / "joint_contact.png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    rows = "".join(
        f"<tr><td>{j}</td><td>{np.max(resultant[:, k]) / r.body_weight_N:.2f}</td>"
        f"<td>{r.times[int(np.argmax(resultant[:, k]))]:.3f}</td></tr>"
        for k, j in enumerate(r.joint_names)
        if any(s in j for s in ("hip", "knee", "ankle"))
    )
    return write_text(
        out / "gait.html",
        f"""<!doctype html><html><head><meta charset="utf-8"><title>musdisc gait</title>
<style>body{{font-family:sans-serif;max-width:900px;margin:2em auto}}
td,th{{padding:2px 8px}}</style></head><body>
<h1>Joint contact forces</h1><p>Static optimisation (sum of squared activations, ideal force generators), then
joint reaction on each joint's child body; resultant force in body weights ({r.body_weight_N:.1f} N).</p>
<img src="figures/joint_contact.png" alt="joint contact forces"><table><tr><th>joint</th><th>peak (BW)</th>
<th>at t (s)</th></tr>{rows}</table></body></html>
""",
    )
