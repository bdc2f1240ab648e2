"""The declared schemas of musdisc's TOML inputs: dataset manifests and study files.

Every table is a pydantic model with unknown keys forbidden and strict types (a string where a
string is meant, a finite number where a number is meant, ``true``/``false`` for flags). A file
is checked against its schema (:func:`check_manifest`, :func:`check_study`) before anything is
read from it; the first violation becomes an :class:`~musdisc.errors.InputError` that names the
file, the table (as the readers name it: ``muscle 'a', insertion[0] ('Ins_1')``), the key, the
type expected and the value found, and for an unknown key the near matches and the allowed keys.
The readers keep the checks of values (ranges, one source of points, names that exist).
"""

from __future__ import annotations

import difflib
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from musdisc.errors import InputError

__all__ = ["GroupTable", "Manifest", "StudyFile", "TrialTable", "check_manifest", "check_study"]

Number = Annotated[float, Field(allow_inf_nan=False)]
Text = str
Point = list[Number]


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class DatasetTable(_Table):
    name: Text | None = None
    units: Text | None = None
    root: Text | None = None
    provenance: Text | None = None
    licence: Text | None = None
    synthetic: bool | None = None
    sigma_N_per_cm2: Number | None = None
    expected: Text | None = None
    tlem: Text | None = None


class NmsTable(_Table):
    file: Text | None = None
    units: Text | None = None


class BodyTable(_Table):
    name: Text | None = None
    meshes: list[Text] | None = None
    units: Text | None = None


class ReferencePoint(_Table):
    body: Text | None = None
    landmark: Text | None = None
    point: Point | None = None
    units: Text | None = None


class MeshPatch(_Table):
    mesh: Text | None = None
    faces: list[int] | Text | None = None
    within_mm: Number | None = None
    around: list[Point] | None = None
    samples: int | None = None
    seed: int | None = None


class VolumeMesh(_Table):
    mesh: Text | None = None
    units: Text | None = None


class Classify(_Table):
    point_max_extent_mm: Number | None = None
    line_max_aspect: Number | None = None
    line_rms_tol_mm: Number | None = None
    line_gain: Number | None = None


class AreaTable(_Table):
    name: Text | None = None
    body: Text | None = None
    nms_cloud: Text | None = None
    csv: Text | None = None
    points: list[Point] | None = None
    mesh_patch: MeshPatch | None = None
    units: Text | None = None
    shape: Text | None = None
    ordered: bool | None = None


class MuscleTable(_Table):
    name: Text | None = None
    pcsa_cm2: Number | None = None
    pcsa_m2: Number | None = None
    volume_cm3: Number | None = None
    volume_mesh: Text | VolumeMesh | None = None
    fibre_length_cm: Number | None = None
    fibre_length_mm: Number | None = None
    sarcomere_length_um: Number | None = None
    sigma_N_per_cm2: Number | None = None
    bundles: list[Any] | None = None  # the reader names the bundle and the form expected
    classify: Classify | None = None
    notes: Text | None = None
    origin: list[AreaTable] | None = None
    insertion: list[AreaTable] | None = None
    via: list[AreaTable] | None = None


class KinematicsTable(_Table):
    model: Text | None = None
    build: Text | None = None
    tlem: Text | None = None
    frames: Text | None = None
    bodies: dict[str, Text] | None = None
    pose: dict[str, Number] | None = None
    muscles: dict[str, list[Text]] | None = None
    routing: Text | None = None


class Manifest(_Table):
    """A dataset manifest (format: :mod:`musdisc.io.manifest`)."""

    dataset: DatasetTable | None = None
    nms: NmsTable | None = None
    bodies: list[BodyTable] | None = None
    reference_points: dict[str, ReferencePoint] | None = None
    muscles: list[MuscleTable] | None = None
    kinematics: KinematicsTable | None = None


