"""Atomic file output: write to a temporary file in the same folder, then rename.

A command that fails half-way therefore leaves either the old file or nothing, never a
partial file. An output that is a symbolic link stays one (the file it points to is replaced). A
target that cannot be a file (an existing folder, a path under a file) is an
InputError (:func:`musdisc.io.run_output.check_output_file`), and so is a target that is a file the
run read (:func:`musdisc.io.paths.reads_so_far`), checked just before the rename.

A process killed with no chance to clean up (SIGKILL) leaves its temporary ``.NAME.xxxxxxxx.tmp``;
beside it a marker ``.NAME.xxxxxxxx.own`` (written first: host, process id and start time, boot id)
lets the next write of ``NAME`` remove it once that process is gone
(:func:`musdisc.io.run_output.remove_stale_files`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from musdisc.errors import InputError
from musdisc.io.paths import reads_so_far, shown
from musdisc.io.run_output import (
    FILE_MARKER_SUFFIX,
    check_output_file,
    file_marker,
    missing_parents,
    remove_stale_files,
    run_temporaries,
    same_file,
)

__all__ = ["atomic_path", "write_bytes", "write_text"]


def _remove_empty(made: list[Path], *temporaries: Path) -> None:
    """Removes the ``temporaries`` and the folders in ``made`` (made for the output, outermost
    first) that are still empty: a failed write leaves no new folders behind."""
    for tmp in temporaries:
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
    if not made:
        remove_stale_files(path)  # the temporaries of killed writes of path
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp_path, marker = _temporary(path)
    except BaseException:
        _remove_empty(made)
        raise
    try:
        yield tmp_path
        _check_not_read(path)
        os.replace(tmp_path, path)
    except BaseException:
        _remove_empty(made, tmp_path, marker)
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
        marker.unlink(missing_ok=True)


def _temporary(path: Path) -> tuple[Path, Path]:
    """A new empty temporary file beside ``path`` (``.NAME.xxxxxxxx.tmp``, the usual permissions)
    and its marker (``.NAME.xxxxxxxx.own``), the marker made and written first, so that a process
    killed at any point leaves nothing a later write cannot tell is its."""
    umask = os.umask(0)
    os.umask(umask)
    for _ in range(100):
        fd, own = tempfile.mkstemp(prefix=f".{path.name}.", suffix=FILE_MARKER_SUFFIX, dir=path.parent)
        marker = Path(own)
        tmp = marker.with_name(marker.name[: -len(FILE_MARKER_SUFFIX)] + ".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(file_marker(tmp, path))
            made = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666 & ~umask)
        except FileExistsError:  # that name's temporary is someone else's: another name
            marker.unlink(missing_ok=True)
            continue
        except BaseException:
            marker.unlink(missing_ok=True)
            raise
        os.close(made)
        return tmp, marker
    raise FileExistsError(f"no free temporary name beside {path}")


def _check_not_read(path: Path) -> None:
    """InputError if the file ``path`` is one the run read (outside its own temporary folders):
    writing it would replace the run's input with its results."""
    if not os.path.lexists(path):
        return
    temps = tuple(t + os.sep for t in run_temporaries())
    for what, inp in reads_so_far():
        if temps and os.path.realpath(inp).startswith(temps):
            continue  # a file the run wrote and read back
        if same_file(path, inp):
            raise InputError(
                f"{shown(path)}: this run writes its {path.name} there, and that is the "
                f"{what.removeprefix('the ')} it reads ({shown(inp)}): the results would replace it; "
                "give the output another folder or name, or move the input"
            )


def write_text(path: str | os.PathLike, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)
