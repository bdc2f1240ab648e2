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
/// moment arms about the few coordinates it spans); the rows of a column increasing.
#[derive(Debug, Clone, Default)]
pub struct Columns {
    /// start of column k's entries in `rows`/`vals`: start[k]..start[k + 1]
    start: Vec<usize>,
    rows: Vec<usize>,
    vals: Vec<f64>,
    m: usize,
}

impl Columns {
    /// No columns yet, `m` rows: add them with [`Columns::push`] and [`Columns::end_column`].
    pub fn with_rows(m: usize) -> Self {
        let mut c = Columns::default();
        c.clear(m);
        c
    }
    /// Room for `cols` more columns with `entries` more non-zero entries in all.
    pub fn reserve(&mut self, cols: usize, entries: usize) {
        self.start.reserve(cols);
        self.rows.reserve(entries);
        self.vals.reserve(entries);
    }
    /// Empties the columns (keeping the buffers), `m` rows.
    pub fn clear(&mut self, m: usize) {
        self.start.clear();
        self.start.push(0);
        self.rows.clear();
        self.vals.clear();
        self.m = m;
    }
    /// Adds entry (row, v) to the current column: rows increasing, v not zero (zeros are left
    /// out, as [`Columns::new`] does).
    pub fn push(&mut self, row: usize, v: f64) {
        debug_assert!(row < self.m && v != 0.0);
        debug_assert!(
            self.rows.len() == *self.start.last().unwrap_or(&0)
                || self.rows.last().is_some_and(|&r| r < row)
        );
        self.rows.push(row);
        self.vals.push(v);
    }
    /// Closes the current column.
    pub fn end_column(&mut self) {
        self.start.push(self.rows.len());
    }
    /// The dense m x n matrix.
    pub fn to_dense(&self) -> DMatrix<f64> {
        let mut a = DMatrix::zeros(self.m, self.n());
        for k in 0..self.n() {
            let (ri, v) = self.col(k);
            for (&i, &x) in ri.iter().zip(v) {
                a[(i, k)] = x;
            }
        }
        a
    }
    /// The non-zero entries of the dense `a`.
    pub fn new(a: &DMatrix<f64>) -> Self {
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
    /// Number of columns.
    pub fn n(&self) -> usize {
        self.start.len() - 1
    }
    /// Number of rows.
    pub fn m(&self) -> usize {
        self.m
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
    /// The lower triangle of H = A_F A_F^T over the columns `free` (m x m; the upper triangle
    /// zero), by rank-one updates, and the envelope of each row: `first[i]` the first column
    /// of row i's non-zeros (H[i][j] = 0 for j < first[i]; first[i] <= i).
    fn gram(&self, free: &[usize], h: &mut DMatrix<f64>, first: &mut [usize]) {
        h.fill(0.0);
        for (i, f) in first.iter_mut().enumerate() {
            *f = i;
        }
        for &k in free {
            let (ri, v) = self.col(k);
            let Some(&top) = ri.first() else { continue };
            for (p, (&j, &cj)) in ri.iter().zip(v).enumerate() {
                first[j] = first[j].min(top);
                // rows are increasing: entries p.. are on or below the diagonal of column j
                for (&i, &ci) in ri[p..].iter().zip(&v[p..]) {
                    h[(i, j)] += ci * cj;
                }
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

/// Solves h d = r (Cholesky of the symmetric positive definite h, its lower triangle; `l` a
/// buffer of m * m, the factor's rows stored contiguously so that every inner product runs over
/// two contiguous slices); false when a pivot is not positive (as nalgebra's `cholesky`).
/// `first` is h's envelope ([`Columns::gram`]): the factor's row j has non-zeros only from
/// column first[j] (no fill outside the envelope), so only those are formed and read.
fn cholesky_solve(
    h: &DMatrix<f64>,
    first: &[usize],
    l: &mut [f64],
    inv: &mut [f64],
    r: &DVector<f64>,
    d: &mut DVector<f64>,
) -> bool {
    let m = h.nrows();
    for j in 0..m {
        let fj = first[j];
        let (above, rest) = l.split_at_mut(j * m);
        let lj = &mut rest[..m];
        // row j of L: l[j][k] for k < j (times the reciprocal of pivot k), then the pivot
        for k in fj..j {
            let lo = fj.max(first[k]);
            let lk = &above[k * m + lo..k * m + k];
            let v = h[(j, k)] - dot(&lj[lo..k], lk);
            lj[k] = v * inv[k];
        }
        let djj = h[(j, j)] - dot(&lj[fj..j], &lj[fj..j]);
        if djj.is_nan() || djj <= 0.0 {
            return false;
        }
        lj[j] = djj.sqrt();
        inv[j] = 1.0 / lj[j];
    }
    // L y = r, then L^T d = y
    for i in 0..m {
        let fi = first[i];
        let li = &l[i * m + fi..i * m + i];
        d[i] = (r[i] - dot(li, &d.as_slice()[fi..i])) * inv[i];
    }
    for i in (0..m).rev() {
        let mut v = d[i];
        for k in i + 1..m {
            if first[k] <= i {
                v -= l[k * m + i] * d[k];
            }
        }
        d[i] = v * inv[i];
    }
    true
}

/// sum_i phi_i(s_i + t g_i) (see [`dual`]): the even and the odd terms summed apart, then added.
#[inline]
fn trial_phi(s: &[f64], g: &[f64], t: f64, lb: &[f64], ub: &[f64]) -> f64 {
    let n = s.len();
    let (s, g, lb, ub) = (&s[..n], &g[..n], &lb[..n], &ub[..n]);
    let term = |i: usize| {
        let si = s[i] + t * g[i];
        let xi = clip(si, lb[i], ub[i]);
        si * xi - 0.5 * xi * xi
    };
    let (mut even, mut odd) = (0.0, 0.0);
    let mut i = 0;
    while i + 1 < n {
        even += term(i);
        odd += term(i + 1);
        i += 2;
    }
    if i < n {
        even += term(i);
    }
    even + odd
}

/// s_t = s + t g and x_t = clip(s_t, lb, ub), the values [`trial_phi`] sums.
fn trial_point(
    s: &DVector<f64>,
    g: &DVector<f64>,
    t: f64,
    lb: &[f64],
    ub: &[f64],
    st: &mut DVector<f64>,
    xt: &mut DVector<f64>,
) {
    for i in 0..s.len() {
        let si = s[i] + t * g[i];
        st[i] = si;
        xt[i] = clip(si, lb[i], ub[i]);
    }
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
    solve_columns(&Columns::new(a), tau, lb, ub, warm, max_iter)
}

/// [`solve`] with A given by its non-zero entries.
pub fn solve_columns(
    a: &Columns,
    tau: &DVector<f64>,
    lb: &[f64],
    ub: &[f64],
    warm: Option<&[f64]>,
    max_iter: usize,
) -> Solution {
    let (m, n) = (a.m(), a.n());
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
    let mut first = vec![0; m];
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
        a.gram(&free, &mut h, &mut first);
        let reg = 1e-14 * h.trace().max(1e-300);
        for i in 0..m {
            h[(i, i)] += reg;
        }
        if !cholesky_solve(&h, &first, &mut l, &mut inv, &r, &mut step) {
            let mut full = h.clone();
            full.fill_upper_triangle_with_lower_triangle();
            match full.svd(true, true).pseudo_inverse(1e-12 * scale) {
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
            let phi = trial_phi(s.as_slice(), gs.as_slice(), t, lb, ub);
            let dt = ltau + t * dtau - phi;
            // sufficient ascent of the dual, or (near the solution, where D is flat to rounding)
            // a smaller residual
            let ascent = dt >= d + 1e-4 * t * slope;
            let flat = slope <= 1e-10 * d.abs().max(1.0);
            let closer = flat && {
                trial_point(&s, &gs, t, lb, ub, &mut st, &mut xt);
                a.residual(tau, &xt, &mut rt);
                rt.norm() < 0.5 * rnorm
            };
            if ascent || closer {
                if !closer {
                    trial_point(&s, &gs, t, lb, ub, &mut st, &mut xt);
                }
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
        let mut first = vec![0; m];
        cols.gram(&free, &mut h, &mut first);
        let af = DMatrix::from_fn(m, free.len(), |i, k| a[(i, free[k])]);
        let hd = &af * af.transpose();
        assert!((&h - hd.lower_triangle()).amax() < 1e-14);
        for i in 0..m {
            assert!(first[i] <= i);
            assert!((0..first[i]).all(|j| hd[(i, j)] == 0.0));
            h[(i, i)] += 1.0;
        }
        let (mut l, mut inv, mut d) = (vec![0.0; m * m], vec![0.0; m], DVector::zeros(m));
        assert!(cholesky_solve(&h, &first, &mut l, &mut inv, &y, &mut d));
        let mut full = h.clone();
        full.fill_upper_triangle_with_lower_triangle();
        let want = full.clone().cholesky().unwrap().solve(&y);
        assert!((&d - &want).amax() < 1e-12);
        // a dense envelope gives the same
        let dense = vec![0; m];
        assert!(cholesky_solve(&h, &dense, &mut l, &mut inv, &y, &mut d));
        assert!((&d - want).amax() < 1e-12);
        // not positive definite: refused, as nalgebra's
        h[(0, 0)] = -1.0;
        assert!(!cholesky_solve(&h, &first, &mut l, &mut inv, &y, &mut d));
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