class StudySection(_Table):
    """``[study]`` of a Chapter 4 study file (format: :mod:`musdisc.studies.study_file`)."""

    name: Text | None = None
    model: Text | None = None
    actuators: Text | None = None
    side: Text | None = None
    joints: list[Text] | None = None
    lowpass: Number | None = None
    scheme: Text | None = None
    tolerance: Number | None = None
    levels: list[Number] | None = None
    reserves: Number | None = None
    physiology: bool | None = None
    threshold_N: Number | None = None
    tension_N_per_mm2: Number | None = None
    body_match: bool | None = None
    lines: dict[str, list[int]] | None = None


class TrialTable(_Table):
    """One ``[[trial]]`` of a study file: a walking trial of the study's model (shared with the
    Monte Carlo study's trial shape: ``name``, ``ik``, ``external_loads``, ``window``, ``cycles``)."""

    name: Text | None = None
    ik: Text | None = None
    external_loads: Text | None = None
    window: list[Number] | None = None
    cycles: Text | None = None


class GroupTable(_Table):
    """One ``[[group]]`` of a study file: muscles and their discretisation source."""

    name: Text | None = None
    source: Text | None = None
    muscles: list[Text] | None = None
    manifest: Text | None = None
    frames: Text | None = None
    bodies: dict[str, Text] | None = None
    transform: dict[str, list[list[Number]]] | None = None
    landmarks: dict[str, dict[str, Point]] | None = None
    replaces: dict[str, list[Text]] | None = None


class StudyFile(_Table):
    """A Chapter 4 study file (format: :mod:`musdisc.studies.study_file`)."""

    study: StudySection | None = None
    trial: list[TrialTable] | None = None
    group: list[GroupTable] | None = None


#: arrays of tables, named as the TOML sections that make them
_ARRAYS = {"bodies": "[[bodies]]", "muscles": "[[muscles]]", "origin": "[[muscles.origin]]",
           "insertion": "[[muscles.insertion]]", "via": "[[muscles.via]]", "trial": "[[trial]]",
           "group": "[[group]]"}
_SIDE_PREFIX = {"origin": "Ori", "insertion": "Ins", "via": "Via"}


def _expected(err: dict, key: str) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind in ("list_type", "tuple_type") and key in _ARRAYS:
        return f"an array of tables ({_ARRAYS[key]} sections)"
    return {
        "string_type": "a string",
        "float_type": "a number",
        "int_type": "an integer",
        "int_from_float": "an integer",
        "bool_type": "true or false",
        "list_type": "a list ([...])",
        "dict_type": "a table ({ ... } or [section])",
        "model_type": "a table ({ ... } or [section])",
        "model_attributes_type": "a table ({ ... } or [section])",
        "finite_number": "a finite number",
    }.get(kind, str(ctx.get("expected") or err.get("msg") or "another value"))


def _get(doc: Any, loc: tuple) -> Any:
    for part in loc:
        try:
            doc = doc[part]
        except (KeyError, IndexError, TypeError):
            return None
    return doc


def _manifest_where(doc: dict, loc: tuple) -> tuple[str, tuple]:
    """The reader's name of the table at the start of ``loc`` and the rest of ``loc``."""
    parts: list[str] = []
    k = 0
    if loc[:1] in (("dataset",), ("nms",), ("kinematics",)) and len(loc) > 1:
        parts.append(f"[{loc[0]}]")
        k = 1
    elif loc[:1] == ("bodies",) and len(loc) > 2 and isinstance(loc[1], int):
        name = _get(doc, loc[:2] + ("name",))
        parts.append(f"[[bodies]] {loc[1]} ({name if isinstance(name, str) else '?'!r})")
        k = 2
    elif loc[:1] == ("reference_points",) and len(loc) > 2:
        parts.append(f"reference point {loc[1]!r}")
        k = 2
    elif loc[:1] == ("muscles",) and len(loc) > 2 and isinstance(loc[1], int):
        name = _get(doc, loc[:2] + ("name",))
        parts.append(f"muscle {name if isinstance(name, str) else loc[1]!r}")
        k = 2
        if len(loc) > 4 and loc[2] in _SIDE_PREFIX and isinstance(loc[3], int):
            label = _get(doc, loc[:4] + ("name",))
            if not isinstance(label, str):
                label = f"{_SIDE_PREFIX[loc[2]]}_{loc[3] + 1}"
            parts.append(f"{loc[2]}[{loc[3]}] ({label!r})")
            k = 4
    return ", ".join(parts), loc[k:]


