//! Many muscles' path points at many poses in one call (the routed lines of
//! `musdisc.multibody.routed_effect`: thousands of lines in every pose), the same numbers as
//! `Kinematics.path_points` called once per muscle and pose.
use crate::convert::{arr, poses_array};
use crate::errors::{run, shape_err};
use crate::multibody::Kinematics;
use musdisc_core::multibody::kinematics;
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::prelude::*;

/// The current paths of model muscles `muscles` at every pose of `poses` (p, n_coordinates):
/// `(bodies (N,) int64, points (N, 3) m in ground, offsets (p * len(muscles) + 1,) int64)`,
/// the path of muscle `muscles[j]` at pose `i` being rows `offsets[i * len(muscles) + j]` to
/// `offsets[i * len(muscles) + j + 1]` (wrap tangent points included, couplers applied), as
/// `Kinematics.path_points(muscles[j], poses[i])` gives it. One thread, poses in order.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub(crate) fn path_points_many<'py>(
    py: Python<'py>,
    kinematics: &Bound<'py, Kinematics>,
    muscles: Vec<usize>,
    poses: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let m = kinematics.get().model();
    let (nm, nc) = (m.n_muscles(), m.n_coordinates());
    let (_, q) = poses_array(&poses, nc)?;
    if let Some(&bad) = muscles.iter().find(|&&k| k >= nm) {
        return Err(shape_err("muscles", &format!("indices below {nm}"), &[bad]));
    }
    let batch = run(py, move || kinematics::path_points_many(&m, &muscles, &q))?;
    let bodies: Vec<i64> = batch.bodies.iter().map(|&b| b as i64).collect();
    let flat = batch.points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    let offsets: Vec<i64> = batch.offsets.iter().map(|&o| o as i64).collect();
    let n = bodies.len();
    Ok((
        bodies.into_pyarray(py).into_any(),
        arr(py, &[n, 3], flat),
        offsets.into_pyarray(py).into_any(),
    ))
}
