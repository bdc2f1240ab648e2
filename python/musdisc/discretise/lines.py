"""Lines of action: build the Rust muscle model from a dataset muscle and generate lines.

The bundle map (which origin point joins which insertion point) is documented in
``rust/musdisc-core/src/lines.rs`` and in the README: line-line by matching arc-length fraction,
plane-line with two plane points for every line point (``strips``), all lines ending at a point
attachment, orientation chosen for the least total squared length so that lines do not cross;
n = 1 is the centroid-to-centroid line. Two sampling schemes: ``strips`` (the chapter's) and
``equal-area`` (midpoint quadrature of the area).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

from musdisc import _core
from musdisc.errors import EffectError, FitError, LinesError, UnknownNameError, ZeroLengthLineError
from musdisc.model import Area, Muscle

SCHEMES = ("strips", "equal-area")

__all__ = ["SCHEMES", "build", "generate", "named", "via_bodies"]

def via_bodies(muscle: Muscle) -> list[str]:
    """'origin' or 'insertion' for each via area, from its body name."""
    o = {a.body for a in muscle.origins}
    i = {a.body for a in muscle.insertions}
    out = []
    for v in muscle.vias:
        if v.body in o or v.body == "origin":
            out.append("origin")
        elif v.body in i or v.body == "insertion":
            out.append("insertion")
        else:
            raise UnknownNameError(
                f"muscle {muscle.name!r}: via area {v.name!r} is fixed to body {v.body!r}, which is "
                f"neither the origin body ({', '.join(sorted(o))}) nor the insertion body "
                f"({', '.join(sorted(i))}); set body to one of them"
            )
    return out


def _areas(areas: tuple[Area, ...]) -> list[tuple[np.ndarray, str | None, bool]]:
    return [(np.ascontiguousarray(a.points, dtype=np.float64), a.shape, a.ordered) for a in areas]


def build(muscle: Muscle) -> _core.Muscle:
    """Fits every area of ``muscle`` and returns the immutable core model.

    Errors name the muscle, the area and its source file, and say how to fix it.
    """
    vias = [
        (np.ascontiguousarray(a.points, dtype=np.float64), a.shape, a.ordered, b)
        for a, b in zip(muscle.vias, via_bodies(muscle), strict=False)
    ]
    bundles = None if muscle.bundles is None else [(o, i, w) for o, i, w in muscle.bundles]
    try:
        return _core.Muscle(
            _areas(muscle.origins),
            _areas(muscle.insertions),
            vias,
            bundles,
            muscle.classify or None,
        )
    except (FitError, LinesError) as e:
        # the core's error carries its fields: side and index of the area for an area's fit error
        side, k = getattr(e, "side", None), getattr(e, "index", None)
        msg = str(e)
        extra: dict[str, object] = {"muscle": muscle.name}
        if side in ("origin", "insertion", "via") and isinstance(k, int):
            area = {"origin": muscle.origins, "insertion": muscle.insertions, "via": muscle.vias}[side][k]
            where = f" from {area.source}" if area.source else ""
            inner = msg.removeprefix(f"{side} area {k}: ")
            msg = f"muscle {muscle.name!r}, {side} area {area.name!r}{where}: {inner}"
            extra |= {"area": area.name, "source": area.source}
        else:
            msg = f"muscle {muscle.name!r}: {msg}"
        err = type(e)(msg)
        err.__dict__.update(vars(e) | extra)
        raise err from e


def generate(muscle: Muscle | _core.Muscle, n: int, scheme: str = "equal-area") -> np.ndarray:
    """n lines of action: ``(n, path_len, 3) float64, metres`` (origin, vias, insertion)."""
    core = muscle if isinstance(muscle, _core.Muscle) else build(muscle)
    return core.lines(int(n), scheme)


@contextlib.contextmanager
def named(muscle: Muscle) -> Iterator[None]:
    """Re-raises the core's line and effect errors raised inside the block (a zero-length line,
    an inadmissible count) with the muscle, its areas and their sources named, and the fix."""
    try:
        yield
    except (LinesError, EffectError) as e:
        if str(e).startswith(f"muscle {muscle.name!r}"):
            raise

        def areas(side: str, items) -> str:
            return ", ".join(f"{side} {a.name!r}" + (f" from {a.source}" if a.source else "") for a in items)

        where = f"{areas('origin', muscle.origins)}; {areas('insertion', muscle.insertions)}"
        msg = f"muscle {muscle.name!r} ({where}): {e}"
        if isinstance(e, ZeroLengthLineError):
            msg += "; check the areas' bodies and coordinates (and their units)"
        err = type(e)(msg)
        err.__dict__.update(vars(e) | {"muscle": muscle.name})
        raise err from e
