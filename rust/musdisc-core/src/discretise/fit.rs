//! Fitting attachment areas: point (centroid), polynomial line of order 1-3, plane.
//!
//! All coordinates are metres. Every fit returns its parameters together with quality
//! measures (RMS and maximum residual), as trimesh's `fit_nsphere` does.
use crate::error::FitError;
use crate::geom::P3;
use nalgebra::{DMatrix, DVector, Matrix3};
use std::cmp::Ordering;

/// Validation and unit-plausibility options shared by all fits.
#[derive(Debug, Clone, Copy)]
pub struct FitOptions {
    /// An attachment longer than this (m) is rejected as implausible (probably millimetres).
    pub max_extent_m: f64,
    /// Two points closer than this (m) are duplicates.
    pub duplicate_tol_m: f64,
    /// A plane needs second extent >= this fraction of the first; below it the points are collinear.
    pub collinear_rel_tol: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            max_extent_m: 0.5,
            duplicate_tol_m: 1e-9,
            collinear_rel_tol: 1e-3,
        }
    }
}

/// Principal axes of a point set, in decreasing order of spread.
///
/// Signs are fixed by a rule that is invariant under rigid motion and point order: each of the
/// first two axes points towards the positive third central moment (skewness) of the projections
/// (ties: towards the farthest point); the third completes a right-handed frame.
#[derive(Debug, Clone, Copy)]
pub struct Principal {
    pub centroid: P3,
    pub axes: [P3; 3],
    /// Range (max - min) of the projections on each axis, metres.
    pub extents: [f64; 3],
}

pub fn principal(points: &[P3]) -> Principal {
    let n = points.len().max(1) as f64;
    let centroid = points.iter().fold(P3::zeros(), |a, p| a + p) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = cov.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| {
        eig.eigenvalues[b]
            .partial_cmp(&eig.eigenvalues[a])
            .unwrap_or(Ordering::Equal)
    });
    let mut axes = [P3::zeros(); 3];
    for k in 0..2 {
        let mut a: P3 = eig.eigenvectors.column(idx[k]).into_owned();
        let (mut m3, mut far, mut far_proj) = (0.0, 0.0f64, 0.0);
        for p in points {
            let s = (p - centroid).dot(&a);
            m3 += s * s * s;
            if s.abs() > far {
                far = s.abs();
                far_proj = s;
            }
        }
        let scale = far.powi(3) * n;
        let flip = if m3.abs() > 1e-9 * scale {
            m3 < 0.0
        } else {
            far_proj < 0.0
        };
        if flip {
            a = -a;
        }
        axes[k] = a.normalize();
    }
    axes[2] = axes[0].cross(&axes[1]).normalize();
    axes[1] = axes[2].cross(&axes[0]).normalize();
    let mut extents = [0.0; 3];
    for k in 0..3 {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in points {
            let s = (p - centroid).dot(&axes[k]);
            lo = lo.min(s);
            hi = hi.max(s);
        }
        extents[k] = if points.is_empty() { 0.0 } else { hi - lo };
    }
    Principal {
        centroid,
        axes,
        extents,
    }
}

/// Checks finiteness, duplicates and plausible size. Returns the principal axes.
pub fn validate(points: &[P3], opts: &FitOptions) -> Result<Principal, FitError> {
    for (i, p) in points.iter().enumerate() {
        for &c in p.iter() {
            if !c.is_finite() {
                return Err(FitError::NonFinite { index: i, value: c });
            }
        }
    }
    // a coordinate so large that the covariance would overflow: implausible before anything
    // is computed from it (a 1e305 typed into a cloud)
    let far = points
        .iter()
        .flat_map(|p| p.iter().map(|c| c.abs()))
        .fold(0.0_f64, f64::max);
    if far > 1e3 * opts.max_extent_m {
        return Err(FitError::ImplausibleSize {
            extent_m: far,
            max_m: opts.max_extent_m,
        });
    }
    // duplicates: sort by x, compare neighbours within the tolerance window
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        points[a]
            .x
            .partial_cmp(&points[b].x)
            .unwrap_or(Ordering::Equal)
    });
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            if points[j].x - points[i].x > opts.duplicate_tol_m {
                break;
            }
            let d = (points[j] - points[i]).norm();
            if d <= opts.duplicate_tol_m {
                let (first, second) = (i.min(j), i.max(j));
                return Err(FitError::DuplicatePoints {
                    first,
                    second,
                    distance_m: d,
                });
            }
        }
    }
    let pr = principal(points);
    if pr.extents[0] > opts.max_extent_m {
        return Err(FitError::ImplausibleSize {
            extent_m: pr.extents[0],
            max_m: opts.max_extent_m,
        });
    }
    Ok(pr)
}

