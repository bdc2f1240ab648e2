"""The Chapter 4 study: level construction, peak detection and relative errors on small cases
with known answers, the gait2392 study end to end, bad study files, and OpenSim's cross-check."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.errors import InputError, MissingFileError
from musdisc.io import shared_data_dir
from musdisc.studies.chapter4 import find_peaks, level_counts, load_study

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "gait2392_walking.toml"
TLEM_EXAMPLE = ROOT / "examples" / "tlem2_walking.toml"


class _Core:
    def next_admissible(self, n, scheme):
        return n


@pytest.mark.parametrize(
    "n5, want",
    [
        (6, [1, 2, 4, 5, 6]),
        (4, [1, 2, 3, 4, 4]),
        (1, [1, 1, 1, 1, 1]),
        (2, [1, 2, 2, 2, 2]),
        (20, [1, 6, 10, 15, 20]),
    ],
)
def test_level_counts(n5, want):
    assert level_counts(_Core(), 1, n5, (0.25, 0.5, 0.75), "equal-area") == want


def test_peaks_of_a_double_hump():
    pct = np.linspace(0, 100, 201)
    curve = 3 * np.exp(-(((pct - 15) / 6) ** 2)) + 4 * np.exp(-(((pct - 50) / 8) ** 2)) + 0.3
    assert [pct[i] for i in find_peaks(curve, pct, 2)] == [15.0, 50.0]
    assert [pct[i] for i in find_peaks(curve, pct, 1)] == [50.0]
    # a shoulder within the separation of the main peak is not a second peak
    curve2 = curve + 0.5 * np.exp(-(((pct - 58) / 2) ** 2))
    idx = find_peaks(curve2, pct, 2)
    assert pct[idx[0]] == 15.0


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    if not (shared_data_dir() / "gait2392" / "subject01_simbody.osim").is_file():
        pytest.skip("gait2392 data not found (set MUSDISC_SHARED_DATA)")
    out = tmp_path_factory.mktemp("study")
    assert main(["study", str(EXAMPLE), "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "study.json").read_text())


def test_study_outputs_and_relative_errors(study):
    out, res = study
    levels = [r["level"] for r in res["levels"]]
    assert levels[:5] == ["Mod1", "Mod2", "Mod3", "Mod4", "Mod5"] and levels[5].startswith("published")
    for k in range(1, 6):
        assert (out / f"Mod{k}.osim").is_file()
    assert (out / "report.html").is_file()
    for fig in ("contact_forces", "peak_errors", "lines_per_muscle", "hip_plausibility"):
        png = out / "figures" / f"{fig}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000, fig
        assert f"figures/{fig}.png" in (out / "report.html").read_text()
    ol = res["orthoload_hip_pct_BW"]
    assert ol["patients"] == 10 and 216 <= ol["min"] <= ol["mean"] <= ol["max"] <= 283  # published: 217-282
    totals = [r["total_lines"] for r in res["levels"][:5]]
    assert totals == sorted(totals) and totals[0] < totals[-1]
    mod5 = res["levels"][4]
    for row in res["levels"]:
        for kind in ("hip", "knee", "ankle"):
            peaks = row["joints"][kind]
            assert len(peaks) == (1 if kind == "ankle" else 2)
            for p, p5 in zip(peaks, mod5["joints"][kind], strict=True):
                assert p["rel_error_pct"] == pytest.approx(
                    100 * (p5["peak_BW"] - p["peak_BW"]) / p5["peak_BW"]
                )
    assert all(p["rel_error_pct"] == 0 for v in mod5["joints"].values() for p in v)
    # Mod1: one line per muscle
    assert set(res["levels"][0]["lines_per_muscle"].values()) == {1}
    for m, v in res["muscles"].items():
        assert v["levels"][0] == 1 and v["levels"][-1] == max(v["n_converged_per_pose"].values())
        assert mod5["lines_per_muscle"][m] == v["levels"][-1]


def test_force_sharing_in_the_written_models(study):
    from musdisc.io.osim.reader import read_osim

    out, res = study
    base = read_osim(shared_data_dir() / "gait2392" / "subject01_simbody.osim")
    f0 = {m["name"]: m["max_isometric_force"] for m in base["muscles"]}
    mod5 = read_osim(out / "Mod5.osim")
    forces = {m["name"]: m["max_isometric_force"] for m in mod5["muscles"]}
    for m, v in res["muscles"].items():
        lines = [n for n in forces if n.startswith(m + "_") and n[len(m) + 1 :].isdigit()]
        assert len(lines) == v["levels"][-1]
        assert sum(forces[n] for n in lines) == pytest.approx(sum(f0[b] for b in v["bundles"]))
        assert not any(b in forces for b in v["bundles"])


@pytest.mark.parametrize(
    "text, exc, message",
    [
        ("[study]\nmodel = 'nope.osim'\n", MissingFileError, "nope.osim"),
        ("[sturdy]\n", InputError, "[study]"),
        ("[study]\ncase = 'tlem2'\n", InputError, "unknown key 'case'"),
        ("[study]\nmodle = 1\n", InputError, "did you mean 'model'"),
        (
            "[study]\n[[trial]]\nwindo = [0, 1]\n",
            InputError,
            "[[trial]] 1: unknown key 'windo' in [[trial]] 1; did you mean 'window'",
        ),
        (
            "[study]\n[[group]]\nname = 'g'\nsorce = 'merge'\n",
            InputError,
            "[[group]] 1 ('g'): unknown key 'sorce' in [[group]] 1 ('g'); did you mean 'source'",
        ),
        ("[study]\n[[group]]\nsource = 1\n", InputError, "source must be a string"),
    ],
)
def test_bad_study_files(tmp_path, text, exc, message):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(exc, match=re.escape(message)):
        load_study(p)


def test_window_without_the_data_is_refused_before_any_work(tmp_path, capsys):
    if not EXAMPLE.is_file() or not (shared_data_dir() / "gait2392").is_dir():
        pytest.skip("gait2392 data not found")
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE.read_text().replace("window = [0.5, 2.0]", "window = [0.5, 9.0]"))
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 2
    assert "window" in capsys.readouterr().err and not out.exists()


@pytest.mark.opensim
@pytest.mark.parametrize("level", ["Mod1", "Mod5"])
def test_opensim_cross_check(study, level):
    """OpenSim 4.6's static optimisation and joint reaction on the exported model with the study's
    own actuator set (the trial's residual actuators plus the study's reserves, as musdisc ran it):
    the joint-contact peaks within 1% and at the same frame."""
    pytest.importorskip("opensim")
    from oracles.opensim_runs import reaction_resultant, run_joint_reaction, run_static_optimization

    out, res = study
    g = shared_data_dir() / "gait2392"
    ik, grf = g / "subject01_walk1_ik.mot", g / "subject01_walk1_grf.xml"
    act = out / "study_actuators.xml"
    assert res["actuators"] == str(act)
    model = out / f"{level}.osim"
    t0, t1 = res["window_s"]
    so = run_static_optimization(model, ik, grf, act, t0, t1, 6.0)
    jr = run_joint_reaction(
        model,
        ik,
        grf,
        so.forces,
        t0,
        t1,
        ["hip_r", "knee_r", "ankle_r"],
        ["child"] * 3,
        ["ground"] * 3,
        lowpass=6.0,
        actuators_xml=act,
    )
    bw = 72.6 * 9.80665
    curves = np.array(res["curves_BW"][level])
    assert res["levels"][int(level[-1]) - 1]["status"] == {"solved": len(res["percent"])}
    for k, (j, b) in enumerate((("hip_r", "femur_r"), ("knee_r", "tibia_r"), ("ankle_r", "talus_r"))):
        r = reaction_resultant(jr.table, j, b) / bw
        assert curves[:, k].max() == pytest.approx(r.max(), rel=0.01), j
        assert int(np.argmax(curves[:, k])) == int(np.argmax(r)), j


def _copy(example: Path, text: str, tmp_path) -> Path:
    """The example's text written in tmp_path: its files are named through MUSDISC_SHARED_DATA,
    its manifest (beside it in examples/) by its full path."""
    p = tmp_path / "s.toml"
    p.write_text(
        text.replace('manifest = "tlem2_leg.toml"', f'manifest = "{example.parent / "tlem2_leg.toml"}"')
    )
    return p


def _appended(tmp_path, example: Path, text: str) -> Path:
    return _copy(example, example.read_text() + text, tmp_path)


def _edited(tmp_path, example: Path, old: str, new: str) -> Path:
    text = example.read_text()
    assert old in text
    return _copy(example, text.replace(old, new), tmp_path)


@pytest.mark.parametrize(
    "example, old, new, message",
    [
        (EXAMPLE, 'muscles = ["glut_max[1-3]_l"]', 'muscles = ["glut_maxx[1-3]_l"]', "matches no muscle"),
        (
            EXAMPLE,
            'muscles = ["glut_max[1-3]_l"]',
            'muscles = ["glut_max1_l", "vas_med_l"]',
            "different bodies",
        ),
        (
            EXAMPLE,
            'muscles = ["glut_max[1-3]_l"]',
            'muscles = ["glut_max1_l", "glut_med3_l"]',
            "takes 'glut_med3_l'",
        ),
        (
            EXAMPLE,
            'muscles = ["glut_max[1-3]_l"]',
            'muscles = ["glut_max[1-3]_l", "vastus_*_l"]',
            "near: vas_",
        ),
        (EXAMPLE, "reserves = 1.0", "reserves = 1.0\ntension_N_per_mm2 = 100", "N/cm^2"),
        (EXAMPLE, 'cycles = "R"', 'cycles = "X"', "not a side"),
        (TLEM_EXAMPLE, "tension_N_per_mm2 = 1.0", "tension_N_per_mm2 = 100", "N/cm^2"),
        (
            TLEM_EXAMPLE,
            'frames = "manifest"',
            'frames = "manifest"\nmuscles = ["gluteus_maximus"]',
            "gluteus_maximus",
        ),
        (
            TLEM_EXAMPLE,
            'joints = ["hip_r", "knee_r", "ankle_r"]',
            'joints = ["hip_r", "subtalar_r"]',
            "hip, knee or ankle",
        ),
    ],
)
def test_bad_studies_are_refused_before_any_work(tmp_path, capsys, example, old, new, message):
    if not (shared_data_dir() / "gait2392").is_dir() or not (shared_data_dir() / "tlem2").is_dir():
        pytest.skip("gait2392 or tlem2 data not found (set MUSDISC_SHARED_DATA)")
    p = _edited(tmp_path, example, old, new)
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and not out.exists(), err


@pytest.fixture(scope="module")
def tlem_study(tmp_path_factory):
    for d in ("gait2392/subject01_simbody.osim", "tlem2/tables_csv"):
        if not (shared_data_dir() / d).exists():
            pytest.skip(f"{d} not found (set MUSDISC_SHARED_DATA)")
    out = tmp_path_factory.mktemp("tlem_study")
    assert main(["study", str(TLEM_EXAMPLE), "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "study.json").read_text())


def test_tlem_study_levels_and_published_row(tlem_study):
    from musdisc.io.tlem import muscle_name, read_tlem

    out, res = tlem_study
    tables = read_tlem(shared_data_dir() / "tlem2")
    parts = {muscle_name(p.name): p.n_elements for p in tables.parts}
    levels = [r["level"] for r in res["levels"]]
    assert levels[:5] == ["Mod1", "Mod2", "Mod3", "Mod4", "Mod5"] and "166 elements" in levels[5]
    assert res["levels"][0]["total_lines"] == len(parts) == 55
    published = res["levels"][5]
    assert published["total_lines"] == 166 and published["lines_per_muscle"] == parts
    totals = [r["total_lines"] for r in res["levels"][:5]]
    assert totals == sorted(totals) and totals[0] < totals[-1]
    for m, v in res["muscles"].items():
        assert v["levels"] == sorted(v["levels"]) and v["levels"][0] == 1
        assert v["levels"][-1] == max(v["n_converged_per_pose"].values())
        assert "patella_r" not in v["joint_centres"] and "subtalar_r" not in v["joint_centres"]
        assert v["max_isometric_force_N"] == pytest.approx(
            1e6 * tables.pcsa_m2(next(p.name for p in tables.parts if muscle_name(p.name) == m))
        )
    # the poses: the reference and the extremes of the five coordinates over the walk
    assert len(res["poses"]) == 11
    for row in res["levels"]:
        assert row["status"] == {"solved": len(res["percent"])}
        for kind in ("hip", "knee", "ankle"):
            assert len(row["joints"][kind]) == (1 if kind == "ankle" else 2)
    bm = res["body_match"]
    assert bm["moment_scale"] == pytest.approx(bm["mass_ratio"] * bm["length_ratio"])
    assert (out / "tlem2_leg.osim").is_file()
    html = (out / "report.html").read_text()
    for word in ("mass ratio", "length ratio", "166 elements", "lines_3d.png"):
        assert word in html, word


def test_tlem_force_sharing_and_via_segments(tlem_study):
    from musdisc.io.osim.reader import read_osim

    out, res = tlem_study
    mod5 = read_osim(out / "Mod5.osim")
    bodies = [b["name"] for b in mod5["bodies"]]
    by_muscle: dict[str, list[dict]] = {}
    for mu in mod5["muscles"]:
        by_muscle.setdefault(mu["name"].rsplit("_", 1)[0], []).append(mu)
    for m, v in res["muscles"].items():
        lines = by_muscle[m]
        assert len(lines) == v["levels"][-1]
        assert sum(x["max_isometric_force"] for x in lines) == pytest.approx(v["max_isometric_force_N"])
        # one origin and one insertion area: shared evenly
        assert [x["max_isometric_force"] for x in lines] == pytest.approx(
            [v["max_isometric_force_N"] / len(lines)] * len(lines)
        )
    # the parts Table 1 marks "WS" wrap over the Table A5 cylinder named for them, the others not
    from musdisc.io.tlem import muscle_name, read_tlem
    from musdisc.studies.tlem_elements import WRAPS

    ws = {muscle_name(p.name) for p in read_tlem(shared_data_dir() / "tlem2").parts if "WS" in p.line_type}
    assert len(ws) == 16
    for m, lines in by_muscle.items():
        names = {tuple(w["name"] for w in x.get("wraps", [])) for x in lines}
        want = next(((c,) for pre, c in WRAPS.items() if m.startswith(pre)), None) if m in ws else ()
        assert names == {want}, m
    # wrapping lengthens the iliacus' hip-flexion moment arm (the straight run is reported beside)
    with_wrap = res["hip_flexor_moment_arms_mm"]["iliacus_mid_1"][0]
    straight = res["without_wrapping"]["hip_flexor_moment_arms_mm"]["iliacus_mid_1"][0]
    assert with_wrap > straight + 5
    # gastrocnemius: its Table A3 vias on the tibia stay on the tibia
    for mu in by_muscle["gastrocnemius_medialis"]:
        assert [bodies[p["body"]] for p in mu["points"]][0] == "femur"
        assert "tibia" in [bodies[p["body"]] for p in mu["points"]]
        assert [bodies[p["body"]] for p in mu["points"]][-1] == "foot"


@pytest.mark.opensim
def test_tlem_models_load_in_opensim_with_our_lengths(tlem_study):
    """OpenSim 4.6 reads the written TLEM models (with their wrapping cylinders); its muscle
    lengths match musdisc's at poses across the range of motion."""
    osim = pytest.importorskip("opensim")
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel
    from oracles.opensim_runs import pristine_opensim_defaults

    out, res = tlem_study
    rng = np.random.default_rng(3)
    for name in ("Mod1.osim", "Mod5.osim", "published.osim"):
        md = read_osim(out / name)
        wrapped = np.array(["wraps" in m for m in md["muscles"]])
        assert wrapped.any()
        km = KinematicModel(md, str(out / name))
        qs = rng.uniform(km.ranges[:, 0] * 0.5, km.ranges[:, 1] * 0.5, (4, len(km.coordinate_names)))
        ours, _ = km.lengths_and_moment_arms(qs)
        with pristine_opensim_defaults(out / name):
            model = osim.Model(str(out / name))
            state = model.initSystem()
            cs = model.getCoordinateSet()
            muscles = model.getMuscles()
            for p, q in enumerate(qs):
                for c, v in zip(km.coordinate_names, q, strict=True):
                    cs.get(c).setValue(state, float(v), False)
                model.realizePosition(state)
                theirs = np.array([muscles.get(m).getLength(state) for m in km.muscle_names])
                # straight lines: the same; wrapped lines: musdisc's exact shortest path is at most
                # 0.4% shorter than OpenSim's spiral, never longer
                assert np.allclose(ours[p, ~wrapped], theirs[~wrapped], rtol=1e-9, atol=1e-12), name
                assert np.all(ours[p, wrapped] <= theirs[wrapped] + 1e-12), name
                assert np.allclose(ours[p, wrapped], theirs[wrapped], rtol=4e-3, atol=0), name


