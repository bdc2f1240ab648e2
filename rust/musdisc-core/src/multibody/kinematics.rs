//! Kinematics of OpenSim-style models: forward kinematics of a tree of bodies, muscle path
//! lengths and moment arms r = -dL/dq from the analytic path Jacobian, batched over poses.
//!
//! The model comes as JSON (written by `musdisc.io.osim.read_osim`). Every joint is a spatial
//! transform of up to six axes (CustomJoint; Pin, Ball, Free and Weld joints are converted to it):
//! `X_GB = X_G,parent * X_parent_offset * X_FM(q) * X_child_offset^-1`, with
//! `X_FM = [R1 R2 R3, t]`: rotations about the rotation axes by f_i(q) applied in sequence
//! (body-fixed), and the translation t = sum_j f_j(q) a_j along the translation axes, expressed in
//! the parent (F) frame. Path points: fixed, conditional (active while their coordinate is within
//! its range, widened by 1e-5 as OpenSim does) and moving (location components are functions of
//! their coordinates clamped to the coordinates' ranges, as OpenSim evaluates them).
use crate::error::{Error, KinematicsError};
use crate::fit::P3;
use crate::functions::{Function, FunctionSpec};
use nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};
use rayon::prelude::*;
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
    /// wrapping cylinders the path goes over, in order (see `crate::wrap`)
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

/// Tolerance of OpenSim's ConditionalPathPoint range test.
const CONDITIONAL_TOL: f64 = 1e-5;

/// 4x4 homogeneous transform of an offset frame (translation, XYZ body-fixed Euler angles).
pub fn frame_matrix(f: &FrameSpec) -> Matrix4<f64> {
    let [x, y, z] = f.orientation;
    let r = Rotation3::from_axis_angle(&Vector3::x_axis(), x)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), y)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), z);
    homogeneous(r.matrix(), &Vector3::from(f.translation))
}

fn homogeneous(r: &Matrix3<f64>, p: &P3) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(p);
    m
}

fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let r = m.fixed_view::<3, 3>(0, 0).transpose();
    let p = -(r * m.fixed_view::<3, 1>(0, 3));
    homogeneous(&r, &p)
}

fn skew(a: &P3) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

#[derive(Debug, Clone)]
struct Axis {
    rotation: bool,
    axis: P3,
    coord: Option<usize>,
    f: Function,
}

#[derive(Debug, Clone)]
struct Joint {
    parent: usize,
    child: usize,
    x_po: Matrix4<f64>,
    x_co_inv: Matrix4<f64>,
    axes: Vec<Axis>,
    /// coordinates this joint's transform depends on
    coords: Vec<usize>,
}

#[derive(Debug, Clone)]
enum PointKind {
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
struct Point {
    body: usize,
    /// location in the body frame (through the point's offset frame); moving components replaced
    offset: Matrix4<f64>,
    location: P3,
    kind: PointKind,
}

#[derive(Debug, Clone)]
struct Wrap {
    body: usize,
    /// the cylinder frame in the body frame, and its inverse
    frame: Matrix4<f64>,
    inverse: Matrix4<f64>,
    radius: f64,
}

#[derive(Debug, Clone)]
struct Path {
    points: Vec<Point>,
    wraps: Vec<Wrap>,
    spanned: Vec<usize>,
}

/// An immutable kinematic model (the model half of the model/workspace pair).
#[derive(Debug, Clone)]
pub struct Model {
    pub spec: ModelSpec,
    joints: Vec<Joint>,
    paths: Vec<Path>,
    /// coordinates each body's pose depends on (sorted)
    body_deps: Vec<Vec<usize>>,
}

/// Per-thread scratch space.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    pub(crate) xg: Vec<Matrix4<f64>>,
    /// dxg[b * nc + c]: derivative of body b's transform in ground with respect to coordinate c
    pub(crate) dxg: Vec<Matrix4<f64>>,
    pts: Vec<P3>,
    dpts: Vec<P3>,
    /// body of each active point (tangent points of wraps included)
    bodies: Vec<usize>,
    /// path length beyond the sum of the point-to-point distances (helical arcs minus chords)
    extra: f64,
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

