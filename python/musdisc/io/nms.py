"""Reader of NMSBuilder / ALBA ``.nms`` (MSF) files, and a Dataset built from one.

An ``.nms`` file is XML: ``<MSF><Root>`` holds ``<Node Id Name Type>`` elements nested under
``<Children>``. Each node has a pose, a 4x4 matrix (``<MatrixVector><Matrix>``, the item of the
lowest TimeStamp; else ``<Transform>``; else, as for an empty MatrixVector, the identity),
relative to its parent; the pose in the file's frame is the product of the matrices from the
root down. Nodes read here:

* ``albaVMELandmarkCloud``: its ``albaVMELandmark`` children are the points of the cloud;
* ``albaVMELandmark``: a point, the last column of its pose (also outside clouds);
* ``albaVMESurface``: a surface whose data is a ``.vtk`` file named by
  ``<DataVector><VItem><URL>``, relative to the ``.nms`` file;
* any other node (groups, ...) only carries its pose and name to its children.

NMSBuilder works in millimetres; everything returned is in metres.
"""

from __future__ import annotations

import difflib
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import InputError, MalformedFileError, MissingFileError, UnknownNameError
from musdisc.io.mesh.reader import mesh_volume, read_mesh, transform_mesh
from musdisc.io.paths import is_file, read_bytes
from musdisc.io.units import check_coordinates, units_scale
from musdisc.model import Area, Dataset, Mesh, Muscle

#: ``LC_SET_Ori_<k>_<muscle id>`` / ``LC_SET_Ins_<k>_<muscle id>``: attachment sub-area clouds
ATTACHMENT_CLOUD = re.compile(r"^LC_SET_(Ori|Ins)_(\d+)_(.+)$")


@dataclass(frozen=True)
class NmsCloud:
    """A landmark cloud. points : (n, 3) float64, metres; names : the n landmark names."""

    name: str
    points: np.ndarray
    names: tuple[str, ...]
    group: str
    node_id: str


@dataclass(frozen=True)
class NmsSurface:
    """A surface node. path : its ``.vtk`` file; matrix : (4, 4) pose, translation in metres.

    bounds_m : (6,) float64, metres, the (xmin, xmax, ymin, ymax, zmin, zmax) recorded in the
    ``.nms`` (None if absent; NMSBuilder does not always update it after editing a surface).
    volume_m3 : the SURFACE_MASS tag NMSBuilder stores (the enclosed volume), m^3, or None.
    """

    name: str
    path: Path
    group: str
    node_id: str
    matrix: np.ndarray
    bounds_m: np.ndarray | None = None
    volume_m3: float | None = None


@dataclass
class NmsFile:
    """What :func:`read_nms` found in an ``.nms`` file (all coordinates in metres).

    clouds : cloud name -> NmsCloud.
    landmarks : (3,) positions of every landmark: standalone ones by name, cloud members by
        ``"<cloud>/<landmark>"``, and also by their bare name when no other landmark has it and
        the cloud is not an attachment cloud (``LC_SET_...``, whose members are "1", "2", ...).
    surfaces : surface name -> NmsSurface.
    groups : node name -> path of the groups above it, e.g. "R_Muscles/R_Glut_Max" (for
        landmarks inside clouds the key is ``"<cloud>/<landmark>"`` and the cloud is included).
    """

    path: Path
    units: str
    clouds: dict[str, NmsCloud] = field(default_factory=dict)
    landmarks: dict[str, np.ndarray] = field(default_factory=dict)
    surfaces: dict[str, NmsSurface] = field(default_factory=dict)
    groups: dict[str, str] = field(default_factory=dict)
    #: names of the standalone landmarks (not in a cloud)
    standalone: tuple[str, ...] = ()

    def cloud(self, name: str) -> NmsCloud:
        """The cloud called ``name``; :class:`UnknownNameError` lists near matches."""
        if name not in self.clouds:
            raise UnknownNameError(_unknown(self.path, "landmark cloud", name, self.clouds))
        return self.clouds[name]

    def landmark(self, name: str) -> np.ndarray:
        """(3,) float64, metres: the landmark called ``name`` (or ``"<cloud>/<landmark>"``)."""
        if name not in self.landmarks:
            raise UnknownNameError(_unknown(self.path, "landmark", name, self.landmarks))
        return self.landmarks[name]

    def surface(self, name: str) -> NmsSurface:
        """The surface called ``name``; :class:`UnknownNameError` lists near matches."""
        if name not in self.surfaces:
            raise UnknownNameError(_unknown(self.path, "surface", name, self.surfaces))
        return self.surfaces[name]

    def read_surface(self, name: str, body: str = "") -> Mesh:
        """The surface's mesh in the file's frame, vertices (n, 3) float64, metres."""
        s = self.surface(name)
        mesh = read_mesh(s.path, self.units, name=s.name, body=body)
        return transform_mesh(mesh, s.matrix)