/// Point approximation: the centroid (mean of the measured coordinates).
#[derive(Debug, Clone)]
pub struct PointFit {
    pub centroid: P3,
    /// RMS and maximum distance of the points from the centroid, metres.
    pub rms: f64,
    pub max_residual: f64,
    pub extents: [f64; 3],
}

pub fn fit_point(points: &[P3], opts: &FitOptions) -> Result<PointFit, FitError> {
    if points.is_empty() {
        return Err(FitError::TooFewPoints {
            shape: "point".into(),
            needed: 1,
            got: 0,
        });
    }
    let pr = validate(points, opts)?;
    let (rms, max) = residuals(points.iter().map(|p| (p - pr.centroid).norm()));
    Ok(PointFit {
        centroid: pr.centroid,
        rms,
        max_residual: max,
        extents: pr.extents,
    })
}

fn residuals(it: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut s2, mut mx, mut n) = (0.0, 0.0f64, 0usize);
    for r in it {
        s2 += r * r;
        mx = mx.max(r);
        n += 1;
    }
    ((s2 / n.max(1) as f64).sqrt(), mx)
}

/// Number of samples of the arc-length table of a fitted line.
const ARC_TABLE: usize = 1025;
/// The table's spacing in t, 1 / (ARC_TABLE - 1): exact, the intervals being a power of two.
const ARC_SPACING: f64 = 1.0 / (ARC_TABLE - 1) as f64;
const _: () = assert!((ARC_TABLE - 1).is_power_of_two());

/// `tab.partition_point(|&a| a < target)` for a non-decreasing table: the same index, counted
/// without branches in a window of [`ARC_WINDOW`] entries around the guess `fraction * (len - 1)`
/// (`fraction` = target / the last entry: where a uniform table has it, and a line of order 1 has
/// a table uniform to rounding), after checking that the answer lies in the window; otherwise (a
/// strongly curved line) the binary search. Any `fraction` gives the same index.
#[inline(always)]
fn arc_partition_point(tab: &[f64], target: f64, fraction: f64) -> usize {
    const W: usize = ARC_WINDOW;
    let len = tab.len();
    if len > W && fraction > 0.0 {
        // saturating float-to-int cast (fraction > 0.0 excludes NaN)
        let guess = (fraction * (len - 1) as f64) as usize;
        let lo = guess.saturating_sub(1).min(len - W);
        // the answer is in lo..=lo + W iff every entry below lo is < target and every entry from
        // lo + W on is >= target
        let below = lo == 0 || tab[lo - 1] < target;
        let above = lo + W == len || tab[lo + W] >= target;
        if below && above {
            let window: &[f64; W] = tab[lo..lo + W].try_into().expect("W entries");
            return lo
                + window
                    .iter()
                    .map(|&a| usize::from(a < target))
                    .sum::<usize>();
        }
    }
    tab.partition_point(|&a| a < target)
}

/// Entries of the arc-length table counted around the guessed index (see [`arc_partition_point`]).
const ARC_WINDOW: usize = 4;

/// Line approximation: x(t), y(t), z(t) polynomials of order 1-3 in t in [0, 1].
#[derive(Debug, Clone)]
pub struct LineFit {
    pub order: usize,
    /// `coeffs[k]` = coefficient of t^k (metres), k = 0..=order.
    pub coeffs: Vec<P3>,
    /// Arc length of the fitted curve between t = 0 and t = 1, metres.
    pub arc_length: f64,
    pub rms: f64,
    pub max_residual: f64,
    /// Mean of the measured points.
    pub centroid: P3,
    /// t of each input point (input order).
    pub t: Vec<f64>,
    pub extents: [f64; 3],
    /// cumulative arc length at t = i / (ARC_TABLE - 1)
    arc_table: Vec<f64>,
}

impl LineFit {
    #[inline]
    pub fn eval(&self, t: f64) -> P3 {
        let mut p = P3::zeros();
        let mut tk = 1.0;
        for c in &self.coeffs {
            p += c * tk;
            tk *= t;
        }
        p
    }

