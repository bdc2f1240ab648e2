"""The ``musdisc`` command line.

    musdisc demo --out DIR                       # the whole pipeline on the embedded synthetic data
    musdisc fit DATASET                          # classify and fit every attachment area
    musdisc lines DATASET --muscle M -n 12 --out lines.csv
    musdisc effect DATASET -n 12                 # generalised force vectors Y_n
    musdisc convergence DATASET --out DIR        # density sweeps, minimum lines, large vs reduced
    musdisc report DIR                           # DIR/report.html with figures
    musdisc momentarms MODEL.osim --motion POSES.mot --out MA.csv
    musdisc build DATASET (--lines N | --density D | --converged) --osim OUT.osim
    musdisc gait MODEL.osim --ik IK.mot --external-loads LOADS.xml --actuators ACT.xml --out DIR
    musdisc study examples/gait2392_walking.toml --out DIR   (or tlem2_walking.toml, gc5_walking.toml)
    musdisc montecarlo examples/abductor_weakness.toml --out DIR [--samples N] [--resume]

DATASET is a TOML manifest (see ``musdisc.io.manifest``) or an NMSBuilder ``.nms`` file.
Errors go to stderr with what is wrong, where, and how to fix it; the exit status is then 2 and
no partial output is left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import warnings
from pathlib import Path

import numpy as np

from musdisc.io import options as opt

EPILOG = """\
units: everything inside is SI (m, N, N m). Manifests declare the units of their coordinates
(units = "mm" or "m"); implausible sizes are rejected with a message.

examples:
  musdisc demo --out out/demo
  musdisc fit examples/lhdl_hip.toml
  musdisc convergence examples/lhdl_hip.toml --out out/lhdl && musdisc report out/lhdl
  musdisc effect examples/lhdl_hip.toml --muscle gluteus_medius -n 4 --scheme strips

