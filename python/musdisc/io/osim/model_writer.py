"""Writer of a model description (the dict of :func:`musdisc.io.osim.reader.read_osim`) as an OpenSim 4
model file, for models musdisc builds itself (the landmark-built TLEM 2.0 leg of
:mod:`musdisc.multibody.limb`), so that :func:`musdisc.io.osim.writer.write_discretised_osim` can add
discretised muscles to them and OpenSim can read them.

    write_model_osim(tlem2_model().model, "tlem2_leg.osim")

* Bodies: ``<Body>`` with ``mass``, ``mass_center`` and ``inertia`` (about the centre of mass, in
  the body frame, Ixx Iyy Izz Ixy Ixz Iyz). Body 0 is the ground.
* Joints without axes: ``<WeldJoint>``. Joints with axes: ``<CustomJoint>`` whose
  ``SpatialTransform`` holds the rotation axes in order (body-fixed, as musdisc and OpenSim apply
  them), padded to three with axes orthogonal to the given ones and a constant 0, then the
  translation axes (padded likewise with x, y, z). Functions: Linear and Constant (others are a
  ParameterError). Each joint frame is a ``PhysicalOffsetFrame`` of its parent and child body
  (translation, body-fixed X-Y-Z orientation).
* Coordinates: default, range, clamped and locked as given (``motion_type`` follows from the axes).
* Wrap objects (``model["wrap_objects"]``: ``{"name", "body", "offset": {"translation",
  "orientation"}, "radius", "length"}``, the cylinder axis along the offset frame's z): a
  ``<WrapCylinder>`` (quadrant all) in the body's ``<WrapObjectSet>``.
* Muscles: not written (``write_discretised_osim`` adds them); the ``<ForceSet>`` is empty.

Reading the file back with :func:`~musdisc.io.osim.reader.read_osim` gives the same kinematics (tested),
and OpenSim 4.6 loads it (test marked ``opensim``).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from musdisc.errors import ParameterError
from musdisc.io.atomic import write_text

__all__ = ["write_model_osim"]


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(x, dtype=float)))


def _function(parent: ET.Element, f: dict, where: str) -> None:
    t = f.get("type")
    if t == "Linear":
        el = ET.SubElement(parent, "LinearFunction", {"name": "function"})
        ET.SubElement(el, "coefficients").text = _v([f["slope"], f["intercept"]])
    elif t == "Constant":
        el = ET.SubElement(parent, "Constant", {"name": "function"})
        ET.SubElement(el, "value").text = repr(float(f["value"]))
    else:
        raise ParameterError(f"{where}: function type {t!r} cannot be written (Linear or Constant only)")


def _complement(axes: list[np.ndarray]) -> list[np.ndarray]:
    """Unit axes completing ``axes`` (0 to 3 independent unit vectors) to three."""
    out = [a / np.linalg.norm(a) for a in axes]
    for e in np.eye(3):
        if len(out) == 3:
            break
        v = e - sum((e @ a) * a for a in _orthonormal(out))
        if np.linalg.norm(v) > 1e-6:
            out.append(v / np.linalg.norm(v))
    return out


def _orthonormal(axes: list[np.ndarray]) -> list[np.ndarray]:
    basis: list[np.ndarray] = []
    for a in axes:
        v = a - sum((a @ b) * b for b in basis)
        if np.linalg.norm(v) > 1e-9:
            basis.append(v / np.linalg.norm(v))
    return basis


def _offset_frame(parent: ET.Element, name: str, body_path: str, offset: dict) -> None:
    fr = ET.SubElement(parent, "PhysicalOffsetFrame", {"name": name})
    ET.SubElement(fr, "socket_parent").text = body_path
    ET.SubElement(fr, "translation").text = _v(offset.get("translation", [0, 0, 0]))
    ET.SubElement(fr, "orientation").text = _v(offset.get("orientation", [0, 0, 0]))


def _wrap_set(body: ET.Element, wraps: list[dict]) -> None:
    if not wraps:
        return
    wos = ET.SubElement(body, "WrapObjectSet", {"name": "wrapobjectset"})
    objects = ET.SubElement(wos, "objects")
    for w in wraps:
        c = ET.SubElement(objects, "WrapCylinder", {"name": w["name"]})
        ET.SubElement(c, "xyz_body_rotation").text = _v(w["offset"]["orientation"])
        ET.SubElement(c, "translation").text = _v(w["offset"]["translation"])
        ET.SubElement(c, "quadrant").text = "all"
        ET.SubElement(c, "radius").text = repr(float(w["radius"]))
        ET.SubElement(c, "length").text = repr(float(w.get("length", 1.0)))
    ET.SubElement(wos, "groups")


def write_model_osim(model: dict, out: str | Path, notes: str = "") -> Path:
    """Writes ``model`` (bodies, joints, coordinates; see the module docstring) to ``out``
    atomically; returns the path."""
    bodies = model["bodies"]
    coords = model["coordinates"]
    root = ET.Element("OpenSimDocument", {"Version": "40000"})
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(model.get("name", "model"))).strip("_") or "model"
    m = ET.SubElement(root, "Model", {"name": name})
    ET.SubElement(m, "credits").text = (
        f"written by musdisc from {model.get('source', '')}" + (f"; {notes}" if notes else "")
    )
    ET.SubElement(m, "gravity").text = _v(model.get("gravity", [0, -9.80665, 0]))
    ground = ET.SubElement(m, "Ground", {"name": "ground"})
    wraps = model.get("wrap_objects", [])
    _wrap_set(ground, [w for w in wraps if w["body"] == 0])
    bs = ET.SubElement(m, "BodySet", {"name": "bodyset"})
    objects = ET.SubElement(bs, "objects")
    for k, b in enumerate(bodies[1:], start=1):
        el = ET.SubElement(objects, "Body", {"name": b["name"]})
        ET.SubElement(el, "mass").text = repr(float(b["mass"]))
        ET.SubElement(el, "mass_center").text = _v(b["com"])
        ET.SubElement(el, "inertia").text = _v(b.get("inertia", [0.0] * 6))
        _wrap_set(el, [w for w in wraps if w["body"] == k])
    ET.SubElement(bs, "groups")

    def path(i: int) -> str:
        return "/ground" if i == 0 else f"/bodyset/{bodies[i]['name']}"

    js = ET.SubElement(m, "JointSet", {"name": "jointset"})
    objects = ET.SubElement(js, "objects")
    for k, j in enumerate(model["joints"]):
        where = f"{model.get('name', 'model')}: joint {j['name']!r}"
        axes = j.get("axes", [])
        el = ET.SubElement(objects, "CustomJoint" if axes else "WeldJoint", {"name": j["name"]})
        pname, cname = f"{bodies[j['parent']]['name']}_offset_{k}", f"{bodies[j['child']]['name']}_offset_{k}"
        ET.SubElement(el, "socket_parent_frame").text = pname
        ET.SubElement(el, "socket_child_frame").text = cname
        if axes:
            cs = ET.SubElement(el, "coordinates")
            for c in (c for c in coords if c["joint"] == k):
                ce = ET.SubElement(cs, "Coordinate", {"name": c["name"]})
                ET.SubElement(ce, "default_value").text = repr(float(c.get("default", 0.0)))
                ET.SubElement(ce, "range").text = _v(c["range"])
                ET.SubElement(ce, "clamped").text = "true" if c.get("clamped") else "false"
                ET.SubElement(ce, "locked").text = "true" if c.get("locked") else "false"
        frames = ET.SubElement(el, "frames")
        _offset_frame(frames, pname, path(j["parent"]), j["parent_offset"])
        _offset_frame(frames, cname, path(j["child"]), j["child_offset"])
        if axes:
            st = ET.SubElement(el, "SpatialTransform")
            for kind in ("rotation", "translation"):
                given = [a for a in axes if a["kind"] == kind]
                if len(given) > 3:
                    raise ParameterError(f"{where}: more than three {kind} axes")
                vecs = [np.asarray(a["axis"], float) for a in given]
                if len(_orthonormal(vecs)) < len(vecs):
                    raise ParameterError(f"{where}: its {kind} axes are not independent")
                full = vecs + _complement(vecs)[len(vecs) :]
                for i in range(3):
                    ta = ET.SubElement(st, "TransformAxis", {"name": f"{kind}{i + 1}"})
                    if i < len(given):
                        ci = given[i]["coordinates"]
                        ET.SubElement(ta, "coordinates").text = " ".join(coords[c]["name"] for c in ci)
                        ET.SubElement(ta, "axis").text = _v(full[i])
                        _function(ta, given[i]["function"], where)
                    else:
                        ET.SubElement(ta, "coordinates")
                        ET.SubElement(ta, "axis").text = _v(full[i])
                        _function(ta, {"type": "Constant", "value": 0.0}, where)
    fs = ET.SubElement(m, "ForceSet", {"name": "forceset"})
    ET.SubElement(fs, "objects")
    ET.SubElement(fs, "groups")
    ET.indent(root, space="\t")
    text = '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    return write_text(out, text)
