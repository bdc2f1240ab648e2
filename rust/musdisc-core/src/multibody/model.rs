//! The immutable description of an OpenSim-style model: the JSON it comes as (written by
//! `musdisc.io.osim.read_osim`), and the [`Model`] built from it once (joints in topological
//! order from ground, joint axes and their functions, muscle paths with their wraps, and the
//! coordinates each body's pose and each muscle's length depend on).
//!
//! Every joint is a spatial transform of up to six axes (CustomJoint; Pin, Ball, Free and Weld
//! joints are converted to it). Path points are fixed, conditional (active while their
//! coordinate is within its range) or moving (location components are functions of their
//! coordinates). The algorithms that evaluate a model are in [`super::kinematics`] and
//! [`super::dynamics`].
use super::functions::{Function, FunctionSpec};
use super::wrap::{Method, Quadrant, Surface, WrapObject};
use crate::error::KinematicsError;
use crate::geom::{homogeneous, rigid_inverse, P3};
use nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
pub struct BodySpec {
    pub name: String,
    #[serde(default)]
    pub mass: f64,
    #[serde(default)]
    pub com: [f64; 3],
    #[serde(default)]
    pub inertia: [f64; 6],
}

#[derive(Debug, Clone, Deserialize)]
pub struct CoordinateSpec {
    pub name: String,
    #[serde(default)]
    pub joint: usize,
    #[serde(default)]
    pub default: f64,
    #[serde(default = "wide")]
    pub range: [f64; 2],
    #[serde(default)]
    pub locked: bool,
    #[serde(default)]
    pub clamped: bool,
    #[serde(default)]
    pub motion_type: String,
}

fn wide() -> [f64; 2] {
    [f64::NEG_INFINITY, f64::INFINITY]
}

