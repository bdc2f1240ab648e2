"""Writer of discretised muscles into an OpenSim 4 model file (``.osim``).

:func:`write_discretised_osim` takes a base model and a list of :class:`DiscretisedMuscle`
(n lines of action of one muscle, each a polyline of L points fixed to model bodies) and writes a
copy of the base model in which every line is a muscle of its own::

    gm = DiscretisedMuscle(
        "gluteus_medius", lines, ("pelvis", "femur_r"), max_isometric_force=2045.0,
        template="glut_med1_r", replaces=("glut_med1_r", "glut_med2_r", "glut_med3_r"))
    write_discretised_osim("LHDL_hip_r_v4.osim", "LHDL_hip_r_gmed.osim", [gm])

How the file is made
    The base file's XML is edited (xml.etree.ElementTree, comments kept); everything not named
    below is written back unchanged: bodies, joints, coordinates, markers, other forces and their
    paths, the ``<OpenSimDocument Version>``. The file is re-indented with tabs and written as
    UTF-8 (a base file that declares UTF-8 but holds Latin-1 bytes, as the LHDL model's credits
    do, is read as Latin-1).

    * Line k (1..n) of a muscle is a deep copy of the ``template`` muscle element (its class and
      every property: optimal fibre length, tendon slack length, pennation, curves, time
      constants...) named ``f"{name}_{k}"``, with ``max_isometric_force`` =
      ``max_isometric_force * shares[k] / n`` and the ``properties`` overrides applied. Without a
      template it is a ``Thelen2003Muscle`` holding only ``max_isometric_force`` and
      ``properties`` (OpenSim's defaults for the rest, e.g. 0.1 m optimal fibre length).
    * Its ``<GeometryPath>`` keeps the template's appearance; the ``<PathPointSet>`` is replaced by
      L fixed ``<PathPoint>`` named ``f"{line}-P{j}"`` (j = 1..L), ``socket_parent_frame``
      ``/bodyset/<body>`` (or ``/ground``), ``location`` the point in that body's frame (written
      with ``repr``, so the numbers round-trip exactly). The template's ``<PathWrapSet>``, its
      conditional and moving points are dropped (a FunctionBasedPath is replaced by a
      GeometryPath); ``wraps`` gives the lines a ``<PathWrapSet>`` of PathWraps (method hybrid,
      whole path) over wrap objects of the base model; without ``wraps`` the lines keep the
      template's PathWraps (their methods, in order, each over the whole line).
    * The lines take the place in the ``<ForceSet>`` of the first muscle they replace (else they
      are appended). The ``replaces`` muscles are removed, and so are references to them:
      in ``<ObjectGroup>`` members they are replaced by the new lines' names; from actuator
      lists (a controller's ``socket_actuators`` with the matching ``ControlFunctions``, a
      probe's ``actuator_names``, ...) they are removed; a component whose single socket named a
      removed muscle is removed. Every removal but the group rename is listed in an
      :class:`OsimWriterWarning` and in the file's note.
    * A comment at the top of ``<Model>`` says that musdisc wrote the file, from which base model,
      what each discretised muscle is, what was removed, and ``notes``.
    * The output is written atomically (:func:`musdisc.io.atomic.write_text`): on any error nothing
      is written and an existing ``out`` is left as it was.

Errors
    :class:`~musdisc.errors.MissingFileError` for a missing base file;
    :class:`~musdisc.errors.MalformedFileError` for a base file that is not OpenSim 4 XML (bad XML,
    no ``<OpenSimDocument Version>`` >= 40000 with a ``<Model>``; an OpenSim 3 model says how to
    convert it); :class:`~musdisc.errors.UnknownNameError` for a template, body or replaced muscle
    the base model lacks (the message lists what it has); :class:`DiscretisedMuscleError` for a
    specification that cannot be written (array shapes, forces, shares, names that clash with the
    base model's forces); :class:`~musdisc.errors.UnitsError` for coordinates far too large for
    metres; :class:`~musdisc.errors.ZeroLengthLineError` for two consecutive points of a line that
    coincide on the same body.
"""

from __future__ import annotations

