"""Validation of a dataset's lines of action against a many-fibre muscle model: the hip moment
arms of the LHDL hip's discretised muscles beside the 100 fibres per muscle of Modenese & Kohout
(2020), the LHDL OpenSim model's own bundles and published curves.

``musdisc validate examples/lhdl_hip.toml --fibres .../reference/fibre_models --out DIR``

For every dataset muscle with a fibre model and every hip motion of the fibre files (one
coordinate moving, the others at zero, as the fibre model's motions), over the fibre model's
angles:

* **ours**: the large (1 line/mm) and the reduced (rank(A); of the routed paths with routing
  "bone", :mod:`musdisc.multibody.routed_effect`) representations, written into the
  dataset's ``[kinematics]`` OpenSim model as one muscle per line (the ``musdisc build``
  writer), their moment arms computed as OpenSim computes them (the Rust kinematics:
  r = -dL/dq through the analytic path Jacobian); the muscle's curve is the force-weighted mean
  of its lines' moment arms (each line's share of PCSA x sigma);
* **fibres**: the fibre model's moment arms (``mom_arm_mat``, 100 fibres) with their mean and
  5-95% band. The fibre files store +dL/dq, the opposite sign of OpenSim's: they are negated
  here, so every curve is in OpenSim's convention (positive: the muscle's tension turns the
  coordinate positive: flexion, adduction, internal rotation of the right hip). The files give
  one row per interval of their angle grid; the rows are placed at the intervals' midpoints;
* **bundles**: the muscles of the ``[kinematics]`` model that the dataset muscle replaces (the
  LHDL model's hand-made bundles with via points), force-weighted by their maximum isometric
  forces;
* **literature** (``reference/literature`` beside the fibre folder, if present): Nemeth & Ohlsen
  1985 (gluteus maximus, mm, extension positive: negated), Dostal et al. 1986 (gluteus medius,
  cm, its flexion column) and Arnold et al. 2000 (psoas, cm, the mean of its three subjects),
  all over hip flexion; other subjects, drawn for orientation and not scored.

Scores per muscle and motion: the RMSE of the force-weighted curve against the fibres' mean, and
the share of the angles at which it lies inside the fibres' 5-95% band; and the share of the
force on lines through bone (:mod:`musdisc.discretise.crossing`) at each angle. Each row says
which of issue 15's targets it meets (``targets_met``) and, for each one missed, why as far as
the data show (``why_not``, :func:`targets_of`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musdisc.errors import InputError, MissingFileError
from musdisc.model import Dataset, Muscle

__all__ = [
    "FibreCurves",
    "MotionResult",
    "LiteratureCurve",
    "Validation",
    "line_moment_arms",
    "read_fibre_models",
    "read_literature",
    "run_validation",
]

#: the fibre files' motions: file suffix -> coordinate
MOTIONS = {"flexion": "hip_flexion_r", "adduction": "hip_adduction_r", "rotation": "hip_rotation_r"}
#: targets of issue 15 (the validation report says whether each is met)
TARGET_RMSE_MM = 8.0
TARGET_IN_BAND = 0.90
#: the bone-crossing check at every this many angles of a motion (and its first)
CROSSING_EVERY = 6


@dataclass(frozen=True)
class FibreCurves:
    """One muscle's fibres over one motion: ``angles_rad`` (k,), ``arms_m`` (k, fibres) in
    OpenSim's sign (the file's sign negated)."""

    muscle: str
    coordinate: str
    angles_rad: np.ndarray
    arms_m: np.ndarray
    source: str

    @property
    def mean_m(self) -> np.ndarray:
        return self.arms_m.mean(axis=1)

    def percentile_m(self, q: float) -> np.ndarray:
        return np.percentile(self.arms_m, q, axis=1)


@dataclass(frozen=True)
class LiteratureCurve:
    """A published moment-arm curve over ``coordinate``: ``angles_rad`` (k,), ``arms_m`` (k,),
    OpenSim's sign."""

    muscle: str
    coordinate: str
    label: str
    angles_rad: np.ndarray
    arms_m: np.ndarray


