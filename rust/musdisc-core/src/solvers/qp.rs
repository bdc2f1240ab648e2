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

/// A by columns, only the non-zero entries (static optimisation's A is sparse: a muscle has
/// moment arms about the few coordinates it spans).
struct Columns {
    /// start of column k's entries in `rows`/`vals`: start[k]..start[k + 1]
    start: Vec<usize>,
    rows: Vec<usize>,
    vals: Vec<f64>,
    m: usize,
}

impl Columns {
    fn new(a: &DMatrix<f64>) -> Self {
        let (m, n) = (a.nrows(), a.ncols());
        let mut start = Vec::with_capacity(n + 1);
        let (mut rows, mut vals) = (Vec::with_capacity(m * n), Vec::with_capacity(m * n));
        start.push(0);
        // column-major storage: column k is data[k * m..(k + 1) * m]
        for col in a.as_slice().chunks_exact(m.max(1)).take(n) {
            for (i, &v) in col.iter().enumerate() {
                if v != 0.0 {
                    rows.push(i);
                    vals.push(v);
                }
            }
            start.push(rows.len());
        }
        while start.len() < n + 1 {
            start.push(rows.len()); // m = 0: empty columns
        }
        Columns {
            start,
            rows,
            vals,
            m,
        }
    }
    fn col(&self, k: usize) -> (&[usize], &[f64]) {
        let r = self.start[k]..self.start[k + 1];
        (&self.rows[r.clone()], &self.vals[r])
    }
    fn n(&self) -> usize {
        self.start.len() - 1
    }
    /// out = A^T y
    fn tr_mul(&self, y: &DVector<f64>, out: &mut DVector<f64>) {
        for k in 0..self.n() {
            let (ri, v) = self.col(k);
            out[k] = ri.iter().zip(v).map(|(&i, &a)| a * y[i]).sum();
        }
    }
    /// r = tau - A x
    fn residual(&self, tau: &DVector<f64>, x: &DVector<f64>, r: &mut DVector<f64>) {
        r.copy_from(tau);
        for k in 0..self.n() {
            let xk = x[k];
            if xk == 0.0 {
                continue;
            }
            let (ri, v) = self.col(k);
            for (&i, &a) in ri.iter().zip(v) {
                r[i] -= a * xk;
            }
        }
    }
    /// H = A_F A_F^T over the columns `free` (m x m, both triangles), by rank-one updates of
    /// the lower triangle.
    fn gram(&self, free: &[usize], h: &mut DMatrix<f64>) {
        let m = self.m;
        h.fill(0.0);
        for &k in free {
            let (ri, v) = self.col(k);
            for (p, (&j, &cj)) in ri.iter().zip(v).enumerate() {
                // rows are increasing: entries p.. are on or below the diagonal of column j
                for (&i, &ci) in ri[p..].iter().zip(&v[p..]) {
                    h[(i, j)] += ci * cj;
                }
            }
        }
        for j in 0..m {
            for i in j + 1..m {
                h[(j, i)] = h[(i, j)];
            }
        }
    }
}

/// The dual function at `lambda`, with s = A^T lambda and x = clip(s, lb, ub) written into the
/// buffers (no allocation).
fn dual(
    a: &Columns,
    tau: &DVector<f64>,
    lb: &[f64],
    ub: &[f64],
    lambda: &DVector<f64>,
    s: &mut DVector<f64>,
    x: &mut DVector<f64>,
) -> f64 {
    a.tr_mul(lambda, s);
    let mut phi = 0.0;
    for i in 0..s.len() {
        let xi = clip(s[i], lb[i], ub[i]);
        x[i] = xi;
        phi += s[i] * xi - 0.5 * xi * xi;
    }
    lambda.dot(tau) - phi
}

