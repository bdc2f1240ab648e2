//! Static optimisation: at each frame, minimise sum_i a_i^2 subject to A a = tau and
//! lb <= a <= ub (muscles 0..1 as ideal force generators F = a F0; reserves within their control
//! limits), by a primal active-set method on the bound constraints: the free variables take the
//! minimum-norm solution of the equality constraints (a_F = A_F^T lambda with
//! (A_F A_F^T) lambda = tau - A_B a_B, Cholesky, SVD pseudo-inverse when singular), violated
//! bounds are fixed, and fixed variables whose bound multiplier has the wrong sign are released.
//! The method is exact for this convex QP and warm-starts from the previous frame's active set.
//! An infeasible frame (no activations within bounds reach tau) is an outcome, not an error: it
//! comes back with its status and residual.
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
    /// bound state of each variable at the solution: -1 lower, 0 free, +1 upper (warm start)
    pub active: Vec<i8>,
}

/// Solves min sum a^2 s.t. A a = tau, lb <= a <= ub. `a` is (m x n) row-major.
pub fn solve(
    a: &DMatrix<f64>,
    tau: &DVector<f64>,
    lb: &[f64],
    ub: &[f64],
    warm: Option<&[i8]>,
    max_iter: usize,
) -> Solution {
    let (m, n) = (a.nrows(), a.ncols());
    let mut active: Vec<i8> = warm.map(|w| w.to_vec()).unwrap_or_else(|| vec![0; n]);
    let tol = 1e-10;
    let scale = tau.amax().max(1.0);
    let mut x = DVector::zeros(n);
    let mut lambda = DVector::zeros(m);
    let mut status = Status::IterationLimit;
    let mut it = 0;
    while it < max_iter {
        it += 1;
        // fixed values
        let mut r = tau.clone();
        for j in 0..n {
            if active[j] != 0 {
                x[j] = if active[j] < 0 { lb[j] } else { ub[j] };
                r -= a.column(j) * x[j];
            }
        }
        let free: Vec<usize> = (0..n).filter(|&j| active[j] == 0).collect();
        let af = DMatrix::from_fn(m, free.len(), |i, k| a[(i, free[k])]);
        let mm = &af * af.transpose();
        lambda = match mm.clone().cholesky() {
            Some(c) => c.solve(&r),
            None => match mm.svd(true, true).pseudo_inverse(1e-12 * scale) {
                Ok(p) => p * &r,
                Err(_) => {
                    status = Status::NumericalFailure;
                    break;
                }
            },
        };
        let xf = af.transpose() * &lambda;
        // bound violations of the free variables: fix them all
        let mut violated = false;
        for (k, &j) in free.iter().enumerate() {
            let v = xf[k];
            x[j] = v;
            if v < lb[j] - tol {
                active[j] = -1;
                violated = true;
            } else if v > ub[j] + tol {
                active[j] = 1;
                violated = true;
            }
        }
        if violated {
            continue;
        }
        // the free variables cannot reach tau: release a bound variable that can reduce the
        // residual (the residual's gradient points into the box), or stop when none can: the
        // residual is then the least the bounds allow (box KKT conditions), an infeasible frame
        let res = &r - &af * &xf;
        if res.norm() > 1e-9 * scale {
            let mut best = (0.0, usize::MAX);
            for (j, &state) in active.iter().enumerate() {
                if state == 0 {
                    continue;
                }
                let col = a.column(j);
                let g = col.dot(&res) / col.norm().max(1e-300);
                let helps = if state < 0 { g } else { -g };
                if helps > best.0 + 1e-12 * scale {
                    best = (helps, j);
                }
            }
            if best.1 == usize::MAX {
                status = Status::Infeasible;
                break;
            }
            active[best.1] = 0;
            continue;
        }
        // multipliers of the fixed bounds: mu = a - A^T lambda (>= 0 at lower, <= 0 at upper)
        let atl = a.transpose() * &lambda;
        let mut worst = (0.0, usize::MAX);
        for j in 0..n {
            if active[j] == 0 {
                continue;
            }
            let mu = x[j] - atl[j];
            let wrong = if active[j] < 0 { -mu } else { mu };
            if wrong > worst.0 + 1e-12 * scale {
                worst = (wrong, j);
            }
        }
        if worst.1 != usize::MAX {
            active[worst.1] = 0;
            continue;
        }
        status = Status::Solved;
        break;
    }
    let residual = (a * &x - tau).norm();
    if status == Status::Solved && residual > 1e-6 * scale {
        status = Status::Infeasible;
    }
    if status == Status::Infeasible && residual <= 1e-6 * scale {
        status = Status::Solved;
    }
    let _ = lambda;
    Solution {
        a: x.iter().copied().collect(),
        status,
        residual,
        iterations: it,
        active,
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