def test_a_window_without_two_heel_strikes_is_refused(tmp_path, capsys):
    if not (shared_data_dir() / "gait2392").is_dir():
        pytest.skip("gait2392 data not found")
    p = _edited(tmp_path, EXAMPLE, "window = [0.5, 2.0]", "window = [0.5, 1.5]")
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "[[trial]] 1 ('walk1') cycles = 'R'" in err and "no full gait cycle of side R" in err, err
    assert "0.618" in err and not out.exists(), err


class _Data:
    def __init__(self, cols):
        self.cols = cols

    def column(self, c):
        return self.cols[c]


class _Force:
    def __init__(self, name, body, cols, expressed=0):
        self.name, self.applied_to_body, self.force_columns = name, body, cols
        self.force_expressed_in_body = expressed


class _Loads:
    def __init__(self, t, fy, expressed=0):
        z = np.zeros_like(t)
        self.time, self.path = t, Path("loads.xml")
        self.data = _Data({"fx": z, "fy": fy, "fz": z, "gx": z, "gy": 1000 + z, "gz": z})
        self.forces = [
            _Force("right", 2, ("fx", "fy", "fz"), expressed),
            _Force("left", 3, ("gx", "gy", "gz")),
        ]


def test_foot_contacts_of_an_analytic_force():
    """Vertical force 400 (1 - cos(2 pi t / 1.2)) - 100 N: it crosses 20 N upwards at
    t = 1.2 / (2 pi) acos(1 - 120/400) + 1.2 k and downwards symmetrically."""
    from musdisc.gait.inputs import foot_contacts

    model = {
        "gravity": [0, -9.81, 0],
        "bodies": [{"name": n} for n in ("ground", "pelvis", "calcn_r", "calcn_l")],
    }
    t = np.linspace(0, 3, 3001)
    fy = 400 * (1 - np.cos(2 * np.pi * t / 1.2)) - 100
    on, off = foot_contacts(_Loads(t, fy), model, {"calcn_r"})
    a = 1.2 / (2 * np.pi) * np.arccos(1 - 120 / 400)
    assert on == pytest.approx([a, a + 1.2, a + 2.4], abs=1e-5)
    assert off == pytest.approx([1.2 - a, 2.4 - a], abs=1e-5)
    with pytest.raises(InputError, match="expressed in calcn_r"):
        foot_contacts(_Loads(t, fy, expressed=2), model, {"calcn_r"})
    with pytest.raises(InputError, match="no external force"):
        foot_contacts(_Loads(t, fy), model, {"toes_r"})


