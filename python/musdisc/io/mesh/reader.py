"""Surface meshes: reading (VTK legacy/XML, STL, OBJ, PLY), units, closedness and volume.

Every reader returns a :class:`musdisc.model.Mesh` with vertices : (n, 3) float64, metres and
faces : (m, 3) int64 (triangles), converted from the units the caller declares.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from musdisc.errors import InputError, MalformedFileError, MissingFileError
from musdisc.io.mesh.vtk_legacy import read_legacy_vtk
from musdisc.io.mesh.vtk_xml import read_vtp
from musdisc.io.paths import is_file
from musdisc.io.units import check_units, units_scale
from musdisc.model import Mesh

#: file suffixes read through trimesh
TRIMESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
#: every mesh suffix :func:`read_mesh` knows
MESH_SUFFIXES = (".vtk", ".vtp", *TRIMESH_SUFFIXES)

__all__ = [
    "MESH_SUFFIXES",
    "check_units",
    "edge_defects",
    "mesh_volume",
    "read_mesh",
    "read_mesh_arrays",
    "sample_surface",
    "transform_mesh",
]


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    from musdisc.io.paths import note_read

    note_read(path, "mesh file")  # an input of the run (musdisc.io.run_output.check_outputs)
    try:
        tm = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds of errors for broken files
        raise MalformedFileError(
            f"{path}: cannot be read as a {path.suffix[1:].upper()} mesh ({type(exc).__name__}: "
            f"{exc})"
        ) from None
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise MalformedFileError(f"{path}: holds no triangle mesh (empty or only points/lines)")
    # merge vertices split only by texture coordinates or normals (OBJ), so edges are shared
    tm.merge_vertices(merge_tex=True, merge_norm=True)
    return np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64)


def read_mesh_arrays(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file as it is: vertices (n, 3) float64 in the file's units, faces (m, 3) int64.

    Dispatches on the suffix: ``.vtk`` legacy VTK PolyData, ``.vtp`` VTK XML PolyData,
    ``.stl``/``.obj``/``.ply``/``.off`` through trimesh.
    """
    path = Path(path)
    if not is_file(path, "mesh file"):
        raise MissingFileError(f"mesh file {path} does not exist; check the path")
    suffix = path.suffix.lower()
    if suffix == ".vtk":
        v, f = read_legacy_vtk(path)
    elif suffix == ".vtp":
        v, f = read_vtp(path)
    elif suffix in TRIMESH_SUFFIXES:
        v, f = _read_trimesh(path)
    else:
        raise InputError(
            f"{path}: unknown mesh format {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}"
        )
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise MalformedFileError(f"{path}: vertex {bad} has a NaN or infinite coordinate")
    return v, f


def read_mesh(
    path: str | Path,
    units: str,
    *,
    name: str | None = None,
    body: str = "",
    check: bool = True,
) -> Mesh:
    """Read a mesh file and convert its vertices to metres.

    units : the file's length units, "mm" or "m" (required: nothing is guessed).
    name : the mesh's name (default: the file name without suffix); body : the body it is fixed to.
    check : reject implausible sizes (:func:`check_units`: bounding-box diagonal > 3 m or < 1 mm).
    Returns a Mesh with vertices : (n, 3) float64, metres, faces : (m, 3) int64.
    """
    path = Path(path)
    scale = units_scale(units, str(path))
    v, f = read_mesh_arrays(path)
    vertices = v * scale
    if check:
        check_units(vertices, str(path), units)
    return Mesh(
        name=name if name is not None else path.stem,
        vertices=vertices,
        faces=f,
        body=body,
        source=str(path),
    )


def transform_mesh(mesh: Mesh, matrix: np.ndarray) -> Mesh:
    """The mesh moved by a 4x4 homogeneous matrix (translation in metres, like the vertices)."""
    m = np.asarray(matrix, dtype=np.float64)
    if np.allclose(m, np.eye(4)):
        return mesh
    v = mesh.vertices @ m[:3, :3].T + m[:3, 3]
    return Mesh(name=mesh.name, vertices=v, faces=mesh.faces, body=mesh.body, source=mesh.source)


