//! Thin PyO3 bindings of musdisc-core: module `musdisc._core`.
//!
//! Every entry point checks array shapes, converts once, then runs the work with the GIL
//! released through [`run`], which also maps the core's error enums to the typed exceptions of
//! `musdisc.errors`.
use musdisc_core::discretise::batch;
use musdisc_core::discretise::convergence::{
    convergence, length_scale, reduced_n, ConvergenceOptions, PoseConvergence,
};
use musdisc_core::discretise::effect::{
    generalised_force, matrix_a, rank, Pose, RefPoint, RANK_RTOL,
};
use musdisc_core::discretise::fit::{self, ClassifyOptions, Fit, FitOptions, Shape};
use musdisc_core::discretise::lines::{AreaInput, Body, MuscleGeometry};
use musdisc_core::discretise::sampling::Scheme;
use musdisc_core::gait::{self, ActuatorSpec};
use musdisc_core::geom::P3;
use musdisc_core::multibody::dynamics::{self, ExternalLoad};
use musdisc_core::multibody::kinematics;
use musdisc_core::multibody::model::Model;
use musdisc_core::{EffectError as CoreEffectError, Error, FitError, KinematicsError, LinesError};
use nalgebra::Matrix3;
use numpy::ndarray::{Array, IxDyn};
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashMap;
use std::sync::Arc;

mod errors {
    pyo3::import_exception!(musdisc.errors, TooFewPointsError);
    pyo3::import_exception!(musdisc.errors, NonFiniteError);
    pyo3::import_exception!(musdisc.errors, DuplicatePointsError);
    pyo3::import_exception!(musdisc.errors, CollinearPointsError);
    pyo3::import_exception!(musdisc.errors, CoincidentPointsError);
    pyo3::import_exception!(musdisc.errors, ImplausibleSizeError);
    pyo3::import_exception!(musdisc.errors, BadOrderError);
    pyo3::import_exception!(musdisc.errors, RankDeficientError);
    pyo3::import_exception!(musdisc.errors, InadmissibleLineCountError);
    pyo3::import_exception!(musdisc.errors, ZeroLengthLineError);
    pyo3::import_exception!(musdisc.errors, BadPairingError);
    pyo3::import_exception!(musdisc.errors, ShapeMismatchError);
    pyo3::import_exception!(musdisc.errors, ParameterError);
    pyo3::import_exception!(musdisc.errors, EffectError);
    pyo3::import_exception!(musdisc.errors, EmptySweepError);
    pyo3::import_exception!(musdisc.errors, ModelError);
}

fn fit_err(e: &FitError, msg: String) -> PyErr {
    use errors::*;
    match e {
        FitError::TooFewPoints { .. } => TooFewPointsError::new_err(msg),
        FitError::NonFinite { .. } => NonFiniteError::new_err(msg),
        FitError::DuplicatePoints { .. } => DuplicatePointsError::new_err(msg),
        FitError::Collinear { .. } => CollinearPointsError::new_err(msg),
        FitError::Coincident { .. } => CoincidentPointsError::new_err(msg),
        FitError::ImplausibleSize { .. } => ImplausibleSizeError::new_err(msg),
        FitError::BadOrder { .. } => BadOrderError::new_err(msg),
        FitError::RankDeficient { .. } => RankDeficientError::new_err(msg),
    }
}

/// Maps every variant of the core's errors to its Python exception (one place only).
fn to_py(e: Error) -> PyErr {
    use errors::*;
    let msg = e.to_string();
    match &e {
        Error::Fit(f) => fit_err(f, msg),
        Error::Area { error, .. } => fit_err(error, msg),
        Error::Lines(l) => match l {
            LinesError::InadmissibleN { .. } => InadmissibleLineCountError::new_err(msg),
            LinesError::ZeroLength { .. } => ZeroLengthLineError::new_err(msg),
            LinesError::BadPairing { .. }
            | LinesError::NoBundles
            | LinesError::BadWeight { .. } => BadPairingError::new_err(msg),
        },
        Error::Effect(x) => match x {
            CoreEffectError::Shape { .. } => ShapeMismatchError::new_err(msg),
            CoreEffectError::BadParameter { .. } => ParameterError::new_err(msg),
            CoreEffectError::SvdFailed { .. } => EffectError::new_err(msg),
            CoreEffectError::EmptySweep { .. } => EmptySweepError::new_err(msg),
        },
        Error::Kinematics(k) => match k {
            KinematicsError::PoseShape { .. } => ShapeMismatchError::new_err(msg),
            _ => ModelError::new_err(msg),
        },
    }
}

