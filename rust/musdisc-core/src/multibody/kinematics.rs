//! Kinematics of a [`Model`]: forward kinematics of its tree of bodies, muscle path lengths and
//! moment arms r = -dL/dq from the analytic path Jacobian, batched over poses.
//!
//! Every joint's transform is
//! `X_GB = X_G,parent * X_parent_offset * X_FM(q) * X_child_offset^-1`, with
//! `X_FM = [R1 R2 R3, t]`: rotations about the rotation axes by f_i(q) applied in sequence
//! (body-fixed), and the translation t = sum_j f_j(q) a_j along the translation axes, expressed in
//! the parent (F) frame. Path points: fixed, conditional (active while their coordinate is within
//! its range, widened by 1e-5 as OpenSim does) and moving (location components are functions of
//! their coordinates clamped to the coordinates' ranges, as OpenSim evaluates them).
use super::model::{Joint, Model, PointKind, Wrap};
use crate::error::{Error, KinematicsError};
use crate::geom::{homogeneous, skew, P3};
use nalgebra::{Matrix3, Matrix4, Rotation3, Unit};
use rayon::prelude::*;

/// Tolerance of OpenSim's ConditionalPathPoint range test.
const CONDITIONAL_TOL: f64 = 1e-5;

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

impl Model {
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
            let Some(wr) = super::wrap::geodesic::wrap_cylinder(
                &local(&ws.pts[k - 1]),
                &local(&ws.pts[k]),
                w.radius,
            ) else {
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
