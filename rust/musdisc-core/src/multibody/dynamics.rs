//! Inverse dynamics of a kinematic [`Model`]: the generalised forces that produce given
//! coordinate accelerations under gravity and external loads,
//! `tau = sum_b J_v,b^T m_b (a_b - g) + J_w,b^T (I_b alpha_b + w_b x I_b w_b) - sum_e J_e^T F_e`.
//!
//! Body Jacobians come from the exact first derivatives of the forward kinematics (joint
//! functions included, so coupled translations such as gait2392's knee are exact), formed from
//! the coordinates' twists in ground (omega, v): omega for the angular Jacobian, omega x p + v
//! for a point p of the body; the velocity
//! products dJ/dt qdot are directional derivatives of the Jacobians along qdot, by a central
//! difference of step h = 1e-5 / max(1, |qdot|_inf) of the bodies' velocities J qdot at
//! q +- h qdot (relative error ~1e-10).
//!
//! Coupled coordinates (CoordinateCouplerConstraints), as OpenSim treats them: every coordinate is
//! a mobility of its own, and a dependent coordinate's value, speed and acceleration follow its
//! coupler ([`Model::couple_state`], applied to every frame here). [`inverse_dynamics`] gives the
//! generalised force of every mobility *ignoring the constraints*, what OpenSim's
//! InverseDynamicsTool reports (`calcResidualForceIgnoringConstraints`), the dependent
//! coordinates' included. [`project`] maps generalised forces onto the independent coordinates
//! (tau_i + s f'(q_i) tau_d): the equations of motion with the coupler's constraint force
//! eliminated, which static optimisation balances.
//!
//! The velocity terms of an OpenSim CustomJoint are Simbody's (`MobilizedBody::FunctionBased`),
//! which differ from the exact ones when one coordinate turns several of its rotations (see
//! `function_based_bias`): OpenSim's numbers, to 1e-9 N m on GC5's walker knees.
use super::kinematics::{check_poses, Workspace};
use super::model::Model;
use crate::error::{Error, KinematicsError};
use crate::geom::{rigid_inverse, P3};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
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

/// Each body's centre of mass in ground, the workspace's forward kinematics given.
fn centres_of_mass(model: &Model, ws: &Workspace, com: &mut Vec<P3>) {
    com.clear();
    com.extend(
        (0..model.n_bodies())
            .map(|b| (ws.xg[b] * Vector3::from(model.spec.bodies[b].com).push(1.0)).xyz()),
    );
}

/// The spatial velocity (omega, v: a point p of the body moves at omega x p + v) of every body
/// in ground for coordinate speeds u, each coordinate moving on its own: each joint's twists
/// times u added to its parent body's, from ground down the tree; the workspace's forward
/// kinematics given.
fn spatial_velocities(model: &Model, ws: &Workspace, u: &[f64], out: &mut Vec<(P3, P3)>) {
    out.clear();
    out.resize(model.n_bodies(), (P3::zeros(), P3::zeros()));
    for j in &model.joints {
        let (mut w, mut v) = out[j.parent];
        for (i, &c) in j.coords.iter().enumerate() {
            let (tw, tv) = &ws.twists[j.twist0 + i];
            w += tw * u[c];
            v += tv * u[c];
        }
        out[j.child] = (w, v);
    }
}

/// The velocity of every body's centre of mass and its angular velocity at pose q with speeds
/// qd (`J(q) qd`); the workspace left at q.
fn body_velocities(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    ws: &mut Workspace,
    com: &mut Vec<P3>,
    spatial: &mut Vec<(P3, P3)>,
) -> Vec<(P3, P3)> {
    model.forward_positions(q, ws);
    centres_of_mass(model, ws, com);
    spatial_velocities(model, ws, qd, spatial);
    spatial
        .iter()
        .zip(com.iter())
        .map(|((w, v), c)| (w.cross(c) + v, *w))
        .collect()
}

/// The velocity of the point `point` (ground) fixed to body `b` per unit of each coordinate
/// moving on its own, and the body's angular velocity: `f(coordinate, omega, v_point)` for every
/// twist that moves the body (a coordinate may come twice: sum); the workspace's forward
/// kinematics given.
pub(crate) fn for_point_jacobian(
    model: &Model,
    ws: &Workspace,
    b: usize,
    point: &P3,
    mut f: impl FnMut(usize, &P3, &P3),
) {
    for &(c, t) in model.body_twists(b) {
        let (w, v) = &ws.twists[t];
        f(c, w, &(w.cross(point) + v));
    }
}

