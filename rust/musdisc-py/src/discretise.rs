//! Muscle discretisation: the attachment fits (`fit_point`, `fit_line`, `fit_plane`,
//! `classify`), the immutable fitted [`Muscle`] (lines of action, their effect, rank and
//! convergence) and the batched `sweep` over many muscles.
use crate::convert::{
    arr, body_of, classify_opts, p3, p3s, points_of, poses_of, refs_of, scheme_of, shape_of,
};
use crate::errors::{run, shape_err, to_py, ParameterError};
use musdisc_core::discretise::batch;
use musdisc_core::discretise::convergence::{
    convergence, length_scale, reduced_n, ConvergenceOptions, PoseConvergence,
};
use musdisc_core::discretise::effect::{generalised_force, matrix_a, rank, Pose, RANK_RTOL};
use musdisc_core::discretise::fit::{self, Fit, FitOptions};
use musdisc_core::discretise::lines::{AreaInput, Body, Lines, MuscleGeometry};
use musdisc_core::discretise::sampling::Scheme;
use musdisc_core::geom::P3;
use musdisc_core::EffectError as CoreEffectError;
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashMap;
use std::sync::Arc;

pub(crate) fn fit_dict<'py>(py: Python<'py>, f: &Fit) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("shape", f.shape().name())?;
    d.set_item("centroid", p3(py, &f.centroid()))?;
    d.set_item("rms", f.rms())?;
    d.set_item("max_residual", f.max_residual())?;
    d.set_item("longest", f.longest())?;
    match f {
        Fit::Point(p) => {
            d.set_item("extents", p.extents.to_vec())?;
        }
        Fit::Line(l) => {
            d.set_item("order", l.order)?;
            d.set_item("coeffs", p3s(py, &l.coeffs))?;
            d.set_item("arc_length", l.arc_length)?;
            d.set_item("t", arr(py, &[l.t.len()], l.t.clone()))?;
            d.set_item("extents", l.extents.to_vec())?;
            let curve: Vec<P3> = (0..=64).map(|k| l.eval(k as f64 / 64.0)).collect();
            d.set_item("curve", p3s(py, &curve))?;
        }
        Fit::Plane(p) => {
            d.set_item("normal", p3(py, &p.normal))?;
            d.set_item("u_axis", p3(py, &p.u_axis))?;
            d.set_item("v_axis", p3(py, &p.v_axis))?;
            d.set_item(
                "polygon_uv",
                arr(
                    py,
                    &[p.polygon.len(), 2],
                    p.polygon.iter().flat_map(|q| *q).collect(),
                ),
            )?;
            let poly3: Vec<P3> = p.polygon.iter().map(|q| p.to_3d(*q)).collect();
            d.set_item("polygon", p3s(py, &poly3))?;
            d.set_item("area", p.area)?;
            d.set_item("extents", p.extents.to_vec())?;
            d.set_item("point_extents", p.point_extents.to_vec())?;
        }
    }
    Ok(d)
}

/// Fits points as their centroid. points : (n, 3) float64, metres.
#[pyfunction]
pub(crate) fn fit_point<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let pts = points_of(&points, "points")?;
    let f = run(py, || {
        Ok(Fit::Point(fit::fit_point(&pts, &FitOptions::default())?))
    })?;
    fit_dict(py, &f)
}

/// Fits a polynomial line of order 1-3 by least squares (QR). points : (n, 3) float64, metres.
#[pyfunction]
#[pyo3(signature = (points, order, ordered=false))]
pub(crate) fn fit_line<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    order: usize,
    ordered: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let pts = points_of(&points, "points")?;
    let f = run(py, || {
        Ok(Fit::Line(fit::fit_line(
            &pts,
            order,
            ordered,
            &FitOptions::default(),
        )?))
    })?;
    fit_dict(py, &f)
}

/// Fits a least-squares plane (SVD) and the projected area. points : (n, 3) float64, metres.
#[pyfunction]
#[pyo3(signature = (points, outline=false))]
pub(crate) fn fit_plane<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    outline: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let pts = points_of(&points, "points")?;
    let f = run(py, || {
        Ok(Fit::Plane(fit::fit_plane(
            &pts,
            outline,
            &FitOptions::default(),
        )?))
    })?;
    fit_dict(py, &f)
}

