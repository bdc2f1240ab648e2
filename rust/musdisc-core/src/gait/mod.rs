//! Static optimisation over a motion (ideal force generators, F = a F0): the generalised forces
//! from inverse dynamics are shared among the muscles (moment arms from the path Jacobian) and
//! the reserve / residual actuators, frame by frame (warm-started, in parallel over chunks).
//! With CoordinateCouplerConstraints the balance is on the independent coordinates (see
//! [`crate::multibody::dynamics`]).
use crate::error::{Error, KinematicsError};
use crate::geom::P3;
use crate::multibody::dynamics::{
    body_motion, check_states, for_point_jacobian, inertial_wrench, inverse_dynamics_frame,
    project, ExternalLoad,
};
use crate::multibody::kinematics::Workspace;
use crate::multibody::model::{frame_matrix, Model};
use crate::multibody::muscles::MuscleStrength;
use crate::solvers::qp::{solve_columns, Columns, Status};
use nalgebra::{DMatrix, DVector, Vector3};
use rayon::prelude::*;
use serde::Deserialize;

/// Frames per warm-started chunk of static optimisation (independent of the thread count).
pub const SO_CHUNK_FRAMES: usize = 8;

/// A non-muscle actuator (the JSON written by musdisc.io.loads.read_actuators).
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type")]
pub enum ActuatorSpec {
    CoordinateActuator {
        #[serde(default)]
        name: String,
        coordinate: usize,
        optimal_force: f64,
        min_control: f64,
        max_control: f64,
    },
    PointActuator {
        #[serde(default)]
        name: String,
        body: usize,
        point: [f64; 3],
        point_is_global: bool,
        direction: [f64; 3],
        force_is_global: bool,
        optimal_force: f64,
        min_control: f64,
        max_control: f64,
    },
    TorqueActuator {
        #[serde(default)]
        name: String,
        body_a: usize,
        body_b: usize,
        axis: [f64; 3],
        torque_is_global: bool,
        optimal_force: f64,
        min_control: f64,
        max_control: f64,
    },
}

impl ActuatorSpec {
    pub fn bounds(&self) -> (f64, f64) {
        match self {
            ActuatorSpec::CoordinateActuator {
                min_control,
                max_control,
                ..
            }
            | ActuatorSpec::PointActuator {
                min_control,
                max_control,
                ..
            }
            | ActuatorSpec::TorqueActuator {
                min_control,
                max_control,
                ..
            } => (*min_control, *max_control),
        }
    }
}

/// The unit load of an actuator in the current pose: a point force (body, point in ground,
/// direction in ground) or a torque pair (body A, body B, axis in ground); None for a coordinate
/// actuator (a mobility force).
enum UnitLoad {
    Point {
        body: usize,
        point: P3,
        direction: P3,
    },
    Torque {
        body_a: usize,
        body_b: usize,
        axis: P3,
    },
}

fn unit_load(ws: &Workspace, act: &ActuatorSpec) -> Option<UnitLoad> {
    match act {
        ActuatorSpec::CoordinateActuator { .. } => None,
        ActuatorSpec::PointActuator {
            body,
            point,
            point_is_global,
            direction,
            force_is_global,
            ..
        } => {
            let x = ws.xg[*body];
            let p = Vector3::from(*point);
            let point = if *point_is_global {
                p
            } else {
                (x * p.push(1.0)).xyz()
            };
            let d = Vector3::from(*direction);
            let direction = if *force_is_global {
                d
            } else {
                x.fixed_view::<3, 3>(0, 0) * d
            };
            Some(UnitLoad::Point {
                body: *body,
                point,
                direction,
            })
        }
        ActuatorSpec::TorqueActuator {
            body_a,
            body_b,
            axis,
            torque_is_global,
            ..
        } => {
            let a = Vector3::from(*axis);
            let axis = if *torque_is_global {
                a
            } else {
                ws.xg[*body_a].fixed_view::<3, 3>(0, 0) * a
            };
            Some(UnitLoad::Torque {
                body_a: *body_a,
                body_b: *body_b,
                axis,
            })
        }
    }
}