import copy
import math
import numbers
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import (
    InputError,
    MalformedFileError,
    MissingFileError,
    OsimWriterWarning,
    UnitsError,
    UnknownNameError,
    ZeroLengthLineError,
)
from musdisc.io.atomic import write_text
from musdisc.io.paths import is_file, read_bytes

__all__ = ["DiscretisedMuscle", "DiscretisedMuscleError", "write_discretised_osim"]

#: coordinates beyond this (m) are taken for millimetres
_MAX_COORDINATE_M = 5.0
#: relative tolerance on mean(shares) == 1
_SHARES_TOL = 1e-9
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_XML_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
#: properties that are set by the writer itself, not through ``properties``
_RESERVED = {"max_isometric_force", "GeometryPath", "FunctionBasedPath", "name"}
_PATH_TAGS = ("GeometryPath", "FunctionBasedPath")
_ACTUATOR_LISTS = ("socket_actuators", "actuator_list")


class DiscretisedMuscleError(InputError, ValueError):
    """A discretised muscle that cannot be written as given (shapes, forces, shares, names)."""



@dataclass(frozen=True, eq=False)
class DiscretisedMuscle:
    """n lines of action of one muscle, to be written as n muscles of an OpenSim model.

    ``lines`` (n, L, 3) metres: point j of every line is expressed in the frame of model body
    ``bodies[j]`` (origin body first, insertion body last; ``"ground"`` for the ground). Line k
    (1..n) is named ``f"{name}_{k}"`` and gets ``max_isometric_force * shares[k] / n`` newtons;
    ``shares`` are multiples of the mean (their mean must be 1; default all ones), so the lines'
    forces add up to ``max_isometric_force``. ``template`` names a muscle of the base model whose
    element (class and properties) every line copies, ``properties`` overrides scalar properties
    (``{"optimal_fiber_length": 0.07}``), ``replaces`` names base-model muscles to remove.
    The arrays are copied and made read-only; instances compare (and hash) by identity, as
    arrays have no single truth value.
    """

    name: str
    lines: np.ndarray
    bodies: tuple[str, ...]
    max_isometric_force: float
    shares: np.ndarray | None = None
    template: str | None = None
    properties: dict = field(default_factory=dict)
    replaces: tuple[str, ...] = ()
    #: per-line scalar overrides (n dicts) applied after ``properties``, e.g. fibre and tendon
    #: slack lengths scaled to each line's length
    line_properties: tuple[dict, ...] | None = None
    #: names of wrap objects of the base model every line wraps over (a ``<PathWrapSet>`` of
    #: PathWraps over the whole path, in this order); empty: the template's PathWraps, if any
    wraps: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        what = f"discretised muscle {self.name!r}"
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise DiscretisedMuscleError(
                f"{what}: the name must be a non-empty string of letters, digits, '_', '.' or '-' "
                "(OpenSim component names cannot hold spaces or '/')"
            )
        try:
            lines = np.array(self.lines, dtype=np.float64)
        except (TypeError, ValueError):
            raise DiscretisedMuscleError(f"{what}: lines must be an (n, L, 3) array of numbers") from None
        if lines.ndim != 3 or lines.shape[0] < 1 or lines.shape[1] < 2 or lines.shape[2] != 3:
            raise DiscretisedMuscleError(
                f"{what}: lines must have shape (n, L, 3) with n >= 1 lines of L >= 2 points; got "
                f"{lines.shape}"
            )
        n, n_points, _ = lines.shape
        if not np.all(np.isfinite(lines)):
            k, j = np.argwhere(~np.isfinite(lines).all(axis=2))[0]
            raise DiscretisedMuscleError(
                f"{what}: point {j + 1} of line {k + 1} is not finite: {lines[k, j]}"
            )
        big = float(np.abs(lines).max())
        if big > _MAX_COORDINATE_M:
            raise UnitsError(
                f"{what}: a coordinate of {big:.4g} m; lines must be in metres (divide millimetres by 1000)"
            )
        bodies = (self.bodies,) if isinstance(self.bodies, str) else tuple(self.bodies)
        if len(bodies) != n_points or not all(isinstance(b, str) and b for b in bodies):
            raise DiscretisedMuscleError(
                f"{what}: bodies must name one model body per path point: {n_points} names for lines of "
                f"{n_points} points; got {bodies!r}"
            )
        for j in range(n_points - 1):
            if bodies[j] != bodies[j + 1]:
                continue
            seg = np.linalg.norm(lines[:, j + 1] - lines[:, j], axis=1)
            if np.any(seg == 0.0):
                k = int(np.flatnonzero(seg == 0.0)[0])
                raise ZeroLengthLineError(
                    f"{what}: points {j + 1} and {j + 2} of line {k + 1} coincide on body {bodies[j]!r} "
                    f"({lines[k, j]}); remove one of them"
                )
        f = self.max_isometric_force
        if isinstance(f, bool) or not isinstance(f, numbers.Real) or not math.isfinite(f) or f <= 0:
            raise DiscretisedMuscleError(
                f"{what}: max_isometric_force must be a positive number (N), got {f!r}"
            )
        if self.shares is None:
            shares = np.ones(n)
        else:
            try:
                shares = np.array(self.shares, dtype=np.float64)
            except (TypeError, ValueError):
                raise DiscretisedMuscleError(f"{what}: shares must be {n} numbers") from None
            if shares.shape != (n,):
                raise DiscretisedMuscleError(
                    f"{what}: shares must have shape ({n},), one per line; got {shares.shape}"
                )
            if not np.all(np.isfinite(shares)) or np.any(shares <= 0):
                raise DiscretisedMuscleError(f"{what}: shares must be positive finite numbers; got {shares}")
            if abs(shares.mean() - 1.0) > _SHARES_TOL:
                raise DiscretisedMuscleError(
                    f"{what}: shares are multiples of the mean and must average 1 (got mean "
                    f"{shares.mean():.12g}); pass shares / shares.mean()"
                )
        if self.template is not None and (not isinstance(self.template, str) or not self.template):
            raise DiscretisedMuscleError(
                f"{what}: template must be a muscle name or None; got {self.template!r}"
            )
        wraps = (self.wraps,) if isinstance(self.wraps, str) else tuple(self.wraps)
        if not all(isinstance(w, str) and w for w in wraps):
            raise DiscretisedMuscleError(f"{what}: wraps must be wrap-object names; got {wraps!r}")
        object.__setattr__(self, "wraps", wraps)
        replaces = (self.replaces,) if isinstance(self.replaces, str) else tuple(self.replaces)
        if not all(isinstance(r, str) and r for r in replaces):
            raise DiscretisedMuscleError(f"{what}: replaces must be muscle names; got {replaces!r}")
        if len(set(replaces)) != len(replaces):
            raise DiscretisedMuscleError(f"{what}: replaces names a muscle twice: {replaces!r}")
        props = dict(self.properties)
        for key, value in props.items():
            if not isinstance(key, str) or not _XML_NAME_RE.match(key) or key in _RESERVED:
                hint = " (use the max_isometric_force field)" if key == "max_isometric_force" else ""
                raise DiscretisedMuscleError(f"{what}: {key!r} cannot be set through properties{hint}")
            _format_value(value, f"{what}: property {key!r}")
        lines.setflags(write=False)
        shares.setflags(write=False)
        object.__setattr__(self, "lines", lines)
        object.__setattr__(self, "bodies", bodies)
        object.__setattr__(self, "shares", shares)
        object.__setattr__(self, "replaces", replaces)
        object.__setattr__(self, "properties", props)

    @property
    def n(self) -> int:
        """Number of lines."""
        return int(self.lines.shape[0])

    @property
    def line_names(self) -> list[str]:
        return [f"{self.name}_{k}" for k in range(1, self.n + 1)]

    @property
    def line_forces(self) -> np.ndarray:
        """(n,) N: the max isometric force of each line."""
        return self.max_isometric_force * np.asarray(self.shares) / self.n


