//! OpenSim 4.6's `WrapCylinder::wrapLine` (every quadrant), in the cylinder's frame: axis z
//! through the origin, radius `r`, `length` centred on z = 0.
//!
//! The algorithm, as OpenSim computes it:
//!
//! 1. **Inside.** If either path point is closer than `r` to the (infinite) axis: `InsideRadius`.
//! 2. **Intersection.** The mutually closest points of the line p1 -> p2 and the axis segment
//!    (z from -length/2 to length/2, taken as an infinite line) decide whether the segment
//!    "intersects" the cylinder: their distance is below `r` and the point on p1 -> p2 lies
//!    strictly between p1 and p2. Unconstrained (`quadrant = all`): intersecting is a
//!    `MandatoryWrap`, anything else `NoWrap`.
//! 3. **Candidates.** In the plane through p normal to the axis, p (at distance d from its foot
//!    on the axis) has two tangent points on the circle, `a = c + h u` and `b = c - h u`, with
//!    c the chord's centre at r^2/d from the foot towards p, h = sqrt(r^2 - (r^2/d)^2) and
//!    `u = z x (p - foot)/d`.
//! 4. **Choice.** Unconstrained: the pair (one candidate of each point) whose radial directions
//!    are the most aligned (the shortest arc). Constrained (quadrant axis `k`, sign `s`, a point
//!    is "on the active side" when `DSIGN(x[k]) == s`, `DSIGN(0) = +1`):
//!    * if p1 or p2 is on the active side: intersecting is a `MandatoryWrap`; otherwise, if p1
//!      and p2 lie on different sides and the closest point of the line to the axis is not on
//!      the active side, `Wrapped`; otherwise `NoWrap`. With neither point on the active side
//!      the segment is always `Wrapped` (even when it misses the cylinder);
//!    * the pair is (r1a, r2b) or (r1b, r2a), picked by which candidates lie on the active side
//!      (r1a/r1b first, then r2a/r2b); its "far side" flag comes from comparing the angles
//!      alpha = ang(r1a, r2b), beta = ang(r1b, r2a) (far side when none is active);
//!    * a "long wrap" (going more than half way round) is flagged when
//!      `((r1 - foot1) + (r2 - foot2)) . ((r1 - p1) + (r2 - p2)) < 0`.
//! 5. **Apex and sliding.** The tangent points are slid along the cylinder's generators so that
//!    they lie in the plane through p1, p2 and an "apex" on the surface: the surface point above
//!    the axis point nearest the point of p1 -> p2 at the ratio |p1 - foot1| / (sum of both),
//!    on the side of the plane (p1, p2, axis point) nearer to it, or farther for a far-side
//!    wrap. A tangent point moves to the plane only if the plane meets its generator within
//!    +-10 m of it and the move goes towards the other point's foot (OpenSim's test projects
//!    onto the line through foot1 *along the vector foot2*, reproduced as is).
//! 6. **Length.** If both tangent points have |z| > length/2: `NoWrap`.
//! 7. **Spiral.** The surface path is the helix from r1 to r2: angle theta = signed angle from
//!    r1 to r2 about +z (`2 pi - theta` for a long wrap, turning the other way), axial rise h,
//!    `wrap_path_length = sqrt((r theta)^2 + h^2)`. The surface points depend on OpenSim's
//!    `singleWrap` (the path has a single PathWrap) and on the model's display hints:
//!    * `single_wrap` with visualisation disabled (Moco's models): just r1 and r2;
//!    * otherwise the helix sampled every 2 mm (points at t = i/n, i < n, so without r2), and,
//!      unless `single_wrap`, the tangent points adjusted: while the helix has at least two
//!      samples and fewer than 100 adjustments were made, each tangent point whose straight
//!      line and helix leave it at axial angles differing by more than 0.1 degree is moved 1.5
//!      times towards the intersection of the line (p, w) with its generator (w the helix
//!      sample next to it), and the helix is rebuilt. A model's visualisation is enabled by
//!      default, so a path with one wrap cylinder gets the unadjusted tangent points, a path
//!      with several the adjusted ones.
//!
//! The previous wrap enters only through `r1, r2 = previous.r1 * previous.factor`, which every
//! branch overwrites before use (and OpenSim's PathWrap always stores `factor = NaN`): the
//! cylinder has no history dependence. Where OpenSim reads uninitialised values (a segment
//! parallel to the axis under a constrained quadrant; a degenerate tangent adjustment) NaN is
//! used here.

use super::math::{
    closest_point_on_line, distance_squared_point_to_line, dsign, intersect_line_seg_plane,
    intersect_lines, normalize_or_zero, unit_vec,
};
use super::{Action, Quadrant, WrapResult};
use crate::geom::P3;
use std::f64::consts::PI;

/// OpenSim's `MAX_ITERATIONS` of the tangent-point adjustment.
const MAX_ITERATIONS: usize = 100;
/// OpenSim's `TANGENCY_THRESHOLD`: 0.1 degree (the comment there says 1 degree).
const TANGENCY_THRESHOLD: f64 = 0.1 * (PI / 180.0);
/// Length of one sampled wrap segment on the surface (m).
const WRAP_SEGMENT_LENGTH: f64 = 0.002;
/// Half-length of the generator segment on which a tangent point may slide (m).
const SLIDE_HALF_LENGTH: f64 = 10.0;
/// [`iterate_tangent_heights`] hands over to OpenSim's loop when a step exceeds this many times
/// its first step: for fixed adjustment flags and sample count the step is affine in the heights,
/// so rounding is amplified by about as much as the steps grow, and bounding their growth bounds
/// it.
const STEP_GROWTH: f64 = 4.0;
/// [`iterate_tangent_heights`] reports its end state as settled (OpenSim's loop would adjust
/// neither tangent point there) when both angles differ by less than (1 - this) x 0.1 degree:
/// 1.7e-6 rad, above the rounding of OpenSim's `acos` test (at most ~2e-8 rad, near |cos| = 1).
const SETTLED_MARGIN: f64 = 1e-3;

