"""Latin-hypercube Monte Carlo (musdisc.studies.montecarlo): the study file's checks, the
statistics, and runs of Chapter 5's abductor-weakness design on gait2392 (few samples): in
process, on a LocalCluster of 2 worker processes, through a scheduler address, with a worker
killed mid-run, with the driver interrupted and resumed; the numbers are the same every way."""

from __future__ import annotations

import logging
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from musdisc.cli import main
from musdisc.errors import InputError
from musdisc.studies import montecarlo as mc

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "abductor_weakness.toml"
N = 16


@pytest.fixture(scope="module")
def study(shared) -> Path:
    if not (shared / "gait2392" / "subject01_simbody.osim").is_file():
        pytest.skip("gait2392 walking data not in the shared data")
    os.environ.setdefault("MUSDISC_SHARED_DATA", str(shared))
    return EXAMPLE


def _cfg(study: Path, batch_size: int = 4) -> mc.MonteCarloConfig:
    return mc.load_montecarlo(study, samples=N, batch_size=batch_size)


def _numbers(out: Path) -> dict:
    """What must not depend on workers, batches or interruptions: every sample's arrays."""
    r = mc.read_results(out)
    d = {k: r[k] for k in ("sample", "ok", "x", "infeasible_frames", "lines")}
    for t, v in r["trials"].items():
        d.update({f"{t}/{k}": a for k, a in v.items()})
    return d


def _same(a: dict, b: dict) -> None:
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def _stats(summary: dict) -> list:
    return [{k: v for k, v in o.items()} for o in summary["outputs"]]


@pytest.fixture(scope="module")
def reference(study, tmp_path_factory) -> tuple[Path, dict]:
    """The uninterrupted in-process run (no Dask), one batch of 16."""
    out = tmp_path_factory.mktemp("mc") / "reference"
    summary = mc.run_montecarlo(_cfg(study, batch_size=N), out, workers=0, progress=False)
    return out, summary


def _cluster(n: int = 2):
    from dask.distributed import LocalCluster

    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.CRITICAL,
    )


# --- the reference run itself ---------------------------------------------------------------


def test_reference_run_writes_samples_batches_and_statistics(reference):
    out, s = reference
    rows = (out / "samples.csv").read_text().splitlines()
    assert (
        rows[0] == "sample,GMedA_F0_fraction,GMedM_F0_fraction,GMedP_F0_fraction,GMinA_F0_fraction,"
        "GMinM_F0_fraction,GMinP_F0_fraction,TFL_F0_fraction"
    )
    x = np.array([[float(v) for v in r.split(",")[1:]] for r in rows[1:]])
    assert x.shape == (N, 7)
    assert np.array_equal(x, mc.read_results(out)["x"])
    # Latin hypercube: one sample in each of the N strata of every input, within [0, 1)
    assert all(sorted(np.floor(x[:, k] * N).astype(int)) == list(range(N)) for k in range(7))
    assert [p.name for p in sorted((out / "batches").iterdir())] == ["batch-00000.parquet"]
    # outputs: 2 hip peaks, 2 knee peaks, 1 ankle peak, 4 components each; 7 muscles, 2 of them
    # with 2 peaks
    names = [o["name"] for o in s["outputs"]]
    assert len(names) == 5 * 4 + 9 and "hip_r_peak2_F_BW" in names and "ankle_r_peak1_Fy_BW" in names
    assert "glut_med1_r_peak2_BW" in names and "iliacus_r_peak1_BW" in names
    r = mc.read_results(out)
    walk = r["trials"]["walk1"]
    for o in s["outputs"]:
        use = r["ok"] & walk["solved"][:, o["frame"]]
        if o["kind"] == "contact":
            v = walk["curves_BW"][
                use, s["joints"].index(o["joint"]), o["frame"], mc.COMPONENTS.index(o["component"])
            ]
        else:
            v = walk["muscles_BW"][use, s["muscle_outputs"].index(o["muscle"]), o["frame"]]
        assert o["n_samples"] == use.sum()
        assert o["n_excluded_unsolved_frame"] == (r["ok"] & ~walk["solved"][:, o["frame"]]).sum()
        assert o["mean_BW"] == pytest.approx(v.mean()) and o["sd_BW"] == pytest.approx(v.std(ddof=1))
        assert o["min_BW"] <= o["mean_BW"] <= o["max_BW"]
        assert o["cv_pct"] == pytest.approx(100 * o["sd_BW"] / abs(o["mean_BW"]))
        assert [x["input"] for x in o["sensitivity"]] == sorted(
            (x["input"] for x in o["sensitivity"]),
            key=lambda i: -abs(next(y["prcc"] for y in o["sensitivity"] if y["input"] == i) or 0),
        )
        assert o["convergence"]["n"][-1] == o["n_samples"]
        assert o["convergence"]["mean_BW"][-1] == pytest.approx(o["mean_BW"])
    # the baseline's hip magnitude has its two peaks in stance, the second the larger (gait2392)
    hip = [o for o in s["outputs"] if o["joint"] == "hip_r" and o["component"] == "F"]
    assert hip[0]["time_s"] < hip[1]["time_s"] and hip[1]["baseline_BW"] > hip[0]["baseline_BW"] > 2.0
    # the whole F curve at 100% F0 is larger at the hip's second peak than the weakened mean
    assert s["samples"]["n"] == N and s["samples"]["n_failed"] == 0
    assert s["samples"]["infeasible_frames_total"] == int(r["infeasible_frames"].sum())
    assert (out / "summary.json").is_file() and (out / "outputs.csv").read_text().count("\n") == N + 1


