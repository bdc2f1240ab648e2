"""Gait cycles from the ground reactions (musdisc.gait.cycles): an analytic force with a wobble
around the threshold (hysteresis), and the real trials (gait2392 subject01 walk, GC5 ss1/ss3)
against a plain numpy pass over the data file's vertical force columns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from musdisc.errors import InputError, OpenSimWarning
from musdisc.gait.cycles import cycles_or_error, find_gait_cycles, foot_events
from musdisc.io import shared_data_dir

GAIT2392 = shared_data_dir() / "gait2392"
GC5 = shared_data_dir() / "gc5"


class _Data:
    def __init__(self, cols):
        self.cols = cols

    def column(self, c):
        return self.cols[c]


class _Force:
    def __init__(self, name, body, cols, expressed=0):
        self.name, self.applied_to_body_name, self.force_columns = name, body, cols
        self.force_expressed_in_body = expressed


class _Loads:
    def __init__(self, t, fy_r, fy_l=None, expressed=0):
        z = np.zeros_like(t)
        self.time, self.path = t, Path("loads.xml")
        fy_l = 1000 + z if fy_l is None else fy_l
        self.data = _Data({"fx": z, "fy": fy_r, "fz": z, "gx": z, "gy": fy_l, "gz": z})
        self.forces = [
            _Force("right", "calcn_r", ("fx", "fy", "fz"), expressed),
            _Force("left", "calcn_l", ("gx", "gy", "gz")),
        ]


def test_analytic_cycles_and_hysteresis():
    """400 (1 - cos(2 pi t / 1.1)) - 100 N crosses 20 N upwards at a + 1.1 k,
    a = 1.1 / (2 pi) acos(1 - 120/400), and downwards at 1.1 (k + 1) - a. An 8 N wobble at 200 Hz
    near the crossings (within the 10 N hysteresis) crosses 20 N several times at each event."""
    t = np.linspace(0, 3.5, 35001)
    fy = 400 * (1 - np.cos(2 * np.pi * t / 1.1)) - 100
    a = 1.1 / (2 * np.pi) * np.arccos(1 - 120 / 400)
    cycles = find_gait_cycles(_Loads(t, fy), "R")
    assert [c.t_start for c in cycles] == pytest.approx([a, a + 1.1, a + 2.2], abs=1e-6)
    assert [c.t_end for c in cycles] == pytest.approx([a + 1.1, a + 2.2, a + 3.3], abs=1e-6)
    assert [c.toe_off for c in cycles] == pytest.approx([1.1 - a, 2.2 - a, 3.3 - a], abs=1e-6)
    assert all(c.side == "R" and c.duration_s == pytest.approx(1.1) for c in cycles)
    wobble = fy + 8 * np.sin(2 * np.pi * 200 * t) * (np.abs(fy - 20) < 40)
    raw_up = np.flatnonzero((wobble[:-1] <= 20) & (wobble[1:] > 20))
    assert len(raw_up) > 4  # the wobble crosses 20 N several times at each strike
    ev = foot_events(_Loads(t, wobble), "r")
    assert len(ev.heel_strikes) == 4 and len(ev.toe_offs) == 3
    assert np.allclose(ev.heel_strikes, [a + 1.1 * k for k in range(4)], atol=0.01)
    # the window keeps the cycles inside it; none inside is an empty list, or an error naming them
    assert len(find_gait_cycles(_Loads(t, fy), "R", t0=0.5, t1=2.6)) == 1
    assert find_gait_cycles(_Loads(t, fy), "R", t0=0.5, t1=1.5) == []
    with pytest.raises(
        InputError, match=r"s.toml \[\[trial\]\] 1: loads.xml holds no full gait cycle of side R"
    ):
        cycles_or_error(_Loads(t, fy), "R", t0=0.5, t1=1.5, where="s.toml [[trial]] 1")
    # the left force is always on: in contact from the start, no heel strike, no cycle
    assert find_gait_cycles(_Loads(t, fy), "L") == []


def test_bad_loads_are_named():
    t = np.linspace(0, 2, 201)
    fy = 400 * (1 - np.cos(2 * np.pi * t / 1.1))
    with pytest.raises(InputError, match="not expressed in ground"):
        find_gait_cycles(_Loads(t, fy, expressed=2), "R")
    loads = _Loads(t, fy)
    loads.forces = loads.forces[1:]
    with pytest.raises(InputError, match="no ExternalForce is applied to a body of side R"):
        find_gait_cycles(loads, "R")
    with pytest.raises(InputError, match="not a side"):
        find_gait_cycles(_Loads(t, fy), "middle")
    with pytest.raises(InputError, match="positive force"):
        find_gait_cycles(_Loads(t, fy), "R", threshold_N=-1)


def _numpy_strikes(mot: Path, column: str, threshold: float = 20.0) -> np.ndarray:
    """Upward crossings of ``threshold`` in a .mot column: a plain numpy pass over the file."""
    lines = mot.read_text().splitlines()
    head = next(i for i, s in enumerate(lines) if s.strip() == "endheader")
    names = lines[head + 1].split()
    data = np.array([[float(x) for x in s.split()] for s in lines[head + 2 :] if s.strip()])
    t, f = data[:, 0], data[:, names.index(column)]
    k = np.flatnonzero((f[:-1] <= threshold) & (f[1:] > threshold))
    return t[k] + (threshold - f[k]) / (f[k + 1] - f[k]) * (t[k + 1] - t[k])


def _loads(xml: Path, osim: Path):
    from musdisc.io.loads import read_external_loads
    from musdisc.io.osim.reader import read_osim

    return read_external_loads(xml, read_osim(osim))


def test_gait2392_walk_cycles_of_both_sides():
    if not (GAIT2392 / "subject01_walk1_grf.xml").is_file():
        pytest.skip("gait2392 data not found (set MUSDISC_SHARED_DATA)")
    loads = _loads(GAIT2392 / "subject01_walk1_grf.xml", GAIT2392 / "subject01_simbody.osim")
    mot = GAIT2392 / "subject01_walk1_grf.mot"
    for side, column in (("R", "ground_force_vy"), ("L", "1_ground_force_vy")):
        cycles = find_gait_cycles(loads, side)
        strikes = _numpy_strikes(mot, column)
        assert len(strikes) >= 2
        assert [c.t_start for c in cycles] == pytest.approx(list(strikes[:-1]), abs=1e-9)
        assert [c.t_end for c in cycles] == pytest.approx(list(strikes[1:]), abs=1e-9)
        for c in cycles:
            assert 0.8 < c.duration_s < 1.6, c
            assert c.stance_fraction is not None and 0.5 < c.stance_fraction < 0.7, c
    right = find_gait_cycles(loads, "R")
    assert len(right) == 1 and right[0].t_start == pytest.approx(0.618, abs=1e-3)
    assert right[0].t_end == pytest.approx(1.852, abs=1e-3)


@pytest.mark.parametrize("trial", ["ss1", "ss3"])
def test_gc5_trials_hold_no_full_cycle(trial):
    """GC5's trials are one stride each: the left foot is on its plate from the first sample and
    leaves it at about 0.7 s (no heel strike in the data: no full cycle, an error naming what was
    found); the right foot's forces are applied to ground as shipped (no force of side R)."""
    xml = GC5 / "trials" / f"PS_ngait_og_{trial}_External_Forces.xml"
    if not xml.is_file():
        pytest.skip("GC5 data not found (set MUSDISC_SHARED_DATA)")
    with pytest.warns(OpenSimWarning, match="does not exist; using"):  # the datafile as shipped
        loads = _loads(xml, GC5 / "GC5.osim")
    mot = GC5 / "trials" / f"PS_ngait_og_{trial}_kinetics.mot"
    assert len(_numpy_strikes(mot, "1_ground_force_vy")) == 0
    assert find_gait_cycles(loads, "L") == []
    ev = foot_events(loads, "L")
    assert ev.heel_strikes == () and len(ev.toe_offs) == 1 and 0.6 < ev.toe_offs[0] < 0.8
    with pytest.raises(
        InputError, match=r"no full gait cycle of side L.*heel strikes of side L \(GRF1\): none"
    ):
        cycles_or_error(loads, "L")
    with pytest.raises(InputError, match="no ExternalForce is applied to a body of side R"):
        find_gait_cycles(loads, "R")