/// OpenSim's `p0`: the point of the axis line its helpers use.
fn axis_point() -> P3 {
    P3::new(0.0, 0.0, -1.0)
}

/// OpenSim's `dn`: the axis direction.
fn axis_dir() -> P3 {
    P3::z()
}

fn unit_or_zero(v: &P3) -> P3 {
    normalize_or_zero(v).0
}

/// The tangent geometry of one path point: its foot on the axis, its distance to the axis and
/// the two candidate tangent points.
struct Candidates {
    foot: P3,
    dist: f64,
    a: P3,
    b: P3,
}

fn candidates(p: &P3, radius: f64) -> Candidates {
    let (foot, _) = closest_point_on_line(p, &axis_point(), &axis_dir());
    let (v, dist) = normalize_or_zero(&(p - foot));
    // the tangent points lie on the chord at r sin(theta) = r^2 / dist from the axis
    let along = radius * (radius / dist);
    let centre = foot + along * v;
    let half_chord = (radius * radius - along * along).sqrt();
    let u = axis_dir().cross(&v);
    Candidates {
        foot,
        dist,
        a: centre + half_chord * u,
        b: centre - half_chord * u,
    }
}

/// The angle between two vectors, `acos` of the normalised dot product (NaN-propagating).
fn angle_between(u: &P3, v: &P3) -> f64 {
    (u.dot(v) / (u.norm() * v.norm())).acos()
}

/// OpenSim's `WrapCylinder::wrapLine` in the cylinder's frame, for a model with OpenSim's default
/// display hints (visualisation enabled): the action, the result (r1, r2, wrap points and
/// `wrap_path_length`) and `aFlag` (true when the result holds a wrap). `previous` is the
/// PathWrap's previous result ([`WrapResult::reset`] for none) and `single_wrap` OpenSim's
/// `WrapResult::singleWrap` (the path has exactly one PathWrap), which then skips the
/// tangent-point adjustment. See [`wrap_line_with_visualization`].
pub fn wrap_line(
    radius: f64,
    length: f64,
    quadrant: Quadrant,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
) -> (Action, WrapResult, bool) {
    wrap_line_with_visualization(
        radius,
        length,
        quadrant,
        p1,
        p2,
        previous,
        single_wrap,
        true,
    )
}

/// Points farther than this from the cylinder's origin (m) are left to [`wrap_line`] by
/// [`reject`] (its error bounds assume bounded coordinates).
const REJECT_MAX_DISTANCE: f64 = 10.0;
/// [`reject`] decides only for segments whose squared sine to the axis is at least this (OpenSim
/// calls the lines parallel below 2e-13; near that its closest points are ill-conditioned).
const REJECT_MIN_SINE_SQUARED: f64 = 1e-10;
/// [`reject`]'s margins on the squared distance of the segment's line to the axis: relative to r^2
/// and absolute (m^2), far above the rounding of OpenSim's closest points (see [`reject`]).
const REJECT_RELATIVE_MARGIN: f64 = 1e-9;
const REJECT_ABSOLUTE_MARGIN: f64 = 1e-18;

/// A cheap decision of [`wrap_line`]'s outcome for segments that cannot wrap: `Some(action)`
/// when [`wrap_line`] returns `InsideRadius` or `NoWrap` for this segment (its result is then
/// not used by a path: OpenSim's PathWrap keeps its previous wrap), `None` when only the full
/// algorithm can tell. Never `Some` for a segment [`wrap_line`] wraps.
///
/// * Inside: [`wrap_line`]'s test is `CalcDistanceSquaredPointToLine(p, (0, 0, -1), z) < r^2`,
///   which for a finite point is exactly `x^2 + y^2` (the axis direction is exactly (0, 0, 1):
///   the z component cancels to 0, x and y pass through).
/// * Miss: the distance of the segment's line to the axis is `|x1 dy - y1 dx| / |(dx, dy)|`;
///   `intersects` in [`wrap_line`] needs the distance of its closest points (OpenSim's
///   `IntersectLines`) below r. Those closest points carry errors of about eps |p1 - p3| / sin
///   along each line (sin the sine of the angle between the segment and the axis), which change
///   the squared distance only to second order, (eps |p| / sin)^2 < 1e-20 m^2 for |p| <= 10 m
///   and sin^2 >= 1e-10, plus the rounding of the lines' directions, below 1e-15 m. So a squared
///   distance above r^2 (1 + 1e-9) + 1e-18 m^2 means OpenSim's test fails too; closer, or for
///   points beyond 10 m or segments nearly parallel to the axis, `None`.
/// * A missing segment is `NoWrap` unconstrained; with a quadrant, when p1 or p2 is on the
///   active side and both on the same side (otherwise OpenSim may still wrap it, or tests the
///   closest point's side, or always wraps when neither point is on the active side).
pub(crate) fn reject(radius: f64, quadrant: Quadrant, p1: &P3, p2: &P3) -> Option<Action> {
    let bound = REJECT_MAX_DISTANCE * REJECT_MAX_DISTANCE;
    // (false for NaN or infinite coordinates)
    if !(p1.norm_squared() <= bound && p2.norm_squared() <= bound) {
        return None;
    }
    let r_squared = radius * radius;
    if p1.x * p1.x + p1.y * p1.y < r_squared || p2.x * p2.x + p2.y * p2.y < r_squared {
        return Some(Action::InsideRadius);
    }
    let (dx, dy, dz) = (p2.x - p1.x, p2.y - p1.y, p2.z - p1.z);
    let horizontal = dx * dx + dy * dy;
    // (false for NaN)
    let oblique = horizontal >= REJECT_MIN_SINE_SQUARED * (horizontal + dz * dz);
    if !oblique {
        return None;
    }
    let c = p1.x * dy - p1.y * dx;
    let margin = r_squared * (1.0 + REJECT_RELATIVE_MARGIN) + REJECT_ABSOLUTE_MARGIN;
    let misses = c * c > margin * horizontal;
    if !misses {
        return None;
    }
    let (wrap_axis, wrap_sign) = quadrant.axis_and_sign();
    if wrap_sign == 0 {
        return Some(Action::NoWrap);
    }
    let (s1, s2) = (dsign(p1[wrap_axis]), dsign(p2[wrap_axis]));
    if (s1 == wrap_sign || s2 == wrap_sign) && s1 == s2 {
        Some(Action::NoWrap)
    } else {
        None
    }
}

