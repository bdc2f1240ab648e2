"""Kinematics of OpenSim models in the Rust core: body poses, muscle path lengths and moment
arms r = -dL/dq from the analytic path Jacobian, batched over poses.

    model = KinematicModel.from_osim("subject01_simbody.osim")
    q = model.poses_from_motion(read_motion("walk_ik.mot"))      # (p, n_coordinates), SI
    lengths, moment_arms = model.lengths_and_moment_arms(q)      # (p, m), (p, m, n_coordinates)

Poses are arrays of coordinate values in the model's coordinate order: radians for rotational
coordinates, metres for translational ones.
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from musdisc import _core
from musdisc.errors import PoseRangeWarning

__all__ = [
    "KinematicModel",
    "RomPose",
    "SpannedMomentArms",
    "SpannedPairs",
    "rom_poses",
    "subtree_bodies",
    "ROM_COORDINATES",
]

#: Table 2 of the chapter (degrees) keyed by a pattern of the coordinate names it applies to
ROM_COORDINATES: tuple[tuple[str, float, float], ...] = (
    (r"hip_flexion", -12.0, 121.0),
    (r"hip_adduction", -40.0, 26.0),
    (r"hip_rotation", -44.0, 44.0),
    (r"knee_(angle|flexion)", -141.0, 0.0),
    (r"ankle_(angle|flexion)", -54.0, 12.0),
)



@dataclass(frozen=True)
class RomPose:
    """A pose of the ROM study: ``q`` (n_coordinates,) SI, and a note when it was clipped."""

    name: str
    q: np.ndarray
    coordinate: str | None
    value_deg: float | None
    note: str = ""


@dataclass(frozen=True)
class SpannedPairs:
    """The (muscle, spanned coordinate) pairs of a model, muscle by muscle in the order of
    :meth:`KinematicModel.spanned`: ``muscle`` and ``coordinate`` indices, (n_pairs,) each."""

    muscle: np.ndarray
    coordinate: np.ndarray


@dataclass(frozen=True)
class SpannedMomentArms:
    """Sparse moment arms: ``lengths`` (p, n_muscles) m, ``moment_arms`` (p, n_pairs) m of the
    pairs whose indices are ``muscle`` and ``coordinate`` (n_pairs,)."""

    lengths: np.ndarray
    moment_arms: np.ndarray
    muscle: np.ndarray
    coordinate: np.ndarray

    def dense(self, n_coordinates: int) -> np.ndarray:
        """(p, n_muscles, n_coordinates) m, zero where a muscle does not span a coordinate."""
        p, nm = self.lengths.shape
        out = np.zeros((p, nm, n_coordinates))
        out[:, self.muscle, self.coordinate] = self.moment_arms
        return out


class KinematicModel:
    """An OpenSim model's kinematics (immutable; thread-safe)."""

    def __init__(self, model: dict, source: str = ""):
        self.model = model
        self.source = source or model.get("source", "")
        self.core = _core.Kinematics(json.dumps(model))
        self.coordinate_names: list[str] = list(self.core.coordinate_names)
        self.muscle_names: list[str] = list(self.core.muscle_names)
        self.body_names: list[str] = list(self.core.body_names)
        self.ranges = np.array([c["range"] for c in model["coordinates"]], dtype=float)
        self._pairs: SpannedPairs | None = None

    @classmethod
    def from_osim(
        cls, path: str | Path, *, wrapping: str | None = None, allow_unrepresented: bool = False
    ) -> KinematicModel:
        """The model of an OpenSim file; ``wrapping`` "opensim" (the file's default: OpenSim's
        algorithms) or "geodesic" (the exact shortest path over cylinders)."""
        from musdisc.io.osim.reader import read_osim

        model = read_osim(path, allow_unrepresented=allow_unrepresented)
        if wrapping is not None:
            model["wrapping"] = wrapping
        return cls(model, source=str(path))

    @property
    def default_pose(self) -> np.ndarray:
        return np.asarray(self.core.default_pose)

    def coordinate_index(self, name: str) -> int:
        try:
            return self.coordinate_names.index(name)
        except ValueError:
            from musdisc.errors import UnknownNameError

            raise UnknownNameError(
                f"{self.source or 'the model'} has no coordinate {name!r}; it has: "
                + ", ".join(self.coordinate_names)
            ) from None

    def muscle_index(self, name: str) -> int:
        try:
            return self.muscle_names.index(name)
        except ValueError:
            from musdisc.errors import UnknownNameError

            raise UnknownNameError(
                f"{self.source or 'the model'} has no muscle {name!r}; it has: "
                + ", ".join(self.muscle_names)
            ) from None

    def spanned(self, muscle: int | str) -> list[int]:
        """Indices of the coordinates whose value changes the muscle's length."""
        m = self.muscle_index(muscle) if isinstance(muscle, str) else int(muscle)
        return list(self.core.spanned(m))

    def check_ranges(self, q: np.ndarray, where: str = "") -> list[str]:
        """Warns (PoseRangeWarning) about coordinates outside their ranges; returns the messages."""
        q = np.atleast_2d(q)
        msgs = []
        lo, hi = self.ranges[:, 0], self.ranges[:, 1]
        bad = (q < lo - 1e-9) | (q > hi + 1e-9)
        for c in np.flatnonzero(bad.any(axis=0)):
            rows = np.flatnonzero(bad[:, c])
            msgs.append(
                f"{where or 'poses'}: coordinate {self.coordinate_names[c]} leaves its range "
                f"[{lo[c]:.4g}, {hi[c]:.4g}] in {len(rows)} pose(s) (first: row {rows[0]}, value "
                f"{q[rows[0], c]:.4g}); results there extrapolate the model"
            )
        for m in msgs:
            warnings.warn(m, PoseRangeWarning, stacklevel=2)
        return msgs

    def poses_from_motion(self, motion, missing: str = "error") -> np.ndarray:
        """(p, n_coordinates) SI from a :class:`musdisc.io.motion.Motion`."""
        return np.ascontiguousarray(motion.coordinates(self.model, missing=missing), dtype=np.float64)

    def _q(self, q) -> np.ndarray:
        q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=np.float64)))
        return q

    def body_transforms(self, q) -> np.ndarray:
        """(p, n_bodies, 4, 4) transforms of the bodies in ground."""
        return np.asarray(self.core.body_transforms(self._q(q)))

    def joint_origins(self, q, joints, side: str = "child", transforms=None) -> np.ndarray:
        """(p, len(joints), 3) m: the origin in ground of each joint's frame (``joints``: indices
        into the model's joints) as fixed in its ``side`` ("child" or "parent") body; the body
        transforms of ``q`` may be passed as ``transforms`` (p, n_bodies, 4, 4)."""
        from musdisc.multibody.frames import offset_transform

        x = self.body_transforms(q) if transforms is None else transforms
        js = [self.model["joints"][k] for k in joints]
        return np.stack(
            [(x[:, j[side]] @ offset_transform(j[f"{side}_offset"]))[:, :3, 3] for j in js], axis=1
        )

    @property
    def dependent_coordinates(self) -> list[int]:
        """Indices of the coordinates that CoordinateCouplerConstraints make dependent, in the
        couplers' order."""
        return [int(c["dependent"]) for c in self.model.get("couplers", [])]

    def couple_states(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) (p, n_coordinates) with every coupler's dependent coordinate following its
        independent one: q_d = s f(q_i), qd_d = s f'(q_i) qd_i, qdd_d = s (f''(q_i) qd_i^2 +
        f'(q_i) qdd_i) (OpenSim's position, velocity and acceleration constraints)."""
        a, b, c = self.core.couple_states(self._q(q), self._q(qd), self._q(qdd))
        return np.asarray(a), np.asarray(b), np.asarray(c)

    def lengths_and_moment_arms(self, q, threads: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Path lengths (p, n_muscles) m and moment arms (p, n_muscles, n_coordinates) m (zero
        where a muscle does not span a coordinate), on ``threads`` threads (default: all)."""
        lengths, ma = self.core.lengths_and_moment_arms(self._q(q), threads)
        return np.asarray(lengths), np.asarray(ma)

    @property
    def spanned_pairs(self) -> SpannedPairs:
        """Every (muscle, spanned coordinate) pair, muscle by muscle: the columns of
        :meth:`spanned_moment_arms`."""
        if self._pairs is None:
            m, c = self.core.spanned_pairs
            self._pairs = SpannedPairs(np.asarray(m, dtype=np.intp), np.asarray(c, dtype=np.intp))
        return self._pairs

    def spanned_moment_arms(self, q, threads: int | None = None) -> SpannedMomentArms:
        """Path lengths (p, n_muscles) m and the moment arms of the spanned pairs only
        (p, n_pairs) m, with each pair's muscle and coordinate index (:attr:`spanned_pairs`):
        the same numbers as :meth:`lengths_and_moment_arms` without the zeros, written
        directly (about 10x less output for gait2392), on ``threads`` threads."""
        lengths, ma = self.core.lengths_and_spanned_moment_arms(self._q(q), threads)
        pairs = self.spanned_pairs
        return SpannedMomentArms(np.asarray(lengths), np.asarray(ma), pairs.muscle, pairs.coordinate)


