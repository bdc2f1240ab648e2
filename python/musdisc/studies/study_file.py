"""The Chapter 4 study file: a user's own OpenSim model, many trials, a discretisation source per
muscle group (``musdisc study STUDY.toml --out DIR``; the run: :mod:`musdisc.studies.chapter4`).

Every key (paths are relative to the study file; ``${VAR}`` and ``~`` expand)::

    [study]
    name = "GC5 walking"            # the study's title (default: the file's stem)
    model = "GC5.osim"              # the OpenSim 4 model whose trials these are (required)
    actuators = "reserves.xml"      # an actuator set added to the model's own (as musdisc gait --actuators)
    side = "L"                      # the leg reported, "L" or "R" (default: the joints' side, else "R")
    joints = ["hip_l", "knee_l", "ankle_l"]   # one hip, knee and/or ankle joint of that leg
    #                               (default: hip_<s>, knee_<s>, ankle_<s>)
    lowpass = 6                     # Hz, the coordinates' low-pass (default: none)
    scheme = "equal-area"           # or "strips": the lines' sampling scheme
    tolerance = 0.05                # convergence of the moments about the joint centres
    levels = [0.25, 0.5, 0.75]      # Mod2..Mod4 as fractions of the way from Mod1 to Mod5
    reserves = 1.0                  # N m: a reserve actuator on every unlocked joint coordinate
    physiology = false              # static optimisation with muscle physiology (off: ideal generators)
    threshold_N = 20                # vertical ground reaction of a heel strike (musdisc.gait.cycles)
    tension_N_per_mm2 = 1.0         # manifest groups: maximum isometric force = PCSA x tension
    body_match = false              # true: the levels are built on the manifest group's own model
    #                               (e.g. TLEM 2.0's leg) driven by the trials through body matching
    #                               (musdisc.gait.body_match); the trials are then of `model`

    [study.lines]                   # explicit counts Mod1..Mod5 for some muscles (Mod1 = 1)
    glmax_l = [1, 6, 8, 10, 12]

    [[trial]]                       # one or more
    name = "ss1"                    # unique (default: trial1, trial2, ...)
    ik = "ss1_kinematics.mot"       # the trial's coordinates (required)
    external_loads = "ss1_External_Forces.xml"   # its OpenSim ExternalLoads (required)
    window = [0.0, 1.09]            # s: the analysed window, or where cycles are looked for
    cycles = "L"                    # every full gait cycle of side L (heel strike to heel strike,
    #                               from the ground reactions) in the window or the whole trial;
    #                               without it the window is analysed as one cycle

    [[group]]                       # muscle groups and their discretisation source
    name = "glmax_l"                # merge: the merged muscle's name
    source = "merge"                # the model's bundles matching `muscles` merged and re-discretised
    muscles = ["glmax[1-3]_l"]      # model muscle names or glob patterns ([1-3], *, ?)

    [[group]]
    source = "manifest"             # attachment areas from a dataset manifest
    manifest = "my_hip.toml"
    muscles = ["gluteus_*"]         # the manifest's muscles to take (default: all)
    frames = "ground"               # how its coordinates relate to the model: "manifest" (its own
    #                               [kinematics] link: required with body_match), "ground" (the
    #                               model's ground at its default pose) or "body" (each point in its
    #                               model body's frame); `transform`/`landmarks` override per body
    bodies = { pelvis = "pelvis", femur = "femur_r" }   # manifest body -> model body (default: same)
    transform = { femur = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]] }  # X_DB: places the model
    #                               body in the data's frame (4 x 4, m)
    landmarks = { pelvis = { RASI = [0.01, 0.0, 0.12], LASI = [...], PSIS = [...] } }
    #                               manifest landmarks' positions in the model body (m): X_DB fitted
    #                               by least squares (at least 3 not collinear)
    replaces = { gluteus_medius = ["glmed[1-3]_r"] }  # model muscles a manifest muscle replaces;
    #                               the first is the template of its lines (default: the manifest's
    #                               [kinematics] muscles)

    [[group]]
    source = "keep"                 # the model's own path (one line, or its own bundles) at every
    muscles = ["rect_fem_l"]        # level; muscles in no group are kept too

Every check runs before any work (:func:`load_study`): files, the trials' coordinates against the
model's, cycles inside the windows, patterns that match nothing, bundles of one merge on different
bodies or with different paths, a muscle in two groups, manifest bodies the model lacks, landmarks
missing for a fit, joints the model lacks, explicit line counts, a manifest whose ``[kinematics]``
sets ``routing = "bone"`` without bone meshes or in a group whose frames are not ``"manifest"`` (a
manifest routed only by default keeps the chapter's straight lines in such a group, said in
``study.json``'s ``groups[].routing_note``; the
wrap surfaces are fitted in the manifest's own kinematic model; the routed study: the docstring of
:mod:`musdisc.studies.chapter4`). Each error names the study file,
its table (``[[trial]] 2 ('ss3')``, ``[[group]] 1 ('glmax_l')``) and key.
"""