/// [`wrap_line`] for a path's length and moment arms: the same action, tangent points and
/// `wrap_path_length`, but `wrap_pts` stays empty instead of holding the samples every 2 mm (in
/// [`wrap_line`] a wrap that reaches the helix always has at least its first point: the flag
/// says it), and the tangent-point adjustment over several wraps iterates on the tangent points'
/// heights alone (see [`iterate_tangent_heights`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn wrap_line_unsampled(
    radius: f64,
    length: f64,
    quadrant: Quadrant,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
) -> (Action, WrapResult, bool) {
    wrap_line_full(
        radius,
        length,
        quadrant,
        p1,
        p2,
        previous,
        single_wrap,
        true,
        false,
    )
}

/// [`wrap_line`] with the model's `ModelDisplayHints::isVisualizationEnabled()` given:
/// `false` (as Moco sets it) together with `single_wrap` makes the surface path just r1 and r2,
/// without sampling the helix.
#[allow(clippy::too_many_arguments)]
pub fn wrap_line_with_visualization(
    radius: f64,
    length: f64,
    quadrant: Quadrant,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
    visualization: bool,
) -> (Action, WrapResult, bool) {
    wrap_line_full(
        radius,
        length,
        quadrant,
        p1,
        p2,
        previous,
        single_wrap,
        visualization,
        true,
    )
}

#[allow(clippy::too_many_arguments)]
fn wrap_line_full(
    radius: f64,
    length: f64,
    quadrant: Quadrant,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
    visualization: bool,
    sample: bool,
) -> (Action, WrapResult, bool) {
    let mut res = WrapResult {
        single_wrap,
        ..WrapResult::from_previous(previous)
    };
    let (p0, dn) = (axis_point(), axis_dir());
    let r_squared = radius * radius;

    // 1. a path point inside the (infinite) cylinder
    if distance_squared_point_to_line(p1, &p0, &dn) < r_squared
        || distance_squared_point_to_line(p2, &p0, &dn) < r_squared
    {
        return (Action::InsideRadius, res, false);
    }

    // 2. closest approach of p1 -> p2 to the axis
    let half = 0.5 * length;
    let nan3 = P3::repeat(f64::NAN);
    let (near12, t12, near00) =
        intersect_lines(p1, p2, &P3::new(0.0, 0.0, -half), &P3::new(0.0, 0.0, half))
            .map_or((nan3, f64::NAN, nan3), |c| (c.on_first, c.s, c.on_second));
    let intersects = (near12 - near00).norm_squared() < r_squared && t12 > 0.0 && t12 < 1.0;

    let (wrap_axis, wrap_sign) = quadrant.axis_and_sign();
    let constrained = wrap_sign != 0;
    let mut action = Action::Wrapped;
    if !constrained {
        if intersects {
            action = Action::MandatoryWrap;
        } else {
            return (Action::NoWrap, res, false);
        }
    }

    // 3. tangent point candidates
    let c1 = candidates(p1, radius);
    let c2 = candidates(p2, radius);

    // 4. choice of the pair
    let mut far_side_wrap = false;
    let mut long_wrap = false;
    let (mut r1, mut r2);
    if constrained {
        let side = |v: &P3| dsign(v[wrap_axis]);
        let active = |v: &P3| side(v) == wrap_sign;
        if active(p1) || active(p2) {
            if intersects {
                action = Action::MandatoryWrap;
            } else if side(p1) != side(p2) && !active(&near12) {
                action = Action::Wrapped;
            } else {
                return (Action::NoWrap, res, false);
            }
        }
        let alpha = angle_between(&(c1.a - c1.foot), &(c2.b - c2.foot));
        let beta = angle_between(&(c1.b - c1.foot), &(c2.a - c2.foot));
        // pair A = (r1a, r2b) is a far-side wrap when alpha > beta, pair B = (r1b, r2a) when not
        let (pair_a, always_far) = if active(&c1.a) && active(&c1.b) {
            (!active(&c2.a), false)
        } else if active(&c1.a) {
            (true, false)
        } else if active(&c1.b) || active(&c2.a) {
            (false, false)
        } else if active(&c2.b) {
            (true, false)
        } else {
            // no candidate on the active side
            (alpha > beta, true)
        };
        far_side_wrap = always_far || (pair_a == (alpha > beta));
        (r1, r2) = if pair_a { (c1.a, c2.b) } else { (c1.b, c2.a) };
        let sum_musc = (r1 - p1) + (r2 - p2);
        let sum_r = (r1 - c1.foot) + (r2 - c2.foot);
        long_wrap = sum_r.dot(&sum_musc) < 0.0;
    } else {
        let (a1, b1) = (
            unit_or_zero(&(c1.a - c1.foot)),
            unit_or_zero(&(c1.b - c1.foot)),
        );
        let (a2, b2) = (
            unit_or_zero(&(c2.a - c2.foot)),
            unit_or_zero(&(c2.b - c2.foot)),
        );
        let (dot1, dot2, dot3, dot4) = (a1.dot(&a2), a1.dot(&b2), b1.dot(&a2), b1.dot(&b2));
        (r1, r2) = if dot1 > dot2 && dot1 > dot3 && dot1 > dot4 {
            (c1.a, c2.a)
        } else if dot2 > dot3 && dot2 > dot4 {
            (c1.a, c2.b)
        } else if dot3 > dot4 {
            (c1.b, c2.a)
        } else {
            (c1.b, c2.b)
        };
    }

    // 5. the apex: the surface point "above" the path, then the plane (p1, p2, apex)
    let t = c1.dist / (c1.dist + c2.dist);
    let mpt = p1 + t * (p2 - p1);
    let (axis_pt, _) = closest_point_on_line(&mpt, &p0, &dn);
    let l1 = unit_or_zero(&(p1 - axis_pt));
    let l2 = unit_or_zero(&(p2 - axis_pt));
    let normal = unit_or_zero(&unit_vec(&l1.cross(&l2)));
    let apex1 = axis_pt + radius * unit_or_zero(&dn.cross(&normal));
    let apex2 = axis_pt + radius * unit_or_zero(&normal.cross(&dn));
    let apex1_nearer = (mpt - apex1).norm_squared() < (mpt - apex2).norm_squared();
    let apex = if far_side_wrap == apex1_nearer {
        apex2
    } else {
        apex1
    };
    let uu = unit_or_zero(&(p1 - apex));
    let vv = unit_or_zero(&(p2 - apex));
    let plane = unit_vec(&uu.cross(&vv));
    let d = -p1.dot(&plane);
    // slide each tangent point along its generator onto the plane, if that moves it towards
    // the other end (OpenSim projects on the line through foot1 along the vector foot2)
    let slide = |r: &P3, towards: &P3, from: &P3| -> P3 {
        let ends = (r - SLIDE_HALF_LENGTH * dn, r + SLIDE_HALF_LENGTH * dn);
        match intersect_line_seg_plane(&ends.0, &ends.1, &plane, d) {
            Some(rp) => {
                let (proj, _) = closest_point_on_line(&rp, &c1.foot, &c2.foot);
                if (proj - towards).norm_squared() < (from - towards).norm_squared() {
                    rp
                } else {
                    *r
                }
            }
            None => *r,
        }
    };
    r1 = slide(&r1, &c2.foot, &c1.foot);
    r2 = slide(&r2, &c1.foot, &c2.foot);
    res.r1 = r1;
    res.r2 = r2;

    // 6. both tangent points beyond the cylinder's length
    let outside = |z: f64| z < -half || z > half;
    if outside(r1.z) && outside(r2.z) {
        return (Action::NoWrap, res, false);
    }

    // 7. the helix and the length
    spiral_path(radius, p1, p2, long_wrap, visualization, sample, &mut res);
    (action, res, true)
}

