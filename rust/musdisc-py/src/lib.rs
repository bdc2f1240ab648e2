//! Thin PyO3 bindings of musdisc-core: module `musdisc._core`.
//!
//! Every entry point checks array shapes, converts once (`convert`), then runs the work with
//! the GIL released through `errors::run`, which also maps the core's error enums to the typed
//! exceptions of `musdisc.errors`, with the error's fields as attributes (`errors`).
//!
//! One file per concept: `discretise` (fits, `Muscle`, `sweep`), `multibody` (`Kinematics`),
//! `gait` (static optimisation and joint reactions, methods of `Kinematics`), `paths` (many
//! muscles' path points at many poses in one call), `crossing` (`TriangleMesh`), `volume`
//! (`VoxelField`, `pull_straight`) and `solvers` (`qp_min_norm`). This file
//! only registers them.
use pyo3::prelude::*;

mod convert;
mod crossing;
mod discretise;
mod errors;
mod gait;
mod multibody;
mod paths;
mod solvers;
mod volume;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<discretise::Muscle>()?;
    m.add_class::<multibody::Kinematics>()?;
    m.add_class::<crossing::TriangleMesh>()?;
    m.add_class::<volume::VoxelField>()?;
    m.add_function(wrap_pyfunction!(paths::path_points_many, m)?)?;
    m.add_function(wrap_pyfunction!(discretise::fit_point, m)?)?;
    m.add_function(wrap_pyfunction!(discretise::fit_line, m)?)?;
    m.add_function(wrap_pyfunction!(discretise::fit_plane, m)?)?;
    m.add_function(wrap_pyfunction!(discretise::classify, m)?)?;
    m.add_function(wrap_pyfunction!(discretise::sweep, m)?)?;
    m.add_function(wrap_pyfunction!(volume::pull_straight, m)?)?;
    m.add_function(wrap_pyfunction!(solvers::qp_min_norm, m)?)?;
    m.add_function(wrap_pyfunction!(solvers::qp_min_norm_dual, m)?)?;
    Ok(())
}