/// Classifies points as point / line1-3 / plane. points : (n, 3) float64, metres.
#[pyfunction]
#[pyo3(signature = (points, ordered=false, thresholds=None))]
pub(crate) fn classify<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    ordered: bool,
    thresholds: Option<HashMap<String, f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let pts = points_of(&points, "points")?;
    let c = classify_opts(thresholds)?;
    let r = run(py, || {
        Ok(fit::classify(&pts, ordered, &c, &FitOptions::default())?)
    })?;
    let d = PyDict::new(py);
    d.set_item("shape", r.shape.name())?;
    d.set_item("extents", r.extents.to_vec())?;
    d.set_item("aspect", r.aspect)?;
    d.set_item("line_rms", r.line_rms.to_vec())?;
    Ok(d)
}

type AreaArg<'py> = (PyReadonlyArray2<'py, f64>, Option<String>, bool);
type ViaArg<'py> = (PyReadonlyArray2<'py, f64>, Option<String>, bool, String);

pub(crate) fn area_inputs(
    areas: &[AreaArg<'_>],
    body: Body,
    what: &str,
) -> PyResult<Vec<AreaInput>> {
    areas
        .iter()
        .enumerate()
        .map(|(k, (p, s, o))| {
            Ok(AreaInput {
                points: points_of(p, &format!("{what} area {k} points"))?,
                shape: shape_of(s.as_deref())?,
                ordered: *o,
                body,
            })
        })
        .collect()
}

/// An immutable fitted muscle (origin, via and insertion areas, bundles).
///
/// Muscle(origins, insertions, vias=[], bundles=None, thresholds=None)
/// origins, insertions : list of (points (n, 3) float64 metres, shape or None, ordered)
/// vias : list of (points, shape or None, ordered, body 'origin'|'insertion')
/// bundles : list of (origin index, insertion index, weight or None)
#[pyclass(frozen, module = "musdisc._core")]
pub(crate) struct Muscle {
    inner: Arc<MuscleGeometry>,
}

impl Muscle {
    fn lines_of(&self, py: Python<'_>, n: usize, scheme: Scheme) -> PyResult<Lines> {
        let m = self.inner.clone();
        run(py, move || Ok(m.lines(n, scheme)?))
    }
}

pub(crate) fn pose_dict<'py>(
    py: Python<'py>,
    pc: &PoseConvergence,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("n_large", pc.n_large)?;
    d.set_item("y_large", arr(py, &[pc.y_large.len()], pc.y_large.clone()))?;
    d.set_item("n_reduced", pc.n_reduced)?;
    d.set_item(
        "y_reduced",
        arr(py, &[pc.y_reduced.len()], pc.y_reduced.clone()),
    )?;
    d.set_item("rank", pc.rank)?;
    d.set_item("singular_values", pc.singular_values.clone())?;
    d.set_item("density_converged", pc.density_converged)?;
    d.set_item("n_converged", pc.n_converged)?;
    d.set_item("judged", pc.judged.clone())?;
    let k = pc.rows.len();
    let yl = pc.y_large.len();
    d.set_item(
        "density",
        pc.rows.iter().map(|r| r.density).collect::<Vec<_>>(),
    )?;
    d.set_item("n", pc.rows.iter().map(|r| r.n).collect::<Vec<_>>())?;
    d.set_item(
        "y",
        arr(
            py,
            &[k, yl],
            pc.rows.iter().flat_map(|r| r.y.clone()).collect(),
        ),
    )?;
    d.set_item(
        "rel_err",
        arr(
            py,
            &[k, pc.judged.len()],
            pc.rows.iter().flat_map(|r| r.rel_err.clone()).collect(),
        ),
    )?;
    let e = &pc.errors;
    let ed = PyDict::new(py);
    ed.set_item("e_a_moment_Nm", e.e_a_moment)?;
    ed.set_item("e_r_moment_pct", e.e_r_moment_pct)?;
    ed.set_item("e_a_moment_origin_Nm", e.e_a_moment_origin)?;
    ed.set_item("e_a_moment_insertion_Nm", e.e_a_moment_insertion)?;
    ed.set_item("e_r_moment_origin_pct", e.e_r_moment_origin_pct)?;
    ed.set_item("e_r_moment_insertion_pct", e.e_r_moment_insertion_pct)?;
    ed.set_item("e_a_force_N", e.e_a_force)?;
    ed.set_item("e_r_force_pct", e.e_r_force_pct)?;
    d.set_item("errors", ed)?;
    Ok(d)
}

