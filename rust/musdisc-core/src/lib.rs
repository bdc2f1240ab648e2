//! musdisc-core: the numerics of muscle discretisation (Valente, Chapter 3) and of the
//! musculoskeletal models it is applied to.
//!
//! * [`discretise`]: attachment fits, sampling, lines of action by a bundle map, the generalised
//!   force vector Y_n = A_n U_n and rank(A), convergence sweeps and batches;
//! * [`multibody`]: OpenSim models: the model description, forward kinematics, path lengths and
//!   moment arms from the analytic path Jacobian, wrapping cylinders, inverse dynamics;
//! * [`solvers`]: the bound-constrained minimum-norm QP of static optimisation;
//! * [`gait`]: static optimisation over a motion and joint reactions (uses the three above);
//! * [`geom`]: the point type and rigid-transform helpers shared by all of them;
//! * [`error`]: one error enum per domain, and [`Error`], the union the bindings map.
//!
//! SI units throughout (m, N, N m). No Python here: the bindings live in `musdisc-py`.
pub mod discretise;
pub mod error;
pub mod gait;
pub mod geom;
pub mod multibody;
pub mod solvers;

pub use discretise::lines::MuscleGeometry;
pub use error::{EffectError, Error, FitError, KinematicsError, LinesError};
pub use geom::P3;
pub use multibody::model::Model;
