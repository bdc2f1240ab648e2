//! OpenSim 4.6's WrapEllipsoid: `WrapEllipsoid::wrapLine` for every quadrant and every wrap
//! method of a PathWrap (hybrid, midpoint, axial), with its helpers `calcTangentPoint`,
//! `CalcDistanceOnEllipsoid`, `findClosestPoint` and `closestPointToEllipse`.
//!
//! The algorithm (Peter Loan's, in the ellipsoid's frame, semi-axes along x, y, z):
//!
//! 1. **Normalise.** Every coordinate is multiplied by `factor = 3 / (a + b + c)` so that the
//!    numbers are near 1; the tolerances below are in these normalised units. The result's
//!    `factor` keeps it; `r1`, `r2`, `wrap_pts` and `wrap_path_length` are returned in metres,
//!    `c1` and `sv` stay normalised (as OpenSim leaves them).
//! 2. **Early outs.** [`Action::InsideRadius`] when p1 or p2 is inside the ellipsoid
//!    (`(x/a)^2 + (y/b)^2 + (z/c)^2 - 1 < -1e-4`); [`Action::NoWrap`] when the directions from
//!    the centre to p1 and p2 are within `cos = 1 - 1e-4` of each other, or when the line p1-p2
//!    misses the ellipsoid, or either of its two crossings lies outside the open segment. So an
//!    ellipsoid wraps only a segment that passes through it (always a mandatory wrap), whatever
//!    the quadrant.
//! 3. **Wrapping plane.** The plane through p1, p2 and a surface point `c1` that tells on which
//!    side the path goes. With r1, r2 the two crossings of the segment:
//!    * *Frans' technique*: for each axis i, `sv` is the point of the line r1-r2 where
//!      coordinate i is 0 and `c1` its closest point on the ellipse of the plane i = 0; the axis
//!      most parallel to p1-p2 (largest |direction_i|, `mu`) is the candidate;
//!    * *fan technique* (hybrid only): the unit vectors from 298 points of r1-r2 (`i/300`) to
//!      their closest surface points are summed; `c1` is the surface point closest to the chord's
//!      midpoint plus that mean direction;
//!    * **hybrid**: Frans when `mu > 0.9`, fan when `mu <= 0.7073`, the closest surface point
//!      of the linear blend of both in between (and `sv` blended likewise); a Frans `sv` within
//!      0.3 of the chord's ends (or beyond them) fades `mu` towards 0.7073 first;
//!    * **axial**: Frans always;
//!    * **midpoint**: `sv` the chord's midpoint, `c1` its closest surface point.
//!
//!    `r1` and `r2` start at `c1`, except with axial when Frans' `sv` lies outside the chord
//!    (they then start at the crossings). When the quadrant is constrained and `c1` lies on the
//!    wrong side, `c1` is mirrored across the plane of the quadrant's axis (and, when the fan
//!    weighed in, pulled back towards that plane by the fan's weight and projected onto the
//!    surface again). The plane's normal is `(p1 - p2) x (p1 - c1)`.
//! 4. **Tangent points** (`calcTangentPoint`): from its starting point, each of r1, r2 is moved
//!    by a damped Gauss-Newton (Levenberg-Marquardt-like) iteration on the unknowns
//!    (r, d) with residuals: r in the plane, r on the surface, and the tangent plane at r
//!    (`n . x + d = 0`, `n = 2 r / a^2`) through both r and the path point. At most 50 outer
//!    iterations, until the sum of squared residuals is below 1e-8 (normalised units); the step
//!    is scaled down by `1 - cos^100` of the angle at the path point and by 1/16, then extended
//!    by doubling while it keeps improving. A path point on the surface (`|e| < 1e-4`) is its own
//!    tangent point.
//! 5. **Surface path** (`CalcDistanceOnEllipsoid`): the arc of the plane's section from r1 to
//!    r2, sampled by rays from a point of the plane on the axis most normal to it, rotated in
//!    equal angle steps (one segment per mm of chord, at most 499); `wrap_path_length` is the
//!    length of that polyline (just the chord below 1 mm). With a constrained quadrant, when the
//!    first or last surface segment turns back towards its path point the path is redone the
//!    long way around (`far_side_wrap`). When that axis point lies outside the ellipsoid some
//!    rays can miss it: OpenSim then has NaN surface points and a NaN `wrap_path_length` (and
//!    path length), and so has this port (the OpenSim fixtures include such a case).
//!
//! The previous wrap only seeds `c1` (kept only when a closest-point iteration fails to
//! converge; `sv` is always recomputed) and the tangent points of an early out, rescaled by the
//! previous `factor` (OpenSim's `WrapResult` copy resets `factor` to NaN, so those are NaN
//! there): with OpenSim 4.6, wrapping with and without `resetPreviousWrap` gave identical paths.
use super::math::{dsign, equal_within_error, normalize_or_zero};
use super::{Action, Method, Quadrant, WrapResult};
use crate::geom::P3;
use nalgebra::{Matrix4, Vector4};

