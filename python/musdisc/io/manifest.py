"""The dataset manifest: a TOML file that describes muscles, bodies and reference points.

This docstring is the specification of the format.

Overview
========
A manifest names, for each muscle, the point sets of its attachment areas (origin and
insertion, each made of one or more *sub-areas*, and optional via areas), the body each is
fixed to, and how to get its PCSA; it can also list the bone meshes of each body and reference
points (joint centres) about which moments are reported. Points can come from an NMSBuilder
``.nms`` file, CSV files, inline coordinates or patches of a mesh. Everything is converted to SI
on reading (metres, m^2, m^3, Pa). Load one with :func:`musdisc.io.load_dataset`.

Example::

    [dataset]
    name = "LHDL right hip"
    units = "mm"
    root = "${MUSDISC_SHARED_DATA}/lhdl_hip"
    provenance = "LHDL cadaver ..."
    licence = "CC BY-NC-SA 2.0 BE"
    sigma_N_per_cm2 = 30

    [nms]
    file = "nmsbuilder/_LHDL_hip_r_dataset.nms"

    [[bodies]]
    name = "pelvis"
    meshes = ["nms:S032_R_B000_CTA_Iliac", "nmsbuilder/_LHDL_hip_r_dataset.523.vtk"]

    [reference_points]
    HJC = { body = "femur", landmark = "HJC" }

    [[muscles]]
    name = "gluteus_medius"
    volume_mesh = "nms:S032_R_M082_Gluteus_Medius-smooth"
    fibre_length_cm = 7.33
    sarcomere_length_um = 2.45
      [[muscles.origin]]
      name = "Ori_1"
      body = "pelvis"
      nms_cloud = "LC_SET_Ori_1_R_M082_Glut_Med"
      [[muscles.insertion]]
      name = "Ins_1"
      body = "femur"
      csv = "glut_med_insertion.csv"

Tables and keys
===============
Unknown keys are errors everywhere (the message lists the allowed keys and near matches), so
typos are caught; every key has a declared type (:class:`musdisc.io.schema.Manifest`), checked
before anything is read. Paths are relative to ``root``; ``${VAR}`` in any path is replaced by the
environment variable (``${MUSDISC_SHARED_DATA}`` defaults to ``../shared/data`` beside the
project root when unset; any other unset variable is an error).

``[dataset]`` (required)
    ``units`` (required): ``"mm"`` or ``"m"``, the units of every coordinate in the manifest and
    of the CSV and mesh files it names, unless a table overrides them with its own ``units``.
    Nothing is guessed.
    ``name``: default the manifest's file name. ``root``: the base of relative paths (itself
    relative to the manifest's folder); default the manifest's folder. ``provenance``,
    ``licence``: free text, copied to the Dataset. ``synthetic``: true for made-up datasets
    (default false). ``sigma_N_per_cm2``: default muscle tension, N/cm^2 (default 30).
    ``expected``: for synthetic datasets, a JSON file holding an object of muscle name ->
    closed-form results, copied unchanged to ``Dataset.expected``.
    ``tlem``: the TLEM 2.0 folder (``"${MUSDISC_SHARED_DATA}/tlem2"``, the one holding
    ``tables_csv/``): the dataset is then the TLEM 2.0 lower limb read from its tables by
    :func:`musdisc.io.tlem.load_tlem_dataset` (55 muscle parts, metres, common reference-pose
    frame). ``units`` is then not needed (the tables fix their units; if given it must be "m"),
    no other table ([nms], [[bodies]], [reference_points], [[muscles]]) may be given, and only
    ``name``, ``root``, ``provenance``, ``licence`` (replacing TLEM's) and ``sigma_N_per_cm2``
    (every muscle's tension) apply. Example: ``examples/tlem2_leg.toml``.

``[nms]`` (optional)
    ``file``: an NMSBuilder ``.nms`` file whose landmark clouds, landmarks and surfaces can be
    named below. ``units``: its units (default ``"mm"``, NMSBuilder's). Its standalone
    landmarks and the members of its non-attachment clouds (e.g. ``HJC``) become the Dataset's
    landmarks.

``[[bodies]]`` (optional, one table per body)
    ``name`` (required, unique). ``meshes``: list of mesh files (``.vtk``, ``.vtp``, ``.stl``,
    ``.obj``, ``.ply``) or ``"nms:<surface name>"``. ``units``: override for the mesh files.
    When bodies are declared, every ``body`` named elsewhere must be one of them.

``[reference_points]`` (optional)
    ``<name> = { body = "...", landmark = "<nms landmark>" }`` or
    ``<name> = { body = "...", point = [x, y, z], units = "mm" }`` (``units`` optional).

``[[muscles]]`` (one table per muscle)
    ``name`` (required, unique).
    PCSA, at most one way: ``pcsa_cm2`` (or ``pcsa_m2``); or a volume, ``volume_cm3`` or
    ``volume_mesh`` (a closed mesh, ``"path"``, ``"nms:<surface>"`` or
    ``{ mesh = "path", units = "mm" }``), with ``fibre_length_cm`` or ``fibre_length_mm`` and
    optionally ``sarcomere_length_um`` (PCSA = volume / optimal fibre length, the fibre length
    normalised to a 2.7 um sarcomere). A muscle without any has no PCSA (an error only when
    forces are asked for).
    ``sigma_N_per_cm2``: muscle tension override.
    ``bundles``: pairing of origin and insertion sub-areas, ``[[i, j], [i, j, weight], ...]``
    with 0-based indices into the muscle's origin and insertion lists (default: k-th with k-th
    when the counts match, or all with the single one).
    ``classify``: overrides of the attachment classification thresholds,
    ``{ point_max_extent_mm, line_max_aspect, line_rms_tol_mm, line_gain }`` (stored in SI in
    ``Muscle.classify`` as ``point_max_extent_m``, ``line_max_aspect``, ``line_rms_tol_m``,
    ``line_gain``). ``notes``: free text.
    ``[[muscles.origin]]``, ``[[muscles.insertion]]`` (at least one each) and
    ``[[muscles.via]]`` (optional): one table per sub-area, see below.

Sub-area tables (``[[muscles.origin]]``, ``[[muscles.insertion]]``, ``[[muscles.via]]``)
    ``name``: default ``Ori_<k>``, ``Ins_<k>``, ``Via_<k>`` (k from 1). ``body`` (required).
    Exactly one source of points:

    * ``nms_cloud = "<cloud name>"``: a landmark cloud of the ``[nms]`` file (its units);
    * ``csv = "file.csv"``: a points file (see :mod:`musdisc.io.points`: three numbers a line,
      optional ``x,y,z`` header, ``#`` comments, an optional ``# units: mm`` comment that must
      agree with the declared units);
    * ``points = [[x, y, z], ...]``: inline coordinates;
    * ``mesh_patch = { mesh = "file" or "nms:<surface>", faces = [ids] or "faces.csv",
      samples = 400, seed = 0 }``: ``samples`` points (at most 10^6) spread uniformly (area-weighted,
      stratified, deterministic for a given ``seed``) on the listed faces (0-based indices); or
      instead of ``faces``, ``within_mm = 5, around = [[x, y, z], ...]``: the faces whose
      centroid lies within that distance of any of the given points.

    ``units``: override for ``csv``, ``points``, the ``mesh_patch`` mesh file and ``around``
    (not allowed with ``nms_cloud``, which uses the ``[nms]`` units).
    ``shape``: force the shape, one of ``point``, ``line1``, ``line2``, ``line3``, ``plane``
    (default: automatic classification). ``ordered``: the points are ordered along the line,
    or are a plane's outline polygon (default false).

``[kinematics]`` (optional)
    links the dataset's bodies to a kinematic model (see :mod:`musdisc.multibody.rom`);
    ``routing = "straight"`` (the chapter's lines between the attachments through the via areas)
    or ``"bone"`` (the lines wrap over surfaces fitted to the bone meshes where they would pass
    through bone, or follow the muscle's ``volume_mesh``: :mod:`musdisc.multibody.routing`; needs
    bone meshes and ``model``), used by ``musdisc convergence``, ``validate``, ``build`` and the
    Chapter 4 study (``--routing`` overrides it on the command line). Without the key: ``"bone"``
    where the dataset has bone meshes and ``model``, else ``"straight"``
    (:func:`musdisc.multibody.routing.default_routing`).

Checks
======
Every error names the manifest, the muscle and sub-area (and the line of a CSV file), and
says how to fix it. Names of nms clouds, landmarks, surfaces and bodies that do not exist are
reported with near matches. After conversion to metres, each sub-area must span less than
0.5 m, each muscle less than 3 m, and each mesh a bounding-box diagonal between 1 mm and 3 m,
else a :class:`UnitsError` suggests the units to declare.

"""

