//! Paths through a muscle's volume: the streamlines of its voxelised field ([`VoxelField`]) and
//! polylines pulled straight against bone meshes ([`pull_straight`]).
use crate::convert::{arr, points_of};
use crate::crossing::TriangleMesh;
use crate::errors::{run, shape_err, ParameterError};
use musdisc_core::discretise::crossing::TriangleMesh as CoreMesh;
use musdisc_core::geom::P3;
use musdisc_core::multibody::volume_paths::{pulled_many, TraceParams, VoxelField as CoreField};
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyReadonlyArray4};
use pyo3::prelude::*;
use std::sync::Arc;

/// A field and its gradient on a voxel grid, with the muscle's voxels (immutable, thread-safe).
#[pyclass(frozen, module = "musdisc._core")]
pub(crate) struct VoxelField {
    inner: Arc<CoreField>,
}

#[pymethods]
impl VoxelField {
    /// values : (nx, ny, nz, 4) u and its gradient (1/m); inside : (nx, ny, nz) bool; near :
    /// (nx, ny, nz) flat C-order index of each voxel's nearest inside voxel; corner : (3,) the
    /// first voxel's centre (m); pitch : the voxel size (m).
    #[new]
    fn new(
        py: Python<'_>,
        values: PyReadonlyArray4<'_, f64>,
        inside: PyReadonlyArray3<'_, bool>,
        near: PyReadonlyArray3<'_, i64>,
        corner: PyReadonlyArray1<'_, f64>,
        pitch: f64,
    ) -> PyResult<Self> {
        let v = values.as_array();
        let sh = v.shape();
        if sh[3] != 4 {
            return Err(shape_err("values", "(nx, ny, nz, 4)", sh));
        }
        let shape = [sh[0], sh[1], sh[2]];
        for (what, got) in [
            ("inside", inside.as_array().shape().to_vec()),
            ("near", near.as_array().shape().to_vec()),
        ] {
            if got[..] != shape[..] {
                return Err(shape_err(what, &format!("{shape:?} as values"), &got));
            }
        }
        let c = corner.as_array();
        if c.len() != 3 {
            return Err(shape_err("corner", "(3,)", c.shape()));
        }
        let vals: Vec<[f64; 4]> = v
            .to_shape((shape.iter().product::<usize>(), 4))
            .map_err(|e| ParameterError::new_err(format!("values: {e}")))?
            .rows()
            .into_iter()
            .map(|r| [r[0], r[1], r[2], r[3]])
            .collect();
        let ins: Vec<bool> = inside.as_array().iter().copied().collect();
        let nr: Vec<usize> = near
            .as_array()
            .iter()
            .map(|&i| usize::try_from(i).unwrap_or(usize::MAX))
            .collect();
        let corner = P3::new(c[0], c[1], c[2]);
        let f = run(py, move || {
            CoreField::new(shape, corner, pitch, vals, ins, nr).map_err(Into::into)
        })?;
        Ok(Self { inner: Arc::new(f) })
    }

    /// The streamlines from `starts` ((k, 3), m) up the field (`sign` 1) or down it (-1), each
    /// sampled at `levels` field values from 0 to 1: (k, levels, 3), metres.
    #[pyo3(signature = (starts, sign, *, step_m, max_steps, end_u, levels))]
    #[allow(clippy::too_many_arguments)] // the keyword arguments of the Python signature
    fn trace<'py>(
        &self,
        py: Python<'py>,
        starts: PyReadonlyArray2<'py, f64>,
        sign: f64,
        step_m: f64,
        max_steps: usize,
        end_u: f64,
        levels: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let s = points_of(&starts, "starts")?;
        if sign != 1.0 && sign != -1.0 {
            return Err(ParameterError::new_err(format!(
                "sign must be 1 or -1, got {sign}"
            )));
        }
        if !(step_m.is_finite() && step_m > 0.0) || levels < 2 || !(0.0..0.5).contains(&end_u) {
            return Err(ParameterError::new_err(format!(
                "step_m must be positive, levels at least 2 and end_u in [0, 0.5); got {step_m}, {levels}, {end_u}"
            )));
        }
        let params = TraceParams {
            step_m,
            max_steps,
            end_u,
            levels,
        };
        let f = self.inner.clone();
        let k = s.len();
        let lines = run(py, move || Ok(f.trace_many(&s, sign, &params)))?;
        let flat: Vec<f64> = lines
            .iter()
            .flatten()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        Ok(arr(py, &[k, levels, 3], flat))
    }
}

/// The indices of the points kept when each polyline ((m_j, 3), m, its first point an
/// attachment) is pulled straight against `bones`: from each kept point the farthest point
/// whose chord meets the bones no more often than the polyline does between the two (the chord
/// from the attachment without its first `margin_m` metres). First and last always kept.
#[pyfunction]
#[pyo3(signature = (polylines, bones, *, margin_m))]
pub(crate) fn pull_straight(
    py: Python<'_>,
    polylines: Vec<PyReadonlyArray2<'_, f64>>,
    bones: Vec<PyRef<'_, TriangleMesh>>,
    margin_m: f64,
) -> PyResult<Vec<Vec<usize>>> {
    let lines: Vec<Vec<P3>> = polylines
        .iter()
        .enumerate()
        .map(|(j, p)| points_of(p, &format!("polylines[{j}]")))
        .collect::<PyResult<_>>()?;
    let meshes: Vec<Arc<CoreMesh>> = bones.iter().map(|b| b.core()).collect();
    run(py, move || {
        let refs: Vec<&CoreMesh> = meshes.iter().map(|m| m.as_ref()).collect();
        Ok(pulled_many(&lines, &refs, margin_m))
    })
}
