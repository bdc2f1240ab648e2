//! OpenSim 4.6's WrapTorus. Not implemented yet: never wraps.
use super::{Action, Quadrant, WrapResult};
use crate::geom::P3;

/// OpenSim's `WrapTorus::wrapLine` in the torus's frame (about z).
pub fn wrap_line(
    _inner_radius: f64,
    _outer_radius: f64,
    _quadrant: Quadrant,
    _p1: &P3,
    _p2: &P3,
    previous: &WrapResult,
) -> (Action, WrapResult, bool) {
    (Action::NoWrap, previous.clone(), false)
}
