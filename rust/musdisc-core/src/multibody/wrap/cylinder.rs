//! OpenSim 4.6's WrapCylinder (every quadrant). Not implemented yet: never wraps.
use super::{Action, Quadrant, WrapResult};
use crate::geom::P3;

/// OpenSim's `WrapCylinder::wrapLine` in the cylinder's frame (axis z, centred, `length` along z).
pub fn wrap_line(
    _radius: f64,
    _length: f64,
    _quadrant: Quadrant,
    _p1: &P3,
    _p2: &P3,
    previous: &WrapResult,
    _single_wrap: bool,
) -> (Action, WrapResult, bool) {
    (Action::NoWrap, previous.clone(), false)
}
