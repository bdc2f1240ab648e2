//! OpenSim 4.6's WrapTorus: `WrapTorus::wrapLine` with its `findClosestPoint`,
//! `calcCircleResids` and the MINPACK `lmdif_C` they use.
//!
//! The algorithm (in the torus's frame: the tube's centre line is the circle of radius
//! `outer_radius` about z in the plane z = 0, the tube's radius is `inner_radius`):
//!
//! 1. **Closest point of the line to the centre circle** (`findClosestPoint`). Along the line
//!    p1 + u n (n the unit direction p1 -> p2), OpenSim finds u with MINPACK's
//!    Levenberg-Marquardt (`lmdif_C`: one residual, one unknown, forward-difference derivative
//!    with step 1e-5, `ftol = xtol = 1e-4`, `gtol = 0`, at most 500 evaluations, step bound
//!    factor 0.2, start u = 0; OpenSim's version takes the initial step bound `factor` itself
//!    when `factor * |u0| <= 1e-4`) on the residual
//!    `2 p1.n + 2u - 2R (2 c4 u + 2 c3) / sqrt(c4 u^2 + 2 c3 u + c5)` (c3 = p1xy . nxy,
//!    c4 = |nxy|^2, c5 = |p1xy|^2). That is the derivative of the squared distance to the circle
//!    except that the circle term is doubled, so u is the stationary point of
//!    `|x|^2 - 4 R |x_xy|`, not of the distance: reproduced as is. The search is done from p1
//!    towards p2 and from p2 towards p1 (starting at either end and stopping at MINPACK's loose
//!    tolerances, the two can end at different or slightly different points), and the better
//!    of the two line points is kept: the nearer to the circle, or with a constrained
//!    quadrant the one on the active side (`DSIGN` of its quadrant-axis coordinate; the nearer
//!    when both are; no wrap when neither is). The closest circle point `c` is that line point's
//!    radial projection onto the circle.
//! 2. **A cylinder at c.** The tube is replaced by a WrapCylinder of radius `inner_radius` and
//!    length 10000 m whose axis is the circle's tangent at c: the cylinder frame has x along
//!    -c (towards the torus's axis), y = -z of the torus, z = x cross y, its origin at c, and
//!    quadrant "+x", so the path wraps on the tube's inner side (through the hole). OpenSim's
//!    cylinder there belongs to no model, so its surface path is always the sampled helix (and
//!    the tangent points are adjusted only when the path has several wrap objects).
//! 3. **Back to the torus's frame.** When the cylinder wrapped (its `aFlag` and a positive
//!    action) r1, r2 and the surface points are transformed back.
//!
//! The outcome is OpenSim's: [`Action::NoWrap`] when step 1 finds no point on the active side,
//! else always [`Action::Wrapped`] whatever the cylinder found, with the cylinder's flag; a
//! caller must, as OpenSim's `GeometryPath::applyWrapObjects` does, use the wrap only when the
//! result has surface points (an empty `wrap_pts` means the cylinder did not wrap, e.g. for an
//! end point inside the tube). The previous wrap reaches only the cylinder, which overwrites
//! everything it takes from it: the torus has no history dependence.
use super::{cylinder, Action, Quadrant, WrapResult};
use crate::geom::P3;
use nalgebra::Matrix3;

/// OpenSim's `CYL_LENGTH`: the length of the cylinder that stands in for the tube (m).
const CYL_LENGTH: f64 = 10000.0;

