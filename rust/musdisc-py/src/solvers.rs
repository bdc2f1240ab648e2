//! Solvers with no model: the static-optimisation QP of one frame.
use crate::convert::arr;
use crate::errors::shape_err;
use musdisc_core::solvers::qp::solve;
use musdisc_core::solvers::qp::Solution;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

/// A, tau, lb, ub for the core solver.
type Problem = (
    nalgebra::DMatrix<f64>,
    nalgebra::DVector<f64>,
    Vec<f64>,
    Vec<f64>,
);
/// (a, status, residual, iterations, dual variables).
type WarmSolution<'py> = (Bound<'py, PyAny>, String, f64, usize, Bound<'py, PyAny>);

/// The problem's arrays checked and copied for the core solver.
fn qp_problem(
    a: &PyReadonlyArray2<'_, f64>,
    tau: &PyReadonlyArray1<'_, f64>,
    lb: &PyReadonlyArray1<'_, f64>,
    ub: &PyReadonlyArray1<'_, f64>,
) -> PyResult<Problem> {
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
    Ok((am, nalgebra::DVector::from_vec(t), l, u))
}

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
    let (am, tv, l, u) = qp_problem(&a, &tau, &lb, &ub)?;
    let n = l.len();
    let sol = py.detach(|| solve(&am, &tv, &l, &u, None, 1000));
    Ok((
        arr(py, &[n], sol.a),
        sol.status.name().to_string(),
        sol.residual,
        sol.iterations,
    ))
}

/// As [`qp_min_norm`], warm-started from the dual variables `warm` (m,) of a previous solution
/// (static optimisation's warm start from frame to frame; None: cold, 500 iterations at most as
/// static optimisation allows): (a (n,), status, residual, iterations, dual variables (m,)).
#[pyfunction]
#[pyo3(signature = (a, tau, lb, ub, warm=None))]
pub(crate) fn qp_min_norm_dual<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    tau: PyReadonlyArray1<'py, f64>,
    lb: PyReadonlyArray1<'py, f64>,
    ub: PyReadonlyArray1<'py, f64>,
    warm: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<WarmSolution<'py>> {
    let (am, tv, l, u) = qp_problem(&a, &tau, &lb, &ub)?;
    let (n, m) = (l.len(), tv.len());
    let w = warm.map(|w| w.as_array().to_vec());
    if let Some(w) = &w {
        if w.len() != m {
            return Err(shape_err(
                "warm (dual variables)",
                &format!("({m},)"),
                &[w.len()],
            ));
        }
    }
    let sol: Solution = py.detach(|| solve(&am, &tv, &l, &u, w.as_deref(), 500));
    Ok((
        arr(py, &[n], sol.a),
        sol.status.name().to_string(),
        sol.residual,
        sol.iterations,
        arr(py, &[m], sol.lambda),
    ))
}