#[derive(Debug, Clone, Default, Deserialize)]
pub struct FrameSpec {
    #[serde(default)]
    pub translation: [f64; 3],
    #[serde(default)]
    pub orientation: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
pub struct AxisSpec {
    pub kind: String,
    pub axis: [f64; 3],
    #[serde(default)]
    pub coordinates: Vec<usize>,
    pub function: FunctionSpec,
}

#[derive(Debug, Clone, Deserialize)]
pub struct JointSpec {
    pub name: String,
    #[serde(rename = "type", default)]
    pub kind: String,
    pub parent: usize,
    pub child: usize,
    #[serde(default)]
    pub parent_offset: FrameSpec,
    #[serde(default)]
    pub child_offset: FrameSpec,
    #[serde(default)]
    pub axes: Vec<AxisSpec>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct PointSpec {
    #[serde(default)]
    pub name: String,
    #[serde(rename = "type", default = "fixed")]
    pub kind: String,
    pub body: usize,
    #[serde(default)]
    pub frame_offset: Option<FrameSpec>,
    #[serde(default)]
    pub location: [f64; 3],
    #[serde(default)]
    pub coordinate: Option<usize>,
    #[serde(default)]
    pub range: Option<[f64; 2]>,
    #[serde(default)]
    pub x: Option<FunctionSpec>,
    #[serde(default)]
    pub y: Option<FunctionSpec>,
    #[serde(default)]
    pub z: Option<FunctionSpec>,
    #[serde(default)]
    pub x_coordinate: Option<usize>,
    #[serde(default)]
    pub y_coordinate: Option<usize>,
    #[serde(default)]
    pub z_coordinate: Option<usize>,
}

fn fixed() -> String {
    "fixed".into()
}

#[derive(Debug, Clone, Deserialize)]
pub struct MuscleSpec {
    pub name: String,
    #[serde(default)]
    pub class: String,
    #[serde(default)]
    pub max_isometric_force: f64,
    #[serde(default)]
    pub optimal_fiber_length: f64,
    #[serde(default)]
    pub tendon_slack_length: f64,
    #[serde(default)]
    pub pennation_angle: f64,
    pub points: Vec<PointSpec>,
    /// wrapping cylinders the path goes over, in order (see [`super::wrap`])
    #[serde(default)]
    pub wraps: Vec<WrapSpec>,
}

/// A wrap object fixed to `body` that a path wraps over (one PathWrap of the path, in order):
/// its frame (`offset`: translation and body-fixed X-Y-Z rotation in the body frame), its surface
/// (`type` WrapCylinder, WrapSphere, WrapEllipsoid or WrapTorus with the dimensions that type has,
/// metres), the `quadrant` it constrains the path to, whether it is `active`, the PathWrap's
/// `method` and its `range` of path points (1-based over the path's points, -1 for the ends).
#[derive(Debug, Clone, Deserialize)]
pub struct WrapSpec {
    #[serde(default)]
    pub name: String,
    pub body: usize,
    pub offset: FrameSpec,
    #[serde(rename = "type", default = "cylinder_type")]
    pub kind: String,
    #[serde(default)]
    pub radius: f64,
    #[serde(default = "one")]
    pub length: f64,
    #[serde(default)]
    pub dimensions: [f64; 3],
    #[serde(default)]
    pub inner_radius: f64,
    #[serde(default)]
    pub outer_radius: f64,
    #[serde(default = "all_quadrants")]
    pub quadrant: String,
    #[serde(default = "yes")]
    pub active: bool,
    #[serde(default = "hybrid")]
    pub method: String,
    #[serde(default = "whole_path")]
    pub range: [i64; 2],
}

fn cylinder_type() -> String {
    "WrapCylinder".into()
}
fn one() -> f64 {
    1.0
}
fn all_quadrants() -> String {
    "all".into()
}
fn yes() -> bool {
    true
}
fn hybrid() -> String {
    "hybrid".into()
}
fn whole_path() -> [i64; 2] {
    [-1, -1]
}

/// A CoordinateCouplerConstraint: the `dependent` coordinate equals `scale` x `function` of the
/// `independent` one wherever a pose is set.
#[derive(Debug, Clone, Deserialize)]
pub struct CouplerSpec {
    #[serde(default)]
    pub name: String,
    pub dependent: usize,
    pub independent: Vec<usize>,
    pub function: FunctionSpec,
    #[serde(default = "one")]
    pub scale: f64,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ModelSpec {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub gravity: Option<[f64; 3]>,
    pub bodies: Vec<BodySpec>,
    pub coordinates: Vec<CoordinateSpec>,
    pub joints: Vec<JointSpec>,
    #[serde(default)]
    pub muscles: Vec<MuscleSpec>,
    /// CoordinateCouplerConstraints, applied in order
    #[serde(default)]
    pub couplers: Vec<CouplerSpec>,
    /// how paths wrap: "opensim" (default: OpenSim 4.6's algorithms) or "geodesic" (the exact
    /// shortest path over cylinders)
    #[serde(default)]
    pub wrapping: String,
}

/// 4x4 homogeneous transform of an offset frame (translation, XYZ body-fixed Euler angles).
pub fn frame_matrix(f: &FrameSpec) -> Matrix4<f64> {
    let [x, y, z] = f.orientation;
    let r = Rotation3::from_axis_angle(&Vector3::x_axis(), x)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), y)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), z);
    homogeneous(r.matrix(), &Vector3::from(f.translation))
}

#[derive(Debug, Clone)]
pub(super) struct Axis {
    pub(super) rotation: bool,
    pub(super) axis: P3,
    pub(super) coord: Option<usize>,
    /// the index of `coord` in its joint's `coords` (`usize::MAX` without a coordinate)
    pub(super) slot: usize,
    pub(super) f: Function,
    /// what the axis does at every pose when its function is constant (precomputed once)
    pub(super) fixed: FixedAxis,
    /// whether the function is the identity (Linear, slope 1, intercept 0: value x, slope 1)
    pub(super) identity: bool,
    /// for a rotation about a coordinate axis (exactly x, y or z): its index
    pub(super) principal: Option<usize>,
}

/// An axis whose function is constant: nothing (a zero angle or translation, exactly the
/// identity), a constant rotation matrix or a constant translation.
#[derive(Debug, Clone)]
pub(super) enum FixedAxis {
    Varies,
    Nothing,
    Rotation(Matrix3<f64>),
    Translation(P3),
}