@dataclass
class MotionResult:
    """One muscle over one motion (arrays over the fibre model's angles, metres)."""

    muscle: str
    coordinate: str
    angles_rad: np.ndarray
    fibre_mean_m: np.ndarray
    fibre_p5_m: np.ndarray
    fibre_p95_m: np.ndarray
    large_m: np.ndarray
    reduced_m: np.ndarray
    bundles_m: np.ndarray | None
    crossing_large_pct: np.ndarray
    n_large: int
    n_reduced: int
    #: ||M_large - M_reduced|| / ||M_large|| of the hip moments (flexion, adduction, rotation), %
    e_r_hip_moment_pct: np.ndarray | None = None
    #: "mesh (body)" -> the largest share of the force (%) on lines crossing that bone mesh
    crossing_by_bone_pct: dict[str, float] = field(default_factory=dict)

    def rmse_mm(self, which: str) -> float | None:
        y = getattr(self, f"{which}_m")
        if y is None:
            return None
        return float(1e3 * np.sqrt(np.mean((y - self.fibre_mean_m) ** 2)))

    def in_band(self, which: str) -> float | None:
        y = getattr(self, f"{which}_m")
        if y is None:
            return None
        return float(np.mean((y >= self.fibre_p5_m) & (y <= self.fibre_p95_m)))


@dataclass
class Validation:
    dataset: str
    routing: str
    results: list[MotionResult]
    literature: list[LiteratureCurve]
    fibre_source: str
    notes: list[str] = field(default_factory=list)
    #: muscle -> its wrap surfaces (routing "bone"; musdisc.multibody.routing.MuscleRouting)
    routings: dict = field(default_factory=dict)
    #: muscle -> the point-like areas every line of it passes through: (side, area name) each
    funnels: dict = field(default_factory=dict)


def _mat(path: Path, key: str):
    import scipy.io

    from musdisc.io.paths import note_read

    note_read(path, "fibre results file")  # an input of the run (musdisc.io.run_output.check_outputs)
    try:
        return scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)[key]
    except (OSError, ValueError, KeyError, TypeError) as e:
        from musdisc.errors import MalformedFileError

        raise MalformedFileError(f"{path}: not a MATLAB file with {key!r} ({type(e).__name__}: {e})") from e


def read_fibre_models(folder: str | Path) -> dict[tuple[str, str], FibreCurves]:
    """The fibre files ``Results_LHDL_hip_<motion>.mat`` of ``folder``: (muscle, coordinate) ->
    curves; muscles as named in the files without their side prefix (``gluteus_maximus``)."""
    folder = Path(folder)
    files = sorted(folder.glob("Results_*_hip_*.mat")) if folder.is_dir() else []
    if not files:
        raise MissingFileError(
            f"{folder}: no fibre-model files (Results_*_hip_<motion>.mat); give --fibres the folder "
            "reference/fibre_models of the LHDL data"
        )
    out = {}
    for f in files:
        summary = _mat(f, "ResultsSummary")
        for name in summary._fieldnames:
            s = getattr(summary, name)
            q = np.asarray(s.ind_coord, dtype=float)
            arms = -np.asarray(s.mom_arm_mat, dtype=float)  # the files store +dL/dq
            if arms.shape[0] == len(q) - 1:
                q = 0.5 * (q[1:] + q[:-1])
            muscle = name.removeprefix("r_").removeprefix("l_")
            out[(muscle, str(s.ind_coord_name))] = FibreCurves(muscle, str(s.ind_coord_name), q, arms, str(f))
    return out


def read_literature(folder: str | Path) -> list[LiteratureCurve]:
    """The published curves of ``folder`` (Nemeth1985.mat, Dostal1986.mat, Arnold2000.mat; those
    present), over hip flexion, in OpenSim's sign and metres."""
    folder = Path(folder)
    out = []
    specs = (
        ("Nemeth1985", "gluteus_maximus", "Nemeth & Ohlsen 1985", [1], -1e-3),
        ("Dostal1986", "gluteus_medius", "Dostal et al. 1986", [1], 1e-2),
        ("Arnold2000", "psoas", "Arnold et al. 2000 (mean of 3)", [1, 2, 3], 1e-2),
    )
    for stem, muscle, label, cols, scale in specs:
        f = folder / f"{stem}.mat"
        if not f.is_file():
            continue
        d = np.asarray(_mat(f, stem).data, dtype=float)
        out.append(
            LiteratureCurve(
                muscle, "hip_flexion_r", label, np.radians(d[:, 0]), scale * d[:, cols].mean(axis=1)
            )
        )
    return out