def _study_where(doc: dict, loc: tuple) -> tuple[str, tuple]:
    if loc[:1] == ("study",) and len(loc) > 1:
        return "[study]", loc[1:]
    if loc[:1] in (("trial",), ("group",)) and len(loc) > 2 and isinstance(loc[1], int):
        name = _get(doc, loc[:2] + ("name",))
        label = f" ({name!r})" if isinstance(name, str) else ""
        return f"[[{loc[0]}]] {loc[1] + 1}{label}", loc[2:]
    return "", loc


def _key_text(rest: tuple) -> str:
    out = ""
    for part in rest:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _allowed(model: type[BaseModel], loc: tuple) -> tuple[str, ...]:
    """The keys allowed in the table at ``loc`` (the table holding an unknown key)."""
    cls: Any = model
    for part in loc:
        if isinstance(part, int) or cls is None:
            continue
        field = cls.model_fields.get(part) if isinstance(cls, type) and issubclass(cls, BaseModel) else None
        if field is None:  # a dict of tables: the key is a name
            continue
        cls = _table_type(field.annotation)
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return tuple(cls.model_fields)
    return ()


def _table_type(annotation: Any) -> Any:
    import typing

    for arg in typing.get_args(annotation) or (annotation,):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
        inner = _table_type(arg) if typing.get_args(arg) else None
        if inner is not None:
            return inner
    return None


def _message(model: type[BaseModel], doc: dict, err: dict, where_of) -> str:
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith(("function-", "list["))))
    # union members (str | VolumeMesh) add their type names to the location: drop them
    loc = tuple(p for p in loc if p not in ("str", "int", "float", "bool", "VolumeMesh", "MeshPatch"))
    where, rest = where_of(doc, loc)
    prefix = f"{where}: " if where else ""
    if err["type"] == "extra_forbidden":
        key = str(rest[-1]) if rest else str(loc[-1])
        allowed = _allowed(model, loc[:-1])
        near = difflib.get_close_matches(key, allowed, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(map(repr, near))}?" if near else ""
        table = _key_text(rest[:-1]) or where or "the file's top level"
        if not where and not rest[:-1]:
            table = "the top level"
        return f"{prefix}unknown key {key!r} in {table}{hint} (allowed: {', '.join(allowed)})"
    key = _key_text(rest) or where
    last = next((p for p in reversed(rest) if isinstance(p, str)), "")
    value = err.get("input")
    return f"{prefix}{key} must be {_expected(err, last)}, not {value!r:.80}"


def _check(model: type[BaseModel], doc: object, path: object, where_of, what: str) -> None:
    if not isinstance(doc, dict):
        raise InputError(f"{path}: not a TOML table")
    try:
        model.model_validate(doc)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        # one message per problem; unions report each member: keep the most specific
        first = min(errors, key=lambda e: (e["type"] != "extra_forbidden", -len(e["loc"])))
        more = len({tuple(e["loc"][:2]) for e in errors}) - 1
        tail = f" (and {more} more problem{'s' if more > 1 else ''})" if more > 0 else ""
        raise InputError(
            f"{path}: {_message(model, doc, dict(first), where_of)}{tail}; see {what} for the format"
        ) from None


def check_manifest(doc: object, path: object) -> None:
    """Raises InputError unless ``doc`` (a parsed manifest) follows :class:`Manifest`."""
    _check(Manifest, doc, path, _manifest_where, "musdisc.io.manifest")


def check_study(doc: object, path: object) -> None:
    """Raises InputError unless ``doc`` (a parsed study file) follows :class:`StudyFile`."""
    _check(StudyFile, doc, path, _study_where, "musdisc.studies.study_file")
