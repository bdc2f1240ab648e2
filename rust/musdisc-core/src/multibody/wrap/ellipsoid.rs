//! OpenSim 4.6's WrapEllipsoid (every quadrant and wrap method). Not implemented yet: never wraps.
use super::{Action, Method, Quadrant, WrapResult};
use crate::geom::P3;

/// OpenSim's `WrapEllipsoid::wrapLine` in the ellipsoid's frame (semi-axes along x, y, z).
pub fn wrap_line(
    _dimensions: [f64; 3],
    _quadrant: Quadrant,
    _method: Method,
    _p1: &P3,
    _p2: &P3,
    previous: &WrapResult,
) -> (Action, WrapResult, bool) {
    (Action::NoWrap, previous.clone(), false)
}
