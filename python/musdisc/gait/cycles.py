"""Gait cycles from the ground reactions, per side.

A cycle of a side runs from one heel strike of that side's foot to the next. A heel strike is the
time the vertical ground reaction on the foot (the sum over every ExternalForce whose
``applied_to_body`` is a body of that side's foot) rises through ``threshold_N``, linearly
interpolated between samples. Contact ends (toe-off) where the force falls through
``threshold_N`` for the last time before it drops below ``release_N`` (the hysteresis: by
default half the threshold), so that a force wobbling around the threshold during stance or
swing makes no extra event. A record that starts in contact has no heel strike there (the
strike happened before the data), so a trial of one stride in contact at its start holds no
full cycle of that side: :func:`find_gait_cycles` then returns an empty list, and
:func:`cycles_or_error` raises an :class:`~musdisc.errors.InputError` that lists the events it
found.

The side of a force is its ``applied_to_body``: a body of the foot of side ``"L"`` / ``"R"`` is
one whose name ends in ``_l`` / ``_r`` (case-insensitive: ``calcn_l``, ``toes_l``, ``foot_l``,
``talus_l``) or is given in ``bodies``. Forces must be expressed in ground. Vertical is ``up``
(default +y, OpenSim's convention; pass minus the model's gravity for another). A threshold in
body weights is ``threshold_N = fraction * body_weight_N``.

Units: s, N.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from musdisc.errors import InputError

__all__ = ["FootEvents", "GaitCycle", "cycles_or_error", "foot_events", "find_gait_cycles", "side_bodies"]

_SIDES = {"l": "L", "r": "R", "left": "L", "right": "R"}


@dataclass(frozen=True)
class GaitCycle:
    """One gait cycle of ``side`` ("L" or "R"): heel strike ``t_start`` to the next heel strike
    ``t_end`` (s); ``toe_off`` (s) the end of the stance in between (None if the force never fell
    through the threshold, e.g. a second plate missing)."""

    side: str
    t_start: float
    t_end: float
    toe_off: float | None

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    @property
    def stance_fraction(self) -> float | None:
        """Stance over the cycle's duration (about 0.6 in walking), or None without toe-off."""
        return None if self.toe_off is None else (self.toe_off - self.t_start) / self.duration_s


@dataclass(frozen=True)
class FootEvents:
    """The contact events of one side: heel strikes and toe-offs (s, increasing), the forces
    summed (their names) and the record's time span (s)."""

    side: str
    heel_strikes: tuple[float, ...]
    toe_offs: tuple[float, ...]
    forces: tuple[str, ...]
    span_s: tuple[float, float]

    def describe(self) -> str:
        def ts(v: tuple[float, ...]) -> str:
            return ", ".join(f"{t:.3f}" for t in v) or "none"

        return (
            f"heel strikes of side {self.side} ({' + '.join(self.forces)}): {ts(self.heel_strikes)} s; "
            f"toe-offs {ts(self.toe_offs)} s; data {self.span_s[0]:g}-{self.span_s[1]:g} s"
        )


def _side(side: str) -> str:
    s = _SIDES.get(str(side).lower())
    if s is None:
        raise InputError(f'side {side!r} is not a side; use "L" or "R"')
    return s


def side_bodies(loads, side: str) -> list[str]:
    """Names of the bodies of ``loads``' forces that belong to side ``side`` (by the ``_l`` /
    ``_r`` suffix of their ``applied_to_body``)."""
    suffix = "_" + _side(side).lower()
    return sorted(
        {f.applied_to_body_name for f in loads.forces if f.applied_to_body_name.lower().endswith(suffix)}
    )


def _vertical(loads, side: str, bodies: Iterable[str] | None, up) -> tuple[np.ndarray, tuple[str, ...]]:
    s = _side(side)
    chosen = set(bodies) if bodies is not None else set(side_bodies(loads, s))
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    total = np.zeros(len(loads.time))
    used = []
    for f in loads.forces:
        if f.applied_to_body_name not in chosen or f.force_columns is None:
            continue
        if f.force_expressed_in_body != 0:
            raise InputError(
                f"{loads.path}: ExternalForce {f.name} on {f.applied_to_body_name} is not expressed in "
                "ground; gait cycles are found from ground-expressed forces (give the trial a window instead)"
            )
        total += np.column_stack([loads.data.column(c) for c in f.force_columns]) @ u
        used.append(f.name)
    if not used:
        onto = ", ".join(sorted({f.applied_to_body_name for f in loads.forces})) or "nothing"
        raise InputError(
            f"{loads.path}: no ExternalForce is applied to a body of side {s} "
            f"({', '.join(sorted(chosen)) or 'no body name ends in _' + s.lower()}; the forces are applied "
            f"to {onto}); its gait cycles cannot be found from the ground reactions (give the trial a window)"
        )
    return total, tuple(used)