def _fibre_name(fibres: dict, muscle: str) -> str | None:
    names = {m for m, _ in fibres}
    if muscle in names:
        return muscle
    cand = [n for n in names if muscle.startswith(n) or n.startswith(muscle)]
    return cand[0] if len(cand) == 1 else None


def line_moment_arms(osim: str | Path, line_names: list[str], q: np.ndarray, coordinate: str) -> np.ndarray:
    """Moment arms (p, len(line_names)) metres about ``coordinate`` of muscles of an OpenSim
    model at poses ``q`` (p, n_coordinates), as OpenSim computes them."""
    from musdisc.multibody.kinematics import KinematicModel

    km = KinematicModel.from_osim(osim)
    c = km.coordinate_index(coordinate)
    _, r = km.lengths_and_moment_arms(q)
    idx = [km.muscle_index(n) for n in line_names]
    return r[:, idx, c]


def _weighted(r: np.ndarray, w: np.ndarray) -> np.ndarray:
    return (r * w).sum(axis=1) / w.sum()


def run_validation(
    dataset: Dataset,
    fibres_dir: str | Path,
    *,
    scheme: str = "equal-area",
    literature_dir: str | Path | None = None,
    muscles: list[str] | None = None,
    routing: str | None = None,
) -> Validation:
    """Computes every curve and score (see the module docstring); nothing is written.

    routing : "straight" or "bone" (:mod:`musdisc.multibody.routing`; default: the manifest's)."""
    from musdisc.discretise.crossing import bone_meshes, crossings
    from musdisc.discretise.lines import build, named
    from musdisc.multibody.kinematics import KinematicModel
    from musdisc.multibody.rom import link_dataset
    from musdisc.multibody.routed_effect import routed_counts
    from musdisc.multibody.routing import (
        bone_transforms_ground,
        line_specs,
        padded,
        paths_in_pose,
        route_dataset,
        routed_model,
        routing_of,
    )

    fibres = read_fibre_models(fibres_dir)
    lit_dir = Path(literature_dir) if literature_dir else Path(fibres_dir).parent / "literature"
    literature = read_literature(lit_dir) if lit_dir.is_dir() else []
    link = link_dataset(dataset)
    if link is None or "model" not in dataset.kinematics:
        raise InputError(
            f'{dataset.source}: `musdisc validate` needs [kinematics] model = "base.osim" in the manifest '
            "(the model the lines are written into and moved with)"
        )
    base = dataset.kinematics["model"]
    mapping = dict(dataset.kinematics.get("muscles", {}))
    notes: list[str] = []
    selected = [dataset.muscle(m) for m in muscles] if muscles else list(dataset.muscles)
    pairs: list[tuple[Muscle, str]] = []
    for m in selected:
        f = _fibre_name(fibres, m.name)
        if f is None:
            notes.append(f"{m.name}: no fibre model in {fibres_dir}; not validated")
        else:
            pairs.append((m, f))
    if not pairs:
        raise InputError(
            f"{fibres_dir}: none of the dataset's muscles ({', '.join(m.name for m in selected)}) has a "
            f"fibre model there (it has {', '.join(sorted({m for m, _ in fibres}))})"
        )
    bones = bone_meshes(dataset) if dataset.meshes else ()
    routing = routing_of(dataset) if routing is None else routing
    routings = {}
    if routing == "bone":
        if not bones:
            raise InputError(f"{dataset.source}: routing = \"bone\" needs bone meshes ([[bodies]] meshes)")
        routings = route_dataset(dataset, link, scheme=scheme, muscles=[m.name for m, _ in pairs])
        for r in routings.values():
            notes += [f"{r.muscle}: {n}" for n in r.notes]
    specs, counts, info, funnels = [], {}, {}, {}
    for m, _ in pairs:
        core = build(m)
        funnels[m.name] = funnel_points(m, core)
        rt = routings.get(m.name)
        with named(m):
            if rt is not None and rt.reroutes:
                # the routed lines' own large and reduced counts (rank(A) of the routed paths)
                res = routed_counts(link, m, rt, scheme, notes)
            else:
                res = core.convergence(m.max_force_N, scheme=scheme)[0]
        for what, n in (("large", int(res["n_large"])), ("reduced", int(res["n_reduced"]))):
            with named(m):
                sp, shares = line_specs(link, m, routings.get(m.name), n, scheme, prefix=f"{m.name}__{what}")
            first = len(specs)
            specs += sp
            info[(m.name, what)] = (list(range(first, first + n)), shares, sp[0][3])
        counts[m.name] = (int(res["n_large"]), int(res["n_reduced"]))
    for rt in routings.values():
        if rt.lift is not None:
            notes += [f"{rt.muscle}: {n}" for n in dict.fromkeys(rt.lift.notes)]
    km0 = KinematicModel.from_osim(base)
    km = routed_model(link, specs)
    results = []
    for m, fname in pairs:
        for coord in MOTIONS.values():
            fc = fibres.get((fname, coord))
            if fc is None:
                continue
            c = km.coordinate_index(coord)
            q = np.tile(km.default_pose, (len(fc.angles_rad), 1))
            q[:, c] = fc.angles_rad
            _, r = km.lengths_and_moment_arms(q)
            curves, tau = {}, {}
            hip = [km.coordinate_index(x) for x in MOTIONS.values()]
            for what in ("large", "reduced"):
                idx, shares, _ = info[(m.name, what)]
                curves[what] = _weighted(r[:, idx, c], shares)
                # the hip moments of the muscle's force (N m per N of PCSA x sigma): (p, 3)
                tau[what] = np.stack([_weighted(r[:, idx, h], shares) for h in hip], axis=1)
            e_r = 100 * np.linalg.norm(tau["large"] - tau["reduced"], axis=1) / np.maximum(
                np.linalg.norm(tau["large"], axis=1), 1e-12
            )
            bundles = None
            if mapping.get(m.name):
                q0 = np.tile(km0.default_pose, (len(fc.angles_rad), 1))
                q0[:, km0.coordinate_index(coord)] = fc.angles_rad
                _, r0 = km0.lengths_and_moment_arms(q0)
                idx = [km0.muscle_index(b) for b in mapping[m.name]]
                w = np.array([km0.model["muscles"][i]["max_isometric_force"] for i in idx], dtype=float)
                bundles = _weighted(r0[:, idx, km0.coordinate_index(coord)], w)
            cross = np.full(len(fc.angles_rad), math.nan)
            by_bone: dict[str, float] = {}
            if bones:
                idx, shares, surf = info[(m.name, "large")]
                body_of = {b.name: b.body for b in bones}
                for k in range(0, len(q), CROSSING_EVERY):
                    paths = padded(paths_in_pose(km, idx, q[k], [surf] * len(idx)))
                    xk = bone_transforms_ground(link, bones, q[k])
                    ck = crossings(paths, bones, xk, shares)
                    cross[k] = ck.share_pct
                    for name, share in ck.by_bone.items():
                        key = f"{name} ({body_of[name]})"
                        by_bone[key] = max(by_bone.get(key, 0.0), 100.0 * share)
            results.append(
                MotionResult(
                    muscle=m.name,
                    coordinate=coord,
                    angles_rad=fc.angles_rad,
                    fibre_mean_m=fc.mean_m,
                    fibre_p5_m=fc.percentile_m(5),
                    fibre_p95_m=fc.percentile_m(95),
                    large_m=curves["large"],
                    reduced_m=curves["reduced"],
                    bundles_m=bundles,
                    crossing_large_pct=cross,
                    e_r_hip_moment_pct=e_r,
                    crossing_by_bone_pct={k: v for k, v in by_bone.items() if v > 0},
                    n_large=counts[m.name][0],
                    n_reduced=counts[m.name][1],
                )
            )
    lit = [
        LiteratureCurve(m.name, c.coordinate, c.label, c.angles_rad, c.arms_m)
        for c in literature
        for m, f in pairs
        if f == c.muscle
    ]
    v = Validation(dataset.name, routing, results, lit, str(fibres_dir), notes)
    v.routings = routings
    v.funnels = funnels
    return v


