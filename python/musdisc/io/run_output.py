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

An entry of the run whose namesake in ``out`` is a file the run read (or a folder holding one:
``--out DIR`` where DIR holds the study's model named like a level model, the motion in
``DIR/figures/``) would replace that input: :func:`check_outputs` refuses it, naming both, before
anything is renamed (the command line checks the names it knows before the work, too). The run's
inputs are the files read inside :func:`musdisc.io.paths.recording_reads`.

A run killed with no chance to clean up (SIGKILL, the machine's out-of-memory killer, a power
cut) leaves its temporary folder beside the target. Each temporary folder therefore holds a marker
file (:data:`MARKER`: the folder's and the target's names, the host, the process id, its start time
and the boot's id), and the next run into the same target removes the temporary folders of that
target whose marker says they belong to a process of this host that no longer runs
(:func:`remove_stale`). A folder without a readable marker that matches, or of another host, or of
a process still running, is never touched.

Single files (``lines --out``, ``momentarms --out``, ``build --osim``, and every file a Monte
Carlo run writes into its ``--out``) are written with :func:`musdisc.io.atomic.atomic_path`, which
checks the target with :func:`check_output_file`, writes a temporary file beside it and renames it
over the target. Its marker cannot go inside the file (that is the output), so it is a file of its
own beside it (``.NAME.xxxxxxxx.own`` for ``.NAME.xxxxxxxx.tmp``, written before the temporary is
made), and the next write of the same target removes a dead process's pair
(:func:`remove_stale_files`), as for folders. Just before the rename the target is checked against
the files the run read (:func:`musdisc.io.paths.reads_so_far`, outside the run's own temporary
folders): a run never writes a file over one of its inputs.
A target that cannot be a folder (an existing file, a path under a file) or a file (an existing
folder, a path under a file) is an :class:`~musdisc.errors.InputError` naming the path and the fix,
raised before any work.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import re
import shutil
import socket
import stat
import tempfile
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

from musdisc.errors import InputError, MusdiscWarning
from musdisc.io.paths import exists, is_dir, reads_so_far, shown

__all__ = [
    "MARKER",
    "StaleOutputWarning",
    "check_not_an_input",
    "check_output_dir",
    "check_output_file",
    "check_outputs",
    "missing_parents",
    "remove_stale",
    "remove_stale_files",
    "run_output",
    "run_temporaries",
    "same_file",
]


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
        if same_file(path, inp):
            raise InputError(
                f"{option} {shown(Path(path))} is {what} ({shown(Path(inp))}), which this command "
                f"reads: the results would replace it; give {option} another file name"
            )


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True if ``a`` and ``b`` are the same existing file (False when either cannot be looked at)."""
    with contextlib.suppress(OSError, ValueError):
        return os.path.samefile(a, b)
    return False


def _replaces(dest: Path, inp: Path) -> bool:
    """True if renaming ``dest`` aside (and deleting it) would take the input ``inp`` away: it is
    the same file, or a folder (not a link to one) that holds it."""
    if same_file(dest, inp):
        return True
    try:
        if not stat.S_ISDIR(os.lstat(dest).st_mode):
            return False
        inside = os.path.realpath(inp)
        folder = os.path.realpath(dest)
    except (OSError, ValueError):
        return False
    return inside.startswith(folder.rstrip(os.sep) + os.sep)


def check_outputs(
    target: str | os.PathLike,
    names: Iterable[str],
    option: str = "--out",
    inputs: Iterable[tuple[str, str | os.PathLike]] = (),
    *,
    skip: Path | None = None,
) -> None:
    """InputError if one of the entries ``names`` a run writes into the folder ``target`` would
    replace one of its inputs: ``inputs`` ((what, path) pairs) and the files read so far
    (:func:`musdisc.io.paths.reads_so_far`), except those under ``skip`` (the run's temporary
    folder: files it wrote and read back)."""
    target = Path(target)
    if not is_dir(target, option):
        return  # a new folder replaces nothing
    seen: dict[Path, str] = {}  # each input once (a model read by several steps), as first named
    skip_real = os.path.realpath(skip) + os.sep if skip is not None else None
    for what, inp in [*inputs, *reads_so_far()]:
        p = Path(inp)
        if skip_real is not None and os.path.realpath(p).startswith(skip_real):
            continue
        seen.setdefault(p, what.removeprefix("the "))
    if not seen:
        return
    for name in names:
        dest = target / name
        if not os.path.lexists(dest):
            continue
        for inp, what in seen.items():
            if _replaces(dest, inp):
                same = os.path.realpath(dest) == os.path.realpath(inp)
                inside = "" if same else f", which holds {shown(inp)}"
                raise InputError(
                    f"{option} {shown(target)}: this run writes {name} there, and {shown(dest)}{inside} is "
                    f"the {what} it reads ({shown(inp)}): the results would replace it; give {option} "
                    f"another folder, or move the input out of {shown(target)}"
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


#: the marker file in a run's temporary folder (and in the folder the old entries go aside to)
MARKER = ".musdisc-run"
#: what the marker's "tool" says
_TOOL = "musdisc run_output"
#: the names of the temporaries beside a target NAME: mkdtemp's ``.NAME.xxxxxxxx.tmp`` / ``.old``
_TEMP_NAME = r"\.{name}\.[A-Za-z0-9_]{{8}}\.(?:tmp|old)"
#: the marker beside a temporary file ``.NAME.xxxxxxxx.tmp`` (musdisc.io.atomic): mkstemp's
#: ``.NAME.xxxxxxxx.own``
FILE_MARKER_SUFFIX = ".own"
_FILE_MARKER_NAME = r"\.{name}\.[A-Za-z0-9_]{{8}}\.own"
#: the temporary folders of the runs under way in this context (run_output): files a run wrote
#: there and read back are not inputs a later write could replace
_RUN_TEMPS: contextvars.ContextVar[tuple[str, ...]] = contextvars.ContextVar("musdisc_run_temps", default=())


def run_temporaries() -> tuple[str, ...]:
    """The real paths of the temporary folders of the :func:`run_output` blocks around the caller."""
    return _RUN_TEMPS.get()


class StaleOutputWarning(MusdiscWarning):
    """The temporary folder (or file) of an earlier run that was killed (its process is gone) was
    removed."""


def _read_small(path: str, limit: int = 1 << 20) -> str | None:
    """The text of a small file (None: unreadable or larger than ``limit``)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError:
        return None
    return data.decode("utf-8", "replace") if len(data) <= limit else None


def _boot_id() -> str | None:
    text = _read_small("/proc/sys/kernel/random/boot_id")
    return text.strip() if text else None


def _process_start(pid: int) -> tuple[str, str] | None:
    """(state, start time in clock ticks after boot) of process ``pid`` from /proc (None: not
    readable, e.g. not Linux or no such process)."""
    text = _read_small(f"/proc/{pid}/stat")
    if not text or ")" not in text:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) ": state is field 3
    return (fields[0], fields[19]) if len(fields) > 19 else None