/// OpenSim's `WrapTorus::wrapLine` for the segment p1 -> p2 in the torus's frame (tube of radius
/// `inner_radius` about the circle of radius `outer_radius` about z), with the PathWrap's
/// `previous` wrap and OpenSim's `singleWrap` (the path has this one wrap object, which skips
/// the cylinder's tangent-point adjustment): the outcome, the result and OpenSim's `aFlag`. See
/// the module documentation.
pub fn wrap_line(
    inner_radius: f64,
    outer_radius: f64,
    quadrant: Quadrant,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
) -> (Action, WrapResult, bool) {
    let (wrap_axis, wrap_sign) = quadrant.axis_and_sign();
    let Some(closest) = closest_circle_point(outer_radius, p1, p2, wrap_sign, wrap_axis) else {
        // OpenSim leaves its fresh WrapResult untouched (and aFlag true)
        let nan = P3::repeat(f64::NAN);
        let fresh = WrapResult {
            r1: nan,
            r2: nan,
            c1: nan,
            sv: nan,
            factor: f64::NAN,
            wrap_pts: Vec::new(),
            wrap_path_length: 0.0,
            single_wrap,
        };
        return (Action::NoWrap, fresh, true);
    };

    // the cylinder's frame: x towards the torus's axis, y = -z, z = x cross y (the circle's
    // tangent); rows of `rot` are its axes in the torus's frame, origin at `closest`
    let towards_axis = -closest;
    let (x_axis, _) = super::math::normalize_or_zero(&towards_axis);
    let y_axis = P3::new(0.0, 0.0, -1.0);
    let z_axis = x_axis.cross(&y_axis);
    let rot = Matrix3::from_rows(&[x_axis.transpose(), y_axis.transpose(), z_axis.transpose()]);
    // OpenSim's Transform: station s of the torus -> rot * s + shift, shift = rot * (-closest)
    let shift = rot * towards_axis;
    let to_cylinder = |p: &P3| rot * p + shift;
    let to_torus = |p: &P3| rot.transpose() * (p - shift);

    let (p1c, p2c) = (to_cylinder(p1), to_cylinder(p2));
    let (action, mut res, flag) = cylinder::wrap_line(
        inner_radius,
        CYL_LENGTH,
        Quadrant::PosX,
        &p1c,
        &p2c,
        previous,
        single_wrap,
    );
    if flag && action != Action::NoWrap {
        res.r1 = to_torus(&res.r1);
        res.r2 = to_torus(&res.r2);
        for w in res.wrap_pts.iter_mut() {
            *w = to_torus(w);
        }
    }
    (Action::Wrapped, res, flag)
}

/// `WrapTorus::calcCircleResids`: OpenSim's residual at u along the line from `from` towards
/// `to` for the circle of radius `r` (see the module documentation).
fn circle_residual(from: &P3, to: &P3, r: f64, u: f64) -> f64 {
    let d = to - from;
    let mag = (d.x * d.x + d.y * d.y + d.z * d.z).sqrt();
    let (nx, ny, nz) = (d.x / mag, d.y / mag, d.z / mag);
    let c2 = 2.0 * (from.x * nx + from.y * ny + from.z * nz);
    let c3 = from.x * nx + from.y * ny;
    let c4 = nx * nx + ny * ny;
    let c5 = from.x * from.x + from.y * from.y;
    c2 + 2.0 * u - 2.0 * r * (2.0 * c4 * u + 2.0 * c3) / (u * u * c4 + 2.0 * c3 * u + c5).sqrt()
}

/// `WrapTorus::findClosestPoint`: the point of the circle of radius `radius` (about z, z = 0)
/// closest to the line p1-p2 by OpenSim's two searches, or None when a constrained quadrant
/// leaves no candidate on its active side.
fn closest_circle_point(
    radius: f64,
    p1: &P3,
    p2: &P3,
    wrap_sign: i32,
    wrap_axis: usize,
) -> Option<P3> {
    let mag = {
        let d = p2 - p1;
        (d.x * d.x + d.y * d.y + d.z * d.z).sqrt()
    };
    let line_point = |from: &P3, to: &P3| {
        let u = lmdif_1d(|u| circle_residual(from, to, radius, u));
        let n = (to - from) / mag;
        from + u * n
    };
    let distance = |x: &P3| {
        (x.x * x.x + x.y * x.y + x.z * x.z + radius * radius
            - 2.0 * radius * (x.x * x.x + x.y * x.y).sqrt())
        .sqrt()
    };
    let a1 = line_point(p1, p2);
    let a2 = line_point(p2, p1);
    let (distance1, distance2) = (distance(&a1), distance(&a2));
    let first_is_better = distance1 < distance2;
    let better = if wrap_sign != 0 {
        let on1 = super::math::dsign(a1[wrap_axis]) == wrap_sign;
        let on2 = super::math::dsign(a2[wrap_axis]) == wrap_sign;
        match (on1, on2) {
            (true, true) => first_is_better,
            (true, false) => true,
            (false, true) => false,
            (false, false) => return None,
        }
    } else {
        first_is_better
    };
    let a = if better { a1 } else { a2 };
    let m = (a.x * a.x + a.y * a.y).sqrt();
    Some(P3::new(a.x * radius / m, a.y * radius / m, 0.0))
}