def test_weak_gluteus_medius_anterior_drives_the_hip_force(reference):
    """Chapter 5, Table 2: the anterior gluteus medius is the input most correlated with the hip
    and knee contact forces."""
    _, s = reference
    top = {o["name"]: o["sensitivity"][0]["input"] for o in s["outputs"] if o["sensitivity"]}
    assert top["knee_r_peak2_F_BW"] == "GMedA_F0_fraction"
    assert top["hip_r_peak2_F_BW"] == "GMedA_F0_fraction"
    # each compartment's own force follows its own strength first
    assert top["glut_med1_r_peak1_BW"] == "GMedA_F0_fraction" and top["tfl_r_peak1_BW"] == "TFL_F0_fraction"


# --- execution on Dask: the same numbers ----------------------------------------------------


def test_local_cluster_of_two_workers_and_one_worker_equal_the_in_process_run(study, reference, tmp_path):
    ref, ref_summary = reference
    s2 = mc.run_montecarlo(_cfg(study, batch_size=3), tmp_path / "two", workers=2, progress=False)
    assert s2["execution"]["mode"] == "LocalCluster (2 workers)" and s2["execution"]["batches"] == 6
    assert len(list((tmp_path / "two" / "batches").glob("batch-*.parquet"))) == 6
    s1 = mc.run_montecarlo(_cfg(study, batch_size=5), tmp_path / "one", workers=1, progress=False)
    assert s1["execution"]["mode"] == "LocalCluster (1 workers)"
    _same(_numbers(ref), _numbers(tmp_path / "two"))
    _same(_numbers(ref), _numbers(tmp_path / "one"))
    assert _stats(s2) == _stats(ref_summary) == _stats(s1)


