"""Coordinates, speeds and accelerations from inverse kinematics, processed as OpenSim 4.6 does.

    times, q, qdot, qddot = prepare_coordinates(read_motion("walk_ik.mot"), read_osim(m), 0.5, 1.6, 6.0)

``q`` (n, n_coordinates) in the model's coordinate order, radians and metres; ``qdot`` and ``qddot``
their first and second time derivatives; ``times`` (n,) s, the time stamps OpenSim computes at.

What OpenSim does (read from the 4.6 sources and checked against OpenSim's own objects)
------------------------------------------------------------------------------------------
``InverseDynamicsTool`` (and ``AnalyzeTool``, which runs StaticOptimization and JointReaction)
process the coordinates file, when ``lowpass_cutoff_frequency_for_coordinates`` >= 0, as:

1. ``Storage.pad(n // 2)``: n // 2 rows are prepended and appended by reflecting *and negating*
   about the end points (``x' = 2 x[0] - x[k]``), which keeps value and slope continuous; the time
   column is padded the same way, so it runs on, uniformly, before and after the data.
2. ``Storage.lowpassIIR(fc)``: if the time steps are not uniform (``mean dt - min dt`` above machine
   epsilon; the IK file's 8-digit times are not), the padded storage is first **resampled** at the
   smallest time step with an interpolating quintic natural spline (``GCVSpline`` of degree 5 with
   zero error variance, i.e. no smoothing), on the grid t[0], t[0] + dt, ... (accumulated,
   while <= the last time). Hence OpenSim's output times such as 0.4999993 instead of 0.5.
   Then every column goes through ``Signal::LowpassIIR``: a **3rd-order** Butterworth low-pass
   (bilinear transform with pre-warping, ``wa = tan(pi fc T)``), run forward then backward (zero
   phase, effectively 6th order, -6 dB at fc), each pass starting with its first three outputs set
   equal to its inputs. A cut-off at or above half the sampling rate becomes 0.49 fs (warned).
3. Degrees are converted to radians for the coordinates whose motion type is rotational (coupled
   coordinates such as gait2392's pelvis_tx are left alone), see :meth:`Motion.coordinates`.
   (musdisc converts first and then filters: every step is linear, so this differs from
   OpenSim's order by rounding only, ~1e-16 relative.)
4. A ``GCVSplineSet`` of degree 5 is fitted to every column of the whole (padded, resampled,
   filtered) storage: again an interpolating natural quintic spline (``f''' = f'''' = 0`` at both
   ends), not a smoothing one.

``InverseDynamicsTool`` then evaluates q, q' and q'' of those splines at the storage's own times
inside [t0, t1] (from the last time <= t0 to the last time <= t1). ``AnalyzeTool`` instead builds
its states with ``formCompleteStorages``: q at the storage times and u = q' of the quintic spline
there; StaticOptimization's target accelerations are then the derivative of a *second* quintic
spline fitted through those u samples (``GCVSplineSet(5, states)``), so its qddot differs slightly
from the inverse dynamics tool's q'' (on gait2392 by up to 0.01 rad/s^2, ankle_angle_r, against
peaks of 98 rad/s^2: 1e-4). ``tool="analyze"`` reproduces that. Without filtering (a negative or
``None`` cut-off) steps 1-2 are skipped and the splines go through the raw rows.

How close this is
-----------------
Every step is reproduced exactly: the natural quintic interpolant is unique, so scipy's
``make_interp_spline(k=5)`` with zero third and fourth derivatives at the ends is OpenSim's
GCVSpline; the IIR recursion is OpenSim's, coefficient for coefficient. On gait2392 (IK file,
6 Hz, 0.5-1.6 s) the padded, resampled and filtered storage equals OpenSim's ``Storage.pad`` /
``lowpassIIR`` output to 2e-14 deg, and q, qdot, qddot equal ``opensim.GCVSplineSet(5, ...)`` on
OpenSim's own filtered storage to about 1e-12 of their magnitude (tests/test_gait_inputs.py).
OpenSim's ``InverseDynamicsSolver`` fed with these q, qdot, qddot reproduces the
InverseDynamicsTool's joint moments to 5e-9 N m, i.e. to the tool's 8-digit output, and the
``tool="analyze"`` q and qdot equal an AnalyzeTool StatesReporter's states to its 8 digits.
(The shipped ``reference/InverseDynamicsOutput.sto`` is another matter: it was made with
different body inertias; see ``test_inverse_dynamics_against_the_shipped_reference``.)

Missing coordinate columns: ``missing="error"`` (default) raises, naming them; ``"default"`` uses
the coordinate's default value, as the inverse dynamics tool does (AnalyzeTool uses 0).

Coupled coordinates (CoordinateCouplerConstraints)
--------------------------------------------------
OpenSim's tools take a dependent coordinate's q, q' and q'' from its own column like any other
(the InverseDynamicsTool from its splines, or its default value and zero rates without a column;
the AnalyzeTool assembles q to the constraint but keeps the column's speed). musdisc computes
them from the coupler instead (:meth:`KinematicModel.couple_states`, the pipeline does): equal to
OpenSim's when the column agrees with the coupler, and without OpenSim's trap of a Coupled
coordinate given in degrees (not converted, so read as radians). A dependent coordinate's column
may be absent; :func:`dependent_columns_note` says when a present one disagrees.
"""