fn optimal_force(act: &ActuatorSpec) -> f64 {
    match act {
        ActuatorSpec::CoordinateActuator { optimal_force, .. }
        | ActuatorSpec::PointActuator { optimal_force, .. }
        | ActuatorSpec::TorqueActuator { optimal_force, .. } => *optimal_force,
    }
}

/// Column of generalised forces of actuator `act` at unit control on every coordinate moving on
/// its own (workspace at the frame's q), projected onto the independent coordinates.
fn actuator_column(model: &Model, ws: &Workspace, act: &ActuatorSpec, col: &mut [f64]) {
    col.iter_mut().for_each(|v| *v = 0.0);
    let of = optimal_force(act);
    match unit_load(ws, act) {
        None => {
            if let ActuatorSpec::CoordinateActuator { coordinate, .. } = act {
                col[*coordinate] = of;
            }
        }
        Some(UnitLoad::Point {
            body,
            point,
            direction,
        }) => {
            let f = direction * of;
            for_point_jacobian(model, ws, body, &point, |j, _, vp| col[j] += f.dot(vp));
        }
        Some(UnitLoad::Torque {
            body_a,
            body_b,
            axis,
        }) => {
            let t = axis * of;
            for_point_jacobian(model, ws, body_a, &P3::zeros(), |j, w, _| {
                col[j] += t.dot(w)
            });
            for_point_jacobian(model, ws, body_b, &P3::zeros(), |j, w, _| {
                col[j] -= t.dot(w)
            });
        }
    }
    project(model, &ws.q, col);
}

