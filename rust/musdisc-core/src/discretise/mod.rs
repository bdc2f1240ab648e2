//! Muscle discretisation (Valente, Chapter 3): from the digitised attachment areas of one muscle
//! to n lines of action and their mechanical effect.
//!
//! The pipeline, one module a step:
//! * [`fit`]: attachment areas as a point, a polynomial line (order 1-3) or a plane;
//! * [`sampling`]: m points on an area by the `strips` or `equal-area` scheme;
//! * [`lines`]: n lines of action by a bundle map, through via areas ([`lines::MuscleGeometry`]
//!   is the immutable fitted muscle);
//! * [`effect`]: the generalised force vector Y_n = A_n U_n and rank(A);
//! * [`convergence`]: density sweeps, the converged density, large-vs-reduced errors;
//! * [`batch`]: many muscles x poses x line counts in parallel;
//! * [`crossing`]: where line segments meet a bone surface (a bounding-volume hierarchy).
pub mod batch;
pub mod convergence;
pub mod crossing;
pub mod effect;
pub mod fit;
pub mod lines;
pub mod sampling;