    /// Point at fraction `s` in [0, 1] of the arc length.
    #[inline]
    pub fn at_arc_fraction(&self, s: f64) -> P3 {
        self.eval(self.t_at_arc_fraction(s))
    }

    #[inline(always)]
    pub fn t_at_arc_fraction(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, 1.0);
        let target = s * self.arc_length;
        let tab = &self.arc_table;
        let k = arc_partition_point(tab, target, s).clamp(1, tab.len() - 1);
        let (a0, a1) = (tab[k - 1], tab[k]);
        let f = if a1 > a0 {
            (target - a0) / (a1 - a0)
        } else {
            0.0
        };
        // x / 1024 is exactly x * (1 / 1024): a power of two (ARC_SPACING), one division fewer
        debug_assert_eq!(tab.len(), ARC_TABLE);
        ((k - 1) as f64 + f) * ARC_SPACING
    }

    fn build_arc_table(&mut self) {
        let m = ARC_TABLE;
        let mut tab = Vec::with_capacity(m);
        tab.push(0.0);
        let mut prev = self.eval(0.0);
        let mut acc = 0.0;
        for i in 1..m {
            let p = self.eval(i as f64 / (m - 1) as f64);
            acc += (p - prev).norm();
            prev = p;
            tab.push(acc);
        }
        self.arc_length = acc;
        self.arc_table = tab;
    }
}

/// Least-squares polynomial line of the given order (QR of the Vandermonde matrix).
///
/// The points are ordered along their principal direction (or kept in the given order when
/// `ordered`), t is their cumulative chord length divided by the total.
pub fn fit_line(
    points: &[P3],
    order: usize,
    ordered: bool,
    opts: &FitOptions,
) -> Result<LineFit, FitError> {
    if !(1..=3).contains(&order) {
        return Err(FitError::BadOrder { order });
    }
    let shape = format!("line of order {order}");
    if points.len() < order + 1 {
        return Err(FitError::TooFewPoints {
            shape,
            needed: order + 1,
            got: points.len(),
        });
    }
    let pr = validate(points, opts)?;
    if pr.extents[0] <= opts.duplicate_tol_m {
        return Err(FitError::Coincident {
            shape,
            extent_m: pr.extents[0],
        });
    }
    let mut idx: Vec<usize> = (0..points.len()).collect();
    if !ordered {
        let proj: Vec<f64> = points
            .iter()
            .map(|p| (p - pr.centroid).dot(&pr.axes[0]))
            .collect();
        idx.sort_by(|&a, &b| {
            proj[a]
                .partial_cmp(&proj[b])
                .unwrap_or(Ordering::Equal)
                .then(a.cmp(&b))
        });
    }
    let mut t = vec![0.0; points.len()];
    let mut acc = 0.0;
    for w in 1..idx.len() {
        acc += (points[idx[w]] - points[idx[w - 1]]).norm();
        t[idx[w]] = acc;
    }
    for v in t.iter_mut() {
        *v /= acc;
    }
    let m = points.len();
    let cols = order + 1;
    let vander = DMatrix::from_fn(m, cols, |i, k| t[i].powi(k as i32));
    let qr = vander.qr();
    let r = qr.r();
    let q = qr.q();
    let r00 = r[(0, 0)].abs();
    let rank = (0..cols).filter(|&k| r[(k, k)].abs() > 1e-10 * r00).count();
    if rank < cols {
        return Err(FitError::RankDeficient {
            rank,
            cols,
            points: m,
        });
    }
    let mut coeffs = vec![P3::zeros(); cols];
    for d in 0..3 {
        let b = DVector::from_fn(m, |i, _| points[i][d]);
        let qtb = q.transpose() * b;
        let x = r
            .solve_upper_triangular(&qtb)
            .ok_or(FitError::RankDeficient {
                rank,
                cols,
                points: m,
            })?;
        for k in 0..cols {
            coeffs[k][d] = x[k];
        }
    }
    let mut fit = LineFit {
        order,
        coeffs,
        arc_length: 0.0,
        rms: 0.0,
        max_residual: 0.0,
        centroid: pr.centroid,
        t,
        extents: pr.extents,
        arc_table: Vec::new(),
    };
    let (rms, mx) = residuals(
        points
            .iter()
            .zip(&fit.t)
            .map(|(p, &ti)| (p - fit.eval(ti)).norm()),
    );
    fit.rms = rms;
    fit.max_residual = mx;
    fit.build_arc_table();
    Ok(fit)
}

