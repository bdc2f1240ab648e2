//! Static optimisation: at each frame, minimise sum_i a_i^2 subject to A a = tau and
//! lb <= a <= ub (muscles as ideal force generators F = a F0 within their activation bounds;
//! reserves within their control limits).
//!
//! Solved through its dual: a(lambda) = clip(A^T lambda, lb, ub) and the dual function
//! D(lambda) = lambda . tau - sum_i phi_i((A^T lambda)_i), phi_i(s) = max over a in [lb, ub] of
//! (s a - a^2 / 2), is concave, piecewise quadratic and differentiable with gradient
//! tau - A a(lambda). A semismooth Newton method with a backtracking line search maximises it:
//! the step solves (A_F A_F^T) d = tau - A a(lambda) over the variables strictly inside their
//! bounds (Cholesky, SVD pseudo-inverse when singular). It converges in a few iterations to the
//! exact solution of this convex QP and is warm-started across frames by the previous lambda.
//! When no activations within bounds reach tau the dual is unbounded: the frame comes back with
//! status "infeasible" and the residual ||A a - tau|| it got to, as data, not as an error.
use nalgebra::{DMatrix, DVector};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Solved,
    Infeasible,
    IterationLimit,
    NumericalFailure,
}

impl Status {
    pub fn name(&self) -> &'static str {
        match self {
            Status::Solved => "solved",
            Status::Infeasible => "infeasible",
            Status::IterationLimit => "iteration limit",
            Status::NumericalFailure => "numerical failure",
        }
    }
}

#[derive(Debug, Clone)]
pub struct Solution {
    pub a: Vec<f64>,
    pub status: Status,
    /// ||A a - tau|| (the units of tau)
    pub residual: f64,
    pub iterations: usize,
    /// the dual variables (one per equality), for warm starts
    pub lambda: Vec<f64>,
}

fn clip(s: f64, l: f64, u: f64) -> f64 {
    s.max(l).min(u)
}

fn dual(
    a: &DMatrix<f64>,
    tau: &DVector<f64>,
    lb: &[f64],
    ub: &[f64],
    lambda: &DVector<f64>,
) -> (f64, DVector<f64>, DVector<f64>) {
    let s = a.transpose() * lambda;
    let x = DVector::from_iterator(s.len(), (0..s.len()).map(|i| clip(s[i], lb[i], ub[i])));
    let phi: f64 = (0..s.len()).map(|i| s[i] * x[i] - 0.5 * x[i] * x[i]).sum();
    (lambda.dot(tau) - phi, s, x)
}

