"""Readers of input files: dataset manifests (TOML), NMSBuilder files, meshes and point files.

Everything returned is in SI units (metres); each reader is told the units of its file.
"""

from __future__ import annotations

from pathlib import Path

from musdisc.dataset import Dataset
from musdisc.errors import InputError, MissingFileError
from musdisc.io.manifest import load_manifest
from musdisc.io.mesh import check_units, mesh_volume, read_mesh
from musdisc.io.nms import NmsFile, load_nms_dataset, read_nms
from musdisc.io.paths import shared_data_dir
from musdisc.io.points import read_points_csv

__all__ = [
    "NmsFile",
    "check_units",
    "load_dataset",
    "load_manifest",
    "load_nms_dataset",
    "mesh_volume",
    "read_mesh",
    "read_nms",
    "read_points_csv",
    "shared_data_dir",
]


def load_dataset(path: str | Path) -> Dataset:
    """Load a dataset: a ``.toml`` manifest (see :mod:`musdisc.io.manifest`) or an NMSBuilder
    ``.nms`` file (muscles found by the ``LC_SET_Ori/Ins_<k>_<muscle>`` cloud names, see
    :func:`musdisc.io.nms.load_nms_dataset`). Coordinates in the Dataset are in metres.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".nms"):
        raise InputError(
            f"{path}: cannot tell what kind of dataset this is from {path.suffix!r}; give a "
            ".toml manifest or an NMSBuilder .nms file"
        )
    if not path.is_file():
        raise MissingFileError(f"dataset file {path} does not exist; check the path")
    if suffix == ".toml":
        return load_manifest(path)
    return load_nms_dataset(path)