/// Plane approximation: least-squares plane through the points (SVD), points projected,
/// and the projected area (convex hull, or the outline polygon when the points are an
/// ordered outline).
#[derive(Debug, Clone)]
pub struct PlaneFit {
    /// Mean of the measured points (on the plane).
    pub centroid: P3,
    pub normal: P3,
    /// Long axis and short axis of the projected area (unit vectors in the plane).
    pub u_axis: P3,
    pub v_axis: P3,
    /// Polygon of the projected area in (u, v) coordinates about the centroid, counter-clockwise.
    pub polygon: Vec<[f64; 2]>,
    /// Extents of the polygon along u and v, metres.
    pub extents: [f64; 2],
    pub u_range: [f64; 2],
    /// Area of the polygon, m^2.
    pub area: f64,
    /// RMS and maximum distance of the points from the plane, metres.
    pub rms: f64,
    pub max_residual: f64,
    pub point_extents: [f64; 3],
}

impl PlaneFit {
    pub fn to_3d(&self, uv: [f64; 2]) -> P3 {
        self.centroid + self.u_axis * uv[0] + self.v_axis * uv[1]
    }
}

pub fn fit_plane(points: &[P3], outline: bool, opts: &FitOptions) -> Result<PlaneFit, FitError> {
    if points.len() < 3 {
        return Err(FitError::TooFewPoints {
            shape: "plane".into(),
            needed: 3,
            got: points.len(),
        });
    }
    let pr = validate(points, opts)?;
    if pr.extents[0] <= opts.duplicate_tol_m {
        return Err(FitError::Coincident {
            shape: "plane".into(),
            extent_m: pr.extents[0],
        });
    }
    let tol = opts.collinear_rel_tol * pr.extents[0];
    if pr.extents[1] < tol {
        return Err(FitError::Collinear {
            extent_m: pr.extents[1],
            tolerance_m: tol,
            length_m: pr.extents[0],
        });
    }
    // principal() diagonalises the covariance: the least-squares plane's normal is the third axis.
    let (u, v, normal) = (pr.axes[0], pr.axes[1], pr.axes[2]);
    let uv: Vec<[f64; 2]> = points
        .iter()
        .map(|p| {
            let d = p - pr.centroid;
            [d.dot(&u), d.dot(&v)]
        })
        .collect();
    let mut polygon = if outline {
        uv.clone()
    } else {
        convex_hull(&uv)
    };
    if polygon_area_signed(&polygon) < 0.0 {
        polygon.reverse();
    }
    let area = polygon_area_signed(&polygon);
    let (mut ulo, mut uhi, mut vlo, mut vhi) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for q in &polygon {
        ulo = ulo.min(q[0]);
        uhi = uhi.max(q[0]);
        vlo = vlo.min(q[1]);
        vhi = vhi.max(q[1]);
    }
    let (rms, mx) = residuals(points.iter().map(|p| (p - pr.centroid).dot(&normal).abs()));
    Ok(PlaneFit {
        centroid: pr.centroid,
        normal,
        u_axis: u,
        v_axis: v,
        polygon,
        extents: [uhi - ulo, vhi - vlo],
        u_range: [ulo, uhi],
        area,
        rms,
        max_residual: mx,
        point_extents: pr.extents,
    })
}

/// Andrew's monotone chain; counter-clockwise, no collinear points.
pub fn convex_hull(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = pts.to_vec();
    p.sort_by(|a, b| {
        a[0].partial_cmp(&b[0])
            .unwrap_or(Ordering::Equal)
            .then(a[1].partial_cmp(&b[1]).unwrap_or(Ordering::Equal))
    });
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut lower: Vec<[f64; 2]> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<[f64; 2]> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

pub fn polygon_area_signed(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    let mut a = 0.0;
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a
}

/// Area and centroid of a polygon (shoelace).
pub fn polygon_area_centroid(poly: &[[f64; 2]]) -> (f64, [f64; 2]) {
    let n = poly.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        let c = p[0] * q[1] - q[0] * p[1];
        a += c;
        cx += (p[0] + q[0]) * c;
        cy += (p[1] + q[1]) * c;
    }
    a *= 0.5;
    if a.abs() < 1e-300 {
        let m = poly
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        let k = n.max(1) as f64;
        return (0.0, [m[0] / k, m[1] / k]);
    }
    (a, [cx / (6.0 * a), cy / (6.0 * a)])
}