    /// Joint transform X_FM and its derivatives with respect to its coordinates.
    fn joint_transform(
        &self,
        j: &Joint,
        q: &[f64],
        d: &mut Vec<(usize, Matrix4<f64>)>,
    ) -> Matrix4<f64> {
        d.clear();
        let mut rots: Vec<(Matrix3<f64>, Matrix3<f64>, Option<usize>)> = Vec::with_capacity(3);
        let mut t = P3::zeros();
        let mut dt: Vec<(usize, P3)> = Vec::new();
        for a in &j.axes {
            let x = a.coord.map(|c| q[c]).unwrap_or(0.0);
            let (v, dv) = a.f.eval(x);
            if a.rotation {
                let r = *Rotation3::from_axis_angle(&Unit::new_unchecked(a.axis), v).matrix();
                rots.push((r, skew(&a.axis) * r * dv, a.coord));
            } else {
                t += a.axis * v;
                if let Some(c) = a.coord {
                    dt.push((c, a.axis * dv));
                }
            }
        }
        let mut r = Matrix3::identity();
        for (ri, _, _) in &rots {
            r *= ri;
        }
        for &c in &j.coords {
            let mut dr = Matrix3::zeros();
            for (k, (_, dri, ck)) in rots.iter().enumerate() {
                if *ck != Some(c) {
                    continue;
                }
                let mut prod = Matrix3::identity();
                for (i, (ri, _, _)) in rots.iter().enumerate() {
                    prod *= if i == k { dri } else { ri };
                }
                dr += prod;
            }
            let mut dp = P3::zeros();
            for (cc, v) in &dt {
                if *cc == c {
                    dp += v;
                }
            }
            let mut m = Matrix4::zeros();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&dr);
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&dp);
            d.push((c, m));
        }
        homogeneous(&r, &t)
    }

    /// Forward kinematics with derivatives into the workspace.
    pub(crate) fn forward(&self, q: &[f64], ws: &mut Workspace) {
        let (nb, nc) = (self.n_bodies(), self.n_coordinates());
        ws.xg.clear();
        ws.xg.resize(nb, Matrix4::identity());
        ws.dxg.clear();
        ws.dxg.resize(nb * nc, Matrix4::zeros());
        let mut d = Vec::new();
        for j in &self.joints {
            let xfm = self.joint_transform(j, q, &mut d);
            let tail = j.x_po * xfm * j.x_co_inv; // parent body -> child body
            let xp = ws.xg[j.parent];
            ws.xg[j.child] = xp * tail;
            for &c in &self.body_deps[j.parent] {
                ws.dxg[j.child * nc + c] = ws.dxg[j.parent * nc + c] * tail;
            }
            let head = xp * j.x_po;
            for (c, dm) in &d {
                ws.dxg[j.child * nc + c] += head * dm * j.x_co_inv;
            }
        }
    }

    /// Transforms of every body in ground for pose q: nb 4x4 matrices.
    pub fn body_transforms(&self, q: &[f64], ws: &mut Workspace) -> Vec<Matrix4<f64>> {
        self.forward(q, ws);
        ws.xg.clone()
    }

    /// Active path points of muscle m in ground, and their derivatives (dense over coordinates).
    fn path_points(&self, m: usize, q: &[f64], ws: &mut Workspace) {
        let nc = self.n_coordinates();
        ws.pts.clear();
        ws.dpts.clear();
        ws.bodies.clear();
        ws.extra = 0.0;
        for p in &self.paths[m].points {
            let mut loc = p.location;
            let mut dloc: [Option<(usize, f64)>; 3] = [None, None, None];
            match &p.kind {
                PointKind::Fixed => {}
                PointKind::Conditional { coord, range } => {
                    // OpenSim's ConditionalPathPoint is active within its range widened by 1e-5
                    let v = q[*coord];
                    if v < range[0] - CONDITIONAL_TOL || v > range[1] + CONDITIONAL_TOL {
                        continue;
                    }
                }
                PointKind::Moving { f } => {
                    for (k, fc) in f.iter().enumerate() {
                        if let Some((func, c)) = fc {
                            // OpenSim evaluates a moving point at its coordinate clamped to the
                            // coordinate's range (constant beyond it)
                            let (x, inside) = if *c == usize::MAX {
                                (0.0, false)
                            } else {
                                let [lo, hi] = self.spec.coordinates[*c].range;
                                (q[*c].clamp(lo, hi), q[*c] >= lo && q[*c] <= hi)
                            };
                            let (v, dv) = func.eval(x);
                            loc[k] = v;
                            if inside {
                                dloc[k] = Some((*c, dv));
                            }
                        }
                    }
                }
            }
            let xb = ws.xg[p.body] * p.offset;
            let h = loc.push(1.0);
            let pg = (xb * h).xyz();
            ws.pts.push(pg);
            ws.bodies.push(p.body);
            let base = ws.dpts.len();
            ws.dpts.resize(base + nc, P3::zeros());
            for &c in &self.body_deps[p.body] {
                ws.dpts[base + c] = (ws.dxg[p.body * nc + c] * p.offset * h).xyz();
            }
            let r = xb.fixed_view::<3, 3>(0, 0).into_owned();
            for (k, dl) in dloc.iter().enumerate() {
                if let Some((c, dv)) = dl {
                    ws.dpts[base + c] += r.column(k) * *dv;
                }
            }
        }
        for w in &self.paths[m].wraps {
            self.apply_wrap(w, ws);
        }
    }

    /// Wraps the first segment of the current path that passes through the cylinder: its two
    /// tangent points are inserted as points fixed to the cylinder's body (with their
    /// derivatives as such: by the envelope theorem, the first derivative of the shortest path
    /// is that of the path with its tangent points held fixed on the surface), and the helical
    /// arc minus its chord goes to `ws.extra`.
    fn apply_wrap(&self, w: &Wrap, ws: &mut Workspace) {
        let nc = self.n_coordinates();
        let to_cyl = w.inverse
            * ws.xg[w.body]
                .try_inverse()
                .unwrap_or_else(Matrix4::identity);
        let local = |p: &P3| (to_cyl * p.push(1.0)).xyz();
        for k in 1..ws.pts.len() {
            let Some(wr) =
                crate::wrap::wrap_cylinder(&local(&ws.pts[k - 1]), &local(&ws.pts[k]), w.radius)
            else {
                continue;
            };
            let xc = ws.xg[w.body] * w.frame;
            let (h1, h2) = (wr.t1.push(1.0), wr.t2.push(1.0));
            let (g1, g2) = ((xc * h1).xyz(), (xc * h2).xyz());
            let mut d = vec![P3::zeros(); 2 * nc];
            for &c in &self.body_deps[w.body] {
                let dx = ws.dxg[w.body * nc + c] * w.frame;
                d[c] = (dx * h1).xyz();
                d[nc + c] = (dx * h2).xyz();
            }
            ws.extra += wr.arc - (g2 - g1).norm();
            ws.pts.splice(k..k, [g1, g2]);
            ws.bodies.splice(k..k, [w.body, w.body]);
            ws.dpts.splice(k * nc..k * nc, d);
            return;
        }
    }

    /// Active path points of muscle m in ground with their bodies (forward kinematics already in
    /// the workspace for q).
    pub fn path_points_in_ground(
        &self,
        m: usize,
        q: &[f64],
        ws: &mut Workspace,
    ) -> Vec<(usize, P3)> {
        self.path_points(m, q, ws);
        ws.bodies
            .iter()
            .copied()
            .zip(ws.pts.iter().copied())
            .collect()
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

    /// Path length (m) of muscle m, and -dL/dq for every coordinate into `ma` (len nc).
    pub fn length_and_moment_arms(
        &self,
        m: usize,
        q: &[f64],
        ws: &mut Workspace,
        ma: &mut [f64],
    ) -> f64 {
        let nc = self.n_coordinates();
        self.path_points(m, q, ws);
        ma.iter_mut().for_each(|v| *v = 0.0);
        let mut len = ws.extra;
        for k in 1..ws.pts.len() {
            let seg = ws.pts[k] - ws.pts[k - 1];
            let l = seg.norm();
            len += l;
            if l <= 0.0 {
                continue;
            }
            let e = seg / l;
            for &c in &self.paths[m].spanned {
                ma[c] -= e.dot(&(ws.dpts[k * nc + c] - ws.dpts[(k - 1) * nc + c]));
            }
        }
        len
    }
}

