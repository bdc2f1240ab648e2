"""Reader of OpenSim 4 model files (``.osim``) into a plain, JSON-serialisable model description.

:func:`read_osim` returns a dict made only of ``str``, ``int``, ``float``, ``bool``, ``None``,
lists and dicts (``json.dumps`` works on it), in SI units (metres, radians, kg, kg m^2). The Rust
kinematics engine deserialises exactly this structure; the test oracle `tests/oracles/osim_reference.py` is a
pure-numpy implementation of its kinematics (forward kinematics, path points, muscle lengths),
tested against OpenSim 4.6. OpenSim itself is never used here.

Structure (every list is in the order of the file unless said otherwise)::

    {"name": str, "source": str (the path as given), "gravity": [3],
     "bodies": [{"name", "mass", "com": [3], "inertia": [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]}, ...],
     "coordinates": [{"name", "joint": joint index, "default", "range": [lo, hi],
                      "locked", "clamped", "motion_type": "rotational"|"translational"|"coupled"}],
     "joints": [{"name", "type", "parent": body index, "child": body index,
                 "parent_offset": {"translation": [3], "orientation": [3]},
                 "child_offset": {"translation": [3], "orientation": [3]},
                 "axes": [{"kind": "rotation"|"translation", "axis": [3],
                           "coordinates": [coordinate indices], "function": F}, ...]}],
     "muscles": [{"name", "class", "max_isometric_force", "optimal_fiber_length",
                  "tendon_slack_length", "pennation_angle", "max_contraction_velocity",
                  "properties": {...}, "curves": {...}, "points": [...]}],
     "warnings": [str, ...]}

Defaults
    A property an object omits takes the value of its type's object in the model's
    ``<defaults>`` block, if it has one (as OpenSim registers those objects as its types'
    templates, :func:`apply_model_defaults`), else OpenSim 4.6's built-in default, given below.

Bodies
    Index 0 is ground (``mass`` 0, zero ``com`` and ``inertia``); then the ``<BodySet>`` in
    order. ``inertia`` is about the centre of mass, in the body frame (OpenSim's convention).

Coordinates
    In OpenSim's order: joints in ``<JointSet>`` order; within a CustomJoint in the order of
    their first appearance in rotation1, rotation2, rotation3, translation1, translation2,
    translation3 (OpenSim 4.6 reorders the ``<coordinates>`` list this way); within other
    joints in the ``<coordinates>`` order. Missing properties take OpenSim's defaults
    (``default`` 0, ``range`` [-10, 10], not locked, not clamped). ``motion_type`` follows
    OpenSim 4.6 (``CustomJoint::constructCoordinates``): going through the six axes in order,
    an axis that lists the coordinate with a ``LinearFunction`` of slope +1 or -1 (any intercept;
    a MultiplierFunction does not count, even of a LinearFunction) makes it "rotational"
    (rotation axes) or "translational" (translation axes), the last such axis winning; an axis
    with any other function makes it "coupled" unless a pure axis was found. So gait2392's
    ``pelvis_tx`` (a MultiplierFunction of LinearFunction) is "coupled" and ``knee_angle_r``
    (a pure rotation plus splines on translations) "rotational", as OpenSim says.

Joints
    ``parent``/``child`` are the base bodies of the joint's ``socket_parent_frame`` and
    ``socket_child_frame``. Those sockets name a PhysicalOffsetFrame (usually one of the joint's
    own ``<frames>``, whose ``socket_parent`` is a body path such as ``/bodyset/pelvis``, or
    another offset frame) or a body directly (``/bodyset/femur_r``, ``/ground``); a socket
    naming a body gives the identity offset. An offset frame on another offset frame is
    composed down to its body (its ``orientation`` then comes from the composed rotation).
    ``orientation`` is OpenSim's body-fixed X-Y-Z Euler angle sequence (R = Rx(a) Ry(b) Rz(c)),
    radians. Socket paths are resolved as OpenSim does (absolute, or relative to the component
    holding the socket: ``b1_offset`` from a joint is its own frame, ``..`` from a frame in a
    body's ``<components>`` is the body); failing that, relative to the holder's owner, and
    then as a name naming exactly one frame, so that ``../pelvis`` in a joint's frame (which
    OpenSim 4.6 itself refuses) still means ``/bodyset/pelvis``. Frames may live in a joint's
    ``<frames>``, a body's or the model's ``<components>`` or the ``<ComponentSet>``.

    ``axes`` describe X_FM(q), the transform from the parent offset frame F to the child offset
    frame M (conventions in :mod:`musdisc.multibody.frames`): rotations about the rotation axes
    in list order, body-fixed (each about the axis as carried by the previous rotations), then
    the translation (sum over translation axes of function * axis) expressed in F. Each axis
    applies ``function`` to its coordinate (``coordinates`` has one index, or none for a
    constant axis, whose function is then evaluated at 0). Axis vectors are unit vectors
    (OpenSim normalises them; translation axes too).

    * CustomJoint: exactly 6 axes, rotation1..3 then translation1..3, as in the file (a
      TransformAxis without a function gets OpenSim's LinearFunction(1, 0) of its coordinate, or
      Constant 0 without a coordinate).
    * PinJoint: rotation about Z of the joint frames. SliderJoint: translation along X.
    * BallJoint and GimbalJoint: rotations about X, Y, Z, body-fixed (OpenSim uses Euler
      angles, not quaternions, for Ball and Free joints' coordinates).
    * UniversalJoint: rotations about X then Y, body-fixed.
    * PlanarJoint: rotation about Z, then translations along X and Y (of F).
    * FreeJoint: rotations about X, Y, Z (body-fixed), translations along X, Y, Z of F.
    * WeldJoint: no axes.

    Every non-custom axis has the function Linear(slope=1, intercept=0) of one coordinate, the
    coordinates in the ``<coordinates>`` order. Other joint types (EllipsoidJoint,
    ScapulothoracicJoint, ...) are a :class:`~musdisc.errors.MalformedFileError`.

Functions (inline, F)
    ``{"type": "Constant", "value"}``, ``{"type": "Linear", "slope", "intercept"}``,
    ``{"type": "SimmSpline" | "NaturalCubicSpline" | "PiecewiseLinear", "x": [...], "y": [...]}``,
    ``{"type": "Multiplier", "scale", "function": F}``,
    ``{"type": "Polynomial", "coefficients": [...]}`` with the coefficients in OpenSim's order,
    HIGHEST power first (``PolynomialFunction([1, 2, 3])`` is x^2 + 2x + 3 in OpenSim 4.6).
    OpenSim 4.6 reads a ``NaturalCubicSpline`` element as a SimmSpline (the same
    Forsythe-Malcolm-Moler spline); the type is kept but evaluates identically. Evaluation, end
    conditions and extrapolation: the test oracle `tests/oracles/osim_reference.py`. Any other
    function type in a joint or a path point is a MalformedFileError.

Muscles
    Every force of the ``<ForceSet>`` with a ``GeometryPath`` and muscle parameters
    (Thelen2003Muscle, Millard2012EquilibriumMuscle, ...). The five named parameters take
    OpenSim's Muscle defaults when absent (1000 N, 0.1 m, 0.2 m, 0 rad, 10 optimal fibre lengths
    per second); ``properties`` holds every other scalar child element, as a float when it
    parses as one, else as its text (``"true"``). ``pennation_angle`` is
    ``pennation_angle_at_optimal``. ``curves``: each curve element of the muscle
    (``ActiveForceLengthCurve``, ``ForceVelocityCurve``, ... of a Millard2012EquilibriumMuscle)
    with its scalar properties as given (absent ones take OpenSim's defaults where
    :mod:`musdisc.multibody.muscles` uses them); ``{}`` when it has none.

    ``wraps`` (present when the path has any): its PathWraps in order, each the wrap object
    ``{"name", "type": "WrapCylinder"|"WrapSphere"|"WrapEllipsoid"|"WrapTorus", "body", "offset":
    {"translation", "orientation"} (the object's frame in the body: ``translation`` and
    ``xyz_body_rotation``), "quadrant" (as in the file: "all", "+x", "-y", ...), "active"}`` with
    its dimensions (``radius`` and ``length`` of a cylinder, ``radius`` of a sphere,
    ``dimensions`` of an ellipsoid, ``inner_radius`` and ``outer_radius`` of a torus; OpenSim's
    defaults when absent) and the PathWrap's ``method`` ("hybrid", "midpoint", "axial") and
    ``range`` ([start, end], 1-based path points, -1 for the ends). The Rust core wraps them as
    OpenSim 4.6 does (``"wrapping": "opensim"``, the default) or, for cylinders, along the exact
    shortest path (``"geodesic"``).

    ``other_forces``: the forces that are not muscles with a path (CoordinateActuators, springs,
    ...), ``{"type", "name", "line"}``: paths do not depend on them, the dynamics would. A
    CoordinateActuator, PointActuator or TorqueActuator also has ``"actuator"``: the actuator as
    :func:`musdisc.io.loads.read_actuators` describes a set file's (name, type, enabled,
    optimal_force, min_control, max_control, coordinate or bodies by index, ...; the model's
    ``<defaults>`` apply), except that an unbounded control limit is None; static optimisation
    uses them as OpenSim's AnalyzeTool does the model's force set. The gait pipeline refuses a
    model with other forces (springs, ligaments, CoordinateLimitForces, ...) unless allowed.

    ``couplers``: the enforced CoordinateCouplerConstraints, ``{"name", "dependent": coordinate
    index, "independent": [index], "function", "scale"}``: the dependent coordinate is
    ``scale * function(independent)`` wherever a pose is set, and moment arms about the
    independent coordinate include its share (as OpenSim's ``computeMomentArm``).

    ``points``, in path order: ``{"name", "type": "fixed"|"conditional"|"moving", "body": base
    body index, "frame_offset": {"translation", "orientation"} when the point's
    ``socket_parent_frame`` is an offset frame (the frame in its base body) or null when it is a
    body, "location": [3] in that frame}``. Conditional points add ``"coordinate"`` (index) and
    ``"range"`` ([lo, hi]); the point is on the path when lo - 1e-5 <= q <= hi + 1e-5 (OpenSim's
    tolerance). Moving points add ``"x"``, ``"y"``, ``"z"`` (functions, always present: a
    missing ``x_location`` is OpenSim's default Constant 0, not the ``location`` component) and
    ``"x_coordinate"``, ``"y_coordinate"``, ``"z_coordinate"`` (indices; OpenSim 4.6 requires
    all three sockets, naming the same coordinate). Their location component is the function of
    the coordinate CLAMPED to the coordinate's range; their ``location`` is ignored by OpenSim
    (it sets it to NaN) and is given here as in the file, or zeros. The path length is the sum
    of the distances between consecutive active points in ground.

Warnings and refusals
    A component that changes a muscle path or a coordinate's motion and that musdisc does not
    represent (a path over a wrap object of another type, a constraint other than a coupler of one
    coordinate) is an :class:`~musdisc.errors.UnrepresentedComponentError` naming it, unless
    ``allow_unrepresented=True`` (then a warning, and the model's ``unrepresented`` lists it so
    that outputs can be marked). Components that change no path and no coordinate's motion
    (contact geometry, controllers, probes, other components, prescribed coordinates) are listed in
    ``warnings`` and each emitted as an
    :class:`OpenSimWarning` (``warnings.simplefilter("ignore", OpenSimWarning)`` silences them).
    Markers and display geometry are ignored silently.

Errors
    :class:`~musdisc.errors.MissingFileError` for a missing file;
    :class:`~musdisc.errors.MalformedFileError` naming the file, line, element and name for bad
    XML, an OpenSim 3 file (``OpenSimDocument Version`` < 40000: open it in OpenSim 4 and save
    it again), an unknown joint or function type, a socket naming nothing, bad numbers.

A file that declares UTF-8 but holds Latin-1 bytes (the LHDL model's credits do) is read as
Latin-1.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from musdisc.errors import MalformedFileError, MissingFileError, OpenSimWarning, UnrepresentedComponentError
from musdisc.io._xml import Node, parse_xml, xml_bool
from musdisc.io.loads import ACTUATOR_TYPES, actuator_defaults, actuator_from_node
from musdisc.io.paths import is_file, read_bytes

__all__ = ["FUNCTION_TYPES", "JOINT_TYPES", "read_osim"]



#: XML element -> "type" of the function dict
FUNCTION_TYPES = {
    "Constant": "Constant",
    "LinearFunction": "Linear",
    "SimmSpline": "SimmSpline",
    "NaturalCubicSpline": "NaturalCubicSpline",
    "PiecewiseLinearFunction": "PiecewiseLinear",
    "MultiplierFunction": "Multiplier",
    "PolynomialFunction": "Polynomial",
}

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_R, _T = "rotation", "translation"

#: joint type -> its axes (kind, unit axis) in coordinate order; CustomJoint has its own
JOINT_TYPES: dict[str, list[tuple[str, tuple[float, float, float]]] | None] = {
    "CustomJoint": None,
    "PinJoint": [(_R, _Z)],
    "SliderJoint": [(_T, _X)],
    "WeldJoint": [],
    "BallJoint": [(_R, _X), (_R, _Y), (_R, _Z)],
    "GimbalJoint": [(_R, _X), (_R, _Y), (_R, _Z)],
    "UniversalJoint": [(_R, _X), (_R, _Y)],
    "PlanarJoint": [(_R, _Z), (_T, _X), (_T, _Y)],
    "FreeJoint": [(_R, _X), (_R, _Y), (_R, _Z), (_T, _X), (_T, _Y), (_T, _Z)],
}

_POINT_TYPES = {"PathPoint": "fixed", "ConditionalPathPoint": "conditional", "MovingPathPoint": "moving"}

# OpenSim's defaults
_COORD_RANGE = (-10.0, 10.0)
_MUSCLE_DEFAULTS = {
    "max_isometric_force": ("max_isometric_force", 1000.0),
    "optimal_fiber_length": ("optimal_fiber_length", 0.1),
    "tendon_slack_length": ("tendon_slack_length", 0.2),
    "pennation_angle": ("pennation_angle_at_optimal", 0.0),
    "max_contraction_velocity": ("max_contraction_velocity", 10.0),
}
_GRAVITY = (0.0, -9.80665, 0.0)
_SET_NAMES = {
    "BodySet": "bodyset",
    "JointSet": "jointset",
    "ConstraintSet": "constraintset",
    "ForceSet": "forceset",
    "MarkerSet": "markerset",
    "ContactGeometrySet": "contactgeometryset",
    "ControllerSet": "controllerset",
    "ComponentSet": "componentset",
    "ProbeSet": "probeset",
}
#: the quadrant names OpenSim 4.6 accepts (WrapObject::extendFinalizeFromProperties)
_QUADRANTS = ("all", "ALL", "All", "Unassigned", "-x", "-X", "x", "+x", "X", "+X", "-y", "-Y", "y", "+y",
              "Y", "+Y", "-z", "-Z", "z", "+z", "Z", "+Z")
# Model children that are data, not components, and ignored silently
_SILENT = {"MarkerSet", "credits", "publications", "length_units", "force_units", "gravity",
           "defaults", "assembly_accuracy", "Ground", "BodySet", "JointSet", "ForceSet"}


# --------------------------------------------------------------------------- the reader


class _Reader:
    def __init__(self, path: Path, source: str, allow_unrepresented: bool = False) -> None:
        self.path = path
        self.source = source
        self.allow_unrepresented = allow_unrepresented
        self.warnings: list[str] = []
        self.unrepresented_components: list[str] = []
        self.unknown_wraps: dict[str, str] = {}
        self.other_forces: list[dict] = []
        self.actuator_nodes: list[tuple[dict, Node]] = []
        self.coordinate_names: list[str] = []

    # ---- small helpers
    def err(self, node: Node, what: str) -> MalformedFileError:
        return MalformedFileError(f"{self.path} line {node.line}: {node.describe()}: {what}")

    def floats(self, node: Node, n: int | None = None) -> list[float]:
        try:
            values = [float(t) for t in node.text.split()]
        except ValueError:
            raise self.err(node, f"expected numbers, found {node.text!r}") from None
        if n is not None and len(values) != n:
            raise self.err(node, f"expected {n} numbers, found {len(values)} ({node.text!r})")
        if not all(math.isfinite(v) for v in values):
            raise self.err(node, f"non-finite number in {node.text!r}")
        return values

    def prop_floats(self, node: Node, tag: str, default: list[float] | None, n: int | None = None):
        c = node.child(tag)
        if c is None or not c.text:
            if default is None:
                raise self.err(node, f"has no <{tag}>")
            return list(default)
        return self.floats(c, n)

    def prop_float(self, node: Node, tag: str, default: float | None) -> float:
        return self.prop_floats(node, tag, None if default is None else [default], 1)[0]

    def prop_bool(self, node: Node, tag: str, default: bool) -> bool:
        return xml_bool(self.path, node, tag, default)

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    def unrepresented(self, message: str) -> None:
        """A component that changes a muscle path or a coordinate's motion and that musdisc does
        not represent: an error unless the caller allows it (then a warning, and listed in the
        model's ``unrepresented``)."""
        if not self.allow_unrepresented:
            raise UnrepresentedComponentError(
                f"{self.path}: {message}. musdisc would give wrong numbers for what it affects; "
                "remove the component, or pass --allow-unrepresented (read_osim(..., "
                "allow_unrepresented=True)) to go on with it marked in every output"
            )
        self.unrepresented_components.append(message)
        self.warn(message + " (allowed: results that depend on it are marked)")

    def text_of(self, node: Node, tag: str) -> str:
        c = node.child(tag)
        return (c.text or "").strip() if c is not None else ""

    def read_constraints(self) -> list[dict]:
        """CoordinateCouplerConstraints become couplers (the dependent coordinate = scale x
        function of the independent one); other enforced constraints are not represented."""
        couplers: list[dict] = []
        cs = self.model.child("ConstraintSet")
        for c in cs.objects() if cs is not None else []:
            enforced = self.prop_bool(c, "isEnforced", True)
            if c.child("isDisabled") is not None and self.prop_bool(c, "isDisabled", False):
                enforced = False
            if not enforced:
                continue
            if c.tag != "CoordinateCouplerConstraint":
                self.unrepresented(f"constraint {c.tag} {c.name!r} (line {c.line}) is not represented")
                continue
            dep = self.text_of(c, "dependent_coordinate_name")
            ind = self.text_of(c, "independent_coordinate_names").split()
            for name in [dep, *ind]:
                if name not in self.coordinate_names:
                    raise self.err(
                        c, f"coordinate {name!r} is not a coordinate of the model; fix the coupler's "
                        "dependent_coordinate_name / independent_coordinate_names"
                    )
            fn = c.child("coupled_coordinates_function")
            func = self.inner_function(fn, f"coupler {c.name!r}") if fn is not None else None
            if func is None:
                raise self.err(c, "has no coupled_coordinates_function; give the coupler its function")
            if len(ind) != 1:
                self.unrepresented(
                    f"constraint CoordinateCouplerConstraint {c.name!r} couples {dep!r} to {len(ind)} "
                    "coordinates; only couplers of one coordinate are represented"
                )
                continue
            couplers.append({
                "name": c.name,
                "dependent": self.coordinate_names.index(dep),
                "independent": [self.coordinate_names.index(ind[0])],
                "function": func,
                "scale": self.prop_float(c, "scale_factor", 1.0),
            })
        return couplers

    def read_actuators(self, coordinates: list[dict]) -> None:
        """Adds ``"actuator"`` to the ``other_forces`` entry of each CoordinateActuator,
        PointActuator and TorqueActuator: the actuator as :func:`musdisc.io.loads.read_actuators`
        reads a set file's (the model's ``<defaults>`` apply, as OpenSim registers them), with
        unbounded control limits as None (JSON has no infinity)."""
        stub = {"name": self.model.name, "source": self.source, "bodies": self.bodies,
                "coordinates": coordinates}
        defaults = actuator_defaults(self.path, self.model.child("defaults"))
        for entry, node in self.actuator_nodes:
            a = actuator_from_node(self.path, node, stub, defaults)
            for key in ("min_control", "max_control"):
                if not math.isfinite(a[key]):
                    a[key] = None
            entry["actuator"] = a

    # ---- component paths
    def comp_path(self, node: Node) -> str:
        names: list[str] = []
        n: Node | None = node
        while n is not None and n.tag not in ("Model", "OpenSimDocument"):
            name = n.attrib.get("name") or _SET_NAMES.get(n.tag)
            if name and n.tag != "objects":
                names.append(name)
            n = n.parent
        return "/" + "/".join(reversed(names))

    def resolve(self, text: str, owner: Node, table: dict[str, Any], what: str, where: Node):
        """The entry of ``table`` (absolute component path -> value) a socket path names."""
        text = text.strip()
        if not text:
            raise self.err(where, f"empty socket: it must name a {what}")
        owner_path = self.comp_path(owner)
        if text.startswith("/"):
            candidates = [text]
        else:
            parent = owner_path.rsplit("/", 1)[0]
            # OpenSim resolves relative socket paths from the socket's owner; older files wrote
            # them relative to the owner's owner ('../pelvis' from a joint's offset frame)
            candidates = [owner_path + "/" + text, parent + "/" + text]
        for c in candidates:
            key = _normalise(c)
            if key in table:
                return table[key]
        last = text.rstrip("/").rsplit("/", 1)[-1]
        matches = [v for k, v in table.items() if k.rsplit("/", 1)[-1] == last]
        if len(matches) == 1:
            return matches[0]
        known = ", ".join(sorted(k for k in table)[:12])
        raise self.err(where, f"{text!r} does not name a {what} of the model (known: {known})")

    # ---- functions
    def function(self, node: Node, where: str) -> dict:
        kind = FUNCTION_TYPES.get(node.tag)
        if kind is None:
            raise self.err(
                node,
                f"unsupported function type {node.tag!r} in {where}; supported: "
                + ", ".join(FUNCTION_TYPES),
            )
        if kind == "Constant":
            return {"type": "Constant", "value": self.prop_float(node, "value", 0.0)}
        if kind == "Linear":
            c = self.prop_floats(node, "coefficients", [1.0, 0.0])
            if len(c) != 2:
                raise self.err(node, f"a LinearFunction needs 2 coefficients (slope intercept), found {c}")
            return {"type": "Linear", "slope": c[0], "intercept": c[1]}
        if kind == "Polynomial":
            c = self.prop_floats(node, "coefficients", [1.0])
            if not c:
                raise self.err(node, "a PolynomialFunction needs coefficients")
            return {"type": "Polynomial", "coefficients": c}
        if kind == "Multiplier":
            inner = self.inner_function(node, where, skip=("scale",))
            if inner is None:
                raise self.err(node, f"MultiplierFunction in {where} has no function")
            return {"type": "Multiplier", "scale": self.prop_float(node, "scale", 1.0), "function": inner}
        x = self.prop_floats(node, "x", [])
        y = self.prop_floats(node, "y", [])
        if len(x) != len(y) or len(x) < 2:
            raise self.err(node, f"needs as many x as y values, at least 2; found {len(x)} and {len(y)}")
        if any(b < a for a, b in zip(x, x[1:], strict=False)):
            raise self.err(node, f"x values must be increasing, found {x}")
        return {"type": kind, "x": x, "y": y}

    def inner_function(self, node: Node, where: str, skip: tuple[str, ...] = ()) -> dict | None:
        """The function held by ``node``, or None: the element inside a ``<function>`` wrapper
        (MultiplierFunction), else the first child element not in ``skip`` (a TransformAxis's
        ``<LinearFunction name="function">``, the element inside ``<x_location>``)."""
        wrapper = node.child("function")
        if wrapper is not None:
            return self.function(wrapper.children[0], where) if wrapper.children else None
        for c in node.children:
            if c.tag not in skip:
                return self.function(c, where)
        return None

    # ---- the model
    def read(self, root: Node) -> dict:
        if root.tag == "OpenSimDocument":
            version = root.attrib.get("Version", "")
            try:
                v = int(version)
            except ValueError:
                v = None
            model = root.child("Model")
            if model is None:
                raise self.err(root, "has no <Model>; is this an OpenSim model file?")
        elif root.tag == "Model":
            v, model = None, root
        else:
            raise MalformedFileError(f"{self.path}: root element <{root.tag}> is not an OpenSim model")
        body_set = model.child("BodySet")
        old = model.child("JointSet") is None and body_set is not None and any(
            b.child("Joint") is not None for b in body_set.objects()
        )
        if (v is not None and v < 40000) or old:
            raise MalformedFileError(
                f"{self.path}: this is an OpenSim 3 model (OpenSimDocument Version={v}); musdisc reads "
                "OpenSim 4 models only. Open it in OpenSim 4 and save it again (GUI: File > Open Model, "
                "then File > Save Model As; or python: opensim.Model(old).printToXML(new)), then read "
                "the re-saved file."
            )
        self.model = model
        apply_model_defaults(self.path, model)
        self.bodies_xml = self.collect_bodies()
        self.frames = self.collect_frames()
        joint_set = model.child("JointSet")
        self.joints_xml = joint_set.objects() if joint_set is not None else []
        joints, coordinates = self.read_joints()
        self.coordinate_names = [c["name"] for c in coordinates]
        muscles = self.read_muscles()
        for m in muscles:
            n = len(m["points"])
            for w in m.get("wraps", []):
                lo, hi = w["range"]
                if (lo >= 1 and lo > n) or (hi >= 1 and hi > n) or (lo >= 1 and hi >= 1 and lo > hi):
                    raise MalformedFileError(
                        f"{self.path}: muscle {m['name']!r} wraps over {w['name']!r} with range {lo} {hi}, "
                        f"outside its {n} path points; give 1-based point numbers (or -1 for the ends)"
                    )
        couplers = self.read_constraints()
        self.read_actuators(coordinates)
        self.check_other_components()
        return {
            "name": model.name,
            "source": self.source,
            "gravity": self.prop_floats(model, "gravity", list(_GRAVITY), 3),
            "bodies": self.bodies,
            "coordinates": coordinates,
            "joints": joints,
            "muscles": muscles,
            "couplers": couplers,
            "other_forces": self.other_forces,
            "wrapping": "opensim",
            "warnings": self.warnings,
            "unrepresented": self.unrepresented_components,
        }

    def collect_bodies(self) -> list[Node]:
        ground = self.model.child("Ground")
        self.ground_name = ground.name if ground is not None and ground.name else "ground"
        self.bodies = [{"name": self.ground_name, "mass": 0.0, "com": [0.0] * 3, "inertia": [0.0] * 6}]
        self.wraps: dict[str, dict] = {}
        nodes: list[Node] = []
        body_set = self.model.child("BodySet")
        for b in body_set.objects() if body_set is not None else []:
            if b.tag != "Body":
                raise self.err(b, "unsupported body type (only Body)")
            mass = self.prop_float(b, "mass", None)
            self.bodies.append({
                "name": b.name,
                "mass": mass,
                "com": self.prop_floats(b, "mass_center", [0.0] * 3, 3),
                "inertia": self.prop_floats(b, "inertia", [0.0] * 6, 6),
            })
            nodes.append(b)
            self.read_wraps(b, len(self.bodies) - 1)
        if ground is not None:
            self.read_wraps(ground, 0)
        names = [b["name"] for b in self.bodies]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise MalformedFileError(f"{self.path}: duplicate body names {sorted(dup)}")
        return nodes

    def read_wraps(self, body: Node, index: int) -> None:
        """Every wrap object of ``body`` (WrapCylinder, WrapSphere, WrapEllipsoid, WrapTorus)
        becomes a wrap spec; other wrap objects are remembered as not represented (an error if a
        path wraps over one)."""
        ws = body.child("WrapObjectSet")
        for w in ws.objects() if ws is not None else []:
            qn = w.child("quadrant")
            quadrant = (qn.text or "all").strip() if qn is not None else "all"
            spec: dict = {
                "name": w.name,
                "type": w.tag,
                "body": index,
                "offset": {
                    "translation": self.prop_floats(w, "translation", [0.0] * 3, 3),
                    "orientation": self.prop_floats(w, "xyz_body_rotation", [0.0] * 3, 3),
                },
                "quadrant": "all" if quadrant in ("", "Unassigned") else quadrant,
                "active": self.prop_bool(w, "active", True),
            }
            if w.tag == "WrapCylinder":
                spec["radius"] = self.prop_float(w, "radius", 1.0)
                spec["length"] = self.prop_float(w, "length", 1.0)
            elif w.tag == "WrapSphere":
                spec["radius"] = self.prop_float(w, "radius", 0.05)
            elif w.tag == "WrapEllipsoid":
                spec["dimensions"] = self.prop_floats(w, "dimensions", [0.05] * 3, 3)
            elif w.tag == "WrapTorus":
                spec["inner_radius"] = self.prop_float(w, "inner_radius", 0.01)
                spec["outer_radius"] = self.prop_float(w, "outer_radius", 0.05)
            else:
                self.unknown_wraps[w.name] = f"{w.tag} {w.name!r} on body {body.name!r} (line {w.line})"
                continue
            if quadrant not in _QUADRANTS:
                raise self.err(w, f"quadrant {quadrant!r} is not one of {', '.join(_QUADRANTS)}")
            for key in ("radius", "length", "inner_radius", "outer_radius", "dimensions"):
                values = spec.get(key)
                for v in values if isinstance(values, list) else [] if values is None else [values]:
                    if not v > 0:
                        raise self.err(
                            w, f"{key} {spec[key]} must be positive (metres); fix the wrap object"
                        )
            if w.name in self.wraps:
                raise self.err(w, f"a second wrap object named {w.name!r}; wrap object names must be unique")
            self.wraps[w.name] = spec

    def collect_frames(self) -> dict[str, _Frame]:
        frames: dict[str, _Frame] = {"/" + self.ground_name: _Frame(0, None, None)}
        for i, b in enumerate(self.bodies_xml, start=1):
            frames[f"/bodyset/{b.name}"] = _Frame(i, None, None)
        offsets: list[Node] = []

        def walk(n: Node) -> None:
            for c in n.children:
                if c.tag == "PhysicalOffsetFrame":
                    offsets.append(c)
                walk(c)

        walk(self.model)
        self.offset_nodes = {id(n) for n in offsets}
        for n in offsets:
            frames[self.comp_path(n)] = _Frame(-1, n, None)
        self.frame_table = frames
        return frames

    def frame_in_body(self, frame: _Frame, seen: tuple = ()) -> tuple[int, np.ndarray | None, dict | None]:
        """(base body index, 4x4 transform of the frame in that body, its {"translation",
        "orientation"}); the transform and dict are None for a body itself. For a frame on a body
        the dict holds the file's numbers; for a frame on another offset frame it comes from the
        composed transform."""
        if frame.node is None:
            return frame.body, None, None
        if frame.resolved is not None:
            return frame.resolved
        node = frame.node
        if id(node) in seen:
            raise self.err(node, "offset frames attached to each other in a loop")
        sp = node.child("socket_parent")
        if sp is None:
            raise self.err(node, "has no <socket_parent>")
        parent = self.resolve(sp.text, node, self.frame_table, "frame (body or offset frame)", node)
        body, x_parent, _ = self.frame_in_body(parent, (*seen, id(node)))
        t = self.prop_floats(node, "translation", [0.0] * 3, 3)
        o = self.prop_floats(node, "orientation", [0.0] * 3, 3)
        x = _transform(t, o)
        if x_parent is None:
            offset = {"translation": t, "orientation": o}
        else:
            x = x_parent @ x
            offset = {"translation": [float(v) for v in x[:3, 3]], "orientation": _xyz_angles(x[:3, :3])}
        frame.resolved = (body, x, offset)
        return frame.resolved

    def socket_frame(self, owner: Node, tag: str) -> tuple[int, dict | None]:
        """(base body, offset dict or None) of the frame a socket of ``owner`` names."""
        s = owner.child(tag)
        if s is None:
            raise self.err(owner, f"has no <{tag}>")
        frame = self.resolve(s.text, owner, self.frame_table, "frame (body or offset frame)", s)
        body, _, offset = self.frame_in_body(frame)
        return body, offset

    # ---- joints and coordinates
    def read_joints(self) -> tuple[list[dict], list[dict]]:
        joints: list[dict] = []
        coordinates: list[dict] = []
        self.coord_table: dict[str, int] = {}
        for ji, j in enumerate(self.joints_xml):
            if j.tag not in JOINT_TYPES:
                raise self.err(
                    j,
                    f"unsupported joint type {j.tag!r}; supported: {', '.join(JOINT_TYPES)}",
                )
            parent, xp = self.socket_frame(j, "socket_parent_frame")
            child, xc = self.socket_frame(j, "socket_child_frame")
            if child == 0:
                raise self.err(j, "its child frame is on ground; reversed joints are not supported")
            xml_coords = j.child("coordinates")
            coord_nodes = {c.name: c for c in (xml_coords.children if xml_coords is not None else [])
                           if c.tag == "Coordinate"}
            coord_order = [c.name for c in (xml_coords.children if xml_coords is not None else [])
                           if c.tag == "Coordinate"]
            spec = JOINT_TYPES[j.tag]  # None: a CustomJoint, its axes are in the file
            axes_xml = self.custom_axes(j) if spec is None else []
            if spec is None:
                names: list[str] = []
                for _, _, cn, _ in axes_xml:
                    for n in cn:
                        if n not in names:
                            names.append(n)
                unused = [n for n in coord_order if n not in names]
                if unused:
                    raise self.err(j, f"coordinates {unused} are not used by any TransformAxis")
            else:
                names = coord_order
                if len(names) != len(spec):
                    raise self.err(
                        j, f"a {j.tag} has {len(spec)} coordinates, the file lists {len(names)} ({names})"
                    )
            local: dict[str, int] = {}
            for n in names:
                node = coord_nodes.get(n)
                idx = len(coordinates)
                local[n] = idx
                coordinates.append(self.coordinate(n, ji, node))
                self.coord_table[f"/{_SET_NAMES['JointSet']}/{j.name}/{n}"] = idx
            if spec is None:
                axes = []
                for kind, axis, cn, fn in axes_xml:
                    axes.append({"kind": kind, "axis": axis, "coordinates": [local[n] for n in cn],
                                 "function": fn})
                for n in names:
                    coordinates[local[n]]["motion_type"] = _custom_motion_type(n, axes_xml)
            else:
                axes = []
                for (kind, axis), n in zip(spec, names, strict=True):
                    axes.append({"kind": kind, "axis": list(axis), "coordinates": [local[n]],
                                 "function": {"type": "Linear", "slope": 1.0, "intercept": 0.0}})
                    coordinates[local[n]]["motion_type"] = "rotational" if kind == _R else "translational"
            joints.append({
                "name": j.name, "type": j.tag, "parent": parent, "child": child,
                "parent_offset": _copy_offset(xp), "child_offset": _copy_offset(xc),
                "axes": axes,
            })
        self.check_tree(joints)
        return joints, coordinates

    def check_tree(self, joints: list[dict]) -> None:
        children = [jt["child"] for jt in joints]
        for b in set(children):
            if children.count(b) > 1:
                raise MalformedFileError(
                    f"{self.path}: body {self.bodies[b]['name']!r} is the child of several joints "
                    "(closed loops are not supported)"
                )
        for i, b in enumerate(self.bodies[1:], start=1):
            if i not in children:
                raise MalformedFileError(f"{self.path}: body {b['name']!r} is not the child of any joint")

    def coordinate(self, name: str, joint: int, node: Node | None) -> dict:
        if node is None:
            return {"name": name, "joint": joint, "default": 0.0, "range": list(_COORD_RANGE),
                    "locked": False, "clamped": False, "motion_type": "coupled"}
        rng = self.prop_floats(node, "range", list(_COORD_RANGE), 2)
        if self.prop_bool(node, "prescribed", False):
            self.warn(f"coordinate {name!r} is prescribed in the file; the prescription is not represented")
        pf = node.child("prescribed_function")
        if pf is not None and pf.children:
            self.warn(f"coordinate {name!r} has a prescribed_function; it is not represented")
        return {
            "name": name, "joint": joint,
            "default": self.prop_float(node, "default_value", 0.0),
            "range": rng,
            "locked": self.prop_bool(node, "locked", False),
            "clamped": self.prop_bool(node, "clamped", False),
            "motion_type": "coupled",
        }

    def custom_axes(self, j: Node) -> list[tuple[str, list[float], list[str], dict]]:
        st = j.child("SpatialTransform")
        by_name = {ta.name: ta for ta in (st.children if st is not None else []) if ta.tag == "TransformAxis"}
        out = []
        defaults = [_X, _Y, _Z, _X, _Y, _Z]
        axes_vec = []
        for i, name in enumerate(["rotation1", "rotation2", "rotation3",
                                  "translation1", "translation2", "translation3"]):
            kind = _R if i < 3 else _T
            ta = by_name.get(name)
            if ta is None:
                out.append((kind, list(defaults[i]), [], {"type": "Constant", "value": 0.0}))
                axes_vec.append(np.array(defaults[i]))
                continue
            cn = ta.child("coordinates")
            names = cn.text.split() if cn is not None else []
            axis = self.prop_floats(ta, "axis", list(defaults[i]), 3)
            norm = math.sqrt(sum(a * a for a in axis))
            if norm == 0.0:
                raise self.err(ta, f"of CustomJoint {j.name!r} has a zero axis")
            axis = [a / norm for a in axis]
            where = f"TransformAxis {name!r} of CustomJoint {j.name!r}"
            fn = self.inner_function(ta, where, skip=("coordinates", "axis"))
            if len(names) > 1:
                raise self.err(ta, f"of CustomJoint {j.name!r} lists several coordinates {names}; "
                               "functions of several coordinates are not supported")
            if fn is None:
                fn = ({"type": "Linear", "slope": 1.0, "intercept": 0.0} if names
                      else {"type": "Constant", "value": 0.0})
            out.append((kind, axis, names, fn))
            axes_vec.append(np.array(axis))
        for start in (0, 3):
            a = axes_vec[start:start + 3]
            for p, q in ((0, 1), (0, 2), (1, 2)):
                if np.linalg.norm(np.cross(a[p], a[q])) < 1e-5:
                    raise self.err(j, f"has collinear {'rotation' if start == 0 else 'translation'} axes "
                                   "(OpenSim refuses to load it)")
        return out

    # ---- muscles
    def read_muscles(self) -> list[dict]:
        fs = self.model.child("ForceSet")
        muscles = []
        for f in fs.objects() if fs is not None else []:
            gp = f.child("GeometryPath")
            is_muscle = (
                f.tag.endswith("Muscle") or f.tag.endswith("Muscle_Deprecated")
                or f.child("max_isometric_force") is not None
            )
            if gp is None or not is_muscle:
                # no path of a muscle: kinematics and moment arms do not depend on it; the
                # analyses that would (static optimisation, dynamics) take the actuators and check
                # ``other_forces``
                self.other_forces.append({"type": f.tag, "name": f.name, "line": f.line})
                if f.tag in ACTUATOR_TYPES:
                    self.actuator_nodes.append((self.other_forces[-1], f))
                continue
            muscles.append(self.muscle(f, gp))
        names = [m["name"] for m in muscles]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise MalformedFileError(f"{self.path}: duplicate muscle names {sorted(dup)}")
        return muscles

    def muscle(self, f: Node, gp: Node) -> dict:
        out: dict[str, Any] = {"name": f.name, "class": f.tag}
        used = set()
        for key, (tag, default) in _MUSCLE_DEFAULTS.items():
            out[key] = self.prop_float(f, tag, default)
            used.add(tag)
        props: dict[str, Any] = {}
        curves: dict[str, dict[str, Any]] = {}
        for c in f.children:
            if c.tag.endswith("Curve") and c.tag not in used:
                # a muscle curve element (Millard2012's ActiveForceLengthCurve, ...): its scalar
                # properties; musdisc.multibody.muscles checks and uses them
                curves[c.tag] = {}
                for k in c.children:
                    if k.children or not k.text:
                        continue
                    try:
                        curves[c.tag][k.tag] = float(k.text)
                    except ValueError:
                        curves[c.tag][k.tag] = k.text
                continue
            if c.tag in used or c.children:
                continue
            if not c.text:
                continue
            try:
                props[c.tag] = float(c.text)
            except ValueError:
                props[c.tag] = c.text
        out["properties"] = props
        out["curves"] = curves
        pws = gp.child("PathWrapSet")
        wraps = []
        for w in pws.objects() if pws is not None else []:
            wrap = w.child("wrap_object")
            name = (wrap.text or "").strip() if wrap is not None else ""
            if name in self.unknown_wraps:
                self.unrepresented(
                    f"muscle {f.name!r} wraps over {self.unknown_wraps[name]}, a wrap object musdisc "
                    "does not represent; its path there would be straight"
                )
                continue
            spec = self.wraps.get(name)
            if spec is None:
                known = ", ".join(sorted(self.wraps)[:12]) or "none"
                raise self.err(
                    w, f"wraps over {name!r}, which is no wrap object of the model (known: {known}); "
                    "fix the PathWrap's wrap_object"
                )
            method = (self.text_of(w, "method") or "hybrid").lower()
            if method not in ("hybrid", "midpoint", "axial", "unassigned"):
                raise self.err(w, f"method {method!r}: use hybrid, midpoint or axial")
            rng = w.child("range")
            try:
                lo, hi = ([int(float(x)) for x in rng.text.split()] if rng is not None and rng.text
                          else [-1, -1])
            except ValueError:
                text = rng.text if rng is not None else ""
                raise self.err(w, f"range {text!r}: expected two integers") from None
            method = "hybrid" if method == "unassigned" else method
            wraps.append({**spec, "method": method, "range": [lo, hi]})
        if wraps:
            out["wraps"] = wraps
        pps = gp.child("PathPointSet")
        points = []
        for p in pps.objects() if pps is not None else []:
            pt = self.path_point(f, p)
            if pt is not None:
                points.append(pt)
        if len(points) < 2:
            raise self.err(f, f"muscle {f.name!r} has fewer than 2 path points")
        out["points"] = points
        return out

    def coord_socket(self, p: Node, tag: str) -> int | None:
        s = p.child(tag)
        if s is None or not s.text:
            return None
        return self.resolve(s.text, p, self.coord_table, "coordinate", s)

    def path_point(self, muscle: Node, p: Node) -> dict | None:
        kind = _POINT_TYPES.get(p.tag)
        if kind is None:
            raise self.err(p, f"unsupported path point type {p.tag!r} in muscle {muscle.name!r}; "
                           f"supported: {', '.join(_POINT_TYPES)}")
        body, x = self.socket_frame(p, "socket_parent_frame")
        out: dict[str, Any] = {
            "name": p.name, "type": kind, "body": body,
            "frame_offset": None if x is None else _copy_offset(x),
            "location": self.prop_floats(p, "location", [0.0] * 3, 3),
        }
        if kind == "conditional":
            c = self.coord_socket(p, "socket_coordinate")
            if c is None:
                self.warn(f"conditional path point {p.name!r} of muscle {muscle.name!r} has no coordinate; "
                          "OpenSim never puts it on the path, nor does musdisc")
                return None
            out["coordinate"] = c
            out["range"] = self.prop_floats(p, "range", [0.0, 0.0], 2)
        elif kind == "moving":
            where = f"moving path point {p.name!r} of muscle {muscle.name!r}"
            coords = []
            for axis in "xyz":
                holder = p.child(f"{axis}_location")
                fn = None if holder is None else self.inner_function(holder, where)
                out[axis] = fn if fn is not None else {"type": "Constant", "value": 0.0}
                c = self.coord_socket(p, f"socket_{axis}_coordinate")
                if c is None:
                    raise self.err(p, f"{where} has no <socket_{axis}_coordinate> (OpenSim requires it)")
                coords.append(c)
            if len(set(coords)) > 1:
                raise self.err(p, f"{where}: x, y and z must depend on one coordinate (OpenSim requires it)")
            for axis, c in zip("xyz", coords, strict=True):
                out[f"{axis}_coordinate"] = c
        return out

    # ---- everything else
    def check_other_components(self) -> None:
        for c in self.model.children:
            if c.tag in _SILENT:
                continue
            if c.tag == "ConstraintSet":
                continue  # read_constraints
            if c.tag in ("ContactGeometrySet", "ControllerSet", "ProbeSet", "ComponentSet"):
                what = {"ContactGeometrySet": "contact geometry",
                        "ControllerSet": "controller", "ProbeSet": "probe",
                        "ComponentSet": "component"}[c.tag]
                for o in c.objects():
                    if o.tag == "PhysicalOffsetFrame":
                        continue
                    self.warn(f"{what} {o.tag} {o.name!r} is not represented")
            elif c.tag == "components":
                for o in c.children:
                    if o.tag != "PhysicalOffsetFrame":
                        self.warn(f"component {o.tag} {o.name!r} is not represented")
            elif c.children:
                self.warn(f"model element <{c.tag}> is not represented")
        for b in self.bodies_xml:
            comps = b.child("components")
            for o in comps.children if comps is not None else []:
                if o.tag != "PhysicalOffsetFrame":
                    self.warn(f"component {o.tag} {o.name!r} of body {b.name!r} is not represented")


@dataclass(eq=False)
class _Frame:
    body: int
    node: Node | None
    resolved: tuple[int, np.ndarray | None, dict | None] | None


def _copy_offset(offset: dict | None) -> dict:
    """A fresh offset dict (the identity for None: a socket naming a body itself)."""
    if offset is None:
        return {"translation": [0.0] * 3, "orientation": [0.0] * 3}
    return {"translation": list(offset["translation"]), "orientation": list(offset["orientation"])}


def _custom_motion_type(name: str, axes: list[tuple[str, list[float], list[str], dict]]) -> str:
    """OpenSim 4.6's CustomJoint::constructCoordinates rule (see the module docstring)."""
    mt = None
    for i, (_, _, names, fn) in enumerate(axes):
        if name not in names:
            continue
        if fn["type"] == "Linear" and fn["slope"] in (1.0, -1.0):
            mt = "rotational" if i < 3 else "translational"
        elif mt is None:
            mt = "coupled"
    return mt or "coupled"


def _normalise(path: str) -> str:
    parts: list[str] = []
    for p in path.split("/"):
        if p in ("", "."):
            continue
        if p == "..":
            if parts:
                parts.pop()
            continue
        parts.append(p)
    return "/" + "/".join(parts)


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = c
    r[j, j] = c
    r[i, j] = -s
    r[j, i] = s
    return r


def _transform(t: list[float], o: list[float]) -> np.ndarray:
    x = np.eye(4)
    x[:3, :3] = _rot(0, o[0]) @ _rot(1, o[1]) @ _rot(2, o[2])
    x[:3, 3] = t
    return x


def _xyz_angles(r: np.ndarray) -> list[float]:
    """Body-fixed X-Y-Z angles (a, b, c) with r = Rx(a) Ry(b) Rz(c)."""
    b = math.asin(max(-1.0, min(1.0, r[0, 2])))
    if abs(r[0, 2]) < 1.0 - 1e-12:
        a = math.atan2(-r[1, 2], r[2, 2])
        c = math.atan2(-r[0, 1], r[0, 0])
    else:  # gimbal lock: only a +/- c is defined
        a = math.atan2(r[2, 1], r[1, 1])
        c = 0.0
    return [a, b, c]


#: the most elements a ``<defaults>`` block may add to a model (a guard against a block that
#: would multiply the file's size: real models add a few hundred)
_MAX_DEFAULT_ELEMENTS = 1_000_000


def _copy_node(node: Node, parent: Node) -> tuple[Node, int]:
    """A deep copy of ``node`` under ``parent`` (iterative: no recursion limit) and its size."""
    root = Node(node.tag, dict(node.attrib), node.line, parent)
    root._text = list(node._text)
    count = 1
    stack = [(node, root)]
    while stack:
        src, dst = stack.pop()
        for c in src.children:
            cc = Node(c.tag, dict(c.attrib), c.line, dst)
            cc._text = list(c._text)
            dst.children.append(cc)
            count += 1
            stack.append((c, cc))
    return root, count


def apply_model_defaults(path: Path, model: Node) -> int:
    """Give every object of the model the properties it omits from its type's object in the
    model's ``<defaults>`` block, as OpenSim 4.6 does (``Object::updateDefaultObjectsFromXMLNode``
    registers each ``<defaults>`` object as the template of its type, and an object read from the
    file starts as a copy of its type's template). Without this, an omitted property would take
    OpenSim's built-in default and not the file's (for example ``max_isometric_force`` 1000 N
    instead of the ``<defaults>`` value). ``appliesForce`` is not added where the object says
    ``isDisabled`` (the older spelling, which OpenSim converts). The copies keep the line numbers
    of the ``<defaults>`` block, so an error in one names that line. Changes ``model`` in place
    and returns the number of properties added."""
    block = model.child("defaults")
    if block is None or not block.children:
        return 0
    templates = {t.tag: t for t in block.children}
    targets: list[tuple[Node, Node]] = []
    stack = [c for c in model.children if c is not block]
    while stack:  # the file's own elements only: copies are not templated again
        node = stack.pop()
        template = templates.get(node.tag)
        if template is not None:
            targets.append((node, template))
        stack.extend(node.children)
    added = elements = 0
    for node, template in targets:
        have = {c.tag for c in node.children}
        for prop in template.children:
            if prop.tag in have or (prop.tag == "appliesForce" and "isDisabled" in have):
                continue
            copy, size = _copy_node(prop, node)
            elements += size
            if elements > _MAX_DEFAULT_ELEMENTS:
                raise MalformedFileError(
                    f"{path} line {block.line}: the <defaults> block would add more than "
                    f"{_MAX_DEFAULT_ELEMENTS:,} elements to the model's objects; a real model's "
                    "defaults add a few hundred. Check the <defaults> block."
                )
            node.children.append(copy)
            added += 1
    return added


def read_osim(path: str | Path, *, allow_unrepresented: bool = False) -> dict:
    """Read an OpenSim 4 model file into the plain dict described in this module's docstring.

    Components that are not represented are listed in ``["warnings"]`` and emitted as
    :class:`OpenSimWarning`. Raises MissingFileError or MalformedFileError (file, line, element).
    """
    p = Path(path)
    if not is_file(p, "OpenSim model"):
        raise MissingFileError(f"OpenSim model {p} does not exist; check the path")
    reader = _Reader(p, str(path), allow_unrepresented)
    model = reader.read(parse_xml(read_bytes(p, "OpenSim model"), p))
    for w in model["warnings"]:
        warnings.warn(f"{p}: {w}", OpenSimWarning, stacklevel=2)
    return model
