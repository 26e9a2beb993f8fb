//! The planning problems.
//!
//! - [`collision`]: thesis Problem 6 — collision avoidance with the drag model.
//! - [`bandwidth`]: thesis Problems 7 and 10 for any one-output model — optimise `α(t)`
//!   for a given reference subject to `Ω(t) ≤ Ω_max`.
//! - [`wing_rock`]: the bandwidth problem of the wing-rock model (Tables 4.3, 4.4).

pub mod bandwidth;
pub mod collision;
pub mod trajectory_model;
pub mod wing_rock;
