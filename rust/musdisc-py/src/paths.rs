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
    let (np, q) = poses_array(&poses, nc)?;
    if let Some(&bad) = muscles.iter().find(|&&k| k >= nm) {
        return Err(shape_err("muscles", &format!("indices below {nm}"), &[bad]));
    }
    let (bodies, flat, offsets) = run(py, move || {
        let mut ws = kinematics::Workspace::default();
        let (mut bodies, mut flat) = (Vec::new(), Vec::new());
        let mut offsets = Vec::with_capacity(np * muscles.len() + 1);
        offsets.push(0i64);
        for i in 0..np {
            let qi = &q[i * nc..(i + 1) * nc];
            m.body_transforms(qi, &mut ws);
            for &k in &muscles {
                for (b, p) in m.path_points_in_ground(k, &mut ws) {
                    bodies.push(b as i64);
                    flat.extend_from_slice(&[p.x, p.y, p.z]);
                }
                offsets.push(bodies.len() as i64);
            }
        }
        Ok((bodies, flat, offsets))
    })?;
    let n = bodies.len();
    Ok((
        bodies.into_pyarray(py).into_any(),
        arr(py, &[n, 3], flat),
        offsets.into_pyarray(py).into_any(),
    ))
}
