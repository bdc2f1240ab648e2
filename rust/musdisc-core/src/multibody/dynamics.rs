//! Inverse dynamics of a kinematic [`Model`]: the generalised forces that produce given
//! coordinate accelerations under gravity and external loads,
//! `tau = sum_b J_v,b^T m_b (a_b - g) + J_w,b^T (I_b alpha_b + w_b x I_b w_b) - sum_e J_e^T F_e`.
//!
//! Body Jacobians come from the exact first derivatives of the forward kinematics (joint
//! functions included, so coupled translations such as gait2392's knee are exact); the velocity
//! products dJ/dt qdot are directional derivatives of the Jacobians along qdot, by a central
//! difference of step 1e-5 / max(1, |qdot|_inf) (relative error ~1e-10).
use super::kinematics::{check_poses, Workspace};
use super::model::Model;
use crate::error::{Error, KinematicsError};
use crate::geom::{vee, P3};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// An external load on a body: force (N), its point of application (m) and a free torque (N m),
/// all in ground.
#[derive(Debug, Clone, Copy)]
pub struct ExternalLoad {
    pub body: usize,
    pub force: P3,
    pub point: P3,
    pub torque: P3,
}

/// Per body: linear (of the COM) and angular Jacobians (3 x nc, as `Vec<P3>` indexed b * nc + j).
struct Jacobians {
    jv: Vec<P3>,
    jw: Vec<P3>,
}

fn jacobians(model: &Model, q: &[f64], ws: &mut Workspace) -> Jacobians {
    model.forward(q, ws);
    let (nb, nc) = (model.n_bodies(), model.n_coordinates());
    let mut jv = vec![P3::zeros(); nb * nc];
    let mut jw = vec![P3::zeros(); nb * nc];
    for b in 0..nb {
        let c = Vector3::from(model.spec.bodies[b].com).push(1.0);
        let x = ws.xg[b];
        let rt = x.fixed_view::<3, 3>(0, 0).transpose();
        for &j in model.body_dependencies(b) {
            let d = ws.dxg[b * nc + j];
            jv[b * nc + j] = (d * c).xyz();
            jw[b * nc + j] = vee(&(d.fixed_view::<3, 3>(0, 0) * rt));
        }
    }
    Jacobians { jv, jw }
}

fn inertia_matrix(i: &[f64; 6]) -> Matrix3<f64> {
    let [xx, yy, zz, xy, xz, yz] = *i;
    Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}

/// Kinematics of every body's centre of mass for one frame: acceleration, angular velocity and
/// angular acceleration in ground; leaves the workspace at q.
pub struct BodyMotion {
    pub acc: Vec<P3>,
    pub omega: Vec<P3>,
    pub alpha: Vec<P3>,
    jv: Vec<P3>,
    jw: Vec<P3>,
}

pub fn body_motion(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    ws: &mut Workspace,
) -> BodyMotion {
    let (nb, nc) = (model.n_bodies(), model.n_coordinates());
    let scale = qd.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let h = 1e-5 / scale;
    let qp: Vec<f64> = q.iter().zip(qd).map(|(a, v)| a + h * v).collect();
    let qm: Vec<f64> = q.iter().zip(qd).map(|(a, v)| a - h * v).collect();
    let jp = jacobians(model, &qp, ws);
    let jm = jacobians(model, &qm, ws);
    let j0 = jacobians(model, q, ws); // leaves the workspace at q
    let mut acc = vec![P3::zeros(); nb];
    let mut omega = vec![P3::zeros(); nb];
    let mut alpha = vec![P3::zeros(); nb];
    for b in 1..nb {
        for &j in model.body_dependencies(b) {
            let k = b * nc + j;
            omega[b] += j0.jw[k] * qd[j];
            acc[b] += j0.jv[k] * qdd[j] + (jp.jv[k] - jm.jv[k]) * (qd[j] / (2.0 * h));
            alpha[b] += j0.jw[k] * qdd[j] + (jp.jw[k] - jm.jw[k]) * (qd[j] / (2.0 * h));
        }
    }
    BodyMotion {
        acc,
        omega,
        alpha,
        jv: j0.jv,
        jw: j0.jw,
    }
}