// ---------------------------------------------------------------------------------------------
// MINPACK's lmdif (OpenSim's Lmdif.cpp) for one residual in one unknown
// ---------------------------------------------------------------------------------------------

/// MINPACK's `dpmpar(1)` as OpenSim's Lmdif.cpp defines it.
const MACHEP: f64 = 1.2e-16;
/// MINPACK's smallest positive magnitude.
const DWARF: f64 = 1.0e-38;

/// Fortran's `dmax1` as Lmdif.cpp writes it: `a` when `a >= b`, else `b` (so `b` when either is
/// NaN).
fn dmax1(a: f64, b: f64) -> f64 {
    if a >= b {
        a
    } else {
        b
    }
}

/// Fortran's `dmin1` as Lmdif.cpp writes it: `a` when `a <= b`, else `b`.
fn dmin1(a: f64, b: f64) -> f64 {
    if a <= b {
        a
    } else {
        b
    }
}

/// OpenSim's `lmdif_C` as `WrapTorus::findClosestPoint` calls it (m = n = 1, x0 = 0,
/// ftol = xtol = 1e-4, gtol = 0, maxfev = 500, mode 1, factor 0.2, forward differences with
/// h = 1e-5), written out for a 1 x 1 Jacobian: the QR factorisation is R = -J, Q^T f = -f,
/// `enorm` is |x| and `qrsolv`'s Givens rotation acts on one element. Every branch, bound
/// update and termination test of the general routine is kept.
fn lmdif_1d(fcn: impl Fn(f64) -> f64) -> f64 {
    const FTOL: f64 = 1e-4;
    const XTOL: f64 = 1e-4;
    const GTOL: f64 = 0.0;
    const MAXFEV: usize = 500;
    const FACTOR: f64 = 0.2;
    const H: f64 = 1e-5;

    let mut x = 0.0;
    let mut fvec = fcn(x);
    let mut nfev = 1;
    let mut fnorm = fvec.abs();
    let mut par = 0.0;
    let mut iter = 1;
    let (mut diag, mut delta, mut xnorm) = (0.0, 0.0, 0.0);
    loop {
        // the Jacobian by forward differences (fdjac2, OpenSim's constant step)
        let fjac = (fcn(x + H) - fvec) / H;
        // qrfac of the 1 x 1 matrix: column norm, Householder reflection
        let acnorm = fjac.abs();
        let mut ajnorm = acnorm;
        let (r, qtf) = if ajnorm == 0.0 {
            (-ajnorm, fvec)
        } else {
            if fjac < 0.0 {
                ajnorm = -ajnorm;
            }
            let v = fjac / ajnorm + 1.0;
            // (Q^T f): the reflection applied to f
            let sum = v * fvec;
            let temp = -sum / v;
            (-ajnorm, fvec + v * temp)
        };
        if iter == 1 {
            diag = if acnorm == 0.0 { 1.0 } else { acnorm };
            xnorm = (diag * x).abs();
            delta = FACTOR * xnorm;
            if delta.abs() <= 1e-4 {
                delta = FACTOR;
            }
        }
        // the scaled gradient's norm
        let mut gnorm = 0.0;
        if fnorm != 0.0 && acnorm != 0.0 {
            let sum = r * (qtf / fnorm);
            gnorm = dmax1(gnorm, (sum / acnorm).abs());
        }
        if gnorm <= GTOL {
            return x;
        }
        diag = dmax1(diag, acnorm);
        // the inner loop
        loop {
            let step = lmpar_1d(r, diag, qtf, delta, &mut par);
            let wa1 = -step;
            let wa2 = x + wa1;
            let pnorm = (diag * wa1).abs();
            if iter == 1 {
                delta = dmin1(delta, pnorm);
            }
            let wa4 = fcn(wa2);
            nfev += 1;
            let fnorm1 = wa4.abs();
            let mut actred = -1.0;
            if 0.1 * fnorm1 < fnorm {
                let temp = fnorm1 / fnorm;
                actred = 1.0 - temp * temp;
            }
            let temp1 = (r * wa1).abs() / fnorm;
            let temp2 = (par.sqrt() * pnorm) / fnorm;
            let prered = temp1 * temp1 + (temp2 * temp2) / 0.5;
            let dirder = -(temp1 * temp1 + temp2 * temp2);
            let mut ratio = 0.0;
            if prered != 0.0 {
                ratio = actred / prered;
            }
            // update the step bound
            if ratio <= 0.25 {
                let mut temp = if actred >= 0.0 {
                    0.5
                } else {
                    0.5 * dirder / (dirder + 0.5 * actred)
                };
                if 0.1 * fnorm1 >= fnorm || temp < 0.1 {
                    temp = 0.1;
                }
                delta = temp * dmin1(delta, pnorm / 0.1);
                par /= temp;
            } else if par == 0.0 || ratio >= 0.75 {
                delta = pnorm / 0.5;
                par *= 0.5;
            }
            // a successful iteration
            if ratio >= 1e-4 {
                x = wa2;
                xnorm = (diag * x).abs();
                fvec = wa4;
                fnorm = fnorm1;
                iter += 1;
            }
            // convergence
            let reduction_small = actred.abs() <= FTOL && prered <= FTOL && 0.5 * ratio <= 1.0;
            if reduction_small || delta <= XTOL * xnorm {
                return x;
            }
            // termination and stringent tolerances
            if nfev >= MAXFEV
                || (actred.abs() <= MACHEP && prered <= MACHEP && 0.5 * ratio <= 1.0)
                || delta <= MACHEP * xnorm
                || gnorm <= MACHEP
            {
                return x;
            }
            if ratio >= 1e-4 {
                break;
            }
        }
    }
}