from __future__ import annotations

import difflib
import json
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from musdisc.errors import (
    InputError,
    MalformedFileError,
    MissingFileError,
    UnitsError,
    UnknownNameError,
)
from musdisc.io.mesh.reader import mesh_volume, read_mesh, sample_surface
from musdisc.io.nms import NmsFile, read_nms, reference_landmarks
from musdisc.io.paths import (
    SHARED_DATA_ENV,
    exists,
    expand_vars,
    is_dir,
    is_file,
    read_bytes,
    read_text,
    user_path,
)
from musdisc.io.points import read_index_csv, read_points_csv
from musdisc.io.schema import check_manifest
from musdisc.io.units import UNIT_SCALE, bbox_diagonal, check_coordinates, check_point_units, units_scale
from musdisc.model import DEFAULT_SIGMA_PA, SHAPES, Area, Dataset, Mesh, Muscle

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    # a dependency only below 3.11, so absent from a newer interpreter checking the 3.10 branch
    import tomli as tomllib  # pyright: ignore[reportMissingImports]

#: largest plausible extent of one attachment sub-area, metres
MAX_AREA_EXTENT_M = 0.5
#: largest plausible extent of a whole muscle (origins, vias, insertions), metres
MAX_MUSCLE_EXTENT_M = 3.0