def funnel_points(m: Muscle, core) -> list[tuple[str, str]]:
    """The point-like areas every line of ``m`` passes through: each via area fitted as a point,
    and the origin or insertion when it is a single point-like sub-area."""
    areas = {"origin": m.origins, "insertion": m.insertions, "via": m.vias}
    out = []
    for f in core.fits:
        side = f["side"]
        if f["shape"] == "point" and (side == "via" or len(areas[side]) == 1):
            out.append((side, areas[side][f["index"]].name))
    return out


def targets_of(v: Validation, r: MotionResult) -> tuple[dict[str, bool], list[str]]:
    """Whether the large representation of one muscle over one motion meets each target of issue
    15 (``rmse``: RMSE against the fibres' mean <= TARGET_RMSE_MM; ``in_band``: inside the fibres'
    5-95% band at >= TARGET_IN_BAND of the angles; ``no_crossing``: no force on lines through bone
    at the checked angles), and for each target missed the reasons the data show: the error's sign
    and where it is largest, the bundles' error for comparison, lines through bone (and which bone
    meshes, the largest share on each), lines all through one point, the routing's own notes."""
    rmse, band = r.rmse_mm("large"), r.in_band("large")
    cross = None if np.isnan(r.crossing_large_pct).all() else float(np.nanmax(r.crossing_large_pct))
    met = {
        "rmse": rmse is not None and rmse <= TARGET_RMSE_MM,
        "in_band": band is not None and band >= TARGET_IN_BAND,
        "no_crossing": cross is not None and cross == 0.0,
    }
    why: list[str] = []
    err = 1e3 * (r.large_m - r.fibre_mean_m)
    k = int(np.argmax(np.abs(err)))
    at = f"{math.degrees(float(r.angles_rad[k])):.0f} deg"
    funnel = v.funnels.get(r.muscle, [])
    if not met["rmse"]:
        above = float(np.mean(err > 0))
        side = "larger" if above >= 0.5 else "smaller"
        why.append(
            f"RMSE {rmse:.1f} mm > {TARGET_RMSE_MM:g} mm: the lines' moment arm is {side} than the "
            f"fibres' mean at {100 * max(above, 1 - above):.0f}% of the angles (mean error "
            f"{float(err.mean()):+.1f} mm, largest {float(err[k]):+.1f} mm at {at})"
        )
        b = r.rmse_mm("bundles")
        if b is not None:
            why.append(
                f"the model's own bundles are at {b:.1f} mm"
                + (
                    " (within the target: paths in this model can meet it)"
                    if b <= TARGET_RMSE_MM
                    else " (off too: the fibre model differs from the model's own paths as well)"
                )
            )
    if not met["in_band"] and band is not None:
        width = 1e3 * float(np.mean(r.fibre_p95_m - r.fibre_p5_m))
        out = np.maximum(r.fibre_p5_m - r.large_m, r.large_m - r.fibre_p95_m)
        why.append(
            f"inside the fibres' 5-95% band at {100 * band:.0f}% of the angles (< "
            f"{100 * TARGET_IN_BAND:.0f}%; the band is {width:.1f} mm wide on average, the curve up to "
            f"{1e3 * float(out.max()):.1f} mm outside it)"
        )
    if funnel and not (met["rmse"] and met["in_band"]):
        names = " and ".join(f"the point-like {s} {n!r}" for s, n in funnel)
        why.append(
            f"every line passes through {names}, so there the lines share one path and have none of "
            "the fibres' spread"
        )
    if not met["no_crossing"]:
        if cross is None:
            why.append("no bone meshes checked: the crossing target cannot be judged")
        else:
            kc = int(np.nanargmax(r.crossing_large_pct))
            why.append(
                f"up to {cross:.0f}% of the force on lines through bone (at "
                f"{math.degrees(float(r.angles_rad[kc])):.0f} deg)"
                + (
                    "; through "
                    + ", ".join(
                        f"{k} up to {p:.0f}%"
                        for k, p in sorted(r.crossing_by_bone_pct.items(), key=lambda kv: -kv[1])
                    )
                    if r.crossing_by_bone_pct
                    else ""
                )
                + (
                    "; the lines are straight: route them with --routing bone"
                    if v.routing == "straight"
                    else ""
                )
            )
            rt = v.routings.get(r.muscle)
            if rt is not None:
                surf = ", ".join(f"{1e3 * s.radius:.0f} mm {s.kind} on {s.body}" for s in rt.surfaces)
                why.append(f"routed over {surf or 'no surface'}" + "".join(f"; {n}" for n in rt.notes))
    return met, why