/// The point at fraction `t` of the helix from `r1` turning `angle` about +z and rising
/// `axial` (OpenSim's `CalcSpiralWrapPoint`).
fn spiral_point(r1: &P3, angle: f64, axial: f64, t: f64) -> P3 {
    let (s, c) = (t * angle).sin_cos();
    P3::new(c * r1.x - s * r1.y, s * r1.x + c * r1.y, r1.z + t * axial)
}

/// OpenSim's `_make_spiral_path`: the wrap points and `wrap_path_length` of the helix from
/// `res.r1` to `res.r2`, adjusting the tangent points (unless `res.single_wrap`). Without
/// `sample`, no point goes to `wrap_pts` (except for `single_wrap` without visualisation), and the
/// adjustment first runs
/// [`iterate_tangent_heights`], then continues as OpenSim's loop from where that stopped.
fn spiral_path(
    radius: f64,
    p1: &P3,
    p2: &P3,
    long_wrap: bool,
    visualization: bool,
    sample: bool,
    res: &mut WrapResult,
) {
    let (p0, dn) = (axis_point(), axis_dir());
    let sense = if long_wrap { -1.0 } else { 1.0 };
    let mut iterations = 0;
    let mut settled = false;
    if !sample && !res.single_wrap {
        settled = iterate_tangent_heights(radius, p1, p2, long_wrap, res, &mut iterations);
    }
    'restart: loop {
        res.wrap_pts.clear();
        let (r1a, _) = closest_point_on_line(&res.r1, &p0, &dn);
        let (r2a, _) = closest_point_on_line(&res.r2, &p0, &dn);
        let axial = (r2a - r1a).dot(&dn);
        let (uu, vv) = (res.r1 - r1a, res.r2 - r2a);
        let mut theta = uu.cross(&vv).dot(&dn).atan2(uu.dot(&vv));
        if long_wrap {
            theta = 2.0 * PI - theta;
        }
        let x = radius * theta;
        res.wrap_path_length = (x * x + axial * axial).sqrt();
        let turn = sense * theta;

        if res.single_wrap && !visualization {
            res.wrap_pts.push(spiral_point(&res.r1, turn, axial, 0.0));
            res.wrap_pts.push(spiral_point(&res.r1, turn, axial, 1.0));
            return;
        }
        if !sample && (res.single_wrap || iterations >= MAX_ITERATIONS || settled) {
            // no sample is kept and no tangent point adjusted (the heights iteration stopped
            // where OpenSim's test, by a margin, adjusts neither): nothing else to compute
            return;
        }
        // C's (int) truncation; NaN counts as fewer than one segment
        let n = ((res.wrap_path_length / WRAP_SEGMENT_LENGTH) as i64).max(1) as usize;
        for i in 0..n {
            let t = i as f64 / n as f64;
            if !sample && i > 1 {
                break; // the remaining samples change nothing the path uses
            }
            let w = spiral_point(&res.r1, turn, axial, t);
            if i == 1 && iterations < MAX_ITERATIONS && !res.single_wrap {
                let adjusted1 = adjust_tangent_point(p1, &mut res.r1, &w);
                // OpenSim's helper reads the (possibly just adjusted) r1
                let w2 = spiral_point(&res.r1, turn, axial, 1.0 - t);
                let adjusted2 = adjust_tangent_point(p2, &mut res.r2, &w2);
                if adjusted1 || adjusted2 {
                    iterations += 1;
                    continue 'restart;
                }
            }
            if sample {
                res.wrap_pts.push(w);
            }
        }
        return;
    }
}

