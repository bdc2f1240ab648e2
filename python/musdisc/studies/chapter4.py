"""Chapter 4: discretised models Mod1-Mod5 and their joint contact forces during walking, on the
user's own model and many trials.

``musdisc study STUDY.toml --out DIR`` (the study file: :mod:`musdisc.studies.study_file`) runs:

1. **The study's muscles** (:func:`study_muscles`), one per group member: ``merge`` groups merge
   the model's bundles into one muscle whose origin, insertion and via areas are the bundles' k-th
   points (every bundle must have the same path structure of fixed points on the same bodies); its
   maximum isometric force is the bundles' sum. ``manifest`` groups take a dataset manifest's
   attachment areas, on the manifest's own kinematic model (``frames = "manifest"``) or mapped onto
   the study model's bodies (ground or body frames, given or landmark-fitted rigid transforms);
   F0 = PCSA x tension. ``keep`` groups, and every muscle in no group, keep their own paths.
2. **Optimal discretisation** per study muscle: the smallest number of lines for which the moments
   about the centre of every joint the muscle spans converge (tolerance) at the reference pose
   and at the extreme poses of the walking range of motion (the minimum and maximum, over every
   analysed cycle of every trial, of each hip, knee and ankle coordinate, one at a time); the
   maximum over poses is the muscle's count in **Mod5**. **Mod1**: one line (centroid to
   centroid, via areas kept). **Mod2-Mod4**: the ``levels`` fractions of the way (rounded up to
   an admissible count).
3. Every level is written once as an OpenSim model (``DIR/Mod<k>.osim``) and run on **every
   analysed cycle of every trial** (inverse dynamics, static optimisation, joint reaction:
   :mod:`musdisc.gait.pipeline`; or, with ``body_match``, the manifest's model driven by the
   trials through :mod:`musdisc.gait.body_match`); the contact forces (resultant on the child
   body) in body weights over % of the cycle; their peaks (first and second for hip and knee) and
   the relative errors (F_Mod5 - F_Modi) / F_Mod5 per trial, then per level and peak the mean, SD
   (ddof 1) and range across the trials. The model's own discretisation is a further row.

Each line keeps its template's properties (the first bundle or replaced muscle; TLEM: the part's
Table A7 means) with the optimal fibre and tendon slack lengths scaled by the line's length over
the template's, and the wrap objects of its bundle: a merged line takes the PathWraps of the
bundle whose origin is nearest its own (bundles without wraps: straight lines through the via
areas). The lines of TLEM's "WS" parts wrap over their Table A5 cylinder
(:data:`musdisc.studies.tlem_elements.WRAPS`), and Mod1 and Mod5 are also run straight
(``study.json`` ``without_wrapping``, first trial).

**Routed around bone** (a manifest group whose ``[kinematics]`` routing is ``"bone"``, set or by
default where the manifest has bone meshes and a ``model``, with ``frames = "manifest"``): each
of its muscles gets wrap surfaces fitted to the meshes
(:func:`musdisc.multibody.routing.route_muscle`) over the probe poses of its model and the
study's walking poses; its optimal counts come from the routed sweep over the walking poses
(:class:`musdisc.multibody.routed_effect.RoutedSweep`, as ``musdisc convergence --routing
bone``), and every line of every level wraps the fitted surfaces, written as WrapSphere /
WrapCylinder objects of their bodies with a PathWrapSet per line (as ``musdisc build --routing
bone``; for a TLEM "WS" part in place of its Table A5 cylinder). A muscle whose straight lines
cross no bone in any probe pose keeps them. ``study.json`` records each routed muscle's surfaces
and the share of force still through bone at the worst probe pose (``muscles.<m>.routing``). A group mapped
onto the study's model (``frames`` not ``"manifest"``) whose manifest is routed only by default
keeps the straight lines (``groups[].routing_note``).
"""

from __future__ import annotations

import json
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from musdisc.errors import InputError, MalformedFileError, ParameterError
from musdisc.io.atomic import write_text
from musdisc.io.run_output import run_output
from musdisc.model import DEFAULT_SIGMA_PA, Area, Muscle
from musdisc.multibody.dynamics import status_counts
from musdisc.studies.study_file import Analysis, Group, StudyConfig, load_study

LEG_COORDINATES = re.compile(r"^(hip_(flexion|adduction|rotation)|knee_angle|ankle_angle)_[rl]$")

__all__ = [
    "StudyConfig",
    "StudyMuscle",
    "load_study",
    "merge_muscles",
    "level_counts",
    "find_peaks",
    "peak_errors",
    "across_trials",
    "run_study",
    "study_muscles",
]


@dataclass
class StudyMuscle:
    """One muscle the study re-discretises: its attachment areas (``muscle``, in the frame of
    ``link``), the group it comes from, the model muscles it replaces (the first is the
    template of its lines), its maximum isometric force (N), TLEM facts (or None), and for a
    merge the bundles' origin points in ``link``'s frame with their PathWraps."""

    muscle: Muscle
    group: Group
    link: Any  # musdisc.multibody.rom.KinematicLink
    force_N: float
    replaces: tuple[str, ...] = ()
    facts: Any = None  # musdisc.studies.tlem_elements part facts
    tlem_folder: str | None = None
    bundle_origins: np.ndarray | None = None
    bundle_wraps: tuple[bool, ...] = ()
    template: dict = field(default_factory=dict)
    #: a merge: each bundle's template (length at the default pose, fibre and tendon slack lengths)
    bundle_templates: tuple[dict, ...] = ()
    #: a routed manifest group (``routing = "bone"``): the manifest's dataset, whose bone meshes the
    #: wrap surfaces are fitted to
    dataset: Any = None
    #: its fitted wrap surfaces (:class:`musdisc.multibody.routing.MuscleRouting`; set by the
    #: discretisation; None: straight lines)
    routing: Any = None


def _ground_link(model: dict, model_path: Path, bodies: dict | None = None, x_db: dict | None = None):
    """A KinematicLink of the study model whose dataset frame is its ground at the default pose
    (or the given ``x_db`` per body)."""
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.rom import KinematicLink

    km = KinematicModel(model, source=str(model_path))
    x = km.body_transforms(km.default_pose)[0]
    ground = {b: x[n] for n, b in enumerate(km.body_names)}
    if x_db:
        ground.update(x_db)
    return KinematicLink(
        km, dict(bodies or {}), ground, source=str(model_path), notes=list(model.get("notes", []))
    )