/// MINPACK's `lmpar` for n = 1: the Levenberg-Marquardt step for the 1 x 1 system R x = Q^T f
/// (`r`, `qtb`) with scaling `diag` and step bound `delta`, updating the parameter `par`.
fn lmpar_1d(r: f64, diag: f64, qtb: f64, delta: f64, par: &mut f64) -> f64 {
    // the Gauss-Newton direction (zero when R is singular)
    let nsing = r != 0.0;
    let mut x = if nsing { qtb / r } else { 0.0 };
    let mut iter = 0;
    let mut wa2 = diag * x;
    let mut dxnorm = wa2.abs();
    let mut fp = dxnorm - delta;
    if fp <= 0.1 * delta {
        *par = 0.0;
        return x;
    }
    // lower bound parl
    let mut parl = 0.0;
    if nsing {
        let wa1 = diag * (wa2 / dxnorm);
        let wa1 = wa1 / r;
        let temp = wa1.abs();
        parl = ((fp / delta) / temp) / temp;
    }
    // upper bound paru
    let gnorm = ((r * qtb) / diag).abs();
    let mut paru = gnorm / delta;
    if paru == 0.0 {
        paru = DWARF / dmin1(delta, 0.1);
    }
    *par = dmax1(*par, parl);
    *par = dmin1(*par, paru);
    if *par == 0.0 {
        *par = gnorm / dxnorm;
    }
    loop {
        iter += 1;
        if *par == 0.0 {
            *par = dmax1(DWARF, 0.001 * paru);
        }
        let sdiag;
        (x, sdiag) = qrsolv_1d(r, par.sqrt() * diag, qtb);
        wa2 = diag * x;
        dxnorm = wa2.abs();
        let temp = fp;
        fp = dxnorm - delta;
        if fp.abs() <= 0.1 * delta || (parl == 0.0 && fp <= temp && temp < 0.0) || iter == 10 {
            return x;
        }
        // Newton's correction
        let wa1 = diag * (wa2 / dxnorm) / sdiag;
        let temp = wa1.abs();
        let parc = ((fp / delta) / temp) / temp;
        if fp > 0.0 {
            parl = dmax1(parl, *par);
        }
        if fp < 0.0 {
            paru = dmin1(paru, *par);
        }
        *par = dmax1(parl, *par + parc);
    }
}

