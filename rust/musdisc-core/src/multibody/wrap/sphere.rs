//! OpenSim 4.6's `WrapSphere::wrapLine` (every quadrant), in the sphere's frame (centred at the
//! origin, radius `r`).
//!
//! The algorithm, as OpenSim computes it:
//!
//! 1. **Inside.** If |p1| < r or |p2| < r: `InsideRadius` (with `aFlag` true).
//! 2. **Intersection.** The segment must cross the sphere: the line p2 + l (p1 - p2) meets it at
//!    two parameters l1 >= l2 and both must lie strictly inside (0, 1); otherwise `NoWrap`. This
//!    holds for every quadrant: a constrained sphere never wraps a segment that misses it.
//! 3. **Through the centre.** If the segment passes within a relative 1e-5 of the centre
//!    (|unit(p1 - p2) x unit(p2)| < 1e-5) the wrap plane is undefined and OpenSim keeps the
//!    previous wrap's tangent points, `previous.r1 * previous.factor`: NaN from a reset or
//!    stored PathWrap (whose `factor` is always NaN). NaN vectors normalise to zero, so
//!    `wrap_path_length` is r pi / 2, but the tangent lengths and so the length change are NaN
//!    and GeometryPath rejects the wrap (the path stays straight).
//! 4. **Candidates.** In the plane through the centre, p1 and p2 (normal n), each point p has
//!    two tangent points at distance sqrt(|p|^2 - r^2) from p, at the angle asin(r / |p|) on
//!    either side of the direction y = -p/|p| to the centre: `a` on the side of `-(n x y)`,
//!    `b` on the side of `n x y`.
//! 5. **Choice.** The pair (one candidate of each point) with the most aligned radial
//!    directions (the shortest arc). Constrained (quadrant axis `k`, sign `s`, a point is on the
//!    active side when `DSIGN(x[k]) == s`, `DSIGN(0) = +1`):
//!    * if p1 or p2 is on the active side: with mm = p1 + t u the point of the line nearest the
//!      centre (u = unit(p1 - p2), t = -p1 . u) and tt = -t, a `MandatoryWrap` when |mm| < r and
//!      0 < tt < 1 (OpenSim compares the *distance* tt, in metres, with 1); otherwise `Wrapped`
//!      when p1 and p2 lie on different sides and mm is not on the active side; else `NoWrap`;
//!    * unless both points are on the active side, each tangent point is re-chosen as the
//!      candidate more aligned with `unit(-p1 - p2)` (towards the sphere), and the pair is
//!      swapped for the other candidates when `(r1 - p1) + (r2 - p2)` points against the
//!      quadrant's axis; the wrap is on the far side when
//!      `(r1 + r2) . ((r1 - p1) + (r2 - p2)) < 0`.
//! 6. **Path.** angle = acos(unit(r1) . unit(r2)); on the far side `angle = -(2 pi - angle)`, so
//!    OpenSim's `wrap_path_length = r * angle` is *negative* there (and the path length is
//!    |p1 - r1| + r angle + |r2 - p2|, shorter than the tangents). The surface points are r1,
//!    `n - 2` points r1 rotated about `unit(r1 x r2)` by `-angle (i + 1) / (n - 1)` *degrees
//!    converted to radians a second time* (OpenSim multiplies the radian angle by pi / 180, so
//!    they stay next to r1), and r2, with n = max(1, trunc(wrap_path_length / 2 mm)); for
//!    n < 3 just r1 and r2.
//!
//! The previous wrap enters only in step 3.

use super::math::{closest_point_on_line, dsign, normalize_or_zero};
use super::{Action, Quadrant, WrapResult};
use crate::geom::P3;
use nalgebra::{Rotation3, Unit};
use std::f64::consts::PI;

/// Length of one sampled wrap segment on the surface (m).
const WRAP_SEGMENT_LENGTH: f64 = 0.002;
/// Below this |unit(p1 - p2) x unit(p2)| the segment passes through the centre.
const THROUGH_CENTRE: f64 = 0.00001;