def _unknown(path: Path, what: str, name: str, known: dict) -> str:
    near = difflib.get_close_matches(name, list(known), n=5, cutoff=0.6)
    if near:
        return f"{path} has no {what} {name!r}; did you mean {', '.join(map(repr, near))}?"
    listed = sorted(k for k in known if "/" not in k)
    more = f" and {len(listed) - 30} more" if len(listed) > 30 else ""
    return f"{path} has no {what} {name!r}; it has: {', '.join(listed[:30])}{more}"


def _matrix(node: ET.Element, path: Path) -> np.ndarray:
    """The node's own 4x4 pose (numbers as in the file)."""
    text = None
    items = node.findall("MatrixVector/Matrix")
    if items:

        def stamp(m: ET.Element) -> float:
            try:
                return float(m.get("TimeStamp", "0"))
            except ValueError:
                return 0.0

        text = min(items, key=stamp).text
    elif node.find("Transform") is not None:
        text = node.find("Transform").text  # type: ignore[union-attr]
    if text is None or not text.split():
        return np.eye(4)
    try:
        values = np.array(text.split(), dtype=np.float64)
    except ValueError:
        values = np.zeros(0)
    if values.shape != (16,) or not np.all(np.isfinite(values)):
        raise MalformedFileError(
            f"{path}: node {node.get('Name')!r} (Id {node.get('Id')}): its matrix is not 16 "
            f"finite numbers: {' '.join(text.split())[:120]!r}"
        )
    if np.abs(values).max() > _MAX_MATRIX_ENTRY:  # overflows the poses' products; no body is that far
        raise MalformedFileError(
            f"{path}: node {node.get('Name')!r} (Id {node.get('Id')}): its matrix has an entry of "
            f"{np.abs(values).max():.4g}, beyond the plausible {_MAX_MATRIX_ENTRY:g} (rotations are within "
            "1, positions a few hundred mm); check the coordinates"
        )
    return values.reshape(4, 4)


#: largest plausible entry of a node's pose matrix (file units): 10 km in mm
_MAX_MATRIX_ENTRY = 1e7


def _tag_number(node: ET.Element, tag: str) -> float | None:
    for item in node.findall("Attributes/Item/TItem"):
        if item.get("Name") == tag:
            tc = item.find("TItem/TC")
            try:
                return float(tc.text) if tc is not None and tc.text else None
            except ValueError:
                return None
    return None