def _format_value(value, where: str) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        if not math.isfinite(v):
            raise DiscretisedMuscleError(f"{where}: not a finite number ({value!r})")
        return repr(v)
    if isinstance(value, str):
        return value
    raise DiscretisedMuscleError(
        f"{where}: a property value must be a number, a bool or a string; got {value!r}"
    )


def _num(x: float) -> str:
    return repr(float(x))


# --------------------------------------------------------------------------- reading the base file


def _parse(path: Path) -> ET.Element:
    data = read_bytes(path, "OpenSim model")
    head = data[:200].decode("ascii", errors="replace")
    m = re.search(r"""encoding\s*=\s*["']([A-Za-z0-9_.-]+)["']""", head)
    declared = m.group(1) if m else "utf-8"
    try:
        text = data.decode(declared)
    except (UnicodeDecodeError, LookupError):
        # declared UTF-8 but holds Latin-1 bytes (accented names in credits): read as Latin-1
        text = data.decode("latin-1")
    # the declaration would contradict the decoded text; it is written back as UTF-8
    text = re.sub(r"^\ufeff?\s*<\?xml[^>]*\?>", "", text, count=1)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        parser.feed(text)
        root = parser.close()
    except ET.ParseError as e:
        # the declaration was cut from line 1 without its newline: line numbers are the file's
        raise MalformedFileError(
            f"{path} line {e.position[0]}: not well-formed XML ({e}); is this an OpenSim .osim file?"
        ) from None
    return root