/// Sutherland-Hodgman clip of a polygon to the half-plane `coord[axis] <= c` (keep_below) or `>= c`.
pub fn clip_axis(poly: &[[f64; 2]], axis: usize, c: f64, keep_below: bool) -> Vec<[f64; 2]> {
    let inside = |p: &[f64; 2]| {
        if keep_below {
            p[axis] <= c
        } else {
            p[axis] >= c
        }
    };
    let n = poly.len();
    let mut out = Vec::with_capacity(n + 2);
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        let (pin, qin) = (inside(&p), inside(&q));
        if pin {
            out.push(p);
        }
        if pin != qin {
            let f = (c - p[axis]) / (q[axis] - p[axis]);
            out.push([p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]);
        }
    }
    out
}

/// Shape of an attachment area.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    Point,
    Line(usize),
    Plane,
}

impl Shape {
    pub fn name(&self) -> String {
        match self {
            Shape::Point => "point".into(),
            Shape::Line(k) => format!("line{k}"),
            Shape::Plane => "plane".into(),
        }
    }
    pub fn parse(s: &str) -> Option<Shape> {
        match s {
            "point" => Some(Shape::Point),
            "line1" => Some(Shape::Line(1)),
            "line2" => Some(Shape::Line(2)),
            "line3" => Some(Shape::Line(3)),
            "plane" => Some(Shape::Plane),
            _ => None,
        }
    }
}

/// Thresholds of the automatic classification (all overridable per attachment).
///
/// 1. longest principal extent < `point_max_extent_m` -> point;
/// 2. else second/first extent < `line_max_aspect` -> line; the order starts at 1 and is raised
///    while the RMS residual exceeds `line_rms_tol_m` and the next order divides it by at least
///    `line_gain`;
/// 3. else plane.
#[derive(Debug, Clone, Copy)]
pub struct ClassifyOptions {
    pub point_max_extent_m: f64,
    pub line_max_aspect: f64,
    pub line_rms_tol_m: f64,
    pub line_gain: f64,
}

impl Default for ClassifyOptions {
    fn default() -> Self {
        Self {
            point_max_extent_m: 0.02,
            line_max_aspect: 0.35,
            line_rms_tol_m: 0.001,
            line_gain: 1.5,
        }
    }
}

/// The evidence behind a classification.
#[derive(Debug, Clone)]
pub struct Classification {
    pub shape: Shape,
    pub extents: [f64; 3],
    pub aspect: f64,
    /// RMS residual of the line fits of order 1, 2, 3 (NaN where not computable).
    pub line_rms: [f64; 3],
}

pub fn classify(
    points: &[P3],
    ordered: bool,
    c: &ClassifyOptions,
    opts: &FitOptions,
) -> Result<Classification, FitError> {
    if points.is_empty() {
        return Err(FitError::TooFewPoints {
            shape: "attachment".into(),
            needed: 1,
            got: 0,
        });
    }
    let pr = validate(points, opts)?;
    let e = pr.extents;
    let aspect = if e[0] > 0.0 { e[1] / e[0] } else { 0.0 };
    let mut line_rms = [f64::NAN; 3];
    for k in 1..=3 {
        if let Ok(f) = fit_line(points, k, ordered, opts) {
            line_rms[k - 1] = f.rms;
        }
    }
    let shape = if e[0] < c.point_max_extent_m || points.len() < 2 {
        Shape::Point
    } else if aspect < c.line_max_aspect || points.len() < 3 {
        let mut k = 1;
        while k < 3 {
            let (now, next) = (line_rms[k - 1], line_rms[k]);
            if now.is_finite()
                && next.is_finite()
                && now > c.line_rms_tol_m
                && now >= c.line_gain * next
            {
                k += 1;
            } else {
                break;
            }
        }
        Shape::Line(k)
    } else {
        Shape::Plane
    };
    Ok(Classification {
        shape,
        extents: e,
        aspect,
        line_rms,
    })
}

/// A fitted attachment area of any shape.
#[derive(Debug, Clone)]
pub enum Fit {
    Point(PointFit),
    Line(LineFit),
    Plane(PlaneFit),
}