def _marker(folder: Path, target: Path) -> dict:
    """The marker of the temporary ``folder`` (or file) beside ``target``: "folder" is the
    temporary's name."""
    pid = os.getpid()
    start = _process_start(pid)
    return {
        "tool": _TOOL,
        "folder": folder.name,
        "target": target.name,
        "host": socket.gethostname(),
        "pid": pid,
        "start": start[1] if start else None,
        "boot": _boot_id(),
    }


def _mark(folder: Path, target: Path) -> None:
    """Writes the marker that lets a later run tell the folder is a dead run's (:func:`remove_stale`)."""
    (folder / MARKER).write_text(json.dumps(_marker(folder, target)), encoding="utf-8")


def file_marker(tmp: Path, target: Path) -> str:
    """The text of the marker beside the temporary file ``tmp`` of ``target`` (musdisc.io.atomic)."""
    return json.dumps(_marker(tmp, target))


def _pid_gone(pid: int, start: str | None) -> bool:
    """True if no process ``pid`` runs on this host, or the one that does is another process
    (another start time) or a zombie; False when it may be the one that wrote the marker."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass  # it runs, as another user
    except (OSError, OverflowError, ValueError):
        return False  # cannot tell
    now = _process_start(pid)
    if now is None:
        return False
    state, started = now
    return state in ("Z", "X") or (start is not None and started != start)


def _is_stale(folder: Path, target: Path) -> dict | None:
    """The marker of ``folder`` if it is a temporary of ``target`` made by a run on this host whose
    process no longer runs; None for anything else (kept)."""
    try:
        st = os.lstat(folder)
    except OSError:
        return None
    if not stat.S_ISDIR(st.st_mode):  # a link or a file: not ours
        return None
    return _stale_marker(folder / MARKER, folder.name, target)


def _stale_marker(marker: Path, name: str, target: Path) -> dict | None:
    """The content of ``marker`` if it is a regular file saying that the temporary ``name`` of
    ``target`` was made by a process of this host that no longer runs; None for anything else."""
    try:
        mst = os.lstat(marker)
    except OSError:
        return None
    if not stat.S_ISREG(mst.st_mode) or mst.st_size > 4096:
        return None
    text = _read_small(str(marker), 4096)
    try:
        m = json.loads(text) if text else None
    except ValueError:
        return None
    if not isinstance(m, dict) or m.get("tool") != _TOOL:
        return None
    if m.get("folder") != name or m.get("target") != target.name:
        return None
    pid = m.get("pid")
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0 or m.get("host") != socket.gethostname():
        return None
    boot = _boot_id()
    if boot is not None and isinstance(m.get("boot"), str) and m["boot"] != boot:
        return m  # written before the last boot: that process is gone
    if pid == os.getpid():
        return None  # ours (another run into the same target in this process)
    start = m.get("start")
    return m if _pid_gone(pid, start if isinstance(start, str) else None) else None


def remove_stale(target: str | os.PathLike) -> list[Path]:
    """Removes the temporary folders beside ``target`` that runs into it left when they were killed
    with no chance to clean up (their marker names this host and a process that no longer runs);
    returns them. Anything else beside ``target`` is left alone. Each removal is a
    :class:`StaleOutputWarning`."""
    target = Path(target)
    removed = []
    for folder in _beside(target, _TEMP_NAME):
        m = _is_stale(folder, target)
        if m is None:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        if not os.path.lexists(folder):
            removed.append(folder)
            _warn_removed(folder, "folder", f"run into {shown(target)}", m)
    return removed


def _beside(target: Path, name_pattern: str) -> list[Path]:
    """The entries beside ``target`` whose names match ``name_pattern`` (a template of ``name``)."""
    pattern = re.compile(name_pattern.format(name=re.escape(target.name)))
    try:
        names = os.listdir(target.parent)
    except OSError:
        return []
    return [target.parent / n for n in sorted(names) if pattern.fullmatch(n)]


def _warn_removed(tmp: Path, kind: str, what: str, marker: dict) -> None:
    warnings.warn(
        f"removed {shown(tmp)}, the temporary {kind} of an earlier {what} (process {marker['pid']}) "
        "that was killed before it could clean up",
        StaleOutputWarning,
        stacklevel=4,
    )


def remove_stale_files(target: str | os.PathLike) -> list[Path]:
    """Removes the temporary files beside the file ``target`` that writes of it left when they
    were killed with no chance to clean up (musdisc.io.atomic: ``.NAME.xxxxxxxx.tmp`` whose marker
    ``.NAME.xxxxxxxx.own`` names this host and a process that no longer runs), with their markers;
    returns the temporaries. A temporary without such a marker, or that is not a regular file, is
    left alone (its marker, if stale, goes). Each removal is a :class:`StaleOutputWarning`."""
    target = Path(target)
    removed = []
    for marker in _beside(target, _FILE_MARKER_NAME):
        tmp = marker.with_name(marker.name[: -len(FILE_MARKER_SUFFIX)] + ".tmp")
        m = _stale_marker(marker, tmp.name, target)
        if m is None:
            continue
        try:
            regular = stat.S_ISREG(os.lstat(tmp).st_mode)
        except OSError:
            regular = False  # killed before the temporary was made: only the marker is left
        if regular:
            with contextlib.suppress(OSError):
                tmp.unlink()
        with contextlib.suppress(OSError):
            marker.unlink()
        if regular and not os.path.lexists(tmp):
            removed.append(tmp)
            _warn_removed(tmp, "file", f"write of {shown(target)}", m)
    return removed


def _swap(tmp: Path, target: Path, option: str = "--out") -> None:
    """Puts the entries of ``tmp`` into ``target`` (renamed in whole when it does not exist); on a
    failure half-way every rename is undone, so that ``target`` is as before. An entry that would
    replace an input of the run is an InputError before anything is renamed (:func:`check_outputs`)."""
    check_outputs(target, sorted(n for n in os.listdir(tmp) if n != MARKER), option, skip=tmp)
    if not os.path.lexists(target):
        (tmp / MARKER).unlink(missing_ok=True)
        os.rename(tmp, target)
        return
    # entry by entry, so that target stays the same folder (a link to it, a process's working
    # folder in it); the old entries go aside and are deleted once every new one is in
    aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
    moved_aside: list[str] = []
    moved_in: list[str] = []
    try:
        _mark(aside, target)
        for entry in sorted(tmp.iterdir()):
            if entry.name == MARKER:
                continue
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
    (tmp / MARKER).unlink(missing_ok=True)
    os.rmdir(tmp)


@contextlib.contextmanager
def run_output(target: str | os.PathLike, *, option: str = "--out") -> Iterator[Path]:
    """Yields a temporary folder beside ``target`` (empty but for :data:`MARKER`, which is not
    swapped in); on success it replaces ``target``. The temporary folders that killed runs into
    ``target`` left are removed first (:func:`remove_stale`).

    On failure (any exception) the temporary folder is deleted, as are the missing parents of
    ``target`` that were made for it, and ``target`` is untouched. Files of an existing ``target``
    that the run does not write are kept. ``option`` names the target in messages."""
    # a symbolic link to a folder (or to where one is to be made): the run goes where it points
    target = Path(os.path.realpath(check_output_dir(target, option)))
    made = missing_parents(target)
    if not made:
        remove_stale(target)  # the temporary folders of killed runs into target
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    token = _RUN_TEMPS.set((*_RUN_TEMPS.get(), os.path.realpath(tmp)))
    try:
        _permissions(tmp)
        _mark(tmp, target)
        yield tmp
        _swap(tmp, target, option)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for parent in reversed(made):
            with contextlib.suppress(OSError):
                parent.rmdir()  # only if still empty
        raise
    finally:
        _RUN_TEMPS.reset(token)
