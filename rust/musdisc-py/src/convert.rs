//! Conversions between numpy arrays / Python arguments and the core's types, with their shape and
//! value checks (`ShapeMismatchError`, `ParameterError`), and back to numpy arrays.
use crate::errors::{shape_err, ParameterError};
use musdisc_core::discretise::effect::{Pose, RefPoint};
use musdisc_core::discretise::fit::{ClassifyOptions, Shape};
use musdisc_core::discretise::lines::Body;
use musdisc_core::discretise::sampling::Scheme;
use musdisc_core::geom::P3;
use musdisc_core::multibody::dynamics::ExternalLoad;
use nalgebra::Matrix3;
use numpy::ndarray::{Array, IxDyn};
use numpy::{IntoPyArray, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use std::collections::HashMap;

pub(crate) fn points_of(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<P3>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(shape_err(what, "(n, 3)", v.shape()));
    }
    Ok(v.rows()
        .into_iter()
        .map(|r| P3::new(r[0], r[1], r[2]))
        .collect())
}

pub(crate) fn poses_of(a: Option<PyReadonlyArray3<'_, f64>>) -> PyResult<Vec<Pose>> {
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
            return Err(ParameterError::new_err(format!(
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

pub(crate) fn body_of(s: &str) -> PyResult<Body> {
    match s {
        "origin" => Ok(Body::Origin),
        "insertion" => Ok(Body::Insertion),
        _ => Err(ParameterError::new_err(format!(
            "body must be 'origin' or 'insertion', got {s:?}"
        ))),
    }
}

pub(crate) fn refs_of(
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

pub(crate) fn scheme_of(s: &str) -> PyResult<Scheme> {
    Scheme::parse(s).ok_or_else(|| {
        ParameterError::new_err(format!(
            "scheme must be 'strips' or 'equal-area', got {s:?}"
        ))
    })
}

pub(crate) fn shape_of(s: Option<&str>) -> PyResult<Option<Shape>> {
    match s {
        None => Ok(None),
        Some(x) => Shape::parse(x).map(Some).ok_or_else(|| {
            ParameterError::new_err(format!(
                "shape must be one of point, line1, line2, line3, plane; got {x:?}"
            ))
        }),
    }
}

pub(crate) fn classify_opts(d: Option<HashMap<String, f64>>) -> PyResult<ClassifyOptions> {
    let mut c = ClassifyOptions::default();
    for (k, v) in d.unwrap_or_default() {
        match k.as_str() {
            "point_max_extent_m" => c.point_max_extent_m = v,
            "line_max_aspect" => c.line_max_aspect = v,
            "line_rms_tol_m" => c.line_rms_tol_m = v,
            "line_gain" => c.line_gain = v,
            _ => {
                return Err(ParameterError::new_err(format!(
                    "unknown classification threshold {k:?}; use point_max_extent_m, line_max_aspect, line_rms_tol_m, line_gain"
                )))
            }
        }
    }
    Ok(c)
}

/// Poses (p, nc) of a kinematic model: (p, the values row-major).
pub(crate) fn poses_array(q: &PyReadonlyArray2<'_, f64>, nc: usize) -> PyResult<(usize, Vec<f64>)> {
    let v = q.as_array();
    if v.ncols() != nc {
        return Err(shape_err("poses", &format!("(p, {nc})"), v.shape()));
    }
    Ok((v.nrows(), v.iter().copied().collect()))
}

pub(crate) type States = (usize, Vec<f64>, Vec<f64>, Vec<f64>);

/// q, qd, qdd (p, nc) each, checked to have the same shape.
pub(crate) fn states_of(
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

/// External loads (p, k, 9) = force, point, torque on bodies `load_bodies` (k,), per frame.
pub(crate) fn loads_of(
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

/// A float64 numpy array of `shape` from its values in C order.
pub(crate) fn arr<'py>(py: Python<'py>, shape: &[usize], v: Vec<f64>) -> Bound<'py, PyAny> {
    Array::from_shape_vec(IxDyn(shape), v)
        .expect("shape")
        .into_pyarray(py)
        .into_any()
}

/// Points as an (n, 3) array.
pub(crate) fn p3s<'py>(py: Python<'py>, v: &[P3]) -> Bound<'py, PyAny> {
    arr(
        py,
        &[v.len(), 3],
        v.iter().flat_map(|p| [p.x, p.y, p.z]).collect(),
    )
}

/// A point as a (3,) array.
pub(crate) fn p3<'py>(py: Python<'py>, p: &P3) -> Bound<'py, PyAny> {
    arr(py, &[3], vec![p.x, p.y, p.z])
}