def to_json(v: Validation) -> dict:
    """validation.json: settings, the scores per muscle and motion, the targets."""
    rows = []
    for r in v.results:
        rows.append(
            {
                "muscle": r.muscle,
                "coordinate": r.coordinate,
                "n_large": r.n_large,
                "n_reduced": r.n_reduced,
                "rmse_large_mm": r.rmse_mm("large"),
                "rmse_reduced_mm": r.rmse_mm("reduced"),
                "rmse_bundles_mm": r.rmse_mm("bundles"),
                "in_band_large": r.in_band("large"),
                "in_band_reduced": r.in_band("reduced"),
                "in_band_bundles": r.in_band("bundles"),
                "crossing_large_max_pct": None
                if np.isnan(r.crossing_large_pct).all()
                else float(np.nanmax(r.crossing_large_pct)),
                "e_r_hip_moment_max_pct": None
                if r.e_r_hip_moment_pct is None
                else float(np.max(r.e_r_hip_moment_pct)),
                "crossing_large_mean_pct": None
                if np.isnan(r.crossing_large_pct).all()
                else float(np.nanmean(r.crossing_large_pct)),
                "crossing_large_by_bone_max_pct": dict(r.crossing_by_bone_pct),
            }
        )
        met, why = targets_of(v, r)
        rows[-1]["targets_met"] = met
        rows[-1]["why_not"] = why
    return {
        "dataset": v.dataset,
        "routing": v.routing,
        "fibres": v.fibre_source,
        "sign_convention": (
            "OpenSim's: r = -dL/dq, positive when the muscle's tension turns the coordinate positive "
            "(flexion, adduction, internal rotation); the fibre files store +dL/dq and are negated"
        ),
        "targets": {"rmse_mm": TARGET_RMSE_MM, "in_band": TARGET_IN_BAND, "crossing_pct": 0.0},
        "scores": rows,
        "notes": v.notes,
    }


