"""The committed OpenSim references (tests/reference, read by oracles.reference) against OpenSim
4.6 itself: every entry of make_reference.ENTRIES is rerun live (marked opensim; no result cache)
and compared with its committed files, so the references cannot drift silently from what
OpenSim gives. Without OpenSim: the manifest lists every committed file with its sha256, for
every entry the generator makes, and they stay small."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from oracles import reference


def _generator():
    name = "make_reference"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, reference.REFERENCE_DIR / "make_reference.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up
        spec.loader.exec_module(module)
    return sys.modules[name]


GEN = _generator()


@pytest.mark.opensim
@pytest.mark.parametrize("name", list(GEN.ENTRIES))
def test_reference_is_what_opensim_gives(name):
    pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    reference.check(name)  # the committed files and the shared inputs they were made from
    entry = GEN.ENTRIES[name]
    live, committed = GEN.made(entry), GEN.committed(name)
    assert list(live.files) == list(committed)
    for file, content in committed.items():
        reference.assert_same(live.files[file], content, entry.rtol, entry.atol, file)


def test_the_manifest_lists_every_reference_file():
    m = reference.manifest()
    assert m["opensim"]["version"].split(".")[:2] == GEN.OPENSIM_VERSION.split(".")
    assert list(m["entries"]) == list(GEN.ENTRIES), "regenerate: python tests/reference/make_reference.py"
    listed: set[str] = set()
    for name, entry in GEN.ENTRIES.items():
        e = reference.entry(name)  # its files present, with the recorded sha256
        assert list(e["inputs"]) == list(entry.inputs), name
        assert all(m["inputs"][rel] == digest for rel, digest in e["inputs"].items()), name
        assert set(e.get("made_from", {})) == set(entry.made_from), name
        listed |= set(e["files"])
    present = {p.name for p in reference.REFERENCE_DIR.iterdir() if p.is_file()}
    assert present - listed == {"MANIFEST.json", "make_reference.py", Path(__file__).name}
    total = sum((reference.REFERENCE_DIR / f).stat().st_size for f in listed)
    assert total < 2 * 2**20, total  # small text files
