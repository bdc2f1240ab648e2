//! Numerical solvers with no knowledge of muscles or models.
//!
//! * [`qp`]: min sum a^2 subject to A a = tau, lb <= a <= ub (the static-optimisation QP of one
//!   frame), by a semismooth Newton method on its dual.
pub mod qp;