/// `ELLIPSOID_TINY`: the sum of squared residuals at which a tangent point has converged.
const ELLIPSOID_TINY: f64 = 0.00000001;
/// `MU_BLEND_MIN`: at or below this |direction| the hybrid method uses the fan only.
const MU_BLEND_MIN: f64 = 0.7073;
/// `MU_BLEND_MAX`: at or above this |direction| the hybrid method uses Frans' technique only.
const MU_BLEND_MAX: f64 = 0.9;
/// `NUM_FAN_SAMPLES`: the fan's sampling of the chord.
const NUM_FAN_SAMPLES: usize = 300;
/// `SV_BOUNDARY_BLEND`: the part of the chord at each end over which Frans' result fades out.
const SV_BOUNDARY_BLEND: f64 = 0.3;
/// `desiredSegLength` of `CalcDistanceOnEllipsoid` (m).
const SEGMENT_LENGTH: f64 = 0.001;
/// the most segments `CalcDistanceOnEllipsoid` makes
const MAX_SEGMENTS: usize = 499;

/// The ellipsoid: its dimensions (m) and its semi-axes in normalised units.
struct Ellipsoid {
    dims: [f64; 3],
    a: P3,
}

impl Ellipsoid {
    /// `WrapEllipsoid::findClosestPoint` (Eberly, Graphics Gems IV): writes into `out` the point
    /// of the surface closest to `p` and returns the distance. Near a coordinate plane (or for
    /// `special_axis`) it solves the 2-d problem of that plane's ellipse (the narrowest when
    /// `p` is near several); otherwise Newton's method on Eberly's polynomial, at most 64
    /// iterations until |f| < 1e-9. When that fails it returns -1 and leaves `out` unchanged,
    /// as OpenSim does.
    fn closest_point(&self, p: &P3, out: &mut P3, special_axis: Option<usize>) -> f64 {
        let a = &self.a;
        let axis = special_axis.or_else(|| {
            let mut best = None;
            let mut min_sum = f64::INFINITY;
            for i in 0..3 {
                if equal_within_error(0.0, p[i]) {
                    let sum: f64 = (0..3).filter(|&j| j != i).map(|j| self.dims[j]).sum();
                    if min_sum > sum {
                        best = Some(i);
                        min_sum = sum;
                    }
                }
            }
            best
        });
        match axis {
            Some(0) => {
                out.x = p.x;
                let (y, z, d) = closest_point_to_ellipse(a.y, a.z, p.y, p.z);
                out.y = y;
                out.z = z;
                return d;
            }
            Some(1) => {
                out.y = p.y;
                let (z, x, d) = closest_point_to_ellipse(a.z, a.x, p.z, p.x);
                out.z = z;
                out.x = x;
                return d;
            }
            Some(2) => {
                out.z = p.z;
                let (x, y, d) = closest_point_to_ellipse(a.x, a.y, p.x, p.y);
                out.x = x;
                out.y = y;
                return d;
            }
            _ => {}
        }
        let (a, b, c) = (a.x, a.y, a.z);
        let (u, v, w) = (p.x, p.y, p.z);
        let (a2, b2, c2) = (a * a, b * b, c * c);
        let (a2u2, b2v2, c2w2) = (a2 * (u * u), b2 * (v * v), c2 * (w * w));
        let mut t = if (u / a) * (u / a) + (v / b) * (v / b) + (w / c) * (w / c) < 1.0 {
            0.0
        } else {
            max3(a, b, c) * (u * u + v * v + w * w).sqrt()
        };
        for _ in 0..64 {
            let (pp, q, r) = (t + a2, t + b2, t + c2);
            let (pp2, q2, r2) = (pp * pp, q * q, r * r);
            let f = pp2 * q2 * r2 - a2u2 * q2 * r2 - b2v2 * pp2 * r2 - c2w2 * pp2 * q2;
            if f.abs() < 1e-09 {
                *out = P3::new(a2 * u / pp, b2 * v / q, c2 * w / r);
                let (dx, dy, dz) = (out.x - u, out.y - v, out.z - w);
                return (dx * dx + dy * dy + dz * dz).sqrt();
            }
            let (pq, pr, qr, pqr) = (pp * q, pp * r, q * r, pp * q * r);
            let fp = 2.0
                * (pqr * (qr + pr + pq)
                    - a2u2 * qr * (q + r)
                    - b2v2 * pr * (pp + r)
                    - c2w2 * pq * (pp + q));
            t -= f / fp;
        }
        -1.0
    }
}