def subtree_bodies(model: dict, body: int) -> list[int]:
    """Indices of ``body`` and every body below it in the joint tree of a model dict."""
    children: dict[int, list[int]] = {}
    for j in model["joints"]:
        children.setdefault(j["parent"], []).append(j["child"])
    out, stack = [], [body]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(children.get(b, []))
    return out


def rom_poses(model: KinematicModel, reference: np.ndarray | None = None) -> list[RomPose]:
    """The reference pose (all coordinates at their defaults, or ``reference``) and the extreme
    poses of the chapter's Table 2, one coordinate at a time, clipped to the model's ranges."""
    q0 = model.default_pose if reference is None else np.asarray(reference, dtype=float)
    poses = [RomPose("reference", q0.copy(), None, None)]
    for c, name in enumerate(model.coordinate_names):
        for pattern, lo, hi in ROM_COORDINATES:
            if not re.search(pattern, name):
                continue
            for tag, deg in (("min", lo), ("max", hi)):
                q = q0.copy()
                v = np.radians(deg)
                rlo, rhi = model.ranges[c]
                note = ""
                if v < rlo or v > rhi:
                    clipped = float(np.clip(v, rlo, rhi))
                    note = (
                        f"{name} {deg:g} deg (Table 2) clipped to the model's range: "
                        f"{np.degrees(clipped):.1f} deg"
                    )
                    v = clipped
                q[c] = v
                poses.append(RomPose(f"{name}_{tag}", q, name, float(np.degrees(v)), note))
            break
    return poses
