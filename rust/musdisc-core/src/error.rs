//! One error enum per domain. Every message says what is wrong, with sizes, and how to fix it.
use thiserror::Error;

/// Errors from fitting an attachment area ([`crate::discretise::fit`]).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FitError {
    #[error("a {shape} fit needs at least {needed} distinct points, got {got}; digitise more points or fit a simpler shape")]
    TooFewPoints {
        shape: String,
        needed: usize,
        got: usize,
    },
    #[error("point {index} has a non-finite coordinate ({value}); remove or fix it")]
    NonFinite { index: usize, value: f64 },
    #[error("points {first} and {second} are duplicates (distance {distance_m:.3e} m); remove one of them")]
    DuplicatePoints {
        first: usize,
        second: usize,
        distance_m: f64,
    },
    #[error("the points are collinear for a plane fit (second principal extent {extent_m:.3e} m < {tolerance_m:.3e} m over a length of {length_m:.3e} m); fit a line instead")]
    Collinear {
        extent_m: f64,
        tolerance_m: f64,
        length_m: f64,
    },
    #[error("all points coincide (longest extent {extent_m:.3e} m); a {shape} needs an extended area: fit a point instead")]
    Coincident { shape: String, extent_m: f64 },
    #[error("the attachment is {extent_m:.3} m long (more than {max_m} m): the coordinates are probably in millimetres; convert them to metres (divide by 1000) or declare units = \"mm\"")]
    ImplausibleSize { extent_m: f64, max_m: f64 },
    #[error("polynomial order {order} is not supported; use 1, 2 or 3")]
    BadOrder { order: usize },
    #[error("least-squares fit is rank deficient ({rank} < {cols} parameters) for {points} points; use a lower order")]
    RankDeficient {
        rank: usize,
        cols: usize,
        points: usize,
    },
}

/// Errors from generating lines of action ([`crate::discretise::lines`]).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum LinesError {
    #[error("{n} lines are not admissible: {reason}")]
    InadmissibleN { n: usize, reason: String },
    #[error("line {line} has zero length between path points {from} and {to}; origin and insertion (or a via point) coincide")]
    ZeroLength { line: usize, from: usize, to: usize },
    #[error("bundle {bundle} refers to {side} sub-area {index}, but there are only {count}; fix the pairing")]
    BadPairing {
        bundle: usize,
        side: String,
        index: usize,
        count: usize,
    },
    #[error("the muscle has no bundles; give at least one origin and one insertion area")]
    NoBundles,
    #[error("bundle {bundle} has weight {weight}; weights must be finite and positive")]
    BadWeight { bundle: usize, weight: f64 },
}

/// Errors from computing generalised force vectors, ranks and convergence
/// ([`crate::discretise::effect`], [`crate::discretise::convergence`]).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EffectError {
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
    #[error("{what} must be finite and positive, got {value}")]
    BadParameter { what: String, value: f64 },
    #[error("singular value decomposition failed for a {rows}x{cols} matrix")]
    SvdFailed { rows: usize, cols: usize },
    #[error("density sweep is empty: densities {min}..{max} lines/mm give no admissible line count below {n_large}")]
    EmptySweep { min: f64, max: f64, n_large: usize },
}

/// Any error of the core, for the bindings' single error-mapping helper.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    #[error(transparent)]
    Fit(#[from] FitError),
    /// A fit error of one area of a muscle.
    #[error("{side} area {index}: {error}")]
    Area {
        side: String,
        index: usize,
        error: FitError,
    },
    #[error(transparent)]
    Lines(#[from] LinesError),
    #[error(transparent)]
    Effect(#[from] EffectError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// Errors from building or evaluating a kinematic model ([`crate::multibody`]).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KinematicsError {
    #[error("the model description is not valid: {message}")]
    Json { message: String },
    #[error("joint {joint:?}: {reason}")]
    Joint { joint: String, reason: String },
    #[error("{what} index {index} is out of range (the model has {count})")]
    Index {
        what: String,
        index: usize,
        count: usize,
    },
    #[error("body {body:?} has more than one parent joint ({first:?} and {second:?}); closed loops are not supported")]
    NotATree {
        body: String,
        first: String,
        second: String,
    },
    #[error("poses: expected (p, {expected}) coordinate values, got {got} columns")]
    PoseShape { expected: usize, got: usize },
}
