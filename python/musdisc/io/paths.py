"""Where the shared test data is, and ``${VAR}`` expansion of paths in manifests."""

from __future__ import annotations

import os
import re
from pathlib import Path

from musdisc.errors import InputError

#: environment variable naming the shared data folder
SHARED_DATA_ENV = "MUSDISC_SHARED_DATA"

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


def project_root() -> Path | None:
    """The source tree's root (the folder holding pyproject.toml and python/musdisc), if any.

    Found from this file when musdisc runs from its source tree (PYTHONPATH=python or an
    editable install), else by walking up from the current directory; None if neither works.
    """
    here = Path(__file__).resolve()
    candidates = [here.parents[3], *Path.cwd().resolve().parents]
    candidates.insert(1, Path.cwd().resolve())
    for c in candidates:
        if (c / "pyproject.toml").is_file() and (c / "python" / "musdisc").is_dir():
            return c
    return None


def shared_data_dir() -> Path:
    """The shared data folder: ``$MUSDISC_SHARED_DATA``, else ``<project root>/../shared/data``.

    The folder may not exist (callers check, and tests skip); without a project root the default
    is taken relative to the current directory.
    """
    env = os.environ.get(SHARED_DATA_ENV)
    if env:
        return Path(env).expanduser()
    root = project_root() or Path.cwd()
    return (root / ".." / "shared" / "data").resolve()


def user_path(text: str, where: str) -> Path:
    """``text`` as a path with a leading ``~`` or ``~user`` expanded; an :class:`InputError` naming
    ``where`` when that home folder is unknown (pathlib raises RuntimeError)."""
    try:
        return Path(text).expanduser()
    except RuntimeError:
        raise InputError(
            f"{where}: {text!r} starts with '~' but that user's home folder is unknown; write the path out"
        ) from None


def expand_vars(text: str, where: str) -> str:
    """Replace every ``${VAR}`` in ``text`` by the environment variable's value.

    ``${MUSDISC_SHARED_DATA}`` gets :func:`shared_data_dir`'s default when unset; any other unset
    variable is an :class:`InputError` naming ``where`` (the manifest and key).
    """

    def sub(m: re.Match[str]) -> str:
        name = m.group(1)
        if name == SHARED_DATA_ENV:
            return str(shared_data_dir())
        value = os.environ.get(name)
        if value is None:
            raise InputError(
                f"{where}: environment variable {name!r} in {text!r} is not set; set it or write "
                "the path out"
            )
        return value

    return _VAR.sub(sub, text)