/// One frame's state with every coupler's dependent coordinate following its independent one.
pub fn coupled_state(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut q, mut qd, mut qdd) = (q.to_vec(), qd.to_vec(), qdd.to_vec());
    model.couple_state(&mut q, &mut qd, &mut qdd);
    (q, qd, qdd)
}

/// Generalised forces `tau` (nc) of every coordinate onto the independent ones, in place: each
/// coupler's independent coordinate takes s f'(q_i) times its dependent's (the virtual work of a
/// motion of the independent coordinate, its dependent following); the dependent entries are
/// left as they are (no equation balances them).
pub fn project(model: &Model, q: &[f64], tau: &mut [f64]) {
    for (dep, ind, slope) in model.coupler_slopes(q) {
        tau[ind] += slope * tau[dep];
    }
}

fn inertia_matrix(i: &[f64; 6]) -> Matrix3<f64> {
    let [xx, yy, zz, xy, xz, yz] = *i;
    Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}

/// Kinematics of every body's centre of mass for one frame: acceleration, angular velocity and
/// angular acceleration in ground; leaves the workspace at q (coupled).
pub struct BodyMotion {
    pub acc: Vec<P3>,
    pub omega: Vec<P3>,
    pub alpha: Vec<P3>,
    /// each body's centre of mass in ground
    com: Vec<P3>,
}

/// The motion of every body for the state (q, qd, qdd) of one frame, its dependent coordinates
/// following their couplers: a = J qdd + dJ/dt qd, the velocity products the central difference
/// (J(q + h qd) qd - J(q - h qd) qd) / 2h of the bodies' velocities.
pub fn body_motion(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    ws: &mut Workspace,
) -> BodyMotion {
    let nb = model.n_bodies();
    let (q, qd, qdd) = coupled_state(model, q, qd, qdd);
    let scale = qd.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let h = 1e-5 / scale;
    let qp: Vec<f64> = q.iter().zip(&qd).map(|(a, v)| a + h * v).collect();
    let qm: Vec<f64> = q.iter().zip(&qd).map(|(a, v)| a - h * v).collect();
    let mut com = Vec::with_capacity(nb);
    let mut spatial = Vec::with_capacity(nb);
    let vp = body_velocities(model, &qp, &qd, ws, &mut com, &mut spatial);
    let vm = body_velocities(model, &qm, &qd, ws, &mut com, &mut spatial);
    model.forward_positions(&q, ws); // leaves the workspace at q
    centres_of_mass(model, ws, &mut com);
    let mut acc = vec![P3::zeros(); nb];
    let mut alpha = vec![P3::zeros(); nb];
    let inv2h = 1.0 / (2.0 * h);
    spatial_velocities(model, ws, &qdd, &mut spatial);
    for b in 1..nb {
        let (w, v) = &spatial[b];
        acc[b] = w.cross(&com[b]) + v + (vp[b].0 - vm[b].0) * inv2h;
        alpha[b] = w + (vp[b].1 - vm[b].1) * inv2h;
    }
    spatial_velocities(model, ws, &qd, &mut spatial);
    let omega: Vec<P3> = spatial.iter().map(|(w, _)| *w).collect();
    function_based_bias(model, &q, &qd, ws, &mut acc, &mut alpha);
    BodyMotion {
        acc,
        omega,
        alpha,
        com,
    }
}