/// Each muscle's force at activation 1 in static optimisation.
#[derive(Debug, Clone, Copy)]
pub enum Strength<'a> {
    /// ideal force generators: max_isometric_force (OpenSim's use_muscle_physiology = false)
    Ideal,
    /// given per frame, (p, m) N row-major
    PerFrame(&'a [f64]),
    /// OpenSim's use_muscle_physiology = true: each muscle's rigid-tendon active fibre force at
    /// activation 1 at the frame's path length and lengthening speed
    Physiology(&'a [MuscleStrength]),
}

/// Per-frame static optimisation results.
#[derive(Debug, Clone)]
pub struct SoFrame {
    /// controls: muscles first (activations), then the actuators
    pub controls: Vec<f64>,
    /// forces: muscles a x strength (N); actuators control x optimal force (N or N m)
    pub forces: Vec<f64>,
    /// each muscle's force at activation 1 at this frame (N): F0, or with physiology its
    /// rigid-tendon active fibre force
    pub strength: Vec<f64>,
    pub status: Status,
    pub residual: f64,
    pub iterations: usize,
    pub tau: Vec<f64>,
}

/// The static-optimisation problem of one frame: min sum a^2 subject to `a` a = `rhs` and the
/// bounds (muscles' activations, then the actuators' controls).
#[derive(Debug, Clone)]
pub struct FrameProblem {
    /// (rows, muscles + actuators): each muscle's moment arms times its strength, each
    /// actuator's generalised forces at unit control, on the balanced coordinates
    pub a: DMatrix<f64>,
    /// the generalised forces balanced (the rows of `tau`)
    pub rhs: DVector<f64>,
    /// each muscle's force at activation 1 (N)
    pub strength: Vec<f64>,
    /// the generalised forces of every coordinate (nc; projected inverse dynamics or the given tau)
    pub tau: Vec<f64>,
}

/// The problems of static optimisation over p frames ([`static_optimization_problems`]).
#[derive(Debug, Clone)]
pub struct SoProblems {
    pub frames: Vec<FrameProblem>,
    /// the bounds of the muscles' activations, then of the actuators' controls
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// The inputs of static optimisation over p frames, checked (see [`static_optimization`]).
struct SoSetup<'a> {
    model: &'a Model,
    q: &'a [f64],
    qd: &'a [f64],
    qdd: &'a [f64],
    loads: &'a [Vec<ExternalLoad>],
    actuators: &'a [ActuatorSpec],
    rows: &'a [usize],
    tau: Option<&'a [f64]>,
    strength: Strength<'a>,
    np: usize,
    lb: Vec<f64>,
    ub: Vec<f64>,
    /// whether each coordinate is a coupler's dependent one
    dependent: Vec<bool>,
    /// for each muscle, (row, index among its spanned coordinates) of every row it spans
    muscle_rows: Vec<Vec<(usize, usize)>>,
    f0: Vec<f64>,
}

/// Per-thread scratch space of [`SoSetup::frame`].
#[derive(Default)]
struct FrameScratch {
    ws: Workspace,
    col: Vec<f64>,
}

impl<'a> SoSetup<'a> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &'a Model,
        q: &'a [f64],
        qd: &'a [f64],
        qdd: &'a [f64],
        loads: &'a [Vec<ExternalLoad>],
        actuators: &'a [ActuatorSpec],
        muscle_bounds: (&[f64], &[f64]),
        rows: &'a [usize],
        tau: Option<&'a [f64]>,
        strength: Strength<'a>,
    ) -> Result<Self, Error> {
        let np = check_states(model, q, qd, qdd)?;
        let (nc, nm) = (model.n_coordinates(), model.n_muscles());
        if let Some(t) = tau {
            if t.len() != np * nc {
                return Err(KinematicsError::PoseShape {
                    expected: np * nc,
                    got: t.len(),
                }
                .into());
            }
        }
        if let Some(&c) = rows.iter().find(|&&c| c >= nc || model.is_dependent(c)) {
            if c >= nc {
                return Err(KinematicsError::Index {
                    what: "static optimisation row (coordinate)".into(),
                    index: c,
                    count: nc,
                }
                .into());
            }
            let coupler = model
                .spec
                .couplers
                .iter()
                .find(|k| k.dependent == c)
                .map(|k| k.name.clone())
                .unwrap_or_default();
            return Err(KinematicsError::Joint {
                joint: coupler,
                reason: format!(
                    "coordinate {:?} is the coupler's dependent coordinate: static optimisation \
                 balances only independent coordinates (OpenSim's unconstrained ones); leave it \
                 out of the rows",
                    model.spec.coordinates[c].name
                ),
            }
            .into());
        }
        match strength {
            Strength::PerFrame(f)
                if f.len() != np * nm || f.iter().any(|v| !v.is_finite() || *v < 0.0) =>
            {
                return Err(KinematicsError::PoseShape {
                    expected: np * nm,
                    got: f.len(),
                }
                .into());
            }
            Strength::Physiology(m) if m.len() != nm => {
                return Err(KinematicsError::PoseShape {
                    expected: nm,
                    got: m.len(),
                }
                .into());
            }
            _ => {}
        }
        let dependent: Vec<bool> = (0..nc).map(|c| model.is_dependent(c)).collect();
        let muscle_rows = (0..nm)
            .map(|m| {
                let spanned = model.spanned(m);
                rows.iter()
                    .enumerate()
                    .filter_map(|(i, c)| spanned.iter().position(|s| s == c).map(|k| (i, k)))
                    .collect()
            })
            .collect();
        let f0: Vec<f64> = model
            .spec
            .muscles
            .iter()
            .map(|m| m.max_isometric_force)
            .collect();
        if muscle_bounds.0.len() != nm || muscle_bounds.1.len() != nm {
            return Err(KinematicsError::PoseShape {
                expected: nm,
                got: muscle_bounds.0.len(),
            }
            .into());
        }
        let mut lb = muscle_bounds.0.to_vec();
        let mut ub = muscle_bounds.1.to_vec();
        for a in actuators {
            let (l, u) = a.bounds();
            lb.push(l);
            ub.push(u);
        }
        Ok(SoSetup {
            model,
            q,
            qd,
            qdd,
            loads,
            actuators,
            rows,
            tau,
            strength,
            np,
            lb,
            ub,
            dependent,
            muscle_rows,
            f0,
        })
    }

    /// The problem of frame p, A by its non-zero entries.
    fn frame(&self, p: usize, s: &mut FrameScratch) -> Frame {
        let model = self.model;
        let (nc, nm) = (model.n_coordinates(), model.n_muscles());
        s.col.resize(nc, 0.0);
        let ws = &mut s.ws;
        let r = p * nc..(p + 1) * nc;
        let empty = Vec::new();
        let l = self.loads.get(p).unwrap_or(&empty);
        let mut tau = inverse_dynamics_frame(
            model,
            &self.q[r.clone()],
            &self.qd[r.clone()],
            &self.qdd[r.clone()],
            l,
            ws,
        );
        project(model, &ws.q, &mut tau);
        if let Some(t) = self.tau {
            tau.copy_from_slice(&t[r.clone()]);
        }
        // workspace is at q (coupled): muscle moment arms (about an independent coordinate
        // its dependents' shares included) and actuator columns, muscles first; only the
        // non-zero entries (a muscle's column has entries only in the rows of its spanned
        // coordinates)
        let rows = self.rows;
        let mut a = Columns::with_rows(rows.len());
        a.reserve(
            nm + self.actuators.len(),
            self.muscle_rows.iter().map(Vec::len).sum::<usize>()
                + self.actuators.len() * rows.len(),
        );
        let mut fm: Vec<f64> = match self.strength {
            Strength::PerFrame(f) => f[p * nm..(p + 1) * nm].to_vec(),
            _ => self.f0.clone(),
        };
        let qdp = &self.qd[r.clone()];
        for m in 0..nm {
            let length = model.length_and_spanned_arms(m, ws);
            let arms = model.spanned_arms_of(ws);
            if let Strength::Physiology(phys) = self.strength {
                // the path's lengthening speed: -sum r_c q'_c over the independent
                // coordinates (their moment arms include the dependents' shares)
                let speed: f64 = -model
                    .spanned(m)
                    .iter()
                    .zip(arms)
                    .filter(|(&c, _)| !self.dependent[c])
                    .map(|(&c, &r)| r * qdp[c])
                    .sum::<f64>();
                fm[m] = phys[m].active_force(length, speed, 1.0);
            }
            for &(i, k) in &self.muscle_rows[m] {
                let v = arms[k] * fm[m];
                if v != 0.0 {
                    a.push(i, v);
                }
            }
            a.end_column();
        }
        for act in self.actuators {
            actuator_column(model, ws, act, &mut s.col);
            for (i, &c) in rows.iter().enumerate() {
                if s.col[c] != 0.0 {
                    a.push(i, s.col[c]);
                }
            }
            a.end_column();
        }
        let rhs = DVector::from_iterator(rows.len(), rows.iter().map(|&c| tau[c]));
        Frame {
            a,
            rhs,
            strength: fm,
            tau,
        }
    }
}