def test_peak_errors_follow_a_moved_peak():
    from musdisc.studies.chapter4 import peak_errors

    pct = np.linspace(0, 100, 201)
    ref = 3 * np.exp(-(((pct - 15) / 6) ** 2)) + 4 * np.exp(-(((pct - 50) / 8) ** 2))
    # the coarse curve: first peak 10% lower and 5% of the cycle later, second peak 5% higher
    coarse = 2.7 * np.exp(-(((pct - 20) / 6) ** 2)) + 4.2 * np.exp(-(((pct - 50) / 8) ** 2))
    idx = find_peaks(ref, pct, 2)
    got = peak_errors(coarse, ref, idx, pct)
    f1, f2 = coarse[np.argmin(abs(pct - 20))], coarse[np.argmin(abs(pct - 50))]
    assert [p["ref_t_percent"] for p in got] == [15.0, 50.0]
    assert [p["t_percent"] for p in got] == pytest.approx([20.0, 50.0], abs=0.6)
    assert got[0]["rel_error_pct"] == pytest.approx(100 * (ref[idx[0]] - got[0]["peak_BW"]) / ref[idx[0]])
    assert got[0]["peak_BW"] == pytest.approx(f1, rel=1e-3) and got[1]["peak_BW"] == pytest.approx(
        f2, rel=1e-3
    )
    assert got[0]["rel_error_pct"] == pytest.approx(10.0, abs=0.5) and got[1]["rel_error_pct"] < 0
    assert all(p["rel_error_pct"] == 0 for p in peak_errors(ref, ref, idx, pct))