def edge_defects(faces: np.ndarray) -> tuple[int, int]:
    """Count the edges that keep a triangle mesh from bounding a volume.

    faces : (m, 3) int.
    Returns (open, misoriented): ``open`` edges are used by an odd number of faces (boundary of a
    hole, the usual case being one face); ``misoriented`` edges are used by an even number of
    faces but not as often in each direction (neighbouring faces with opposite orientations).
    A closed manifold mesh has every edge shared by exactly two faces, in opposite directions;
    an edge shared by four faces (two sheets touching along an edge, as in some LHDL surfaces)
    is accepted when its directions balance.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    lo = directed.min(axis=1)
    hi = directed.max(axis=1)
    sign = np.where(directed[:, 0] < directed[:, 1], 1, -1)
    keys = lo * (int(f.max(initial=0)) + 1) + hi
    uniq, inv, count = np.unique(keys, return_inverse=True, return_counts=True)
    balance = np.zeros(len(uniq), dtype=np.int64)
    np.add.at(balance, inv, sign)
    odd = count % 2 == 1
    return int(odd.sum()), int(((~odd) & (balance != 0)).sum())


def mesh_volume(mesh: Mesh) -> float:
    """Volume enclosed by a closed triangle mesh, m^3 (divergence theorem).

    V = |sum over faces of v0 . (v1 x v2)| / 6, with the vertices in metres. The absolute value
    is taken, so the result does not depend on whether the faces are oriented outwards or
    inwards; they must however be oriented consistently, and the mesh must be closed.
    Raises :class:`InputError` naming the mesh's file and the number of open (or inconsistently
    oriented) edges when it is not closed (see :func:`edge_defects`).
    """
    where = mesh.source or mesh.name
    f = np.asarray(mesh.faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"{where}: the mesh has no triangles, so it encloses no volume")
    n_open, n_misoriented = edge_defects(f)
    if n_open:
        raise InputError(
            f"{where}: the mesh is not closed: {n_open} open edges (edges not shared by two "
            "faces); its volume is undefined. Close the holes (e.g. MeshLab 'Close Holes') or "
            "give the muscle volume directly (volume_cm3)"
        )
    if n_misoriented:
        raise InputError(
            f"{where}: the mesh's faces are not consistently oriented ({n_misoriented} edges "
            "join faces of opposite orientation); its volume is undefined. Re-orient the faces "
            "(e.g. trimesh.repair.fix_normals, MeshLab 'Re-Orient all faces coherently')"
        )
    v = np.asarray(mesh.vertices, dtype=np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def sample_surface(mesh: Mesh, face_ids: np.ndarray | None, n: int, seed: int = 0) -> np.ndarray:
    """Sample n points uniformly (area-weighted) on some faces of a mesh, deterministically.

    face_ids : indices of the faces to sample (None: all faces).
    Stratified: the n points divide the faces' total area into n equal strata (one jittered
    point each, faces chosen by cumulative area), and each point is uniform inside its triangle;
    the jitter comes from ``numpy.random.default_rng(seed)``, so the same input gives the same
    points. Returns points : (n, 3) float64, metres.
    """
    f = mesh.faces if face_ids is None else mesh.faces[np.asarray(face_ids, dtype=np.int64)]
    v = mesh.vertices
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = float(areas.sum())
    if not total > 0.0:
        raise InputError(f"{mesh.source or mesh.name}: the selected faces have zero total area")
    rng = np.random.default_rng(seed)
    u = (np.arange(n) + rng.random(n)) / n * total
    k = np.minimum(np.searchsorted(np.cumsum(areas), u, side="right"), len(areas) - 1)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    w = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    return w[:, :1] * a[k] + w[:, 1:2] * b[k] + w[:, 2:] * c[k]