def curves_csv(v: Validation) -> str:
    """moment_arms.csv: one row per muscle, motion and angle (metres, degrees)."""
    lines = [
        "muscle,coordinate,angle_deg,fibre_mean_m,fibre_p5_m,fibre_p95_m,large_m,reduced_m,bundles_m,"
        "crossing_large_pct"
    ]
    for r in v.results:
        for k, a in enumerate(r.angles_rad):
            b = "" if r.bundles_m is None else repr(float(r.bundles_m[k]))
            c = "" if math.isnan(r.crossing_large_pct[k]) else repr(float(r.crossing_large_pct[k]))
            lines.append(
                f"{r.muscle},{r.coordinate},{math.degrees(a)!r},{float(r.fibre_mean_m[k])!r},"
                f"{float(r.fibre_p5_m[k])!r},{float(r.fibre_p95_m[k])!r},{float(r.large_m[k])!r},"
                f"{float(r.reduced_m[k])!r},{b},{c}"
            )
    return "\n".join(lines) + "\n"


def write_validation(v: Validation, out_dir: str | Path, report=None) -> dict:
    """Writes validation.json and moment_arms.csv (and the report, ``report(v, folder)``, when
    given) into ``out_dir``, all swapped in at the end; returns validation.json's content."""
    from musdisc.io.atomic import write_text
    from musdisc.io.run_output import run_output

    doc = to_json(v)
    with run_output(out_dir) as out:
        write_text(out / "validation.json", json.dumps(doc, indent=1))
        write_text(out / "moment_arms.csv", curves_csv(v))
        if report is not None:
            report(v, out)
    return doc
