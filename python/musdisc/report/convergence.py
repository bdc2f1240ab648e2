"""HTML report of a convergence run: tables and figures after Chapter 3 of the thesis.

:func:`write_report` reads ``out_dir/convergence.json`` and ``out_dir/geometry.npz`` (written by
:func:`musdisc.discretise.convergence.run_dataset`) and writes ``out_dir/report.html`` and PNG figures in
``out_dir/figures/``:

* the attachment shapes and minimum numbers of lines next to the chapter's Table 1;
* the quality of the fits of the attachment areas;
* Fig. 3 analogues: ||M_n||, ||M_large - M_n|| and the force vs line density, both schemes;
* the comparison of the two sampling schemes;
* a Fig. 4 analogue: ||M_large||, ||M_reduced|| and e_a per muscle and attachment, in the
  reference pose;
* the large-vs-reduced errors per muscle and pose, with the force errors checked against the
  chapter's e_r,f < 1%;
* with several poses (``--poses rom``), a range-of-motion section: Fig. 5 and Fig. 6 analogues
  (moments and absolute errors in the extreme poses next to the reference pose), the converged
  densities and the relative moment errors over muscles and poses next to the chapter's
  numbers, the poses (Table 2 values, clipping) and min/mean/max per muscle over the poses;
* with ``classification_agreement`` (TLEM 2.0), the automatic shapes against the expert labels;
* with ``settings.about == "joint"``, moments and errors about the joint centres (Chapter 4
  style) instead of the attachment centroids, said in the header and in "How to read this".
* with bone meshes, the share of each muscle's force on lines that pass through a bone, per
  pose (:mod:`~musdisc.report.crossing_tables`);
* Fig. 2 analogues: the fitted areas, the attachment points and the lines on the bones.

This module draws the figures (:mod:`~musdisc.report.convergence_figures`,
:mod:`~musdisc.report.geometry_figure`), gathers the tables
(:mod:`~musdisc.report.convergence_tables`, :mod:`~musdisc.report.rom_tables`) and renders
``templates/convergence.html``. Nothing is left half-written: the page and the figures are made
in a temporary folder beside the run's folder and swapped in together only when everything has
been drawn (:func:`musdisc.io.run_output.run_output`).
"""

from __future__ import annotations

import re
from pathlib import Path

from musdisc.errors import MalformedFileError, MusdiscError
from musdisc.io.atomic import write_text
from musdisc.io.run_output import run_output
from musdisc.report import convergence_figures as figs
from musdisc.report import convergence_tables as tables
from musdisc.report import geometry_figure, rom_tables
from musdisc.report.crossing_tables import crossing_section
from musdisc.report.figures import DPI
from musdisc.report.geometry_figure import MAX_MESH_FACES
from musdisc.report.layout import number, render_page
from musdisc.report.moments import BROAD_LONGEST_MM, broad_reason, moment_groups, reference_groups
from musdisc.report.run_data import (
    about,
    bone_meshes,
    load_run,
    muscle_geometry,
    others_label,
    pose_names,
    several_poses,
    split_poses,
)
from musdisc.studies import thesis

# The tunables of the report (FIG4_GROUPS_PER_PAGE and ROM_GROUPS_PER_PAGE are this module's;
# the others are re-exported from where they are used, for the callers that read them here).
__all__ = [
    "BROAD_LONGEST_MM",
    "DPI",
    "FIG4_GROUPS_PER_PAGE",
    "MAX_MESH_FACES",
    "ROM_GROUPS_PER_PAGE",
    "write_report",
]

#: Bars per Fig. 4 page.
FIG4_GROUPS_PER_PAGE = 30
#: Muscle-attachment groups per Fig. 5 / Fig. 6 page.
ROM_GROUPS_PER_PAGE = 20


def write_report(out_dir: Path, *, progress: bool = False) -> Path:
    """Write ``out_dir/report.html`` and its figures in ``out_dir/figures/``; return the page.

    Reads ``out_dir/convergence.json`` and ``out_dir/geometry.npz``. The page and figures are
    written to temporary names and moved into place at the end, so a failure leaves neither a
    partial page nor partial figures (an earlier report, if any, is kept intact).
    Raises :class:`~musdisc.errors.MissingFileError` when an input is absent and
    :class:`~musdisc.errors.MalformedFileError` when it cannot be read.
    """
    out_dir = Path(out_dir)
    conv, geom = load_run(out_dir)
    # the page and its figures are made in a folder beside out_dir and swapped in together; the
    # run's other files (convergence.json, ...) stay
    with run_output(out_dir, option="DIR") as tmp:
        figs = tmp / "figures"
        figs.mkdir()
        try:
            page, _ = _render(conv, geom, figs, progress)
        except MalformedFileError as exc:  # a run_data check: name the file it is about
            if "convergence.json" in str(exc) or "geometry.npz" in str(exc):
                raise
            raise MalformedFileError(
                f"{out_dir / 'convergence.json'} does not follow the convergence.json schema ({exc}); "
                "rerun `musdisc convergence` to write it again"
            ) from exc
        except MusdiscError:
            raise
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise MalformedFileError(
                f"{out_dir / 'convergence.json'} does not follow the convergence.json schema "
                f"({type(exc).__name__}: {exc}); rerun `musdisc convergence` to write it again"
            ) from exc
        write_text(tmp / "report.html", page)
    return out_dir / "report.html"


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")
    return s[:60] or "muscle"


def _pages(groups: list[dict], per_page: int) -> list[list[dict]]:
    return [groups[k:k + per_page] for k in range(0, len(groups), per_page)]