from __future__ import annotations

import numpy as np

from musdisc.errors import InputError, TimeRangeError
from musdisc.io.motion import Motion
from musdisc.multibody.kinematics import KinematicModel
from musdisc.signal import filter_storage, natural_spline

__all__ = ["TOOLS", "dependent_columns_note", "foot_contacts", "loads_in_ground", "prepare_coordinates"]

#: which OpenSim tool's processing :func:`prepare_coordinates` reproduces
TOOLS = ("inverse_dynamics", "analyze")


def _index_at_or_before(times: np.ndarray, t: float) -> int:
    # Storage::findIndex: the last row with time <= t (0 if t precedes every row)
    return max(int(np.searchsorted(times, t, side="right")) - 1, 0)


def prepare_coordinates(
    motion: Motion,
    model: dict,
    t0: float,
    t1: float,
    lowpass_Hz: float | None,
    *,
    tool: str = "inverse_dynamics",
    missing: str = "error",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(times (n,), q, qdot, qddot (n, n_coordinates)) as OpenSim's tools compute them (module
    docstring): ``tool="inverse_dynamics"`` (InverseDynamicsTool: q'' of the quintic spline) or
    ``"analyze"`` (AnalyzeTool, StaticOptimization, JointReaction: u = q' sampled, qddot = the
    derivative of a quintic spline through u). Radians, metres, seconds; ``model`` is a
    :func:`musdisc.io.osim.reader.read_osim` dict; ``lowpass_Hz`` None (or negative) for no filtering.

    The window [t0, t1] must lie within the motion's time range (OpenSim would silently compute
    in its padding); the first time is the last storage time <= t0, so it can precede t0 by less
    than a step (0.4999993 for 0.5 on gait2392). TimeRangeError otherwise.
    """
    if tool not in TOOLS:
        raise ValueError(f"tool must be one of {TOOLS}, not {tool!r}")
    where = motion.where
    first, last = float(motion.time[0]), float(motion.time[-1])
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 <= t0:
        raise TimeRangeError(f"{where}: time window [{t0}, {t1}] is empty or not finite; give t0 < t1")
    tol = 1e-9 * max(1.0, abs(first), abs(last))
    if t0 < first - tol or t1 > last + tol:
        raise TimeRangeError(
            f"{where}: time window [{t0}, {t1}] s is outside the data ({first} to {last} s); choose a "
            "window inside the motion"
        )
    if len(motion.time) < 6:
        raise InputError(f"{where}: {len(motion.time)} rows; OpenSim's quintic splines need at least 6")
    # filtering and splines are linear, so filtering radians equals OpenSim's filtering of the
    # file's degrees followed by the conversion (to rounding)
    names = model["coordinates"]
    dependent = [names[c["dependent"]]["name"] for c in model.get("couplers", [])]
    q_all = motion.coordinates(model, missing=missing, optional=dependent)
    times, filtered = filter_storage(motion.time, q_all, lowpass_Hz)
    # OpenSim's time selection on the processed storage
    i0 = _index_at_or_before(times, max(times[0], t0))
    i1 = _index_at_or_before(times, min(times[-1], t1))
    sel = slice(i0, i1 + 1)
    spline = natural_spline(times, filtered, 5)
    q = spline(times[sel])
    if tool == "inverse_dynamics":
        qdot = spline(times[sel], 1)
        qddot = spline(times[sel], 2)
    else:
        u = spline(times, 1)
        qdot = u[sel]
        qddot = natural_spline(times, u, 5)(times[sel], 1)
    return times[sel].copy(), q, qdot, qddot


def dependent_columns_note(motion: Motion, model: dict, km: KinematicModel, tol: float = 1e-6) -> str | None:
    """One line when the motion's own columns of couplers' dependent coordinates (read as OpenSim
    reads them: a Coupled coordinate is not converted from degrees) differ from what the couplers
    give by more than ``tol`` (rad or m) at some row; None when they agree or are absent. musdisc
    computes dependent coordinates from their couplers and ignores such columns. The Grand
    Challenge IK files give the patellae (``knee_angle_r_beta``) in degrees: OpenSim's tools
    would take those numbers as radians."""
    names = [c["name"] for c in model["coordinates"]]
    dependent = [c["dependent"] for c in model.get("couplers", [])]
    present = [d for d in dependent if names[d] in motion.columns]
    if not present:
        return None
    raw = motion.coordinates(model, missing="default", optional=[names[d] for d in dependent])
    coupled = np.asarray(km.core.couple(np.ascontiguousarray(raw)))
    diff = np.abs(raw[:, present] - coupled[:, present]).max(axis=0)
    bad = [d for d, e in zip(present, diff, strict=True) if e > tol]
    if not bad:
        return None
    hint = ""
    if motion.in_degrees and np.abs(np.deg2rad(raw[:, bad]) - coupled[:, bad]).max() <= tol:
        hint = (" (they are the couplers' values in degrees: OpenSim does not convert a Coupled coordinate "
                "from degrees, so its tools would take them as radians)")
    return (f"{motion.where}: the columns of {', '.join(names[d] for d in bad)} (dependent coordinates of "
            f"CoordinateCouplerConstraints) differ from their couplers by up to {diff.max():.4g}{hint}; "
            "musdisc computes dependent coordinates from their couplers and ignores those columns")


def foot_contacts(
    loads, model: dict, foot_bodies: set[str], threshold_N: float = 20.0
) -> tuple[np.ndarray, np.ndarray]:
    """(heel strikes, toe-offs) s: the times at which the vertical ground reaction on
    ``foot_bodies`` (names of the bodies the foot's ExternalForces are applied to, e.g.
    {"calcn_r", "toes_r"}) rises and falls through ``threshold_N`` newtons, linearly interpolated
    between samples. Vertical is minus the model's gravity; the forces must be expressed in ground
    (an InputError says so otherwise)."""
    from musdisc.errors import InputError

    up = -np.asarray(model.get("gravity") or [0.0, -9.80665, 0.0], float)
    up /= np.linalg.norm(up)
    names = [b["name"] for b in model["bodies"]]
    vertical = np.zeros(len(loads.time))
    used = []
    for f in loads.forces:
        if names[f.applied_to_body] not in foot_bodies or f.force_columns is None:
            continue
        if f.force_expressed_in_body != 0:
            raise InputError(
                f"{loads.path}: {f.name} is expressed in {names[f.force_expressed_in_body]}; heel strikes "
                "are "
                'found from ground-expressed forces (give t0 and t1 of one cycle and cycle = "window")'
            )
        vertical += np.column_stack([loads.data.column(c) for c in f.force_columns]) @ up
        used.append(f.name)
    if not used:
        raise InputError(
            f"{loads.path}: no external force is applied to {', '.join(sorted(foot_bodies))}; heel strikes "
            'cannot be found (give t0 and t1 of one cycle and cycle = "window")'
        )
    t = loads.time
    on = vertical > threshold_N

    def crossing(k: np.ndarray) -> np.ndarray:
        return t[k] + (threshold_N - vertical[k]) / (vertical[k + 1] - vertical[k]) * (t[k + 1] - t[k])

    return crossing(np.flatnonzero(~on[:-1] & on[1:])), crossing(np.flatnonzero(on[:-1] & ~on[1:]))


def loads_in_ground(
    km: KinematicModel, loads, times: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, list[int]]:
    """External loads at ``times`` (p,) s and poses ``q`` (p, n_coordinates): (p, k, 9) force (N),
    point (m) and torque (N m) in ground for each of the k forces, and the index of the body each
    is applied to."""
    s = loads.at(times)
    x = km.body_transforms(q)
    out = np.zeros((len(times), len(loads.forces), 9))
    for k, f in enumerate(loads.forces):
        force, point, torque = s.force[k], s.point[k], s.torque[k]
        rf = x[:, f.force_expressed_in_body, :3, :3]
        force_g = np.einsum("pij,pj->pi", rf, force)
        torque_g = np.einsum("pij,pj->pi", rf, torque)
        if f.point_expressed_in_body is None:  # no point: the body's origin
            point_g = x[:, f.applied_to_body, :3, 3]
        else:
            xp = x[:, f.point_expressed_in_body]
            point_g = np.einsum("pij,pj->pi", xp[:, :3, :3], point) + xp[:, :3, 3]
        out[:, k, 0:3], out[:, k, 3:6], out[:, k, 6:9] = force_g, point_g, torque_g
    return out, [f.applied_to_body for f in loads.forces]