def _check_opensim4(root: ET.Element, path: Path) -> ET.Element:
    if root.tag != "OpenSimDocument":
        raise MalformedFileError(
            f"{path}: root element <{root.tag}> is not <OpenSimDocument>; not an OpenSim 4 model file"
        )
    model = root.find("Model")
    if model is None:
        raise MalformedFileError(f"{path}: <OpenSimDocument> has no <Model>; is this an OpenSim model file?")
    version = root.get("Version", "")
    try:
        v = int(version)
    except ValueError:
        raise MalformedFileError(
            f"{path}: <OpenSimDocument> has no valid Version attribute ({version!r}); cannot tell whether "
            "this is an OpenSim 4 model"
        ) from None
    old = model.find("JointSet") is None and any(
        b.find("Joint") is not None for b in model.findall("BodySet/objects/Body")
    )
    if v < 40000 or old:
        raise MalformedFileError(
            f"{path}: this is an OpenSim 3 model (OpenSimDocument Version={v}); musdisc writes into "
            "OpenSim 4 models only. Open it in OpenSim 4 and save it again (GUI: File > Open Model, then "
            "File > Save Model As; or python: opensim.Model(old).printToXML(new)), then use the re-saved "
            "file."
        )
    return model


def _elements(parent: ET.Element | None) -> list[ET.Element]:
    """Child elements (not comments)."""
    return [] if parent is None else [c for c in parent if isinstance(c.tag, str)]


def _is_muscle(el: ET.Element) -> bool:
    has_path = any(el.find(t) is not None for t in _PATH_TAGS)
    return has_path and (
        el.tag.endswith("Muscle")
        or el.tag.endswith("Muscle_Deprecated")
        or el.find("max_isometric_force") is not None
    )


def _listing(names: Sequence[str]) -> str:
    return ", ".join(names) if names else "(none)"


# --------------------------------------------------------------------------- building the lines


def _set_scalar(el: ET.Element, tag: str, text: str, where: str) -> None:
    c = el.find(tag)
    if c is None:
        c = ET.SubElement(el, tag)
    elif _elements(c):
        raise DiscretisedMuscleError(
            f"{where}: property {tag!r} of the template is not a scalar (it holds <{_elements(c)[0].tag}>); "
            "it cannot be overridden by a value"
        )
    c.text = text


def _path_points(line_name: str, points: np.ndarray, frames: Sequence[str]) -> ET.Element:
    pps = ET.Element("PathPointSet")
    objects = ET.SubElement(pps, "objects")
    for j, (p, frame) in enumerate(zip(points, frames, strict=True), start=1):
        pp = ET.SubElement(objects, "PathPoint", {"name": f"{line_name}-P{j}"})
        ET.SubElement(pp, "socket_parent_frame").text = frame
        ET.SubElement(pp, "location").text = " ".join(_num(x) for x in p)
    ET.SubElement(pps, "groups")
    return pps