data: examples/*.toml find the shared test data through MUSDISC_SHARED_DATA
(default ../shared/data relative to the project root).
"""


def _load(path: str):
    from musdisc.io import load_dataset

    return load_dataset(path)


def _dataset_inputs(ds) -> list[tuple[str, str]]:
    """The files a dataset was read from that an output file must not replace: the manifest or
    .nms file, the points files, the meshes and the [kinematics] model."""
    inputs = [("the dataset", ds.source)]
    for m in ds.muscles:
        for a in (*m.origins, *m.insertions, *m.vias):
            if a.source and ": " not in a.source:  # "file.nms: set name" is within the dataset's file
                inputs.append((f"the points file of muscle {m.name!r}, area {a.name!r}", a.source))
    inputs += [(f"the mesh {mesh.name!r}", mesh.source) for mesh in ds.meshes if mesh.source]
    if isinstance(ds.kinematics.get("model"), str | Path):
        inputs.append(("the [kinematics] model", str(ds.kinematics["model"])))
    return inputs


def _muscles(ds, names):
    return [ds.muscle(n) for n in names] if names else list(ds.muscles)


def cmd_fit(args) -> int:
    from musdisc.discretise.lines import build

    ds = _load(args.dataset)
    out = []
    for m in _muscles(ds, args.muscle):
        core = build(m)
        areas = {"origin": m.origins, "insertion": m.insertions, "via": m.vias}
        for f in core.fits:
            a = areas[f["side"]][f["index"]]
            row = {
                "muscle": m.name,
                "side": f["side"],
                "area": a.name,
                "points": len(a.points),
                "shape": f["shape"],
                "forced": a.shape is not None,
                "rms_mm": round(1e3 * f["rms"], 3),
                "max_residual_mm": round(1e3 * f["max_residual"], 3),
                "longest_mm": round(1e3 * f["longest"], 2),
            }
            if "area" in f:
                row["area_mm2"] = round(1e6 * f["area"], 1)
            if "arc_length" in f:
                row["arc_length_mm"] = round(1e3 * f["arc_length"], 2)
            out.append(row)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{'muscle':24} {'side':9} {'area':34} {'pts':>4} {'shape':6} {'rms mm':>7} {'max mm':>7}")
        for r in out:
            shape = r["shape"] + ("*" if r["forced"] else "")
            print(
                f"{r['muscle'][:24]:24} {r['side']:9} {r['area'][:34]:34} {r['points']:4d} {shape:6} "
                f"{r['rms_mm']:7.3f} {r['max_residual_mm']:7.3f}"
            )
        print("(* shape forced by the dataset; otherwise classified automatically)")
    return 0


def _straight_only(ds, command: str) -> None:
    """Says on stderr that ``command`` gives the chapter's straight lines where the dataset's
    routing is "bone" (it works in the dataset's frame, without the model the routing needs)."""
    from musdisc.multibody.routing import routing_of

    if routing_of(ds) == "bone":
        print(
            f"musdisc {command}: the chapter's straight lines in the dataset's frame (this dataset is "
            "routed around bone in convergence, build and validate; `musdisc build` writes the routed lines)",
            file=sys.stderr,
        )


def cmd_lines(args) -> int:
    from musdisc.discretise.lines import build, named
    from musdisc.io.atomic import write_text
    from musdisc.io.run_output import check_not_an_input

    ds = _load(args.dataset)
    if args.out:
        check_not_an_input(args.out, "--out", _dataset_inputs(ds))
    m = ds.muscle(args.muscle)
    _straight_only(ds, "lines")
    with named(m):
        lines = build(m).lines(args.n, args.scheme)
    rows = ["line,path_point,x_m,y_m,z_m"]
    for k, line in enumerate(lines):
        for j, p in enumerate(line):
            rows.append(f"{k},{j},{p[0]:.9g},{p[1]:.9g},{p[2]:.9g}")
    text = "\n".join(rows) + "\n"
    if args.out:
        write_text(args.out, text)
        print(f"wrote {len(lines)} lines of {m.name} to {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def cmd_effect(args) -> int:
    from musdisc.discretise.effect import effect, split
    from musdisc.discretise.lines import build, named

    ds = _load(args.dataset)
    _straight_only(ds, "effect")
    names = list(ds.reference_points)
    out = []
    for m in _muscles(ds, args.muscle):
        core = build(m)
        n = args.n if core.admissible(args.n, args.scheme) else core.next_admissible(args.n, args.scheme)
        refs = [ds.reference_points[r][1] for r in names]
        ins = {a.body for a in m.insertions}
        bodies = ["insertion" if ds.reference_points[r][0] in ins else "origin" for r in names]
        with named(m):
            y = effect(
                core,
                n,
                force=m.max_force_N,
                scheme=args.scheme,
                refs=np.array(refs) if refs else None,
                ref_bodies=bodies or None,
            )[0]
        e = split(y, names)
        out.append(
            {
                "muscle": m.name,
                "n": n,
                "requested_n": args.n,
                "force_N": e.force_origin_N.tolist(),
                "moment_origin_Nm": e.moment_origin_Nm.tolist(),
                "force_insertion_N": e.force_insertion_N.tolist(),
                "moment_insertion_Nm": e.moment_insertion_Nm.tolist(),
                "moments_about": {
                    k: {"origin_bone_Nm": a.tolist(), "insertion_bone_Nm": b.tolist()}
                    for k, (a, b) in e.moments_about.items()
                },
            }
        )
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for r in out:
            note = "" if r["n"] == r["requested_n"] else f" (n={r['requested_n']} not admissible)"
            print(f"{r['muscle']}: n = {r['n']}{note}")
            for key in ("force_N", "moment_origin_Nm", "force_insertion_N", "moment_insertion_Nm"):
                v = np.array(r[key])
                print(f"  {key:22} [{v[0]:10.4f} {v[1]:10.4f} {v[2]:10.4f}]  |.| = {np.linalg.norm(v):.4f}")
    return 0


#: the entries a run of each command writes into its folder: checked before the run against its
#: inputs (musdisc.io.run_output.check_outputs; the swap checks every entry the run wrote, too)
CONVERGENCE_OUTPUTS = ("convergence.json", "geometry.npz", "muscles.csv", "sweep.csv")
GAIT_OUTPUTS = (
    "inverse_dynamics.sto", "so_activation.sto", "so_force.sto", "joint_reaction.sto", "summary.json",
    "gait.html", "figures",
)
STUDY_OUTPUTS = (
    "study.json", "report.html", "peaks.csv", "lines_per_muscle.csv", "figures", "study_actuators.xml",
    "published.osim",
)


def cmd_convergence(args) -> int:
    from musdisc.io.run_output import check_outputs
    from musdisc.studies.chapter3 import run_dataset

    ds = _load(args.dataset)
    check_outputs(args.out, CONVERGENCE_OUTPUTS, "--out", _dataset_inputs(ds))
    res = run_dataset(
        ds,
        args.out,
        scheme=args.scheme,
        densities=args.densities,
        tolerance=args.tolerance,
        muscles=args.muscle,
        progress=not args.no_progress,
        poses=args.poses,
        about=args.about,
        routing=args.routing,
    )
    for m in res["muscles"]:
        p = m["poses"][0]
        dc = p["density_converged"]
        dc = "not converged" if dc is None else f"{dc:.2f} lines/mm (n={p['n_converged']})"
        # None: not judged (e.g. the moments about the centroids of a point-point muscle vanish)
        erm, erf = p["e_r_moment_pct"], p["e_r_force_pct"]
        erm = "n/a" if erm is None else f"{erm:.1f}%"
        erf = "n/a" if erf is None else f"{erf:.2f}%"
        # the share of the force on lines through bone (datasets with bone meshes), worst pose
        through = [q["crossing"]["large"]["pct"] for q in m["poses"] if q.get("crossing")]
        bone = f", through bone {max(through):.0f}% of the force" if through else ""
        surf = m.get("routing", {}).get("surfaces")
        if surf:
            bone += ", routed over " + ", ".join(
                f"{1e3 * s['radius_m']:.0f} mm {s['kind']} ({s['body']})" for s in surf
            )
        print(
            f"{m['name']:24} {'/'.join(m['origin_shapes'])}-{'/'.join(m['insertion_shapes'])}: "
            f"rank {m['rank']}, reduced n={p['n_reduced']}, large n={p['n_large']}, converged {dc}, "
            f"e_r moment {erm}, e_r force {erf}{bone}"
        )
    if res["settings"].get("routing_source") == "default" and res["settings"]["routing"] == "bone":
        print(ROUTED_BY_DEFAULT, file=sys.stderr)
    print(f"wrote {Path(args.out) / 'convergence.json'}", file=sys.stderr)
    return 0


def cmd_momentarms(args) -> int:
    from musdisc.io.atomic import write_text
    from musdisc.io.motion import read_motion
    from musdisc.io.run_output import check_not_an_input
    from musdisc.multibody.kinematics import KinematicModel

    check_not_an_input(args.out, "--out", [("the model", args.model), ("the motion", args.motion)])
    km = KinematicModel.from_osim(
        args.model, wrapping=args.wrapping, allow_unrepresented=args.allow_unrepresented
    )
    motion = read_motion(args.motion)
    q = km.poses_from_motion(motion, missing=args.missing)
    km.check_ranges(q, where=str(args.motion))  # PoseRangeWarnings, printed by main()
    sp = km.spanned_moment_arms(q)  # only the spanned pairs
    muscles, coords = km.muscle_names, km.coordinate_names
    names = [f"{muscles[m]},{coords[c]}" for m, c in zip(sp.muscle, sp.coordinate, strict=True)]
    if args.format == "wide":
        head = "time," + ",".join(n.replace(",", ":") for n in names)
        rows = [head] + [
            f"{t:.6g}," + ",".join(f"{v:.10g}" for v in sp.moment_arms[p]) for p, t in enumerate(motion.time)
        ]
    else:
        rows = ["time,muscle,coordinate,moment_arm_m"]
        for p, t in enumerate(motion.time):
            ts = f"{t:.6g}"
            rows.extend(f"{ts},{n},{v:.10g}" for n, v in zip(names, sp.moment_arms[p], strict=True))
    write_text(args.out, "\n".join(rows) + "\n")
    print(
        f"wrote {args.out}: {len(motion.time)} poses x {len(names)} muscle-coordinate pairs",
        file=sys.stderr,
    )
    return 0


#: said on stderr by convergence, build and validate when a manifest without a routing key is routed
ROUTED_BY_DEFAULT = (
    "routed around bone by default (the manifest has bone meshes and a [kinematics] model); "
    "--routing straight gives the chapter's straight lines"
)


def _routed_by_default(args, ds) -> bool:
    """No --routing and no [kinematics] routing, and the default routes (bone meshes, a model)."""
    from musdisc.multibody.routing import default_routing, routing_source

    return routing_source(ds, args.routing) == "default" and default_routing(ds) == "bone"


def cmd_build(args) -> int:
    from musdisc.io.run_output import check_not_an_input
    from musdisc.multibody.export import build_osim
    from musdisc.multibody.routing import build_routed_osim, routing_of

    ds = _load(args.dataset)
    check_not_an_input(args.osim, "--osim", _dataset_inputs(ds))
    if (args.routing or routing_of(ds)) == "bone":
        counts, routings = build_routed_osim(
            ds, args.osim, lines=args.lines, density=args.density, converged=args.converged,
            scheme=args.scheme, muscles=args.muscle,
        )
        for name, n in counts.items():
            surf = ", ".join(f"{s.kind} {1e3 * s.radius:.1f} mm on {s.body}" for s in routings[name].surfaces)
            print(f"{name:24} {n} lines, wrapping over: {surf or 'nothing'}")
        total = sum(counts.values())
        if _routed_by_default(args, ds):
            print(ROUTED_BY_DEFAULT, file=sys.stderr)
        print(f"wrote {args.osim}: {total} lines of action routed around bone", file=sys.stderr)
        return 0
    counts = build_osim(
        ds,
        args.osim,
        lines=args.lines,
        density=args.density,
        converged=args.converged,
        scheme=args.scheme,
        muscles=args.muscle,
    )
    for name, n in counts.items():
        print(f"{name:24} {n} lines")
    print(f"wrote {args.osim}: {sum(counts.values())} lines of action", file=sys.stderr)
    return 0


def cmd_validate(args) -> int:
    from musdisc.report.validation import write_validation_report
    from musdisc.studies.validation import run_validation, write_validation

    ds = _load(args.dataset)
    v = run_validation(
        ds, args.fibres, scheme=args.scheme, muscles=args.muscle, literature_dir=args.literature,
        routing=args.routing,
    )
    doc = write_validation(v, args.out, report=write_validation_report)
    for r in doc["scores"]:
        bundles = "" if r["rmse_bundles_mm"] is None else f", bundles {r['rmse_bundles_mm']:.1f} mm"
        cross = r["crossing_large_max_pct"]
        cross = "" if cross is None else f", through bone up to {cross:.0f}%"
        print(
            f"{r['muscle']:18} {r['coordinate']:16} RMSE large {r['rmse_large_mm']:.1f} mm, reduced "
            f"{r['rmse_reduced_mm']:.1f} mm{bundles}; in the fibres' 5-95% band "
            f"{100 * r['in_band_large']:.0f}%{cross}"
        )
    if _routed_by_default(args, ds):
        print(ROUTED_BY_DEFAULT, file=sys.stderr)
    print(f"wrote {Path(args.out) / 'report.html'}", file=sys.stderr)
    return 0


def cmd_gait(args) -> int:
    from tqdm.auto import tqdm

    from musdisc.gait.pipeline import run_gait, write_gait
    from musdisc.io.osim.reader import read_osim
    from musdisc.io.run_output import check_outputs, run_output
    from musdisc.report.gait import write_gait_report

    inputs = [("model", args.model), ("motion (--ik)", args.ik), ("ExternalLoads file", args.external_loads)]
    if args.actuators:
        inputs.append(("actuator set", args.actuators))
    check_outputs(args.out, GAIT_OUTPUTS, "--out", inputs)
    bar = tqdm(
        total=2, desc="gait", unit="step", disable=args.no_progress if hasattr(args, "no_progress") else True
    )
    model = read_osim(args.model, allow_unrepresented=args.allow_unrepresented)
    model["wrapping"] = args.wrapping
    bar.set_postfix_str("ID, SO, JR")
    res = run_gait(
        args.model,
        args.ik,
        args.external_loads,
        actuators_xml=args.actuators,
        t0=args.t0,
        t1=args.t1,
        lowpass=args.lowpass,
        physiology=args.physiology == "on",
        model=model,
        allow_unrepresented=args.allow_unrepresented,
        replace_actuators=args.replace_actuators,
    )
    out = Path(args.out)
    # the whole run is written into a folder beside the output and swapped in at the end
    with run_output(out) as tmp:
        bar.update(1)
        bar.set_postfix_str("writing")
        summary = write_gait(res, tmp, model, on=args.jr_on, frame=args.jr_in)
        write_gait_report(res, tmp)
        bar.update(1)
        bar.close()
    for j in ("hip", "knee", "ankle"):
        for name, v in summary["joints"].items():
            if name.startswith(j) or name.startswith(f"walker_{j}"):  # Rajagopal's walker_knee_r
                print(
                    f"{name:10} peak {v['peak_BW']:.2f} BW ({v['peak_N']:.0f} N) at t = {v['time_s']:.3f} s"
                )
    st = ", ".join(f"{n} {k}" for k, n in summary["so_status"].items())
    ms = summary["per_frame_ms"]
    steps = {"inverse_dynamics": "ID", "static_optimization": "SO", "joint_reaction": "JR"}
    cost = ", ".join(f"{steps.get(k, k)} {v:.2f} ms" for k, v in ms.items())
    print(f"static optimisation: {st} of {len(res.status)} frames; per frame: {cost}", file=sys.stderr)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def cmd_study(args) -> int:
    from musdisc.io.run_output import check_outputs
    from musdisc.report.study import write_study_report
    from musdisc.studies.chapter4 import load_study, run_study

    cfg = load_study(args.study)
    levels = tuple(f"Mod{k + 1}.osim" for k in range(len(cfg.levels) + 2))
    inputs = [("model", cfg.model)] + ([("actuator set", cfg.actuators)] if cfg.actuators else [])
    check_outputs(args.out, STUDY_OUTPUTS + levels, "--out", inputs)
    res = run_study(cfg, args.out, progress=not args.no_progress, report=write_study_report)
    for row in res["levels"]:
        peaks = "  ".join(
            f"{k} " + "/".join(f"{p['peak_BW']:.2f}" for p in v) for k, v in row["joints"].items()
        )
        print(f"{row['level'][:34]:34} {row['total_lines']:4d} lines  {peaks}")
    if res.get("n_trials", 1) > 1:
        print(f"(peaks in BW: the mean over {res['n_trials']} trial cycles; per trial and SD in study.json)")
    print(f"wrote {Path(args.out) / 'study.json'} and report.html", file=sys.stderr)
    return 0


def cmd_montecarlo(args) -> int:
    from musdisc.report.montecarlo import write_montecarlo_report
    from musdisc.studies.montecarlo import load_montecarlo, run_montecarlo

    cfg = load_montecarlo(args.study, samples=args.samples, seed=args.seed, batch_size=args.batch_size)
    res = run_montecarlo(cfg, args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                         progress=not args.no_progress, report=write_montecarlo_report)
    for o in res["outputs"]:
        if o["component"] == "F":
            print(f"{o['name']:22} baseline {o['baseline_BW']:.2f}  mean {o['mean_BW'] or float('nan'):.2f}  "
                  f"SD {o['sd_BW'] or float('nan'):.2f} BW  (n {o['n_samples']})")
    s = res["samples"]
    print(f"{s['n_ok']} of {s['n']} samples ran ({s['n_failed']} failed, {s['n_with_infeasible_frames']} "
          f"with unsolved frames); wrote {Path(args.out) / 'summary.json'} and report.html", file=sys.stderr)
    return 0


def cmd_report(args) -> int:
    from musdisc.report.convergence import write_report

    path = write_report(Path(args.dir), progress=not args.no_progress)
    print(f"wrote {path}")
    return 0


def cmd_demo(args) -> int:
    from musdisc.datasets import synthetic_manifest
    from musdisc.io import load_dataset
    from musdisc.io.run_output import run_output
    from musdisc.report.convergence import write_report
    from musdisc.studies.chapter3 import run_dataset

    manifest = synthetic_manifest()
    print(f"demo dataset (synthetic, analytic geometry): {manifest}", file=sys.stderr)
    ds = load_dataset(manifest)
    # the convergence results and the report are one run: both or neither replace a previous demo
    with run_output(args.out) as tmp:
        res = run_dataset(ds, tmp, scheme=args.scheme, progress=not args.no_progress)
        write_report(tmp, progress=not args.no_progress)
    path = Path(args.out) / "report.html"
    for m in res["muscles"]:
        p = m["poses"][0]
        print(
            f"{m['name']:18} rank {m['rank']}, n_large {p['n_large']}, e_r moment {p['e_r_moment_pct']:.1f}%"
        )
    print(f"wrote {path}")
    return 0


#: (kind, what to give) of the input arguments that are files
OSIM = ("file", "the OpenSim model file (.osim)")
MOT = ("file", "the motion file (.mot/.sto)")
STUDY = ("file", "the study file (.toml)")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="musdisc",
        description="Discretise muscles into lines of action from their attachment areas and "
        "measure their mechanical effect (Valente, Chapter 3).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from musdisc import __version__

    p.add_argument("--version", action="version", version=f"musdisc {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name, help_, func):
        s = sub.add_parser(
            name,
            help=help_,
            description=help_,
            epilog=EPILOG,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        s.set_defaults(func=func)
        s.add_argument(
            "--verbose", action="store_true", help="print every warning (many of one kind are grouped)"
        )
        return s

    def opensim_model(s):
        s.add_argument(
            "--wrapping",
            choices=["opensim", "geodesic"],
            default="opensim",
            help="opensim: OpenSim 4.6's wrap algorithms (default); geodesic: the exact shortest path "
            "over cylinders",
        )
        s.add_argument(
            "--allow-unrepresented",
            action="store_true",
            help="go on with model components musdisc does not represent (one grouped warning; the "
            "outputs they affect are marked) instead of refusing the model",
        )

    def dataset(s):
        s.add_argument(
            "dataset", type=opt.input_path("dataset"), help="TOML manifest or NMSBuilder .nms file"
        )

    def scheme(s):
        s.add_argument(
            "--scheme",
            choices=["strips", "equal-area"],
            default="equal-area",
            help="sampling of the areas: the chapter's strips, or equal-area cells "
            "(midpoint quadrature, faster convergence); default equal-area",
        )

    def muscles(s):
        s.add_argument("--muscle", action="append", help="only this muscle (repeatable)")

    def routing(s):
        s.add_argument(
            "--routing",
            choices=["straight", "bone"],
            default=None,
            help="straight: lines between the attachments and via areas; bone: wrapped over surfaces "
            "fitted to the bone meshes (default: the manifest's [kinematics] routing; without it bone where "
            "the manifest has bone meshes and a [kinematics] model, else straight)",
        )

    s = add("fit", "classify and fit every attachment area; print shapes and residuals", cmd_fit)
    dataset(s)
    muscles(s)
    s.add_argument("--json", action="store_true", help="print JSON instead of a table")

    s = add("lines", "generate n lines of action of one muscle (CSV, metres; the chapter's straight lines)",
            cmd_lines)
    dataset(s)
    s.add_argument("--muscle", required=True, help="muscle name")
    s.add_argument("-n", type=opt.count, required=True, help="number of lines (1 = centroid to centroid)")
    scheme(s)
    s.add_argument(
        "--out", type=opt.output_file("--out", "lines.csv"), help="CSV file to write (default: stdout)"
    )

    s = add("effect", "generalised force vector Y_n (forces N, moments N m; the chapter's straight lines)",
            cmd_effect)
    dataset(s)
    muscles(s)
    s.add_argument(
        "-n", type=opt.count, required=True, help="number of lines (the next admissible is used)"
    )
    scheme(s)
    s.add_argument("--json", action="store_true", help="print JSON")

    s = add(
        "convergence",
        "density sweep, converged density, minimum lines, large vs reduced errors",
        cmd_convergence,
    )
    dataset(s)
    s.add_argument(
        "--out",
        type=opt.output_dir("--out"),
        required=True,
        help="output folder (convergence.json, CSV tables)",
    )
    muscles(s)
    scheme(s)
    s.add_argument(
        "--tolerance",
        type=opt.tolerance,
        default=0.05,
        help="relative moment error that counts as converged (default 0.05)",
    )
    s.add_argument(
        "--densities",
        type=opt.densities,
        default=None,
        help="lines per mm of the longest attachment dimension, start:stop:step or a "
        "comma list (default 0.01:1:0.01)",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument(
        "--poses",
        choices=["reference", "rom"],
        default="reference",
        help="reference: the dataset as digitised; rom: the model's default pose and the "
        "extreme poses of the chapter's Table 2 (needs [kinematics] in the manifest)",
    )
    s.add_argument(
        "--about",
        choices=["centroid", "joint"],
        default="centroid",
        help="judge moments about the attachment centroids (Chapter 3) or about the "
        "centres of the joints each muscle spans (Chapter 4; needs [kinematics])",
    )
    routing(s)

    s = add(
        "build", "write the dataset's muscles discretised into lines of action as an OpenSim model", cmd_build
    )
    dataset(s)
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--lines", type=opt.count, help="lines per muscle (the next admissible count is used)")
    g.add_argument(
        "--density", type=opt.density, help="lines per mm of each muscle's longest attachment dimension"
    )
    g.add_argument(
        "--converged",
        action="store_true",
        help="each muscle's converged line count (reference pose, 5%% tolerance)",
    )
    s.add_argument(
        "--osim",
        type=opt.output_file("--osim", "model.osim"),
        required=True,
        help="OpenSim model to write (needs [kinematics] model)",
    )
    muscles(s)
    scheme(s)
    routing(s)

    s = add(
        "validate",
        "hip moment arms of the dataset's lines against a many-fibre muscle model, the dataset model's "
        "bundles and published curves (RMSE table, report.html)",
        cmd_validate,
    )
    dataset(s)
    s.add_argument(
        "--fibres",
        type=opt.input_path("--fibres", "folder", "the folder of the Results_*.mat files"),
        required=True,
        help="folder of the fibre model's Results_*_hip_<motion>.mat files (LHDL: reference/fibre_models)",
    )
    s.add_argument(
        "--literature",
        type=opt.input_path("--literature", "folder", "the folder of published curves"),
        help="folder of published curves (default: literature/ beside the fibre folder, if present)",
    )
    s.add_argument(
        "--out",
        type=opt.output_dir("--out"),
        required=True,
        help="output folder (validation.json, moment_arms.csv, report.html)",
    )
    muscles(s)
    scheme(s)
    routing(s)

    s = add(
        "gait",
        "inverse dynamics, static optimisation and joint reaction over a walking trial "
        "(OpenSim's definitions)",
        cmd_gait,
    )
    s.add_argument("model", type=opt.input_path("model", *OSIM), help="OpenSim 4 model (.osim)")
    opensim_model(s)
    s.add_argument(
        "--ik", type=opt.input_path("--ik", *MOT), required=True, help="inverse-kinematics motion (.mot)"
    )
    s.add_argument(
        "--external-loads",
        type=opt.input_path("--external-loads", "file", "the ExternalLoads .xml"),
        required=True,
        help="OpenSim ExternalLoads .xml (with its GRF .mot)",
    )
    s.add_argument(
        "--actuators",
        type=opt.input_path("--actuators", "file", "the actuator set .xml"),
        help="reserve/residual actuator set .xml, added to the model's own actuators (as OpenSim's "
        "AnalyzeTool with replace_force_set false)",
    )
    s.add_argument(
        "--replace-actuators",
        action="store_true",
        help="use the --actuators file's actuators instead of the model's own (the muscles stay)",
    )
    s.add_argument("--t0", type=opt.finite("--t0"), help="start time, s (default: the motion's first)")
    s.add_argument("--t1", type=opt.finite("--t1"), help="end time, s (default: the motion's last)")
    s.add_argument(
        "--lowpass",
        type=opt.positive("--lowpass"),
        help="low-pass cut-off for the coordinates, Hz (as OpenSim)",
    )
    s.add_argument(
        "--physiology",
        choices=["off", "on"],
        default="off",
        help="off: ideal force generators F = a F0 (the thesis); on: each muscle's strength its rigid-tendon "
        "active force-length-velocity at the frame (OpenSim's use_muscle_physiology = true)",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument(
        "--jr-on",
        choices=["child", "parent"],
        default="child",
        help="report each joint's reaction on its child (default) or parent body",
    )
    s.add_argument(
        "--jr-in",
        choices=["ground", "child", "parent"],
        default="ground",
        help="frame the reactions are expressed in (default ground)",
    )
    s.add_argument("--out", type=opt.output_dir("--out"), required=True, help="output folder")

    s = add(
        "study",
        "Chapter 4: discretised models Mod1-Mod5 and their joint contact forces in walking",
        cmd_study,
    )
    s.add_argument(
        "study",
        type=opt.input_path("study", *STUDY),
        help="study file (TOML: [study] model, [[trial]] tables, [[group]] tables; format in "
        "musdisc.studies.study_file), e.g. examples/gait2392_walking.toml or examples/gc5_walking.toml",
    )
    s.add_argument(
        "--out",
        type=opt.output_dir("--out"),
        required=True,
        help="output folder (study.json, Mod1..Mod5.osim, report.html)",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")

    s = add(
        "montecarlo",
        "Chapters 5-6: Latin-hypercube Monte Carlo of uncertain inputs (F0, joint landmarks, attachment "
        "points, line counts) over walking trials, on Dask",
        cmd_montecarlo,
    )
    s.add_argument(
        "study", type=opt.input_path("study", *STUDY),
        help="Monte Carlo study file (TOML), e.g. examples/abductor_weakness.toml, "
        "examples/landmark_uncertainty.toml, examples/discretisation_uncertainty.toml",
    )
    s.add_argument("--out", type=opt.output_dir("--out"), required=True,
                   help="run folder (samples.csv, batches/, summary.json, outputs.csv, report.html)")
    s.add_argument("--samples", type=int, help="number of samples N (default: the file's)")
    s.add_argument("--seed", type=int, help="seed of the Latin hypercube (default: the file's)")
    s.add_argument("--batch-size", type=int, help="samples per batch (default: the file's)")
    s.add_argument("--scheduler", help="address of a running Dask scheduler (default: a LocalCluster)")
    s.add_argument("--workers", type=opt.workers, help="worker processes of the LocalCluster (default: the "
                   "CPU count; at most 8 per core); 0 runs in this process without Dask")
    s.add_argument("--resume", action="store_true", help="continue the run in --out, skipping its batches")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")

    s = add(
        "momentarms",
        "moment arms (-dL/dq, m) of every muscle about every coordinate it spans, "
        "for every pose of a motion file",
        cmd_momentarms,
    )
    s.add_argument("model", type=opt.input_path("model", *OSIM), help="OpenSim 4 model (.osim)")
    opensim_model(s)
    s.add_argument(
        "--motion",
        type=opt.input_path("--motion", *MOT),
        required=True,
        help=".mot/.sto with one pose per row (degrees when its header says inDegrees=yes)",
    )
    s.add_argument(
        "--out",
        type=opt.output_file("--out", "moment_arms.csv"),
        required=True,
        help="CSV to write: time,muscle,coordinate,moment_arm_m",
    )
    s.add_argument(
        "--format",
        choices=["long", "wide"],
        default="long",
        help="long: one row per (time, muscle, coordinate); wide: one row per time, one column "
        "muscle:coordinate per spanned pair (both only the pairs a muscle spans)",
    )
    s.add_argument(
        "--missing",
        choices=["error", "default"],
        default="error",
        help="coordinates absent from the motion: an error (default) or their default values",
    )

    s = add("report", "write DIR/report.html with figures from a convergence run", cmd_report)
    s.add_argument(
        "dir",
        type=opt.input_path("dir", "folder", "the folder of a convergence run"),
        help="folder written by `musdisc convergence`",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")

    s = add("demo", "run fit -> lines -> convergence -> report on the embedded synthetic dataset", cmd_demo)
    s.add_argument(
        "--out", type=opt.output_dir("--out"), default="out/demo", help="output folder (default out/demo)"
    )
    scheme(s)
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


#: warnings of one kind printed one by one; more are grouped on one line
WARNINGS_SHOWN = 3


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def warning_lines(command: str, caught: list[warnings.WarningMessage], verbose: bool = False) -> list[str]:
    """The CLI's warning lines: one per warning, ``musdisc COMMAND: warning: ...``; more than
    :data:`WARNINGS_SHOWN` of one kind (same class, same message apart from the quoted names) become
    one line with their count and the first names (``verbose``: every warning on its own line)."""
    groups: dict[tuple[str, str], list[str]] = {}
    for w in caught:
        msg = _one_line(w.message)
        kind = re.sub(r"'[^']*'", "'...'", msg)
        groups.setdefault((w.category.__name__, kind), []).append(msg)
    lines = []
    for (_, kind), msgs in groups.items():
        if verbose or len(msgs) <= WARNINGS_SHOWN:
            lines += [f"musdisc {command}: warning: {m}" for m in msgs]
            continue
        names = [n.group(1) for m in msgs if (n := re.search(r"'([^']*)'", m))]
        shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
        lines.append(f"musdisc {command}: warning: {len(msgs)} x {kind}: {shown}; see --verbose")
    return lines


#: exit status when the output's reader closed the pipe (128 + SIGPIPE, as a program killed by it)
EXIT_BROKEN_PIPE = 141
#: exit status after Ctrl-C (128 + SIGINT) and after a SIGTERM (128 + SIGTERM)
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


class Terminated(BaseException):
    """SIGTERM arrived (``kill``, ``timeout``, a batch scheduler): raised in the main thread so
    that a run being written is cleaned up (its temporary folder deleted) as after Ctrl-C."""


def _on_sigterm(signum, frame):
    raise Terminated


@contextlib.contextmanager
def _sigterm_raises():
    """SIGTERM raises :class:`Terminated` while the command runs (main thread only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def main(argv: list[str] | None = None) -> int:
    from musdisc.errors import MusdiscError
    from musdisc.io.paths import recording_reads

    args = parser().parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, error = 2, None
        try:
            # the files the command reads are noted: no output of its run may replace one
            with _sigterm_raises(), recording_reads():
                code = args.func(args)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
        except (KeyboardInterrupt, Terminated) as e:
            # the run's temporary output is gone (run_output, atomic_path); the output location is
            # as it was, or holds a resumable Monte Carlo run
            how = "interrupted" if isinstance(e, KeyboardInterrupt) else "terminated (SIGTERM)"
            left = (
                "the batches written so far stay in --out: continue with --resume"
                if args.command == "montecarlo"
                else "the output location is as it was"
            )
            print(f"musdisc {args.command}: {how}; {left}", file=sys.stderr)
            return EXIT_INTERRUPTED if isinstance(e, KeyboardInterrupt) else EXIT_TERMINATED
        except BrokenPipeError:
            # the reader of the output went away (musdisc fit --json | head): no error of the run;
            # stdout goes to /dev/null so that the interpreter's last flush does not complain
            with contextlib.suppress(OSError, ValueError):
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return EXIT_BROKEN_PIPE
        except MusdiscError as e:
            error = str(e)
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as e:
            error = str(e)
        except UnicodeDecodeError as e:  # a reader that did not name the file; the readers should
            error = f"a file is not UTF-8 text ({e}); save it as UTF-8"
        except OSError as e:  # a full disk, a read-only folder: said, not a traceback
            error = f"{e.strerror or e}: {e.filename or ''}".rstrip(": ")
    for line in warning_lines(args.command, caught, getattr(args, "verbose", False)):
        print(line, file=sys.stderr)
    if error is not None:
        print(f"musdisc {args.command}: error: {error}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