#[derive(Debug, Clone)]
pub(super) struct Joint {
    pub(super) parent: usize,
    pub(super) child: usize,
    pub(super) x_po: Matrix4<f64>,
    pub(super) x_co_inv: Matrix4<f64>,
    /// `x_po` and `x_co_inv` as rotation and translation; whether `x_co_inv` is the identity
    pub(super) po_r: Matrix3<f64>,
    pub(super) po_t: P3,
    pub(super) co_r: Matrix3<f64>,
    pub(super) co_t: P3,
    pub(super) co_identity: bool,
    pub(super) axes: Vec<Axis>,
    /// coordinates this joint's transform depends on (in index order: OpenSim's mobility order)
    pub(super) coords: Vec<usize>,
    /// an OpenSim CustomJoint (a Simbody FunctionBased mobilizer)
    pub(super) custom: bool,
    /// index of the ground twist of `coords[0]` at this joint (`coords[i]`: `twist0 + i`)
    pub(super) twist0: usize,
}

#[derive(Debug, Clone)]
pub(super) enum PointKind {
    Fixed,
    Conditional {
        coord: usize,
        range: [f64; 2],
    },
    Moving {
        f: Box<[Option<(Function, usize)>; 3]>,
    },
}

#[derive(Debug, Clone)]
pub(super) struct Point {
    pub(super) body: usize,
    /// location in the body frame (through the point's offset frame); moving components replaced
    pub(super) offset: Matrix4<f64>,
    pub(super) location: P3,
    /// the location in the body frame (through the offset frame), for fixed points
    pub(super) local: P3,
    pub(super) kind: PointKind,
    /// the body's index among the bodies of the point's path (`Path::body_slot`)
    pub(super) slot: usize,
}

#[derive(Debug, Clone)]
pub(super) struct Wrap {
    /// the wrap object's index among the model's wrap objects (two PathWraps may share one)
    pub(super) object_id: usize,
    pub(super) body: usize,
    /// the wrap object's frame in the body frame, and its inverse
    pub(super) frame: Matrix4<f64>,
    pub(super) inverse: Matrix4<f64>,
    pub(super) object: WrapObject,
    pub(super) method: Method,
    pub(super) active: bool,
    /// first and last path point (0-based, over every point of the path) it may wrap between
    pub(super) range: (usize, usize),
}

/// How paths wrap (see [`ModelSpec::wrapping`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wrapping {
    OpenSim,
    Geodesic,
}

#[derive(Debug, Clone)]
pub(super) struct Coupler {
    pub(super) dependent: usize,
    pub(super) independent: usize,
    pub(super) f: Function,
    pub(super) scale: f64,
}

#[derive(Debug, Clone)]
pub(super) struct Path {
    pub(super) points: Vec<Point>,
    pub(super) wraps: Vec<Wrap>,
    pub(super) spanned: Vec<usize>,
    /// for each coordinate, its index in `spanned` (the derivative slot of the path's points),
    /// or `usize::MAX` when the muscle does not span it
    pub(super) slot: Vec<usize>,
    /// for each body, its index among the bodies the path's points and wraps are fixed to, or
    /// `usize::MAX`
    pub(super) body_slot: Vec<usize>,
    /// number of bodies the path's points and wraps are fixed to
    pub(super) n_body_slots: usize,
    /// how each spanned coordinate moves the path's bodies (see [`ArmTerm`])
    pub(super) terms: Vec<ArmTerm>,
    /// whether the path has moving points
    pub(super) has_moving: bool,
}

/// One share of a spanned coordinate's moment arm: the ground twist `twist` (one coordinate's
/// motion at one joint) moves the path bodies of `mask` (bits of their body slots); the
/// moment arm of spanned coordinate `s` gains `coef x (omega . M + v . F)` with (M, F) the
/// path's unit-tension wrench on those bodies; `coef` is 1, or the slope of coupler `coupler`
/// (the twist is then the dependent coordinate's, moving with the independent `spanned[s]`).
#[derive(Debug, Clone, Copy)]
pub(super) struct ArmTerm {
    pub(super) s: usize,
    pub(super) twist: usize,
    pub(super) coupler: usize,
    pub(super) mask: u64,
}