def _line_elements(spec: DiscretisedMuscle, template: ET.Element | None, frames: Sequence[str]) -> list:
    where = f"discretised muscle {spec.name!r}"
    out = []
    for k, (line_name, force) in enumerate(zip(spec.line_names, spec.line_forces, strict=True)):
        if template is None:
            el = ET.Element("Thelen2003Muscle", {"name": line_name})
            ET.SubElement(el, "GeometryPath", {"name": "path"})
        else:
            el = copy.deepcopy(template)
            el.set("name", line_name)
        _set_scalar(el, "max_isometric_force", _num(force), where)
        for key, value in spec.properties.items():
            _set_scalar(el, key, _format_value(value, where), where)
        if spec.line_properties is not None:
            for key, value in spec.line_properties[k].items():
                _set_scalar(el, key, _format_value(value, where), where)
        path = el.find("GeometryPath")
        if path is None:  # a FunctionBasedPath: replaced by a geometry path in the same place
            old = next(c for c in el if c.tag in _PATH_TAGS)
            i = list(el).index(old)
            el.remove(old)
            path = ET.Element("GeometryPath", {"name": old.get("name", "path")})
            el.insert(i, path)
        children = list(path)
        old_points = path.find("PathPointSet")
        template_wraps = path.find("PathWrapSet")
        i = children.index(old_points) if old_points is not None else 0
        points = _path_points(line_name, spec.lines[k], frames)
        path.insert(i, points)
        for j, c in enumerate(children):
            if c.tag in ("PathWrapSet", "PathPointSet"):
                path.remove(c)
                if c.tag == "PathWrapSet" and j > 0 and children[j - 1].tag is ET.Comment:
                    path.remove(children[j - 1])  # the wrap set's description
        if not spec.wraps and template_wraps is not None and len(template_wraps.findall("./objects/*")):
            # the line wraps over what the template muscle wraps over, in its order; a range of
            # the template's points has no meaning on the line's points: the whole line
            pws = copy.deepcopy(template_wraps)
            for pw in pws.findall("./objects/PathWrap"):
                rng = pw.find("range")
                if rng is not None:
                    rng.text = "-1 -1"
            path.insert(list(path).index(points) + 1, pws)
        elif spec.wraps:
            pws = ET.Element("PathWrapSet")
            wobjects = ET.SubElement(pws, "objects")
            for w in spec.wraps:
                pw = ET.SubElement(wobjects, "PathWrap", {"name": f"{line_name}-{w}"})
                ET.SubElement(pw, "wrap_object").text = w
                ET.SubElement(pw, "method").text = "hybrid"
                ET.SubElement(pw, "range").text = "-1 -1"
            ET.SubElement(pws, "groups")
            path.insert(list(path).index(points) + 1, pws)
        out.append(el)
    return out


# --------------------------------------------------------------------------- references


def _referenced(token: str, removed: dict[str, str]) -> str | None:
    """The removed muscle a socket path or name token refers to, or None."""
    parts = token.strip().rstrip("/").split("/")
    if parts[-1] not in removed:
        return None
    if len(parts) == 1 or parts[-2] in ("forceset", ".."):
        return parts[-1]
    return None


def _component_name(el: ET.Element) -> str:
    return f"{el.tag} {el.get('name')!r}" if el.get("name") else el.tag


