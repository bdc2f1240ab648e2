//! Wrapping surfaces: where a muscle path goes around bone.
//!
//! * [`geodesic`]: musdisc's exact shortest path of a segment over an infinite cylinder
//!   (`wrapping = "geodesic"`);
//! * [`cylinder`], [`sphere`], [`ellipsoid`], [`torus`]: OpenSim 4.6's WrapCylinder, WrapSphere,
//!   WrapEllipsoid and WrapTorus, each its `wrapLine` algorithm (the default, `"opensim"`), with
//!   `math` the helpers of OpenSim's WrapMath.
//!
//! Every `wrap_line` works in the wrap object's own frame (OpenSim's `_pose`): the two path points
//! `p1`, `p2` (m) in, an [`Action`] and a [`WrapResult`] (tangent points `r1`, `r2`, the surface
//! points between them and the length along the surface) out.
pub mod cylinder;
pub mod ellipsoid;
pub mod geodesic;
pub(crate) mod math;
pub mod sphere;
pub mod torus;

use crate::geom::P3;

/// OpenSim's `WrapObject::WrapQuadrant`: the side of the object a path is constrained to
/// (`quadrant` "all", "-x", "+x", "-y", "+y", "-z", "+z").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quadrant {
    All,
    NegX,
    PosX,
    NegY,
    PosY,
    NegZ,
    PosZ,
}

impl Quadrant {
    /// A quadrant by the names OpenSim 4.6 accepts ("all", "-x", "x", "+x", ... in either case;
    /// "Unassigned" or empty: all), or None.
    pub fn parse(name: &str) -> Option<Quadrant> {
        Some(match name {
            "all" | "ALL" | "All" | "Unassigned" | "" => Quadrant::All,
            "-x" | "-X" => Quadrant::NegX,
            "x" | "+x" | "X" | "+X" => Quadrant::PosX,
            "-y" | "-Y" => Quadrant::NegY,
            "y" | "+y" | "Y" | "+Y" => Quadrant::PosY,
            "-z" | "-Z" => Quadrant::NegZ,
            "z" | "+z" | "Z" | "+Z" => Quadrant::PosZ,
            _ => return None,
        })
    }

    /// The wrap axis (0, 1, 2 for x, y, z) and sign (-1, 0 for all quadrants, +1), as OpenSim's
    /// `WrapObject::setupQuadrant` sets `_wrapAxis` and `_wrapSign`.
    pub fn axis_and_sign(self) -> (usize, i32) {
        match self {
            Quadrant::All => (0, 0),
            Quadrant::NegX => (0, -1),
            Quadrant::PosX => (0, 1),
            Quadrant::NegY => (1, -1),
            Quadrant::PosY => (1, 1),
            Quadrant::NegZ => (2, -1),
            Quadrant::PosZ => (2, 1),
        }
    }
}

/// OpenSim's `WrapObject::WrapAction`: the outcome of wrapping one path segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// the segment does not touch the object
    NoWrap,
    /// one or both path points are inside the object
    InsideRadius,
    /// wrapped, but another segment may wrap with a smaller length change
    Wrapped,
    /// wrapped and must be used (the segment intersects the object)
    MandatoryWrap,
}

/// The wrap method of a PathWrap over an ellipsoid (OpenSim's `PathWrap::WrapMethod`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Hybrid,
    Midpoint,
    Axial,
}

impl Method {
    /// A method by OpenSim's names, in any case ("Unassigned": hybrid, OpenSim's default), or None.
    pub fn parse(name: &str) -> Option<Method> {
        Some(match name.to_ascii_lowercase().as_str() {
            "hybrid" | "unassigned" => Method::Hybrid,
            "midpoint" => Method::Midpoint,
            "axial" => Method::Axial,
            _ => return None,
        })
    }
}

/// The surface of a wrap object, in its own frame (dimensions in metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// axis along z, centred at the origin, `length` along z
    Cylinder {
        radius: f64,
        length: f64,
    },
    Sphere {
        radius: f64,
    },
    /// semi-axes along x, y, z
    Ellipsoid {
        dimensions: [f64; 3],
    },
    /// about the z axis: `outer_radius` to the tube's centre line, `inner_radius` of the tube
    Torus {
        inner_radius: f64,
        outer_radius: f64,
    },
}

/// A wrap object: its surface and the quadrant the path is constrained to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrapObject {
    pub surface: Surface,
    pub quadrant: Quadrant,
}