def _render(conv: dict, geom: dict, tmp: Path, progress: bool) -> tuple[str, list[str]]:
    """Draw every figure into ``tmp``; return the page and the figures' file names."""
    muscles = conv["muscles"]
    meshes = bone_meshes(geom)
    mgs = {m["name"]: muscle_geometry(geom, m["name"]) for m in muscles}
    fig2: dict[str, str] = {}
    fig3: dict[str, str] = {}
    names: list[str] = []
    it = list(enumerate(muscles))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="report figures", unit="muscle")
    for i, m in it:
        slug = f"{i:02d}_{_slug(m['name'])}"
        n3 = f"fig3_{slug}.png"
        figs.fig3(conv, m, tmp / n3)
        fig3[m["name"]] = f"figures/{n3}"
        n2 = f"fig2_{slug}.png"
        geometry_figure.fig2(m, mgs[m["name"]], meshes, tmp / n2)
        fig2[m["name"]] = f"figures/{n2}"
        names += [n3, n2]
    how = about(conv)
    several = several_poses(conv)
    fig4: list[str] = []
    pages = _pages(reference_groups(conv), FIG4_GROUPS_PER_PAGE)
    for j, chunk in enumerate(pages):
        n4 = f"fig4_{j + 1:02d}.png"
        label = f", part {j + 1} of {len(pages)}" if len(pages) > 1 else ""
        figs.fig4(chunk, tmp / n4, label, about=how, pose_text="reference pose" if several else "")
        fig4.append(f"figures/{n4}")
        names.append(n4)
    fig5: list[str] = []
    fig6: list[str] = []
    if several:
        others = others_label(conv)
        n_others = max(len(split_poses(m)[1]) for m in muscles)
        rom = moment_groups(conv)
        # e_a of a single-line muscle is zero by construction: Fig. 6 leaves them out
        for prefix, draw, out, gs in (
            ("fig5", figs.fig5, fig5, rom),
            ("fig6", figs.fig6, fig6, [g for g in rom if not g["single_line"]]),
        ):
            pages = _pages(gs, ROM_GROUPS_PER_PAGE)
            for j, chunk in enumerate(pages):
                label = f", part {j + 1} of {len(pages)}" if len(pages) > 1 else ""
                name = f"{prefix}_{j + 1:02d}.png"
                draw(chunk, tmp / name, label, about=how, others=others, n_others=n_others)
                out.append(f"figures/{name}")
                names.append(name)
    context = _context(conv, mgs, fig2=fig2, fig3=fig3, fig4=fig4, fig5=fig5, fig6=fig6)
    return render_page("convergence.html", **context), names


def _context(conv: dict, mgs: dict[str, dict], *, fig2: dict[str, str], fig3: dict[str, str],
             fig4: list[str], fig5: list[str], fig6: list[str]) -> dict:
    """What ``templates/convergence.html`` shows, from convergence.json and the figures."""
    ds = conv.get("dataset") or {}
    st = conv.get("settings") or {}
    muscles = conv["muscles"]
    several = several_poses(conv)
    rom = None
    if several:
        rom = {
            "n_poses": len(pose_names(conv)),
            "kinematic_model": st.get("kinematic_model") or "",
            "notes": st.get("kinematics_notes") or [],
            "pose_head": rom_tables.POSE_HEAD, "pose_rows": rom_tables.pose_rows(conv),
            "density_head": rom_tables.DENSITY_HEAD, "density_rows": rom_tables.density_rows(conv),
            "er_head": rom_tables.ER_HEAD, "er_rows": rom_tables.er_rows(conv),
            "per_muscle_head": rom_tables.PER_MUSCLE_HEAD,
            "per_muscle_rows": rom_tables.per_muscle_rows(conv),
            "broad_longest_mm": BROAD_LONGEST_MM,
            "broad": [f"{m['name']} ({r})" for m in muscles if (r := broad_reason(m))],
            "fig5": fig5, "fig6": fig6,
        }
    return {
        "title": f"musdisc report: {ds.get('name', '')}",
        "heading": f"musdisc report: {ds.get('name', 'unnamed dataset')}",
        "banner": ("SYNTHETIC DATA: this dataset was made up to test the method; its numbers say "
                   "nothing about real muscles.") if ds.get("synthetic") else "",
        "info": tables.header_info(conv),
        "attribution": [("Provenance", ds.get("provenance", "")), ("Licence", ds.get("licence", ""))],
        "footer": [f"Method and reference numbers: {thesis.CITATION}"],
        "thesis": thesis,
        "joint": about(conv) == "joint",
        "centres": tables.centres_text(conv),
        "several": several,
        "others": others_label(conv),
        "main": st.get("scheme", "equal-area"),
        "tol_pct": 100 * number(st.get("tolerance", 0.05)),
        "table1": {"head": tables.TABLE1_HEAD, "rows": tables.table1_rows(conv)},
        "fits": {"head": tables.FIT_HEAD, "rows": tables.fit_rows(conv)},
        "agreement": tables.agreement(conv),
        "sweeps": {
            "summary": tables.sweep_summary(conv),
            "figures": [(m["name"], fig3[m["name"]]) for m in muscles if m["name"] in fig3],
            "head": tables.SCHEME_HEAD, "rows": tables.scheme_rows(conv),
        },
        "errors": {
            "figures": fig4,
            "head": tables.ERROR_HEAD, "rows": tables.error_rows(conv),
            "force": tables.force_finding(conv, mgs),
            "chapter": tables.chapter_errors(conv),
        },
        "rom": rom,
        "crossing": crossing_section(conv),
        "geometry": {
            "max_large_lines": geometry_figure.MAX_LARGE_LINES_DRAWN,
            "figures": [(m["name"], fig2[m["name"]]) for m in muscles if m["name"] in fig2],
        },
    }
