//! The planning problems.
//!
//! - [`collision`]: thesis Problems 6 and 9 — the trajectory-and-tube planner: collision
//!   avoidance, speed and actuator limits, minimum time, for any [`trajectory_model`]
//!   (the drag model is the shipped instance).
//! - [`trajectory_model`]: what that planner needs from a model (model error, effort, the
//!   drift's variation over a tube), with central-difference defaults.
//! - [`bandwidth`]: thesis Problems 7 and 10 for any model with `M` outputs — optimise `α(t)`
//!   for a given reference subject to `Ω(t) ≤ Ω_max`.
//! - [`wing_rock`]: the bandwidth problem of the wing-rock model (Tables 4.3, 4.4).

pub mod bandwidth;
pub mod collision;
pub mod trajectory_model;
pub mod wing_rock;
