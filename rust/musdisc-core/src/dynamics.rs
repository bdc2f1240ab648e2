//! Inverse dynamics of a kinematic [`Model`]: the generalised forces that produce given
//! coordinate accelerations under gravity and external loads,
//! `tau = sum_b J_v,b^T m_b (a_b - g) + J_w,b^T (I_b alpha_b + w_b x I_b w_b) - sum_e J_e^T F_e`.
//!
//! Body Jacobians come from the exact first derivatives of the forward kinematics (joint
//! functions included, so coupled translations such as gait2392's knee are exact); the velocity
//! products dJ/dt qdot are directional derivatives of the Jacobians along qdot, by a central
//! difference of step 1e-5 / max(1, |qdot|_inf) (relative error ~1e-10).
use crate::error::Error;
use crate::fit::P3;
use crate::kinematics::{check_poses, Model, Workspace};
use nalgebra::{Matrix3, Matrix4, Vector3};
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

fn vee(m: &Matrix3<f64>) -> P3 {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// Per body: linear (of the COM) and angular Jacobians (3 x nc, as Vec<P3> indexed b * nc + j).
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
    let scale = qd.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let h = 1e-5 / scale;
    let qp: Vec<f64> = q.iter().zip(qd).map(|(a, v)| a + h * v).collect();
    let qm: Vec<f64> = q.iter().zip(qd).map(|(a, v)| a - h * v).collect();
    let jp = jacobians(model, &qp, ws);
    let jm = jacobians(model, &qm, ws);
    let j0 = jacobians(model, q, ws); // leaves the workspace at q
    let g = Vector3::from(model.spec.gravity.unwrap_or([0.0, -9.80665, 0.0]));
    let mut tau = vec![0.0; nc];
    for b in 1..nb {
        let body = &model.spec.bodies[b];
        let deps = model.body_dependencies(b);
        let (mut w, mut a, mut al) = (P3::zeros(), P3::zeros(), P3::zeros());
        for &j in deps {
            let k = b * nc + j;
            w += j0.jw[k] * qd[j];
            a += j0.jv[k] * qdd[j] + (jp.jv[k] - jm.jv[k]) * (qd[j] / (2.0 * h));
            al += j0.jw[k] * qdd[j] + (jp.jw[k] - jm.jw[k]) * (qd[j] / (2.0 * h));
        }
        let r = ws.xg[b].fixed_view::<3, 3>(0, 0).into_owned();
        let ig = r * inertia_matrix(&body.inertia) * r.transpose();
        let f = (a - g) * body.mass;
        let m = ig * al + w.cross(&(ig * w));
        for &j in deps {
            let k = b * nc + j;
            tau[j] += f.dot(&j0.jv[k]) + m.dot(&j0.jw[k]);
        }
    }
    for l in loads {
        let b = l.body;
        let xinv = {
            let x = ws.xg[b];
            let rt = x.fixed_view::<3, 3>(0, 0).transpose();
            let p = -(rt * x.fixed_view::<3, 1>(0, 3));
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&p);
            m
        };
        let local = xinv * l.point.push(1.0);
        for &j in model.body_dependencies(b) {
            let jp_col = (ws.dxg[b * nc + j] * local).xyz();
            tau[j] -= l.force.dot(&jp_col) + l.torque.dot(&j0.jw[b * nc + j]);
        }
    }
    tau
}

/// Inverse dynamics of p frames: q, qd, qdd (p, nc) and loads (p, n_loads) -> (p, nc).
pub fn inverse_dynamics(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    loads: &[Vec<ExternalLoad>],
) -> Result<Vec<f64>, Error> {
    let np = check_poses(model, q)?;
    check_poses(model, qd)?;
    check_poses(model, qdd)?;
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
