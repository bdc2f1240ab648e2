//! The one place where the core's errors become Python exceptions, and the GIL-releasing [`run`].
//!
//! Each variant of the core's error enums maps to one exception class of `musdisc.errors` (see
//! [`to_py`]); the message is the core error's own. Errors raised by the bindings themselves
//! (array shapes, argument names: [`shape_err`] and the `ParameterError`s of `convert`) are
//! created where they are checked.
use musdisc_core::{EffectError as CoreEffectError, Error, FitError, KinematicsError, LinesError};
use pyo3::prelude::*;

pyo3::import_exception!(musdisc.errors, TooFewPointsError);
pyo3::import_exception!(musdisc.errors, NonFiniteError);
pyo3::import_exception!(musdisc.errors, DuplicatePointsError);
pyo3::import_exception!(musdisc.errors, CollinearPointsError);
pyo3::import_exception!(musdisc.errors, CoincidentPointsError);
pyo3::import_exception!(musdisc.errors, ImplausibleSizeError);
pyo3::import_exception!(musdisc.errors, BadOrderError);
pyo3::import_exception!(musdisc.errors, RankDeficientError);
pyo3::import_exception!(musdisc.errors, InadmissibleLineCountError);
pyo3::import_exception!(musdisc.errors, ZeroLengthLineError);
pyo3::import_exception!(musdisc.errors, BadPairingError);
pyo3::import_exception!(musdisc.errors, ShapeMismatchError);
pyo3::import_exception!(musdisc.errors, ParameterError);
pyo3::import_exception!(musdisc.errors, EffectError);
pyo3::import_exception!(musdisc.errors, EmptySweepError);
pyo3::import_exception!(musdisc.errors, ModelError);

fn fit_err(e: &FitError, msg: String) -> PyErr {
    match e {
        FitError::TooFewPoints { .. } => TooFewPointsError::new_err(msg),
        FitError::NonFinite { .. } => NonFiniteError::new_err(msg),
        FitError::DuplicatePoints { .. } => DuplicatePointsError::new_err(msg),
        FitError::Collinear { .. } => CollinearPointsError::new_err(msg),
        FitError::Coincident { .. } => CoincidentPointsError::new_err(msg),
        FitError::ImplausibleSize { .. } => ImplausibleSizeError::new_err(msg),
        FitError::BadOrder { .. } => BadOrderError::new_err(msg),
        FitError::RankDeficient { .. } => RankDeficientError::new_err(msg),
    }
}

/// The exception class of every variant of the core's errors, with the error's message.
fn exception(e: &Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Fit(f) => fit_err(f, msg),
        Error::Area { error, .. } => fit_err(error, msg),
        Error::Lines(l) => match l {
            LinesError::InadmissibleN { .. } => InadmissibleLineCountError::new_err(msg),
            LinesError::ZeroLength { .. } => ZeroLengthLineError::new_err(msg),
            LinesError::BadPairing { .. }
            | LinesError::NoBundles
            | LinesError::BadWeight { .. } => BadPairingError::new_err(msg),
        },
        Error::Effect(x) => match x {
            CoreEffectError::Shape { .. } => ShapeMismatchError::new_err(msg),
            CoreEffectError::BadParameter { .. } => ParameterError::new_err(msg),
            CoreEffectError::SvdFailed { .. } => EffectError::new_err(msg),
            CoreEffectError::EmptySweep { .. } => EmptySweepError::new_err(msg),
        },
        Error::Kinematics(k) => match k {
            KinematicsError::PoseShape { .. } => ShapeMismatchError::new_err(msg),
            _ => ModelError::new_err(msg),
        },
    }
}

/// Maps every variant of the core's errors to its Python exception (one place only).
pub(crate) fn to_py(e: Error) -> PyErr {
    exception(&e)
}

/// Runs `f` with the GIL released and maps its error.
pub(crate) fn run<T: Send, F: FnOnce() -> Result<T, Error> + Send>(
    py: Python<'_>,
    f: F,
) -> PyResult<T> {
    py.detach(f).map_err(to_py)
}

/// A `ShapeMismatchError` for an argument of the wrong shape.
pub(crate) fn shape_err(what: &str, expected: &str, got: &[usize]) -> PyErr {
    ShapeMismatchError::new_err(format!("{what}: expected shape {expected}, got {got:?}"))
}