/// Runs `f` with the GIL released and maps its error.
fn run<T: Send, F: FnOnce() -> Result<T, Error> + Send>(py: Python<'_>, f: F) -> PyResult<T> {
    py.detach(f).map_err(to_py)
}

fn shape_err(what: &str, expected: &str, got: &[usize]) -> PyErr {
    errors::ShapeMismatchError::new_err(format!("{what}: expected shape {expected}, got {got:?}"))
}

fn points_of(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<P3>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(shape_err(what, "(n, 3)", v.shape()));
    }
    Ok(v.rows()
        .into_iter()
        .map(|r| P3::new(r[0], r[1], r[2]))
        .collect())
}

fn poses_of(a: Option<PyReadonlyArray3<'_, f64>>) -> PyResult<Vec<Pose>> {
    let Some(a) = a else {
        return Ok(vec![Pose::identity()]);
    };
    let v = a.as_array();
    if v.shape()[1] != 4 || v.shape()[2] != 4 || v.shape()[0] == 0 {
        return Err(shape_err("poses", "(p, 4, 4) with p >= 1", v.shape()));
    }
    let mut out = Vec::with_capacity(v.shape()[0]);
    for (p, m) in v.outer_iter().enumerate() {
        let rotation = Matrix3::from_fn(|i, j| m[[i, j]]);
        let err = (rotation.transpose() * rotation - Matrix3::identity()).norm();
        if !err.is_finite() || err > 1e-6 || rotation.determinant() < 0.0 {
            return Err(errors::ParameterError::new_err(format!(
                "pose {p}: the 3x3 block is not a rotation (|R^T R - I| = {err:.2e}, det = {:.3}); give rigid transforms",
                rotation.determinant()
            )));
        }
        out.push(Pose {
            rotation,
            translation: P3::new(m[[0, 3]], m[[1, 3]], m[[2, 3]]),
        });
    }
    Ok(out)
}

fn body_of(s: &str) -> PyResult<Body> {
    match s {
        "origin" => Ok(Body::Origin),
        "insertion" => Ok(Body::Insertion),
        _ => Err(errors::ParameterError::new_err(format!(
            "body must be 'origin' or 'insertion', got {s:?}"
        ))),
    }
}

fn refs_of(
    points: Option<PyReadonlyArray2<'_, f64>>,
    bodies: Option<Vec<String>>,
) -> PyResult<Vec<RefPoint>> {
    let Some(points) = points else {
        return Ok(vec![]);
    };
    let pts = points_of(&points, "reference points")?;
    let bodies = bodies.unwrap_or_else(|| vec!["origin".into(); pts.len()]);
    if bodies.len() != pts.len() {
        return Err(shape_err(
            "reference point bodies",
            &format!("{} names", pts.len()),
            &[bodies.len()],
        ));
    }
    pts.into_iter()
        .zip(bodies)
        .map(|(point, b)| {
            Ok(RefPoint {
                point,
                body: body_of(&b)?,
            })
        })
        .collect()
}

fn scheme_of(s: &str) -> PyResult<Scheme> {
    Scheme::parse(s).ok_or_else(|| {
        errors::ParameterError::new_err(format!(
            "scheme must be 'strips' or 'equal-area', got {s:?}"
        ))
    })
}

fn shape_of(s: Option<&str>) -> PyResult<Option<Shape>> {
    match s {
        None => Ok(None),
        Some(x) => Shape::parse(x).map(Some).ok_or_else(|| {
            errors::ParameterError::new_err(format!(
                "shape must be one of point, line1, line2, line3, plane; got {x:?}"
            ))
        }),
    }
}