impl Fit {
    pub fn shape(&self) -> Shape {
        match self {
            Fit::Point(_) => Shape::Point,
            Fit::Line(l) => Shape::Line(l.order),
            Fit::Plane(_) => Shape::Plane,
        }
    }
    /// Mean of the measured points.
    pub fn centroid(&self) -> P3 {
        match self {
            Fit::Point(p) => p.centroid,
            Fit::Line(l) => l.centroid,
            Fit::Plane(p) => p.centroid,
        }
    }
    pub fn rms(&self) -> f64 {
        match self {
            Fit::Point(p) => p.rms,
            Fit::Line(l) => l.rms,
            Fit::Plane(p) => p.rms,
        }
    }
    pub fn max_residual(&self) -> f64 {
        match self {
            Fit::Point(p) => p.max_residual,
            Fit::Line(l) => l.max_residual,
            Fit::Plane(p) => p.max_residual,
        }
    }
    /// Longest principal extent of the measured points, metres.
    pub fn longest(&self) -> f64 {
        match self {
            Fit::Point(p) => p.extents[0],
            Fit::Line(l) => l.extents[0],
            Fit::Plane(p) => p.point_extents[0],
        }
    }
}

/// Fits `points` as `shape`.
pub fn fit_shape(
    points: &[P3],
    shape: Shape,
    ordered: bool,
    opts: &FitOptions,
) -> Result<Fit, FitError> {
    Ok(match shape {
        Shape::Point => Fit::Point(fit_point(points, opts)?),
        Shape::Line(k) => Fit::Line(fit_line(points, k, ordered, opts)?),
        Shape::Plane => Fit::Plane(fit_plane(points, ordered, opts)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn line_fit_of_a_curve_improves_with_order_and_is_exact_for_a_straight_line() {
        // t is the chord-length parameter, so a cubic in another parameter is only approximated
        let f = |t: f64| P3::new(0.01 + 0.05 * t, 0.02 * t * t, -0.01 * t.powi(3));
        let pts: Vec<P3> = (0..30).map(|i| f(i as f64 / 29.0)).collect();
        let o = FitOptions::default();
        let r: Vec<f64> = (1..=3)
            .map(|k| fit_line(&pts, k, true, &o).unwrap().rms)
            .collect();
        assert!(r[2] < 0.1 * r[0] && r[2] < 1e-4, "rms by order {r:?}");
        let fit = fit_line(&pts, 3, true, &o).unwrap();
        assert!((fit.eval(0.0) - f(0.0)).norm() < 2e-4 && (fit.eval(1.0) - f(1.0)).norm() < 2e-4);
        // unevenly spaced points on a straight line: exact at order 1
        let s: Vec<P3> = [0.0, 0.1, 0.15, 0.5, 0.9, 1.0]
            .iter()
            .map(|&t| P3::new(0.04 * t, -0.02 * t, 0.01))
            .collect();
        let l = fit_line(&s, 1, false, &o).unwrap();
        assert!(l.rms < 1e-12 && l.max_residual < 1e-12);
        assert_relative_eq!(
            l.arc_length,
            (0.04f64.powi(2) + 0.02f64.powi(2)).sqrt(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn straight_line_arc_length_and_arc_fraction() {
        let pts: Vec<P3> = (0..11)
            .map(|i| P3::new(0.003 * i as f64, 0.004 * i as f64, 0.0))
            .collect();
        let fit = fit_line(&pts, 1, false, &FitOptions::default()).unwrap();
        assert_relative_eq!(fit.arc_length, 0.05, epsilon = 1e-9);
        let mid = fit.at_arc_fraction(0.5);
        assert_relative_eq!(
            (mid - P3::new(0.015, 0.02, 0.0)).norm(),
            0.0,
            epsilon = 1e-9
        );
    }

    #[test]
    fn arc_partition_point_is_the_binary_search() {
        // uniform, strongly non-uniform (a curved line's), flat runs and a single entry
        let uniform: Vec<f64> = (0..1025).map(|i| i as f64 * 0.05 / 1024.0).collect();
        let curved: Vec<f64> = (0..1025).map(|i| (i as f64 / 1024.0).powi(4)).collect();
        let flat: Vec<f64> = (0..40).map(|i| (i / 7) as f64).collect();
        for tab in [uniform, curved, flat, vec![0.0]] {
            let total = *tab.last().unwrap();
            let mut targets: Vec<f64> = (0..=600).map(|j| j as f64 / 600.0 * total).collect();
            targets.extend(tab.iter().copied());
            targets.extend([-1.0, 0.0, total, 2.0 * total + 1.0, f64::NAN, f64::INFINITY]);
            for t in targets {
                let want = tab.partition_point(|&a| a < t);
                for fraction in [t / total, 0.5, 0.0, f64::NAN, 3.0] {
                    let got = arc_partition_point(&tab, t, fraction);
                    assert_eq!(got, want, "target {t} fraction {fraction}");
                }
            }
        }
        // the line's own lookup on a curved (cubic) fit
        let f = |t: f64| P3::new(0.01 + 0.05 * t, 0.04 * t * t, -0.03 * t.powi(3));
        let pts: Vec<P3> = (0..30).map(|i| f(i as f64 / 29.0)).collect();
        let fit = fit_line(&pts, 3, true, &FitOptions::default()).unwrap();
        for j in 0..=997 {
            let target = (j as f64 / 997.0) * fit.arc_length;
            let want = fit.arc_table.partition_point(|&a| a < target);
            assert_eq!(
                arc_partition_point(&fit.arc_table, target, j as f64 / 997.0),
                want
            );
        }
    }

    #[test]
    fn plane_fit_square() {
        let mut pts = Vec::new();
        for i in 0..5 {
            for j in 0..3 {
                pts.push(P3::new(0.01 * i as f64, 0.01 * j as f64, 0.1));
            }
        }
        let fit = fit_plane(&pts, false, &FitOptions::default()).unwrap();
        assert_relative_eq!(fit.area, 0.04 * 0.02, epsilon = 1e-12);
        assert_relative_eq!(fit.normal.z.abs(), 1.0, epsilon = 1e-12);
        assert_relative_eq!(fit.extents[0], 0.04, epsilon = 1e-12);
        assert!(fit.rms < 1e-12);
    }

    #[test]
    fn bad_inputs_are_typed() {
        let o = FitOptions::default();
        assert!(matches!(
            fit_line(&[P3::zeros()], 1, false, &o),
            Err(FitError::TooFewPoints { .. })
        ));
        let col: Vec<P3> = (0..5).map(|i| P3::new(0.01 * i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            fit_plane(&col, false, &o),
            Err(FitError::Collinear { .. })
        ));
        let dup = vec![
            P3::new(0.0, 0.0, 0.0),
            P3::new(0.01, 0.0, 0.0),
            P3::new(0.0, 0.0, 0.0),
        ];
        assert!(matches!(
            fit_point(&dup, &o),
            Err(FitError::DuplicatePoints {
                first: 0,
                second: 2,
                ..
            })
        ));
        let nan = vec![P3::new(f64::NAN, 0.0, 0.0)];
        assert!(matches!(
            fit_point(&nan, &o),
            Err(FitError::NonFinite { index: 0, .. })
        ));
        let mm: Vec<P3> = (0..5)
            .map(|i| P3::new(100.0 * i as f64, 0.0, 0.0))
            .collect();
        // a coordinate whose square overflows: a typed error, not a panic in the eigen sort
        let huge = vec![
            P3::new(1e305, 0.0, 0.0),
            P3::new(0.0, 0.01, 0.0),
            P3::new(0.0, 0.0, 0.01),
        ];
        for r in [
            fit_point(&huge, &o).map(|_| ()),
            fit_plane(&huge, false, &o).map(|_| ()),
        ] {
            assert!(
                matches!(r, Err(FitError::ImplausibleSize { extent_m, .. }) if extent_m == 1e305)
            );
        }
        assert!(matches!(
            fit_line(&mm, 1, false, &o),
            Err(FitError::ImplausibleSize { .. })
        ));
    }

    #[test]
    fn classify_point_line_plane() {
        let (c, o) = (ClassifyOptions::default(), FitOptions::default());
        let pt: Vec<P3> = (0..4)
            .map(|i| P3::new(0.001 * i as f64, 0.0005 * (i % 2) as f64, 0.0))
            .collect();
        assert_eq!(classify(&pt, false, &c, &o).unwrap().shape, Shape::Point);
        let ln: Vec<P3> = (0..10)
            .map(|i| P3::new(0.006 * i as f64, 0.0005 * (i % 2) as f64, 0.0))
            .collect();
        assert_eq!(classify(&ln, false, &c, &o).unwrap().shape, Shape::Line(1));
        let mut pl = Vec::new();
        for i in 0..6 {
            for j in 0..4 {
                pl.push(P3::new(0.01 * i as f64, 0.01 * j as f64, 0.0));
            }
        }
        assert_eq!(classify(&pl, false, &c, &o).unwrap().shape, Shape::Plane);
    }
}