#[pymethods]
impl Muscle {
    #[new]
    #[pyo3(signature = (origins, insertions, vias=vec![], bundles=None, thresholds=None))]
    fn new(
        py: Python<'_>,
        origins: Vec<AreaArg<'_>>,
        insertions: Vec<AreaArg<'_>>,
        vias: Vec<ViaArg<'_>>,
        bundles: Option<Vec<(usize, usize, Option<f64>)>>,
        thresholds: Option<HashMap<String, f64>>,
    ) -> PyResult<Self> {
        let o = area_inputs(&origins, Body::Origin, "origin")?;
        let i = area_inputs(&insertions, Body::Insertion, "insertion")?;
        let v: Vec<AreaInput> = vias
            .iter()
            .enumerate()
            .map(|(k, (p, s, ord, b))| {
                Ok(AreaInput {
                    points: points_of(p, &format!("via area {k} points"))?,
                    shape: shape_of(s.as_deref())?,
                    ordered: *ord,
                    body: body_of(b)?,
                })
            })
            .collect::<PyResult<_>>()?;
        let c = classify_opts(thresholds)?;
        let g = run(py, || {
            MuscleGeometry::build(&o, &i, &v, bundles.as_deref(), &c, &FitOptions::default())
        })?;
        Ok(Muscle { inner: Arc::new(g) })
    }

