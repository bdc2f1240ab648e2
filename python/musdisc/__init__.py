"""musdisc: discretise skeletal muscles into many lines of action and measure their effect.

SI units inside (m, N, N m, rad, s, Pa). The curated API (see README.md)::

    import musdisc
    ds = musdisc.load_dataset("examples/lhdl_hip.toml")
    core = musdisc.build(ds.muscle("gluteus_medius"))   # immutable, thread-safe Rust model
    y = musdisc.effect(ds.muscle("gluteus_medius"), 20)

Names are imported on first use, so ``import musdisc`` stays cheap (``__init__.pyi`` types
them). The subpackages, from the bottom layer up: :mod:`musdisc.errors`, :mod:`musdisc.model`,
:mod:`musdisc.signal`, :mod:`musdisc.io`, :mod:`musdisc.discretise`, :mod:`musdisc.multibody`,
:mod:`musdisc.gait`, :mod:`musdisc.studies`, :mod:`musdisc.report`, :mod:`musdisc.cli`.
"""

# pyright: reportUnsupportedDunderAll=false
# (the names in __all__ are imported lazily by __getattr__; __init__.pyi declares them)
from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("musdisc")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without installing
    __version__ = "0+unknown"

#: public name -> the module that defines it
_API = {
    "Area": "musdisc.model",
    "Dataset": "musdisc.model",
    "Mesh": "musdisc.model",
    "Muscle": "musdisc.model",
    "load_dataset": "musdisc.io",
    "read_osim": "musdisc.io.osim.reader",
    "read_motion": "musdisc.io.motion",
    "fit_area": "musdisc.discretise.fit",
    "classify": "musdisc.discretise.fit",
    "build": "musdisc.discretise.lines",
    "generate": "musdisc.discretise.lines",
    "effect": "musdisc.discretise.effect",
    "split": "musdisc.discretise.effect",
    "rank": "musdisc.discretise.effect",
    "matrix_a": "musdisc.discretise.effect",
    "KinematicModel": "musdisc.multibody.kinematics",
    "link_dataset": "musdisc.multibody.rom",
    "build_osim": "musdisc.multibody.export",
    "run_gait": "musdisc.gait.pipeline",
    "write_gait": "musdisc.gait.pipeline",
    "run_dataset": "musdisc.studies.chapter3",
    "load_study": "musdisc.studies.chapter4",
    "run_study": "musdisc.studies.chapter4",
    "write_report": "musdisc.report.convergence",
    "write_study_report": "musdisc.report.study",
    "write_gait_report": "musdisc.report.gait",
}

__all__ = [
    "__version__",
    "Area",
    "Dataset",
    "KinematicModel",
    "Mesh",
    "Muscle",
    "build",
    "build_osim",
    "classify",
    "effect",
    "fit_area",
    "generate",
    "link_dataset",
    "load_dataset",
    "load_study",
    "matrix_a",
    "rank",
    "read_motion",
    "read_osim",
    "run_dataset",
    "run_gait",
    "run_study",
    "split",
    "write_gait",
    "write_gait_report",
    "write_report",
    "write_study_report",
]

def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'musdisc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
