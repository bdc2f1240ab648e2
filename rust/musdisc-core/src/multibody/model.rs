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
use crate::error::KinematicsError;
use crate::geom::{homogeneous, rigid_inverse, P3};
use nalgebra::{Matrix4, Rotation3, Vector3};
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

/// A wrapping cylinder fixed to `body`: its frame (`offset`: translation and body-fixed X-Y-Z
/// rotation in the body frame) has the cylinder axis along z; radius in metres.
#[derive(Debug, Clone, Deserialize)]
pub struct WrapSpec {
    #[serde(default)]
    pub name: String,
    pub body: usize,
    pub offset: FrameSpec,
    pub radius: f64,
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
    pub(super) f: Function,
}

#[derive(Debug, Clone)]
pub(super) struct Joint {
    pub(super) parent: usize,
    pub(super) child: usize,
    pub(super) x_po: Matrix4<f64>,
    pub(super) x_co_inv: Matrix4<f64>,
    pub(super) axes: Vec<Axis>,
    /// coordinates this joint's transform depends on
    pub(super) coords: Vec<usize>,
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
    pub(super) kind: PointKind,
}

#[derive(Debug, Clone)]
pub(super) struct Wrap {
    pub(super) body: usize,
    /// the cylinder frame in the body frame, and its inverse
    pub(super) frame: Matrix4<f64>,
    pub(super) inverse: Matrix4<f64>,
    pub(super) radius: f64,
}

#[derive(Debug, Clone)]
pub(super) struct Path {
    pub(super) points: Vec<Point>,
    pub(super) wraps: Vec<Wrap>,
    pub(super) spanned: Vec<usize>,
}

/// An immutable kinematic model (the model half of the model/workspace pair).
#[derive(Debug, Clone)]
pub struct Model {
    pub spec: ModelSpec,
    pub(super) joints: Vec<Joint>,
    pub(super) paths: Vec<Path>,
    /// coordinates each body's pose depends on (sorted)
    pub(super) body_deps: Vec<Vec<usize>>,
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
                axes.push(Axis {
                    rotation,
                    axis: v / n,
                    coord,
                    f: Function::from_spec(&a.function),
                });
            }
            coords.sort_unstable();
            joints.push(Joint {
                parent: j.parent,
                child: j.child,
                x_po: frame_matrix(&j.parent_offset),
                x_co_inv: rigid_inverse(&frame_matrix(&j.child_offset)),
                axes,
                coords,
            });
        }
        let mut body_deps: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for j in &joints {
            let mut d = body_deps[j.parent].clone();
            for &c in &j.coords {
                if !d.contains(&c) {
                    d.push(c);
                }
            }
            d.sort_unstable();
            body_deps[j.child] = d;
        }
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
                points.push(Point {
                    body: p.body,
                    offset,
                    location: Vector3::from(p.location),
                    kind,
                });
            }
            let mut wraps = Vec::with_capacity(m.wraps.len());
            for w in &m.wraps {
                idx(
                    &format!("body of wrap {:?} of {}", w.name, m.name),
                    w.body,
                    nb,
                )?;
                if !(w.radius > 0.0 && w.radius.is_finite()) {
                    return Err(kerr(
                        &m.name,
                        format!(
                            "wrap {:?} has radius {} (must be positive)",
                            w.name, w.radius
                        ),
                    ));
                }
                let frame = frame_matrix(&w.offset);
                let inverse = frame.try_inverse().unwrap_or_else(Matrix4::identity);
                wraps.push(Wrap {
                    body: w.body,
                    frame,
                    inverse,
                    radius: w.radius,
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
            paths.push(Path {
                points,
                wraps,
                spanned,
            });
        }
        Ok(Model {
            spec,
            joints,
            paths,
            body_deps,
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
    pub fn body_dependencies(&self, body: usize) -> &[usize] {
        &self.body_deps[body]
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