def test_the_cycle_runs_from_heel_strike_to_heel_strike(study):
    from musdisc.gait.inputs import foot_contacts
    from musdisc.io.loads import read_external_loads
    from musdisc.io.osim.reader import read_osim

    out, res = study
    g = shared_data_dir() / "gait2392"
    model = read_osim(g / "subject01_simbody.osim")
    on, off = foot_contacts(
        read_external_loads(g / "subject01_walk1_grf.xml", model), model, {"calcn_r", "toes_r"}
    )
    assert res["cycle_s"] == pytest.approx([on[0], on[1]]) and 0.5 < on[0] < on[1] < 2.0
    assert 55 < res["toe_off_percent"] < 70  # stance is ~60% of a walking cycle
    pct = np.array(res["percent"])
    assert -2 < pct[0] <= 0.5 and 99 <= pct[-1] < 101


@pytest.mark.parametrize(
    "lines, message",
    [
        ("adductor_magnus_mid = [1, 2, 3, 4, 5]", "fewer than the muscle's minimum of 6"),
        ("adductor_magnus_mid = [2, 6, 6, 7, 8]", "Mod1 is one line"),
        ("adductor_magnus_mid = [1, 8, 6, 7, 8]", "must not decrease"),
        ("adductor_magnus_mid = [1, 6, 8]", "give 5 whole line counts"),
        ("gluteus_maximus = [1, 1, 1, 1, 1]", "no such muscle"),
    ],
)
def test_explicit_line_counts_are_checked_before_any_work(tmp_path, capsys, lines, message):
    if not (shared_data_dir() / "gait2392").is_dir() or not (shared_data_dir() / "tlem2").is_dir():
        pytest.skip("gait2392 or tlem2 data not found (set MUSDISC_SHARED_DATA)")
    p = _appended(tmp_path, TLEM_EXAMPLE, f"\n[study.lines]\n{lines}\n")
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and not out.exists(), err


def test_explicit_line_counts_are_used(tmp_path):
    from musdisc.io.osim.reader import read_osim

    if not (shared_data_dir() / "gait2392").is_dir() or not (shared_data_dir() / "tlem2").is_dir():
        pytest.skip("gait2392 or tlem2 data not found (set MUSDISC_SHARED_DATA)")
    counts = [1, 6, 7, 9, 12]
    p = _appended(
        tmp_path,
        TLEM_EXAMPLE,
        'muscles = ["adductor_magnus_mid", "gluteus_medius_anterior"]\n\n'
        f"[study.lines]\nadductor_magnus_mid = {counts}\n",
    )
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 0
    res = json.loads((out / "study.json").read_text())
    assert res["muscles"]["adductor_magnus_mid"]["levels"] == counts
    assert res["muscles"]["adductor_magnus_mid"]["levels_from"] == "study file"
    assert res["muscles"]["gluteus_medius_anterior"]["levels_from"] == "convergence"
    assert [r["lines_per_muscle"]["adductor_magnus_mid"] for r in res["levels"][:5]] == counts
    names = [m["name"] for m in read_osim(out / "Mod4.osim")["muscles"]]
    assert sum(n.startswith("adductor_magnus_mid_") for n in names) == 9
    # the published row keeps only the selected parts' elements
    assert set(res["levels"][5]["lines_per_muscle"]) == {"adductor_magnus_mid", "gluteus_medius_anterior"}


def test_a_window_given_as_the_cycle_is_kept(tmp_path):
    if not (shared_data_dir() / "gait2392").is_dir():
        pytest.skip("gait2392 data not found")
    p = _edited(tmp_path, EXAMPLE, 'cycles = "R"\n', "")
    cfg = load_study(p)
    (a,) = cfg.analyses
    assert (a.t0, a.t1) == (0.5, 2.0) and not a.heel_strike and a.toe_off_s is None
    with pytest.raises(InputError, match="needs window"):
        load_study(_edited(tmp_path, EXAMPLE, 'window = [0.5, 2.0]\ncycles = "R"\n', ""))


REFERENCE = Path(__file__).with_name("chapter4_before_issue12.json")


def _compare_with_before(res: dict, case: str) -> None:
    """study.json against the numbers of the built-in cases before the generic study file (the
    code of commit 8bb5428, `case = "gait2392"` / `case = "tlem2"`, run on the same data and
    stored to 9 decimals): line counts, cycle, toe-off, every level's peaks and errors."""
    ref = json.loads(REFERENCE.read_text())[case]
    assert res["cycle_s"] == pytest.approx(ref["cycle_s"], abs=1e-12)
    assert res["toe_off_percent"] == pytest.approx(ref["toe_off_percent"], abs=1e-9)
    assert {m: v["levels"] for m, v in res["muscles"].items()} == ref["muscles"]
    assert len(res["levels"]) == len(ref["levels"])
    for row, want in zip(res["levels"], ref["levels"], strict=True):
        assert row["total_lines"] == want["total_lines"], want["level"]
        for kind, peaks in want["joints"].items():
            for p, w in zip(row["joints"][kind], peaks, strict=True):
                for key in ("peak_BW", "t_percent", "rel_error_pct"):
                    assert p[key] == pytest.approx(w[key], abs=2e-9), (want["level"], kind, key)
    if "without_wrapping" in ref:
        for name, joints in ref["without_wrapping"].items():
            for kind, peaks in joints.items():
                got = [p["peak_BW"] for p in res["without_wrapping"][name][kind]]
                assert got == pytest.approx(peaks, abs=2e-9), (name, kind)