pub(crate) fn check_poses(model: &Model, q: &[f64]) -> Result<usize, Error> {
    let nc = model.n_coordinates();
    if nc == 0 || q.len() % nc != 0 {
        return Err(KinematicsError::PoseShape {
            expected: nc,
            got: q.len(),
        }
        .into());
    }
    Ok(q.len() / nc)
}

/// Lengths (p, muscles) and moment arms (p, muscles, coordinates) for poses q (p, nc), row-major.
pub fn lengths_and_moment_arms(model: &Model, q: &[f64]) -> Result<(Vec<f64>, Vec<f64>), Error> {
    let np = check_poses(model, q)?;
    let (nc, nm) = (model.n_coordinates(), model.n_muscles());
    let rows: Vec<(Vec<f64>, Vec<f64>)> = (0..np)
        .into_par_iter()
        .map_init(Workspace::default, |ws, p| {
            let qp = &q[p * nc..(p + 1) * nc];
            model.forward(qp, ws);
            let mut lens = vec![0.0; nm];
            let mut mas = vec![0.0; nm * nc];
            for m in 0..nm {
                lens[m] = model.length_and_moment_arms(m, qp, ws, &mut mas[m * nc..(m + 1) * nc]);
            }
            (lens, mas)
        })
        .collect();
    let mut l = Vec::with_capacity(np * nm);
    let mut r = Vec::with_capacity(np * nm * nc);
    for (a, b) in rows {
        l.extend(a);
        r.extend(b);
    }
    Ok((l, r))
}

/// Body transforms in ground (p, bodies, 4, 4), row-major.
pub fn body_transforms(model: &Model, q: &[f64]) -> Result<Vec<f64>, Error> {
    let np = check_poses(model, q)?;
    let nc = model.n_coordinates();
    let rows: Vec<Vec<f64>> = (0..np)
        .into_par_iter()
        .map_init(Workspace::default, |ws, p| {
            let x = model.body_transforms(&q[p * nc..(p + 1) * nc], ws);
            x.iter()
                .flat_map(|m| m.transpose().iter().copied().collect::<Vec<f64>>())
                .collect()
        })
        .collect();
    Ok(rows.concat())
}
