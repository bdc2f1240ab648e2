"""Readers of input files: dataset manifests (TOML), NMSBuilder files, meshes and point files.

Everything returned is in SI units (metres); each reader is told the units of its file.
"""

from __future__ import annotations

from pathlib import Path

from musdisc.errors import InputError, MissingFileError
from musdisc.io.manifest import load_manifest
from musdisc.io.mesh.reader import check_units, mesh_volume, read_mesh
from musdisc.io.nms import NmsFile, load_nms_dataset, read_nms
from musdisc.io.paths import is_dir, is_file, shared_data_dir
from musdisc.io.points import read_points_csv
from musdisc.io.tlem import TABLE_FILES, is_tlem_folder, load_tlem_dataset, read_tlem
from musdisc.model import Dataset

__all__ = [
    "NmsFile",
    "check_units",
    "load_dataset",
    "load_manifest",
    "load_nms_dataset",
    "load_tlem_dataset",
    "mesh_volume",
    "read_mesh",
    "read_nms",
    "read_points_csv",
    "read_tlem",
    "shared_data_dir",
]


def load_dataset(path: str | Path) -> Dataset:
    """Load a dataset: a ``.toml`` manifest (see :mod:`musdisc.io.manifest`), an NMSBuilder
    ``.nms`` file (muscles found by the ``LC_SET_Ori/Ins_<k>_<muscle>`` cloud names, see
    :func:`musdisc.io.nms.load_nms_dataset`) or the TLEM 2.0 folder (the one holding
    ``tables_csv/``, see :func:`musdisc.io.tlem.load_tlem_dataset`). Coordinates in the Dataset
    are in metres.
    """
    path = Path(path)
    if is_dir(path, "dataset"):
        if is_tlem_folder(path):
            return load_tlem_dataset(path)
        raise InputError(
            f"{path} is a folder but not a TLEM 2.0 folder (no tables_csv/{TABLE_FILES['A3']}); give "
            "a .toml manifest, an NMSBuilder .nms file or the tlem2 folder"
        )
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".nms"):
        raise InputError(
            f"{path}: cannot tell what kind of dataset this is from {path.suffix!r}; give a "
            ".toml manifest, an NMSBuilder .nms file or the TLEM 2.0 folder (tlem2/)"
        )
    if not is_file(path, "dataset file"):
        raise MissingFileError(f"dataset file {path} does not exist; check the path")
    if suffix == ".toml":
        return load_manifest(path)
    return load_nms_dataset(path)