/// OpenSim's running maximum (`max = a; if b > max ...`).
fn max3(a: f64, b: f64, c: f64) -> f64 {
    let mut m = a;
    if b > m {
        m = b;
    }
    if c > m {
        m = c;
    }
    m
}

/// `WrapEllipsoid::closestPointToEllipse` (Eberly): the point (x, y) of the ellipse
/// `(x/a)^2 + (y/b)^2 = 1` closest to (u, v) and the distance. Points within `ROUNDOFF_ERROR`
/// of an axis take closed forms; otherwise Newton's method, at most 64 iterations until
/// |f| < 1e-9 (the last iterate is used either way).
fn closest_point_to_ellipse(a: f64, b: f64, u: f64, v: f64) -> (f64, f64, f64) {
    let (a2, b2) = (a * a, b * b);
    let (a2u2, b2v2) = (a2 * (u * u), b2 * (v * v));
    let near_x = equal_within_error(0.0, u);
    let near_y = equal_within_error(0.0, v);
    if near_x && near_y {
        return if a < b {
            (if u < 0.0 { -a } else { a }, v, a)
        } else {
            (u, if v < 0.0 { -b } else { b }, b)
        };
    }
    if near_x {
        return if a >= b || v.abs() >= b - a2 / b {
            let y = if v >= 0.0 { b } else { -b };
            (u, y, (y - v).abs())
        } else {
            let y = b2 * v / (b2 - a2);
            let dy = y - v;
            let ydb = y / b;
            let x = a * (1.0 - ydb * ydb).abs().sqrt();
            (x, y, (x * x + dy * dy).sqrt())
        };
    }
    if near_y {
        return if b >= a || u.abs() >= a - b2 / a {
            let x = if u >= 0.0 { a } else { -a };
            (x, v, (x - u).abs())
        } else {
            let x = a2 * u / (a2 - b2);
            let dx = x - u;
            let xda = x / a;
            let y = b * (1.0 - xda * xda).abs().sqrt();
            (x, y, (dx * dx + y * y).sqrt())
        };
    }
    let mut t = if (u / a) * (u / a) + (v / b) * (v / b) < 1.0 {
        0.0
    } else {
        let max = if b > a { b } else { a };
        max * (u * u + v * v).sqrt()
    };
    let (mut p, mut q) = (0.0, 0.0);
    for _ in 0..64 {
        p = t + a2;
        let p2 = p * p;
        q = t + b2;
        let q2 = q * q;
        let f = p2 * q2 - a2u2 * q2 - b2v2 * p2;
        if f.abs() < 1e-09 {
            break;
        }
        let fp = 2.0 * (p * q * (p + q) - a2u2 * q - b2v2 * p);
        t -= f / fp;
    }
    let (x, y) = (a2 * u / p, b2 * v / q);
    let (dx, dy) = (x - u, y - v);
    (x, y, (dx * dx + dy * dy).sqrt())
}

/// The residuals of `calcTangentPoint` at the unknowns (r, d): r in the plane `vs . x + vs4 = 0`,
/// r on the surface, the tangent plane at r (`n . x + d = 0`, n = 2 r / a^2) through r and
/// through the path point p.
fn tangent_residuals(r: &P3, d: f64, p: &P3, a: &P3, vs: &P3, vs4: f64) -> Vector4<f64> {
    let a_sq = a.component_mul(a);
    let nr = P3::new(2.0 * r.x / a_sq.x, 2.0 * r.y / a_sq.y, 2.0 * r.z / a_sq.z);
    let mut on_surface = -1.0;
    for i in 0..3 {
        on_surface += (r[i] / a[i]) * (r[i] / a[i]);
    }
    Vector4::new(vs.dot(r) + vs4, on_surface, nr.dot(r) + d, nr.dot(p) + d)
}

/// The sum of squares of the residuals, in OpenSim's order.
fn sum_sq(e: &Vector4<f64>) -> f64 {
    e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]
}

/// The inverse of a 4x4 matrix by LU decomposition with partial pivoting (SimTK's
/// `Mat44::invert`, LAPACK's getrf/getri); NaN when singular.
fn invert4(m: &Matrix4<f64>) -> Matrix4<f64> {
    m.lu()
        .try_inverse()
        .unwrap_or_else(|| Matrix4::repeat(f64::NAN))
}