def read_nms(path: str | Path, units: str = "mm") -> NmsFile:
    """Read an NMSBuilder ``.nms`` file; coordinates are converted from ``units`` to metres.

    Raises :class:`MissingFileError`, or :class:`MalformedFileError` with the XML line number.
    """
    path = Path(path)
    if not is_file(path, "NMSBuilder file"):
        raise MissingFileError(f"NMSBuilder file {path} does not exist; check the path")
    scale = units_scale(units, str(path))
    data = read_bytes(path, "NMSBuilder file")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        line, col = exc.position
        raise MalformedFileError(
            f"{path}: line {line}, column {col}: not well-formed XML ({exc}); an .nms file "
            "must be the XML that NMSBuilder saves"
        ) from None
    except (LookupError, ValueError) as exc:  # the XML declaration names an unknown or multi-byte encoding
        raise MalformedFileError(
            f"{path}: the XML declaration's encoding cannot be read ({exc}); save the file as UTF-8"
        ) from None
    top = root.find("Root") if root.tag == "MSF" else None
    if top is None:
        raise MalformedFileError(
            f"{path}: the root element is <{root.tag}>, expected <MSF> holding <Root>; is this "
            "an NMSBuilder (.nms/.msf) file?"
        )
    out = NmsFile(path=path, units=units)
    cloud_members: list[tuple[str, str, np.ndarray]] = []  # (cloud, landmark, position)
    standalone: list[str] = []

    def position(pose: np.ndarray) -> np.ndarray:
        return pose[:3, 3] * scale

    def visit(node: ET.Element, parent_pose: np.ndarray, group: tuple[str, ...]) -> None:
        name = node.get("Name", "")
        ntype = node.get("Type", "")
        if node.get("Crypting", "0") not in ("0", ""):
            raise MalformedFileError(
                f"{path}: node {name!r} is encrypted (Crypting={node.get('Crypting')}); save "
                "the file unencrypted in NMSBuilder"
            )
        pose = parent_pose @ _matrix(node, path)
        gpath = "/".join(group)
        children = node.findall("Children/Node")
        if ntype == "albaVMELandmarkCloud":
            names, pts = [], []
            for lm in children:
                if lm.get("Type") != "albaVMELandmark":
                    continue
                lname = lm.get("Name", "")
                p = position(pose @ _matrix(lm, path))
                names.append(lname)
                pts.append(p)
                cloud_members.append((name, lname, p))
                out.groups[f"{name}/{lname}"] = "/".join((*group, name))
            if name in out.clouds:
                raise MalformedFileError(f"{path}: two landmark clouds are called {name!r}")
            cloud = np.array(pts, dtype=np.float64).reshape(-1, 3)
            check_coordinates(cloud, f"{path}: landmark cloud {name!r} (Id {node.get('Id')})", units)
            out.clouds[name] = NmsCloud(
                name=name,
                points=cloud,
                names=tuple(names),
                group=gpath,
                node_id=node.get("Id", ""),
            )
            out.groups[name] = gpath
            children = [c for c in children if c.get("Type") != "albaVMELandmark"]
        elif ntype == "albaVMELandmark":
            out.landmarks[name] = position(pose)
            check_coordinates(out.landmarks[name], f"{path}: landmark {name!r} (Id {node.get('Id')})", units)
            standalone.append(name)
            out.groups[name] = gpath
        elif ntype == "albaVMESurface":
            items = node.findall("DataVector/VItem")
            if not items:
                raise MalformedFileError(f"{path}: surface {name!r} has no <DataVector><VItem>")
            item = items[0]
            url = (item.findtext("URL") or "").strip()
            if not url:
                raise MalformedFileError(f"{path}: surface {name!r} has no <URL> of its data")
            bounds = None
            try:
                b = np.array((item.findtext("Bounds") or "").split(), dtype=np.float64)
                bounds = b * scale if b.shape == (6,) else None
            except ValueError:
                bounds = None
            mass = _tag_number(node, "SURFACE_MASS")
            matrix = pose.copy()
            matrix[:3, 3] *= scale
            out.surfaces[name] = NmsSurface(
                name=name,
                path=path.parent / url,
                group=gpath,
                node_id=node.get("Id", ""),
                matrix=matrix,
                bounds_m=bounds,
                volume_m3=mass * scale**3 if mass is not None else None,
            )
            out.groups[name] = gpath
        else:
            out.groups.setdefault(name, gpath)
        for child in children:
            visit(child, pose, (*group, name))

    root_pose = _matrix(top, path)
    for child in top.findall("Children/Node"):
        visit(child, root_pose, ())
    counts: dict[str, int] = {}
    for _, lname, _ in cloud_members:
        counts[lname] = counts.get(lname, 0) + 1
    for cname, lname, p in cloud_members:
        out.landmarks[f"{cname}/{lname}"] = p
        bare = counts[lname] == 1 and lname not in out.landmarks
        if bare and not ATTACHMENT_CLOUD.match(cname):
            out.landmarks[lname] = p
            out.groups.setdefault(lname, out.groups[f"{cname}/{lname}"])
    out.standalone = tuple(standalone)
    return out


