"""One run, one swap: musdisc.io.run_output leaves either the previous results or the new ones."""

from __future__ import annotations

import os

import pytest

from musdisc.errors import InputError
from musdisc.io.atomic import write_text
from musdisc.io.run_output import (
    MARKER,
    StaleOutputWarning,
    check_output_dir,
    check_output_file,
    remove_stale,
    run_output,
)


def tree(folder):
    return {
        str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None for p in sorted(folder.rglob("*"))
    }


def test_a_new_folder_appears_whole(tmp_path):
    out = tmp_path / "a" / "b" / "run"
    with run_output(out) as tmp:
        assert tmp.parent == out.parent and tmp.is_dir()
        assert [p.name for p in tmp.iterdir()] == [MARKER]  # the marker only: not swapped in
        (tmp / "x.txt").write_text("x")
        assert not out.exists()
    assert tree(out) == {"x.txt": b"x"}
    assert sorted(p.name for p in out.parent.iterdir()) == ["run"]  # no temporaries left
    assert oct(out.stat().st_mode & 0o777) != oct(0o700)  # not mkdtemp's private folder


def test_success_replaces_the_run_and_keeps_other_files(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "x.txt").write_text("old")
    (out / "notes.md").write_text("mine")
    (out / "figures").mkdir()
    (out / "figures" / "stale.png").write_text("old figure")
    with run_output(out) as tmp:
        (tmp / "x.txt").write_text("new")
        (tmp / "figures").mkdir()
        (tmp / "figures" / "fig.png").write_text("new figure")
    assert tree(out) == {
        "figures": None,
        "figures/fig.png": b"new figure",
        "notes.md": b"mine",
        "x.txt": b"new",
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("fail_after", [0, 1, 2])
def test_failure_leaves_the_previous_run_byte_for_byte(tmp_path, fail_after):
    out = tmp_path / "run"
    out.mkdir()
    for k in range(3):
        (out / f"f{k}.txt").write_text(f"old {k}")
    before = tree(out)
    with pytest.raises(RuntimeError, match="boom"):
        with run_output(out) as tmp:
            for k in range(fail_after):
                write_text(tmp / f"f{k}.txt", f"new {k}")
            raise RuntimeError("boom")
    assert tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_failure_removes_the_parents_it_made(tmp_path):
    out = tmp_path / "new" / "deeper" / "run"
    with pytest.raises(RuntimeError):
        with run_output(out):
            raise RuntimeError("boom")
    assert not any(tmp_path.iterdir())


def test_targets_that_cannot_be_folders_or_files(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("keep")
    with pytest.raises(InputError, match=r"file.txt is an existing file, not a folder.*move the file away"):
        check_output_dir(f)
    with pytest.raises(InputError, match=r"file.txt is a file, so no folder can be made under it"):
        check_output_dir(f / "sub" / "run", "--out")
    with pytest.raises(InputError, match=r"is a folder, not a file: give --osim a file name"):
        check_output_file(tmp_path, "--osim", "model.osim")
    with pytest.raises(InputError, match=r"file.txt is a file, so no file can be made under it"):
        check_output_file(f / "x.csv")
    with pytest.raises(InputError, match="is a folder, not a file"):
        write_text(tmp_path, "x")  # every atomic write checks its target
    with pytest.raises(InputError):
        with run_output(f):
            pass
    assert f.read_text() == "keep"
    assert sorted(os.listdir(tmp_path)) == ["file.txt"]


def test_a_link_to_the_output_folder_stays_a_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "x.txt").write_text("old")
    (real / "notes.md").write_text("mine")
    (tmp_path / "link").symlink_to("real")
    with run_output(tmp_path / "link") as tmp:
        assert tmp.parent == tmp_path  # beside the folder the link points to
        (tmp / "x.txt").write_text("new")
    assert (tmp_path / "link").is_symlink() and os.readlink(tmp_path / "link") == "real"
    assert tree(real) == {"notes.md": b"mine", "x.txt": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def test_the_working_folder_survives_a_run_into_it(tmp_path, monkeypatch):
    out = tmp_path / "run"
    out.mkdir()
    (out / "x.txt").write_text("old")
    monkeypatch.chdir(out)
    inode = os.stat(".").st_ino
    with run_output(".") as tmp:
        (tmp / "x.txt").write_text("new")
    assert os.getcwd() == str(out) and os.stat(".").st_ino == inode == out.stat().st_ino
    assert tree(out) == {"x.txt": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_swap_failing_half_way_is_undone(tmp_path, monkeypatch):
    out = tmp_path / "run"
    out.mkdir()
    for k in range(3):
        (out / f"f{k}.txt").write_text(f"old {k}")
    (out / "figures").mkdir()
    (out / "figures" / "a.png").write_text("old figure")
    before = tree(out)
    rename = os.rename
    calls = []

    def failing(src, dst):
        calls.append((src, dst))
        if str(src).endswith("f1.txt") and ".tmp" in str(src):  # the second new entry's move in
            raise OSError(28, "No space left on device")
        rename(src, dst)

    monkeypatch.setattr(os, "rename", failing)
    with pytest.raises(OSError, match="No space"):
        with run_output(out) as tmp:
            (tmp / "figures").mkdir()
            (tmp / "figures" / "b.png").write_text("new figure")
            for k in range(3):
                (tmp / f"f{k}.txt").write_text(f"new {k}")
    assert len(calls) > 3  # it failed half-way, after moving entries
    assert tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_link_to_an_output_file_stays_a_link(tmp_path):
    (tmp_path / "real.csv").write_text("old")
    (tmp_path / "out.csv").symlink_to("real.csv")
    write_text(tmp_path / "out.csv", "new")
    assert (tmp_path / "out.csv").is_symlink() and (tmp_path / "real.csv").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv", "real.csv"]


def test_a_failed_file_write_leaves_no_new_folders(tmp_path):
    from musdisc.io.atomic import atomic_path

    (tmp_path / "a").mkdir()
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(tmp_path / "a" / "b" / "c" / "x.csv") as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == ["a"]  # a was there


# -- a run killed with no chance to clean up (SIGKILL): the next run removes its temporary folder ---

_CHILD = """
import os, signal, sys
from musdisc.io.run_output import run_output
with run_output(sys.argv[1]) as tmp:
    (tmp / "half.csv").write_text("half a result")
    print(tmp, flush=True)
    if sys.argv[2] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    sys.stdin.read()  # "wait": alive until the test closes stdin
"""


def _child(target, how, script=_CHILD):
    """A process writing a run into ``target``: killed by SIGKILL inside run_output ("kill"), or
    alive inside it until its stdin is closed ("wait"); returns it and its temporary folder."""
    import subprocess
    import sys
    from pathlib import Path

    p = subprocess.Popen(
        [sys.executable, "-c", script, str(target), how],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None
    tmp = Path(p.stdout.readline().strip())
    if how == "kill":
        p.communicate()
    return p, tmp


def test_the_folder_of_a_killed_run_is_removed_by_the_next_run(tmp_path):
    import signal

    out = tmp_path / "run"
    out.mkdir()
    (out / "x.txt").write_text("old")
    p, stale = _child(out, "kill")
    assert p.returncode == -signal.SIGKILL
    assert stale.is_dir() and (stale / "half.csv").exists()  # what SIGKILL leaves
    with pytest.warns(StaleOutputWarning, match=r"removed .*\.run\..*\.tmp.*that was killed"):
        with run_output(out) as tmp:
            (tmp / "x.txt").write_text("new")
    assert not os.path.lexists(stale)
    assert tree(out) == {"x.txt": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_the_folder_of_a_running_run_is_kept(tmp_path):
    out = tmp_path / "run"
    p, live = _child(out, "wait")
    try:
        assert remove_stale(out) == []
        with run_output(out) as tmp:
            (tmp / "x.txt").write_text("mine")
        assert live.is_dir() and (live / "half.csv").read_text() == "half a result"
    finally:
        p.communicate("")  # it finishes its run
    assert p.returncode == 0 and not live.exists()
    assert tree(out) == {"half.csv": b"half a result", "x.txt": b"mine"}


def test_only_our_marked_folders_of_dead_processes_are_removed(tmp_path):
    """A killed run's folder is removed; folders named like temporaries but without the marker,
    with a marker that names another folder, target or host, a marker that is a link, a link to a
    dead run's folder, and another target's temporaries are all kept."""
    import json
    import shutil

    out = tmp_path / "run"
    _, stale = _child(out, "kill")
    marker = json.loads((stale / MARKER).read_text())
    kept = []

    def like(name, marker_text=None, **changes):
        d = tmp_path / name
        d.mkdir()
        (d / "data.csv").write_text("someone's")
        if marker_text is not None:
            (d / MARKER).write_text(marker_text)
        else:
            (d / MARKER).write_text(json.dumps({**marker, "folder": name, **changes}))
        kept.append(d)
        return d

    like(".run.aaaaaaaa.tmp", marker_text="")  # empty marker
    (tmp_path / ".run.bbbbbbbb.tmp").mkdir()  # no marker at all
    kept.append(tmp_path / ".run.bbbbbbbb.tmp")
    like(".run.cccccccc.tmp", folder="elsewhere")  # a marker copied from another folder
    like(".run.dddddddd.tmp", target="other")
    like(".run.eeeeeeee.old", host="another-host")
    like(".run.ffffffff.tmp", pid=os.getpid())  # this process: running
    like(".run.gggggggg.tmp", marker_text="not json")
    like(".run.hhhhhhhh.tmp", tool="something else")
    like(".other.iiiiiiii.tmp")  # another target's
    like(".run.jjjjjjjjj.tmp")  # not mkdtemp's name
    link_marker = like(".run.kkkkkkkk.tmp", marker_text=None)
    (link_marker / MARKER).unlink()
    (link_marker / MARKER).symlink_to(stale / MARKER)
    aside = tmp_path / "aside"
    shutil.copytree(stale, aside)
    (aside / MARKER).write_text(json.dumps({**marker, "folder": ".run.llllllll.tmp"}))
    (tmp_path / ".run.llllllll.tmp").symlink_to(aside)
    (tmp_path / ".run.mmmmmmmm.tmp").write_text("a file")
    before = {d: sorted(os.listdir(d)) for d in kept}
    with pytest.warns(StaleOutputWarning):
        assert remove_stale(out) == [stale]
    assert not os.path.lexists(stale)
    assert {d: sorted(os.listdir(d)) for d in kept} == before
    assert (tmp_path / ".run.llllllll.tmp").is_symlink() and (aside / "half.csv").exists()
    assert (tmp_path / ".run.mmmmmmmm.tmp").read_text() == "a file"


# -- single files (musdisc.io.atomic): a killed write's temporary goes with the next write ---------

_FILE_CHILD = """
import os, signal, sys
from musdisc.io.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp:
    tmp.write_text("half a file")
    print(tmp, flush=True)
    if sys.argv[2] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    sys.stdin.read()  # "wait": alive until the test closes stdin
"""


def _file_child(target, how):
    """As :func:`_child`, for a file written through atomic_path."""
    return _child(target, how, _FILE_CHILD)


def test_the_temporary_file_of_a_killed_write_is_removed_by_the_next_write(tmp_path):
    import signal

    out = tmp_path / "lines.csv"
    out.write_text("old")
    p, stale = _file_child(out, "kill")
    assert p.returncode == -signal.SIGKILL
    own = stale.with_name(stale.name[: -len(".tmp")] + ".own")
    assert stale.read_text() == "half a file" and own.is_file()  # what SIGKILL leaves
    assert out.read_text() == "old"
    with pytest.warns(StaleOutputWarning, match=r"removed .*\.lines\.csv\..*\.tmp.*that was killed"):
        write_text(out, "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lines.csv"]
    assert out.read_text() == "new"


def test_only_dead_writes_temporary_files_are_removed(tmp_path):
    """A live write's temporary is kept; so are temporaries without a marker, one whose marker
    names another file, and a temporary that is a link (its stale marker goes); a marker whose
    temporary was never made goes without a word."""
    import json
    import shutil

    out = tmp_path / "m.csv"
    p, live = _file_child(out, "wait")
    try:
        _, stale = _file_child(out, "kill")
        own = stale.with_name(stale.name[: -len(".tmp")] + ".own")
        marker = json.loads(own.read_text())
        (tmp_path / ".m.csv.aaaaaaaa.tmp").write_text("no marker")
        (tmp_path / ".m.csv.bbbbbbbb.tmp").write_text("another file's marker")
        (tmp_path / ".m.csv.bbbbbbbb.own").write_text(json.dumps({**marker, "folder": ".x.cccccccc.tmp"}))
        (tmp_path / "elsewhere").write_text("not a temporary")
        (tmp_path / ".m.csv.dddddddd.tmp").symlink_to(tmp_path / "elsewhere")
        (tmp_path / ".m.csv.dddddddd.own").write_text(json.dumps({**marker, "folder": ".m.csv.dddddddd.tmp"}))
        shutil.copy(own, tmp_path / ".m.csv.eeeeeeee.own")  # killed before its temporary was made
        (tmp_path / ".m.csv.eeeeeeee.own").write_text(json.dumps({**marker, "folder": ".m.csv.eeeeeeee.tmp"}))
        with pytest.warns(StaleOutputWarning) as caught:
            write_text(out, "mine")
        assert len(caught) == 1 and stale.name in str(caught[0].message)
        left = sorted(q.name for q in tmp_path.iterdir())
        assert stale.name not in left and own.name not in left
        assert ".m.csv.dddddddd.own" not in left and ".m.csv.eeeeeeee.own" not in left
        assert (tmp_path / ".m.csv.dddddddd.tmp").is_symlink() and (tmp_path / "elsewhere").read_text()
        for kept in (".m.csv.aaaaaaaa.tmp", ".m.csv.bbbbbbbb.tmp", ".m.csv.bbbbbbbb.own"):
            assert kept in left
        assert live.read_text() == "half a file"
    finally:
        p.communicate("")  # it finishes its write
    assert p.returncode == 0 and not live.exists() and out.read_text() == "half a file"


def test_a_write_over_a_file_the_run_read_is_refused(tmp_path):
    from musdisc.io.paths import read_bytes, recording_reads

    model = tmp_path / "model.osim"
    model.write_text("<OpenSimDocument/>")
    with recording_reads():
        read_bytes(model, "the model")
        with pytest.raises(InputError, match=r"model\.osim there, and that is the model it reads"):
            write_text(model, "results")
        # a file the run wrote into its temporary folder and read back may be written again
        with run_output(tmp_path / "run") as tmp:
            write_text(tmp / "a.csv", "1")
            read_bytes(tmp / "a.csv", "the run's own file")
            write_text(tmp / "a.csv", "2")
    assert model.read_text() == "<OpenSimDocument/>"
    assert (tmp_path / "run" / "a.csv").read_text() == "2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.osim", "run"]