/// [`FrameProblem`] with A by its non-zero entries.
struct Frame {
    a: Columns,
    rhs: DVector<f64>,
    strength: Vec<f64>,
    tau: Vec<f64>,
}

/// Static optimisation of p frames (q, qd, qdd (p, nc)); `rows`: the coordinates whose
/// generalised force is matched (OpenSim's unconstrained ones: neither locked nor a coupler's
/// dependent coordinate, which is an error here). The generalised forces balanced are the
/// inverse dynamics projected onto the independent coordinates (the couplers' constraint
/// forces eliminated, as OpenSim's constrained forward dynamics does), muscles' moment arms and
/// actuators' columns likewise. `tau` (p, nc), when given, is the generalised force to match
/// instead of the model's own (projected) inverse dynamics (for a model driven by another
/// body's net joint moments, as the body-matched study does). `strength` says each muscle's
/// force at activation 1 per frame ([`Strength`]); the muscle forces are a x strength.
#[allow(clippy::too_many_arguments)]
pub fn static_optimization(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    loads: &[Vec<ExternalLoad>],
    actuators: &[ActuatorSpec],
    muscle_bounds: (&[f64], &[f64]),
    rows: &[usize],
    tau: Option<&[f64]>,
    strength: Strength<'_>,
) -> Result<Vec<SoFrame>, Error> {
    let setup = SoSetup::new(
        model,
        q,
        qd,
        qdd,
        loads,
        actuators,
        muscle_bounds,
        rows,
        tau,
        strength,
    )?;
    let (np, nm) = (setup.np, model.n_muscles());
    // chunks of consecutive frames, warm-started within a chunk; the chunk length is fixed (not
    // derived from the thread count) so that every frame's result is the same on any number of
    // threads or machines (a warm start changes an unsolved frame's iterate)
    let chunk = SO_CHUNK_FRAMES;
    let starts: Vec<usize> = (0..np).step_by(chunk).collect();
    let out: Vec<Vec<SoFrame>> = starts
        .par_iter()
        .map(|&s| {
            let mut scratch = FrameScratch::default();
            let mut warm: Option<Vec<f64>> = None;
            let mut frames = Vec::new();
            for p in s..(s + chunk).min(np) {
                let fp = setup.frame(p, &mut scratch);
                let sol = solve_columns(&fp.a, &fp.rhs, &setup.lb, &setup.ub, warm.as_deref(), 500);
                if sol.status == Status::Solved {
                    warm = Some(sol.lambda.clone());
                }
                let fm = fp.strength;
                let mut forces: Vec<f64> = (0..nm).map(|m| sol.a[m] * fm[m]).collect();
                for (k, act) in actuators.iter().enumerate() {
                    forces.push(sol.a[nm + k] * optimal_force(act));
                }
                frames.push(SoFrame {
                    controls: sol.a,
                    forces,
                    strength: fm,
                    status: sol.status,
                    residual: sol.residual,
                    iterations: sol.iterations,
                    tau: fp.tau,
                });
            }
            frames
        })
        .collect();
    Ok(out.concat())
}