/// MINPACK's `qrsolv` for n = 1: the least-squares solution of `r x = qtb`, `d x = 0` by one
/// Givens rotation, and the rotated diagonal element `sdiag`.
fn qrsolv_1d(r: f64, d: f64, qtb: f64) -> (f64, f64) {
    let mut wa = qtb;
    let mut sdiag = r;
    if d != 0.0 {
        let (sin, cos) = if r.abs() < d.abs() {
            let cotan = r / d;
            let sin = 0.5 / (0.25 + 0.25 * cotan * cotan).sqrt();
            (sin, sin * cotan)
        } else {
            let tan = d / r;
            let cos = 0.5 / (0.25 + 0.25 * tan * tan).sqrt();
            (cos * tan, cos)
        };
        sdiag = cos * r + sin * d;
        wa = cos * wa + sin * 0.0;
    }
    if sdiag == 0.0 {
        wa = 0.0;
    } else {
        wa /= sdiag;
    }
    (wa, sdiag)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lmdif_finds_a_root() {
        // a well-behaved residual: the root of u - 0.3 (and of a cubic) to MINPACK's tolerance
        let u = lmdif_1d(|u| u - 0.3);
        assert!((u - 0.3).abs() < 1e-6, "{u}");
        let u = lmdif_1d(|u| u * u * u + u - 2.0);
        assert!((u - 1.0).abs() < 1e-3, "{u}");
    }

    #[test]
    fn vertical_line_across_the_tube_wraps_its_inner_side() {
        // a segment parallel to z crossing the tube's inner half (x = 0.035, the tube spans x
        // from 0.03 to 0.05): a planar wrap in y = 0 around the tube's inner side
        let (r_in, r_out, x0, h) = (0.01, 0.04, 0.035, 0.05);
        let (p1, p2) = (P3::new(x0, 0.0, h), P3::new(x0, 0.0, -h));
        let (action, res, flag) = wrap_line(
            r_in,
            r_out,
            Quadrant::All,
            &p1,
            &p2,
            &WrapResult::reset(),
            true,
        );
        assert_eq!((action, flag), (Action::Wrapped, true));
        assert!(!res.wrap_pts.is_empty());
        for r in [res.r1, res.r2] {
            let rho = (r.x * r.x + r.y * r.y).sqrt();
            assert!((((rho - r_out).powi(2) + r.z * r.z).sqrt() - r_in).abs() < 1e-12);
            assert!(r.y.abs() < 1e-12 && r.x < r_out);
        }
        assert!((res.r1.z + res.r2.z).abs() < 1e-12, "{res:?}");
        // the 2-d wrap around the circle of centre (r_out, 0), radius r_in, on its -x side
        let d = (h * h + (r_out - x0).powi(2)).sqrt();
        let arc = 2.0 * (h.atan2(r_out - x0) - (r_in / d).acos());
        let exact = 2.0 * (d * d - r_in * r_in).sqrt() + r_in * arc;
        let total = (p1 - res.r1).norm() + res.wrap_path_length + (res.r2 - p2).norm();
        assert!((total - exact).abs() < 1e-12, "{total} vs {exact}");
    }

    #[test]
    fn constrained_quadrant_without_candidate_does_not_wrap() {
        let (p1, p2) = (P3::new(0.025, 0.0, 0.05), P3::new(0.025, 0.0, -0.05));
        let (action, res, _) = wrap_line(
            0.01,
            0.04,
            Quadrant::NegX,
            &p1,
            &p2,
            &WrapResult::reset(),
            true,
        );
        assert_eq!(action, Action::NoWrap);
        assert!(res.wrap_pts.is_empty());
    }
}
