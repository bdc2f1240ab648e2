"""The bone-crossing section of the convergence report: per muscle and pose, the share of the
muscle's force on lines that pass through a bone (``crossing`` in convergence.json, written by
:func:`musdisc.discretise.convergence.analyse_muscle` with the dataset's bone meshes)."""

from __future__ import annotations

from musdisc.report.layout import number

__all__ = ["CROSSING_HEAD", "crossing_section"]

CROSSING_HEAD = [
    "Muscle",
    "Pose",
    "crossing, large (%)",
    "crossing, reduced (%)",
    "touching, large (%)",
    "bones crossed (large, % of force)",
]


def _pct(v) -> str:
    x = number(v)
    return "" if x != x else f"{x:.1f}"


def crossing_section(conv: dict) -> dict | None:
    """Rows of the crossing table and the settings it was made with; None when the run checked
    no bone (a dataset without bone meshes, or a run before the check existed)."""
    st = (conv.get("settings") or {}).get("crossing") or {}
    rows, worst = [], None
    for m in conv["muscles"]:
        for p in m["poses"]:
            c = p.get("crossing")
            if not c:
                continue
            large, reduced = c["large"], c["reduced"]
            bones = ", ".join(f"{k} {v:.0f}" for k, v in large["by_bone_pct"].items() if v and v > 0)
            rows.append([m["name"], p["pose"], _pct(large["pct"]), _pct(reduced["pct"]),
                         _pct(large["touch_pct"]), bones])
            if worst is None or number(large["pct"]) > worst[2]:
                worst = (m["name"], p["pose"], number(large["pct"]))
    if not rows:
        return None
    return {
        "head": CROSSING_HEAD,
        "rows": rows,
        "definition": st.get("definition", ""),
        "margin_mm": st.get("end_margin_mm"),
        "notes": st.get("notes") or [],
        "worst": worst,
        "none": all(r[2] in ("0.0", "") and r[3] in ("0.0", "") for r in rows),
    }
