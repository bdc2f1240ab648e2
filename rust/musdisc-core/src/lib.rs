//! musdisc-core: the numerics of muscle discretisation (Valente, Chapter 3).
//!
//! * [`fit`]: attachment areas as a point, a polynomial line (order 1-3) or a plane;
//! * [`sampling`]: m points on an area by the `strips` or `equal-area` scheme;
//! * [`lines`]: n lines of action by a bundle map, through via areas;
//! * [`effect`]: the generalised force vector Y_n = A_n U_n and rank(A);
//! * [`convergence`]: density sweeps, the converged density, large-vs-reduced errors;
//! * [`batch`]: many muscles x poses x line counts in parallel;
//! * [`functions`], [`kinematics`]: OpenSim models: forward kinematics, path lengths and moment
//!   arms from the analytic path Jacobian, batched over poses.
//!
//! SI units throughout (m, N, N m). No Python here: the bindings live in `musdisc-py`.
pub mod batch;
pub mod convergence;
pub mod dynamics;
pub mod effect;
pub mod error;
pub mod fit;
pub mod functions;
pub mod gait;
pub mod kinematics;
pub mod lines;
pub mod optimization;
pub mod sampling;
pub mod wrap;

pub use error::{EffectError, Error, FitError, KinematicsError, LinesError};