/// Solves min sum a^2 s.t. A a = tau, lb <= a <= ub (A is m x n).
pub fn solve(
    a: &DMatrix<f64>,
    tau: &DVector<f64>,
    lb: &[f64],
    ub: &[f64],
    warm: Option<&[f64]>,
    max_iter: usize,
) -> Solution {
    let (m, n) = (a.nrows(), a.ncols());
    let scale = tau.amax().max(1.0);
    let tol = 1e-9 * scale;
    let mut lambda = match warm {
        Some(w) if w.len() == m => DVector::from_column_slice(w),
        _ => DVector::zeros(m),
    };
    let (mut d, mut s, mut x) = dual(a, tau, lb, ub, &lambda);
    let mut status = Status::IterationLimit;
    let mut it = 0;
    while it < max_iter {
        it += 1;
        let r = tau - a * &x;
        if r.norm() <= tol {
            status = Status::Solved;
            break;
        }
        // the variables strictly inside their bounds (the generalised Jacobian); when there are
        // none (e.g. lambda = 0 puts every muscle at its lower bound) the branch that points
        // uphill: a variable at a bound the residual would pull inside
        let mut free: Vec<usize> = (0..n).filter(|&i| s[i] > lb[i] && s[i] < ub[i]).collect();
        if free.len() < m {
            let g = a.transpose() * &r;
            free = (0..n)
                .filter(|&i| (s[i] > lb[i] || g[i] > 0.0) && (s[i] < ub[i] || g[i] < 0.0))
                .collect();
        }
        if free.is_empty() {
            status = Status::Infeasible;
            break;
        }
        let af = DMatrix::from_fn(m, free.len(), |i, k| a[(i, free[k])]);
        let mut h = &af * af.transpose();
        let reg = 1e-14 * h.trace().max(1e-300);
        for i in 0..m {
            h[(i, i)] += reg;
        }
        let step = match h.clone().cholesky() {
            Some(c) => c.solve(&r),
            None => match h.svd(true, true).pseudo_inverse(1e-12 * scale) {
                Ok(p) => p * &r,
                Err(_) => {
                    status = Status::NumericalFailure;
                    break;
                }
            },
        };
        let slope = r.dot(&step);
        if !(slope.is_finite()) || slope <= 0.0 {
            // no ascent direction: the variables at their bounds cannot reduce the residual
            status = Status::Infeasible;
            break;
        }
        let mut t = 1.0;
        let mut accepted = false;
        let rnorm = r.norm();
        for _ in 0..60 {
            let trial = &lambda + &step * t;
            let (dt, st, xt) = dual(a, tau, lb, ub, &trial);
            // sufficient ascent of the dual, or (near the solution, where D is flat to rounding)
            // a smaller residual
            let ascent = dt >= d + 1e-4 * t * slope;
            let flat = slope <= 1e-10 * d.abs().max(1.0);
            let closer = flat && (tau - a * &xt).norm() < 0.5 * rnorm;
            if ascent || closer {
                lambda = trial;
                d = dt;
                s = st;
                x = xt;
                accepted = true;
                break;
            }
            t *= 0.5;
        }
        if !accepted {
            status = Status::Infeasible;
            break;
        }
        if lambda.amax() > 1e12 * scale {
            status = Status::Infeasible; // the dual diverges: tau is out of reach
            break;
        }
    }
    let residual = (a * &x - tau).norm();
    if status != Status::Solved && status != Status::NumericalFailure && residual <= tol {
        status = Status::Solved;
    }
    if status == Status::IterationLimit {
        // an unbounded dual grows without end; distinguish it from slow convergence
        let r = tau - a * &x;
        let s2 = a.transpose() * &r;
        let stuck = (0..n).all(|i| {
            let at_lb = s[i] <= lb[i] && s2[i] <= 0.0;
            let at_ub = s[i] >= ub[i] && s2[i] >= 0.0;
            at_lb || at_ub || s2[i].abs() <= 1e-9 * scale
        });
        if stuck {
            status = Status::Infeasible;
        }
    }
    Solution {
        a: x.iter().copied().collect(),
        status,
        residual,
        iterations: it,
        lambda: lambda.iter().copied().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unconstrained_minimum_norm_and_bounds() {
        // two muscles sharing one moment: minimum norm splits it in proportion to the arms
        let a = DMatrix::from_row_slice(1, 2, &[2.0, 1.0]);
        let tau = DVector::from_vec(vec![1.0]);
        let s = solve(&a, &tau, &[0.0, 0.0], &[1.0, 1.0], None, 50);
        assert_eq!(s.status, Status::Solved);
        assert!((s.a[0] - 0.4).abs() < 1e-12 && (s.a[1] - 0.2).abs() < 1e-12);
        // a bound becomes active: the first saturates at 1, the second takes the rest
        let tau = DVector::from_vec(vec![2.6]);
        let s = solve(&a, &tau, &[0.0, 0.0], &[1.0, 1.0], None, 50);
        assert_eq!(s.status, Status::Solved);
        assert!(
            (s.a[0] - 1.0).abs() < 1e-12 && (s.a[1] - 0.6).abs() < 1e-12,
            "{:?}",
            s.a
        );
        // opposite sign: muscles cannot push, so the frame is infeasible with a residual
        let tau = DVector::from_vec(vec![-1.0]);
        let s = solve(&a, &tau, &[0.0, 0.0], &[1.0, 1.0], None, 50);
        assert_eq!(s.status, Status::Infeasible);
        assert!((s.residual - 1.0).abs() < 1e-9);
    }
}