/// Gravity of the model (default -9.80665 y).
pub fn gravity(model: &Model) -> P3 {
    Vector3::from(model.spec.gravity.unwrap_or([0.0, -9.80665, 0.0]))
}

/// Inertial force m (a - g) and moment about the COM I alpha + w x I w of body b, in ground.
pub fn inertial_wrench(model: &Model, ws: &Workspace, bm: &BodyMotion, b: usize) -> (P3, P3) {
    let body = &model.spec.bodies[b];
    let r = ws.xg[b].fixed_view::<3, 3>(0, 0).into_owned();
    let ig = r * inertia_matrix(&body.inertia) * r.transpose();
    let (w, al) = (bm.omega[b], bm.alpha[b]);
    (
        (bm.acc[b] - gravity(model)) * body.mass,
        ig * al + w.cross(&(ig * w)),
    )
}

/// A point of body b currently at `point` (ground) in body b's frame.
pub fn to_local(ws: &Workspace, b: usize, point: &P3) -> nalgebra::Vector4<f64> {
    let x = ws.xg[b];
    let rt = x.fixed_view::<3, 3>(0, 0).transpose();
    (rt * (point - x.fixed_view::<3, 1>(0, 3))).push(1.0)
}

/// Generalised forces (nc) for one frame.
pub fn inverse_dynamics_frame(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    loads: &[ExternalLoad],
    ws: &mut Workspace,
) -> Vec<f64> {
    let (nb, nc) = (model.n_bodies(), model.n_coordinates());
    let bm = body_motion(model, q, qd, qdd, ws);
    let mut tau = vec![0.0; nc];
    for b in 1..nb {
        let (f, m) = inertial_wrench(model, ws, &bm, b);
        for &j in model.body_dependencies(b) {
            let k = b * nc + j;
            tau[j] += f.dot(&bm.jv[k]) + m.dot(&bm.jw[k]);
        }
    }
    for l in loads {
        let b = l.body;
        let local = to_local(ws, b, &l.point);
        for &j in model.body_dependencies(b) {
            let jp_col = (ws.dxg[b * nc + j] * local).xyz();
            tau[j] -= l.force.dot(&jp_col) + l.torque.dot(&bm.jw[b * nc + j]);
        }
    }
    tau
}

/// Number of frames of q, qd, qdd (p, nc) each; an error unless all three have the same shape.
pub fn check_states(model: &Model, q: &[f64], qd: &[f64], qdd: &[f64]) -> Result<usize, Error> {
    let np = check_poses(model, q)?;
    if qd.len() != q.len() || qdd.len() != q.len() {
        return Err(KinematicsError::PoseShape {
            expected: model.n_coordinates(),
            got: qd.len().min(qdd.len()),
        }
        .into());
    }
    Ok(np)
}

/// Inverse dynamics of p frames: q, qd, qdd (p, nc) and loads (p, n_loads) -> (p, nc).
pub fn inverse_dynamics(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    loads: &[Vec<ExternalLoad>],
) -> Result<Vec<f64>, Error> {
    let np = check_states(model, q, qd, qdd)?;
    let nc = model.n_coordinates();
    let rows: Vec<Vec<f64>> = (0..np)
        .into_par_iter()
        .map_init(Workspace::default, |ws, p| {
            let r = p * nc..(p + 1) * nc;
            let empty = Vec::new();
            let l = loads.get(p).unwrap_or(&empty);
            inverse_dynamics_frame(model, &q[r.clone()], &qd[r.clone()], &qdd[r], l, ws)
        })
        .collect();
    Ok(rows.concat())
}
