"""Atomic file output: write to a temporary file in the same folder, then rename.

A command that fails half-way therefore leaves either the old file or nothing, never a
partial file. An output that is a symbolic link stays one (the file it points to is replaced). A
target that cannot be a file (an existing folder, a path under a file) is an
InputError (:func:`musdisc.io.run_output.check_output_file`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from musdisc.io.run_output import check_output_file, missing_parents

__all__ = ["atomic_path", "write_bytes", "write_text"]


def _remove_empty(made: list[Path], tmp: Path | None = None) -> None:
    """Removes the temporary ``tmp`` and the folders in ``made`` (made for the output, outermost
    first) that are still empty: a failed write leaves no new folders behind."""
    if tmp is not None:
        with contextlib.suppress(OSError):
            tmp.unlink()
    for parent in reversed(made):
        with contextlib.suppress(OSError):
            parent.rmdir()  # only if still empty


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yields a temporary path next to ``path``; renames it to ``path`` if the block succeeds. On a
    failure the temporary is deleted, as are the missing parents of ``path`` that were made for it."""
    # a symbolic link stays one: the file it points to is replaced (the temporary goes beside that)
    path = Path(os.path.realpath(check_output_file(path, "output file")))
    made = missing_parents(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except BaseException:
        _remove_empty(made)
        raise
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        _remove_empty(made, tmp_path)
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | os.PathLike, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)
