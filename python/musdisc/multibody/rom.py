"""The range-of-motion study: how a dataset's bodies move, the poses of the chapter's Table 2,
and the joint centres a muscle spans.

A dataset's ``[kinematics]`` table links it to a kinematic model::

    [kinematics]
    model = "opensim/LHDL_hip_r_v4.osim"          # OpenSim 4 model (relative to the dataset root)
    frames = "body"                                # how the dataset's coordinates relate to the model
    bodies = { pelvis = "pelvis", femur = "femur_r" }   # dataset body -> model body (default: same)
    muscles = { gluteus_medius = ["glut_med1_r", "glut_med2_r", "glut_med3_r"] }  # model muscles
    #                                  # a dataset muscle replaces in `musdisc build` (the first is the
    #                                  # template whose properties every line keeps)
    # pose = { hip_flexion_r = 0.0 }               # with frames = "ground": the model pose (deg for
    #                                              # rotational, m for translational coordinates)
    #                                              # in which the data were digitised (default: defaults)

``frames = "body"``: every dataset point is given in the model frame of its own body (the LHDL
CT frame is the frame of every body of ``LHDL_hip_r_v4.osim``). ``frames = "ground"``: the
dataset frame is the model's ground frame with the model in ``pose``.

For a muscle with origin body O and insertion body I, the insertion side in pose q moves, in the
dataset frame fixed to O, by ``T(q) = X_DO X_OI(q) X_DI^-1``, where ``X_OI(q)`` is the pose of I
relative to O in the model and ``X_DB`` places body B in the dataset frame as digitised.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from musdisc.errors import InputError, UnknownNameError
from musdisc.model import Dataset, Muscle
from musdisc.multibody.kinematics import KinematicModel, RomPose, rom_poses

__all__ = ["KinematicLink", "link_dataset", "JointCentre"]


@dataclass(frozen=True)
class JointCentre:
    """A joint centre a muscle spans: ``point`` (3,) metres in the dataset frame, fixed to the
    muscle's ``side`` ('origin' or 'insertion') body."""

    name: str
    point: np.ndarray
    side: str