    /// Mean of all origin points, (3,) metres.
    #[getter]
    fn origin_centroid<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        p3(py, &self.inner.origin_centroid)
    }
    /// Mean of all insertion points, (3,) metres.
    #[getter]
    fn insertion_centroid<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        p3(py, &self.inner.insertion_centroid)
    }
    /// Longest dimension of the attachments (origin or insertion, all sub-areas), metres.
    #[getter]
    fn longest(&self) -> f64 {
        self.inner.longest()
    }
    /// The fits: list of dicts with side ('origin'|'insertion'|'via'), index, shape, parameters.
    #[getter]
    fn fits<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let g = &self.inner;
        let mut out = Vec::new();
        let sides = [
            ("origin", g.origins.iter().collect::<Vec<_>>()),
            ("insertion", g.insertions.iter().collect()),
            ("via", g.vias.iter().map(|(f, _)| f).collect()),
        ];
        for (side, fits) in sides {
            for (k, f) in fits.into_iter().enumerate() {
                let d = fit_dict(py, f)?;
                d.set_item("side", side)?;
                d.set_item("index", k)?;
                out.push(d);
            }
        }
        Ok(out)
    }
    /// Bundles as (origin index, insertion index, weight).
    #[getter]
    fn bundles(&self) -> Vec<(usize, usize, f64)> {
        self.inner
            .bundles
            .iter()
            .map(|b| (b.origin, b.insertion, b.weight))
            .collect()
    }

    #[pyo3(signature = (n, scheme="equal-area"))]
    fn admissible(&self, n: usize, scheme: &str) -> PyResult<bool> {
        Ok(self.inner.admissible(n, scheme_of(scheme)?))
    }

    #[pyo3(signature = (n, scheme="equal-area"))]
    fn next_admissible(&self, n: usize, scheme: &str) -> PyResult<usize> {
        Ok(self.inner.next_admissible(n, scheme_of(scheme)?))
    }

    /// Lines per bundle for n lines (empty for n = 1: the centroid line).
    #[pyo3(signature = (n, scheme="equal-area"))]
    fn allocation(&self, py: Python<'_>, n: usize, scheme: &str) -> PyResult<Vec<usize>> {
        self.inner
            .allocate(n, scheme_of(scheme)?)
            .map_err(|e| to_py(py, e.into()))
    }

    /// n lines of action: (n, path_len, 3) float64, metres (origin, vias, insertion).
    #[pyo3(signature = (n, scheme="equal-area"))]
    fn lines<'py>(&self, py: Python<'py>, n: usize, scheme: &str) -> PyResult<Bound<'py, PyAny>> {
        let l = self.lines_of(py, n, scheme_of(scheme)?)?;
        Ok(arr(
            py,
            &[l.n, l.path_len, 3],
            l.points.iter().flat_map(|p| [p.x, p.y, p.z]).collect(),
        ))
    }

    /// Y for n lines and total force PCSA*sigma (N) in each pose: (p, 12 + 6k) float64.
    /// poses : (p, 4, 4) rigid transforms of the insertion body (default: the reference pose);
    /// refs : (k, 3) metres, extra moment points, fixed to `ref_bodies` ('origin'|'insertion').
    #[pyo3(signature = (n, force, scheme="equal-area", poses=None, refs=None, ref_bodies=None))]
    #[allow(clippy::too_many_arguments)]
    fn effect<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        force: f64,
        scheme: &str,
        poses: Option<PyReadonlyArray3<'py, f64>>,
        refs: Option<PyReadonlyArray2<'py, f64>>,
        ref_bodies: Option<Vec<String>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let scheme = scheme_of(scheme)?;
        let poses = poses_of(poses)?;
        let refs = refs_of(refs, ref_bodies)?;
        if !(force.is_finite() && force > 0.0) {
            return Err(to_py(
                py,
                CoreEffectError::BadParameter {
                    what: "force (N)".into(),
                    value: force,
                }
                .into(),
            ));
        }
        let m = self.inner.clone();
        let k = refs.len();
        let np = poses.len();
        let out = run(py, move || {
            let l = m.lines(n, scheme)?;
            let u = force / n as f64;
            Ok(poses
                .iter()
                .flat_map(|p| {
                    generalised_force(&l, u, p, &m.origin_centroid, &m.insertion_centroid, &refs)
                })
                .collect::<Vec<f64>>())
        })?;
        Ok(arr(py, &[np, 12 + 6 * k], out))
    }

    /// Force of each of the n lines as a multiple of F / n, (n,): 1 for a single-bundle muscle;
    /// with several bundles each bundle carries exactly its weight's share of F.
    #[pyo3(signature = (n, scheme="equal-area"))]
    fn line_shares<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        scheme: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let l = self.lines_of(py, n, scheme_of(scheme)?)?;
        Ok(arr(py, &[l.n], l.shares.clone()))
    }

    /// A (12, n): column k is Y of line k with unit force, in the reference pose.
    #[pyo3(signature = (n, scheme="equal-area"))]
    fn matrix_a<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        scheme: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let l = self.lines_of(py, n, scheme_of(scheme)?)?;
        let a = matrix_a(
            &l,
            &Pose::identity(),
            &self.inner.origin_centroid,
            &self.inner.insertion_centroid,
        );
        let v: Vec<f64> = (0..12)
            .flat_map(|r| (0..l.n).map(move |c| (r, c)))
            .map(|(r, c)| a[(r, c)])
            .collect();
        Ok(arr(py, &[12, l.n], v))
    }

    /// (rank, singular values) of A for n lines, moment rows divided by the centroid distance.
    #[pyo3(signature = (n, scheme="equal-area", rtol=RANK_RTOL))]
    fn rank(
        &self,
        py: Python<'_>,
        n: usize,
        scheme: &str,
        rtol: f64,
    ) -> PyResult<(usize, Vec<f64>)> {
        let scheme = scheme_of(scheme)?;
        let m = self.inner.clone();
        run(py, move || {
            let l = m.lines(n, scheme)?;
            let scale = (m.origin_centroid - m.insertion_centroid)
                .norm()
                .max(m.longest())
                .max(1e-6);
            Ok(rank(
                &l,
                &Pose::identity(),
                &m.origin_centroid,
                &m.insertion_centroid,
                scale,
                rtol,
            )?)
        })
    }

    /// Minimum number of lines: (rank of A at `n_rank` lines, the smallest admissible n >= rank
    /// whose A reaches that rank).
    #[pyo3(signature = (scheme="equal-area", n_rank=None, rtol=RANK_RTOL))]
    fn min_lines(
        &self,
        py: Python<'_>,
        scheme: &str,
        n_rank: Option<usize>,
        rtol: f64,
    ) -> PyResult<(usize, usize)> {
        let scheme = scheme_of(scheme)?;
        let m = self.inner.clone();
        run(py, move || {
            let n = m.next_admissible(
                n_rank.unwrap_or(((m.longest() * 1000.0).round() as usize).max(60)),
                scheme,
            );
            let l = m.lines(n, scheme)?;
            let scale = length_scale(&m);
            let pose = Pose::identity();
            let (r, _) = rank(
                &l,
                &pose,
                &m.origin_centroid,
                &m.insertion_centroid,
                scale,
                rtol,
            )?;
            Ok((r, reduced_n(&m, scheme, r, n, &pose, scale, rtol)?))
        })
    }

    /// Density sweep and large-vs-reduced errors in each pose: list of dicts (one per pose).
    #[pyo3(signature = (force, poses=None, refs=None, ref_bodies=None, densities=None, large_density=1.0, tolerance=0.05, scheme="equal-area", rank_rtol=RANK_RTOL, about_refs=false))]
    #[allow(clippy::too_many_arguments)]
    fn convergence<'py>(
        &self,
        py: Python<'py>,
        force: f64,
        poses: Option<PyReadonlyArray3<'py, f64>>,
        refs: Option<PyReadonlyArray2<'py, f64>>,
        ref_bodies: Option<Vec<String>>,
        densities: Option<PyReadonlyArray1<'py, f64>>,
        large_density: f64,
        tolerance: f64,
        scheme: &str,
        rank_rtol: f64,
        about_refs: bool,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        if about_refs && refs.is_none() {
            return Err(ParameterError::new_err(
                "about_refs=True needs reference points (refs)",
            ));
        }
        let mut opts = ConvergenceOptions {
            scheme: scheme_of(scheme)?,
            large_density_per_mm: large_density,
            tolerance,
            rank_rtol,
            about_refs,
            ..Default::default()
        };
        if let Some(d) = densities {
            opts.densities_per_mm = d.as_array().to_vec();
        }
        let poses = poses_of(poses)?;
        let refs = refs_of(refs, ref_bodies)?;
        let m = self.inner.clone();
        let res = run(py, move || convergence(&m, force, &poses, &refs, &opts))?;
        res.iter().map(|pc| pose_dict(py, pc)).collect()
    }
}

