//! Gait analyses on a [`Kinematics`](crate::multibody::Kinematics) model: static optimisation
//! over a motion and the joint reactions it implies, with the non-muscle actuators given as
//! JSON. These are the bodies of the two `Kinematics` methods (a pyclass has one `#[pymethods]`
//! block), which only forward their arguments here.
use crate::convert::{arr, loads_of, poses_array, states_of};
use crate::errors::{run, shape_err, ModelError};
use musdisc_core::gait::{ActuatorSpec, FrameProblem, Strength};
use musdisc_core::multibody::dynamics::ExternalLoad;
use musdisc_core::multibody::model::Model;
use musdisc_core::multibody::muscles::MuscleStrength;
use numpy::{PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// The actuators of `actuators_json` (a list of actuator dicts); a `ModelError` if malformed.
fn actuators_of(actuators_json: &str) -> PyResult<Vec<ActuatorSpec>> {
    serde_json::from_str(actuators_json).map_err(|e| ModelError::new_err(format!("actuators: {e}")))
}

/// The checked arguments of static optimisation (Python's arrays copied out).
struct SoArgs {
    np: usize,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    acts: Vec<ActuatorSpec>,
    rows: Vec<usize>,
    per_frame: Vec<Vec<ExternalLoad>>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    tau: Option<Vec<f64>>,
    strength: Option<Vec<f64>>,
    physiology: Option<Vec<MuscleStrength>>,
}

impl SoArgs {
    fn strength(&self) -> Strength<'_> {
        match (&self.strength, &self.physiology) {
            (Some(f), _) => Strength::PerFrame(f),
            (_, Some(p)) => Strength::Physiology(p),
            _ => Strength::Ideal,
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn so_args<'py>(
    model: &Arc<Model>,
    q: PyReadonlyArray2<'py, f64>,
    qd: PyReadonlyArray2<'py, f64>,
    qdd: PyReadonlyArray2<'py, f64>,
    actuators_json: String,
    rows: Vec<usize>,
    loads: Option<PyReadonlyArray3<'py, f64>>,
    load_bodies: Option<Vec<usize>>,
    muscle_lower: Option<Vec<f64>>,
    muscle_upper: Option<Vec<f64>>,
    tau: Option<PyReadonlyArray2<'py, f64>>,
    muscle_strength: Option<PyReadonlyArray2<'py, f64>>,
    physiology_json: Option<String>,
) -> PyResult<SoArgs> {
    let nmus = model.n_muscles();
    let lower = muscle_lower.unwrap_or_else(|| vec![0.0; nmus]);
    let upper = muscle_upper.unwrap_or_else(|| vec![1.0; nmus]);
    if lower.len() != nmus || upper.len() != nmus {
        return Err(shape_err(
            "muscle bounds",
            &format!("({nmus},)"),
            &[lower.len(), upper.len()],
        ));
    }
    let nc = model.n_coordinates();
    let (np, q, qd, qdd) = states_of(&q, &qd, &qdd, nc)?;
    if let Some(&r) = rows.iter().find(|&&r| r >= nc) {
        return Err(shape_err(
            "rows (coordinate indices)",
            &format!("< {nc}"),
            &[r],
        ));
    }
    let acts = actuators_of(&actuators_json)?;
    let per_frame = loads_of(loads, load_bodies, np, model.n_bodies())?;
    let tau = match tau {
        None => None,
        Some(t) => {
            let (nt, t) = poses_array(&t, nc)?;
            if nt != np {
                return Err(shape_err("tau", &format!("({np}, {nc}) like q"), &[nt, nc]));
            }
            Some(t)
        }
    };
    let strength = match muscle_strength {
        None => None,
        Some(f) => {
            let (nf, f) = poses_array(&f, nmus)?;
            if nf != np {
                return Err(shape_err(
                    "muscle_strength",
                    &format!("({np}, {nmus}): frames x muscles"),
                    &[nf, nmus],
                ));
            }
            Some(f)
        }
    };
    let physiology: Option<Vec<MuscleStrength>> = match physiology_json {
        None => None,
        Some(j) => {
            let v: Vec<MuscleStrength> = serde_json::from_str(&j)
                .map_err(|e| ModelError::new_err(format!("muscle physiology: {e}")))?;
            if v.len() != nmus {
                return Err(shape_err(
                    "muscle physiology",
                    &format!("({nmus},)"),
                    &[v.len()],
                ));
            }
            Some(v)
        }
    };
    if strength.is_some() && physiology.is_some() {
        return Err(ModelError::new_err(
            "give muscle_strength or physiology_json, not both",
        ));
    }
    Ok(SoArgs {
        np,
        q,
        qd,
        qdd,
        acts,
        rows,
        per_frame,
        lower,
        upper,
        tau,
        strength,
        physiology,
    })
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn static_optimization<'py>(
    py: Python<'py>,
    model: &Arc<Model>,
    q: PyReadonlyArray2<'py, f64>,
    qd: PyReadonlyArray2<'py, f64>,
    qdd: PyReadonlyArray2<'py, f64>,
    actuators_json: String,
    rows: Vec<usize>,
    loads: Option<PyReadonlyArray3<'py, f64>>,
    load_bodies: Option<Vec<usize>>,
    muscle_lower: Option<Vec<f64>>,
    muscle_upper: Option<Vec<f64>>,
    tau: Option<PyReadonlyArray2<'py, f64>>,
    muscle_strength: Option<PyReadonlyArray2<'py, f64>>,
    physiology_json: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let args = so_args(
        model,
        q,
        qd,
        qdd,
        actuators_json,
        rows,
        loads,
        load_bodies,
        muscle_lower,
        muscle_upper,
        tau,
        muscle_strength,
        physiology_json,
    )?;
    let (np, nmus, nc) = (args.np, model.n_muscles(), model.n_coordinates());
    let m = model.clone();
    let frames = run(py, move || {
        musdisc_core::gait::static_optimization(
            &m,
            &args.q,
            &args.qd,
            &args.qdd,
            &args.per_frame,
            &args.acts,
            (&args.lower, &args.upper),
            &args.rows,
            args.tau.as_deref(),
            args.strength(),
        )
    })?;
    let n = frames.first().map(|f| f.controls.len()).unwrap_or(0);
    let d = PyDict::new(py);
    d.set_item(
        "controls",
        arr(
            py,
            &[np, n],
            frames.iter().flat_map(|f| f.controls.clone()).collect(),
        ),
    )?;
    d.set_item(
        "forces",
        arr(
            py,
            &[np, n],
            frames.iter().flat_map(|f| f.forces.clone()).collect(),
        ),
    )?;
    d.set_item(
        "strength",
        arr(
            py,
            &[np, nmus],
            frames.iter().flat_map(|f| f.strength.clone()).collect(),
        ),
    )?;
    d.set_item(
        "tau",
        arr(
            py,
            &[np, nc],
            frames.iter().flat_map(|f| f.tau.clone()).collect(),
        ),
    )?;
    d.set_item(
        "status",
        frames.iter().map(|f| f.status.name()).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "residual",
        frames.iter().map(|f| f.residual).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "iterations",
        frames.iter().map(|f| f.iterations).collect::<Vec<_>>(),
    )?;
    Ok(d)
}

/// The per-frame problems of [`static_optimization`] (same arguments): matrix (p, rows, n),
/// rhs (p, rows), lower and upper (n,) bounds.
#[allow(clippy::too_many_arguments)]
pub(crate) fn static_optimization_problems<'py>(
    py: Python<'py>,
    model: &Arc<Model>,
    q: PyReadonlyArray2<'py, f64>,
    qd: PyReadonlyArray2<'py, f64>,
    qdd: PyReadonlyArray2<'py, f64>,
    actuators_json: String,
    rows: Vec<usize>,
    loads: Option<PyReadonlyArray3<'py, f64>>,
    load_bodies: Option<Vec<usize>>,
    muscle_lower: Option<Vec<f64>>,
    muscle_upper: Option<Vec<f64>>,
    tau: Option<PyReadonlyArray2<'py, f64>>,
    muscle_strength: Option<PyReadonlyArray2<'py, f64>>,
    physiology_json: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let args = so_args(
        model,
        q,
        qd,
        qdd,
        actuators_json,
        rows,
        loads,
        load_bodies,
        muscle_lower,
        muscle_upper,
        tau,
        muscle_strength,
        physiology_json,
    )?;
    let np = args.np;
    let m = model.clone();
    let pr = run(py, move || {
        musdisc_core::gait::static_optimization_problems(
            &m,
            &args.q,
            &args.qd,
            &args.qdd,
            &args.per_frame,
            &args.acts,
            (&args.lower, &args.upper),
            &args.rows,
            args.tau.as_deref(),
            args.strength(),
        )
    })?;
    let (frames, lower, upper) = (pr.frames, pr.lower, pr.upper);
    let (nr, n) = (args_rows(&frames), lower.len());
    let d = PyDict::new(py);
    // row-major (p, rows, n); nalgebra stores column-major
    let matrix: Vec<f64> = frames
        .iter()
        .flat_map(|f| (0..nr).flat_map(move |i| (0..n).map(move |j| f.a[(i, j)])))
        .collect();
    d.set_item("matrix", arr(py, &[np, nr, n], matrix))?;
    d.set_item(
        "rhs",
        arr(
            py,
            &[np, nr],
            frames.iter().flat_map(|f| f.rhs.iter().copied()).collect(),
        ),
    )?;
    d.set_item("lower", arr(py, &[n], lower))?;
    d.set_item("upper", arr(py, &[n], upper))?;
    Ok(d)
}

fn args_rows(frames: &[FrameProblem]) -> usize {
    frames.first().map(|f| f.a.nrows()).unwrap_or(0)
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn joint_reactions<'py>(
    py: Python<'py>,
    model: &Arc<Model>,
    q: PyReadonlyArray2<'py, f64>,
    qd: PyReadonlyArray2<'py, f64>,
    qdd: PyReadonlyArray2<'py, f64>,
    joints: Vec<usize>,
    muscle_forces: PyReadonlyArray2<'py, f64>,
    actuators_json: String,
    actuator_forces: PyReadonlyArray2<'py, f64>,
    loads: Option<PyReadonlyArray3<'py, f64>>,
    load_bodies: Option<Vec<usize>>,
) -> PyResult<Bound<'py, PyAny>> {
    let nc = model.n_coordinates();
    let (np, q, qd, qdd) = states_of(&q, &qd, &qdd, nc)?;
    let (npm, mf) = poses_array(&muscle_forces, model.n_muscles())?;
    let acts = actuators_of(&actuators_json)?;
    let (npa, af) = poses_array(&actuator_forces, acts.len())?;
    if npm != np || npa != np {
        return Err(shape_err(
            "muscle and actuator forces",
            &format!("{np} frames like q"),
            &[npm, npa],
        ));
    }
    if let Some(&j) = joints.iter().find(|&&j| j >= model.spec.joints.len()) {
        return Err(shape_err(
            "joint index",
            &format!("< {}", model.spec.joints.len()),
            &[j],
        ));
    }
    let per_frame = loads_of(loads, load_bodies, np, model.n_bodies())?;
    let m = model.clone();
    let nj = joints.len();
    let out = run(py, move || {
        musdisc_core::gait::joint_reactions(&m, &q, &qd, &qdd, &per_frame, &mf, &acts, &af, &joints)
    })?;
    Ok(arr(py, &[np, nj, 6], out))
}
