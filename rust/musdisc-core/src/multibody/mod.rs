//! Multibody models (OpenSim-style): a tree of bodies connected by joints, with muscle paths.
//!
//! * [`functions`]: OpenSim's scalar functions of one coordinate (splines, polynomials, ...);
//! * [`model`]: the immutable model, built once from its JSON description;
//! * [`kinematics`]: forward kinematics, path lengths and moment arms from the analytic path
//!   Jacobian, batched over poses (with a per-thread [`kinematics::Workspace`]);
//! * [`wrap`]: wrapping surfaces (OpenSim's algorithms, and the exact geodesic over a cylinder);
//! * [`dynamics`]: inverse dynamics under gravity and external loads;
//! * [`muscles`]: muscle strength with a rigid tendon (static optimisation with physiology);
//! * [`volume_paths`]: streamlines of a muscle volume's field and string pulling against bones.
pub mod dynamics;
pub mod functions;
pub mod kinematics;
pub mod model;
pub mod muscles;
pub mod volume_paths;
pub mod wrap;

pub use kinematics::Workspace;
pub use model::Model;
