"""Run one fuzz target under atheris (libFuzzer): ``python tests/fuzz/run.py TARGET [options] [args]``.

Every input is written to a file in a work folder and read by the target's reader; any exception
that is not a :class:`musdisc.errors.MusdiscError` (including a ``PanicException`` from the Rust
core, a ``RecursionError`` or a ``MemoryError``) is a crash: atheris prints the traceback and
libFuzzer writes the input to ``--artifacts`` and exits non-zero, as it does for an abort, a
timeout (``--timeout`` seconds for one input) or memory beyond ``-rss_limit_mb``. Warnings are
ignored. The run stops after ``--runs`` executions or ``--max-time`` seconds, whichever is first;
libFuzzer's final ``stat::number_of_executed_units`` and ``stat::average_exec_per_sec`` lines give
the figures (``scripts/fuzz`` collects them).

Options: ``--corpus DIR`` keeps the corpus between runs (default: a temporary folder, seeded anew);
``--check-seeds`` reads each seed once and prints what it gives; other arguments go to libFuzzer
(e.g. a crash file to replay it, ``-minimize_crash=1 -runs=20000 crash-file`` to minimise it).
Without ``--workdir`` the run happens in a child process whose scratch folder is removed after it
(libFuzzer ends the process without Python's clean-up). The scratch folder is in ``/dev/shm`` when
there is one (``$FUZZ_SCRATCH`` overrides): every input is written to a file there before it is read,
and rewriting a file on a disk file system costs milliseconds (ext4 flushes a truncated file),
more than most readers take.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import traceback
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGET_NAMES = ("manifest", "study", "points", "nms", "vtk", "vtp", "stl", "osim", "motion", "loads")


def _parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("target", choices=TARGET_NAMES)
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("--max-time", type=int, default=600, help="seconds for the whole run")
    ap.add_argument("--timeout", type=int, default=10, help="seconds for one input")
    ap.add_argument("--artifacts", type=Path, default=None, help="folder for crashers")
    ap.add_argument("--corpus", type=Path, default=None, help="corpus folder kept between runs")
    ap.add_argument("--workdir", type=Path, default=None, help="scratch folder (default: a temporary one)")
    ap.add_argument("--check-seeds", action="store_true")
    ap.add_argument(
        "--self-test", choices=("exception", "abort"), default=None,
        help="check the crash detection: an input starting with CRASH raises ValueError or aborts",
    )
    return ap.parse_known_args(argv)


def _fuzz(args: argparse.Namespace, extra: list[str]) -> None:
    import atheris

    with atheris.instrument_imports(include=["musdisc"]):
        import musdisc.io
        import musdisc.io.loads
        import musdisc.io.mesh.reader
        import musdisc.io.motion
        import musdisc.io.nms
        import musdisc.io.osim.reader
        import musdisc.io.points
        import musdisc.studies.chapter4
        from musdisc.errors import MusdiscError
    del musdisc  # imported here to be instrumented; the targets import what they call

    sys.path.insert(0, str(HERE))
    from targets import TARGETS

    class FuzzCrash(Exception):
        """An exception outside musdisc.errors escaped a reader (the cause is chained)."""

    target = TARGETS[args.target]
    warnings.simplefilter("ignore")
    tmp: Path = args.workdir
    work, seeds = tmp / "work", tmp / "seeds"
    work.mkdir(parents=True, exist_ok=True)
    seeds.mkdir(exist_ok=True)
    target.setup(work)
    for name, data in target.seeds().items():
        (seeds / name).write_bytes(data)
    if args.self_test:
        (seeds / "self-test").write_bytes(b"CRASH")
    if not any(seeds.iterdir()):
        (seeds / "empty").write_bytes(b"")
    path = work / f"input{target.suffix}"
    artifacts: Path = args.artifacts or tmp / "crashers"
    artifacts.mkdir(parents=True, exist_ok=True)

    def one_input(data: bytes) -> None:
        path.write_bytes(data)
        try:
            if args.self_test and data.startswith(b"CRASH"):
                if args.self_test == "abort":
                    os.abort()
                raise ValueError("self-test crash")
            target.read(path)
        except MusdiscError:
            pass
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # PanicException derives from BaseException
            # saved here as well as by libFuzzer, so that no crasher is lost
            saved = artifacts / f"crash-{hashlib.sha1(data).hexdigest()}"
            saved.write_bytes(data)
            print(f"fuzz {target.name}: crasher saved to {saved}", file=sys.stderr, flush=True)
            trace = "".join(traceback.format_exception(exc))
            what = f"{type(exc).__module__}.{type(exc).__name__}"
            raise FuzzCrash(f"{target.name}: {what}: {exc}\n{trace}") from exc

    if args.check_seeds:
        for p in sorted(seeds.iterdir()):
            path.write_bytes(p.read_bytes())
            try:
                target.read(path)
                print(f"{p.name}: ok")
            except MusdiscError as exc:
                print(f"{p.name}: {type(exc).__name__}: {str(exc)[:300]}")
        return

    corpus = args.corpus or tmp / "corpus"
    corpus.mkdir(parents=True, exist_ok=True)
    replay = any(not a.startswith("-") for a in extra)
    lf = [
        sys.argv[0],
        f"-timeout={args.timeout}",
        f"-artifact_prefix={artifacts}/",
        "-rss_limit_mb=3072",
        f"-max_len={target.max_len}",
        "-print_final_stats=1",
        *extra,
    ]
    if not replay:
        lf += [f"-runs={args.runs}", f"-max_total_time={args.max_time}", str(corpus), str(seeds)]
    print(f"fuzz {target.name}: seeds {', '.join(sorted(p.name for p in seeds.iterdir()))}", flush=True)
    atheris.Setup(lf, one_input)
    atheris.Fuzz()  # exits the process: 0 when the runs or the time are used up, non-zero on a crash


def _scratch_root() -> str | None:
    """Where the scratch folder goes: $FUZZ_SCRATCH, else /dev/shm (memory) if writable, else the
    default temporary folder."""
    root = os.environ.get("FUZZ_SCRATCH") or "/dev/shm"
    return root if os.path.isdir(root) and os.access(root, os.W_OK) else None


def main(argv: list[str]) -> int:
    args, extra = _parse(argv)
    if args.workdir is not None:
        _fuzz(args, extra)
        return 0
    tmp = tempfile.mkdtemp(prefix=f"musdisc-fuzz-{args.target}-", dir=_scratch_root())
    try:
        cmd = [sys.executable, str(Path(__file__).resolve()), *argv, "--workdir", tmp]
        return subprocess.run(cmd, env=os.environ.copy()).returncode
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