def _fix_references(
    model: ET.Element, removed: dict[str, str], new_names: dict[str, list[str]]
) -> tuple[list[str], list[str]]:
    """Rewrites references to removed muscles; returns (group renames, removals) descriptions."""
    parents = {c: p for p in model.iter() for c in p}
    renamed: list[str] = []
    dropped: list[str] = []
    doomed: list[tuple[ET.Element, str]] = []

    def owner(el: ET.Element) -> ET.Element:
        """The component holding ``el``: the closest ancestor that is a child of a set's
        <objects> or of <components>."""
        c = el
        while c in parents:
            p = parents[c]
            if p.tag in ("objects", "components") and c is not el:
                return c
            c = p
        return el

    for el in list(model.iter()):
        if not isinstance(el.tag, str) or el.text is None or _elements(el):
            continue
        tokens = el.text.split()
        hits = [_referenced(t, removed) for t in tokens]
        if not any(hits):
            continue
        comp = owner(el)
        if el.tag == "members" and parents.get(el) is not None and parents[el].tag == "ObjectGroup":
            out: list[str] = []
            for t, h in zip(tokens, hits, strict=True):
                for name in new_names[removed[h]] if h else [t]:
                    if name not in out:
                        out.append(name)
            el.text = " ".join(out)
            renamed.append(
                f"group {parents[el].get('name')!r}: {', '.join(sorted({h for h in hits if h}))} "
                f"-> the lines of {', '.join(sorted({removed[h] for h in hits if h}))}"
            )
            continue
        gone = [h for h in hits if h]
        keep = [t for t, h in zip(tokens, hits, strict=True) if not h]
        if el.tag in _ACTUATOR_LISTS:
            functions = comp.find("FunctionSet[@name='ControlFunctions']/objects")
            fns = _elements(functions)
            if functions is not None and len(fns) == len(tokens):
                for fn, h in zip(fns, hits, strict=True):
                    if h:
                        functions.remove(fn)
        if el.tag.startswith("socket_") and not keep and comp is not el:
            doomed.append((comp, f"{_component_name(comp)} (its <{el.tag}> named {', '.join(gone)})"))
            continue
        el.text = " ".join(keep)
        dropped.append(f"{', '.join(gone)} from <{el.tag}> of {_component_name(comp)}")
    for comp, what in doomed:
        p = parents.get(comp)
        if p is not None and comp in list(p):
            p.remove(comp)
            dropped.append(f"removed {what}")
    return renamed, dropped


# --------------------------------------------------------------------------- the writer


def _comment_text(text: str) -> str:
    text = text.replace("--", "- -")
    return text + " " if text.endswith("-") else text