def foot_events(
    loads,
    side: str,
    *,
    threshold_N: float = 20.0,
    release_N: float | None = None,
    bodies: Iterable[str] | None = None,
    up=(0.0, 1.0, 0.0),
) -> FootEvents:
    """Heel strikes and toe-offs of one side (see the module docstring). ``loads`` is an
    :class:`musdisc.io.loads.ExternalLoads`."""
    if not (np.isfinite(threshold_N) and threshold_N > 0):
        raise InputError(f"threshold_N must be a positive force (N), got {threshold_N}")
    release = 0.5 * threshold_N if release_N is None else float(release_N)
    if not (0 <= release <= threshold_N):
        raise InputError(f"release_N must be between 0 and threshold_N = {threshold_N} N, got {release}")
    f, used = _vertical(loads, side, bodies, up)
    t = np.asarray(loads.time, float)

    def crossing(k: int, level: float) -> float:
        return float(t[k] + (level - f[k]) / (f[k + 1] - f[k]) * (t[k + 1] - t[k]))

    strikes, offs = [], []
    contact = bool(f[0] > threshold_N)  # in contact at the start: that strike is not in the data
    last_down = None
    for k in range(len(f) - 1):
        if not contact:
            if f[k] <= threshold_N < f[k + 1]:
                strikes.append(crossing(k, threshold_N))
                contact, last_down = True, None
        else:
            if f[k] > threshold_N >= f[k + 1]:
                last_down = crossing(k, threshold_N)
            if f[k + 1] < release:
                offs.append(last_down if last_down is not None else crossing(k, release))
                contact = False
            elif f[k + 1] > threshold_N:
                last_down = None
    return FootEvents(
        side=_side(side),
        heel_strikes=tuple(strikes),
        toe_offs=tuple(offs),
        forces=used,
        span_s=(float(t[0]), float(t[-1])),
    )


def find_gait_cycles(
    loads,
    side: str,
    *,
    threshold_N: float = 20.0,
    release_N: float | None = None,
    t0: float | None = None,
    t1: float | None = None,
    bodies: Iterable[str] | None = None,
    up=(0.0, 1.0, 0.0),
) -> list[GaitCycle]:
    """Every full gait cycle of ``side`` ("L" or "R") in the ExternalLoads ``loads``, heel strike
    to heel strike, in time order; only those within ``t0``-``t1`` (s) if given. Empty when there
    is none (see :func:`cycles_or_error`)."""
    ev = foot_events(loads, side, threshold_N=threshold_N, release_N=release_N, bodies=bodies, up=up)
    lo = -np.inf if t0 is None else t0 - 1e-9
    hi = np.inf if t1 is None else t1 + 1e-9
    hs = [h for h in ev.heel_strikes if lo <= h <= hi]
    out = []
    for a, b in zip(hs[:-1], hs[1:], strict=True):
        off = next((o for o in ev.toe_offs if a < o < b), None)
        out.append(GaitCycle(side=ev.side, t_start=a, t_end=b, toe_off=off))
    return out


def cycles_or_error(loads, side: str, *, where: str = "", **kw) -> list[GaitCycle]:
    """:func:`find_gait_cycles`, or an InputError (prefixed by ``where``, e.g. the study file and
    key) naming the heel strikes found when there is no full cycle."""
    cycles = find_gait_cycles(loads, side, **kw)
    if cycles:
        return cycles
    keep = {k: v for k, v in kw.items() if k in ("threshold_N", "release_N", "bodies", "up")}
    ev = foot_events(loads, side, **keep)
    t0, t1 = kw.get("t0"), kw.get("t1")
    span = f" within {t0:g}-{t1:g} s" if t0 is not None and t1 is not None else ""
    prefix = f"{where}: " if where else ""
    raise InputError(
        f"{prefix}{loads.path.name} holds no full gait cycle of side {ev.side}{span} (a cycle runs from one "
        f"heel strike to the next; {ev.describe()}); give a window = [t0, t1] instead, or another side"
    )