/// OpenSim's tangent-point adjustment loop (`_make_spiral_path` restarting after
/// `_adjust_tangent_point`), computed on the two tangent points' heights alone, as far as it
/// safely can; `res.r1`, `res.r2` and `iterations` are left where the loop would be after that
/// many restarts (to rounding), and OpenSim's loop continues from there.
///
/// Why this is the same iteration: an adjustment moves a tangent point to (1.5 times towards)
/// the intersection of the line (p, w) with the generator through it, so only its z changes
/// (exactly: x and y are copied through). With x, y fixed, the helix's angle theta is fixed, and
/// with it, for a given number n of 2 mm samples, the horizontal positions of the samples w
/// (at 1/n from r1) and w2 (at 1 - 1/n, from the adjusted r1) and where on the line (p, w) the
/// generator is closest (its parameter s, a ratio of horizontal distances). What remains is
/// linear in the heights z1, z2: axial = z2 - z1, w.z = z1 + axial / n,
/// z1 += 1.5 (p1.z + s1 (w.z - p1.z) - z1), then w2.z = z1 + (1 - 1/n) axial, and likewise z2.
/// The test "the line and the helix leave the tangent point at axial angles differing by more
/// than 0.1 degree" (acos of the unit vectors' z) is the same comparison written without
/// inverse cosines: with alpha = atan2(h, u_z) and omega = atan2(h_w, v_z),
/// |alpha - omega| > T exactly when C = u_z v_z + h h_w <= 0 or |h v_z - u_z h_w| > tan(T) C.
/// Only rounding differs from OpenSim's operations (~1e-16 m in the heights, which the iteration
/// does not amplify: it contracts). n is recomputed from the helix length at every step, as
/// OpenSim does; any degenerate geometry (a point on the generator, a line parallel to it, a
/// non-finite value) or a step longer than [`STEP_GROWTH`] times the first (the iteration not
/// contracting, where it would amplify rounding) stops this early and leaves the rest to
/// OpenSim's loop. (Until issue 14's wrap17 branch it stopped at the first step longer than the
/// previous one, which happens in most of Rajagopal2016's gastrocnemius wraps when one tangent
/// point stops adjusting before the other: OpenSim's loop then did ~26 of its restarts per call.)
/// Returns true when it stopped because neither point needs adjusting, by a margin
/// ([`SETTLED_MARGIN`]) and with OpenSim's sample count: OpenSim's loop would then only compute
/// the length and confirm, which the caller skips.
fn iterate_tangent_heights(
    radius: f64,
    p1: &P3,
    p2: &P3,
    long_wrap: bool,
    res: &mut WrapResult,
    iterations: &mut usize,
) -> bool {
    let (a, b) = (res.r1.xy(), res.r2.xy());
    let (mut z1, mut z2) = (res.r1.z, res.r2.z);
    let cross = a.x * b.y - a.y * b.x;
    let mut theta = cross.atan2(a.dot(&b));
    if long_wrap {
        theta = 2.0 * PI - theta;
    }
    let turn = if long_wrap { -theta } else { theta };
    let x = radius * theta;
    let h1 = (a - p1.xy()).norm();
    let h2 = (b - p2.xy()).norm();
    if !(x.is_finite() && z1.is_finite() && z2.is_finite()) || h1 < 1e-9 || h2 < 1e-9 {
        return false;
    }
    let tan_t = TANGENCY_THRESHOLD.tan();
    let tan_settled = (TANGENCY_THRESHOLD * (1.0 - SETTLED_MARGIN)).tan();
    let mut settled = false;
    // the per-n constants: t = 1/n, the horizontal offsets of w - r1 and w2 - r2, the
    // closest-approach parameters s1, s2 along (p1, w) and (p2, w2)
    let mut n_cached = 0usize;
    let (mut t, mut hw1, mut hw2, mut s1, mut s2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let rotate = |v: &nalgebra::Vector2<f64>, angle: f64| {
        let (s, c) = angle.sin_cos();
        nalgebra::Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    };
    // n is kept while the squared length stays clearly inside [n, n + 1) x 2 mm squared, else
    // recomputed as OpenSim does
    let (mut lo2, mut hi2) = (f64::INFINITY, f64::NEG_INFINITY);
    // the largest step allowed: STEP_GROWTH times the first one (see below)
    let mut max_step = f64::INFINITY;
    while *iterations < MAX_ITERATIONS {
        let axial = z2 - z1;
        let length2 = x * x + axial * axial;
        let n = if length2 > lo2 && length2 < hi2 {
            n_cached
        } else {
            let n = ((length2.sqrt() / WRAP_SEGMENT_LENGTH) as i64).max(1) as usize;
            let margin = 1.0 + 1e-9;
            lo2 = (n as f64 * WRAP_SEGMENT_LENGTH).powi(2) * margin;
            hi2 = ((n + 1) as f64 * WRAP_SEGMENT_LENGTH).powi(2) / margin;
            n
        };
        if n < 2 {
            break;
        }
        if n != n_cached {
            n_cached = n;
            t = 1.0 / n as f64;
            let w1 = rotate(&a, t * turn);
            let w2 = rotate(&a, (1.0 - t) * turn);
            hw1 = (w1 - a).norm();
            hw2 = (w2 - b).norm();
            let (d1, d2) = (w1 - p1.xy(), w2 - p2.xy());
            let (n1, n2) = (d1.norm_squared(), d2.norm_squared());
            if n1 < 1e-12 || n2 < 1e-12 || hw1 < 1e-12 || hw2 < 1e-12 {
                break;
            }
            s1 = (a - p1.xy()).dot(&d1) / n1;
            s2 = (b - p2.xy()).dot(&d2) / n2;
        }
        // tangent point 1: u = r1 - p1, v = w - r1
        let wz = z1 + t * axial;
        let (uz, vz) = (z1 - p1.z, wz - z1);
        let c1 = uz * vz + h1 * hw1;
        let sine1 = (h1 * vz - uz * hw1).abs();
        let adjust1 = c1 <= 0.0 || sine1 > tan_t * c1;
        if adjust1 && (wz - p1.z).abs() < 1e-12 {
            break; // OpenSim's generator segment would be a point
        }
        let new_z1 = if adjust1 {
            z1 + 1.5 * (p1.z + s1 * (wz - p1.z) - z1)
        } else {
            z1
        };
        // tangent point 2: w2 from the adjusted r1 with the old rise
        let w2z = new_z1 + (1.0 - t) * axial;
        let (uz, vz) = (z2 - p2.z, w2z - z2);
        let c2 = uz * vz + h2 * hw2;
        let sine2 = (h2 * vz - uz * hw2).abs();
        let adjust2 = c2 <= 0.0 || sine2 > tan_t * c2;
        if adjust2 && (w2z - p2.z).abs() < 1e-12 {
            break;
        }
        let new_z2 = if adjust2 {
            z2 + 1.5 * (p2.z + s2 * (w2z - p2.z) - z2)
        } else {
            z2
        };
        if !(adjust1 || adjust2) || !(new_z1.is_finite() && new_z2.is_finite()) {
            // OpenSim's loop would adjust neither point here either when both tests pass by a
            // margin and its sample count is ours (the length clearly inside n's band)
            settled = !(adjust1 || adjust2)
                && sine1 <= tan_settled * c1
                && sine2 <= tan_settled * c2
                && length2 > lo2
                && length2 < hi2;
            break;
        }
        // a step more than STEP_GROWTH times the first one: the iteration is not contracting
        // here (it may diverge and amplify rounding); OpenSim's loop takes it from here. (The
        // steps need not shrink monotonically: they grow for a while when one tangent point
        // stops adjusting and the other carries on, or while the coupling turns them.)
        let step = (new_z1 - z1).abs() + (new_z2 - z2).abs();
        if step > max_step {
            break;
        }
        if max_step == f64::INFINITY {
            max_step = STEP_GROWTH * step;
        }
        z1 = new_z1;
        z2 = new_z2;
        *iterations += 1;
    }
    res.r1.z = z1;
    res.r2.z = z2;
    settled
}

/// OpenSim's `_adjust_tangent_point`: when the straight line `pt -> r` and the helix `r -> w`
/// leave `r` at axial angles differing by more than [`TANGENCY_THRESHOLD`], move `r` 1.5 times
/// towards the intersection of the line `pt -> w` with the generator through `r`.
fn adjust_tangent_point(pt: &P3, r: &mut P3, w: &P3) -> bool {
    let dn = axis_dir();
    let alpha = unit_or_zero(&(*r - pt)).dot(&dn).acos();
    let omega = unit_or_zero(&(w - *r)).dot(&dn).acos();
    if (alpha - omega).abs() > TANGENCY_THRESHOLD {
        let (pt_a, _) = closest_point_on_line(pt, r, &dn);
        let (w_a, _) = closest_point_on_line(w, r, &dn);
        let target =
            intersect_lines(pt, w, &pt_a, &w_a).map_or(P3::repeat(f64::NAN), |c| c.on_second);
        *r += 1.5 * (target - *r);
        true
    } else {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(p1: &P3, p2: &P3, w: &WrapResult) -> f64 {
        (w.r1 - p1).norm() + w.wrap_path_length + (p2 - w.r2).norm()
    }

    /// The tangent points from (x, y) to the unit circle: angles atan2(y, x) +- acos(r / d).
    fn tangent_angles(x: f64, y: f64, r: f64) -> (f64, f64) {
        let (th, a) = (y.atan2(x), (r / x.hypot(y)).acos());
        (th - a, th + a)
    }

    #[test]
    fn symmetric_planar_wrap_has_the_closed_form() {
        // P = (-d, e, z0), S = (d, e, z0): wraps over +y, tangents mirror images, arc r * angle
        let (r, d, e, z0) = (1.0, 3.0, 0.3, 0.2);
        let (p1, p2) = (P3::new(-d, e, z0), P3::new(d, e, z0));
        for (single, vis) in [(true, false), (true, true), (false, true)] {
            let (act, w, flag) = wrap_line_with_visualization(
                r,
                4.0,
                Quadrant::All,
                &p1,
                &p2,
                &WrapResult::reset(),
                single,
                vis,
            );
            assert_eq!((act, flag), (Action::MandatoryWrap, true));
            let (up, _) = tangent_angles(-d, e, r); // the upper tangent point of P
            let t1 = P3::new(r * up.cos(), r * up.sin(), z0);
            let t2 = P3::new(-t1.x, t1.y, z0);
            assert!(
                (w.r1 - t1).norm() < 1e-14 && (w.r2 - t2).norm() < 1e-14,
                "{:?}",
                w.r1
            );
            let arc = r * (2.0 * up - PI);
            assert!((w.wrap_path_length - arc).abs() < 1e-14);
            let lt = (d * d + e * e - r * r).sqrt();
            assert!((total(&p1, &p2, &w) - (2.0 * lt + arc)).abs() < 1e-13);
            // the wrap points follow the arc on the surface, from r1
            assert!((w.wrap_pts[0] - t1).norm() < 1e-14);
            assert!(w
                .wrap_pts
                .iter()
                .all(|q| (q.xy().norm() - r).abs() < 1e-12 && q.y > 0.0));
            let n = if single && !vis {
                2
            } else {
                (arc / 0.002) as usize
            };
            assert_eq!(w.wrap_pts.len(), n);
        }
    }

    #[test]
    fn a_constrained_quadrant_forces_the_other_side() {
        // the same segment constrained to -y goes under the cylinder, between the lower
        // tangent points, although neither end is on the -y side
        let (r, d, e, z0) = (1.0, 3.0, 0.3, 0.2);
        let (p1, p2) = (P3::new(-d, e, z0), P3::new(d, e, z0));
        let (act, w, flag) =
            wrap_line(r, 4.0, Quadrant::NegY, &p1, &p2, &WrapResult::reset(), true);
        assert_eq!((act, flag), (Action::Wrapped, true));
        let (_, low) = tangent_angles(-d, e, r);
        let t1 = P3::new(r * low.cos(), r * low.sin(), z0);
        let t2 = P3::new(-t1.x, t1.y, z0);
        assert!((w.r1 - t1).norm() < 1e-14 && (w.r2 - t2).norm() < 1e-14);
        let arc = r * (3.0 * PI - 2.0 * low);
        assert!(
            (w.wrap_path_length - arc).abs() < 1e-13,
            "{} {arc}",
            w.wrap_path_length
        );
        // the +y quadrant gives the unconstrained answer, but merely "wrapped"
        let (act, wy, _) = wrap_line(r, 4.0, Quadrant::PosY, &p1, &p2, &WrapResult::reset(), true);
        let (_, wa, _) = wrap_line(r, 4.0, Quadrant::All, &p1, &p2, &WrapResult::reset(), true);
        assert_eq!(act, Action::MandatoryWrap);
        assert!((wy.r1 - wa.r1).norm() < 1e-14 && (wy.r2 - wa.r2).norm() < 1e-14);
    }

    #[test]
    fn misses_inside_and_beyond_the_ends() {
        let prev = WrapResult::reset();
        let w = |p1: P3, p2: P3| wrap_line(1.0, 1.0, Quadrant::All, &p1, &p2, &prev, true).0;
        assert_eq!(
            w(P3::new(-3.0, 1.5, 0.1), P3::new(3.0, 1.5, 0.1)),
            Action::NoWrap
        );
        assert_eq!(
            w(P3::new(0.5, 0.0, 0.1), P3::new(3.0, 0.0, 0.1)),
            Action::InsideRadius
        );
        // parallel to the axis
        assert_eq!(
            w(P3::new(2.0, 0.0, -1.0), P3::new(2.0, 0.0, 1.0)),
            Action::NoWrap
        );
        // crossing the axis line beyond the displayed length: tangent points out of range
        assert_eq!(
            w(P3::new(-3.0, 0.1, 2.0), P3::new(3.0, 0.1, 2.1)),
            Action::NoWrap
        );
    }

    /// Every quadrant a wrap can be constrained to.
    const QUADRANTS: [Quadrant; 7] = [
        Quadrant::All,
        Quadrant::PosX,
        Quadrant::NegX,
        Quadrant::PosY,
        Quadrant::NegY,
        Quadrant::PosZ,
        Quadrant::NegZ,
    ];

    /// Uniform numbers in [0, 1) from a xorshift generator seeded with `seed` (reproducible cases).
    fn xorshift(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// The path variant (tangent heights iterated alone, helix not sampled) gives OpenSim's loop's
    /// action, tangent points and length, over many segments around cylinders of every quadrant,
    /// with the tangent-point adjustment of several wraps (single_wrap false) doing up to 100
    /// restarts.
    #[test]
    fn unsampled_wrap_equals_opensims_loop() {
        let mut rnd = xorshift(0x2545_f491_4f6c_dd1du64);
        let quadrants = &QUADRANTS[..5]; // All and the x and y sides
        let (mut wrapped, mut adjusted, mut ill) = (0, 0, 0);
        for k in 0..4000 {
            let r = 0.02 + 0.04 * rnd();
            let mut pt = || {
                let (a, d) = (2.0 * PI * rnd(), r * (1.2 + 4.0 * rnd()));
                P3::new(d * a.cos(), d * a.sin(), 0.3 * (rnd() - 0.5))
            };
            let (p1, p2) = (pt(), pt());
            let q = quadrants[k % quadrants.len()];
            let single = k % 7 == 0;
            let prev = WrapResult::reset();
            let (a0, w0, f0) = wrap_line(r, 0.4, q, &p1, &p2, &prev, single);
            let (a1, w1, f1) = wrap_line_unsampled(r, 0.4, q, &p1, &p2, &prev, single);
            assert_eq!((a0, f0), (a1, f1), "case {k}");
            if !f0 {
                continue;
            }
            wrapped += 1;
            assert!(w1.wrap_pts.is_empty() && !w0.wrap_pts.is_empty());
            let (_, w_plain, _) = wrap_line(r, 0.4, q, &p1, &p2, &prev, true);
            if (w_plain.r1 - w0.r1).norm() > 1e-9 {
                adjusted += 1;
            }
            let e = (w0.r1 - w1.r1)
                .norm()
                .max((w0.r2 - w1.r2).norm())
                .max((w0.wrap_path_length - w1.wrap_path_length).abs());
            if e >= 1e-12 {
                // where OpenSim's loop itself is ill-conditioned (an input moved by 1e-16 m moves
                // its result by more than 1e-12 m: a slowly converging adjustment stopped by its
                // threshold or its 100 restarts), the two agree to that sensitivity
                let mut sens: f64 = 0.0;
                for (d1, d2) in [(1e-16, 0.0), (-1e-16, 0.0), (0.0, 1e-16), (0.0, -1e-16)] {
                    let (q1, q2) = (p1 + P3::new(0.0, 0.0, d1), p2 + P3::new(0.0, 0.0, d2));
                    let (_, w, _) = wrap_line(r, 0.4, q, &q1, &q2, &prev, single);
                    sens = sens.max((w.r1 - w0.r1).norm()).max((w.r2 - w0.r2).norm());
                }
                assert!(
                    sens > 1e-12 && e < 10.0 * sens,
                    "case {k}: {e:e} (sensitivity {sens:e})"
                );
                ill += 1;
            }
        }
        assert!(
            wrapped > 1000 && adjusted > 300 && ill * 100 < adjusted,
            "{wrapped} {adjusted} {ill}"
        );
    }

    /// The cheap rejection never decides a segment `wrap_line` would wrap, and when it decides,
    /// it gives `wrap_line`'s action: 100,000 random segments around cylinders of every quadrant, with
    /// end points inside, near the surface, far away, lines grazing the surface (distance
    /// r (1 +- 1e-12 .. 1e-3)), nearly parallel to the axis and crossing it beyond the length.
    #[test]
    fn rejection_agrees_with_wrap_line() {
        let mut rnd = xorshift(0x9e37_79b9_7f4a_7c15u64);
        let quadrants = QUADRANTS;
        let prev = WrapResult::reset();
        let (mut decided, mut inside, mut constrained, mut wrapped, mut grazing) = (0, 0, 0, 0, 0);
        for k in 0..100_000 {
            let r = 0.005 + 0.05 * rnd();
            let length = 0.02 + 0.3 * rnd();
            let q = quadrants[k % quadrants.len()];
            let kind = (k / quadrants.len()) % 5;
            let mut pt = |scale: f64| {
                let (a, d) = (2.0 * PI * rnd(), r * (0.5 + scale * rnd()));
                P3::new(d * a.cos(), d * a.sin(), length * (2.0 * rnd() - 1.0))
            };
            let (p1, p2) = match kind {
                // anywhere around, some inside
                0 => (pt(6.0), pt(6.0)),
                // a line at distance r (1 + e) from the axis, e of either sign down to 1e-12
                1 | 2 => {
                    let e =
                        (if rnd() < 0.5 { -1.0 } else { 1.0 }) * 10f64.powf(-12.0 + 9.0 * rnd());
                    let (a, b) = (2.0 * PI * rnd(), 2.0 * PI * rnd());
                    let foot = P3::new(r * (1.0 + e) * a.cos(), r * (1.0 + e) * a.sin(), 0.0);
                    // a direction perpendicular to the foot, tilted out of the plane
                    let tilt = if kind == 1 {
                        0.5 * (rnd() - 0.5)
                    } else {
                        3.0 * (rnd() - 0.5)
                    };
                    let dir = P3::new(-a.sin() * b.cos(), a.cos() * b.cos(), tilt);
                    let (s1, s2) = (-0.2 * rnd() - 0.001, 0.2 * rnd() + 0.001);
                    let zc = length * (rnd() - 0.5);
                    let c = foot + P3::new(0.0, 0.0, zc);
                    grazing += 1;
                    (c + s1 * dir, c + s2 * dir)
                }
                // nearly parallel to the axis
                3 => {
                    let p = pt(3.0);
                    let d = P3::new(1e-6 * (rnd() - 0.5), 1e-6 * (rnd() - 0.5), 0.1);
                    (p, p + d)
                }
                // beyond the cylinder's ends, crossing the axis line
                _ => {
                    let (a, b) = (pt(4.0), pt(4.0));
                    let dz = length * (0.6 + rnd()) * if rnd() < 0.5 { -1.0 } else { 1.0 };
                    (a + P3::new(0.0, 0.0, dz), b + P3::new(0.0, 0.0, dz))
                }
            };
            let single = k % 3 == 0;
            if let Some(a) = reject(r, q, &p1, &p2) {
                // OpenSim's algorithm itself (sampled helix, tangent adjustment)
                let (action, _, flag) = wrap_line(r, length, q, &p1, &p2, &prev, single);
                assert_eq!((a, flag), (action, false), "case {k}: {p1:?} {p2:?} {q:?}");
                decided += 1;
                inside += usize::from(a == Action::InsideRadius);
                constrained += usize::from(q != Quadrant::All && a == Action::NoWrap);
            } else {
                // (the path variant: the same action, see unsampled_wrap_equals_opensims_loop)
                let (action, _, _) = wrap_line_unsampled(r, length, q, &p1, &p2, &prev, single);
                wrapped += usize::from(matches!(action, Action::Wrapped | Action::MandatoryWrap));
            }
        }
        // the rejection decides many segments of each kind, and many others wrap
        assert!(
            decided > 20_000 && inside > 5_000 && constrained > 5_000 && wrapped > 15_000,
            "{decided} {inside} {constrained} {wrapped} {grazing}"
        );
    }

    #[test]
    fn helical_wrap_is_symmetric_and_nearly_tangent() {
        // P = (-d, e, -h), S = (d, e, h): the wrap is point-symmetric about the y axis
        let (p1, p2) = (P3::new(-0.3, 0.02, -0.1), P3::new(0.3, 0.02, 0.1));
        let (act, w, _) = wrap_line(
            0.05,
            1.0,
            Quadrant::All,
            &p1,
            &p2,
            &WrapResult::reset(),
            false,
        );
        assert_eq!(act, Action::MandatoryWrap);
        let mirrored = P3::new(-w.r2.x, w.r2.y, -w.r2.z);
        assert!((w.r1 - mirrored).norm() < 1e-12, "{:?} {:?}", w.r1, w.r2);
        assert!(total(&p1, &p2, &w) > (p2 - p1).norm());
        // after the adjustment the straight line meets the helix within 0.1 degree (axially)
        let alpha = (w.r1 - p1).normalize().z.acos();
        let omega = (w.wrap_pts[1] - w.r1).normalize().z.acos();
        assert!((alpha - omega).abs() <= TANGENCY_THRESHOLD);
    }
}