/// The velocity-dependent accelerations of OpenSim's CustomJoints as Simbody computes them
/// (`MobilizedBody::FunctionBased`, `buildHdot`), added to the exact ones; the workspace at the
/// coupled q.
///
/// The joint's angular velocity is W theta', W = [a1, R1 a2, R1 R2 a3] (the rotation axes carried
/// by the preceding rotations) and theta' the rotation functions' rates. Simbody's dW/dt takes
/// the second column's carrying angular velocity from the joint's first mobility alone and the
/// third's from all mobilities but the third, instead of from the first rotation and the first
/// two rotations: equal when each rotation has a mobility of its own in order (hips, pelvis,
/// back), not when one coordinate drives several rotations (Rajagopal's walker knee, whose
/// knee angle turns all three). The difference, an angular acceleration of the joint's child
/// frame about its origin, moves the child's subtree rigidly.
fn function_based_bias(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    ws: &Workspace,
    acc: &mut [P3],
    alpha: &mut [P3],
) {
    for j in &model.joints {
        let rotations: Vec<&super::model::Axis> = j.axes.iter().filter(|a| a.rotation).collect();
        if !j.custom || rotations.len() != 3 || j.coords.is_empty() {
            continue;
        }
        // per rotation: angle, rate, and the rates seen with only the first mobility moving and
        // with every mobility but the third
        let mobility = |c: Option<usize>| c.and_then(|c| j.coords.iter().position(|&k| k == c));
        let mut theta = [0.0; 3];
        let mut rate = [0.0; 3];
        let mut rate1 = [0.0; 3];
        let mut rate2 = [0.0; 3];
        for (i, a) in rotations.iter().enumerate() {
            let x = a.coord.map(|c| q[c]).unwrap_or(0.0);
            let (v, dv) = a.f.eval(x);
            theta[i] = v;
            if let (Some(c), Some(m)) = (a.coord, mobility(a.coord)) {
                rate[i] = dv * qd[c];
                rate1[i] = if m == 0 { rate[i] } else { 0.0 };
                rate2[i] = if m == 2 { 0.0 } else { rate[i] };
            }
        }
        let axis = |i: usize| Unit::new_normalize(rotations[i].axis);
        let r1 = Rotation3::from_axis_angle(&axis(0), theta[0]);
        let r12 = r1 * Rotation3::from_axis_angle(&axis(1), theta[1]);
        let w = [
            rotations[0].axis,
            r1 * rotations[1].axis,
            r12 * rotations[2].axis,
        ];
        let (w1, w2) = (w[1] * rate[1], w[2] * rate[2]);
        let v1: P3 = (0..3).map(|i| w[i] * rate1[i]).sum();
        let v2: P3 = (0..3).map(|i| w[i] * rate2[i]).sum();
        let exact1 = w[0] * rate[0];
        let exact2 = exact1 + w1;
        let bias_f = (v1 - exact1).cross(&w1) + (v2 - exact2).cross(&w2);
        if bias_f == P3::zeros() {
            continue;
        }
        let xf = ws.xg[j.parent] * j.x_po;
        let bias = xf.fixed_view::<3, 3>(0, 0) * bias_f;
        let xm = ws.xg[j.child] * rigid_inverse(&j.x_co_inv);
        let origin: P3 = xm.fixed_view::<3, 1>(0, 3).into_owned();
        for b in model.subtree(j.child) {
            let com = (ws.xg[b] * Vector3::from(model.spec.bodies[b].com).push(1.0)).xyz();
            alpha[b] += bias;
            acc[b] += bias.cross(&(com - origin));
        }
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

/// Generalised forces (nc) of every coordinate for one frame, ignoring the couplers'
/// constraints (module docstring); leaves the workspace at the coupled q.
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
    // each body's inertial wrench (moment about the ground origin, force), summed over the
    // subtrees from the leaves up: a coordinate's generalised force is its twist's power
    // omega . M + v . F against the wrench of the subtree below its joint
    let mut wrench = vec![(P3::zeros(), P3::zeros()); nb];
    for (b, wr) in wrench.iter_mut().enumerate().skip(1) {
        let (f, m) = inertial_wrench(model, ws, &bm, b);
        *wr = (m + bm.com[b].cross(&f), f);
    }
    for j in model.joints.iter().rev() {
        let (mm, ff) = wrench[j.child];
        for (i, &c) in j.coords.iter().enumerate() {
            let (w, v) = &ws.twists[j.twist0 + i];
            tau[c] += w.dot(&mm) + v.dot(&ff);
        }
        wrench[j.parent].0 += mm;
        wrench[j.parent].1 += ff;
    }
    for l in loads {
        for_point_jacobian(model, ws, l.body, &l.point, |j, w, vp| {
            tau[j] -= l.force.dot(vp) + l.torque.dot(w);
        });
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

/// Inverse dynamics of p frames: q, qd, qdd (p, nc) and loads (p, n_loads) -> (p, nc), the
/// generalised force of every coordinate ignoring the couplers' constraints (as OpenSim's
/// InverseDynamicsTool).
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

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn linear(slope: f64) -> serde_json::Value {
        json!({"type": "Linear", "slope": slope, "intercept": 0.0})
    }

    fn body(name: &str, mass: f64, com: [f64; 3]) -> serde_json::Value {
        json!({"name": name, "mass": mass, "com": com, "inertia": [0.02, 0.03, 0.04, 0.001, 0.0, 0.002]})
    }

    /// ground - thigh (pin about z, coordinate 0) - shank (pin about z, coordinate 1); the patella
    /// on the thigh: with `coupled`, a pin about x of coordinate 2, which a coupler makes
    /// 0.3 q1 + 0.5 q1^2 + 0.2 q1^3; else a pin about x whose angle is that polynomial of q1.
    fn knee_model(coupled: bool) -> Model {
        let poly = json!({"type": "Polynomial", "coefficients": [0.2, 0.5, 0.3, 0.0]});
        let pin = |c: usize, axis: [f64; 3], f: serde_json::Value| json!([{"kind": "rotation", "axis": axis, "coordinates": [c], "function": f}]);
        let mut coords = vec![json!({"name": "hip"}), json!({"name": "knee"})];
        let patella_axes = if coupled {
            coords.push(json!({"name": "knee_beta"}));
            pin(2, [1.0, 0.0, 0.0], linear(1.0))
        } else {
            pin(1, [1.0, 0.0, 0.0], poly.clone())
        };
        let spec = json!({
            "bodies": [body("ground", 0.0, [0.0; 3]), body("thigh", 7.0, [0.0, -0.2, 0.01]),
                       body("shank", 3.0, [0.02, -0.18, 0.0]), body("patella", 0.1, [0.03, 0.01, 0.0])],
            "coordinates": coords,
            "joints": [
                {"name": "hip", "type": "PinJoint", "parent": 0, "child": 1, "axes": pin(0, [0.0, 0.0, 1.0], linear(1.0))},
                {"name": "knee", "type": "PinJoint", "parent": 1, "child": 2,
                 "parent_offset": {"translation": [0.0, -0.4, 0.0]}, "axes": pin(1, [0.0, 0.0, 1.0], linear(1.0))},
                {"name": "patellofemoral", "type": "PinJoint", "parent": 1, "child": 3,
                 "parent_offset": {"translation": [0.04, -0.38, 0.0]}, "axes": patella_axes},
            ],
            "couplers": if coupled {
                json!([{"name": "beta", "dependent": 2, "independent": [1], "function": poly}])
            } else {
                json!([])
            },
        });
        Model::from_json(&spec.to_string()).unwrap()
    }

    #[test]
    fn coupled_states_follow_the_coupler() {
        let m = knee_model(true);
        let (q, qd, qdd) = coupled_state(&m, &[0.1, 0.7, 9.0], &[0.4, -1.3, 9.0], &[2.0, 0.5, 9.0]);
        let f = |x: f64| 0.2 * x.powi(3) + 0.5 * x * x + 0.3 * x;
        let (d1, d2) = (0.6 * 0.7 * 0.7 + 0.7 + 0.3, 1.2 * 0.7 + 1.0);
        assert!((q[2] - f(0.7)).abs() < 1e-15);
        assert!((qd[2] - d1 * -1.3).abs() < 1e-14);
        assert!((qdd[2] - (d2 * 1.3 * 1.3 + d1 * 0.5)).abs() < 1e-13);
        assert_eq!((q[1], qd[1], qdd[1]), (0.7, -1.3, 0.5));
    }

    /// The coupled model's generalised forces projected onto the independent coordinates equal
    /// those of the same mechanism with the patella's angle written as a function of the knee
    /// (the constrained equations of motion), the coupler's second derivative included; the
    /// dependent coordinate's own force is the patella's residual alone.
    #[test]
    fn projected_forces_equal_the_mechanism_without_the_coupler() {
        let (a, b) = (knee_model(true), knee_model(false));
        let mut ws = Workspace::default();
        let load = ExternalLoad {
            body: 3,
            force: Vector3::new(3.0, -20.0, 5.0),
            point: Vector3::new(0.05, -0.35, 0.01),
            torque: Vector3::new(0.0, 0.4, 0.1),
        };
        for (q, qd, qdd) in [
            ([0.3, 0.8], [1.5, -2.0], [4.0, 7.0]),
            ([-0.2, 1.4], [-0.6, 3.1], [-9.0, 2.0]),
        ] {
            let mut ta = inverse_dynamics_frame(
                &a,
                &[q[0], q[1], 0.0],
                &[qd[0], qd[1], 0.0],
                &[qdd[0], qdd[1], 0.0],
                &[load],
                &mut ws,
            );
            let (qc, _, _) = coupled_state(&a, &[q[0], q[1], 0.0], &[0.0; 3], &[0.0; 3]);
            let raw_dep = ta[2];
            project(&a, &qc, &mut ta);
            let tb = inverse_dynamics_frame(&b, &q, &qd, &qdd, &[load], &mut ws);
            for k in 0..2 {
                assert!(
                    (ta[k] - tb[k]).abs() < 1e-7 * (1.0 + tb[k].abs()),
                    "{k}: {ta:?} {tb:?}"
                );
            }
            // the patella's residual about its own axis (x), its weight and load included
            assert_eq!(ta[2], raw_dep);
            assert!(raw_dep.abs() > 1e-3);
        }
    }

    /// A CustomJoint whose one coordinate turns two rotations gets Simbody's FunctionBased
    /// angular acceleration bias theta1' theta2' (W2 x W1); one whose rotations each have a
    /// coordinate of their own in order gets none.
    #[test]
    fn function_based_bias_of_custom_joints() {
        let model = |kind: &str, coords: [usize; 3]| {
            let axes: Vec<serde_json::Value> = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]
                .iter()
                .zip(coords)
                .zip([1.0, 0.5, -0.25])
                .map(|((a, c), s)| {
                    json!({"kind": "rotation", "axis": a, "coordinates": [c], "function": linear(s)})
                })
                .collect();
            let spec = json!({
                "bodies": [body("ground", 0.0, [0.0; 3]), body("b", 2.0, [0.1, -0.2, 0.05])],
                "coordinates": [{"name": "a"}, {"name": "b"}, {"name": "c"}],
                "joints": [{"name": "j", "type": kind, "parent": 0, "child": 1, "axes": axes}],
            });
            Model::from_json(&spec.to_string()).unwrap()
        };
        let mut ws = Workspace::default();
        let (q, qd, qdd) = ([0.3, -0.4, 0.2], [1.2, -0.7, 0.9], [0.0; 3]);
        // one coordinate (0) for all three rotations: rates 1.2 * (1, 0.5, -0.25)
        let exact = body_motion(&model("PinJoint", [0, 0, 0]), &q, &qd, &qdd, &mut ws);
        let simbody = body_motion(&model("CustomJoint", [0, 0, 0]), &q, &qd, &qdd, &mut ws);
        let (t0, t1) = (0.3, 0.5 * 0.3);
        let r1 = Rotation3::from_axis_angle(&Vector3::x_axis(), t0);
        let w1 = r1 * Vector3::z();
        let w2 = r1 * Rotation3::from_axis_angle(&Vector3::z_axis(), t1) * Vector3::y();
        let bias = w2.cross(&w1) * (1.2 * 0.5 * 1.2 * -0.25);
        assert!((simbody.alpha[1] - exact.alpha[1] - bias).norm() < 1e-9);
        let com = (ws.xg[1] * Vector3::new(0.1, -0.2, 0.05).push(1.0)).xyz();
        assert!((simbody.acc[1] - exact.acc[1] - bias.cross(&com)).norm() < 1e-9);
        assert!(bias.norm() > 0.1);
        // a coordinate per rotation, in order: exact
        let exact = body_motion(&model("PinJoint", [0, 1, 2]), &q, &qd, &qdd, &mut ws);
        let simbody = body_motion(&model("CustomJoint", [0, 1, 2]), &q, &qd, &qdd, &mut ws);
        assert!((simbody.alpha[1] - exact.alpha[1]).norm() < 1e-12);
    }

    /// The forward kinematics' two-column rotation about a coordinate axis equals the full
    /// product with nalgebra's rotation matrix, bit for bit.
    #[test]
    fn principal_rotation_is_the_full_product() {
        use crate::multibody::kinematics::rotate_principal;
        let r0 = *Rotation3::from_euler_angles(0.3, -1.1, 2.4).matrix();
        for k in 0..3 {
            for angle in [0.7, -2.9, 1e-9, 3.0] {
                let mut r = r0;
                rotate_principal(&mut r, k, angle);
                let axis = Unit::new_unchecked(Vector3::ith(k, 1.0));
                let full = r0 * Rotation3::from_axis_angle(&axis, angle).matrix();
                assert_eq!(r, full, "axis {k}, angle {angle}");
                assert!((r - r0).norm() > 0.0);
            }
        }
    }
}