fn classify_opts(d: Option<HashMap<String, f64>>) -> PyResult<ClassifyOptions> {
    let mut c = ClassifyOptions::default();
    for (k, v) in d.unwrap_or_default() {
        match k.as_str() {
            "point_max_extent_m" => c.point_max_extent_m = v,
            "line_max_aspect" => c.line_max_aspect = v,
            "line_rms_tol_m" => c.line_rms_tol_m = v,
            "line_gain" => c.line_gain = v,
            _ => {
                return Err(errors::ParameterError::new_err(format!(
                    "unknown classification threshold {k:?}; use point_max_extent_m, line_max_aspect, line_rms_tol_m, line_gain"
                )))
            }
        }
    }
    Ok(c)
}

fn arr<'py>(py: Python<'py>, shape: &[usize], v: Vec<f64>) -> Bound<'py, PyAny> {
    Array::from_shape_vec(IxDyn(shape), v)
        .expect("shape")
        .into_pyarray(py)
        .into_any()
}

fn p3s<'py>(py: Python<'py>, v: &[P3]) -> Bound<'py, PyAny> {
    arr(
        py,
        &[v.len(), 3],
        v.iter().flat_map(|p| [p.x, p.y, p.z]).collect(),
    )
}

fn p3<'py>(py: Python<'py>, p: &P3) -> Bound<'py, PyAny> {
    arr(py, &[3], vec![p.x, p.y, p.z])
}

fn fit_dict<'py>(py: Python<'py>, f: &Fit) -> PyResult<Bound<'py, PyDict>> {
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
fn fit_point<'py>(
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
fn fit_line<'py>(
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
fn fit_plane<'py>(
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
fn classify<'py>(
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

