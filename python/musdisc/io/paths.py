"""Where the shared test data is, ``${VAR}`` expansion of paths in manifests, and the one guard
every reader and command-line argument uses to look at and read a path the user gave.

:func:`is_file`, :func:`is_dir`, :func:`exists`, :func:`read_bytes` and :func:`read_text` behave
like their :class:`pathlib.Path` namesakes, except that a path the operating system refuses to look
at (a name too long for the file system, a loop of symbolic links, a folder on the way that may not
be searched, a NUL character) is an :class:`InputError` naming what the path is (the file's role,
the manifest key or the option) and the fix, never an ``OSError``; a file that does not exist is
``False`` for the tests and a :class:`MissingFileError` for the reads.

Inside :func:`recording_reads` (the command line runs every command inside it) each file read
through :func:`read_bytes` and :func:`read_text`, and each one given to :func:`note_read` (the
readers of other libraries: STL, .npz, .mat), is noted, so that a run's output never replaces a
file the run read (:func:`musdisc.io.run_output.check_outputs`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
from collections.abc import Iterator
from contextvars import ContextVar
from pathlib import Path

from musdisc.errors import InputError, MissingFileError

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


# ----------------------------------------------------------------------------- the path guard

#: errors that mean "there is no such file" (a missing name, or a file where a folder should be)
_ABSENT = (errno.ENOENT, errno.ENOTDIR)


def shown(path: str | os.PathLike[str]) -> str:
    """``path`` for a message: as it is, or its start and end when it is over 160 characters."""
    text = os.fspath(path)
    if len(text) <= 160:
        return text
    return f"{text[:60]}...{text[-40:]} ({len(text)} characters)"


def path_error(path: str | os.PathLike[str], what: str, exc: OSError | ValueError) -> InputError:
    """The :class:`InputError` for an ``OSError`` (or the ``ValueError`` of a NUL character) met
    looking at or reading ``path``, which is ``what`` (e.g. "motion file", "--ik"): the reason and
    the fix. A file that does not exist gives a :class:`MissingFileError`."""
    where = f"{what} {shown(path)}"
    if isinstance(exc, ValueError):
        return InputError(f"{where}: the path contains a NUL character or cannot be encoded; "
                          "write the path out without it")
    code = exc.errno
    if code in _ABSENT:
        return MissingFileError(f"{where} does not exist; check the path")
    if code == errno.ENAMETOOLONG:
        parts = [len(os.fsencode(p)) for p in Path(path).parts] or [0]
        return InputError(
            f"{where}: the path is too long for the file system (its longest name has {max(parts)} "
            f"bytes, the whole path {len(os.fsencode(os.fspath(path)))}; most file systems allow 255 "
            "bytes per name and 4096 per path); shorten the name or give a shorter path"
        )
    if code == errno.ELOOP:
        return InputError(f"{where}: symbolic links on the path form a loop (or too many links); fix "
                          "the link or give the file's real path")
    if code in (errno.EACCES, errno.EPERM):
        return InputError(f"{where}: permission denied (the file or a folder on the way may not be "
                          "read); change its permissions or give another path")
    if code == errno.EISDIR:
        return InputError(f"{where} is a folder, not a file; give the file's path")
    reason = exc.strerror or type(exc).__name__
    return InputError(f"{where}: {reason} (errno {code}); check the path")


def _stat(path: Path, what: str) -> os.stat_result | None:
    """``os.stat(path)`` (links followed); None if there is no such file; InputError otherwise."""
    try:
        return os.stat(path)
    except OSError as exc:
        if exc.errno in _ABSENT:
            return None
        raise path_error(path, what, exc) from None
    except ValueError as exc:  # an embedded NUL character
        raise path_error(path, what, exc) from None


def exists(path: str | os.PathLike[str], what: str) -> bool:
    """Whether ``path`` exists (links followed); InputError (naming ``what``) if it cannot be looked at."""
    return _stat(Path(path), what) is not None


def is_file(path: str | os.PathLike[str], what: str) -> bool:
    """Whether ``path`` is a regular file (links followed); InputError if it cannot be looked at."""
    st = _stat(Path(path), what)
    return st is not None and stat.S_ISREG(st.st_mode)


def is_dir(path: str | os.PathLike[str], what: str) -> bool:
    """Whether ``path`` is a folder (links followed); InputError if it cannot be looked at."""
    st = _stat(Path(path), what)
    return st is not None and stat.S_ISDIR(st.st_mode)


#: (what, path) of the files read inside :func:`recording_reads` (None: not recording)
_READS: ContextVar[list[tuple[str, Path]] | None] = ContextVar("musdisc_reads", default=None)


@contextlib.contextmanager
def recording_reads() -> Iterator[list[tuple[str, Path]]]:
    """Notes the files read inside (what they are, their path) in the list it yields."""
    reads: list[tuple[str, Path]] = []
    token = _READS.set(reads)
    try:
        yield reads
    finally:
        _READS.reset(token)


def note_read(path: str | os.PathLike[str], what: str) -> None:
    """Notes that ``path`` (``what``: "motion file", "the model", ...) is an input of the run being
    recorded (:func:`recording_reads`; nothing outside it)."""
    reads = _READS.get()
    if reads is not None and os.fspath(path) != "":
        reads.append((what, Path(path)))


def reads_so_far() -> list[tuple[str, Path]]:
    """The files noted so far by the :func:`recording_reads` around the caller ([] outside one)."""
    return list(_READS.get() or ())


def read_bytes(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of the file ``path``; MissingFileError or InputError (naming ``what``) on an OSError."""
    note_read(path, what)
    try:
        return Path(path).read_bytes()
    except (OSError, ValueError) as exc:
        raise path_error(path, what, exc) from None


def read_text(path: str | os.PathLike[str], what: str, encoding: str = "utf-8") -> str:
    """The text of the file ``path``, newlines translated as :meth:`Path.read_text` does
    (``UnicodeDecodeError`` propagates for the reader to name);
    MissingFileError or InputError (naming ``what``) on an OSError."""
    note_read(path, what)
    try:
        return Path(path).read_text(encoding=encoding)
    except (OSError, ValueError) as exc:
        if isinstance(exc, UnicodeDecodeError):
            raise
        raise path_error(path, what, exc) from None
