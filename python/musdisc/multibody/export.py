"""Discretised models: every dataset muscle as n lines of action, written as an OpenSim model.

``musdisc build DATASET (--lines N | --density D | --converged) --osim OUT.osim``: the dataset's
[kinematics] model is the base; each dataset muscle replaces the model muscles listed for it in
``[kinematics] muscles`` (the first is the template: class and properties are kept) and becomes
lines ``<muscle>_<k>`` whose path points are the line's points in the model body frames. The
maximum isometric force of the muscle, PCSA x sigma, is shared over its lines (evenly, or by the
bundle shares of a muscle with several sub-area pairs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from musdisc.discretise.lines import build as build_core
from musdisc.discretise.lines import named
from musdisc.errors import InputError
from musdisc.model import Dataset, Muscle

__all__ = ["line_count", "build_osim"]


def line_count(
    core,
    muscle: Muscle,
    *,
    lines: int | None,
    density: float | None,
    converged: bool,
    scheme: str,
    tolerance: float = 0.05,
) -> int:
    """The admissible number of lines asked for (lines, lines per mm of the longest attachment
    dimension, or the converged density of the reference pose)."""
    if lines is not None:
        return core.next_admissible(int(lines), scheme)
    if density is not None:
        return core.next_admissible(max(1, round(density * 1e3 * core.longest)), scheme)
    if converged:
        res = core.convergence(muscle.max_force_N, tolerance=tolerance, scheme=scheme)[0]
        return int(res["n_converged"] if res["n_converged"] is not None else res["n_large"])
    raise InputError("give one of --lines N, --density D (lines/mm) or --converged")


def build_osim(
    dataset: Dataset,
    out: str | Path,
    *,
    lines: int | None = None,
    density: float | None = None,
    converged: bool = False,
    scheme: str = "equal-area",
    muscles: list[str] | None = None,
) -> dict:
    """Writes the discretised model; returns {muscle: number of lines}."""
    from musdisc.io.osim.writer import DiscretisedMuscle, write_discretised_osim
    from musdisc.multibody.rom import link_dataset

    link = link_dataset(dataset)
    if link is None or "model" not in dataset.kinematics:
        raise InputError(
            f'{dataset.source}: `musdisc build` needs [kinematics] model = "base.osim" in the manifest '
            "(the OpenSim model the discretised muscles are written into)"
        )
    mapping = dict(dataset.kinematics.get("muscles", {}))
    out_muscles, counts = [], {}
    selected = [dataset.muscle(m) for m in muscles] if muscles else list(dataset.muscles)
    for m in selected:
        core = build_core(m)
        with named(m):
            n = line_count(core, m, lines=lines, density=density, converged=converged, scheme=scheme)
            local, bodies = link.lines_in_body_frames(m, core.lines(n, scheme))
        replaces = tuple(mapping.get(m.name, ()))
        out_muscles.append(
            DiscretisedMuscle(
                name=m.name,
                lines=local,
                bodies=tuple(bodies),
                max_isometric_force=m.max_force_N,
                shares=np.asarray(core.line_shares(n, scheme)),
                template=replaces[0] if replaces else None,
                replaces=replaces,
            )
        )
        counts[m.name] = n
    write_discretised_osim(
        dataset.kinematics["model"],
        out,
        out_muscles,
        notes=f"written by musdisc from {dataset.source} ({scheme} scheme): "
        + ", ".join(f"{k} {v} lines" for k, v in counts.items()),
    )
    return counts