def reference_landmarks(nms: NmsFile, exclude_clouds: frozenset[str] = frozenset()) -> dict:
    """The landmarks to list in a Dataset: those with a bare name (see :class:`NmsFile`), less
    the members of ``exclude_clouds``. Returns name -> (3,) float64, metres.
    """
    out = {}
    for name, p in nms.landmarks.items():
        if "/" in name:
            continue
        cloud = nms.groups.get(name, "").rsplit("/", 1)[-1] if name not in nms.standalone else ""
        if cloud not in exclude_clouds:
            out[name] = p
    return out


def load_nms_dataset(path: str | Path, units: str = "mm") -> Dataset:
    """A Dataset from an ``.nms`` file, by NMSBuilder's naming convention.

    Clouds ``LC_SET_Ori_<k>_<id>`` and ``LC_SET_Ins_<k>_<id>`` become origin and insertion
    sub-areas ``Ori_<k>``/``Ins_<k>`` (ordered by k) of muscle ``<id>`` (e.g. "R_M081_Glut_Max"),
    on bodies "origin" and "insertion". A surface in the same group as a muscle's clouds gives
    its volume_m3 (the fibre length is unknown, so its PCSA stays unavailable). Every surface
    becomes a Mesh (body: the name of its group); landmarks as in :func:`reference_landmarks`.
    """
    nms = read_nms(path, units)
    found: dict[str, dict[str, dict[int, NmsCloud]]] = {}
    for cname, cloud in nms.clouds.items():
        m = ATTACHMENT_CLOUD.match(cname)
        if m:
            kind, k, mid = m.group(1), int(m.group(2)), m.group(3)
            found.setdefault(mid, {"Ori": {}, "Ins": {}})[kind][k] = cloud
    meshes = []
    by_name: dict[str, Mesh] = {}
    for s in nms.surfaces.values():
        mesh = nms.read_surface(s.name, body=s.group.rsplit("/", 1)[-1])
        meshes.append(mesh)
        by_name[s.name] = mesh
    muscles = []
    for mid, sides in found.items():
        if not sides["Ori"] or not sides["Ins"]:
            missing = "origin (LC_SET_Ori_...)" if not sides["Ori"] else "insertion (LC_SET_Ins_)"
            raise InputError(
                f"{nms.path}: muscle {mid!r} has no {missing} cloud; add it in NMSBuilder or "
                "describe the muscle in a manifest (.toml)"
            )

        def areas(kind: str, body: str, clouds: dict[int, NmsCloud]) -> tuple[Area, ...]:
            return tuple(
                Area(
                    name=f"{kind}_{k}",
                    points=c.points,
                    body=body,
                    source=f"{nms.path.name}: {c.name}",
                )
                for k, c in sorted(clouds.items())
            )

        groups = {c.group for side in sides.values() for c in side.values()}
        surfaces = [s for s in nms.surfaces.values() if s.group in groups]
        volume, notes = None, ""
        if len(surfaces) == 1:
            try:
                volume = mesh_volume(by_name[surfaces[0].name])
                notes = f"volume from surface {surfaces[0].name!r}"
            except InputError as exc:
                notes = f"no volume: {exc}"
        elif surfaces:
            notes = "no volume: several surfaces in the group: " + ", ".join(
                s.name for s in surfaces
            )
        muscles.append(
            Muscle(
                name=mid,
                origins=areas("Ori", "origin", sides["Ori"]),
                insertions=areas("Ins", "insertion", sides["Ins"]),
                volume_m3=volume,
                notes=notes,
            )
        )
    if not muscles:
        raise InputError(
            f"{nms.path}: no attachment clouds named LC_SET_Ori_<k>_<muscle> / "
            "LC_SET_Ins_<k>_<muscle>; name the clouds so, or write a manifest (.toml) that "
            "names them"
        )
    return Dataset(
        name=nms.path.stem,
        muscles=tuple(muscles),
        meshes=tuple(meshes),
        landmarks=reference_landmarks(nms),
        source=str(nms.path),
    )
