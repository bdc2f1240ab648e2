//! The helpers of OpenSim's WrapMath that the wrap objects share.

use crate::geom::P3;

// ---------------------------------------------------------------------------------------------
// WrapMath helpers used by WrapCylinder and WrapSphere (cylinder.rs, sphere.rs)
// ---------------------------------------------------------------------------------------------

/// OpenSim's `LINE_EPSILON` (WrapMath.cpp): the tolerance of [`intersect_line_seg_plane`].
pub(crate) const LINE_EPSILON: f64 = 0.00001;

/// OpenSim's `ROUNDOFF_ERROR` (SimmMacros.h): below it a squared cross product is "parallel".
pub(crate) const ROUNDOFF_ERROR: f64 = 0.0000000000002;

/// OpenSim's `DSIGN` (SimmMacros.h): +1 for `a >= 0`, else -1 (so -1 for NaN).
pub(crate) fn dsign(a: f64) -> i32 {
    if a >= 0.0 {
        1
    } else {
        -1
    }
}

/// `WrapMath::NormalizeOrZero`: the unit vector of `v` and its norm; the zero vector when the
/// norm is below machine epsilon (or NaN).
pub(crate) fn normalize_or_zero(v: &P3) -> (P3, f64) {
    let mag = v.norm();
    if mag >= f64::EPSILON {
        (v * (1.0 / mag), mag)
    } else {
        (P3::zeros(), mag)
    }
}

/// SimTK's `UnitVec3(v)`: `v / |v|` without a zero check (NaN for the zero vector).
pub(crate) fn unit_vec(v: &P3) -> P3 {
    v / v.norm()
}

/// `WrapMath::CalcDistanceSquaredPointToLine`: squared distance of `point` to the line through
/// `line_pt` along `line` (any length).
pub(crate) fn distance_squared_point_to_line(point: &P3, line_pt: &P3, line: &P3) -> f64 {
    let to_line = line_pt - point;
    let n = line / line.norm();
    (to_line - to_line.dot(&n) * n).norm_squared()
}

/// `WrapMath::GetClosestPointOnLineToPoint`: the point of the line through `line_pt` along
/// `line` (any length, not necessarily unit) closest to `pt`, and its parameter `t` in units of
/// `line` (closest = line_pt + t * line). A zero `line` gives `line_pt` and t = NaN or 0.
pub(crate) fn closest_point_on_line(pt: &P3, line_pt: &P3, line: &P3) -> (P3, f64) {
    let (v1, mag) = normalize_or_zero(&(pt - line_pt));
    let (v2, mag2) = normalize_or_zero(line);
    let t = v1.dot(&v2) * mag;
    (line_pt + t * v2, t / mag2)
}

/// The closest points of two lines ([`intersect_lines`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LineLineClosest {
    /// point on the first line closest to the second
    pub on_first: P3,
    /// its parameter along the first line (0 at p1, 1 at p2)
    pub s: f64,
    /// point on the second line closest to the first
    pub on_second: P3,
    /// its parameter along the second line (0 at p3, 1 at p4)
    pub t: f64,
}

/// `WrapMath::IntersectLines`: the mutually closest points of the line p1 -> p2 and the line
/// p3 -> p4, or None when the lines are parallel (squared sine of their angle within
/// [`ROUNDOFF_ERROR`] of 0; OpenSim then sets s = t = NaN and leaves the points unset).
pub(crate) fn intersect_lines(p1: &P3, p2: &P3, p3: &P3, p4: &P3) -> Option<LineLineClosest> {
    let (vec1, mag1) = normalize_or_zero(&(p2 - p1));
    let (vec2, mag2) = normalize_or_zero(&(p4 - p3));
    let cross = vec1.cross(&vec2);
    let denom = cross.norm_squared();
    if denom.abs() <= ROUNDOFF_ERROR {
        return None;
    }
    // det[a; b; c] of three rows = a . (b x c)
    let d31 = p3 - p1;
    let t = d31.dot(&vec1.cross(&cross)) / denom;
    let s = d31.dot(&vec2.cross(&cross)) / denom;
    Some(LineLineClosest {
        on_first: p1 + s * vec1,
        s: s / mag1,
        on_second: p3 + t * vec2,
        t: t / mag2,
    })
}

/// `WrapMath::IntersectLineSegPlane`: where the segment pt1 -> pt2 crosses the plane
/// `normal . x + d = 0`, or None when it is parallel to it (|direction . normal| below
/// [`LINE_EPSILON`]) or the crossing lies beyond the segment by more than LINE_EPSILON (in
/// segment parameter).
pub(crate) fn intersect_line_seg_plane(pt1: &P3, pt2: &P3, normal: &P3, d: f64) -> Option<P3> {
    let vec = pt2 - pt1;
    let dotprod = vec.dot(normal);
    if dotprod.abs() < LINE_EPSILON {
        return None;
    }
    let t = (-d - normal.dot(pt1)) / dotprod;
    // written as two comparisons so that a NaN `t` passes, as in OpenSim
    #[allow(clippy::manual_range_contains)]
    if t < -LINE_EPSILON || t > 1.0 + LINE_EPSILON {
        return None;
    }
    Some(pt1 + t * vec)
}

// ---------------------------------------------------------------------------------------------
// SimmMacros helpers used by WrapEllipsoid and WrapTorus (ellipsoid.rs, torus.rs); they share
// `ROUNDOFF_ERROR`, `dsign` and `normalize_or_zero` above
// ---------------------------------------------------------------------------------------------

/// OpenSim's `EQUAL_WITHIN_ERROR(a, b)` (SimmMacros.h): `|a - b| <= ROUNDOFF_ERROR` (false when
/// the difference is NaN, e.g. for two equal infinities).
pub(crate) fn equal_within_error(a: f64, b: f64) -> bool {
    (a - b).abs() <= ROUNDOFF_ERROR
}