/// An immutable kinematic model (the model half of the model/workspace pair).
#[derive(Debug, Clone)]
pub struct Model {
    pub spec: ModelSpec,
    pub(super) joints: Vec<Joint>,
    pub(super) paths: Vec<Path>,
    /// coordinates each body's pose depends on (sorted); an independent coordinate of a coupler
    /// wherever its dependent coordinate is
    pub(super) body_deps: Vec<Vec<usize>>,
    pub(super) couplers: Vec<Coupler>,
    pub(super) wrapping: Wrapping,
    /// number of joint-coordinate twists (see [`Joint::twist0`])
    pub(super) n_twists: usize,
    /// for each body, (coordinate, twist index) of every joint coordinate on its chain to ground,
    /// by coordinate: the twists that move it, each coordinate moving on its own
    pub(super) body_twists: Vec<Vec<(usize, usize)>>,
    /// every (muscle, spanned coordinate) pair, muscle by muscle, and where each muscle's start
    pub(super) pairs: Vec<(usize, usize)>,
    pub(super) pair_start: Vec<usize>,
}

fn kerr(joint: &str, reason: String) -> KinematicsError {
    KinematicsError::Joint {
        joint: joint.into(),
        reason,
    }
}

impl Model {
    pub fn from_json(text: &str) -> Result<Model, KinematicsError> {
        let spec: ModelSpec = serde_json::from_str(text).map_err(|e| KinematicsError::Json {
            message: e.to_string(),
        })?;
        Model::new(spec)
    }