fn area_inputs(areas: &[AreaArg<'_>], body: Body, what: &str) -> PyResult<Vec<AreaInput>> {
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
struct Muscle {
    inner: Arc<MuscleGeometry>,
}

impl Muscle {
    fn lines_of(
        &self,
        py: Python<'_>,
        n: usize,
        scheme: Scheme,
    ) -> PyResult<musdisc_core::discretise::lines::Lines> {
        let m = self.inner.clone();
        run(py, move || Ok(m.lines(n, scheme)?))
    }
}

fn pose_dict<'py>(py: Python<'py>, pc: &PoseConvergence) -> PyResult<Bound<'py, PyDict>> {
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
    fn allocation(&self, n: usize, scheme: &str) -> PyResult<Vec<usize>> {
        self.inner
            .allocate(n, scheme_of(scheme)?)
            .map_err(|e| to_py(e.into()))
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
            return Err(errors::ParameterError::new_err(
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
fn sweep<'py>(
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

/// An immutable kinematic model of an OpenSim-style musculoskeletal model.
///
/// Kinematics(model_json) with the JSON written by musdisc.io.osim.read_osim. Poses are
/// (p, n_coordinates) float64 arrays of coordinate values (rad for rotational, m for
/// translational coordinates), in the model's coordinate order.
#[pyclass(frozen, module = "musdisc._core")]
struct Kinematics {
    inner: Arc<Model>,
}

fn poses_array(q: &PyReadonlyArray2<'_, f64>, nc: usize) -> PyResult<(usize, Vec<f64>)> {
    let v = q.as_array();
    if v.ncols() != nc {
        return Err(shape_err("poses", &format!("(p, {nc})"), v.shape()));
    }
    Ok((v.nrows(), v.iter().copied().collect()))
}

type States = (usize, Vec<f64>, Vec<f64>, Vec<f64>);

/// q, qd, qdd (p, nc) each, checked to have the same shape.
fn states_of(
    q: &PyReadonlyArray2<'_, f64>,
    qd: &PyReadonlyArray2<'_, f64>,
    qdd: &PyReadonlyArray2<'_, f64>,
    nc: usize,
) -> PyResult<States> {
    let (np, q) = poses_array(q, nc)?;
    let (np2, qd) = poses_array(qd, nc)?;
    let (np3, qdd) = poses_array(qdd, nc)?;
    if np2 != np || np3 != np {
        return Err(shape_err(
            "qd and qdd",
            &format!("({np}, {nc}) like q"),
            &[np2, np3],
        ));
    }
    Ok((np, q, qd, qdd))
}

fn loads_of(
    loads: Option<PyReadonlyArray3<'_, f64>>,
    load_bodies: Option<Vec<usize>>,
    np: usize,
    nb: usize,
) -> PyResult<Vec<Vec<ExternalLoad>>> {
    let bodies = load_bodies.unwrap_or_default();
    let mut per_frame: Vec<Vec<ExternalLoad>> = vec![Vec::new(); np];
    if let Some(l) = loads {
        let v = l.as_array();
        if v.shape() != [np, bodies.len(), 9] {
            return Err(shape_err(
                "loads",
                &format!("({np}, {}, 9)", bodies.len()),
                v.shape(),
            ));
        }
        if let Some(&b) = bodies.iter().find(|&&b| b >= nb) {
            return Err(shape_err("load body index", &format!("< {nb}"), &[b]));
        }
        for (p, frame) in per_frame.iter_mut().enumerate() {
            for (k, &b) in bodies.iter().enumerate() {
                let r = |o: usize| P3::new(v[[p, k, o]], v[[p, k, o + 1]], v[[p, k, o + 2]]);
                frame.push(ExternalLoad {
                    body: b,
                    force: r(0),
                    point: r(3),
                    torque: r(6),
                });
            }
        }
    }
    Ok(per_frame)
}

#[pymethods]
impl Kinematics {
    #[new]
    fn new(py: Python<'_>, model_json: String) -> PyResult<Self> {
        let m = run(py, move || Ok(Model::from_json(&model_json)?))?;
        Ok(Kinematics { inner: Arc::new(m) })
    }
    #[getter]
    fn coordinate_names(&self) -> Vec<String> {
        self.inner
            .spec
            .coordinates
            .iter()
            .map(|c| c.name.clone())
            .collect()
    }
    #[getter]
    fn body_names(&self) -> Vec<String> {
        self.inner
            .spec
            .bodies
            .iter()
            .map(|b| b.name.clone())
            .collect()
    }
    #[getter]
    fn muscle_names(&self) -> Vec<String> {
        self.inner
            .spec
            .muscles
            .iter()
            .map(|m| m.name.clone())
            .collect()
    }
    /// Default coordinate values, (n_coordinates,).
    #[getter]
    fn default_pose<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let v: Vec<f64> = self
            .inner
            .spec
            .coordinates
            .iter()
            .map(|c| c.default)
            .collect();
        arr(py, &[v.len()], v)
    }
    /// Coordinate indices whose value changes muscle m's length.
    fn spanned(&self, muscle: usize) -> PyResult<Vec<usize>> {
        if muscle >= self.inner.n_muscles() {
            return Err(shape_err(
                "muscle index",
                &format!("< {}", self.inner.n_muscles()),
                &[muscle],
            ));
        }
        Ok(self.inner.spanned(muscle).to_vec())
    }
    /// Body transforms in ground: (p, n_bodies, 4, 4).
    fn body_transforms<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (np, q) = poses_array(&poses, self.inner.n_coordinates())?;
        let m = self.inner.clone();
        let nb = m.n_bodies();
        let out = run(py, move || kinematics::body_transforms(&m, &q))?;
        Ok(arr(py, &[np, nb, 4, 4], out))
    }
    /// Inverse dynamics: generalised forces (p, n_coordinates) (N m or N) for coordinates q, their
    /// rates qd and accelerations qdd (p, n_coordinates), under gravity and external loads
    /// loads (p, k, 9) = force (N), point (m), torque (N m) in ground on bodies load_bodies (k,).
    #[pyo3(signature = (q, qd, qdd, loads=None, load_bodies=None))]
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        qdd: PyReadonlyArray2<'py, f64>,
        loads: Option<PyReadonlyArray3<'py, f64>>,
        load_bodies: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nc = self.inner.n_coordinates();
        let (np, q, qd, qdd) = states_of(&q, &qd, &qdd, nc)?;
        let per_frame = loads_of(loads, load_bodies, np, self.inner.n_bodies())?;
        let m = self.inner.clone();
        let out = run(py, move || {
            dynamics::inverse_dynamics(&m, &q, &qd, &qdd, &per_frame)
        })?;
        Ok(arr(py, &[np, nc], out))
    }

    /// Static optimisation (min sum a^2, ideal force generators): dict with controls (p, m + k)
    /// (muscles then actuators), forces (p, m + k) (N or N m), tau (p, n_coordinates), status
    /// (p,) str, residual (p,), iterations (p,). actuators_json: list of actuator dicts; rows:
    /// the coordinate indices whose generalised force is matched; tau (p, n_coordinates) N m or
    /// N, when given, replaces the model's own inverse dynamics as the force to match.
    #[pyo3(signature = (q, qd, qdd, actuators_json, rows, loads=None, load_bodies=None, muscle_lower=None, muscle_upper=None, tau=None))]
    #[allow(clippy::too_many_arguments)]
    fn static_optimization<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        qdd: PyReadonlyArray2<'py, f64>,
        actuators_json: String,
        rows: Vec<usize>,
        loads: Option<PyReadonlyArray3<'py, f64>>,
        load_bodies: Option<Vec<usize>>,
        muscle_lower: Option<Vec<f64>>,
        muscle_upper: Option<Vec<f64>>,
        tau: Option<PyReadonlyArray2<'py, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let nmus = self.inner.n_muscles();
        let lower = muscle_lower.unwrap_or_else(|| vec![0.0; nmus]);
        let upper = muscle_upper.unwrap_or_else(|| vec![1.0; nmus]);
        if lower.len() != nmus || upper.len() != nmus {
            return Err(shape_err(
                "muscle bounds",
                &format!("({nmus},)"),
                &[lower.len(), upper.len()],
            ));
        }
        let nc = self.inner.n_coordinates();
        let (np, q, qd, qdd) = states_of(&q, &qd, &qdd, nc)?;
        if let Some(&r) = rows.iter().find(|&&r| r >= nc) {
            return Err(shape_err(
                "rows (coordinate indices)",
                &format!("< {nc}"),
                &[r],
            ));
        }
        let acts: Vec<ActuatorSpec> = serde_json::from_str(&actuators_json)
            .map_err(|e| errors::ModelError::new_err(format!("actuators: {e}")))?;
        let per_frame = loads_of(loads, load_bodies, np, self.inner.n_bodies())?;
        let tau = match tau {
            None => None,
            Some(t) => {
                let (nt, t) = poses_array(&t, nc)?;
                if nt != np {
                    return Err(shape_err("tau", &format!("({np}, {nc}) like q"), &[nt, nc]));
                }
                Some(t)
            }
        };
        let m = self.inner.clone();
        let frames = run(py, move || {
            gait::static_optimization(
                &m,
                &q,
                &qd,
                &qdd,
                &per_frame,
                &acts,
                (&lower, &upper),
                &rows,
                tau.as_deref(),
            )
        })?;
        let n = frames.first().map(|f| f.controls.len()).unwrap_or(0);
        let d = PyDict::new(py);
        d.set_item(
            "controls",
            arr(
                py,
                &[np, n],
                frames.iter().flat_map(|f| f.controls.clone()).collect(),
            ),
        )?;
        d.set_item(
            "forces",
            arr(
                py,
                &[np, n],
                frames.iter().flat_map(|f| f.forces.clone()).collect(),
            ),
        )?;
        d.set_item(
            "tau",
            arr(
                py,
                &[np, nc],
                frames.iter().flat_map(|f| f.tau.clone()).collect(),
            ),
        )?;
        d.set_item(
            "status",
            frames.iter().map(|f| f.status.name()).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "residual",
            frames.iter().map(|f| f.residual).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "iterations",
            frames.iter().map(|f| f.iterations).collect::<Vec<_>>(),
        )?;
        Ok(d)
    }

    /// Joint reactions (p, len(joints), 6): force (N) and moment (N m) on each joint's child body
    /// at the joint frame's origin in the child, in ground, given muscle forces (p, m) and
    /// actuator forces (p, k) (control x optimal force) from static optimisation.
    #[pyo3(signature = (q, qd, qdd, joints, muscle_forces, actuators_json, actuator_forces, loads=None, load_bodies=None))]
    #[allow(clippy::too_many_arguments)]
    fn joint_reactions<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        qdd: PyReadonlyArray2<'py, f64>,
        joints: Vec<usize>,
        muscle_forces: PyReadonlyArray2<'py, f64>,
        actuators_json: String,
        actuator_forces: PyReadonlyArray2<'py, f64>,
        loads: Option<PyReadonlyArray3<'py, f64>>,
        load_bodies: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nc = self.inner.n_coordinates();
        let (np, q, qd, qdd) = states_of(&q, &qd, &qdd, nc)?;
        let (npm, mf) = poses_array(&muscle_forces, self.inner.n_muscles())?;
        let acts: Vec<ActuatorSpec> = serde_json::from_str(&actuators_json)
            .map_err(|e| errors::ModelError::new_err(format!("actuators: {e}")))?;
        let (npa, af) = poses_array(&actuator_forces, acts.len())?;
        if npm != np || npa != np {
            return Err(shape_err(
                "muscle and actuator forces",
                &format!("{np} frames like q"),
                &[npm, npa],
            ));
        }
        if let Some(&j) = joints.iter().find(|&&j| j >= self.inner.spec.joints.len()) {
            return Err(shape_err(
                "joint index",
                &format!("< {}", self.inner.spec.joints.len()),
                &[j],
            ));
        }
        let per_frame = loads_of(loads, load_bodies, np, self.inner.n_bodies())?;
        let m = self.inner.clone();
        let nj = joints.len();
        let out = run(py, move || {
            gait::joint_reactions(&m, &q, &qd, &qdd, &per_frame, &mf, &acts, &af, &joints)
        })?;
        Ok(arr(py, &[np, nj, 6], out))
    }

    /// (lengths (p, n_muscles) m, moment arms (p, n_muscles, n_coordinates) m = -dL/dq).
    fn lengths_and_moment_arms<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (np, q) = poses_array(&poses, self.inner.n_coordinates())?;
        let m = self.inner.clone();
        let (nm, nc) = (m.n_muscles(), m.n_coordinates());
        let (l, r) = run(py, move || kinematics::lengths_and_moment_arms(&m, &q))?;
        Ok((arr(py, &[np, nm], l), arr(py, &[np, nm, nc], r)))
    }
}