def test_gait2392_results_unchanged(study):
    _compare_with_before(study[1], "gait2392")


def test_tlem_results_unchanged(tlem_study):
    _compare_with_before(tlem_study[1], "tlem2")


def test_across_trials_statistics():
    from musdisc.studies.chapter4 import across_trials

    def peaks(v, e):
        return {"ankle": [{"peak_BW": v, "t_percent": 40.0, "ref_t_percent": 41.0, "rel_error_pct": e}]}

    got = across_trials([peaks(5.0, 1.0), peaks(6.0, -2.0), peaks(7.0, 4.0)])["ankle"][0]
    assert got["peak_BW"] == 6.0 and got["peak_BW_sd"] == pytest.approx(1.0)
    assert (got["peak_BW_min"], got["peak_BW_max"]) == (5.0, 7.0)
    assert got["rel_error_pct"] == pytest.approx(1.0) and got["rel_error_pct_sd"] == pytest.approx(3.0)
    assert got["n_trials"] == 3 and got["t_percent"] == 40.0
    one = across_trials([peaks(5.0, 1.0)])["ankle"][0]
    assert one["peak_BW_sd"] == 0.0 and one["peak_BW"] == 5.0


def test_many_trials_keep_per_trial_peaks_and_their_spread(tmp_path):
    """Two trials (the walk's right cycle found from the ground reactions, and a window a little
    inside it): every level runs on both; the levels' peaks are the trials' mean, SD and range
    (numpy on the per-trial values), the first trial alone equals the one-trial study."""
    if not (shared_data_dir() / "gait2392").is_dir():
        pytest.skip("gait2392 data not found")
    text = EXAMPLE.read_text()
    second = (
        '\n[[trial]]\nname = "walk1 window"\n'
        'ik = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_ik.mot"\n'
        'external_loads = "${MUSDISC_SHARED_DATA}/gait2392/subject01_walk1_grf.xml"\n'
        "window = [0.63, 1.84]\n"
    )
    text = text.replace('cycles = "R"\n', 'cycles = "R"\n' + second, 1)
    p = tmp_path / "s.toml"
    p.write_text(text)
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 0
    res = json.loads((out / "study.json").read_text())
    assert res["n_trials"] == 2 and [t["label"] for t in res["trials"]] == ["walk1", "walk1 window"]
    assert res["trials"][1]["window_s"] == [0.63, 1.84] and res["trials"][1]["cycle"] == "window"
    _compare_with_before(
        {**res, "levels": [{**r, "joints": r["trials"]["walk1"]} for r in res["levels"]]}, "gait2392"
    )
    for row in res["levels"]:
        for kind, peaks in row["joints"].items():
            for k, p in enumerate(peaks):
                v = np.array([row["trials"][t][kind][k]["peak_BW"] for t in ("walk1", "walk1 window")])
                e = np.array([row["trials"][t][kind][k]["rel_error_pct"] for t in ("walk1", "walk1 window")])
                assert p["peak_BW"] == pytest.approx(v.mean()) and p["peak_BW_sd"] == pytest.approx(
                    v.std(ddof=1)
                )
                assert (p["peak_BW_min"], p["peak_BW_max"]) == (v.min(), v.max())
                assert p["rel_error_pct"] == pytest.approx(e.mean())
                assert p["rel_error_pct_sd"] == pytest.approx(e.std(ddof=1))
    grid = np.array(res["percent_grid"])
    assert grid[0] == 0 and grid[-1] == 100
    mean = np.array(res["mean_curves_BW"]["Mod5"])
    per = [np.interp(grid, t["percent"], np.array(t["curves_BW"]["Mod5"])[:, 0]) for t in res["trials"]]
    assert mean[:, 0] == pytest.approx(np.mean(per, axis=0))
    html = (out / "report.html").read_text()
    assert "walk1 window" in html and "Mean over the 2 trial cycles" in html and "trial_curves.png" in html


GC5_EXAMPLE = ROOT / "examples" / "gc5_walking.toml"


