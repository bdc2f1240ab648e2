//! Solvers with no model: the static-optimisation QP of one frame.
use crate::convert::arr;
use crate::errors::shape_err;
use musdisc_core::solvers::qp::solve;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

/// min sum a^2 s.t. A a = tau, lb <= a <= ub (the static-optimisation QP of one frame):
/// (a (n,), status, residual, iterations). A : (m, n).
#[pyfunction]
pub(crate) fn qp_min_norm<'py>(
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
    let sol = py.detach(|| solve(&am, &tv, &l, &u, None, 1000));
    Ok((
        arr(py, &[n], sol.a),
        sol.status.name().to_string(),
        sol.residual,
        sol.iterations,
    ))
}