def merge_muscles(
    model: dict, model_path: str | Path, name: str, bundles: list[dict], x: np.ndarray, where: str
):
    """The bundles (model muscle dicts) merged into one Muscle in the model's ground frame at the
    default pose (``x`` (nb, 4, 4) the bodies' transforms): area j is the bundles' j-th points."""
    from musdisc.multibody.frames import offset_transform

    bnames = [b["name"] for b in model["bodies"]]
    structure = {tuple(p["body"] for p in b["points"]) for b in bundles}
    kinds = {p["type"] for b in bundles for p in b["points"]}
    listed = ", ".join(b["name"] for b in bundles)
    if len(structure) != 1:
        ends = sorted({(bnames[s[0]], bnames[s[-1]]) for s in structure})
        what = (
            "different bodies (" + "; ".join(f"{o} to {i}" for o, i in ends) + ")"
            if len(ends) > 1
            else "paths of different structure ("
            + "; ".join(" - ".join(bnames[j] for j in s) for s in sorted(structure))
            + ")"
        )
        raise InputError(
            f"{where}: the bundles {listed} run on {what}; a merge takes bundles with the same path "
            "structure (split the group, or merge them by hand in a dataset manifest)"
        )
    if kinds != {"fixed"}:
        raise InputError(
            f"{where}: the bundles {listed} have {', '.join(sorted(kinds - {'fixed'}))} path points; a merge "
            'takes fixed points only (keep them with source = "keep", or merge them in a dataset manifest)'
        )
    bodies = next(iter(structure))

    def ground(b: dict, j: int) -> np.ndarray:
        p = b["points"][j]
        off = p.get("frame_offset")
        loc = np.append(np.asarray(p["location"], float), 1.0)
        if off:
            loc = offset_transform(off) @ loc
        return (x[p["body"]] @ loc)[:3]

    def area(j: int, label: str) -> Area:
        return Area(
            name=label,
            points=np.array([ground(b, j) for b in bundles]),
            body=bnames[bodies[j]],
            source=f"{Path(model_path).name}: {listed} point {j + 1}",
        )

    last = len(bodies) - 1
    f0 = sum(b["max_isometric_force"] for b in bundles)
    return Muscle(
        name=name,
        origins=(area(0, "origin"),),
        insertions=(area(last, "insertion"),),
        vias=tuple(area(j, f"via{j}") for j in range(1, last)),
        pcsa_m2=f0 / DEFAULT_SIGMA_PA,
        notes=f"merged from {listed}; F0 = {f0:.0f} N (their sum)",
    )


