//! Segment-mesh intersection ([`TriangleMesh`]): where lines of action meet a bone surface.
use crate::convert::{arr, points_of};
use crate::errors::{run, shape_err};
use musdisc_core::discretise::crossing::TriangleMesh as CoreMesh;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use std::sync::Arc;

/// A triangle surface in a bounding-volume hierarchy (immutable, thread-safe).
#[pyclass(frozen, module = "musdisc._core")]
pub(crate) struct TriangleMesh {
    inner: Arc<CoreMesh>,
}

impl TriangleMesh {
    /// The core's mesh (shared, for other bindings' calls).
    pub(crate) fn core(&self) -> Arc<CoreMesh> {
        self.inner.clone()
    }
}

#[pymethods]
impl TriangleMesh {
    /// vertices : (n, 3) metres; faces : (m, 3) vertex indices.
    #[new]
    fn new(
        py: Python<'_>,
        vertices: PyReadonlyArray2<'_, f64>,
        faces: PyReadonlyArray2<'_, i64>,
    ) -> PyResult<Self> {
        let v = points_of(&vertices, "vertices")?;
        let fa = faces.as_array();
        if fa.ncols() != 3 {
            return Err(shape_err("faces", "(m, 3)", fa.shape()));
        }
        let f: Vec<[usize; 3]> = fa
            .rows()
            .into_iter()
            .map(|r| [r[0], r[1], r[2]].map(|i| usize::try_from(i).unwrap_or(usize::MAX)))
            .collect();
        let m = run(py, move || CoreMesh::new(&v, &f).map_err(Into::into))?;
        Ok(Self { inner: Arc::new(m) })
    }

    #[getter]
    fn n_triangles(&self) -> usize {
        self.inner.n_triangles()
    }

    /// Where the segments a[k] -> b[k] ((s, 3) each, metres) meet the surface: (counts (s,) of
    /// hits per segment, t (sum of counts,) the sorted parameters in [0, 1] of each segment's
    /// hits, segment after segment).
    fn segment_hits<'py>(
        &self,
        py: Python<'py>,
        a: PyReadonlyArray2<'py, f64>,
        b: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Vec<usize>, Bound<'py, PyAny>)> {
        let (pa, pb) = (points_of(&a, "a")?, points_of(&b, "b")?);
        if pa.len() != pb.len() {
            return Err(shape_err(
                "b",
                &format!("({}, 3) as a", pa.len()),
                &[pb.len(), 3],
            ));
        }
        let m = self.inner.clone();
        let hits = run(py, move || Ok(m.segments_hits(&pa, &pb)))?;
        let counts: Vec<usize> = hits.iter().map(Vec::len).collect();
        let flat: Vec<f64> = hits.into_iter().flatten().collect();
        let n = flat.len();
        Ok((counts, arr(py, &[n], flat)))
    }
}