/// OpenSim's `WrapResult`, in the wrap object's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct WrapResult {
    /// tangent point nearest to p1
    pub r1: P3,
    /// tangent point nearest to p2
    pub r2: P3,
    /// intermediate points some objects use
    pub c1: P3,
    pub sv: P3,
    /// the scale factor some objects normalise by (NaN when unset, as OpenSim)
    pub factor: f64,
    /// points on the surface from r1 to r2
    pub wrap_pts: Vec<P3>,
    /// length along the surface from r1 to r2 (m)
    pub wrap_path_length: f64,
    /// the path has only this wrap object (OpenSim then skips some refinements)
    pub single_wrap: bool,
}

impl WrapResult {
    /// The result a `wrapLine` starts from: the previous wrap's fields as OpenSim copies them in
    /// (tangent points re-scaled by its factor, `c1`, `sv`, the factor), no surface points and
    /// no length yet.
    pub(crate) fn from_previous(previous: &WrapResult) -> Self {
        WrapResult {
            r1: previous.r1 * previous.factor,
            r2: previous.r2 * previous.factor,
            c1: previous.c1,
            sv: previous.sv,
            factor: previous.factor,
            wrap_pts: Vec::new(),
            wrap_path_length: 0.0,
            single_wrap: previous.single_wrap,
        }
    }

    /// The state of a PathWrap that has not wrapped yet (OpenSim's `PathWrap::resetPreviousWrap`).
    pub fn reset() -> Self {
        let ninf = P3::repeat(f64::NEG_INFINITY);
        WrapResult {
            r1: ninf,
            r2: ninf,
            c1: ninf,
            sv: ninf,
            factor: f64::NAN,
            wrap_pts: Vec::new(),
            wrap_path_length: 0.0,
            single_wrap: false,
        }
    }
}

/// OpenSim's `wrapLine` of `object` for the segment p1 -> p2 (both in the object's frame):
/// the outcome, the result and OpenSim's `aFlag` (true when the result holds tangent points).
/// `previous` is the PathWrap's previous result (use [`WrapResult::reset`] for none).
pub fn wrap_line(
    object: &WrapObject,
    method: Method,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
) -> (Action, WrapResult, bool) {
    match object.surface {
        Surface::Cylinder { radius, length } => cylinder::wrap_line(
            radius,
            length,
            object.quadrant,
            p1,
            p2,
            previous,
            single_wrap,
        ),
        Surface::Sphere { radius } => sphere::wrap_line(radius, object.quadrant, p1, p2, previous),
        Surface::Ellipsoid { dimensions } => {
            ellipsoid::wrap_line(dimensions, object.quadrant, method, p1, p2, previous)
        }
        Surface::Torus {
            inner_radius,
            outer_radius,
        } => torus::wrap_line(
            inner_radius,
            outer_radius,
            object.quadrant,
            p1,
            p2,
            previous,
            single_wrap,
        ),
    }
}

/// The outcome of [`wrap_line`] for a segment that cannot wrap, decided cheaply
/// ([`cylinder::reject`]): `Some(InsideRadius)` or `Some(NoWrap)` exactly when [`wrap_line`]
/// would return it, `None` when only [`wrap_line`] can tell (always, for objects other than
/// cylinders).
pub(crate) fn reject(object: &WrapObject, p1: &P3, p2: &P3) -> Option<Action> {
    match object.surface {
        Surface::Cylinder { radius, .. } => cylinder::reject(radius, object.quadrant, p1, p2),
        _ => None,
    }
}

/// [`wrap_line`] as a path's length and moment arms need it: the same action, tangent points,
/// length and flag, and whether the result has surface points (`!wrap_pts.is_empty()` of
/// [`wrap_line`]); a cylinder's helix is not sampled ([`cylinder::wrap_line_unsampled`], whose
/// result has surface points exactly when its flag is set) and `wrap_pts` may stay empty.
pub(crate) fn wrap_line_for_path(
    object: &WrapObject,
    method: Method,
    p1: &P3,
    p2: &P3,
    previous: &WrapResult,
    single_wrap: bool,
) -> (Action, WrapResult, bool, bool) {
    match object.surface {
        Surface::Cylinder { radius, length } => {
            let (action, res, flag) = cylinder::wrap_line_unsampled(
                radius,
                length,
                object.quadrant,
                p1,
                p2,
                previous,
                single_wrap,
            );
            (action, res, flag, flag)
        }
        _ => {
            let (action, res, flag) = wrap_line(object, method, p1, p2, previous, single_wrap);
            let surface = !res.wrap_pts.is_empty();
            (action, res, flag, surface)
        }
    }
}