/// The problems that [`static_optimization`] solves (same arguments), one per frame, and their
/// bounds: for comparing solvers on the same QP.
#[allow(clippy::too_many_arguments)]
pub fn static_optimization_problems(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    loads: &[Vec<ExternalLoad>],
    actuators: &[ActuatorSpec],
    muscle_bounds: (&[f64], &[f64]),
    rows: &[usize],
    tau: Option<&[f64]>,
    strength: Strength<'_>,
) -> Result<SoProblems, Error> {
    let setup = SoSetup::new(
        model,
        q,
        qd,
        qdd,
        loads,
        actuators,
        muscle_bounds,
        rows,
        tau,
        strength,
    )?;
    let frames = (0..setup.np)
        .into_par_iter()
        .map_init(FrameScratch::default, |s, p| {
            let f = setup.frame(p, s);
            FrameProblem {
                a: f.a.to_dense(),
                rhs: f.rhs,
                strength: f.strength,
                tau: f.tau,
            }
        })
        .collect();
    Ok(SoProblems {
        frames,
        lower: setup.lb.clone(),
        upper: setup.ub.clone(),
    })
}

/// Reaction force and moment (6) at each of `joints` (indices into the model's joints) on the
/// joint's child body, at the origin of the joint frame in the child, expressed in ground, for
/// p frames with muscle forces `muscle_forces` (p, m) N and actuator forces `actuator_forces`
/// (p, k) (control x optimal force): the resultant of the inertial forces of the child's subtree
/// minus every force applied to it from outside the joint (gravity, muscles, external loads,
/// point and torque actuators), as OpenSim's JointReaction reports it. Coordinate actuators and
/// the couplers' constraint forces are mobility forces inside joints: a joint's own are part of
/// its reaction (as Simbody's mobilizer reactions include them), those of joints within the
/// subtree cancel; the states' dependent coordinates follow their couplers.
#[allow(clippy::too_many_arguments)]
pub fn joint_reactions(
    model: &Model,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    loads: &[Vec<ExternalLoad>],
    muscle_forces: &[f64],
    actuators: &[ActuatorSpec],
    actuator_forces: &[f64],
    joints: &[usize],
) -> Result<Vec<f64>, Error> {
    let np = check_states(model, q, qd, qdd)?;
    let (nc, nm, na, nb) = (
        model.n_coordinates(),
        model.n_muscles(),
        actuators.len(),
        model.n_bodies(),
    );
    let subtrees: Vec<Vec<bool>> = joints
        .iter()
        .map(|&j| {
            let st = model.subtree(model.spec.joints[j].child);
            (0..nb).map(|b| st.contains(&b)).collect()
        })
        .collect();
    if muscle_forces.len() != np * nm || actuator_forces.len() != np * na {
        return Err(KinematicsError::PoseShape {
            expected: nm + na,
            got: muscle_forces.len() / np.max(1),
        }
        .into());
    }
    let empty = Vec::new();
    let rows: Vec<Vec<f64>> = (0..np)
        .into_par_iter()
        .map_init(Workspace::default, |ws, p| {
            let r = p * nc..(p + 1) * nc;
            let qp = &q[r.clone()];
            let bm = body_motion(model, qp, &qd[r.clone()], &qdd[r], ws);
            // applied point forces (body, point, force) and pure torques (body, torque)
            let mut forces: Vec<(usize, P3, P3)> = Vec::new();
            let mut torques: Vec<(usize, P3)> = Vec::new();
            for l in loads.get(p).unwrap_or(&empty) {
                forces.push((l.body, l.point, l.force));
                torques.push((l.body, l.torque));
            }
            for m in 0..nm {
                let t = muscle_forces[p * nm + m];
                if t == 0.0 {
                    continue;
                }
                let pts = model.path_points_in_ground(m, ws);
                for k in 0..pts.len() {
                    let mut f = P3::zeros();
                    if k + 1 < pts.len() {
                        f += (pts[k + 1].1 - pts[k].1).normalize() * t;
                    }
                    if k > 0 {
                        f += (pts[k - 1].1 - pts[k].1).normalize() * t;
                    }
                    forces.push((pts[k].0, pts[k].1, f));
                }
            }
            for (k, act) in actuators.iter().enumerate() {
                // forces: control x optimal force; coordinate actuators act across their own joint
                let c = actuator_forces[p * na + k];
                match unit_load(ws, act) {
                    None => {}
                    Some(UnitLoad::Point {
                        body,
                        point,
                        direction,
                    }) => forces.push((body, point, direction * c)),
                    Some(UnitLoad::Torque {
                        body_a,
                        body_b,
                        axis,
                    }) => {
                        torques.push((body_a, axis * c));
                        torques.push((body_b, -axis * c));
                    }
                }
            }
            let mut out = Vec::with_capacity(6 * joints.len());
            for (ji, &j) in joints.iter().enumerate() {
                let spec = &model.spec.joints[j];
                let xc = ws.xg[spec.child] * frame_matrix(&spec.child_offset);
                let pj: P3 = xc.fixed_view::<3, 1>(0, 3).into_owned();
                let inside = &subtrees[ji];
                let (mut f, mut m) = (P3::zeros(), P3::zeros());
                for (b, _) in inside.iter().enumerate().skip(1).filter(|(_, &i)| i) {
                    let (fi, mi) = inertial_wrench(model, ws, &bm, b);
                    let c = (ws.xg[b] * Vector3::from(model.spec.bodies[b].com).push(1.0)).xyz();
                    f += fi;
                    m += (c - pj).cross(&fi) + mi;
                }
                for (b, pt, fa) in &forces {
                    if inside[*b] {
                        f -= fa;
                        m -= (pt - pj).cross(fa);
                    }
                }
                for (b, ta) in &torques {
                    if inside[*b] {
                        m -= ta;
                    }
                }
                out.extend_from_slice(f.as_slice());
                out.extend_from_slice(m.as_slice());
            }
            out
        })
        .collect();
    Ok(rows.concat())
}