/// `WrapEllipsoid::calcTangentPoint` (normalised units, centre at the origin): moves `r1` so
/// that it stays in the plane (vs, vs4), on the surface, and the line from `p1` to it is
/// tangent to the ellipsoid. `p1e` is `p1`'s ellipsoid function (`sum (x/a)^2 - 1`); a `p1`
/// on the surface (|p1e| < 1e-4) is its own tangent point.
fn calc_tangent_point(p1e: f64, r1: &mut P3, p1: &P3, a: &P3, vs: &P3, vs4: f64) {
    if p1e.abs() < 0.0001 {
        *r1 = *p1;
        return;
    }
    let a_sq = a.component_mul(a);
    let nr1 = P3::new(
        2.0 * r1.x / a_sq.x,
        2.0 * r1.y / a_sq.y,
        2.0 * r1.z / a_sq.z,
    );
    let mut d1 = -nr1.dot(r1);
    let mut ee = tangent_residuals(r1, d1, p1, a, vs, vs4);
    let mut ssqo = sum_sq(&ee);
    let mut ssq = ssqo;
    let mut alpha = 0.01;
    let (p1m, _) = normalize_or_zero(p1);
    let mut nit = 0;
    while ssq > ELLIPSOID_TINY && nit < 50 {
        nit += 1;
        // d(residual j)/d(unknown i), unknowns (r1, d1)
        let mut dedth = Matrix4::<f64>::zeros();
        for i in 0..3 {
            dedth[(i, 0)] = vs[i];
            dedth[(i, 1)] = 2.0 * r1[i] / a_sq[i];
            dedth[(i, 2)] = 2.0 * (2.0 * r1[i]) / a_sq[i];
            dedth[(i, 3)] = 2.0 * p1[i] / a_sq[i];
        }
        dedth[(3, 2)] = 1.0;
        dedth[(3, 3)] = 1.0;
        // damp the step when p1 -> r1 points at the centre
        let (p1r1, _) = normalize_or_zero(&(p1 - *r1));
        let pcos = p1r1.dot(&p1m);
        let dd = if pcos > 0.1 {
            1.0 - pcos.powf(100.0)
        } else {
            1.0
        };
        let mut v = Vector4::<f64>::zeros();
        for i in 0..4 {
            for j in 0..4 {
                v[i] -= dedth[(i, j)] * ee[j];
            }
        }
        let mut dedth2 = Matrix4::<f64>::zeros();
        for i in 0..4 {
            for j in 0..4 {
                for k in 0..4 {
                    dedth2[(i, j)] += dedth[(i, k)] * dedth[(j, k)];
                }
            }
        }
        let diag: [f64; 4] = std::array::from_fn(|i| dedth2[(i, i)]);
        let mut vt = Vector4::<f64>::zeros();
        // raise the damping until a step does not worsen the residuals
        let mut nit2 = 0;
        while ssq >= ssqo && nit2 < 1000 {
            for (i, d) in diag.iter().enumerate() {
                dedth2[(i, i)] = d * (1.0 + alpha);
            }
            let inv = invert4(&dedth2);
            for i in 0..4 {
                vt[i] = 0.0;
                for j in 0..4 {
                    vt[i] += dd * inv[(i, j)] * v[j] / 16.0;
                }
            }
            *r1 += P3::new(vt[0], vt[1], vt[2]);
            d1 += vt[3];
            ee = tangent_residuals(r1, d1, p1, a, vs, vs4);
            ssqo = ssq;
            ssq = sum_sq(&ee);
            alpha *= 4.0;
            nit2 += 1;
        }
        alpha /= 8.0;
        // extend the step by doubling while it improves, then take back the last one
        let step = P3::new(vt[0], vt[1], vt[2]);
        let mut fakt = 0.5;
        nit2 = 0;
        while ssq <= ssqo && nit2 < 1000 {
            fakt *= 2.0;
            *r1 += step * fakt;
            d1 += vt[3] * fakt;
            ee = tangent_residuals(r1, d1, p1, a, vs, vs4);
            ssqo = ssq;
            ssq = sum_sq(&ee);
            nit2 += 1;
        }
        *r1 -= step * fakt;
        d1 -= vt[3] * fakt;
        ee = tangent_residuals(r1, d1, p1, a, vs, vs4);
        ssq = sum_sq(&ee);
        ssqo = ssq;
    }
}