fn unit_or_zero(v: &P3) -> P3 {
    normalize_or_zero(v).0
}

/// The two tangent points from `p` to the sphere of radius `r` in the plane of normal `n`
/// through the centre.
fn candidates(p: &P3, n: &P3, r: f64) -> (P3, P3) {
    let y = unit_or_zero(&(-p));
    let z = n.cross(&y);
    let dist = p.norm();
    let half_angle = (r / dist).asin();
    let (s, c) = half_angle.sin_cos();
    let reach = dist * c;
    (p + reach * (c * y - s * z), p + reach * (c * y + s * z))
}

/// OpenSim's `WrapSphere::wrapLine` in the sphere's frame: the action, the result (r1, r2,
/// wrap points and `wrap_path_length`) and `aFlag` (true when the result holds tangent points).
/// `previous` is the PathWrap's previous result ([`WrapResult::reset`] for none).
pub fn wrap_line(
    radius: f64,
    quadrant: Quadrant,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
) -> (Action, WrapResult, bool) {
    let mut res = WrapResult {
        // as OpenSim's fresh WrapResult (the sphere does not read `singleWrap`)
        wrap_path_length: f64::NAN,
        single_wrap: false,
        ..WrapResult::from_previous(previous)
    };

    // 1. a path point inside the sphere
    if p1.norm() < radius || p2.norm() < radius {
        return (Action::InsideRadius, res, true);
    }

    // 2. both crossings of the line p2 + l (p1 - p2) with the sphere within the segment
    let ri = p1 - p2;
    let mp = -p2;
    let a = ri.dot(&ri);
    let b = -2.0 * mp.dot(&ri);
    let c = mp.dot(&mp) - radius * radius;
    let disc = b * b - 4.0 * a * c;
    let no_wrap = |mut res: WrapResult| {
        res.wrap_path_length = 0.0;
        (Action::NoWrap, res, false)
    };
    if disc < 0.0 {
        return no_wrap(res);
    }
    let l1 = (-b + disc.sqrt()) / (2.0 * a);
    let l2 = (-b - disc.sqrt()) / (2.0 * a);
    let inside = |l: f64| 0.0 < l && l < 1.0;
    if !inside(l1) || !inside(l2) || l1 < l2 {
        return no_wrap(res);
    }

    let u = unit_or_zero(&ri);
    let normal = u.cross(&unit_or_zero(p2));
    let mut action = Action::Wrapped;
    let mut far_side_wrap = false;

    // 3. through the centre: keep the previous tangent points (a NaN normal does not count)
    let through_centre = normal.norm() < THROUGH_CENTRE;
    if !through_centre {
        // 4. tangent point candidates
        let n = unit_or_zero(&normal);
        let (r1a, r1b) = candidates(p1, &n, radius);
        let (r2a, r2b) = candidates(p2, &n, radius);
        let (r1am, r1bm) = (unit_or_zero(&r1a), unit_or_zero(&r1b));
        let (r2am, r2bm) = (unit_or_zero(&r2a), unit_or_zero(&r2b));

        // 5. the shortest arc
        let (j1, j2, j3, j4) = (
            r1am.dot(&r2am),
            r1am.dot(&r2bm),
            r1bm.dot(&r2am),
            r1bm.dot(&r2bm),
        );
        let (mut r1, mut r2) = if j1 > j2 && j1 > j3 && j1 > j4 {
            (r1a, r2a)
        } else if j2 > j3 && j2 > j4 {
            (r1a, r2b)
        } else if j3 > j4 {
            (r1b, r2a)
        } else {
            (r1b, r2b)
        };

        let (wrap_axis, wrap_sign) = quadrant.axis_and_sign();
        if wrap_sign != 0 {
            let side = |v: &P3| dsign(v[wrap_axis]);
            let active = |v: &P3| side(v) == wrap_sign;
            if active(p1) || active(p2) {
                let (mm, t) = closest_point_on_line(&P3::zeros(), p1, &u);
                let tt = -t; // u points from p2 to p1; tt is a distance (m), compared with 1
                if mm.norm_squared() < radius * radius && tt > 0.0 && tt < 1.0 {
                    action = Action::MandatoryWrap;
                } else if side(p1) != side(p2) && !active(&mm) {
                    action = Action::Wrapped;
                } else {
                    return (Action::NoWrap, res, true);
                }
            }
            if !active(p1) || !active(p2) {
                let mut axis = P3::zeros();
                axis[wrap_axis] = f64::from(wrap_sign);
                // the candidates facing the sphere (first) and the others
                let towards = unit_or_zero(&(-p1 - p2));
                let facing = |a: P3, am: &P3, b: P3, bm: &P3| {
                    if am.dot(&towards) > bm.dot(&towards) {
                        (a, b)
                    } else {
                        (b, a)
                    }
                };
                let (o1, o2);
                (r1, o1) = facing(r1a, &r1am, r1b, &r1bm);
                (r2, o2) = facing(r2a, &r2am, r2b, &r2bm);
                // flip to the quadrant's side
                if unit_or_zero(&((r1 - p1) + (r2 - p2))).dot(&axis) < 0.0 {
                    (r1, r2) = (o1, o2);
                }
                let sum_musc = (r1 - p1) + (r2 - p2);
                far_side_wrap = (r1 + r2).dot(&sum_musc) < 0.0;
            }
        }
        res.r1 = r1;
        res.r2 = r2;
    }

    // 6. the arc, its (signed) length and the surface points
    let (r1n, r2n) = (unit_or_zero(&res.r1), unit_or_zero(&res.r2));
    let mut angle = r1n.dot(&r2n).acos();
    if far_side_wrap {
        angle = -(2.0 * PI - angle);
    }
    res.wrap_path_length = radius * angle;
    let axis = Unit::new_normalize(unit_or_zero(&r1n.cross(&r2n)));
    // C's (int) truncation; negative and NaN lengths count as fewer than one segment
    let n = ((res.wrap_path_length / WRAP_SEGMENT_LENGTH) as i64).max(1);
    res.wrap_pts.push(res.r1);
    for i in 0..(n - 2).max(0) {
        // OpenSim converts the radian angle "from degrees" once more
        let step = angle * (i + 1) as f64 / (n - 1) as f64 * (PI / 180.0);
        res.wrap_pts
            .push(Rotation3::from_axis_angle(&axis, step).inverse() * res.r1);
    }
    res.wrap_pts.push(res.r2);
    (action, res, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(p1: &P3, p2: &P3, w: &WrapResult) -> f64 {
        (w.r1 - p1).norm() + w.wrap_path_length + (p2 - w.r2).norm()
    }

    #[test]
    fn great_circle_wrap_has_the_closed_form() {
        // P = (-d, e, 0), S = (d, e, 0), then the whole picture rotated: tangent points on the
        // great circle z = 0 (rotated), the arc between the upper tangent points
        let (r, d, e) = (0.05, 0.2, 0.01);
        let rot = Rotation3::from_euler_angles(0.3, -1.1, 2.0);
        let (p1, p2) = (rot * P3::new(-d, e, 0.0), rot * P3::new(d, e, 0.0));
        let (act, w, flag) = wrap_line(r, Quadrant::All, &p1, &p2, &WrapResult::reset());
        assert_eq!((act, flag), (Action::Wrapped, true));
        let up = e.atan2(-d) - (r / d.hypot(e)).acos();
        let t1 = rot * P3::new(r * up.cos(), r * up.sin(), 0.0);
        let t2 = rot * P3::new(-r * up.cos(), r * up.sin(), 0.0);
        assert!((w.r1 - t1).norm() < 1e-15 && (w.r2 - t2).norm() < 1e-15);
        let arc = r * (2.0 * up - PI);
        assert!((w.wrap_path_length - arc).abs() < 1e-15);
        let lt = (d * d + e * e - r * r).sqrt();
        assert!((total(&p1, &p2, &w) - (2.0 * lt + arc)).abs() < 1e-15);
        // r1, the intermediate points (OpenSim's: within a degree-sized fraction of r1), r2
        let n = (arc / WRAP_SEGMENT_LENGTH) as usize;
        assert_eq!(w.wrap_pts.len(), n);
        assert_eq!((w.wrap_pts[0], w.wrap_pts[n - 1]), (w.r1, w.r2));
        let a1 = (w.wrap_pts[1].normalize().dot(&w.r1.normalize())).acos();
        let expected = arc / r / (n - 1) as f64 * PI / 180.0;
        assert!((a1 - expected).abs() < 1e-9 && (w.wrap_pts[1].norm() - r).abs() < 1e-15);
    }

    #[test]
    fn misses_inside_and_through_the_centre() {
        let prev = WrapResult::reset();
        let w = |p1: P3, p2: P3| wrap_line(1.0, Quadrant::All, &p1, &p2, &prev);
        assert_eq!(
            w(P3::new(-3.0, 1.5, 0.1), P3::new(3.0, 1.5, 0.1)).0,
            Action::NoWrap
        );
        // the segment stops short of the sphere
        assert_eq!(
            w(P3::new(-3.0, 0.1, 0.0), P3::new(-1.5, 0.1, 0.0)).0,
            Action::NoWrap
        );
        assert_eq!(
            w(P3::new(0.5, 0.0, 0.1), P3::new(3.0, 0.0, 0.1)).0,
            Action::InsideRadius
        );
        // through the centre: the previous (reset) wrap's NaN tangent points, which normalise
        // to zero, hence a quarter circle between them; the total length is NaN
        let (p1, p2) = (P3::new(-2.0, 1.0, 0.5), P3::new(4.0, -2.0, -1.0));
        let (act, res, _) = w(p1, p2);
        assert_eq!(act, Action::Wrapped);
        assert!(res.r1.x.is_nan() && total(&p1, &p2, &res).is_nan());
        assert_eq!(res.wrap_path_length, 0.5 * PI);
    }

    #[test]
    fn a_constrained_quadrant_takes_the_other_side() {
        // across the sphere just above its centre, constrained to -y: under the sphere
        let (r, d, e) = (1.0, 3.0, 0.3);
        let (p1, p2) = (P3::new(-d, e, 0.2), P3::new(d, e, -0.1));
        let prev = WrapResult::reset();
        let (act, w, _) = wrap_line(r, Quadrant::NegY, &p1, &p2, &prev);
        assert_eq!(act, Action::Wrapped);
        assert!(w.r1.y < 0.0 && w.r2.y < 0.0);
        let angle = w.r1.normalize().dot(&w.r2.normalize()).acos();
        assert!((w.wrap_path_length - r * angle).abs() < 1e-14);
        // +y, both ends on the active side: mandatory only while p1 is less than 1 m (sic) from
        // the line's point nearest the centre
        let (act, _, _) = wrap_line(r, Quadrant::PosY, &p1, &p2, &prev);
        assert_eq!(act, Action::NoWrap);
        let (q1, q2, rq) = (0.1 * p1, 0.1 * p2, 0.1 * r);
        let (act, wy, _) = wrap_line(rq, Quadrant::PosY, &q1, &q2, &prev);
        let (_, wq, _) = wrap_line(rq, Quadrant::All, &q1, &q2, &prev);
        assert_eq!(act, Action::MandatoryWrap);
        assert!(wy.r1.y > 0.0 && (wy.r1 - wq.r1).norm() < 1e-15 && (wy.r2 - wq.r2).norm() < 1e-15);
        let (_, wa, _) = wrap_line(r, Quadrant::All, &p1, &p2, &prev);
        assert!(total(&p1, &p2, &wa) < total(&p1, &p2, &w));
    }
}
