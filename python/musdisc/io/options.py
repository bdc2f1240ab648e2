"""Validators of the command line's options: one ``argparse`` ``type=`` per kind of value.

Each turns the text of an option into its value or raises :class:`argparse.ArgumentTypeError`
with the range and the reason, so that ``musdisc CMD: error: argument -n: ...`` (exit status 2)
is printed before any work. Counts are bounded by what a run can hold in memory: a line of action
costs about :data:`BYTES_PER_LINE` bytes through sampling, the generalised force matrix and the
outputs, and no more than :data:`MAX_LINES` lines per muscle are made (1 line per 0.01 mm of a
1 m attachment; the large representation is 1 line/mm).
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable

from musdisc.errors import InputError

__all__ = [
    "BYTES_PER_LINE",
    "MAX_DENSITIES",
    "MAX_DENSITY_PER_MM",
    "MAX_LINES",
    "WORKERS_PER_CORE",
    "count",
    "densities",
    "density",
    "finite",
    "input_path",
    "max_workers",
    "output_dir",
    "output_file",
    "positive",
    "tolerance",
    "workers",
]

#: Lines of one muscle a command makes at most.
MAX_LINES = 100_000
#: Bytes one line of action takes through sampling, the A matrix and the outputs (an upper estimate).
BYTES_PER_LINE = 2_000
#: Lines per mm of the longest attachment dimension at most (the large representation is 1).
MAX_DENSITY_PER_MM = 10.0
#: Densities in one sweep at most.
MAX_DENSITIES = 10_000
#: Worker processes of a local cluster at most, per core (and at least this many on any machine).
WORKERS_PER_CORE = 8


def _available_bytes() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB" if b >= 1e8 else f"{b / 1e6:.3g} MB"


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be a number; got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{what} must be a finite number; got {text!r}")
    return v


def lines_memory(n: float) -> str | None:
    """Why ``n`` lines of one muscle cannot be made (None: they can)."""
    need = n * BYTES_PER_LINE
    if n > MAX_LINES:
        return (
            f"{n:.4g} lines would need about {_gb(need)} ({BYTES_PER_LINE} bytes per line); at most "
            f"{MAX_LINES} lines per muscle are made (1 line per 0.01 mm of a 1 m attachment)"
        )
    avail = _available_bytes()
    if avail is not None and need > avail / 2:
        return f"{n:.4g} lines would need about {_gb(need)}, more than half the free memory ({_gb(avail)})"
    return None


def count(text: str) -> int:
    """A number of lines: a whole number from 1 to :data:`MAX_LINES` (``1e3`` is accepted)."""
    v = _number(text, "the number of lines")
    if v != int(v):
        raise argparse.ArgumentTypeError(f"the number of lines must be a whole number; got {text!r}")
    if v < 1:
        raise argparse.ArgumentTypeError(
            f"the number of lines must be at least 1 (1 = centroid to centroid); got {text!r}"
        )
    why = lines_memory(v)
    if why is not None:
        raise argparse.ArgumentTypeError(f"{text!r}: {why}")
    return int(v)


def density(text: str) -> float:
    """Lines per mm: above 0, at most :data:`MAX_DENSITY_PER_MM`."""
    v = _number(text, "the density")
    if not 0 < v <= MAX_DENSITY_PER_MM:
        raise argparse.ArgumentTypeError(
            f"the density must be above 0 and at most {MAX_DENSITY_PER_MM:g} lines per mm of the "
            f"longest attachment dimension (the large representation is 1 line/mm); got {text!r}"
        )
    return v


def densities(text: str) -> list[float]:
    """'0.01:1.0:0.01' (start:stop:step, inclusive) or '0.05,0.1,0.2'; each a :func:`density`."""
    form = "densities must be start:stop:step (e.g. 0.01:1:0.01) or a comma list (e.g. 0.05,0.1)"
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise argparse.ArgumentTypeError(f"{form}; got {text!r}")
        try:
            a, b, s = (_number(x, "a density") for x in parts)
        except argparse.ArgumentTypeError as e:
            raise argparse.ArgumentTypeError(f"{form}; got {text!r} ({e})") from None
        if s <= 0:
            raise argparse.ArgumentTypeError(f"the step of --densities must be above 0; got {text!r}")
        if b < a:
            raise argparse.ArgumentTypeError(f"--densities start:stop:step needs start <= stop; got {text!r}")
        k = int(round((b - a) / s))
        if k + 1 > MAX_DENSITIES:
            raise argparse.ArgumentTypeError(
                f"{text!r} gives {k + 1} densities; at most {MAX_DENSITIES} (use a larger step)"
            )
        values = [round(a + i * s, 10) for i in range(k + 1)]
    else:
        values = []
        for x in text.split(","):
            if x.strip():
                try:
                    values.append(_number(x, "a density"))
                except argparse.ArgumentTypeError as e:
                    raise argparse.ArgumentTypeError(f"{form}; got {text!r} ({e})") from None
        if not values:
            raise argparse.ArgumentTypeError(f"{form}; got {text!r}")
        if len(values) > MAX_DENSITIES:
            raise argparse.ArgumentTypeError(f"{len(values)} densities; at most {MAX_DENSITIES}")
    for v in values:
        if not 0 < v <= MAX_DENSITY_PER_MM:
            raise argparse.ArgumentTypeError(
                f"every density must be above 0 and at most {MAX_DENSITY_PER_MM:g} lines per mm; "
                f"{v:g} in {text!r} is not"
            )
    return values


def tolerance(text: str) -> float:
    """A relative error: above 0, below 1."""
    v = _number(text, "the tolerance")
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(
            f"the tolerance is a relative error above 0 and below 1 (0.05 = 5%); got {text!r}"
        )
    return v


def max_workers() -> int:
    """The most worker processes a local cluster may start here: :data:`WORKERS_PER_CORE` per core,
    at least that many."""
    return WORKERS_PER_CORE * max(os.cpu_count() or 1, 1)


def workers(text: str) -> int:
    """A number of local worker processes: 0 (in this process, no Dask) up to :func:`max_workers`."""
    v = _number(text, "the number of workers")
    if v != int(v) or v < 0:
        raise argparse.ArgumentTypeError(
            f"the number of workers must be a whole number >= 1, or 0 to run without Dask; got {text!r}"
        )
    limit = max_workers()
    if v > limit:
        raise argparse.ArgumentTypeError(
            f"{text!r} worker processes: at most {limit} here ({WORKERS_PER_CORE} per core: more only "
            "wait for the cores, each holding the model and the trials in memory); give fewer, or "
            "--scheduler a Dask cluster's address"
        )
    return int(v)


def finite(what: str) -> Callable[[str], float]:
    """A finite number (a time)."""

    def parse(text: str) -> float:
        return _number(text, what)

    parse.__name__ = what  # argparse names the type in its messages
    return parse


def positive(what: str) -> Callable[[str], float]:
    """A finite number above 0 (a frequency)."""

    def parse(text: str) -> float:
        v = _number(text, what)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{what} must be above 0; got {text!r}")
        return v

    parse.__name__ = what
    return parse


def output_dir(option: str) -> Callable[[str], str]:
    """An output folder: new or an existing folder (not a file, not under a file)."""
    from musdisc.io.run_output import check_output_dir

    def parse(text: str) -> str:
        try:
            check_output_dir(text, option)
        except InputError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text

    parse.__name__ = "output folder"
    return parse


def input_path(option: str, kind: str = "", example: str = "") -> Callable[[str], str]:
    """An input file or folder the operating system can look at: a name too long for the file
    system, a loop of symbolic links or a folder that may not be searched is refused here, naming
    ``option`` (:func:`musdisc.io.paths.exists`); so is a folder where ``kind`` is "file" and a
    file where it is "folder" (``example`` says what to give). A path that does not exist is left
    to its reader, which names what kind of file it wanted."""
    from musdisc.io.paths import exists, is_dir

    def parse(text: str) -> str:
        try:
            there = exists(text, option)
            folder = there and is_dir(text, option)
        except InputError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        if there and kind == "file" and folder:
            raise argparse.ArgumentTypeError(f"{text} is a folder, not a file: give {example}")
        if there and kind == "folder" and not folder:
            raise argparse.ArgumentTypeError(f"{text} is a file, not a folder: give {example}")
        return text

    parse.__name__ = "input path"
    return parse


def output_file(option: str, example: str = "out.csv") -> Callable[[str], str]:
    """An output file: new or an existing file (not a folder, not under a file)."""
    from musdisc.io.run_output import check_output_file

    def parse(text: str) -> str:
        try:
            check_output_file(text, option, example)
        except InputError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text

    parse.__name__ = "output file"
    return parse
