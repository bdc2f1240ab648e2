"""Whole-run output: a run is written into a temporary folder beside its target and swapped in.

Every command that writes a folder (``convergence``, ``report``, ``gait``, ``study``, ``demo``) does
so through :func:`run_output`::

    with run_output(out, option="--out") as tmp:
        ...write every file of the run into tmp...

On success the temporary folder's entries replace ``out``'s (a new ``out`` is the temporary folder
renamed; in an existing one, each file or folder the run wrote is renamed in after its old namesake
is renamed aside, and the old ones are deleted at the end; files the run did not write stay); on
any failure the temporary folder is deleted and ``out`` is left exactly as it was, byte for byte. A
run therefore leaves either the complete previous results or the complete new ones, never a
mixture. An existing ``out`` stays the same folder: a symbolic link to it stays a link (the run
goes where it points), and a shell or process whose working folder it is (``musdisc report .``)
is not left in a deleted folder.

Single files (``lines --out``, ``momentarms --out``, ``build --osim``) are written with
:func:`musdisc.io.atomic.atomic_path`, which checks the target with :func:`check_output_file`.
A target that cannot be a folder (an existing file, a path under a file) or a file (an existing
folder, a path under a file) is an :class:`~musdisc.errors.InputError` naming the path and the fix,
raised before any work.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from musdisc.errors import InputError
from musdisc.io.paths import exists, is_dir, shown

__all__ = ["check_not_an_input", "check_output_dir", "check_output_file", "missing_parents", "run_output"]


def _file_ancestor(path: Path, option: str) -> Path | None:
    """The first existing ancestor of ``path`` that is not a folder (None: none is)."""
    for parent in path.absolute().parents:
        if exists(parent, option):
            return None if is_dir(parent, option) else parent
        if parent.is_symlink():  # a dangling link: nothing can be made under it
            return parent
    return None


#: bytes the temporary file or folder made beside an output adds to its name (``.NAME.xxxxxxxx.tmp``)
TEMP_AFFIX = 14


def _check_name(path: Path, option: str) -> None:
    """InputError if ``path``'s name with :data:`TEMP_AFFIX` would be too long for its file system."""
    limit = 255
    for parent in path.absolute().parents:
        if exists(parent, option):
            with contextlib.suppress(OSError, ValueError):
                limit = os.pathconf(parent, "PC_NAME_MAX")
            break
    n = len(os.fsencode(path.name))
    if n + TEMP_AFFIX > limit:
        raise InputError(
            f"{option} {shown(path)}: the name has {n} bytes; with the {TEMP_AFFIX} of the temporary "
            f"written beside it first, that is over the file system's {limit} per name: give a shorter name"
        )


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """``path`` as an output folder: new, or an existing folder. Raises InputError otherwise."""
    path = Path(path)
    if str(path) == "":
        raise InputError(f"{option} is empty; give the folder to write the results into")
    if exists(path, option) and not is_dir(path, option):
        raise InputError(
            f"{option} {path} is an existing file, not a folder: give {option} a new folder (or the "
            "folder of a previous run), or move the file away"
        )
    bad = _file_ancestor(path, option)
    if bad is not None:
        raise InputError(
            f"{option} {path}: {bad} is a file, so no folder can be made under it: give {option} a "
            "path whose parents are folders"
        )
    _check_name(path, option)
    return path


def check_output_file(path: str | os.PathLike, option: str = "--out", example: str = "out.csv") -> Path:
    """``path`` as an output file: new, or an existing file. Raises InputError otherwise."""
    text = os.fspath(path)  # before Path(), which drops a trailing slash
    path = Path(path)
    if text == "":
        raise InputError(f"{option} is empty; give the file to write")
    if is_dir(path, option) or text.endswith(("/", os.sep)):
        raise InputError(
            f"{option} {text} is a folder, not a file: give {option} a file name (for example "
            f"{Path(text) / example})"
        )
    bad = _file_ancestor(path, option)
    if bad is not None:
        raise InputError(
            f"{option} {path}: {bad} is a file, so no file can be made under it: give {option} a "
            "path whose parents are folders"
        )
    _check_name(path, option)
    return path


def check_not_an_input(
    path: str | os.PathLike, option: str, inputs: Iterable[tuple[str, str | os.PathLike]]
) -> None:
    """InputError if the output file ``path`` is one of the command's ``inputs`` ((what it is, its
    path) pairs: the manifest, a points file, the base model, the motion), which the run would
    replace with its results. Inputs that do not exist (or cannot be looked at) are skipped."""
    if not os.path.lexists(path):
        return
    for what, inp in inputs:
        same = False
        with contextlib.suppress(OSError, ValueError):
            same = os.path.samefile(path, inp)
        if same:
            raise InputError(
                f"{option} {shown(Path(path))} is {what} ({shown(Path(inp))}), which this command "
                f"reads: the results would replace it; give {option} another file name"
            )


def missing_parents(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    for parent in path.absolute().parents:
        if parent.exists():
            break
        missing.append(parent)
    return missing[::-1]


def _permissions(folder: Path) -> None:
    """mkdtemp makes private folders; give the run's folder the usual permissions."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(folder, 0o777 & ~umask)


def _swap(tmp: Path, target: Path) -> None:
    """Puts the entries of ``tmp`` into ``target`` (renamed in whole when it does not exist); on a
    failure half-way every rename is undone, so that ``target`` is as before."""
    if not os.path.lexists(target):
        os.rename(tmp, target)
        return
    # entry by entry, so that target stays the same folder (a link to it, a process's working
    # folder in it); the old entries go aside and are deleted once every new one is in
    aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
    moved_aside: list[str] = []
    moved_in: list[str] = []
    try:
        for entry in sorted(tmp.iterdir()):
            dest = target / entry.name
            if os.path.lexists(dest):
                os.rename(dest, aside / entry.name)
                moved_aside.append(entry.name)
            os.rename(entry, dest)
            moved_in.append(entry.name)
    except BaseException:
        for name in reversed(moved_in):
            with contextlib.suppress(OSError):
                os.rename(target / name, tmp / name)
        for name in reversed(moved_aside):
            with contextlib.suppress(OSError):
                os.rename(aside / name, target / name)
        shutil.rmtree(aside, ignore_errors=True)
        raise
    shutil.rmtree(aside, ignore_errors=True)
    os.rmdir(tmp)


@contextlib.contextmanager
def run_output(target: str | os.PathLike, *, option: str = "--out") -> Iterator[Path]:
    """Yields an empty temporary folder beside ``target``; on success it replaces ``target``.

    On failure (any exception) the temporary folder is deleted, as are the missing parents of
    ``target`` that were made for it, and ``target`` is untouched. Files of an existing ``target``
    that the run does not write are kept. ``option`` names the target in messages."""
    # a symbolic link to a folder (or to where one is to be made): the run goes where it points
    target = Path(os.path.realpath(check_output_dir(target, option)))
    made = missing_parents(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        _permissions(tmp)
        yield tmp
        _swap(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for parent in reversed(made):
            with contextlib.suppress(OSError):
                parent.rmdir()  # only if still empty
        raise