/// `WrapEllipsoid::CalcDistanceOnEllipsoid` (normalised units): the surface points from `r1`
/// to `r2` along the section of the plane (vs, vs4) into `pts` and their polyline length into
/// `length` (normalised). `far_side_wrap` goes the long way around.
#[allow(clippy::too_many_arguments)]
fn calc_distance_on_ellipsoid(
    r1: &P3,
    r2: &P3,
    a: &P3,
    vs: &P3,
    vs4: f64,
    far_side_wrap: bool,
    factor: f64,
    pts: &mut Vec<P3>,
    length: &mut f64,
) {
    let len = (r1 - r2).norm() / factor;
    if len < SEGMENT_LENGTH {
        *pts = vec![*r1, *r2];
        *length = len * factor;
        return;
    }
    // `(int)` truncation; a NaN chord gives 0 segments (OpenSim: undefined, in practice <= 0)
    let n_segments = (len / SEGMENT_LENGTH) as usize;
    if n_segments == 0 {
        *length = len;
        return;
    }
    let n_segments = n_segments.min(MAX_SEGMENTS);
    // the plane's point on the coordinate axis most normal to it
    let mut imax = 0;
    for i in 1..3 {
        if vs[i].abs() > vs[imax].abs() {
            imax = i;
        }
    }
    let mut a0 = P3::zeros();
    a0[imax] = -vs4 / vs[imax];
    let (ar1, _) = normalize_or_zero(&(r1 - a0));
    let (ar2, _) = normalize_or_zero(&(r2 - a0));
    let phi0 = ar1.dot(&ar2).acos();
    let dphi = if far_side_wrap {
        -(2.0 * std::f64::consts::PI - phi0) / n_segments as f64
    } else {
        phi0 / n_segments as f64
    };
    let (vsz, _) = normalize_or_zero(&ar1.cross(&ar2));
    let vsy = vsz.cross(&ar1);
    let f2 = a0.component_div(a);
    let cc = f2.dot(&f2) - 1.0;
    pts.clear();
    pts.push(*r1);
    for i in 0..n_segments - 1 {
        let phi = (i + 1) as f64 * dphi;
        let r = ar1 * phi.cos() + vsy * phi.sin();
        let f1 = r.component_div(a);
        let aa = f1.dot(&f1);
        let bb = 2.0 * f1.dot(&f2);
        let mu3 = (-bb + (bb * bb - 4.0 * aa * cc).sqrt()) / (2.0 * aa);
        pts.push(a0 + mu3 * r);
    }
    pts.push(*r2);
    *length = pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
}