@pytest.fixture(scope="module")
def gc5_study(tmp_path_factory):
    if not (shared_data_dir() / "gc5" / "GC5.osim").is_file():
        pytest.skip("GC5 data not found (set MUSDISC_SHARED_DATA)")
    out = tmp_path_factory.mktemp("gc5_study")
    import warnings

    with (
        warnings.catch_warnings()
    ):  # the shipped files' datafile and patella warnings (tests/gait/test_gc5.py)
        warnings.simplefilter("ignore")
        assert main(["study", str(GC5_EXAMPLE), "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "study.json").read_text())


def test_gc5_study_per_trial_and_spread_at_the_left_leg(gc5_study):
    from musdisc.io.osim.reader import read_osim

    out, res = gc5_study
    assert res["joints"] == ["hip_l", "walker_knee_l", "ankle_l"] and res["side"] == "L"
    assert [t["label"] for t in res["trials"]] == ["ss1", "ss3"] and res["physiology"] is True
    assert set(res["muscles"]) == {"glmax_l", "glmed_l", "glmin_l", "addmag_l"}
    assert res["muscles"]["addmag_l"]["bundles"] == [
        "addmagDist_l",
        "addmagIsch_l",
        "addmagMid_l",
        "addmagProx_l",
    ]
    for row in res["levels"]:
        assert row["status"] == {"solved": sum(len(t["percent"]) for t in res["trials"])}
        assert set(row["joints"]) == {"hip", "knee", "ankle"} and set(row["trials"]) == {"ss1", "ss3"}
        for kind, peaks in row["joints"].items():
            for k, p in enumerate(peaks):
                v = [row["trials"][t][kind][k]["peak_BW"] for t in ("ss1", "ss3")]
                assert p["peak_BW"] == pytest.approx(np.mean(v)) and p["peak_BW_sd"] == pytest.approx(
                    np.std(v, ddof=1)
                )
                assert 1.0 < p["peak_BW"] < 8.0, (row["level"], kind)
    # the merged lines keep their nearest bundle's wrap cylinder; the bundles are gone; F0 is kept
    base = read_osim(shared_data_dir() / "gc5" / "GC5.osim")
    f0 = {m["name"]: m["max_isometric_force"] for m in base["muscles"]}
    mod5 = read_osim(out / "Mod5.osim")
    for g, v in res["muscles"].items():
        lines = [m for m in mod5["muscles"] if m["name"].startswith(g + "_")]
        assert len(lines) == v["levels"][-1], g
        assert sum(m["max_isometric_force"] for m in lines) == pytest.approx(sum(f0[b] for b in v["bundles"]))
        assert not any(m["name"] in v["bundles"] for m in mod5["muscles"])
        for m in lines:
            b = int(m["name"][len(g) + 2 :].split("_")[0]) - 1 if m["name"][len(g) + 1] == "b" else None
            want = {
                w["name"]
                for w in next(x for x in base["muscles"] if x["name"] == v["bundles"][b or 0]).get("wraps")
                or []
            }
            assert {w["name"] for w in m.get("wraps") or []} == want, m["name"]
    html = (out / "report.html").read_text()
    assert "ss3" in html and "with muscle physiology" in html and "trial_curves.png" in html


def test_gc5_has_no_full_left_cycle(tmp_path, capsys):
    if not (shared_data_dir() / "gc5" / "GC5.osim").is_file():
        pytest.skip("GC5 data not found (set MUSDISC_SHARED_DATA)")
    import warnings

    p = _edited(tmp_path, GC5_EXAMPLE, "window = [0.0, 1.09]", 'cycles = "L"')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["study", str(p), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "[[trial]] 1 ('ss1') cycles = 'L'" in err and "heel strikes of side L (GRF1): none" in err, err


def _manifest_of_merged(tmp_path, name: str, bundles: list[str], x: np.ndarray | None = None) -> Path:
    """A dataset manifest whose one muscle is the merge of ``bundles`` of gait2392 (its points in
    ground at the default pose, moved by the rigid transform ``x`` if given), PCSA = F0 / 1 MPa."""
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.studies.chapter4 import merge_muscles

    osim = shared_data_dir() / "gait2392" / "subject01_simbody.osim"
    model = read_osim(osim)
    km = KinematicModel(model, source=str(osim))
    xg = km.body_transforms(km.default_pose)[0]
    m = merge_muscles(model, osim, name, [mu for mu in model["muscles"] if mu["name"] in bundles], xg, "t")
    x = np.eye(4) if x is None else x

    def pts(a) -> str:
        moved = a.points @ x[:3, :3].T + x[:3, 3]
        return "[" + ", ".join("[" + ", ".join(repr(float(c)) for c in p) + "]" for p in moved) + "]"

    f0 = sum(mu["max_isometric_force"] for mu in model["muscles"] if mu["name"] in bundles)
    text = f'[dataset]\nunits = "m"\n\n[[muscles]]\nname = "{name}"\npcsa_m2 = {f0 / 1e6!r}\n'
    for side, areas in (("origin", m.origins), ("insertion", m.insertions), ("via", m.vias)):
        for a in areas:
            text += f'  [[muscles.{side}]]\n  body = "{a.body}"\n  points = {pts(a)}\n'
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def test_a_manifest_mapped_onto_the_model_equals_the_merge(tmp_path):
    """glut_med_r from a manifest holding the merged bundles' points (in a frame rotated and moved
    against the model's ground, the transform given per body), F0 the bundles' sum: the same
    line counts, models and peaks as the merge group."""
    if not (shared_data_dir() / "gait2392").is_dir():
        pytest.skip("gait2392 data not found")
    from scipy.spatial.transform import Rotation

    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel

    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    t[:3, 3] = [0.3, -1.2, 0.05]
    bundles = ["glut_med1_r", "glut_med2_r", "glut_med3_r"]
    manifest = _manifest_of_merged(tmp_path, "glut_med_r", bundles, t)
    osim = shared_data_dir() / "gait2392" / "subject01_simbody.osim"
    km = KinematicModel(read_osim(osim), source=str(osim))
    xg = km.body_transforms(km.default_pose)[0]
    xs = {b: (t @ xg[km.body_names.index(b)]).tolist() for b in ("pelvis", "femur_r")}
    group = (
        f'[[group]]\nname = "glut_med_r"\nsource = "manifest"\nmanifest = "{manifest}"\nframes = "ground"\n'
        f"transform = {{ pelvis = {xs['pelvis']}, femur_r = {xs['femur_r']} }}\n"
        'replaces = { glut_med_r = ["glut_med[1-3]_r"] }\n'
    )
    text = EXAMPLE.read_text()
    merge = '[[group]]\nname = "glut_med_r"\nsource = "merge"\nmuscles = ["glut_med[1-3]_r"]\n'
    assert merge in text
    only = text.split("[[group]]")[0] + merge  # one group: the study stays small
    a, b = tmp_path / "merge.toml", tmp_path / "manifest.toml"
    a.write_text(only)
    b.write_text(text.split("[[group]]")[0] + group)
    ra, rb = (tmp_path / "ra", tmp_path / "rb")
    assert main(["study", str(a), "--out", str(ra), "--no-progress"]) == 0
    assert main(["study", str(b), "--out", str(rb), "--no-progress"]) == 0
    sa, sb = (json.loads((r / "study.json").read_text()) for r in (ra, rb))
    assert sa["muscles"]["glut_med_r"]["levels"] == sb["muscles"]["glut_med_r"]["levels"]
    assert sb["muscles"]["glut_med_r"]["source"] == "manifest"
    assert sb["muscles"]["glut_med_r"]["max_isometric_force_N"] == pytest.approx(
        sa["muscles"]["glut_med_r"]["max_isometric_force_N"]
    )
    for la, lb in zip(sa["levels"], sb["levels"], strict=True):
        assert la["total_lines"] == lb["total_lines"]
        for kind in la["joints"]:
            for pa, pb in zip(la["joints"][kind], lb["joints"][kind], strict=True):
                assert pb["peak_BW"] == pytest.approx(pa["peak_BW"], rel=1e-7, abs=1e-9), (la["level"], kind)


@pytest.mark.opensim
@pytest.mark.parametrize("level", ["Mod1", "Mod5"])
def test_gc5_levels_equal_opensim(gc5_study, level, tmp_path):
    """OpenSim 4.6's static optimisation (with muscle physiology, as the study) and joint reaction
    on the exported GC5 level (merged gluteal and adductor lines, each over its bundle's wrap
    cylinder, the model's own actuators), trial ss1 with the same inputs: the left hip, knee and
    ankle contact peaks within 1% and at the same frame."""
    pytest.importorskip("opensim")
    from oracles.opensim_runs import (
        opensim_trial_inputs,
        reaction_resultant,
        run_joint_reaction,
        run_static_optimization,
    )

    out, res = gc5_study
    trial = res["trials"][0]
    g = shared_data_dir() / "gc5" / "trials"
    model = out / f"{level}.osim"
    t0, t1 = trial["window_s"]
    ik, grf = opensim_trial_inputs(
        model, g / "PS_ngait_og_ss1_kinematics.mot", g / "PS_ngait_og_ss1_External_Forces.xml", tmp_path
    )
    so = run_static_optimization(model, ik, grf, None, t0, t1, 6.0, use_muscle_physiology=res["physiology"])
    pairs = (("hip_l", "femur_l"), ("walker_knee_l", "tibia_l"), ("ankle_l", "talus_l"))
    jr = run_joint_reaction(
        model, ik, grf, so.forces, t0, t1, [j for j, _ in pairs], ["child"], ["ground"], lowpass=6.0
    )
    from musdisc.io.osim.reader import read_osim

    md = read_osim(model)
    bw = sum(b["mass"] for b in md["bodies"]) * np.linalg.norm(md["gravity"])
    curves = np.array(trial["curves_BW"][level])
    for k, (j, b) in enumerate(pairs):
        r = reaction_resultant(jr.table, j, b) / bw
        assert curves[:, k].max() == pytest.approx(r.max(), rel=0.01), j
        assert int(np.argmax(curves[:, k])) == int(np.argmax(r)), j


def test_landmark_fit_recovers_the_rigid_transform():
    """A manifest group's landmarks (model body frame) against the manifest's landmarks (data
    frame, moved by a known rigid transform plus 0.1 mm noise): the fitted X_DB is the transform
    (least squares); collinear landmarks are refused."""
    if not (shared_data_dir() / "gait2392").is_dir():
        pytest.skip("gait2392 data not found")
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from musdisc.io.osim.reader import read_osim
    from musdisc.studies.chapter4 import _manifest_link
    from musdisc.studies.study_file import Group

    osim = shared_data_dir() / "gait2392" / "subject01_simbody.osim"
    model = read_osim(osim)
    x = np.eye(4)
    x[:3, :3] = Rotation.from_euler("zyx", [70, 10, -25], degrees=True).as_matrix()
    x[:3, 3] = [0.12, 0.9, -0.4]
    body = {
        "LE": [0.0, -0.40, 0.04],
        "ME": [0.0, -0.40, -0.04],
        "GT": [-0.01, 0.0, 0.07],
        "HJC": [0.0, 0.0, 0.0],
    }
    rng = np.random.default_rng(1)
    data = {n: x[:3, :3] @ np.array(p) + x[:3, 3] + rng.normal(0, 1e-4, 3) for n, p in body.items()}
    cfg = SimpleNamespace(model=osim)
    g = Group(1, "g", "manifest", (), frames="ground", bodies={"femur": "femur_r"})
    g.landmarks = {"femur": {n: np.array(p) for n, p in body.items()}}
    link = _manifest_link(cfg, g, SimpleNamespace(landmarks=data), model, "s.toml [[group]] 1")
    fit = link.x_db["femur_r"]
    assert np.allclose(fit[:3, :3] @ fit[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.abs(fit[:3, :3] - x[:3, :3]).max() < 2e-3 and np.abs(fit[:3, 3] - x[:3, 3]).max() < 2e-4
    # the bodies without landmarks stay in the model's ground at its default pose
    assert not np.allclose(link.x_db["pelvis"], fit)
    g.landmarks = {"femur": {n: np.array([0.0, -0.1 * k, 0.0]) for k, n in enumerate(body)}}
    with pytest.raises(InputError, match="collinear"):
        _manifest_link(cfg, g, SimpleNamespace(landmarks=data), model, "s.toml [[group]] 1")


#: the routed TLEM study's muscles: the short head of biceps femoris (its straight lines cut the
#: femoral condyles; the routing's cylinder about the knee axis leaves none through bone) and the
#: anterior gluteus medius (a sphere on the femur; 20% of its force still through bone)
ROUTED_MUSCLES = ("biceps_femoris_caput_breve", "gluteus_medius_anterior")


def _routed_tlem_files(tmp_path: Path, frames: str = "manifest") -> Path:
    """The TLEM example with its manifest routed around bone (``routing = "bone"``) and two muscles."""
    leg = ROOT / "examples" / "tlem2_leg.toml"
    text = leg.read_text()
    assert 'frames = "ground"' in text
    manifest = tmp_path / "tlem2_leg_routed.toml"
    manifest.write_text(text.replace('frames = "ground"', 'frames = "ground"\nrouting = "bone"'))
    study = TLEM_EXAMPLE.read_text()
    old = 'manifest = "tlem2_leg.toml"\nframes = "manifest"'
    assert old in study
    muscles = ", ".join(f'"{m}"' for m in ROUTED_MUSCLES)
    p = tmp_path / "routed.toml"
    p.write_text(study.replace(old, f'manifest = "{manifest}"\nframes = "{frames}"\nmuscles = [{muscles}]'))
    return p


@pytest.fixture(scope="module")
def routed_tlem_study(tmp_path_factory):
    for d in ("gait2392/subject01_simbody.osim", "tlem2/tables_csv", "tlem2/bones_stl"):
        if not (shared_data_dir() / d).exists():
            pytest.skip(f"{d} not found (set MUSDISC_SHARED_DATA)")
    d = tmp_path_factory.mktemp("routed_tlem")
    out = d / "out"
    assert main(["study", str(_routed_tlem_files(d)), "--out", str(out), "--no-progress"]) == 0
    return d, out, json.loads((out / "study.json").read_text())


def _crossing_shares(km, names: list[str], link, bones, qs) -> list[float]:
    """The share (%) of the named muscles' force on lines crossing a bone mesh, pose by pose, with
    the paths of model ``km`` (wrap arcs sampled) and the bones moved by ``link``'s model."""
    from musdisc.discretise.crossing import crossings
    from musdisc.multibody.routing import WrapSurface, bone_transforms_ground, padded, sample_wrap_arcs

    idx = [km.muscle_index(n) for n in names]
    body_names = km.body_names
    surfaces = []
    for k in idx:
        surfaces.append(
            [
                WrapSurface(
                    w["name"],
                    body_names[w["body"]],
                    "sphere" if w["type"] == "WrapSphere" else "cylinder",
                    np.asarray(w["offset"]["translation"], float),
                    float(w["radius"]),
                    None if w["type"] == "WrapSphere" else _axis(w["offset"]["orientation"]),
                )
                for w in km.model["muscles"][k].get("wraps", [])
            ]
        )
    index = {b: j for j, b in enumerate(body_names)}
    out = []
    for q in qs:
        x = km.body_transforms(q)[0]
        paths = []
        for k, surf in zip(idx, surfaces, strict=True):
            bodies, pts = km.core.path_points(k, [float(v) for v in q])
            paths.append(sample_wrap_arcs(np.asarray(pts), list(bodies), x, surf, index))
        out.append(crossings(padded(paths), bones, bone_transforms_ground(link, bones, q)).share_pct)
    return out


def _axis(orientation) -> np.ndarray:
    """The z axis of OpenSim's body-fixed X-Y-Z rotation Rx(a) Ry(b) Rz(c): a cylinder's axis."""
    a, b, _ = orientation
    return np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])


def test_routed_study_wraps_every_line_and_crosses_no_bone_where_the_routing_says_so(routed_tlem_study):
    """routing = "bone" in the manifest: the study fits wrap surfaces to TLEM's bone meshes, takes
    the optimal counts from the routed sweep and writes every line of every level over the fitted
    surfaces; the routed lines of the muscle whose routing leaves no force through bone cross no
    mesh at any probe pose (its straight lines do), nor, with their lift-off points, the other's,
    whose fit leaves force through bone on the probe lines."""
    from musdisc.discretise.crossing import bone_meshes
    from musdisc.io.manifest import load_manifest
    from musdisc.io.osim.reader import read_osim
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.rom import link_dataset
    from musdisc.multibody.routing import probe_poses

    d, out, res = routed_tlem_study
    assert sorted(res["muscles"]) == sorted(ROUTED_MUSCLES)
    ds = load_manifest(d / "tlem2_leg_routed.toml")
    link = link_dataset(ds)
    bones = bone_meshes(ds)
    qs = probe_poses(link)
    kinds = set()
    for k, level in enumerate(("Mod1", "Mod2", "Mod3", "Mod4", "Mod5")):
        md = read_osim(out / f"{level}.osim")
        for m, v in res["muscles"].items():
            surf = [s["name"] for s in v["routing"]["surfaces"]]
            kinds |= {s["kind"] for s in v["routing"]["surfaces"]}
            lines = [mu for mu in md["muscles"] if mu["name"].rsplit("_", 1)[0] == m]
            assert len(lines) == v["levels"][k]
            assert surf and all([w["name"] for w in mu["wraps"]] == surf for mu in lines), m
    assert kinds == {"sphere", "cylinder"}
    md = read_osim(out / "Mod5.osim")
    md["wrapping"] = "geodesic"  # as the study runs the TLEM leg
    km = KinematicModel(md, str(out / "Mod5.osim"))
    straight = KinematicModel(
        dict(md, muscles=[{k: v for k, v in mu.items() if k != "wraps"} for mu in md["muscles"]]),
        "straight",
    )
    for m, v in res["muscles"].items():
        names = [mu["name"] for mu in md["muscles"] if mu["name"].rsplit("_", 1)[0] == m]
        routed = _crossing_shares(km, names, link, bones, qs)
        claimed = v["routing"]["probe_crossing_pct"]
        assert max(routed) == 0.0, (m, claimed)
        if claimed == 0.0:
            assert max(_crossing_shares(straight, names, link, bones, qs)) > 50.0, m
    assert any(v["routing"]["probe_crossing_pct"] > 0 for v in res["muscles"].values())


@pytest.mark.opensim
def test_routed_study_models_load_in_opensim_with_our_moment_arms(routed_tlem_study):
    """OpenSim 4.6 loads the routed study's Mod5 (the TLEM leg with the fitted WrapSphere and
    WrapCylinder and a PathWrapSet on every routed line) and gives musdisc's moment arms (musdisc
    computing the wrapping as OpenSim does) at poses across the walking range."""
    osim = pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
    from musdisc.multibody.kinematics import KinematicModel
    from oracles.opensim_runs import pristine_opensim_defaults

    _, out, res = routed_tlem_study
    path = out / "Mod5.osim"
    km = KinematicModel.from_osim(path)
    assert km.model.get("wrapping", "opensim") == "opensim"
    rng = np.random.default_rng(5)
    qs = rng.uniform(km.ranges[:, 0] * 0.4, km.ranges[:, 1] * 0.4, (4, len(km.coordinate_names)))
    _, ours = km.lengths_and_moment_arms(qs)
    worst, n, wrapped = 0.0, 0, 0
    with pristine_opensim_defaults(path):
        model = osim.Model(str(path))
        state = model.initSystem()
        coords = model.getCoordinateSet()
        muscles = model.getMuscles()
        for p, q in enumerate(qs):
            for c, v in zip(km.coordinate_names, q, strict=True):
                coords.get(c).setValue(state, float(v), False)
            model.realizePosition(state)
            for mi, name in enumerate(km.muscle_names):
                if name.rsplit("_", 1)[0] not in res["muscles"]:
                    continue
                wrapped += len(km.core.path_points(mi, [float(v) for v in q])[0]) > 2
                for c in km.spanned(mi):
                    r = muscles.get(name).computeMomentArm(state, coords.get(km.coordinate_names[c]))
                    worst = max(worst, abs(r - ours[p, mi, c]))
                    n += 1
    assert n >= 40 and wrapped > 0 and worst < 1e-6, (n, wrapped, worst)


def test_routed_study_refuses_a_manifest_mapped_onto_another_model(tmp_path, capsys):
    """routing = "bone" fits the surfaces in the manifest's own kinematic model: a group whose data
    are mapped onto the study model (frames "ground" or "body") is refused before any work."""
    if not (shared_data_dir() / "tlem2" / "bones_stl").is_dir():
        pytest.skip("tlem2 data not found (set MUSDISC_SHARED_DATA)")
    out = tmp_path / "o"
    p = _routed_tlem_files(tmp_path, frames="ground")
    assert main(["study", str(p), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert 'routing = "bone"' in err and "frames = 'ground'" in err and 'use frames = "manifest"' in err, err
    assert "[[group]] 1" in err and not out.exists()
