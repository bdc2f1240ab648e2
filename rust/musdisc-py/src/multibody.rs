//! Multibody models: the immutable [`Kinematics`] of an OpenSim-style model (names, default
//! pose, body transforms, path lengths and moment arms, inverse dynamics), and the entry points
//! of the gait analyses on it (static optimisation and joint reactions, in [`crate::gait`]).
use crate::convert::{arr, loads_of, poses_array, states_of};
use crate::errors::{run, shape_err};
use crate::gait;
use musdisc_core::multibody::model::Model;
use musdisc_core::multibody::{dynamics, kinematics};
use numpy::{PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// An immutable kinematic model of an OpenSim-style musculoskeletal model.
///
/// Kinematics(model_json) with the JSON written by musdisc.io.osim.read_osim. Poses are
/// (p, n_coordinates) float64 arrays of coordinate values (rad for rotational, m for
/// translational coordinates), in the model's coordinate order.
#[pyclass(frozen, module = "musdisc._core")]
pub(crate) struct Kinematics {
    inner: Arc<Model>,
}

impl Kinematics {
    /// The model (for the batch entry points of other files, e.g. `paths`).
    pub(crate) fn model(&self) -> Arc<Model> {
        self.inner.clone()
    }
}

#[pymethods]
impl Kinematics {
    #[new]
    fn new(py: Python<'_>, model_json: String) -> PyResult<Self> {
        let m = run(py, move || Ok(Model::from_json(&model_json)?))?;
        Ok(Kinematics { inner: Arc::new(m) })
    }
    #[getter]
    fn coordinate_names(&self) -> Vec<String> {
        self.inner
            .spec
            .coordinates
            .iter()
            .map(|c| c.name.clone())
            .collect()
    }
    #[getter]
    fn body_names(&self) -> Vec<String> {
        self.inner
            .spec
            .bodies
            .iter()
            .map(|b| b.name.clone())
            .collect()
    }
    #[getter]
    fn muscle_names(&self) -> Vec<String> {
        self.inner
            .spec
            .muscles
            .iter()
            .map(|m| m.name.clone())
            .collect()
    }
    /// Default coordinate values, (n_coordinates,).
    #[getter]
    fn default_pose<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let v: Vec<f64> = self
            .inner
            .spec
            .coordinates
            .iter()
            .map(|c| c.default)
            .collect();
        arr(py, &[v.len()], v)
    }
    /// Coordinate indices whose value changes muscle m's length.
    fn spanned(&self, muscle: usize) -> PyResult<Vec<usize>> {
        if muscle >= self.inner.n_muscles() {
            return Err(shape_err(
                "muscle index",
                &format!("< {}", self.inner.n_muscles()),
                &[muscle],
            ));
        }
        Ok(self.inner.spanned(muscle).to_vec())
    }
    /// Body transforms in ground: (p, n_bodies, 4, 4).
    fn body_transforms<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (np, q) = poses_array(&poses, self.inner.n_coordinates())?;
        let m = self.inner.clone();
        let nb = m.n_bodies();
        let out = run(py, move || kinematics::body_transforms(&m, &q))?;
        Ok(arr(py, &[np, nb, 4, 4], out))
    }
    /// Inverse dynamics: generalised forces (p, n_coordinates) (N m or N) for coordinates q, their
    /// rates qd and accelerations qdd (p, n_coordinates), under gravity and external loads
    /// loads (p, k, 9) = force (N), point (m), torque (N m) in ground on bodies load_bodies (k,).
    #[pyo3(signature = (q, qd, qdd, loads=None, load_bodies=None))]
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        qdd: PyReadonlyArray2<'py, f64>,
        loads: Option<PyReadonlyArray3<'py, f64>>,
        load_bodies: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nc = self.inner.n_coordinates();
        let (np, q, qd, qdd) = states_of(&q, &qd, &qdd, nc)?;
        let per_frame = loads_of(loads, load_bodies, np, self.inner.n_bodies())?;
        let m = self.inner.clone();
        let out = run(py, move || {
            dynamics::inverse_dynamics(&m, &q, &qd, &qdd, &per_frame)
        })?;
        Ok(arr(py, &[np, nc], out))
    }

    /// Static optimisation (min sum a^2, ideal force generators): dict with controls (p, m + k)
    /// (muscles then actuators), forces (p, m + k) (N or N m), tau (p, n_coordinates), status
    /// (p,) str, residual (p,), iterations (p,). actuators_json: list of actuator dicts; rows:
    /// the coordinate indices whose generalised force is matched; tau (p, n_coordinates) N m or
    /// N, when given, replaces the model's own inverse dynamics as the force to match;
    /// muscle_strength (p, m) N, when given, is each muscle's force at activation 1 per frame
    /// instead of its max_isometric_force; physiology_json (a list of muscle dicts, as
    /// MusclePhysiology.core_json writes it), when given, computes it from the muscles'
    /// rigid-tendon physiology at each frame (OpenSim's use_muscle_physiology = true); the
    /// result's strength (p, m) N is the one used.
    #[pyo3(signature = (q, qd, qdd, actuators_json, rows, loads=None, load_bodies=None, muscle_lower=None, muscle_upper=None, tau=None, muscle_strength=None, physiology_json=None))]
    #[allow(clippy::too_many_arguments)]
    fn static_optimization<'py>(
        &self,
        py: Python<'py>,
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
        gait::static_optimization(
            py,
            &self.inner,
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
        )
    }

    /// The problems that static_optimization solves (same arguments), one per frame: dict with
    /// matrix (p, len(rows), m + k) (each muscle's moment arms on the rows times its strength,
    /// then each actuator's generalised forces at unit control), rhs (p, len(rows)) (the
    /// generalised forces balanced), lower and upper (m + k,) (the bounds): min sum a^2 s.t.
    /// matrix a = rhs, lower <= a <= upper, for comparing QP solvers on musdisc's own problem.
    #[pyo3(signature = (q, qd, qdd, actuators_json, rows, loads=None, load_bodies=None, muscle_lower=None, muscle_upper=None, tau=None, muscle_strength=None, physiology_json=None))]
    #[allow(clippy::too_many_arguments)]
    fn static_optimization_problems<'py>(
        &self,
        py: Python<'py>,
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
        gait::static_optimization_problems(
            py,
            &self.inner,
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
        )
    }

    /// Joint reactions (p, len(joints), 6): force (N) and moment (N m) on each joint's child body
    /// at the joint frame's origin in the child, in ground, given muscle forces (p, m) and
    /// actuator forces (p, k) (control x optimal force) from static optimisation.
    #[pyo3(signature = (q, qd, qdd, joints, muscle_forces, actuators_json, actuator_forces, loads=None, load_bodies=None))]
    #[allow(clippy::too_many_arguments)]
    fn joint_reactions<'py>(
        &self,
        py: Python<'py>,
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
        gait::joint_reactions(
            py,
            &self.inner,
            q,
            qd,
            qdd,
            joints,
            muscle_forces,
            actuators_json,
            actuator_forces,
            loads,
            load_bodies,
        )
    }

    /// (lengths (p, n_muscles) m, moment arms (p, n_muscles, n_coordinates) m = -dL/dq), on
    /// `threads` threads (default: all).
    #[pyo3(signature = (poses, threads=None))]
    fn lengths_and_moment_arms<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
        threads: Option<usize>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (np, q) = poses_array(&poses, self.inner.n_coordinates())?;
        let m = self.inner.clone();
        let (nm, nc) = (m.n_muscles(), m.n_coordinates());
        let (l, r) = run(py, move || {
            kinematics::on_threads(threads, || kinematics::lengths_and_moment_arms(&m, &q))
        })?;
        Ok((arr(py, &[np, nm], l), arr(py, &[np, nm, nc], r)))
    }

    /// (lengths (p, n_muscles) m, moment arms (p, n_pairs) m = -dL/dq of the spanned pairs
    /// only, in the order of `spanned_pairs`), on `threads` threads (default: all).
    #[pyo3(signature = (poses, threads=None))]
    fn lengths_and_spanned_moment_arms<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
        threads: Option<usize>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (np, q) = poses_array(&poses, self.inner.n_coordinates())?;
        let m = self.inner.clone();
        let (nm, npairs) = (m.n_muscles(), m.pairs().len());
        let (l, r) = run(py, move || {
            kinematics::on_threads(threads, || {
                kinematics::lengths_and_spanned_moment_arms(&m, &q)
            })
        })?;
        Ok((arr(py, &[np, nm], l), arr(py, &[np, npairs], r)))
    }

    /// Every (muscle, spanned coordinate) pair, muscle by muscle in the order of `spanned`: the
    /// muscle indices and the coordinate indices, each (n_pairs,).
    #[getter]
    fn spanned_pairs(&self) -> (Vec<usize>, Vec<usize>) {
        self.inner.pairs().iter().copied().unzip()
    }

    /// The current path of muscle `muscle` at pose `q` (n_coordinates,): the body of each point
    /// and the points in ground ((k, 3) m), wrap tangent points included, couplers applied.
    fn path_points<'py>(
        &self,
        py: Python<'py>,
        muscle: usize,
        q: Vec<f64>,
    ) -> PyResult<(Vec<usize>, Bound<'py, PyAny>)> {
        let m = self.inner.clone();
        let (nm, nc) = (m.n_muscles(), m.n_coordinates());
        if q.len() != nc {
            return Err(shape_err("q", &format!("({nc},)"), &[q.len()]));
        }
        if muscle >= nm {
            return Err(shape_err(
                "muscle",
                &format!("an index below {nm}"),
                &[muscle],
            ));
        }
        let pts = run(py, move || {
            let mut ws = kinematics::Workspace::default();
            m.body_transforms(&q, &mut ws);
            Ok(m.path_points_in_ground(muscle, &mut ws))
        })?;
        let bodies = pts.iter().map(|(b, _)| *b).collect();
        let flat = pts.iter().flat_map(|(_, p)| [p.x, p.y, p.z]).collect();
        Ok((bodies, arr(py, &[pts.len(), 3], flat)))
    }

    /// States (q, qd, qdd, each (p, n_coordinates)) with every CoordinateCouplerConstraint's
    /// dependent coordinate, its speed and acceleration following its independent one
    /// (q_d = s f(q_i), qd_d = s f' qd_i, qdd_d = s (f'' qd_i^2 + f' qdd_i)), as the dynamics set
    /// them.
    #[allow(clippy::type_complexity)]
    fn couple_states<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        qdd: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let nc = self.inner.n_coordinates();
        let (np, mut q, mut qd, mut qdd) = states_of(&q, &qd, &qdd, nc)?;
        let n = nc.max(1);
        for ((a, b), c) in q.chunks_mut(n).zip(qd.chunks_mut(n)).zip(qdd.chunks_mut(n)) {
            self.inner.couple_state(a, b, c);
        }
        Ok((
            arr(py, &[np, nc], q),
            arr(py, &[np, nc], qd),
            arr(py, &[np, nc], qdd),
        ))
    }

    /// The poses (p, n_coordinates) with every CoordinateCouplerConstraint's dependent
    /// coordinate set from its independent one (as every computation sets them).
    fn couple<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nc = self.inner.n_coordinates();
        let (np, mut q) = poses_array(&poses, nc)?;
        for row in q.chunks_mut(nc.max(1)) {
            self.inner.couple(row);
        }
        Ok(arr(py, &[np, nc], q))
    }
}