/// OpenSim's `WrapEllipsoid::wrapLine` for the segment p1 -> p2 in the ellipsoid's frame
/// (semi-axes `dimensions` along x, y, z, in m), with the PathWrap's `method` and `previous`
/// wrap: the outcome ([`Action::MandatoryWrap`], [`Action::NoWrap`] or
/// [`Action::InsideRadius`]), the result, and OpenSim's `aFlag` (true when wrapped). See the
/// module documentation for the algorithm.
pub fn wrap_line(
    dimensions: [f64; 3],
    quadrant: Quadrant,
    method: Method,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
) -> (Action, WrapResult, bool) {
    let (wrap_axis, wrap_sign) = quadrant.axis_and_sign();
    let factor = 3.0 / (dimensions[0] + dimensions[1] + dimensions[2]);
    // `single_wrap` is not used by the ellipsoid: the path's flag, carried by its previous wrap
    let mut res = WrapResult {
        factor,
        ..WrapResult::from_previous(previous)
    };
    let no_wrap = |mut res: WrapResult, action: Action| {
        res.wrap_path_length = 0.0;
        res.r1 /= res.factor;
        res.r2 /= res.factor;
        (action, res, false)
    };

    let ell = Ellipsoid {
        dims: dimensions,
        a: P3::from(dimensions) * factor,
    };
    let a = ell.a;
    let (p1, p2) = (p1 * factor, p2 * factor);
    let ellipsoid_fn = |p: &P3| {
        let mut e = -1.0;
        for i in 0..3 {
            e += (p[i] / a[i]) * (p[i] / a[i]);
        }
        e
    };
    let (p1e, p2e) = (ellipsoid_fn(&p1), ellipsoid_fn(&p2));
    if p1e < -0.0001 || p2e < -0.0001 {
        return no_wrap(res, Action::InsideRadius);
    }

    let p1p2 = p1 - p2;
    let (p1m, _) = normalize_or_zero(&p1);
    let (p2m, _) = normalize_or_zero(&p2);
    // angle between centre -> p1 and centre -> p2: -2 to 0
    let ppm = p1m.dot(&p2m) - 1.0;
    if ppm.abs() < 0.0001 {
        return no_wrap(res, Action::NoWrap);
    }

    // crossings of the line p1-p2 with the ellipsoid
    let f1 = p1p2.component_div(&a);
    let f2 = p2.component_div(&a);
    let aa = f1.dot(&f1);
    let bb = 2.0 * f1.dot(&f2);
    let cc = f2.dot(&f2) - 1.0;
    let disc = bb * bb - 4.0 * aa * cc;
    if disc < 0.0 {
        return no_wrap(res, Action::NoWrap);
    }
    let l1 = (-bb + disc.sqrt()) / (2.0 * aa);
    let l2 = (-bb - disc.sqrt()) / (2.0 * aa);
    let inside_segment = |l: f64| 0.0 < l && l < 1.0;
    if !inside_segment(l1) || !inside_segment(l2) {
        return no_wrap(res, Action::NoWrap);
    }
    res.r1 = p2 + l1 * p1p2;
    res.r2 = p2 + l2 * p1p2;

    // ==== the wrapping plane ====
    let r1r2 = res.r2 - res.r1;
    // (1) Frans' technique: per axis, the point of r1-r2 on the axis's coordinate plane and its
    // closest point on that plane's ellipse
    let (dir, _) = normalize_or_zero(&p1p2);
    let mut mu = dir.abs();
    let mut t = [0.0; 3];
    let mut t_sv = [P3::zeros(); 3];
    let mut t_c1 = [P3::zeros(); 3];
    for i in 0..3 {
        t[i] = -res.r1[i] / r1r2[i];
        t_sv[i] = res.r1 + t[i] * r1r2;
        ell.closest_point(&t_sv[i], &mut t_c1[i], Some(i));
    }
    // the most parallel major axis
    let mut best = 0;
    for i in 1..3 {
        if mu[i] > mu[best] {
            best = i;
        }
    }
    let mut fan_weight = f64::NEG_INFINITY;
    match method {
        Method::Hybrid | Method::Axial => {
            if method == Method::Hybrid && mu[best] > MU_BLEND_MIN {
                // fade out a Frans sv near the ends of (or beyond) the chord
                let tb = t[best];
                // two comparisons, so that a NaN t keeps s = 1 as in OpenSim
                #[allow(clippy::manual_range_contains)]
                let s = if tb < 0.0 || tb > 1.0 {
                    0.0
                } else if tb < SV_BOUNDARY_BLEND {
                    tb / SV_BOUNDARY_BLEND
                } else if tb > 1.0 - SV_BOUNDARY_BLEND {
                    (1.0 - tb) / SV_BOUNDARY_BLEND
                } else {
                    1.0
                };
                if s < 1.0 {
                    mu[best] = MU_BLEND_MIN + s * (mu[best] - MU_BLEND_MIN);
                }
            }
            if method == Method::Axial || mu[best] > MU_BLEND_MIN {
                res.c1 = t_c1[best];
                res.sv = t_sv[best];
            }
            if method == Method::Hybrid && mu[best] < MU_BLEND_MAX {
                // (2) the fan: the mean direction from the chord to the surface
                let mid = res.r1 + 0.5 * r1r2;
                t_sv[2] = mid;
                let mut v_sum = P3::zeros();
                for i in 1..NUM_FAN_SAMPLES - 1 {
                    let tt = i as f64 / NUM_FAN_SAMPLES as f64;
                    t_sv[0] = res.r1 + tt * r1r2;
                    ell.closest_point(&t_sv[0], &mut t_c1[0], None);
                    let (v, _) = normalize_or_zero(&(t_c1[0] - t_sv[0]));
                    v_sum += v;
                }
                let (v_sum, _) = normalize_or_zero(&v_sum);
                t_c1[0] = mid + v_sum;
                if mu[best] <= MU_BLEND_MIN {
                    ell.closest_point(&t_c1[0], &mut res.c1, None);
                    res.sv = mid;
                    fan_weight = 1.0;
                } else {
                    let tt = (mu[best] - MU_BLEND_MIN) / (MU_BLEND_MAX - MU_BLEND_MIN);
                    let one_minus_t = 1.0 - tt;
                    let fan_c1 = t_c1[0];
                    ell.closest_point(&fan_c1, &mut t_c1[1], None);
                    t_c1[2] = tt * res.c1 + one_minus_t * t_c1[1];
                    res.sv = tt * res.sv + one_minus_t * mid;
                    ell.closest_point(&t_c1[2], &mut res.c1, None);
                    fan_weight = one_minus_t;
                }
            }
        }
        Method::Midpoint => {
            res.sv = res.r1 + 0.5 * (res.r2 - res.r1);
            ell.closest_point(&res.sv, &mut res.c1, None);
        }
    }

    // start the tangent points at c1 (axial: only when Frans' sv lies within the chord) so that
    // they stay on c1's side
    let use_c1 = method != Method::Axial || (t[best] > 0.0 && t[best] < 1.0);
    if use_c1 {
        res.r1 = res.c1;
        res.r2 = res.c1;
    }

    // a constrained quadrant: bring c1 to the active side
    if wrap_sign != 0 {
        let dist = res.c1[wrap_axis];
        if dsign(dist) != wrap_sign {
            let orig_c1 = res.c1;
            res.c1[wrap_axis] = -res.c1[wrap_axis];
            res.r1 = res.c1;
            res.r2 = res.c1;
            // never true (-inf - -inf is NaN), as in OpenSim
            if equal_within_error(fan_weight, f64::NEG_INFINITY) {
                fan_weight = 1.0 - (mu[best] - MU_BLEND_MIN) / (MU_BLEND_MAX - MU_BLEND_MIN);
            }
            if fan_weight > 1.0 {
                fan_weight = 1.0;
            }
            if fan_weight > 0.0 {
                let bisection = (orig_c1[wrap_axis] + res.c1[wrap_axis]) / 2.0;
                res.c1[wrap_axis] += fan_weight * (bisection - res.c1[wrap_axis]);
                let tc1 = res.c1;
                ell.closest_point(&tc1, &mut res.c1, None);
            }
        }
    }

    // the plane through p1, p2 and c1
    let (vs, _) = normalize_or_zero(&p1p2.cross(&(p1 - res.c1)));
    let vs4 = -vs.dot(&res.c1);

    // the tangent points, from c1 towards p1 and p2
    calc_tangent_point(p1e, &mut res.r1, &p1, &a, &vs, vs4);
    calc_tangent_point(p2e, &mut res.r2, &p2, &a, &vs, vs4);

    // the surface path from r1 to r2 (redone the long way around for a wrong-way constrained
    // wrap)
    let mut far_side_wrap = false;
    loop {
        calc_distance_on_ellipsoid(
            &res.r1,
            &res.r2,
            &a,
            &vs,
            vs4,
            far_side_wrap,
            factor,
            &mut res.wrap_pts,
            &mut res.wrap_path_length,
        );
        let n = res.wrap_pts.len();
        if wrap_sign == 0 || n <= 2 || far_side_wrap {
            break;
        }
        let (r1p1, _) = normalize_or_zero(&(p1 - res.r1));
        let (r1w1, _) = normalize_or_zero(&(res.wrap_pts[1] - res.r1));
        let (r2p2, _) = normalize_or_zero(&(p2 - res.r2));
        let (r2w2, _) = normalize_or_zero(&(res.wrap_pts[n - 2] - res.r2));
        if r1p1.dot(&r1w1) > 0.0 || r2p2.dot(&r2w2) > 0.0 {
            far_side_wrap = true;
        } else {
            break;
        }
    }

    // back to metres (c1 and sv stay normalised, as in OpenSim)
    res.wrap_path_length /= factor;
    for w in res.wrap_pts.iter_mut() {
        *w *= 1.0 / factor;
    }
    res.r1 /= factor;
    res.r2 /= factor;
    (Action::MandatoryWrap, res, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The total length p1 -> r1 -> surface -> r2 -> p2.
    fn total(p1: &P3, p2: &P3, res: &WrapResult) -> f64 {
        (p1 - res.r1).norm() + res.wrap_path_length + (res.r2 - p2).norm()
    }

    /// The shortest path over a sphere of radius r centred at the origin (a great circle).
    fn sphere_length(p1: &P3, p2: &P3, r: f64) -> f64 {
        let (d1, d2) = (p1.norm(), p2.norm());
        let angle = (p1.dot(p2) / (d1 * d2)).acos() - (r / d1).acos() - (r / d2).acos();
        (d1 * d1 - r * r).sqrt() + (d2 * d2 - r * r).sqrt() + r * angle
    }

    #[test]
    fn equal_semi_axes_wrap_a_great_circle() {
        let r = 0.04;
        let cases = [
            (P3::new(-0.1, 0.01, 0.0), P3::new(0.1, 0.015, 0.0)),
            (P3::new(-0.08, -0.02, 0.03), P3::new(0.07, 0.01, -0.02)),
            (P3::new(0.01, -0.12, 0.02), P3::new(-0.02, 0.09, 0.035)),
        ];
        for method in [Method::Hybrid, Method::Midpoint, Method::Axial] {
            for (p1, p2) in &cases {
                let (action, res, flag) = wrap_line(
                    [r, r, r],
                    Quadrant::All,
                    method,
                    p1,
                    p2,
                    &WrapResult::reset(),
                );
                assert_eq!(action, Action::MandatoryWrap);
                assert!(flag);
                // tangent points on the sphere, lines tangent at them
                for (rt, p) in [(res.r1, p1), (res.r2, p2)] {
                    assert!(
                        (rt.norm() - r).abs() < 1e-6,
                        "{method:?}: |r| = {}",
                        rt.norm()
                    );
                    // OpenSim stops at a sum of squared residuals of 1e-8 (normalised)
                    let cos = rt.normalize().dot(&(p - rt).normalize());
                    assert!(cos.abs() < 1e-4, "{method:?}: cos = {cos}");
                }
                let exact = sphere_length(p1, p2, r);
                let got = total(p1, p2, &res);
                assert!(
                    (got - exact).abs() < 1e-5 && got <= exact + 1e-9,
                    "{method:?}: {got} vs {exact}"
                );
                // the surface points lie on the sphere, in the plane of p1, p2 and the centre
                let n = p1.cross(p2).normalize();
                let inner = &res.wrap_pts[1..res.wrap_pts.len() - 1];
                assert!(inner.len() > 5, "{method:?} {p1:?} {p2:?}: {res:?}");
                for w in inner {
                    assert!((w.norm() - r).abs() < 1e-12);
                    assert!(w.dot(&n).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn symmetric_path_has_symmetric_tangent_points() {
        // a path symmetric about the y-z plane over an ellipsoid: mirrored tangent points
        let dims = [0.05, 0.03, 0.02];
        let (p1, p2) = (P3::new(-0.09, 0.01, 0.004), P3::new(0.09, 0.01, 0.004));
        for method in [Method::Hybrid, Method::Midpoint, Method::Axial] {
            let (action, res, _) =
                wrap_line(dims, Quadrant::All, method, &p1, &p2, &WrapResult::reset());
            assert_eq!(action, Action::MandatoryWrap);
            assert!((res.r1.x + res.r2.x).abs() < 1e-6, "{method:?}: {res:?}");
            assert!((res.r1.y - res.r2.y).abs() < 1e-6);
            assert!((res.r1.z - res.r2.z).abs() < 1e-6);
            // the path goes over the +y side (the side the segment passes)
            assert!(res.wrap_pts.iter().all(|w| w.y > 0.0));
            assert!(total(&p1, &p2, &res) > 0.18);
        }
    }

    #[test]
    fn early_outs() {
        let dims = [0.05, 0.03, 0.02];
        let reset = WrapResult::reset();
        let wrap =
            |p1: P3, p2: P3| wrap_line(dims, Quadrant::All, Method::Hybrid, &p1, &p2, &reset);
        // an end point inside
        let (action, res, flag) = wrap(P3::new(0.0, 0.0, 0.01), P3::new(0.1, 0.0, 0.0));
        assert_eq!((action, flag), (Action::InsideRadius, false));
        assert_eq!(res.wrap_path_length, 0.0);
        // a segment that passes by
        let (action, _, flag) = wrap(P3::new(-0.1, 0.05, 0.0), P3::new(0.1, 0.05, 0.0));
        assert_eq!((action, flag), (Action::NoWrap, false));
        // a segment that stops short of the ellipsoid
        let (action, _, _) = wrap(P3::new(-0.2, 0.0, 0.001), P3::new(-0.08, 0.0, 0.001));
        assert_eq!(action, Action::NoWrap);
    }

    #[test]
    fn constrained_quadrant_goes_around_the_active_side() {
        // the segment passes on the +y side; constrained to -y it must go around below
        let dims = [0.05, 0.03, 0.02];
        let (p1, p2) = (P3::new(-0.09, 0.01, 0.0), P3::new(0.09, 0.012, 0.0));
        for method in [Method::Hybrid, Method::Midpoint, Method::Axial] {
            let (_, free, _) =
                wrap_line(dims, Quadrant::All, method, &p1, &p2, &WrapResult::reset());
            let (action, neg, _) =
                wrap_line(dims, Quadrant::NegY, method, &p1, &p2, &WrapResult::reset());
            assert_eq!(action, Action::MandatoryWrap);
            assert!(free.wrap_pts.iter().all(|w| w.y > -1e-9));
            assert!(neg.wrap_pts[1..neg.wrap_pts.len() - 1]
                .iter()
                .all(|w| w.y < 0.0));
            assert!(total(&p1, &p2, &neg) > total(&p1, &p2, &free));
        }
    }

    #[test]
    fn closest_point_lies_on_the_surface() {
        let dims = [0.05, 0.03, 0.02];
        let factor = 3.0 / 0.1;
        let ell = Ellipsoid {
            dims,
            a: P3::from(dims) * factor,
        };
        for p in [
            P3::new(2.0, 1.0, 0.5),
            P3::new(0.2, -0.1, 0.05),
            P3::new(0.0, 0.3, 0.1),
            P3::new(-1.0, 0.0, 0.0),
        ] {
            let mut c = P3::zeros();
            let d = ell.closest_point(&p, &mut c, None);
            let e = (c.x / ell.a.x).powi(2) + (c.y / ell.a.y).powi(2) + (c.z / ell.a.z).powi(2);
            assert!((e - 1.0).abs() < 1e-6, "{p:?}: {c:?}");
            assert!((d - (c - p).norm()).abs() < 1e-12);
            // the offset is along the surface normal
            let n = c.component_div(&ell.a.component_mul(&ell.a));
            assert!((c - p).cross(&n).norm() < 1e-6 * n.norm().max(1.0));
        }
    }
}
