//! The one place where the core's errors become Python exceptions, and the GIL-releasing [`run`].
//!
//! Each variant of the core's error enums maps to one exception class of `musdisc.errors` (see
//! [`to_py`]); the message is the core error's own. Since the exception also carries the
//! variant's fields as attributes, Python code can read them instead of parsing the message.
//! The attribute names are the Rust field names, except:
//! * `LinesError::ZeroLength { from, to }` sets `from_point` and `to_point` (`from` is a Python
//!   keyword);
//! * `FitError::NonFinite { index }` sets `index` and also `point_index` (the same value);
//! * `Error::Area { side, index, error }` sets `side`, `index` (the area's index) and the fields
//!   of the inner fit error, whose own `index` (NonFinite) is set as `point_index` only.
//!
//! Values are Python `str`, `int` and `float` as the fields are `String`, `usize` and `f64`.
//! Variants without fields (`LinesError::NoBundles`) set no attribute. Errors raised by the
//! bindings themselves (array shapes, argument names: [`shape_err`] and the `ParameterError`s of
//! `convert`) carry their message only.
use musdisc_core::{EffectError as CoreEffectError, Error, FitError, KinematicsError, LinesError};
use pyo3::exceptions::PyBaseException;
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

/// Sets the fields of a fit error; `in_area`: the error is the inner one of `Error::Area`, whose
/// own `index` is the area's.
fn set_fit_fields(x: &Bound<'_, PyBaseException>, e: &FitError, in_area: bool) -> PyResult<()> {
    match e {
        FitError::TooFewPoints { shape, needed, got } => {
            x.setattr("shape", shape)?;
            x.setattr("needed", needed)?;
            x.setattr("got", got)
        }
        FitError::NonFinite { index, value } => {
            if !in_area {
                x.setattr("index", index)?;
            }
            x.setattr("point_index", index)?;
            x.setattr("value", value)
        }
        FitError::DuplicatePoints {
            first,
            second,
            distance_m,
        } => {
            x.setattr("first", first)?;
            x.setattr("second", second)?;
            x.setattr("distance_m", distance_m)
        }
        FitError::Collinear {
            extent_m,
            tolerance_m,
            length_m,
        } => {
            x.setattr("extent_m", extent_m)?;
            x.setattr("tolerance_m", tolerance_m)?;
            x.setattr("length_m", length_m)
        }
        FitError::Coincident { shape, extent_m } => {
            x.setattr("shape", shape)?;
            x.setattr("extent_m", extent_m)
        }
        FitError::ImplausibleSize { extent_m, max_m } => {
            x.setattr("extent_m", extent_m)?;
            x.setattr("max_m", max_m)
        }
        FitError::BadOrder { order } => x.setattr("order", order),
        FitError::RankDeficient { rank, cols, points } => {
            x.setattr("rank", rank)?;
            x.setattr("cols", cols)?;
            x.setattr("points", points)
        }
    }
}

/// Sets the fields of `e` as attributes of the exception `x` (names: see the module docs).
fn set_fields(x: &Bound<'_, PyBaseException>, e: &Error) -> PyResult<()> {
    match e {
        Error::Fit(f) => set_fit_fields(x, f, false),
        Error::Area { side, index, error } => {
            set_fit_fields(x, error, true)?;
            x.setattr("side", side)?;
            x.setattr("index", index)
        }
        Error::Lines(l) => match l {
            LinesError::InadmissibleN { n, reason } => {
                x.setattr("n", n)?;
                x.setattr("reason", reason)
            }
            LinesError::ZeroLength { line, from, to } => {
                x.setattr("line", line)?;
                x.setattr("from_point", from)?;
                x.setattr("to_point", to)
            }
            LinesError::BadPairing {
                bundle,
                side,
                index,
                count,
            } => {
                x.setattr("bundle", bundle)?;
                x.setattr("side", side)?;
                x.setattr("index", index)?;
                x.setattr("count", count)
            }
            LinesError::NoBundles => Ok(()),
            LinesError::BadWeight { bundle, weight } => {
                x.setattr("bundle", bundle)?;
                x.setattr("weight", weight)
            }
        },
        Error::Effect(f) => match f {
            CoreEffectError::Shape {
                what,
                expected,
                got,
            } => {
                x.setattr("what", what)?;
                x.setattr("expected", expected)?;
                x.setattr("got", got)
            }
            CoreEffectError::BadParameter { what, value } => {
                x.setattr("what", what)?;
                x.setattr("value", value)
            }
            CoreEffectError::SvdFailed { rows, cols } => {
                x.setattr("rows", rows)?;
                x.setattr("cols", cols)
            }
            CoreEffectError::EmptySweep { min, max, n_large } => {
                x.setattr("min", min)?;
                x.setattr("max", max)?;
                x.setattr("n_large", n_large)
            }
        },
        Error::Kinematics(k) => match k {
            KinematicsError::Json { message } => x.setattr("message", message),
            KinematicsError::Joint { joint, reason } => {
                x.setattr("joint", joint)?;
                x.setattr("reason", reason)
            }
            KinematicsError::Index { what, index, count } => {
                x.setattr("what", what)?;
                x.setattr("index", index)?;
                x.setattr("count", count)
            }
            KinematicsError::NotATree {
                body,
                first,
                second,
            } => {
                x.setattr("body", body)?;
                x.setattr("first", first)?;
                x.setattr("second", second)
            }
            KinematicsError::PoseShape { expected, got } => {
                x.setattr("expected", expected)?;
                x.setattr("got", got)
            }
        },
    }
}

/// Maps every variant of the core's errors to its Python exception (one place only), with the
/// error's fields as attributes.
pub(crate) fn to_py(py: Python<'_>, e: Error) -> PyErr {
    let err = exception(&e);
    // An attribute that cannot be set (a read-only property of a future exception class) leaves
    // the exception as it is: the message still says everything.
    let _ = set_fields(err.value(py), &e);
    err
}

/// Runs `f` with the GIL released and maps its error.
pub(crate) fn run<T: Send, F: FnOnce() -> Result<T, Error> + Send>(
    py: Python<'_>,
    f: F,
) -> PyResult<T> {
    py.detach(f).map_err(|e| to_py(py, e))
}

/// A `ShapeMismatchError` for an argument of the wrong shape.
pub(crate) fn shape_err(what: &str, expected: &str, got: &[usize]) -> PyErr {
    ShapeMismatchError::new_err(format!("{what}: expected shape {expected}, got {got:?}"))
}
