//! Frictionless wrapping of a straight path segment over a cylinder (the shortest path from P to
//! S that does not enter the cylinder: straight, helical on the surface, straight).
//!
//! In the cylinder frame (axis = z through the origin, radius r), a segment wraps when both ends
//! lie outside the cylinder and its projection on the xy plane passes through the circle; the
//! path then goes around the side that gives the shorter path. Unrolled onto a plane, the
//! wrapped path is one straight line, so its length is sqrt(L_xy^2 + dz^2) with L_xy the
//! projected length (two tangents and the arc) and dz the axial rise, shared in proportion.

use crate::geom::P3;

/// A wrapped segment in the cylinder frame: the two tangent points and the length of the helical
/// arc between them (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrapped {
    pub t1: P3,
    pub t2: P3,
    pub arc: f64,
}

/// The wrap of segment P -> S over the cylinder of radius `r` about the z axis, or None when the
/// straight segment does not pass through the cylinder (or an end point lies inside it).
pub fn wrap_cylinder(p: &P3, s: &P3, r: f64) -> Option<Wrapped> {
    let (px, py, sx, sy) = (p.x, p.y, s.x, s.y);
    let (dp, ds) = ((px * px + py * py).sqrt(), (sx * sx + sy * sy).sqrt());
    if r.is_nan() || r <= 0.0 || dp <= r || ds <= r {
        return None;
    }
    // closest point of the projected segment to the axis
    let (dx, dy) = (sx - px, sy - py);
    let dd = dx * dx + dy * dy;
    let t = if dd > 0.0 {
        (-(px * dx + py * dy) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (px + t * dx, py + t * dy);
    if cx * cx + cy * cy >= r * r {
        return None;
    }
    let (tp, ts) = (py.atan2(px), sy.atan2(sx));
    let (ap, as_) = ((r / dp).acos(), (r / ds).acos());
    let (lp, ls) = ((dp * dp - r * r).sqrt(), (ds * ds - r * r).sqrt());
    let tau = std::f64::consts::TAU;
    let mut best: Option<(f64, f64, f64, f64)> = None; // (L_xy, angle t1, angle t2, delta)
    for sigma in [1.0, -1.0] {
        let a1 = tp + sigma * ap;
        let a2 = ts - sigma * as_;
        let delta = (sigma * (a2 - a1)).rem_euclid(tau);
        let l = lp + r * delta + ls;
        if best.is_none_or(|b| l < b.0) {
            best = Some((l, a1, a2, delta));
        }
    }
    let (l, a1, a2, delta) = best?;
    let dz = s.z - p.z;
    let z1 = p.z + dz * lp / l;
    let z2 = p.z + dz * (lp + r * delta) / l;
    let k = (1.0_f64 + (dz / l).powi(2)).sqrt();
    Some(Wrapped {
        t1: P3::new(r * a1.cos(), r * a1.sin(), z1),
        t2: P3::new(r * a2.cos(), r * a2.sin(), z2),
        arc: r * delta * k,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_segment_that_misses_does_not_wrap() {
        assert!(wrap_cylinder(&P3::new(2.0, 1.5, 0.0), &P3::new(-2.0, 1.5, 0.3), 1.0).is_none());
        // an end inside the cylinder: no wrap
        assert!(wrap_cylinder(&P3::new(0.5, 0.0, 0.0), &P3::new(-2.0, 0.1, 0.0), 1.0).is_none());
        // both ends on one side, the segment short of the circle
        assert!(wrap_cylinder(&P3::new(3.0, -0.2, 0.0), &P3::new(2.0, 0.2, 0.0), 1.0).is_none());
    }

    #[test]
    fn symmetric_wrap_has_the_analytic_length() {
        // P = (-d, e, 0), S = (d, e, h) with small e > 0: wraps over the top (y > 0)
        let (r, d, e, h) = (1.0, 3.0, 0.2, 0.8);
        let w = wrap_cylinder(&P3::new(-d, e, 0.0), &P3::new(d, e, h), r).unwrap();
        assert!(w.t1.y > 0.0 && w.t2.y > 0.0);
        assert!((w.t1.xy().norm() - r).abs() < 1e-12 && (w.t2.xy().norm() - r).abs() < 1e-12);
        let dp = (d * d + e * e).sqrt();
        let lt = (dp * dp - r * r).sqrt();
        // arc angle: pi - 2 (angle of P from the y axis ... ) computed from the tangent angles
        let theta_p = e.atan2(-d);
        let a1 = theta_p - (r / dp).acos();
        let a2 = std::f64::consts::PI - a1;
        let delta = a1 - a2;
        let lxy = 2.0 * lt + r * delta;
        let total = (lxy * lxy + h * h).sqrt();
        let p = P3::new(-d, e, 0.0);
        let s = P3::new(d, e, h);
        let got = (w.t1 - p).norm() + w.arc + (s - w.t2).norm();
        assert!((got - total).abs() < 1e-12, "{got} vs {total}");
        // longer than the straight line, and the tangents are tangent
        assert!(got > (s - p).norm());
        let n1 = P3::new(w.t1.x, w.t1.y, 0.0);
        assert!((w.t1 - p).dot(&n1).abs() < 1e-12);
    }

    #[test]
    fn the_shorter_side_is_taken_and_the_wrap_is_continuous() {
        let r = 1.0;
        let p = P3::new(-3.0, 0.3, 0.0);
        let s = P3::new(3.0, 0.1, 0.5);
        let w = wrap_cylinder(&p, &s, r).unwrap();
        assert!(w.t1.y > 0.0, "over the side the segment passes nearer to");
        // as the segment is raised to graze the cylinder, the wrap shrinks to the straight line
        let graze = |y: f64| {
            let (p, s) = (P3::new(-3.0, y, 0.0), P3::new(3.0, y, 0.5));
            wrap_cylinder(&p, &s, r)
                .map(|w| (w.t1 - p).norm() + w.arc + (s - w.t2).norm())
                .unwrap_or((s - p).norm())
                - (s - p).norm()
        };
        assert!(graze(0.999999) < 1e-8 && graze(1.000001) == 0.0);
    }
}