/// Y of every muscle x line count x pose: (m, len(ns), p, 12) float64; NaN where a muscle does
/// not admit a line count. forces : (m,) N; ns : (k,) line counts; poses : (p, 4, 4).
#[pyfunction]
#[pyo3(signature = (muscles, forces, ns, poses=None, scheme="equal-area"))]
pub(crate) fn sweep<'py>(
    py: Python<'py>,
    muscles: Vec<PyRef<'py, Muscle>>,
    forces: PyReadonlyArray1<'py, f64>,
    ns: Vec<usize>,
    poses: Option<PyReadonlyArray3<'py, f64>>,
    scheme: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let forces = forces.as_array().to_vec();
    if forces.len() != muscles.len() {
        return Err(shape_err(
            "forces",
            &format!("({},)", muscles.len()),
            &[forces.len()],
        ));
    }
    let scheme = scheme_of(scheme)?;
    let poses = poses_of(poses)?;
    let models: Vec<Arc<MuscleGeometry>> = muscles.iter().map(|m| m.inner.clone()).collect();
    let (nm, nn, np) = (models.len(), ns.len(), poses.len());
    let out = run(py, move || {
        let refs: Vec<&MuscleGeometry> = models.iter().map(|m| m.as_ref()).collect();
        batch::sweep(&refs, &forces, &ns, &poses, scheme)
    })?;
    Ok(arr(py, &[nm, nn, np, 12], out))
}