def test_cli_through_a_scheduler_address(study, reference, tmp_path, capsys):
    from dask.distributed import Client

    ref, ref_summary = reference
    with _cluster(2) as cluster, Client(cluster) as client:
        out = tmp_path / "remote"
        code = main(
            [
                "montecarlo",
                str(study),
                "--out",
                str(out),
                "--samples",
                str(N),
                "--batch-size",
                "4",
                "--scheduler",
                cluster.scheduler_address,
                "--no-progress",
            ]
        )
        assert code == 0
        # the scheduler's own workers ran the batches
        assert len(client.scheduler_info()["workers"]) == 2
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["execution"]["mode"].startswith(cluster.scheduler_address)
    _same(_numbers(ref), _numbers(out))
    assert _stats(s) == _stats(ref_summary)
    assert (out / "report.html").read_text().count("<tr>") >= 20
    for fig in ("contact_curves_walk1", "muscle_curves_walk1", "convergence"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000, fig
    html = (out / "report.html").read_text()
    assert "Sensitivity" in html and "<th>unsolved frames</th>" in html
    assert "hip_r_peak1_F_BW" in capsys.readouterr().out


def test_a_worker_killed_during_the_run_loses_no_sample_and_duplicates_none(study, reference, tmp_path):
    from dask.distributed import Client, default_client

    ref, _ = reference
    killed: list[int] = []

    def kill_one_busy_worker(b: int, path: Path) -> None:
        if killed:
            return
        client = default_client()  # the run's own client
        pids = client.run(os.getpid)
        busy = [w for w, keys in client.processing().items() if keys and w in pids]
        assert busy, "no batch left in flight to lose"
        os.kill(pids[busy[0]], signal.SIGKILL)
        killed.append(pids[busy[0]])

    with _cluster(2) as cluster:
        out = tmp_path / "killed"
        s = mc.run_montecarlo(
            _cfg(study, batch_size=1),
            out,
            scheduler=cluster.scheduler_address,
            progress=False,
            on_batch=kill_one_busy_worker,
        )
        with Client(cluster) as client:
            # the nanny restarted the worker: a new process
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and len(client.scheduler_info()["workers"]) < 2:
                time.sleep(0.1)
            assert killed[0] not in client.run(os.getpid).values()
    assert len(killed) == 1
    files = sorted((out / "batches").glob("batch-*.parquet"))
    assert len(files) == N  # one batch per sample, each once
    r = mc.read_results(out)
    assert list(r["sample"]) == list(range(N))
    _same(_numbers(ref), _numbers(out))
    assert s["samples"]["n"] == N


class Interrupt(Exception):
    pass


def test_interrupted_driver_resumes_to_the_same_numbers(study, reference, tmp_path):
    ref, ref_summary = reference
    out = tmp_path / "interrupted"

    def stop_after_first(b: int, path: Path) -> None:
        raise Interrupt(f"after batch {b}")

    with pytest.raises(Interrupt):
        mc.run_montecarlo(_cfg(study), out, workers=0, progress=False, on_batch=stop_after_first)
    assert [p.name for p in (out / "batches").glob("batch-*.parquet")] == ["batch-00000.parquet"]
    assert not (out / "summary.json").exists()
    first = (out / "batches" / "batch-00000.parquet").stat().st_mtime_ns
    # what a crash mid-write leaves: a temporary file, never a batch
    (out / "batches" / ".batch-00001.parquet.x1y2.tmp").write_bytes(b"PAR1 half a file")
    # without --resume the run refuses to overwrite; with it, the rest runs on 2 workers
    with pytest.raises(InputError, match="--resume"):
        mc.run_montecarlo(_cfg(study), out, workers=0, progress=False)
    s = mc.run_montecarlo(_cfg(study), out, workers=2, progress=False, resume=True)
    assert s["execution"]["batches_resumed"] == 1 and s["execution"]["batches_run"] == 3
    assert (out / "batches" / "batch-00000.parquet").stat().st_mtime_ns == first  # not recomputed
    _same(_numbers(ref), _numbers(out))
    assert _stats(s) == _stats(ref_summary)


def test_resume_refuses_another_seed_or_batch_size(study, reference, tmp_path):
    out = tmp_path / "r"
    with pytest.raises(Interrupt):
        mc.run_montecarlo(
            _cfg(study),
            out,
            workers=0,
            progress=False,
            on_batch=lambda b, p: (_ for _ in ()).throw(Interrupt()),
        )
    other = mc.load_montecarlo(study, samples=N, batch_size=4, seed=99)
    with pytest.raises(InputError, match="another study file, --samples or --seed"):
        mc.run_montecarlo(other, out, workers=0, progress=False, resume=True)
    with pytest.raises(InputError, match="--batch-size 4"):
        mc.run_montecarlo(_cfg(study, batch_size=8), out, workers=0, progress=False, resume=True)


def test_a_sample_that_raises_is_recorded_and_excluded(study, reference, tmp_path, monkeypatch):
    real = mc.evaluate
    calls = []

    def flaky(ctx, fractions):
        calls.append(1)
        if len(calls) == 4:  # the baseline, then samples 0, 1, 2: sample 2 raises
            raise FloatingPointError("injected")
        return real(ctx, fractions)

    monkeypatch.setattr(mc, "evaluate", flaky)
    s = mc.run_montecarlo(_cfg(study), tmp_path / "f", workers=0, progress=False)
    assert s["samples"]["n_failed"] == 1 and s["samples"]["n_ok"] == N - 1
    assert s["samples"]["failures"] == [{"sample": 2, "error": "FloatingPointError: injected"}]
    ref_out, ref = reference
    solved = mc.read_results(ref_out)["trials"]["walk1"]["solved"][2]
    for o, o_ref in zip(s["outputs"], ref["outputs"], strict=True):
        # sample 2 left the statistics of every output it counted in, and only those
        assert o["n_samples"] == o_ref["n_samples"] - int(solved[o["frame"]])
    assert "injected" in (tmp_path / "f" / "outputs.csv").read_text().splitlines()[3]


# --- the study file --------------------------------------------------------------------------


def _bad(tmp_path: Path, study: Path, old: str, new: str) -> Path:
    text = study.read_text()
    assert old in text
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    ("old", "new", "args", "message"),
    [
        ("samples = 200", "smaples = 200", [], "unknown key 'smaples' in [sampling]; did you mean 'samples'"),
        (
            "window = [0.5, 1.6]",
            'window = [0.5, "abc"]',
            [],
            "[[trial]] 0 ('walk1') window.1 must be a number, not 'abc'",
        ),
        (
            "window = [0.5, 1.6]",
            "window = [1.6, 0.5]",
            [],
            "[[trial]] 0 ('walk1') window = [1.6, 0.5] must be [t0, t1]",
        ),
        (
            '"glut_max1_r", "iliacus_r"]',
            '"glut_max1_r", "iliacus"]',
            [],
            "[outputs] muscles ('iliacus'): 'iliacus' matches no muscle",
        ),
        ("muscle_peaks = { glut_med1_r = 2", "muscle_peaks = { glut_med9_r = 2", [], "peaks.glut_med9_r"),
        (
            'lo = 0.0\nhi = 1.0\n\n[[inputs]]\nname = "GMedM"',
            'lo = 0.6\nhi = 0.5\n\n[[inputs]]\nname = "GMedM"',
            [],
            "[[inputs]] 0 ('GMedA') lo = 0.6 must be below hi = 0.5",
        ),
        ("samples = 200", "samples = 200", ["--samples", "13"], "--samples = 13 is fewer than 2 x 7 inputs"),
        ("samples = 200", "samples = 10", [], "[sampling] samples = 10 is fewer than 2 x 7 inputs"),
        (
            'muscles = ["tfl_r"]',
            'muscles = ["tfl"]',
            [],
            "[[inputs]] 6 ('TFL') muscles: 'tfl' matches no muscle",
        ),
        ('muscles = ["tfl_r"]', 'muscles = ["glut_med1_r"]', [], "'glut_med1_r' is also an input of 'GMedA'"),
        (
            'distribution = "uniform"\nlo = 0.0',
            'distribution = "uniform"\nmean = 0.0',
            [],
            "mean: not a parameter of distribution 'uniform'",
        ),
        (
            'joints = ["hip_r", "knee_r", "ankle_r"]',
            'joints = ["hip_r", "knee"]',
            [],
            "[outputs] peaks.knee_r: 'knee_r' is not in [outputs] joints",
        ),
        ('frame = "child"', 'frame = "femur"', [], "[outputs] frame must be one of"),
    ],
)
def test_a_bad_study_file_is_refused_before_any_work(study, tmp_path, capsys, old, new, args, message):
    bad = _bad(tmp_path, study, old, new)
    out = tmp_path / "out"
    assert main(["montecarlo", str(bad), "--out", str(out), "--workers", "0", "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert not out.exists()


def test_distributions_map_the_hypercube():
    u = mc.latin_hypercube(3, 50, seed=1)
    assert u.shape == (50, 3) and np.array_equal(u, mc.latin_hypercube(3, 50, seed=1))
    assert not np.array_equal(u, mc.latin_hypercube(3, 50, seed=2))
    uni = mc.Input("a", ("x",), "uniform", {"lo": 0.2, "hi": 0.6})
    assert np.allclose(uni.ppf(np.array([0.0, 0.5, 1.0])), [0.2, 0.4, 0.6])
    tn = mc.Input("b", ("x",), "truncnormal", {"mean": 0.5, "sd": 0.5, "lo": 0.1, "hi": 0.9})
    v = tn.ppf(u[:, 0])
    assert v.min() >= 0.1 and v.max() <= 0.9 and abs(np.median(v) - 0.5) < 0.05
    nn = mc.Input("c", ("x",), "normal", {"mean": 1.0, "sd": 0.1})
    assert nn.ppf(np.array([0.5]))[0] == pytest.approx(1.0) and nn.ppf(np.array([0.8413447]))[
        0
    ] == pytest.approx(1.1, abs=1e-6)


def test_prcc_separates_direct_effects_from_correlated_ones():
    rng = np.random.default_rng(0)
    x = mc.latin_hypercube(3, 400, seed=3)
    y = 3 * x[:, 0] - x[:, 1] + 0.05 * rng.standard_normal(400)  # x2 has no effect
    r, p = mc._prcc(x, y)
    assert r[0] > 0.9 and r[1] < -0.6 and abs(r[2]) < 0.15
    assert p[0] < 1e-10 and p[2] > 1e-3


def test_convergence_of_running_mean_and_sd():
    v = np.random.default_rng(1).normal(4.0, 0.5, 300)
    c = mc._convergence(v)
    assert c["n"][-1] == 300 and c["mean_BW"][-1] == pytest.approx(v.mean())
    assert c["sd_BW"][-1] == pytest.approx(v.std(ddof=1))
    assert c["converged_5pct"] and c["last_10pct_variation_mean_pct"] < 1
    short = mc._convergence(np.array([1.0, 5.0, 1.0, 9.0]))
    assert not short["converged_5pct"]


def test_a_home_folder_that_does_not_exist_is_named(tmp_path, capsys):
    """A trial file under ``~user/`` of an unknown user: exit 2 naming the key, not a RuntimeError."""
    import re

    src = (Path(__file__).resolve().parents[2] / "examples" / "abductor_weakness.toml").read_text()
    study = tmp_path / "s.toml"
    study.write_text(re.sub(r'^ik = ".*"$', 'ik = "~nosuchuser_musdisc/x.mot"', src, count=1, flags=re.M))
    assert main(["montecarlo", str(study), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[[trial]] 0 ('walk1') ik" in err and "home folder is unknown" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def _tree(folder: Path) -> dict:
    return {
        str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None for p in sorted(folder.rglob("*"))
    }


@pytest.mark.parametrize("where", ["study", "model"])
def test_an_output_that_would_replace_an_input_is_refused(study, tmp_path, capsys, where):
    """--out holding the study file under the name of a file the run writes (summary.json), or the
    model in a folder it writes (figures/): refused, exit 2, --out as it was (the run writes into
    --out itself, to resume, so it is checked before the work and again once the inputs are read)."""
    out = tmp_path / "out"
    out.mkdir()
    text = study.read_text()
    if where == "study":
        study_file = out / "summary.json"
        study_file.write_text(text)
        message = "summary.json there"
    else:
        model = Path(os.path.expandvars("${MUSDISC_SHARED_DATA}/gait2392/subject01_simbody.osim"))
        (out / "figures").mkdir()
        (out / "figures" / model.name).write_bytes(model.read_bytes())
        study_file = tmp_path / "study.toml"
        old = 'model = "${MUSDISC_SHARED_DATA}/gait2392/subject01_simbody.osim"'
        assert old in text
        study_file.write_text(text.replace(old, f'model = "{out / "figures" / model.name}"'))
        message = "writes figures there"
    before = _tree(out)
    args = ["--out", str(out), "--samples", str(N), "--workers", "0", "--no-progress"]
    code = main(["montecarlo", str(study_file), *args])
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "give --out another folder" in err, err
    assert _tree(out) == before