@dataclass
class KinematicLink:
    km: KinematicModel
    body_map: dict[str, str]
    #: model body -> X_DB (4, 4): the body's frame in the dataset frame as digitised
    x_db: dict[str, np.ndarray]
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def model_body(self, dataset_body: str, muscle: str = "") -> str:
        b = self.body_map.get(dataset_body, dataset_body)
        if b not in self.km.body_names:
            raise UnknownNameError(
                f"{self.source}: muscle {muscle!r} is on body {dataset_body!r}, which the kinematic model "
                f"{self.km.source} does not have (as {b!r}); map it in [kinematics] bodies = {{ "
                f'{dataset_body} = "..." }} to one of: {", ".join(self.km.body_names)}'
            )
        return b

    def muscle_bodies(self, m: Muscle) -> tuple[str, str]:
        sides = []
        for what, areas in (("origin", m.origins), ("insertion", m.insertions)):
            bodies = {self.model_body(a.body, m.name) for a in areas}
            if len(bodies) != 1:
                raise InputError(
                    f"{self.source}: muscle {m.name!r} has {what} sub-areas on several bodies "
                    f"({', '.join(sorted(bodies))}); the ROM study moves one origin and one insertion body"
                )
            sides.append(bodies.pop())
        return sides[0], sides[1]

    def lines_in_body_frames(
        self, m: Muscle, lines: np.ndarray, sides: list[str] | None = None
    ) -> tuple[np.ndarray, list[str]]:
        """Lines (n, L, 3) in the dataset frame as model-body coordinates: each path point in the
        frame of the model body it is fixed to (origin, vias, insertion; or by ``sides``, the
        side of each point, "origin" or "insertion"); and those bodies (L,)."""
        from musdisc.discretise.lines import via_bodies

        o, i = self.muscle_bodies(m)
        if sides is None:
            sides = ["origin", *via_bodies(m), "insertion"]
        bodies = [o if s == "origin" else i for s in sides]
        local = np.empty_like(lines)
        for j, b in enumerate(bodies):
            x = np.linalg.inv(self.x_db[b])
            local[:, j] = lines[:, j] @ x[:3, :3].T + x[:3, 3]
        return local, bodies

    def poses(self) -> list[RomPose]:
        return rom_poses(self.km)

    def transforms(self, m: Muscle, qs: np.ndarray) -> np.ndarray:
        """(p, 4, 4): T(q) for every pose, moving the insertion side in the dataset frame."""
        o, i = self.muscle_bodies(m)
        bo, bi = self.km.body_names.index(o), self.km.body_names.index(i)
        x = self.km.body_transforms(qs)
        x_oi = np.linalg.inv(x[:, bo]) @ x[:, bi]
        return self.x_db[o] @ x_oi @ np.linalg.inv(self.x_db[i])

    def joint_centres(self, m: Muscle) -> list[JointCentre]:
        """Centres of the joints between the muscle's origin and insertion bodies (the origin of
        the joint's frame in its child body, or in its parent body when the child is an
        intermediate body)."""
        o, i = self.muscle_bodies(m)
        names = self.km.body_names
        joints = self.km.model["joints"]
        child_of = {j["child"]: j for j in joints}

        def chain(b: int) -> list[int]:
            out = [b]
            while out[-1] in child_of:
                out.append(child_of[out[-1]]["parent"])
            return out

        co, ci = chain(names.index(o)), chain(names.index(i))
        common = next(b for b in co if b in ci)
        path = [child_of[b] for b in co[: co.index(common)]] + [child_of[b] for b in ci[: ci.index(common)]]
        out = []
        for j in path:
            child, parent = names[j["child"]], names[j["parent"]]
            if child in (o, i):
                body, local = child, np.asarray(j["child_offset"]["translation"], float)
            elif parent in (o, i):
                body, local = parent, np.asarray(j["parent_offset"]["translation"], float)
            else:
                self.notes.append(
                    f"{m.name}: the centre of joint {j['name']} lies between two intermediate bodies and "
                    "is not fixed to the muscle's origin or insertion body; moments about it are not reported"
                )
                continue
            side = "origin" if body == o else "insertion"
            p = (self.x_db[body] @ np.append(local, 1.0))[:3]
            out.append(JointCentre(j["name"], p, side))
        return out


def link_dataset(dataset: Dataset) -> KinematicLink | None:
    """The dataset's kinematic link, or None without a [kinematics] table."""
    k = dataset.kinematics
    if not k:
        return None
    src = k.get("manifest", dataset.source)
    if "model" in k:
        km = KinematicModel.from_osim(k["model"])
    elif k.get("build") == "tlem2":
        from musdisc.multibody.limb import tlem2_model

        km = tlem2_model(dataset)
    else:
        raise InputError(f'{src}: [kinematics] needs model = "file.osim" (or build = "tlem2")')
    frames = k.get("frames", "body")
    body_map = dict(k.get("bodies", {}))
    if frames == "body":
        x_db = {b: np.eye(4) for b in km.body_names}
    elif frames == "ground":
        q = km.default_pose.copy()
        for name, v in dict(k.get("pose", {})).items():
            c = km.coordinate_index(name)
            rotational = km.model["coordinates"][c].get("motion_type", "rotational") != "translational"
            q[c] = np.radians(v) if rotational else float(v)
        x = km.body_transforms(q)[0]
        x_db = {b: x[n] for n, b in enumerate(km.body_names)}
    else:
        raise InputError(f'{src}: [kinematics] frames must be "body" or "ground", got {frames!r}')
    link = KinematicLink(km, body_map, x_db, source=src, notes=list(km.model.get("notes", [])))
    for m in dataset.muscles:  # every body must exist in the model
        link.muscle_bodies(m)
    return link