/// min sum a^2 s.t. A a = tau, lb <= a <= ub (the static-optimisation QP of one frame):
/// (a (n,), status, residual, iterations). A : (m, n).
#[pyfunction]
fn qp_min_norm<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    tau: PyReadonlyArray1<'py, f64>,
    lb: PyReadonlyArray1<'py, f64>,
    ub: PyReadonlyArray1<'py, f64>,
) -> PyResult<(Bound<'py, PyAny>, String, f64, usize)> {
    let av = a.as_array();
    let (m, n) = (av.nrows(), av.ncols());
    let t = tau.as_array().to_vec();
    let (l, u) = (lb.as_array().to_vec(), ub.as_array().to_vec());
    if t.len() != m || l.len() != n || u.len() != n {
        return Err(shape_err(
            "tau, lb, ub",
            &format!("({m},), ({n},), ({n},)"),
            &[t.len(), l.len(), u.len()],
        ));
    }
    let am = nalgebra::DMatrix::from_fn(m, n, |i, j| av[[i, j]]);
    let tv = nalgebra::DVector::from_vec(t);
    let sol = py.detach(|| musdisc_core::solvers::qp::solve(&am, &tv, &l, &u, None, 1000));
    Ok((
        arr(py, &[n], sol.a),
        sol.status.name().to_string(),
        sol.residual,
        sol.iterations,
    ))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Muscle>()?;
    m.add_class::<Kinematics>()?;
    m.add_function(wrap_pyfunction!(fit_point, m)?)?;
    m.add_function(wrap_pyfunction!(fit_line, m)?)?;
    m.add_function(wrap_pyfunction!(fit_plane, m)?)?;
    m.add_function(wrap_pyfunction!(classify, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(qp_min_norm, m)?)?;
    Ok(())
}