TOP_KEYS = ("dataset", "nms", "bodies", "reference_points", "muscles", "kinematics")
#: [kinematics]: the model that moves the dataset's bodies (see musdisc.multibody.rom)
KINEMATICS_KEYS = ("model", "build", "tlem", "frames", "bodies", "pose", "muscles", "routing")
DATASET_KEYS = (
    "name",
    "units",
    "root",
    "provenance",
    "licence",
    "synthetic",
    "sigma_N_per_cm2",
    "expected",
    "tlem",
)
#: the [dataset] keys that apply to a TLEM 2.0 manifest (``tlem = ...``)
TLEM_DATASET_KEYS = ("name", "units", "root", "provenance", "licence", "sigma_N_per_cm2", "tlem")
NMS_KEYS = ("file", "units")
BODY_KEYS = ("name", "meshes", "units")
REFERENCE_KEYS = ("body", "landmark", "point", "units")
MUSCLE_KEYS = (
    "name",
    "pcsa_cm2",
    "pcsa_m2",
    "volume_cm3",
    "volume_mesh",
    "fibre_length_cm",
    "fibre_length_mm",
    "sarcomere_length_um",
    "sigma_N_per_cm2",
    "bundles",
    "classify",
    "notes",
    "origin",
    "insertion",
    "via",
)
AREA_SOURCES = ("nms_cloud", "csv", "points", "mesh_patch")
AREA_KEYS = ("name", "body", *AREA_SOURCES, "units", "shape", "ordered")
PATCH_KEYS = ("mesh", "faces", "within_mm", "around", "samples", "seed")
#: points a mesh_patch may sample at most (about 100 bytes each through sampling and the fit)
MAX_PATCH_SAMPLES = 1_000_000
VOLUME_MESH_KEYS = ("mesh", "units")
#: classification overrides: manifest key -> (Muscle.classify key, factor to SI)
CLASSIFY_KEYS = {
    "point_max_extent_mm": ("point_max_extent_m", 1e-3),
    "line_max_aspect": ("line_max_aspect", 1.0),
    "line_rms_tol_mm": ("line_rms_tol_m", 1e-3),
    "line_gain": ("line_gain", 1.0),
}
_SIDES = (("origin", "Ori"), ("insertion", "Ins"), ("via", "Via"))


def _is_number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