def write_discretised_osim(
    base: str | Path,
    out: str | Path,
    muscles: Sequence[DiscretisedMuscle],
    *,
    model_name: str | None = None,
    notes: str = "",
) -> Path:
    """Write ``base`` with every DiscretisedMuscle's lines as muscles to ``out``; returns ``out``.

    See the module docstring for what is copied, replaced and removed, and for the errors.
    """
    import musdisc

    base = Path(base)
    out = Path(out)
    if not is_file(base, "OpenSim model"):
        raise MissingFileError(f"OpenSim model {base} does not exist; check the path")
    muscles = list(muscles)
    if model_name is not None and (not isinstance(model_name, str) or not model_name.strip()):
        raise DiscretisedMuscleError(f"model_name must be a non-empty string, got {model_name!r}")
    for s in muscles:
        if not isinstance(s, DiscretisedMuscle):
            raise DiscretisedMuscleError(f"expected DiscretisedMuscle objects, got {type(s).__name__}")
    root = _parse(base)
    model = _check_opensim4(root, base)

    ground = model.find("Ground")
    ground_name = ground.get("name", "ground") if ground is not None else "ground"
    body_names = [b.get("name", "") for b in _elements(model.find("BodySet/objects"))]
    frames = {ground_name: f"/{ground_name}"} | {b: f"/bodyset/{b}" for b in body_names}
    wrap_names = {
        w.get("name", "")
        for w in model.iter()
        if isinstance(w.tag, str) and w.tag.startswith("Wrap") and w.get("name")
    }

    force_set = model.find("ForceSet")
    if force_set is None:
        force_set = ET.SubElement(model, "ForceSet", {"name": "forceset"})
    objects = force_set.find("objects")
    if objects is None:
        objects = ET.Element("objects")
        force_set.insert(0, objects)
        if force_set.find("groups") is None:
            ET.SubElement(force_set, "groups")
    forces = _elements(objects)
    muscle_els = {f.get("name", ""): f for f in forces if _is_muscle(f)}
    muscle_names = list(muscle_els)

    # ---- check every name before changing anything
    removed: dict[str, str] = {}
    for s in muscles:
        where = f"discretised muscle {s.name!r}"
        if s.template is not None and s.template not in muscle_els:
            raise UnknownNameError(
                f"{where}: the template {s.template!r} is not a muscle of {base}; it has: "
                f"{_listing(muscle_names)}"
            )
        for b in s.bodies:
            if b not in frames:
                raise UnknownNameError(
                    f"{where}: body {b!r} is not a body of {base}; it has: "
                    f"{_listing([ground_name, *body_names])}"
                )
        for w in s.wraps:
            if w not in wrap_names:
                raise UnknownNameError(
                    f"{where}: the wrap object {w!r} is not on any body of {base}; it has: "
                    f"{_listing(sorted(wrap_names)) if wrap_names else 'none'}"
                )
        for r in s.replaces:
            if r not in muscle_els:
                raise UnknownNameError(
                    f"{where}: the muscle to replace {r!r} is not a muscle of {base}; it has: "
                    f"{_listing(muscle_names)}"
                )
            if r in removed:
                raise DiscretisedMuscleError(
                    f"muscle {r!r} of {base} is replaced by both {removed[r]!r} and {s.name!r}"
                )
            removed[r] = s.name
    kept_names = {f.get("name", "") for f in forces if f.get("name", "") not in removed}
    seen: dict[str, str] = {}
    for s in muscles:
        for line in s.line_names:
            if line in seen:
                raise DiscretisedMuscleError(
                    f"line name {line!r} is produced by both discretised muscles {seen[line]!r} and "
                    f"{s.name!r}; give them different names"
                )
            if line in kept_names:
                raise DiscretisedMuscleError(
                    f"line {line!r} of discretised muscle {s.name!r} would clash with the force {line!r} of "
                    f"{base}; rename the muscle or add {line!r} to its replaces"
                )
            seen[line] = s.name

    # ---- the new elements, before anything is removed (a template may be a replaced muscle)
    new_elements = {
        s.name: _line_elements(
            s, None if s.template is None else muscle_els[s.template], [frames[b] for b in s.bodies]
        )
        for s in muscles
    }
    new_names = {s.name: s.line_names for s in muscles}

    # ---- the ForceSet: lines where their first replaced muscle was, else at the end
    placed: set[str] = set()
    children = list(objects)
    for c in children:
        objects.remove(c)
    for c in children:
        name = c.get("name", "") if isinstance(c.tag, str) else None
        if name in removed:
            owner = removed[name]
            if owner not in placed:
                objects.extend(new_elements[owner])
                placed.add(owner)
            continue
        objects.append(c)
    for s in muscles:
        if s.name not in placed:
            objects.extend(new_elements[s.name])

    renamed, dropped = _fix_references(model, removed, new_names)
    if dropped:
        warnings.warn(
            f"{base}: references to replaced muscles were removed: {'; '.join(dropped)}",
            OsimWriterWarning,
            stacklevel=2,
        )

    base_name = model.get("name", "")
    if model_name is not None:
        model.set("name", model_name)

    # ---- the note
    parts = [
        f"Written by musdisc {musdisc.__version__} (musdisc.io.osim.writer.write_discretised_osim) from the "
        f"OpenSim model {str(base)!r} (model {base_name!r})."
    ]
    for s in muscles:
        tmpl = f"copies of {s.template}" if s.template else "Thelen2003Muscle"
        rep = f", replacing {', '.join(s.replaces)}" if s.replaces else ""
        parts.append(
            f"{s.name}: {s.n} line(s) {s.line_names[0]}..{s.line_names[-1]} ({tmpl}; "
            f"{s.lines.shape[1]} fixed points on {', '.join(s.bodies)}; max isometric force "
            f"{s.max_isometric_force:.6g} N in total){rep}."
        )
    if renamed:
        parts.append("Groups updated: " + "; ".join(renamed) + ".")
    if dropped:
        parts.append("References removed: " + "; ".join(dropped) + ".")
    if notes:
        parts.append(str(notes))
    model.insert(0, ET.Comment(_comment_text(" " + " ".join(parts) + " ")))

    ET.indent(root, space="\t")
    text = '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    return write_text(out, text)