def _fit_rigid(data: np.ndarray, body: np.ndarray) -> np.ndarray:
    """X (4, 4) with data ~= X @ body (least squares, Kabsch; points (k, 3))."""
    cd, cb = data.mean(axis=0), body.mean(axis=0)
    u, _, vt = np.linalg.svd((body - cb).T @ (data - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    x = np.eye(4)
    x[:3, :3], x[:3, 3] = r, cd - r @ cb
    return x


def _manifest_link(cfg: StudyConfig, g: Group, ds, model: dict, where: str):
    """The link of a manifest group: its own [kinematics] (frames "manifest") or the study model
    with the data in its ground/body frames, per-body transforms or landmark fits."""
    from musdisc.multibody.rom import link_dataset

    if g.frames == "manifest":
        link = link_dataset(ds)
        if link is None:  # checked at load
            raise InputError(f"{where}: {g.manifest} has no [kinematics] table")
        return link
    x_db: dict[str, np.ndarray] = {}
    base = _ground_link(model, cfg.model)
    for b, x in g.transform.items():
        x_db[g.bodies.get(b, b)] = x
    for b, pts in g.landmarks.items():
        names = list(pts)
        body_pts = np.array([pts[n] for n in names])
        data_pts = np.array([ds.landmarks[n] for n in names])
        if np.linalg.matrix_rank(body_pts - body_pts.mean(axis=0), tol=1e-6) < 2:
            raise InputError(
                f"{where} landmarks.{b}: the landmarks are collinear; a rigid fit needs 3 not in a line"
            )
        x_db[g.bodies.get(b, b)] = _fit_rigid(data_pts, body_pts)
    if g.frames == "body":
        x_db = {b: np.eye(4) for b in base.km.body_names} | x_db
    return _ground_link(model, cfg.model, g.bodies, x_db)


def study_muscles(cfg: StudyConfig, model: dict) -> list[StudyMuscle]:
    """The study's re-discretised muscles, group by group (see the module docstring)."""
    from musdisc.multibody.kinematics import KinematicModel

    out: list[StudyMuscle] = []
    by_name = {m["name"]: m for m in model["muscles"]}
    km = KinematicModel(model, source=str(cfg.model))
    x = km.body_transforms(km.default_pose)[0]
    ground = None
    lengths = None
    for g in cfg.groups:
        where = f"{cfg.source}: {g.where}"
        if g.source == "keep":
            continue
        if g.source == "merge":
            if ground is None:
                ground = _ground_link(model, cfg.model)
                lengths = ground.km.lengths_and_moment_arms(ground.km.default_pose)[0][0]
            bundles = [by_name[n] for n in g.members]
            m = merge_muscles(model, cfg.model, g.name, bundles, x, where)
            origins = np.array([a for a in m.origins[0].points])
            wraps = tuple(bool(b.get("wraps")) for b in bundles)
            out.append(
                StudyMuscle(
                    muscle=m,
                    group=g,
                    link=ground,
                    force_N=m.max_force_N,
                    replaces=g.members,
                    bundle_origins=origins,
                    bundle_wraps=wraps,
                    template=_template(model, bundles[0], lengths),
                    bundle_templates=tuple(_template(model, b, lengths) for b in bundles),
                )
            )
            continue
        out.extend(_manifest_muscles(cfg, g, model, where))
    names = [s.muscle.name for s in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{cfg.source}: the muscles {', '.join(dup)} come from two groups; rename one group")
    if not out:
        raise InputError(
            f'{cfg.source}: no muscle is re-discretised; add a [[group]] with source = "merge" or "manifest"'
        )
    return out


def _template(model: dict, mu: dict, lengths) -> dict:
    k = [m["name"] for m in model["muscles"]].index(mu["name"])
    return {
        "length": float(lengths[k]),
        "optimal_fiber_length": mu["optimal_fiber_length"],
        "tendon_slack_length": mu["tendon_slack_length"],
    }


def _manifest_muscles(cfg: StudyConfig, g: Group, model: dict, where: str) -> list[StudyMuscle]:
    from musdisc.io.manifest import load_manifest as load_dataset

    assert g.manifest is not None
    ds = load_dataset(g.manifest)
    link = _manifest_link(cfg, g, ds, model, where)
    tlem = (
        ds.kinematics.get("tlem")
        if ds.kinematics.get("build") == "tlem2" and g.frames == "manifest"
        else None
    )
    facts = None
    if tlem is not None:
        from musdisc.io.tlem import read_tlem
        from musdisc.studies.tlem_elements import part_facts

        facts = part_facts(read_tlem(tlem))
    base = link.km.model
    by_name = {m["name"]: m for m in base["muscles"]}
    lengths = None
    out = []
    for m in ds.muscles:
        if m.name not in g.members:
            continue
        link.muscle_bodies(m)  # every body of the muscle is in the model (an error naming it)
        rep = g.replaces.get(m.name, ())
        template: dict = {}
        if facts is None:
            if not rep:
                raise InputError(
                    f"{where}: the manifest muscle {m.name!r} replaces no model muscle, whose properties "
                    "its lines "
                    f'would copy; give replaces = {{ {m.name} = ["model_muscle", ...] }}'
                )
            missing = [r for r in rep if r not in by_name]
            if missing:
                raise InputError(f"{where} replaces.{m.name}: {', '.join(missing)} not in {link.km.source}")
            if lengths is None:
                lengths = link.km.lengths_and_moment_arms(link.km.default_pose)[0][0]
            template = _template(base, by_name[rep[0]], lengths)
        out.append(
            StudyMuscle(
                muscle=m,
                group=g,
                link=link,
                force_N=m.pcsa * cfg.tension_Pa,
                replaces=tuple(rep),
                facts=facts[m.name] if facts is not None else None,
                tlem_folder=str(tlem) if tlem is not None else None,
                template=template,
                dataset=ds if g.routing == "bone" else None,
            )
        )
    return out


def check_joints(cfg: StudyConfig, model: dict, path: Path) -> None:
    """The reported joints exist in the model that runs (the manifest's with body_match)."""
    km = run_model(cfg)
    have = {j["name"] for j in km.model["joints"]} if km is not None else {j["name"] for j in model["joints"]}
    missing = [j for j in cfg.joints if j not in have]
    if missing:
        raise InputError(
            f"{path}: [study] joints {', '.join(missing)} are not in "
            f"{km.source if km is not None else cfg.model}; it has {', '.join(sorted(have))}"
        )


def run_model(cfg: StudyConfig):
    """The KinematicModel the levels are built on with body_match (the manifest's), else None
    (the study model)."""
    if not cfg.body_match:
        return None
    return cfg.muscles[0].link.km


def check_lines(cfg: StudyConfig, table, path: Path) -> None:
    """[study.lines]: muscle -> one count per level; Mod1 is one line (its definition), the other
    levels at least the muscle's minimum (the smallest admissible n whose A reaches rank(A)),
    admissible for the scheme and non-decreasing."""
    if table is None:
        return
    from musdisc.discretise.lines import build as build_core

    names = {s.muscle.name: s.muscle for s in cfg.muscles}
    n_levels = len(cfg.levels) + 2
    out = {}
    for name, counts in table.items():
        where = f"{path}: [study.lines] {name}"
        if name not in names:
            raise InputError(f"{where}: no such muscle; the study's muscles are {', '.join(names)}")
        if len(counts) != n_levels:
            raise InputError(
                f"{where}: give {n_levels} whole line counts (Mod1 .. Mod{n_levels}), got {counts!r}"
            )
        if counts[0] != 1:
            raise ParameterError(
                f"{where}: Mod1 is one line per muscle (centroid to centroid), got {counts[0]}"
            )
        if counts != sorted(counts):
            raise ParameterError(f"{where}: the counts must not decrease from level to level, got {counts}")
        core = build_core(names[name])
        rank, minimum = core.min_lines(cfg.scheme)
        for k, n in enumerate(counts[1:], start=2):
            if n < minimum:
                raise ParameterError(
                    f"{where}: Mod{k} asks for {n} line(s), fewer than the muscle's minimum of {minimum} "
                    f"(rank(A) = {rank}: fewer lines cannot reproduce its resultant force and moments); "
                    f"use at least {minimum}"
                )
            if not core.admissible(n, cfg.scheme):
                raise ParameterError(
                    f"{where}: {n} lines are not admissible for this muscle with the {cfg.scheme} scheme; "
                    f"the next admissible count is {core.next_admissible(n, cfg.scheme)}"
                )
        out[name] = tuple(counts)
    cfg.lines = out


def _discretise(cfg: StudyConfig, km, poses, bar) -> tuple[dict, dict]:
    """Per muscle: convergence of the moments about the centres of the (movable) joints it spans
    at every pose; its level counts. Returns (per_muscle facts, cores)."""
    from musdisc.discretise.lines import build as build_core

    qs = np.array([p.q for p in poses])
    jtype = {j["name"]: j.get("type", "") for j in km.model["joints"]}
    per_muscle, cores = {}, {}
    probes: dict[int, tuple] = {}
    for s in cfg.muscles:
        m, link = s.muscle, s.link
        bar.set_postfix_str(m.name)
        core = build_core(m)
        # a weld (TLEM's patella on the tibia, the fixed subtalar joint) is not a joint a muscle moves
        centres = [c for c in link.joint_centres(m) if not jtype.get(c.name, "").startswith("Weld")]
        kw: dict[str, Any] = dict(
            refs=np.array([c.point for c in centres]).reshape(-1, 3),
            ref_bodies=[c.side for c in centres],
            tolerance=cfg.tolerance,
            scheme=cfg.scheme,
            about_refs=bool(centres),
        )
        routing, res = None, None
        if s.dataset is not None:
            sweep, routing = _routed_sweep(cfg, s, qs, probes)
            if sweep is not None:
                core = sweep.core
                res = sweep.convergence(s.force_N, **kw)
        if res is None:
            res = core.convergence(s.force_N, poses=link.transforms(m, qs), **kw)
        cores[m.name] = core
        conv = [r["n_converged"] if r["n_converged"] is not None else r["n_large"] for r in res]
        n5 = max(conv)
        explicit = bool(cfg.lines) and m.name in (cfg.lines or {})
        per_muscle[m.name] = {
            "group": s.group.name,
            "source": s.group.source,
            **({"bundles": list(s.replaces)} if s.group.source == "merge" else {}),
            **({"replaces": list(s.replaces)} if s.group.source == "manifest" and s.replaces else {}),
            "max_isometric_force_N": float(s.force_N),
            "n_large": res[0]["n_large"],
            "rank": res[0]["rank"],
            "n_converged_per_pose": dict(zip([p.name for p in poses], conv, strict=True)),
            "not_converged": [p.name for p, r in zip(poses, res, strict=True) if r["n_converged"] is None],
            "levels": list((cfg.lines or {})[m.name])
            if explicit
            else level_counts(core, 1, n5, cfg.levels, cfg.scheme),
            "levels_from": "study file" if explicit else "convergence",
            "joint_centres": [c.name for c in centres],
            **({"routing": routing} if routing is not None else {}),
        }
        bar.update(1)
    return per_muscle, cores


def _routed_sweep(cfg: StudyConfig, s: StudyMuscle, qs: np.ndarray, probes: dict) -> tuple[Any, dict]:
    """A routed study muscle: its wrap surfaces fitted to the manifest's bone meshes over the probe
    poses of its model (the ROM study's and intermediate angles, :func:`musdisc.multibody.routing.
    probe_poses`) and the study's walking poses ``qs``, then the routed sweep over ``qs``
    (:class:`musdisc.multibody.routed_effect.RoutedSweep`), as ``musdisc convergence --routing
    bone``. Sets ``s.routing``; returns (the sweep, or None where no straight line crosses bone in
    any probe pose and the straight sweep is kept; the routing as study.json records it)."""
    from musdisc.discretise.crossing import bone_meshes
    from musdisc.multibody.routed_effect import RoutedSweep
    from musdisc.multibody.routing import probe_poses, route_muscle, routing_summary

    key = id(s.dataset)
    if key not in probes:
        probe = probe_poses(s.link)
        if probe.shape[1] == qs.shape[1]:
            probe = np.vstack([probe, qs])
        probes[key] = (bone_meshes(s.dataset), probe)
    bones, probe = probes[key]
    r = route_muscle(s.dataset, s.link, s.muscle, bones=bones, scheme=cfg.scheme, poses=probe)
    info = routing_summary(r)
    if not r.reroutes:
        s.routing = None
        info["notes"].append("no line crosses bone at any probe pose: the straight lines are kept")
        return None, info
    s.routing = r
    if s.facts is not None and s.facts.wraps:
        info["notes"].append(
            f"the lines wrap these surfaces in place of TLEM's Table A5 cylinder {', '.join(s.facts.wraps)}"
        )
    return RoutedSweep(s.link, s.muscle, r, qs), info


def _level_muscles(cfg: StudyConfig, s: StudyMuscle, core, n: int, wraps: bool = True) -> list:
    """One study muscle at one level as DiscretisedMuscle(s): one, or for a merge whose bundles
    wrap, one per bundle holding the lines whose origins are nearest that bundle's (each with
    the bundle as template, so its PathWraps)."""
    from musdisc.io.osim.writer import DiscretisedMuscle
    from musdisc.multibody.routing import routed_points

    m, link = s.muscle, s.link
    pts = core.lines(n, cfg.scheme)
    # routed through the muscle's volume: the lines' via points on each bone; and their lift-off
    # points (not with TLEM's vias on a third segment, placed by index below)
    r = s.routing
    lift = r.lift if r is not None and not (s.facts is not None and s.facts.via_segments) else None
    pts, sides = routed_points(pts, r.volume if r is not None else None, lift)
    local, body_names = link.lines_in_body_frames(m, pts, sides)
    length = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    shares = np.asarray(core.line_shares(n, cfg.scheme), float)
    props: dict = {}
    line_wraps: tuple[str, ...] = ()
    ratios, base = length, (0.0, 0.0)
    if s.facts is not None:
        facts = s.facts
        # TLEM: a via on a third segment (gastrocnemius' tibial vias) goes back on that segment
        for k, seg in enumerate(facts.via_segments):
            j = k + 1
            if body_names[j] != seg:
                x = np.linalg.inv(link.x_db[seg])
                local[:, j] = pts[:, j] @ x[:3, :3].T + x[:3, 3]
                body_names[j] = seg
        ratios = length / facts.element_length_m
        props = {"pennation_angle_at_optimal": facts.pennation_rad}
        line_wraps = facts.wraps if wraps else ()
        base = (facts.fibre_length_m, facts.tendon_slack_length_m)
    if s.routing is not None:
        # routed: every line over the muscle's fitted surfaces, the paths its sweep computed (they
        # take the place of TLEM's Table A5 cylinder for a "WS" part)
        line_wraps = tuple(w.name for w in s.routing.surfaces) if wraps else ()
    template = s.replaces[0] if s.replaces else None

    def props_of(tpl: dict, sel: np.ndarray) -> tuple[dict, ...]:
        """Each line's fibre and tendon slack lengths: the template's scaled by the line's length
        over the template's (TLEM: the part's means over its mean element length)."""
        if s.facts is not None:
            r, b = ratios[sel], base
        else:
            r, b = length[sel] / tpl["length"], (tpl["optimal_fiber_length"], tpl["tendon_slack_length"])
        return tuple({"optimal_fiber_length": b[0] * x, "tendon_slack_length": b[1] * x} for x in r)

    def one(name: str, sel: np.ndarray, tpl: str | None, tpl_props: dict, replaces: tuple[str, ...]):
        sh = shares[sel]
        return DiscretisedMuscle(
            name=name,
            lines=local[sel],
            bodies=tuple(body_names),
            max_isometric_force=s.force_N * float(sh.sum()) / n,
            shares=sh / sh.mean(),
            template=tpl,
            replaces=replaces,
            properties=props,
            wraps=line_wraps,
            line_properties=props_of(tpl_props, sel),
        )

    everything = np.ones(n, bool)
    if s.bundle_origins is None or not any(s.bundle_wraps) or not wraps:
        return [one(m.name, everything, template, s.template, tuple(s.replaces))]
    # each line in the sub-muscle of the bundle whose origin is nearest its own; the first
    # sub-muscle removes the bundles from the model
    nearest = np.argmin(np.linalg.norm(pts[:, 0, None, :] - s.bundle_origins[None], axis=2), axis=1)
    out = []
    for b in range(len(s.replaces)):
        if np.any(nearest == b):
            rep = tuple(s.replaces) if not out else ()
            out.append(one(f"{m.name}_b{b + 1}", nearest == b, s.replaces[b], s.bundle_templates[b], rep))
    return out


@dataclass
class _Prepared:
    """One analysis prepared: q (p, nc) for the poses, and the body match (or None)."""

    analysis: Analysis
    q: np.ndarray
    match: Any = None  # musdisc.gait.body_match.BodyMatch


def _prepare(cfg: StudyConfig, model: dict, km) -> list[_Prepared]:
    from musdisc.gait.inputs import prepare_coordinates
    from musdisc.io.motion import read_motion

    out = []
    for a in cfg.analyses:
        if cfg.body_match:
            from musdisc.gait.body_match import match_gait

            s = cfg.side.lower()
            match = match_gait(
                cfg.model,
                a.ik,
                a.external_loads,
                km,
                t0=a.t0,
                t1=a.t1,
                lowpass=cfg.lowpass,
                joints=tuple(cfg.joints),
                leg=(f"hip_{s}", f"knee_{s}", f"ankle_{s}"),
            )
            out.append(_Prepared(a, match.q, match))
        else:
            _, q, _, _ = prepare_coordinates(
                read_motion(a.ik), model, a.t0, a.t1, cfg.lowpass, tool="analyze"
            )
            out.append(_Prepared(a, q))
    return out


def _percent(a: Analysis, times) -> np.ndarray:
    """% of the analysed cycle at ``times``."""
    return 100 * (np.asarray(times) - a.t0) / (a.t1 - a.t0)


def _published(cfg: StudyConfig, model: dict, tmp: Path, base: Path):
    """The model's own discretisation: (label, path, counts), or None. With TLEM facts: the 166
    elements; else the base model as it is."""
    tlem = next((s for s in cfg.muscles if s.facts is not None), None)
    if tlem is not None:
        from musdisc.io.osim.writer import write_discretised_osim
        from musdisc.io.tlem import read_tlem
        from musdisc.studies.tlem_elements import element_lines

        assert tlem.tlem_folder is not None
        tables = read_tlem(tlem.tlem_folder)
        elements, notes = element_lines(tables, cfg.tension_Pa)
        selected = {s.muscle.name for s in cfg.muscles}
        dm = [e for e in elements if e.name.rsplit("_e", 1)[0] in selected]
        counts = {m: sum(1 for e in dm if e.name.rsplit("_e", 1)[0] == m) for m in selected}
        path = tmp / "published.osim"
        write_discretised_osim(base, path, dm, notes=f"musdisc study {cfg.name}: published")
        return f"published (TLEM 2.0, {len(dm)} elements)", path, counts, notes
    if cfg.body_match:
        return None
    counts = {mu["name"]: 1 for mu in model["muscles"]}
    return f"published ({cfg.model.stem}, {len(counts)} muscles)", cfg.model, counts, []


def _base_with_surfaces(base: Path, surfaces: list, folder: Path) -> Path:
    """``base`` with the routed muscles' wrap surfaces on their bodies, written in ``folder``."""
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.routing import base_with_surfaces

    have = {b["name"] for b in read_osim(base)["bodies"]}
    missing = sorted({w.body for w in surfaces} - have)
    if missing:
        raise InputError(
            f"{base}: the routed lines' wrap surfaces are fixed to {', '.join(missing)}, which this model "
            "lacks (the surfaces were fitted in the manifest's own kinematic model); run the routed study "
            'with body_match = true, or set routing = "straight" in the manifest'
        )
    return base_with_surfaces(base, folder / f"{Path(base).stem}_routed.osim", surfaces)


def _level_models(cfg: StudyConfig, per_muscle: dict, cores: dict, tmp: Path, base: Path, level_names):
    """Writes Mod1..Mod5 on ``base`` (with the routed muscles' wrap surfaces): [(name, path, counts)]."""
    with tempfile.TemporaryDirectory(prefix="musdisc-study-") as tmp_base:
        return _write_levels(cfg, per_muscle, cores, tmp, base, level_names, Path(tmp_base))


def _write_levels(cfg, per_muscle, cores, tmp: Path, base: Path, level_names, tmp_base: Path):
    from musdisc.io.osim.writer import write_discretised_osim

    kept = [] if cfg.body_match else [mu for mu in _base_muscles(cfg)]
    surfaces = [w for s in cfg.muscles if s.routing is not None for w in s.routing.surfaces]
    if surfaces:
        base = _base_with_surfaces(base, surfaces, tmp_base)
    out = []
    for k, name in enumerate(level_names):
        dm, counts = [], {}
        for s in cfg.muscles:
            n = per_muscle[s.muscle.name]["levels"][k]
            dm.extend(_level_muscles(cfg, s, cores[s.muscle.name], n))
            counts[s.muscle.name] = n
        counts.update({m: 1 for m in kept})
        path = tmp / f"{name}.osim"
        write_discretised_osim(base, path, dm, notes=f"musdisc study {cfg.name}: {name}")
        out.append((name, path, counts))
    return out


def _base_muscles(cfg: StudyConfig) -> list[str]:
    """The model's muscles every level keeps as they are (in no merge group, replaced by no
    manifest muscle)."""
    from musdisc.io.osim.reader import read_osim

    taken = {r for s in cfg.muscles for r in s.replaces}
    return [mu["name"] for mu in read_osim(cfg.model)["muscles"] if mu["name"] not in taken]


def _run_one(cfg: StudyConfig, path: Path, prep: _Prepared, actuators, wrapping=None) -> dict:
    """One model on one analysis: contact curves (p, J) BW, times, status, residual, reserve peak."""
    if cfg.body_match:
        from musdisc.gait.body_match import run_matched

        # ideal force generators from zero activation (the chapter's static optimisation): the 1%
        # minimum activation OpenSim imposes on a Thelen muscle would add 1% of F0 on every line
        r = run_matched(path, prep.match, reserves=cfg.reserves, lower_activation=0.0, wrapping="geodesic")
        return {
            "times": r.times,
            "curves": r.contact_BW,
            "status": status_counts(r.status),
            "max_residual_N_m": float(np.max(r.residual)),
            "reserve_peak_N_m": float(np.abs(r.forces[:, len(r.muscle_names) :]).max())
            if r.actuator_names
            else 0.0,
        }
    from musdisc.gait.pipeline import run_gait

    a = prep.analysis
    r = run_gait(
        path,
        a.ik,
        a.external_loads,
        actuators_xml=actuators,
        t0=a.t0,
        t1=a.t1,
        lowpass=cfg.lowpass,
        joints=list(cfg.joints),
        physiology=cfg.physiology,
    )
    return {
        "times": r.times,
        "curves": np.linalg.norm(r.reactions[:, :, :3], axis=2) / r.body_weight_N,
        "status": status_counts(r.status),
    }


def _joint_peaks(joints, curves: dict, ref: np.ndarray, pct: np.ndarray) -> dict:
    """For every curve (p, J) of ``curves``: per joint kind, its peaks paired with those of the
    reference curves ``ref`` (two for hip and knee, one for the ankle) with the relative errors
    (:func:`peak_errors`)."""
    idx = {}
    for jk, j in enumerate(joints):
        kind = _joint_kind(j)
        idx[jk] = (kind, find_peaks(ref[:, jk], pct, 2 if kind in ("hip", "knee") else 1))
    return {
        name: {kind: peak_errors(c[:, jk], ref[:, jk], i, pct) for jk, (kind, i) in idx.items()}
        for name, c in curves.items()
    }


def across_trials(per_trial: list[dict]) -> dict:
    """Per joint kind and peak: the trials' peaks combined. ``per_trial``: one ``{kind: [peak,
    ...]}`` per trial (:func:`peak_errors` dicts). Each peak gets ``peak_BW``, ``t_percent``,
    ``ref_t_percent`` and ``rel_error_pct`` as the means over the trials, and for ``peak_BW`` and
    ``rel_error_pct`` their SD (ddof 1; 0 for one trial), min and max, with ``n_trials``."""
    out: dict = {}
    for kind in per_trial[0]:
        peaks = []
        for k in range(len(per_trial[0][kind])):
            vals = {key: np.array([t[kind][k][key] for t in per_trial]) for key in per_trial[0][kind][k]}
            p = {key: float(v.mean()) for key, v in vals.items()}
            for key in ("peak_BW", "rel_error_pct"):
                v = vals[key]
                p[f"{key}_sd"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
                p[f"{key}_min"], p[f"{key}_max"] = float(v.min()), float(v.max())
            p["n_trials"] = len(per_trial)
            peaks.append(p)
        out[kind] = peaks
    return out


def run_study(
    cfg: StudyConfig,
    out_dir: str | Path,
    *,
    progress: bool = False,
    report: Callable[[dict, Path], object] | None = None,
) -> dict:
    """Runs the study (see the module docstring); writes DIR/study.json and Mod1..Mod5.osim, and
    calls ``report(result, folder)`` (for example :func:`musdisc.report.study.write_study_report`,
    as ``musdisc study`` does) to add the tables, figures and report.html to the same run; returns
    study.json's content. Nothing reaches DIR unless everything, the report included, succeeds."""
    import time

    from tqdm.auto import tqdm

    from musdisc.io.osim.model_writer import write_model_osim
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel

    t_start = time.perf_counter()
    model = read_osim(cfg.model)
    km = run_model(cfg) or KinematicModel(model, source=str(cfg.model))
    preps = _prepare(cfg, model, km)
    poses = _walking_poses(km, np.concatenate([p.q for p in preps]))
    level_names = [f"Mod{k + 1}" for k in range(len(cfg.levels) + 2)]
    n_models = len(level_names) + 1
    bar = tqdm(
        total=len(cfg.muscles) + n_models * len(preps), desc="study", unit="step", disable=not progress
    )
    per_muscle, cores = _discretise(cfg, km, poses, bar)
    t_disc = time.perf_counter() - t_start
    out = Path(out_dir)
    timing: dict[str, float] = {}
    with run_output(out) as tmp:
        actuators = cfg.actuators
        if cfg.body_match:
            stem = Path(str(cfg.groups[0].manifest)).stem
            base = write_model_osim(km.model, tmp / f"{stem}.osim", notes="musdisc study base model")
        else:
            base = cfg.model
            if cfg.reserves is not None:
                actuators = write_actuators_with_reserves(
                    cfg.actuators, model, cfg.reserves, tmp / "study_actuators.xml"
                )
        t = time.perf_counter()
        written = _level_models(cfg, per_muscle, cores, tmp, base, level_names)
        published = _published(cfg, model, tmp, base)
        extra_notes: list[str] = []
        if published is not None:
            written.append(("published", published[1], published[2]))
            extra_notes = list(published[3])
        timing["writing_models"] = time.perf_counter() - t
        runs: dict[str, list[dict]] = {name: [] for name, _, _ in written}
        for name, path, _ in written:
            t = time.perf_counter()
            for p in preps:
                bar.set_postfix_str(f"{name} {p.analysis.label}")
                runs[name].append(_run_one(cfg, path, p, actuators))
                bar.update(1)
            timing[f"gait_{name}"] = time.perf_counter() - t
        bar.close()
        result = _result(cfg, written, runs, preps, poses, per_muscle, level_names, published)
        if any(s.facts is not None for s in cfg.muscles):
            result.update(_tlem_extra(cfg, per_muscle, cores, base, preps[0], level_names, written))
            result["body_match"]["notes"] += extra_notes
        result["figure_lines"] = _figure_lines(cfg, per_muscle, cores, km)
        result["actuators"] = (
            None
            if actuators is None
            else (
                str(out / "study_actuators.xml")
                if cfg.reserves is not None and not cfg.body_match
                else str(actuators)
            )
        )
        result["timing_s"] = {
            "discretisation": t_disc,
            "models_and_gait_runs": time.perf_counter() - t_start - t_disc,
            **timing,
        }
        write_text(tmp / "study.json", json.dumps(result, indent=1))
        if report is not None:
            report(result, tmp)
    return result


def _grid_curves(pct: np.ndarray, curves: np.ndarray, grid: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(grid, pct, curves[:, j]) for j in range(curves.shape[1])])


def _result(cfg, written, runs, preps, poses, per_muscle, level_names, published) -> dict:
    """study.json (see the README): per trial the curves and peaks; per level the peaks' mean,
    SD and range across the trials."""
    mod5 = level_names[-1]
    grid = np.linspace(0.0, 100.0, 101)
    trials, per_level = [], {name: [] for name, _, _ in written}
    for t, p in enumerate(preps):
        a = p.analysis
        pct = _percent(a, runs[mod5][t]["times"])
        curves = {name: runs[name][t]["curves"] for name, _, _ in written}
        peaks = _joint_peaks(cfg.joints, curves, curves[mod5], pct)
        for name in curves:
            per_level[name].append(peaks[name])
        trials.append(
            {
                "label": a.label,
                "trial": a.trial,
                "window_s": [a.t0, a.t1],
                "cycle": "heel-strike" if a.heel_strike else "window",
                "toe_off_percent": None if a.toe_off_s is None else float(_percent(a, [a.toe_off_s])[0]),
                "percent": pct.tolist(),
                "curves_BW": {name: np.asarray(c).tolist() for name, c in curves.items()},
                "levels": {
                    name: {
                        "joints": peaks[name],
                        "status": runs[name][t]["status"],
                        **{
                            k: runs[name][t][k]
                            for k in ("max_residual_N_m", "reserve_peak_N_m")
                            if k in runs[name][t]
                        },
                    }
                    for name in curves
                },
            }
        )
    rows = []
    for name, _, counts in written:
        status: dict[str, int] = {}
        for r in runs[name]:
            for k, v in r["status"].items():
                status[k] = status.get(k, 0) + v
        row = {
            "level": name if name != "published" else published[0],
            "total_lines": int(sum(counts.values())),
            "lines_per_muscle": counts,
            "status": status,
            "joints": across_trials(per_level[name]),
            "trials": {tr["label"]: tr["levels"][name]["joints"] for tr in trials},
        }
        for key in ("max_residual_N_m", "reserve_peak_N_m"):
            if key in runs[name][0]:
                row[key] = float(max(r[key] for r in runs[name]))
        rows.append(row)
    mean, sd = {}, {}
    for name, _, _ in written:
        stack = np.array(
            [_grid_curves(np.array(tr["percent"]), np.array(tr["curves_BW"][name]), grid) for tr in trials]
        )
        mean[name] = stack.mean(axis=0).tolist()
        sd[name] = (stack.std(axis=0, ddof=1) if len(trials) > 1 else np.zeros_like(stack[0])).tolist()
    first = trials[0]
    return {
        "study": cfg.name,
        "source": cfg.source,
        "model": str(cfg.model),
        "scheme": cfg.scheme,
        "tolerance": cfg.tolerance,
        "side": cfg.side,
        "physiology": cfg.physiology,
        "groups": [
            {
                "name": g.name,
                "source": g.source,
                "members": list(g.members),
                "manifest": str(g.manifest or ""),
                "routing": g.routing,
                **({"routing_note": g.routing_note} if g.routing_note else {}),
            }
            for g in cfg.groups
        ],
        "n_trials": len(trials),
        "window_s": first["window_s"],
        "cycle": first["cycle"],
        "cycle_s": first["window_s"],
        "toe_off_percent": first["toe_off_percent"],
        "poses": [p.name for p in poses],
        "muscles": per_muscle,
        "levels": rows,
        "percent": first["percent"],
        "curves_BW": first["curves_BW"],
        "trials": trials,
        "percent_grid": grid.tolist(),
        "mean_curves_BW": mean,
        "sd_curves_BW": sd,
        "joints": list(cfg.joints),
        "reserves_N_m": cfg.reserves,
        "thesis": {"Mod1_lines": 68, "Mod5_lines": 344, "max_error_hip_knee_pct": 14, "ankle_error_pct": 1},
        "orthoload_hip_pct_BW": _orthoload(),
    }


def _tlem_extra(cfg, per_muscle, cores, base, prep, level_names, written) -> dict:
    """The body match's scales, TLEM's hip-flexor moment arms, and Mod1 and Mod5 run straight on
    the first trial (study.json ``without_wrapping``)."""
    from musdisc.io.osim.writer import write_discretised_osim

    match = prep.match
    paths = {name: path for name, path, _ in written}
    out = {
        "body_match": {
            **match.scale,
            "volunteer_mass_kg": match.volunteer_mass_kg,
            "cadaver_body_mass_kg": match.body_mass_kg,
            "notes": list(match.notes),
        },
        "hip_flexor_moment_arms_mm": _hip_flexor_arms(paths[level_names[0]]),
        "tension_N_per_mm2": cfg.tension_Pa / 1e6,
    }
    nw, curves = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, k in ((level_names[0], 0), (level_names[-1], len(level_names) - 1)):
            dm = []
            for s in cfg.muscles:
                n = per_muscle[s.muscle.name]["levels"][k]
                dm.extend(_level_muscles(cfg, s, cores[s.muscle.name], n, wraps=False))
            path = Path(tmp) / f"{name}.osim"
            write_discretised_osim(base, path, dm, notes="no wrapping")
            curves[name] = _run_one(cfg, path, prep, None)["curves"]
            if k == 0:
                nw["hip_flexor_moment_arms_mm"] = _hip_flexor_arms(path)
    pct = _percent(prep.analysis, prep.match.times)
    nw.update(_joint_peaks(cfg.joints, curves, curves[level_names[-1]], pct))
    out["without_wrapping"] = nw
    return out


def level_counts(core, n1: int, n5: int, fractions, scheme: str) -> list[int]:
    """Line counts of Mod1 .. Mod5 for one muscle."""
    counts = [n1]
    for f in fractions:
        n = max(round(n1 + f * (n5 - n1)), counts[-1] + 1 if counts[-1] < n5 else counts[-1])
        n = min(core.next_admissible(n, scheme), n5)
        counts.append(max(n, counts[-1]))
    counts.append(n5)
    return counts


def write_actuators_with_reserves(base: Path | None, model: dict, optimal_force: float, out: Path) -> Path:
    """An actuator set file: ``base``'s actuators plus a reserve CoordinateActuator (unbounded
    control, ``optimal_force`` N m) on every unlocked coordinate of the model but the pelvis's."""
    import xml.etree.ElementTree as ET

    if base is not None:
        tree = ET.parse(base)
        root = tree.getroot()
        objects = root.find("./*/objects")  # the set's own objects (not one inside <defaults>)
        if objects is None:
            raise InputError(f"{base}: no <objects> in its actuator set")
    else:
        root = ET.Element("OpenSimDocument", {"Version": "40000"})
        fs = ET.SubElement(root, "ForceSet", {"name": "reserves"})
        objects = ET.SubElement(fs, "objects")
        tree = ET.ElementTree(root)
    for c in model["coordinates"]:
        if c.get("locked") or c["name"].startswith("pelvis_"):
            continue
        a = ET.SubElement(objects, "CoordinateActuator", {"name": f"reserve_{c['name']}"})
        ET.SubElement(a, "coordinate").text = c["name"]
        ET.SubElement(a, "optimal_force").text = repr(float(optimal_force))
        ET.SubElement(a, "min_control").text = "-infinity"
        ET.SubElement(a, "max_control").text = "infinity"
    with open(out, "wb") as fh:
        tree.write(fh, encoding="UTF-8", xml_declaration=True)
    return out


def find_peaks(curve: np.ndarray, pct: np.ndarray, count: int, separation_pct: float = 20.0) -> list[int]:
    """Indices of the ``count`` largest local maxima at least ``separation_pct`` apart, by time."""
    c = np.asarray(curve)
    cand = [
        i for i in range(len(c)) if (i == 0 or c[i] >= c[i - 1]) and (i == len(c) - 1 or c[i] >= c[i + 1])
    ]
    cand.sort(key=lambda i: -c[i])
    out: list[int] = []
    for i in cand:
        if all(abs(pct[i] - pct[j]) >= separation_pct for j in out):
            out.append(i)
        if len(out) == count:
            break
    return sorted(out)


def _walking_poses(km, q: np.ndarray) -> list:
    from musdisc.multibody.kinematics import RomPose

    q0 = km.default_pose
    poses = [RomPose("reference", q0.copy(), None, None)]
    for c, name in enumerate(km.coordinate_names):
        if not LEG_COORDINATES.match(name):
            continue
        for tag, v in (("min", q[:, c].min()), ("max", q[:, c].max())):
            p = q0.copy()
            p[c] = v
            poses.append(RomPose(f"{name}_{tag}", p, name, float(np.degrees(v))))
    return poses


def _figure_lines(cfg, per_muscle, cores, km, count: int = 6) -> dict:
    """For the report's 3-D figure: the Mod1 and Mod5 lines ((n, L, 3) m, reference pose, the
    study's dataset frame) of the ``count`` muscles with the most Mod5 lines, and the centres of
    the study's joints in that frame."""
    major = sorted(
        per_muscle, key=lambda m: (-per_muscle[m]["levels"][-1], -per_muscle[m]["max_isometric_force_N"])
    )[:count]
    sel = [k for k, j in enumerate(km.model["joints"]) if j["name"] in cfg.joints]
    origins = km.joint_origins(km.default_pose, sel)[0]
    centres = {km.model["joints"][k]["name"]: o.tolist() for k, o in zip(sel, origins, strict=True)}
    return {
        "muscles": {
            m: {
                "Mod1": cores[m].lines(1, cfg.scheme).tolist(),
                "Mod5": cores[m].lines(per_muscle[m]["levels"][-1], cfg.scheme).tolist(),
            }
            for m in major
        },
        "joint_centres": centres,
    }


def _joint_kind(joint: str) -> str | None:
    """The kind of a joint whose name holds the word hip, knee or ankle (``hip_r``,
    ``walker_knee_l``, ``ankle_r``): "hip", "knee", "ankle" or None."""
    words = joint.lower().split("_")
    return next((k for k in ("hip", "knee", "ankle") if k in words), None)


def _hip_flexor_arms(path: Path) -> dict:
    """Hip-flexion moment arms (mm) of the iliacus, psoas and rectus femoris lines of a written
    TLEM model at the neutral pose and at 20 deg of hip extension (late stance): the report
    discusses them (with and without TLEM's wrapping cylinders)."""
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel.from_osim(path, wrapping="geodesic")
    c = km.coordinate_index("hip_flexion_r")
    q = np.zeros((2, len(km.coordinate_names)))
    q[1, c] = np.radians(-20.0)
    _, arms = km.lengths_and_moment_arms(q)
    return {
        n: [float(1e3 * arms[0, k, c]), float(1e3 * arms[1, k, c])]
        for k, n in enumerate(km.muscle_names)
        if n.startswith(("iliacus", "psoas", "rectus_femoris"))
    }


def peak_errors(curve, ref, idx, pct, separation_pct: float = 20.0) -> list[dict]:
    """The peaks of ``curve`` paired with the peaks ``idx`` of the reference curve ``ref`` (Mod5),
    with (F_ref - F) / F_ref in % at each. The curve's own peaks are found as the reference's
    (:func:`find_peaks`, as many, by time), so a peak that moved shows its own time
    (``t_percent``); ``ref_t_percent`` is the reference peak's. Where the curve has fewer peaks,
    its maximum within ``separation_pct / 2`` of the reference peak stands for the missing one."""
    own = find_peaks(curve, pct, len(idx), separation_pct)
    if len(own) != len(idx):
        own = []
        for i in idx:
            near = np.flatnonzero(np.abs(pct - pct[i]) <= separation_pct / 2)
            own.append(int(near[np.argmax(curve[near])]))
    out = []
    for i, ii in zip(idx, own, strict=True):
        f, f5 = float(curve[ii]), float(ref[i])
        out.append(
            {
                "peak_BW": f,
                "t_percent": float(pct[ii]),
                "ref_t_percent": float(pct[i]),
                "rel_error_pct": 100 * (f5 - f) / f5,
            }
        )
    return out


def _orthoload() -> dict | None:
    from musdisc.io import shared_data_dir

    d = shared_data_dir() / "orthoload_hip"
    if not d.is_dir():
        return None
    import xml.etree.ElementTree as ET

    mags = []
    for f in sorted(d.glob("*.xml")):
        v = []
        for e in ET.parse(f).getroot().findall("HJF_pBW"):
            if e.text is None:
                raise MalformedFileError(f"{f}: an empty <HJF_pBW> element; expected a number (body weights)")
            v.append(float(e.text))
        mags.append(float(np.linalg.norm(v)))
    return {
        "patients": len(mags),
        "mean": float(np.mean(mags)),
        "sd": float(np.std(mags, ddof=1)),
        "min": float(min(mags)),
        "max": float(max(mags)),
    }
