//! # host-planner — Dynamic Tube MPC planning on the host
//!
//! Turns a scenario ([`scenario`]) into a [`plan::Plan`]: nominal trajectory, feedforward,
//! bandwidth `α(t)` and a **certified** tube `Φ(t)`, `Ω(t)`, using the model and tube
//! semantics of [`firmware_core`]. It never touches bytes or plants.
//!
//! | module | what | SPEC |
//! |---|---|---|
//! | [`trajectory`] | reference trajectories with jerk bounds, `α(t)` profiles | §8 |
//! | [`scenario`] | TOML scenario files, validated with errors naming file and key | — |
//! | [`subproblem`] | the convex subproblem, assembled for Clarabel | §5 |
//! | [`ipm`] | a warm-started interior-point method for that subproblem's conic form (beside Clarabel) | §5 |
//! | [`scp`] | sequential convex programming: the driver over a problem trait, settings, linearisations | §5 |
//! | [`actuator`] | a sound bound of the controller's command over a tube, for any model | §4 |
//! | [`certify`] | sound re-propagation of a plan's tube on a fine grid | §3, §4 |
//! | [`problems`] | the problems: trajectory and tube for any three-position-output model (collision avoidance, Problems 6, 9, receding horizon; `problems::trajectory_model`) and bandwidth for any model (Problems 7, 10; wing rock an instance) | §5 |
//! | [`plan`] | the plan, its status and certificate | §7 |
//! | [`error`] | why the planner refused its input (one error type) | — |
//! | [`planning`] | the front door: plans any scenario file, whatever its problem | §5, §7 |
#![deny(missing_docs)]

pub mod actuator;
pub mod certify;
pub mod error;
pub mod ipm;
pub mod plan;
pub mod planning;
pub mod problems;
pub mod scenario;
pub mod scp;
pub mod subproblem;
pub mod trajectory;

pub use error::Error;
pub use firmware_core;
