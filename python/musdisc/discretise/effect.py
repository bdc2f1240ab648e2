"""The mechanical effect of a muscle: the generalised force vector Y_n = A_n U_n.

``Y = [F_o, M_o, F_i, M_i, (M_o(r), M_i(r)) for each extra point r]``, newtons and newton-metres:
F_o is the resultant force of the lines on the origin bone (along each line's first segment),
M_o its moment about the origin centroid (mean of the origin points); F_i and M_i the same on the
insertion bone (last segment, insertion centroid); M(r) the moments of the same forces about r
(for example a joint centre). Each of the n lines carries u = PCSA * sigma / n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from musdisc import _core
from musdisc.discretise.lines import build
from musdisc.model import Muscle

__all__ = ["Effect", "effect", "matrix_a", "rank", "split"]


@dataclass(frozen=True)
class Effect:
    """One generalised force vector, split. Vectors are (3,) float64."""

    force_origin_N: np.ndarray
    moment_origin_Nm: np.ndarray
    force_insertion_N: np.ndarray
    moment_insertion_Nm: np.ndarray
    #: name -> (moment of the origin-bone forces, moment of the insertion-bone forces), N m
    moments_about: dict[str, tuple[np.ndarray, np.ndarray]]


def split(y: np.ndarray, ref_names: list[str] | tuple[str, ...] = ()) -> Effect:
    """Splits ``y : (12 + 6k,)`` into its parts."""
    y = np.asarray(y, dtype=np.float64)
    about = {
        name: (y[12 + 6 * r : 15 + 6 * r].copy(), y[15 + 6 * r : 18 + 6 * r].copy())
        for r, name in enumerate(ref_names)
    }
    return Effect(y[0:3].copy(), y[3:6].copy(), y[6:9].copy(), y[9:12].copy(), about)


def effect(
    muscle: Muscle | _core.Muscle,
    n: int,
    *,
    force: float | None = None,
    scheme: str = "equal-area",
    poses: np.ndarray | None = None,
    refs: np.ndarray | None = None,
    ref_bodies: list[str] | None = None,
) -> np.ndarray:
    """Y for n lines: ``(p, 12 + 6k) float64``.

    force : PCSA * sigma in N (default: the dataset muscle's); poses : (p, 4, 4) rigid transforms
    of the insertion body; refs : (k, 3) metres, fixed to ``ref_bodies`` ('origin'|'insertion').
    """
    core = muscle if isinstance(muscle, _core.Muscle) else build(muscle)
    if force is None:
        if not isinstance(muscle, Muscle):
            from musdisc.errors import ParameterError

            raise ParameterError("give force= (N) when passing a core muscle model")
        force = muscle.max_force_N
    p = None if poses is None else np.ascontiguousarray(poses, dtype=np.float64)
    r = None if refs is None else np.ascontiguousarray(refs, dtype=np.float64).reshape(-1, 3)
    return core.effect(int(n), float(force), scheme, p, r, ref_bodies)


def matrix_a(muscle: Muscle | _core.Muscle, n: int, scheme: str = "equal-area") -> np.ndarray:
    """A : (12, n), column k = Y of line k for a unit force; Y = A U."""
    core = muscle if isinstance(muscle, _core.Muscle) else build(muscle)
    return core.matrix_a(int(n), scheme)


def rank(
    muscle: Muscle | _core.Muscle, n: int, scheme: str = "equal-area", rtol: float = 1e-8
) -> tuple[int, np.ndarray]:
    """Numerical rank of A (SVD; moment rows divided by the centroid distance; singular values
    above ``rtol`` times the largest count) and the singular values."""
    core = muscle if isinstance(muscle, _core.Muscle) else build(muscle)
    r, s = core.rank(int(n), scheme, rtol)
    return r, np.asarray(s)