from __future__ import annotations

import fnmatch
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import InputError, MalformedFileError, MissingFileError, ParameterError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib  # pyright: ignore[reportMissingImports]

__all__ = ["Analysis", "Group", "StudyConfig", "Trial", "load_study", "SOURCES"]

SOURCES = ("merge", "manifest", "keep")
FRAMES = ("manifest", "ground", "body")


@dataclass(frozen=True)
class Trial:
    """One ``[[trial]]``: ``window`` (t0, t1) s or None (the whole trial); ``cycles`` "L"/"R"
    (every full cycle of that side) or None (the window as one cycle)."""

    name: str
    ik: Path
    external_loads: Path
    window: tuple[float, float] | None
    cycles: str | None


@dataclass(frozen=True)
class Analysis:
    """One analysed stretch of a trial: a gait cycle or a window. ``t0``-``t1`` s; ``toe_off_s``
    the toe-off of the studied side inside it (None: not known); ``label`` unique in the study
    ("ss1", or "walk1 cycle 2" when a trial holds several cycles)."""

    trial: str
    label: str
    ik: Path
    external_loads: Path
    t0: float
    t1: float
    heel_strike: bool
    toe_off_s: float | None = None


@dataclass
class Group:
    """One ``[[group]]``. ``members``: the model muscles (merge, keep) or the manifest's muscles
    (manifest) the patterns select, in file order."""

    index: int
    name: str
    source: str
    patterns: tuple[str, ...]
    members: tuple[str, ...] = ()
    manifest: Path | None = None
    frames: str = "manifest"
    bodies: dict[str, str] = field(default_factory=dict)
    transform: dict[str, np.ndarray] = field(default_factory=dict)
    landmarks: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    replaces: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: manifest: its [kinematics] routing, "straight" or "bone" (lines over wrap surfaces fitted to
    #: the bone meshes, :mod:`musdisc.multibody.routing`)
    routing: str = "straight"
    #: why the group's lines are straight although its manifest would be routed by default (a
    #: group mapped onto the study's model: study.json ``groups[].routing_note``), else ""
    routing_note: str = ""

    @property
    def where(self) -> str:
        return f"[[group]] {self.index} ({self.name!r})"


@dataclass
class StudyConfig:
    name: str
    source: str
    model: Path
    actuators: Path | None
    side: str
    joints: tuple[str, ...]
    lowpass: float | None
    trials: tuple[Trial, ...]
    analyses: tuple[Analysis, ...]
    groups: tuple[Group, ...]
    scheme: str = "equal-area"
    tolerance: float = 0.05
    levels: tuple[float, ...] = (0.25, 0.5, 0.75)
    reserves: float | None = None
    physiology: bool = False
    threshold_N: float = 20.0
    #: maximum isometric stress of manifest groups, Pa (F0 = PCSA x tension)
    tension_Pa: float = 1e6
    body_match: bool = False
    #: explicit line counts per level (Mod1 .. Mod5) for some muscles
    lines: dict[str, tuple[int, ...]] | None = None
    #: the muscles of the study, built by :func:`musdisc.studies.chapter4.study_muscles` at load
    muscles: list = field(default_factory=list)


def _read(path: Path) -> dict:
    from musdisc.io.paths import is_file, read_text

    if not is_file(path, "study file"):
        raise MissingFileError(f"study file {path} does not exist")
    try:
        return tomllib.loads(read_text(path, "study file"))
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise MalformedFileError(f"{path}: not a UTF-8 text file ({e}); save it as UTF-8") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise MalformedFileError(f"{path}: arrays or inline tables nested too deeply to parse") from None


def _file(path: Path, table: dict, key: str, where: str, *, required: bool = True) -> Path | None:
    from musdisc.io.paths import expand_vars, is_file, user_path

    if key not in table:
        if required:
            raise InputError(f'{path}: {where} needs {key} = "..."')
        return None
    w = f"{path} {where} {key}"
    p = user_path(expand_vars(str(table[key]), w), w)
    p = p if p.is_absolute() else path.parent / p
    if not is_file(p, w):
        raise MissingFileError(f"{path}: {where} {key} = {table[key]!r}: {p} does not exist")
    return p


def _side(path: Path, text: str, where: str) -> str:
    s = {"l": "L", "r": "R", "left": "L", "right": "R"}.get(text.lower())
    if s is None:
        raise InputError(f'{path}: {where} = {text!r} is not a side; use "L" or "R"')
    return s


def load_study(path: str | Path) -> StudyConfig:
    """Reads and checks a study file (see the module docstring); every error before any work."""
    from musdisc.io.osim.reader import read_osim
    from musdisc.io.schema import check_study

    path = Path(path)
    doc = _read(path)
    if not isinstance(doc.get("study"), dict):
        raise InputError(
            f"{path}: needs a [study] table (model = ...), one or more [[trial]] tables (ik, external_loads) "
            "and [[group]] tables; see musdisc.studies.study_file for the format"
        )
    check_study(doc, path)  # the declared schema: every key's type, unknown keys with near-miss hints
    t = doc["study"]
    model_path = _file(path, t, "model", "[study]")
    assert model_path is not None
    model = read_osim(model_path)
    actuators = _file(path, t, "actuators", "[study]", required=False)

    joints_given = t.get("joints")
    if "side" in t:
        side = _side(path, t["side"], "[study] side")
    elif joints_given:
        side = {"l": "L", "r": "R"}.get(str(joints_given[0]).rsplit("_", 1)[-1].lower(), "R")
    else:
        side = "R"
    joints = (
        tuple(joints_given)
        if joints_given
        else tuple(f"{k}_{side.lower()}" for k in ("hip", "knee", "ankle"))
    )
    if not joints:
        raise InputError(
            f"{path}: [study] joints = [] reports nothing; name one hip, knee and/or ankle joint"
        )
    bad = [
        j
        for j in joints
        if not (
            {"hip", "knee", "ankle"} & set(j.lower().split("_")) and j.lower().endswith("_" + side.lower())
        )
    ]
    if bad:
        raise InputError(
            f"{path}: [study] joints {', '.join(bad)} are not a hip, knee or ankle joint of side {side} "
            f"(names holding the word hip, knee or ankle and ending in _{side.lower()}, e.g. "
            f"hip_{side.lower()}, walker_knee_{side.lower()})"
        )
    cfg = StudyConfig(
        name=str(t.get("name", path.stem)),
        source=str(path),
        model=model_path,
        actuators=actuators,
        side=side,
        joints=joints,
        lowpass=None if t.get("lowpass") is None else float(t["lowpass"]),
        trials=(),
        analyses=(),
        groups=(),
        scheme=str(t.get("scheme", "equal-area")),
        tolerance=float(t.get("tolerance", 0.05)),
        levels=tuple(float(x) for x in t.get("levels", (0.25, 0.5, 0.75))),
        reserves=None if t.get("reserves") is None else float(t["reserves"]),
        physiology=bool(t.get("physiology", False)),
        threshold_N=float(t.get("threshold_N", 20.0)),
        tension_Pa=1e6 * float(t.get("tension_N_per_mm2", 1.0)),
        body_match=bool(t.get("body_match", False)),
    )
    _check_values(cfg, path)
    cfg.trials = _trials(path, doc, model)
    cfg.analyses = _analyses(cfg, path, model)
    cfg.groups = _groups(path, doc, model, cfg)
    from musdisc.studies.chapter4 import check_joints, check_lines, study_muscles

    cfg.muscles = study_muscles(cfg, model)
    check_joints(cfg, model, path)
    check_lines(cfg, t.get("lines"), path)
    return cfg


def _check_values(cfg: StudyConfig, path: Path) -> None:
    if cfg.scheme not in ("equal-area", "strips"):
        raise InputError(f'{path}: [study] scheme = {cfg.scheme!r}; use "equal-area" or "strips"')
    if not (0.05e6 <= cfg.tension_Pa <= 5e6):
        raise ParameterError(
            f"{path}: tension_N_per_mm2 = {cfg.tension_Pa / 1e6:g} is not a plausible maximum muscle stress "
            "(0.05 to 5 N/mm^2; the chapter uses 1 N/mm^2, often quoted 0.3-0.6); is it in N/cm^2?"
        )
    if cfg.reserves is not None and not cfg.reserves > 0:
        raise ParameterError(f"{path}: reserves must be a positive optimal force (N m), got {cfg.reserves}")
    if not (0 < cfg.tolerance < 1):
        raise ParameterError(f"{path}: tolerance must be a fraction in (0, 1), got {cfg.tolerance}")
    if list(cfg.levels) != sorted(cfg.levels) or not all(0 < f < 1 for f in cfg.levels):
        raise ParameterError(f"{path}: levels must be increasing fractions in (0, 1), got {cfg.levels}")
    if cfg.lowpass is not None and not cfg.lowpass > 0:
        raise ParameterError(
            f"{path}: [study] lowpass = {cfg.lowpass} must be positive (Hz); omit it for none"
        )
    if not (1 <= cfg.threshold_N <= 500):
        raise ParameterError(
            f"{path}: [study] threshold_N = {cfg.threshold_N:g} N is not a plausible heel-strike threshold "
            "(1 to 500 N; 20 N is usual)"
        )
    if cfg.physiology and cfg.body_match:
        raise InputError(
            f"{path}: [study] physiology = true with body_match = true: the body-matched static optimisation "
            "uses ideal force generators only; set physiology = false"
        )


def _trials(path: Path, doc: dict, model: dict) -> tuple[Trial, ...]:
    from musdisc.io.motion import read_motion

    tables = doc.get("trial")
    if not tables:
        raise InputError(
            f'{path}: needs at least one [[trial]] table (name = "...", ik = "...", external_loads = "...", '
            'window = [t0, t1] and/or cycles = "L"|"R")'
        )
    coords = _needed_coordinates(model)
    out, names = [], set()
    for k, tt in enumerate(tables, start=1):
        name = str(tt.get("name", f"trial{k}"))
        where = f"[[trial]] {k} ({name!r})"
        if name in names:
            raise InputError(
                f"{path}: {where}: the name {name!r} is given to two trials; names must be unique"
            )
        names.add(name)
        ik = _file(path, tt, "ik", where)
        loads = _file(path, tt, "external_loads", where)
        assert ik is not None and loads is not None
        window = None
        if "window" in tt:
            w = tt["window"]
            if len(w) != 2 or not w[0] < w[1]:
                raise InputError(f"{path}: {where} window = {w!r} must be [t0, t1] with t0 < t1 (s)")
            window = (float(w[0]), float(w[1]))
        cycles = _side(path, tt["cycles"], f"{where} cycles") if "cycles" in tt else None
        if window is None and cycles is None:
            raise InputError(
                f'{path}: {where} needs window = [t0, t1] (s) or cycles = "L"|"R" (every full gait cycle of '
                "that side) or both"
            )
        motion = read_motion(ik)
        missing = [c for c in coords if c not in motion.columns]
        if missing:
            raise InputError(
                f"{path}: {where} ik = {tt['ik']!r}: the motion lacks {len(missing)} of the "
                "model's coordinates "
                f"({', '.join(missing[:8])}{', ...' if len(missing) > 8 else ''}); give the inverse "
                f"kinematics of {Path(str(model.get('source', 'the model'))).name}"
            )
        if window is not None and (window[0] < motion.time[0] - 1e-9 or window[1] > motion.time[-1] + 1e-9):
            raise InputError(
                f"{path}: {where} window = [{window[0]:g}, {window[1]:g}] s is outside the motion "
                f"({motion.time[0]:g} to {motion.time[-1]:g} s)"
            )
        out.append(Trial(name=name, ik=ik, external_loads=loads, window=window, cycles=cycles))
    return tuple(out)


def _needed_coordinates(model: dict) -> list[str]:
    """The model's coordinates a trial must give: not locked, not the dependent coordinate of a
    coupler (those follow their couplers)."""
    dependent = {c["dependent"] for c in model.get("couplers", [])}
    return [
        c["name"]
        for k, c in enumerate(model["coordinates"])
        if not c.get("locked", False) and k not in dependent
    ]


def _analyses(cfg: StudyConfig, path: Path, model: dict) -> tuple[Analysis, ...]:
    from musdisc.gait.cycles import cycles_or_error
    from musdisc.io.loads import read_external_loads

    up = -np.asarray(model.get("gravity") or [0.0, -9.80665, 0.0], float)
    out = []
    for k, tr in enumerate(cfg.trials, start=1):
        where = f"{path}: [[trial]] {k} ({tr.name!r}) cycles = {tr.cycles!r}"
        if tr.cycles is None:
            assert tr.window is not None
            out.append(Analysis(tr.name, tr.name, tr.ik, tr.external_loads, *tr.window, heel_strike=False))
            continue
        loads = read_external_loads(tr.external_loads, model)
        t0, t1 = tr.window if tr.window is not None else (None, None)
        cycles = cycles_or_error(
            loads, tr.cycles, where=where, threshold_N=cfg.threshold_N, t0=t0, t1=t1, up=up
        )
        if tr.cycles != cfg.side:
            # the cycles are the trial's; the toe-off reported is of the studied side
            pass
        for c, cyc in enumerate(cycles, start=1):
            label = tr.name if len(cycles) == 1 else f"{tr.name} cycle {c}"
            off = cyc.toe_off if tr.cycles == cfg.side else None
            out.append(Analysis(tr.name, label, tr.ik, tr.external_loads, cyc.t_start, cyc.t_end, True, off))
    return tuple(out)


def _groups(path: Path, doc: dict, model: dict, cfg: StudyConfig) -> tuple[Group, ...]:
    tables = doc.get("group") or []
    names = [m["name"] for m in model["muscles"]]
    out: list[Group] = []
    owner: dict[str, str] = {}  # model muscle -> the group that takes it
    for k, gt in enumerate(tables, start=1):
        source = gt.get("source")
        label = gt.get("name") or (gt.get("muscles") or ["?"])[0]
        where = f"[[group]] {k} ({label!r})"
        if source not in SOURCES:
            raise InputError(
                f"{path}: {where} source = {source!r}; use one of {', '.join(map(repr, SOURCES))} "
                "(merge: the "
                "model's bundles merged and re-discretised; manifest: attachment areas of a "
                "dataset manifest; "
                "keep: the model's own path)"
            )
        patterns = tuple(gt.get("muscles") or ())
        allowed = {"merge": {"name", "source", "muscles"}, "keep": {"name", "source", "muscles"}}.get(source)
        if allowed is not None:
            extra = sorted(set(gt) - allowed)
            if extra:
                raise InputError(
                    f'{path}: {where}: {", ".join(extra)} apply to source = "manifest" only; a '
                    f"{source} group "
                    "takes name, source and muscles"
                )
        g = Group(index=k, name=str(label), source=source, patterns=patterns)
        if source == "merge":
            if "name" not in gt:
                raise InputError(f'{path}: {where} needs name = "..." (the merged muscle\'s name)')
            if not patterns:
                raise InputError(
                    f'{path}: {where} needs muscles = ["bundle1", "bundle[2-3]", ...] (the bundles)'
                )
            g.members = _match(path, where, patterns, names, str(cfg.model))
        elif source == "keep":
            if not patterns:
                raise InputError(
                    f"{path}: {where} needs muscles = [...] (the model's muscles kept as they are)"
                )
            g.members = _match(path, where, patterns, names, str(cfg.model))
        else:
            _manifest_group(path, where, gt, g, model)
        if source == "merge" and g.name in names and g.name not in g.members:
            raise InputError(
                f"{path}: {where} name = {g.name!r} is a muscle of the model outside the group; "
                "choose another name"
            )
        claimed = g.members if source != "manifest" else tuple(m for v in g.replaces.values() for m in v)
        for m in claimed:
            if m in owner:
                raise InputError(
                    f"{path}: {where} takes {m!r}, which {owner[m]} takes already; a muscle "
                    "belongs to one group"
                )
            owner[m] = where
        out.append(g)
    merged = [g.name for g in out if g.source == "merge"]
    dup = sorted({n for n in merged if merged.count(n) > 1})
    if dup:
        raise InputError(
            f"{path}: two [[group]] tables are named {', '.join(map(repr, dup))}; names must be unique"
        )
    manifests = [g for g in out if g.source == "manifest"]
    if cfg.body_match:
        if len(manifests) != 1 or len(out) != 1 or manifests[0].frames != "manifest":
            raise InputError(
                f'{path}: [study] body_match = true needs exactly one [[group]], of source = "manifest" with '
                'frames = "manifest": its manifest\'s [kinematics] model is the one driven by the trials'
            )
    return tuple(out)


def _match(path: Path, where: str, patterns, names: list[str], owner: str) -> tuple[str, ...]:
    import difflib

    out: list[str] = []
    for p in patterns:
        hits = [n for n in names if fnmatch.fnmatchcase(n, p)]
        if not hits:
            near = difflib.get_close_matches(p, names, n=4, cutoff=0.5)
            hint = f"; near: {', '.join(near)}" if near else ""
            raise InputError(f"{path}: {where} muscles: {p!r} matches no muscle of {owner}{hint}")
        out.extend(h for h in hits if h not in out)
    return tuple(out)


def _manifest_group(path: Path, where: str, gt: dict, g: Group, model: dict) -> None:
    from musdisc.io.manifest import load_manifest as load_dataset

    mp = _file(path, gt, "manifest", where)
    assert mp is not None
    g.manifest = mp
    ds = load_dataset(mp)
    names = [m.name for m in ds.muscles]
    g.members = _match(path, where, g.patterns, names, str(mp)) if g.patterns else tuple(names)
    g.name = str(gt.get("name", mp.stem))
    g.frames = str(gt.get("frames", "manifest"))
    if g.frames not in FRAMES:
        raise InputError(f"{path}: {where} frames = {g.frames!r}; use one of {', '.join(map(repr, FRAMES))}")
    if g.frames == "manifest" and not ds.kinematics:
        raise InputError(
            f'{path}: {where} frames = "manifest" but {mp.name} has no [kinematics] table; give '
            'frames = "ground" '
            'or "body", or a transform or landmarks per body'
        )
    from musdisc.multibody.routing import routing_of, routing_source

    g.routing = routing_of(ds)
    if g.routing == "bone" and g.frames != "manifest":
        if routing_source(ds) == "manifest":
            raise InputError(
                f'{path}: {where}: {mp.name} sets [kinematics] routing = "bone" and the group has frames = '
                f"{g.frames!r}: the study fits the wrap surfaces to the bone meshes in the manifest's own "
                'kinematic model, not on a model its data are mapped onto; use frames = "manifest", or set '
                'routing = "straight" in the manifest (or drop the key) for the chapter\'s straight lines'
            )
        # routed only by default: mapped onto another model, the lines stay the chapter's
        g.routing = "straight"
        g.routing_note = (
            f"{mp.name} has bone meshes and a [kinematics] model, so it is routed around bone by default, "
            f"but this group maps it onto the study's model (frames = {g.frames!r}), where the wrap "
            "surfaces cannot be fitted: the chapter's straight lines"
        )
    if g.routing == "bone" and not ds.meshes:
        raise InputError(
            f'{path}: {where}: {mp.name} sets [kinematics] routing = "bone" but has no bone meshes '
            '([[bodies]] meshes = [...]) to route the lines around; add them, or set routing = "straight"'
        )
    model_bodies = [b["name"] for b in model["bodies"]]
    g.bodies = dict(gt.get("bodies", {}))
    if g.frames != "manifest":
        used = sorted(
            {a.body for m in ds.muscles if m.name in g.members for a in (*m.origins, *m.insertions, *m.vias)}
        )
        for b in used:
            mb = g.bodies.get(b, b)
            if mb not in model_bodies:
                raise InputError(
                    f"{path}: {where} bodies: the manifest's body {b!r} maps onto {mb!r}, which "
                    f"{Path(str(model.get('source', 'the model'))).name} lacks (bodies: "
                    f"{', '.join(model_bodies)}); "
                    f'map it with bodies = {{ {b} = "..." }}'
                )
        for b, x in dict(gt.get("transform", {})).items():
            a = np.asarray(x, float) if all(len(r) == 4 for r in x) else np.zeros((0, 0))
            if (
                a.shape != (4, 4)
                or not np.allclose(a[3], [0, 0, 0, 1])
                or not np.allclose(a[:3, :3] @ a[:3, :3].T, np.eye(3), atol=1e-6)
            ):
                raise InputError(
                    f"{path}: {where} transform.{b} must be a rigid 4 x 4 transform (rotation, "
                    "translation in m, "
                    "last row 0 0 0 1)"
                )
            g.transform[b] = a
        for b, pts in dict(gt.get("landmarks", {})).items():
            missing = [n for n in pts if n not in ds.landmarks]
            if missing:
                raise InputError(
                    f"{path}: {where} landmarks.{b}: {', '.join(missing)} not among the landmarks "
                    f"of {mp.name} "
                    f"({', '.join(sorted(ds.landmarks)) or 'none'})"
                )
            if len(pts) < 3:
                raise InputError(
                    f"{path}: {where} landmarks.{b}: a rigid fit needs at least 3 landmarks, got {len(pts)}"
                )
            short = [n for n, v in pts.items() if len(v) != 3]
            if short:
                raise InputError(
                    f"{path}: {where} landmarks.{b}: {', '.join(short)} must be [x, y, z] in the model "
                    "body's frame (m)"
                )
            g.landmarks[b] = {n: np.asarray(v, float) for n, v in pts.items()}
    elif any(k in gt for k in ("bodies", "transform", "landmarks")):
        raise InputError(
            f"{path}: {where}: bodies, transform and landmarks map the data onto the study model; "
            "with frames = "
            '"manifest" the manifest\'s own [kinematics] link is used'
        )
    model_muscles = [m["name"] for m in model["muscles"]]
    given = dict(gt.get("replaces", {}))
    own = dict(ds.kinematics.get("muscles", {})) if g.frames != "manifest" else {}
    for m, pats in given.items():
        if m not in g.members:
            raise InputError(
                f"{path}: {where} replaces.{m}: not one of the group's muscles ({', '.join(g.members)})"
            )
        g.replaces[m] = _match(
            path, f"{where} replaces.{m}", pats, model_muscles, str(model.get("source", ""))
        )
    for m in g.members:
        if m not in g.replaces and m in own:
            g.replaces[m] = tuple(own[m])