/// Solves h d = r (Cholesky of the symmetric positive definite h; `l` a buffer of m * m, the
/// factor's rows stored contiguously so that every inner product runs over two contiguous
/// slices); false when a pivot is not positive (as nalgebra's `cholesky`).
fn cholesky_solve(
    h: &DMatrix<f64>,
    l: &mut [f64],
    inv: &mut [f64],
    r: &DVector<f64>,
    d: &mut DVector<f64>,
) -> bool {
    let m = h.nrows();
    for j in 0..m {
        let (above, rest) = l.split_at_mut(j * m);
        let lj = &mut rest[..m];
        // row j of L: l[j][k] for k < j (times the reciprocal of pivot k), then the pivot
        for k in 0..j {
            let lk = &above[k * m..k * m + k];
            let v = h[(j, k)] - dot(&lj[..k], lk);
            lj[k] = v * inv[k];
        }
        let djj = h[(j, j)] - dot(&lj[..j], &lj[..j]);
        if djj.is_nan() || djj <= 0.0 {
            return false;
        }
        lj[j] = djj.sqrt();
        inv[j] = 1.0 / lj[j];
    }
    // L y = r, then L^T d = y
    for i in 0..m {
        let li = &l[i * m..i * m + i];
        d[i] = (r[i] - dot(li, &d.as_slice()[..i])) * inv[i];
    }
    for i in (0..m).rev() {
        let mut v = d[i];
        for k in i + 1..m {
            v -= l[k * m + i] * d[k];
        }
        d[i] = v * inv[i];
    }
    true
}