    pub fn new(spec: ModelSpec) -> Result<Model, KinematicsError> {
        let nb = spec.bodies.len();
        let nc = spec.coordinates.len();
        let idx = |what: &str, i: usize, n: usize| -> Result<(), KinematicsError> {
            if i >= n {
                Err(KinematicsError::Index {
                    what: what.into(),
                    index: i,
                    count: n,
                })
            } else {
                Ok(())
            }
        };
        let mut parent_joint: Vec<Option<usize>> = vec![None; nb];
        for (k, j) in spec.joints.iter().enumerate() {
            idx("parent body", j.parent, nb)?;
            idx("child body", j.child, nb)?;
            if let Some(prev) = parent_joint[j.child] {
                return Err(KinematicsError::NotATree {
                    body: spec.bodies[j.child].name.clone(),
                    first: spec.joints[prev].name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_joint[j.child] = Some(k);
        }
        // topological order from ground (body 0)
        let mut order = Vec::with_capacity(spec.joints.len());
        let mut placed = vec![false; nb];
        placed[0] = true;
        loop {
            let before = order.len();
            for (k, j) in spec.joints.iter().enumerate() {
                if !placed[j.child] && placed[j.parent] {
                    placed[j.child] = true;
                    order.push(k);
                }
            }
            if order.len() == before {
                break;
            }
        }
        if order.len() != spec.joints.len() {
            let k = (0..spec.joints.len())
                .find(|k| !order.contains(k))
                .unwrap_or(0);
            return Err(kerr(
                &spec.joints[k].name,
                "is not connected to ground through its parents".into(),
            ));
        }
        let mut joints = Vec::with_capacity(order.len());
        let mut n_twists = 0;
        for &k in &order {
            let j = &spec.joints[k];
            let mut axes = Vec::new();
            let mut coords = Vec::new();
            for (a_i, a) in j.axes.iter().enumerate() {
                let rotation = match a.kind.as_str() {
                    "rotation" => true,
                    "translation" => false,
                    other => {
                        return Err(kerr(
                            &j.name,
                            format!("axis {a_i} has kind {other:?}; use rotation or translation"),
                        ))
                    }
                };
                if a.coordinates.len() > 1 {
                    return Err(kerr(
                        &j.name,
                        format!("axis {a_i} is a function of {} coordinates; only functions of one coordinate are supported", a.coordinates.len()),
                    ));
                }
                let coord = a.coordinates.first().copied();
                if let Some(c) = coord {
                    idx("coordinate", c, nc)?;
                    if !coords.contains(&c) {
                        coords.push(c);
                    }
                }
                let v = Vector3::from(a.axis);
                let n = v.norm();
                if !(n > 0.0 && n.is_finite()) {
                    return Err(kerr(&j.name, format!("axis {a_i} has zero length")));
                }
                let f = Function::from_spec(&a.function);
                let axis = v / n;
                let fixed = if f.is_constant() {
                    let value = f.eval(0.0).0;
                    if value == 0.0 {
                        FixedAxis::Nothing
                    } else if rotation {
                        FixedAxis::Rotation(
                            *Rotation3::from_axis_angle(&Unit::new_unchecked(axis), value).matrix(),
                        )
                    } else {
                        FixedAxis::Translation(axis * value)
                    }
                } else {
                    FixedAxis::Varies
                };
                let identity = matches!(f, Function::Linear(a, b) if a == 1.0 && b == 0.0);
                let principal = (0..3).find(|&k| axis == Vector3::ith(k, 1.0));
                axes.push(Axis {
                    rotation,
                    axis,
                    coord,
                    slot: usize::MAX,
                    f,
                    fixed,
                    identity,
                    principal,
                });
            }
            coords.sort_unstable();
            for a in axes.iter_mut() {
                if let Some(c) = a.coord {
                    a.slot = coords.iter().position(|&cc| cc == c).unwrap_or(usize::MAX);
                }
            }
            let twist0 = n_twists;
            n_twists += coords.len();
            let x_po = frame_matrix(&j.parent_offset);
            let x_co_inv = rigid_inverse(&frame_matrix(&j.child_offset));
            let split = |x: &Matrix4<f64>| -> (Matrix3<f64>, P3) {
                (
                    x.fixed_view::<3, 3>(0, 0).into_owned(),
                    x.fixed_view::<3, 1>(0, 3).into_owned(),
                )
            };
            let ((po_r, po_t), (co_r, co_t)) = (split(&x_po), split(&x_co_inv));
            joints.push(Joint {
                parent: j.parent,
                child: j.child,
                x_po,
                x_co_inv,
                po_r,
                po_t,
                co_r,
                co_t,
                co_identity: x_co_inv == Matrix4::identity(),
                axes,
                coords,
                custom: j.kind == "CustomJoint",
                twist0,
            });
        }
        let mut couplers = Vec::with_capacity(spec.couplers.len());
        for c in &spec.couplers {
            idx(
                &format!("dependent coordinate of coupler {:?}", c.name),
                c.dependent,
                nc,
            )?;
            let [independent] = c.independent[..] else {
                return Err(kerr(
                    &c.name,
                    format!(
                        "the coupler has {} independent coordinates; only couplers of one coordinate are supported",
                        c.independent.len()
                    ),
                ));
            };
            idx(
                &format!("independent coordinate of coupler {:?}", c.name),
                independent,
                nc,
            )?;
            if !c.scale.is_finite() {
                return Err(kerr(
                    &c.name,
                    format!("the coupler's scale factor is {}", c.scale),
                ));
            }
            couplers.push(Coupler {
                dependent: c.dependent,
                independent,
                f: Function::from_spec(&c.function),
                scale: c.scale,
            });
        }
        let mut body_deps: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for j in &joints {
            let mut d = body_deps[j.parent].clone();
            for &c in &j.coords {
                if !d.contains(&c) {
                    d.push(c);
                }
                for k in couplers.iter().filter(|k| k.dependent == c) {
                    if !d.contains(&k.independent) {
                        d.push(k.independent);
                    }
                }
            }
            d.sort_unstable();
            body_deps[j.child] = d;
        }
        // the joints (indices into `joints`) on each body's chain to ground
        let mut ancestors: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for (ji, j) in joints.iter().enumerate() {
            let mut a = ancestors[j.parent].clone();
            a.push(ji);
            ancestors[j.child] = a;
        }
        let wrapping = match spec.wrapping.as_str() {
            "" | "opensim" => Wrapping::OpenSim,
            "geodesic" => Wrapping::Geodesic,
            other => {
                return Err(KinematicsError::Json {
                    message: format!("wrapping {other:?}: use \"opensim\" or \"geodesic\""),
                })
            }
        };
        let mut object_ids: Vec<(usize, String)> = Vec::new();
        let mut paths = Vec::with_capacity(spec.muscles.len());
        for m in &spec.muscles {
            let mut points = Vec::new();
            let mut own: Vec<usize> = Vec::new();
            for p in &m.points {
                idx(&format!("body of a path point of {}", m.name), p.body, nb)?;
                let offset = p
                    .frame_offset
                    .as_ref()
                    .map(frame_matrix)
                    .unwrap_or_else(Matrix4::identity);
                let kind = match p.kind.as_str() {
                    "fixed" => PointKind::Fixed,
                    "conditional" => {
                        let coord = p.coordinate.ok_or_else(|| {
                            kerr(
                                &m.name,
                                format!("conditional point {:?} has no coordinate", p.name),
                            )
                        })?;
                        idx("coordinate", coord, nc)?;
                        own.push(coord);
                        PointKind::Conditional {
                            coord,
                            range: p.range.unwrap_or_else(wide),
                        }
                    }
                    "moving" => {
                        let mk = |f: &Option<FunctionSpec>, c: Option<usize>| -> Result<Option<(Function, usize)>, KinematicsError> {
                            match (f, c) {
                                (Some(f), Some(c)) => {
                                    idx("coordinate", c, nc)?;
                                    Ok(Some((Function::from_spec(f), c)))
                                }
                                (Some(f), None) => Ok(Some((Function::from_spec(f), usize::MAX))),
                                _ => Ok(None),
                            }
                        };
                        let f = [
                            mk(&p.x, p.x_coordinate)?,
                            mk(&p.y, p.y_coordinate)?,
                            mk(&p.z, p.z_coordinate)?,
                        ];
                        for (_, c) in f.iter().flatten() {
                            if *c != usize::MAX {
                                own.push(*c);
                            }
                        }
                        PointKind::Moving { f: Box::new(f) }
                    }
                    other => {
                        return Err(kerr(
                            &m.name,
                            format!("path point {:?} has unknown type {other:?}", p.name),
                        ))
                    }
                };
                let location = Vector3::from(p.location);
                points.push(Point {
                    body: p.body,
                    offset,
                    location,
                    local: (offset * location.push(1.0)).xyz(),
                    kind,
                    slot: usize::MAX,
                });
            }
            let mut wraps = Vec::with_capacity(m.wraps.len());
            for w in &m.wraps {
                idx(
                    &format!("body of wrap {:?} of {}", w.name, m.name),
                    w.body,
                    nb,
                )?;
                let object = wrap_object(w).map_err(|reason| {
                    kerr(&m.name, format!("wrap object {:?}: {reason}", w.name))
                })?;
                let method = Method::parse(&w.method).ok_or_else(|| {
                    kerr(
                        &m.name,
                        format!(
                            "wrap over {:?}: method {:?}; use hybrid, midpoint or axial",
                            w.name, w.method
                        ),
                    )
                })?;
                let n = m.points.len() as i64;
                let (lo, hi) = (w.range[0], w.range[1]);
                let start = if lo < 1 { 0 } else { lo - 1 };
                let end = if hi < 1 { n - 1 } else { hi - 1 };
                if start > end || end >= n {
                    return Err(kerr(
                        &m.name,
                        format!(
                            "wrap over {:?}: range {lo} {hi} is outside the path's {n} points",
                            w.name
                        ),
                    ));
                }
                let key = (w.body, w.name.clone());
                let object_id = match object_ids.iter().position(|k| *k == key) {
                    Some(i) => i,
                    None => {
                        object_ids.push(key);
                        object_ids.len() - 1
                    }
                };
                let frame = frame_matrix(&w.offset);
                let inverse = rigid_inverse(&frame);
                wraps.push(Wrap {
                    object_id,
                    body: w.body,
                    frame,
                    inverse,
                    object,
                    method,
                    active: w.active,
                    range: (start as usize, end as usize),
                });
            }
            // spanned: coordinates that some but not all path bodies depend on, and those of
            // conditional and moving points
            let mut spanned = own;
            let bodies: Vec<usize> = points
                .iter()
                .map(|p| p.body)
                .chain(wraps.iter().map(|w| w.body))
                .collect();
            for &b in &bodies {
                for &c in &body_deps[b] {
                    if bodies.iter().any(|&o| !body_deps[o].contains(&c)) {
                        spanned.push(c);
                    }
                }
            }
            spanned.sort_unstable();
            spanned.dedup();
            let mut slot = vec![usize::MAX; nc];
            for (s, &c) in spanned.iter().enumerate() {
                slot[c] = s;
            }
            let mut body_slot = vec![usize::MAX; nb];
            let mut n_body_slots = 0;
            for &b in &bodies {
                if body_slot[b] == usize::MAX {
                    body_slot[b] = n_body_slots;
                    n_body_slots += 1;
                }
            }
            for p in points.iter_mut() {
                p.slot = body_slot[p.body];
            }
            if n_body_slots > 64 {
                return Err(kerr(
                    &m.name,
                    format!("the path is fixed to {n_body_slots} bodies; at most 64 are supported"),
                ));
            }
            let terms = arm_terms(
                &joints, &couplers, &ancestors, &bodies, &body_slot, &spanned,
            );
            let has_moving = points
                .iter()
                .any(|p| matches!(p.kind, PointKind::Moving { .. }));
            paths.push(Path {
                points,
                wraps,
                spanned,
                slot,
                body_slot,
                n_body_slots,
                terms,
                has_moving,
            });
        }
        let mut pairs = Vec::new();
        let mut pair_start = Vec::with_capacity(paths.len() + 1);
        for (m, p) in paths.iter().enumerate() {
            pair_start.push(pairs.len());
            pairs.extend(p.spanned.iter().map(|&c| (m, c)));
        }
        pair_start.push(pairs.len());
        let body_twists: Vec<Vec<(usize, usize)>> = ancestors
            .iter()
            .map(|a| {
                let mut t: Vec<(usize, usize)> = a
                    .iter()
                    .flat_map(|&ji| {
                        let j = &joints[ji];
                        j.coords.iter().enumerate().map(|(i, &c)| (c, j.twist0 + i))
                    })
                    .collect();
                t.sort_unstable();
                t
            })
            .collect();
        Ok(Model {
            spec,
            joints,
            paths,
            body_deps,
            body_twists,
            couplers,
            wrapping,
            n_twists,
            pairs,
            pair_start,
        })
    }

    pub fn n_coordinates(&self) -> usize {
        self.spec.coordinates.len()
    }
    pub fn n_bodies(&self) -> usize {
        self.spec.bodies.len()
    }
    pub fn n_muscles(&self) -> usize {
        self.paths.len()
    }
    /// Coordinates (indices) whose value changes a muscle's length.
    pub fn spanned(&self, muscle: usize) -> &[usize] {
        &self.paths[muscle].spanned
    }
    /// Every (muscle, spanned coordinate) pair, muscle by muscle in the order of
    /// [`Model::spanned`]: the columns of the sparse moment arms.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }
    /// How this model's paths wrap.
    pub fn wrapping(&self) -> Wrapping {
        self.wrapping
    }

    /// The pose with every coupler's dependent coordinate set from its independent one.
    pub fn couple(&self, q: &mut [f64]) {
        for c in &self.couplers {
            q[c.dependent] = c.scale * c.f.eval(q[c.independent]).0;
        }
    }

    /// A state (pose, speeds, accelerations of one frame) with every coupler's dependent
    /// coordinate following its independent one: q_d = s f(q_i), qd_d = s f'(q_i) qd_i and
    /// qdd_d = s (f''(q_i) qd_i^2 + f'(q_i) qdd_i), the velocity and acceleration constraints of
    /// OpenSim's CoordinateCouplerConstraint.
    pub fn couple_state(&self, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        for c in &self.couplers {
            let i = c.independent;
            let (v, d, dd) = c.f.eval2(q[i]);
            q[c.dependent] = c.scale * v;
            qd[c.dependent] = c.scale * d * qd[i];
            qdd[c.dependent] = c.scale * (dd * qd[i] * qd[i] + d * qdd[i]);
        }
    }

    /// Whether coordinate `c` is the dependent coordinate of a coupler (OpenSim's
    /// `Coordinate::isDependent`).
    pub fn is_dependent(&self, c: usize) -> bool {
        self.couplers.iter().any(|k| k.dependent == c)
    }

    /// (dependent, independent, d dependent / d independent) of every coupler at pose q (coupled).
    pub fn coupler_slopes(&self, q: &[f64]) -> Vec<(usize, usize, f64)> {
        self.couplers
            .iter()
            .map(|c| {
                (
                    c.dependent,
                    c.independent,
                    c.scale * c.f.eval(q[c.independent]).1,
                )
            })
            .collect()
    }

    pub fn body_dependencies(&self, body: usize) -> &[usize] {
        &self.body_deps[body]
    }

    /// (coordinate, twist index into the workspace's twists) of every joint coordinate on the
    /// chain of `body` to ground, by coordinate: a point p fixed to the body moves at
    /// omega x p + v per unit of the coordinate, (omega, v) the twist, each coordinate moving on
    /// its own (a coupler's dependent coordinate not following).
    pub(crate) fn body_twists(&self, body: usize) -> &[(usize, usize)] {
        &self.body_twists[body]
    }

    /// Bodies whose chain to ground passes through `body` (itself included).
    pub fn subtree(&self, body: usize) -> Vec<usize> {
        let nb = self.n_bodies();
        let mut parent = vec![usize::MAX; nb];
        for j in &self.joints {
            parent[j.child] = j.parent;
        }
        (0..nb)
            .filter(|&b| {
                let mut c = b;
                loop {
                    if c == body {
                        return true;
                    }
                    if c == usize::MAX || c == 0 {
                        return false;
                    }
                    c = parent[c];
                }
            })
            .collect()
    }
}

/// The shares of each spanned coordinate's moment arm (see [`ArmTerm`]): the twist of every
/// joint that moves the coordinate, on the path bodies below that joint; for an independent
/// coordinate of a coupler also the dependent coordinate's twists (scaled by the coupler's slope).
/// A dependent coordinate gets none: its moment arm is the independent one's over the slope.
fn arm_terms(
    joints: &[Joint],
    couplers: &[Coupler],
    ancestors: &[Vec<usize>],
    bodies: &[usize],
    body_slot: &[usize],
    spanned: &[usize],
) -> Vec<ArmTerm> {
    let mask_below = |ji: usize| -> u64 {
        let mut mask = 0u64;
        for &b in bodies {
            if ancestors[b].contains(&ji) {
                mask |= 1u64 << body_slot[b];
            }
        }
        mask
    };
    let twists_of = |c: usize| -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (ji, j) in joints.iter().enumerate() {
            for (i, &jc) in j.coords.iter().enumerate() {
                if jc == c {
                    out.push((ji, j.twist0 + i));
                }
            }
        }
        out
    };
    let mut terms = Vec::new();
    for (s, &c) in spanned.iter().enumerate() {
        if couplers.iter().any(|k| k.dependent == c) {
            continue;
        }
        for (ji, twist) in twists_of(c) {
            let mask = mask_below(ji);
            if mask != 0 {
                terms.push(ArmTerm {
                    s,
                    twist,
                    coupler: usize::MAX,
                    mask,
                });
            }
        }
        for (k, cp) in couplers.iter().enumerate() {
            if cp.independent != c {
                continue;
            }
            for (ji, twist) in twists_of(cp.dependent) {
                let mask = mask_below(ji);
                if mask != 0 {
                    terms.push(ArmTerm {
                        s,
                        twist,
                        coupler: k,
                        mask,
                    });
                }
            }
        }
    }
    terms
}

/// The wrap object of a spec, its dimensions checked.
fn wrap_object(w: &WrapSpec) -> Result<WrapObject, String> {
    let positive = |what: &str, v: f64| -> Result<f64, String> {
        if v > 0.0 && v.is_finite() {
            Ok(v)
        } else {
            Err(format!(
                "{what} is {v} (must be positive); fix it in the model file"
            ))
        }
    };
    let surface = match w.kind.as_str() {
        "WrapCylinder" => Surface::Cylinder {
            radius: positive("radius", w.radius)?,
            length: positive("length", w.length)?,
        },
        "WrapSphere" => Surface::Sphere {
            radius: positive("radius", w.radius)?,
        },
        "WrapEllipsoid" => {
            for (k, v) in w.dimensions.iter().enumerate() {
                positive(&format!("dimension {k}"), *v)?;
            }
            Surface::Ellipsoid {
                dimensions: w.dimensions,
            }
        }
        "WrapTorus" => Surface::Torus {
            inner_radius: positive("inner_radius", w.inner_radius)?,
            outer_radius: positive("outer_radius", w.outer_radius)?,
        },
        other => {
            return Err(format!(
                "type {other:?} is not a wrap object musdisc represents"
            ))
        }
    };
    let quadrant = Quadrant::parse(&w.quadrant).ok_or_else(|| {
        format!(
            "quadrant {:?}; use all, +x, -x, +y, -y, +z or -z",
            w.quadrant
        )
    })?;
    Ok(WrapObject { surface, quadrant })
}