class _Loader:
    """Reads one manifest; every error gets the manifest path and the current location."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.stack: list[str] = []
        self.root = path.parent
        self.units = "m"
        self.nms: NmsFile | None = None
        self.body_names: list[str] = []
        self.mesh_cache: dict[tuple[str, str], Mesh] = {}
        self.volume_meshes: dict[str, Mesh] = {}
        self.used_clouds: set[str] = set()

    # -- errors --------------------------------------------------------------------------
    @contextmanager
    def at(self, where: str) -> Iterator[None]:
        self.stack.append(where)
        try:
            yield
        except InputError as exc:
            if getattr(exc, "_in_manifest", False):
                raise
            loc = ", ".join(s for s in self.stack if s)
            new = type(exc)(f"{self.path}: {loc + ': ' if loc else ''}{exc}")
            new._in_manifest = True  # type: ignore[attr-defined]
            raise new from exc
        finally:
            self.stack.pop()

    def keys(self, table: object, allowed: tuple[str, ...], what: str) -> dict[str, Any]:
        if not isinstance(table, dict):
            raise InputError(f"{what} must be a table ({{ ... }} or [section]), not {table!r}")
        for key in table:
            if key not in allowed:
                near = difflib.get_close_matches(key, allowed, n=3, cutoff=0.6)
                hint = f"; did you mean {', '.join(map(repr, near))}?" if near else ""
                raise InputError(
                    f"unknown key {key!r} in {what}{hint} (allowed: {', '.join(allowed)})"
                )
        return table

    def number(self, table: dict, key: str, *, positive: bool = True) -> float | None:
        if key not in table:
            return None
        x = table[key]
        if not _is_number(x) or (positive and x <= 0):
            need = "a positive number" if positive else "a finite number"
            raise InputError(f"{key} must be {need}, not {x!r}")
        return float(x)

    def scaled(self, table: dict, key: str | None, factor: float) -> float | None:
        """A positive number converted to SI by ``factor``; None if the key is absent."""
        v = self.number(table, key) if key else None
        return None if v is None else v * factor

    def string(self, table: dict, key: str, *, required: bool = False) -> str | None:
        if key not in table:
            if required:
                raise InputError(f"missing required key {key!r}")
            return None
        x = table[key]
        if not isinstance(x, str) or not x.strip():
            raise InputError(f"{key} must be a non-empty string, not {x!r}")
        return x

    def boolean(self, table: dict, key: str, default: bool) -> bool:
        x = table.get(key, default)
        if not isinstance(x, bool):
            raise InputError(f"{key} must be true or false, not {x!r}")
        return x

    def units_of(self, table: dict, default: str | None = None) -> str:
        u = table.get("units", default if default is not None else self.units)
        if u not in UNIT_SCALE:
            raise UnitsError(f'units must be "mm" or "m", not {u!r}')
        return u

    def list_of_tables(self, x: object, what: str) -> list[dict]:
        if not isinstance(x, list) or not all(isinstance(t, dict) for t in x):
            raise InputError(f"{what} must be an array of tables ([[{what}]] sections)")
        return x

    # -- files ---------------------------------------------------------------------------
    def resolve(self, text: str, what: str) -> Path:
        p = user_path(expand_vars(text, what), what)
        p = p if p.is_absolute() else self.root / p
        if not exists(p, what):
            raise MissingFileError(
                f"{what} {p} does not exist (relative paths are taken from root = {self.root}); "
                "check the path"
            )
        return p

    def need_nms(self, what: str) -> NmsFile:
        if self.nms is None:
            raise InputError(f"{what} refers to the nms file, but the manifest has no [nms] file")
        return self.nms

    def mesh(self, ref: str, units: str, body: str = "") -> Mesh:
        """A mesh by reference: "nms:<surface>" or a path (in ``units``)."""
        if ref.startswith("nms:"):
            nms = self.need_nms(f"mesh {ref!r}")
            key = (ref, nms.units)
            if key not in self.mesh_cache:
                self.mesh_cache[key] = nms.read_surface(ref[4:].strip(), body=body)
        else:
            path = self.resolve(ref, "mesh file")
            key = (str(path), units)
            if key not in self.mesh_cache:
                self.mesh_cache[key] = read_mesh(path, units, body=body)
        mesh = self.mesh_cache[key]
        if body and mesh.body != body:
            mesh = Mesh(mesh.name, mesh.vertices, mesh.faces, body, mesh.source)
        return mesh

    def body(self, table: dict) -> str:
        name = self.string(table, "body", required=True)
        assert name is not None
        if self.body_names and name not in self.body_names:
            near = difflib.get_close_matches(name, self.body_names, n=3, cutoff=0.6)
            hint = f"did you mean {', '.join(map(repr, near))}?" if near else "declared bodies:"
            raise UnknownNameError(
                f"body {name!r} is not declared in [[bodies]]; {hint} "
                f"({', '.join(self.body_names)})"
            )
        return name

    def points(self, x: object, scale: float, what: str) -> np.ndarray:
        ok = (
            isinstance(x, list)
            and len(x) > 0
            and all(isinstance(p, list) and len(p) == 3 and all(map(_is_number, p)) for p in x)
        )
        if not ok:
            raise InputError(
                f"{what} must be a non-empty list of [x, y, z] number triples, not {x!r:.80}"
            )
        return np.array(x, dtype=np.float64) * scale

    # -- sections ------------------------------------------------------------------------
    def load(self) -> Dataset:
        if not is_file(self.path, "manifest"):
            raise MissingFileError(f"manifest {self.path} does not exist; check the path")
        data = read_bytes(self.path, "manifest")
        try:
            doc = tomllib.loads(data.decode())
        except tomllib.TOMLDecodeError as exc:
            raise MalformedFileError(
                f"{self.path}: not valid TOML: {exc}; see musdisc.io.manifest for the format"
            ) from None
        except UnicodeDecodeError as exc:
            raise MalformedFileError(f"{self.path}: not a UTF-8 text file ({exc})") from None
        except RecursionError:  # tomllib parses nested arrays and inline tables recursively
            raise MalformedFileError(
                f"{self.path}: arrays or inline tables nested too deeply to parse; see musdisc.io.manifest "
                "for the format"
            ) from None
        check_manifest(doc, self.path)  # the declared schema (musdisc.io.schema): types, unknown keys
        with self.at(""):
            self.keys(doc, TOP_KEYS, "the manifest's top level")
            if "dataset" not in doc:
                raise InputError('missing the [dataset] table (with at least units = "mm")')
        with self.at("[dataset]"):
            ds = self.keys(doc["dataset"], DATASET_KEYS, "[dataset]")
            if "tlem" in ds:
                self.keys(ds, TLEM_DATASET_KEYS, "[dataset] of a TLEM 2.0 manifest (tlem = ...)")
                if ds.get("units", "m") != "m":
                    raise UnitsError(
                        f"units = {ds['units']!r} with tlem: the TLEM 2.0 tables are in metres "
                        "(remove units, or write units = \"m\")"
                    )
                ds = {"units": "m", **ds}
            if "units" not in ds:
                raise UnitsError(
                    'missing required key \'units\': declare units = "mm" or units = "m" (the '
                    "units of coordinates in the manifest and its files; nothing is guessed)"
                )
            self.units = self.units_of(ds)
            name = self.string(ds, "name") or self.path.stem
            if "root" in ds:
                root = self.string(ds, "root")
                assert root is not None
                p = user_path(expand_vars(root, "root"), "root")
                self.root = p if p.is_absolute() else self.path.parent / p
                if not is_dir(self.root, f"root = {root!r}:"):
                    raise MissingFileError(
                        f"root folder {self.root} does not exist (root = {root!r}); if it uses "
                        f"${{{SHARED_DATA_ENV}}}, set that variable to the shared data folder"
                    )
            sigma = self.number(ds, "sigma_N_per_cm2")
            self.sigma_Pa = sigma * 1e4 if sigma is not None else DEFAULT_SIGMA_PA
            provenance = self.string(ds, "provenance") or ""
            licence = self.string(ds, "licence") or ""
            synthetic = self.boolean(ds, "synthetic", False)
            if "tlem" in ds:
                return self.tlem(doc, ds, provenance, licence)
        if "nms" in doc:
            with self.at("[nms]"):
                t = self.keys(doc["nms"], NMS_KEYS, "[nms]")
                file = self.resolve(self.string(t, "file", required=True) or "", "nms file")
                self.nms = read_nms(file, self.units_of(t, "mm"))
        meshes: list[Mesh] = []
        with self.at(""):
            body_tables = self.list_of_tables(doc.get("bodies", []), "bodies")
            muscle_tables = self.list_of_tables(doc.get("muscles", []), "muscles")
        for i, t in enumerate(body_tables):
            with self.at(f"[[bodies]] {i} ({t.get('name', '?')!r})"):
                meshes.extend(self.body_table(t))
        refs: dict[str, tuple[str, np.ndarray]] = {}
        rp = doc.get("reference_points", {})
        with self.at(""):
            if not isinstance(rp, dict):
                raise InputError("[reference_points] must be a table of name = { ... } entries")
        for rname, t in rp.items():
            with self.at(f"reference point {rname!r}"):
                refs[rname] = self.reference_point(t)
        muscles: list[Muscle] = []
        for i, t in enumerate(muscle_tables):
            with self.at(f"muscle {t.get('name', i)!r}"):
                m = self.muscle(t)
                if any(m.name == other.name for other in muscles):
                    raise InputError(f"a second muscle is called {m.name!r}; names must be unique")
                muscles.append(m)
        if not muscles:
            with self.at(""):
                raise InputError("no [[muscles]] tables; describe at least one muscle")
        expected: dict = {}
        if "expected" in doc["dataset"]:
            with self.at("[dataset] expected"):
                expected = self.expected(doc["dataset"], tuple(m.name for m in muscles))
        landmarks = {}
        if self.nms is not None:
            landmarks = reference_landmarks(self.nms, frozenset(self.used_clouds))
        return Dataset(
            name=name,
            muscles=tuple(muscles),
            meshes=tuple(meshes),
            landmarks=landmarks,
            reference_points=refs,
            provenance=provenance,
            licence=licence,
            source=str(self.path),
            synthetic=synthetic,
            expected=dict(expected),
            kinematics=self.kinematics(doc),
            muscle_volumes=dict(self.volume_meshes),
        )

    def kinematics(self, doc: dict) -> dict:
        """The [kinematics] table, with the model path resolved (musdisc.multibody.rom reads it)."""
        if "kinematics" not in doc:
            return {}
        with self.at("[kinematics]"):
            t = dict(self.keys(doc["kinematics"], KINEMATICS_KEYS, "[kinematics]"))
            for key in ("model", "tlem"):
                if key in t:
                    t[key] = str(self.resolve(self.string(t, key, required=True) or "", f"kinematics {key}"))
            if t.get("routing", "straight") not in ("straight", "bone"):
                raise InputError(
                    f'{self.path}: [kinematics] routing must be "straight" (lines between the attachments '
                    f'and via areas) or "bone" (around the bone meshes), got {t["routing"]!r}'
                )
            t["manifest"] = str(self.path)
            return t

    def tlem(self, doc: dict, ds: dict, provenance: str, licence: str) -> Dataset:
        """The TLEM 2.0 dataset named by ``[dataset] tlem`` (with its few overrides)."""
        import dataclasses

        from musdisc.io.tlem import load_tlem_dataset

        other = [k for k in doc if k not in ("dataset", "kinematics")]
        if other:
            raise InputError(
                f"a TLEM 2.0 manifest (tlem = ...) takes only the [dataset] table; remove "
                f"{', '.join(other)} (the dataset comes from the TLEM tables)"
            )
        folder = self.resolve(self.string(ds, "tlem", required=True) or "", "TLEM 2.0 folder (tlem)")
        data = load_tlem_dataset(folder)
        if "sigma_N_per_cm2" in ds:
            data.muscles = tuple(dataclasses.replace(m, sigma_Pa=self.sigma_Pa) for m in data.muscles)
        data.name = self.string(ds, "name") or data.name
        data.provenance = provenance or data.provenance
        data.licence = licence or data.licence
        data.source = str(self.path)
        data.kinematics = self.kinematics(doc) or data.kinematics
        return data

    def expected(self, ds: dict, muscles: tuple[str, ...]) -> dict:
        path = self.resolve(self.string(ds, "expected") or "", "expected-results file")
        try:
            data = json.loads(read_text(path, "expected-results file"))
        except UnicodeDecodeError as exc:
            raise MalformedFileError(f"{path}: not a UTF-8 text file ({exc}); save it as UTF-8") from None
        except json.JSONDecodeError as exc:
            raise MalformedFileError(
                f"{path}: line {exc.lineno}, column {exc.colno}: not valid JSON ({exc.msg})"
            ) from None
        if not isinstance(data, dict):
            raise MalformedFileError(f"{path}: must hold a JSON object of muscle name -> results")
        self.keys(data, muscles, f"{path.name} (muscle names)")
        return data

    def body_table(self, t: dict) -> list[Mesh]:
        self.keys(t, BODY_KEYS, "[[bodies]]")
        name = self.string(t, "name", required=True)
        assert name is not None
        if name in self.body_names:
            raise InputError(f"a second body is called {name!r}; names must be unique")
        self.body_names.append(name)
        units = self.units_of(t)
        refs = t.get("meshes", [])
        if not isinstance(refs, list) or not all(isinstance(r, str) for r in refs):
            raise InputError(f'meshes must be a list of paths or "nms:<surface>", not {refs!r}')
        return [self.mesh(r, units, body=name) for r in refs]

    def reference_point(self, t: object) -> tuple[str, np.ndarray]:
        t = self.keys(t, REFERENCE_KEYS, "a reference point")
        body = self.body(t)
        if ("landmark" in t) == ("point" in t):
            raise InputError('give exactly one of landmark = "<nms landmark>" or point = [x, y, z]')
        if "landmark" in t:
            if "units" in t:
                raise InputError("units is not used with landmark (the [nms] units apply)")
            nms = self.need_nms("landmark")
            return body, nms.landmark(self.string(t, "landmark") or "").copy()
        scale = units_scale(self.units_of(t), str(self.path))
        return body, self.points([t["point"]], scale, "point")[0]

    def muscle(self, t: dict) -> Muscle:
        self.keys(t, MUSCLE_KEYS, "[[muscles]]")
        name = self.string(t, "name", required=True)
        assert name is not None

        def one_of(*keys: str) -> str | None:
            given = [k for k in keys if k in t]
            if len(given) > 1:
                raise InputError(f"give only one of {', '.join(given)}")
            return given[0] if given else None

        pcsa_key = one_of("pcsa_cm2", "pcsa_m2")
        vol_key = one_of("volume_cm3", "volume_mesh")
        if pcsa_key and vol_key:
            raise InputError(f"give either {pcsa_key} or {vol_key} (with a fibre length), not both")
        pcsa = self.scaled(t, pcsa_key, 1e-4 if pcsa_key == "pcsa_cm2" else 1.0)
        volume = self.scaled(t, "volume_cm3", 1e-6)
        if vol_key == "volume_mesh":
            with self.at("volume_mesh"):
                volume, self.volume_meshes[name] = self.volume_mesh(t["volume_mesh"])
        fl_key = one_of("fibre_length_cm", "fibre_length_mm")
        fibre = self.scaled(t, fl_key, 1e-2 if fl_key == "fibre_length_cm" else 1e-3)
        sarc = self.scaled(t, "sarcomere_length_um", 1e-6)
        sigma = self.number(t, "sigma_N_per_cm2")
        notes = t.get("notes", "")
        if not isinstance(notes, str):
            raise InputError(f"notes must be a string, not {notes!r}")
        sides: dict[str, tuple[Area, ...]] = {}
        for side, prefix in _SIDES:
            tables = t.get(side, [])
            tables = self.list_of_tables(tables, f"muscles.{side}")
            if side != "via" and not tables:
                raise InputError(f"no [[muscles.{side}]] table; give at least one {side} sub-area")
            areas = []
            for i, a in enumerate(tables):
                label = a.get("name", f"{prefix}_{i + 1}")
                with self.at(f"{side}[{i}] ({label!r})"):
                    areas.append(self.area(a, f"{prefix}_{i + 1}"))
            sides[side] = tuple(areas)
        self.check_muscle_extent(sides)
        with self.at("bundles"):
            bundles = self.bundles(t.get("bundles"), len(sides["origin"]), len(sides["insertion"]))
        with self.at("classify"):
            classify = self.classify(t.get("classify", {}))
        return Muscle(
            name=name,
            origins=sides["origin"],
            insertions=sides["insertion"],
            vias=sides["via"],
            bundles=bundles,
            pcsa_m2=pcsa,
            volume_m3=volume,
            fibre_length_m=fibre,
            sarcomere_length_m=sarc,
            sigma_Pa=sigma * 1e4 if sigma is not None else self.sigma_Pa,
            classify=classify,
            notes=notes,
        )

    def volume_mesh(self, x: object) -> tuple[float, Mesh]:
        """The muscle's volume (m^3) from its closed surface, and that surface."""
        if isinstance(x, str):
            ref, units = x, self.units
        else:
            t = self.keys(x, VOLUME_MESH_KEYS, "volume_mesh")
            ref = self.string(t, "mesh", required=True) or ""
            units = self.units_of(t)
        mesh = self.mesh(ref, units)
        return mesh_volume(mesh), mesh

    def area(self, t: dict, default_name: str) -> Area:
        self.keys(t, AREA_KEYS, "a sub-area table")
        name = self.string(t, "name") or default_name
        body = self.body(t)
        given = [k for k in AREA_SOURCES if k in t]
        if len(given) != 1:
            what = f"got {', '.join(given)}" if given else "got none"
            raise InputError(
                f"give exactly one source of points ({' | '.join(AREA_SOURCES)}); {what}"
            )
        src = given[0]
        units = self.units_of(t)
        scale = UNIT_SCALE[units]
        if src == "nms_cloud":
            if "units" in t:
                raise InputError("units is not used with nms_cloud (the [nms] units apply)")
            nms = self.need_nms("nms_cloud")
            cloud = nms.cloud(self.string(t, "nms_cloud") or "")
            self.used_clouds.add(cloud.name)
            points, source, units = cloud.points, f"{nms.path.name}: {cloud.name}", nms.units
        elif src == "csv":
            path = self.resolve(self.string(t, "csv") or "", "points file")
            points, source = read_points_csv(path, units), str(path)
        elif src == "points":
            points, source = self.points(t["points"], scale, "points"), f"{self.path.name}: points"
            check_coordinates(points, "points", units)
            check_point_units(points, "points", units)
        else:
            with self.at("mesh_patch"):
                points, source = self.mesh_patch(t["mesh_patch"], units)
        shape = t.get("shape")
        if shape is not None and shape not in SHAPES:
            raise InputError(f"shape must be one of {', '.join(SHAPES)}, not {shape!r}")
        ordered = self.boolean(t, "ordered", False)
        extent = bbox_diagonal(points)
        if extent >= MAX_AREA_EXTENT_M:
            hint = (
                'the coordinates are probably in millimetres: declare units = "mm"'
                if units == "m"
                else "check the coordinates and their units"
            )
            raise UnitsError(
                f"the points ({source}) span {extent:.4g} m after conversion from {units!r}, more than the "
                f"plausible {MAX_AREA_EXTENT_M} m for one attachment area; {hint}"
            )
        return Area(
            name=name,
            points=np.ascontiguousarray(points, dtype=np.float64),
            body=body,
            source=source,
            shape=shape,
            ordered=ordered,
        )

    def mesh_patch(self, x: object, units: str) -> tuple[np.ndarray, str]:
        t = self.keys(x, PATCH_KEYS, "mesh_patch")
        ref = self.string(t, "mesh", required=True) or ""
        mesh = self.mesh(ref, units)
        nf = len(mesh.faces)
        if ("faces" in t) == ("within_mm" in t or "around" in t):
            raise InputError('give either faces = [ids] / "faces.csv", or within_mm with around')
        if "faces" in t:
            f = t["faces"]
            if isinstance(f, str):
                ids = read_index_csv(self.resolve(f, "faces file"), "face index")
            elif (
                isinstance(f, list)
                and f
                and all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in f)
            ):
                ids = np.array(f, dtype=np.int64)
            else:
                raise InputError(
                    f"faces must be a list of face indices (0-based) or a CSV path, not {f!r:.80}"
                )
            if ids.max() >= nf:
                raise InputError(
                    f"face index {int(ids.max())} is out of range: {mesh.source} has {nf} faces "
                    "(indices are 0-based)"
                )
            ids = np.unique(ids)
            how = f"{len(ids)} faces"
        else:
            if "within_mm" not in t or "around" not in t:
                raise InputError("within_mm and around must be given together")
            radius = self.scaled(t, "within_mm", 1e-3) or 0.0
            around = self.points(t["around"], UNIT_SCALE[units], "around")
            v = mesh.vertices
            centroids = (v[mesh.faces[:, 0]] + v[mesh.faces[:, 1]] + v[mesh.faces[:, 2]]) / 3.0
            from scipy.spatial import KDTree  # here: scipy.spatial costs 0.7 s to import

            d, _ = KDTree(around).query(centroids)
            ids = np.flatnonzero(d <= radius)
            if len(ids) == 0:
                raise InputError(
                    f"no face centroid of {mesh.source} lies within {radius * 1e3:g} mm of the "
                    f"{len(around)} 'around' points (nearest: {d.min() * 1e3:.4g} mm); check the "
                    "points' units or increase within_mm"
                )
            how = f"{len(ids)} faces within {radius * 1e3:g} mm"
        samples = t.get("samples", 400)
        seed = t.get("seed", 0)
        for key, val, lo in (("samples", samples, 1), ("seed", seed, 0)):
            if not isinstance(val, int) or isinstance(val, bool) or val < lo:
                raise InputError(f"{key} must be an integer >= {lo}, not {val!r}")
        if samples > MAX_PATCH_SAMPLES:  # each is a point of the cloud: refused before allocating
            raise InputError(
                f"samples = {samples} is more than {MAX_PATCH_SAMPLES} points ({samples * 100 / 1e9:.3g} GB "
                "to sample them); an attachment needs a few hundred (the default is 400)"
            )
        pts = sample_surface(mesh, ids, samples, seed)
        return pts, f"{mesh.source}: {samples} samples on {how}"

    def bundles(self, x: object, n_ori: int, n_ins: int) -> tuple | None:
        if x is None:
            return None
        if not isinstance(x, list) or not x:
            raise InputError(f"bundles must be a list of [i, j] or [i, j, weight], not {x!r}")
        out = []
        for k, b in enumerate(x):
            ok = isinstance(b, list) and len(b) in (2, 3)
            ok = ok and all(isinstance(i, int) and not isinstance(i, bool) for i in b[:2])
            if not ok:
                raise InputError(
                    f"bundle {k} is {b!r}; write [origin index, insertion index] or "
                    "[origin index, insertion index, weight] (0-based indices)"
                )
            i, j = b[0], b[1]
            if not (0 <= i < n_ori and 0 <= j < n_ins):
                raise InputError(
                    f"bundle {k} = {b!r} refers to a missing sub-area: the muscle has {n_ori} "
                    f"origin and {n_ins} insertion sub-areas (indices from 0)"
                )
            w = None
            if len(b) == 3:
                if not _is_number(b[2]) or b[2] <= 0:
                    raise InputError(
                        f"bundle {k}: the weight must be a positive number, not {b[2]!r}"
                    )
                w = float(b[2])
            out.append((i, j, w))
        return tuple(out)

    def classify(self, x: object) -> dict[str, float]:
        t = self.keys(x, tuple(CLASSIFY_KEYS), "classify")
        out = {}
        for key, (si_key, factor) in CLASSIFY_KEYS.items():
            v = self.number(t, key)
            if v is not None:
                out[si_key] = v * factor
        return out

    def check_muscle_extent(self, sides: dict[str, tuple[Area, ...]]) -> None:
        areas = [a for side in sides.values() for a in side]
        pts = np.concatenate([a.points for a in areas])
        extent = bbox_diagonal(pts)
        if extent < MAX_MUSCLE_EXTENT_M:
            return
        centroids = np.array([a.points.mean(axis=0) for a in areas])
        far = int(np.argmax(np.linalg.norm(centroids - np.median(centroids, axis=0), axis=1)))
        raise UnitsError(
            f"the muscle's areas span {extent:.4g} m, more than the plausible "
            f"{MAX_MUSCLE_EXTENT_M} m; sub-area {areas[far].name!r} ({areas[far].source}) is the "
            'farthest from the others: check its units (declare units = "mm" for millimetres)'
        )


def load_manifest(path: str | Path) -> Dataset:
    """Read a TOML dataset manifest (format: this module's docstring) into a Dataset (SI)."""
    return _Loader(Path(path)).load()
