//! OpenSim 4.6's WrapSphere (every quadrant). Not implemented yet: never wraps.
use super::{Action, Quadrant, WrapResult};
use crate::geom::P3;

/// OpenSim's `WrapSphere::wrapLine` in the sphere's frame (centred at the origin).
pub fn wrap_line(
    _radius: f64,
    _quadrant: Quadrant,
    _p1: &P3,
    _p2: &P3,
    previous: &WrapResult,
) -> (Action, WrapResult, bool) {
    (Action::NoWrap, previous.clone(), false)
}