/// a . b with four partial sums (independent dependency chains).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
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
    let dense = a;
    let a = &Columns::new(dense);
    let scale = tau.amax().max(1.0);
    let tol = 1e-9 * scale;
    let mut lambda = match warm {
        Some(w) if w.len() == m => DVector::from_column_slice(w),
        _ => DVector::zeros(m),
    };
    let (mut s, mut x) = (DVector::zeros(n), DVector::zeros(n));
    let (mut st, mut xt) = (DVector::zeros(n), DVector::zeros(n));
    let mut r = DVector::zeros(m);
    let mut rt = DVector::zeros(m);
    let mut g = DVector::zeros(n);
    let mut h = DMatrix::zeros(m, m);
    let mut l = vec![0.0; m * m];
    let mut inv = vec![0.0; m];
    let mut gs = DVector::zeros(n);
    let mut step = DVector::zeros(m);
    let mut free: Vec<usize> = Vec::with_capacity(n);
    let mut d = dual(a, tau, lb, ub, &lambda, &mut s, &mut x);
    let mut status = Status::IterationLimit;
    let mut it = 0;
    while it < max_iter {
        it += 1;
        a.residual(tau, &x, &mut r);
        if r.norm() <= tol {
            status = Status::Solved;
            break;
        }
        // the variables strictly inside their bounds (the generalised Jacobian); when there are
        // none (e.g. lambda = 0 puts every muscle at its lower bound) the branch that points
        // uphill: a variable at a bound the residual would pull inside
        free.clear();
        free.extend((0..n).filter(|&i| s[i] > lb[i] && s[i] < ub[i]));
        if free.len() < m {
            a.tr_mul(&r, &mut g);
            free.clear();
            free.extend(
                (0..n).filter(|&i| (s[i] > lb[i] || g[i] > 0.0) && (s[i] < ub[i] || g[i] < 0.0)),
            );
        }
        if free.is_empty() {
            status = Status::Infeasible;
            break;
        }
        a.gram(&free, &mut h);
        let reg = 1e-14 * h.trace().max(1e-300);
        for i in 0..m {
            h[(i, i)] += reg;
        }
        if !cholesky_solve(&h, &mut l, &mut inv, &r, &mut step) {
            match h.clone().svd(true, true).pseudo_inverse(1e-12 * scale) {
                Ok(p) => step = p * &r,
                Err(_) => {
                    status = Status::NumericalFailure;
                    break;
                }
            }
        }
        let slope = r.dot(&step);
        if !(slope.is_finite()) || slope <= 0.0 {
            // no ascent direction: the variables at their bounds cannot reduce the residual
            status = Status::Infeasible;
            break;
        }
        // along the step, s(t) = A^T (lambda + t step) = s + t A^T step: each trial is a pass
        // over the variables, without a product by A
        a.tr_mul(&step, &mut gs);
        let dtau = step.dot(tau);
        let ltau = lambda.dot(tau);
        let mut t = 1.0;
        let mut accepted = false;
        let rnorm = r.norm();
        for _ in 0..60 {
            let mut phi = [0.0; 2];
            for i in 0..n {
                let si = s[i] + t * gs[i];
                let xi = clip(si, lb[i], ub[i]);
                st[i] = si;
                xt[i] = xi;
                phi[i & 1] += si * xi - 0.5 * xi * xi;
            }
            let phi = phi[0] + phi[1];
            let dt = ltau + t * dtau - phi;
            // sufficient ascent of the dual, or (near the solution, where D is flat to rounding)
            // a smaller residual
            let ascent = dt >= d + 1e-4 * t * slope;
            let flat = slope <= 1e-10 * d.abs().max(1.0);
            let closer = flat && {
                a.residual(tau, &xt, &mut rt);
                rt.norm() < 0.5 * rnorm
            };
            if ascent || closer {
                lambda.axpy(t, &step, 1.0);
                std::mem::swap(&mut s, &mut st);
                std::mem::swap(&mut x, &mut xt);
                d = dt;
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
    a.residual(tau, &x, &mut r);
    let residual = r.norm();
    if status != Status::Solved && status != Status::NumericalFailure && residual <= tol {
        status = Status::Solved;
    }
    if status == Status::IterationLimit {
        // an unbounded dual grows without end; distinguish it from slow convergence
        a.tr_mul(&r, &mut g);
        let stuck = (0..n).all(|i| {
            let at_lb = s[i] <= lb[i] && g[i] <= 0.0;
            let at_ub = s[i] >= ub[i] && g[i] >= 0.0;
            at_lb || at_ub || g[i].abs() <= 1e-9 * scale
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
    fn sparse_columns_and_cholesky_equal_the_dense_operations() {
        // a static-optimisation-like A: a few non-zeros per column
        let (m, n) = (7, 20);
        let a = DMatrix::from_fn(m, n, |i, j| {
            if (i * 7 + j * 3) % 4 == 0 {
                ((i + 1) as f64 * 0.3 - j as f64 * 0.07).sin()
            } else {
                0.0
            }
        });
        let cols = Columns::new(&a);
        let y = DVector::from_fn(m, |i, _| (i as f64 * 0.9).cos());
        let x = DVector::from_fn(n, |i, _| (i as f64 * 0.4).sin());
        let mut s = DVector::zeros(n);
        cols.tr_mul(&y, &mut s);
        assert!((s - a.transpose() * &y).amax() < 1e-14);
        let mut r = DVector::zeros(m);
        cols.residual(&y, &x, &mut r);
        assert!((r - (&y - &a * &x)).amax() < 1e-14);
        let free: Vec<usize> = (0..n).filter(|k| k % 3 != 1).collect();
        let mut h = DMatrix::zeros(m, m);
        cols.gram(&free, &mut h);
        let af = DMatrix::from_fn(m, free.len(), |i, k| a[(i, free[k])]);
        let hd = &af * af.transpose();
        assert!((&h - &hd).amax() < 1e-14);
        for i in 0..m {
            h[(i, i)] += 1.0;
        }
        let (mut l, mut inv, mut d) = (vec![0.0; m * m], vec![0.0; m], DVector::zeros(m));
        assert!(cholesky_solve(&h, &mut l, &mut inv, &y, &mut d));
        let want = h.clone().cholesky().unwrap().solve(&y);
        assert!((&d - want).amax() < 1e-12);
        // not positive definite: refused, as nalgebra's
        h[(0, 0)] = -1.0;
        assert!(!cholesky_solve(&h, &mut l, &mut inv, &y, &mut d));
    }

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
